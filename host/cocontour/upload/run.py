"""`cocontour upload`: stream a plan to the two nodes over CAN and record the run.

    cocontour upload PLAN.csv --channel vcan0 -o RUN.csv [--log RUN.log]
                     [--realtime] [--timeout S] [--node-timeout S] [--node-a 1] [--node-b 2]

Sequence (proto/README.md):
  1. read the plan and quantise every joint position to 5e-7 rad (a plan
     outside -4.194304 .. +4.1943035 rad is refused before the bus is opened);
     both nodes' setpoint bytes are packed once, 16 bytes a cycle;
  2. open the channel (a missing or down interface is refused with the
     commands that fix it), start the host heartbeat (0x77F every 100 ms);
  3. wait until both nodes have sent a heartbeat (any NMT state), NMT reset
     them, wait for their boot-up, then NMT start both, and bring both CiA 402
     axes of each node to "operation enabled" by SDO (controlwords 0x06,
     0x07, 0x0F, each checked on the statusword; cia402.py);
  4. for every cycle k = 0 .. N-1: setpoint of node A, setpoint of node B
     (counter c_k = (k mod 240) + 1, CRC), then SYNC c_k;
       lockstep (default): the next cycle goes out only when the feedback of
         both nodes for cycle k (cycle nibble c_k mod 16) has come;
       --realtime: a SYNC every Ts on the wall clock (absolute deadlines
         t0 + k Ts, so the period does not drift); feedback is collected as
         it comes and matched to the latest cycle with its nibble;
     the run stops (BusError naming the node) when
       - a node is lost: nothing of it (heartbeat, feedback, status, EMCY)
         was read for --node-timeout seconds (default 0.2 s, two of the
         nodes' 100 ms heartbeat periods) while the receive queue was empty
         and, in lockstep, its feedback of the current cycle is missing;
       - lockstep: a node that is still alive (its heartbeat comes) sent no
         feedback for the current cycle within --timeout seconds;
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

The logic below talks to a `bus` object with send(cob_id, data),
recv(timeout_s) -> Received | None, start_heartbeat(), drain() and close();
bus.CanBus is the real one (imported only when the command runs).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..link import cia402
from ..link import proto
from ..link.port import BusLike, FrameLike
from ..core.errors import BusError, CocontourError, InputError
from .options import DEFAULT_NODE_TIMEOUT_S

JOINTS = ("alpha_A", "beta_A", "alpha_B", "beta_B")
ROBOTS = ("A", "B")

CYCLE_FRAME_BITS = (proto.frame_bits(1) + 2 * proto.frame_bits(8) + 2 * proto.frame_bits(7))
CYCLE_FRAMES = 5            # SYNC, 2 setpoints, 2 feedbacks
POLL_BATCH = 16             # realtime: frames read without blocking after each SYNC
PROGRESS_EVERY_S = 2.0
WINDOW = proto.CYCLE_MODULUS   # a feedback can only be matched to one of the last 16 cycles sent
ROW_CHUNK = 1024            # final rows buffered before they go to RUN.csv's temporary file
CYCLE_LIST_MAX = 1000       # cycles listed per node and flag in RUN.json (the count stays exact)

EMCY_MEANING = {
    0x8130: "host heartbeat lost (EMCY 0x8130)",
    0x8250: "setpoint timeout, quick stop (EMCY 0x8250)",
    0xFF01: "setpoint beyond the acceleration limit (EMCY 0xFF01)",
    0xFF02: "setpoint beyond the velocity limit (EMCY 0xFF02)",
}


# --- why a run stopped --------------------------------------------------------------

class RunStopped(BusError):
    """The run stopped before its last cycle because of a node; `reason` is stored in RUN.json."""

    reason = "bus_error"

    def __init__(self, message: str, node: int | None = None, cycle: int | None = None) -> None:
        super().__init__(message)
        self.node = node
        self.cycle = cycle


class NodeLost(RunStopped):
    """Nothing of a node was read for the node timeout: its process died or it left the bus."""

    reason = "node_lost"


class FeedbackTimeout(RunStopped):
    """A node that is alive sent no feedback for a cycle within --timeout (lockstep)."""

    reason = "feedback_timeout"


class NodeFault(RunStopped):
    """A node reported FAULT: it is in quick stop and no longer follows setpoints."""

    reason = "node_fault"


class NodeReset(RunStopped):
    """A node sent a boot-up message in the middle of the run."""

    reason = "node_reset"


# --- what a run collects ----------------------------------------------------------

RowSink = Callable[[int, np.ndarray, np.ndarray], None]


class Collector:
    """Every frame the host reads during a run, sorted by kind and by cycle.

    sent is the number of cycles whose SYNC has gone out; a feedback frame is
    matched to the latest sent cycle whose SYNC counter has its nibble, so it
    can only land on one of the last WINDOW (16) cycles sent. The stream
    calls begin_cycle(k) before it sends cycle k: cycle k - 16 is then final
    and goes to sink(k, joints (4,), statuses (2,)), in cycle order; finish()
    makes the rest final.

    keep_all=True (the default) keeps every cycle in qs (N, 4) and statuses
    (N, 2) as well, for tests and small runs; keep_all=False keeps only the
    window (what `cocontour upload` uses: memory does not grow with N).
    """

    def __init__(self, n_cycles: int, nodes: tuple[int, int], codec: proto.Codec,
                 sink: RowSink | None = None, keep_all: bool = True) -> None:
        self.n_cycles = n_cycles
        self.nodes = nodes
        self.codec = codec
        self.sink = sink
        self.keep_all = keep_all
        self.sent = 0
        self.streaming = False
        size = n_cycles if keep_all else min(WINDOW, max(n_cycles, 1))
        self._q = np.full((size, 4), np.nan)                 # achieved joints, rad, NaN = not received
        self._st = np.full((size, 2), -1, dtype=np.int64)    # status nibble, -1 = not received
        self._have = [0] * size                              # bit slot set: that node's feedback came
        self._size = size
        self._final = 0                                      # cycles 0 .. _final-1 are final
        self._lost_final = 0
        self.received = [0, 0]                               # feedback cycles received per node
        self.flag_counts = np.zeros((2, 4), dtype=np.int64)  # feedbacks with MISSED/REJECTED/LIMIT/FAULT
        self.flagged: list[list[list[int]]] = [[[] for _ in range(4)] for _ in range(2)]  # first cycles per bit
        self.duplicates = [0, 0]                             # feedback for a cycle that already had one
        self.strays = 0                                      # feedback before any SYNC
        self.late = 0                                        # feedback for a cycle already final
        self.malformed = 0                                   # protocol COB-ID with the wrong length
        self.heartbeats: dict[int, int] = {}                 # node -> last NMT state
        self.boot_ups: set[int] = set()                      # nodes whose boot-up came since the last reset
        self.state_changes: list[tuple[int, int, int]] = []  # (cycles sent, node, state)
        self.status_frames: dict[int, proto.Status] = {}     # node -> last TPDO2
        self.emcys: list[tuple[int, proto.Emcy]] = []        # (cycles sent, frame)
        self.other_bits = 0           # TPDO2, EMCY and heartbeat bits seen while streaming
        self.other_frames = 0
        self._slot = {nodes[0]: 0, nodes[1]: 1}

    # the per-cycle record
    def _i(self, k: int) -> int:
        return k if self.keep_all else k % self._size

    @property
    def qs(self) -> np.ndarray:
        """(N, 4) achieved joints of every cycle (keep_all only)."""
        if not self.keep_all:
            raise AttributeError("this Collector keeps only a window of cycles (keep_all=False)")
        return self._q

    @property
    def statuses(self) -> np.ndarray:
        """(N, 2) status nibbles of every cycle, -1 where the feedback never came (keep_all only)."""
        if not self.keep_all:
            raise AttributeError("this Collector keeps only a window of cycles (keep_all=False)")
        return self._st

    def has_cycle(self, k: int, slot: int) -> bool:
        return bool(self._have[self._i(k)] >> slot & 1)

    def cycle_done(self, k: int) -> bool:
        return self._have[self._i(k)] == 3

    def begin_cycle(self, k: int) -> None:
        """Cycle k is about to be sent: cycle k - WINDOW becomes final, and its slot is cleared."""
        if k >= WINDOW:
            self._finalise_to(k - WINDOW + 1)
        if not self.keep_all:
            i = self._i(k)
            self._q[i] = np.nan
            self._st[i] = -1
            self._have[i] = 0

    def finish(self) -> None:
        """Make every cycle sent final (the run is over)."""
        self._finalise_to(self.sent)

    def _finalise_to(self, end: int) -> None:
        for k in range(self._final, end):
            i = self._i(k)
            if self._have[i] != 3:
                self._lost_final += 1
            if self._have[i]:
                for slot, status in enumerate(self._st[i].tolist()):
                    if status > 0:
                        for bit in range(4):
                            if status >> bit & 1 and len(self.flagged[slot][bit]) < CYCLE_LIST_MAX:
                                self.flagged[slot][bit].append(k)
            if self.sink is not None:
                self.sink(k, self._q[i], self._st[i])
        self._final = max(self._final, end)

    def on_frame(self, cob_id: int, data: bytes) -> Any:
        """Sort one received frame (the host's own echoes are ignored); return it decoded, or None."""
        found = self.codec.classify(cob_id)
        if found is None:
            return None
        kind, node = found
        if kind in (proto.Setpoint, proto.Sync, proto.Nmt):
            return None                              # our own frames, seen again
        if kind is not proto.HostHeartbeat and node not in self._slot:
            return None                              # some other node
        try:
            frame = self.codec.decode(cob_id, data)
        except InputError:
            self.malformed += 1
            return None
        if isinstance(frame, proto.Feedback):
            self._feedback(frame)
            return frame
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
        return frame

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
        if k < self._final:
            self.late += 1
            return
        i = self._i(k)
        if self._have[i] >> slot & 1:
            self.duplicates[slot] += 1
            return
        self._have[i] |= 1 << slot
        self._q[i, 2 * slot] = fb.joint1_rad
        self._q[i, 2 * slot + 1] = fb.joint2_rad
        self._st[i, slot] = fb.status
        self.received[slot] += 1
        for bit in range(4):
            if fb.status >> bit & 1:
                self.flag_counts[slot, bit] += 1

    def lost(self) -> int:
        """Cycles sent for which at least one node's feedback never came (so far)."""
        pending = sum(1 for k in range(self._final, self.sent) if not self.cycle_done(k))
        return self._lost_final + pending

    def last_emcy(self, node: int) -> proto.Emcy | None:
        for _, e in reversed(self.emcys):
            if e.node == node:
                return e
        return None


# --- watching the nodes -------------------------------------------------------------

class NodeWatch:
    """When each node was last heard of (any frame of it read), on the host's clock.

    A node is silent when nothing of it was read for timeout_s and at least
    MIN_HOST_BEATS of the host's own heartbeats (0x77F, sent by the kernel
    every 100 ms and read back like any frame) came since: the bus and this
    machine evidently ran meanwhile, so a host or guest that was not
    scheduled for a while does not take that for a dead node. The stream
    only asks after a recv() that returned nothing, i.e. with the receive
    queue empty, so a frame still queued is never taken for a silence.
    """

    MIN_HOST_BEATS = 2

    def __init__(self, nodes: tuple[int, int], timeout_s: float, clock: Callable[[], float]) -> None:
        self.timeout_s = timeout_s
        self.clock = clock
        now = clock()
        self.last = {n: now for n in nodes}
        self.beats = 0
        self.beats_at = {n: 0 for n in nodes}

    def saw(self, frame: Any) -> None:
        if isinstance(frame, proto.HostHeartbeat):
            self.beats += 1
            return
        node = getattr(frame, "node", None)
        if node in self.last:
            self.last[node] = self.clock()
            self.beats_at[node] = self.beats

    def silent(self, nodes: list[int] | None = None) -> list[int]:
        now = self.clock()
        return [n for n in (self.last if nodes is None else nodes)
                if now - self.last[n] >= self.timeout_s and self.beats - self.beats_at[n] >= self.MIN_HOST_BEATS]

    def wait_s(self, nodes: list[int]) -> float:
        """How long a recv() may block before these nodes must be checked again (inf: at the next frame)."""
        now = self.clock()
        best = math.inf                                # time is up: wait for host heartbeats
        for n in nodes:
            left = self.last[n] + self.timeout_s - now
            if left > 0:
                best = min(best, left)
            elif self.beats - self.beats_at[n] >= self.MIN_HOST_BEATS:
                return 0.0
        return best


def _check_frame(col: Collector, frame: Any, k: int, channel: str) -> None:
    """Stop the run on a node's FAULT feedback or a boot-up message while streaming."""
    if isinstance(frame, proto.Feedback) and frame.status & proto.StatusBit.FAULT:
        slot = col._slot[frame.node]
        e = col.last_emcy(frame.node)
        why = f": {EMCY_MEANING.get(e.code, f'EMCY 0x{e.code:04X}')}" if e is not None else ""
        hint = {
            0x8130: "it stopped hearing the host heartbeat 0x77F; check the bus (candump) and the host's load",
            0x8250: "setpoints did not arrive valid for --max-missed SYNCs in a row; check the bus for lost "
                    "or rejected frames (candump, the TPDO2 rejected count)",
        }.get(e.code if e is not None else -1, "see its EMCY and its stderr")
        raise NodeFault(
            f"{node_label(frame.node, slot)} reported FAULT (quick stop) after {col.sent} cycles sent on "
            f"{channel}{why}: it no longer follows setpoints, so the run stopped at cycle {k}; {hint}",
            frame.node, k)
    if isinstance(frame, proto.Heartbeat) and frame.state == proto.NmtState.BOOT_UP:
        slot = col._slot[frame.node]
        raise NodeReset(
            f"{node_label(frame.node, slot)} sent a boot-up message after {col.sent} cycles sent on "
            f"{channel}: it was reset or restarted mid-run, so the run stopped at cycle {k}; "
            "check its stderr and what else sends NMT on the bus", frame.node, k)


def _lost_error(col: Collector, watch: NodeWatch, nodes: list[int], k: int, channel: str) -> NodeLost:
    others = [node_label(n, i) for i, n in enumerate(col.nodes) if n not in nodes]
    names = " and ".join(node_label(n, col._slot[n]) for n in nodes)
    ids = ", ".join(f"0x{proto.heartbeat_cob_id(n):03X}" for n in nodes)
    return NodeLost(
        f"{names} lost: nothing of it (heartbeat {ids}, feedback) for {watch.timeout_s:g} s on {channel}, "
        f"after {col.sent} cycles sent; the run stopped at cycle {k}"
        + (f" and {' and '.join(others)} was stopped (NMT stop)" if others else "")
        + ". Its firmware process died or it left the bus: check the process and the bus "
          "(candump), or raise --node-timeout", nodes[0], k)


# --- the steps of a run -------------------------------------------------------------

def node_label(node: int, slot: int) -> str:
    return f"node {node} (robot {ROBOTS[slot]})"


class SetpointFrames(Sequence):
    """Both nodes' RPDO1 data bytes for every cycle, 16 bytes a cycle.

    frames[k] is (node A's 8 bytes, node B's 8 bytes) of cycle k: positions
    int24, counter c_k = (k mod 240) + 1, CRC-8 over the data id and bytes
    0..6. They are packed once with numpy in the DBC's layout (checked:
    bytes 0..2 and 3..5 little-endian signed, counter byte 6, CRC byte 7)
    and compared with cantools' encoding on a sample of cycles; if the DBC
    ever says otherwise, every frame is packed through cantools instead.
    """

    def __init__(self, codec: proto.Codec, raws: np.ndarray, nodes: tuple[int, int]) -> None:
        raws = np.asarray(raws, dtype=np.int64)
        n = len(raws)
        self.nodes = nodes
        self.data = np.zeros((n, 2, 8), dtype=np.uint8)
        counters = (np.arange(n) % proto.SYNC_COUNTER_MAX + 1).astype(np.uint8)
        for slot in (0, 1):
            for j in (0, 1):
                v = raws[:, 2 * slot + j] & 0xFFFFFF
                for b in range(3):
                    self.data[:, slot, 3 * j + b] = (v >> (8 * b)) & 0xFF
            self.data[:, slot, 6] = counters
            self.data[:, slot, 7] = proto.setpoint_crcs(proto.setpoint_cob_id(nodes[slot]), self.data[:, slot, :7])
        check = sorted({0, n - 1, *np.linspace(0, n - 1, num=min(n, 32)).astype(int).tolist()}) if n else []
        if any(self._encoded(codec, raws, k) != self[k] for k in check):
            for k in range(n):                    # the DBC changed its layout: trust cantools
                self[k] = self._encoded(codec, raws, k)

    def _encoded(self, codec: proto.Codec, raws: np.ndarray, k: int) -> tuple[bytes, bytes]:
        c = proto.sync_counter(k)
        row = raws[k].tolist()
        return (codec.encode(proto.Setpoint(self.nodes[0], row[0], row[1], c))[1],
                codec.encode(proto.Setpoint(self.nodes[1], row[2], row[3], c))[1])

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, k: int) -> tuple[bytes, bytes]:  # type: ignore[override]
        if not -len(self.data) <= k < len(self.data):
            raise IndexError(k)
        return self.data[k, 0].tobytes(), self.data[k, 1].tobytes()

    def __setitem__(self, k: int, frames: tuple[bytes, bytes]) -> None:
        for slot in (0, 1):
            if len(frames[slot]) != 8:
                raise ValueError("a setpoint has 8 data bytes")
            self.data[k, slot] = np.frombuffer(frames[slot], dtype=np.uint8)


