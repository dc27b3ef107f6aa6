"""upload/configure.py and --pdo standard, on FakeNodes (tests/fakes.py): the SDO
configuration of each node before the first SYNC, the error of a write a node
refuses, and a run streamed as standard CSP. The same against the real
firmware is in tests/test_e2e_vcan.py (test_standard_pdo_*)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cocontour.core.errors import BusError, InputError
from cocontour.files.planio import read_plan, read_run
from cocontour.core.servo import simulate
from cocontour.link import bus as bus_module, eds, proto
from cocontour.upload import run as upload_run
from cocontour.upload.configure import ConfigError, writes
from cocontour.upload.setpoints import build_standard_setpoints
from cocontour.upload.stops import NodeFault
from fakes import FakeNodes
import test_upload_run
from test_upload_run import on_fake, upload_args

plan_file = test_upload_run.plan_file     # the fixture: a 300-cycle plan of the default cell


def sdo_writes(fake: FakeNodes, node: int) -> list[tuple[int, int, int]]:
    """(index, sub, value) of every expedited SDO write the host sent this node, in order."""
    out = []
    for _, cob, d in fake.sent:
        if cob == 0x600 + node and d[0] in (0x23, 0x27, 0x2B, 0x2F):
            size = 4 - (d[0] >> 2 & 3)
            out.append((int.from_bytes(d[1:3], "little"), d[3], int.from_bytes(d[4:4 + size], "little")))
    return out


# The firmware's own defaults (firmware/src/od.c od_pdo_defaults), written out here by hand:
# RPDO1 0x2010:1, 0x2010:2 (24 bits), 0x2011, 0x2012 (8); TPDO1 0x2000:1, :2 (24), 0x2001 (8);
# TPDO2 0x2020:1, :2 (8), :3..5 (16) every 100th SYNC; RPDO2 0x6040, 0x6840 (16), type 255.
PROTECTED_NODE_2 = [
    (0x1006, 0, 0), (0x1019, 0, 240), (0x1006, 0, 1000), (0x1017, 0, 100), (0x1016, 1, 0x007F01F4),
    (0x1400, 1, 0x80000202), (0x1600, 0, 0), (0x1600, 1, 0x20100118), (0x1600, 2, 0x20100218),
    (0x1600, 3, 0x20110008), (0x1600, 4, 0x20120008), (0x1600, 0, 4), (0x1400, 2, 1), (0x1400, 1, 0x202),
    (0x1401, 1, 0x80000302), (0x1601, 0, 0), (0x1601, 1, 0x60400010), (0x1601, 2, 0x68400010),
    (0x1601, 0, 2), (0x1401, 2, 255), (0x1401, 1, 0x302),
    (0x1800, 1, 0xC0000182), (0x1A00, 0, 0), (0x1A00, 1, 0x20000118), (0x1A00, 2, 0x20000218),
    (0x1A00, 3, 0x20010008), (0x1A00, 0, 3), (0x1800, 2, 1), (0x1800, 1, 0x40000182),
    (0x1801, 1, 0xC0000282), (0x1A01, 0, 0), (0x1A01, 1, 0x20200108), (0x1A01, 2, 0x20200208),
    (0x1A01, 3, 0x20200310), (0x1A01, 4, 0x20200410), (0x1A01, 5, 0x20200510), (0x1A01, 0, 5),
    (0x1801, 2, 100), (0x1801, 1, 0x40000282),
    (0x6060, 0, 8), (0x6860, 0, 8),
]


def test_the_protected_configuration_is_the_firmware_default_written_by_the_cia301_procedure():
    assert [(w.index, w.sub, w.value) for w in writes(2, "protected", 1000)] == PROTECTED_NODE_2


def test_the_standard_configuration_maps_the_cia402_objects():
    got = [(w.index, w.sub, w.value) for w in writes(1, "standard", 2000, host_timeout_ms=3000)]
    assert got[:5] == [(0x1006, 0, 0), (0x1019, 0, 240), (0x1006, 0, 2000), (0x1017, 0, 100),
                       (0x1016, 1, 0x007F0BB8)]
    by_pdo = {}
    for index, sub, value in got:
        if 0x1600 <= index <= 0x1A01 and sub >= 1:
            by_pdo.setdefault(index, []).append(value)
    assert by_pdo[0x1600] == [0x607A0020, 0x687A0020]
    assert by_pdo[0x1A00] == [0x60640020, 0x68640020]
    assert by_pdo[0x1A01] == [0x60410010, 0x68410010]
    assert (0x1800, 2, 1) in got and (0x1801, 2, 1) in got    # both TPDOs at every SYNC
    assert got[-2:] == [(0x6060, 0, 8), (0x6860, 0, 8)]


def test_every_written_object_is_in_the_eds_as_writable_with_its_size():
    data = eds.load()
    for mode in ("protected", "standard"):
        for w in writes(1, mode, 1000):
            entry = data.entry(w.index, w.sub)
            assert entry.access == "rw", (hex(w.index), w.sub)
            assert 0 <= w.value < 1 << (8 * entry.size)


def test_run_configures_both_nodes_after_their_reset_and_before_the_nmt_start(tmp_path, plan_file):
    fake = FakeNodes()
    assert upload_run.run(upload_args(plan_file, tmp_path / "run.csv"), **on_fake(fake)) == 0
    for node in (1, 2):
        expected = [(i, s, v + (node - 2 if i in (0x1400, 0x1401, 0x1800, 0x1801) and s == 1 else 0))
                    for i, s, v in PROTECTED_NODE_2]
        assert sdo_writes(fake, node)[:len(expected)] == expected
    sent = [(cob, d) for _, cob, d in fake.sent]
    reset = max(i for i, (cob, d) in enumerate(sent) if cob == 0 and d[0] == 0x81)
    start = min(i for i, (cob, d) in enumerate(sent) if cob == 0 and d[0] == 0x01)
    config = [i for i, (cob, d) in enumerate(sent) if cob in (0x601, 0x602) and d[1:3] == b"\x06\x10"]
    assert reset < config[0] and config[-1] < start
    reads_ip = [i for i, (cob, d) in enumerate(sent) if cob in (0x601, 0x602) and d[0] == 0x40
                and d[1:3] in (b"\xc2\x60", b"\xc2\x68")]
    assert len(reads_ip) == 8 and max(reads_ip) < start     # both axes' :1 and :2, both nodes


def test_a_refused_mapping_is_a_named_error_before_any_sync(tmp_path, plan_file, capsys):
    fake = FakeNodes(refuse={(2, 0x1600, 1): 0x06040041})
    out = tmp_path / "run.csv"
    with pytest.raises(ConfigError) as err:
        upload_run.run(upload_args(plan_file, out, pdo="standard"), **on_fake(fake))
    msg = str(err.value)
    assert msg.startswith("node 2 (robot B): SDO write of 0x1600:1 (RPDO1 mapping parameter: Mapped object 1) "
                          "= 1618608160 (0x607A0020) for --pdo standard aborted with 0x06040041 "
                          "(object cannot be mapped to the PDO)"), msg
    assert "--pdo protected" in msg
    assert not any(cob == proto.SYNC_COB_ID for _, cob, _ in fake.sent)
    assert not any(cob == 0 and d[0] == 0x01 for _, cob, d in fake.sent)      # never NMT started
    assert not out.exists() and not out.with_suffix(".json").exists()
    assert fake.closed
    full = [(w.index, w.sub, w.value) for w in writes(1, "standard", 1000)]
    assert sdo_writes(fake, 1)[:len(full)] == full   # node 1 was configured first, in full
    assert sdo_writes(fake, 2)[-1] == (0x1600, 1, 0x607A0020)   # nothing written after the refusal...
    assert not any(cob == 0x602 and d[0] == 0x2B and d[1:3] == b"\x40\x60" for _, cob, d in fake.sent)  # ...nor enabled


def test_a_node_at_another_cycle_period_is_named_with_the_fix(tmp_path, plan_file):
    fake = FakeNodes(refuse={(1, 0x1006, 0): 0x06090030})

    def refuse_only_ts(original=fake._sdo):
        def sdo(n, data):
            value = int.from_bytes(data[4:8], "little")
            if n == 1 and data[1:3] == b"\x06\x10" and value == 0:
                fake.od[n][(0x1006, 0)] = 0          # 0 is accepted, Ts is not
                fake._push(0.0, 0x581, bytes([0x60]) + data[1:4] + bytes(4))
                return
            original(n, data)
        return sdo

    fake._sdo = refuse_only_ts()
    with pytest.raises(ConfigError, match=r"^node 1 \(robot A\): SDO write of 0x1006:0 \(Communication cycle "
                                          r"period\) = 1000 \(0x000003E8\).*0x06090030 \(invalid value for "
                                          r"parameter\).*--ts-us 1000"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv"), **on_fake(fake))


def test_an_interpolation_period_other_than_the_plans_ts_is_refused(tmp_path, plan_file):
    fake = FakeNodes(ip_period=(2, -3))
    with pytest.raises(ConfigError, match=r"node 1 \(robot A\): its interpolation time period 0x60C2.*"
                                          r"is 0.002 s, not the plan's Ts = 0.001 s"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv"), **on_fake(fake))
    assert not any(cob == proto.SYNC_COB_ID for _, cob, _ in fake.sent)


def test_a_silent_node_during_the_configuration_is_named(tmp_path, plan_file):
    fake = FakeNodes()
    original = fake._sdo

    def sdo(n, data):
        if not (n == 2 and data[1:3] == b"\x17\x10"):       # node 2 never answers 0x1017
            original(n, data)

    fake._sdo = sdo
    with pytest.raises(ConfigError, match=r"node 2 \(robot B\): SDO write of 0x1017:0 \(Producer heartbeat "
                                          r"time\) = 100 .*no answer within"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv"), **on_fake(fake))


@pytest.mark.parametrize("kw,words", [
    ({"pdo": "standard", "window": 8}, "--window 8 with --pdo standard"),
    ({"host_timeout_ms": 0}, "--host-timeout-ms 0"),
    ({"bitrate": 0}, "--bitrate 0"),
])
def test_options_that_cannot_work_are_refused_before_the_bus_is_opened(tmp_path, plan_file, kw, words):
    with pytest.raises(InputError, match=words):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv", **kw),
                       open_bus=lambda *a, **k: pytest.fail("bus opened"))


def test_standard_setpoints_are_the_targets_as_int32():
    raws = np.array([[1, -2, 3_000_000, -(1 << 23)], [0, 7, -8, 9]])
    sp = build_standard_setpoints(raws)
    a, b = sp[0]
    assert a == (1).to_bytes(4, "little", signed=True) + (-2).to_bytes(4, "little", signed=True)
    assert b == (3_000_000).to_bytes(4, "little", signed=True) + (-(1 << 23)).to_bytes(4, "little", signed=True)
    assert len(sp) == 2 and sp[-1][1] == (-8).to_bytes(4, "little", signed=True) + (9).to_bytes(4, "little")


@pytest.mark.parametrize("realtime", [False, True])
def test_a_standard_run_gives_the_protected_runs_joints(tmp_path, plan_file, realtime):
    """Both runs are the same joints, column for column: the fake's eq. (8) servo driven by
    the quantised plan (within a quantum of the reference model), whatever the PDO layout."""
    extra = {"realtime": True} if realtime else {}
    runs = {}
    for mode in ("protected", "standard"):
        fake = FakeNodes()
        out = tmp_path / f"{mode}.csv"
        assert upload_run.run(upload_args(plan_file, out, pdo=mode, **extra), **on_fake(fake)) == 0
        runs[mode] = read_run(out)
        if mode == "standard":
            assert fake.standard(1) and fake.standard(2)
            rpdo = [d for _, cob, d in fake.sent if cob == 0x201]
            assert len(rpdo) == 300 and all(len(d) == 8 for d in rpdo)
            meta = json.loads(out.with_suffix(".json").read_text())
            assert meta["pdo"] == "standard" and meta["complete"] is True
            assert meta["summary"]["window"] == (None if realtime else 1)
    plan = read_plan(plan_file)
    cell = plan.cell
    want = simulate(proto.quantise_array(plan.qs) / proto.RAW_PER_RAD, cell.kp_1_s, cell.kv_1_s, cell.ts_s)
    assert np.array_equal(runs["protected"].qs, runs["standard"].qs)
    for mode, run in runs.items():
        assert np.max(np.abs(run.qs - want)) <= proto.QUANTUM_RAD, mode
        assert np.all(run.statuses == 0), mode


def test_a_fault_in_standard_mode_stops_the_run_on_the_statusword(tmp_path, plan_file):
    fake = FakeNodes(fault_from={1: (40, 0x8250)})
    out = tmp_path / "run.csv"
    with pytest.raises(NodeFault, match=r"^node 1 \(robot A\) reported a statusword not following its targets"):
        upload_run.run(upload_args(plan_file, out, pdo="standard"), **on_fake(fake))
    run = read_run(out)
    assert run.statuses[40, 0] == proto.StatusBit.FAULT and np.all(run.statuses[:40] == 0)


def test_an_unknown_interface_is_a_clear_error():
    with pytest.raises(BusError, match=r"--interface nope: python-can has no such interface; it knows .*socketcan"):
        bus_module.open_bus("can0", None, interface="nope")


def test_an_interface_without_its_driver_is_a_clear_error():
    # pcan needs the PCAN-Basic library, absent here: python-can raises an OSError
    with pytest.raises(BusError, match=r"cannot open python-can interface 'pcan' channel 'PCAN_USBBUS1' at "
                                       r"--bitrate 500000: .*only --interface socketcan is tested"):
        bus_module.open_bus("PCAN_USBBUS1", None, interface="pcan", bitrate=500000)


def test_the_python_can_path_sends_receives_filters_and_logs(tmp_path):
    """PythonCanBus on python-can's in-process "virtual" interface, a second virtual bus as the peer."""
    import can

    log = tmp_path / "run.log"
    host = bus_module.open_bus("cctest", log, interface="virtual", bitrate=1_000_000)
    peer = can.Bus(interface="virtual", channel="cctest")
    try:
        host.listen([0x181])
        host.send(0x201, b"\x01\x02")
        got = peer.recv(1.0)
        assert got is not None and (got.arbitration_id, bytes(got.data)) == (0x201, b"\x01\x02")
        peer.send(can.Message(arbitration_id=0x182, data=b"\x09", is_extended_id=False))   # filtered out
        peer.send(can.Message(arbitration_id=0x181, data=b"\x07\x08", is_extended_id=False))
        frames = host.recv_many(1.0)
        assert [(f.cob_id, f.data) for f in frames] == [(0x181, b"\x07\x08")]
        assert host.recv(0.05) is None and host.dropped_frames() == 0
        host.start_heartbeat()
        beats = [peer.recv(1.0) for _ in range(3)]
        assert all(m is not None and m.arbitration_id == 0x77F and bytes(m.data) == b"\x05" for m in beats)
    finally:
        host.close()
        peer.shutdown()
    lines = log.read_text().splitlines()
    assert any(" cctest 201#0102 T" in line for line in lines)
    assert any(" cctest 181#0708 R" in line for line in lines)
    assert not any("#09" in line for line in lines)


