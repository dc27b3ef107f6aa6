"""The speed check (speed.py) against independent oracles: a linear program for
the zonotope test, robot A's own joint accelerations by finite differences of
inverse kinematics in the mono case (where the decomposition is unique), and
every linear split's joint accelerations as one feasible decomposition."""


import numpy as np
import pytest
from scipy.optimize import linprog

from cocontour.core import contour as contours
from cocontour.files.contour_file import read_csv
from cocontour.plan import speed
from cocontour.files.cell_file import load_cell
from cocontour.core.errors import InfeasibleError, UnreachableError
from cocontour.core.profile import Trapezoid, limited, trapezoids
from cocontour.plan.topp import SplitPath

CELL = load_cell(None)


def lp_demand(gens, r):
    """min t s.t. sum_j c_j g_j = r, |c_j| <= t: variables (c_1..c_G, t)."""
    G = len(gens)
    cost = np.r_[np.zeros(G), 1.0]
    a_eq = np.c_[np.asarray(gens).T, np.zeros(2)]
    a_ub = np.vstack([np.c_[np.eye(G), -np.ones(G)], np.c_[-np.eye(G), -np.ones(G)]])
    res = linprog(cost, A_ub=a_ub, b_ub=np.zeros(2 * G), A_eq=a_eq, b_eq=r, bounds=[(None, None)] * G + [(0, None)])
    assert res.status == 0
    return res.x[-1]


def test_zonotope_demand_equals_a_linear_program():
    rng = np.random.default_rng(7)
    for G in (2, 3, 4):
        gens = rng.normal(size=(200, G, 2))
        r = rng.normal(size=(200, 2)) * rng.uniform(0.01, 5, size=(200, 1))
        d = speed._demand(gens, r)
        for k in range(0, 200, 7):
            assert d[k] == pytest.approx(lp_demand(gens[k], r[k]), rel=1e-7, abs=1e-12)


def fd_joint_accels(lam, contour, s_of_t, t, h=1e-4):
    """Joint accelerations (n, 4) of split lam along s(t), by central differences in time."""
    path = SplitPath(CELL, contour, lam * np.eye(2))
    q = [path.joints(np.clip(s_of_t(t + d), 0, contour.length))[0] for d in (-h, 0.0, h)]
    return (q[2] - 2 * q[1] + q[0]) / h**2


@pytest.mark.parametrize("name", ["s-curve", "circle"])
def test_mono_demand_is_robot_As_own_acceleration_over_its_limits(name):
    # with robot B still, robot A's joint accelerations are the only decomposition
    c = contours.s_curve(0.01) if name == "s-curve" else contours.circle(0.01)
    v, u = 0.03, 0.01
    t = np.linspace(0.2, 1.5, 40)
    s_of_t = lambda tt: 0.001 + v * tt + 0.5 * u * tt**2  # noqa: E731
    d = speed.demand(CELL, c, s_of_t(t), v + u * t, u, mono=True)
    acc = fd_joint_accels(1.0, c, s_of_t, t)
    oracle = np.max(np.abs(acc[:, 0:2]) / np.asarray(CELL.accel_limits)[0:2], axis=1)
    np.testing.assert_allclose(d.accel, oracle, rtol=2e-4)


def test_the_pair_can_do_at_least_what_any_linear_split_does():
    # each split's own joint accelerations are one way to share the motion: the demand is at most theirs
    c = contours.s_curve(0.01)
    v, u = 0.04, -0.02
    t = np.linspace(0.1, 1.0, 30)
    s_of_t = lambda tt: 0.002 + v * tt + 0.5 * u * tt**2  # noqa: E731
    d = speed.demand(CELL, c, s_of_t(t), v + u * t, u)
    for lam in (0.0, 0.3, 0.5, 0.8, 1.0):
        acc = fd_joint_accels(lam, c, s_of_t, t)
        split = np.max(np.abs(acc) / np.asarray(CELL.accel_limits), axis=1)
        assert np.all(d.accel <= split * (1 + 1e-3) + 1e-9)
    # and it scales as v^2 at cruise: the cruise speed is where the demand reaches 1
    s = np.linspace(0.005, 0.05, 20)
    d1 = speed.demand(CELL, c, s, 0.01, 0.0)
    np.testing.assert_allclose(speed.demand(CELL, c, s, 0.02, 0.0).accel, 4 * d1.accel, rtol=1e-9)
    np.testing.assert_allclose(speed.demand(CELL, c, s, d1.cruise_m_s, 0.0).accel, 1.0, rtol=1e-6)


