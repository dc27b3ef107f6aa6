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
                        sink=lambda k, q, st: rows.append((k, q.copy(), st.copy())))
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
    assert win._q.shape == (WINDOW, 4)
    with pytest.raises(AttributeError):
        _ = win.qs