def test_the_cli_names_an_unknown_interface_without_a_traceback(tmp_path, plan_file, capsys):
    from cocontour.cli import main

    out = tmp_path / "run.csv"
    assert main(["upload", str(plan_file), "--interface", "nope", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: --interface nope: python-can has no such interface") and "Traceback" not in err
    assert not out.exists()


# --- node ids from the cell file ----------------------------------------------------------------

def cell_with_ids(a, b):
    from cocontour.files.cell_file import cell_from_dict, load_cell

    d = load_cell(None).to_dict()
    for key, node in (("robot_a", a), ("robot_b", b)):
        if node is not None:
            d[key]["node_id"] = node
    return cell_from_dict(d, "test cell")


def test_a_cell_without_node_ids_has_the_defaults_1_and_2():
    from cocontour.files.cell_file import load_cell

    cell = load_cell(None)
    assert cell.node_ids == (1, 2) and "node_id" not in cell.to_dict()["robot_a"]
    assert cell_with_ids(7, None).node_ids == (7, 2)
    assert cell_with_ids(5, 9).to_dict()["robot_b"]["node_id"] == 9


@pytest.mark.parametrize("a,b,words", [
    (0, None, r"\[robot_a\]: key 'node_id' must be a CANopen node id 1..126"),
    (None, 127, r"\[robot_b\]: key 'node_id' must be .*got 127"),
    (2, None, "robot_a and robot_b both have node_id 2"),
    ("1", None, r"\[robot_a\]: key 'node_id' must be .*got '1'"),
])
def test_bad_node_ids_in_a_cell_are_named(a, b, words):
    with pytest.raises(InputError, match=words):
        cell_with_ids(a, b)


def test_upload_takes_the_node_ids_from_the_plans_cell(tmp_path):
    from cocontour.core import contour
    from cocontour.files.planio import write_plan

    cell = cell_with_ids(5, 9)
    n = 50
    qs = np.array(cell.start_q_rad) + 1e-4 * np.sin(np.arange(n)[:, None] / 9.0 * np.array([1, 2, 3, 4]))
    plan = tmp_path / "plan.csv"
    write_plan(plan, np.arange(n) * cell.ts_s, qs, {"cell": cell.to_dict(), "contour": contour.s_curve(0.01).spec})
    fake = FakeNodes(nodes=(5, 9))
    out = tmp_path / "run.csv"
    assert upload_run.run(upload_args(plan, out), **on_fake(fake)) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["nodes"] == {"A": 5, "B": 9} and meta["complete"] is True
    assert sdo_writes(fake, 5)[:1] == [(0x1006, 0, 0)] and (0x1400, 1, 0x209) in sdo_writes(fake, 9)
    # an option still wins over the cell
    with pytest.raises(InputError, match="would both be node 9"):
        upload_run.run(upload_args(plan, out, node_a=9), open_bus=lambda *a, **k: pytest.fail("bus opened"))


def test_a_bitrate_on_socketcan_is_passed_on_and_said_to_be_the_interfaces_own(tmp_path, plan_file, capsys):
    fake = FakeNodes()
    fake.gated = True
    fake.follow_servo(25.0, 150.0, 1e-3)
    got = {}

    def open_bus(channel, log_path, **kw):
        got.update(kw)
        return fake

    assert upload_run.run(upload_args(plan_file, tmp_path / "run.csv", bitrate=500000),
                          open_bus=open_bus, clock=fake.clock) == 0
    assert got == {"interface": "socketcan", "bitrate": 500000}
    assert "--bitrate 500000 is not applied to a SocketCAN channel" in capsys.readouterr().err


@pytest.mark.parametrize("gains,words", [
    ((30.0, 150.0, 1e-3), r"node 1 \(robot A\) runs Kp = 30 1/s \(0x2030\), the plan was made for Kp = 25 .* --kp 25"),
    ((25.0, 100.0, 1e-3), r"runs Kv = 100 1/s \(0x2031\).* --kv 150"),
    ((25.0, 150.0, 2e-3), r"runs Ts = 0.002 s \(0x2032\).* --ts-us 1000"),
])
def test_a_node_with_other_gains_than_the_plans_is_refused_before_any_sync(tmp_path, plan_file, gains, words):
    fake = FakeNodes()
    port = on_fake(fake)
    fake.set_gains(*gains)                          # the node was started with other gains
    with pytest.raises(ConfigError, match=words):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv"), **port)
    assert not any(cob == proto.SYNC_COB_ID for _, cob, _ in fake.sent)
    assert not (tmp_path / "run.csv").exists()


def test_real32_reads_as_ieee_single():
    from cocontour.upload.configure import real32

    assert real32(0x41C80000) == 25.0 and real32(0x43160000) == 150.0
    assert real32(0x3A83126F) == pytest.approx(1e-3, rel=1e-7)
