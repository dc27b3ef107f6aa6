"""`cocontour upload`: stream a plan to the two nodes over CAN and record the run.

    cocontour upload PLAN.csv --channel vcan0 -o RUN.csv [--log RUN.log]
                     [--realtime] [--timeout S] [--node-a 1] [--node-b 2]

Sequence (proto/README.md):
  1. read the plan and quantise every joint position to 5e-7 rad (a plan
     outside -4.194304 .. +4.1943035 rad is refused before the bus is opened);
  2. open the channel, start the host heartbeat (0x77F every 100 ms);
  3. wait until both nodes have sent a heartbeat (any NMT state; a node that
     is already operational is put into pre-operational first, so that its
     SYNC counter check starts afresh), then NMT start both;
  4. for every cycle k = 0 .. N-1: setpoint of node A, setpoint of node B
     (counter c_k = (k mod 240) + 1, CRC), then SYNC c_k;
       lockstep (default): the next cycle goes out only when the feedback of
         both nodes for cycle k (cycle nibble c_k mod 16) has come, or the
         run stops with a BusError after --timeout seconds;
       --realtime: a SYNC every Ts on the wall clock (absolute deadlines
         t0 + k Ts, so the period does not drift); feedback is collected as
         it comes and matched to the latest cycle with its nibble;
  5. NMT stop both, stop the heartbeat, close the bus: also after an error
     or Ctrl-C. RUN.csv/RUN.json are written in every case once streaming
     began (complete=false when it did not reach the last cycle).

The logic below talks to a `bus` object with send(cob_id, data),
recv(timeout_s) -> Received | None, start_heartbeat(), drain() and close();
bus.CanBus is the real one (imported only when the command runs).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from . import proto
from .errors import BusError, CocontourError, InputError

JOINTS = ("alpha_A", "beta_A", "alpha_B", "beta_B")
ROBOTS = ("A", "B")

DEFAULT_TIMEOUT_S = 1.0
DEFAULT_BOOT_TIMEOUT_S = 5.0
CYCLE_FRAME_BITS = (proto.frame_bits(1) + 2 * proto.frame_bits(8) + 2 * proto.frame_bits(7))
CYCLE_FRAMES = 5            # SYNC, 2 setpoints, 2 feedbacks
POLL_BATCH = 16             # realtime: frames read without blocking after each SYNC
PROGRESS_EVERY_S = 2.0


class FrameLike(Protocol):
    cob_id: int
    data: bytes


class BusLike(Protocol):
    def send(self, cob_id: int, data: bytes) -> None: ...
    def recv(self, timeout_s: float) -> FrameLike | None: ...


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `cocontour upload`."""
    parser.add_argument("plan", type=Path, metavar="PLAN.csv", help="the plan to stream (PLAN.json beside it)")
    parser.add_argument("--channel", default="vcan0", help="SocketCAN interface (default: vcan0)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="RUN.csv",
                        help="run file to write (RUN.json beside it)")
    parser.add_argument("--log", type=Path, metavar="RUN.log",
                        help="write every frame of the run here in candump -L format (cantools decode reads it)")
    parser.add_argument("--realtime", action="store_true",
                        help="send a SYNC every Ts on the wall clock instead of waiting for the feedback")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                        help="lockstep: seconds to wait for a cycle's feedback; realtime: for the "
                             "last feedback after the last SYNC (default: 1)")
    parser.add_argument("--boot-timeout", type=float, default=DEFAULT_BOOT_TIMEOUT_S, metavar="S",
                        help="seconds to wait for both nodes' heartbeats before starting (default: 5)")
    parser.add_argument("--node-a", type=int, default=1, metavar="ID", help="node id of robot A (default: 1)")
    parser.add_argument("--node-b", type=int, default=2, metavar="ID", help="node id of robot B (default: 2)")


# --- what a run collects ----------------------------------------------------------

