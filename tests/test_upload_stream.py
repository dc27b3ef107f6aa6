"""upload/stream.py: the lockstep and realtime loops, and the progress line, on FakeNodes."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from cocontour.core.errors import BusError
from cocontour.link import proto
from cocontour.upload.collector import Collector
from cocontour.upload.setpoints import build_setpoints
from cocontour.upload.stream import Progress, stream_lockstep
from cocontour.upload.summary import summary
from cocontour.upload.watch import start_nodes, wait_for_nodes
from fakes import FakeClock, FakeNodes, plan_raws, streamed


def test_lockstep_streams_every_cycle_in_order_across_the_counter_wrap():
    fake = FakeNodes()
    col, raws, _ = streamed(fake, 500)
    assert col.sent == 500 and col.lost() == 0 and col.received == [500, 500]
    np.testing.assert_array_equal(np.rint(col.qs / 5e-7).astype(int), raws)   # y_k = u_k
    assert np.all(col.statuses == 0)
    frames = [f for f in fake.sent_frames() if not isinstance(f, proto.Nmt)]
    assert len(frames) == 3 * 500
    for k in range(500):
        a, b, sync = frames[3 * k: 3 * k + 3]
        c = k % 240 + 1
        assert (a.node, b.node, a.counter, b.counter, sync.counter) == (1, 2, c, c, c)
        assert (a.joint1_raw, a.joint2_raw, b.joint1_raw, b.joint2_raw) == tuple(raws[k])
    assert [f.counter for f in frames[2::3]][238:242] == [239, 240, 1, 2]


@pytest.mark.parametrize("window", [1, 3, 15])
def test_lockstep_sends_cycle_k_only_after_both_feedbacks_of_cycle_k_minus_window(window):
    fake = FakeNodes(latency_s=0.2)      # each feedback 200 ms late
    col, raws, _ = streamed(fake, 40, window=window)
    sync_times = np.array([t for t, cob, _ in fake.sent if cob == proto.SYNC_COB_ID])
    assert np.all(sync_times[window:] - sync_times[:-window] >= 0.2 - 1e-9)   # never more in flight
    assert np.all(sync_times[:window] == sync_times[0])                         # and no fewer
    assert col.lost() == 0
    np.testing.assert_array_equal(np.rint(col.qs / 5e-7).astype(int), raws)


def test_lockstep_refuses_a_window_the_cycle_nibble_cannot_tell_apart():
    with pytest.raises(ValueError, match="1 .. 15 cycles"):
        streamed(FakeNodes(), 5, window=16)


def test_lockstep_timeout_names_the_node_and_cycle():
    fake = FakeNodes(silent_from={2: 300})
    with pytest.raises(BusError, match=r"no feedback from node 2 \(robot B\) for cycle 300 "
                                       r"\(SYNC counter 61, cycle nibble 13\) within 0.5 s on vcan0"):
        streamed(fake, 1000, timeout_s=0.5)


@pytest.mark.parametrize("window", [1, 4])
def test_lockstep_partial_run_keeps_what_came(window):
    fake = FakeNodes(silent_from={1: 30})
    codec = proto.codec()
    col = Collector(100, (1, 2), codec)
    start_nodes(fake, col, wait_for_nodes(fake, col, 1.0, "vcan0", clock=fake.clock))
    with pytest.raises(BusError, match="node 1 \\(robot A\\) for cycle 30"):
        stream_lockstep(fake, col, build_setpoints(codec, plan_raws(100), (1, 2)),
                        0.1, "vcan0", clock=fake.clock, window=window)
    n = 30 + window
    assert col.sent == n and col.received == [30, n] and col.lost() == window
    assert np.all(col.statuses[30:n] == [-1, 0])


def test_missed_setpoint_is_flagged():
    fake = FakeNodes()
    codec = proto.codec()
    col = Collector(3, (1, 2), codec)
    start_nodes(fake, col, wait_for_nodes(fake, col, 1.0, "vcan0", clock=fake.clock))
    sps = build_setpoints(codec, plan_raws(3), (1, 2))
    sps[1] = (sps[1][0], sps[1][1][:7] + bytes([sps[1][1][7] ^ 0xFF]))   # corrupt B's CRC...
    orig_send = fake.send

    def send(cob, data):            # ...and let the fake node drop it, as the firmware would
        if cob == 0x202 and not proto.decode(cob, data).crc_ok:
            fake.sent.append((fake.clock.now, cob, data))
            return
        orig_send(cob, data)

    fake.send = send
    stream_lockstep(fake, col, sps, 1.0, "vcan0", clock=fake.clock)
    assert col.statuses.tolist() == [[0, 0], [0, 1], [0, 0]]
    assert summary(col, 0.001, False, 0, None)["status_flags"]["node_2"]["MISSED"] == 1


def test_realtime_paces_syncs_at_absolute_deadlines():
    fake = FakeNodes(latency_s=0.0035)           # feedback 3.5 cycles late: still matched right
    col, raws, late = streamed(fake, 600, realtime=True, ts_s=0.001)
    syncs = np.array([t for t, cob, _ in fake.sent if cob == proto.SYNC_COB_ID])
    np.testing.assert_allclose(syncs - syncs[0], np.arange(600) * 0.001, atol=1e-9)
    assert late == 0 and col.lost() == 0
    np.testing.assert_array_equal(np.rint(col.qs / 5e-7).astype(int), raws)


def test_realtime_counts_lost_cycles():
    fake = FakeNodes(drop=lambda node, k: node == 2 and k % 10 == 3)
    col, _, _ = streamed(fake, 100, realtime=True)
    assert col.lost() == 10 and col.received == [100, 90]
    assert np.all(col.statuses[3::10, 1] == -1)
    assert np.all(np.isnan(col.qs[3::10, 2:]))


def test_progress_prints_about_ten_lines(capsys):
    clock = FakeClock()
    col = Collector(1000, (1, 2), proto.codec())
    prog = Progress(1000, stream=sys.stderr, clock=clock)
    for k in range(1, 1001):
        clock.now += 1e-4
        prog(k, col)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 10 and lines[-1].startswith("upload: cycle 1000/1000 (100 %)")


def test_progress_prints_every_two_seconds_when_slow(capsys):
    clock = FakeClock()
    col = Collector(100, (1, 2), proto.codec())
    prog = Progress(100, stream=sys.stderr, clock=clock)
    for k in range(1, 6):
        clock.now += 1.0
        prog(k, col)
    assert len(capsys.readouterr().err.splitlines()) == 2


def test_a_host_that_was_not_scheduled_reads_its_queue_before_any_verdict():
    # The host stops for 3 s right after it sent SYNC 10 (SIGSTOP, a busy machine): the
    # feedback is queued meanwhile. Reading it is the first thing after the stop.
    fake = FakeNodes()
    orig = fake.send

    def send(cob, data):
        orig(cob, data)
        if cob == proto.SYNC_COB_ID and fake.k == 11:
            fake.clock.now += 3.0
    fake.send = send
    col, raws, _ = streamed(fake, 40, timeout_s=1.0)
    assert col.lost() == 0 and col.received == [40, 40]


def test_a_wait_the_host_overslept_does_not_count_toward_the_timeout():
    # A read that should have waited up to 1 s comes back after 3 s with nothing (the
    # host was not scheduled before the node answered): not a feedback timeout.
    fake = FakeNodes(latency_s=0.05)
    orig = fake.recv_many
    state = {"stalled": False}

    def recv_many(timeout_s):
        if fake.k == 20 and not state["stalled"] and timeout_s > 0:
            state["stalled"] = True
            fake.clock.now += 3.0 - 0.05        # nothing read, and the feedback not yet sent
            fake.queue = [(t + 3.0, c, d) for t, c, d in fake.queue]
            return []
        return orig(timeout_s)
    fake.recv_many = recv_many
    col, _, _ = streamed(fake, 40, timeout_s=1.0)
    assert state["stalled"] and col.lost() == 0


def test_a_real_silence_is_still_a_feedback_timeout_after_a_stall():
    fake = FakeNodes(silent_from={2: 20})
    orig = fake.recv_many

    def recv_many(timeout_s):
        if fake.k == 21 and timeout_s > 0 and not getattr(fake, "stalled", False):
            fake.stalled = True
            fake.clock.now += 3.0
            return []
        return orig(timeout_s)
    fake.recv_many = recv_many
    t0 = []
    with pytest.raises(BusError, match=r"node 2 \(robot B\) for cycle 20"):
        t0.append(fake.clock.now)
        streamed(fake, 40, timeout_s=1.0)
    assert fake.stalled


@pytest.mark.parametrize("window", [1, 8])
def test_a_node_that_was_not_scheduled_owes_no_feedback_until_it_runs_again(window):
    # Node 2 gets no CPU for 1.5 s (a busy guest): no heartbeat, no feedback. That is
    # longer than --timeout 1 s, shorter than --node-timeout 2 s: no verdict at all.
    clock = FakeClock()
    t0 = clock.now
    fake = FakeNodes(clock, latency_s=0.001, stall={2: (t0 + 0.02, t0 + 1.52)})
    fake.start_heartbeat()
    col, raws, _ = streamed(fake, 300, timeout_s=1.0, window=window, node_timeout_s=2.0)
    assert col.lost() == 0 and col.received == [300, 300]
    assert clock.now - t0 > 1.52                   # the stall was in the run
    np.testing.assert_array_equal(np.rint(col.qs / 5e-7).astype(int), raws)


def test_a_node_back_from_a_stall_owes_its_feedback_a_timeout_after_it_came_back():
    # Node 2 stalls 0.5 s at cycle ~50, then runs (heartbeats) but answers nothing more.
    clock = FakeClock()
    t0 = clock.now
    fake = FakeNodes(clock, latency_s=0.001, stall={2: (t0 + 0.05, t0 + 0.55)}, silent_from={2: 60})
    fake.start_heartbeat()
    with pytest.raises(BusError, match=r"no feedback from node 2 \(robot B\) for cycle 60 "):
        streamed(fake, 300, timeout_s=1.0, node_timeout_s=2.0)
    assert 1.55 <= clock.now - t0 < 1.8            # 1 s of it running after it came back at 0.55


def test_a_dead_node_is_still_named_when_no_host_heartbeat_lets_the_watch_judge():
    # No host heartbeats (the watch never calls a node lost without them): the feedback
    # timeout names the dead node once it was silent for the node timeout, with no hang.
    clock = FakeClock()
    t0 = clock.now
    fake = FakeNodes(clock, latency_s=0.001, dead_from={1: 40})
    with pytest.raises(BusError, match=r"no feedback from node 1 \(robot A\) for cycle 40 "):
        streamed(fake, 300, timeout_s=1.0, node_timeout_s=2.0)
    assert 2.0 <= clock.now - t0 < 2.3


def test_a_dead_node_is_lost_by_the_node_timeout_not_the_feedback_timeout():
    clock = FakeClock()
    t0 = clock.now
    fake = FakeNodes(clock, latency_s=0.001, dead_from={1: 40})
    fake.start_heartbeat()
    with pytest.raises(BusError, match=r"node 1 \(robot A\) lost: nothing of it .* for 2 s"):
        streamed(fake, 300, timeout_s=1.0, node_timeout_s=2.0)
    assert 2.0 <= clock.now - t0 < 2.3


@pytest.mark.parametrize("batched", [True, False], ids=["sendmmsg", "send"])
def test_a_burst_that_fails_part_way_counts_exactly_the_cycles_whose_sync_went_out(monkeypatch, batched):
    import socket

    from cocontour.link import frames, mmsg
    from cocontour.link.bus import CanBus

    if not batched:
        monkeypatch.setattr(mmsg, "SENDMMSG", None)

    def pair():
        host, peer = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        host.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1)    # the kernel's least: a few frames fit
        host.setblocking(False)
        return host, peer

    host, peer = pair()                       # how many frames fit
    fit = 0
    try:
        while fit < 1000:
            host.send(frames.pack(0x7FF, b""))
            fit += 1
    except BlockingIOError:
        pass
    host.close()
    peer.close()
    host, peer = pair()
    junk = 1 if (fit - 1) % 3 else 2          # queued first, so that the stream's burst stops mid-cycle
    for _ in range(junk):
        host.send(frames.pack(0x7FF, b""))
    codec = proto.codec()
    col = Collector(40, (1, 2), codec)
    bus = CanBus.over_socket(host, "vcan0")
    try:
        with pytest.raises(BusError, match="transmit queue stayed full"):
            stream_lockstep(bus, col, build_setpoints(codec, plan_raws(40), (1, 2)), 1.0, "vcan0",
                            window=15, node_timeout_s=None)
        peer.setblocking(False)
        records = []
        while True:
            try:
                records.append(peer.recv(frames.CANFD_MTU))
            except BlockingIOError:
                break
    finally:
        bus.close()
        peer.close()
    cobs = [frames.unpack(r)[0] for r in records[junk:]]
    assert len(cobs) == fit - junk and 0 < len(cobs) < 3 * 15 and len(cobs) % 3 != 0     # it stopped mid-cycle
    assert col.sent == cobs.count(proto.SYNC_COB_ID) == len(cobs) // 3
