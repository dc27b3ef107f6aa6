"""How fast can the robots go: the shortest traversal within the joint limits.

For a contour, a cell and a planner function, search the cooperative speed
limit v_lim^c and acceleration limit a_lim^c of the trapezoid (eqs. 1, 2)
for the shortest traversal time whose plan's sampled stream keeps every
joint within its acceleration limit (eq. 3) and, where the cell sets one,
its velocity limit. A planner that raises InfeasibleError or
UnreachableError makes that (v, a) infeasible; so does a plan whose stream
fails the independent check below.

The search uses the trapezoid's time scaling: (v, a) -> (s v, s^2 a) runs
the same profile shape s times faster (s(t) -> s(s t)), so every continuous
joint acceleration scales by s^2. The shape is fixed by
phi = v^2 / (a L) in (0, 1]: the fraction of the duration spent
accelerating and braking, 1 = triangular (no cruise). The duration is

    D = (L / v) (1 + phi)      (phi <= 1; phi = 1 covers every triangle).

For each phi on a coarse grid (then refined around the best one) the speed
is scanned down from 8 v0 in steps of sqrt(2) to the first feasible one,
then bisected, in time scale, until the bracket is within rel_tol: the
fastest feasible v at that shape, with a faster one (by rel_tol)
infeasible. Speeds that could not beat the best
duration found so far are not probed. The best (v, a) over all shapes wins.
The tree search is not strictly monotone in speed, so "infeasible above"
holds for the probes made, not for every faster (v, a).

Independent check (`stream_limit_ratios`): second differences of the
plan's qs at Ts, with the stream at rest before its first and after its
last sample (the servos hold them), divided by the limits; first
differences likewise for the velocity limits. It shares no code with the
planner.

    from cocontour.fastest import fastest, cooperative_planner, mono_planner
    best = fastest(cell, contour, cooperative_planner(grid=11))
    best.v_m_s, best.a_m_s2, best.duration_s, best.plans
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..core.cell import Cell
from ..core.contour import Contour
from ..core.errors import InfeasibleError, InputError, UnreachableError
from .paper import Plan, PlannerOptions, plan_paper, segment_count
from ..core.profile import KnotProfile, Trapezoid, trapezoids

PlanFn = Callable[[Cell, Contour, Trapezoid | KnotProfile], Plan]

# Relative slack of the independent check, for floating-point rounding only
# (the planner's own checks use 1e-9).
CHECK_RTOL = 1e-6
# Shapes tried first, in this order (the middle first, so that the best
# duration found early bounds the probes at the others).
DEFAULT_PHIS = (1 / 4, 1 / 8, 1 / 2, 1 / 16, 1.0, 1 / 32)
# The speed scan at each shape: from SCAN_UP x v0 down in steps of SCAN_STEP.
SCAN_UP = 8.0
SCAN_STEP = math.sqrt(2.0)
SCAN_POINTS = 19  # down to v0 / 64


def stream_limit_ratios(cell: Cell, qs: np.ndarray) -> dict[str, Any]:
    """Peak |joint acceleration| / limit and |velocity| / limit of a stream.

    qs (n, 4) rad sampled at cell.ts_s, at rest before and after. Returns
    {"accel": (4,), "vel": (4,) or None where the cell has no velocity limits}.
    """
    qs = np.asarray(qs, dtype=float)
    if qs.ndim != 2 or qs.shape[1] != 4 or len(qs) < 1:
        raise InputError(f"a stream is (n, 4) joint positions, got shape {qs.shape}")
    ext = np.vstack([qs[:1], qs, qs[-1:]])
    ts = cell.ts_s
    acc = np.max(np.abs(ext[2:] - 2.0 * ext[1:-1] + ext[:-2]), axis=0) / ts**2
    out: dict[str, np.ndarray | None] = {"accel": acc / cell.accel_limits, "vel": None}
    if cell.vel_limits is not None:
        vel = np.max(np.abs(ext[1:] - ext[:-1]), axis=0) / ts
        out["vel"] = vel / cell.vel_limits
    return out


def worst_limit_ratio(cell: Cell, qs: np.ndarray) -> float:
    """The largest entry of stream_limit_ratios: <= 1 is within every limit."""
    r = stream_limit_ratios(cell, qs)
    worst = float(np.max(r["accel"]))
    vel = r["vel"]
    if vel is not None:
        worst = max(worst, float(np.max(vel)))
    return worst


def within_limits(cell: Cell, qs: np.ndarray, rtol: float = CHECK_RTOL) -> bool:
    return worst_limit_ratio(cell, qs) <= 1.0 + rtol


def cooperative_planner(grid: int = 11, budget_per_segment: int = 5, min_budget: int = 500) -> PlanFn:
    """The paper's tree search, with a budget of budget_per_segment node
    expansions per segment (at least min_budget): an infeasible (v, a) then
    costs a bounded time instead of the CLI's 20,000 expansions."""

    def plan(cell: Cell, contour: Contour, profile: Trapezoid | KnotProfile) -> Plan:
        budget = max(min_budget, budget_per_segment * segment_count(cell, profile))
        return plan_paper(cell, contour, profile, PlannerOptions(grid=grid, budget=budget))

    plan.__name__ = f"cooperative(grid={grid})"
    return plan


