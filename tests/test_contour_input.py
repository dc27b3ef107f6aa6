"""Contour input (CSV, DXF, SVG) against independent oracles.

The corpus is tests/data/contours (written by its make_corpus.py). Oracles:
the exact distance of `Contour.distance` cross-checked by brute force on a
dense sampling, finite differences for the arc-length parameterisation,
closed-form lengths and radii for exact DXF/SVG geometry, ezdxf's and
svgelements' own evaluation of the splines and Béziers they read.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cocontour.core import contour as geo
from cocontour.cli import main
from cocontour.core.contour import Arc, Line
from cocontour.core.curve import Curve
from cocontour.files.contour_file import DEFAULT_FIT_TOL_M, ContourOptions, describe, load_contour
from cocontour.files.fit import dense_groups, fit_curve
from cocontour.core.errors import InputError

DATA = Path(__file__).resolve().parent / "data" / "contours"
DENSE = ["circle.csv", "ellipse.csv", "lemniscate.csv", "spiral.csv", "noisy_wave.csv"]
GOOD = DENSE + ["star.csv", "square.csv", "rounded_rect.dxf", "mixed.dxf", "bezier.svg"]


@lru_cache(maxsize=None)
def load(name: str, **kw) -> geo.Contour:
    return load_contour(str(DATA / name), ContourOptions(**kw))


def csv_points(name: str) -> np.ndarray:
    pts = np.loadtxt(DATA / name, delimiter=",", skiprows=1, ndmin=2)
    return pts - pts[0]


def kinds(c: geo.Contour) -> dict[str, int]:
    out = {"line": 0, "arc": 0, "curve": 0}
    for p in c.pieces:
        out["line" if isinstance(p, Line) else "arc" if isinstance(p, Arc) else "curve"] += 1
    return out


def dxf_text(entities: list[list], units: int | None = 4) -> str:
    out = ["0", "SECTION", "2", "HEADER", "9", "$ACADVER", "1", "AC1015"]
    if units is not None:
        out += ["9", "$INSUNITS", "70", str(units)]
    out += ["0", "ENDSEC", "0", "SECTION", "2", "ENTITIES"]
    for i, (kind, *groups) in enumerate(entities):
        out += ["0", kind, "5", f"{0x40 + i:X}", "8", "0"] + [str(g) for g in groups]
    return "\n".join(out + ["0", "ENDSEC", "0", "EOF"]) + "\n"


def lw(pts, closed=False) -> list:
    g = ["LWPOLYLINE", 100, "AcDbEntity", 100, "AcDbPolyline", 90, len(pts), 70, 1 if closed else 0]
    for p in pts:
        g += [10, p[0], 20, p[1]] + ([42, p[2]] if len(p) > 2 else [])
    return g


def line(a, b) -> list:
    return ["LINE", 10, a[0], 20, a[1], 30, 0, 11, b[0], 21, b[1], 31, 0]


def brute_distance(c: geo.Contour, pts: np.ndarray, n: int) -> np.ndarray:
    """Distance to the polyline through n samples of the contour (within its sagitta h^2 kappa / 8 of
    the exact one): the nearest sample by brute force, then its two segments."""
    dense = c.points(np.linspace(0, c.length, n))
    out = []
    for p in pts:
        i = int(np.argmin(np.sum((dense - p) ** 2, axis=1)))
        a, b = dense[max(i - 1, 0) : i + 1], dense[i : i + 2]
        seg = [geo.segment_distance(p[None], a[j : j + 1], b[j : j + 1])[0] for j in range(min(len(a), len(b)))]
        out.append(min(seg + [float(np.linalg.norm(dense[i] - p))]))
    return np.array(out)


def tangent_jumps(c: geo.Contour) -> np.ndarray:
    """Angle (rad) between the tangents either side of every interior piece join."""
    b = c.bounds[1:-1]
    _, tl, _ = c.derivatives(b, "left")
    _, tr, _ = c.derivatives(b, "right")
    return np.arctan2(np.abs(tl[:, 0] * tr[:, 1] - tl[:, 1] * tr[:, 0]), np.sum(tl * tr, axis=1))


# --------------------------------------------------------------------------- dense polylines -> curves


@pytest.mark.parametrize("name", DENSE)
def test_dense_files_become_curves_through_every_point(name):
    c = load(name)
    s = c.spec["summary"]
    assert kinds(c) == {"line": 0, "arc": 0, "curve": 1}, describe(c)
    pts = csv_points(name)
    d = c.distance(pts)
    assert d.max() <= DEFAULT_FIT_TOL_M  # every input point within the fit tolerance of the curve
    assert s["max_fit_distance_m"] == pytest.approx(d.max(), abs=1e-12)
    np.testing.assert_allclose(c.points([0.0, c.length]), [[0, 0], pts[-1]], atol=1e-15)  # ends exact
    assert s["closed"] == (name != "spiral.csv" and name != "noisy_wave.csv") == c.closed
    # the distance against brute force on a dense sampling, on 50 of the points
    sub = pts[:: max(1, len(pts) // 50)]
    n = 200_001
    brute = brute_distance(c, sub, n)
    _, _, k = c.derivatives(np.linspace(0, c.length, 20001))
    sagitta = (c.length / (n - 1)) ** 2 * np.linalg.norm(k, axis=1).max() / 8
    np.testing.assert_allclose(c.distance(sub), brute, atol=sagitta + 1e-14)


@pytest.mark.parametrize("name", ["lemniscate.csv", "noisy_wave.csv"])
def test_fitted_curves_are_parameterised_by_arc_length(name):
    c = load(name)
    s = np.linspace(0, c.length, 400_001)
    p, d1, d2 = c.derivatives(s)
    np.testing.assert_allclose(np.linalg.norm(d1, axis=1), 1.0, atol=1e-12)  # |dp/ds| = 1
    h = s[1] - s[0]
    np.testing.assert_allclose((p[2:] - p[:-2]) / (2 * h), d1[1:-1], atol=1e-6)
    fd2 = (p[2:] - 2 * p[1:-1] + p[:-2]) / h**2
    np.testing.assert_allclose(fd2, d2[1:-1], atol=1e-3 * np.abs(d2).max())
    # the curvature is continuous (quintic: C4): no jump between neighbouring samples above its slope
    k = np.linalg.norm(d2, axis=1)
    assert np.abs(np.diff(k)).max() < 1e-3 * k.max()


def test_circle_curvature_is_that_of_the_circle():
    c = load("circle.csv")
    assert c.length == pytest.approx(2 * math.pi * 0.01, rel=1e-5)
    _, _, k = c.derivatives(np.linspace(0, c.length, 5001))
    kappa = np.linalg.norm(k, axis=1)
    assert np.all(np.abs(kappa * 0.01 - 1) < 0.02)  # radius 1 cm to 2 %, the ends included


def test_noisy_points_are_fitted_within_the_tolerance_or_refused(tmp_path):
    c = load("noisy_wave.csv")
    assert c.spec["summary"]["fitted_points"] == 2001
    # the same wave with 6 um noise cannot be fitted within 5 um: refused, saying what to raise
    rng = np.random.default_rng(3)
    x = np.linspace(0, 0.03, 2001)
    pts = np.c_[x, 0.004 * np.sin(2 * math.pi * x / 0.015)] + rng.normal(0, 6e-6, (2001, 2))
    f = tmp_path / "loud.csv"
    f.write_text("x,y\n" + "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in pts) + "\n")
    with pytest.raises(InputError, match=r"loud.csv: line \d+ to line \d+: .*fit tolerance 5 um.*--fit-tolerance"):
        load_contour(str(f))
    c = load_contour(str(f), ContourOptions(fit_tol_m=3e-5))
    assert c.distance(pts - pts[0]).max() <= 3e-5


def test_fit_curve_interpolates_its_ends_exactly():
    t = np.linspace(0, 2.0, 50)
    pts = np.c_[np.sin(t), 1 - np.cos(t)] * 0.01
    curve, dist = fit_curve(pts, 1e-7, "x")
    np.testing.assert_allclose(curve.at_param([curve.domain[0], curve.domain[1]]), pts[[0, -1]], atol=1e-17)
    np.testing.assert_array_equal(np.array(curve.coefs)[[0, -1]], pts[[0, -1]])  # the end control points are the ends
    assert dist <= 1e-7 and dist == pytest.approx(curve.distance(pts).max(), abs=1e-15)


# --------------------------------------------------------------------------- the rule: curve or polyline?


def test_few_long_segments_stay_lines():
    for name, corners in (("square.csv", 3), ("star.csv", 9)):
        c = load(name)
        s = c.spec["summary"]
        assert s["fitted_runs"] == 0 and s["corners"] == corners and s["kinks"] == 0
        assert kinds(c) == {"line": corners + 1, "arc": corners, "curve": 0}
    # the square's corners are rounded within the corner tolerance by tangent arcs (as before)
    sq = load("square.csv")
    for v in ([0.02, 0.0], [0.02, 0.02], [0.0, 0.02]):
        assert sq.distance([v])[0] == pytest.approx(1e-4, rel=1e-9)
    assert np.max(tangent_jumps(sq)) < 1e-9


def test_dense_groups_rule():
    corner = math.radians(20)
    # a polygon with long sides: lines
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]) * 0.02
    assert dense_groups(sq, corner, 1e-4) == [(0, 4, "lines")]
    # a straight side, then a densely sampled quarter circle, then a straight side:
    # the long sides are lines, the arc's samples a curve
    a = np.linspace(0, math.pi / 2, 31)
    arc = np.c_[0.02 + 0.005 * np.sin(a), 0.005 - 0.005 * np.cos(a)]
    pts = np.vstack([[0, -0.0], arc, [0.025, 0.03]])
    pts[0] = [0.0, 0.0]
    got = dense_groups(pts, corner, 1e-4)
    assert got == [(0, 1, "lines"), (1, 31, "curve"), (31, 32, "lines")], got
    # collinear dense points: one line
    col = np.c_[np.linspace(0, 0.01, 20), np.zeros(20)]
    assert dense_groups(col, corner, 1e-4) == [(0, 19, "straight")]
    # a dense polyline with a real corner (90 degrees) in the middle: two curves
    t = np.linspace(0, 1, 40)
    leg1 = np.c_[t * 0.01, 0.0002 * np.sin(3 * t)]
    leg2 = leg1[-1] + np.c_[0.0002 * np.sin(3 * t[1:]), t[1:] * 0.01]
    groups = dense_groups(np.vstack([leg1, leg2]), corner, 1e-4)
    assert groups == [(0, 39, "curve"), (39, 78, "curve")], groups


def test_a_dense_polyline_with_a_straight_edge_keeps_the_edge_exact(tmp_path):
    # a D shape: a dense semicircle (radius 1 cm, 0.5 degree steps) closed by its 2 cm diameter
    a = np.linspace(-math.pi / 2, math.pi / 2, 361)
    pts = np.vstack([np.c_[0.01 * np.cos(a), 0.01 * np.sin(a)], [[0.0, -0.01]]])
    f = tmp_path / "d.csv"
    f.write_text("x,y\n" + "\n".join(f"{x:.6f},{y:.6f}" for x, y in pts) + "\n")
    c = load_contour(str(f))
    s = c.spec["summary"]
    assert s["corners"] == 1 and s["fitted_runs"] == 1 and c.closed  # the closing corner is the start
    lines = [p for p in c.pieces if isinstance(p, Line)]
    assert len(lines) == 1 and lines[0].unit == pytest.approx([0.0, -1.0], abs=1e-15)
    assert np.max(tangent_jumps(c)) < 1e-9


def test_a_regular_polygon_below_the_corner_angle_is_a_curve_unless_the_angle_says_otherwise(tmp_path):
    a = np.linspace(0, 2 * math.pi, 37)  # a 36-gon: its vertices turn 10 degrees
    f = tmp_path / "p.csv"
    f.write_text("x,y\n" + "\n".join(f"{x:.9f},{y:.9f}" for x, y in np.c_[np.cos(a), np.sin(a)] * 0.01) + "\n")
    assert kinds(load_contour(str(f))) == {"line": 0, "arc": 0, "curve": 1}
    c = load_contour(str(f), ContourOptions(corner_angle_deg=5))
    k = kinds(c)  # (the fillets of 10 degree corners take up to half of each 1.7 mm side: some sides vanish)
    assert k["arc"] == 35 and k["curve"] == 0 and 1 <= k["line"] <= 36 and c.spec["summary"]["corners"] == 35
    assert np.max(tangent_jumps(c)) < 1e-9


# --------------------------------------------------------------------------- corners


def test_corners_stop_keeps_them_sharp_at_the_vertices():
    c = load("star.csv", corners="stop")
    verts = csv_points("star.csv")
    assert len(c.stops) == 9 and kinds(c) == {"line": 10, "arc": 0, "curve": 0}
    np.testing.assert_allclose(c.points(c.stops), verts[1:-1], atol=1e-15)
    assert all(0 < s < c.length for s in c.stops) and list(c.stops) == sorted(c.stops)
    assert load("star.csv").stops == ()
    assert "9 corners kept as stops" in describe(c)
    # the stops survive the plan's spec
    back = geo.from_spec(json.loads(json.dumps(c.spec)))
    assert back.stops == c.stops


def test_rounding_joins_of_arcs_and_curves_blends_them():
    for name in ("mixed.dxf", "bezier.svg"):
        c = load(name)
        assert np.max(tangent_jumps(c)) < 1e-6, name  # every join tangent (G1) after blending
    m = load("mixed.dxf").spec["summary"]
    assert (m["corners"], m["kinks"]) == (2, 1)
    # each blended corner passes within the corner tolerance of its vertex (mm -> m)
    c = load("mixed.dxf")
    for v in ([20, 0], [20, 10], [0.5, 5]):
        d = c.distance([np.array(v) * 1e-3])[0]
        assert 1e-6 < d <= 1e-4 * (1 + 1e-9), (v, d)
    s = load("mixed.dxf", corners="stop")
    assert len(s.stops) == 2  # the corners stop; the kink is blended
    np.testing.assert_allclose(s.points(s.stops), [[0.02, 0.0], [0.02, 0.01]], atol=1e-12)


def test_a_g0_join_of_two_beziers_is_blended(tmp_path):
    f = tmp_path / "k.svg"
    # two cubics meeting at (20, 10) with a 10 degree kink
    f.write_text('<svg xmlns="http://www.w3.org/2000/svg" width="40mm" height="20mm" viewBox="0 0 40 20">'
                 '<path d="M 0 10 C 5 10 15 10 20 10 C 25 9.118 30 8 40 6"/></svg>')
    c = load_contour(str(f))
    assert c.spec["summary"]["kinks"] == 1 and np.max(tangent_jumps(c)) < 1e-9
    assert c.distance([[0.02, 0.0]])[0] <= 1e-4


def test_turning_back_is_refused(tmp_path):
    f = tmp_path / "back.dxf"
    f.write_text(dxf_text([line((0, 0), (10, 0)), line((10, 0), (5, 0))]))
    with pytest.raises(InputError, match=r"back.dxf: the contour turns back on itself at \(10, 0\) mm"):
        load_contour(str(f))


# --------------------------------------------------------------------------- DXF


def test_rounded_rectangle_is_exact_lines_and_arcs():
    c = load("rounded_rect.dxf")
    assert kinds(c) == {"line": 4, "arc": 4, "curve": 0} and c.closed
    w, h, r = 30e-3, 20e-3, 4e-3
    assert c.length == pytest.approx(2 * (w - 2 * r) + 2 * (h - 2 * r) + 2 * math.pi * r, rel=1e-14)
    assert all(p.radius == pytest.approx(r, rel=1e-15) for p in c.pieces if isinstance(p, Arc))
    assert c.spec["units"] == "mm" and c.spec["ignored_entities"] == {"TEXT": 1}
    # the path follows its first entity (drawn right to left from (26, 0)): it starts there, going -x
    _, t, _ = c.derivatives([0.0])
    np.testing.assert_allclose(t[0], [-1.0, 0.0], atol=1e-15)
    assert c.spec["summary"]["corners"] == 0 and c.spec["summary"]["kinks"] == 0


def test_bulges_are_exact_arcs(tmp_path):
    f = tmp_path / "b.dxf"
    # bulge 1: a semicircle on a 10 mm chord; bulge -0.5 (clockwise, 4 atan 0.5 = 106.26 degrees)
    f.write_text(dxf_text([lw([(0, 0, 1.0), (10, 0, -0.5), (20, 0)])]))
    c = load_contour(str(f), ContourOptions(corners="stop"))
    arcs = [p for p in c.pieces if isinstance(p, Arc)]
    assert len(arcs) == 2
    assert arcs[0].radius == pytest.approx(5e-3, rel=1e-15) and arcs[0].sweep == pytest.approx(math.pi)
    assert arcs[0].length == pytest.approx(math.pi * 5e-3, rel=1e-15)
    assert arcs[1].radius == pytest.approx(10e-3 * (1 + 0.25) / 2, rel=1e-15)
    assert arcs[1].sweep == pytest.approx(-4 * math.atan(0.5), rel=1e-15)
    np.testing.assert_allclose(c.points([c.length])[0], [0.02, 0.0], atol=1e-16)
    # the semicircle over a chord along +x, counter-clockwise, bulges below the chord
    assert c.points([arcs[0].length / 2])[0] == pytest.approx([0.005, -0.005], abs=1e-15)


def test_spline_is_exactly_the_drawings_b_spline():
    import ezdxf

    c = load("mixed.dxf")
    sp = [e for e in ezdxf.readfile(str(DATA / "mixed.dxf")).modelspace() if e.dxftype() == "SPLINE"][0]
    bs = sp.construction_tool()
    ref = np.array([[p[0], p[1]] for p in bs.points(np.linspace(0, 1, 201))]) * 1e-3
    # the spline, exact (its unblended middle), and the shift to the contour's start (0, 0)
    curves = [p for p in c.pieces if isinstance(p, Curve) and p.degree == 3]
    assert len(curves) == 1
    mid = ref[40:161]
    assert np.max(c.distance(mid)) < 1e-15  # the exact B-spline, to rounding
    # and the lines and arcs are exact
    assert [round(p.radius, 12) for p in c.pieces if isinstance(p, Arc)] == [0.00625, 0.005]


def test_insunits_and_units_override(tmp_path):
    f = tmp_path / "in.dxf"
    f.write_text(dxf_text([line((0, 0), (1, 0)), line((1, 0), (1, 1))], units=1))
    c = load_contour(str(f), ContourOptions(corner_tol_m=0))
    assert c.length == pytest.approx(2 * 0.0254, rel=1e-15) and c.spec["units_from"] == "$INSUNITS 1"
    c = load_contour(str(f), ContourOptions(units="cm", corner_tol_m=0))
    assert c.length == pytest.approx(0.02, rel=1e-15) and c.spec["units_from"] == "--units"
    with pytest.raises(InputError, match=r"bad_no_units.dxf: the drawing's units cannot be told .* pass --units"):
        load("bad_no_units.dxf")
    assert load("bad_no_units.dxf", units="mm").length == pytest.approx(0.01)


def test_circle_ellipse_and_ocs(tmp_path):
    f = tmp_path / "c.dxf"
    f.write_text(dxf_text([["CIRCLE", 10, 5, 20, 5, 30, 0, 40, 3]]))
    c = load_contour(str(f))
    assert kinds(c) == {"line": 0, "arc": 1, "curve": 0} and c.length == pytest.approx(2 * math.pi * 3e-3)
    # an arc in a mirrored OCS (extrusion -z): centre x and direction flip
    f.write_text(dxf_text([["ARC", 10, 5, 20, 0, 30, 0, 40, 5, 210, 0, 220, 0, 230, -1, 50, 0, 51, 90]]))
    c = load_contour(str(f))
    arc = c.pieces[0]
    assert arc.sweep == pytest.approx(-math.pi / 2) and arc.length == pytest.approx(math.pi / 2 * 5e-3)
    # from (-10, 0) clockwise to (-5, 5) (mm, world): from (0, 0) to (5, 5) once shifted
    np.testing.assert_allclose(c.points([c.length])[0], [0.005, 0.005], atol=1e-15)
    # a full ellipse 40 x 20 mm: fitted within 1 % of the fit tolerance of the exact ellipse
    f.write_text(dxf_text([["ELLIPSE", 100, "AcDbEntity", 100, "AcDbEllipse", 10, 0, 20, 0, 30, 0, 11, 20, 21, 0,
                            31, 0, 40, 0.5, 41, 0, 42, 2 * math.pi]]))
    c = load_contour(str(f))
    t = np.linspace(0, 2 * math.pi, 5000)
    exact = np.c_[0.02 * np.cos(t), 0.01 * np.sin(t)] - [0.02, 0.0]
    assert c.distance(exact).max() <= 0.011 * DEFAULT_FIT_TOL_M and c.closed


def test_branches_and_path_selection(tmp_path):
    with pytest.raises(InputError) as err:
        load("bad_two_paths.dxf")
    msg = str(err.value)
    assert "bad_two_paths.dxf: 2 separate paths" in msg and "--path N" in msg
    assert "path 1: closed, 4 lines, from entity #20 (LWPOLYLINE), starts at (0, 0) mm, length 40 mm" in msg
    assert "path 2: closed, 4 lines, from entity #21 (LWPOLYLINE), starts at (20, 0) mm, length 20 mm" in msg
    c = load("bad_two_paths.dxf", path=2)
    rho = 1e-4 / (math.sqrt(2) - 1)  # three corners rounded (the closing one is the start)
    assert c.length == pytest.approx(0.02 - 3 * (2 - math.pi / 2) * rho, rel=1e-9)
    with pytest.raises(InputError, match=r"--path 3, but the file has 2 paths"):
        load("bad_two_paths.dxf", path=3)
    f = tmp_path / "t.dxf"
    f.write_text(dxf_text([line((0, 0), (10, 0)), line((10, 0), (20, 0)), line((10, 0), (10, 10))]))
    with pytest.raises(InputError, match=r"3 ends meet at \(10, 0\) mm .*must not branch"):
        load_contour(str(f))


def test_chaining_turns_entities_and_joins_within_the_tolerance(tmp_path):
    f = tmp_path / "c.dxf"
    # the second line is drawn backwards and its end is 0.05 um off: one path, in the first's direction
    f.write_text(dxf_text([line((0, 0), (10, 0)), line((10, 10), (10.00000005, 0)), line((10, 10), (0, 10))],
                          units=4))
    c = load_contour(str(f), ContourOptions(corner_tol_m=0))
    assert c.length == pytest.approx(0.03, abs=1e-9) and len(c.stops) == 2
    np.testing.assert_allclose(c.points([c.length])[0], [0, 0.01], atol=1e-12)
    f.write_text(dxf_text([line((0, 0), (10, 0)), line((10.001, 0), (10, 10))], units=4))  # 1 um apart
    with pytest.raises(InputError, match="2 separate paths"):
        load_contour(str(f))


# --------------------------------------------------------------------------- SVG


def svg(body: str, size: str = 'width="20mm" height="10mm" viewBox="0 0 200 100"') -> str:
    return f'<svg xmlns="http://www.w3.org/2000/svg" {size}>{body}</svg>'


@pytest.mark.parametrize("size, want_m", [
    ('width="20mm" height="10mm" viewBox="0 0 200 100"', 0.010),  # 100 user units = 10 mm
    ('width="2cm" height="1cm" viewBox="0 0 200 100"', 0.010),
    ('width="1in" height="0.5in" viewBox="0 0 200 100"', 0.0127),
    ('width="200" height="100"', 100 * 0.0254 / 96),  # px at 96 to the inch
    ('width="200px" height="100px" viewBox="0 0 400 200"', 50 * 0.0254 / 96),
])
def test_svg_units(tmp_path, size, want_m):
    f = tmp_path / "u.svg"
    f.write_text(svg('<path d="M 10 50 h 100"/>', size))
    c = load_contour(str(f))
    assert c.length == pytest.approx(want_m, rel=1e-12)
    assert kinds(c) == {"line": 1, "arc": 0, "curve": 0}


def test_svg_without_a_size_needs_units(tmp_path):
    f = tmp_path / "n.svg"
    f.write_text(svg('<path d="M 10 50 h 100"/>', 'viewBox="0 0 200 100"'))
    with pytest.raises(InputError, match=r"n.svg: the image's size cannot be told .* pass --units"):
        load_contour(str(f))
    assert load_contour(str(f), ContourOptions(units="mm")).length == pytest.approx(0.1, rel=1e-12)
    f.write_text(svg('<path d="M 10 50 h 100"/>', 'width="100%" viewBox="0 0 200 100"'))
    with pytest.raises(InputError, match="size cannot be told"):
        load_contour(str(f))
    # --units gives one user unit, whatever the width says
    f.write_text(svg('<path d="M 10 50 h 100"/>'))
    assert load_contour(str(f), ContourOptions(units="um")).length == pytest.approx(100e-6, rel=1e-12)


def test_svg_pieces_are_the_files_geometry():
    import svgelements as se

    c = load("bezier.svg")
    assert kinds(c)["line"] == 1 and kinds(c)["arc"] == 1 and c.spec["summary"]["corners"] == 1
    arc = [p for p in c.pieces if isinstance(p, Arc)][0]
    assert arc.radius == pytest.approx(4e-3, rel=1e-12)  # the arc stays exact, trimmed by its blend
    # the file's path data in its user units (mm: viewBox 0 0 40 30 on 40 mm), by svgelements alone
    import re

    d = re.search(r' d="([^"]+)"', (DATA / "bezier.svg").read_text()).group(1)
    path = se.Path(d)
    start = np.array([path.first_point.x, -path.first_point.y]) * 1e-3
    # the cubic and the quadratics are exact (away from the blended corner): svgelements' own points
    for seg in path.segments():
        if isinstance(seg, (se.CubicBezier, se.QuadraticBezier)):
            t = np.linspace(0.1, 0.9, 33)
            pts = np.array([[q.x, -q.y] for q in (seg.point(x) for x in t)]) * 1e-3 - start
            assert c.distance(pts).max() < 1e-15
    # y is flipped: the path goes up (in the file, y = 25 -> 8)
    assert c.points([c.length])[0][1] > 0.01


def test_svg_shapes_and_subpaths(tmp_path):
    f = tmp_path / "s.svg"
    f.write_text(svg('<rect x="10" y="10" width="50" height="30" rx="5"/>'))
    c = load_contour(str(f))
    assert c.closed and kinds(c) == {"line": 4, "arc": 4, "curve": 0}
    assert c.length == pytest.approx((2 * 40 + 2 * 20 + 2 * math.pi * 5) * 1e-4, rel=1e-12)
    f.write_text(svg('<circle cx="50" cy="50" r="20"/><ellipse cx="150" cy="50" rx="30" ry="10"/>'))
    with pytest.raises(InputError, match=r"2 separate paths.*<circle>.*<ellipse>"):
        load_contour(str(f))
    e = load_contour(str(f), ContourOptions(path=2))
    t = np.linspace(0, 2 * math.pi, 4000)
    exact = np.c_[3e-3 * np.cos(t), 1e-3 * np.sin(t)] - [3e-3, 0.0]  # starts at its rightmost point
    assert kinds(e) == {"line": 0, "arc": 0, "curve": 4} and e.distance(exact).max() < 0.011 * DEFAULT_FIT_TOL_M
    # two subpaths whose ends meet are one path
    f.write_text(svg('<path d="M 0 0 L 50 0 M 50 0 L 50 50"/>'))
    assert load_contour(str(f), ContourOptions(corner_tol_m=0)).length == pytest.approx(0.01)


# --------------------------------------------------------------------------- round trip, bad input, CLI


@pytest.mark.parametrize("name", GOOD)
def test_spec_round_trip(name):
    c = load(name)
    spec = json.loads(json.dumps(c.spec, allow_nan=False))
    back = geo.from_spec(spec)
    assert back.pieces == c.pieces and back.stops == c.stops
    s = np.linspace(-1e-3, c.length + 1e-3, 20001)
    np.testing.assert_array_equal(back.points(s), c.points(s))
    for a, b in zip(back.derivatives(s), c.derivatives(s)):
        np.testing.assert_array_equal(a, b)
    assert spec["closed"] == c.closed and spec["summary"]["input_points"] > 1


@pytest.mark.parametrize("name, match", [
    ("bad_empty.csv", r"bad_empty.csv: the file is empty"),
    ("bad_nan.csv", r"bad_nan.csv: line 4: coordinates must be finite"),
    ("bad_two_paths.dxf", r"bad_two_paths.dxf: 2 separate paths .*pick one with --path N"),
    ("bad_no_units.dxf", r"bad_no_units.dxf: the drawing's units cannot be told"),
    ("bad_corrupt.dxf", r"bad_corrupt.dxf: not a readable DXF drawing"),
    ("bad_no_path.svg", r"bad_no_path.svg: no path or shape with a length"),
])
def test_bad_files_name_the_problem(name, match):
    with pytest.raises(InputError, match=match):
        load_contour(str(DATA / name))


@pytest.mark.parametrize("text, suffix, match", [
    ("", ".dxf", r"the file is empty"),
    ("", ".svg", r"the file is empty"),
    ("<svg", ".svg", r"not a readable SVG image"),
    ("\x00\x01garbage", ".dxf", r"not a readable DXF drawing|cannot read the DXF file"),
    (dxf_text([["TEXT", 10, 0, 20, 0, 30, 0, 40, 1, 1, "hi"]]), ".dxf", r"no usable path .*found 1 TEXT"),
    (dxf_text([line((0, 0), (1e6, 0))]), ".dxf", r"spans 1e\+03 m from its start .*check the units"),
    (dxf_text([["ARC", 10, 0, 20, 0, 30, 0, 40, 5, 210, 1, 220, 0, 230, 0, 50, 0, 51, 90]]), ".dxf",
     r"entity #40 \(ARC\): not in the drawing's XY plane"),
])
def test_bad_input_is_an_input_error(tmp_path, text, suffix, match):
    f = tmp_path / f"bad{suffix}"
    f.write_text(text)
    with pytest.raises(InputError, match=match) as err:
        load_contour(str(f))
    assert str(f) in str(err.value)


def test_options_are_checked():
    for opts, match in ((ContourOptions(fit_tol_m=0), "--fit-tolerance"), (ContourOptions(corner_angle_deg=200),
                        "--corner-angle"), (ContourOptions(corners="sharp"), "--corners"),
                        (ContourOptions(units="furlong"), "--units"), (ContourOptions(path=0), "--path")):
        with pytest.raises(InputError, match=match):
            load_contour(str(DATA / "square.csv"), opts)


def test_csv_units(tmp_path):
    f = tmp_path / "mm.csv"
    f.write_text("x,y\n0,0\n10,0\n10,10\n")
    c = load_contour(str(f), ContourOptions(units="mm", corner_tol_m=0))
    assert c.length == pytest.approx(0.02) and c.spec["units"] == "mm"
    with pytest.raises(InputError, match=r"line 3: coordinates must be within \+-10 m \(they are metres"):
        f.write_text("x,y\n0,0\n100,0\n")
        load_contour(str(f))


def test_plan_refuses_a_bad_contour_file_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "X.csv"
    for name in ("bad_two_paths.dxf", "bad_no_units.dxf", "bad_corrupt.dxf", "bad_no_path.svg", "bad_nan.csv"):
        code = main(["plan", "--contour", str(DATA / name), "-o", str(out)])
        err = capsys.readouterr().err
        assert code == 1 and err.strip().splitlines()[-1].startswith(f"error: {DATA / name}: ")
        assert "Traceback" not in err
        assert list(tmp_path.iterdir()) == []


def test_plan_prints_the_contour_summary(tmp_path, capsys):
    f = tmp_path / "l.dxf"
    f.write_text(dxf_text([line((0, 0), (10, 0)), line((10, 0), (20, 0.0))]))
    out = tmp_path / "p.csv"
    assert main(["plan", "--contour", str(f), "--no-compensation", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"contour: {f}, 2 lines, open, length 20 mm" in text
    spec = json.loads((tmp_path / "p.json").read_text())["contour"]
    assert spec["kind"] == "pieces" and spec["closed"] is False and spec["format"] == "dxf"
    assert geo.from_spec(spec).length == pytest.approx(0.02)


# --------------------------------------------------------------------------- properties (few examples)


@settings(max_examples=8, deadline=None)
@given(a=st.floats(0.005, 0.02), b=st.floats(0.3, 1.0), waves=st.integers(0, 4), amp=st.floats(0, 0.15),
       n=st.integers(200, 1500), decimals=st.sampled_from([6, 7, 9]))
def test_dense_closed_curves_fit_within_the_tolerance(tmp_path_factory, a, b, waves, amp, n, decimals):
    t = np.linspace(0, 2 * math.pi, n + 1)
    r = 1 + amp * np.sin(waves * t)
    pts = np.round(np.c_[a * r * np.cos(t), a * b * r * np.sin(t)], decimals)
    pts[-1] = pts[0]
    f = tmp_path_factory.mktemp("p") / "c.csv"
    f.write_text("x,y\n" + "\n".join(f"{float(x)!r},{float(y)!r}" for x, y in pts) + "\n")
    try:
        c = load_contour(str(f))
    except InputError as err:  # a coarse sampling of a tight wave may be refused, by name
        assert "fit tolerance" in str(err) or "corner" in str(err)
        return
    assert c.distance(pts - pts[0]).max() <= DEFAULT_FIT_TOL_M
    assert c.closed and np.max(tangent_jumps(c), initial=0.0) < 1e-6
