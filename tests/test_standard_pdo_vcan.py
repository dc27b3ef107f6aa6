"""`cocontour upload --pdo standard` over a real SocketCAN vcan bus, with both firmware nodes:
the host configures them by SDO (upload/configure.py) as plain CiA 402 CSP drives and
streams targets 0x607A/0x687A, reading 0x6064/0x6864 and the statuswords back.

    tools/vcan-run -- .venv/bin/python -m pytest -m vcan tests/test_standard_pdo_vcan.py -q

The plan is short (a 1 mm line, about 450 cycles): the guest runs strict lockstep
at a few hundred cycles a second. The oracle is the reference servo model of the
plan (core.servo.simulate, eq. 8), independent of the firmware and of the host's
reading of the frames; the frames themselves are checked in the candump log.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import e2e_plans
from cocontour.cli import main
from cocontour.core.servo import simulate
from cocontour.files.cell_file import load_cell
from cocontour.files.planio import read_plan, read_run
from cocontour.link import proto
from cocontour.upload.configure import writes
from cocontour.upload.nodes import DEFAULT_BINARY, Nodes

pytestmark = pytest.mark.vcan

QUANTUM_RAD = 5e-7


@pytest.fixture(scope="module")
def plan(tmp_path_factory) -> Path:
    return e2e_plans.provide(tmp_path_factory.mktemp("plans"), ["short.csv"]) / "short.csv"


def upload(plan: Path, tmp: Path, *extra: str, node_extra: list[str] | None = None,
           name: str = "run") -> tuple[int, Path, Path]:
    run, log = tmp / f"{name}.csv", tmp / f"{name}.log"
    # Pinned: a standard TPDO carries no cycle, the i-th answers SYNC i, and in --realtime on
    # vcan a node the kernel moved could have one overtaken by the next (README, choice 17).
    with Nodes(load_cell(None), "vcan0", DEFAULT_BINARY, extra=["--pin-cpu", *(node_extra or [])]) as nodes:
        code = main(["upload", str(plan), "--channel", "vcan0", "-o", str(run), "--log", str(log), *extra])
        statuses = nodes.stop()
    assert statuses == {1: 0, 2: 0}, nodes.stderr
    return code, run, log


@pytest.mark.parametrize("mode", [[], ["--realtime"]], ids=["lockstep", "realtime"])
def test_standard_pdo_upload_reproduces_the_reference_servo_model(plan, tmp_path, mode, report):
    code, run, log = upload(plan, tmp_path, "--pdo", "standard", *mode)
    assert code == 0
    p = read_plan(plan)
    n = len(p.qs)
    r = read_run(run)
    meta = json.loads(run.with_suffix(".json").read_text())
    summary = meta["summary"]
    assert meta["complete"] is True and meta["pdo"] == "standard"
    # Lockstep waits for every feedback. --realtime's deadlines are real: a guest that
    # cannot hold 1 kHz (nearly every SYNC late) once answered a cycle after the host
    # had made it final, 16 cycles on; such a cycle is lost only if its TPDOs came, late.
    lost = summary["cycles_lost"]
    assert lost == 0 if not mode else lost <= summary["late_feedback"], summary
    came = ~np.isnan(r.qs).any(axis=1)
    assert int(came.sum()) == n - lost
    assert list(r.cycles) == list(range(n)) and np.all(r.statuses[came] == 0)   # every statusword: following
    ref = simulate(p.qs, p.cell.kp_1_s, p.cell.kv_1_s, p.cell.ts_s)
    err = np.max(np.abs(r.qs[came] - ref[came]))
    assert err <= QUANTUM_RAD, err

    frames = [(cob, d) for _, cob, d in proto.read_candump_log(log)]
    syncs = [i for i, (cob, _) in enumerate(frames) if cob == proto.SYNC_COB_ID]
    assert len(syncs) == n
    raws = proto.quantise_array(p.qs)
    for slot, node in enumerate((1, 2)):
        # configured before the first SYNC: every write of the standard layout confirmed, no abort
        sdo = [d for cob, d in frames[: syncs[0]] if cob == 0x580 + node]
        assert not any(d[0] == 0x80 for d in sdo)
        assert sum(d[0] == 0x60 for d in sdo) >= len(writes(node, "standard", 1000))
        # the targets went out as standard RPDOs: 8 bytes, two INTEGER32 of 5e-7 rad
        rpdo = [d for cob, d in frames if cob == 0x200 + node]
        assert len(rpdo) == n and all(len(d) == 8 for d in rpdo)
        sent = np.array([[int.from_bytes(d[0:4], "little", signed=True),
                          int.from_bytes(d[4:8], "little", signed=True)] for d in rpdo])
        assert np.array_equal(sent, raws[:, 2 * slot: 2 * slot + 2])
        # and the positions came back in standard TPDOs (0x6064, 0x6864), one per SYNC, as RUN.csv says
        tpdo = [d for cob, d in frames if cob == 0x180 + node]
        assert len(tpdo) == n and all(len(d) == 8 for d in tpdo)
        got = np.array([[int.from_bytes(d[0:4], "little", signed=True),
                         int.from_bytes(d[4:8], "little", signed=True)] for d in tpdo]) / proto.RAW_PER_RAD
        assert np.array_equal(got[came], r.qs[came, 2 * slot: 2 * slot + 2])   # the i-th TPDO answers SYNC i
        sws = {d for cob, d in frames if cob == 0x280 + node}
        assert sws == {bytes.fromhex("37123712")}       # operation enabled, target followed, both axes
    report("standard pdo " + ("realtime" if mode else "lockstep"), cycles=n, max_error_rad=float(err),
           late_syncs=meta["summary"].get("late_syncs"))
    if not mode:
        # the same plan by the protected frame (the default): the same RUN.csv, byte for byte
        code, protected, _ = upload(plan, tmp_path, name="protected")
        assert code == 0 and protected.read_bytes() == run.read_bytes()


def test_a_node_that_refuses_a_write_is_named_and_nothing_streams(plan, tmp_path, capsys):
    # both nodes run at Ts = 2 ms; the plan's Ts is 1 ms: the node refuses 0x1006 = 1000 us
    code, run, log = upload(plan, tmp_path, "--pdo", "standard", node_extra=["--ts-us", "2000"])
    err = capsys.readouterr().err
    assert code == 1
    assert err.startswith("error: node 1 (robot A): SDO write of 0x1006:0 (Communication cycle period) = "
                          "1000 (0x000003E8) for --pdo standard aborted with 0x06090030 (invalid value "
                          "for parameter)"), err
    assert "--ts-us 1000" in err and "Traceback" not in err
    assert not run.exists() and not run.with_suffix(".json").exists()
    frames = proto.read_candump_log(log)
    assert not any(cob == proto.SYNC_COB_ID for _, cob, _ in frames)
    assert not any(cob == 0 and d[:1] == b"\x01" for _, cob, d in frames)      # no NMT start either
