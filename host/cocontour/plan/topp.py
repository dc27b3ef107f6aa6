"""The fastest cooperative traversal: a time-optimal speed profile for the pair.

The path. The relative motion is split between the robots by a constant
2 x 2 matrix Λ, as in ``balanced``: with ΔC(s) = C(s) - C(0),

    P_A(s) = P_A0 + Λ ΔC(s),    P_B(s) = P_A(s) - C(s)    (= P_B0 + (Λ - I) ΔC(s))

so the commanded relative contour is exact for every Λ, and both robots'
joints are inverse kinematics (eq. 14) of their tool points. Along the arc
length s the four joints q(s) have the derivatives (`SplitPath`, closed form:
the contour's tangent and curvature, each arm's Jacobian J and its
second-order term h)

    q_s = J^-1 P_s,    q_ss = J^-1 (P_ss - h(q, q_s)).

The profile (`time_optimal`). For a speed profile s(t) with x = s_dot^2 and
u = s_ddot, every joint's velocity and acceleration are

    q_dot = q_s s_dot,    q_ddot = q_s u + q_ss x,

so the joint limits |q_ddot| <= a_lim, |q_dot| <= v_lim are linear in (u, x)
at each point. On a grid s_0 = 0 < ... < s_N = L (the contour's piece ends
among the grid points) with u constant on each interval, x_{i+1} = x_i +
2 Δ_i u_i. The method is TOPP-RA's reachability analysis (Pham and Pham,
"A new approach to time-optimal path parameterization based on
reachability analysis", 2018), written out for this one-dimensional case:

  1. constraints of interval i on (u_i, x_i): the limits at s_i, and at
     s_{i+1} with x_{i+1} = x_i + 2 Δ_i u_i (TOPP-RA's "interpolation"
     scheme: every grid point is checked from both sides; at a piece end
     each side uses its own piece's derivatives, so the curvature jump of
     the S-curve's inflection is seen by both intervals);
  2. backward pass: the controllable sets [0, K_i], K_N = 0 (end at rest):
     K_i is the largest x_i from which some admissible u_i reaches
     [0, K_{i+1}]; with u eliminated (Fourier-Motzkin: every lower bound
     on u below every upper bound) this is a minimum of closed-form bounds;
  3. forward pass from rest, x_0 = 0: the largest admissible u_i that keeps
     x_{i+1} within K_{i+1} (greedy, and time-optimal on the grid).

Between grid points u is constant, so s(t) is piecewise quadratic in time
(`ToppProfile`). The limits hold at the grid points; between them the joint
accelerations move a little (second order in Δ), and the profile's
accelerations jump where u does (bang-bang). So the plan is sampled at Ts and
checked independently (``fastest.stream_limit_ratios``: second differences
at Ts, at rest before and after); where it is beyond a limit, time is
stretched by a factor k (accelerations / k^2, speeds / k), found by
bisection, until it holds. The stretch is reported (``stats["stretch"]``).
A second difference at Ts is a triangle-weighted mean of the continuous
acceleration over two periods, so the jumps themselves cost nothing.

The split (`plan_fastest`). Λ is chosen to minimise the profile's
duration (Nelder-Mead, on a coarse grid, from the even splits λ I and the
splits that mirror robot B's joint speeds onto robot A's, like
``balanced``), with the arms' clearance as a lazy penalty. Λ = I is robot A
alone (robot B still), the mono case, which TOPP-RA solves too (the bench
compares the two).

    from cocontour.topp import plan_fastest
    plan = plan_fastest(cell, contour)
    plan.profile.duration_s, plan.stats["split_matrix"], plan.stats["stretch"]
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..core import collision
from ..core.metrics import h_objective, peak_jerks
from .split import mirror_splits, nelder_mead, tie_break
from ..core.cell import Arm, Cell
from ..core.contour import Contour
from ..core.errors import CollisionError, InfeasibleError, InputError, UnreachableError
from .fastest import worst_limit_ratio
from ..core.kinematics import Robot, jacobian, relative
from .paper import Plan
from ..core.profile import KnotProfile as ToppProfile

# Grid intervals along the contour: for the split search, and for the plan.
SEARCH_GRID = 300
PLAN_GRID = 4000
# The clearance is checked in the split search on samples this far apart (s) ...
_CLEARANCE_EVERY_S = 0.02
# ... so the search keeps this much more than the minimum.
_CLEARANCE_SPARE_M = 1e-3
# A row of the constraints whose u coefficient is this small, relative to the
# largest, is taken as a bound on x alone.
_TINY = 1e-12


# --------------------------------------------------------------------------- the joint path of a split


def _contour_derivatives(contour: Contour, s: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C, C_s, C_ss), each (n, 2), at arc lengths s; at a piece end, side "left" or "right" picks the piece."""
    return contour.derivatives(s, side)


