"""`cocontour upload`: stream a plan to the two nodes over CAN and record the run.

    cocontour upload PLAN.csv --channel vcan0 -o RUN.csv [--log RUN.log] [--window W]
                     [--realtime] [--timeout S] [--node-timeout S] [--node-a 1] [--node-b 2]
                     [--pdo protected|standard] [--interface socketcan] [--bitrate B]
                     [--host-timeout-ms MS]

Sequence (proto/README.md):
  1. read the plan in blocks and quantise every joint position to 5e-7 rad
     (a plan outside -4.194304 .. +4.1943035 rad is refused before the bus is
     opened), keeping only the raw int32 positions (plan_raws.py); both
     nodes' setpoint bytes are packed once, 16 bytes a cycle (--pdo standard:
     the raws themselves). So the plan costs 32 bytes a cycle (16 standard);
  2. open the channel (a missing or down interface is refused with the
     commands that fix it), set its kernel receive filter to the COB-IDs of
     the run (proto.host_receive_ids: a flood on any other id never reaches
     the host), start the host heartbeat (0x77F every 100 ms);
  3. wait until both nodes have sent a heartbeat (any NMT state), NMT reset
     them, wait for their boot-up, configure each by SDO (configure.py: SYNC
     counter, 0x1006 = Ts, heartbeats, the PDOs of --pdo, CSP mode, 0x60C2/0x68C2
     checked; a refused write stops here, before any SYNC), then NMT start
     both, and bring both CiA 402
     axes of each node to "operation enabled" by SDO (controlwords 0x06,
     0x07, 0x0F, each checked on the statusword; cia402.py);
  4. for every cycle k = 0 .. N-1: setpoint of node A, setpoint of node B
     (counter c_k = (k mod 240) + 1, CRC; --pdo standard: the targets
     0x607A/0x687A only), then SYNC c_k, all sent from one CPU (link/one_cpu.py:
     on vcan, frames sent from two CPUs can overtake each other);
       lockstep (default): cycle k goes out only when the feedback of both
         nodes for cycle k - W (cycle nibble c mod 16) has come, W = --window
         cycles in flight (default 8; 1 = strict lockstep; any W gives the
         same RUN.csv, since each node handles its frames in bus order);
       --realtime: a SYNC every Ts on the wall clock (absolute deadlines
         t0 + k Ts, so the period does not drift); feedback is collected as
         it comes and matched to the latest cycle with its nibble;
     the run stops (BusError naming the node) when
       - a node is lost: nothing of it (heartbeat, feedback, status, EMCY)
         was read for --node-timeout seconds (default 0.2 s, two of the
         nodes' 100 ms heartbeat periods) while the receive queue was empty
         and, in lockstep, its feedback of the current cycle is missing;
       - lockstep: a node that is still alive (its heartbeat comes) sent no
         feedback for the oldest cycle in flight within --timeout seconds
         (time the host itself was not scheduled does not count);
       every verdict waits for a read that found the receive queue empty;
       - a node's feedback carries FAULT (quick stop: it lost the host
         heartbeat, or too many setpoints in a row did not arrive valid), or
         it sent a boot-up message (it was reset or restarted);
  5. both nodes' axes back to "switch on disabled" (one RPDO2 per node,
     controlwords 0x0000, so that a dead node cannot delay what follows),
     NMT stop both, stop the heartbeat, close the bus: also after an error
     or Ctrl-C.

RUN.csv is written as the run goes: a cycle is final once 16 later cycles
have been sent (no feedback can be matched to it any more), and final rows
go, 1024 at a time, to a temporary file beside RUN.csv; the achieved metrics
are accumulated from the same rows. So the host keeps a window of 16 cycles
and one chunk, whatever the length of the run. At the end RUN.json is
written and both files are renamed into place, complete or not: once
streaming began, an interrupted run keeps every cycle that was sent, with
"complete": false, "reason" and "error" in RUN.json. Nothing is renamed
when no cycle was sent.

run() below strings together the steps of the modules beside it
(upload/__init__.py lists them). They talk to a `bus` with send(cob_id,
data), recv(timeout_s) -> frame | None, recv_many(timeout_s), listen(ids),
dropped_frames(), start_heartbeat(), drain() and close() (link/port.py's HostBus); bus.CanBus is the real one (imported only
when the command runs).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..core.acceptance import EXIT_NOT_ACCEPTED, Acceptance, check_contour_bound, contour_bound
from ..core.errors import CocontourError, InputError
from ..files.outputs import check_distinct
from ..files.planio import meta_path
from ..link import cia402
from ..link import proto
from ..link.one_cpu import one_cpu
from ..link.port import Clock, HostBus, OpenBus
from .collector import Collector
from .plan_raws import read_raw_plan
from .record import AchievedMetrics, RunRows, feedback_accel_stride, plan_contour
from .setpoints import JOINTS, build_setpoints, build_standard_setpoints
from .configure import configure_all
from .options import DEFAULT_HOST_TIMEOUT_MS, DEFAULT_INTERFACE, DEFAULT_WINDOW
from .stream import WINDOW_MAX, Progress, stream_lockstep, stream_realtime
from .summary import print_summary, summary
from .watch import start_nodes, stop_nodes, wait_for_nodes


def _check_args(args: argparse.Namespace, cell_ids: tuple[int, int] | None = None) -> tuple[tuple[int, int], int]:
    """(node ids of robot A and B, lockstep window) of valid arguments; InputError otherwise.
    A node id not given as an option is the cell's (cell_ids; None: before the plan is
    read, the ids given are checked alone)."""
    for name in ("timeout", "boot_timeout", "node_timeout"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"--{name.replace('_', '-')} must be a number of seconds > 0, got {v!r}")
    pdo = getattr(args, "pdo", "protected")
    window = getattr(args, "window", None)
    if pdo == "standard":
        if window is not None and window != 1:
            raise InputError(
                f"--window {window} with --pdo standard: a standard TPDO does not say which SYNC it "
                "answers, so the host numbers each node's TPDOs in the order they come, which is safe "
                "only with one cycle in flight (a lost TPDO then stops the run instead of shifting "
                "every later position by a cycle); use --window 1 (the default with --pdo standard) "
                "or --pdo protected")
        window = 1
    elif window is None:
        window = DEFAULT_WINDOW
    if not 1 <= window <= WINDOW_MAX:
        raise InputError(f"--window {window}: a lockstep window is 1 to {WINDOW_MAX} cycles in flight "
                         "(a feedback names its cycle modulo 16); 1 is strict lockstep")
    host_timeout = getattr(args, "host_timeout_ms", DEFAULT_HOST_TIMEOUT_MS)
    if not 1 <= host_timeout <= 0xFFFF:
        raise InputError(f"--host-timeout-ms {host_timeout}: the consumer heartbeat time 0x1016:1 is "
                         "1 to 65535 ms (a node with 0 would never notice a dead host)")
    bitrate = getattr(args, "bitrate", None)
    if bitrate is not None and not 1 <= bitrate <= 8_000_000:
        raise InputError(f"--bitrate {bitrate}: a CAN bit rate is 1 .. 8000000 bit/s, "
                         "e.g. 1000000 for the 1 Mbit/s the protocol is designed for")
    given = (getattr(args, "node_a", None), getattr(args, "node_b", None))
    for opt, n in zip(("--node-a", "--node-b"), given):
        if n is not None and not proto.NODE_ID_MIN <= n < proto.HOST_NODE_ID:
            raise InputError(f"{opt} {n}: a node id is 1..126 (127 is the host's heartbeat id)")
    ids = cell_ids or (1, 2)
    nodes = (ids[0] if given[0] is None else given[0], ids[1] if given[1] is None else given[1])
    if cell_ids is not None and nodes[0] == nodes[1]:
        raise InputError(f"robot A and robot B would both be node {nodes[0]} (--node-a/--node-b, else the "
                         "cell's node_id): the two robots need different node ids")
    band = getattr(args, "servo_band", None)
    if band is not None and not (math.isfinite(band) and band > 0):
        raise InputError(f"--servo-band must be an angle in rad > 0, got {band!r} (default: one quantum, "
                         f"{proto.QUANTUM_RAD:g} rad)")
    check_contour_bound(getattr(args, "max_contour_error", None))
    for opt, path in (("-o", args.output), ("--log", args.log)):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise InputError(f"{opt} {path}: the folder {Path(path).parent} does not exist; create it first")
    check_distinct([("the plan", args.plan), ("the plan's metadata", meta_path(args.plan))],
                   [("-o", args.output), ("-o's metadata", meta_path(args.output)), ("--log", args.log)])
    return nodes, window


def run(args: argparse.Namespace, open_bus: OpenBus | None = None, clock: Clock | None = None) -> int:
    """`cocontour upload`: see the module docstring. Returns the exit status.

    open_bus(channel, log_path) opens the bus: by default link.bus.open_bus,
    the SocketCAN channel (python-can is imported only then). clock is the
    host's monotonic clock for every deadline of the run (time.monotonic by
    default). Tests pass a fake bus and its clock.
    """
    from ..files.planio import RunWriter

    _check_args(args)                              # the options alone, before the plan is read
    checked: list[tuple[tuple[int, int], int]] = []
    # the plan in blocks, kept as int32 raw positions (plan_raws.py); an out-of-range one is
    # refused after the file's own checks and the options that need its cell, as before
    plan = read_raw_plan(args.plan, JOINTS, check_cell=lambda cell: checked.append(_check_args(args, cell.node_ids)))
    nodes, window = checked[0]
    ts_s = float(plan.ts_s)
    pdo = getattr(args, "pdo", "protected")
    standard = pdo == "standard"
    codec = proto.codec()
    # --pdo standard: the frames are a view of the raws; protected: 16 more bytes a cycle
    setpoints = build_standard_setpoints(plan.raws) if standard else build_setpoints(codec, plan.raws, nodes)
    n_cycles = len(setpoints)
    col = Collector(n_cycles, nodes, codec, keep_all=False, standard=standard)
    contour = plan_contour(plan)
    metrics = AchievedMetrics(plan.cell, contour, feedback_accel_stride(ts_s))
    band = args.servo_band if getattr(args, "servo_band", None) is not None else proto.QUANTUM_RAD
    acceptance = Acceptance(plan.setpoints_rad, plan.cell.kp_1_s, plan.cell.kv_1_s, ts_s, band)
    contour_max = contour_bound(plan.cell, getattr(args, "max_contour_error", None))

    clock = clock or time.monotonic
    if open_bus is None:
        from ..link.bus import open_bus as open_can     # python-can only from here on

        open_bus = open_can
    interface = getattr(args, "interface", DEFAULT_INTERFACE)
    if interface == DEFAULT_INTERFACE and getattr(args, "bitrate", None) is not None:
        print(f"upload: --bitrate {args.bitrate} is not applied to a SocketCAN channel: its bit rate is "
              f"the interface's own (ip link set {args.channel} type can bitrate {args.bitrate})",
              file=sys.stderr)
    bus: HostBus = open_bus(args.channel, args.log, interface=interface, bitrate=getattr(args, "bitrate", None))
    failure: BaseException | None = None
    writer: RunWriter | None = None
    rows: RunRows | None = None
    late = 0
    enabled = False
    accepted = True
    try:
        try:
            bus.listen(proto.host_receive_ids(nodes))  # a flood on other ids never reaches the host
            bus.start_heartbeat()
            states = wait_for_nodes(bus, col, args.boot_timeout, args.channel, clock=clock)
            host_timeout = getattr(args, "host_timeout_ms", DEFAULT_HOST_TIMEOUT_MS)
            start_nodes(bus, col, states, args.boot_timeout, args.channel, clock=clock,
                        configure=lambda: configure_all(bus, nodes, pdo, ts_s, host_timeout,
                                                        on_other=col.on_frame, clock=clock,
                                                        gains=(plan.cell.kp_1_s, plan.cell.kv_1_s, ts_s)))
            cia402.enable_all(bus, nodes, on_other=col.on_frame, clock=clock)   # both axes of both nodes
            enabled = True
            writer = RunWriter(args.output, plan.cell)
            rows = RunRows(writer, plan.times, metrics, acceptance)
            col.sink = rows
            progress = Progress(n_cycles, clock=clock)
            with one_cpu():     # the stream's frames through one CPU's queue: in order on vcan
                if args.realtime:
                    late = stream_realtime(bus, col, setpoints, ts_s, args.timeout, clock=clock,
                                           progress=progress, node_timeout_s=args.node_timeout,
                                           channel=args.channel)
                else:
                    stream_lockstep(bus, col, setpoints, args.timeout, args.channel, clock=clock,
                                    progress=progress, node_timeout_s=args.node_timeout, window=window)
        except (CocontourError, KeyboardInterrupt) as err:
            failure = err
        finally:
            col.streaming = False
            try:
                if enabled:                             # back to a safe state: no round trip, so
                    cia402.disable_all_now(bus, nodes)  # a dead node cannot delay the NMT stop
                stop_nodes(bus, col)
                bus.drain()                             # log the last frames too
            except CocontourError:
                pass                                    # the original failure matters more
            finally:
                bus.close()

        if writer is not None and rows is not None and col.sent > 0:   # rows is set with writer
            col.finish()
            rows.flush()
            n = col.sent
            m = metrics.result()
            s = summary(col, ts_s, args.realtime, late, m, window=window, dropped=bus.dropped_frames())
            complete = failure is None and n == col.n_cycles
            if failure is None:
                reason = None
            elif isinstance(failure, KeyboardInterrupt):
                reason = "interrupted"
            else:
                reason = getattr(failure, "reason", "error")
            verdict = acceptance.verdict(m, plan.cell.accel_limits, contour_max, quantum_rad=proto.QUANTUM_RAD,
                                         incomplete=None if complete else (reason or "not every cycle was sent"),
                                         has_contour=contour is not None)
            accepted = verdict["accepted"]
            meta = {
                "format": "cocontour-run/1",
                "source": "upload",
                "plan": str(args.plan),
                "complete": complete,
                "accepted": accepted,
                "reason": reason,
                "cycles": n,
                "channel": args.channel,
                "interface": interface,
                "pdo": pdo,
                "nodes": {"A": nodes[0], "B": nodes[1]},
                "error": None if failure is None else (str(failure) or type(failure).__name__),
                "metrics": m,
                "acceptance": {"reasons": verdict["reasons"], **verdict["checks"]},
                "summary": {k: v for k, v in s.items() if k != "metrics"},
            }
            writer.commit(meta)
            print_summary(s, col, ts_s, verdict=verdict)
            print(f"  wrote {args.output} and {meta_path(args.output)}"
                  + ("" if complete else f" (incomplete run: {reason})")
                  + (f"; CAN log {args.log}" if args.log else ""))
    finally:
        if writer is not None:
            writer.abort()                              # no-op once committed
    if failure is not None:
        raise failure
    return 0 if accepted else EXIT_NOT_ACCEPTED
