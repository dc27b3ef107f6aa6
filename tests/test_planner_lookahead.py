"""The tree search's look-ahead and its lazy checks.

- Sound: the look-ahead (both robots must still be able to come to rest by
  the end) never removes a child that has a feasible completion. Checked
  against brute force (every k sequence, test_planner.brute_force) on small
  cases where it does remove children, and against the search without it.
- Invisible: checking streams lazily, in rank order, gives bit for bit the
  plans of checking every child's stream when its parent is expanded (the
  search as it was, kept here as `eager_search`).
"""

import dataclasses
import itertools
import math
import os
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cocontour.core import contour
from cocontour.core import kinematics as K
from cocontour.core import metrics
from cocontour.plan import paper as planner
from cocontour.plan.balanced import SCurve
from cocontour.core.errors import InfeasibleError
from cocontour.core.profile import Trapezoid
from test_planner import SMALL_CASES, brute_force, desired, second_diff_at_rest, small_case

RTOL = planner.LIMIT_RTOL


# ---------------------------------------------------------------- the eager search


def eager_search(cell, c, prof, grid=11, mono=False, budget=50_000, lookahead=False):
    """The tree search with every knot-feasible child's stream checked when its parent is
    expanded (the planner before its checks were made lazy). lookahead adds the derived
    robot's stopping bound on each stream's last step. Returns (qs, knot_qs, ks, hs, stats)
    or raises InfeasibleError("budget") / InfeasibleError("none")."""
    q0 = np.array(cell.start_q_rad, dtype=float)
    rob_a = K.Robot(cell.a, None, 1 if q0[1] >= 0 else -1)
    rob_b = K.Robot(cell.b, cell.x_b0_m, 1 if q0[3] >= 0 else -1)
    M, N = planner.segment_count(cell, prof), cell.segment_factor
    T, ts = cell.segment_s, cell.ts_s
    crel = planner.contour_samples(cell, c, prof, M * N + 1)
    if mono:
        free, der, fi, di, sigma, ks = rob_b, rob_a, slice(2, 4), slice(0, 2), -1.0, np.zeros((1, 2))
    else:
        free, der, fi, di, sigma, ks = rob_a, rob_b, slice(0, 2), slice(2, 4), 1.0, planner.k_grid(grid)
    alim_f, alim_d = cell.accel_limits[fi], cell.accel_limits[di]
    vl = cell.vel_limits
    k_cost = np.abs(ks).sum(axis=1)
    tau = ts * np.arange(1, N + 1)
    stop_d = planner.derived_stop_bounds(M, N, ts, alim_d)
    stats = {"nodes_expanded": 0, "fold_backs": 0}

    def expand(i, qf, vf_prev, pf, pd, qd, qd_prev, sf, sf_prev, sd, sd_prev):
        stats["nodes_expanded"] += 1
        vf = vf_prev + ks * (T * alim_f)
        qf_next = qf + T * vf
        pf_next = free.fk(qf_next)
        pd_next = pd + (pf_next - pf) - sigma * (crel[(i + 1) * N] - crel[i * N])
        qd_next, ok = der.ik(pd_next)
        acc_knot = (qd_next - 2 * qd + qd_prev) / T**2
        feas = ok & np.all(np.abs(acc_knot) <= alim_d * (1 + RTOL), axis=1)
        feas &= np.all(np.abs(vf) <= (M - 1 - i) * T * alim_f * (1 + RTOL) + 1e-15, axis=1)
        vd = (qd_next - qd) / T
        if vl is not None:
            feas &= np.all(np.abs(vf) <= vl[fi] * (1 + RTOL), axis=1) & np.all(np.abs(vd) <= vl[di] * (1 + RTOL), axis=1)
        idx = np.flatnonzero(feas)
        acc = ks[idx] * alim_f
        sf_win = sf + vf_prev * tau[:, None] + 0.5 * acc[:, None, :] * np.square(tau)[:, None]
        sd_win, ok_win = der.ik(free.fk(sf_win) - sigma * crel[i * N + 1 : (i + 1) * N + 1])
        hold = [sd_win[:, -1:]] if i == M - 1 else []
        hold_f = [sf_win[:, -1:]] if i == M - 1 else []
        head = lambda a, b: [np.broadcast_to(a, (idx.size, 1, 2)), np.broadcast_to(b, (idx.size, 1, 2))]  # noqa: E731
        sd_ext = np.concatenate(head(sd_prev, sd) + [sd_win] + hold, axis=1)
        sf_ext = np.concatenate(head(sf_prev, sf) + [sf_win] + hold_f, axis=1)
        with np.errstate(invalid="ignore"):
            good = np.all(ok_win, axis=1)
            good &= np.all(np.abs(np.diff(sd_ext, 2, axis=1)) / ts**2 <= alim_d * (1 + RTOL), axis=(1, 2))
            good &= np.all(np.abs(np.diff(sf_ext, 2, axis=1)) / ts**2 <= alim_f * (1 + RTOL) + 1e-9, axis=(1, 2))
            if lookahead:
                good &= np.all(np.abs(np.diff(sd_ext, axis=1)[:, N]) <= stop_d[i], axis=1)
            if vl is not None:
                good &= np.all(np.abs(np.diff(sd_ext[:, 1:], axis=1)) / ts <= vl[di] * (1 + RTOL), axis=(1, 2))
                good &= np.all(np.abs(np.diff(sf_ext[:, 1:], axis=1)) / ts <= vl[fi] * (1 + RTOL), axis=(1, 2))
        window = np.empty((idx.size, N, 4))
        window[:, :, fi], window[:, :, di] = sf_win, sd_win
        idx, window = idx[good], window[good]
        va, vb = (vf, vd) if sigma > 0 else (vd, vf)
        h = metrics.h_objective(va, vb)
        rank = np.lexsort((k_cost[idx], h[idx]))
        o = idx[rank]
        return dict(qf=qf_next[o], vf=vf[o], qd=qd_next[o], qd_prev=qd, pd=pd_next[o], pf=pf_next[o],
                    window=window[rank], ks=ks[o], hs=h[o], ptr=0)

    def child(lvl, prev_last):
        j, w = lvl["ptr"], lvl["window"][lvl["ptr"]]
        before = w[-2] if len(w) > 1 else prev_last
        return (lvl["qf"][j], lvl["vf"][j], lvl["pf"][j], lvl["pd"][j], lvl["qd"][j], lvl["qd_prev"],
                w[-1, fi], before[fi], w[-1, di], before[di])

    pa0, pb0 = rob_a.fk(q0[0:2]), rob_b.fk(q0[2:4])
    pf0, pd0 = (pa0, pb0) if sigma > 0 else (pb0, pa0)
    levels = [expand(0, q0[fi], np.zeros(2), pf0, pd0, q0[di], q0[di], q0[fi], q0[fi], q0[di], q0[di])]
    while True:
        lvl = levels[-1]
        if lvl["ptr"] >= len(lvl["hs"]):
            levels.pop()
            stats["fold_backs"] += 1
            if not levels:
                raise InfeasibleError("none")
            levels[-1]["ptr"] += 1
            continue
        if len(levels) == M:
            break
        if stats["nodes_expanded"] >= budget:
            raise InfeasibleError("budget")
        prev_last = levels[-2]["window"][levels[-2]["ptr"]][-1] if len(levels) > 1 else q0
        levels.append(expand(len(levels), *child(lvl, prev_last)))
    qs = np.vstack([q0[None]] + [lv["window"][lv["ptr"]] for lv in levels])
    knot_qs = np.empty((M + 1, 4))
    knot_qs[0] = q0
    for i, lv in enumerate(levels):
        knot_qs[i + 1, fi], knot_qs[i + 1, di] = lv["qf"][lv["ptr"]], lv["qd"][lv["ptr"]]
    ks_path = np.array([lv["ks"][lv["ptr"]] for lv in levels])
    hs_path = np.array([lv["hs"][lv["ptr"]] for lv in levels])
    return qs, knot_qs, ks_path, hs_path, stats


