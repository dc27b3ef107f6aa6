"""Watching the nodes: when each was last heard of (NodeWatch) and the error of a lost
one; waiting for both nodes, resetting and starting them, stopping them."""

from __future__ import annotations

import math
import time
from typing import Any, Callable

from ..core.errors import BusError
from ..link import proto
from ..link.port import BusLike, Clock
from .collector import Collector, node_label
from .configure import NODE_HEARTBEAT_MS
from .stops import NodeLost


class NodeWatch:
    """When each node was last heard of (any frame of it read), on the host's clock.

    A node is silent when nothing of it was read for timeout_s and at least
    MIN_HOST_BEATS of the host's own heartbeats (0x77F, sent by the kernel
    every 100 ms and read back like any frame) came since: the bus and this
    machine evidently ran meanwhile, so a host or guest that was not
    scheduled for a while does not take that for a dead node. The stream
    only asks after a recv() that returned nothing, i.e. with the receive
    queue empty, so a frame still queued is never taken for a silence.

    It also counts each node's heartbeats: one node sends at most one a
    period (NODE_HEARTBEAT_MS, which the host configures; it never sends a
    burst to catch up). More than HEARTBEAT_EXCESS times as many as both the
    host's clock and the host's own heartbeats allow, plus HEARTBEAT_SLACK,
    come from two devices with one node id. Both yardsticks must be beaten:
    heartbeats that queued while this process was not scheduled are read in
    a burst, but the host heartbeats queued with them; the kernel may skip
    host heartbeats on a loaded machine, but not the clock.
    """

    MIN_HOST_BEATS = 2
    HEARTBEAT_EXCESS = 1.5
    HEARTBEAT_SLACK = 4
    GAP_PERIODS = 2     # nothing of a node for longer than this many heartbeat periods: it was not running

    def __init__(self, nodes: tuple[int, int], timeout_s: float, clock: Clock,
                 heartbeat_s: float = NODE_HEARTBEAT_MS / 1000) -> None:
        self.timeout_s = timeout_s
        self.clock = clock
        self.heartbeat_s = heartbeat_s
        self.gap_s = self.GAP_PERIODS * heartbeat_s
        self.t0 = now = clock()
        self.last = {n: now for n in nodes}
        self.back = {n: now for n in nodes}    # when each was heard again after a gap longer than gap_s
        self.beats = 0
        self.beats_at = {n: 0 for n in nodes}
        self.node_beats = {n: 0 for n in nodes}

    def saw(self, frame: Any, now: float | None = None) -> str | None:
        """A decoded frame was read (at now, default: the clock's time). Returns what is
        wrong when it is a heartbeat one node cannot have sent (too many), else None."""
        if isinstance(frame, proto.HostHeartbeat):
            self.beats += 1
            return None
        node = getattr(frame, "node", None)
        if node not in self.last:
            return None
        now = self.clock() if now is None else now
        self.heard(node, now)
        if isinstance(frame, proto.Heartbeat):
            self.node_beats[node] = count = self.node_beats[node] + 1
            by_clock = (now - self.t0) / self.heartbeat_s + 1
            by_beats = self.beats * proto.HOST_HEARTBEAT_PERIOD_S / self.heartbeat_s + 1
            allowed = self.HEARTBEAT_EXCESS * max(by_clock, by_beats) + self.HEARTBEAT_SLACK
            if count > allowed:
                return (f"{count} heartbeats in {now - self.t0:.2f} s (with {self.beats} of the host's own), "
                        f"where one node with a {self.heartbeat_s * 1e3:g} ms period sends about "
                        f"{min(by_clock, by_beats):.0f}")
        return None

    def heard(self, node: int, now: float) -> None:
        """Something of this node was read at now."""
        if now - self.last[node] > self.gap_s:
            self.back[node] = now
        self.last[node] = now
        self.beats_at[node] = self.beats

    def silent(self, nodes: list[int] | None = None) -> list[int]:
        now = self.clock()
        return [n for n in (self.last if nodes is None else nodes)
                if now - self.last[n] >= self.timeout_s and self.beats - self.beats_at[n] >= self.MIN_HOST_BEATS]

    def unanswered(self, nodes: list[int], asked: float, timeout_s: float) -> tuple[list[int], float]:
        """Of these nodes, asked for a feedback at `asked`, the ones that owe it: heard from
        (a heartbeat at least every gap_s) for timeout_s since they were asked or came back
        from their last gap, or silent for the longer of timeout_s and the node timeout (no
        host heartbeats came, so the watch itself gave no verdict); and when to ask again.

        A node with a gap now was not running (a busy machine did not schedule it) or is
        dead: that is silent() to judge, not an answer it owes.
        """
        now = self.clock()
        owe, again = [], math.inf
        for n in nodes:
            if now - self.last[n] > self.gap_s:
                due = self.last[n] + max(self.timeout_s, timeout_s)
            else:
                due = max(asked, self.back[n]) + timeout_s
            if now >= due:
                owe.append(n)
            else:
                again = min(again, due)
        return owe, again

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


def lost_error(col: Collector, watch: NodeWatch, nodes: list[int], k: int, channel: str) -> NodeLost:
    """The NodeLost of these silent nodes at cycle k (the other node is stopped with them)."""
    others = [node_label(n, i) for i, n in enumerate(col.nodes) if n not in nodes]
    names = " and ".join(node_label(n, col.slot(n)) for n in nodes)
    ids = ", ".join(f"0x{proto.heartbeat_cob_id(n):03X}" for n in nodes)
    return NodeLost(
        f"{names} lost: nothing of it (heartbeat {ids}, feedback) for {watch.timeout_s:g} s on {channel}, "
        f"after {col.sent} cycles sent; the run stopped at cycle {k}"
        + (f" and {' and '.join(others)} was stopped (NMT stop)" if others else "")
        + ". Its firmware process died or it left the bus: check the process and the bus "
          "(candump), or raise --node-timeout", nodes[0], k)


def wait_for_nodes(bus: BusLike, col: Collector, timeout_s: float, channel: str,
                   clock: Clock | None = None) -> dict[int, int]:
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
                channel: str = "vcan0", clock: Clock | None = None,
                configure: Callable[[], Any] | None = None) -> None:
    """NMT reset both nodes, wait for their boot-up, call configure() (both nodes are
    pre-operational then, every communication parameter at its boot-up value), then
    NMT start them.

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
    if configure is not None:
        configure()
    for node in col.nodes:
        bus.send(*col.codec.encode(proto.Nmt(proto.NmtCommand.START, node)))


def stop_nodes(bus: BusLike, col: Collector) -> None:
    for node in col.nodes:
        bus.send(*col.codec.encode(proto.Nmt(proto.NmtCommand.STOP, node)))
