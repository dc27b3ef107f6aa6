"""DXF drawings (ezdxf): LINE, ARC, CIRCLE, LWPOLYLINE and 2D POLYLINE (bulges are exact arcs),
SPLINE (non-rational: exact; rational: fitted), ELLIPSE (fitted), in the drawing's `$INSUNITS`.

Only the modelspace is read, in the drawing's XY plane (an entity whose
extrusion is -z is mirrored; other planes are refused). Every entity becomes
a `Chain`; path.py chains them into the contour.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..core.contour import Arc, Contour, Line, Piece
from ..core.curve import Curve
from ..core.errors import InputError
from .contour_options import UNITS, ContourOptions
from .fit import sampled_curve
from .path import Chain, build_path, check_file, check_finite

# DXF $INSUNITS codes -> metres per drawing unit
_DXF_UNITS = {1: ("in", 0.0254), 2: ("ft", 0.3048), 3: ("mi", 1609.344), 4: ("mm", 1e-3), 5: ("cm", 1e-2),
              6: ("m", 1.0), 7: ("km", 1e3), 8: ("microinch", 2.54e-8), 9: ("mil", 2.54e-5), 10: ("yd", 0.9144),
              11: ("angstrom", 1e-10), 12: ("nm", 1e-9), 13: ("um", 1e-6), 14: ("dm", 0.1), 15: ("dam", 10.0),
              16: ("hm", 100.0)}


def read_dxf(path: str | Path, opts: ContourOptions | None = None) -> Contour:
    """A contour from the modelspace of a DXF drawing (see the module docstring)."""
    opts = opts or ContourOptions()
    opts.check()
    p = check_file(path, "a DXF drawing with LINE, ARC, LWPOLYLINE, SPLINE ... entities")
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
    chains: list[Chain] = []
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
                chains.append(Chain(pieces, where, label, i, points, dense_ok=kind in ("LWPOLYLINE", "POLYLINE",
                                                                                       "LINE")))
    except InputError:
        raise
    except Exception as err:  # a malformed entity that ezdxf lets through
        raise InputError(f"{p}: a malformed entity ({type(err).__name__}: {err})") from None
    if not chains:
        seen = ", ".join(f"{n} {k}" for k, n in sorted(ignored.items())) or "nothing"
        raise InputError(f"{p}: no usable path in the drawing's modelspace (found {seen}); draw the contour with "
                         "LINE, ARC, CIRCLE, LWPOLYLINE, POLYLINE, SPLINE or ELLIPSE entities")
    info: dict[str, Any] = {"format": "dxf", "units": unit, "units_from": src, "ignored_entities": ignored}
    return build_path(str(p), chains, opts, info)


def _ocs_sign(e: Any, label: str, p: Path) -> float:
    """+1 or -1: the entity's extrusion is +z or -z (its OCS x axis mirrored); other planes are refused."""
    ex = e.dxf.get("extrusion", (0.0, 0.0, 1.0))
    x, y, z = float(ex[0]), float(ex[1]), float(ex[2])
    n = math.sqrt(x * x + y * y + z * z)
    if n > 0 and abs(x) / n < 1e-9 and abs(y) / n < 1e-9:
        return 1.0 if z > 0 else -1.0
    raise InputError(f"{p}: {label}: not in the drawing's XY plane (extrusion ({x:g}, {y:g}, {z:g})); "
                     "the contour must be planar, drawn in XY")


def _dxf_entity(e: Any, kind: str, scale: float, label: str, opts: ContourOptions,
                p: Path) -> tuple[list[Piece], list[str], int] | None:
    """(pieces, where, input points) of one entity, or None if it is not a contour entity."""
    if kind == "LINE":
        a = np.array([e.dxf.start[0], e.dxf.start[1]]) * scale
        b = np.array([e.dxf.end[0], e.dxf.end[1]]) * scale
        check_finite(p, label, a, b)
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
        check_finite(p, label, c, np.array([r, a0, sweep]))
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
        check_finite(p, label, v)
        xy = v[:, :2] * scale
        if sg < 0:
            xy[:, 0] = -xy[:, 0]
        pieces: list[Piece] = []
        where: list[str] = []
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
        check_finite(p, label, ctrl, knots)
        k = int(bs.degree)
        if len(ctrl) < k + 1 or len(knots) != len(ctrl) + k + 1:
            raise InputError(f"{p}: {label}: a degree-{k} spline with {len(ctrl)} control points and "
                             f"{len(knots)} knots is malformed")
        w = np.array(bs.weights(), dtype=float)
        if w.size and np.ptp(w) > 1e-12 * np.max(np.abs(w)):
            a, b = knots[k], knots[len(ctrl)]
            pts = np.array([[q[0], q[1]] for q in bs.points(np.linspace(a, b, 2001))]) * scale
            tan = tuple(np.array([d[1][0], d[1][1]]) for d in (bs.derivative(a, 1), bs.derivative(b, 1)))
            return [sampled_curve(pts, opts, p, label, tan)], [label], len(ctrl)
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
        return [sampled_curve(pts * scale, opts, p, label, tan)], [label], 2
    return None


def _bulge_piece(a: np.ndarray, b: np.ndarray, bulge: float) -> Line | Arc:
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