def same_plan(plan, ref):
    qs, knot_qs, ks, hs, _ = ref
    np.testing.assert_array_equal(plan.qs, qs)
    np.testing.assert_array_equal(plan.knot_qs, knot_qs)
    np.testing.assert_array_equal(plan.ks, ks)
    np.testing.assert_array_equal(plan.hs, hs)


@pytest.mark.parametrize("grid, mono", [(9, False), (11, False), (21, False), (11, True)],
                         ids=["grid9", "grid11", "grid21", "mono"])
def test_lazy_checks_give_the_eager_plan_bit_for_bit(cell, s_curve, paper_profile, grid, mono):
    plan = planner.plan_paper(cell, s_curve, paper_profile, planner.PlannerOptions(grid=grid, mono=mono))
    ref = eager_search(cell, s_curve, paper_profile, grid=grid, mono=mono)
    same_plan(plan, ref)
    assert (plan.stats["nodes_expanded"], plan.stats["fold_backs"]) == (ref[4]["nodes_expanded"], ref[4]["fold_backs"])


def test_grid7_the_same_plan_as_eager_with_the_lookahead(cell, s_curve, paper_profile):
    """The paper's case at grid 7 folds back near the end: the lazy search is the eager one with
    the look-ahead, bit for bit, expansion for expansion (1141; 48,271 without the look-ahead)."""
    plan = planner.plan_paper(cell, s_curve, paper_profile, planner.PlannerOptions(grid=7))
    ref = eager_search(cell, s_curve, paper_profile, grid=7, lookahead=True)
    same_plan(plan, ref)
    assert (plan.stats["nodes_expanded"], plan.stats["fold_backs"]) == (ref[4]["nodes_expanded"], ref[4]["fold_backs"])


