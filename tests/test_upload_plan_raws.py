"""upload/plan_raws.py and the block packing of upload/setpoints.py: upload keeps only int32 raw
positions of the plan, read in blocks, and must send, judge and write exactly what it did when
it held the whole float plan (read_plan, quantise_array, plan.ts, plan.qs): that old path is the
oracle here."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cocontour.core.contour import s_curve
from cocontour.core.errors import InputError
from cocontour.files import planio
from cocontour.files.planio import read_plan, write_plan
from cocontour.link import proto
from cocontour.upload import setpoints
from cocontour.upload import run as upload_run
from cocontour.upload.plan_raws import PlanTimes, RawPlan, read_raw_plan
from cocontour.upload.setpoints import JOINTS, build_setpoints, build_standard_setpoints
from fakes import FakeNodes
from test_upload_run import on_fake, upload_args


def wiggle_plan(path, cell, n, jitter=False):
    ts = np.arange(n) * cell.ts_s
    if jitter:                                   # within read_plan's tolerance, but not k * Ts exactly
        ts = ts + 1e-13 * np.sin(np.arange(n))
    qs = np.array(cell.start_q_rad) + 2e-5 * np.sin(np.arange(n)[:, None] / 40.0 * np.array([1, 2, 3, 4]))
    write_plan(path, ts, qs, {"cell": cell.to_dict(), "contour": s_curve(0.01).spec})
    return path


@pytest.mark.parametrize("jitter", [False, True])
def test_raw_plan_is_the_quantised_plan_and_its_times(tmp_path, cell, monkeypatch, jitter):
    monkeypatch.setattr(planio, "PLAN_BLOCK_ROWS", 64)
    path = wiggle_plan(tmp_path / "p.csv", cell, 1000, jitter)
    old = read_plan(path)
    raw = read_raw_plan(path, JOINTS)
    assert raw.raws.dtype == np.int32
    np.testing.assert_array_equal(raw.raws, proto.quantise_array(old.qs, JOINTS))
    ks = np.arange(1000)
    assert np.array_equal(raw.times[ks], old.ts)                # bit for bit, either way
    assert (raw.times.values is None) == (not jitter)           # the grid is not stored when exact
    us = raw.setpoints_rad
    assert len(us) == 1000
    np.testing.assert_array_equal(us[100:300], np.rint(old.qs[100:300] / proto.QUANTUM_RAD) * proto.QUANTUM_RAD)


def test_an_out_of_range_position_names_its_sample_in_any_block(tmp_path, cell, monkeypatch):
    monkeypatch.setattr(planio, "PLAN_BLOCK_ROWS", 64)
    path = wiggle_plan(tmp_path / "p.csv", cell, 500)
    lines = path.read_text().splitlines(keepends=True)
    row = lines[1 + 333].split(",")
    row[2] = "4.5"
    lines[1 + 333] = ",".join(row)
    path.write_text("".join(lines))
    with pytest.raises(InputError, match="beta_A at sample 333 = 4.5 rad is outside"):
        read_raw_plan(path, JOINTS)
    # a fault of the file further on is what read_plan says, and it still comes first
    lines[1 + 450] = lines[1 + 450].replace(",", ",x", 1)
    path.write_text("".join(lines))
    with pytest.raises(InputError) as info:
        read_plan(path)
    with pytest.raises(InputError) as got:
        read_raw_plan(path, JOINTS, check_cell=lambda c: pytest.fail("the cell is checked after the file"))
    assert str(got.value) == str(info.value) and "line 452" in str(got.value)


def test_protected_frames_packed_in_blocks_are_cantools_bytes_across_block_edges(monkeypatch):
    rng = np.random.default_rng(1)
    raws = rng.integers(proto.RAW_MIN, proto.RAW_MAX + 1, size=(1000, 4))
    whole = build_setpoints(proto.codec(), raws, (1, 2)).data.copy()
    monkeypatch.setattr(setpoints, "PACK_ROWS", 7)             # 143 blocks, none on a counter period
    blocks = build_setpoints(proto.codec(), raws.astype(np.int32), (1, 2))
    np.testing.assert_array_equal(blocks.data, whole)
    codec = proto.codec()
    for k in range(0, 1000, 13):
        c = proto.sync_counter(k)
        assert blocks[k] == (codec.encode(proto.Setpoint(1, *raws[k, :2].tolist(), c))[1],
                             codec.encode(proto.Setpoint(2, *raws[k, 2:].tolist(), c))[1])


def test_standard_frames_of_int32_raws_are_a_view_with_the_same_bytes():
    raws = np.random.default_rng(2).integers(proto.RAW_MIN, proto.RAW_MAX + 1, size=(50, 4))
    want = build_standard_setpoints(raws)
    r32 = raws.astype(np.int32)
    got = build_standard_setpoints(r32)
    assert np.shares_memory(got.data, r32)
    assert [got[k] for k in range(50)] == [want[k] for k in range(50)]


def old_read(path, names, check_cell=None):
    """upload's plan as it was: read_plan whole, quantise_array, plan.ts and plan.qs."""
    plan = read_plan(path)
    if check_cell is not None:
        check_cell(plan.cell)
    raws = proto.quantise_array(plan.qs, names)

    class Old(RawPlan):
        @property
        def setpoints_rad(self):              # what the old Acceptance judged by: plan.qs rounded
            return np.rint(plan.qs / proto.QUANTUM_RAD) * proto.QUANTUM_RAD
    return Old(plan.path, plan.cell, plan.meta, raws, PlanTimes(plan.cell.ts_s, plan.ts))


@pytest.mark.parametrize("pdo", ["protected", "standard"])
@pytest.mark.parametrize("jitter", [False, True])
def test_upload_writes_the_old_paths_run(tmp_path, cell, monkeypatch, capsys, pdo, jitter):
    monkeypatch.setattr(planio, "PLAN_BLOCK_ROWS", 96)
    monkeypatch.setattr(setpoints, "PACK_ROWS", 100)
    plan = wiggle_plan(tmp_path / "p.csv", cell, 700, jitter)
    outs = {}
    for name, reader in (("new", read_raw_plan), ("old", old_read)):
        monkeypatch.setattr(upload_run, "read_raw_plan", reader)
        fake = FakeNodes()
        out = tmp_path / f"{name}.csv"
        assert upload_run.run(upload_args(plan, out, pdo=pdo), **on_fake(fake)) == 0
        outs[name] = (out.read_bytes(), json.loads(out.with_suffix(".json").read_text()),
                      [(cob, d) for _, cob, d in fake.sent])
    capsys.readouterr()
    assert outs["new"][0] == outs["old"][0]                   # RUN.csv byte for byte
    assert outs["new"][2] == outs["old"][2]                   # every frame sent
    new, old = outs["new"][1], outs["old"][1]
    assert new["acceptance"] == old["acceptance"] and new["accepted"] is True
    assert new["metrics"] == old["metrics"] and new["cycles"] == 700

