"""upload/collector.py: feedback matched to its cycle, strays and duplicates, flags, the window."""

from __future__ import annotations

import numpy as np
import pytest

from cocontour.link import proto
from cocontour.upload.collector import WINDOW, Collector
from cocontour.upload.setpoints import build_setpoints
from cocontour.upload.stream import stream_realtime
from cocontour.upload.summary import summary
from cocontour.upload.watch import start_nodes, wait_for_nodes
from fakes import FakeNodes, plan_raws, streamed


def test_late_and_repeated_feedback_is_not_taken_for_the_current_cycle():
    fake = FakeNodes()
    col, raws, _ = streamed(fake, 20)
    # A stale frame carrying cycle 5's nibble again must not overwrite cycle 4.
    before = col.qs.copy()
    col.on_frame(*proto.encode(proto.Feedback(1, 0, 0, proto.feedback_cycle(proto.sync_counter(4)), 15)))
    assert col.duplicates == [1, 0]
    np.testing.assert_array_equal(col.qs, before)


def test_feedback_before_any_sync_is_a_stray():
    col = Collector(3, (1, 2), proto.codec())
    col.on_frame(*proto.encode(proto.Feedback(1, 0, 0, 1, 0)))
    assert col.strays == 1 and col.received == [0, 0]


def test_status_bits_are_counted_per_node():
    col = Collector(16, (1, 2), proto.codec())
    col.sent = 16
    for k in range(16):
        c = proto.feedback_cycle(proto.sync_counter(k))
        col.on_frame(*proto.encode(proto.Feedback(1, 0, 0, c, k)))        # every nibble 0..15
        col.on_frame(*proto.encode(proto.Feedback(2, 0, 0, c, 0)))
    assert col.flag_counts.tolist() == [[8, 8, 8, 8], [0, 0, 0, 0]]
    s = summary(col, 0.001, False, 0, None)
    assert s["status_flags"]["node_1"] == {"MISSED": 8, "REJECTED": 8, "LIMIT": 8, "FAULT": 8}


def test_window_collector_gives_the_same_rows_as_keeping_everything():
    def run(keep_all):
        rows = []
        fake = FakeNodes(drop=lambda node, k: (node, k % 37) in ((1, 3), (2, 11)), latency_s=0.0035)
        codec = proto.codec()
        col = Collector(700, (1, 2), codec, keep_all=keep_all,
                        sink=lambda k, q, st: rows.append((k, np.array(q), np.array(st))))
        start_nodes(fake, col, wait_for_nodes(fake, col, 5.0, "vcan0", clock=fake.clock),
                    clock=fake.clock)
        stream_realtime(fake, col, build_setpoints(codec, plan_raws(700), (1, 2)), 0.001, 1.0,
                        clock=fake.clock, node_timeout_s=None)
        col.finish()
        return col, rows

    full, rows_full = run(True)
    win, rows_win = run(False)
    assert [k for k, _, _ in rows_win] == list(range(700))
    for (k1, q1, s1), (k2, q2, s2) in zip(rows_full, rows_win):
        assert k1 == k2 and np.array_equal(s1, s2) and np.array_equal(q1, q2, equal_nan=True)
    assert win.lost() == full.lost() == 19 + 19 and win.received == full.received
    assert len(win._q) == WINDOW
    with pytest.raises(AttributeError):
        _ = win.qs


def test_feedback_short_path_equals_decode_and_on_frame():
    # The stream loop's Collector.feedback() decodes TPDO1 itself: it must agree with the
    # cantools decode of the DBC that on_frame() uses, on every field, for random frames,
    # and store exactly the fields encoded.
    rng = np.random.default_rng(7)
    codec = proto.codec()
    a, b = Collector(16, (1, 2), codec), Collector(16, (1, 2), codec)
    a.sent = b.sent = 16
    want_q, want_st, want_flags = np.empty((16, 4)), np.empty((16, 2), dtype=int), np.zeros((2, 4), dtype=int)
    for k in range(16):
        c = proto.feedback_cycle(proto.sync_counter(k))
        for node in (1, 2):
            j1, j2 = (int(v) for v in rng.integers(proto.RAW_MIN, proto.RAW_MAX + 1, 2))
            status = int(rng.integers(0, 16))
            cob, data = codec.encode(proto.Feedback(node, j1, j2, c, status))
            assert a.on_frame(cob, data) == proto.Feedback(node, j1, j2, c, status)   # the DBC's decode
            assert b.feedback(b.feedback_ids[cob], data) == status
            want_q[k, 2 * node - 2: 2 * node] = j1 / proto.RAW_PER_RAD, j2 / proto.RAW_PER_RAD
            want_st[k, node - 1] = status
            want_flags[node - 1] += [status >> bit & 1 for bit in range(4)]
    np.testing.assert_array_equal(a.qs, b.qs)
    np.testing.assert_array_equal(a.statuses, b.statuses)
    np.testing.assert_array_equal(b.qs, want_q)
    np.testing.assert_array_equal(b.statuses, want_st)
    assert a.flag_counts.tolist() == b.flag_counts.tolist() == want_flags.tolist()
    assert a.received == b.received == [16, 16]
    assert b.feedback(0, bytes(6)) == -1 and b.malformed == 1


def test_frames_of_the_hosts_own_ids_are_another_master_and_stop_a_streaming_run():
    from cocontour.upload.collector import ForeignFrame, check_frame
    from cocontour.upload.stops import SecondMaster

    col = Collector(3, (1, 2), proto.codec())
    frames = [proto.encode(f) for f in (proto.Sync(3), proto.Setpoint(1, 0, 0, 1), proto.Nmt(proto.NmtCommand.START, 0))]
    frames += [(0x302, bytes(4)), (0x601, bytes(8))]              # RPDO2 and an SDO request
    reasons = ["foreign_sync", "foreign_setpoint", "foreign_nmt", "foreign_controlwords", "foreign_sdo"]
    for (cob, data), reason in zip(frames, reasons):
        got = col.on_frame(cob, data)
        assert isinstance(got, ForeignFrame) and got.reason == reason and got.cob_id == cob
        check_frame(col, got, 0, "vcan0")                        # not streaming: counted only
    assert col.foreign_master == 5
    assert col.on_frame(0x603, bytes(8)) is None                  # an SDO request to some other node
    col.streaming = True
    with pytest.raises(SecondMaster, match=r"sent the controlwords \(RPDO2\) of node 2 \(0x302#00000000\)") as e:
        check_frame(col, col.on_frame(0x302, bytes(4)), 7, "vcan0")
    assert e.value.reason == "foreign_controlwords" and e.value.cycle == 7
