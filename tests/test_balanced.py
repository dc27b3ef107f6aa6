"""The balanced method and its S-curve profile, against oracles written here.

Oracles: second and third differences of the sampled stream computed here
(not with metrics or balanced), the relative position by the kinematics of
eq. (5) against the contour, H of eq. (9) from the stream's knots, and the
split's own equations from forward kinematics. The goals of the method at
the paper's settings are tested as numbers: at most 0.6 times the mono
plan's peak acceleration, H no worse than the paper's (max and mean).
"""

import json
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cocontour.plan import balanced
from cocontour.core import collision
from cocontour.core import contour
from cocontour.core import kinematics as K
from cocontour.cli import main
from cocontour.core.errors import CocontourError
from cocontour.core.profile import Trapezoid


def d2_at_rest(qs, ts):
    ext = np.vstack([qs[:1], qs, qs[-1:]])
    return np.diff(ext, 2, axis=0) / ts**2


def d3_at_rest(qs, ts):
    ext = np.vstack([qs[:1], qs[:1], qs, qs[-1:], qs[-1:]])
    return np.diff(ext, 3, axis=0) / ts**3


def h_from_knots(qs, cell):
    knots = qs[:: cell.segment_factor]
    v = np.diff(knots, axis=0) / cell.segment_s
    return np.abs(np.abs(v[:, 0:2]).max(axis=1) - np.abs(v[:, 2:4]).max(axis=1))


def tool_positions(cell, qs):
    xa, ya = K.fk_a(cell, qs[:, 0], qs[:, 1])
    xb, yb = K.fk_b(cell, qs[:, 2], qs[:, 3])
    return np.stack([xa, ya], 1), np.stack([xb, yb], 1)


@pytest.fixture(scope="module")
def bal_plan(cell, s_curve, paper_profile):
    return balanced.plan_balanced(cell, s_curve, paper_profile)


# --------------------------------------------------------------------------- the paper's settings


def test_stream_holds_every_limit_and_the_jerk_bound(cell, bal_plan):
    acc = d2_at_rest(bal_plan.qs, cell.ts_s)
    assert np.all(np.abs(acc) <= cell.accel_limits * (1 + 1e-9))
    jerk = d3_at_rest(bal_plan.qs, cell.ts_s)
    bound = bal_plan.stats["jerk_bound_rad_s3"]
    assert bound == balanced.DEFAULT_JERK_RAD_S3
    assert np.abs(jerk).max() <= bound * (1 + 1e-9)
    assert bal_plan.stats["peak_jerk_rad_s3"] == pytest.approx(np.abs(jerk).max(), rel=1e-12)
    # the paper's bang-bang stream has jerks one to two orders of magnitude above it
    assert bal_plan.method == "balanced" and not bal_plan.mono


def test_commanded_relative_contour_is_exact(cell, s_curve, bal_plan):
    X, Y = K.relative(cell, bal_plan.qs)
    c0 = np.array(K.relative(cell, np.array(cell.start_q_rad)))
    rel = np.stack([X, Y], 1) - c0
    assert s_curve.distance(rel).max() < 1e-12
    want = s_curve.points(bal_plan.profile.s(bal_plan.ts))  # and where the profile says, sample by sample
    assert np.max(np.hypot(*(rel - want).T)) < 1e-12
    np.testing.assert_allclose(rel[-1], s_curve.points(s_curve.length)[0], atol=1e-12)  # the whole contour


def test_the_split_is_the_documented_linear_one(cell, bal_plan):
    """P_A = P_A0 + L dC and P_B = P_B0 + (L - I) dC at every sample, from forward kinematics."""
    lam = np.array(bal_plan.stats["split_matrix"])
    pa, pb = tool_positions(cell, bal_plan.qs)
    dc = (pa - pb) - (pa[0] - pb[0])
    np.testing.assert_allclose(pa - pa[0], dc @ lam.T, atol=1e-12)
    np.testing.assert_allclose(pb - pb[0], dc @ (lam - np.eye(2)).T, atol=1e-12)


def test_starts_at_the_cell_and_ends_at_rest(cell, bal_plan):
    np.testing.assert_allclose(bal_plan.qs[0], cell.start_q_rad, atol=1e-12)
    assert np.max(np.abs(bal_plan.qs[-1] - bal_plan.qs[-2])) / cell.ts_s < 1e-6
    assert len(bal_plan.qs) % cell.segment_factor == 1  # whole segments of T


