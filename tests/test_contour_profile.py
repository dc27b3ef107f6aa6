"""Contours and the trapezoidal speed profile against closed-form geometry."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cocontour.core import contour
from cocontour.files.contour_file import ContourOptions, read_csv
from cocontour.core.errors import InputError
from cocontour.core.profile import Trapezoid


def test_s_curve_shape():
    r = 0.01
    c = contour.s_curve(r)
    assert c.length == pytest.approx(2 * math.pi * r)
    pts = c.points([0, math.pi * r / 2, math.pi * r, 1.5 * math.pi * r, 2 * math.pi * r])
    np.testing.assert_allclose(pts, [[0, 0], [r, r], [2 * r, 0], [3 * r, -r], [4 * r, 0]], atol=1e-15)


def test_points_move_at_unit_speed_along_s():
    c = contour.s_curve(0.01)
    s = np.linspace(0, c.length, 20001)
    steps = np.linalg.norm(np.diff(c.points(s), axis=0), axis=1)
    np.testing.assert_allclose(steps, s[1] - s[0], rtol=1e-6)


@settings(max_examples=200, deadline=None)
@given(s=st.floats(0, 1), offset=st.floats(-0.004, 0.004))
def test_distance_is_the_normal_offset(s, offset):
    # a point pushed off the S-curve along its normal is |offset| away
    c = contour.s_curve(0.01)
    s *= c.length
    h = 1e-7
    p0, p1 = c.points([max(s - h, 0), min(s + h, c.length)])
    t = (p1 - p0) / np.linalg.norm(p1 - p0)
    n = np.array([-t[1], t[0]])
    p = c.points([s])[0] + offset * n
    d = c.distance([p])[0]
    assert d <= abs(offset) + 1e-12
    # far from the ends the nearest point is the foot of the normal
    if 0.1 * c.length < s < 0.9 * c.length and abs(s - c.length / 2) > 0.1 * c.length:
        assert d == pytest.approx(abs(offset), abs=1e-9)


def test_distance_to_polyline_brute_force():
    pts = np.array([[0, 0], [0.01, 0.0], [0.01, 0.02], [0.03, 0.02]])
    c = contour.polyline(pts)
    rng = np.random.default_rng(1)
    q = rng.uniform(-0.01, 0.04, size=(200, 2))
    dense = c.points(np.linspace(0, c.length, 200001))
    brute = np.min(np.linalg.norm(q[:, None, :] - dense[None, :, :], axis=2), axis=1)
    np.testing.assert_allclose(c.distance(q), brute, atol=2e-7)


def test_csv_contour(tmp_path):
    f = tmp_path / "c.csv"
    f.write_text("x,y\n0.1,0.2\n0.11,0.2\n0.11,0.21\n")
    c = read_csv(f, ContourOptions(corner_tol_m=1e-4))
    np.testing.assert_allclose(c.points([0.0])[0], [0, 0])  # shifted to start at 0
    np.testing.assert_allclose(c.points([c.length])[0], [0.01, 0.01], atol=1e-15)
    # the right-angle corner is rounded by an arc passing 0.1 mm from the vertex:
    # rho (sqrt 2 - 1) = tol, and the path is shorter by (2 - pi / 2) rho
    rho = 1e-4 / (math.sqrt(2) - 1)
    assert c.distance([[0.01, 0.0]])[0] == pytest.approx(1e-4, rel=1e-9)
    assert c.length == pytest.approx(0.02 - (2 - math.pi / 2) * rho, rel=1e-12)


def test_a_turn_too_small_for_the_tolerance_formula_is_still_rounded(tmp_path):
    """1 / cos(theta / 2) - 1 rounds to 0 below about 2e-8 rad: the fillet is then as large as fits
    (it was a ZeroDivisionError, found by test_planner's random polylines)."""
    c = contour.polyline(np.array([(1e-13, -0.01953125), (0.0, -0.015625), (0.0, 0.0)]))
    assert [type(p).__name__ for p in c.pieces] == ["Line", "Arc", "Line"]
    assert c.length == pytest.approx(0.01953125, rel=1e-12)
    f = tmp_path / "kink.csv"
    f.write_text("x,y\n0,0\n0.01,0\n0.02,1e-10\n")  # turns by 1e-8 rad: a kink, blended
    c = read_csv(f)
    assert c.length == pytest.approx(0.02, rel=1e-12) and c.distance([[0.01, 0.0]])[0] < 1e-10


def test_rounded_polyline_is_tangent_continuous():
    rng = np.random.default_rng(3)
    pts = np.cumsum(rng.uniform(-0.01, 0.01, size=(8, 2)), axis=0)
    c = contour.polyline(pts)
    s = np.linspace(0, c.length, 200001)
    p = c.points(s)
    t = np.diff(p, axis=0) / (s[1] - s[0])
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, rtol=1e-3)  # chords of tight arcs
    turn = np.abs(np.arctan2(t[1:, 1] * t[:-1, 0] - t[1:, 0] * t[:-1, 1], np.sum(t[1:] * t[:-1], axis=1)))
    assert turn.max() < 0.05  # no kink: each step turns by at most ds / rho


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty"),
        ("x,z\n0,0\n1,1\n", "header"),
        ("x,y\n0,0\n", "at least 2"),
        ("x,y\n0,0\nnan,1\n", "line 3.*finite"),
        ("x,y\n0,0\n1,abc\n", "line 3.*not a number"),
        ("x,y\n0,0\n0,0\n", "line 3.*repeats"),
        ("x,y\n0,0\n1,2,3\n", "line 3.*2 columns"),
    ],
)
def test_csv_contour_errors(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputError, match=match):
        read_csv(f)


