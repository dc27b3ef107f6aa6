"""The paper's planner (Section 2.4, eqs. 9-15) and its mono-robot baseline.

The contour is segmented at T = segment_factor * Ts. One robot is *free*: its
joint velocities are the search's decision variables. The other is *derived*:
it makes up the rest of the relative motion (eq. 13) through inverse
kinematics (eq. 14).

- cooperative (the paper): robot A is free; at every knot t_i its joint
  velocities change by k T a_lim with k on an equispaced grid in [-1, 1]^2
  (eq. 10), its positions advance by Euler (eq. 11), its tool by forward
  kinematics (eq. 12); robot B's tool follows from eq. (13), its joints from
  eq. (14), and its accelerations from second differences (eq. 15).
- mono (the paper's comparison, "the velocities of one robot set to zero"):
  the same code with robot B free and its grid the single point k = (0, 0),
  so robot B holds still and robot A traces the contour alone.

A child is feasible when every joint acceleration of eq. (3) holds, both at
the knots (eq. 15, the paper's test) and on the stream sampled at Ts that the
servos will receive (see `Stream` below), every joint velocity limit holds
where one is set, the derived robot can reach its point, and the free robot
can still come to rest by the last knot (the plan ends at rest). Feasible
children are ranked by H of eq. (9) (ties: the smaller |k1| + |k2|). The
search expands only the best child; a node with no feasible child is deleted
and the search folds back one level to its parent's next-best child
(depth-first, best-first). A budget of node expansions bounds the search.

The stream (what the servos receive, sampled at Ts): the free robot moves
with the piecewise-constant joint accelerations the search chose (k * a_lim
over each segment), starting at rest; the derived robot is computed from the
contour by inverse kinematics at every sample. So the free robot's sampled
accelerations are the chosen ones (the second difference across a knot is
the mean of the two neighbours), the derived robot's are checked sample by
sample, and the commanded contour is exact up to rounding. The free robot's
stream lags its Euler knots by T v / 2 (trapezoidal versus Euler
integration of the same velocities); the knots remain the paper's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .cell import Arm, Cell
from .contour import Contour
from .errors import InfeasibleError, InputError, UnreachableError
from .kinematics import fk_arm_local, ik_arm_local_unchecked, relative
from .profile import Trapezoid

# Relative slack on limit checks, for rounding only.
LIMIT_RTOL = 1e-9


@dataclass
class PlannerOptions:
    grid: int = 11  # k1 x k2 grid points per axis, in [-1, 1]
    budget: int = 50_000  # node expansions before giving up
    mono: bool = False
    progress: Callable[[int, int, int], None] | None = None  # (depth, segments, expansions)


@dataclass
class Plan:
    """A planned motion: the stream at Ts and the search's knots at T."""

    cell: Cell
    contour: Contour
    profile: Trapezoid
    method: str
    mono: bool
    ts: np.ndarray  # (n,) s, sample times k * Ts
    qs: np.ndarray  # (n, 4) rad, [alpha_A, beta_A, alpha_B, beta_B] at each sample
    knot_ts: np.ndarray  # (M+1,) s
    knot_qs: np.ndarray  # (M+1, 4) rad, the search's knots (eqs. 11, 14)
    ks: np.ndarray  # (M, 2) chosen k of the free robot per segment
    hs: np.ndarray  # (M,) H of eq. (9) per segment, from the knots
    stats: dict = field(default_factory=dict)


