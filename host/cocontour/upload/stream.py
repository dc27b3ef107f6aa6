"""The two stream loops: lockstep (the next cycle when both feedbacks are in) and
realtime (a SYNC every Ts at absolute deadlines), and their progress line."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Callable

from ..link import proto
from ..link.port import BusLike, Clock, FrameLike
from .collector import Collector, check_frame, node_label
from .options import DEFAULT_NODE_TIMEOUT_S
from .stops import FeedbackTimeout
from .watch import NodeWatch, lost_error

POLL_BATCH = 16             # realtime: frames read without blocking after each SYNC
PROGRESS_EVERY_S = 2.0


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


def stream_lockstep(bus: BusLike, col: Collector, setpoints: Sequence[tuple[bytes, bytes]],
                    timeout_s: float, channel: str,
                    clock: Clock | None = None,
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
                    raise lost_error(col, watch, silent, k, channel)
                continue
            frame = col.on_frame(rx.cob_id, rx.data)
            if watch is not None:
                watch.saw(frame)
            check_frame(col, frame, k, channel)
        if progress is not None:
            progress(k + 1, col)


def stream_realtime(bus: BusLike, col: Collector, setpoints: Sequence[tuple[bytes, bytes]],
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
    ids = (proto.setpoint_cob_id(col.nodes[0]), proto.setpoint_cob_id(col.nodes[1]))
    syncs = _syncs(col.codec)
    col.streaming = True
    watch = NodeWatch(col.nodes, node_timeout_s, clock) if node_timeout_s else None
    late = 0

    def take(rx: FrameLike, k: int) -> None:
        frame = col.on_frame(rx.cob_id, rx.data)
        if watch is not None:
            watch.saw(frame)
        check_frame(col, frame, k, channel)

    def idle(k: int) -> None:                      # the queue is empty: is a node silent?
        if watch is not None and (silent := watch.silent()):
            raise lost_error(col, watch, silent, k, channel)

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