def mono_planner() -> PlanFn:
    """The paper's mono baseline (robot B still); one child per node, so no budget matters."""

    def plan(cell: Cell, contour: Contour, profile: Trapezoid | KnotProfile) -> Plan:
        return plan_paper(cell, contour, profile, PlannerOptions(mono=True))

    plan.__name__ = "mono"
    return plan


@dataclass(frozen=True)
class Trial:
    """One plan the search made."""

    v_m_s: float
    a_m_s2: float
    duration_s: float
    feasible: bool
    reason: str  # "" when feasible; else the error's class or "stream beyond limits"


@dataclass
class FastestResult:
    """The fastest feasible (v, a) found, its plan, and what the search cost."""

    v_m_s: float
    a_m_s2: float
    duration_s: float          # the profile's duration: the contour's traversal time
    stream_duration_s: float   # the plan's stream, (n - 1) Ts (whole segments of T)
    plan: Plan
    limit_ratio: float         # independent check of plan.qs: max over joints of peak / limit
    plans: int                 # plans made by the search
    feasible_plans: int
    rel_tol: float
    trials: list[Trial] = field(default_factory=list)
    out_of_plans: bool = False  # max_plans ran out: the last bracket may be wider than rel_tol

    @property
    def phi(self) -> float:
        return min(1.0, self.v_m_s**2 / (self.a_m_s2 * self.plan.contour.length))


def _profile(contour: Contour, v: float, phi: float) -> Trapezoid | KnotProfile:
    """The trapezoid of speed v and shape phi (between each two stops, if the contour has any)."""
    return trapezoids(contour.length, contour.stops, v, v * v / (phi * contour.length))


