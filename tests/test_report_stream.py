"""The streamed report against the whole-array computation it replaced.

The oracle is the old path: the files read whole with the csv module (not planio), then
motion_metrics, peak_jerks and collision.min_clearance on the whole arrays. The streamed
report (`cases.load_case`) reads the same files in blocks of 1 to 4,000 rows, some smaller
than the stride window of 2 m + 1 = 31 rows, so a window spans up to 31 blocks. Its peaks,
minimum clearance and counts must equal the oracle's exactly; H mean and RMS (sums taken
in another order) to 1e-12. The figures' envelope (series.Envelope) is checked against
numpy's min and max over each bin. A report of a run longer than one block, drawn decimated,
must write every file, say what was decimated, and keep the peaks in what it draws.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cocontour import cli
from cocontour.core import collision
from cocontour.core.contour import from_spec
from cocontour.core.errors import InputError
from cocontour.core.metrics import motion_metrics, peak_jerks
from cocontour.files import planio
from cocontour.files.cell_file import cell_from_dict
from cocontour.report import cases, figures, series
from cocontour.report import write as report

JOINTS = ("alpha_A", "beta_A", "alpha_B", "beta_B")
STRIDE = 15
LOST = {"A": range(700, 712), "B": range(1500, 1503)}   # lost feedback: NaN joints, status -1
FAULT_B = range(1800, 1830)                             # node B status 4


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


def write_csv(path: Path, header: list[str], data: np.ndarray) -> None:
    ints = {"cycle", "status_A", "status_B"}
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in data.tolist():
            w.writerow([str(int(v)) if h in ints and math.isfinite(v) else repr(v) for h, v in zip(header, r)])


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """A compensated plan, its simulated run, and an upload-like copy of the run (lost feedback,
    statuses, stride 15 in RUN.json)."""
    d = tmp_path_factory.mktemp("stream")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(d)
        for argv in (["plan", "-o", "plan.csv"], ["simulate", "plan.csv", "-o", "run.csv"]):
            assert cli.main(argv) == 0, argv
    header, data = read_csv(d / "run.csv")
    col = {h: i for i, h in enumerate(header)}
    for robot, rows in LOST.items():
        for i in rows:
            data[i, col[f"alpha_{robot}"]] = data[i, col[f"beta_{robot}"]] = np.nan
            data[i, col[f"status_{robot}"]] = -1
    data[list(FAULT_B), col["status_B"]] = 4
    write_csv(d / "upload.csv", header, data)
    meta = json.loads((d / "run.json").read_text())
    meta.update(source="upload", metrics={**meta["metrics"], "accel_stride": STRIDE})
    (d / "upload.json").write_text(json.dumps(meta))
    return d


def oracle(d: Path, run_name: str, stride: int) -> dict:
    """The whole-array numbers of the old report, from the files read whole with csv."""
    meta = json.loads((d / "plan.json").read_text())
    cell, contour = cell_from_dict(meta["cell"], "test"), from_spec(meta["contour"])
    ph, plan = read_csv(d / "plan.csv")
    desired = plan[:, 5:9] if len(ph) == 9 else plan[:, 1:5]
    rh, run = read_csv(d / run_name)
    qs = run[:, [rh.index(j) for j in JOINTS]]
    st = run[:, [rh.index("status_A"), rh.index("status_B")]]
    return {
        "plan": motion_metrics(cell, contour, desired, at_rest=True),
        "run": motion_metrics(cell, contour, qs, at_rest=False, accel_stride=stride),
        "jerk": peak_jerks(desired, cell.ts_s),
        "plan_clr": collision.min_clearance(cell, desired),
        "run_clr": collision.min_clearance(cell, qs),
        "nonzero": tuple(int(x) for x in np.sum(st != 0, axis=0)),
        "lost": tuple(int(x) for x in np.sum(st == -1, axis=0)),
        "without": int(np.sum(~np.all(np.isfinite(qs), axis=1))),
        "rows": (len(run), len(plan)),
    }


def assert_same(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for k, w in want.items():
        if isinstance(w, dict):
            assert got[k] == w, k                              # peaks per joint: bit for bit
        elif k in ("H_mean_rad_s", "contour_error_rms_m"):
            assert got[k] == pytest.approx(w, rel=1e-12), k   # sums in another order
        else:
            assert got[k] == w, k


@pytest.fixture(scope="module")
def oracles(files) -> dict:
    return {"run.csv": oracle(files, "run.csv", 1), "upload.csv": oracle(files, "upload.csv", STRIDE)}


# block sizes: 2 rows; smaller than the stride window (31 rows) and not dividing anything; the default
@pytest.mark.parametrize("block_rows", [2, 7, 30, 997, None])
@pytest.mark.parametrize("run_name", ["run.csv", "upload.csv"])
def test_streamed_numbers_equal_the_whole_array_ones(files, oracles, block_rows, run_name):
    want = oracles[run_name]
    case = cases.load_case(files / run_name, None, "", block_rows=block_rows, max_bins=64)
    assert case.accel.stride == (STRIDE if run_name == "upload.csv" else 1)
    assert_same(case.plan_metrics, want["plan"])
    assert_same(case.run_metrics, want["run"])
    assert np.array_equal(case.plan_motion.peak_jerk, want["jerk"])
    for got, clr in ((case.plan_motion.clearance, want["plan_clr"]), (case.run_motion.clearance, want["run_clr"])):
        assert (got.min_m, got.sample, got.t_s, got.link_a, got.link_b) == \
            (clr.min_m, clr.sample, clr.t_s, clr.link_a, clr.link_b)
    assert (case.status.nonzero, case.status.lost, case.status.without_joints) == \
        (want["nonzero"], want["lost"], want["without"])
    assert (case.run.rows, case.plan.rows) == want["rows"]
    if run_name == "upload.csv":  # the fixture's faults are there to be counted
        assert want["lost"] == (12, 3) and want["nonzero"] == (12, 33)


def envelope_oracle(y: np.ndarray, w: int) -> tuple[np.ndarray, np.ndarray]:
    """numpy's nanmin and nanmax over bins of w samples (NaN for a bin without a finite value)."""
    n = len(y)
    pad = np.full((-n) % w, np.nan)
    b = np.concatenate([y, pad]).reshape(-1, w)
    fin = np.isfinite(b)
    lo = np.where(fin.any(axis=1), np.min(np.where(fin, b, np.inf), axis=1), np.nan)
    hi = np.where(fin.any(axis=1), np.max(np.where(fin, b, -np.inf), axis=1), np.nan)
    return lo, hi


