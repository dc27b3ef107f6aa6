"""The command line on real files: outputs, metadata and clean errors."""

import csv
import json
import math

import numpy as np
import pytest

from cocontour.core import kinematics as K
from cocontour.files.cell_file import default_cell_text, load_cell
from cocontour.cli import main
from cocontour.core.servo import simulate

JOINTS = ("alpha_A", "beta_A", "alpha_B", "beta_B")


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def test_plan_then_simulate_writes_the_documented_files(tmp_path, capsys):
    plan, run = tmp_path / "plan.csv", tmp_path / "run.csv"
    assert main(["plan", "-o", str(plan)]) == 0
    out = capsys.readouterr().out
    assert "peak |joint acceleration|" in out and "contour error" in out
    header, data = read_csv(plan)
    # the setpoints to send, then the joint motion they produce (compensated: the default)
    assert header == ["t", "alpha_A", "beta_A", "alpha_B", "beta_B",
                      "alpha_A_desired", "beta_A_desired", "alpha_B_desired", "beta_B_desired"]
    cell = load_cell()
    np.testing.assert_allclose(data[:, 0], np.arange(len(data)) * cell.ts_s, atol=1e-12)
    meta = json.loads((tmp_path / "plan.json").read_text())
    assert meta["method"] == "paper" and meta["mono"] is False
    assert meta["compensation"]["method"] == "exact-inversion"
    assert meta["contour"] == {"kind": "s-curve", "radius_m": 0.01}
    for key in ("duration_s", "peak_vel_rad_s", "peak_acc_rad_s2", "H_max_rad_s", "H_mean_rad_s",
                "contour_error_max_m", "contour_error_rms_m"):
        assert key in meta["metrics"]
    for key in ("wall_s", "nodes_expanded", "fold_backs"):
        assert key in meta["planner"]

    assert main(["simulate", str(plan), "-o", str(run)]) == 0
    header, rdata = read_csv(run)
    assert header == ["t", "cycle", "alpha_A", "beta_A", "alpha_B", "beta_B", "X_in", "Y_in", "status_A", "status_B"]
    np.testing.assert_array_equal(rdata[:, 1], np.arange(len(data)))
    # the achieved joints are the servo model of the plan, the contour its FK (eq. 5)
    np.testing.assert_allclose(rdata[:, 2:6], simulate(data[:, 1:5], 25.0, 150.0, 1e-3), atol=1e-15)
    X, Y = K.relative(cell, rdata[:, 2:6])
    np.testing.assert_allclose(rdata[:, 6], X, atol=1e-15)
    np.testing.assert_allclose(rdata[:, 7], Y, atol=1e-15)
    rmeta = json.loads((tmp_path / "run.json").read_text())
    assert rmeta["accepted"] is True and rmeta["acceptance"]["reasons"] == []
    assert capsys.readouterr().out.startswith("simulate: run accepted (joint limits, contour error within bounds)")


def test_simulate_judges_the_run_against_the_limits_and_the_contour_bound(tmp_path, capsys):
    from cocontour.core.acceptance import EXIT_NOT_ACCEPTED
    from cocontour.files.planio import read_plan, write_plan

    plan = tmp_path / "plan.csv"
    assert main(["plan", "--no-compensation", "-o", str(plan)]) == 0
    assert main(["simulate", str(plan), "-o", str(tmp_path / "r.csv"), "--max-contour-error", "1e-5"]) \
        == EXIT_NOT_ACCEPTED                                  # the servo's lag is about 22 um
    capsys.readouterr()
    meta = json.loads((tmp_path / "r.json").read_text())
    assert meta["accepted"] is False and meta["acceptance"]["contour_error"]["max_m"] > 1e-5
    # the same motion in 4/5 of the time: accelerations x 25/16 = 0.98 rad/s^2 > 0.63
    p = read_plan(plan)
    fast = tmp_path / "fast.csv"
    write_plan(fast, p.ts, p.qs[np.minimum(np.rint(np.arange(len(p.qs)) * 1.25).astype(int), len(p.qs) - 1)],
               p.meta)
    assert main(["simulate", str(fast), "-o", str(tmp_path / "f.csv")]) == EXIT_NOT_ACCEPTED
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("simulate: run NOT ACCEPTED: ") and "over its limit 0.63" in first, first