def test_peak_acceleration_is_at_most_0_6_of_mono(cell, bal_plan, mono_plan):
    bal = np.abs(d2_at_rest(bal_plan.qs, cell.ts_s)).max()
    mono = np.abs(d2_at_rest(mono_plan.qs, cell.ts_s)).max()
    assert bal <= 0.6 * mono
    assert bal <= 0.3 * mono  # what it reaches: about 0.24
    # and the two robots share it: neither robot's peak is far above the other's
    per_robot = np.abs(d2_at_rest(bal_plan.qs, cell.ts_s)).max(axis=0).reshape(2, 2).max(axis=1)
    assert per_robot.max() <= 1.1 * per_robot.min()


def test_H_is_no_worse_than_the_papers(cell, bal_plan, coop_plan):
    h_bal, h_paper = h_from_knots(bal_plan.qs, cell), h_from_knots(coop_plan.qs, cell)
    assert h_bal.max() <= h_paper.max()
    assert h_bal.mean() <= h_paper.mean()
    np.testing.assert_allclose(bal_plan.hs, h_bal, atol=1e-15)


def test_duration_stays_comparable_to_the_trapezoid(bal_plan, paper_profile):
    assert paper_profile.duration_s < bal_plan.profile.duration_s <= 1.15 * paper_profile.duration_s


def test_keeps_the_clearance(cell, bal_plan):
    assert collision.min_clearance(cell, bal_plan.qs).min_m >= cell.min_clearance_m


def test_trapezoid_profile_gives_the_split_alone(cell, s_curve, paper_profile, mono_plan):
    """The split on the paper's own trapezoid: the acceleration goal holds without the S-curve (no jerk bound)."""
    plan = balanced.plan_balanced(cell, s_curve, paper_profile, balanced.BalancedOptions(profile="trapezoid"))
    assert plan.profile is paper_profile and plan.stats["jerk_bound_rad_s3"] is None
    assert np.abs(d2_at_rest(plan.qs, cell.ts_s)).max() <= 0.6 * np.abs(d2_at_rest(mono_plan.qs, cell.ts_s)).max()
    assert len(plan.qs) == len(mono_plan.qs)


# --------------------------------------------------------------------------- the S-curve profile


def finite_differences(prof, ts):
    t = np.arange(0.0, prof.duration_s + 10 * ts, ts)
    s = prof.s(t)
    return t, s, np.diff(s) / ts, np.diff(s, 2) / ts**2, np.diff(s, 3) / ts**3


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    length=st.floats(1e-3, 0.2),
    v=st.floats(0.002, 0.05),
    a=st.floats(0.002, 0.05),
    j=st.floats(0.01, 5.0),
    caps=st.lists(st.tuples(st.floats(0.05, 0.95), st.floats(0.0005, 0.05)), max_size=3),
)
def test_s_curve_profile_holds_its_limits_and_caps(length, v, a, j, caps):
    caps = sorted({round(x, 6): c for x, c in caps}.items())
    breaks = tuple(x * length for x, _ in caps)
    prof = balanced.SCurve(length, v, a, j, breaks, tuple(c for _, c in caps))
    ts = 1e-3
    t, s, vel, acc, jerk = finite_differences(prof, ts)
    assert s[0] == 0.0 and s[-1] == length
    assert np.all(np.diff(s) >= -1e-15)  # never backwards
    assert vel.max() <= v * (1 + 1e-9)
    assert np.abs(acc).max() <= a * (1 + 1e-6)
    assert np.abs(jerk).max() <= j * (1 + 1e-6) + 8 * np.finfo(float).eps * length / ts**3  # rounding of s
    # the speed at each capped point is within its cap (the profile's own v against its finite differences)
    np.testing.assert_allclose(prof.v(t[1:-1]), (s[2:] - s[:-2]) / (2 * ts), atol=j * ts**2)
    for x, (_, cap) in zip(breaks, caps):
        k = int(np.searchsorted(s, x))
        assert vel[max(0, k - 1)] <= cap * (1 + 1e-6) + a * ts


def test_s_curve_without_caps_is_a_trapezoid_with_rounded_corners():
    L, v, a, j = 0.0628, 0.02, 0.02, 0.2
    prof = balanced.SCurve(L, v, a, j)
    trap = Trapezoid(L, v, a)
    assert prof.duration_s == pytest.approx(trap.duration_s + a / j, rel=1e-12)  # each ramp costs a / j / 2
    assert prof.v_peak_m_s == pytest.approx(v)
    assert not prof.triangular
    assert prof.scaled(2.0).duration_s == pytest.approx(2 * prof.duration_s, rel=1e-12)