@pytest.mark.parametrize("va, vb", [((0.09, 0.14), (0.09, 0.14)), ((0.085, 0.15), (0.085, 0.15))])
def test_velocity_limits_the_same_plan_as_eager(cell, s_curve, paper_profile, coop_plan, va, vb):
    """Joint velocity limits that bind (the plan differs from the unlimited one)."""
    cell = dataclasses.replace(cell, a=dataclasses.replace(cell.a, vel_limit_rad_s=va),
                               b=dataclasses.replace(cell.b, vel_limit_rad_s=vb))
    plan = planner.plan_paper(cell, s_curve, paper_profile, planner.PlannerOptions(grid=11))
    ref = eager_search(cell, s_curve, paper_profile, grid=11, lookahead=True)
    same_plan(plan, ref)
    assert (plan.stats["nodes_expanded"], plan.stats["fold_backs"]) == (ref[4]["nodes_expanded"], ref[4]["fold_backs"])
    assert np.all(np.abs(np.diff(plan.qs, axis=0)) / cell.ts_s <= cell.vel_limits * (1 + 1e-9))
    assert not np.array_equal(plan.qs, coop_plan.qs)


@pytest.mark.skipif(not os.environ.get("COCONTOUR_SLOW"), reason="about a minute: COCONTOUR_SLOW=1 runs it")
def test_grid7_the_same_plan_as_the_search_without_the_lookahead(cell, s_curve, paper_profile):
    plan = planner.plan_paper(cell, s_curve, paper_profile, planner.PlannerOptions(grid=7))
    ref = eager_search(cell, s_curve, paper_profile, grid=7, lookahead=False)
    same_plan(plan, ref)
    assert ref[4]["nodes_expanded"] > 40 * plan.stats["nodes_expanded"]


