"""upload/summary.py: the bus loads, the summary of a run and its printout."""

from __future__ import annotations

import pytest

from cocontour.link import proto
from cocontour.upload.collector import Collector
from cocontour.upload.setpoints import build_setpoints
from cocontour.upload.stream import stream_lockstep
from cocontour.upload.summary import bus_load, nominal_bus_load, print_summary, summary
from cocontour.upload.watch import start_nodes, wait_for_nodes
from fakes import FakeNodes, plan_raws


def test_bus_load_counts_the_cycle_frames_and_what_else_was_seen():
    col = Collector(1000, (1, 2), proto.codec())
    col.sent = 1000
    assert bus_load(col, 0.001) == pytest.approx((5.0, 0.585))
    col.streaming = True
    for _ in range(10):                       # 10 TPDO2s per node, 3 heartbeats per 100 ms
        for n in (1, 2):
            col.on_frame(*proto.encode(proto.Status(n, 5, 0, 0, 0, 0)))
            col.on_frame(*proto.encode(proto.Heartbeat(n, 5)))
        col.on_frame(*proto.encode(proto.HostHeartbeat()))
    frames, load = bus_load(col, 0.001)
    assert frames == pytest.approx(5.05)
    assert round(100 * load, 1) == 59.0       # proto/README.md's figure


def test_a_node_leaving_operational_mid_run_is_reported(capsys):
    col = Collector(10, (1, 2), proto.codec())
    col.heartbeats = {1: 127, 2: 127}
    col.streaming, col.sent = True, 1
    col.on_frame(*proto.encode(proto.Heartbeat(1, 5)))          # the start taking effect
    col.sent = 7
    col.on_frame(*proto.encode(proto.Heartbeat(1, 0)))          # a reset: boot-up
    s = summary(col, 0.001, False, 0, None)
    assert s["nmt_states_seen"] == [{"node": 1, "state": 5, "after_cycles": 1},
                                    {"node": 1, "state": 0, "after_cycles": 7}]
    print_summary(s, col, 0.001)
    out = capsys.readouterr().out
    assert "node 1 reported NMT state boot-up after 7 cycles" in out
    assert "state operational" not in out


def test_nominal_bus_load_is_the_protocols_design_figure():
    # proto/README.md: 585 bits per cycle, 59.0 % with TPDO2s and heartbeats, at Ts = 1 ms
    frames, load = nominal_bus_load(0.001)
    assert frames == pytest.approx(5 + 0.02 + 0.03)
    assert load == pytest.approx((65 + 2 * 135 + 2 * 125 + 2 * 135 / 100 + 3 * 65 / 100) / 1000)
    assert load < 0.60


def test_nominal_bus_load_of_the_standard_pdos():
    # SYNC (1 byte), 2 target RPDOs and 2 position TPDOs (8 bytes), 2 statusword TPDOs (4), every cycle
    frames, load = nominal_bus_load(0.001, standard=True)
    assert frames == pytest.approx(7 + 0.03)
    assert load == pytest.approx((65 + 4 * 135 + 2 * 95 + 3 * 65 / 100) / 1000)   # 79.7 %


def test_summary_lists_the_flagged_cycles(capsys):
    fake = FakeNodes(drop=lambda node, k: False)
    codec = proto.codec()
    col = Collector(40, (1, 2), codec, keep_all=False)
    start_nodes(fake, col, wait_for_nodes(fake, col, 5.0, "vcan0", clock=fake.clock), clock=fake.clock)
    sps = build_setpoints(codec, plan_raws(40), (1, 2))
    for k in (3, 17, 18):                              # corrupt B's CRC; the fake node drops it
        a, b = sps[k]
        sps[k] = (a, b[:7] + bytes([b[7] ^ 1]))
    orig = fake.send

    def send(cob, data):
        if cob == 0x202 and not proto.decode(cob, data).crc_ok:
            fake.sent.append((fake.clock.now, cob, data))
            return
        orig(cob, data)
    fake.send = send
    stream_lockstep(fake, col, sps, 1.0, "vcan0", clock=fake.clock)
    col.finish()
    s = summary(col, 0.001, False, 0, None)
    assert s["flagged_cycles"] == {"node_1": {}, "node_2": {"MISSED": [3, 17, 18]}}
    print_summary(s, col, 0.001)
    assert "    MISSED at cycles 3, 17, 18" in capsys.readouterr().out
