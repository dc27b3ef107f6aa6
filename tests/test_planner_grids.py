"""plan/grids.py: the paper's search on several grids in turn (the CLI's default).

Each grid's search must stay exactly its own: the plan found is bit for bit
plan_paper's on that grid alone. The grids together spend at most the
budget; a refusal before any search comes out as plan_paper's; a grid whose
tree is exhausted leaves the others to go on.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from cocontour.core.errors import InfeasibleError
from cocontour.core.profile import Trapezoid
from cocontour.files.contour_file import ContourOptions, load_contour
from cocontour.plan import grids
from cocontour.plan.paper import PlannerOptions, plan_paper

CORPUS = Path(__file__).resolve().parent / "data" / "contours"


def test_the_papers_case_ends_in_the_first_slice_as_plan_paper_at_11(cell, s_curve, paper_profile):
    plan = grids.plan_grids(cell, s_curve, paper_profile, PlannerOptions())
    alone = plan_paper(cell, s_curve, paper_profile, PlannerOptions(grid=11))
    assert plan.stats["grid"] == 11 and plan.stats["grids_tried"] == {"11": alone.stats["nodes_expanded"]}
    assert np.array_equal(plan.qs, alone.qs) and np.array_equal(plan.ks, alone.ks)


def test_a_contour_grid_11_cannot_finish_plans_on_another_grid_exactly_as_that_grid_alone(cell):
    # the corpus ellipse with the trapezoid: grid 11 runs out of any budget in its last segments
    contour = load_contour(str(CORPUS / "ellipse.csv"), ContourOptions())
    profile = Trapezoid(contour.length, 0.02, 0.02)
    plan = grids.plan_grids(cell, contour, profile, PlannerOptions())
    g = plan.stats["grid"]
    assert g != 11 and plan.stats["grids_tried"]["11"] >= grids.FIRST_SLICE
    assert plan.stats["expansions_all_grids"] == sum(plan.stats["grids_tried"].values())
    alone = plan_paper(cell, contour, profile, PlannerOptions(grid=g))
    assert np.array_equal(plan.qs, alone.qs) and plan.stats["nodes_expanded"] == alone.stats["nodes_expanded"]
    with pytest.raises(InfeasibleError, match="budget of 3000 node expansions ran out at segment"):
        plan_paper(cell, contour, profile, PlannerOptions(grid=11, budget=3000))


def test_the_grids_together_spend_at_most_the_budget(cell, s_curve, paper_profile):
    # the paper's case on grids 5 and 7: 5 grinds, 7 alone needs 1,141 expansions, more than its turns get
    with pytest.raises(InfeasibleError) as info:
        grids.plan_grids(cell, s_curve, paper_profile, PlannerOptions(budget=2600), grids=(5, 7))
    msg = str(info.value)
    assert "budget of 2600 node expansions ran out on the grids in turn" in msg and "expansions/s" in msg
    spent = {int(g): int(n) for g, n in re.findall(r"(\d+): (\d+) expansions", msg)}
    assert spent[5] >= grids.FIRST_SLICE and set(spent) == {5, 7} and sum(spent.values()) == 2600, msg
    assert grids.plan_grids(cell, s_curve, paper_profile, PlannerOptions(budget=2600), grids=(7,)).stats["grid"] == 7


def test_a_refusal_before_the_search_is_plan_papers(cell, s_curve):
    # robot B cannot follow the contour alone within a segment at this speed (the segment check)
    profile = Trapezoid(s_curve.length, 0.2, 2.0)
    with pytest.raises(InfeasibleError) as alone:
        plan_paper(cell, s_curve, profile, PlannerOptions())
    with pytest.raises(InfeasibleError) as turns:
        grids.plan_grids(cell, s_curve, profile, PlannerOptions())
    assert str(turns.value) == str(alone.value)


def test_a_grid_whose_tree_is_exhausted_leaves_the_others(cell, s_curve, paper_profile):
    # grid 3 cannot plan the paper's case: its tree is exhausted after a few dozen expansions
    with pytest.raises(InfeasibleError, match="no plan within the joint limits"):
        plan_paper(cell, s_curve, paper_profile, PlannerOptions(grid=3))
    plan = grids.plan_grids(cell, s_curve, paper_profile, PlannerOptions(), grids=(3, 11))
    assert plan.stats["grid"] == 11
    with pytest.raises(InfeasibleError, match=r"no plan within the joint limits.*\(and no grid of 3 plans it\)"):
        grids.plan_grids(cell, s_curve, paper_profile, PlannerOptions(), grids=(3,))