def test_mono_plan_keeps_robot_b_still(tmp_path):
    plan = tmp_path / "mono.csv"
    assert main(["plan", "--mono", "-o", str(plan)]) == 0
    _, data = read_csv(plan)
    assert np.ptp(data[:, 3]) == 0 and np.ptp(data[:, 4]) == 0  # setpoints, compensated
    assert np.ptp(data[:, 7]) == 0 and np.ptp(data[:, 8]) == 0  # and the joint motion
    assert json.loads((tmp_path / "mono.json").read_text())["mono"] is True


@pytest.mark.parametrize("contour", ["circle", "line"])
def test_other_built_in_contours(tmp_path, contour):
    plan = tmp_path / "p.csv"
    assert main(["plan", "--contour", contour, "-o", str(plan)]) == 0
    _, data = read_csv(plan)
    # the joint motion (the desired columns) keeps the limit; the compensated setpoints
    # that produce it step where the acceleration does, so their own differences do not
    joints = data[:, 5:9]
    acc = np.diff(np.vstack([joints[:1], joints, joints[-1:]]), 2, axis=0) / 1e-6
    assert np.abs(acc).max() <= 0.63 * (1 + 1e-9)
    sp = data[:, 1:5]
    assert (np.abs(np.diff(sp, 2, axis=0)) / 1e-6).max() > 10 * 0.63


def test_csv_contour_plan(tmp_path):
    c = tmp_path / "c.csv"
    rows = (f"{0.01 * math.sin(a):.6f},{0.01 * (1 - math.cos(a)):.6f}" for a in np.linspace(0, 2, 30))
    c.write_text("x,y\n" + "\n".join(rows) + "\n")
    plan = tmp_path / "p.csv"
    assert main(["plan", "--contour", str(c), "-o", str(plan)]) == 0
    meta = json.loads((tmp_path / "p.json").read_text())
    # 30 points 0.69 mm apart on an arc of radius 1 cm: samples of a curve, fitted; the spec lists
    # the pieces it made and how it read the file
    spec = meta["contour"]
    assert spec["kind"] == "pieces" and spec["summary"]["input_points"] == 30
    assert spec["summary"]["pieces"] == {"line": 0, "arc": 0, "curve": 1}
    assert spec["summary"]["max_fit_distance_m"] <= 5e-6


