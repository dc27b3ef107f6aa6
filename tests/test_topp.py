"""cocontour.plan.topp: the time-optimal profile for the pair, against closed forms and independent checks."""

import math

import numpy as np
import pytest

from cocontour.core import contour as C
from cocontour.plan import fastest as F
from cocontour.plan import topp as T
from cocontour.core.errors import InputError
from cocontour.core.kinematics import relative


def straight(n, L, qs_row, qss_row=None):
    """A path q(s) with constant derivatives: knots (n + 1,) and (q_s, q_ss) rows, both sides equal."""
    knots = np.linspace(0.0, L, n + 1)
    qs = np.tile(np.asarray(qs_row, float), (n + 1, 1))
    qss = np.zeros_like(qs) if qss_row is None else np.tile(np.asarray(qss_row, float), (n + 1, 1))
    return knots, qs, qss


# --- the profile against closed forms ------------------------------------------------------

def test_linear_path_is_bang_bang_with_the_closed_form_duration():
    # q = s d: |q''| = |d| |s''|, so the path acceleration is a = min(a_lim / |d|) and the optimum
    # accelerates at a to the middle and brakes at a: D = 2 sqrt(L / a)
    L, d, alim = 0.05, np.array([3.0, -8.0]), np.array([0.6, 0.8])
    knots, qs, qss = straight(400, L, d)
    prof = T.time_optimal(knots, qs, qss, qs, qss, alim)
    a = float(np.min(alim / np.abs(d)))
    assert prof.duration_s == pytest.approx(2.0 * math.sqrt(L / a), rel=1e-9)
    t = np.linspace(0.0, prof.duration_s, 2001)[1:-1]
    acc = prof.a(t)
    np.testing.assert_allclose(np.abs(acc), a, rtol=1e-9)  # bang-bang: always at the limit
    assert np.all(acc[t < prof.duration_s / 2 - 1e-6] > 0) and np.all(acc[t > prof.duration_s / 2 + 1e-6] < 0)
    assert prof.s(prof.duration_s) == pytest.approx(L) and prof.s(0.0) == 0.0


def test_velocity_limit_gives_the_trapezoid():
    # with |q'| <= v_lim too: accelerate at a to v = min(v_lim / |d|), cruise, brake: D = L / v + v / a
    L, d, alim, vlim = 0.05, np.array([3.0, -8.0]), np.array([0.6, 0.8]), np.array([0.05, 0.2])
    knots, qs, qss = straight(2000, L, d)
    prof = T.time_optimal(knots, qs, qss, qs, qss, alim, vlim)
    a, v = float(np.min(alim / np.abs(d))), float(np.min(vlim / np.abs(d)))
    assert v * v / a < L  # a cruise exists
    assert prof.duration_s == pytest.approx(L / v + v / a, rel=2e-3)
    assert prof.v_peak_m_s == pytest.approx(v, rel=1e-9)


def test_curvature_caps_the_speed():
    # joint 1 moves with s (q_s = 1), joint 2 only through the curvature (q_ss = c): c s'^2 <= a2
    # caps the speed at sqrt(a2 / c); joint 1 limits the path acceleration to a1
    L, c, alim = 0.05, 40.0, np.array([0.5, 0.4])
    knots, qs, qss = straight(2000, L, [1.0, 0.0], [0.0, c])
    prof = T.time_optimal(knots, qs, qss, qs, qss, alim)
    v, a = math.sqrt(alim[1] / c), alim[0]
    assert prof.duration_s == pytest.approx(L / v + v / a, rel=2e-3)


def test_scaled_profile_runs_k_times_slower():
    knots, qs, qss = straight(100, 0.02, [2.0, 1.0])
    prof = T.time_optimal(knots, qs, qss, qs, qss, np.array([0.5, 0.5]))
    slow = prof.scaled(1.5)
    assert slow.duration_s == pytest.approx(1.5 * prof.duration_s)
    t = np.linspace(0.0, prof.duration_s, 50)
    np.testing.assert_allclose(slow.s(1.5 * t), prof.s(t), atol=1e-15)
    np.testing.assert_allclose(slow.a(1.5 * t[1:-1]), prof.a(t[1:-1]) / 1.5**2, rtol=1e-12)


@pytest.mark.parametrize("bad", [
    dict(knots=np.array([0.0, 0.0, 1.0])),
    dict(alim=np.array([0.0, 1.0])),
    dict(qs=np.zeros((3, 3))),
])
def test_bad_input_is_refused(bad):
    knots, qs, qss = straight(2, 1.0, [1.0, 1.0])
    args = dict(knots=knots, qs=qs, alim=np.array([1.0, 1.0]))
    args.update(bad)
    with pytest.raises(InputError):
        T.time_optimal(args["knots"], args["qs"], qss, qs, qss, args["alim"])


def test_a_sharp_point_slows_the_profile_there_only():
    # a curvature spike at one knot caps the speed there: c x <= a_lim, x <= 1e-6 m^2/s^2
    knots, qs, qss = straight(10, 0.01, [1.0, 0.0], [0.0, 0.0])
    qss[5, 1] = 1e6
    prof = T.time_optimal(knots, qs, qss, qs, qss, np.array([1.0, 1.0]))
    assert prof.xs[5] <= 1e-6 * (1 + 1e-9)
    assert prof.xs[5] == pytest.approx(1e-6, rel=1e-9)  # and no slower than it must be
    assert min(prof.xs[3], prof.xs[7]) > 10 * prof.xs[5]


# --- the joint path of a split ---------------------------------------------------------------