def fastest(
    cell: Cell,
    contour: Contour,
    planner: PlanFn,
    v0_m_s: float = 0.02,
    rel_tol: float = 0.01,
    phis: tuple[float, ...] = DEFAULT_PHIS,
    refine: int = 2,
    max_plans: int = 400,
    progress: Callable[[Trial, float], None] | None = None,
) -> FastestResult:
    """The shortest traversal of contour within the joint limits, for planner.

    v0_m_s sets the speed scan (8 v0 down to v0 / 64); rel_tol the
    bisection's final bracket in time scale (and so in duration); phis the
    shapes tried first, in that order; refine the number of rounds that try
    the geometric midpoints between the best shape and its two neighbours.
    After max_plans plans the search stops and returns the best found
    (out_of_plans set); it raises InfeasibleError if no probe was feasible.
    progress, if given, is called after every plan with its Trial and the
    best duration found so far (inf while none).
    """
    if not (math.isfinite(v0_m_s) and v0_m_s > 0):
        raise InputError(f"v0_m_s must be > 0, got {v0_m_s!r}")
    if not (0 < rel_tol < 1):
        raise InputError(f"rel_tol must be in (0, 1), got {rel_tol!r}")
    if not phis or any(not (0 < p <= 1) for p in phis):
        raise InputError(f"every phi must be in (0, 1], got {phis!r}")
    L = contour.length
    trials: list[Trial] = []
    best: dict[float, tuple[float, Plan]] = {}  # phi -> (v, plan) fastest feasible

    class _OutOfPlans(Exception):
        pass

    def record(trial: Trial) -> None:
        trials.append(trial)
        if progress is not None:
            progress(trial, best_duration())

    def probe(v: float, phi: float) -> Plan | None:
        if len(trials) >= max_plans:
            raise _OutOfPlans
        prof = _profile(contour, v, phi)
        a = v * v / (phi * L)
        try:
            plan = planner(cell, contour, prof)
        except (InfeasibleError, UnreachableError) as err:
            record(Trial(v, a, prof.duration_s, False, type(err).__name__))
            return None
        if not within_limits(cell, plan.qs):
            record(Trial(v, a, prof.duration_s, False, "stream beyond limits"))
            return None
        record(Trial(v, a, prof.duration_s, True, ""))
        return plan

    def best_duration() -> float:
        return min(((L / v) * (1.0 + p) for p, (v, _) in best.items()), default=math.inf)

    def search_shape(phi: float) -> None:
        """The fastest feasible v at shape phi, into best[phi] as it improves.

        The scan runs from SCAN_UP x v0 down by SCAN_STEP to the first
        feasible speed, so a planner that fails at some slow speeds and not
        at faster ones (the tree search with its budget) is not stopped by
        them; speeds whose duration could not beat the best found so far
        (below v_cut) are not probed.
        """
        v_cut = L * (1.0 + phi) / best_duration()  # 0 while nothing was found

        def feasible_at(v: float) -> bool:
            plan = probe(v, phi)
            if plan is not None and (phi not in best or v > best[phi][0]):
                best[phi] = (v, plan)
            return plan is not None

        hi, lo = None, None
        for k in range(SCAN_POINTS):
            v = v0_m_s * SCAN_UP / SCAN_STEP**k
            if v <= v_cut:  # v_cut is the slowest speed that could still win
                if hi is not None and hi <= v_cut * (1.0 + rel_tol):
                    return
                if not feasible_at(v_cut):
                    return
                lo = v_cut
                break
            if feasible_at(v):
                lo = v
                break
            hi = v
        if lo is None:
            return
        if hi is None:  # feasible at the top of the scan: go on up
            while True:
                v = lo * SCAN_STEP
                if not feasible_at(v):
                    hi = v
                    break
                lo = v
        while hi / lo > 1.0 + rel_tol:
            v = math.sqrt(lo * hi)
            if feasible_at(v):
                lo = v
            else:
                hi = v

    def duration(phi: float) -> float:
        v, _ = best[phi]
        return (L / v) * (1.0 + phi)

    out_of_plans = False
    try:
        for phi in phis:
            search_shape(phi)
        tried = sorted(phis)
        for _ in range(refine if best else 0):
            # the geometric midpoints between the best shape and its neighbours, both sides
            b = min(best, key=duration)
            i = tried.index(b)
            mids = [math.sqrt(b * tried[j]) for j in (i - 1, i + 1) if 0 <= j < len(tried)]
            mids = [m for m in mids if m not in tried]
            if not mids:
                break
            tried = sorted(tried + mids)
            for m in mids:
                search_shape(m)
    except _OutOfPlans:
        out_of_plans = True  # keep what was found; the bisection in progress is left unfinished
    if not best:
        why = f"the search used its {max_plans} plans" if out_of_plans else \
            f"from v = {v0_m_s * SCAN_UP:.3g} down to {v0_m_s * SCAN_UP / SCAN_STEP ** (SCAN_POINTS - 1):.3g} m/s"
        raise InfeasibleError(
            f"no feasible plan at any shape phi in {sorted(phis)} ({why}, {len(trials)} plans); "
            "lower v0_m_s or check that the contour is reachable")
    phi = min(best, key=duration)
    v, plan = best[phi]
    prof = plan.profile
    # the planners here are given trapezoids (one, or one between each pair of stops)
    assert isinstance(prof, (Trapezoid, KnotProfile)) and prof.a_lim_m_s2 is not None
    return FastestResult(
        v_m_s=v,
        a_m_s2=prof.a_lim_m_s2,
        duration_s=prof.duration_s,
        stream_duration_s=(len(plan.qs) - 1) * cell.ts_s,
        plan=plan,
        limit_ratio=worst_limit_ratio(cell, plan.qs),
        plans=len(trials),
        feasible_plans=sum(t.feasible for t in trials),
        rel_tol=rel_tol,
        trials=trials,
        out_of_plans=out_of_plans,
    )
