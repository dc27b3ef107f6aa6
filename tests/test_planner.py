"""The paper's tree search and the mono baseline, against independent oracles."""

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cocontour.core import contour
from cocontour.core import kinematics as K
from cocontour.plan import paper as planner
from cocontour.core.errors import CocontourError, InfeasibleError, UnreachableError
from cocontour.core.profile import Trapezoid


def second_diff_at_rest(qs, ts):
    ext = np.vstack([qs[:1], qs, qs[-1:]])
    return np.diff(ext, 2, axis=0) / ts**2


def desired(cell, c, prof, n):
    """Desired relative positions at k Ts, computed here from the profile and the contour."""
    t = np.arange(n) * cell.ts_s
    c0 = np.array(K.relative(cell, np.array(cell.start_q_rad)))
    return c.points(prof.s(t)) + c0


@pytest.mark.parametrize("which", ["coop_plan", "mono_plan"])
def test_eq13_closes_the_contour_at_every_knot(request, cell, s_curve, paper_profile, which):
    plan = request.getfixturevalue(which)
    want = desired(cell, s_curve, paper_profile, len(plan.ts))[:: cell.segment_factor]
    X, Y = K.relative(cell, plan.knot_qs)
    np.testing.assert_allclose(np.stack([X, Y], 1), want, atol=1e-12)


@pytest.mark.parametrize("which", ["coop_plan", "mono_plan"])
def test_sampled_stream_holds_limits_and_traces_the_contour(request, cell, s_curve, paper_profile, which):
    plan = request.getfixturevalue(which)
    acc = second_diff_at_rest(plan.qs, cell.ts_s)
    assert np.all(np.abs(acc) <= cell.accel_limits * (1 + 1e-9))
    # the commanded relative motion is the desired one, sample by sample
    X, Y = K.relative(cell, plan.qs)
    want = desired(cell, s_curve, paper_profile, len(plan.ts))
    assert np.max(np.hypot(X - want[:, 0], Y - want[:, 1])) < 1e-12
    # and starts and ends at rest
    np.testing.assert_allclose(plan.qs[0], cell.start_q_rad)
    assert np.max(np.abs(plan.qs[-1] - plan.qs[-2])) / cell.ts_s < 1e-3


def test_free_robot_follows_eqs_10_and_11(cell, coop_plan):
    T = cell.segment_s
    kq = coop_plan.knot_qs[:, 0:2]
    v = np.diff(kq, axis=0) / T  # eq. (11): q(t_i+1) = q(t_i) + T v(t_i)
    dv = np.diff(np.vstack([np.zeros(2), v]), axis=0)
    np.testing.assert_allclose(dv, coop_plan.ks * T * cell.accel_limits[0:2], atol=1e-12)
    assert set(np.round(coop_plan.ks.ravel(), 9)) <= set(np.round(np.linspace(-1, 1, 11), 9))


def test_derived_robot_knots_obey_eq15(cell, coop_plan):
    qb = coop_plan.knot_qs[:, 2:4]
    ext = np.vstack([qb[:1], qb])
    acc = np.diff(ext, 2, axis=0) / cell.segment_s**2
    assert np.all(np.abs(acc) <= cell.accel_limits[2:4] * (1 + 1e-9))


def test_H_is_eq9_at_the_knots(cell, coop_plan):
    v = np.diff(coop_plan.knot_qs, axis=0) / cell.segment_s
    h = np.abs(np.abs(v[:, 0:2]).max(1) - np.abs(v[:, 2:4]).max(1))
    np.testing.assert_allclose(coop_plan.hs, h, atol=1e-12)


def test_mono_robot_b_holds_still(cell, mono_plan):
    np.testing.assert_array_equal(mono_plan.qs[:, 2:4], np.broadcast_to(cell.start_q_rad[2:4], (len(mono_plan.qs), 2)))


# ---------------------------------------------------------------- brute force


