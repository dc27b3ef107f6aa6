"""cocontour.plan.fastest: the fastest traversal within the joint limits."""

import numpy as np
import pytest

from cocontour.core import contour as C
from cocontour.plan import fastest as F
from cocontour.core.errors import InfeasibleError, InputError, UnreachableError
from cocontour.plan.paper import Plan
from cocontour.core.profile import Trapezoid

# One shape and a 1 % bracket keep the searches here to a few dozen plans.
SMALL = dict(rel_tol=0.01, phis=(0.25,), refine=0)


def time_scaled(profile: Trapezoid, s: float) -> Trapezoid:
    """The same profile shape s times faster: (v, a) -> (s v, s^2 a)."""
    return Trapezoid(profile.length_m, s * profile.v_lim_m_s, s * s * profile.a_lim_m_s2)


def feasible(cell, contour, planner, profile) -> bool:
    try:
        plan = planner(cell, contour, profile)
    except (InfeasibleError, UnreachableError):
        return False
    return F.within_limits(cell, plan.qs)


# --- the independent check, against closed forms ------------------------------------

def test_constant_acceleration_stream_has_that_acceleration(cell):
    ts, a = cell.ts_s, 0.3
    k = np.arange(200)
    qs = np.tile(np.array(cell.start_q_rad), (len(k), 1))
    qs[:, 0] += 0.5 * a * (k * ts) ** 2
    qs = np.vstack([qs, qs[-1:] + (qs[-1:] - qs[-2:-1])])  # one more step at the last speed
    r = F.stream_limit_ratios(cell, qs)
    # inside, every second difference is a Ts^2; the end holds, so the last step
    # stops a joint moving at about a (n - 1) Ts in one sample
    v_end = (qs[-1, 0] - qs[-2, 0]) / ts
    assert r["accel"][0] == pytest.approx(v_end / ts / cell.accel_limits[0], rel=1e-9)
    assert np.all(r["accel"][1:] == 0)
    inner = np.diff(qs[:-1, 0], 2) / ts**2
    np.testing.assert_allclose(inner, a, rtol=1e-6)
    assert r["vel"] is None  # the paper's cell sets no velocity limits


def test_a_stream_at_rest_is_within_limits(cell):
    qs = np.tile(np.array(cell.start_q_rad), (10, 1))
    assert F.worst_limit_ratio(cell, qs) == 0.0
    assert F.within_limits(cell, qs)


def test_the_check_refuses_a_malformed_stream(cell):
    with pytest.raises(InputError):
        F.stream_limit_ratios(cell, np.zeros((5, 3)))


# --- the search against a planner whose limits are known --------------------------------

def fake_planner(v_max, a_max):
    """Feasible exactly when v <= v_max and a <= a_max; the plan holds still."""

    def plan(cell, contour, profile):
        if profile.v_lim_m_s > v_max or profile.a_lim_m_s2 > a_max:
            raise InfeasibleError("beyond the fake limits")
        n = 3
        qs = np.tile(np.array(cell.start_q_rad), (n, 1))
        return Plan(cell, contour, profile, "fake", False, np.arange(n) * cell.ts_s, qs,
                    np.zeros(1), qs[:1], np.zeros((0, 2)), np.zeros(0), {})

    return plan


def test_search_finds_the_known_optimum_of_a_fake_planner(cell, s_curve):
    v_max, a_max = 0.03, 0.05
    L = s_curve.length
    best = F.fastest(cell, s_curve, fake_planner(v_max, a_max), rel_tol=0.002)
    # the true optimum: v = v_max, a = a_max (the duration falls in both)
    optimum = Trapezoid(L, v_max, a_max).duration_s
    assert best.duration_s >= optimum * (1 - 1e-12)
    assert best.duration_s <= optimum * 1.02  # the shape grid is coarse, refined twice
    assert best.v_m_s <= v_max and best.a_m_s2 <= a_max
    assert best.plans == len(best.trials) and best.feasible_plans >= 1


def test_search_reports_no_feasible_plan(cell, s_curve):
    def never(cell, contour, profile):
        raise UnreachableError("out of reach")

    with pytest.raises(InfeasibleError, match="no feasible plan"):
        F.fastest(cell, s_curve, never, **SMALL)


@pytest.mark.parametrize("kw", [dict(v0_m_s=0.0), dict(rel_tol=0.0), dict(phis=(1.5,))])
def test_search_refuses_bad_arguments(cell, s_curve, kw):
    with pytest.raises(InputError):
        F.fastest(cell, s_curve, fake_planner(1, 1), **kw)


# --- the real planners: feasible, and 3 % faster is not ------------------------------------

@pytest.mark.parametrize("planner, shape", [(F.mono_planner(), "s-curve 1 cm"),
                                            (F.cooperative_planner(grid=3), "line 2 cm")],
                         ids=["mono-s-curve", "cooperative-grid3-line"])
def test_fastest_plan_is_feasible_and_three_percent_faster_is_not(cell, s_curve, planner, shape):
    # small cases: the cooperative search on a 2 cm line with a 3 x 3 grid
    contour = s_curve if shape.startswith("s-curve") else C.line(0.02)
    best = F.fastest(cell, contour, planner, **SMALL)
    # feasible: the search's plan, re-planned here, holds every limit by the
    # independent check (second differences of its stream)
    assert best.limit_ratio <= 1 + F.CHECK_RTOL
    again = planner(cell, contour, best.plan.profile)
    assert F.within_limits(cell, again.qs)
    np.testing.assert_allclose(again.qs, best.plan.qs)
    # the same shape 3 % faster (duration / 1.03) is not
    faster = time_scaled(best.plan.profile, 1.03)
    assert faster.duration_s == pytest.approx(best.duration_s / 1.03, rel=1e-9)
    assert not feasible(cell, contour, planner, faster)
    # and the profile it reports is the plan's
    assert best.duration_s == pytest.approx(best.plan.profile.duration_s)
    assert best.phi == pytest.approx(0.25)


def test_search_beats_the_paper_defaults_for_mono(cell, s_curve, paper_profile):
    best = F.fastest(cell, s_curve, F.mono_planner(), **SMALL)
    assert feasible(cell, s_curve, F.mono_planner(), paper_profile)
    assert best.duration_s < paper_profile.duration_s


def test_cooperative_planner_bounds_the_budget(cell, s_curve, paper_profile, coop_plan):
    plan = F.cooperative_planner(grid=11, budget_per_segment=2, min_budget=100)(cell, s_curve, paper_profile)
    assert plan.stats["budget"] == max(100, 2 * plan.stats["segments"])
    np.testing.assert_array_equal(plan.qs, coop_plan.qs)  # the same search, only its budget bounded
    tight = F.cooperative_planner(grid=11, budget_per_segment=0, min_budget=10)
    with pytest.raises(InfeasibleError, match="budget of 10"):
        tight(cell, s_curve, paper_profile)


def test_search_stops_at_max_plans_with_the_best_so_far(cell, s_curve):
    best = F.fastest(cell, s_curve, fake_planner(0.03, 0.05), max_plans=10)
    assert best.out_of_plans and best.plans == 10
    assert best.v_m_s <= 0.03 and best.a_m_s2 <= 0.05
    with pytest.raises(InfeasibleError, match="used its 3 plans"):
        F.fastest(cell, s_curve, fake_planner(1e-9, 1e-9), max_plans=3)
