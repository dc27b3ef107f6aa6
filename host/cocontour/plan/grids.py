"""The paper's tree search on several k grids in turn, when no --grid is given.

A grid's lattice of velocities decides whether the search can bring both
robots to rest at the end: on the corpus, the ellipse's trapezoid plans at
grids 9, 13 and 21 with no fold-back and runs out of any budget at 11; the
spiral's adaptive profile plans at 21 and not at 9, 11 or 13; the square's
at 15, 17 and 19, not at 11, 13 or 21 (README, choice 8). No grid is best
for all, and a search that will plan mostly does so at once, so the grids
take turns: GRIDS[0], the paper's 11, first alone for FIRST_SLICE
expansions (every plan of the paper's own case and most of the corpus end
there, identical to plan_paper at grid 11), then every grid of GRIDS in
turn for SLICE expansions each, until one plans. All of them together
spend at most the budget. The searches are plan_paper's (paper_search
yields after each expansion), so each grid's plan is exactly its own.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator
from dataclasses import replace

from ..core.cell import Cell
from ..core.contour import Contour
from ..core.errors import InfeasibleError
from .paper import Plan, PlannerOptions, paper_search

GRIDS = (11, 21, 15, 13, 17, 9, 19)
FIRST_SLICE = 1_000
SLICE = 250


def plan_grids(cell: Cell, contour: Contour, profile, opts: PlannerOptions,
               grids: tuple[int, ...] = GRIDS,
               progress: Callable[[str], None] | None = None) -> Plan:
    """The first plan any grid's search finds, the grids taking turns; opts.budget is the
    expansions of all of them together. opts.grid is ignored (opts.mono: plan_paper alone,
    its grid is the single point k = 0)."""
    t0 = time.perf_counter()
    searches: dict[int, Generator[int, None, Plan]] = {}
    spent: dict[int, int] = {}
    failed: dict[int, str] = {}
    total = 0

    def run(grid: int, slice_: int) -> Plan | None:
        """Let the search on this grid expand up to slice_ more nodes; its plan if it finished."""
        nonlocal total
        search = searches.get(grid)
        if search is None:
            search = searches[grid] = paper_search(cell, contour, profile,
                                                   replace(opts, grid=grid, budget=opts.budget, progress=None))
            spent[grid] = 0
        start = spent[grid]
        try:
            while spent[grid] - start < slice_ and total < opts.budget:
                n = next(search)                       # the expansions of this grid's search so far
                total += n - spent[grid]
                spent[grid] = n
        except StopIteration as done:
            plan: Plan = done.value
            total += int(plan.stats["nodes_expanded"]) - spent[grid]
            spent[grid] = int(plan.stats["nodes_expanded"])
            plan.stats.update(grids_tried={str(g): n for g, n in spent.items()},
                              expansions_all_grids=total, wall_s=time.perf_counter() - t0)
            return plan
        except InfeasibleError as err:
            if grid == grids[0] and not spent[grid]:
                raise                                  # refused before any search: no grid does better
            failed[grid] = str(err)
            del searches[grid]
        return None

    plan = run(grids[0], FIRST_SLICE)      # a check that refuses the contour raises here, at once
    last_report = time.perf_counter()
    while plan is None and total < opts.budget:
        live = [g for g in grids if g not in failed]
        if not live:
            break
        for grid in live:
            plan = run(grid, SLICE)
            if plan is not None or total >= opts.budget:
                break
        if progress is not None and time.perf_counter() - last_report >= 1.0:
            last_report = time.perf_counter()
            progress(f"{total} expansions on grids " + ", ".join(
                f"{g} ({'no plan' if g in failed else spent.get(g, 0)})" for g in grids))
    if plan is not None:
        return plan
    wall = time.perf_counter() - t0
    tried = ", ".join(f"{g}: {'its tree exhausted' if g in failed else f'{spent.get(g, 0)} expansions'}"
                      for g in grids)
    if len(failed) == len(grids):
        raise InfeasibleError(f"{failed[grids[0]]} (and no grid of {', '.join(map(str, grids))} plans it)")
    raise InfeasibleError(
        f"the search budget of {opts.budget} node expansions ran out on the grids in turn ({tried}) after "
        f"{wall:.1f} s, {total / max(wall, 1e-9):,.0f} expansions/s; raise --budget, lower --speed/--accel, "
        "or plan with --profile adaptive (slows down where the contour is tight) or --method balanced")