# ---------------------------------------------------------------- soundness


def exhaustive(cell, c, prof, grid):
    """Every k sequence, as brute_force, but by prefixes: a prefix that breaks a limit is not
    extended (no sequence through it can keep the limits), so larger cases stay affordable.
    Formulas written here; the limits are the planner's (not its look-ahead). Returns the
    sequence the depth-first best-first search must find, (key, ks, knot qs), or None."""
    T, ts, N = cell.segment_s, cell.ts_s, cell.segment_factor
    M = planner.segment_count(cell, prof)
    crel = desired(cell, c, prof, M * N + 1)
    la, lb = cell.accel_limits[0:2], cell.accel_limits[2:4]
    q0 = np.array(cell.start_q_rad)
    kv = np.linspace(-1, 1, grid)
    pairs = [np.array(p) for p in itertools.product(kv, kv)]
    tau = ts * np.arange(1, N + 1)

    def b_joints(pa, rows):
        xb, yb = K.global_to_b(cell, pa[..., 0] - crel[rows, 0], pa[..., 1] - crel[rows, 1])
        a, b, ok = K.ik_arm_local_unchecked(cell.b, xb, yb, 1)
        return np.stack([a, b], -1), bool(np.all(ok))

    best = [None]

    def grow(i, v, qa, qb, qb_prev, s, w, sb_prev2, key, ks, knots):
        if i == M:
            if best[0] is None or key < best[0][0]:
                best[0] = (key, np.array(ks), np.array(knots))
            return
        for k in pairs:
            v1 = v + k * T * la
            if np.any(np.abs(v1) > (M - 1 - i) * T * la * (1 + 1e-9) + 1e-15):
                continue
            qa1 = qa + T * v1
            qb1, ok = b_joints(np.array(K.fk_a(cell, qa1[0], qa1[1])), (i + 1) * N)
            if not ok or np.any(np.abs(qb1 - 2 * qb + qb_prev) / T**2 > lb * (1 + 1e-9)):
                continue
            a = k * la
            sa = s + w * tau[:, None] + 0.5 * a * np.square(tau)[:, None]
            sb, ok = b_joints(np.stack(K.fk_a(cell, sa[:, 0], sa[:, 1]), 1), slice(i * N + 1, (i + 1) * N + 1))
            ext = np.vstack([sb_prev2, sb] + ([sb[-1:]] if i == M - 1 else []))
            if not ok or np.any(np.abs(np.diff(ext, 2, axis=0)) / ts**2 > lb * (1 + 1e-9)):
                continue
            vb = (qb1 - qb) / T
            h = abs(np.abs(v1).max() - np.abs(vb).max())
            grow(i + 1, v1, qa1, qb1, qb, sa[-1], w + a * T, ext[-2:] if i < M - 1 else None,
                 key + (round(h, 12), np.abs(k).sum()), ks + [k], knots + [np.concatenate([qa1, qb1])])

    grow(0, np.zeros(2), q0[0:2], q0[2:4], q0[2:4], q0[0:2], np.zeros(2), np.vstack([q0[2:4], q0[2:4]]), (), [], [])
    return best[0]


def test_exhaustive_is_brute_force(cell):
    """The two oracles agree (on the existing small cases of test_planner)."""
    for limit, accel, speed, grid, _ in SMALL_CASES:
        cell_, c, prof = small_case(cell, limit, accel, speed)
        a, b = exhaustive(cell_, c, prof, grid), brute_force(cell_, c, prof, grid=grid)
        assert a[0] == b[0]
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_allclose(a[2], b[2], atol=1e-15)


def no_lookahead(monkeypatch):
    """The search without the derived robot's stopping bound."""
    monkeypatch.setattr(planner, "derived_stop_bounds", lambda n_seg, n_sub, ts, alim: np.full((n_seg, 2), np.inf))


