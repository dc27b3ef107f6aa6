"""Shared fixtures: the paper's cell and case, planned once per session."""

import pytest

from cocontour.core import contour
from cocontour.plan import paper as planner
from cocontour.files.cell_file import load_cell
from cocontour.core.profile import Trapezoid


@pytest.fixture(scope="session")
def cell():
    return load_cell()


@pytest.fixture(scope="session")
def s_curve():
    return contour.s_curve(0.01)


@pytest.fixture(scope="session")
def paper_profile(s_curve):
    return Trapezoid(s_curve.length, 0.02, 0.02)


@pytest.fixture(scope="session")
def coop_plan(cell, s_curve, paper_profile):
    return planner.plan_paper(cell, s_curve, paper_profile, planner.PlannerOptions(grid=11))


@pytest.fixture(scope="session")
def mono_plan(cell, s_curve, paper_profile):
    return planner.plan_paper(cell, s_curve, paper_profile, planner.PlannerOptions(mono=True))
