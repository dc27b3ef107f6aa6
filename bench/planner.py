"""Planner benchmark: the paper's case, a search that folds back, growth with contour length, the corpus.

The paper's case: the S-curve of radius 1 cm at v = 0.02 m/s, a = 0.02 m/s^2
on the paper's cell, planned repeatedly in this process; the median wall
time (all of plan_paper: contour samples, search, path) is reported for the
cooperative search at grid 11 (the CLI's default) and 21, and for the mono
baseline, with nodes expanded, fold-backs and node expansions per second.
The grid-21 time is the figure the search is held to (at most 20 ms).

Folding back: the same S-curve at 0.03 m/s cannot be followed through its
inflection; the cooperative search (grid 11) folds back over it until its
budget of 2000 node expansions is gone. Reported: the expansions per second
of that search, which is how long an exhausted budget takes (20,000 by
default).

Growth: the S-curve chained n times (n x its length 2 pi r, same radius,
speed and acceleration). A straight chain would leave the robots' reach
(each S moves 4 r along x), so every second S is the return leg: the other
halves of the same two semicircles, back to the start with the same
heading. The chain is a figure-8 traced n / 2 times, tangent-continuous,
with the S-curve's curvature everywhere. The cooperative search gets a
budget of 20 node expansions per segment (at most 10,000), so a
length it cannot plan costs a bounded time; such a length is reported with
where the search gave up. The exponent p of wall time ~ length^p is fitted
(least squares in log-log) over the lengths that were planned; the time per
node expansion is given beside it.

The corpus: every file of tests/data/contours with every method (bench/corpus.py).
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from cocontour.files.cell_file import load_cell
from cocontour.core.contour import Arc, Contour, s_curve
from cocontour.core.errors import InfeasibleError, UnreachableError
from cocontour.core.kinematics import fk_a
from cocontour.plan.paper import PlannerOptions, plan_paper, segment_count
from cocontour.core.profile import Trapezoid

from . import corpus
from .report import Section

RADIUS_M = 0.01
SPEED_M_S = 0.02
ACCEL_M_S2 = 0.02
GROWTH_FACTORS = (1, 2, 3, 4, 5, 10, 20, 50, 100)
GROWTH_FACTORS_QUICK = (1, 2)
GROWTH_BUDGET_PER_SEGMENT = 20
GROWTH_BUDGET_MAX = 10_000
FOLD_SPEED_M_S = 0.03
FOLD_BUDGET, FOLD_BUDGET_QUICK = 2000, 300


def s_chain(radius_m: float, n: int) -> Contour:
    """The S-curve and its return leg, alternating, n S-lengths in all (n x 2 pi r)."""
    r = float(radius_m)
    forward = (Arc((r, 0.0), r, math.pi, -math.pi), Arc((3 * r, 0.0), r, math.pi, math.pi))
    back = (Arc((3 * r, 0.0), r, 0.0, math.pi), Arc((r, 0.0), r, 0.0, -math.pi))
    pieces: list[Arc] = []
    for i in range(n):
        pieces += forward if i % 2 == 0 else back
    return Contour(tuple(pieces), {"kind": "s-chain", "radius_m": r, "repeats": n})


def fit_exponent(lengths, times) -> float | None:
    """p of times ~ lengths^p (least squares in log-log); None with fewer than 2 lengths."""
    x, y = np.log(np.asarray(lengths, float)), np.log(np.asarray(times, float))
    if len(set(np.round(x, 12))) < 2:
        return None
    return float(np.polyfit(x, y, 1)[0])


def _time_plan(cell, contour, profile, opts):
    t = time.perf_counter()
    plan = plan_paper(cell, contour, profile, opts)
    return time.perf_counter() - t, plan


def run(quick: bool = False) -> Section:
    sec = Section("planner", "python -m bench planner" + (" --quick" if quick else ""))
    t_start = time.perf_counter()
    cell = load_cell(None)
    contour = s_curve(RADIUS_M)
    profile = Trapezoid(contour.length, SPEED_M_S, ACCEL_M_S2)
    repeats = 3 if quick else 9
    case = {}
    for label, opts in (("cooperative, grid 11", PlannerOptions(grid=11)),
                        ("cooperative, grid 21", PlannerOptions(grid=21)),
                        ("mono", PlannerOptions(mono=True))):
        _time_plan(cell, contour, profile, opts)  # warm-up (imports, caches)
        walls, plan = [], None
        for _ in range(repeats):
            w, plan = _time_plan(cell, contour, profile, opts)
            walls.append(w)
        st = plan.stats
        case[label] = {
            "wall_s": walls, "median_s": statistics.median(walls), "min_s": min(walls),
            "nodes_expanded": st["nodes_expanded"], "fold_backs": st["fold_backs"],
            "segments": st["segments"], "samples": len(plan.qs),
        }
        med = statistics.median(walls)
        case[label]["expansions_per_s"] = st["nodes_expanded"] / med
        sec.add(f"paper case, {label}: planning time in process (median of {repeats})", med * 1e3, "ms")
        sec.add(f"paper case, {label}: nodes expanded / fold-backs",
                f"{st['nodes_expanded']} / {st['fold_backs']} ({st['segments']} segments)")
        sec.add(f"paper case, {label}: node expansions per second", st["nodes_expanded"] / med, "/s", fmt="{:.0f}")
    sec.details["paper_case"] = {
        "contour": contour.spec, "speed_m_s": SPEED_M_S, "accel_m_s2": ACCEL_M_S2,
        "duration_s": profile.duration_s, "repeats": repeats, "results": case,
    }

    fast = Trapezoid(contour.length, FOLD_SPEED_M_S, ACCEL_M_S2)
    budget = FOLD_BUDGET_QUICK if quick else FOLD_BUDGET
    t = time.perf_counter()
    try:
        plan_paper(cell, contour, fast, PlannerOptions(grid=11, budget=budget))
        outcome = "planned (the budget did not run out)"
    except InfeasibleError as err:
        outcome = _short(str(err))
    wall = time.perf_counter() - t
    sec.add(f"folding back (S-curve at {FOLD_SPEED_M_S} m/s, grid 11, budget {budget}): node expansions per second",
            budget / wall, "/s", fmt="{:.0f}")
    sec.add(f"folding back: time for the default budget of {PlannerOptions().budget} at that rate",
            PlannerOptions().budget * wall / budget, "s", fmt="{:.3g}")
    sec.details["folding_back"] = {"speed_m_s": FOLD_SPEED_M_S, "grid": 11, "budget": budget, "wall_s": wall,
                                   "expansions_per_s": budget / wall, "outcome": outcome}

    factors = GROWTH_FACTORS_QUICK if quick else GROWTH_FACTORS
    growth: dict[str, list[dict]] = {}
    for label, mono in (("mono", True), ("cooperative, grid 11", False)):
        rows = []
        for n in factors:
            c = s_chain(RADIUS_M, n)
            prof = Trapezoid(c.length, SPEED_M_S, ACCEL_M_S2)
            segs = segment_count(cell, prof)
            row = {"factor": n, "length_m": c.length, "segments": segs}
            budget = PlannerOptions().budget if mono else min(GROWTH_BUDGET_MAX, GROWTH_BUDGET_PER_SEGMENT * segs)
            opts = PlannerOptions(grid=11, mono=mono, budget=budget)
            t = time.perf_counter()
            try:
                plan = plan_paper(cell, c, prof, opts)
            except (InfeasibleError, UnreachableError) as err:
                row.update(status="failed", wall_s=time.perf_counter() - t, budget=budget, error=str(err))
            else:
                st = plan.stats
                row.update(status="ok", wall_s=time.perf_counter() - t, budget=budget,
                           nodes_expanded=st["nodes_expanded"], fold_backs=st["fold_backs"],
                           tool_a_drift_m=_drift(cell, plan.qs))
            rows.append(row)
            print(f"bench planner: growth {label} {n}x: {row['status']}, {row['wall_s']:.2f} s", flush=True)
        growth[label] = rows
        ok = [r for r in rows if r["status"] == "ok"]
        p = fit_exponent([r["length_m"] for r in ok], [r["wall_s"] for r in ok])
        span = f"{ok[0]['factor']}x..{ok[-1]['factor']}x" if ok else "none"
        sec.add(f"growth, {label}: exponent p of wall ~ length^p (fit over the {len(ok)} lengths planned, {span})",
                p if p is not None else "n/a (fewer than 2 lengths planned)", fmt="{:.3f}")
        if ok:
            per = sum(r["wall_s"] for r in ok) / sum(r["nodes_expanded"] for r in ok)
            sec.add(f"growth, {label}: wall time per node expansion (planned lengths)", per * 1e3, "ms", fmt="{:.3f}")
        for r in rows:
            if r["status"] == "ok":
                v = (f"{r['wall_s']:.3g} s, {r['nodes_expanded']} nodes, {r['fold_backs']} fold-backs, "
                     f"robot A's tool up to {100 * r['tool_a_drift_m']:.3g} cm from its start")
            else:
                v = f"failed after {r['wall_s']:.3g} s ({_short(r['error'])})"
            sec.add(f"growth, {label}, {r['factor']}x ({r['length_m']:.3g} m, {r['segments']} segments)", v)
    sec.details["growth"] = {
        "contour": "s-chain: the S-curve (r = 1 cm) and its return leg alternating, a figure-8",
        "speed_m_s": SPEED_M_S, "accel_m_s2": ACCEL_M_S2,
        "cooperative_budget": f"{GROWTH_BUDGET_PER_SEGMENT} expansions per segment, at most {GROWTH_BUDGET_MAX}",
        "results": growth,
    }
    sec.notes.append("growth contour: the S-curve chained with its return leg (a figure-8), not a scaled radius: "
                     "a 100x radius would be far outside the robots' reach. Mono: robot A's tool stays on the "
                     "figure-8 (within 4 r of its start). Cooperative: eq. (9) balances speeds only and nothing "
                     "holds the pair in place, so both tools wander together (the drift in each row)")
    corpus.add_to(sec, quick)
    sec.wall_s = time.perf_counter() - t_start
    return sec


def _drift(cell, qs) -> float:
    """How far robot A's tool gets from where it starts (m): the pair's wander."""
    x, y = fk_a(cell, qs[:, 0], qs[:, 1])
    return float(np.max(np.hypot(x - x[0], y - y[0])))


def _short(msg: str) -> str:
    """The first clause of a planner error, for the table."""
    head = msg.split(";")[0]
    return head if len(head) <= 110 else head[:107] + "..."
