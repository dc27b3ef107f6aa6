"""upload/run.py: `cocontour upload` as run(args), on FakeNodes and its clock in place of
the bus and time.monotonic."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import pytest

from cocontour.core.errors import BusError, InputError
from cocontour.files.planio import read_run
from cocontour.link import cia402, proto
from cocontour.upload import run as upload_run
from cocontour.upload.options import add_arguments
from cocontour.upload.record import ROW_CHUNK
from cocontour.upload.stops import NodeLost
from cocontour.upload.stream import Progress
from fakes import FakeNodes


# The test plans' joints: each a sine about the cell's start, amplitude WIGGLE_RAD, up to
# 0.1 rad a cycle: at most 2e-5 * 100^2 = 0.2 rad/s^2, within the 0.63 limit.
WIGGLE_RAD = 2e-5


@pytest.fixture
def plan_file(tmp_path, cell):
    from cocontour.core import contour
    from cocontour.files.planio import write_plan

    n = 300
    ts = np.arange(n) * cell.ts_s
    qs = np.array(cell.start_q_rad) + WIGGLE_RAD * np.sin(np.arange(n)[:, None] / 40.0 * np.array([1, 2, 3, 4]))
    path = tmp_path / "plan.csv"
    write_plan(path, ts, qs, {"cell": cell.to_dict(), "contour": contour.s_curve(0.01).spec})
    return path


def upload_args(plan: Path, out: Path, **kw) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    argv = [str(plan), "-o", str(out)]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])
    return p.parse_args(argv)


def on_fake(fake: FakeNodes, servo: bool = True) -> dict:
    """run()'s bus and clock: the fake, its drives gated (run() drives their state machine),
    its axes the paper cell's eq. (8) servos (servo False: y = u)."""
    from cocontour.files.cell_file import load_cell

    fake.gated = True
    if servo:
        cell = load_cell()
        fake.follow_servo(cell.kp_1_s, cell.kv_1_s, cell.ts_s)
    return {"open_bus": lambda channel, log_path, **kw: fake, "clock": fake.clock}


def test_run_writes_a_complete_run_and_stops_the_nodes(tmp_path, plan_file, capsys):
    fake = FakeNodes()
    port = on_fake(fake)
    out = tmp_path / "run.csv"
    assert upload_run.run(upload_args(plan_file, out), **port) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["source"] == "upload" and meta["complete"] is True and meta["cycles"] == 300
    assert meta["summary"]["cycles_lost"] == 0
    assert meta["metrics"]["contour_error_max_m"] >= 0
    rows = out.read_text().splitlines()
    assert rows[0] == "t,cycle,alpha_A,beta_A,alpha_B,beta_B,X_in,Y_in,status_A,status_B"
    assert len(rows) == 301
    last = [f for f in fake.sent_frames() if isinstance(f, proto.Nmt)][-2:]
    assert [(f.command, f.node) for f in last] == [(2, 1), (2, 2)]
    assert fake.closed
    stdout = capsys.readouterr().out
    assert "cycles lost: 0" in stdout and "bus load at 1 Mbit/s" in stdout and "contour error" in stdout


def test_run_enables_both_drives_before_the_first_sync_and_disables_them_before_nmt_stop(tmp_path, plan_file):
    fake = FakeNodes()
    port = on_fake(fake)
    assert upload_run.run(upload_args(plan_file, tmp_path / "run.csv"), **port) == 0
    first_sync = next(i for i, (_, cob, _) in enumerate(fake.sent) if cob == proto.SYNC_COB_ID)
    last_sync = max(i for i, (_, cob, _) in enumerate(fake.sent) if cob == proto.SYNC_COB_ID)
    stop = next(i for i, (_, cob, d) in enumerate(fake.sent) if cob == 0 and d[0] == 0x02)
    cws = [(i, cob - 0x600, int.from_bytes(d[1:3], "little"), int.from_bytes(d[4:6], "little"))
           for i, (_, cob, d) in enumerate(fake.sent) if cob in (0x601, 0x602) and d[0] == 0x2B]
    rpdo2 = [(i, cob - 0x300, d) for i, (_, cob, d) in enumerate(fake.sent) if cob in (0x301, 0x302)]
    for node in (1, 2):
        for index in (0x6040, 0x6840):
            seq = [(i, cw) for i, n, ix, cw in cws if n == node and ix == index]
            assert [cw for i, cw in seq] == [0x06, 0x07, 0x0F] and seq[-1][0] < first_sync
    # disabled by one RPDO2 per node (both controlwords 0x0000) after the last SYNC, then NMT stop
    assert [(n, d) for i, n, d in rpdo2] == [(1, bytes(4)), (2, bytes(4))]
    assert all(last_sync < i < stop for i, _, _ in rpdo2)
    assert fake.controlword == {(n, a): 0x00 for n in (1, 2) for a in (1, 2)}
    run = read_run(tmp_path / "run.csv")
    assert len(run.cycles) == 300 and np.all(run.statuses == 0)   # every setpoint followed: enabled in time