def build_setpoints(codec: proto.Codec, raws: np.ndarray, nodes: tuple[int, int]) -> SetpointFrames:
    """Data bytes of both setpoints of every cycle, from raw positions (N, 4)."""
    return SetpointFrames(codec, raws, nodes)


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
    (a node keeps its servo state across stop and start), restarts its
    setpoint counter check and clears a FAULT (a node left in quick stop by a
    host that died).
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


def _syncs(codec: proto.Codec) -> list[bytes]:
    return [codec.encode(proto.Sync(c))[1] for c in range(1, proto.SYNC_COUNTER_MAX + 1)]


def stream_lockstep(bus: BusLike, col: Collector, setpoints: Sequence[tuple[bytes, bytes]],
                    timeout_s: float, channel: str,
                    clock: Callable[[], float] | None = None,
                    progress: Callable[[int, Collector], None] | None = None,
                    node_timeout_s: float | None = DEFAULT_NODE_TIMEOUT_S) -> None:
    """Send cycle k+1 only when both feedbacks of cycle k are in.

    RunStopped (a BusError) when a node is lost (node_timeout_s; None = do
    not watch), when a live node's feedback does not come within timeout_s,
    or on a FAULT or boot-up of a node.
    """
    clock = clock or time.monotonic
    ids = (proto.setpoint_cob_id(col.nodes[0]), proto.setpoint_cob_id(col.nodes[1]))
    syncs = _syncs(col.codec)
    col.streaming = True
    watch = NodeWatch(col.nodes, node_timeout_s, clock) if node_timeout_s else None
    for k in range(len(setpoints)):
        a, b = setpoints[k]
        c = proto.sync_counter(k)
        col.begin_cycle(k)
        bus.send(ids[0], a)
        bus.send(ids[1], b)
        bus.send(proto.SYNC_COB_ID, syncs[c - 1])
        col.sent = k + 1
        deadline = clock() + timeout_s
        while not col.cycle_done(k):
            now = clock()
            remaining = deadline - now
            if remaining <= 0:
                late = [node_label(n, i) for i, n in enumerate(col.nodes) if not col.has_cycle(k, i)]
                raise FeedbackTimeout(
                    f"no feedback from {' and '.join(late)} for cycle {k} (SYNC counter {c}, "
                    f"cycle nibble {proto.feedback_cycle(c)}) within {timeout_s:g} s on {channel}: "
                    "the run stopped there. Check the node is alive (candump the channel for "
                    "its heartbeat) or raise --timeout",
                    next(n for i, n in enumerate(col.nodes) if not col.has_cycle(k, i)), k)
            if watch is None:
                wait = remaining
            else:
                waiting = [n for i, n in enumerate(col.nodes) if not col.has_cycle(k, i)]
                wait = min(remaining, watch.wait_s(waiting))
            rx = bus.recv(wait)
            if rx is None:
                if watch is not None and (silent := watch.silent(waiting)):
                    raise _lost_error(col, watch, silent, k, channel)
                continue
            frame = col.on_frame(rx.cob_id, rx.data)
            if watch is not None:
                watch.saw(frame)
            _check_frame(col, frame, k, channel)
        if progress is not None:
            progress(k + 1, col)


