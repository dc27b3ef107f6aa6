"""The two stream loops: lockstep (a window of cycles in flight, the next one
when the oldest has both feedbacks) and realtime (a SYNC every Ts at absolute
deadlines), the Reader that sorts what they read, and their progress line."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Callable

import numpy as np

from ..core.errors import BusError
from ..link import ifstats, proto
from ..link.outbox import CycleFrames, sender
from ..link.port import Clock, FrameLike, HostBus
from .collector import Collector, check_frame, duplicate_node_error, fault_error, node_label
from .options import DEFAULT_NODE_TIMEOUT_S, DEFAULT_WINDOW
from .stops import DuplicateFeedback, FeedbackTimeout
from .watch import NodeWatch, lost_error

PROGRESS_EVERY_S = 2.0
FAULT = int(proto.StatusBit.FAULT)   # an int: `status & IntFlag` costs microseconds
WINDOW_MAX = proto.CYCLE_MODULUS - 1   # a feedback names its cycle mod 16: at most 15 in flight
STALL_S = 0.05              # a wait overslept by more than this: the host was not scheduled


class Progress:
    """A line on stderr every ~10 % of the cycles or every 2 s."""

    def __init__(self, n: int, label: str = "upload", stream=None,
                 clock: Clock | None = None) -> None:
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


def cycle_frames(col: Collector, setpoints: Sequence[tuple[bytes, bytes]]) -> CycleFrames:
    """Every cycle's frames in send order: robot A's setpoint, robot B's, the SYNC (counter
    k mod 240 + 1), packed ahead a block at a time (link/outbox.py)."""
    n = len(setpoints)
    data = getattr(setpoints, "data", None)        # upload/setpoints.py's: one array, no copy
    if isinstance(data, np.ndarray) and len(data) == n:
        pairs = np.ascontiguousarray(data).view(np.uint8).reshape(n, 2, -1)
    else:
        pairs = np.frombuffer(b"".join(a + b for a, b in setpoints), dtype=np.uint8).reshape(n, 2, -1)
    syncs = np.frombuffer(b"".join(_syncs(col.codec)), dtype=np.uint8).reshape(proto.SYNC_COUNTER_MAX, -1)
    return CycleFrames([(proto.setpoint_cob_id(col.nodes[0]), pairs[:, 0]),
                        (proto.setpoint_cob_id(col.nodes[1]), pairs[:, 1]),
                        (proto.SYNC_COB_ID, syncs)], n)


def _send(send: Callable[[CycleFrames, int, int], None], col: Collector, cycles: CycleFrames,
          k0: int, k1: int) -> None:
    """Cycles k0 .. k1-1 out in one burst (send: outbox.sender(bus)); col.sent counts those
    whose SYNC went out, even when the send failed part way."""
    try:
        send(cycles, k0, k1)
    except BusError as err:
        col.sent = k0 + getattr(err, "frames_sent", 0) // cycles.per_cycle
        raise
    col.sent = k1


class Reader:
    """Takes the frames of one bus read into the Collector and the NodeWatch.

    Feedback (two frames a cycle) goes by the Collector's short path; any
    other frame is decoded, and a FAULT or boot-up stops the run
    (check_frame), as do more heartbeats of a node than one node sends
    (the watch counts them). The watch hears of a node once per read, at
    the time of that read.
    """

    def __init__(self, col: Collector, watch: NodeWatch | None, channel: str,
                 one_feedback_per_cycle: bool = False) -> None:
        self.col, self.watch, self.channel = col, watch, channel
        self.fb_ids = col.feedback_ids
        self.one_feedback = one_feedback_per_cycle     # lockstep: a second one is another sender's

    def take(self, batch: Sequence[FrameLike], k: int, now: float) -> None:
        col, fb_ids = self.col, self.fb_ids
        heard = 0
        for rx in batch:
            slot = fb_ids.get(rx.cob_id)
            if slot is not None:
                node_slot = slot & 1                     # --pdo standard: slots 2, 3 are the statuswords
                heard |= 1 << node_slot
                status = col.feedback(slot, rx.data)     # -1: malformed (counted), not a FAULT
                if status > 0 and status & FAULT:
                    raise fault_error(col, col.nodes[node_slot], k, self.channel)
                continue
            frame = col.on_frame(rx.cob_id, rx.data)
            if self.watch is not None and (excess := self.watch.saw(frame, now)) is not None:
                raise duplicate_node_error(col, frame.node, k, self.channel, excess)
            check_frame(col, frame, k, self.channel)
        if heard and self.watch is not None:
            for slot in (0, 1):
                if heard >> slot & 1:
                    self.watch.heard(col.nodes[slot], now)
        if heard and self.one_feedback and (col.duplicates[0] or col.duplicates[1]):
            raise _duplicate_feedback(col, k, self.channel)


def stream_lockstep(bus: HostBus, col: Collector, setpoints: Sequence[tuple[bytes, bytes]],
                    timeout_s: float, channel: str,
                    clock: Clock | None = None,
                    progress: Callable[[int, Collector], None] | None = None,
                    node_timeout_s: float | None = DEFAULT_NODE_TIMEOUT_S,
                    window: int = DEFAULT_WINDOW) -> None:
    """Keep up to `window` cycles in flight: cycle k goes out once cycle k - window has both
    feedbacks (window 1: strict lockstep, the next cycle when both feedbacks of this one
    are in). Each node handles its frames in bus order, so every window gives the same
    feedback (test_e2e_vcan checks RUN.csv bit for bit).

    RunStopped (a BusError) when a node is lost (node_timeout_s; None = do
    not watch), when a live node's feedback does not come within timeout_s,
    or on a FAULT or boot-up of a node. A verdict is given only when a read
    found the receive queue empty, and a wait this process overslept (it was
    not scheduled) does not count toward timeout_s; nor does a gap in a
    node's heartbeats (it was not scheduled, or is dead: node_timeout_s
    judges that), so timeout_s is time the node was seen running.
    """
    if not 1 <= window <= WINDOW_MAX:
        raise ValueError(f"window {window}: 1 .. {WINDOW_MAX} cycles in flight")
    clock = clock or time.monotonic
    n = len(setpoints)
    cycles, send = cycle_frames(col, setpoints), sender(bus)
    col.streaming = True
    watch = NodeWatch(col.nodes, node_timeout_s, clock) if node_timeout_s else None
    reader = Reader(col, watch, channel, one_feedback_per_cycle=True)
    recv_many, cycle_done = bus.recv_many, col.cycle_done
    if_dropped0 = ifstats.rx_dropped(channel)
    sent = done = 0
    now = clock()
    asked = now                 # when the oldest cycle in flight was asked for (moved on by oversleeps)
    deadline = now + timeout_s  # when to judge its lateness next
    while done < n:
        if sent < n and sent - done < window:           # as many cycles as the window takes, in one burst
            end = min(n, done + window)
            col.begin_cycles(sent, end)
            _send(send, col, cycles, sent, end)
            sent = end
        wait = deadline - now
        if watch is not None:
            wait = min(wait, watch.wait_s(_waiting(col, done)))
        wait = max(wait, 0.0)
        batch = recv_many(wait)
        before, now = now, clock()
        if batch:
            reader.take(batch, done, now)
            if cycle_done(done):
                while done < sent and cycle_done(done):
                    done += 1
                asked, deadline = now, now + timeout_s
                if progress is not None:
                    progress(done, col)
            continue
        overslept = now - before - wait          # not scheduled: that time is not the node's
        if overslept > STALL_S:
            asked += overslept
            deadline += overslept
            continue
        if watch is not None and (silent := watch.silent(_waiting(col, done))):
            raise lost_error(col, watch, silent, done, channel)
        if now >= deadline:
            late = _waiting(col, done)
            if watch is not None:                # a node that was not running owes nothing yet
                late, deadline = watch.unanswered(late, asked, timeout_s)
            if late:
                if_dropped = ifstats.rx_dropped(channel)
                lost = if_dropped - if_dropped0 if if_dropped is not None and if_dropped0 is not None else 0
                raise _feedback_timeout(col, done, late, timeout_s, channel, bus.dropped_frames(), lost)


def _duplicate_feedback(col: Collector, k: int, channel: str) -> DuplicateFeedback:
    """A node's feedback came twice for one cycle: with at most 15 cycles in flight and the
    cycle named modulo 16, only a second sender on its COB-ID (a forged frame) does that."""
    slot = 0 if col.duplicates[0] else 1
    node = col.nodes[slot]
    return DuplicateFeedback(
        f"{node_label(node, slot)}'s feedback (0x{proto.feedback_cob_id(node):03X}) came twice for one cycle "
        f"after {col.sent} cycles sent on {channel}: another sender uses its COB-ID, so RUN.csv could hold "
        f"its frames; the run stopped at cycle {k}. Find the sender (candump {channel}); one node per id",
        node, k)


def _waiting(col: Collector, k: int) -> list[int]:
    """The nodes whose feedback of cycle k has not come."""
    return [node for i, node in enumerate(col.nodes) if not col.has_cycle(k, i)]


def _feedback_timeout(col: Collector, k: int, late: list[int], timeout_s: float, channel: str,
                      dropped: int, if_dropped: int = 0) -> FeedbackTimeout:
    """dropped: the host's socket queue's drops; if_dropped: the interface's, since the
    stream began (ifstats). A late node that answered a later cycle is alive: a frame of
    cycle k was lost on the way, and lockstep cannot go past a cycle without its feedback."""
    c = proto.sync_counter(k)
    names = " and ".join(node_label(n, col.slot(n)) for n in late)
    answered = [n for n in late if any(col.has_cycle(j, col.slot(n)) for j in range(k + 1, col.sent))]
    kernel = (f"; {channel}'s kernel dropped {if_dropped} received frames since the stream began "
              "(rx_dropped: a flood, or this machine too busy to take them)" if if_dropped else "")
    if answered:
        who = " and ".join(node_label(n, col.slot(n)) for n in answered)
        why = (f"{who} answered later cycles, so a frame of this cycle (its SYNC, a setpoint or the "
               f"feedback) was lost on the bus: the node is alive{kernel}. Lockstep does not go past a "
               "cycle without its feedback: upload again, and find the flooding sender (candump) if any")
    elif dropped:
        why = (f"the host's receive queue dropped {dropped} frames (SO_RXQ_OVFL), so the feedback "
               "may have come and been lost on this side: the bus is flooded or this machine too "
               f"busy; find the sender (candump) or raise --timeout{kernel}")
    else:
        why = f"check the node is alive (candump the channel for its heartbeat) or raise --timeout{kernel}"
    return FeedbackTimeout(
        f"no feedback from {names} for cycle {k} (SYNC counter {c}, cycle nibble "
        f"{proto.feedback_cycle(c)}) within {timeout_s:g} s on {channel}: the run stopped there. {why}",
        late[0], k)


def stream_realtime(bus: HostBus, col: Collector, setpoints: Sequence[tuple[bytes, bytes]],
                    ts_s: float, tail_timeout_s: float,
                    clock: Clock | None = None,
                    progress: Callable[[int, Collector], None] | None = None,
                    node_timeout_s: float | None = DEFAULT_NODE_TIMEOUT_S,
                    channel: str = "vcan0") -> int:
    """A SYNC every ts_s at absolute deadlines; returns how many SYNCs went out > Ts late.

    RunStopped when a node is lost (nothing of it for node_timeout_s), or on
    a FAULT or boot-up of a node.
    """
    clock = clock or time.monotonic
    cycles, send = cycle_frames(col, setpoints), sender(bus)
    col.streaming = True
    watch = NodeWatch(col.nodes, node_timeout_s, clock) if node_timeout_s else None
    reader = Reader(col, watch, channel)
    recv_many = bus.recv_many
    late = 0

    def idle(k: int) -> None:                      # the queue is empty: is a node silent?
        if watch is not None and (silent := watch.silent()):
            raise lost_error(col, watch, silent, k, channel)

    t0 = clock()
    for k in range(len(setpoints)):
        deadline = t0 + k * ts_s
        while (remaining := deadline - clock()) > 0:
            batch = recv_many(remaining)
            if batch:
                reader.take(batch, max(k - 1, 0), clock())
            else:
                idle(max(k - 1, 0))
        if clock() - deadline > ts_s:
            late += 1
        col.begin_cycles(k, k + 1)
        _send(send, col, cycles, k, k + 1)
        batch = recv_many(0.0)                     # keep up even when behind time
        if batch:
            reader.take(batch, k, clock())
        else:
            idle(k)
        if progress is not None:
            progress(k + 1, col)
    deadline = clock() + tail_timeout_s
    while col.sent and not col.cycle_done(col.sent - 1) and (remaining := deadline - clock()) > 0:
        batch = recv_many(remaining if watch is None else min(remaining, watch.wait_s(list(col.nodes))))
        if batch:
            reader.take(batch, col.sent - 1, clock())
        else:
            idle(col.sent - 1)
    return late
