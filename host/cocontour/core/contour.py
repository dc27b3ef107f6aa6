"""Contours in the relative coordinates of eq. (5), parameterised by arc length.

A contour is a chain of pieces: straight lines, circular arcs and smooth
curves (polynomial B-splines, `curve.Curve`, used by arc length through an
arc-length table), so that positions along it and the normal distance of any
point to it are exact (to ~1e-12 m on curves): the distance is the
independent oracle for the contour error. Every piece gives its position,
unit tangent dp/ds and curvature vector d2p/ds2 (`derivatives`); `Contour`
evaluates them, and the distance, vectorised across pieces (lines and arcs
as arrays, curves as one table of polynomial spans; the distance prefiltered
by bounding boxes, `nearest.BoxIndex`), so that contours of thousands of
pieces stay fast. A contour may keep sharp corners where the motion must
stop (`stops`).

Here: the pieces Line and Arc, Contour, the built-in contours (s_curve,
circle, line, polyline) and `from_spec`, which rebuilds a contour from a
plan's metadata.

Every contour starts at (0, 0); the planner places it where the cell's tools
start (only the contour's shape and size matter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from .curve import CHUNK, Curve, Frame, SpanTable, chunked_frame, curve_distance
from .errors import InputError
from .nearest import BoxIndex

_NO_FRAME = np.zeros((0, 2))  # the tangents and curvatures of an evaluation that does not want them


def _line_eval(p0: np.ndarray, u: np.ndarray, s: np.ndarray) -> Frame:
    """Position, unit tangent and d2p/ds2 on lines from p0 (n, 2) along unit u (n, 2) at arc lengths s (n,)."""
    return p0 + s[:, None] * u, u + 0.0 * s[:, None], np.zeros((len(s), 2))


def _arc_eval(center: np.ndarray, radius: np.ndarray, theta0: np.ndarray, sg: np.ndarray, s: np.ndarray) -> Frame:
    """The same on arcs (centre (n, 2), radius, start angle, sweep sign +-1, all (n,)) at arc lengths s."""
    th = theta0 + sg * s / radius
    c, sn = np.cos(th), np.sin(th)
    cs = np.stack([c, sn], axis=1)
    return center + radius[:, None] * cs, sg[:, None] * np.stack([-sn, c], axis=1), -cs / radius[:, None]


@dataclass(frozen=True)
class Line:
    p0: tuple[float, float]
    p1: tuple[float, float]

    @property
    def length(self) -> float:
        return math.dist(self.p0, self.p1)

    @property
    def unit(self) -> np.ndarray:
        return (np.asarray(self.p1) - np.asarray(self.p0)) / self.length

    def point(self, s: np.ndarray) -> np.ndarray:
        u = (np.asarray(self.p1) - np.asarray(self.p0)) / self.length
        return np.asarray(self.p0) + s[:, None] * u

    def derivatives(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, dp/ds, d2p/ds2), each (n, 2), at arc lengths s from p0 (clipped to the line)."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        n = len(s)
        return _line_eval(np.tile(np.asarray(self.p0, dtype=float), (n, 1)), np.tile(self.unit, (n, 1)), s)

    def distance(self, pts: np.ndarray) -> np.ndarray:
        a, b = np.asarray(self.p0), np.asarray(self.p1)
        d = b - a
        t = np.clip(((pts - a) @ d) / (d @ d), 0.0, 1.0)
        return np.linalg.norm(pts - (a + t[:, None] * d), axis=1)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "line", "p0": [float(v) for v in self.p0], "p1": [float(v) for v in self.p1]}


@dataclass(frozen=True)
class Arc:
    center: tuple[float, float]
    radius: float
    theta0: float  # start angle (rad), measured from +x
    sweep: float  # signed sweep (rad): > 0 counter-clockwise

    @property
    def length(self) -> float:
        return abs(self.sweep) * self.radius

    def point(self, s: np.ndarray) -> np.ndarray:
        th = self.theta0 + np.sign(self.sweep) * s / self.radius
        return np.asarray(self.center) + self.radius * np.stack([np.cos(th), np.sin(th)], axis=1)

    def derivatives(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, dp/ds, d2p/ds2), each (n, 2), at arc lengths s from the start (clipped to the arc)."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        n = len(s)
        return _arc_eval(np.tile(np.asarray(self.center, dtype=float), (n, 1)), np.full(n, float(self.radius)),
                         np.full(n, float(self.theta0)), np.full(n, math.copysign(1.0, self.sweep)), s)

    def distance(self, pts: np.ndarray) -> np.ndarray:
        c = np.asarray(self.center)
        rel = pts - c
        # angle of each point measured along the sweep direction from theta0
        ang = np.arctan2(rel[:, 1], rel[:, 0]) - self.theta0
        ang = np.mod(ang * np.sign(self.sweep), 2 * math.pi)
        on_arc = ang <= abs(self.sweep) + 1e-15
        d_arc = np.abs(np.linalg.norm(rel, axis=1) - self.radius)
        ends = self.point(np.array([0.0, self.length]))
        d_end = np.minimum(np.linalg.norm(pts - ends[0], axis=1), np.linalg.norm(pts - ends[1], axis=1))
        return np.where(on_arc, np.minimum(d_arc, d_end), d_end)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "arc", "center": [float(v) for v in self.center], "radius": float(self.radius),
                "theta0": float(self.theta0), "sweep": float(self.sweep)}


Piece = Line | Arc | Curve  # the pieces of a contour


# --------------------------------------------------------------------------- the contour


@dataclass(frozen=True)
class Contour:
    """A chain of pieces; s is the arc length from the start (m).

    stops: arc lengths strictly inside (0, length) where the contour keeps a
    sharp corner, so that the motion must come to rest there (empty: none).
    """

    pieces: tuple[Piece, ...]
    spec: dict[str, Any]  # how it was made, for the plan's metadata
    stops: tuple[float, ...] = ()

    @cached_property
    def length(self) -> float:
        return float(sum(p.length for p in self.pieces))

    @cached_property
    def bounds(self) -> np.ndarray:
        """(n + 1,) arc length at each piece's start, and the length."""
        return np.cumsum([0.0] + [p.length for p in self.pieces])

    @cached_property
    def closed(self) -> bool:
        """True if the contour ends where it starts: as its spec says, else within 1e-9 m."""
        if isinstance(self.spec.get("closed"), bool):
            return self.spec["closed"]
        ends = self.points([0.0, self.length])
        return bool(np.linalg.norm(ends[1] - ends[0]) <= 1e-9)

    @cached_property
    def _ev(self) -> _Evaluator:
        return _Evaluator(self)

    def points(self, s) -> np.ndarray:
        """(N, 2) positions at arc lengths s (clipped to [0, length])."""
        return self._ev.evaluate(s, "right", frame=False)[0]

    def derivatives(self, s, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, dp/ds, d2p/ds2), each (N, 2), at arc lengths s (clipped to [0, length]).

        dp/ds is the unit tangent, d2p/ds2 the curvature vector. At a piece end,
        side "right" takes the piece that starts there, "left" the one that ends there.
        """
        return self._ev.evaluate(s, side, frame=True)

    def distance(self, pts) -> np.ndarray:
        """(N,) normal distance of points (N, 2) to the contour (m)."""
        return self._ev.distance(np.atleast_2d(np.asarray(pts, dtype=float)))


class _Evaluator:
    """The pieces of a contour grouped by kind into arrays, for vectorised evaluation and distance."""

    def __init__(self, contour: Contour) -> None:
        pieces = contour.pieces
        if not pieces:
            raise InputError("a contour needs at least one piece")
        self.length = contour.length
        self.bounds = contour.bounds
        n = len(pieces)
        self.kind = np.array([0 if isinstance(p, Line) else 1 if isinstance(p, Arc) else 2 for p in pieces])
        self.p0 = np.zeros((n, 2))
        self.u = np.zeros((n, 2))
        self.center = np.zeros((n, 2))
        self.radius = np.ones(n)
        self.theta0 = np.zeros(n)
        self.sg = np.ones(n)
        self.plen = np.array([p.length for p in pieces])
        curves: list[tuple[int, Curve]] = []
        for i, p in enumerate(pieces):
            if isinstance(p, Line):
                self.p0[i] = p.p0
                self.u[i] = (np.asarray(p.p1) - np.asarray(p.p0)) / p.length
            elif isinstance(p, Arc):
                self.center[i] = p.center
                self.radius[i] = p.radius
                self.theta0[i] = p.theta0
                self.sg[i] = math.copysign(1.0, p.sweep)
            elif isinstance(p, Curve):
                curves.append((i, p))
            else:
                raise InputError(f"unknown contour piece {type(p).__name__}")
        self.curves = curves
        self.tab: SpanTable | None = None  # every curve's table as one
        if curves:
            tabs = [c.table for _, c in curves]
            self.tab = SpanTable.concatenate(tabs)
            sub_piece = np.concatenate([np.full(len(t.ln), i) for (i, _), t in zip(curves, tabs)])
            self.part_piece = np.concatenate([np.full(len(t.dsi), i) for (i, _), t in zip(curves, tabs)])
            self.sub_start = self.bounds[sub_piece] + self.tab.s0  # contour arc length at each sub-interval
            self.sub_first = np.searchsorted(sub_piece, np.arange(n), side="left")
            self.sub_last = np.searchsorted(sub_piece, np.arange(n), side="right") - 1
        self._prims: _Primitives | None = None

    def curve_table(self) -> SpanTable:
        """The curves' table (there are curves: a kind 2 piece is being evaluated or measured)."""
        assert self.tab is not None, "the contour has no curves"
        return self.tab

    # ---- evaluation

    def evaluate(self, s, side: str, frame: bool) -> Frame:
        """(p, dp/ds, d2p/ds2), each (N, 2), at arc lengths s; without frame, the last two are empty (0, 2)."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        if len(s) > 4 * CHUNK:
            parts = [self.evaluate(s[i : i + 4 * CHUNK], side, frame) for i in range(0, len(s), 4 * CHUNK)]
            p, d1, d2 = (np.concatenate([q[j] for q in parts]) for j in range(3))
            return p, d1, d2
        idx = np.searchsorted(self.bounds, s, side="right" if side == "right" else "left") - 1
        idx = np.clip(idx, 0, len(self.kind) - 1)
        sl = np.clip(s - self.bounds[idx], 0.0, self.plen[idx])
        kind = self.kind[idx]
        pts = np.empty((len(s), 2))
        d1 = np.empty((len(s) if frame else 0, 2))
        d2 = np.empty((len(s) if frame else 0, 2))
        for k in (0, 1, 2):
            m = np.flatnonzero(kind == k)
            if m.size == 0:
                continue
            i = idx[m]
            if k == 0:
                out = _line_eval(self.p0[i], self.u[i], sl[m])
            elif k == 1:
                out = _arc_eval(self.center[i], self.radius[i], self.theta0[i], self.sg[i], sl[m])
            else:
                out = self._curve_eval(i, sl[m], s[m], frame)
            pts[m] = out[0]
            if frame:
                d1[m], d2[m] = out[1], out[2]
        return pts, d1, d2

    def _curve_eval(self, piece: np.ndarray, sl: np.ndarray, s: np.ndarray, frame: bool) -> Frame:
        tab = self.curve_table()
        sub = np.searchsorted(self.sub_start, s, side="right") - 1
        sub = np.clip(sub, self.sub_first[piece], self.sub_last[piece])
        tau = tab.invert(sub, sl - tab.s0[sub])
        si = tab.si[sub]
        if frame:
            return chunked_frame(tab, si, tau)
        return tab.position(si, tau), _NO_FRAME, _NO_FRAME

    # ---- distance

    def prims(self) -> _Primitives:
        """Primitives for the distance: every line, arcs cut to at most pi/8, every curve
        sub-interval; each with a bounding box and two anchor points on the contour, in contour order."""
        if self._prims is not None:
            return self._prims
        pieces, kinds, refs, lo, hi, anchors = [], [], [], [], [], []
        L = np.flatnonzero(self.kind == 0)
        if L.size:
            a = self.p0[L]
            b = a + self.plen[L][:, None] * self.u[L]
            pieces.append(L)
            kinds.append(np.zeros(len(L), dtype=int))
            refs.append(L)
            lo.append(np.minimum(a, b))
            hi.append(np.maximum(a, b))
            anchors.append(np.stack([a, (a + b) / 2], axis=1))
        A = np.flatnonzero(self.kind == 1)
        arc_c, arc_r, arc_t0, arc_sw = np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0)
        if A.size:
            sweep = self.plen[A] / self.radius[A]
            parts = np.maximum(1, np.ceil(sweep / (math.pi / 8))).astype(int)
            rep = np.repeat(np.arange(len(A)), parts)
            j = np.arange(len(rep)) - np.repeat(np.cumsum(parts) - parts, parts)
            piece = A[rep]
            c, r, sg = self.center[piece], self.radius[piece], self.sg[piece]
            part = sweep[rep] / parts[rep]
            th0 = self.theta0[piece] + sg * part * j
            th1 = th0 + sg * part
            ea = c + r[:, None] * np.stack([np.cos(th0), np.sin(th0)], axis=1)
            eb = c + r[:, None] * np.stack([np.cos(th1), np.sin(th1)], axis=1)
            thm = (th0 + th1) / 2
            mid = c + r[:, None] * np.stack([np.cos(thm), np.sin(thm)], axis=1)
            # the box of each sub-arc: its ends and any axis extreme it sweeps through
            blo, bhi = np.minimum(ea, eb), np.maximum(ea, eb)
            for q in range(4):
                phi = q * math.pi / 2
                inside = np.mod((phi - th0) * sg, 2 * math.pi) <= part
                pt = c + r[:, None] * np.array([math.cos(phi), math.sin(phi)])
                blo = np.where(inside[:, None], np.minimum(blo, pt), blo)
                bhi = np.where(inside[:, None], np.maximum(bhi, pt), bhi)
            pieces.append(piece)
            kinds.append(np.ones(len(piece), dtype=int))
            refs.append(np.arange(len(piece)))
            lo.append(blo)
            hi.append(bhi)
            anchors.append(np.stack([ea, mid], axis=1))
            arc_c, arc_r, arc_t0, arc_sw = c, r, th0, sg * part
        for i in np.flatnonzero(self.kind == 2):
            subs = np.flatnonzero(self.part_piece == i)  # the distance's parts of this curve
            blo, bhi, anc = self.curve_table().part_boxes(subs)
            pieces.append(np.full(len(subs), i))
            kinds.append(np.full(len(subs), 2))
            refs.append(subs)
            lo.append(blo)
            hi.append(bhi)
            anchors.append(anc)
        order = np.lexsort((np.concatenate(refs), np.concatenate(pieces)))  # contour order
        index = BoxIndex.build(np.concatenate(lo)[order], np.concatenate(hi)[order], np.concatenate(anchors)[order])
        self._prims = _Primitives(np.concatenate(kinds)[order], np.concatenate(refs)[order], index,
                                  arc_c, arc_r, arc_t0, arc_sw)
        return self._prims

    def distance(self, pts: np.ndarray) -> np.ndarray:
        return self.prims().index.distance(pts, self._exact)

    def _exact(self, q: np.ndarray, qi: np.ndarray, prim: np.ndarray, d: np.ndarray) -> None:
        """d[qi] = min(d[qi], exact distance of q[qi] to primitives prim)."""
        pr = self.prims()
        kind, ref = pr.kind[prim], pr.ref[prim]
        for k in (0, 1, 2):
            m = kind == k
            if not np.any(m):
                continue
            qq, rr = q[qi[m]], ref[m]
            if k == 0:
                a = self.p0[rr]
                b = a + self.plen[rr][:, None] * self.u[rr]
                dk = segment_distance(qq, a, b)
            elif k == 1:
                dk = arc_distance(qq, pr.arc_center[rr], pr.arc_radius[rr], pr.arc_theta0[rr], pr.arc_sweep[rr])
            else:
                dk = curve_distance(self.curve_table(), qq, rr)
            np.minimum.at(d, qi[m], dk)


@dataclass(frozen=True)
class _Primitives:
    """The distance's primitives in contour order: kind (0 line, 1 arc part, 2 curve part), ref (the
    line's piece, the arc part's row below, the curve part's index in the table), their search index,
    and the arc parts."""

    kind: np.ndarray
    ref: np.ndarray
    index: BoxIndex
    arc_center: np.ndarray
    arc_radius: np.ndarray
    arc_theta0: np.ndarray
    arc_sweep: np.ndarray


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (n, 2) to the segments a -> b (n, 2 each)."""
    d = b - a
    dd = np.sum(d * d, axis=1)
    t = np.clip(np.sum((p - a) * d, axis=1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * d), axis=1)