@dataclass
class Collector:
    """Every frame the host reads during a run, sorted by kind and by cycle.

    sent is the number of cycles whose SYNC has gone out; a feedback frame is
    matched to the latest sent cycle whose SYNC counter has its nibble.
    """

    n_cycles: int
    nodes: tuple[int, int]
    codec: proto.Codec
    sent: int = 0
    streaming: bool = False
    qs: np.ndarray = field(init=False)               # (N, 4) achieved joints, rad, NaN = not received
    statuses: np.ndarray = field(init=False)         # (N, 2) status nibble, -1 = not received
    received: list[int] = field(init=False)          # feedback cycles received per node
    flag_counts: np.ndarray = field(init=False)      # (2, 4) feedbacks with MISSED/REJECTED/LIMIT/FAULT
    duplicates: list[int] = field(init=False)        # feedback for a cycle that already had one
    strays: int = 0                                  # feedback before any SYNC
    malformed: int = 0                               # protocol COB-ID with the wrong length
    heartbeats: dict[int, int] = field(default_factory=dict)   # node -> last NMT state
    boot_ups: set[int] = field(default_factory=set)  # nodes whose boot-up heartbeat came since the last reset
    state_changes: list[tuple[int, int, int]] = field(default_factory=list)  # (cycles sent, node, state)
    status_frames: dict[int, proto.Status] = field(default_factory=dict)   # node -> last TPDO2
    emcys: list[tuple[int, proto.Emcy]] = field(default_factory=list)     # (cycles sent, frame)
    other_bits: int = 0           # TPDO2, EMCY and heartbeat bits seen while streaming
    other_frames: int = 0

    def __post_init__(self) -> None:
        self.qs = np.full((self.n_cycles, 4), np.nan)
        self.statuses = np.full((self.n_cycles, 2), -1, dtype=np.int64)
        self.received = [0, 0]
        self.flag_counts = np.zeros((2, 4), dtype=np.int64)
        self.duplicates = [0, 0]
        self._slot = {self.nodes[0]: 0, self.nodes[1]: 1}

    def has_cycle(self, k: int, slot: int) -> bool:
        return bool(self.statuses[k, slot] >= 0)

    def cycle_done(self, k: int) -> bool:
        return bool(np.all(self.statuses[k] >= 0))

    def on_frame(self, cob_id: int, data: bytes) -> None:
        """Sort one received frame (the host's own echoes are ignored)."""
        found = self.codec.classify(cob_id)
        if found is None:
            return
        kind, node = found
        if kind in (proto.Setpoint, proto.Sync, proto.Nmt):
            return                                   # our own frames, seen again
        if kind is not proto.HostHeartbeat and node not in self._slot:
            return                                   # some other node
        try:
            frame = self.codec.decode(cob_id, data)
        except InputError:
            self.malformed += 1
            return
        if isinstance(frame, proto.Feedback):
            self._feedback(frame)
            return
        if self.streaming:
            self.other_frames += 1
            self.other_bits += proto.frame_bits(len(data))
        if isinstance(frame, proto.Heartbeat):
            if self.streaming and self.heartbeats.get(frame.node) != frame.state:
                self.state_changes.append((self.sent, frame.node, frame.state))
            self.heartbeats[frame.node] = frame.state
            if frame.state == proto.NmtState.BOOT_UP:
                self.boot_ups.add(frame.node)
        elif isinstance(frame, proto.Status):
            self.status_frames[frame.node] = frame
        elif isinstance(frame, proto.Emcy):
            self.emcys.append((self.sent, frame))

    def _feedback(self, fb: proto.Feedback) -> None:
        slot = self._slot[fb.node]
        if self.sent == 0:
            self.strays += 1
            return
        # Cycle k carries nibble (k + 1) mod 16: the latest sent k with fb.cycle.
        last = self.sent - 1
        k = last - (last + 1 - fb.cycle) % proto.CYCLE_MODULUS
        if k < 0:
            self.strays += 1
            return
        if self.has_cycle(k, slot):
            self.duplicates[slot] += 1
            return
        self.qs[k, 2 * slot] = fb.joint1_rad
        self.qs[k, 2 * slot + 1] = fb.joint2_rad
        self.statuses[k, slot] = fb.status
        self.received[slot] += 1
        for bit in range(4):
            if fb.status >> bit & 1:
                self.flag_counts[slot, bit] += 1

    def lost(self) -> int:
        """Cycles sent for which at least one node's feedback never came."""
        return int(np.sum(np.any(self.statuses[: self.sent] < 0, axis=1)))


# --- the steps of a run -------------------------------------------------------------

def node_label(node: int, slot: int) -> str:
    return f"node {node} (robot {ROBOTS[slot]})"


def build_setpoints(codec: proto.Codec, raws: np.ndarray, nodes: tuple[int, int]) -> list[tuple[bytes, bytes]]:
    """Data bytes of both setpoints of every cycle, from raw positions (N, 4)."""
    out = []
    for k, row in enumerate(raws.tolist()):
        c = proto.sync_counter(k)
        _, a = codec.encode(proto.Setpoint(nodes[0], row[0], row[1], c))
        _, b = codec.encode(proto.Setpoint(nodes[1], row[2], row[3], c))
        out.append((a, b))
    return out


