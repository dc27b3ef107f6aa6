"""upload/watch.py: waiting for the nodes and starting them; a node that dies, faults or
restarts mid-run (the stops of upload/stops.py)."""

from __future__ import annotations

import pytest

from cocontour.core.errors import BusError
from cocontour.link import proto
from cocontour.upload.collector import Collector
from cocontour.upload.setpoints import build_setpoints
from cocontour.upload.stops import FeedbackTimeout, NodeFault, NodeLost, NodeReset
from cocontour.upload.stream import stream_lockstep, stream_realtime
from cocontour.upload.watch import NodeWatch, start_nodes, wait_for_nodes
from fakes import FakeNodes, plan_raws


def test_boot_up_and_pre_operational_count_as_present():
    fake = FakeNodes(boot_states=(0,))
    col = Collector(1, (1, 2), proto.codec())
    assert wait_for_nodes(fake, col, 1.0, "vcan0", clock=fake.clock) == {1: 0, 2: 0}


def test_a_node_that_never_appears_is_named():
    fake = FakeNodes(nodes=(1,))
    col = Collector(1, (1, 2), proto.codec())
    with pytest.raises(BusError, match=r"node 2 \(robot B\) sent no heartbeat \(0x702\) on vcan0 within 2 s"):
        wait_for_nodes(fake, col, 2.0, "vcan0", clock=fake.clock)


def test_nodes_are_reset_and_booted_before_start():
    # a node keeps its servo state across stop and start: every upload resets it first
    fake = FakeNodes(boot_states=(5,))
    col = Collector(1, (1, 2), proto.codec())
    start_nodes(fake, col, wait_for_nodes(fake, col, 1.0, "vcan0", clock=fake.clock), clock=fake.clock)
    cmds = [(f.command, f.node) for f in fake.sent_frames()]
    assert cmds == [(0x81, 1), (0x81, 2), (1, 1), (1, 2)]
    assert col.boot_ups == {1, 2}


def test_a_node_that_never_boots_after_reset_is_named():
    fake = FakeNodes(boot_states=(0x7F,), nodes=(1,))
    col = Collector(1, (1, 2), proto.codec())
    col.heartbeats.update({1: 0x7F, 2: 0x7F})
    with pytest.raises(BusError, match=r"node 2 \(robot B\) sent no boot-up heartbeat"):
        start_nodes(fake, col, {1: 0x7F, 2: 0x7F}, timeout_s=1.0, clock=fake.clock)


def streamed_watched(fake: FakeNodes, n: int, realtime: bool = False, node_timeout_s: float = 0.2,
                     window: int = 1):
    """Like streamed(), with the host heartbeat on (its echoes pace the node watch)."""
    fake.start_heartbeat()
    codec = proto.codec()
    col = Collector(n, (1, 2), codec)
    start_nodes(fake, col, wait_for_nodes(fake, col, 5.0, "vcan0", clock=fake.clock),
                clock=fake.clock)
    sps = build_setpoints(codec, plan_raws(n), (1, 2))
    if realtime:
        stream_realtime(fake, col, sps, 0.001, 1.0, clock=fake.clock, node_timeout_s=node_timeout_s)
    else:
        stream_lockstep(fake, col, sps, 1.0, "vcan0", clock=fake.clock, node_timeout_s=node_timeout_s,
                        window=window)
    return col


def sync_time(fake: FakeNodes, k: int) -> float:
    return [t for t, cob, _ in fake.sent if cob == proto.SYNC_COB_ID][k]


@pytest.mark.parametrize("realtime,window", [(False, 1), (False, 8), (True, 1)],
                         ids=["lockstep", "window-8", "realtime"])
def test_a_dead_node_is_found_within_the_node_timeout(realtime, window):
    fake = FakeNodes(dead_from={2: 400})      # killed just before SYNC 400
    with pytest.raises(NodeLost) as info:
        streamed_watched(fake, 2000, realtime=realtime, window=window)
    detected = fake.clock.now - sync_time(fake, 399)   # its last feedback answered SYNC 399
    assert 0.2 <= detected <= 0.2 + 0.002
    msg = str(info.value)
    assert msg.startswith("node 2 (robot B) lost: nothing of it (heartbeat 0x702, feedback) for 0.2 s on vcan0")
    assert "node 1 (robot A) was stopped (NMT stop)" in msg and "--node-timeout" in msg
    assert info.value.reason == "node_lost" and info.value.node == 2