def arc_distance(p: np.ndarray, center: np.ndarray, radius: np.ndarray, theta0: np.ndarray,
                 sweep: np.ndarray) -> np.ndarray:
    """Distance of points p (n, 2) to arcs (centre (n, 2), radius, start angle, signed sweep, all (n,))."""
    rel = p - center
    sg = np.sign(sweep)
    ang = np.mod((np.arctan2(rel[:, 1], rel[:, 0]) - theta0) * sg, 2 * math.pi)
    on_arc = ang <= np.abs(sweep) + 1e-15
    d_arc = np.abs(np.linalg.norm(rel, axis=1) - radius)
    e0 = center + radius[:, None] * np.stack([np.cos(theta0), np.sin(theta0)], axis=1)
    th1 = theta0 + sweep
    e1 = center + radius[:, None] * np.stack([np.cos(th1), np.sin(th1)], axis=1)
    d_end = np.minimum(np.linalg.norm(p - e0, axis=1), np.linalg.norm(p - e1, axis=1))
    return np.where(on_arc, np.minimum(d_arc, d_end), d_end)

def s_curve(radius: float) -> Contour:
    """The paper's S-shape: two tangent semicircles of radius r, 4 r end to end.

    From (0, 0) over the top of a semicircle centred at (r, 0) to (2r, 0),
    then under a semicircle centred at (3r, 0) to (4r, 0).
    """
    _check_size(radius, "--radius")
    r = float(radius)
    return Contour(
        (Arc((r, 0.0), r, math.pi, -math.pi), Arc((3 * r, 0.0), r, math.pi, math.pi)),
        {"kind": "s-curve", "radius_m": r},
    )


