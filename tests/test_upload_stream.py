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


def test_lockstep_sends_the_next_sync_only_after_both_feedbacks():
    fake = FakeNodes(latency_s=0.2)      # each feedback 200 ms late
    col, _, _ = streamed(fake, 5)
    sync_times = [t for t, cob, _ in fake.sent if cob == proto.SYNC_COB_ID]
    assert np.all(np.diff(sync_times) >= 0.2 - 1e-9)
    assert col.lost() == 0


def test_lockstep_timeout_names_the_node_and_cycle():
    fake = FakeNodes(silent_from={2: 300})
    with pytest.raises(BusError, match=r"no feedback from node 2 \(robot B\) for cycle 300 "
                                       r"\(SYNC counter 61, cycle nibble 13\) within 0.5 s on vcan0"):
        streamed(fake, 1000, timeout_s=0.5)


def test_lockstep_partial_run_keeps_what_came():
    fake = FakeNodes(silent_from={1: 30})
    codec = proto.codec()
    col = Collector(100, (1, 2), codec)
    start_nodes(fake, col, wait_for_nodes(fake, col, 1.0, "vcan0", clock=fake.clock))
    with pytest.raises(BusError, match="node 1 \\(robot A\\) for cycle 30"):
        stream_lockstep(fake, col, build_setpoints(codec, plan_raws(100), (1, 2)),
                        0.1, "vcan0", clock=fake.clock)
    assert col.sent == 31 and col.received == [30, 31] and col.lost() == 1
    assert np.all(col.statuses[30] == [-1, 0])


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
