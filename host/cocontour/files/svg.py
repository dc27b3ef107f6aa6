"""SVG images (svgelements): path, rect, circle, ellipse, line, polyline, polygon.

Lines and circular arcs are exact, Béziers exact, elliptical arcs fitted.
User units are CSS px (96 to the inch, after the viewBox) when the root
`width` or `height` gives a size (a number or mm, cm, in, pt, pc, px), else
`--units` must say what one user unit is. SVG's y axis points down: it is
flipped, so the contour looks as it does in a viewer. Every subpath becomes
a `Chain`; path.py chains them into the contour.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..core.contour import Arc, Contour, Line, Piece
from ..core.curve import bezier
from ..core.errors import InputError
from .contour_options import UNITS, ContourOptions
from .fit import sampled_curve
from .path import Chain, build_path, check_file, check_finite

M_PER_PX = 0.0254 / 96.0  # CSS: 96 px to the inch
# SVG absolute lengths in metres (a bare number is px)
_SVG_M = {"": M_PER_PX, "px": M_PER_PX, "in": 0.0254, "cm": 0.01, "mm": 0.001, "q": 0.00025,
          "pt": 0.0254 / 72, "pc": 0.0254 / 6}


def read_svg(path: str | Path, opts: ContourOptions | None = None) -> Contour:
    """A contour from the paths and basic shapes of an SVG file (see the module docstring)."""
    opts = opts or ContourOptions()
    opts.check()
    p = check_file(path, "an SVG image with a <path> or shape")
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
    chains: list[Chain] = []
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
                chains.append(Chain(pieces, where, label, order, points))
                order += 1
    if not chains:
        raise InputError(f"{p}: no path or shape with a length in the image; draw the contour as a <path>, "
                         "<rect>, <circle>, <ellipse>, <line>, <polyline> or <polygon>")
    info: dict[str, Any] = {"format": "svg", "units": unit, "units_from": src,
                            "y_axis": "flipped (SVG's y points down)"}
    if ignored:
        info["ignored_elements"] = ignored
    return build_path(str(p), chains, opts, info)


def _svg_length_m(raw: Any) -> float | None:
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


def _svg_subpaths(segs: list[Any], scale: tuple[float, float, Any], opts: ContourOptions, p: Path, name: str,
                  se: Any) -> list[tuple[list[Piece], list[str], int]]:
    """Subpaths of an SVG path as (pieces, where, points), in metres with y up.

    segs: svgelements' segments; scale: (metres per user unit in x, in y, the matrix from svgelements'
    coordinates to user units); se: the svgelements module."""
    out: list[tuple[list[Piece], list[str], int]] = []
    pieces: list[Piece] = []
    where: list[str] = []
    points = 0
    sx, sy, m = scale

    def xy(pt: Any) -> np.ndarray:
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
        check_finite(p, tag, a, b)
        if isinstance(s, (se.Line, se.Close)):
            if np.linalg.norm(b - a) > 1e-12:
                pieces.append(Line(tuple(a), tuple(b)))
                where.append(tag)
                points += 1
        elif isinstance(s, se.Arc):
            c, pa, pb = xy(s.center), xy(s.prx), xy(s.pry)
            u, v = pa - c, pb - c
            check_finite(p, tag, c, u, v)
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
                pieces.append(sampled_curve(pts, opts, p, tag, tan))
            where.append(tag)
            points += 1
        elif isinstance(s, (se.CubicBezier, se.QuadraticBezier)):
            inner = [xy(s.control1), xy(s.control2)] if isinstance(s, se.CubicBezier) else [xy(s.control)]
            ctrl = np.array([a, *inner, b])
            check_finite(p, tag, ctrl)
            chord = float(np.max(np.linalg.norm(ctrl - ctrl[0], axis=1)))
            if chord <= 1e-12:
                continue
            h0, h1 = float(np.linalg.norm(ctrl[1] - ctrl[0])), float(np.linalg.norm(ctrl[-1] - ctrl[-2]))
            if min(h0, h1) <= 1e-9 * chord:
                # a handle of length 0: the curvature is unbounded at that end; fit it instead
                t = np.linspace(0, 1, 2001)[:, None]
                k = len(ctrl) - 1
                pts = sum(math.comb(k, j) * t**j * (1 - t) ** (k - j) * ctrl[j] for j in range(k + 1))
                far = np.linalg.norm(ctrl - ctrl[0], axis=1) > 1e-9 * chord
                near = np.linalg.norm(ctrl - ctrl[-1], axis=1) > 1e-9 * chord
                ends = (ctrl[int(np.argmax(far))] - ctrl[0],
                        ctrl[-1] - ctrl[len(ctrl) - 1 - int(np.argmax(near[::-1]))])
                pieces.append(sampled_curve(pts, opts, p, tag, ends))
            else:
                pieces.append(bezier(ctrl))
            where.append(tag)
            points += 1
    if pieces:
        out.append((pieces, where, points))
    return out