def circle(radius: float) -> Contour:
    """A full circle of radius r through (0, 0), centred at (r, 0), counter-clockwise."""
    _check_size(radius, "--radius")
    r = float(radius)
    return Contour((Arc((r, 0.0), r, math.pi, 2 * math.pi),), {"kind": "circle", "radius_m": r})


def line(length: float) -> Contour:
    """A straight line from (0, 0) along +x."""
    _check_size(length, "--length")
    return Contour((Line((0.0, 0.0), (float(length), 0.0)),), {"kind": "line", "length_m": float(length)})


DEFAULT_CORNER_TOL_M = 1e-4


def fillet_radius(theta: float, tol: float, d_fit: float) -> float:
    """The radius of the tangent arc that rounds a corner turning by theta (0 < theta < pi) within tol
    of its vertex, made smaller where its tangent points would lie more than d_fit from the vertex.

    A turn so small that 1 / cos(theta / 2) - 1 rounds to 0 (below about 2e-8 rad) sets no bound
    through tol: d_fit alone does.
    """
    half = theta / 2
    if half >= math.pi / 2 - 1e-12:
        rho = 0.0
    else:
        excess = 1 / math.cos(half) - 1  # the vertex's distance from the arc, per unit radius
        rho = tol / excess if excess > 0 else math.inf
    return min(rho, d_fit / math.tan(half))