class _Robot:
    """One arm in global coordinates: robot A's frame is global, B's mirrored."""

    def __init__(self, arm: Arm, x0: float | None, elbow: int):
        self.arm, self.x0, self.elbow = arm, x0, elbow  # x0 None: robot A

    def fk(self, q: np.ndarray) -> np.ndarray:
        x, y = fk_arm_local(self.arm, q[..., 0], q[..., 1])
        if self.x0 is not None:
            x = self.x0 - x
        return np.stack([x, y], axis=-1)

    def ik(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = p[..., 0] if self.x0 is None else self.x0 - p[..., 0]
        a, b, ok = ik_arm_local_unchecked(self.arm, x, p[..., 1], self.elbow)
        return np.stack([a, b], axis=-1), ok


@dataclass
class _Level:
    """The feasible children of one expanded node, best first."""

    count: int
    qf: np.ndarray  # (c, 2) free robot knot at t_{i+1}
    vf: np.ndarray  # (c, 2) free robot velocity over segment i
    qd: np.ndarray  # (c, 2) derived robot knot at t_{i+1}
    qd_prev: np.ndarray  # (c, 2) derived robot knot at t_i
    pd: np.ndarray  # (c, 2) derived robot tool at t_{i+1} (eq. 13 state)
    pf: np.ndarray  # (c, 2) free robot tool at t_{i+1}
    window: np.ndarray  # (c, N, 4) stream samples t_i + Ts .. t_{i+1}
    ks: np.ndarray  # (c, 2)
    hs: np.ndarray  # (c,)
    ptr: int = 0


def k_grid(n: int) -> np.ndarray:
    """The equispaced k1 x k2 grid of eq. (10), (n*n, 2), in [-1, 1]."""
    if n < 2:
        raise InputError(f"--grid must be at least 2 points per axis, got {n}")
    k = np.linspace(-1.0, 1.0, n)
    k1, k2 = np.meshgrid(k, k, indexing="ij")
    return np.stack([k1.ravel(), k2.ravel()], axis=1)


def h_objective(vel_a: np.ndarray, vel_b: np.ndarray) -> np.ndarray:
    """Eq. (9): | max(|a1|, |a2|) - max(|b1|, |b2|) | over the last axis."""
    return np.abs(np.max(np.abs(vel_a), axis=-1) - np.max(np.abs(vel_b), axis=-1))


def segment_count(cell: Cell, profile: Trapezoid) -> int:
    """Segments of length T covering the profile's duration."""
    return max(1, math.ceil(profile.duration_s / cell.segment_s - 1e-9))


def contour_samples(cell: Cell, contour: Contour, profile: Trapezoid, n_samples: int) -> np.ndarray:
    """(n, 2) desired relative position at t = k Ts, placed at the cell's start."""
    t = np.arange(n_samples) * cell.ts_s
    c0 = np.array(relative(cell, np.array(cell.start_q_rad)))
    return contour.points(profile.s(t)) + c0


def plan_paper(cell: Cell, contour: Contour, profile: Trapezoid, opts: PlannerOptions | None = None) -> Plan:
    """Run the paper's tree search (or its mono baseline with opts.mono)."""
    opts = opts or PlannerOptions()
    t_start = time.perf_counter()
    q0 = np.array(cell.start_q_rad, dtype=float)
    elbow_a = 1 if q0[1] >= 0 else -1
    elbow_b = 1 if q0[3] >= 0 else -1
    rob_a, rob_b = _Robot(cell.a, None, elbow_a), _Robot(cell.b, cell.x_b0_m, elbow_b)
    n_seg, n_sub = segment_count(cell, profile), cell.segment_factor
    T, ts = cell.segment_s, cell.ts_s
    crel = contour_samples(cell, contour, profile, n_seg * n_sub + 1)

    alim, vlim = cell.accel_limits, cell.vel_limits
    if opts.mono:  # robot B free and still, robot A derived
        free, der, fi, di, sigma = rob_b, rob_a, slice(2, 4), slice(0, 2), -1.0
        ks = np.zeros((1, 2))
        _check_mono_reach(cell, rob_a, rob_b, q0, crel)
    else:  # the paper: robot A free, robot B derived
        free, der, fi, di, sigma = rob_a, rob_b, slice(0, 2), slice(2, 4), 1.0
        ks = k_grid(opts.grid)
    alim_f, alim_d = alim[fi], alim[di]
    vlim_f = None if vlim is None else vlim[fi]
    vlim_d = None if vlim is None else vlim[di]
    k_cost = np.abs(ks).sum(axis=1)
    tau = ts * np.arange(1, n_sub + 1)  # (N,) sample offsets within a segment

    stats = {"nodes_expanded": 0, "fold_backs": 0, "deepest_segment": 0, "best_h_at_deepest": math.inf}
    fail_reach = {"count": 0}

    def expand(i: int, qf, vf_prev, pf, pd, qd, qd_prev, sf, sf_prev, sd, sd_prev) -> _Level:
        """Children of the node at knot t_i (the state after segment i-1)."""
        stats["nodes_expanded"] += 1
        g = len(ks)
        # eq. (10): new joint velocities of the free robot; eq. (11): Euler step
        vf = vf_prev + ks * (T * alim_f)
        qf_next = qf + T * vf
        pf_next = free.fk(qf_next)
        # eq. (13): the derived robot makes up the rest of the relative motion
        pd_next = pd + (pf_next - pf) - sigma * (crel[(i + 1) * n_sub] - crel[i * n_sub])
        qd_next, ok = der.ik(pd_next)  # eq. (14)
        # eq. (15): derived robot's knot accelerations by second differences
        acc_knot = (qd_next - 2 * qd + qd_prev) / T**2
        feas = ok & np.all(np.abs(acc_knot) <= alim_d * (1 + LIMIT_RTOL), axis=1)
        # the free robot must still be able to stop by the last knot
        remaining = n_seg - 1 - i
        feas &= np.all(np.abs(vf) <= remaining * T * alim_f * (1 + LIMIT_RTOL) + 1e-15, axis=1)
        vd = (qd_next - qd) / T
        if vlim_f is not None:
            feas &= np.all(np.abs(vf) <= vlim_f * (1 + LIMIT_RTOL), axis=1)
            feas &= np.all(np.abs(vd) <= vlim_d * (1 + LIMIT_RTOL), axis=1)

        # the stream at Ts over this segment, for the children still feasible
        idx = np.flatnonzero(feas)
        window = np.empty((idx.size, n_sub, 4))
        if idx.size:
            acc = ks[idx] * alim_f  # (c, 2) piecewise-constant accelerations
            sf_win = sf + vf_prev * tau[:, None] + 0.5 * acc[:, None, :] * np.square(tau)[:, None]
            pd_win = free.fk(sf_win) - sigma * crel[i * n_sub + 1 : (i + 1) * n_sub + 1]
            sd_win, ok_win = der.ik(pd_win)
            good = np.all(ok_win, axis=1)
            if i == n_seg - 1:  # after the last sample the stream holds still
                sd_ext = np.concatenate([np.broadcast_to(sd_prev, (idx.size, 1, 2)), np.broadcast_to(sd, (idx.size, 1, 2)), sd_win, sd_win[:, -1:]], axis=1)
                sf_ext = np.concatenate([np.broadcast_to(sf_prev, (idx.size, 1, 2)), np.broadcast_to(sf, (idx.size, 1, 2)), sf_win, sf_win[:, -1:]], axis=1)
            else:
                sd_ext = np.concatenate([np.broadcast_to(sd_prev, (idx.size, 1, 2)), np.broadcast_to(sd, (idx.size, 1, 2)), sd_win], axis=1)
                sf_ext = np.concatenate([np.broadcast_to(sf_prev, (idx.size, 1, 2)), np.broadcast_to(sf, (idx.size, 1, 2)), sf_win], axis=1)
            with np.errstate(invalid="ignore"):
                dd_d = np.abs(np.diff(sd_ext, 2, axis=1)) / ts**2
                dd_f = np.abs(np.diff(sf_ext, 2, axis=1)) / ts**2
                good &= np.all(dd_d <= alim_d * (1 + LIMIT_RTOL), axis=(1, 2))
                good &= np.all(dd_f <= alim_f * (1 + LIMIT_RTOL) + 1e-9, axis=(1, 2))
                if vlim_d is not None:
                    good &= np.all(np.abs(np.diff(sd_ext[:, 1:], axis=1)) / ts <= vlim_d * (1 + LIMIT_RTOL), axis=(1, 2))
                    good &= np.all(np.abs(np.diff(sf_ext[:, 1:], axis=1)) / ts <= vlim_f * (1 + LIMIT_RTOL), axis=(1, 2))
            window[:, :, fi], window[:, :, di] = sf_win, sd_win
            idx, window = idx[good], window[good]
        if not np.any(ok):
            fail_reach["count"] += 1

        # eq. (9), ranked: best first, ties to the smaller |k|
        va, vb = (vf, vd) if sigma > 0 else (vd, vf)
        h = h_objective(va, vb)
        order = idx[np.lexsort((k_cost[idx], h[idx]))]
        sel = np.searchsorted(idx, order)
        if order.size and (i + 1 > stats["deepest_segment"] or h[order[0]] < stats["best_h_at_deepest"]):
            if i + 1 > stats["deepest_segment"]:
                stats["deepest_segment"], stats["best_h_at_deepest"] = i + 1, math.inf
            stats["best_h_at_deepest"] = min(stats["best_h_at_deepest"], float(h[order[0]]))
        return _Level(
            count=order.size,
            qf=qf_next[order],
            vf=vf[order],
            qd=qd_next[order],
            qd_prev=np.broadcast_to(qd, (order.size, 2)).copy(),
            pd=pd_next[order],
            pf=pf_next[order],
            window=window[sel],
            ks=ks[order],
            hs=h[order],
        )

    def child_state(lvl: _Level, j: int, prev_stream: np.ndarray):
        w = lvl.window[j]
        sf, sd = w[-1, fi], w[-1, di]
        before = w[-2] if len(w) > 1 else prev_stream
        return (lvl.qf[j], lvl.vf[j], lvl.pf[j], lvl.pd[j], lvl.qd[j], lvl.qd_prev[j], sf, before[fi], sd, before[di])

    p_a0 = rob_a.fk(q0[0:2])
    p_b0 = rob_b.fk(q0[2:4])
    pf0, pd0 = (p_a0, p_b0) if sigma > 0 else (p_b0, p_a0)
    zero = np.zeros(2)
    root = (q0[fi], zero, pf0, pd0, q0[di], q0[di], q0[fi], q0[fi], q0[di], q0[di])
    levels = [expand(0, *root)]
    report_every = max(1, opts.budget // 200)
    while True:
        lvl = levels[-1]
        if lvl.ptr >= lvl.count:  # dead end: delete the node, fold back one level
            levels.pop()
            stats["fold_backs"] += 1
            if not levels:
                _raise_infeasible(stats, n_seg, T, fail_reach, opts)
            levels[-1].ptr += 1
            continue
        if len(levels) == n_seg:
            break
        if stats["nodes_expanded"] >= opts.budget:
            raise InfeasibleError(
                f"the search budget of {opts.budget} node expansions ran out at segment "
                f"{len(levels)} of {n_seg} (deepest reached {stats['deepest_segment']}, best H there "
                f"{_h_text(stats)}, {stats['fold_backs']} fold-backs); "
                "raise --budget, change --grid, or lower --speed/--accel"
            )
        prev_stream = levels[-2].window[levels[-2].ptr][-1] if len(levels) > 1 else q0
        levels.append(expand(len(levels), *child_state(lvl, lvl.ptr, prev_stream)))
        if opts.progress and stats["nodes_expanded"] % report_every == 0:
            opts.progress(len(levels), n_seg, stats["nodes_expanded"])

    # the path: the chosen child at every level
    qs = np.empty((n_seg * n_sub + 1, 4))
    qs[0] = q0
    knot_qs = np.empty((n_seg + 1, 4))
    knot_qs[0] = q0
    ks_path, hs_path = np.empty((n_seg, 2)), np.empty(n_seg)
    for i, lvl in enumerate(levels):
        j = lvl.ptr
        qs[i * n_sub + 1 : (i + 1) * n_sub + 1] = lvl.window[j]
        knot_qs[i + 1, fi], knot_qs[i + 1, di] = lvl.qf[j], lvl.qd[j]
        ks_path[i], hs_path[i] = lvl.ks[j], lvl.hs[j]
    stats.update(
        wall_s=time.perf_counter() - t_start,
        segments=n_seg,
        grid=1 if opts.mono else opts.grid,
        budget=opts.budget,
    )
    if opts.progress:
        opts.progress(n_seg, n_seg, stats["nodes_expanded"])
    return Plan(
        cell=cell,
        contour=contour,
        profile=profile,
        method="paper",
        mono=opts.mono,
        ts=np.arange(len(qs)) * ts,
        qs=qs,
        knot_ts=np.arange(n_seg + 1) * T,
        knot_qs=knot_qs,
        ks=ks_path,
        hs=hs_path,
        stats=stats,
    )


def _check_mono_reach(cell: Cell, rob_a: _Robot, rob_b: _Robot, q0: np.ndarray, crel: np.ndarray) -> None:
    """Mono: robot A alone must reach B's still tool plus every contour point."""
    pa = rob_b.fk(q0[2:4]) + crel
    _, ok = rob_a.ik(pa)
    if not np.all(ok):
        k = int(np.argmin(ok))
        r = float(np.hypot(*pa[k]))
        raise UnreachableError(
            f"mono plan: robot A cannot reach the contour point at t = {k * cell.ts_s:.3f} s: global "
            f"({pa[k][0]:.6g}, {pa[k][1]:.6g}) m is {r:.6g} m from its base, it reaches "
            f"{cell.a.inner_reach_m:.6g} .. {cell.a.reach_m:.6g} m; move the start (meeting_point_m) or shrink the contour"
        )


def _raise_infeasible(stats: dict, n_seg: int, T: float, fail_reach: dict, opts: PlannerOptions) -> None:
    seg = stats["deepest_segment"]
    msg = (
        f"no plan within the joint limits: the search reached segment {seg} of {n_seg} "
        f"(t = {seg * T:.2f} s) with best H {stats['best_h_at_deepest']:.4g} rad/s there, after "
        f"{stats['nodes_expanded']} node expansions and {stats['fold_backs']} fold-backs"
    )
    if fail_reach["count"]:
        msg += f"; {fail_reach['count']} expansions had every child out of the derived robot's reach"
    hint = "lower --speed/--accel or raise the joint acceleration limits"
    if not opts.mono:
        hint = "try a finer --grid, " + hint
    raise InfeasibleError(f"{msg}; {hint}")


def _h_text(stats: dict) -> str:
    h = stats["best_h_at_deepest"]
    return "none (no feasible child)" if not math.isfinite(h) else f"{h:.4g} rad/s"
