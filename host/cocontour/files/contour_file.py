"""Contours from the user: the built-in shapes, CSV polylines, DXF drawings and SVG paths.

One entry point, `load_contour(name, ContourOptions(...))`, used by `cocontour plan`:

- CSV (header `x,y`, one point a row, metres unless `--units` says otherwise),
- DXF (ezdxf): LINE, ARC, CIRCLE, LWPOLYLINE and 2D POLYLINE (bulges are exact
  arcs), SPLINE (non-rational: exact; rational: fitted), ELLIPSE (fitted),
  in the drawing's `$INSUNITS`,
- SVG (svgelements): path, rect, circle, ellipse, line, polyline, polygon;
  lines and circular arcs exact, Béziers exact, elliptical arcs fitted; user
  units are CSS px (96 to the inch, after the viewBox) when the root `width`
  or `height` gives a size (a number or mm, cm, in, pt, pc, px), else
  `--units` must say what one user unit is. SVG's y axis points down: it is
  flipped, so the contour looks as it does in a viewer.

What is made of it (`build_path`):

1. **Chaining.** Entities (DXF) and subpaths (SVG) whose ends meet within
   `JOIN_TOL_M` (1e-7 m, after units) form one path, each entity turned as
   needed; the path runs in the direction of its first entity in file order
   (an open path starts at the end that direction leads away from; a closed
   one at that entity's start). Several disjoint paths are refused, listed,
   unless `--path N` picks one; a point where three or more ends meet is
   refused. The contour is shifted so that it starts at (0, 0).
2. **Dense polylines are curves.** A vertex of a run of straight segments
   whose turning angle exceeds the corner angle is a corner; corners split
   the segments into runs. In a run, a segment longer than `LONG_SEGMENT_RATIO`
   (4) times the run's median segment is a straight line (a polygon's side,
   or the flat next to a sampled arc); the other segments, in groups of at
   least `MIN_CURVE_SEGMENTS` (6) consecutive ones, are samples of a smooth
   curve and are fitted by a quintic B-spline (C4, so curvature and its rate
   are continuous) through both end points exactly and within the fit
   tolerance of every point (checked afterwards by the exact distance).
   Shorter groups stay exact lines. So a 5-point square or a star keeps its
   lines, a 721-point circle becomes one curve.
3. **Joins.** At every join of two pieces (and every vertex left between
   lines) the tangent may turn: by at most 1e-9 rad it is smooth; by more
   than `--corner-angle` it is a corner; in between, a kink. `--corners
   round` (the default) rounds corners and kinks alike within
   `--corner-tolerance`: a tangent arc between two lines (as before, at most
   half of either line), otherwise both pieces are trimmed by the same arc
   length and joined by a quintic Bézier that matches position, tangent and
   curvature at both ends (G2), as long as it passes within the tolerance of
   the vertex and of the pieces it replaces. `--corners stop` keeps corners
   sharp and records them in `Contour.stops` (kinks are still blended). A
   sharp join left by `--corner-tolerance 0` is a stop too. A closed path's
   closing join (its start) is left alone: the motion starts and ends there
   at rest. A join that turns straight back (within 1e-9 rad of 180 degrees)
   is refused.

The contour's spec (stored in PLAN.json) lists the resulting pieces
explicitly (kind "pieces"; `contour.from_spec` rebuilds exactly that
geometry) with a summary of how it was read.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core import contour as geo
from ..core.contour import Arc, Contour, Line, segment_distance
from ..core.curve import Curve, bezier
from ..core.errors import InputError

# The fit tolerance: how far the smooth curve may pass from the points of a
# dense polyline. 5 um is 5-50 times CAD/CAM export rounding (0.1-1 um), and
# far below what the cell can show (its contour errors are microns, the
# protocol resolves 0.35 um per joint quantum at the tool).
DEFAULT_FIT_TOL_M = 5e-6
# Joins turning by more than this are corners: 20 degrees is far above the
# turn between samples of any curve sampled densely enough to be fitted
# (a circle of radius 1 cm sampled every 1 mm turns 5.7 degrees a vertex) and
# below the corners people draw (90 degrees for rectangles, 36+ for stars).
DEFAULT_CORNER_ANGLE_DEG = 20.0
DEFAULT_CORNER_TOL_M = geo.DEFAULT_CORNER_TOL_M
JOIN_TOL_M = 1e-7  # ends closer than this meet (after units)
SMOOTH_RAD = 1e-9  # a join turning by less is smooth
MIN_CURVE_SEGMENTS = 6
LONG_SEGMENT_RATIO = 4.0
# Corners of a polyline are judged over this many fit tolerances before and after a vertex
CORNER_WINDOW = 20.0
# Curves that cannot be represented exactly (ellipses, rational splines) are
# fitted this much tighter than the fit tolerance.
EXACT_FIT_SHARE = 0.01

UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254, "um": 1e-6}
CORNER_MODES = ("round", "stop")
BUILT_IN = ("s-curve", "circle", "line")

# DXF $INSUNITS codes -> metres per drawing unit
_DXF_UNITS = {1: ("in", 0.0254), 2: ("ft", 0.3048), 3: ("mi", 1609.344), 4: ("mm", 1e-3), 5: ("cm", 1e-2),
              6: ("m", 1.0), 7: ("km", 1e3), 8: ("microinch", 2.54e-8), 9: ("mil", 2.54e-5), 10: ("yd", 0.9144),
              11: ("angstrom", 1e-10), 12: ("nm", 1e-9), 13: ("um", 1e-6), 14: ("dm", 0.1), 15: ("dam", 10.0),
              16: ("hm", 100.0)}
M_PER_PX = 0.0254 / 96.0  # CSS: 96 px to the inch
# SVG absolute lengths in metres (a bare number is px)
_SVG_M = {"": M_PER_PX, "px": M_PER_PX, "in": 0.0254, "cm": 0.01, "mm": 0.001, "q": 0.00025,
          "pt": 0.0254 / 72, "pc": 0.0254 / 6}


@dataclass(frozen=True)
class ContourOptions:
    """How `load_contour` reads and shapes a contour (the CLI's plan options)."""

    radius: float = 0.01  # s-curve and circle, m
    length: float = 0.04  # line, m
    corner_tol_m: float = DEFAULT_CORNER_TOL_M
    corner_angle_deg: float = DEFAULT_CORNER_ANGLE_DEG
    corners: str = "round"  # "round" or "stop"
    fit_tol_m: float = DEFAULT_FIT_TOL_M
    units: str | None = None  # m, mm, cm, in, um: the file's units (overrides what the file says)
    path: int | None = None  # 1-based: which of several disjoint paths

    @classmethod
    def from_args(cls, args: Any) -> ContourOptions:
        return cls(radius=args.radius, length=args.length, corner_tol_m=args.corner_tolerance,
                   corner_angle_deg=args.corner_angle, corners=args.corners, fit_tol_m=args.fit_tolerance,
                   units=args.units, path=args.path)

    def check(self) -> None:
        if not (math.isfinite(self.corner_tol_m) and self.corner_tol_m >= 0):
            raise InputError(f"--corner-tolerance must be a finite length >= 0 (m), got {self.corner_tol_m!r}")
        if not (math.isfinite(self.corner_angle_deg) and 0 < self.corner_angle_deg < 180):
            raise InputError(f"--corner-angle must be between 0 and 180 degrees, got {self.corner_angle_deg!r}")
        if self.corners not in CORNER_MODES:
            raise InputError(f"--corners must be one of {', '.join(CORNER_MODES)}, got {self.corners!r}")
        if not (math.isfinite(self.fit_tol_m) and 1e-9 <= self.fit_tol_m <= 1e-3):
            raise InputError(f"--fit-tolerance must be a length from 1e-9 to 1e-3 m, got {self.fit_tol_m!r}")
        if self.units is not None and self.units not in UNITS:
            raise InputError(f"--units must be one of {', '.join(UNITS)}, got {self.units!r}")
        if self.path is not None and self.path < 1:
            raise InputError(f"--path counts from 1, got {self.path}")


def load_contour(name: str, opts: ContourOptions | None = None) -> Contour:
    """A contour by CLI name: s-curve, circle, line, or a .csv, .dxf or .svg file."""
    opts = opts or ContourOptions()
    if name == "s-curve":
        return geo.s_curve(opts.radius)
    if name == "circle":
        return geo.circle(opts.radius)
    if name == "line":
        return geo.line(opts.length)
    opts.check()
    suffix = Path(name).suffix.lower()
    if suffix == ".dxf":
        return read_dxf(name, opts)
    if suffix == ".svg":
        return read_svg(name, opts)
    if suffix == ".csv" or Path(name).exists():
        return read_csv(name, opts)
    raise InputError(f"--contour: unknown contour {name!r}; use s-curve, circle, line or a .csv, .dxf or .svg "
                     "file path")


def describe(contour: Contour) -> str:
    """One line: where the contour came from, its pieces, corners, closure, length and fit."""
    spec = contour.spec
    counts = {"line": 0, "arc": 0, "curve": 0}
    for p in contour.pieces:
        counts["line" if isinstance(p, Line) else "arc" if isinstance(p, Arc) else "curve"] += 1
    parts = [f"{n} {k}{'s' if n != 1 else ''}" for k, n in counts.items() if n]
    text = f"contour: {spec.get('source', spec.get('kind', '?'))}, {' '.join(parts)}"
    s = spec.get("summary")
    if s:
        if s["corners"]:
            how = "kept as stops" if s["corners_mode"] == "stop" else "rounded"
            text += f", {s['corners']} corner{'s' if s['corners'] != 1 else ''} {how}"
        if s["kinks"]:
            text += f", {s['kinks']} kink{'s' if s['kinks'] != 1 else ''} blended"
    text += f", {'closed' if contour.closed else 'open'}, length {contour.length * 1e3:.4g} mm"
    if s and s.get("fitted_runs"):
        text += (f", {s['fitted_points']} input points fitted within {s['max_fit_distance_m'] * 1e6:.2g} um "
                 f"of the curve (tolerance {s['fit_tol_m'] * 1e6:g} um)")
    return text


# --------------------------------------------------------------------------- reading


@dataclass
class _Chain:
    """Consecutive pieces from one entity / subpath / file, in file coordinates scaled to metres."""

    pieces: list  # Line | Arc | Curve
    where: list[str]  # per piece, for messages
    label: str  # the entity or subpath
    order: int  # file order
    points: int = 0  # input points it stands for
    dense_ok: bool = True  # straight runs in it may be samples of a curve

    @property
    def start(self) -> np.ndarray:
        return _start(self.pieces[0])

    @property
    def end(self) -> np.ndarray:
        return _end(self.pieces[-1])


def _start(p) -> np.ndarray:
    if isinstance(p, Line):
        return np.asarray(p.p0, dtype=float)
    if isinstance(p, Arc):
        return np.asarray(p.center) + p.radius * np.array([math.cos(p.theta0), math.sin(p.theta0)])
    return p.at_param(p.domain[0])[0]


def _end(p) -> np.ndarray:
    if isinstance(p, Line):
        return np.asarray(p.p1, dtype=float)
    if isinstance(p, Arc):
        th = p.theta0 + p.sweep
        return np.asarray(p.center) + p.radius * np.array([math.cos(th), math.sin(th)])
    return p.at_param(p.domain[1])[0]


def _reverse(p):
    if isinstance(p, Line):
        return Line(p.p1, p.p0)
    if isinstance(p, Arc):
        return Arc(p.center, p.radius, p.theta0 + p.sweep, -p.sweep)
    a, b = p.domain
    t = np.asarray(p.knots)
    c0 = t[0] + t[-1]
    return Curve(tuple((c0 - t[::-1]).tolist()), tuple(reversed(p.coefs)), p.degree, c0 - b, c0 - a)


def _move(p, off: np.ndarray):
    """The piece translated by -off."""
    if isinstance(p, Line):
        return Line(tuple(np.asarray(p.p0) - off), tuple(np.asarray(p.p1) - off))
    if isinstance(p, Arc):
        return Arc(tuple(np.asarray(p.center) - off), p.radius, p.theta0, p.sweep)
    return Curve(p.knots, tuple(map(tuple, (np.asarray(p.coefs) - off).tolist())), p.degree, p.u0, p.u1)


def _fmt_pt(p: np.ndarray) -> str:
    return f"({p[0] * 1e3:.6g}, {p[1] * 1e3:.6g}) mm"


def _check_file(path: str | Path, what: str) -> Path:
    p = Path(path)
    try:
        size = p.stat().st_size
    except OSError as err:
        raise InputError(f"{p}: cannot read the contour file: {err.strerror}") from err
    if size == 0:
        raise InputError(f"{p}: the file is empty; it needs {what}")
    return p


# ---- CSV

# A CSV contour's points: within +-MAX_COORD_M of the origin (the arms reach
# about 0.5 m; a larger number is a unit mistake), and at least MIN_STEP_M
# apart (closer points are a repeat: the protocol resolves 0.35 um).
MAX_COORD_M = geo.MAX_COORD_M
MIN_STEP_M = geo.MIN_STEP_M


def read_csv(path: str | Path, opts: ContourOptions | None = None) -> Contour:
    """A contour from a CSV file with header `x,y` (metres, or --units), first row = start.

    Blank lines are skipped and a UTF-8 byte-order mark is allowed. Refused,
    naming the line: a wrong header or column count, a value that is not a
    finite number or lies beyond +-10 m, a point within 1 nm of the previous
    one, and a point that turns straight back (a 180 degree corner, which no
    arc can round).
    """
    opts = opts or ContourOptions()
    opts.check()
    p = Path(path)
    unit = opts.units or "m"
    scale = UNITS[unit]
    try:
        f = p.open(newline="", encoding="utf-8-sig")
    except OSError as err:
        raise InputError(f"{p}: cannot read the contour file: {err.strerror}") from err
    rows: list[tuple[float, float]] = []
    lines: list[int] = []
    with f:
        reader = csv.reader(f)
        try:
            try:
                header = next(reader)
            except StopIteration:
                raise InputError(f"{p}: the file is empty; it needs a header 'x,y' and at least 2 rows") from None
            if [h.strip() for h in header] != ["x", "y"]:
                raise InputError(f"{p}: line 1: the header must be 'x,y', got {','.join(header)!r}")
            for row in reader:
                line_no = reader.line_num
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != 2:
                    raise InputError(f"{p}: line {line_no}: expected 2 columns x,y, got {len(row)}")
                try:
                    x, y = float(row[0]) * scale, float(row[1]) * scale
                except ValueError:
                    raise InputError(f"{p}: line {line_no}: not a number: {','.join(row)!r}") from None
                if not (math.isfinite(x) and math.isfinite(y)):
                    raise InputError(f"{p}: line {line_no}: coordinates must be finite, got {','.join(row)!r}")
                if abs(x) > MAX_COORD_M or abs(y) > MAX_COORD_M:
                    raise InputError(f"{p}: line {line_no}: coordinates must be within +-{MAX_COORD_M:g} m "
                                     f"(they are {'metres' if unit == 'm' else unit}; --units says otherwise), "
                                     f"got {','.join(row)!r}")
                if rows and (x, y) == rows[-1]:
                    raise InputError(f"{p}: line {line_no}: repeats the previous point ({x}, {y}); remove it")
                if rows and math.dist((x, y), rows[-1]) < MIN_STEP_M:
                    raise InputError(f"{p}: line {line_no}: ({x}, {y}) is within {MIN_STEP_M:g} m of the previous "
                                     f"point (line {lines[-1]}): a repeat; remove it")
                if len(rows) >= 2 and _turns_back(rows[-2], rows[-1], (x, y)):
                    raise InputError(f"{p}: line {line_no}: ({x}, {y}) turns back on itself at line {lines[-1]} "
                                     "(a 180 degree corner cannot be rounded and cannot be followed at any "
                                     "speed): offset it sideways, or end the contour there")
                rows.append((x, y))
                lines.append(line_no)
        except csv.Error as err:
            raise InputError(f"{p}: line {reader.line_num}: {err}") from err
        except UnicodeDecodeError as err:
            raise InputError(f"{p}: not UTF-8 text (byte 0x{err.object[err.start]:02X}): "
                             "a CSV file with header x,y is expected") from None
    if len(rows) < 2:
        raise InputError(f"{p}: a contour needs at least 2 points, got {len(rows)}")
    pts = np.array(rows)
    chain = _Chain([Line(tuple(a), tuple(b)) for a, b in zip(pts[:-1].tolist(), pts[1:].tolist())],
                   [f"line {n}" for n in lines[1:]], "the polyline", 0, len(rows))
    info = {"format": "csv", "units": unit, "units_from": "--units" if opts.units else "CSV metres"}
    return build_path(str(p), [chain], opts, info)


def _turns_back(a, b, c) -> bool:
    """True if the polyline a -> b -> c reverses at b (a turn within 1e-9 rad of 180 degrees)."""
    u = (b[0] - a[0], b[1] - a[1])
    v = (c[0] - b[0], c[1] - b[1])
    cross = u[0] * v[1] - u[1] * v[0]
    dot = u[0] * v[0] + u[1] * v[1]
    return math.atan2(abs(cross), dot) > math.pi - 1e-9


# ---- DXF


def read_dxf(path: str | Path, opts: ContourOptions | None = None) -> Contour:
    """A contour from the modelspace of a DXF drawing (see the module docstring)."""
    opts = opts or ContourOptions()
    opts.check()
    p = _check_file(path, "a DXF drawing with LINE, ARC, LWPOLYLINE, SPLINE ... entities")
    try:
        import ezdxf
        from ezdxf.lldxf.const import DXFError
    except ImportError as err:  # pragma: no cover - a dependency of the package
        raise InputError(f"{p}: reading DXF needs the ezdxf package ({err}); pip install ezdxf") from None
    try:
        doc = ezdxf.readfile(str(p))
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{p}: cannot read the DXF file: {err}") from None
    except DXFError as err:
        raise InputError(f"{p}: not a readable DXF drawing ({err}); "
                         "save it again from the CAD program (any DXF version, ASCII)") from None
    except Exception as err:  # ezdxf raises assorted errors on corrupt input
        raise InputError(f"{p}: not a readable DXF drawing ({type(err).__name__}: {err})") from None
    code = doc.header.get("$INSUNITS", 0)
    if opts.units:
        scale, unit, src = UNITS[opts.units], opts.units, "--units"
    elif code in _DXF_UNITS:
        unit, scale = _DXF_UNITS[code]
        src = f"$INSUNITS {code}"
    else:
        what = "unitless (0)" if code in (0, None) else f"{code}, which this reader does not know"
        raise InputError(f"{p}: the drawing's units cannot be told ($INSUNITS is {what}); pass --units "
                         f"{'|'.join(UNITS)} to say what one drawing unit is")
    chains: list[_Chain] = []
    ignored: dict[str, int] = {}
    try:
        for i, e in enumerate(doc.modelspace()):
            kind = e.dxftype()
            label = f"entity #{e.dxf.handle} ({kind})"
            made = _dxf_entity(e, kind, scale, label, opts, p)
            if made is None:
                ignored[kind] = ignored.get(kind, 0) + 1
                continue
            pieces, where, points = made
            if pieces:
                chains.append(_Chain(pieces, where, label, i, points, dense_ok=kind in ("LWPOLYLINE", "POLYLINE",
                                                                                       "LINE")))
    except InputError:
        raise
    except Exception as err:  # a malformed entity that ezdxf lets through
        raise InputError(f"{p}: a malformed entity ({type(err).__name__}: {err})") from None
    if not chains:
        seen = ", ".join(f"{n} {k}" for k, n in sorted(ignored.items())) or "nothing"
        raise InputError(f"{p}: no usable path in the drawing's modelspace (found {seen}); draw the contour with "
                         "LINE, ARC, CIRCLE, LWPOLYLINE, POLYLINE, SPLINE or ELLIPSE entities")
    info = {"format": "dxf", "units": unit, "units_from": src, "ignored_entities": ignored}
    return build_path(str(p), chains, opts, info)


def _ocs_sign(e, label: str, p: Path) -> float:
    """+1 or -1: the entity's extrusion is +z or -z (its OCS x axis mirrored); other planes are refused."""
    ex = e.dxf.get("extrusion", (0.0, 0.0, 1.0))
    x, y, z = float(ex[0]), float(ex[1]), float(ex[2])
    n = math.sqrt(x * x + y * y + z * z)
    if n > 0 and abs(x) / n < 1e-9 and abs(y) / n < 1e-9:
        return 1.0 if z > 0 else -1.0
    raise InputError(f"{p}: {label}: not in the drawing's XY plane (extrusion ({x:g}, {y:g}, {z:g})); "
                     "the contour must be planar, drawn in XY")


def _dxf_entity(e, kind: str, scale: float, label: str, opts: ContourOptions, p: Path):
    """(pieces, where, input points) of one entity, or None if it is not a contour entity."""
    if kind == "LINE":
        a = np.array([e.dxf.start[0], e.dxf.start[1]]) * scale
        b = np.array([e.dxf.end[0], e.dxf.end[1]]) * scale
        _finite(p, label, a, b)
        if np.linalg.norm(b - a) <= 1e-12:
            return [], [], 0
        return [Line(tuple(a), tuple(b))], [label], 2
    if kind in ("ARC", "CIRCLE"):
        sg = _ocs_sign(e, label, p)
        c = np.array([e.dxf.center[0], e.dxf.center[1]]) * scale
        r = float(e.dxf.radius) * scale
        if kind == "CIRCLE":
            a0, sweep = 0.0, 2 * math.pi
        else:
            a0 = math.radians(e.dxf.start_angle)
            sweep = math.radians((e.dxf.end_angle - e.dxf.start_angle) % 360.0)
            if sweep == 0:
                sweep = 2 * math.pi
        _finite(p, label, c, np.array([r, a0, sweep]))
        if r <= 1e-12:
            return [], [], 0
        if sg < 0:  # OCS mirrored: x -> -x, counter-clockwise -> clockwise
            c = np.array([-c[0], c[1]])
            a0, sweep = math.pi - a0, -sweep
        return [Arc(tuple(c), r, a0, sweep)], [label], 2
    if kind in ("LWPOLYLINE", "POLYLINE"):
        if kind == "POLYLINE":
            if not e.is_2d_polyline and not e.is_3d_polyline:
                return None  # meshes and polyface meshes
            verts = [(v.dxf.location[0], v.dxf.location[1], v.dxf.get("bulge", 0.0) if e.is_2d_polyline else 0.0)
                     for v in e.vertices]
            sg = _ocs_sign(e, label, p) if e.is_2d_polyline else 1.0
        else:
            verts = [(x, y, b) for x, y, b in e.get_points("xyb")]
            sg = _ocs_sign(e, label, p)
        if e.is_closed and len(verts) >= 2:
            verts = verts + [(verts[0][0], verts[0][1], 0.0)]
        v = np.array(verts, dtype=float).reshape(-1, 3)
        _finite(p, label, v)
        xy = v[:, :2] * scale
        if sg < 0:
            xy[:, 0] = -xy[:, 0]
        pieces, where = [], []
        for i in range(len(v) - 1):
            a, b, bulge = xy[i], xy[i + 1], float(v[i, 2]) * sg
            if np.linalg.norm(b - a) <= 1e-12:
                continue
            pieces.append(_bulge_piece(a, b, bulge))
            where.append(f"{label} vertex {i + 1}")
        return pieces, where, len(v)
    if kind == "SPLINE":
        bs = e.construction_tool()
        ctrl = np.array([[q[0], q[1]] for q in bs.control_points], dtype=float) * scale
        knots = np.array(bs.knots(), dtype=float)
        _finite(p, label, ctrl, knots)
        k = int(bs.degree)
        if len(ctrl) < k + 1 or len(knots) != len(ctrl) + k + 1:
            raise InputError(f"{p}: {label}: a degree-{k} spline with {len(ctrl)} control points and "
                             f"{len(knots)} knots is malformed")
        w = np.array(bs.weights(), dtype=float)
        if w.size and np.ptp(w) > 1e-12 * np.max(np.abs(w)):
            a, b = knots[k], knots[len(ctrl)]
            pts = np.array([[q[0], q[1]] for q in bs.points(np.linspace(a, b, 2001))]) * scale
            tan = tuple(np.array([d[1][0], d[1][1]]) for d in (bs.derivative(a, 1), bs.derivative(b, 1)))
            return [_sampled_curve(pts, opts, p, label, tan)], [label], len(ctrl)
        return [Curve(tuple(knots.tolist()), tuple(map(tuple, ctrl.tolist())), k)], [label], len(ctrl)
    if kind == "ELLIPSE":
        _ocs_sign(e, label, p)
        el = e.construction_tool()
        ratio = float(el.ratio)
        c = np.array([el.center[0], el.center[1]]) * scale
        major = np.array([el.major_axis[0], el.major_axis[1]]) * scale
        span = el.param_span if el.param_span > 0 else 2 * math.pi
        if abs(ratio - 1.0) <= 1e-12:  # a circle
            minor = np.array([el.minor_axis[0], el.minor_axis[1]]) * scale
            r = float(np.linalg.norm(major))
            orient = math.copysign(1.0, major[0] * minor[1] - major[1] * minor[0])
            a0 = math.atan2(major[1], major[0]) + orient * float(el.start_param)
            return [Arc(tuple(c), r, a0, orient * span)], [label], 2
        params = float(el.start_param) + np.linspace(0, span, 2001)
        pts = np.array([[q[0], q[1]] for q in el.vertices(params)])
        tan = tuple(np.array([q[0], q[1]]) for q in el.tangents([params[0], params[-1]]))
        return [_sampled_curve(pts * scale, opts, p, label, tan)], [label], 2
    return None


def _bulge_piece(a: np.ndarray, b: np.ndarray, bulge: float):
    """The segment a -> b of a polyline: a line, or with bulge = tan(sweep / 4) an exact arc."""
    if abs(bulge) <= 1e-12:
        return Line(tuple(a), tuple(b))
    sweep = 4 * math.atan(bulge)
    chord = b - a
    L = float(np.linalg.norm(chord))
    r = L * (1 + bulge * bulge) / (4 * abs(bulge))
    mid = (a + b) / 2
    n = np.array([-chord[1], chord[0]]) / L  # left of a -> b
    # the centre lies left of the chord for a counter-clockwise arc of less than 180 degrees
    off = (r - L * abs(bulge) / 2) * math.copysign(1.0, bulge)  # distance from chord mid to centre, signed
    c = mid + off * n
    th0 = math.atan2(a[1] - c[1], a[0] - c[0])
    return Arc(tuple(c), r, th0, sweep)


def _finite(p: Path, label: str, *arrays) -> None:
    for a in arrays:
        if not np.all(np.isfinite(np.asarray(a, dtype=float))):
            raise InputError(f"{p}: {label}: coordinates must be finite numbers")


# ---- SVG


def read_svg(path: str | Path, opts: ContourOptions | None = None) -> Contour:
    """A contour from the paths and basic shapes of an SVG file (see the module docstring)."""
    opts = opts or ContourOptions()
    opts.check()
    p = _check_file(path, "an SVG image with a <path> or shape")
    try:
        import svgelements as se
    except ImportError as err:  # pragma: no cover - a dependency of the package
        raise InputError(f"{p}: reading SVG needs the svgelements package ({err}); pip install svgelements") from None
    try:
        svg = se.SVG.parse(str(p), reify=True, ppi=96.0)
    except OSError as err:
        raise InputError(f"{p}: cannot read the SVG file: {err}") from None
    except Exception as err:  # XML parse errors, malformed attributes
        raise InputError(f"{p}: not a readable SVG image ({type(err).__name__}: {err})") from None
    if not isinstance(svg, se.SVG):
        raise InputError(f"{p}: not an SVG image (no <svg> root element)")
    # svgelements maps the root's viewBox to px (with a rounded px per mm): undo that, back to user
    # units, and scale them exactly ourselves
    vb = svg.viewbox
    has_vb = vb is not None and bool(getattr(vb, "width", None)) and bool(getattr(vb, "height", None))
    inv = ~se.Matrix(vb.transform(svg)) if has_vb else se.Matrix()
    w_m, h_m = (_svg_length_m(svg.values.get(k)) for k in ("width", "height"))
    if opts.units:
        sx = sy = UNITS[opts.units]
        unit, src = f"{opts.units} per user unit", "--units"
    elif w_m is None and h_m is None:
        raise InputError(f"{p}: the image's size cannot be told (the <svg> element has no width or height in "
                         "absolute units); pass --units m|mm|cm|in|um to say what one user unit is")
    else:
        if has_vb:
            fx = w_m / float(vb.width) if w_m is not None else None
            fy = h_m / float(vb.height) if h_m is not None else None
            if str(svg.values.get("preserveAspectRatio", "")).strip() == "none" and fx and fy:
                sx, sy = fx, fy
            else:  # uniform ("meet"): the smaller scale
                sx = sy = min(f for f in (fx, fy) if f is not None)
        else:
            sx = sy = M_PER_PX  # user units are px
        given = ", ".join(f"{k} {svg.values.get(k)!r}" for k in ("width", "height") if svg.values.get(k))
        unit = f"{sx:.6g} m per user unit"
        src = f"{given}{' and the viewBox' if has_vb else ''} (px are 1/96 in)"
    scale = (sx, sy, inv)
    chains: list[_Chain] = []
    ignored: dict[str, int] = {}
    order = 0
    for n, e in enumerate(svg.elements()):
        if not isinstance(e, se.Shape) or isinstance(e, (se.Text, se.Image)):
            if isinstance(e, (se.Text, se.Image)):
                ignored[type(e).__name__.lower()] = ignored.get(type(e).__name__.lower(), 0) + 1
            continue
        ident = e.values.get("id") if hasattr(e, "values") else None
        name = f"<{type(e).__name__.lower()}> {n}" + (f" id={ident!r}" if ident else "")
        try:
            segs = list(se.Path(e).segments())
        except Exception as err:
            raise InputError(f"{p}: {name}: malformed ({type(err).__name__}: {err})") from None
        for sub, chain in enumerate(_svg_subpaths(segs, scale, opts, p, name, se)):
            pieces, where, points = chain
            if pieces:
                label = f"{name} subpath {sub + 1}"
                chains.append(_Chain(pieces, where, label, order, points))
                order += 1
    if not chains:
        raise InputError(f"{p}: no path or shape with a length in the image; draw the contour as a <path>, "
                         "<rect>, <circle>, <ellipse>, <line>, <polyline> or <polygon>")
    info = {"format": "svg", "units": unit, "units_from": src, "y_axis": "flipped (SVG's y points down)"}
    if ignored:
        info["ignored_elements"] = ignored
    return build_path(str(p), chains, opts, info)


def _svg_length_m(raw) -> float | None:
    """An absolute CSS length in metres, or None (missing, %, em ...)."""
    if raw is None:
        return None
    text = str(raw).strip().lower()
    num = text.rstrip("abcdefghijklmnopqrstuvwxyz%")
    unit = text[len(num):]
    if unit not in _SVG_M:
        return None
    try:
        v = float(num)
    except ValueError:
        return None
    return v * _SVG_M[unit] if math.isfinite(v) and v > 0 else None


def _svg_subpaths(segs, scale, opts: ContourOptions, p: Path, name: str, se):
    """Subpaths of an SVG path as (pieces, where, points), in metres with y up.

    scale: (metres per user unit in x, in y, the matrix from svgelements' coordinates to user units)."""
    out, pieces, where, points = [], [], [], 0
    sx, sy, m = scale

    def xy(pt) -> np.ndarray:
        x, y = float(pt.x), float(pt.y)
        return np.array([(m.a * x + m.c * y + m.e) * sx, -(m.b * x + m.d * y + m.f) * sy])

    for i, s in enumerate(segs):
        tag = f"{name} segment {i}"
        if isinstance(s, se.Move):
            if pieces:
                out.append((pieces, where, points))
            pieces, where, points = [], [], 1
            continue
        if s.start is None or s.end is None:
            continue
        a, b = xy(s.start), xy(s.end)
        _finite(p, tag, a, b)
        if isinstance(s, (se.Line, se.Close)):
            if np.linalg.norm(b - a) > 1e-12:
                pieces.append(Line(tuple(a), tuple(b)))
                where.append(tag)
                points += 1
        elif isinstance(s, se.Arc):
            c, pa, pb = xy(s.center), xy(s.prx), xy(s.pry)
            u, v = pa - c, pb - c
            _finite(p, tag, c, u, v)
            sweep = float(s.sweep)
            t0 = float(s.get_start_t())
            ru, rv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
            if ru <= 1e-12 or rv <= 1e-12 or abs(sweep) <= 1e-12:
                if np.linalg.norm(b - a) > 1e-12:
                    pieces.append(Line(tuple(a), tuple(b)))
                    where.append(tag)
                continue
            orient = math.copysign(1.0, u[0] * v[1] - u[1] * v[0])
            if abs(ru - rv) <= 1e-9 * max(ru, rv) and abs(u @ v) <= 1e-9 * ru * rv:
                th0 = math.atan2(u[1], u[0]) + orient * t0
                pieces.append(Arc(tuple(c), (ru + rv) / 2, th0, orient * sweep))
            else:
                t = t0 + np.linspace(0.0, sweep, 2001)
                pts = c + np.cos(t)[:, None] * u + np.sin(t)[:, None] * v
                tan = [math.copysign(1.0, sweep) * (-math.sin(x) * u + math.cos(x) * v) for x in (t[0], t[-1])]
                pieces.append(_sampled_curve(pts, opts, p, tag, tan))
            where.append(tag)
            points += 1
        elif isinstance(s, (se.CubicBezier, se.QuadraticBezier)):
            ctrl = [a] + ([xy(s.control1), xy(s.control2)] if isinstance(s, se.CubicBezier) else [xy(s.control)]) + [b]
            ctrl = np.array(ctrl)
            _finite(p, tag, ctrl)
            chord = float(np.max(np.linalg.norm(ctrl - ctrl[0], axis=1)))
            if chord <= 1e-12:
                continue
            h0, h1 = np.linalg.norm(ctrl[1] - ctrl[0]), np.linalg.norm(ctrl[-1] - ctrl[-2])
            if min(h0, h1) <= 1e-9 * chord:
                # a handle of length 0: the curvature is unbounded at that end; fit it instead
                t = np.linspace(0, 1, 2001)[:, None]
                k = len(ctrl) - 1
                pts = sum(math.comb(k, j) * t**j * (1 - t) ** (k - j) * ctrl[j] for j in range(k + 1))
                far = np.linalg.norm(ctrl - ctrl[0], axis=1) > 1e-9 * chord
                near = np.linalg.norm(ctrl - ctrl[-1], axis=1) > 1e-9 * chord
                tan = (ctrl[int(np.argmax(far))] - ctrl[0], ctrl[-1] - ctrl[len(ctrl) - 1 - int(np.argmax(near[::-1]))])
                pieces.append(_sampled_curve(pts, opts, p, tag, tan))
            else:
                pieces.append(bezier(ctrl))
            where.append(tag)
            points += 1
    if pieces:
        out.append((pieces, where, points))
    return out


# --------------------------------------------------------------------------- fitting


def _sampled_curve(pts: np.ndarray, opts: ContourOptions, p: Path, label: str, tangents=None) -> Curve:
    """A curve through dense samples of an exact curve that has no exact B-spline form, with the
    exact curve's end tangents (directions) so that it joins its neighbours as smoothly as it did."""
    tol = max(opts.fit_tol_m * EXACT_FIT_SHARE, 1e-10)
    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-13]
    curve, _ = fit_curve(pts[keep], tol, f"{p}: {label}", exact=True, tangents=tangents)
    return curve