def polyline(points: np.ndarray, source: str = "polyline", corner_tol_m: float = DEFAULT_CORNER_TOL_M) -> Contour:
    """Straight pieces through points (N, 2), shifted so that the first is (0, 0),
    with every corner rounded by a circular arc.

    A corner cannot be followed at a speed above zero within any acceleration
    limit, so each one is replaced by the tangent arc that passes within
    corner_tol_m of the vertex, made smaller where it would not fit (its
    tangent points stay within half of each neighbouring piece).
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
        raise InputError(f"{source}: a polyline needs at least 2 points (x, y)")
    if not np.all(np.isfinite(pts)):
        raise InputError(f"{source}: every coordinate must be finite")
    if not (math.isfinite(corner_tol_m) and corner_tol_m >= 0):
        raise InputError(f"--corner-tolerance must be a finite length >= 0 (m), got {corner_tol_m!r}")
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0))
        raise InputError(
            f"{source}: point {i + 2} repeats point {i + 1} ({pts[i][0]}, {pts[i][1]}); remove the duplicate"
        )
    rel = pts - pts[0]
    dirs = np.diff(rel, axis=0) / steps[:, None]
    # tangent length cut from each end of each straight piece by the fillets
    cut = np.zeros((len(steps), 2))
    arcs: list[Arc | None] = []
    for i in range(1, len(rel) - 1):
        u1, u2 = dirs[i - 1], dirs[i]
        cross = u1[0] * u2[1] - u1[1] * u2[0]
        theta = math.atan2(abs(cross), float(u1 @ u2))  # turning angle, 0 .. pi
        if theta < 1e-12 or corner_tol_m == 0:
            arcs.append(None)
            continue
        half = theta / 2
        rho = fillet_radius(theta, corner_tol_m, 0.5 * min(steps[i - 1], steps[i]))
        d = rho * math.tan(half)
        start = rel[i] - d * u1
        normal = np.array([-u1[1], u1[0]]) * (1.0 if cross > 0 else -1.0)
        center = start + rho * normal
        th0 = math.atan2(start[1] - center[1], start[0] - center[0])
        arcs.append(Arc(tuple(center), rho, th0, theta if cross > 0 else -theta))
        cut[i - 1, 1], cut[i, 0] = d, d
    pieces: list[Line | Arc] = []
    for i in range(len(steps)):
        a = rel[i] + cut[i, 0] * dirs[i]
        b = rel[i + 1] - cut[i, 1] * dirs[i]
        if np.linalg.norm(b - a) > 1e-15:
            pieces.append(Line(tuple(a), tuple(b)))
        arc = arcs[i] if i < len(arcs) else None
        if arc is not None and arc.radius > 0:
            pieces.append(arc)
    return Contour(
        tuple(pieces),
        {"kind": "polyline", "source": source, "corner_tol_m": corner_tol_m, "points_m": rel.tolist()},
    )


# A CSV contour's points: within +-MAX_COORD_M of the origin (the arms reach
# about 0.5 m; a larger number is a unit mistake), and at least MIN_STEP_M
# apart (closer points are a repeat: the protocol resolves 0.35 um).
MAX_COORD_M = 10.0
MIN_STEP_M = 1e-9


def from_spec(spec: dict[str, Any]) -> Contour:
    """Rebuild a contour from the spec stored in a plan's metadata."""
    kind = spec.get("kind")
    if kind == "s-curve":
        return s_curve(spec["radius_m"])
    if kind == "circle":
        return circle(spec["radius_m"])
    if kind == "line":
        return line(spec["length_m"])
    if kind == "polyline":
        return polyline(np.array(spec["points_m"]), spec.get("source", "polyline"),
                        spec.get("corner_tol_m", DEFAULT_CORNER_TOL_M))
    if kind == "pieces":
        return _from_pieces_spec(spec)
    raise InputError(f"unknown contour kind {kind!r} in the plan's metadata")