def brute_force(cell, c, prof, grid):
    """Every k sequence, checked with formulas written here; returns the one the
    depth-first best-first search must find (lexicographically smallest
    (H, |k|) per level among the feasible ones), or None."""
    T, ts, N = cell.segment_s, cell.ts_s, cell.segment_factor
    M = planner.segment_count(cell, prof)
    crel = desired(cell, c, prof, M * N + 1)
    la, lb = cell.accel_limits[0:2], cell.accel_limits[2:4]
    q0 = np.array(cell.start_q_rad)
    kvals = np.linspace(-1, 1, grid)
    pairs = list(itertools.product(kvals, kvals))
    best = None
    tau = ts * np.arange(1, N + 1)
    for seq in itertools.product(range(len(pairs)), repeat=M):
        ks = np.array([pairs[j] for j in seq])
        v = np.cumsum(ks * T * la, axis=0)
        if np.any(np.abs(v) > (M - 1 - np.arange(M))[:, None] * T * la * (1 + 1e-9) + 1e-15):
            continue
        qa = np.vstack([q0[0:2], q0[0:2] + T * np.cumsum(v, axis=0)])
        xa, ya = K.fk_a(cell, qa[:, 0], qa[:, 1])
        pb = np.stack([xa, ya], 1) - crel[::N]
        xb, yb = K.global_to_b(cell, pb[:, 0], pb[:, 1])
        ab, bb, ok = K.ik_arm_local_unchecked(cell.b, xb, yb, 1)
        if not np.all(ok):
            continue
        qb = np.stack([ab, bb], 1)
        acc = np.diff(np.vstack([qb[:1], qb]), 2, axis=0) / T**2
        if np.any(np.abs(acc) > lb * (1 + 1e-9)):
            continue
        # the stream: constant acceleration k * a_lim per segment from rest
        s, w, samples = q0[0:2].copy(), np.zeros(2), [q0[0:2]]
        for i in range(M):
            a = ks[i] * la
            samples.extend(s + w * t + 0.5 * a * t * t for t in tau)
            s, w = s + w * T + 0.5 * a * T * T, w + a * T
        sa = np.array(samples)
        xs, ys = K.fk_a(cell, sa[:, 0], sa[:, 1])
        ps = np.stack([xs, ys], 1) - crel
        xbs, ybs = K.global_to_b(cell, ps[:, 0], ps[:, 1])
        abs_, bbs, ok = K.ik_arm_local_unchecked(cell.b, xbs, ybs, 1)
        if not np.all(ok):
            continue
        sb = np.stack([abs_, bbs], 1)
        if np.any(np.abs(second_diff_at_rest(sb, ts)) > lb * (1 + 1e-9)):
            continue
        vb = np.diff(qb, axis=0) / T
        h = np.abs(np.abs(v).max(1) - np.abs(vb).max(1))
        key = tuple(itertools.chain.from_iterable((round(h[i], 12), np.abs(ks[i]).sum()) for i in range(M)))
        if best is None or key < best[0]:
            best = (key, ks, np.vstack([qa[1:].T, qb[1:].T]).T)
    return best


def small_case(cell, accel_limit=None, accel=0.05, speed=0.005):
    if accel_limit is not None:
        arm_a = dataclasses.replace(cell.a, accel_limit_rad_s2=(accel_limit, accel_limit))
        arm_b = dataclasses.replace(cell.b, accel_limit_rad_s2=(accel_limit, accel_limit))
        cell = dataclasses.replace(cell, a=arm_a, b=arm_b)
    c = contour.line(0.0005)
    return cell, c, Trapezoid(c.length, speed, accel)


# (accel limit, contour accel, contour speed, grid, expect fold-backs)
SMALL_CASES = [
    (None, 0.05, 0.005, 3, False),  # the paper's limits, straight through
    (1.1, 0.1, math.sqrt(0.1 * 0.0005) * 1.0001, 5, True),  # the greedy path dead-ends once
]


@pytest.mark.parametrize("limit, accel, speed, grid, folds", SMALL_CASES)
def test_search_finds_what_brute_force_says(cell, limit, accel, speed, grid, folds):
    cell, c, prof = small_case(cell, limit, accel, speed)
    want = brute_force(cell, c, prof, grid=grid)
    plan = planner.plan_paper(cell, c, prof, planner.PlannerOptions(grid=grid))
    assert want is not None
    assert (plan.stats["fold_backs"] > 0) == folds
    np.testing.assert_allclose(plan.ks, want[1])
    np.testing.assert_allclose(plan.knot_qs[1:], want[2], atol=1e-12)


def test_budget_runs_out_with_a_clear_error(cell):
    cell, c, prof = small_case(cell)
    with pytest.raises(InfeasibleError, match="budget of 2 node expansions ran out at segment"):
        planner.plan_paper(cell, c, prof, planner.PlannerOptions(grid=3, budget=2))


def test_infeasible_names_segment_and_suggests(cell):
    cell, c, prof = small_case(cell, 0.01)
    with pytest.raises(InfeasibleError, match=r"reached segment \d+ of 4 .*best H .*lower --speed"):
        planner.plan_paper(cell, c, prof, planner.PlannerOptions(grid=3))


def test_mono_unreachable_names_robot_point_and_reach(cell):
    c = contour.line(0.5)
    with pytest.raises(UnreachableError, match=r"robot A cannot reach .* it reaches 0\.04 \.\. 0\.5 m"):
        planner.plan_paper(cell, c, Trapezoid(c.length, 0.02, 0.02), planner.PlannerOptions(mono=True))


# ---------------------------------------------------------------- properties


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    pts=st.lists(st.tuples(st.floats(-0.02, 0.02), st.floats(-0.02, 0.02)), min_size=2, max_size=5),
    speed=st.floats(0.005, 0.05),
    accel=st.floats(0.005, 0.05),
    mono=st.booleans(),
)
def test_random_contours_give_a_valid_plan_or_a_clear_error(cell, pts, speed, accel, mono):
    pts = np.array(pts)
    if np.any(np.linalg.norm(np.diff(pts, axis=0), axis=1) < 1e-4):
        return
    c = contour.polyline(pts)
    prof = Trapezoid(c.length, speed, accel)
    try:
        plan = planner.plan_paper(cell, c, prof, planner.PlannerOptions(grid=7, budget=3000, mono=mono))
    except CocontourError as err:
        assert str(err)
        return
    acc = second_diff_at_rest(plan.qs, cell.ts_s)
    assert np.all(np.abs(acc) <= cell.accel_limits * (1 + 1e-9))
    X, Y = K.relative(cell, plan.qs)
    want = desired(cell, c, prof, len(plan.ts))
    assert np.max(np.hypot(X - want[:, 0], Y - want[:, 1])) < 1e-9
