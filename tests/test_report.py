"""Tests of cocontour.report.write on real plans and runs made by the real CLI.

The oracle for summary.json is motion_metrics applied to the CSV files read
here with the csv module (not planio), so a report that mislabels, mixes up
or re-derives its numbers differently fails. Figures are checked as files
(PNG signature, IHDR size and CRC, IEND); what they show was checked by eye.

Rendering is what costs time, so three reports are made once per module:
a plain one, one with --compare whose run is an upload-like copy of the
simulated run (feedback lost, statuses set, stopped early, a "bus" dict),
and the error cases render nothing. A fourth, of a closed-form motion
quantised like upload's feedback, checks the accelerations' stride against
the motion's known second derivative.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from cocontour import cli
from cocontour.report import cases, figures
from cocontour.report import summary as summaries
from cocontour.report import write as report
from cocontour.files.cell_file import cell_from_dict
from cocontour.files.planio import read_plan, write_run
from cocontour.core.contour import from_spec
from cocontour.core.errors import InputError
from cocontour.core.metrics import motion_metrics

SINGLE_FILES = {
    "fig5_plan_joints.png",
    "fig6_run_joints.png",
    "fig8_contours.png",
    "contour_error.png",
    "clearance.png",
    "summary.md",
    "summary.json",
}
COMPARE_FILES = SINGLE_FILES | {"fig7_compare_joints.png"}

LOST_A = range(1000, 1010)  # rows where node A's feedback is lost in the upload-like run
LOST_B = range(2000, 2003)
FAULT_B = range(2500, 2520)  # rows where node B reports status 4
UPLOAD_ROWS = 3000  # the upload-like run stops here ("complete": false)
QUANTUM = 5e-7  # rad: the step of upload's feedback (proto/README.md)
# upload's stride at Ts = 1 ms: the smallest m with 4 q / (m Ts)^2 <= 0.01 rad/s^2 (sqrt(200) = 14.14)
UPLOAD_STRIDE = 15
BUS = {"channel": "vcan0", "frames_sent": 12000, "frames_received": 5987, "late_frames": 3, "nested": {"x": [1, 2]}}


# --------------------------------------------------------------------------- independent readers


def read_table(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


def plan_oracle(plan_csv: Path) -> tuple[dict, dict]:
    """motion_metrics of a plan (commanded, at rest) and its cell/contour, from its files."""
    meta = json.loads(plan_csv.with_suffix(".json").read_text())
    header, data = read_table(plan_csv)
    assert header[:5] == ["t", "alpha_A", "beta_A", "alpha_B", "beta_B"]
    # the commanded joint motion: the desired joints of a compensated plan, else the setpoints
    joints = data[:, 5:9] if header[5:] == ["alpha_A_desired", "beta_A_desired", "alpha_B_desired",
                                            "beta_B_desired"] else data[:, 1:5]
    assert len(header) in (5, 9)
    cell = cell_from_dict(meta["cell"], "test")
    contour = from_spec(meta["contour"])
    return motion_metrics(cell, contour, joints, at_rest=True), {"cell": cell, "contour": contour, "meta": meta}


def run_oracle(run_csv: Path, plan_csv: Path, stride: int = 1) -> dict:
    """motion_metrics of a run (achieved, not at rest), its joints read from RUN.csv."""
    _, ctx = plan_oracle(plan_csv)
    header, data = read_table(run_csv)
    cols = [header.index(j) for j in ("alpha_A", "beta_A", "alpha_B", "beta_B")]
    return motion_metrics(ctx["cell"], ctx["contour"], data[:, cols], at_rest=False, accel_stride=stride)


def flat(d: dict, prefix: str = "") -> dict[str, float]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def assert_metrics_equal(got: dict, want: dict) -> None:
    g, w = flat(got), flat(want)
    assert g.keys() == w.keys()
    for k in w:
        assert g[k] == pytest.approx(w[k], rel=1e-12, abs=1e-300), k


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR, after checking the signature, the IHDR CRC and the IEND."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name}: not a PNG"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    ihdr = data[16:29]
    (crc,) = struct.unpack(">I", data[29:33])
    assert zlib.crc32(kind + ihdr) == crc, f"{path.name}: IHDR CRC"
    assert data[-12:] == b"\x00\x00\x00\x00IEND\xaeB`\x82", f"{path.name}: truncated (no IEND at the end)"
    width, height = struct.unpack(">II", ihdr[:8])
    return width, height


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """The brief's four CLI steps, run inside the folder so RUN.json names its plan relatively."""
    d = tmp_path_factory.mktemp("inputs")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(d)
        for argv in (
            ["plan", "-o", "plan.csv"],
            ["simulate", "plan.csv", "-o", "run.csv"],
            ["plan", "--mono", "-o", "mono.csv"],
            ["simulate", "mono.csv", "-o", "monorun.csv"],
        ):
            assert cli.main(argv) == 0, argv
    assert json.loads((d / "run.json").read_text())["plan"] == "plan.csv"
    return d