def test_a_live_node_without_feedback_is_a_feedback_timeout_not_a_lost_node():
    fake = FakeNodes(silent_from={1: 50})     # heartbeats go on
    with pytest.raises(FeedbackTimeout, match=r"no feedback from node 1 \(robot A\) for cycle 50"):
        streamed_watched(fake, 200)
    assert fake.clock.now - sync_time(fake, 50) == pytest.approx(1.0, abs=0.01)


def test_a_feedback_lost_while_the_node_answers_later_cycles_is_named_lost_on_the_bus():
    # window 8: node 1's feedback of cycle 50 is lost, those of 51.. come; the node is alive
    fake = FakeNodes(drop=lambda node, k: node == 1 and k == 50)
    with pytest.raises(FeedbackTimeout, match=r"no feedback from node 1 \(robot A\) for cycle 50") as info:
        streamed_watched(fake, 200, window=8)
    msg = str(info.value)
    assert "node 1 (robot A) answered later cycles" in msg and "lost on the bus: the node is alive" in msg
    assert "check the node is alive" not in msg


def test_a_silent_node_is_not_said_to_have_answered_later_cycles():
    fake = FakeNodes(silent_from={1: 50})
    with pytest.raises(FeedbackTimeout) as info:
        streamed_watched(fake, 200, window=8)
    assert "answered later cycles" not in str(info.value) and "check the node is alive" in str(info.value)


def test_a_paused_host_is_not_taken_for_a_dead_node():
    # The whole machine stops for 2 s (a guest not scheduled): no frame of anyone, and
    # afterwards the host must wait for its own heartbeats before it calls a node lost.
    fake = FakeNodes()
    fake.start_heartbeat()
    col = Collector(10, (1, 2), proto.codec())
    watch = NodeWatch((1, 2), 0.2, fake.clock)
    fake.clock.now += 2.0
    assert watch.silent() == [] and watch.wait_s([1, 2]) == float("inf")
    for _ in range(2):
        watch.saw(proto.HostHeartbeat())
    assert watch.silent() == [1, 2]
    watch.saw(proto.Heartbeat(1, 5))
    assert watch.silent() == [2] and col.lost() == 0


@pytest.mark.parametrize("window", [1, 8])
def test_a_node_in_quick_stop_stops_the_run_with_its_emcy(window):
    fake = FakeNodes(fault_from={1: (120, 0x8250)})
    with pytest.raises(NodeFault) as info:
        streamed_watched(fake, 500, window=window)
    msg = str(info.value)
    assert msg.startswith("node 1 (robot A) reported FAULT (quick stop)")
    assert "setpoint timeout, quick stop (EMCY 0x8250)" in msg and "stopped at cycle 120" in msg
    assert info.value.reason == "node_fault"


def test_a_node_that_boots_mid_run_stops_it():
    fake = FakeNodes()
    orig = fake.send

    def send(cob, data):
        orig(cob, data)
        if cob == proto.SYNC_COB_ID and fake.k == 30:
            fake._push(0.0, *proto.encode(proto.Heartbeat(2, 0)))    # node 2 restarted
    fake.send = send
    with pytest.raises(NodeReset, match=r"node 2 \(robot B\) sent a boot-up message after 30 cycles"):
        streamed_watched(fake, 100)


def test_the_node_watch_can_be_switched_off():
    fake = FakeNodes(dead_from={2: 40})
    with pytest.raises(FeedbackTimeout, match="node 2"):
        streamed_watched(fake, 100, node_timeout_s=None)


def _beats_of(watch: NodeWatch, node: int, clock, times, host_every: int | None = 1):
    """Feed watch node's heartbeats read at times (and a host heartbeat with every host_every-th);
    the index of the first one it flags, or None."""
    for i, t in enumerate(times):
        clock.now = t
        if host_every and i % host_every == 0:
            watch.saw(proto.HostHeartbeat(), t)
        if watch.saw(proto.Heartbeat(node, 5), t) is not None:
            return i
    return None