@pytest.mark.parametrize("n, max_bins, seed", [(50, 64, 0), (128, 64, 1), (129, 64, 2), (5000, 64, 3),
                                               (100_003, 100, 4)])
def test_envelope_keeps_each_bins_min_and_max_in_sample_order(n, max_bins, seed):
    rng = np.random.default_rng(seed)
    y = np.cumsum(rng.normal(size=n))
    y[rng.integers(0, n, size=n // 50 + 1)] = np.nan
    y[n // 3 : n // 3 + 5] = np.inf                      # non-finite: left out, as NaN is
    y[rng.integers(0, n)] = 1e6                          # a spike must survive
    env = series.Envelope(1, payload=1, max_bins=max_bins)
    k = 0
    while k < n:                                         # blocks of random sizes, some longer than a bin
        m = int(rng.integers(1, 3 * max_bins))
        env.add(k, y[k : k + m], np.arange(k, min(n, k + m))[:, None] * 10.0)
        k += m
    assert env.n == n
    assert env.bins <= 2 * max_bins
    if n <= 2 * max_bins:
        assert env.w == 1
    else:
        assert env.w > 1
    idx, vals, pay = env.points(0)
    assert np.all(np.diff(idx) > 0)                      # in sample order, each sample once
    got = np.isfinite(vals)
    assert np.array_equal(pay[got, 0], idx[got] * 10.0)  # the payload is the sample's own
    assert np.array_equal(vals[got], y[idx[got]])        # every point is a sample as it was
    w = env.drawn().w                                    # the bins drawn (coarser than kept, if decimated)
    lo, hi = envelope_oracle(y, w)
    b = idx // w
    for i in range(len(lo)):                             # each bin: its min and its max, or one NaN
        mine = vals[b == i]
        if math.isnan(lo[i]):
            assert len(mine) == 1 and math.isnan(mine[0])
        else:
            assert (np.min(mine), np.max(mine)) == (lo[i], hi[i])
    assert np.nanmax(vals) == 1e6


def test_by_position_keeps_each_stretchs_min_and_max_with_its_payload():
    rng = np.random.default_rng(6)
    x, y = rng.uniform(0, 10, size=20_000), rng.normal(size=20_000)
    y[::97] = np.nan
    b = series.ByPosition(10.0, 2, bins=50)
    for k in range(0, len(x), 777):
        b.add(x[k : k + 777], y[k : k + 777], np.column_stack([x, y])[k : k + 777])
    (lo, plo), (hi, phi) = b.curves()
    which = np.minimum((x / 10 * 50).astype(int), 49)
    for i in range(50):
        mine = y[(which == i) & np.isfinite(y)]
        assert (lo[i], hi[i]) == (mine.min(), mine.max())
        assert plo[i, 1] == lo[i] and phi[i, 1] == hi[i]          # the payload of that very sample
        assert int(plo[i, 0] / 10 * 50) == i


def test_diffs_over_blocks_equal_the_whole_array_difference():
    rng = np.random.default_rng(5)
    q = rng.normal(size=(500, 4))
    m, ts = 9, 1e-3
    want = (q[2 * m :] - 2 * q[m:-m] + q[: -2 * m]) / (m * ts) ** 2
    d = series.Diffs(2 * m + 1, lambda e: (e[2 * m :] - 2 * e[m:-m] + e[: -2 * m]) / (m * ts) ** 2)
    parts, k = [], 0
    for size in [1, 3, 17, 2, 100, 1, 1, 375]:
        got = d.feed(q[k : k + size])
        k += size
        if got is not None:
            assert got[0] == sum(len(p) for p in parts)
            parts.append(got[1])
    assert k == len(q)
    assert np.array_equal(np.concatenate(parts), want)
    # padded: a commanded stream at rest before and after (metrics._extend)
    d = series.Diffs(3, lambda e: np.diff(e, 2, axis=0) / ts**2, pad=1)
    parts = [x[1] for x in (d.feed(q[:5]), d.feed(q[5:]), d.finish()) if x is not None]
    ext = np.vstack([q[:1], q, q[-1:]])
    assert np.array_equal(np.concatenate(parts), np.diff(ext, 2, axis=0) / ts**2)


@pytest.fixture(scope="module")
def long_report(files, tmp_path_factory):
    """The upload-like run reported in blocks of 500 rows with envelopes of at most 2 x 128 bins:
    a run of 4,348 rows, nine blocks, drawn decimated. The figures are kept as drawn."""
    out = tmp_path_factory.mktemp("long") / "report"
    drawn = []
    real_png = figures._png

    def keep(fig):
        drawn.append(fig)
        return real_png(fig)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(planio, "PLAN_BLOCK_ROWS", 500)
        mp.setattr(series, "MAX_BINS", 128)
        mp.setattr(series, "DRAW_BINS", 64)
        mp.setattr(figures, "_png", keep)
        written = report.write_report(files / "upload.csv", out_dir=out)
    return out, written, {f.get_suptitle().split(",")[0]: f for f in drawn}


def test_a_run_longer_than_a_block_gets_every_file_and_says_what_was_decimated(files, oracles, long_report):
    out, written, figs = long_report
    assert {p.name for p in written} == {"fig5_plan_joints.png", "fig6_run_joints.png", "fig8_contours.png",
                                         "contour_error.png", "clearance.png", "summary.md", "summary.json"}
    for p in written:
        assert p.stat().st_size > 1000
    rows = oracles["upload.csv"]["rows"][0]
    assert rows > 4 * 500  # longer than several blocks
    s = json.loads((out / "summary.json").read_text())
    assert_same(s["run"]["metrics"], oracles["upload.csv"]["run"])
    assert_same(s["plan"]["metrics"], oracles["upload.csv"]["plan"])
    notes = [n for n in s["notes"] if "bins of" in n]
    assert len(notes) == 2 and all(f"{rows:,} samples" in n for n in notes), s["notes"]
    assert "bins of" in (out / "summary.md").read_text()
    for title, fig in figs.items():
        what = "per stretch of contour" if title.startswith("Relative contour") else "bins of"
        assert what in fig.get_suptitle(), title


def test_the_decimated_figures_keep_the_peaks(oracles, long_report):
    _, _, figs = long_report
    want = oracles["upload.csv"]
    run_fig = figs["Achieved joint motion of the run (cooperative plan"]
    for col, joints in enumerate((("alpha_A", "beta_A"), ("alpha_B", "beta_B"))):
        for row, key in ((1, "peak_vel_rad_s"), (2, "peak_acc_rad_s2")):
            lines = run_fig.axes[2 * row + col].get_lines()[:2]
            for line, j in zip(lines, joints):
                y = np.asarray(line.get_ydata(), dtype=float)
                assert len(y) <= 2 * 2 * 64                    # decimated: two points a bin at most
                assert np.nanmax(np.abs(y)) == want["run"][key][j], (row, j)
    clr = next(f for t, f in figs.items() if t.startswith("Clearance"))
    traces = {line.get_label().split(": min")[0]: np.asarray(line.get_ydata(), dtype=float)
              for line in clr.axes[0].get_lines() if ": min" in line.get_label()}
    assert set(traces) == {"paper, commanded", "paper, achieved"}, set(traces)
    assert np.nanmin(traces["paper, commanded"]) == pytest.approx(want["plan_clr"].min_m * 1e3, rel=1e-15)
    assert np.nanmin(traces["paper, achieved"]) == pytest.approx(want["run_clr"].min_m * 1e3, rel=1e-15)
    fig8 = next(f for t, f in figs.items() if t.startswith("Relative contour"))
    bottom = fig8.axes[1].get_lines()[:2]                  # the smallest and largest d at each stretch
    d_drawn = np.concatenate([np.asarray(line.get_ydata(), dtype=float) for line in bottom])
    assert np.nanmax(np.abs(d_drawn)) == pytest.approx(want["run"]["contour_error_max_m"] * 1e6, rel=1e-9)
    s_drawn = np.asarray(bottom[0].get_xdata(), dtype=float)
    assert np.all(np.diff(s_drawn[np.isfinite(s_drawn)]) > 0)   # along the contour, not back and forth
    err = next(f for t, f in figs.items() if t.startswith("Normal contour error"))
    run_err = np.asarray(err.axes[0].get_lines()[1].get_ydata(), dtype=float)
    assert np.nanmax(run_err) == pytest.approx(want["run"]["contour_error_max_m"] * 1e6, rel=1e-15)


@pytest.mark.parametrize("fault", ["text", "nan_t", "short", "t_off", "plan_text"])
def test_bad_files_get_the_whole_file_readers_error_at_any_block_size(files, tmp_path, fault):
    """The message of a fault past the first blocks is the one the whole-file path gave."""
    rh, run = read_csv(files / "upload.csv")
    ph, plan = read_csv(files / "plan.csv")
    meta = json.loads((files / "upload.json").read_text())
    plan_path = tmp_path / "plan.csv"
    write_csv(plan_path, ph, plan)
    (tmp_path / "plan.json").write_text((files / "plan.json").read_text())
    meta["plan"] = str(plan_path)
    run_path = tmp_path / "run.csv"
    if fault == "short":
        run = run[:3000]                                  # a complete run must have the plan's samples
    if fault == "t_off":
        run[2345, 0] += 1e-6
    write_csv(run_path, rh, run)
    (tmp_path / "run.json").write_text(json.dumps(meta))
    if fault in ("text", "nan_t"):
        lines = run_path.read_text().splitlines(keepends=True)
        cells = lines[3001].split(",")
        cells[0 if fault == "nan_t" else 3] = "nan" if fault == "nan_t" else "oops"
        lines[3001] = ",".join(cells)
        run_path.write_text("".join(lines))
    if fault == "plan_text":
        lines = plan_path.read_text().splitlines(keepends=True)
        lines[3500] = lines[3500].replace(",", ",x", 1)
        plan_path.write_text("".join(lines))
    with pytest.raises(InputError) as whole:
        cases.load_case(run_path, None, "HINT", block_rows=10**7)   # one block: the whole file at once
    if fault in ("text", "nan_t"):
        with pytest.raises(InputError) as old:
            planio.read_run(run_path)
        assert str(old.value) == str(whole.value)
    if fault == "plan_text":
        with pytest.raises(InputError) as old:
            planio.read_plan(plan_path)
        assert str(old.value) == str(whole.value)
    for block_rows in (499, 2000):
        with pytest.raises(InputError) as streamed:
            cases.load_case(run_path, None, "HINT", block_rows=block_rows)
        assert str(streamed.value) == str(whole.value)
    expect = {"text": "line 3002: column beta_A: not a number", "nan_t": "columns t, cycle, status_A",
              "short": "has 3000 samples but the plan", "t_off": "line 2347: t = ",
              "plan_text": "line 3501: "}[fault]
    assert expect in str(whole.value)