def fit_curve(pts: np.ndarray, tol: float, where: str, exact: bool = False,
              tangents: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[Curve, float]:
    """A quintic B-spline through pts[0] and pts[-1] exactly and within tol of every point.

    Least squares on a chord-length parameter, the parameters then moved to
    the feet of the normals (twice per round), with knots added in the spans
    whose points are off by more than 0.8 tol, until every point is within it.
    With tangents (two directions), the curve leaves pts[0] and arrives at
    pts[-1] along them. Returns the curve and the largest distance of a
    point to it (by the curve's exact distance). Refuses (InputError) when no curve with at least
    4 points a span gets within tol.
    """
    from scipy.interpolate import make_lsq_spline

    pts = np.asarray(pts, dtype=float)
    n = len(pts)
    k = 5 if n >= 8 else 3
    if n < k + 1:
        raise InputError(f"{where}: {n} points are too few to fit a curve")
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    w = np.ones(n)
    w[0] = w[-1] = 1e3
    n_int = max(0, min(n // 40, (n - k - 1) // 4))
    interior = np.quantile(u[1:-1], np.linspace(0, 1, n_int + 2)[1:-1]) if n_int else np.zeros(0)
    worst = math.inf
    for _round in range(60):
        t = np.concatenate([[u[0]] * (k + 1), interior, [u[-1]] * (k + 1)])
        spl = None
        for _corr in range(3):
            try:
                spl = make_lsq_spline(u, pts, t, k, w=w)
            except (ValueError, np.linalg.LinAlgError):
                spl = None
                break
            spl.c[0], spl.c[-1] = pts[0], pts[-1]
            if tangents is not None:  # the end tangents along the given directions
                t0, t1 = (np.asarray(v, dtype=float) / np.linalg.norm(v) for v in tangents)
                spl.c[1] = spl.c[0] + max(float((spl.c[1] - spl.c[0]) @ t0), 1e-300) * t0
                spl.c[-2] = spl.c[-1] - max(float((spl.c[-1] - spl.c[-2]) @ t1), 1e-300) * t1
            if _corr == 2:
                break
            u = _foot_params(spl, u, pts)
        if spl is None:
            break
        r = np.linalg.norm(spl(u) - pts, axis=1)
        worst = float(r.max())
        if worst <= 0.8 * tol:
            curve = Curve(tuple(map(float, spl.t)), tuple(map(tuple, spl.c.tolist())), k)
            dist = float(np.max(curve.distance(pts)))
            if dist <= tol:
                return curve, dist
        # refine: a knot in the middle (by points) of every span holding a point that is off
        bad = r > 0.8 * tol
        spans = np.clip(np.searchsorted(t, u, side="right") - 1, k, len(t) - k - 2)
        new = []
        for sp in np.unique(spans[bad]):
            inside = np.flatnonzero(spans == sp)
            if len(inside) >= 2 * 4:
                new.append(float(np.median(u[inside])))
        new = [x for x in new if np.min(np.abs(interior - x), initial=math.inf) > 0 and u[0] < x < u[-1]]
        if not new:
            break
        interior = np.sort(np.concatenate([interior, new]))
    if exact:
        raise InputError(f"{where}: cannot represent this curve within {tol:g} m (closest {worst:.3g} m)")
    raise InputError(f"{where}: the points cannot be fitted by a smooth curve within the fit tolerance "
                     f"{tol * 1e6:g} um (the closest fit leaves a point {worst * 1e6:.3g} um off: noise or "
                     f"small features); raise --fit-tolerance (e.g. --fit-tolerance {_nice_up(2 * worst):g})")


def _nice_up(x: float) -> float:
    e = math.floor(math.log10(x))
    for m in (1, 2, 5, 10):
        if m * 10**e >= x:
            return m * 10**e
    return 10 ** (e + 1)


def _foot_params(spl, u: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """u moved toward the foot of each point's normal on spl (one Newton step, kept increasing)."""
    c, d1, d2 = spl(u), spl(u, 1), spl(u, 2)
    r = c - pts
    f = np.sum(r * d1, axis=1)
    fp = np.sum(d1 * d1, axis=1) + np.sum(r * d2, axis=1)
    step = np.where(fp > 0, f / np.where(fp > 0, fp, 1.0), 0.0)
    new = u - step
    new[0], new[-1] = u[0], u[-1]
    # keep the order: each stays strictly between its neighbours' old values
    lo = np.r_[u[0], (u[:-2] + 3 * u[1:-1]) / 4, u[-1]]
    hi = np.r_[u[0], (3 * u[1:-1] + u[2:]) / 4, u[-1]]
    return np.clip(new, lo, hi)


# --------------------------------------------------------------------------- paths


def _chain_paths(chains: list[_Chain], where: str) -> list[list[tuple[_Chain, bool]]]:
    """Group chains into paths by their meeting ends: each a list of (chain, reversed) in order."""
    n = len(chains)
    ends = np.array([[c.start, c.end] for c in chains]).reshape(-1, 2)  # 2i: start of chain i, 2i + 1: end
    # cluster end points within JOIN_TOL_M (a grid of cells of that size, neighbours checked)
    parent = list(range(2 * n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    cells: dict[tuple[int, int], list[int]] = {}
    keys = np.floor(ends / JOIN_TOL_M).astype(np.int64)
    for i, (kx, ky) in enumerate(keys.tolist()):
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in cells.get((kx + dx, ky + dy), ()):
                    if np.linalg.norm(ends[i] - ends[j]) <= JOIN_TOL_M:
                        ra, rb = find(i), find(j)
                        if ra != rb:
                            parent[max(ra, rb)] = min(ra, rb)
        cells.setdefault((kx, ky), []).append(i)
    node = [find(i) for i in range(2 * n)]
    members: dict[int, list[int]] = {}
    for i, r in enumerate(node):
        members.setdefault(r, []).append(i)
    for r, m in members.items():
        if len(m) > 2:
            names = ", ".join(chains[i // 2].label for i in m[:6])
            raise InputError(f"{where}: {len(m)} ends meet at {_fmt_pt(ends[m[0]])} ({names}): a contour must not "
                             "branch; remove the extra entities or move them apart")
    # walk: each path from its first chain in file order, forward, then (if not closed) backward
    done = [False] * n
    paths = []

    def other(end: int) -> int | None:
        js = [j for j in members[node[end]] if j // 2 != end // 2 and not done[j // 2]]
        return js[0] if js else None

    for first in range(n):
        if done[first]:
            continue
        done[first] = True
        fwd = [(first, False)]
        cur = 2 * first + 1  # the end we are at
        while node[cur] != node[2 * first]:
            j = other(cur)
            if j is None:
                break
            done[j // 2] = True
            fwd.append((j // 2, j % 2 == 1))  # arriving at its end: it runs reversed
            cur = j - 1 if j % 2 == 1 else j + 1
        back: list[tuple[int, bool]] = []
        if node[cur] != node[2 * first]:  # open: extend backward from the first chain's start
            cur = 2 * first
            while True:
                j = other(cur)
                if j is None:
                    break
                done[j // 2] = True
                back.append((j // 2, j % 2 == 0))  # it must end here: arriving at its start, reversed
                cur = j + 1 if j % 2 == 0 else j - 1
        seq = list(reversed(back)) + fwd
        paths.append([(chains[ci], rev) for ci, rev in seq])
    return paths


def _path_label(path: list[tuple[_Chain, bool]]) -> tuple[str, np.ndarray, float]:
    """(description, start point, length) of a chained path, for listing several."""
    pieces = [q for ch, _ in path for q in ch.pieces]
    counts = {"line": 0, "arc": 0, "curve": 0}
    for q in pieces:
        counts["line" if isinstance(q, Line) else "arc" if isinstance(q, Arc) else "curve"] += 1
    first, rev = path[0]
    start = first.end if rev else first.start
    last, lrev = path[-1]
    end = last.start if lrev else last.end
    closed = np.linalg.norm(end - start) <= JOIN_TOL_M
    what = ", ".join(f"{n} {k}{'s' if n != 1 else ''}" for k, n in counts.items() if n)
    length = float(sum(q.length for q in pieces))
    return f"{'closed' if closed else 'open'}, {what}, from {first.label}", start, length


def build_path(source: str, chains: list[_Chain], opts: ContourOptions, info: dict[str, Any]) -> Contour:
    """The contour of chained pieces in metres (see the module docstring, steps 1-3)."""
    paths = _chain_paths(chains, source)
    if len(paths) > 1 and opts.path is None:
        listing = "; ".join(f"path {i + 1}: {d}, starts at {_fmt_pt(st)}, length {ln * 1e3:.4g} mm"
                            for i, (d, st, ln) in enumerate(map(_path_label, paths[:20])))
        more = f"; and {len(paths) - 20} more" if len(paths) > 20 else ""
        raise InputError(f"{source}: {len(paths)} separate paths (their ends do not meet within "
                         f"{JOIN_TOL_M:g} m): {listing}{more}; pick one with --path N (or join them in the file)")
    index = opts.path or 1
    if index > len(paths):
        raise InputError(f"{source}: --path {index}, but the file has {len(paths)} "
                         f"path{'s' if len(paths) != 1 else ''}")
    pieces, where, dense_ok, points = [], [], [], 0
    for chain, rev in paths[index - 1]:
        ps, ws = chain.pieces, chain.where
        if rev:
            ps, ws = [_reverse(q) for q in reversed(ps)], list(reversed(ws))
        pieces += ps
        where += ws
        dense_ok += [chain.dense_ok] * len(ps)
        points += chain.points
    start, end = _start(pieces[0]), _end(pieces[-1])
    closed = bool(np.linalg.norm(end - start) <= JOIN_TOL_M) and sum(q.length for q in pieces) > 4 * JOIN_TOL_M
    pieces = [_move(q, start) for q in pieces]
    pieces, where, dense_ok = _snap(pieces, where, dense_ok, closed)
    if not pieces:
        raise InputError(f"{source}: the path has no length")
    vertices = np.array([_start(q) for q in pieces] + [_end(pieces[-1])])
    extent = float(np.max(np.abs(vertices)))
    if extent > MAX_COORD_M:
        raise InputError(f"{source}: the contour spans {extent:.3g} m from its start ({info['units']} from "
                         f"{info['units_from']}); the arms reach about 0.5 m: check the units (--units)")
    pieces, where, fits = _curves_from_runs(pieces, where, dense_ok, opts, source)
    pieces, stops, joins = _joins(pieces, where, closed, opts, source)
    counts = {"line": 0, "arc": 0, "curve": 0}
    for q in pieces:
        counts["line" if isinstance(q, Line) else "arc" if isinstance(q, Arc) else "curve"] += 1
    summary = {
        "input_points": int(points),
        "paths": len(paths),
        "path": index,
        "pieces": counts,
        "corners": joins["corners"],
        "corners_mode": opts.corners,
        "corner_angle_deg": float(opts.corner_angle_deg),
        "corner_tol_m": float(opts.corner_tol_m),
        "kinks": joins["kinks"],
        "stops": len(stops),
        "fit_tol_m": float(opts.fit_tol_m),
        "fitted_runs": len(fits),
        "fitted_points": int(sum(n for n, _ in fits)),
        "max_fit_distance_m": float(max((d for _, d in fits), default=0.0)),
        "closed": closed,
    }
    spec = {"kind": "pieces", "source": source, **info, "closed": closed, "stops_m": [float(s) for s in stops],
            "origin_m": [float(start[0]), float(start[1])],  # the first point in the file's frame (m, y up)
            "summary": summary, "pieces": [q.to_dict() for q in pieces]}
    contour = Contour(tuple(pieces), spec, tuple(stops))
    summary["length_m"] = contour.length
    summary["max_vertex_distance_m"] = float(np.max(contour.distance(vertices)))
    return contour


def _snap(pieces: list, where: list[str], dense_ok: list[bool], closed: bool):
    """Make consecutive pieces meet exactly where a line can move its end; drop pieces of no length."""
    out, ow, od = [], [], []
    for q, w, d in zip(pieces, where, dense_ok):
        if out:
            e = _end(out[-1])
            if isinstance(q, Line):
                q = Line(tuple(e), q.p1)
            elif isinstance(out[-1], Line):
                prev = Line(out[-1].p0, tuple(_start(q)))
                if prev.length > 1e-12:
                    out[-1] = prev
                else:
                    out.pop(), ow.pop(), od.pop()
        if q.length > 1e-12:
            out.append(q)
            ow.append(w)
            od.append(d)
    if closed and out and isinstance(out[-1], Line) and (len(out) > 1):
        s = _start(out[0])
        last = Line(out[-1].p0, tuple(s))
        if last.length > 1e-12:
            out[-1] = last
    return out, ow, od


def _curves_from_runs(pieces: list, where: list[str], dense_ok: list[bool], opts: ContourOptions, source: str):
    """Runs of lines that sample a smooth curve, fitted (module docstring, step 2).

    Returns the pieces, their labels, and (points, largest distance) of every fit."""
    out, ow, fits = [], [], []
    corner = math.radians(opts.corner_angle_deg)
    i, n = 0, len(pieces)
    while i < n:
        if not (isinstance(pieces[i], Line) and dense_ok[i]):
            out.append(pieces[i])
            ow.append(where[i])
            i += 1
            continue
        j = i + 1
        while j < n and isinstance(pieces[j], Line) and dense_ok[j]:
            j += 1
        run = pieces[i:j]
        verts = np.array([run[0].p0] + [q.p1 for q in run], dtype=float)
        for a, b, kind in dense_groups(verts, corner, CORNER_WINDOW * opts.fit_tol_m):
            if kind == "curve":
                label = f"{source}: {where[i + a]} to {where[i + b - 1]}"
                curve, dist = fit_curve(verts[a : b + 1], opts.fit_tol_m, label)
                out.append(curve)
                ow.append(f"{where[i + a]} to {where[i + b - 1]}")
                fits.append((b - a + 1, dist))
            elif kind == "straight":  # collinear segments: one line
                out.append(Line(tuple(verts[a]), tuple(verts[b])))
                ow.append(where[i + a])
            else:
                out += run[a:b]
                ow += where[i + a : i + b]
        i = j
    return out, ow, fits


def dense_groups(verts: np.ndarray, corner_rad: float, window_m: float) -> list[tuple[int, int, str]]:
    """The rule that tells samples of a curve from lines, on a polyline's vertices (n + 1, 2).

    Returns (a, b, kind) for segments a .. b - 1, in order: kind "curve" (fit
    vertices a .. b), "straight" (collinear: one line) or "lines" (keep).
    A vertex is a corner if the polyline turns there by more than corner_rad,
    measured between its chords over at least window_m before and after the
    vertex (so that noise on closely spaced points is no corner; within half
    a window of the polyline's ends, where no such chord is, no vertex is a
    corner), and by less
    than 1.5 times that over twice the window (a smooth curve's turn doubles
    with the window, a corner's stays); of neighbouring such vertices the one
    turning most. Corners split the
    polyline into runs; in a run, a segment longer than LONG_SEGMENT_RATIO x
    the run's median is a line; the remaining groups of at least
    MIN_CURVE_SEGMENTS segments are curves.
    """
    seg = np.diff(verts, axis=0)
    ln = np.linalg.norm(seg, axis=1)
    u = seg / ln[:, None]
    cross = u[:-1, 0] * u[1:, 1] - u[:-1, 1] * u[1:, 0]
    turn = np.arctan2(np.abs(cross), np.sum(u[:-1] * u[1:], axis=1))  # at vertices 1 .. n - 1
    n = len(seg)
    s = np.concatenate([[0.0], np.cumsum(ln)])
    inner = np.arange(1, n)

    def turning(w: float) -> np.ndarray:
        """At each inner vertex: the turn between the chords to the vertices w before and w after it."""
        before = np.clip(np.searchsorted(s, s[inner] - w, side="right") - 1, 0, None)
        after = np.clip(np.searchsorted(s, s[inner] + w, side="left"), None, n)
        d0 = verts[inner] - verts[np.minimum(before, inner - 1)]
        d1 = verts[np.maximum(after, inner + 1)] - verts[inner]
        ang = np.arctan2(np.abs(d0[:, 0] * d1[:, 1] - d0[:, 1] * d1[:, 0]), np.sum(d0 * d1, axis=1))
        # near an end of the polyline a chord may be short: judged only on half a window or more
        full = (np.linalg.norm(d0, axis=1) >= w / 2) & (np.linalg.norm(d1, axis=1) >= w / 2)
        return np.where(full, ang, 0.0)

    # a corner turns by about as much over twice the window (a smooth curve: about twice as much)
    wide, wider = turning(window_m), turning(2 * window_m)
    flagged = np.flatnonzero((wide > corner_rad) & (wider < 1.5 * wide))
    corners = []
    k = 0
    while k < len(flagged):  # of flagged vertices within a window of each other, the one turning most
        m = k
        while m + 1 < len(flagged) and s[flagged[m + 1] + 1] - s[flagged[m] + 1] < window_m:
            m += 1
        group = flagged[k : m + 1]
        corners.append(int(group[np.argmax(wide[group])]) + 1)
        k = m + 1
    cuts = [0] + corners + [n]
    out: list[tuple[int, int, str]] = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        med = float(np.median(ln[a:b]))
        long = ln[a:b] > LONG_SEGMENT_RATIO * med
        k = a
        while k < b:
            if long[k - a]:
                out.append((k, k + 1, "lines"))
                k += 1
                continue
            m = k
            while m < b and not long[m - a]:
                m += 1
            if m - k >= MIN_CURVE_SEGMENTS:
                inner = turn[k : m - 1]  # vertices k + 1 .. m - 1
                out.append((k, m, "straight" if np.all(inner <= SMOOTH_RAD) else "curve"))
            else:
                out.append((k, m, "lines"))
            k = m
    # merge neighbouring "lines" groups
    merged: list[tuple[int, int, str]] = []
    for g in out:
        if merged and merged[-1][2] == "lines" and g[2] == "lines":
            merged[-1] = (merged[-1][0], g[1], "lines")
        else:
            merged.append(g)
    return merged


# --------------------------------------------------------------------------- joins


def _ends(q):
    """(point, tangent, curvature vector) at the start and at the end of a piece."""
    p, t, k = q.derivatives(np.array([0.0, q.length]))
    return (p[0], t[0], k[0]), (p[1], t[1], k[1])


def _turn(t1: np.ndarray, t2: np.ndarray) -> tuple[float, float]:
    cross = float(t1[0] * t2[1] - t1[1] * t2[0])
    return math.atan2(abs(cross), float(t1 @ t2)), cross


def _joins(pieces: list, where: list[str], closed: bool, opts: ContourOptions, source: str):
    """Corners and kinks at the joins rounded, blended or kept as stops (module docstring, step 3)."""
    n = len(pieces)
    corner = math.radians(opts.corner_angle_deg)
    ends = [_ends(q) for q in pieces]
    trim = [[0.0, 0.0] for _ in range(n)]
    blends: dict[int, Any] = {}
    stop_after: set[int] = set()
    stats = {"corners": 0, "kinks": 0}
    for j in range(n - 1):
        (_, _, _), (v, t1, _) = ends[j]
        (_, t2, _), _ = ends[j + 1]
        theta, cross = _turn(t1, t2)
        if theta <= SMOOTH_RAD:
            continue
        if theta >= math.pi - 1e-9:
            raise InputError(f"{source}: the contour turns back on itself at {_fmt_pt(v)} ({where[j + 1]}): "
                             "a 180 degree corner cannot be rounded and cannot be followed at any speed; "
                             "offset it sideways, or end the contour there")
        is_corner = theta > corner
        stats["corners" if is_corner else "kinks"] += 1
        if (is_corner and opts.corners == "stop") or opts.corner_tol_m == 0:
            stop_after.add(j)
            continue
        a, b = pieces[j], pieces[j + 1]
        if isinstance(a, Line) and isinstance(b, Line):
            d, arc = _fillet(v, a.unit, b.unit, 0.5 * min(a.length, b.length), opts.corner_tol_m)
            if arc is None:
                continue
            blends[j] = arc
        else:
            d, blend = _blend(a, b, v, opts.corner_tol_m)
            blends[j] = blend
        trim[j][1] = d
        trim[j + 1][0] = d
    out: list = []
    stops_idx: list[int] = []
    for i, q in enumerate(pieces):
        q = _trim(q, trim[i][0], trim[i][1])
        if q is not None:
            out.append(q)
        if i in blends:
            out.append(blends[i])
        if i in stop_after:
            stops_idx.append(len(out))
    bounds = np.cumsum([0.0] + [q.length for q in out])
    stops = [float(bounds[k]) for k in stops_idx if 0 < bounds[k] < bounds[-1]]
    return out, stops, stats


def _fillet(v: np.ndarray, u1: np.ndarray, u2: np.ndarray, d_fit: float, tol: float):
    """The tangent arc between two lines meeting at v (directions u1, u2) that passes within tol of v,
    made smaller where its tangent points would go beyond d_fit along either line: (d, arc)."""
    cross = u1[0] * u2[1] - u1[1] * u2[0]
    theta = math.atan2(abs(cross), float(u1 @ u2))
    half = theta / 2
    rho = tol / (1 / math.cos(half) - 1) if half < math.pi / 2 - 1e-12 else 0.0
    rho = min(rho, d_fit / math.tan(half))
    if rho <= 0:
        return 0.0, None
    d = rho * math.tan(half)
    start = v - d * u1
    normal = np.array([-u1[1], u1[0]]) * (1.0 if cross > 0 else -1.0)
    center = start + rho * normal
    th0 = math.atan2(start[1] - center[1], start[0] - center[0])
    return d, Arc(tuple(center), rho, th0, theta if cross > 0 else -theta)


def _quintic(A, TA, KA, B, TB, KB) -> np.ndarray:
    """Control points of the quintic Bézier from A to B with tangents TA, TB and curvature
    vectors KA, KB at its ends (G2), its speed at both ends about its own length."""
    chord = float(np.linalg.norm(B - A))
    theta, _ = _turn(TA, TB)
    m = chord * (theta / 2) / math.sin(theta / 2) if theta > 1e-6 else chord
    P0, P5 = A, B
    P1 = A + m * TA / 5
    P4 = B - m * TB / 5
    P2 = 2 * P1 - P0 + m * m * KA / 20
    P3 = 2 * P4 - P5 + m * m * KB / 20
    return np.array([P0, P1, P2, P3, P4, P5])


_BT = np.linspace(0.0, 1.0, 65)[:, None]
_BERN = np.hstack([math.comb(5, j) * _BT**j * (1 - _BT) ** (5 - j) for j in range(6)])  # (65, 6)


def _blend(a, b, v: np.ndarray, tol: float):
    """(d, curve): a and b trimmed by arc length d at their join v and joined by a G2 quintic that passes
    within tol of v and of the stretch it replaces; d as large as that allows, at most half of either."""
    la, lb = a.length, b.length
    d_max = 0.5 * min(la, lb)
    ref = np.vstack([a.derivatives(np.linspace(la - d_max, la, 2 if isinstance(a, Line) else 200))[0],
                     b.derivatives(np.linspace(0.0, d_max, 2 if isinstance(b, Line) else 200))[0]])

    def make(d: float) -> np.ndarray:
        pa, ta, ka = (x[0] for x in a.derivatives(np.array([la - d])))
        pb, tb, kb = (x[0] for x in b.derivatives(np.array([d])))
        return _quintic(pa, ta, ka, pb, tb, kb)

    def err(d: float) -> float:
        pts = _BERN @ make(d)
        to_v = float(np.min(np.linalg.norm(pts - v, axis=1)))
        r0, r1 = ref[:-1], ref[1:]
        qa = np.repeat(pts, len(r0), axis=0)
        dev = segment_distance(qa, np.tile(r0, (len(pts), 1)), np.tile(r1, (len(pts), 1)))
        return max(to_v, float(np.max(np.min(dev.reshape(len(pts), -1), axis=1))))

    if err(d_max) <= tol:
        d = d_max
    else:
        lo, hi = 0.0, d_max
        for _ in range(40):
            mid = (lo + hi) / 2
            if err(mid) <= tol:
                lo = mid
            else:
                hi = mid
        d = lo if lo > 0 else hi * 1e-3
    return d, bezier(make(d))


def _trim(q, d0: float, d1: float):
    """The piece without its first d0 and last d1 of arc length (None if nothing is left)."""
    if d0 <= 0 and d1 <= 0:
        return q
    L = q.length
    if L - d0 - d1 <= 1e-9:  # a remnant shorter than 1 nm: gone (its direction would be rounding)
        return None
    if isinstance(q, Line):
        u = q.unit
        p0 = np.asarray(q.p0) + d0 * u
        p1 = np.asarray(q.p1) - d1 * u
        return Line(tuple(p0), tuple(p1))
    if isinstance(q, Arc):
        sg = math.copysign(1.0, q.sweep)
        return Arc(q.center, q.radius, q.theta0 + sg * d0 / q.radius, q.sweep - sg * (d0 + d1) / q.radius)
    a, b = q.domain
    u0 = float(q.param([d0])[0]) if d0 > 0 else a
    u1 = float(q.param([L - d1])[0]) if d1 > 0 else b
    return q.trimmed(u0, u1)
