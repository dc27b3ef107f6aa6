"""What the pair can do along the contour: the speed check before any search.

At a point of the contour the relative motion needs the relative tool
acceleration R = C_s u + C_ss v^2 (v = s_dot, u = s_ddot; C_s, C_ss the
contour's tangent and curvature vector). The robots supply it as

    R = J_A a_A - M J_B a_B + (velocity-product terms),   |a_j| <= a_lim_j,

with J the arms' Jacobians (eq. 12), M the mirror of eq. (4) and a the joint
accelerations; any decomposition between the robots is allowed. With the
velocity-product terms of a reference split (the joints where that split puts
them, and its joint speeds), R is feasible at that point iff the split's own
image of the joint accelerations, R' = J_A q_A'' - M J_B q_B'' (q'' = q_s u +
q_ss v^2), lies in the zonotope Z = {J_A a_A - M J_B a_B : |a_j| <= a_lim_j}:
a 2-D zonotope with four generators g_j (the Jacobians' columns times the
limits), whose facets are normal to the g_j, so

    demand = max_i |n_i . R'| / sum_j |n_i . g_j|,   n_i perpendicular to g_i,

is <= 1 exactly when R' is in Z (the robots can share it somehow), and the
largest speed at which the pair can cruise there (u = 0) is the v with
demand = 1 (demand grows as v^2). Joint velocity limits, where the cell sets
them, give a second zonotope for the relative velocity C_s v. The reference
splits are Λ = λ I for λ in SPLITS (robot A takes λ of the relative motion);
the check takes the best of them at every point, so it is the pair's
capability near those configurations: the contour is small against the
links, so the arms' Jacobians change little between splits. In the mono
baseline robot B holds still: only robot A's generators, at λ = 1.

`check` samples the profile at Ts and refuses, in well under a second, a
profile that asks more than the pair can give somewhere (demand > 1 +
MARGIN; the even split λ = 1/2 is tried first and the others only where it
asks more than 1), naming the point, the largest feasible speed there and the options
that would work. It is a necessary condition, not a sufficient one: the tree
search may still find no plan. `capability` gives the cruise speed along the
contour, which `adaptive_profile` (the paper method's --profile adaptive)
uses as its speed cap, for the derived robot alone and at a share
ADAPTIVE_SHARE of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.cell import Arm, Cell
from ..core.contour import Contour
from ..core.kinematics import jacobian
from ..core.errors import InfeasibleError, UnreachableError
from ..core.profile import KnotProfile, limited
from .topp import SplitPath, path_grid

# Reference splits Λ = λ I: robot A takes λ of the relative motion.
SPLITS = (0.0, 0.25, 0.5, 0.75, 1.0)
# The check refuses a demand above 1 + MARGIN (for the configurations the
# reference splits do not visit).
MARGIN = 0.02
# The adaptive profile cruises where the pair would need at most this share of
# its acceleration capability at the cruise speed (the speed cap is
# sqrt(ADAPTIVE_SHARE) of the largest feasible speed): the rest is left for
# the path acceleration and for the tree search's own choices.
ADAPTIVE_SHARE = 0.5
# Grid intervals along the contour for the capability curve.
CAPABILITY_GRID = 2000
_MIRROR = np.array([[-1.0, 0.0], [0.0, 1.0]])


def _jacobians(arm: Arm, q: np.ndarray) -> np.ndarray:
    """(n, 2, 2) the arm's Jacobians (own frame) at joints q (n, 2)."""
    return jacobian(arm, q[:, 0], q[:, 1])


