"""Shared fixtures: the paper's cell and case, planned once per session; report()."""

import contextlib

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


@pytest.fixture
def report(pytestconfig):
    """report(name, **figures): one line of measured figures in pytest's output, whatever it captures."""
    capture = pytestconfig.pluginmanager.get_plugin("capturemanager")

    def write(name: str, **figures) -> None:
        line = f"measured {name}: " + ", ".join(f"{k} = {v}" for k, v in figures.items())
        with capture.global_and_fixture_disabled() if capture is not None else contextlib.nullcontext():
            print(f"\n{line}", flush=True)
    return write