@settings(max_examples=300, deadline=None)
@given(
    length=st.floats(1e-4, 1.0),
    v=st.floats(1e-3, 1.0),
    a=st.floats(1e-3, 10.0),
)
def test_trapezoid_properties(length, v, a):
    p = Trapezoid(length, v, a)
    t = np.linspace(0, p.duration_s, 2001)
    s = p.s(t)
    assert s[0] == 0 and s[-1] == pytest.approx(length)
    assert np.all(np.diff(s) >= -1e-15)
    dt = t[1] - t[0]
    speed = np.diff(s) / dt
    assert speed.max() <= min(v, math.sqrt(a * length)) * (1 + 1e-9)
    accel = np.diff(s, 2) / dt**2
    assert np.abs(accel).max() <= a * (1 + 1e-6) + 1e-9
    # the profile's own speed is the derivative of s
    np.testing.assert_allclose(speed, p.v(t[:-1] + dt / 2), rtol=1e-6, atol=1e-6 * v + 2 * a * dt)
    if abs(length - v * v / a) > 1e-9 * length:  # away from the exact boundary
        assert p.triangular == (length < v * v / a)


def test_trapezoid_reaches_cruise_on_the_paper_case():
    c = contour.s_curve(0.01)
    p = Trapezoid(c.length, 0.02, 0.02)
    assert not p.triangular
    assert p.duration_s == pytest.approx(1.0 + c.length / 0.02)  # v/a + L/v


# --------------------------------------------------------------------------- smooth curves, derivatives, speed

def _random_spline(seed: int, k: int = 5, n: int = 12):
    """A smooth random planar B-spline (scipy's form) of about 3 cm, with uneven knots."""
    rng = np.random.default_rng(seed)
    inner = np.sort(rng.uniform(0, 1, n - k - 1))
    t = np.concatenate([[0.0] * (k + 1), inner, [1.0] * (k + 1)])
    th = np.linspace(0, 1.6 * np.pi, n) + rng.uniform(-0.1, 0.1, n)
    r = 0.01 * (1 + rng.uniform(-0.25, 0.25, n))
    c = np.c_[r * np.cos(th) * 1.5, r * np.sin(th)]
    return t, c, k


@pytest.mark.parametrize("seed, k", [(0, 5), (1, 3), (2, 5), (3, 2)])
def test_curve_is_the_b_spline_by_arc_length(seed, k):
    from scipy.integrate import quad
    from scipy.interpolate import BSpline

    t, c, k = _random_spline(seed, k)
    ref = BSpline(t, c, k)
    cv = contour.Curve(tuple(t), tuple(map(tuple, c)), k)
    u = np.linspace(0, 1, 2001)
    np.testing.assert_allclose(cv.at_param(u), ref(u), atol=1e-15)  # the power-basis spans are the spline
    speed = ref.derivative()
    breaks = np.unique(t)
    length = sum(quad(lambda x: np.linalg.norm(speed(x)), a, b, epsabs=1e-17, epsrel=1e-13, limit=200)[0]
                 for a, b in zip(breaks[:-1], breaks[1:]))
    assert cv.length == pytest.approx(length, rel=1e-12, abs=1e-15)
    # s -> u: the arc length up to u(s) is s
    s = np.linspace(0, cv.length, 7)[1:-1]
    us = cv.param(s)
    for si, ui in zip(s, us):
        i = np.searchsorted(breaks, ui) - 1
        got = sum(quad(lambda x: np.linalg.norm(speed(x)), a, b, epsabs=1e-17, epsrel=1e-13)[0]
                  for a, b in zip(breaks[:i], breaks[1 : i + 1]))
        got += quad(lambda x: np.linalg.norm(speed(x)), breaks[i], ui, epsabs=1e-17, epsrel=1e-13)[0]
        assert got == pytest.approx(si, abs=1e-12)
    np.testing.assert_allclose(cv.point(s), ref(us), atol=1e-15)