@pytest.fixture(scope="module")
def elsewhere(tmp_path_factory) -> Path:
    """A cwd other than the inputs' folder: relative plan names must resolve against the run's folder."""
    return tmp_path_factory.mktemp("elsewhere")


@pytest.fixture(scope="module")
def single(inputs, elsewhere, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("single") / "report"  # does not exist yet: the report creates it
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(elsewhere)
        assert cli.main(["report", str(inputs / "run.csv"), "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def upload_run(inputs) -> Path:
    """An upload-like copy of the simulated run, edited with the csv module: lost feedback
    (joints NaN, status -1), a node status, stopped early ("complete": false), a "bus" dict."""
    header, data = read_table(inputs / "run.csv")
    rows = data[:UPLOAD_ROWS].tolist()
    col = {h: i for i, h in enumerate(header)}
    for i in LOST_A:
        rows[i][col["alpha_A"]] = rows[i][col["beta_A"]] = math.nan
        rows[i][col["status_A"]] = -1
    for i in LOST_B:
        rows[i][col["alpha_B"]] = rows[i][col["beta_B"]] = math.nan
        rows[i][col["status_B"]] = -1
    for i in FAULT_B:
        rows[i][col["status_B"]] = 4
    ints = {"cycle", "status_A", "status_B"}
    path = inputs / "upload.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow([str(int(v)) if h in ints else repr(v) for h, v in zip(header, r)])
    meta = json.loads((inputs / "run.json").read_text())
    # upload's RUN.json names its stride in its metrics (their other numbers are not read)
    meta.update(source="upload", complete=False, cycles=UPLOAD_ROWS, bus=BUS,
                metrics={**meta["metrics"], "accel_stride": UPLOAD_STRIDE})
    path.with_suffix(".json").write_text(json.dumps(meta))
    return path


@pytest.fixture(scope="module")
def compared(inputs, upload_run, elsewhere, tmp_path_factory) -> tuple[Path, list[Path]]:
    """write_report called directly: the upload-like run, compared with the mono run."""
    out = tmp_path_factory.mktemp("compared")  # exists already (and is empty)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(elsewhere)
        written = report.write_report(upload_run, compare_path=inputs / "monorun.csv", out_dir=out)
    return out, written


# --------------------------------------------------------------------------- files and figures


def test_report_writes_exactly_the_expected_files(single):
    assert {p.name for p in single.iterdir()} == SINGLE_FILES  # also: no temporaries left


def test_compare_adds_fig7_and_returns_what_it_wrote(compared):
    out, written = compared
    assert {p.name for p in out.iterdir()} == COMPARE_FILES
    assert sorted(written) == sorted(out.iterdir())


@pytest.mark.parametrize("which", ["single", "compared"])
def test_every_png_is_valid_and_of_plausible_size(which, single, compared):
    out = single if which == "single" else compared[0]
    pngs = sorted(out.glob("*.png"))
    assert pngs
    for p in pngs:
        w, h = png_size(p)
        assert 800 <= w <= 2500 and 400 <= h <= 2500, (p.name, w, h)
        assert p.stat().st_size > 20_000, p.name  # an empty canvas compresses to a few kB


# --------------------------------------------------------------------------- summary numbers


def test_summary_json_equals_metrics_computed_from_the_csv_files(single, inputs):
    s = json.loads((single / "summary.json").read_text())
    plan_metrics, ctx = plan_oracle(inputs / "plan.csv")
    assert_metrics_equal(s["plan"]["metrics"], plan_metrics)
    assert_metrics_equal(s["run"]["metrics"], run_oracle(inputs / "run.csv", inputs / "plan.csv"))
    assert s["plan"]["planner"] == ctx["meta"]["planner"]
    assert Path(s["plan"]["path"]) == inputs / "plan.csv"  # found beside the run, not in the cwd
    assert s["compare"] is None
    run = s["run"]
    n = len(read_table(inputs / "plan.csv")[1])  # 4151 samples, + 1 + the end pad when compensated
    assert n == 4151 + 1 + ctx["meta"]["compensation"]["pad_end"]
    assert (run["source"], run["complete"], run["cycles"], run["rows"]) == ("simulate", True, n, n)
    assert run["nonzero_status_cycles"] == run["lost_cycles"] == {"A": 0, "B": 0}
    assert "bus" not in run
    # simulate's joints are floats: stride 1, as its RUN.json says, and no quantisation bound
    assert json.loads((inputs / "run.json").read_text())["metrics"]["accel_stride"] == 1
    assert run["acceleration"] == {
        "stride": 1, "stride_from": "RUN.json", "quantum_rad": None, "quantisation_bound_rad_s2": None,
        "label": "acceleration: second difference at Ts (simulated joints, not quantised)",
    }


def test_summary_md_has_the_table_side_by_side(single):
    md = (single / "summary.md").read_text()
    s = json.loads((single / "summary.json").read_text())
    assert "| quantity | plan (commanded) | run (achieved) |" in md
    assert "compare" not in md.split("## Metrics")[1].split("\n\n")[2]  # the table has no compare columns
    for row in ("duration (s)", "peak \\|vel\\| beta_B (rad/s)", "peak \\|acc\\| alpha_A (rad/s²)",
                "peak \\|acc\\| / limit", "H max", "H mean", "contour error max (µm)", "contour error RMS (µm)",
                "planner nodes expanded", "planner fold-backs", "planner wall time (s)"):
        assert f"| {row}" in md, row
    rms_um = s["run"]["metrics"]["contour_error_rms_m"] * 1e6
    assert f"| {rms_um:.4g} |" in md
    assert f"| {s['plan']['planner']['nodes_expanded']} | — |" in md


def test_compare_columns_hold_the_compare_run_and_its_plan(compared, inputs):
    out, _ = compared
    s = json.loads((out / "summary.json").read_text())
    c = s["compare"]
    assert Path(c["plan"]["path"]) == inputs / "mono.csv"  # RUN.json's "plan", resolved against its folder
    assert c["plan"]["mono"] is True
    assert_metrics_equal(c["plan"]["metrics"], plan_oracle(inputs / "mono.csv")[0])
    assert_metrics_equal(c["run"]["metrics"], run_oracle(inputs / "monorun.csv", inputs / "mono.csv"))
    md = (out / "summary.md").read_text()
    assert "| quantity | plan (commanded) | run (achieved) | compare plan (commanded) | compare run (achieved) |" in md
    assert "## Compare run" in md


def test_upload_run_statuses_lost_cycles_and_bus_are_reported(compared, upload_run, inputs):
    out, _ = compared
    run = json.loads((out / "summary.json").read_text())["run"]
    assert (run["source"], run["complete"], run["cycles"], run["rows"]) == ("upload", False, UPLOAD_ROWS, UPLOAD_ROWS)
    assert run["plan_samples"] == len(read_table(inputs / "plan.csv")[1])
    assert run["lost_cycles"] == {"A": len(LOST_A), "B": len(LOST_B)}
    assert run["nonzero_status_cycles"] == {"A": len(LOST_A), "B": len(LOST_B) + len(FAULT_B)}
    assert run["cycles_without_joints"] == len(LOST_A) + len(LOST_B)
    assert run["bus"] == BUS  # as-is
    assert run["acceleration"]["stride"] == run["metrics"]["accel_stride"] == UPLOAD_STRIDE
    assert run["acceleration"]["stride_from"] == "RUN.json"
    assert json.loads((out / "summary.json").read_text())["compare"]["run"]["acceleration"]["stride"] == 1
    # NaN rows stay in place in motion_metrics; the oracle reads the same NaNs from the CSV
    want = run_oracle(upload_run, inputs / "plan.csv", UPLOAD_STRIDE)
    assert want["samples"] == UPLOAD_ROWS
    assert_metrics_equal(run["metrics"], want)
    notes = json.loads((out / "summary.json").read_text())["notes"]
    assert any("13 cycles without feedback" in n for n in notes)  # the gaps are named
    md = (out / "summary.md").read_text()
    assert "- source: upload" in md and "- complete: no" in md
    assert "node A 10, node B 3" in md and "frames_received: 5987" in md


# --------------------------------------------------------------------------- errors


def _copy_run(inputs: Path, dest: Path, plan_key) -> Path:
    dest.mkdir(exist_ok=True)
    shutil.copy(inputs / "run.csv", dest / "run.csv")
    meta = json.loads((inputs / "run.json").read_text())
    if plan_key is None:
        meta.pop("plan")
    else:
        meta["plan"] = plan_key
    (dest / "run.json").write_text(json.dumps(meta))
    return dest / "run.csv"


@pytest.mark.parametrize("out_exists", [False, True])
def test_missing_plan_is_a_clean_error_and_leaves_nothing(inputs, tmp_path, monkeypatch, capsys, out_exists):
    run = _copy_run(inputs, tmp_path / "moved", "gone/plan.csv")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "report"
    if out_exists:
        out.mkdir()
    assert cli.main(["report", str(run), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    assert "gone/plan.csv" in err and str(tmp_path / "moved" / "gone" / "plan.csv") in err  # both paths tried
    assert "--plan" in err
    assert (not out.exists()) if not out_exists else list(out.iterdir()) == []


def test_run_json_without_plan_key_asks_for_plan(inputs, tmp_path, capsys):
    run = _copy_run(inputs, tmp_path / "moved", None)
    assert cli.main(["report", str(run), "-o", str(tmp_path / "report")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "names no plan" in err and "--plan" in err
    assert not (tmp_path / "report").exists()


def test_explicit_plan_that_does_not_exist(inputs, tmp_path, capsys):
    assert cli.main(["report", str(inputs / "run.csv"), "--plan", str(tmp_path / "nope.csv"),
                     "-o", str(tmp_path / "report")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: --plan ") and "nope.csv" in err


def test_compare_run_whose_plan_is_missing(inputs, tmp_path, capsys):
    other = _copy_run(inputs, tmp_path / "other", "gone.csv")
    assert cli.main(["report", str(inputs / "run.csv"), "--compare", str(other),
                     "-o", str(tmp_path / "report")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "gone.csv" in err and str(other.with_suffix(".json")) in err
    assert not (tmp_path / "report").exists()


def _write_plan_copy(inputs: Path, dest: Path, rows: int | None = None, ts_factor: float = 1.0) -> Path:
    """A copy of plan.csv, cut to `rows` samples and/or with its Ts scaled (t column and cell alike)."""
    header, data = read_table(inputs / "plan.csv")
    data = data[:rows] if rows else data
    meta = json.loads((inputs / "plan.json").read_text())
    meta["cell"]["servo"]["ts_s"] *= ts_factor
    data[:, 0] = np.arange(len(data)) * meta["cell"]["servo"]["ts_s"]
    with dest.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([repr(float(x)) for x in r] for r in data)
    dest.with_suffix(".json").write_text(json.dumps(meta))
    return dest


def test_plan_with_other_sample_count_is_rejected(inputs, tmp_path, capsys):
    plan = _write_plan_copy(inputs, tmp_path / "short.csv", rows=2000)
    assert cli.main(["report", str(inputs / "run.csv"), "--plan", str(plan), "-o", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    n = len(read_table(inputs / "run.csv")[1])
    assert err.startswith("error: ") and f"{n} samples" in err and "2000" in err
    assert not (tmp_path / "r").exists()


def test_plan_with_other_ts_is_rejected(inputs, tmp_path):
    plan = _write_plan_copy(inputs, tmp_path / "slow.csv", ts_factor=2.0)
    with pytest.raises(InputError, match=r"Ts 0\.001 s, plan Ts 0\.002 s"):
        report.write_report(inputs / "run.csv", plan_path=plan, out_dir=tmp_path / "r")
    assert not (tmp_path / "r").exists()


def test_output_parent_must_exist(inputs, tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        report.write_report(inputs / "run.csv", out_dir=tmp_path / "no" / "such")


def test_failure_while_rendering_leaves_no_file(inputs, tmp_path, monkeypatch):
    """Figures are rendered in memory before any file is written: a failure leaves the folder as it was."""
    out = tmp_path / "r"
    out.mkdir()
    (out / "fig5_plan_joints.png").write_bytes(b"old")
    monkeypatch.setattr(report, "joint_figure", lambda *a, **k: b"png")

    def boom(*a, **k):
        raise InputError("rendering failed")

    monkeypatch.setattr(report, "contour_figure", boom)
    with pytest.raises(InputError, match="rendering failed"):
        report.write_report(inputs / "run.csv", out_dir=out)
    assert [p.name for p in out.iterdir()] == ["fig5_plan_joints.png"]
    assert (out / "fig5_plan_joints.png").read_bytes() == b"old"
    with pytest.raises(InputError, match="rendering failed"):
        report.write_report(inputs / "run.csv", out_dir=tmp_path / "new")
    assert not (tmp_path / "new").exists()


def test_a_fig7_from_an_earlier_compare_report_is_removed(inputs, tmp_path, monkeypatch):
    """Without --compare, a fig7 left by an earlier report would contradict summary.md: it goes."""
    out = tmp_path / "r"
    out.mkdir()
    (out / "fig7_compare_joints.png").write_bytes(b"old")
    for name in ("joint_figure", "contour_figure", "error_figure"):
        monkeypatch.setattr(report, name, lambda *a, **k: b"png")  # the figures are tested above
    written = report.write_report(inputs / "run.csv", out_dir=out)
    assert {p.name for p in out.iterdir()} == SINGLE_FILES == {p.name for p in written}


# --------------------------------------------------------------------------- three methods side by side


@pytest.fixture(scope="module")
def three_way(inputs, elsewhere, tmp_path_factory) -> Path:
    """`--compare` twice: the paper method's run, with the balanced method's and the mono run."""
    out = tmp_path_factory.mktemp("three") / "report"
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(inputs)
        for argv in (["plan", "--method", "balanced", "-o", "bal.csv"], ["simulate", "bal.csv", "-o", "balrun.csv"]):
            assert cli.main(argv) == 0, argv
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(elsewhere)
        assert cli.main(["report", str(inputs / "run.csv"), "--compare", str(inputs / "balrun.csv"),
                         "--compare", str(inputs / "monorun.csv"), "-o", str(out)]) == 0
    return out


def test_three_runs_give_a_column_pair_each_and_a_fig7_each(three_way, inputs):
    assert {p.name for p in three_way.iterdir()} == COMPARE_FILES | {"fig7_compare2_joints.png"}
    for p in three_way.glob("*.png"):
        png_size(p)
    s = json.loads((three_way / "summary.json").read_text())
    assert len(s["compares"]) == 2 and s["compare"] == s["compares"][0]
    for comp, name, method, mono in zip(s["compares"], ("bal", "mono"), ("balanced", "paper"), (False, True)):
        assert Path(comp["plan"]["path"]) == inputs / f"{name}.csv"
        assert (comp["plan"]["method"], comp["plan"]["mono"]) == (method, mono)
        assert_metrics_equal(comp["plan"]["metrics"], plan_oracle(inputs / f"{name}.csv")[0])
        assert_metrics_equal(comp["run"]["metrics"], run_oracle(inputs / f"{name}run.csv", inputs / f"{name}.csv"))
    md = (three_way / "summary.md").read_text()
    assert ("| quantity | plan (commanded) | run (achieved) | compare 1 plan (commanded) | compare 1 run (achieved) "
            "| compare 2 plan (commanded) | compare 2 run (achieved) |") in md
    assert "| method | paper | paper | balanced | balanced | paper, mono | paper, mono |" in md
    assert "## Compare run 1" in md and "## Compare run 2" in md and "fig7_compare2_joints.png" in md


def test_summary_jerk_and_clearance_of_each_plan(three_way, inputs):
    s = json.loads((three_way / "summary.json").read_text())
    for case, name in ((s, "plan"), (s["compares"][0], "bal"), (s["compares"][1], "mono")):
        _, data = read_table(inputs / f"{name}.csv")
        qs = data[:, 5:9]  # the commanded joint motion: the desired joints of these compensated plans
        ext = np.vstack([qs[:1], qs[:1], qs, qs[-1:], qs[-1:]])
        jerk = np.abs(np.diff(ext, 3, axis=0)).max(axis=0) / 1e-9  # third differences at Ts = 1 ms
        np.testing.assert_allclose(list(case["plan"]["peak_jerk_rad_s3"].values()), jerk, rtol=1e-9)
        recorded = json.loads((inputs / f"{name}.json").read_text())["clearance"]  # what `plan` wrote
        assert case["plan"]["clearance"]["min_m"] == pytest.approx(recorded["min_m"], rel=1e-12)
        assert case["plan"]["clearance"]["t_s"] == recorded["t_s"]
        assert "peak_jerk_rad_s3" not in case["run"]  # a run's third differences are not reported
        assert case["run"]["clearance"]["min_m"] > 0.005
    assert max(s["compares"][0]["plan"]["peak_jerk_rad_s3"].values()) <= 20.0  # the balanced bound
    md = (three_way / "summary.md").read_text()
    assert "| min clearance (mm) |" in md and "| peak \\|jerk\\|, largest joint (rad/s³) |" in md


def test_fewer_compare_runs_remove_the_extra_fig7(three_way, inputs, tmp_path, monkeypatch):
    out = tmp_path / "r"
    shutil.copytree(three_way, out)
    for name in ("joint_figure", "contour_figure", "error_figure", "clearance_figure"):
        monkeypatch.setattr(report, name, lambda *a, **k: b"png")
    report.write_report(inputs / "run.csv", compare_path=[inputs / "monorun.csv"], out_dir=out)
    assert {p.name for p in out.iterdir()} == COMPARE_FILES


# --------------------------------------------------------------------------- accelerations of quantised feedback

# A closed-form motion: joint j moves by AMP[j] sin(2 pi FREQ[j] t + PHASE[j]) from the cell's start, so its
# acceleration is known exactly; peaks AMP (2 pi FREQ)^2 = 0.49, 0.48, 0.48, 0.54 rad/s^2, within the 0.63 limit.
AMP = np.array([0.05, 0.06, 0.04, 0.055])
FREQ = np.array([0.5, 0.45, 0.55, 0.5])
PHASE = np.array([0.0, 0.4, 1.1, 2.0])


def sine_run(inputs: Path, dest: Path, metrics: dict | None) -> tuple[Path, np.ndarray, np.ndarray]:
    """An upload run of the sine motion on the plan's time grid, quantised to QUANTUM as feedback is; RUN.json
    with `metrics` (None: none, as a run written before upload had metrics). Returns the path, the times and
    the true (unquantised) accelerations at every sample."""
    plan = read_plan(inputs / "plan.csv")
    t = plan.ts
    w = 2 * np.pi * FREQ
    true_q = np.array(plan.cell.start_q_rad) + AMP * np.sin(w * t[:, None] + PHASE)
    true_acc = -AMP * w**2 * np.sin(w * t[:, None] + PHASE)
    fed_back = np.rint(true_q / QUANTUM) * QUANTUM
    meta = {"format": "cocontour-run/1", "source": "upload", "plan": str(inputs / "plan.csv"), "complete": True,
            "cycles": len(t)}
    if metrics is not None:
        meta["metrics"] = metrics
    path = dest / "sine.csv"
    write_run(path, t, np.arange(len(t)), fed_back, plan.cell, np.zeros((len(t), 2), dtype=int), meta)
    return path, t, true_acc


@pytest.fixture(scope="module")
def sine_report(inputs, tmp_path_factory):
    """The report of the quantised sine run (RUN.json without a stride), with every figure kept as drawn."""
    d = tmp_path_factory.mktemp("sine")
    run, t, true_acc = sine_run(inputs, d, None)
    drawn = []
    real_png = figures._png

    def keep(fig):
        drawn.append(fig)
        return real_png(fig)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "_png", keep)
        report.write_report(run, out_dir=d / "report")
    figs = {f.get_suptitle().split(",")[0]: f for f in drawn}
    return d / "report", t, true_acc, figs


def test_quantised_feedback_at_stride_1_exceeds_the_limit(inputs, tmp_path):
    """What fig6 showed before: second differences at Ts of the quantised motion, far beyond the limit, though
    the motion's own accelerations are within it. The report keeps a stride that RUN.json names, even 1."""
    run, _, true_acc = sine_run(inputs, tmp_path, {"accel_stride": 1})
    _, data = read_table(run)
    limit = 0.63
    naive = np.abs(np.diff(data[:, 2:6], 2, axis=0)).max(axis=0) / 1e-3**2
    assert np.abs(true_acc).max() < 0.9 * limit
    assert np.all(naive > 1.4 * limit), naive  # the quantum alone: up to 2 q / Ts^2 = 1 rad/s^2
    case = cases.load_case(run, None, "")
    assert case.accel.stride == 1 and case.accel.origin == "RUN.json"
    assert case.run_metrics["peak_acc_over_limit"] == pytest.approx(naive.max() / limit, rel=1e-9)
    assert case.accel.bound_rad_s2 == pytest.approx(4 * QUANTUM / 1e-3**2)  # 2 rad/s^2, stated as such


def test_report_peak_acc_of_quantised_feedback_is_within_its_bound_of_the_true_peak(sine_report):
    out, t, true_acc, _ = sine_report
    s = json.loads((out / "summary.json").read_text())["run"]
    m = UPLOAD_STRIDE
    bound = 4 * QUANTUM / (m * 1e-3) ** 2
    assert s["acceleration"] == {
        "stride": m, "stride_from": "feedback quantum", "quantum_rad": QUANTUM,
        "quantisation_bound_rad_s2": pytest.approx(bound),
        "label": "acceleration: second difference over m = 15 samples (±0.0089 rad/s² quantisation bound)",
    }
    assert s["metrics"]["accel_stride"] == m
    got = np.array([s["metrics"]["peak_acc_rad_s2"][j] for j in ("alpha_A", "beta_A", "alpha_B", "beta_B")])
    true_peak = np.abs(true_acc[m:-m]).max(axis=0)  # where the strided differences are centred
    assert np.all(np.abs(got - true_peak) <= bound), (got, true_peak, bound)
    # and the stride's own averaging is far below the bound: sin(x)'s is 4 sin^2(w m Ts / 2) / (m Ts)^2, not w^2
    w = 2 * np.pi * FREQ
    assert np.all(np.abs(4 * np.sin(w * m * 1e-3 / 2) ** 2 / (m * 1e-3) ** 2 - w**2) * AMP < 0.02 * bound)
    assert s["metrics"]["peak_acc_over_limit"] == pytest.approx(got.max() / 0.63)
    assert s["metrics"]["peak_acc_over_limit"] < 0.9


def test_summary_md_gives_the_stride_and_its_bound_beside_peak_acc_over_limit(sine_report):
    out = sine_report[0]
    md = (out / "summary.md").read_text()
    lines = md.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("| peak \\|acc\\| / limit (eq. 3) |"))
    assert lines[i + 1] == "| acceleration stride m (samples) | 1 | 15 |"
    assert lines[i + 2] == "| quantisation bound 4q/(m Ts)² (rad/s²) | — | 0.008889 |"
    assert ("- acceleration: second difference over m = 15 samples (±0.0089 rad/s² quantisation bound); "
            "stride from feedback quantum; joints quantised to 5e-07 rad") in lines
    assert "(q[k+m] − 2 q[k] + q[k−m]) / (m Ts)²" in md


def test_fig6_draws_and_labels_the_strided_accelerations_and_fig5_is_as_before(sine_report):
    out, t, _, figs = sine_report
    s = json.loads((out / "summary.json").read_text())
    run_fig = figs["Achieved joint motion of the run (cooperative plan"]
    plan_fig = figs["Commanded joint motion of the plan (cooperative"]
    m, n = UPLOAD_STRIDE, len(t)
    label = "acceleration: second difference over m = 15 samples\n(±0.0089 rad/s² quantisation bound)"
    peaks = s["run"]["metrics"]["peak_acc_rad_s2"]
    for col, joints in enumerate((("alpha_A", "beta_A"), ("alpha_B", "beta_B"))):
        ax_a = run_fig.axes[4 + col]  # rows position, velocity, acceleration; columns A, B
        assert ax_a.get_ylabel() == "acceleration (rad/s²)"
        assert ax_a.get_title() == label
        traces = ax_a.get_lines()[:2]
        for line, j in zip(traces, joints):
            assert np.array_equal(line.get_xdata(), t[m : n - m])  # centred on the sample each is about
            assert np.max(np.abs(line.get_ydata())) == pytest.approx(peaks[j], rel=1e-12)
        ax_p = plan_fig.axes[4 + col]
        assert ax_p.get_title() == ""  # the plan's figure is unlabelled, its differences at Ts, at rest
        assert len(ax_p.get_lines()[0].get_xdata()) == n
    plan_peaks = s["plan"]["metrics"]["peak_acc_rad_s2"]
    assert np.max(np.abs(plan_fig.axes[4].get_lines()[1].get_ydata())) == pytest.approx(plan_peaks["beta_A"])


def test_a_stride_in_run_json_is_used_and_its_bound_stated(inputs, tmp_path):
    run, _, _ = sine_run(inputs, tmp_path, {"accel_stride": 7})
    case = cases.load_case(run, None, "")
    assert (case.accel.stride, case.run_metrics["accel_stride"]) == (7, 7)
    assert case.accel.bound_rad_s2 == pytest.approx(4 * QUANTUM / (7e-3) ** 2)
    assert case.accel.label() == ("acceleration: second difference over m = 7 samples "
                                  "(±0.041 rad/s² quantisation bound)")
    md = summaries.markdown(summaries.finite_or_none(summaries.build_summary(case, [], [])))
    assert "| acceleration stride m (samples) | 1 | 7 |" in md
    assert "| quantisation bound 4q/(m Ts)² (rad/s²) | — | 0.04082 |" in md


@pytest.mark.parametrize("stride", [0, -3, 2.5, True, "15"])
def test_a_malformed_stride_in_run_json_is_a_clean_error(inputs, tmp_path, stride):
    run, _, _ = sine_run(inputs, tmp_path, {"accel_stride": stride})
    with pytest.raises(InputError, match="accel_stride"):
        cases.load_case(run, None, "")


def test_a_run_too_short_for_the_stride_gets_the_longest_that_fits(inputs, tmp_path):
    run, _, _ = sine_run(inputs, tmp_path, None)
    header, data = read_table(run)
    meta = json.loads(run.with_suffix(".json").read_text())
    short = tmp_path / "short.csv"
    with short.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([repr(v) if h not in ("cycle", "status_A", "status_B") else str(int(v))
                     for h, v in zip(header, r)] for r in data[:12].tolist())
    short.with_suffix(".json").write_text(json.dumps({**meta, "complete": False, "cycles": 12}))
    case = cases.load_case(short, None, "")
    assert case.accel.stride == 5  # 12 rows: k - 5 .. k + 5 fits for k = 5, 6
    assert case.accel.origin == "feedback quantum, shortened to fit the run"
    assert case.run_metrics["peak_acc_rad_s2"]["beta_A"] > 0