def _arm_derivatives(arm: Arm, q: np.ndarray, p_s: np.ndarray, p_ss: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q_s, q_ss), each (n, 2), of one arm at joints q (n, 2) whose tool (own frame) has P_s, P_ss (n, 2).

    Eq. (12): P = (l2 sin a + l3 sin(a + b), l2 cos a + l3 cos(a + b)), so P_s = J q_s and
    P_ss = J q_ss + h with h = -(l2 sin a a_s^2 + l3 sin(a + b) (a_s + b_s)^2,
    l2 cos a a_s^2 + l3 cos(a + b) (a_s + b_s)^2).
    """
    a, b = q[:, 0], q[:, 1]
    l2, l3 = arm.l2_m, arm.l3_m
    s1, s12 = np.sin(a), np.sin(a + b)
    c1, c12 = np.cos(a), np.cos(a + b)
    jac = jacobian(arm, a, b)
    q_s = np.linalg.solve(jac, p_s[:, :, None])[:, :, 0]
    w1, w12 = q_s[:, 0] ** 2, (q_s[:, 0] + q_s[:, 1]) ** 2
    h = -np.stack([l2 * s1 * w1 + l3 * s12 * w12, l2 * c1 * w1 + l3 * c12 * w12], axis=1)
    q_ss = np.linalg.solve(jac, (p_ss - h)[:, :, None])[:, :, 0]
    return q_s, q_ss


class SplitPath:
    """Both robots' joints along the contour for a constant split Λ (module docstring)."""

    def __init__(self, cell: Cell, contour: Contour, lam: np.ndarray):
        self.cell, self.contour = cell, contour
        self.lam = np.asarray(lam, dtype=float).reshape(2, 2)
        q0 = np.array(cell.start_q_rad, dtype=float)
        self.ra = Robot(cell.a, None, 1 if q0[1] >= 0 else -1)
        self.rb = Robot(cell.b, cell.x_b0_m, 1 if q0[3] >= 0 else -1)
        self.pa0 = self.ra.fk(q0[0:2])
        self.c0 = np.array(relative(cell, q0))  # the relative position at the start: C(0) placed here

    def tools(self, s: np.ndarray, side: str = "right"):
        """(P_A, P_A_s, P_A_ss, P_B, P_B_s, P_B_ss), each (n, 2), global frame."""
        c, c_s, c_ss = _contour_derivatives(self.contour, s, side)
        pa = self.pa0 + c @ self.lam.T  # the contour starts at (0, 0): ΔC = C
        pa_s, pa_ss = c_s @ self.lam.T, c_ss @ self.lam.T
        return pa, pa_s, pa_ss, pa - c - self.c0, pa_s - c_s, pa_ss - c_ss

    def joints(self, s) -> tuple[np.ndarray, bool]:
        """(len(s), 4) joints at arc lengths s, and whether every point is within reach."""
        pa, _, _, pb, _, _ = self.tools(np.atleast_1d(np.asarray(s, dtype=float)))
        qa, oka = self.ra.ik(pa)
        qb, okb = self.rb.ik(pb)
        return np.hstack([qa, qb]), bool(np.all(oka) and np.all(okb))

    def derivatives(self, s, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """(q, q_s, q_ss), each (len(s), 4), and reachability; side picks the piece at a piece end."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        pa, pa_s, pa_ss, pb, pb_s, pb_ss = self.tools(s, side)
        qa, oka = self.ra.ik(pa)
        qb, okb = self.rb.ik(pb)
        ok = bool(np.all(oka) and np.all(okb))
        if not ok:
            nan = np.full((len(s), 4), np.nan)
            return np.hstack([qa, qb]), nan, nan, False
        mirror = np.array([-1.0, 1.0])  # robot B's own frame, eq. (4): x_B = x_B0 - X
        qa_s, qa_ss = _arm_derivatives(self.cell.a, qa, pa_s, pa_ss)
        qb_s, qb_ss = _arm_derivatives(self.cell.b, qb, pb_s * mirror, pb_ss * mirror)
        return np.hstack([qa, qb]), np.hstack([qa_s, qb_s]), np.hstack([qa_ss, qb_ss]), True


def path_grid(contour: Contour, n_intervals: int) -> np.ndarray:
    """(N + 1,) arc lengths from 0 to L, about evenly spaced, with every piece end among them."""
    if n_intervals < 1:
        raise InputError(f"the time-optimal grid needs at least 1 interval, got {n_intervals}")
    bounds = np.cumsum([0.0] + [p.length for p in contour.pieces])
    L = bounds[-1]
    parts = [np.array([0.0])]
    for a, b in zip(bounds[:-1], bounds[1:]):
        k = max(1, int(round(n_intervals * (b - a) / L)))
        parts.append(np.linspace(a, b, k + 1)[1:])
    return np.concatenate(parts)


# --------------------------------------------------------------------------- the profile


def _rows(ds, qs_r, qss_r, qs_l, qss_l, alim, vlim):
    """The constraints of each interval i on (u_i, x_i) as rows A u + B x <= C, each (N, R)."""
    A, B, C = [], [], []
    for a, b in ((qs_r[:-1], qss_r[:-1]), (qs_l[1:] + 2.0 * ds[:, None] * qss_l[1:], qss_l[1:])):
        for sg in (1.0, -1.0):  # |a u + b x| <= a_lim, at s_i and at s_{i+1}
            A.append(sg * a)
            B.append(sg * b)
            C.append(np.broadcast_to(alim, a.shape))
    if vlim is not None:  # q_s^2 x <= v_lim^2 at s_i, and at s_{i+1} with x + 2 Δ u
        A.append(np.zeros_like(qs_r[:-1]))
        B.append(qs_r[:-1] ** 2)
        C.append(np.broadcast_to(vlim**2, qs_r[:-1].shape))
        A.append(2.0 * ds[:, None] * qs_l[1:] ** 2)
        B.append(qs_l[1:] ** 2)
        C.append(np.broadcast_to(vlim**2, qs_l[1:].shape))
    A.append(-2.0 * ds[:, None])  # x_{i+1} = x + 2 Δ u >= 0
    B.append(-np.ones((len(ds), 1)))
    C.append(np.zeros((len(ds), 1)))
    return np.hstack(A), np.hstack(B), np.hstack(C)


def time_optimal(knots_m: np.ndarray, qs_r: np.ndarray, qss_r: np.ndarray, qs_l: np.ndarray, qss_l: np.ndarray,
                 accel_limits: np.ndarray, vel_limits: np.ndarray | None = None, rest_at=()) -> ToppProfile:
    """The time-optimal profile along a path from rest to rest (module docstring, steps 1-3).

    knots_m (N + 1,) increasing arc lengths; qs_r, qss_r (N + 1, d) the path's first and second
    derivatives at each knot on the side of the interval after it, qs_l, qss_l on the side of the
    interval before it (equal except where the path's curvature jumps); accel_limits (d,) rad/s^2,
    vel_limits (d,) rad/s or None; rest_at: indices of knots where the motion must stop (the
    contour's sharp corners). Raises InfeasibleError if the path must stop somewhere else inside.
    """
    knots_m = np.asarray(knots_m, dtype=float)
    ds = np.diff(knots_m)
    if knots_m.ndim != 1 or len(knots_m) < 2 or not np.all(ds > 0):
        raise InputError("time-optimal profile: the knots must be at least two increasing arc lengths")
    arrays = [np.asarray(x, dtype=float) for x in (qs_r, qss_r, qs_l, qss_l)]
    if any(x.shape != arrays[0].shape or x.ndim != 2 or len(x) != len(knots_m) for x in arrays):
        raise InputError("time-optimal profile: each derivative array is (N + 1, d), one row per knot")
    if any(not np.all(np.isfinite(x)) for x in arrays):
        raise UnreachableError("time-optimal profile: the path leaves the workspace (non-finite derivatives)")
    alim = np.asarray(accel_limits, dtype=float)
    vlim = None if vel_limits is None else np.asarray(vel_limits, dtype=float)
    if np.any(alim <= 0) or (vlim is not None and np.any(vlim <= 0)):
        raise InputError("time-optimal profile: the limits must be > 0")
    A, B, C = _rows(ds, arrays[0], arrays[1], arrays[2], arrays[3], alim, vlim)
    n = len(ds)
    scale = np.max(np.abs(A), axis=1, keepdims=True)
    zero = np.abs(A) <= _TINY * scale
    up, lo = (A > 0) & ~zero, (A < 0) & ~zero
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(zero, 0.0, -B / A)  # u <= p x + r (upper rows) or u >= p x + r (lower rows)
        r = np.where(zero, 0.0, C / A)
    # bounds on x alone: the rows without u, and every lower bound on u below every upper bound
    x_static = np.full(n, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_only = np.where(zero & (B > 0), C / B, np.inf)
    x_static = np.minimum(x_static, x_only.min(axis=1))
    coef = p[:, :, None] - p[:, None, :]  # (n, lower l, upper k): (p_l - p_k) x <= r_k - r_l
    rhs = r[:, None, :] - r[:, :, None]
    pair = lo[:, :, None] & up[:, None, :] & (coef > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_pairs = np.where(pair, rhs / np.where(pair, coef, 1.0), np.inf)
    x_static = np.maximum(np.minimum(x_static, x_pairs.reshape(n, -1).min(axis=1)), 0.0)
    rest = np.asarray(rest_at, dtype=int)
    x_static[rest[rest < n]] = 0.0  # at rest at the stops (the last knot is at rest anyway)

    # 2. backward: K_i from K_{i+1}; the reach row u <= (K - x) / (2 Δ) against every lower row
    inv2d = 1.0 / (2.0 * ds)
    kcoef = np.where(lo, p + inv2d[:, None], 0.0)
    kuse = lo & (kcoef > 0)
    K = np.zeros(n + 1)
    for i in range(n - 1, -1, -1):
        m = kuse[i]
        bound = np.min((K[i + 1] * inv2d[i] - r[i, m]) / kcoef[i, m]) if np.any(m) else np.inf
        K[i] = max(0.0, min(x_static[i], bound))
    # 3. forward from rest: the largest admissible u that stays controllable
    xs, us = np.zeros(n + 1), np.zeros(n)
    for i in range(n):
        x = xs[i]
        m = up[i]
        u = min(float(np.min(p[i, m] * x + r[i, m])) if np.any(m) else np.inf, (K[i + 1] - x) * inv2d[i])
        us[i] = u
        xs[i + 1] = min(max(x + 2.0 * ds[i] * u, 0.0), K[i + 1])
        us[i] = (xs[i + 1] - x) * inv2d[i]  # the u actually used, after rounding
    xs[-1] = 0.0
    us[-1] = (xs[-1] - xs[-2]) * inv2d[-1]
    return ToppProfile(knots_m, xs, us)


def profile_for_path(path: SplitPath, n_intervals: int) -> ToppProfile:
    """The time-optimal profile of a split's joint path on a grid of about n_intervals intervals."""
    knots = path_grid(path.contour, n_intervals)
    _, qs_r, qss_r, ok_r = path.derivatives(knots, "right")
    _, qs_l, qss_l, ok_l = path.derivatives(knots, "left")
    if not (ok_r and ok_l):
        raise UnreachableError("time-optimal profile: a robot cannot reach its point on this split")
    cell = path.cell
    rest = [int(np.argmin(np.abs(knots - stop))) for stop in path.contour.stops]
    return time_optimal(knots, qs_r, qss_r, qs_l, qss_l, cell.accel_limits, cell.vel_limits, rest)


def stream(path: SplitPath, profile: ToppProfile, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(ts (n,), qs (n, 4)) at Ts: the joints at s(k Ts), the last sample at the end, at rest."""
    n = int(math.ceil(profile.duration_s / ts_s - 1e-9)) + 1
    ts = np.arange(n) * ts_s
    qs, ok = path.joints(profile.s(np.minimum(ts, profile.duration_s)))
    if not ok:
        raise UnreachableError("time-optimal plan: a robot cannot reach its point on the chosen split")
    return ts, qs


def fit_to_stream(path: SplitPath, profile: ToppProfile, ts_s: float, rtol: float = 1e-4):
    """The least stretch k >= 1 (to rtol) whose stream at Ts is within every limit.

    Returns (stretched profile, ts, qs, its peak / limit, the peak / limit before stretching).
    """
    cell = path.cell
    ts, qs = stream(path, profile, ts_s)
    first = worst_limit_ratio(cell, qs)
    if first <= 1.0:
        return profile, ts, qs, first, first
    lo, hi = 1.0, math.sqrt(first) * 1.001  # accelerations scale about as 1 / k^2

    def ratio(k: float) -> float:
        return worst_limit_ratio(cell, stream(path, profile.scaled(k), ts_s)[1])

    while ratio(hi) > 1.0:
        lo, hi = hi, hi * 1.05
    while hi / lo > 1.0 + rtol:
        mid = math.sqrt(lo * hi)
        if ratio(mid) > 1.0:
            lo = mid
        else:
            hi = mid
    prof = profile.scaled(hi)
    ts, qs = stream(path, prof, ts_s)
    return prof, ts, qs, worst_limit_ratio(cell, qs), first


# --------------------------------------------------------------------------- the split and the plan


@dataclass
class FastestOptions:
    search_grid: int = SEARCH_GRID  # intervals of the split search's profiles
    plan_grid: int = PLAN_GRID  # intervals of the plan's profile
    split: np.ndarray | None = None  # a fixed Λ (2 x 2): no search (np.eye(2) is robot A alone)
    iterations: int = 300  # Nelder-Mead iterations per start
    progress: Callable[[str], None] | None = None


def _search_split(cell: Cell, contour: Contour, opts: FastestOptions, say) -> tuple[np.ndarray, int]:
    """Λ minimising the coarse profile's duration (module docstring); (Λ, evaluations)."""
    evals = [0]
    check_clearance = [False]
    shown = [time.monotonic(), math.inf]  # last progress line, best duration seen

    def duration(x: np.ndarray) -> float:
        evals[0] += 1
        if time.monotonic() - shown[0] >= 2.0:
            shown[0] = time.monotonic()
            say(f"split search: {evals[0]} profiles, best {shown[1]:.4g} s")
        path = SplitPath(cell, contour, x.reshape(2, 2))
        try:
            prof = profile_for_path(path, opts.search_grid)
        except (UnreachableError, InfeasibleError):
            return 1e6
        penalty = 0.0
        if check_clearance[0]:
            t = np.arange(0.0, prof.duration_s, _CLEARANCE_EVERY_S)
            qs, _ = path.joints(prof.s(t))
            short = max(0.0, cell.min_clearance_m + _CLEARANCE_SPARE_M - float(collision.clearances(cell, qs).min()))
            penalty = 1e3 * short
        shown[1] = min(shown[1], prof.duration_s + penalty)
        return prof.duration_s + penalty + tie_break(x)  # settles the parts of Λ the contour never uses

    starts = [lam * np.eye(2) for lam in np.linspace(0.1, 0.9, 9)] + mirror_splits(cell)
    for attempt in (0, 1):  # without the clearance, then with it if the first result comes too close
        scored = sorted(((duration(s.ravel()), i, s.ravel()) for i, s in enumerate(starts)), key=lambda z: z[:2])
        best_x, best_f = scored[0][2], scored[0][0]
        for j, (_, _, s) in enumerate(scored[:2]):
            say(f"split search{' (with clearance)' if attempt else ''}: start {j + 1} of 2, "
                f"best so far {best_f:.4g} s")
            x, fx = nelder_mead(duration, s, 0.05, opts.iterations)
            x, fx = nelder_mead(duration, x, 0.01, opts.iterations // 2)  # a restart
            if fx < best_f:
                best_x, best_f = x, fx
        if best_f >= 1e6:
            raise InfeasibleError(
                "time-optimal plan: no split keeps both robots within reach along the contour; "
                "move the start (meeting_point_m) or shrink the contour")
        path = SplitPath(cell, contour, best_x.reshape(2, 2))
        prof = profile_for_path(path, opts.search_grid)
        qs, _ = path.joints(prof.s(np.arange(0.0, prof.duration_s, _CLEARANCE_EVERY_S)))
        if attempt or float(collision.clearances(cell, qs).min()) >= cell.min_clearance_m + _CLEARANCE_SPARE_M:
            break
        check_clearance[0] = True
        starts = [best_x.reshape(2, 2)] + starts
    return best_x.reshape(2, 2), evals[0]


def plan_fastest(cell: Cell, contour: Contour, opts: FastestOptions | None = None) -> Plan:
    """The fastest cooperative plan: the split chosen for time, on its time-optimal profile.

    Returns a Plan (method "time-optimal"; mono when the split is Λ = I): the stream at Ts within
    every limit (checked, stretched if need be), its samples at every T as knots, H per segment;
    stats holds Λ, the durations before and after the stretch, and what the search cost.
    """
    opts = opts or FastestOptions()
    if opts.search_grid < 10 or opts.plan_grid < 10:
        raise InputError(f"time-optimal plan: grids of at least 10 intervals, got {opts.search_grid}, {opts.plan_grid}")
    t_start = time.perf_counter()
    say = opts.progress or (lambda msg: None)
    start = collision.min_clearance(cell, np.array([cell.start_q_rad]))
    if not start.ok:
        raise CollisionError(
            f"time-optimal plan: the start configuration itself is too close: {collision.describe(start)}; "
            "move robot B's base (x_b0_m) or the start (meeting_point_m), or thin the links (link_radius_m)")
    if opts.split is not None:
        lam, evals = np.asarray(opts.split, dtype=float).reshape(2, 2), 0
    else:
        lam, evals = _search_split(cell, contour, opts, say)
    say(f"profile on {opts.plan_grid} intervals")
    path = SplitPath(cell, contour, lam)
    raw = profile_for_path(path, opts.plan_grid)
    say(f"time-optimal duration {raw.duration_s:.4f} s; checking the stream at Ts")
    profile, ts, qs, ratio, first = fit_to_stream(path, raw, cell.ts_s)
    clear = collision.min_clearance(cell, qs)
    if not clear.ok:
        raise CollisionError(
            f"time-optimal plan: the fastest split found brings the arms too close: {collision.describe(clear)}; "
            "move robot B's base (x_b0_m) or the start (meeting_point_m), or thin the links (link_radius_m)")
    n_sub = cell.segment_factor
    knot_qs = qs[::n_sub]
    v = np.diff(knot_qs, axis=0) / cell.segment_s if len(knot_qs) > 1 else np.zeros((1, 4))
    hs = h_objective(v[:, 0:2], v[:, 2:4])
    mono = bool(np.allclose(lam, np.eye(2)))
    stats = {
        "wall_s": time.perf_counter() - t_start,
        "segments": len(hs),
        "split_matrix": lam.tolist(),
        "split_evaluations": evals,
        "search_grid_intervals": opts.search_grid,
        "grid_intervals": len(raw.us),
        "time_optimal_duration_s": raw.duration_s,
        "stream_peak_over_limit_before_stretch": first,
        "stretch": profile.stretch,
        "duration_s": profile.duration_s,
        "stream_peak_over_limit": ratio,
        "peak_jerk_rad_s3": float(peak_jerks(qs, cell.ts_s).max()),
        "jerk_bound_rad_s3": None,
    }
    say("done")
    return Plan(cell=cell, contour=contour, profile=profile, method="time-optimal", mono=mono, ts=ts, qs=qs,
                knot_ts=ts[::n_sub], knot_qs=knot_qs, ks=np.zeros((len(hs), 0)), hs=hs, stats=stats)