def test_run_refuses_a_drive_that_does_not_reach_operation_enabled(tmp_path, plan_file):
    fake = FakeNodes()
    port = on_fake(fake)
    fake.STATUSWORD = {**FakeNodes.STATUSWORD, 0x0F: 0x0023}     # node stays "switched on"
    with pytest.raises(cia402.DriveStateError, match="node 1 axis 1.*switched on.*operation enabled"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv"), **port)
    assert not any(cob == proto.SYNC_COB_ID for _, cob, _ in fake.sent)     # nothing streamed
    assert not (tmp_path / "run.csv").exists()
    assert fake.closed


@pytest.mark.parametrize("window", [1, 8])
def test_run_timeout_writes_the_partial_run_marked_incomplete(tmp_path, plan_file, window):
    fake = FakeNodes(silent_from={2: 120})
    port = on_fake(fake)
    out = tmp_path / "run.csv"
    with pytest.raises(BusError, match="node 2 \\(robot B\\) for cycle 120"):
        upload_run.run(upload_args(plan_file, out, timeout=0.2, window=window), **port)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["complete"] is False and meta["cycles"] == 120 + window   # the window was in flight
    assert meta["summary"]["window"] == window
    assert "cycle 120" in meta["error"]
    lines = out.read_text().splitlines()
    assert len(lines) == 1 + 120 + window
    assert all(line.endswith(",0,-1") for line in lines[121:]) and lines[120].endswith(",0,0")
    assert fake.closed and [f.command for f in fake.sent_frames()[-2:]] == [2, 2]


def test_run_cleans_up_on_ctrl_c(tmp_path, plan_file):
    fake = FakeNodes()
    port = on_fake(fake)
    real_recv = fake.recv

    def recv(timeout_s):
        if fake.k >= 50:
            raise KeyboardInterrupt
        return real_recv(timeout_s)

    fake.recv = recv
    out = tmp_path / "run.csv"
    with pytest.raises(KeyboardInterrupt):
        upload_run.run(upload_args(plan_file, out), **port)
    assert fake.closed and [f.command for f in fake.sent_frames()[-2:]] == [2, 2]
    assert json.loads(out.with_suffix(".json").read_text())["complete"] is False


def test_run_refuses_an_out_of_range_plan_before_opening_the_bus(tmp_path, cell):
    from cocontour.files.planio import write_plan

    path = tmp_path / "plan.csv"
    qs = np.tile(cell.start_q_rad, (5, 1))
    qs[3, 1] = 4.5
    write_plan(path, np.arange(5) * cell.ts_s, qs, {"cell": cell.to_dict()})
    with pytest.raises(InputError, match="beta_A at sample 3 = 4.5 rad is outside"):
        upload_run.run(upload_args(path, tmp_path / "run.csv"),
                       open_bus=lambda *a, **k: pytest.fail("bus opened"))


def test_run_on_a_missing_channel_gives_the_bus_error(tmp_path, plan_file):
    with pytest.raises(BusError, match="sudo modprobe vcan"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv", channel="cctest-none0"))
    assert not (tmp_path / "run.csv").exists()


@pytest.mark.parametrize("kw,words", [
    ({"node_a": 2}, "both be node 2"), ({"node_b": 127}, "127 is the host"), ({"timeout": 0}, "--timeout"),
])
def test_run_checks_its_options(tmp_path, plan_file, kw, words):
    with pytest.raises(InputError, match=words):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv", **kw))


def test_run_output_folder_must_exist(tmp_path, plan_file):
    with pytest.raises(InputError, match="does not exist"):
        upload_run.run(upload_args(plan_file, tmp_path / "nope" / "run.csv"))


@pytest.mark.parametrize("window", [1, 8])
def test_run_with_a_dead_node_keeps_every_cycle_and_says_why(tmp_path, plan_file, capsys, window):
    fake = FakeNodes(dead_from={2: 150})
    port = on_fake(fake)
    out = tmp_path / "run.csv"
    with pytest.raises(NodeLost, match=r"^node 2 \(robot B\) lost"):
        upload_run.run(upload_args(plan_file, out, window=window), **port)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["complete"] is False and meta["reason"] == "node_lost"
    n = 150 + window                                                   # the window was in flight
    assert meta["error"].startswith("node 2 (robot B) lost") and meta["cycles"] == n
    rows = [line.split(",") for line in out.read_text().splitlines()[1:]]
    assert [int(r[1]) for r in rows] == list(range(n))                # every cycle once, in order
    assert all(r[8:] == ["0", "0"] for r in rows[:150]) and all(r[8:] == ["0", "-1"] for r in rows[150:])
    assert [(f.command, f.node) for f in fake.sent_frames()[-2:]] == [(2, 1), (2, 2)]   # NMT stop
    assert "(incomplete run: node_lost)" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.csv", "plan.json", "run.csv", "run.json"]


def test_a_run_that_never_started_writes_nothing(tmp_path, plan_file):
    fake = FakeNodes(nodes=(1,))
    port = on_fake(fake)
    with pytest.raises(BusError, match="node 2 .* sent no heartbeat"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv", boot_timeout=0.5), **port)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.csv", "plan.json"]


def test_node_timeout_option_is_checked(tmp_path, plan_file):
    with pytest.raises(InputError, match="--node-timeout"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv", node_timeout="nan"))


def test_run_rows_reach_the_temporary_file_during_the_run(tmp_path, cell, monkeypatch):
    from cocontour.core import contour
    from cocontour.files.planio import write_plan

    n = 6000
    path = tmp_path / "plan.csv"
    qs = np.array(cell.start_q_rad) + WIGGLE_RAD * np.sin(np.arange(n)[:, None] / 40.0 * np.array([1, 2, 3, 4]))
    write_plan(path, np.arange(n) * cell.ts_s, qs, {"cell": cell.to_dict(), "contour": contour.line(0.01).spec})
    fake = FakeNodes()
    port = on_fake(fake)
    seen = {}
    real_progress = Progress.__call__

    def progress(self, sent, col):
        if sent == 4000:
            temps = list(tmp_path.glob(".run.csv.*.tmp"))
            seen["rows"] = len(temps[0].read_text().splitlines()) - 1 if len(temps) == 1 else None
            seen["final"] = not (tmp_path / "run.csv").exists()
        real_progress(self, sent, col)

    monkeypatch.setattr(Progress, "__call__", progress)
    out = tmp_path / "run.csv"
    assert upload_run.run(upload_args(path, out), **port) == 0
    # 4000 sent, 16 in the window, the rest final: whole chunks of 1024 are on disk
    assert seen == {"rows": 3 * ROW_CHUNK, "final": True}
    assert len(out.read_text().splitlines()) == n + 1
    assert not list(tmp_path.glob(".*.tmp"))


def test_run_memory_does_not_grow_with_the_cycles(tmp_path, cell, monkeypatch):
    # What the host side (cocontour's own code) allocates between 25 % and 100 % of a
    # run and still holds at the end: a RUN row kept per cycle would be >= 48 bytes a cycle.
    import tracemalloc

    from cocontour.files.planio import write_plan

    n = 4000
    path = tmp_path / "plan.csv"
    qs = np.tile(np.array(cell.start_q_rad), (n, 1))
    write_plan(path, np.arange(n) * cell.ts_s, qs, {"cell": cell.to_dict()})
    fake = FakeNodes()
    fake.keep_sent = False
    port = on_fake(fake)
    held = {}
    real_progress = Progress.__call__

    def progress(self, sent, col):
        if sent == n // 4:
            tracemalloc.start()
        elif sent == n:
            snap = tracemalloc.take_snapshot().filter_traces([tracemalloc.Filter(True, "*/host/cocontour/*")])
            held["bytes"] = sum(t.size for t in snap.traces)
            held["top"] = [str(t) for t in snap.statistics("lineno")[:5]]
            tracemalloc.stop()
        real_progress(self, sent, col)

    monkeypatch.setattr(Progress, "__call__", progress)
    try:
        assert upload_run.run(upload_args(path, tmp_path / "run.csv"), **port) == 0
    finally:
        tracemalloc.stop()
    assert held["bytes"] < 16 * (n - n // 4), held    # a kept row would be >= 48 bytes a cycle


def test_a_run_that_is_not_the_plans_motion_is_written_but_not_accepted(tmp_path, plan_file, capsys):
    # nodes that follow their setpoints exactly (y = u) have no servo lag: not the eq. (8)
    # servo the plan was made for, so the run leaves the band, though every cycle came
    from cocontour.core.acceptance import EXIT_NOT_ACCEPTED

    fake = FakeNodes()
    out = tmp_path / "run.csv"
    assert upload_run.run(upload_args(plan_file, out), **on_fake(fake, servo=False)) == EXIT_NOT_ACCEPTED
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["complete"] is True and meta["accepted"] is False
    band = meta["acceptance"]["servo_band"]
    assert band["deviation_max_rad"] > band["band_rad"] == proto.QUANTUM_RAD and band["cycles_judged"] == 300
    assert "reference servo model" in meta["acceptance"]["reasons"][0]
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("upload (lockstep): run NOT ACCEPTED: the achieved joints left"), first


def test_the_servo_run_is_accepted_and_says_so_first(tmp_path, plan_file, capsys):
    out = tmp_path / "run.csv"
    assert upload_run.run(upload_args(plan_file, out), **on_fake(FakeNodes())) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["accepted"] is True and meta["acceptance"]["reasons"] == []
    assert meta["acceptance"]["servo_band"]["deviation_max_rad"] <= proto.QUANTUM_RAD
    assert capsys.readouterr().out.startswith(
        "upload (lockstep): run accepted (servo band, joint limits, contour error within bounds)")


def test_the_bounds_are_options(tmp_path, plan_file):
    from cocontour.core.acceptance import EXIT_NOT_ACCEPTED

    out = tmp_path / "run.csv"
    assert upload_run.run(upload_args(plan_file, out, max_contour_error=0), **on_fake(FakeNodes())) \
        == EXIT_NOT_ACCEPTED
    assert "contour error reached" in json.loads(out.with_suffix(".json").read_text())["acceptance"]["reasons"][0]
    assert upload_run.run(upload_args(plan_file, out, servo_band=1), **on_fake(FakeNodes(), servo=False)) == 0
    for kw, words in (({"servo_band": 0}, "--servo-band"), ({"max_contour_error": "nan"}, "--max-contour-error")):
        with pytest.raises(InputError, match=words):
            upload_run.run(upload_args(plan_file, out, **kw))


def test_an_incomplete_run_is_not_accepted(tmp_path, plan_file):
    out = tmp_path / "run.csv"
    with pytest.raises(NodeLost):
        upload_run.run(upload_args(plan_file, out), **on_fake(FakeNodes(dead_from={2: 150})))
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["accepted"] is False and meta["acceptance"]["reasons"][0] == "the run is incomplete (node_lost)"


def _inject_at(fake: FakeNodes, k_at: int, frame_of) -> None:
    """After the fake handled SYNC k_at, put frame_of(counter) on the bus as another sender would."""
    real_send = fake.send

    def send(cob_id, data):
        real_send(cob_id, data)
        if cob_id == proto.SYNC_COB_ID and fake.k == k_at + 1:
            fake._push(0.0, *frame_of(data[0]))

    fake.send = send


@pytest.mark.parametrize("name,frame_of,reason,words", [
    ("a second SYNC", lambda c: proto.encode(proto.Sync(c)), "foreign_sync", "sent SYNC"),
    ("a rogue NMT start", lambda c: proto.encode(proto.Nmt(proto.NmtCommand.START, 1)), "foreign_nmt", "sent NMT"),
    ("a hijacked setpoint", lambda c: proto.encode(proto.Setpoint(2, 0, 0, c)), "foreign_setpoint",
     "the setpoint \\(RPDO1\\) of node 2"),
    ("a forged feedback", lambda c: proto.encode(proto.Feedback(1, 0, 0, proto.feedback_cycle(c), 0)),
     "duplicate_feedback", "node 1 \\(robot A\\)'s feedback \\(0x181\\) came twice"),
])
def test_another_sender_on_the_hosts_ids_stops_the_run_with_its_own_reason(tmp_path, plan_file, name, frame_of,
                                                                          reason, words):
    fake = FakeNodes()
    port = on_fake(fake)
    _inject_at(fake, 100, frame_of)
    out = tmp_path / "run.csv"
    with pytest.raises(BusError, match=words):
        upload_run.run(upload_args(plan_file, out), **port)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["complete"] is False and meta["accepted"] is False and meta["reason"] == reason, name
    assert meta["cycles"] < 300


@pytest.mark.parametrize("mode", [{}, {"realtime": True}], ids=["lockstep", "realtime"])
def test_the_stream_is_sent_from_one_cpu_and_the_cpu_set_restored(tmp_path, plan_file, mode):
    """Every setpoint and SYNC goes out while the thread may run on one CPU only (on vcan,
    frames sent from two CPUs can overtake each other: link/one_cpu.py); the SDO set-up
    before and the NMT stop after are sent with the thread's own CPU set."""
    before = os.sched_getaffinity(0)
    fake = FakeNodes()
    sets: list[tuple[str, frozenset]] = []
    send = fake.send

    def watched(cob_id: int, data: bytes) -> None:
        kind = "sync" if cob_id == proto.SYNC_COB_ID else "setpoint" if 0x200 < cob_id < 0x280 else "other"
        sets.append((kind, frozenset(os.sched_getaffinity(0))))
        send(cob_id, data)
    fake.send = watched
    assert upload_run.run(upload_args(plan_file, tmp_path / "run.csv", **mode), **on_fake(fake)) == 0
    stream = {s for kind, s in sets if kind in ("sync", "setpoint")}
    assert len(stream) == 1 and len(next(iter(stream))) == 1 and next(iter(stream)) <= before
    assert sum(kind == "sync" for kind, _ in sets) == 300
    assert sets[0] == ("other", frozenset(before)) and sets[-1] == ("other", frozenset(before))
    assert os.sched_getaffinity(0) == before