def with_limits(cell, la, lb):
    return dataclasses.replace(cell, a=dataclasses.replace(cell.a, accel_limit_rad_s2=la),
                               b=dataclasses.replace(cell.b, accel_limit_rad_s2=lb))


# Small cases (found by a random scan) where the look-ahead removes children that the
# search without it expands: (limits of A, limits of B, polyline, grid, accel, speed).
LOOKAHEAD_CASES = [
    ((0.74, 1.96), (1.02, 1.29), [(0, 0), (-0.00027, 0.00051)], 5, 0.063, 0.00568),
    ((0.46, 0.77), (1.82, 1.24), [(0, 0), (-0.00056, 3e-05)], 3, 0.105, 0.00593),
    ((0.57, 0.97), (1.81, 0.71), [(0, 0), (-0.0006, -8e-05)], 3, 0.046, 0.00447),
    ((0.58, 0.80), (0.63, 0.95), [(0, 0), (0.00041, 0.00049)], 5, 0.136, 0.00715),
    ((1.41, 0.64), (1.88, 1.00), [(0, 0), (0.0001, 0.00039)], 3, 0.136, 0.00674),
    ((1.03, 1.41), (0.98, 0.81), [(0, 0), (0.00055, 0.00042)], 5, 0.171, 0.01022),
]
# and small cases with no plan at all
INFEASIBLE_CASES = [
    ((1.0, 1.0), (0.5, 0.5), [(0, 0), (0.001, 0)], 3, 0.1, math.sqrt(0.1 * 0.001) * 1.0001),
    ((1.5, 1.5), (0.8, 0.8), [(0, 0), (0.0005, 0)], 5, 0.2, math.sqrt(0.2 * 0.0005) * 1.0001),
]


def small(cell, la, lb, pts, accel, speed):
    c = contour.polyline(np.array(pts, dtype=float))
    return with_limits(cell, la, lb), c, Trapezoid(c.length, speed, accel)


@pytest.mark.parametrize("la, lb, pts, grid, accel, speed", LOOKAHEAD_CASES)
def test_lookahead_finds_what_brute_force_finds(cell, monkeypatch, la, lb, pts, grid, accel, speed):
    cell, c, prof = small(cell, la, lb, pts, accel, speed)
    want = exhaustive(cell, c, prof, grid)
    assert want is not None
    plan = planner.plan_paper(cell, c, prof, planner.PlannerOptions(grid=grid))
    np.testing.assert_allclose(plan.ks, want[1])
    np.testing.assert_allclose(plan.knot_qs[1:], want[2], atol=1e-12)
    # the look-ahead did remove children here: without it the search expands more, to the same plan
    no_lookahead(monkeypatch)
    blind = planner.plan_paper(cell, c, prof, planner.PlannerOptions(grid=grid))
    np.testing.assert_array_equal(blind.qs, plan.qs)
    assert blind.stats["nodes_expanded"] > plan.stats["nodes_expanded"]