def wait_for_nodes(bus: BusLike, col: Collector, timeout_s: float, channel: str,
                   clock: Callable[[], float] | None = None) -> dict[int, int]:
    """Read frames until both nodes have sent a heartbeat; {node: NMT state}."""
    clock = clock or time.monotonic
    deadline = clock() + timeout_s
    while not all(n in col.heartbeats for n in col.nodes):
        remaining = deadline - clock()
        if remaining <= 0:
            missing = [node_label(n, i) for i, n in enumerate(col.nodes) if n not in col.heartbeats]
            ids = ", ".join(f"0x{proto.heartbeat_cob_id(n):03X}" for n in col.nodes if n not in col.heartbeats)
            raise BusError(
                f"{' and '.join(missing)} sent no heartbeat ({ids}) on {channel} within {timeout_s:g} s: "
                f"start its firmware on {channel} with the matching --node-id, or raise --boot-timeout")
        rx = bus.recv(remaining)
        if rx is not None:
            col.on_frame(rx.cob_id, rx.data)
    return {n: col.heartbeats[n] for n in col.nodes}


def start_nodes(bus: BusLike, col: Collector, states: dict[int, int], timeout_s: float = 5.0,
                channel: str = "vcan0", clock: Callable[[], float] | None = None) -> None:
    """NMT reset both nodes, wait for their boot-up, then NMT start them.

    The reset re-seats each servo at rest at the first setpoint of this plan
    (a node keeps its servo state across stop and start) and restarts its
    setpoint counter check.
    """
    clock = clock or time.monotonic
    col.boot_ups.clear()
    for node in col.nodes:
        bus.send(*col.codec.encode(proto.Nmt(proto.NmtCommand.RESET_NODE, node)))
    deadline = clock() + timeout_s
    while not all(n in col.boot_ups for n in col.nodes):
        remaining = deadline - clock()
        if remaining <= 0:
            missing = [node_label(n, i) for i, n in enumerate(col.nodes) if n not in col.boot_ups]
            raise BusError(
                f"{' and '.join(missing)} sent no boot-up heartbeat on {channel} within {timeout_s:g} s "
                "of an NMT reset node: is its firmware still running?")
        rx = bus.recv(remaining)
        if rx is not None:
            col.on_frame(rx.cob_id, rx.data)
    for node in col.nodes:
        bus.send(*col.codec.encode(proto.Nmt(proto.NmtCommand.START, node)))


def stop_nodes(bus: BusLike, col: Collector) -> None:
    for node in col.nodes:
        bus.send(*col.codec.encode(proto.Nmt(proto.NmtCommand.STOP, node)))


class Progress:
    """A line on stderr every ~10 % of the cycles or every 2 s."""

    def __init__(self, n: int, label: str = "upload", stream=None,
                 clock: Callable[[], float] | None = None) -> None:
        self.n, self.label, self.stream = n, label, stream
        self.clock = clock or time.monotonic
        self.t0 = self.last_t = self.clock()
        self.step = max(1, math.ceil(n / 10))
        self.next_k = self.step

    def __call__(self, sent: int, col: Collector) -> None:
        now = self.clock()
        if sent >= self.next_k or now - self.last_t >= PROGRESS_EVERY_S or sent == self.n:
            while self.next_k <= sent:
                self.next_k += self.step
            self.last_t = now
            print(f"{self.label}: cycle {sent}/{self.n} ({100 * sent / self.n:.0f} %), "
                  f"{now - self.t0:.1f} s, lost {col.lost()}", file=self.stream or sys.stderr, flush=True)


