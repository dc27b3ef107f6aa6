"""A second planning method: a balanced linear split of the relative motion.

The paper's method (``planner``) balances the robots' peak joint *velocities*
(H of eq. 9) segment by segment and lets the tree search pick grid
accelerations, so its joint accelerations are bang-bang at the limit. This
method balances the robots' joint *accelerations* instead, over the whole
motion, and keeps the joint motion smooth.

The split. With ΔC(t) = C(s(t)) - C(0) the relative motion of eq. (5) and a
constant 2 x 2 matrix Λ,

    P_A(t) = P_A0 + Λ ΔC(t)
    P_B(t) = P_B0 + (Λ - I) ΔC(t)

so P_A - P_B = P_A0 - P_B0 + ΔC(t): the commanded relative contour is exact
for every Λ (both robots' joints come from inverse kinematics, eq. 14, at
every sample). Λ = λ I is the scalar split; Λ = I the mono case (robot B
still); the off-diagonal and common-mode parts let a direction of the
relative motion that is costly for one arm (robot B is near the edge of its
reach in the paper's cell, so radial motion costs it large joint motion) go
to the other. Λ is chosen in two stages, each a Nelder-Mead search on the
sampled stream:

  1. minimise F(Λ) = max over the four joints of peak |joint acceleration| /
     its limit (eq. 3): the larger of the two robots' peak accelerations,
     relative to the limits (with equal limits, the peak itself);
  2. among the splits with F <= (1 + balance_tol) F*, minimise
     H_max + H_mean of eq. (9) (the paper's own objective, per segment of T).

Both stages keep every joint within reach, the joint velocity limits where
set, and the arms' minimum clearance (``collision``); a split that breaks one
is penalised, and the final stream is checked exactly.

Why a constant matrix works: the contour is small against the links (cm
against 0.5 m), so each arm's Jacobian barely changes along it and its joint
accelerations are close to a linear map of its tool's acceleration. A
linear split makes robot A's joint accelerations ≈ J_A^-1 Λ C'' and robot
B's ≈ J_B^-1 M (Λ - I) C''; four parameters are enough to equalise the four
joints' peaks (stage 1 ends with all four at the same peak).

The speed profile (eqs. 1, 2 with a jerk limit): an S-curve (`SCurve`):
the path speed rises and falls through jerk-limited transitions (zero
acceleration at each end), at most v_lim^c, with |d2s/dt2| <= a_lim^c like
the paper's trapezoid (tangential; the trapezoid stays the paper method's
profile, and can be asked for here with profile="trapezoid"). With
q_s = dq/ds, q_ss, q_sss the derivatives along the split's joint path and
dots for time, the joints' jerk is

    d3q/dt3 = q_s s_ddd + 3 q_ss s_d s_dd + q_sss s_d^3

and the path jerk s_ddd is capped so that |q_s| s_ddd <= J / 5. Where the
contour's curvature jumps (the S-curve's inflection, a polyline's line-arc
joints) q_ss jumps, so the joints' accelerations jump by Δq_ss v^2; a jump
D between two samples shows in the third differences at Ts as at most
3/4 D / Ts, so the speed at those points is capped to
v <= sqrt(0.7 J Ts / (3/4 max|Δq_ss|)). That cap is what makes the
balanced plan slower than the trapezoid (4.56 s against 4.14 s at the
paper's settings, J = 20 rad/s^3; the lower J, the slower). On each piece the
speed is also capped so that the curvature's share of the joint
accelerations, |q_ss| v^2, stays within half the limit (and |q_s| v within
the velocity limits). Should the sampled stream still break a limit or J,
the whole profile is slowed by a time-scale k (speeds / k, accelerations
/ k^2, jerks / k^3) until it holds.

The jerk bound: every third difference of the commanded stream at Ts (the
stream at rest before and after) is at most J (`BalancedOptions.jerk_rad_s3`)
for every joint; it is checked on the stream, not assumed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..core import collision
from ..core.cell import Cell
from ..core.contour import Contour
from ..core.errors import CollisionError, InfeasibleError, InputError, UnreachableError
from ..core.kinematics import Robot, relative
from ..core.metrics import h_objective, peak_jerks
from .paper import Plan
from .split import mirror_splits, nelder_mead, tie_break
from ..core.profile import DEFAULT_JERK_RAD_S3, PiecewiseProfile, Trapezoid

DEFAULT_BALANCE_TOL = 0.05
# Share of J left to the jump at a curvature discontinuity, and of the
# acceleration limit to the curvature term on a piece.
_JUMP_SHARE = 0.7
_CURVATURE_SHARE = 0.5
# Share of J given to the path jerk's term |q'| d3s/dt3.
_PATH_JERK_SHARE = 0.2
# A jump D in a joint's acceleration between two samples shows in the third
# differences at Ts as D (1/2 + th - th^2) / Ts at most, th in [0, 1) the
# jump's place between the samples: at most 3/4 D / Ts (th = 1/2).
_JUMP_IN_THIRD_DIFF = 0.75
# The split search checks the clearance on a grid 20 ms apart, so it keeps this much more than the minimum.
_CLEARANCE_SPARE_M = 1e-3


# --------------------------------------------------------------------------- the S-curve speed profile


def _transition(v1: float, v2: float, a: float, j: float) -> list[tuple[float, float]]:
    """(duration s, jerk m/s^3) phases taking the path speed from v1 to v2, zero acceleration at both ends."""
    dv = abs(v2 - v1)
    if dv == 0.0:
        return []
    sg = 1.0 if v2 > v1 else -1.0
    if dv >= a * a / j:  # reaches a: ramp up, hold, ramp down
        return [(a / j, sg * j), (dv / a - a / j, 0.0), (a / j, -sg * j)]
    ap = math.sqrt(j * dv)
    return [(ap / j, sg * j), (ap / j, -sg * j)]


def _transition_time(v1: float, v2: float, a: float, j: float) -> float:
    dv = abs(v2 - v1)
    return dv / a + a / j if dv >= a * a / j else 2.0 * math.sqrt(dv / j)


def _transition_distance(v1: float, v2: float, a: float, j: float) -> float:
    """Path length (m) of the transition: its acceleration is symmetric, so the mean speed is (v1 + v2) / 2."""
    return 0.5 * (v1 + v2) * _transition_time(v1, v2, a, j)


def _reach(v: float, dist: float, a: float, j: float, vmax: float) -> float:
    """The highest speed <= vmax that a transition from v can reach within dist (m)."""
    if _transition_distance(v, vmax, a, j) <= dist:
        return vmax
    lo, hi = v, vmax
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if _transition_distance(v, mid, a, j) <= dist:
            lo = mid
        else:
            hi = mid
    return lo


@dataclass(frozen=True)
class SCurve(PiecewiseProfile):
    """A jerk-limited speed profile along a contour of length L, from rest to rest.

    The path is cut at breakpoints (the contour's piece ends); `point_caps_m_s`
    caps the speed at each breakpoint, `piece_caps_m_s` on each piece. Between
    breakpoints the speed rises to the highest level the caps and the distance
    allow, cruises, and falls to the next breakpoint's speed, each change a
    jerk-limited transition with zero acceleration at its ends:
    |ds/dt| <= v_lim, |d2s/dt2| <= a_lim, |d3s/dt3| <= j_lim.
    """

    length_m: float
    v_lim_m_s: float
    a_lim_m_s2: float
    j_lim_m_s3: float
    breaks_m: tuple[float, ...] = ()  # interior breakpoints, increasing, in (0, L)
    point_caps_m_s: tuple[float, ...] = ()  # one per interior breakpoint
    piece_caps_m_s: tuple[float, ...] = ()  # one per piece (len(breaks) + 1), or () for none
    _phases: np.ndarray = field(init=False, repr=False, compare=False)  # (P, 6): t0, dur, jerk, s0, v0, a0
    _speeds: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name, v in (("--speed", self.v_lim_m_s), ("--accel", self.a_lim_m_s2), ("path jerk", self.j_lim_m_s3),
                        ("contour length", self.length_m)):
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be finite and > 0, got {v!r}")
        a, j, L = self.a_lim_m_s2, self.j_lim_m_s3, self.length_m
        xs = np.concatenate([[0.0], np.asarray(self.breaks_m, float), [L]])
        if not np.all(np.diff(xs) > 0):
            raise InputError(f"S-curve breakpoints must increase strictly within (0, {L!r}) m, got {self.breaks_m!r}")
        if self.point_caps_m_s and len(self.point_caps_m_s) != len(self.breaks_m):
            raise InputError("S-curve: one point cap per breakpoint")
        if self.piece_caps_m_s and len(self.piece_caps_m_s) != len(self.breaks_m) + 1:
            raise InputError("S-curve: one piece cap per piece")
        n_piece = len(xs) - 1
        caps = np.asarray(self.piece_caps_m_s, float) if self.piece_caps_m_s else np.full(n_piece, np.inf)
        cruise = np.minimum(caps, self.v_lim_m_s)
        w = np.empty(n_piece + 1)
        w[0] = w[-1] = 0.0
        pc = np.asarray(self.point_caps_m_s, float) if self.point_caps_m_s else np.full(n_piece - 1, np.inf)
        w[1:-1] = np.minimum(pc, np.minimum(cruise[:-1], cruise[1:]))
        # forward and backward passes: each breakpoint's speed reachable from its neighbours
        for k in range(n_piece):
            w[k + 1] = min(w[k + 1], _reach(w[k], xs[k + 1] - xs[k], a, j, cruise[k]))
        for k in range(n_piece - 1, -1, -1):
            w[k] = min(w[k], _reach(w[k + 1], xs[k + 1] - xs[k], a, j, cruise[k]))
        phases: list[tuple[float, float]] = []
        for k in range(n_piece):
            d = xs[k + 1] - xs[k]
            v1, v2, top = w[k], w[k + 1], cruise[k]
            lo = max(v1, v2)
            if _transition_distance(v1, top, a, j) + _transition_distance(top, v2, a, j) <= d:
                vp = top
            else:  # the highest peak whose rise and fall fit in d (never below max(v1, v2))
                hi = top
                for _ in range(100):
                    mid = 0.5 * (lo + hi)
                    if _transition_distance(v1, mid, a, j) + _transition_distance(mid, v2, a, j) <= d:
                        lo = mid
                    else:
                        hi = mid
                vp = lo
            rest = d - _transition_distance(v1, vp, a, j) - _transition_distance(vp, v2, a, j)
            phases += _transition(v1, vp, a, j)
            if vp > 0 and rest > 0:
                phases.append((rest / vp, 0.0))
            phases += _transition(vp, v2, a, j)
        table = np.zeros((len(phases), 6))
        t = s = v = acc = 0.0
        for i, (dur, jk) in enumerate(phases):
            table[i] = (t, dur, jk, s, v, acc)
            t += dur
            s += v * dur + 0.5 * acc * dur**2 + jk * dur**3 / 6.0
            v += acc * dur + 0.5 * jk * dur**2
            acc += jk * dur
        object.__setattr__(self, "_phases", table)
        object.__setattr__(self, "_speeds", tuple(float(x) for x in w))

    @property
    def duration_s(self) -> float:
        p = self._phases
        return float(p[-1, 0] + p[-1, 1]) if len(p) else 0.0

    @property
    def v_peak_m_s(self) -> float:
        return float(np.max(self.v(np.linspace(0.0, self.duration_s, 2001)))) if len(self._phases) else 0.0

    @property
    def triangular(self) -> bool:
        """True when the speed never reaches v_lim (as for the trapezoid)."""
        return self.v_peak_m_s < self.v_lim_m_s * (1 - 1e-9)

    @property
    def breakpoint_speeds_m_s(self) -> tuple[float, ...]:
        """The speed at 0, each interior breakpoint and L."""
        return self._speeds

    def _eval(self, t, order: int) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        p = self._phases
        i = np.clip(np.searchsorted(p[:, 0], t, side="right") - 1, 0, len(p) - 1)
        t0, dur, jk, s0, v0, a0 = (p[i, c] for c in range(6))
        tau = np.clip(t - t0, 0.0, dur)
        if order == 0:
            out = s0 + v0 * tau + 0.5 * a0 * tau**2 + jk * tau**3 / 6.0
            return np.where(t >= self.duration_s, self.length_m, np.clip(np.where(t <= 0, 0.0, out), 0.0, self.length_m))
        if order == 1:
            out = v0 + a0 * tau + 0.5 * jk * tau**2
        else:
            out = a0 + jk * tau
        return np.where((t <= 0) | (t >= self.duration_s), 0.0, out)

    def scaled(self, k: float) -> SCurve:
        """The same profile k times slower: s_k(t) = s(t / k)."""
        return SCurve(
            self.length_m, self.v_lim_m_s / k, self.a_lim_m_s2 / k**2, self.j_lim_m_s3 / k**3, self.breaks_m,
            tuple(c / k for c in self.point_caps_m_s), tuple(c / k for c in self.piece_caps_m_s),
        )

    def to_dict(self) -> dict:
        return {
            "kind": "s-curve",
            "v_lim_m_s": self.v_lim_m_s,
            "a_lim_m_s2": self.a_lim_m_s2,
            "j_lim_m_s3": self.j_lim_m_s3,
            "breaks_m": [float(b) for b in self.breaks_m],
            "breakpoint_speeds_m_s": list(self._speeds),
        }


# --------------------------------------------------------------------------- metrics of a stream


# --------------------------------------------------------------------------- the planner


@dataclass
class BalancedOptions:
    jerk_rad_s3: float = DEFAULT_JERK_RAD_S3  # bound on every joint's third difference at Ts
    balance_tol: float = DEFAULT_BALANCE_TOL  # stage 2 may give up this much of stage 1's peak for a lower H
    profile: str = "s-curve"  # or "trapezoid" (no jerk bound: the paper's profile, for comparison)
    progress: Callable[[str], None] | None = None


class _Evaluator:
    """The joint stream of a split Λ on a fixed time grid, and its figures of merit."""

    def __init__(self, cell: Cell, contour: Contour, profile, step: int):
        self.cell, self.step = cell, step
        q0 = np.array(cell.start_q_rad, dtype=float)
        self.ra = Robot(cell.a, None, 1 if q0[1] >= 0 else -1)
        self.rb = Robot(cell.b, cell.x_b0_m, 1 if q0[3] >= 0 else -1)
        self.pa0 = self.ra.fk(q0[0:2])
        n_seg = max(1, math.ceil(profile.duration_s / cell.segment_s - 1e-9))
        self.n = n_seg * cell.segment_factor + 1  # samples at Ts
        self.h = step * cell.ts_s
        t = np.arange(0, self.n, step) * cell.ts_s
        c0 = np.array(relative(cell, q0))
        self.crel = contour.points(profile.s(t)) + c0
        self.dc = self.crel - self.crel[0]
        self.knot_every = cell.segment_factor // step
        self.alim, self.vlim = cell.accel_limits, cell.vel_limits
        self.clear_every = max(1, 20 // step)
        self.with_clearance = False
        self.evals = 0

    def joints(self, lam: np.ndarray) -> tuple[np.ndarray, bool]:
        pa = self.pa0 + self.dc @ lam.T
        qa, oka = self.ra.ik(pa)
        qb, okb = self.rb.ik(pa - self.crel)
        return np.hstack([qa, qb]), bool(np.all(oka) and np.all(okb))

    def measure(self, lam: np.ndarray) -> dict | None:
        """Peak acceleration over limit, H max/mean, velocity excess, clearance; None if out of reach."""
        self.evals += 1
        qs, ok = self.joints(lam)
        if not ok:
            return None
        ext = np.vstack([qs[:1], qs, qs[-1:]])
        acc = np.abs(np.diff(ext, 2, axis=0)) / self.h**2
        vel = np.abs(np.diff(ext, axis=0)) / self.h
        knots = qs[:: self.knot_every]
        v = np.diff(knots, axis=0) / self.cell.segment_s
        hs = h_objective(v[:, 0:2], v[:, 2:4])
        vel_excess = 0.0 if self.vlim is None else float(np.max(vel.max(axis=0) / self.vlim - 1.0))
        return {
            "F": float(np.max(acc.max(axis=0) / self.alim)),
            "H_max": float(hs.max()),
            "H_mean": float(hs.mean()),
            "vel_excess": max(0.0, vel_excess),
            # only when asked (it costs as much as the rest), on points at most 20 ms apart: the links
            # move < 0.5 mm between them
            "clearance": float(collision.clearances(self.cell, qs[:: self.clear_every]).min())
            if self.with_clearance else math.inf,
        }


def _penalty(m: dict | None, cell: Cell) -> float:
    """What breaking a constraint costs: reach (a wall), velocity limits, the clearance (with 1 mm to spare)."""
    if m is None:
        return 1e6
    short = max(0.0, cell.min_clearance_m + _CLEARANCE_SPARE_M - m["clearance"])
    return 1e3 * m["vel_excess"] + 1e3 * short / 1e-3


def _choose_split(ev: _Evaluator, cell: Cell, tol: float, starts: list[np.ndarray], n_starts: int) -> tuple[np.ndarray, dict]:
    """Stages 1 and 2 of the module docstring on one profile, from the n_starts best of starts.

    The clearance is a lazy constraint: the search runs without it, and again with it
    only when its result comes closer than the minimum (+ 1 mm).
    """
    ev.with_clearance = False
    lam, info = _search(ev, cell, tol, starts, n_starts)
    ev.with_clearance = True
    m = ev.measure(lam)
    if m is not None and m["clearance"] < cell.min_clearance_m + _CLEARANCE_SPARE_M:
        lam, info = _search(ev, cell, tol, [lam] + list(starts), n_starts)
    return lam, info


def _search(ev: _Evaluator, cell: Cell, tol: float, starts: list[np.ndarray], n_starts: int) -> tuple[np.ndarray, dict]:
    def f1(x: np.ndarray) -> float:
        m = ev.measure(x.reshape(2, 2))
        return (m["F"] if m else 0.0) + _penalty(m, cell) + tie_break(x)

    scored = sorted(((f1(s.ravel()), i, s.ravel()) for i, s in enumerate(starts)), key=lambda z: (z[0], z[1]))
    best_x, best_f = scored[0][2], scored[0][0]
    for _, _, s in scored[:n_starts]:
        x, fx = nelder_mead(f1, s, 0.05, 300)
        x, fx = nelder_mead(f1, x, 0.01, 150)  # a restart: the simplex stalls on the max of four peaks
        if fx < best_f:
            best_x, best_f = x, fx
    if best_f >= 1e3:
        return best_x.reshape(2, 2), {"stage1": best_x.reshape(2, 2), "stage1_F": best_f, "feasible": False}
    cap = best_f * (1.0 + tol)

    def f2(x: np.ndarray) -> float:
        m = ev.measure(x.reshape(2, 2))
        if m is None:
            return 1e6
        return m["H_max"] + m["H_mean"] + 1e2 * max(0.0, m["F"] / cap - 1.0) + _penalty(m, cell) + tie_break(x)

    m1 = ev.measure(best_x.reshape(2, 2))
    assert m1 is not None  # best_f < 1e3: the split's motion is in reach
    best2_x, best2_f = best_x, f2(best_x)
    for s in [best_x] + [z[2] for z in scored[: n_starts - 1]]:
        x, fx = nelder_mead(f2, s, 0.02, 300)
        if fx < best2_f:
            best2_x, best2_f = x, fx
    return best2_x.reshape(2, 2), {"stage1": best_x.reshape(2, 2), "stage1_F": best_f, "stage1_H_max": m1["H_max"],
                                   "stage1_H_mean": m1["H_mean"], "feasible": True}


def _piece_bounds(contour: Contour) -> np.ndarray:
    return np.cumsum([0.0] + [p.length for p in contour.pieces])


def _joint_path(ev: _Evaluator, contour: Contour, lam: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(len(s), 4) joints of the split at arc lengths s (any order)."""
    c0 = ev.crel[0]
    crel = contour.points(s) + c0
    pa = ev.pa0 + (crel - c0) @ lam.T
    qa, _ = ev.ra.ik(pa)
    qb, _ = ev.rb.ik(pa - crel)
    return np.hstack([qa, qb])


def _caps(cell: Cell, contour: Contour, ev: _Evaluator, lam: np.ndarray, jerk: float, v_lim: float):
    """(breaks, point caps, piece caps, the largest |q'| (rad/m)) of the module docstring."""
    bounds = _piece_bounds(contour)
    lengths = np.diff(bounds)
    alim, vlim = cell.accel_limits, cell.vel_limits
    piece_caps, qprime_max = [], 0.0
    for k, length in enumerate(lengths):
        h = min(1e-5, 0.01 * length)
        s = bounds[k] + np.linspace(2 * h, length - 2 * h, 41)
        q = _joint_path(ev, contour, lam, np.concatenate([s - h, s, s + h]))
        qm, qc, qp = q[:41], q[41:82], q[82:]
        d2 = np.abs(qp - 2 * qc + qm) / h**2
        d1 = np.abs(qp - qm) / (2 * h)
        # (points a hair out of reach give NaN: the stream's own check names them)
        qprime_max = max(qprime_max, float(np.nanmax(d1, initial=0.0)))
        use = float(np.nanmax(d2 / alim, initial=0.0))
        cap = math.sqrt(_CURVATURE_SHARE / use) if use > 0 else math.inf
        if vlim is not None:
            vu = float(np.nanmax(d1 / vlim, initial=0.0))
            if vu > 0:
                cap = min(cap, 0.9 / vu)
        piece_caps.append(min(cap, 1e3 * v_lim))
    point_caps = []
    for k in range(1, len(bounds) - 1):
        h = min(1e-5, 0.01 * lengths[k - 1], 0.01 * lengths[k])
        sb = bounds[k]
        q = _joint_path(ev, contour, lam, sb + h * np.array([-2.0, -1.0, 0.0, 1.0, 2.0]))
        left = (q[2] - 2 * q[1] + q[0]) / h**2
        right = (q[4] - 2 * q[3] + q[2]) / h**2
        jump = float(np.nanmax(np.abs(right - left), initial=0.0))
        ok = jump > 1e-9
        point_caps.append(math.sqrt(_JUMP_SHARE * jerk * cell.ts_s / (_JUMP_IN_THIRD_DIFF * jump)) if ok else 1e3 * v_lim)
        if np.any(np.abs(np.asarray(contour.stops) - sb) <= 1e-12 * max(1.0, sb)):
            point_caps[-1] = 0.0  # a corner kept sharp (--corners stop): at rest there
    return tuple(bounds[1:-1]), tuple(point_caps), tuple(piece_caps), qprime_max


def _make_profile(cell: Cell, contour: Contour, limits: Trapezoid, opts: BalancedOptions, ev: _Evaluator | None,
                  lam: np.ndarray):
    if opts.profile == "trapezoid":
        return limits
    v, a = limits.v_lim_m_s, limits.a_lim_m_s2
    if ev is None:  # a first guess: path jerk from a 0.1 s acceleration ramp, no caps
        return SCurve(limits.length_m, v, a, a / 0.1)
    breaks, point_caps, piece_caps, qprime = _caps(cell, contour, ev, lam, opts.jerk_rad_s3, v)
    j = _PATH_JERK_SHARE * opts.jerk_rad_s3 / qprime if qprime > 0 else a / 0.1
    return SCurve(limits.length_m, v, a, j, breaks, point_caps, piece_caps)


def _stream(cell: Cell, contour: Contour, profile, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ts, qs) at Ts of the split on the profile; raises UnreachableError naming the first point out of reach."""
    ev = _Evaluator(cell, contour, profile, 1)
    qs, ok = ev.joints(lam)
    if not ok:
        bad = np.flatnonzero(~np.all(np.isfinite(qs), axis=1))
        k = int(bad[0]) if bad.size else 0
        raise UnreachableError(
            f"balanced plan: a robot cannot reach its point at t = {k * cell.ts_s:.3f} s; "
            "move the start (meeting_point_m) or shrink the contour"
        )
    return np.arange(len(qs)) * cell.ts_s, qs


def plan_balanced(cell: Cell, contour: Contour, limits: Trapezoid, opts: BalancedOptions | None = None) -> Plan:
    """Plan the balanced split (module docstring). limits carries v_lim^c and a_lim^c (and the contour length).

    Returns a Plan like the paper's (method "balanced"): the stream at Ts, its
    samples at every T as knots, H per segment; stats holds Λ, the profile,
    the jerk bound and what the stages found.
    """
    opts = opts or BalancedOptions()
    if opts.profile not in ("s-curve", "trapezoid"):
        raise InputError(f"--profile must be s-curve or trapezoid, got {opts.profile!r}")
    if not (math.isfinite(opts.jerk_rad_s3) and opts.jerk_rad_s3 > 0):
        raise InputError(f"--jerk must be finite and > 0 (rad/s^3), got {opts.jerk_rad_s3!r}")
    if not (math.isfinite(opts.balance_tol) and opts.balance_tol >= 0):
        raise InputError(f"--balance-tol must be finite and >= 0, got {opts.balance_tol!r}")
    t_start = time.perf_counter()
    say = opts.progress or (lambda msg: None)
    step = max(d for d in range(1, 11) if cell.segment_factor % d == 0)  # the search's grid: every step-th sample

    start = collision.min_clearance(cell, np.array([cell.start_q_rad]))
    if not start.ok:  # no split can help
        raise CollisionError(
            f"balanced plan: the start configuration itself is too close: {collision.describe(start)}; "
            "move robot B's base (x_b0_m) or the start (meeting_point_m), or thin the links (link_radius_m)"
        )
    starts = [lam * np.eye(2) for lam in np.linspace(0.1, 0.9, 9)] + mirror_splits(cell)
    lam = 0.5 * np.eye(2)
    profile = _make_profile(cell, contour, limits, opts, None, lam)
    evals = 0
    info: dict[str, Any] = {}
    rounds = 1 if opts.profile == "trapezoid" else 2
    for r in range(rounds):
        # round 1 on a first-guess profile from every start; round 2 on the profile capped for
        # round 1's split, from where round 1 ended
        say(f"split search, round {r + 1} of {rounds}")
        ev = _Evaluator(cell, contour, profile, step)
        if r == 0:
            lam, info = _choose_split(ev, cell, opts.balance_tol, starts, 2)
        else:
            lam, info = _choose_split(ev, cell, opts.balance_tol, [info["stage1"], lam], 1)
        evals += ev.evals
        if not info["feasible"]:
            break
        profile = _make_profile(cell, contour, limits, opts, ev, lam)
    ts, qs = _stream(cell, contour, profile, lam)
    clear = collision.min_clearance(cell, qs)
    if not clear.ok:
        raise CollisionError(
            f"balanced plan: no split keeps the arms apart: in the best one found {collision.describe(clear)}; "
            "move robot B's base (x_b0_m) or the start (meeting_point_m), or thin the links (link_radius_m)"
        )
    if not info["feasible"]:
        raise InfeasibleError(
            "balanced plan: no split keeps both robots within reach and their joint velocity limits; "
            "lower --speed, raise vel_limit_rad_s, or move the start (meeting_point_m)"
        )

    # the sampled stream must hold every limit and the jerk bound: else slow the whole profile down
    alim, vlim = cell.accel_limits, cell.vel_limits
    slowdown = 1.0
    for _ in range(8):
        acc = np.abs(np.diff(np.vstack([qs[:1], qs, qs[-1:]]), 2, axis=0)).max(axis=0) / cell.ts_s**2
        vel = np.abs(np.diff(np.vstack([qs[:1], qs, qs[-1:]]), axis=0)).max(axis=0) / cell.ts_s
        need = [math.sqrt(float(np.max(acc / alim)) / (1 - 1e-3))]
        if vlim is not None:
            need.append(float(np.max(vel / vlim)) / (1 - 1e-3))
        if opts.profile == "s-curve":
            need.append((float(peak_jerks(qs, cell.ts_s).max()) / opts.jerk_rad_s3 / (1 - 1e-3)) ** (1 / 3))
        k = max(need)
        if k <= 1.0 + 1e-12:
            break
        if opts.profile == "trapezoid":
            raise InfeasibleError(
                "balanced plan on the trapezoid: the best split breaks a joint limit "
                f"({k:.3g} times too fast); lower --speed/--accel or use the s-curve profile"
            )
        profile = profile.scaled(k * 1.01)
        slowdown *= k * 1.01
        ts, qs = _stream(cell, contour, profile, lam)
    else:
        raise InfeasibleError("balanced plan: slowing the profile down did not bring the stream within the limits")

    n_sub = cell.segment_factor
    knot_qs = qs[::n_sub]
    v = np.diff(knot_qs, axis=0) / cell.segment_s
    hs = h_objective(v[:, 0:2], v[:, 2:4])
    stats = {
        "wall_s": time.perf_counter() - t_start,
        "segments": len(hs),
        "split_matrix": lam.tolist(),
        "split_evaluations": evals,
        "search_step_samples": step,
        "stage1_peak_over_limit": info["stage1_F"],
        "stage1_H_max_rad_s": info.get("stage1_H_max"),
        "stage1_H_mean_rad_s": info.get("stage1_H_mean"),
        "balance_tol": opts.balance_tol,
        "profile": profile.to_dict() if isinstance(profile, SCurve) else {"kind": "trapezoid"},
        "jerk_bound_rad_s3": opts.jerk_rad_s3 if opts.profile == "s-curve" else None,
        "peak_jerk_rad_s3": float(peak_jerks(qs, cell.ts_s).max()),
        "slowdown": slowdown,
    }
    say("done")
    return Plan(
        cell=cell,
        contour=contour,
        profile=profile,
        method="balanced",
        mono=False,
        ts=ts,
        qs=qs,
        knot_ts=ts[::n_sub],
        knot_qs=knot_qs,
        ks=np.zeros((len(hs), 0)),
        hs=hs,
        stats=stats,
    )
