"""The tree search's lazy checks.

Invisible: checking streams lazily, in rank order, gives bit for bit the
plans of checking every child's stream when its parent is expanded (the
search as it was, kept here as `eager_search`).
"""

import re

import numpy as np
import pytest

from cocontour import kinematics as K, planner
from cocontour.balanced import SCurve
from cocontour.errors import InfeasibleError
from cocontour.profile import Trapezoid
from test_planner import desired, second_diff_at_rest

RTOL = planner.LIMIT_RTOL


# ---------------------------------------------------------------- the eager search


def eager_search(cell, c, prof, grid=11, mono=False, budget=50_000):
    """The tree search with every knot-feasible child's stream checked when its parent is
    expanded (the planner before its checks were made lazy). Returns (qs, knot_qs, ks, hs,
    stats) or raises InfeasibleError("budget") / InfeasibleError("none")."""
    q0 = np.array(cell.start_q_rad, dtype=float)
    rob_a = planner._Robot(cell.a, None, 1 if q0[1] >= 0 else -1)
    rob_b = planner._Robot(cell.b, cell.x_b0_m, 1 if q0[3] >= 0 else -1)
    M, N = planner.segment_count(cell, prof), cell.segment_factor
    T, ts = cell.segment_s, cell.ts_s
    crel = planner.contour_samples(cell, c, prof, M * N + 1)
    if mono:
        free, der, fi, di, sigma, ks = rob_b, rob_a, slice(2, 4), slice(0, 2), -1.0, np.zeros((1, 2))
    else:
        free, der, fi, di, sigma, ks = rob_a, rob_b, slice(0, 2), slice(2, 4), 1.0, planner.k_grid(grid)
    alim_f, alim_d = cell.accel_limits[fi], cell.accel_limits[di]
    k_cost = np.abs(ks).sum(axis=1)
    tau = ts * np.arange(1, N + 1)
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
        window = np.empty((idx.size, N, 4))
        window[:, :, fi], window[:, :, di] = sf_win, sd_win
        idx, window = idx[good], window[good]
        va, vb = (vf, vd) if sigma > 0 else (vd, vf)
        h = planner.h_objective(va, vb)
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


# ---------------------------------------------------------------- what the search accepts and says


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
