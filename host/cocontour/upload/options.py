"""The options of `cocontour upload` and their defaults.

Kept apart from upload.py so that building the command line does not import
the CAN stack (cantools, python-can) for every subcommand.
"""

from __future__ import annotations

import argparse
from pathlib import Path

DEFAULT_TIMEOUT_S = 1.0
DEFAULT_BOOT_TIMEOUT_S = 5.0
# The nodes send a heartbeat every 100 ms (firmware --heartbeat-ms); a node of
# which nothing was read for two periods is lost (one lost heartbeat is not
# enough), so that a dead node is found within the three periods the fault
# analysis allows, with a period left for the reaction (measured in the QEMU
# guest: 0.30 s from kill -9 to the NMT stop with 0.25 s here).
DEFAULT_NODE_TIMEOUT_S = 0.2
# Lockstep cycles in flight: each node handles its frames in bus order, so the
# run is the same for any window; more in flight hides the round trip
# (README: cycles per second by window, measured in the guest).
DEFAULT_WINDOW = 8
PDO_MODES = ("protected", "standard")     # upload/configure.py's layouts
DEFAULT_INTERFACE = "socketcan"
DEFAULT_HOST_TIMEOUT_MS = 500             # the nodes' own default of --host-timeout-ms


def add_acceptance_arguments(parser: argparse.ArgumentParser, servo_band: bool) -> None:
    """The options of the run's acceptance (core/acceptance.py), of `upload` and `simulate`."""
    if servo_band:
        parser.add_argument("--servo-band", type=float, default=None, metavar="RAD",
                            help="accept the run only if every achieved joint is within RAD of the reference "
                                 "servo model of the plan (default: one feedback quantum, 5e-7 rad)")
    parser.add_argument("--max-contour-error", type=float, default=None, metavar="M",
                        help="accept the run only if its achieved contour error stays within M metres "
                             "(default: the cell's [acceptance] contour_error_max_m, 1e-4 in the paper's cell)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `cocontour upload`."""
    parser.add_argument("plan", type=Path, metavar="PLAN.csv", help="the plan to stream (PLAN.json beside it)")
    parser.add_argument("--channel", default="vcan0",
                        help="the CAN channel: a SocketCAN interface name (default: vcan0), or what "
                             "--interface takes as its channel")
    parser.add_argument("--interface", default=DEFAULT_INTERFACE, metavar="NAME",
                        help="python-can interface (default: socketcan, the only one tested; pcan, kvaser, "
                             "slcan, socketcand... untested, README)")
    parser.add_argument("--bitrate", type=int, default=None, metavar="BIT_S",
                        help="bit rate passed to python-can for interfaces that set it (pcan, kvaser, "
                             "slcan); socketcan ignores it: set it with `ip link` (default: not passed)")
    parser.add_argument("--pdo", choices=PDO_MODES, default="protected",
                        help="protected: the project's setpoint frame with counter and CRC (default); "
                             "standard: CiA 402 CSP targets 0x607A/0x687A and positions 0x6064/0x6864 "
                             "(strict lockstep; README says what protection is lost)")
    parser.add_argument("--host-timeout-ms", type=int, default=DEFAULT_HOST_TIMEOUT_MS, metavar="MS",
                        help="written to each node's 0x1016:1: it quick-stops after MS ms without the host's "
                             f"heartbeat (1..65535; default: {DEFAULT_HOST_TIMEOUT_MS})")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="RUN.csv",
                        help="run file to write (RUN.json beside it)")
    parser.add_argument("--log", type=Path, metavar="RUN.log",
                        help="write every frame of the run here in candump -L format (cantools decode reads it)")
    parser.add_argument("--realtime", action="store_true",
                        help="send a SYNC every Ts on the wall clock instead of waiting for the feedback")
    parser.add_argument("--window", type=int, default=None, metavar="W",
                        help="lockstep: cycles in flight, sent before the oldest one's feedback is in "
                             f"(1 = strict lockstep; any W gives the same run; default: {DEFAULT_WINDOW}, "
                             "and 1, the only one allowed, with --pdo standard)")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                        help="lockstep: seconds a node that is heard running may take to send a cycle's feedback "
                             "(a node not heard is --node-timeout's to judge); realtime: for the last feedback "
                             "after the last SYNC (default: 1)")
    parser.add_argument("--node-timeout", type=float, default=DEFAULT_NODE_TIMEOUT_S, metavar="S",
                        help="a node of which nothing (heartbeat, feedback) was read for S seconds is lost "
                             f"and the run stops (default: {DEFAULT_NODE_TIMEOUT_S:g}, for 100 ms heartbeats)")
    parser.add_argument("--boot-timeout", type=float, default=DEFAULT_BOOT_TIMEOUT_S, metavar="S",
                        help="seconds to wait for both nodes' heartbeats before starting (default: 5)")
    parser.add_argument("--node-a", type=int, default=None, metavar="ID",
                        help="node id of robot A (default: the cell's [robot_a] node_id, else 1)")
    parser.add_argument("--node-b", type=int, default=None, metavar="ID",
                        help="node id of robot B (default: the cell's [robot_b] node_id, else 2)")
    add_acceptance_arguments(parser, servo_band=True)