def _image(jac_a: np.ndarray, jac_b: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """J_A dq_A - M J_B dq_B per sample: what joint rates (or accelerations) dq (n, 4) give the relative motion."""
    return (jac_a[:, :, 0] * dq[:, 0:1] + jac_a[:, :, 1] * dq[:, 1:2]
            - jac_b[:, :, 0] * dq[:, 2:3] - jac_b[:, :, 1] * dq[:, 3:4])


def _generators(cell: Cell, q: np.ndarray, limits: np.ndarray, robots: str) -> np.ndarray:
    """(n, G, 2) the zonotope's generators in the global frame: Jacobian columns times the limits,
    of robot A, robot B or both (robots "A", "B", "AB")."""
    gens = []
    if "A" in robots:
        ja = _jacobians(cell.a, q[:, 0:2]) * limits[0:2]
        gens += [ja[:, :, 0], ja[:, :, 1]]
    if "B" in robots:
        jb = _MIRROR @ _jacobians(cell.b, q[:, 2:4]) * limits[2:4]
        gens += [jb[:, :, 0], jb[:, :, 1]]
    return np.stack(gens, axis=1)


def _demand(gens: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(n,) the smallest t with r in t Z, Z the zonotope of gens (n, G, 2); r (n, 2).

    The facet normal perpendicular to g_i dotted with v is the cross product g_i x v.
    """
    gx, gy = gens[:, :, 0], gens[:, :, 1]
    support = np.abs(gx[:, :, None] * gy[:, None, :] - gy[:, :, None] * gx[:, None, :]).sum(axis=2)  # (n, G)
    reach = np.abs(gx * r[:, 1:2] - gy * r[:, 0:1])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(support > 1e-300, reach / support, np.where(reach > 0, np.inf, 0.0))
    return ratio.max(axis=1)


@dataclass
class Demand:
    """At each of n points: arc length s, the contour point, the best split's demand on the
    joint accelerations (and velocities), and the largest speed the pair can cruise at there."""

    s: np.ndarray  # (n,) m
    points: np.ndarray  # (n, 2) m, the contour (its first point at 0, 0)
    accel: np.ndarray  # (n,) demand on the acceleration limits (<= 1: feasible)
    vel: np.ndarray  # (n,) demand on the velocity limits (0 without limits)
    cruise_m_s: np.ndarray  # (n,) largest feasible speed at u = 0

    @property
    def worst(self) -> np.ndarray:
        return np.maximum(self.accel, self.vel)


def demand(cell: Cell, contour: Contour, s, v, u, mono: bool = False, side: str = "right",
           alone: str | None = None, splits: tuple[float, ...] = SPLITS) -> Demand:
    """What a motion with speed v (m/s) and path acceleration u (m/s^2) at arc lengths s asks of the pair.

    mono: robot B holds still (split λ = 1, robot A alone). alone="B": robot A holds still and
    robot B alone moves (split λ = 0), as robot B does over a feature shorter than the tree
    search's segment. Raises UnreachableError naming the first point that no reference split
    brings within both robots' reach.
    """
    s = np.atleast_1d(np.asarray(s, dtype=float))
    v = np.broadcast_to(np.asarray(v, dtype=float), s.shape)
    u = np.broadcast_to(np.asarray(u, dtype=float), s.shape)
    alim = np.asarray(cell.accel_limits, dtype=float)
    vlim = None if cell.vel_limits is None else np.asarray(cell.vel_limits, dtype=float)
    best_acc = np.full(s.shape, np.inf)
    best_vel = np.full(s.shape, np.inf)
    best_cruise = np.zeros(s.shape)
    reached = np.zeros(s.shape, dtype=bool)
    robots = "A" if mono else (alone or "AB")
    for lam in (1.0,) if robots == "A" else (0.0,) if robots == "B" else splits:
        path = SplitPath(cell, contour, lam * np.eye(2))
        pa, _, _, pb, _, _ = path.tools(s, side)
        ok = path.ra.ik(pa)[1] & path.rb.ik(pb)[1]
        if not np.any(ok):
            continue
        idx = np.flatnonzero(ok)
        q, q_s, q_ss, _ = path.derivatives(s[idx], side)
        gens = _generators(cell, q, alim, robots)
        # the split's own image of its joint accelerations: J_A q_A'' - M J_B q_B'' (module text)
        jac_a = _jacobians(cell.a, q[:, 0:2])
        jac_b = _MIRROR @ _jacobians(cell.b, q[:, 2:4])

        curv = _image(jac_a, jac_b, q_ss)  # per unit speed^2
        acc = _demand(gens, _image(jac_a, jac_b, q_s) * u[idx, None] + curv * np.square(v[idx])[:, None])
        per_v2 = _demand(gens, curv)
        with np.errstate(divide="ignore"):
            cruise = np.where(per_v2 > 0, 1.0 / np.sqrt(per_v2), np.inf)
        vel = np.zeros(idx.size)
        if vlim is not None:
            vgens = _generators(cell, q, vlim, robots)
            per_v = _demand(vgens, _image(jac_a, jac_b, q_s))
            vel = per_v * np.abs(v[idx])
            with np.errstate(divide="ignore"):
                cruise = np.minimum(cruise, np.where(per_v > 0, 1.0 / per_v, np.inf))
        better = np.maximum(acc, vel) < np.maximum(best_acc[idx], best_vel[idx])
        sel = idx[better]
        best_acc[sel], best_vel[sel] = acc[better], vel[better]
        best_cruise[idx] = np.maximum(best_cruise[idx], cruise)
        reached[idx] = True
    if not np.all(reached):
        k = int(np.argmin(reached))
        p = contour.points(s[k])[0]
        raise UnreachableError(
            f"the contour leaves the cell's reach at s = {s[k] * 1e3:.4g} mm, point ({p[0] * 1e3:.4g}, {p[1] * 1e3:.4g}) mm "
            f"from the contour's start: {'robot A alone' if mono else 'no split of the motion between the robots'} "
            f"keeps both tools within reach (robot A {cell.a.inner_reach_m:.4g} .. {cell.a.reach_m:.4g} m, robot B "
            f"{cell.b.inner_reach_m:.4g} .. {cell.b.reach_m:.4g} m from their bases); shrink the contour or move "
            "the start (meeting_point_m in the cell file)")
    return Demand(s, contour.points(s), best_acc, best_vel if vlim is not None else np.zeros(s.shape), best_cruise)


def capability(cell: Cell, contour: Contour, mono: bool = False, n_intervals: int = CAPABILITY_GRID,
               alone: str | None = None) -> Demand:
    """The pair's largest cruise speed along the contour, on a grid with every piece end (both sides)."""
    knots = path_grid(contour, n_intervals)
    right = demand(cell, contour, knots, 0.0, 0.0, mono, "right", alone)
    left = demand(cell, contour, knots, 0.0, 0.0, mono, "left", alone)
    right.cruise_m_s = np.minimum(right.cruise_m_s, left.cruise_m_s)
    return right


def _profile_samples(profile, ts_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(int(math.ceil(profile.duration_s / ts_s)) + 1) * ts_s
    return np.asarray(profile.s(t)), np.asarray(profile.v(t)), np.asarray(profile.a(t))


def check(cell: Cell, contour: Contour, profile, mono: bool = False, what: str = "--speed") -> Demand:
    """Refuse (InfeasibleError) a profile that asks more of the pair than it can give somewhere (module text).

    The profile is sampled at Ts: s(t), v(t), u(t). Returns the demand at the samples.
    """
    s, v, u = _profile_samples(profile, cell.ts_s)
    d = demand(cell, contour, s, v, u, mono, splits=(0.5,))  # the even split first: enough almost everywhere
    high = np.flatnonzero(d.worst > 1.0)
    if high.size:  # where it is not, the best of every reference split
        again = demand(cell, contour, s[high], v[high], u[high], mono)
        d.accel[high], d.vel[high] = np.minimum(d.accel[high], again.accel), np.minimum(d.vel[high], again.vel)
    worst = d.worst
    k = int(np.argmax(worst))
    if worst[k] <= 1.0 + MARGIN:
        return d
    cap = capability(cell, contour, mono)
    j = int(np.argmin(np.abs(cap.s - s[k])))
    near = np.abs(cap.s - s[k]) <= max(2e-4, 0.01 * contour.length)
    v_there = float(np.min(cap.cruise_m_s[near])) if np.any(near) else float(cap.cruise_m_s[j])
    v_all = float(np.min(cap.cruise_m_s))
    p = d.points[k]
    kind = "velocity" if d.vel[k] > d.accel[k] else "acceleration"
    hints = [f"--speed {_round_down(0.9 * v_all)} or lower (the pair's slowest point)" if v_all > 0 else None,
             "--profile adaptive (the paper's method: slows down where the contour demands it)",
             "--method balanced (its s-curve profile slows down there too)"]
    if contour.spec.get("kind") not in ("s-curve", "circle", "line"):
        hints.append("a larger --corner-tolerance or --corners stop, if that point is a corner")
    raise InfeasibleError(
        f"{what}: the contour cannot be followed at this speed: at s = {s[k] * 1e3:.4g} mm of "
        f"{contour.length * 1e3:.4g} mm, point ({p[0] * 1e3:.4g}, {p[1] * 1e3:.4g}) mm from the contour's start "
        f"(t = {k * cell.ts_s:.3f} s, speed {v[k]:.4g} m/s), the motion needs {worst[k]:.3g} times the joint "
        f"{kind} limits the two robots can supply together; the largest speed the pair can hold there is "
        f"{v_there:.4g} m/s. Try " + "; or ".join(h for h in hints if h))


def _round_down(x: float) -> str:
    """x rounded down to two significant digits, as an option value."""
    if x <= 0 or not math.isfinite(x):
        return f"{x:g}"
    e = math.floor(math.log10(x)) - 1
    return f"{math.floor(x / 10**e) * 10**e:.{max(0, -e)}f}"


def adaptive_profile(cell: Cell, contour: Contour, v_lim_m_s: float, a_lim_m_s2: float,
                     mono: bool = False) -> KnotProfile:
    """The paper method's --profile adaptive: at most v_lim^c and a_lim^c, and at most
    sqrt(ADAPTIVE_SHARE) of the derived robot's cruise speed alone at every point; at rest at the
    contour's stops.

    The derived robot alone (robot B; robot A in the mono baseline): the free robot's joint
    accelerations are constant over each segment of T, so over a feature shorter than that (a
    rounded corner) the derived robot follows the contour's turn by itself.
    """
    cap = capability(cell, contour, mono, alone=None if mono else "B")
    caps = math.sqrt(ADAPTIVE_SHARE) * cap.cruise_m_s
    for stop in contour.stops:
        caps[np.argmin(np.abs(cap.s - stop))] = 0.0
    return limited(cap.s, caps, v_lim_m_s, a_lim_m_s2)


def reach(cell: Cell, contour: Contour, mono: bool = False, n_intervals: int = 500) -> None:
    """Raise UnreachableError naming the first point of the contour that no reference split can reach."""
    demand(cell, contour, path_grid(contour, n_intervals), 0.0, 0.0, mono)