def stream_lockstep(bus: BusLike, col: Collector, setpoints: list[tuple[bytes, bytes]],
                    timeout_s: float, channel: str,
                    clock: Callable[[], float] | None = None,
                    progress: Callable[[int, Collector], None] | None = None) -> None:
    """Send cycle k+1 only when both feedbacks of cycle k are in; BusError on a timeout."""
    clock = clock or time.monotonic
    ids = (proto.setpoint_cob_id(col.nodes[0]), proto.setpoint_cob_id(col.nodes[1]))
    syncs = [col.codec.encode(proto.Sync(c))[1] for c in range(1, proto.SYNC_COUNTER_MAX + 1)]
    col.streaming = True
    for k, (a, b) in enumerate(setpoints):
        c = proto.sync_counter(k)
        bus.send(ids[0], a)
        bus.send(ids[1], b)
        bus.send(proto.SYNC_COB_ID, syncs[c - 1])
        col.sent = k + 1
        deadline = clock() + timeout_s
        while not col.cycle_done(k):
            remaining = deadline - clock()
            if remaining <= 0:
                late = [node_label(n, i) for i, n in enumerate(col.nodes) if not col.has_cycle(k, i)]
                raise BusError(
                    f"no feedback from {' and '.join(late)} for cycle {k} (SYNC counter {c}, "
                    f"cycle nibble {proto.feedback_cycle(c)}) within {timeout_s:g} s on {channel}: "
                    "the run stopped there. Check the node is alive (candump the channel for "
                    "its heartbeat) or raise --timeout")
            rx = bus.recv(remaining)
            if rx is not None:
                col.on_frame(rx.cob_id, rx.data)
        if progress is not None:
            progress(k + 1, col)


def stream_realtime(bus: BusLike, col: Collector, setpoints: list[tuple[bytes, bytes]],
                    ts_s: float, tail_timeout_s: float,
                    clock: Callable[[], float] | None = None,
                    progress: Callable[[int, Collector], None] | None = None) -> int:
    """A SYNC every ts_s at absolute deadlines; returns how many SYNCs went out > Ts late."""
    clock = clock or time.monotonic
    ids = (proto.setpoint_cob_id(col.nodes[0]), proto.setpoint_cob_id(col.nodes[1]))
    syncs = [col.codec.encode(proto.Sync(c))[1] for c in range(1, proto.SYNC_COUNTER_MAX + 1)]
    col.streaming = True
    late = 0
    t0 = clock()
    for k, (a, b) in enumerate(setpoints):
        deadline = t0 + k * ts_s
        while (remaining := deadline - clock()) > 0:
            rx = bus.recv(remaining)
            if rx is not None:
                col.on_frame(rx.cob_id, rx.data)
        if clock() - deadline > ts_s:
            late += 1
        c = proto.sync_counter(k)
        bus.send(ids[0], a)
        bus.send(ids[1], b)
        bus.send(proto.SYNC_COB_ID, syncs[c - 1])
        col.sent = k + 1
        for _ in range(POLL_BATCH):                # keep up even when behind time
            rx = bus.recv(0.0)
            if rx is None:
                break
            col.on_frame(rx.cob_id, rx.data)
        if progress is not None:
            progress(k + 1, col)
    deadline = clock() + tail_timeout_s
    while col.sent and not col.cycle_done(col.sent - 1) and (remaining := deadline - clock()) > 0:
        rx = bus.recv(remaining)
        if rx is not None:
            col.on_frame(rx.cob_id, rx.data)
    return late


# --- summary and output ------------------------------------------------------------

def bus_load(col: Collector, ts_s: float) -> tuple[float, float]:
    """(frames per cycle, bus load 0..1 at 1 Mbit/s) of the cycles sent.

    The 5 frames of every cycle (worst-case stuffing, 55 + 10 n bits) plus the
    TPDO2, EMCY and heartbeat frames seen while streaming, over cycles x Ts.
    """
    if col.sent == 0:
        return 0.0, 0.0
    frames = (CYCLE_FRAMES * col.sent + col.other_frames) / col.sent
    bits = CYCLE_FRAME_BITS * col.sent + col.other_bits
    return frames, bits / (col.sent * ts_s * proto.BITRATE_BIT_S)


HEARTBEAT_PERIOD_S = 0.1    # the nodes' and the host's heartbeat period
STATUS_EVERY = 100          # a TPDO2 after every 100th SYNC


def nominal_bus_load(ts_s: float) -> tuple[float, float]:
    """(frames per cycle, bus load 0..1 at 1 Mbit/s) of the protocol's cycle at Ts.

    The 5 frames of every cycle, both TPDO2s every 100th cycle and three
    heartbeats every 100 ms, worst-case stuffing: the design figure, which a
    lockstep run slower than real time cannot measure (its heartbeats follow
    the wall clock, its cycles do not).
    """
    hb_per_cycle = 3 * ts_s / HEARTBEAT_PERIOD_S
    frames = CYCLE_FRAMES + 2 / STATUS_EVERY + hb_per_cycle
    bits = CYCLE_FRAME_BITS + 2 * proto.frame_bits(8) / STATUS_EVERY + hb_per_cycle * proto.frame_bits(1)
    return frames, bits / (ts_s * proto.BITRATE_BIT_S)