def run_error(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 1
    assert err.strip().splitlines()[-1].startswith("error: ") and "Traceback" not in err
    return err


def test_unreachable_contour_is_a_clean_error(tmp_path, capsys):
    plan = tmp_path / "p.csv"
    err = run_error(["plan", "--mono", "--contour", "line", "--length", "0.5", "-o", str(plan)], capsys)
    # the first point beyond robot A's reach: 0.5 m from its base, 0.2 m out from the start at (0.3, 0.3) m
    assert "leaves the cell's reach" in err and "robot A alone" in err
    s_mm = float(err.split("at s = ")[1].split()[0])
    assert math.hypot(0.3 + s_mm / 1e3, 0.3) == pytest.approx(0.5, abs=1e-3)
    assert list(tmp_path.iterdir()) == []


def test_a_speed_the_pair_cannot_give_is_refused_before_the_search(tmp_path, capsys):
    plan = tmp_path / "p.csv"
    err = run_error(["plan", "--speed", "0.5", "--accel", "5", "--budget", "500", "-o", str(plan)], capsys)
    assert "cannot be followed at this speed" in err and "Try --speed" in err and "--profile adaptive" in err
    assert list(tmp_path.iterdir()) == []


def test_infeasible_search_names_segment_and_suggests(tmp_path, capsys):
    plan = tmp_path / "p.csv"
    err = run_error(["plan", "--grid", "3", "--budget", "500", "-o", str(plan)], capsys)
    assert "segment" in err and "best H" in err and "--grid" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda t: t.replace("kp_1_s = 25.0", "kp_1_s = -25.0"), r"\[servo\]: key 'kp_1_s' must be > 0"),
        (lambda t: t.replace("l2_m = 0.27", "l2_m = nan"), r"\[robot_a\]: key 'l2_m' must be finite"),
        (lambda t: t.replace("segment_factor = 50", ""), r"'segment_factor' must be a whole number"),
        (lambda t: t.replace("x_b0_m = 0.60", "x_b0_m = 0.60\ncolour = 1"), r"unknown key 'placement.colour'"),
        (lambda t: t.replace("[servo]", "[servo"), r"not valid TOML"),
        (lambda t: t.replace("meeting_point_m = [0.30, 0.30]", "meeting_point_m = [0.9, 0.30]"), r"outside a robot's reach"),
        (lambda t: t.replace("kv_1_s = 150.0", "kv_1_s = 10.0"),
         r"\[servo\]: kp_1_s = 25, kv_1_s = 10 at ts_s = 0.001: damping ratio .* below 0.707.* the nodes refuse"),
        (lambda t: t.replace("ts_s = 0.001", "ts_s = 0.005"), r"fastest closed-loop pole times Ts is 0.592"),
    ],
)
def test_bad_cell_file_names_the_key(tmp_path, capsys, edit, match):
    cell = tmp_path / "cell.toml"
    cell.write_text(edit(default_cell_text()))
    err = run_error(["plan", "--cell", str(cell), "-o", str(tmp_path / "p.csv")], capsys)
    assert str(cell) in err
    import re

    assert re.search(match, err), err
    assert not (tmp_path / "p.csv").exists()


def test_bad_plan_file_names_the_line(tmp_path, capsys):
    plan = tmp_path / "p.csv"
    assert main(["plan", "-o", str(plan)]) == 0
    lines = plan.read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[0], "9.0", 1)
    plan.write_text("\n".join(lines) + "\n")
    err = run_error(["simulate", str(plan), "-o", str(tmp_path / "r.csv")], capsys)
    assert "line 6" in err and "Ts" in err
    assert not (tmp_path / "r.csv").exists()


def test_cell_command_prints_a_loadable_default(tmp_path, capsys):
    assert main(["cell"]) == 0
    text = capsys.readouterr().out
    f = tmp_path / "c.toml"
    f.write_text(text)
    assert load_cell(f).start_q_rad == load_cell().start_q_rad


def test_metrics_never_difference_across_lost_cycles(cell, s_curve):
    from cocontour.core.metrics import motion_metrics

    qs = np.tile(np.array(cell.start_q_rad), (200, 1))
    qs[:, 0] += 1e-3 * np.arange(200) * cell.ts_s  # 1e-3 rad/s, no acceleration
    lossy = qs.copy()
    lossy[50:60] = np.nan  # ten lost cycles: a 10-sample jump if differenced across
    m = motion_metrics(cell, s_curve, lossy, at_rest=False)
    assert m["peak_vel_rad_s"]["alpha_A"] == pytest.approx(1e-3, rel=1e-6)
    assert m["peak_acc_rad_s2"]["alpha_A"] < 1e-6
    assert m["duration_s"] == pytest.approx(199 * cell.ts_s)


def test_strided_accelerations_see_through_quantisation(cell):
    from cocontour.core.metrics import accelerations, quantised_stride

    ts, q = cell.ts_s, 5e-7
    t = np.arange(3000) * ts
    true = 0.5 * 0.3 * t**2  # constant 0.3 rad/s^2
    quantised = np.round(true / q) * q
    at_ts = accelerations(quantised[:, None], ts, at_rest=False)
    assert np.abs(at_ts).max() > 0.9  # quantisation noise dominates at Ts
    m = quantised_stride(q, ts)
    strided = accelerations(quantised[:, None], ts, at_rest=False, stride=m)
    assert np.abs(strided - 0.3).max() <= 4 * q / (m * ts) ** 2 + 1e-12
    assert 4 * q / (m * ts) ** 2 <= 0.01