def stream_realtime(bus: BusLike, col: Collector, setpoints: Sequence[tuple[bytes, bytes]],
                    ts_s: float, tail_timeout_s: float,
                    clock: Callable[[], float] | None = None,
                    progress: Callable[[int, Collector], None] | None = None,
                    node_timeout_s: float | None = DEFAULT_NODE_TIMEOUT_S,
                    channel: str = "vcan0") -> int:
    """A SYNC every ts_s at absolute deadlines; returns how many SYNCs went out > Ts late.

    RunStopped when a node is lost (nothing of it for node_timeout_s), or on
    a FAULT or boot-up of a node.
    """
    clock = clock or time.monotonic
    ids = (proto.setpoint_cob_id(col.nodes[0]), proto.setpoint_cob_id(col.nodes[1]))
    syncs = _syncs(col.codec)
    col.streaming = True
    watch = NodeWatch(col.nodes, node_timeout_s, clock) if node_timeout_s else None
    late = 0

    def take(rx: FrameLike, k: int) -> None:
        frame = col.on_frame(rx.cob_id, rx.data)
        if watch is not None:
            watch.saw(frame)
        _check_frame(col, frame, k, channel)

    def idle(k: int) -> None:                      # the queue is empty: is a node silent?
        if watch is not None and (silent := watch.silent()):
            raise _lost_error(col, watch, silent, k, channel)

    t0 = clock()
    for k in range(len(setpoints)):
        a, b = setpoints[k]
        deadline = t0 + k * ts_s
        while (remaining := deadline - clock()) > 0:
            rx = bus.recv(remaining)
            if rx is None:
                idle(max(k - 1, 0))
            else:
                take(rx, max(k - 1, 0))
        if clock() - deadline > ts_s:
            late += 1
        c = proto.sync_counter(k)
        col.begin_cycle(k)
        bus.send(ids[0], a)
        bus.send(ids[1], b)
        bus.send(proto.SYNC_COB_ID, syncs[c - 1])
        col.sent = k + 1
        for _ in range(POLL_BATCH):                # keep up even when behind time
            rx = bus.recv(0.0)
            if rx is None:
                idle(k)
                break
            take(rx, k)
        if progress is not None:
            progress(k + 1, col)
    deadline = clock() + tail_timeout_s
    while col.sent and not col.cycle_done(col.sent - 1) and (remaining := deadline - clock()) > 0:
        rx = bus.recv(remaining if watch is None else min(remaining, watch.wait_s(list(col.nodes))))
        if rx is None:
            idle(col.sent - 1)
        else:
            take(rx, col.sent - 1)
    return late