def summary(col: Collector, ts_s: float, realtime: bool, late_syncs: int,
            metrics: dict[str, Any] | None) -> dict[str, Any]:
    """The run's figures, as stored in RUN.json and printed."""
    frames, load = bus_load(col, ts_s)
    nominal_frames, nominal_load = nominal_bus_load(ts_s)
    names = [b.name for b in proto.StatusBit]
    return {
        "mode": "realtime" if realtime else "lockstep",
        "cycles_planned": col.n_cycles,
        "cycles_sent": col.sent,
        "cycles_received": {f"node_{n}": col.received[i] for i, n in enumerate(col.nodes)},
        "cycles_lost": col.lost(),
        "status_flags": {f"node_{n}": dict(zip(names, map(int, col.flag_counts[i])))
                         for i, n in enumerate(col.nodes)},
        "duplicate_feedback": {f"node_{n}": col.duplicates[i] for i, n in enumerate(col.nodes)},
        "stray_feedback": col.strays,
        "malformed_frames": col.malformed,
        "late_syncs": late_syncs,
        "frames_per_cycle": frames,
        "bus_load_1mbit": load,
        "frames_per_cycle_nominal": nominal_frames,
        "bus_load_1mbit_nominal": nominal_load,
        "last_status": {f"node_{n}": vars(s) for n, s in col.status_frames.items()},
        "nmt_states_seen": [{"node": n, "state": st, "after_cycles": k} for k, n, st in col.state_changes],
        "emcy": [{"node": e.node, "code": e.code, "register": e.register, "joint": e.joint,
                  "sync_counter": e.sync_counter, "after_cycles": k} for k, e in col.emcys],
        "metrics": metrics,
    }


def print_summary(s: dict[str, Any], col: Collector, ts_s: float, out=None) -> None:
    def p(text: str) -> None:
        print(text, file=out or sys.stdout)

    p(f"upload ({s['mode']}): {s['cycles_sent']}/{s['cycles_planned']} cycles sent at Ts = {ts_s * 1e3:g} ms")
    p("  cycles received: " + ", ".join(
        f"{node_label(n, i)} {col.received[i]}" for i, n in enumerate(col.nodes)))
    p(f"  cycles lost: {s['cycles_lost']}")
    for i, n in enumerate(col.nodes):
        flags = s["status_flags"][f"node_{n}"]
        p(f"  status flags, {node_label(n, i)}: " + ", ".join(f"{k} {v}" for k, v in flags.items()))
    extra = [f"{k.replace('_', ' ')} {v}" for k, v in
             (("stray_feedback", s["stray_feedback"]), ("malformed_frames", s["malformed_frames"]),
              ("late_syncs", s["late_syncs"])) if v]
    dups = sum(s["duplicate_feedback"].values())
    if dups:
        extra.append(f"duplicate feedback {dups}")
    if extra:
        p("  anomalies: " + ", ".join(extra))
    for e in s["emcy"]:
        p(f"  EMCY from node {e['node']}: code 0x{e['code']:04X}, register 0x{e['register']:02X}, "
          f"joint {e['joint']}, SYNC counter {e['sync_counter']} (after {e['after_cycles']} cycles)")
    for e in s["nmt_states_seen"]:
        try:
            state = proto.NmtState(e["state"]).name.lower().replace("_", "-")
        except ValueError:
            state = f"0x{e['state']:02X}"
        if e["state"] != proto.NmtState.OPERATIONAL or e["after_cycles"] > 1:
            p(f"  node {e['node']} reported NMT state {state} after {e['after_cycles']} cycles")
    for key, st in s["last_status"].items():
        p(f"  last TPDO2 of {key.replace('_', ' ')}: NMT state 0x{st['nmt_state']:02X}, flags 0x{st['flags']:02X}, "
          f"rejected {st['rejected']}, missed {st['missed']}, last EMCY 0x{st['last_emcy']:04X}")
    p(f"  bus load at 1 Mbit/s (worst-case stuffing): {s['frames_per_cycle_nominal']:.2f} frames per cycle "
      f"= {100 * s['bus_load_1mbit_nominal']:.1f} % at Ts = {ts_s * 1e3:g} ms by design; measured in this run "
      f"{s['frames_per_cycle']:.3f} frames per cycle = {100 * s['bus_load_1mbit']:.1f} % "
      f"({'real time' if s['mode'] == 'realtime' else 'lockstep: heartbeats follow the wall clock'})")
    m = s["metrics"]
    if m:
        p(f"  contour error of the achieved run: max {m['contour_error_max_m'] * 1e6:.4g} um, "
          f"rms {m['contour_error_rms_m'] * 1e6:.4g} um")
    else:
        p("  contour error: not available (too few cycles received, or no contour in the plan)")