def test_a_line_at_cruise_asks_nothing_of_the_accelerations():
    c = contours.line(0.04)
    s = np.linspace(0, 0.04, 50)
    d = speed.demand(CELL, c, s, 0.02, 0.0)
    # only the arms' velocity-product terms: a fraction of a percent, growing as v^2
    assert np.max(d.accel) < 5e-3
    np.testing.assert_allclose(speed.demand(CELL, c, s, 0.01, 0.0).accel, d.accel / 4, rtol=1e-6)


def test_the_paper_case_passes_and_a_square_at_its_speed_is_refused_naming_the_corner(tmp_path):
    c = contours.s_curve(0.01)
    d = speed.check(CELL, c, Trapezoid(c.length, 0.02, 0.02))
    assert d.worst.max() < 0.2
    sq = tmp_path / "square.csv"
    sq.write_text("x,y\n0,0\n0.02,0\n0.02,0.02\n0,0.02\n0,0\n")
    square = read_csv(sq)
    with pytest.raises(InfeasibleError) as err:
        speed.check(CELL, square, Trapezoid(square.length, 0.02, 0.02))
    msg = str(err.value)
    # the first corner: (20, 0) mm, 20 mm along
    s_mm = float(msg.split("at s = ")[1].split()[0])
    assert abs(s_mm - 20.0) < 0.5 and "largest speed the pair can hold there is" in msg
    assert "--profile adaptive" in msg
    # the speed it suggests passes the check
    suggested = float(msg.split("Try --speed ")[1].split()[0])
    speed.check(CELL, square, Trapezoid(square.length, suggested, 0.02))


def test_out_of_reach_names_the_point():
    with pytest.raises(UnreachableError, match=r"leaves the cell's reach at s = 1\d\d(\.\d+)? mm"):
        speed.reach(CELL, contours.line(1.0))


def test_trapezoids_between_stops_come_to_rest_at_each_stop():
    prof = trapezoids(0.05, [0.01, 0.03], 0.02, 0.02)
    t = np.linspace(0, prof.duration_s, 20001)
    s, v, a = prof.s(t), prof.v(t), prof.a(t)
    assert np.all(np.diff(s) >= -1e-15) and s[-1] == pytest.approx(0.05)
    assert np.max(v) <= 0.02 + 1e-12 and np.max(np.abs(a)) <= 0.02 + 1e-12
    for stop in (0.01, 0.03):  # the speed is zero where s passes the stop
        k = np.argmin(np.abs(s - stop))
        assert v[k] < 1e-3
    # each span is the paper's trapezoid: durations add up
    spans = [Trapezoid(x, 0.02, 0.02).duration_s for x in (0.01, 0.02, 0.02)]
    assert prof.duration_s == pytest.approx(sum(spans), rel=1e-12)
    # without stops it is the trapezoid itself
    assert isinstance(trapezoids(0.05, [], 0.02, 0.02), Trapezoid)


def test_limited_profile_keeps_its_caps_and_rates():
    knots = np.linspace(0, 0.05, 501)
    caps = 0.02 - 0.015 * np.exp(-((knots - 0.025) / 0.003) ** 2)
    caps[250] = 0.0  # a stop
    prof = limited(knots, caps, 0.018, 0.02)
    v = np.sqrt(prof.xs)
    assert np.all(v <= np.minimum(caps, 0.018) + 1e-12) and v[0] == 0 and v[-1] == 0 and v[250] == 0
    assert np.max(np.abs(prof.us)) <= 0.02 * (1 + 1e-12)
    # the profile's own s(t) reaches every knot in order, with the speeds it says
    t = np.linspace(0, prof.duration_s, 40001)
    assert np.all(np.diff(prof.s(t)) >= -1e-15)
    assert np.max(prof.v(t)) <= 0.018 + 1e-12


def test_the_adaptive_profile_is_slower_where_the_contour_is_tight(tmp_path):
    sq = tmp_path / "square.csv"
    sq.write_text("x,y\n0,0\n0.02,0\n0.02,0.02\n0,0.02\n0,0\n")
    square = read_csv(sq)
    prof = speed.adaptive_profile(CELL, square, 0.02, 0.02)
    speed.check(CELL, square, prof)  # what it asks is within what the pair can do
    t = np.linspace(0, prof.duration_s, 20001)
    s, v = prof.s(t), prof.v(t)
    at_corner = np.abs(s - 0.02) < 1e-4
    assert v[at_corner].max() < 0.01 and v.max() == pytest.approx(0.02)