# --- the run file, as it goes -------------------------------------------------------

def _nanmax_abs(x: np.ndarray) -> np.ndarray:
    """Per-column max of |x| over the finite entries (0 where there are none); as metrics does."""
    a = np.abs(x)
    return np.max(np.where(np.isfinite(a), a, -np.inf), axis=0, initial=0.0)


class AchievedMetrics:
    """metrics.motion_metrics(cell, contour, qs, at_rest=False, accel_stride) of a run, fed in chunks.

    Chunks (n, 4) come in cycle order, NaN rows (lost cycles) in place. The
    same building blocks as metrics.py, so the result equals motion_metrics
    on the whole array (to rounding in the means): differences run over the
    previous chunk's last two rows too, so none is missed and none spans a
    gap (2 * accel_stride rows are carried over); H uses every
    segment_factor-th row. Memory stays constant.
    None from result() without a contour or with fewer than 3 complete rows.
    """

    def __init__(self, cell: Any, contour: Any | None, accel_stride: int = 1) -> None:
        self.cell, self.contour = cell, contour
        self.stride = int(accel_stride)
        self.n = 0
        self.finite = 0
        self._tail = np.empty((0, 4))
        self._knot: np.ndarray | None = None
        self.peak_vel = np.zeros(4)
        self.peak_acc = np.zeros(4)
        self.err_max, self.err_sq, self.err_n = 0.0, 0.0, 0
        self.h_max, self.h_sum, self.h_n = 0.0, 0.0, 0

    def update(self, qs: np.ndarray) -> None:
        from ..core import metrics

        qs = np.asarray(qs, dtype=float)
        if len(qs) == 0:
            return
        sf = self.cell.segment_factor
        ts_s = self.cell.ts_s
        ok = np.all(np.isfinite(qs), axis=1)
        self.finite += int(ok.sum())
        if self.contour is not None:
            ext = np.vstack([self._tail, qs])
            if len(ext) >= 2:
                self.peak_vel = np.maximum(self.peak_vel, _nanmax_abs(metrics.velocities(ext, ts_s, at_rest=False)))
            if len(ext) > 2 * self.stride:
                acc = metrics.accelerations(ext, ts_s, False, self.stride) if self.stride > 1 else \
                    metrics.accelerations(ext, ts_s, at_rest=False)
                self.peak_acc = np.maximum(self.peak_acc, _nanmax_abs(acc))
            if ok.any():
                err = metrics.contour_errors(self.cell, self.contour, qs[ok])
                self.err_max = max(self.err_max, float(err.max()))
                self.err_sq += float(np.sum(np.square(err)))
                self.err_n += len(err)
            first = (-self.n) % sf                    # index in this chunk of the first knot
            knots = qs[first::sf]
            if self._knot is not None:
                knots = np.vstack([self._knot, knots])
            if len(knots) >= 2:
                hs = metrics.h_per_segment(knots, ts_s * sf, 1)
                hs = hs[np.isfinite(hs)]
                if hs.size:
                    self.h_max = max(self.h_max, float(hs.max()))
                    self.h_sum += float(hs.sum())
                    self.h_n += hs.size
            if len(knots):
                self._knot = knots[-1:]
            self._tail = ext[-max(2, 2 * self.stride):]
        self.n += len(qs)

    def result(self) -> dict[str, Any] | None:
        if self.contour is None or self.finite < 3:
            return None
        from ..core.metrics import JOINTS as names

        return {
            "samples": int(self.n),
            "duration_s": float((self.n - 1) * self.cell.ts_s),
            "peak_vel_rad_s": dict(zip(names, map(float, self.peak_vel))),
            "peak_acc_rad_s2": dict(zip(names, map(float, self.peak_acc))),
            "peak_acc_over_limit": float(np.max(self.peak_acc / self.cell.accel_limits)),
            "accel_stride": self.stride,
            "H_max_rad_s": self.h_max,
            "H_mean_rad_s": self.h_sum / self.h_n if self.h_n else 0.0,
            "contour_error_max_m": self.err_max,
            "contour_error_rms_m": math.sqrt(self.err_sq / self.err_n),
        }


