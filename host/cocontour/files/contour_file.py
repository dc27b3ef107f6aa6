"""Contours from the user: the built-in shapes, CSV polylines, DXF drawings and SVG paths.

One entry point, `load_contour(name, ContourOptions(...))`, used by `cocontour plan`:

- CSV (header `x,y`, one point a row, metres unless `--units` says otherwise): here,
- DXF (ezdxf): LINE, ARC, CIRCLE, LWPOLYLINE and 2D POLYLINE (bulges are exact
  arcs), SPLINE (non-rational: exact; rational: fitted), ELLIPSE (fitted),
  in the drawing's `$INSUNITS`: dxf.py,
- SVG (svgelements): path, rect, circle, ellipse, line, polyline, polygon;
  lines and circular arcs exact, Béziers exact, elliptical arcs fitted; user
  units are CSS px (96 to the inch, after the viewBox) when the root `width`
  or `height` gives a size (a number or mm, cm, in, pt, pc, px), else
  `--units` must say what one user unit is. SVG's y axis points down: it is
  flipped, so the contour looks as it does in a viewer: svg.py.

What is made of it (path.py, `build_path`): entities and subpaths chained
into one path that starts at (0, 0); runs of dense polyline points fitted by
smooth curves (fit.py); corners and kinks at the joins rounded, blended or
kept as stops. The options and the defaults they share are in
contour_options.py; `describe` says in one line what came of it.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..core import contour as geo
from ..core.contour import Contour, Line
from ..core.errors import InputError
from .contour_options import (CORNER_MODES, DEFAULT_CORNER_ANGLE_DEG, DEFAULT_CORNER_TOL_M, DEFAULT_FIT_TOL_M, UNITS,
                              ContourOptions)
from .dxf import read_dxf
from .path import Chain, build_path, piece_counts
from .svg import read_svg

# the options and readers that `cocontour plan` (cli.py) takes from here
__all__ = ["BUILT_IN", "CORNER_MODES", "DEFAULT_CORNER_ANGLE_DEG", "DEFAULT_CORNER_TOL_M", "DEFAULT_FIT_TOL_M",
           "UNITS", "ContourOptions", "describe", "load_contour", "read_csv", "read_dxf", "read_svg"]

BUILT_IN = ("s-curve", "circle", "line")

# A CSV contour's points: within +-MAX_COORD_M of the origin (the arms reach
# about 0.5 m; a larger number is a unit mistake), and at least MIN_STEP_M
# apart (closer points are a repeat: the protocol resolves 0.35 um).
MAX_COORD_M = geo.MAX_COORD_M
MIN_STEP_M = geo.MIN_STEP_M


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
    counts = piece_counts(contour.pieces)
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
    chain = Chain([Line(tuple(a), tuple(b)) for a, b in zip(pts[:-1].tolist(), pts[1:].tolist())],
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

