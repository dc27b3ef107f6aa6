"""`cocontour simulate` streamed in blocks against the whole-array path it replaced.

The oracle, old_simulate below, is the implementation simulate had before it streamed
(read_plan, servo.simulate over the whole plan, motion_metrics, write_run), kept here
verbatim: RUN.csv must come out byte for byte the same, RUN.json's figures the same to
rounding and the verdict the same, whatever the block size.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cocontour.cli import main
from cocontour.core import contour as contours
from cocontour.core.acceptance import EXIT_NOT_ACCEPTED, motion_verdict
from cocontour.core.metrics import motion_metrics
from cocontour.core.servo import simulate
from cocontour.files import planio
from cocontour.files.planio import read_plan, write_plan, write_run
from cocontour.upload.record import AchievedMetrics


def old_simulate(plan_path, out_path, max_contour_error=None) -> dict:
    """simulate's whole-array path as it was (cli.cmd_simulate before streaming); RUN.json's meta."""
    plan = read_plan(plan_path)
    cell = plan.cell
    ys = simulate(plan.qs, cell.kp_1_s, cell.kv_1_s, cell.ts_s)
    contour = contours.from_spec(plan.meta["contour"])
    metrics = motion_metrics(cell, contour, ys, at_rest=False)
    verdict = motion_verdict(metrics, cell.accel_limits,
                             cell.contour_error_max_m if max_contour_error is None else max_contour_error, cell.ts_s)
    meta = {"format": "cocontour-run/1", "source": "simulate", "plan": str(plan_path), "complete": True,
            "accepted": verdict["accepted"], "cycles": len(ys), "metrics": metrics,
            "acceptance": {"reasons": verdict["reasons"], **verdict["checks"]}}
    n = len(ys)
    write_run(out_path, plan.ts, np.arange(n), ys, cell, np.zeros((n, 2), dtype=int), meta)
    return meta


def assert_same_figures(got, want, path=""):
    """Equal JSON, floats to 1e-12 relative (means and rms are summed in another order)."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), (path, got, want)
        for k in want:
            assert_same_figures(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same_figures(g, w, f"{path}[{i}]")
    elif isinstance(want, float) and not isinstance(want, bool):
        assert got == pytest.approx(want, rel=1e-12, abs=1e-300), (path, got, want)
    else:
        assert got == want, (path, got, want)


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """The paper's plan (compensated, the default), uncompensated, and a too fast one (not accepted)."""
    d = tmp_path_factory.mktemp("plans")
    assert main(["plan", "-o", str(d / "paper.csv")]) == 0
    assert main(["plan", "--no-compensation", "-o", str(d / "raw.csv")]) == 0
    p = read_plan(d / "raw.csv")
    idx = np.minimum(np.rint(np.arange(len(p.qs)) * 1.25).astype(int), len(p.qs) - 1)
    write_plan(d / "fast.csv", p.ts, p.qs[idx], p.meta)
    return d


@pytest.mark.parametrize("name, block_rows, bound", [
    ("paper", None, None),          # the default block (32768 rows: the paper's plan in one)
    ("paper", 64, None),            # 68 blocks, the last one short
    ("paper", 4096, None),
    ("raw", 96, None),
    ("raw", 96, 1e-5),              # not accepted: the lag's 22 um contour error
    ("fast", 128, None),            # not accepted: over the acceleration limit
])
def test_streamed_simulate_writes_the_old_paths_run_byte_for_byte(plans, tmp_path, monkeypatch, capsys,
                                                                  name, block_rows, bound):
    plan = plans / f"{name}.csv"
    want = old_simulate(plan, tmp_path / "old.csv", bound)
    if block_rows is not None:
        monkeypatch.setattr(planio, "PLAN_BLOCK_ROWS", block_rows)
    argv = ["simulate", str(plan), "-o", str(tmp_path / "new.csv")]
    code = main(argv + ([] if bound is None else ["--max-contour-error", str(bound)]))
    capsys.readouterr()
    assert code == (0 if want["accepted"] else EXIT_NOT_ACCEPTED)
    assert (tmp_path / "new.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
    got = json.loads((tmp_path / "new.json").read_text())
    assert got["accepted"] == want["accepted"] and got["acceptance"]["reasons"] == want["acceptance"]["reasons"]
    assert_same_figures(got, json.loads(json.dumps(want)))
    if name == "paper" and block_rows == 64:
        assert len(read_plan(plan).ts) > 64 * 60             # many blocks, really


@pytest.mark.parametrize("n", [1, 2, 3, 4, 31, 33, 257])
@pytest.mark.parametrize("chunk", [1, 2, 7, 64])
def test_achieved_metrics_equal_motion_metrics_of_a_simulated_run(cell, n, chunk):
    """AchievedMetrics (stride 1, at_rest False, no NaN rows) against motion_metrics on the whole array,
    down to plans too short for any difference (simulate takes any plan of >= 1 row)."""
    rng = np.random.default_rng(n * 100 + chunk)
    qs = np.array(cell.start_q_rad) + np.cumsum(rng.normal(0, 1e-4, (n, 4)), axis=0)
    ys = simulate(qs, cell.kp_1_s, cell.kv_1_s, cell.ts_s)
    contour = contours.line(0.002)
    want = motion_metrics(cell, contour, ys, at_rest=False)
    acc = AchievedMetrics(cell, contour)
    for i in range(0, n, chunk):
        acc.update(ys[i:i + chunk])
    assert_same_figures(acc.result(min_complete=1), want)
    # a run's feedback keeps needing 3 complete rows before it is measured
    assert (acc.result() is None) == (n < 3)


def test_a_bad_plan_past_the_first_block_leaves_no_run(plans, tmp_path, monkeypatch, capsys):
    """Rows are written as they come, so a fault far into the plan must still leave nothing behind."""
    lines = (plans / "raw.csv").read_text().splitlines(keepends=True)
    bad = tmp_path / "bad.csv"
    (tmp_path / "bad.json").write_text((plans / "raw.json").read_text())
    lines[3001] = lines[3001].replace(",", ",x", 1)            # line 3002: column t... alpha_A not a number
    bad.write_text("".join(lines))
    monkeypatch.setattr(planio, "PLAN_BLOCK_ROWS", 256)
    assert main(["simulate", str(bad), "-o", str(tmp_path / "r.csv")]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: {bad}: line 3002: column alpha_A: not a number"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "bad.json"]


def test_the_default_block_keeps_the_servo_models_bits():
    """ServoReference block by block equals servo.simulate bit for bit only when each block starts on
    linear_recurrence's own block grid (the run above with 100-row blocks differs in the last bits)."""
    from cocontour.core.servo import BLOCK

    assert planio.PLAN_BLOCK_ROWS % BLOCK == 0