# --------------------------------------------------------------------------- other contours and cells


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pts=st.lists(st.tuples(st.floats(-0.01, 0.01), st.floats(-0.01, 0.01)), min_size=2, max_size=4))
def test_random_polylines_give_a_valid_plan_or_a_clear_error(cell, pts):
    pts = np.array(pts)
    if np.any(np.linalg.norm(np.diff(pts, axis=0), axis=1) < 1e-3):
        return
    c = contour.polyline(pts)
    prof = Trapezoid(c.length, 0.02, 0.02)
    try:
        plan = balanced.plan_balanced(cell, c, prof)
    except CocontourError as err:
        assert str(err)
        return
    assert np.all(np.abs(d2_at_rest(plan.qs, cell.ts_s)) <= cell.accel_limits * (1 + 1e-9))
    assert np.abs(d3_at_rest(plan.qs, cell.ts_s)).max() <= balanced.DEFAULT_JERK_RAD_S3 * (1 + 1e-9)
    X, Y = K.relative(cell, plan.qs)
    c0 = np.array(K.relative(cell, np.array(cell.start_q_rad)))
    assert c.distance(np.stack([X, Y], 1) - c0).max() < 1e-12


def test_a_tight_cell_is_kept_apart_where_the_paper_collides(tmp_path, capsys):
    """Fatter links: the paper's plan comes within 8.7 mm of 9; the balanced split keeps 9 mm."""
    from test_collision import tight_cell_file

    cell_file = tight_cell_file(tmp_path)
    assert main(["plan", "--cell", str(cell_file), "-o", str(tmp_path / "paper.csv")]) == 1
    assert "come within" in capsys.readouterr().err
    assert main(["plan", "--method", "balanced", "--cell", str(cell_file), "-o", str(tmp_path / "bal.csv")]) == 0
    meta = json.loads((tmp_path / "bal.json").read_text())
    assert meta["clearance"]["ok"] and meta["clearance"]["min_m"] >= 0.009
    from cocontour.files.planio import read_plan

    p = read_plan(tmp_path / "bal.csv")
    assert collision.min_clearance(p.cell, p.qs).min_m >= 0.009


@pytest.mark.parametrize("radius, match", [
    ("0.05", r"error: balanced plan: the start configuration itself is too close: robot A link 3 and robot B "
             r"link 3 overlap by [\d.]+ mm at t = 0\.000 s \(minimum clearance 5 mm\)"),
    ("0.038", r"error: balanced plan: no split keeps the arms apart: in the best one found robot A link \d and "
              r"robot B link \d (come within|overlap by) [\d.]+ mm at t = [1-9][\d.]* s \(minimum clearance 5 mm\)"),
])
def test_a_cell_no_split_can_keep_apart_is_a_named_error(tmp_path, capsys, radius, match):
    from test_collision import tight_cell_file

    cell_file = tight_cell_file(tmp_path, radius=radius, clearance="0.005")
    assert main(["plan", "--method", "balanced", "--cell", str(cell_file), "-o", str(tmp_path / "p.csv")]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert re.match(match, err), err
    assert not (tmp_path / "p.csv").exists()


# --------------------------------------------------------------------------- the command line


def test_cli_writes_the_balanced_plan_and_its_metadata(tmp_path, capsys):
    plan = tmp_path / "bal.csv"
    assert main(["plan", "--method", "balanced", "-o", str(plan)]) == 0
    out = capsys.readouterr().out
    assert "method balanced" in out and "peak |joint jerk|" in out and "(bound 20)" in out and "clearance" in out
    meta = json.loads(plan.with_suffix(".json").read_text())
    assert meta["method"] == "balanced" and meta["mono"] is False
    assert meta["profile"]["kind"] == "s-curve" and meta["jerk"]["bound_rad_s3"] == 20.0
    assert max(meta["jerk"]["peak_rad_s3"].values()) <= 20.0
    assert len(meta["planner"]["split_matrix"]) == 2
    for key in ("duration_s", "peak_acc_rad_s2", "H_max_rad_s", "H_mean_rad_s", "contour_error_max_m"):
        assert key in meta["metrics"]
    assert meta["metrics"]["contour_error_max_m"] < 1e-12


@pytest.mark.parametrize("argv, match", [
    (["--method", "balanced", "--mono"], "--mono is the paper's mono-robot baseline"),
    (["--profile", "s-curve"], "--profile s-curve is for --method balanced"),
    (["--method", "balanced", "--jerk", "0"], "--jerk must be finite and > 0"),
])
def test_cli_option_errors(tmp_path, capsys, argv, match):
    assert main(["plan", *argv, "-o", str(tmp_path / "p.csv")]) == 1
    assert match in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