def test_curve_derivatives_by_finite_differences():
    t, c, k = _random_spline(4)
    cv = contour.Curve(tuple(t), tuple(map(tuple, c)), k)
    s = np.linspace(0, cv.length, 200001)
    p, d1, d2 = cv.derivatives(s)
    np.testing.assert_allclose(cv.point(s), p, atol=0)
    np.testing.assert_allclose(np.linalg.norm(d1, axis=1), 1.0, atol=1e-12)  # unit speed: arc length
    np.testing.assert_allclose(np.sum(d1 * d2, axis=1), 0.0, atol=1e-9 * np.abs(d2).max())  # normal
    h = s[1] - s[0]
    fd1 = (p[2:] - p[:-2]) / (2 * h)
    fd2 = (p[2:] - 2 * p[1:-1] + p[:-2]) / h**2
    np.testing.assert_allclose(fd1, d1[1:-1], atol=1e-7)
    np.testing.assert_allclose(fd2, d2[1:-1], atol=1e-4 * np.abs(d2).max())


def test_curve_distance_is_exact():
    t, c, k = _random_spline(5)
    cv = contour.Curve(tuple(t), tuple(map(tuple, c)), k)
    cc = contour.Contour((cv,), {})
    rng = np.random.default_rng(0)
    s = rng.uniform(0.05, 0.95, 400) * cv.length
    p, d1, _ = cv.derivatives(s)
    n = np.stack([-d1[:, 1], d1[:, 0]], axis=1)
    off = rng.uniform(-2e-4, 2e-4, len(s))
    q = p + off[:, None] * n
    d = cc.distance(q)
    assert np.all(d <= np.abs(off) + 1e-12)  # never more than the offset along the normal
    # and against brute force on a dense sampling (h = L / 400000: the sampled distance is
    # at most h^2 / (8 d) + ... above the true one)
    dense = cv.point(np.linspace(0, cv.length, 400001))
    brute = np.array([np.min(np.linalg.norm(dense - x, axis=1)) for x in q[:60]])
    assert np.all(d[:60] <= brute + 1e-15)
    np.testing.assert_allclose(d[:60], brute, atol=2e-9)
    # far points (near centres of curvature, beyond the ends) too
    far = rng.uniform(-0.02, 0.06, (60, 2))
    brute = np.array([np.min(np.linalg.norm(dense - x, axis=1)) for x in far])
    np.testing.assert_allclose(cc.distance(far), brute, atol=2e-9)


def _old_contour_derivatives(c, s, side):
    """topp's own derivatives before Contour.derivatives (lines and arcs only)."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, c.length)
    bounds = np.cumsum([0.0] + [p.length for p in c.pieces])
    idx = np.clip(np.searchsorted(bounds, s, side="right" if side == "right" else "left") - 1, 0, len(c.pieces) - 1)
    pts, d1, d2 = np.empty((len(s), 2)), np.empty((len(s), 2)), np.empty((len(s), 2))
    for i, piece in enumerate(c.pieces):
        m = idx == i
        sl = np.clip(s[m] - bounds[i], 0.0, piece.length)
        if isinstance(piece, contour.Line):
            u = (np.asarray(piece.p1) - np.asarray(piece.p0)) / piece.length
            pts[m], d1[m], d2[m] = np.asarray(piece.p0) + sl[:, None] * u, u, 0.0
        else:
            sg = math.copysign(1.0, piece.sweep)
            th = piece.theta0 + sg * sl / piece.radius
            cs, sn = np.cos(th), np.sin(th)
            pts[m] = np.asarray(piece.center) + piece.radius * np.stack([cs, sn], axis=1)
            d1[m] = sg * np.stack([-sn, cs], axis=1)
            d2[m] = -np.stack([cs, sn], axis=1) / piece.radius
    return pts, d1, d2


@pytest.mark.parametrize("which", ["s-curve", "circle", "line", "polyline"])
def test_derivatives_on_lines_and_arcs_are_topps_former_ones(which):
    rng = np.random.default_rng(7)
    c = {"s-curve": lambda: contour.s_curve(0.01), "circle": lambda: contour.circle(0.01),
         "line": lambda: contour.line(0.04),
         "polyline": lambda: contour.polyline(np.cumsum(rng.uniform(-0.01, 0.01, (30, 2)), axis=0))}[which]()
    s = np.concatenate([rng.uniform(-1e-3, c.length + 1e-3, 3000), c.bounds])
    for side in ("left", "right"):
        for a, b in zip(_old_contour_derivatives(c, s, side), c.derivatives(s, side)):
            np.testing.assert_array_equal(a, b)


def test_piece_derivatives_agree_with_the_contour():
    t, cc, k = _random_spline(6)
    pieces = (contour.Line((0.0, 0.0), (0.01, 0.0)), contour.Arc((0.01, 0.005), 0.005, -math.pi / 2, 2.0),
              contour.Curve(tuple(t), tuple(map(tuple, cc)), k))
    c = contour.Contour(pieces, {})
    for i, p in enumerate(pieces):
        s = np.linspace(0, p.length, 101)
        for a, b in zip(p.derivatives(s), c.derivatives(s + c.bounds[i])):
            np.testing.assert_allclose(a[1:-1], b[1:-1], atol=1e-15)


def test_vectorised_distance_is_the_least_piece_distance():
    """Contour.distance (prefiltered, vectorised) against the minimum over every piece's own distance."""
    th = np.linspace(0, 2 * np.pi, 1201)[:-1]
    pts = np.c_[0.01 * np.cos(th) * (1 + 0.3 * np.sin(3 * th)), 0.01 * np.sin(th) * (1 + 0.3 * np.sin(3 * th))]
    c = contour.polyline(pts)
    assert len(c.pieces) > 2000
    rng = np.random.default_rng(2)
    near = c.points(rng.uniform(0, c.length, 3000)) + rng.normal(0, 2e-5, (3000, 2))
    q = np.vstack([near, rng.uniform(-0.03, 0.03, (500, 2)), [[np.nan, 0.0]]])
    want = np.full(len(q), np.inf)
    for p in c.pieces:
        want = np.minimum(want, p.distance(q))
    got = c.distance(q)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(q[:, 0]))
    np.testing.assert_allclose(got[:-1], want[:-1], atol=1e-18, rtol=1e-12)