def achieved_metrics(plan: Any, qs: np.ndarray) -> dict[str, Any] | None:
    """metrics.motion_metrics of the achieved joints, or None if it cannot be computed."""
    if np.sum(np.all(np.isfinite(qs), axis=1)) < 3 or "contour" not in plan.meta:
        return None
    try:
        from . import contour as contours
        from .metrics import motion_metrics
        return motion_metrics(plan.cell, contours.from_spec(plan.meta["contour"]), qs, at_rest=False)
    except (CocontourError, KeyError, ValueError, TypeError):
        return None


def _check_args(args: argparse.Namespace) -> tuple[int, int]:
    for name in ("timeout", "boot_timeout"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"--{name.replace('_', '-')} must be a number of seconds > 0, got {v!r}")
    nodes = (args.node_a, args.node_b)
    for opt, n in zip(("--node-a", "--node-b"), nodes):
        if not proto.NODE_ID_MIN <= n < proto.HOST_NODE_ID:
            raise InputError(f"{opt} {n}: a node id is 1..126 (127 is the host's heartbeat id)")
    if nodes[0] == nodes[1]:
        raise InputError(f"--node-a and --node-b are both {nodes[0]}: the two robots need different node ids")
    for opt, path in (("-o", args.output), ("--log", args.log)):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise InputError(f"{opt} {path}: the folder {Path(path).parent} does not exist; create it first")
    return nodes


def run(args: argparse.Namespace) -> int:
    """`cocontour upload`: see the module docstring. Returns the exit status."""
    from .planio import meta_path, read_plan, write_run

    nodes = _check_args(args)
    plan = read_plan(args.plan)
    qs = np.asarray(plan.qs, dtype=float)
    ts_s = float(plan.ts_s)
    raws = proto.quantise_array(qs, JOINTS)       # refuses an out-of-range plan now
    codec = proto.codec()
    setpoints = build_setpoints(codec, raws, nodes)
    col = Collector(len(setpoints), nodes, codec)

    from .bus import CanBus                       # python-can only from here on

    bus = CanBus(args.channel, log_path=args.log)
    failure: BaseException | None = None
    late = 0
    try:
        bus.start_heartbeat()
        states = wait_for_nodes(bus, col, args.boot_timeout, args.channel)
        start_nodes(bus, col, states, args.boot_timeout, args.channel)
        progress = Progress(len(setpoints))
        if args.realtime:
            late = stream_realtime(bus, col, setpoints, ts_s, args.timeout, progress=progress)
        else:
            stream_lockstep(bus, col, setpoints, args.timeout, args.channel, progress=progress)
    except (CocontourError, KeyboardInterrupt) as err:
        failure = err
    finally:
        col.streaming = False
        try:
            stop_nodes(bus, col)
            bus.drain()                             # log the last frames too
        except CocontourError:
            pass                                    # the original failure matters more
        finally:
            bus.close()

    if col.sent > 0:
        n = col.sent
        metrics = achieved_metrics(plan, col.qs[:n])
        s = summary(col, ts_s, args.realtime, late, metrics)
        complete = failure is None and n == col.n_cycles
        meta = {
            "format": "cocontour-run/1",
            "source": "upload",
            "plan": str(args.plan),
            "complete": complete,
            "cycles": n,
            "channel": args.channel,
            "nodes": {"A": nodes[0], "B": nodes[1]},
            "error": None if failure is None else (str(failure) or type(failure).__name__),
            "metrics": metrics,
            "summary": {k: v for k, v in s.items() if k != "metrics"},
        }
        write_run(args.output, np.asarray(plan.ts)[:n], np.arange(n), col.qs[:n], plan.cell,
                  col.statuses[:n], meta)
        print_summary(s, col, ts_s)
        print(f"  wrote {args.output} and {meta_path(args.output)}{'' if complete else ' (incomplete run)'}"
              + (f"; CAN log {args.log}" if args.log else ""))
    if failure is not None:
        raise failure
    return 0