@pytest.mark.parametrize("la, lb, pts, grid, accel, speed", INFEASIBLE_CASES)
def test_no_plan_where_brute_force_finds_none(cell, la, lb, pts, grid, accel, speed):
    cell, c, prof = small(cell, la, lb, pts, accel, speed)
    assert exhaustive(cell, c, prof, grid) is None
    with pytest.raises(InfeasibleError, match="no plan within the joint limits"):
        planner.plan_paper(cell, c, prof, planner.PlannerOptions(grid=grid))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(
    end=st.tuples(st.floats(-0.0008, 0.0008), st.floats(-0.0008, 0.0008)),
    la=st.tuples(st.floats(0.4, 2.0), st.floats(0.4, 2.0)),
    lb=st.tuples(st.floats(0.4, 2.0), st.floats(0.4, 2.0)),
    accel=st.floats(0.02, 0.2),
    speed_frac=st.floats(0.4, 1.0),
    grid=st.sampled_from([3, 5]),
)
def test_random_small_cases_against_exhaustive_search(cell, monkeypatch, end, la, lb, accel, speed_frac, grid):
    """The search with the look-ahead finds exactly what exhaustive search finds, or nothing when
    it finds nothing; without the look-ahead the same, in at least as many expansions. The segment
    check (segment.py) refuses only cases where exhaustive search finds nothing."""
    if math.hypot(*end) < 2e-4:
        return
    cell, c, prof = small(cell, la, lb, [(0, 0), end], accel, speed_frac * math.sqrt(accel * math.hypot(*end)))
    if planner.segment_count(cell, prof) > (6 if grid == 3 else 4):
        return
    want = exhaustive(cell, c, prof, grid)
    opts = planner.PlannerOptions(grid=grid, budget=100_000)
    plans = []
    for look in (True, False):
        with monkeypatch.context() as m:
            if not look:
                no_lookahead(m)
            try:
                plans.append(planner.plan_paper(cell, c, prof, opts))
            except InfeasibleError as err:
                # the search found none, or the segment check refused before it: then so does brute force
                assert "no plan within the joint limits" in str(err) or (
                    "robot B alone must follow" in str(err) and want is None), str(err)
                plans.append(None)
    if want is None:
        assert plans == [None, None]
        return
    for p in plans:
        np.testing.assert_allclose(p.ks, want[1])
        np.testing.assert_allclose(p.knot_qs[1:], want[2], atol=1e-12)
    np.testing.assert_array_equal(plans[0].qs, plans[1].qs)
    assert plans[0].stats["nodes_expanded"] <= plans[1].stats["nodes_expanded"]


def test_the_bound_is_the_stream_check_summed(cell):
    """derived_stop_bounds: (M - 1 - i) N + 1 steps of Ts^2 a_lim, widened only for rounding."""
    b = planner.derived_stop_bounds(4, 50, 0.001, np.array([0.5, 2.0]))
    np.testing.assert_allclose(b[:, 0], (np.array([3, 2, 1, 0]) * 50 + 1) * 1e-6 * 0.5, rtol=3e-9)
    np.testing.assert_allclose(b[-1], [1e-6 * 0.5, 1e-6 * 2.0], rtol=3e-9)
    assert np.all(b[:, 0] >= (np.array([3, 2, 1, 0]) * 50 + 1) * 1e-6 * 0.5 * (1 + RTOL))


@pytest.mark.parametrize("contour_, speed", [(contour.circle(0.015), 0.02), (contour.s_curve(0.01), 0.03)],
                         ids=["circle-end", "s-curve-too-fast"])
def test_shortcuts_change_nothing(cell, monkeypatch, contour_, speed):
    """The derived robot's stopping bound is applied to all children at once where it may bind,
    else child by child; the samples where streams broke its acceleration limit are checked
    first for all children of later nodes, or not at all: the same children go in every way,
    so the same search, expansion for expansion (here: folding back near the end of a circle,
    and running out of budget at the S-curve's inflection, too fast)."""
    prof = Trapezoid(contour_.length, speed, 0.02)
    runs = []
    for eager, hot in ((0.0, 3), (0.5, 3), (math.inf, 0), (0.5, 1)):
        monkeypatch.setattr(planner, "EAGER_STOP_FROM", eager)
        monkeypatch.setattr(planner, "HOT_SAMPLES", hot)
        try:
            p = planner.plan_paper(cell, contour_, prof, planner.PlannerOptions(grid=7, budget=800))
            runs.append((p.qs, {k: v for k, v in p.stats.items() if k != "wall_s"}))
        except InfeasibleError as err:
            runs.append((None, re.sub(r"after .* expansions/s", "", str(err))))
    assert runs[0][0] is None or runs[0][1]["fold_backs"] > 100
    for qs, st_ in runs[1:]:
        if qs is None:
            assert runs[0][0] is None
        else:
            np.testing.assert_array_equal(qs, runs[0][0])
        assert st_ == runs[0][1]