def test_many_pieces_are_evaluated_fast():
    """10^5 positions and 10^4 distances on a 2,400-piece contour: well under a second each
    (a loop over pieces took about 5 s for the distances)."""
    import time

    th = np.linspace(0, 2 * np.pi, 1201)[:-1]
    c = contour.polyline(np.c_[0.01 * np.cos(th), 0.012 * np.sin(th)])
    s = np.linspace(0, c.length, 100_000)
    c.points(s[:10])
    t0 = time.perf_counter()
    p = c.points(s)
    t_points = time.perf_counter() - t0
    q = p[::10] + 1e-6
    c.distance(q[:10])
    t0 = time.perf_counter()
    c.distance(q)
    t_dist = time.perf_counter() - t0
    assert t_points < 1.0 and t_dist < 2.0, (t_points, t_dist)


def test_pieces_spec_round_trip():
    import json

    t, cc, k = _random_spline(8)
    pieces = (contour.Line((0.0, 0.0), (0.01, 0.0)), contour.Arc((0.01, 0.005), 0.005, -math.pi / 2, 2.0),
              contour.Curve(tuple(t), tuple(map(tuple, cc)), k, 0.1, 0.9))
    spec = {"kind": "pieces", "pieces": [p.to_dict() for p in pieces], "stops_m": [0.01]}
    c = contour.Contour(pieces, spec, (0.01,))
    back = contour.from_spec(json.loads(json.dumps(spec)))
    assert back.pieces == c.pieces and back.stops == (0.01,)
    s = np.linspace(0, c.length, 5001)
    np.testing.assert_array_equal(back.points(s), c.points(s))
    for bad in ({"kind": "pieces", "pieces": []}, {"kind": "pieces", "pieces": [{"kind": "arc", "radius": 1}]},
                {"kind": "pieces", "pieces": [pieces[0].to_dict()], "stops_m": [0.02]},
                {"kind": "pieces", "pieces": [{**pieces[2].to_dict(), "knots": [0, 1]}]}):
        with pytest.raises(InputError):
            contour.from_spec(bad)


@pytest.mark.parametrize("seed", [9, 10])
def test_arc_length_inverse_is_within_a_picometre(seed):
    """s -> tau by the table's Hermite interpolant: the quadrature's arc length at tau is s to 1e-12 m."""
    t, c, k = _random_spline(seed)
    cv = contour.Curve(tuple(t), tuple(map(tuple, c)), k)
    tab = cv.table
    s = np.linspace(0, cv.length, 50001)
    m = np.clip(np.searchsorted(tab.s0, s, side="right") - 1, 0, len(tab.ln) - 1)
    tau = tab.invert(m, s - tab.s0[m])
    back = tab.s0[m] + tab.arc(tab.si[m], tab.t0[m], tau)
    assert np.max(np.abs(back - s)) < 1e-12