def test_one_nodes_heartbeats_are_never_too_many_however_they_are_read():
    from fakes import FakeClock

    clock = FakeClock()
    # the host was not scheduled for 2 s: 20 heartbeats of the node and 20 of its own, read at once
    watch = NodeWatch((1, 2), 0.2, clock)
    assert _beats_of(watch, 1, clock, [clock.now + 1e-3] * 20) is None
    # the kernel skipped every host heartbeat: the clock still allows one a period
    watch = NodeWatch((1, 2), 0.2, clock)
    assert _beats_of(watch, 2, clock, [clock.now + 0.1 * (i + 1) for i in range(100)], host_every=None) is None
    # a node's heartbeat late by 90 ms, then the next on its schedule (no drift): still one a period
    watch = NodeWatch((1, 2), 0.2, clock)
    t0 = clock.now
    times = sorted(t0 + 0.1 * i + (0.09 if i % 2 else 0.0) for i in range(1, 60))
    assert _beats_of(watch, 1, clock, times) is None


@pytest.mark.parametrize("host_every", [1, None])
def test_two_devices_beating_with_one_node_id_are_found_within_two_seconds(host_every):
    from fakes import FakeClock

    clock = FakeClock()
    watch = NodeWatch((1, 2), 0.2, clock)
    t0 = clock.now
    first = _beats_of(watch, 1, clock, [t0 + 0.05 * (i + 1) for i in range(100)], host_every=host_every and 2)
    assert first is not None and 0.05 * (first + 1) <= 2.0, first   # 1.5 e / P + 5.5 < 2 e / P
    watch = NodeWatch((1, 2), 0.2, clock)
    assert watch.saw(proto.Heartbeat(7, 5)) is None    # another node's: not counted


def _push_at(fake: FakeNodes, k_at: int, frames) -> None:
    """After the fake handled SYNC k_at, queue frames [(delay_s, frame)] as another device would."""
    orig = fake.send

    def send(cob, data):
        orig(cob, data)
        if cob == proto.SYNC_COB_ID and fake.k == k_at + 1:
            for delay, frame in frames:
                fake._push(delay, *proto.encode(frame))
    fake.send = send


@pytest.mark.parametrize("realtime", [False, True])
def test_a_second_device_with_a_runs_node_id_stops_the_run(realtime):
    from cocontour.upload.stops import DuplicateNodeId

    fake = FakeNodes(latency_s=1e-3)    # lockstep: a cycle takes 1 ms of the fake clock
    _push_at(fake, 200, [(0.05 + 0.1 * i, proto.Heartbeat(2, 5)) for i in range(60)])   # operational, like 2
    with pytest.raises(DuplicateNodeId, match=r"node 2 \(robot B\) sent \d+ heartbeats in") as info:
        streamed_watched(fake, 4000, realtime=realtime)
    assert info.value.reason == "duplicate_node_id" and "node id 2 (a duplicate node id)" in str(info.value)
    assert 200 < info.value.cycle < 200 + 2000, info.value.cycle    # within 2 s of the fake's clock


@pytest.mark.parametrize("state,name", [(0x7F, "pre-operational"), (0x04, "stopped")])
def test_a_heartbeat_in_a_state_the_host_did_not_command_stops_the_run(state, name):
    from cocontour.upload.stops import DuplicateNodeId

    fake = FakeNodes(latency_s=1e-4)
    _push_at(fake, 100, [(0.0, proto.Heartbeat(1, state))])
    with pytest.raises(DuplicateNodeId, match=rf"node 1 \(robot A\) sent a heartbeat in NMT state {name} "
                                              rf"\(0x{state:02X}\) after its feedback showed it operational"):
        streamed_watched(fake, 300)
    # before the node's first feedback a pre-operational heartbeat is its own, sent before NMT start
    fake = FakeNodes(latency_s=1e-4)
    orig = fake.send

    def send(cob, data):
        if cob == proto.SYNC_COB_ID and fake.k == 0:
            fake._push(0.0, *proto.encode(proto.Heartbeat(1, 0x7F)))
        orig(cob, data)
    fake.send = send
    streamed_watched(fake, 300)