# ---------------------------------------------------------------- what the search accepts and says


def test_even_grid_with_odd_segments_is_refused_at_once(cell, s_curve, paper_profile):
    assert planner.segment_count(cell, paper_profile) % 2 == 1
    with pytest.raises(InfeasibleError, match=r"even --grid \(10, no k = 0\).*83.*use an odd --grid"):
        planner.plan_paper(cell, s_curve, paper_profile, planner.PlannerOptions(grid=10))


def test_even_grid_brute_force_agrees(cell):
    """Grid 4 on a case of 3 segments: brute force finds nothing either."""
    cell, c, prof = small(cell, (1.0, 1.0), (1.0, 1.0), [(0, 0), (0.0005, 0)], 0.1, math.sqrt(0.1 * 0.0005) * 1.0001)
    assert planner.segment_count(cell, prof) == 3
    assert brute_force(cell, c, prof, grid=4) is None
    with pytest.raises(InfeasibleError, match="even --grid"):
        planner.plan_paper(cell, c, prof, planner.PlannerOptions(grid=4))


def test_budget_error_says_where_and_how_fast(cell, s_curve, paper_profile):
    with pytest.raises(InfeasibleError) as err:
        planner.plan_paper(cell, s_curve, paper_profile, planner.PlannerOptions(grid=5, budget=300))
    msg = str(err.value)
    assert re.search(r"budget of 300 node expansions ran out at segment \d+ of 83 \(deepest reached \d+", msg)
    assert re.search(r"\d+ fold-backs\) after \d+\.\d s, [\d,]+ expansions/s", msg)


class BareProfile:
    """Nothing but what the planner may use: a duration and a vectorised s(t)."""

    def __init__(self, duration_s, s):
        self.duration_s, self._s = duration_s, s

    def s(self, t):
        return self._s(np.asarray(t, dtype=float))


def stop_in_the_middle(length, v, a, pause):
    """Trapezoid to the middle, rest for `pause` s, trapezoid to the end."""
    half = Trapezoid(length / 2, v, a)
    d = half.duration_s

    def s(t):
        return np.where(t < d + pause, half.s(t), length / 2 + half.s(t - d - pause))

    return BareProfile(2 * d + pause, s)


@pytest.mark.parametrize("kind", ["bare trapezoid", "s-curve", "stop in the middle"])
def test_any_profile_with_duration_and_s(cell, s_curve, kind):
    L = s_curve.length
    if kind == "bare trapezoid":
        tz = Trapezoid(L, 0.02, 0.02)
        prof = BareProfile(tz.duration_s, tz.s)
    elif kind == "s-curve":
        prof = SCurve(L, 0.02, 0.02, 0.1, breaks_m=(L / 2,), point_caps_m_s=(0.005,))  # slows at the inflection
    else:
        prof = stop_in_the_middle(L, 0.02, 0.02, 0.3)
    plan = planner.plan_paper(cell, s_curve, prof, planner.PlannerOptions(grid=11))
    assert np.all(np.abs(second_diff_at_rest(plan.qs, cell.ts_s)) <= cell.accel_limits * (1 + 1e-9))
    X, Y = K.relative(cell, plan.qs)
    want = desired(cell, s_curve, prof, len(plan.ts))
    assert np.max(np.hypot(X - want[:, 0], Y - want[:, 1])) < 1e-12
    if kind == "stop in the middle":  # the pair may move while the contour rests, but keeps it
        t_mid = Trapezoid(L / 2, 0.02, 0.02).duration_s
        k0, k1 = int(t_mid / cell.ts_s) + 1, int((t_mid + 0.3) / cell.ts_s) - 1
        rel = np.stack([X[k0:k1], Y[k0:k1]], 1)
        assert np.max(np.abs(rel - rel[0])) < 1e-12