# --- plan --fastest ---------------------------------------------------------------------------

def test_fastest_balanced_writes_a_time_optimal_plan_within_limits(tmp_path, capsys):
    from cocontour.plan.fastest import stream_limit_ratios

    plan = tmp_path / "fast.csv"
    assert main(["plan", "--fastest", "--method", "balanced", "-o", str(plan)]) == 0
    out = capsys.readouterr().out
    assert "fastest traversal found:" in out
    header, data = read_csv(plan)
    meta = json.loads((tmp_path / "fast.json").read_text())
    assert meta["method"] == "time-optimal" and meta["profile"]["kind"] == "time-optimal"
    cell = load_cell()
    joints = data[:, [header.index(f"{j}_desired") for j in JOINTS]]      # the joint motion
    r = stream_limit_ratios(cell, joints)  # the file as written, checked independently
    assert np.all(r["accel"] <= 1.0 + 1e-9)
    # compensated (the default): the servo model driven by the setpoints moves the joints so
    np.testing.assert_allclose(simulate(data[:, 1:5], cell.kp_1_s, cell.kv_1_s, cell.ts_s), joints, atol=1e-9)
    assert meta["profile"]["duration_s"] <= 0.55 * 2.46  # TOPP-RA's mono optimum of the paper's case (bench)
    assert meta["profile"]["duration_s"] == pytest.approx(float(out.split("fastest traversal found: ")[1].split()[0]),
                                                          abs=1e-4)


@pytest.mark.parametrize("args, mono", [(["--mono"], True), (["--grid", "5"], False)], ids=["mono", "cooperative"])
def test_fastest_paper_searches_the_trapezoid(tmp_path, capsys, args, mono):
    from cocontour.plan.fastest import within_limits

    plan = tmp_path / "mono.csv"
    assert main(["plan", "--fastest", *args, "-o", str(plan)]) == 0
    out = capsys.readouterr().out
    meta = json.loads((tmp_path / "mono.json").read_text())
    assert meta["method"] == "paper" and meta["mono"] is mono and meta["profile"]["kind"] == "trapezoid"
    # faster than the paper's settings, and the profile recorded is the one found, not --speed/--accel
    assert meta["profile"]["duration_s"] < 4.14
    assert meta["profile"]["speed_m_s"] != 0.02
    assert "trapezoid search" in out
    header, data = read_csv(plan)
    assert within_limits(load_cell(), data[:, [header.index(f"{j}_desired") for j in JOINTS]])


@pytest.mark.parametrize("args, match", [
    (["--method", "balanced", "--mono"], "--mono"),
    (["--profile", "s-curve"], "--profile"),
    (["--method", "balanced", "--profile", "trapezoid"], "--profile"),
    (["--method", "balanced", "--speed", "0.05"], "--speed"),
    (["--accel", "0.1"], "--accel"),
    (["--jerk", "5"], "--jerk"),
    (["--budget", "10"], "--budget"),
])
def test_fastest_refuses_options_it_does_not_use(tmp_path, capsys, args, match):
    plan = tmp_path / "p.csv"
    assert main(["plan", "--fastest", *args, "-o", str(plan)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and match in err
    assert not plan.exists() and not (tmp_path / "p.json").exists()


def test_plan_does_not_import_the_can_stack(tmp_path):
    # only `upload` needs cantools and python-can: the other subcommands start without them
    import subprocess
    import sys

    code = ("import sys; from cocontour.cli import main; "
            f"rc = main(['plan', '--contour', 'line', '-o', {str(tmp_path / 'p.csv')!r}]); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('can', 'cantools', 'matplotlib') "
            "or m == 'cocontour.upload.run')); sys.exit(rc)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