class RunRows:
    """The row sink of a Collector: final cycles to RUN.csv's temporary file and to the metrics.

    Rows are buffered ROW_CHUNK at a time; flush() writes what is buffered.
    """

    def __init__(self, writer: Any, ts: np.ndarray, metrics: AchievedMetrics) -> None:
        self.writer, self.ts, self.metrics = writer, np.asarray(ts, dtype=float), metrics
        self._k = np.empty(ROW_CHUNK, dtype=np.int64)
        self._q = np.empty((ROW_CHUNK, 4))
        self._st = np.empty((ROW_CHUNK, 2), dtype=np.int64)
        self._n = 0
        self.rows = 0

    def __call__(self, k: int, q: np.ndarray, st: np.ndarray) -> None:
        self._k[self._n], self._q[self._n], self._st[self._n] = k, q, st
        self._n += 1
        if self._n == ROW_CHUNK:
            self.flush()

    def flush(self) -> None:
        n, self._n = self._n, 0
        if n:
            ks = self._k[:n]
            self.writer.write(self.ts[ks], ks, self._q[:n], self._st[:n])
            self.metrics.update(self._q[:n])
            self.rows += n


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
        "flagged_cycles": {f"node_{n}": {names[bit]: list(col.flagged[i][bit]) for bit in range(4)
                                         if col.flagged[i][bit]}
                           for i, n in enumerate(col.nodes)},
        "stray_feedback": col.strays,
        "late_feedback": col.late,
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
        for name, ks in s.get("flagged_cycles", {}).get(f"node_{n}", {}).items():
            more = flags[name] - min(len(ks), 10)
            p(f"    {name} at cycle{'s' if flags[name] > 1 else ''} " + ", ".join(map(str, ks[:10]))
              + (f" and {more} more (RUN.csv status_{ROBOTS[i]}; RUN.json lists the first {CYCLE_LIST_MAX})"
                 if more > 0 else ""))
    extra = [f"{k.replace('_', ' ')} {v}" for k, v in
             (("stray_feedback", s["stray_feedback"]), ("late_feedback", s.get("late_feedback", 0)),
              ("malformed_frames", s["malformed_frames"]),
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


def feedback_accel_stride(ts_s: float) -> int:
    """The acceleration stride for feedback quantised to 5e-7 rad (metrics.quantised_stride)."""
    from ..core.metrics import quantised_stride

    return quantised_stride(proto.QUANTUM_RAD, ts_s)


def achieved_metrics(plan: Any, qs: np.ndarray) -> dict[str, Any] | None:
    """metrics.motion_metrics of the achieved joints (n, 4), or None if it cannot be computed."""
    contour = plan_contour(plan)
    if contour is None or np.sum(np.all(np.isfinite(qs), axis=1)) < 3:
        return None
    from ..core.metrics import motion_metrics

    return motion_metrics(plan.cell, contour, qs, at_rest=False, accel_stride=feedback_accel_stride(plan.ts_s))


def plan_contour(plan: Any) -> Any | None:
    """The plan's contour from its metadata, or None where it has none (or a broken one)."""
    if "contour" not in plan.meta:
        return None
    try:
        from ..core import contour as contours

        return contours.from_spec(plan.meta["contour"])
    except (CocontourError, KeyError, ValueError, TypeError, AttributeError):
        return None


def _check_args(args: argparse.Namespace) -> tuple[int, int]:
    for name in ("timeout", "boot_timeout", "node_timeout"):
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
    from ..files.planio import RunWriter, meta_path, read_plan

    nodes = _check_args(args)
    plan = read_plan(args.plan)
    ts_s = float(plan.ts_s)
    raws = proto.quantise_array(plan.qs, JOINTS)  # refuses an out-of-range plan now
    codec = proto.codec()
    setpoints = build_setpoints(codec, raws, nodes)
    del raws
    n_cycles = len(setpoints)
    col = Collector(n_cycles, nodes, codec, keep_all=False)
    metrics = AchievedMetrics(plan.cell, plan_contour(plan), feedback_accel_stride(ts_s))

    from ..link.bus import CanBus                       # python-can only from here on

    bus = CanBus(args.channel, log_path=args.log)
    failure: BaseException | None = None
    writer: RunWriter | None = None
    rows: RunRows | None = None
    late = 0
    enabled = False
    try:
        try:
            bus.start_heartbeat()
            states = wait_for_nodes(bus, col, args.boot_timeout, args.channel)
            start_nodes(bus, col, states, args.boot_timeout, args.channel)
            cia402.enable_all(bus, nodes, on_other=col.on_frame)   # both axes of both nodes
            enabled = True
            writer = RunWriter(args.output, plan.cell)
            rows = RunRows(writer, plan.ts, metrics)
            col.sink = rows
            progress = Progress(n_cycles)
            if args.realtime:
                late = stream_realtime(bus, col, setpoints, ts_s, args.timeout, progress=progress,
                                       node_timeout_s=args.node_timeout, channel=args.channel)
            else:
                stream_lockstep(bus, col, setpoints, args.timeout, args.channel, progress=progress,
                                node_timeout_s=args.node_timeout)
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

        if writer is not None and col.sent > 0:
            col.finish()
            rows.flush()                                # type: ignore[union-attr]
            n = col.sent
            m = metrics.result()
            s = summary(col, ts_s, args.realtime, late, m)
            complete = failure is None and n == col.n_cycles
            if failure is None:
                reason = None
            elif isinstance(failure, KeyboardInterrupt):
                reason = "interrupted"
            else:
                reason = getattr(failure, "reason", "error")
            meta = {
                "format": "cocontour-run/1",
                "source": "upload",
                "plan": str(args.plan),
                "complete": complete,
                "reason": reason,
                "cycles": n,
                "channel": args.channel,
                "nodes": {"A": nodes[0], "B": nodes[1]},
                "error": None if failure is None else (str(failure) or type(failure).__name__),
                "metrics": m,
                "summary": {k: v for k, v in s.items() if k != "metrics"},
            }
            writer.commit(meta)
            print_summary(s, col, ts_s)
            print(f"  wrote {args.output} and {meta_path(args.output)}"
                  + ("" if complete else f" (incomplete run: {reason})")
                  + (f"; CAN log {args.log}" if args.log else ""))
    finally:
        if writer is not None:
            writer.abort()                              # no-op once committed
    if failure is not None:
        raise failure
    return 0
