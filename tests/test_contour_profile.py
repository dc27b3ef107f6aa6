"""Contours and the trapezoidal speed profile against closed-form geometry."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cocontour import contour
from cocontour.errors import InputError
from cocontour.profile import Trapezoid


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
    c = contour.read_contour_csv(f, corner_tol_m=1e-4)
    np.testing.assert_allclose(c.points([0.0])[0], [0, 0])  # shifted to start at 0
    np.testing.assert_allclose(c.points([c.length])[0], [0.01, 0.01], atol=1e-15)
    # the right-angle corner is rounded by an arc passing 0.1 mm from the vertex:
    # rho (sqrt 2 - 1) = tol, and the path is shorter by (2 - pi / 2) rho
    rho = 1e-4 / (math.sqrt(2) - 1)
    assert c.distance([[0.01, 0.0]])[0] == pytest.approx(1e-4, rel=1e-9)
    assert c.length == pytest.approx(0.02 - (2 - math.pi / 2) * rho, rel=1e-12)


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
        contour.read_contour_csv(f)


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