def piece_from_dict(d: dict[str, Any]) -> Piece:
    """A piece from its `to_dict()` form (refused with InputError when malformed)."""
    if not isinstance(d, dict):
        raise InputError(f"a contour piece must be a table, got {d!r}"[:200])
    kind = d.get("kind")

    def num(key: str) -> float:
        v = d.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"contour piece {kind}: {key!r} must be a finite number, got {v!r}"[:200])
        return float(v)

    def pt(key: str) -> tuple[float, float]:
        v = d.get(key)
        if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
            raise InputError(f"contour piece {kind}: {key!r} must be a point [x, y], got {v!r}"[:200])
        return float(v[0]), float(v[1])

    if kind == "line":
        ln = Line(pt("p0"), pt("p1"))
        if not ln.length > 0:
            raise InputError("contour piece line: p0 and p1 must differ")
        return ln
    if kind == "arc":
        arc = Arc(pt("center"), num("radius"), num("theta0"), num("sweep"))
        if not (arc.radius > 0 and arc.sweep != 0):
            raise InputError("contour piece arc: radius must be > 0 and sweep not 0")
        return arc
    if kind == "curve":
        knots, coefs, degree = d.get("knots"), d.get("coefs"), d.get("degree")
        if not (isinstance(knots, list) and isinstance(coefs, list) and isinstance(degree, int)):
            raise InputError("contour piece curve: needs knots (list), coefs (list of [x, y]) and degree")
        try:
            t = tuple(float(x) for x in knots)
            c = tuple((float(x), float(y)) for x, y in coefs)
        except (TypeError, ValueError):
            raise InputError("contour piece curve: knots must be numbers and coefs [x, y] pairs") from None
        return Curve(t, c, degree, num("u0"), num("u1"))
    raise InputError(f"unknown contour piece kind {kind!r}")


def _from_pieces_spec(spec: dict[str, Any]) -> Contour:
    raw = spec.get("pieces")
    if not isinstance(raw, list) or not raw:
        raise InputError("a 'pieces' contour needs a non-empty list 'pieces'")
    pieces = tuple(piece_from_dict(d) for d in raw)
    stops = spec.get("stops_m", [])
    if not isinstance(stops, list) or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in stops):
        raise InputError("'stops_m' must be a list of arc lengths (m)")
    c = Contour(pieces, spec, tuple(float(x) for x in stops))
    if any(not (0 < x < c.length) for x in c.stops) or any(b <= a for a, b in zip(c.stops, c.stops[1:])):
        raise InputError("'stops_m' must be increasing arc lengths strictly inside the contour")
    return c


def _check_size(v: float, what: str) -> None:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise InputError(f"{what} must be a finite length > 0 (m), got {v!r}")