@pytest.mark.parametrize("lam", [np.eye(2), np.array([[0.5, -0.3], [-0.6, 0.5]]), np.zeros((2, 2))])
def test_joint_derivatives_match_finite_differences(cell, s_curve, lam):
    path = T.SplitPath(cell, s_curve, lam)
    s = np.array([0.003, 0.011, 0.02, 0.04, 0.055])  # inside the pieces (the inflection is at pi r)
    h = 1e-5
    _, q_s, q_ss, ok = path.derivatives(s)
    assert ok
    qm, _ = path.joints(s - h)
    qc, _ = path.joints(s)
    qp, _ = path.joints(s + h)
    q1m, _ = path.joints(s - h / 10)
    q1p, _ = path.joints(s + h / 10)
    np.testing.assert_allclose(q_s, (q1p - q1m) / (2 * h / 10), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(q_ss, (qp - 2 * qc + qm) / h**2, rtol=1e-4, atol=1e-4)


def test_piece_end_sides_see_the_curvature_jump(cell, s_curve):
    path = T.SplitPath(cell, s_curve, np.eye(2))
    mid = np.array([math.pi * 0.01])
    _, s_l, ss_l, _ = path.derivatives(mid, "left")
    _, s_r, ss_r, _ = path.derivatives(mid, "right")
    np.testing.assert_allclose(s_l, s_r, atol=1e-9)  # the tangent is continuous
    assert np.max(np.abs(ss_l - ss_r)) > 1.0  # the curvature flips sign at the inflection


def test_mono_split_matches_toppra():
    from bench import topp as toppra_bench   # toppra: bench/requirements.txt, installed by make test-unit
    from cocontour.files.cell_file import load_cell

    cell, curve = load_cell(), C.s_curve(0.01)
    ours = T.profile_for_path(T.SplitPath(cell, curve, np.eye(2)), 2000)
    theirs = toppra_bench.topp_mono(cell, curve, path_points=4001, gridpoints=2001)
    assert ours.duration_s == pytest.approx(theirs.duration_s, rel=5e-3)


# --- the plan: the paper's case ----------------------------------------------------------------

@pytest.fixture(scope="module")
def fast_plan(cell, s_curve):
    return T.plan_fastest(cell, s_curve)


def test_plan_stream_is_within_every_limit_by_the_independent_check(cell, fast_plan):
    r = F.stream_limit_ratios(cell, fast_plan.qs)
    assert np.all(r["accel"] <= 1.0)
    assert np.all(r["accel"] > 0.99)  # and uses them: every joint is near its limit somewhere
    ts = cell.ts_s
    assert fast_plan.profile.duration_s <= (len(fast_plan.qs) - 1) * ts + 1e-12
    np.testing.assert_allclose(fast_plan.qs[0], cell.start_q_rad, atol=1e-12)
    np.testing.assert_allclose(fast_plan.ts, np.arange(len(fast_plan.qs)) * ts)


def test_plan_commands_the_contour_exactly(cell, s_curve, fast_plan):
    x, y = relative(cell, fast_plan.qs)
    c0 = np.array(relative(cell, np.array(cell.start_q_rad)))
    err = s_curve.distance(np.stack([x, y], axis=1) - c0)
    assert err.max() < 1e-12
    end = np.array([x[-1], y[-1]]) - c0
    np.testing.assert_allclose(end, s_curve.points([s_curve.length])[0], atol=1e-12)


def test_plan_is_faster_than_the_trapezoid_searches_and_the_mono_optimum(cell, s_curve, fast_plan):
    small = dict(rel_tol=0.05, phis=(1 / 8, 1 / 4), refine=0)
    trapezoid_mono = F.fastest(cell, s_curve, F.mono_planner(), **small)
    trapezoid_coop = F.fastest(cell, s_curve, F.cooperative_planner(grid=5), **small)
    mono_optimum = T.plan_fastest(cell, s_curve, T.FastestOptions(split=np.eye(2)))
    assert mono_optimum.mono and F.within_limits(cell, mono_optimum.qs)
    d = fast_plan.profile.duration_s
    assert d <= trapezoid_coop.duration_s and d <= trapezoid_mono.duration_s
    assert mono_optimum.profile.duration_s <= trapezoid_mono.duration_s  # time-optimal beats any trapezoid
    assert d <= 0.55 * mono_optimum.profile.duration_s  # the goal, against our own mono optimum


def test_plan_keeps_the_arms_apart(cell, fast_plan):
    from cocontour.core import collision

    assert collision.min_clearance(cell, fast_plan.qs).ok


def test_velocity_limits_bind_and_hold_on_the_stream(tmp_path, cell, s_curve, fast_plan):
    from cocontour.files.cell_file import default_cell_text, load_cell

    # the split of the fastest plan, with joint velocity limits below its peak joint speeds (0.08-0.14 rad/s)
    text = default_cell_text().replace("accel_limit_rad_s2 = [0.63, 0.63]",
                                       "accel_limit_rad_s2 = [0.63, 0.63]\nvel_limit_rad_s = [0.06, 0.06]")
    path = tmp_path / "slow.toml"
    path.write_text(text)
    slow = load_cell(path)
    assert slow.vel_limits is not None
    plan = T.plan_fastest(slow, s_curve, T.FastestOptions(split=fast_plan.stats["split_matrix"]))
    r = F.stream_limit_ratios(slow, plan.qs)
    assert np.all(r["accel"] <= 1.0) and np.all(r["vel"] <= 1.0)
    assert np.max(r["vel"]) > 0.99  # the velocity limit is what holds it back
    assert plan.profile.duration_s > fast_plan.profile.duration_s
