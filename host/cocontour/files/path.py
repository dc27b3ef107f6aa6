"""From the pieces a reader found to one contour (`build_path`): chaining, snapping and the joins.

The readers (contour_file.py for CSV, dxf.py, svg.py) hand over `Chain`s:
consecutive pieces of one entity, subpath or file, in metres.

1. **Chaining.** Entities (DXF) and subpaths (SVG) whose ends meet within
   `JOIN_TOL_M` (1e-7 m, after units) form one path, each entity turned as
   needed; the path runs in the direction of its first entity in file order
   (an open path starts at the end that direction leads away from; a closed
   one at that entity's start). Several disjoint paths are refused, listed,
   unless `--path N` picks one; a point where three or more ends meet is
   refused. The contour is shifted so that it starts at (0, 0).
2. **Dense polylines are curves** (fit.py).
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

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core import contour as geo
from ..core.contour import Arc, Contour, Line, Piece, fillet_radius, segment_distance
from ..core.curve import Curve, bezier
from ..core.errors import InputError
from .contour_options import JOIN_TOL_M, SMOOTH_RAD, ContourOptions
from .fit import curves_from_runs


@dataclass
class Chain:
    """Consecutive pieces from one entity / subpath / file, in file coordinates scaled to metres."""

    pieces: list[Piece]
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


def piece_counts(pieces: list[Piece] | tuple[Piece, ...]) -> dict[str, int]:
    """How many lines, arcs and curves."""
    counts = {"line": 0, "arc": 0, "curve": 0}
    for q in pieces:
        counts["line" if isinstance(q, Line) else "arc" if isinstance(q, Arc) else "curve"] += 1
    return counts


def _start(p: Piece) -> np.ndarray:
    if isinstance(p, Line):
        return np.asarray(p.p0, dtype=float)
    if isinstance(p, Arc):
        return np.asarray(p.center) + p.radius * np.array([math.cos(p.theta0), math.sin(p.theta0)])
    return p.at_param(p.domain[0])[0]


def _end(p: Piece) -> np.ndarray:
    if isinstance(p, Line):
        return np.asarray(p.p1, dtype=float)
    if isinstance(p, Arc):
        th = p.theta0 + p.sweep
        return np.asarray(p.center) + p.radius * np.array([math.cos(th), math.sin(th)])
    return p.at_param(p.domain[1])[0]


def _reverse(p: Piece) -> Piece:
    if isinstance(p, Line):
        return Line(p.p1, p.p0)
    if isinstance(p, Arc):
        return Arc(p.center, p.radius, p.theta0 + p.sweep, -p.sweep)
    a, b = p.domain
    t = np.asarray(p.knots)
    c0 = t[0] + t[-1]
    return Curve(tuple((c0 - t[::-1]).tolist()), tuple(reversed(p.coefs)), p.degree, c0 - b, c0 - a)


def _move(p: Piece, off: np.ndarray) -> Piece:
    """The piece translated by -off."""
    if isinstance(p, Line):
        return Line(tuple(np.asarray(p.p0) - off), tuple(np.asarray(p.p1) - off))
    if isinstance(p, Arc):
        return Arc(tuple(np.asarray(p.center) - off), p.radius, p.theta0, p.sweep)
    return Curve(p.knots, tuple(map(tuple, (np.asarray(p.coefs) - off).tolist())), p.degree, p.u0, p.u1)


def _fmt_pt(p: np.ndarray) -> str:
    return f"({p[0] * 1e3:.6g}, {p[1] * 1e3:.6g}) mm"


def check_file(path: str | Path, what: str) -> Path:
    """The path of a contour file that exists and is not empty (what: what it must hold, for the message)."""
    p = Path(path)
    try:
        size = p.stat().st_size
    except OSError as err:
        raise InputError(f"{p}: cannot read the contour file: {err.strerror}") from err
    if size == 0:
        raise InputError(f"{p}: the file is empty; it needs {what}")
    return p


def check_finite(p: Path, label: str, *arrays: Any) -> None:
    """Refuse (InputError, naming the file and the entity) coordinates that are not finite."""
    for a in arrays:
        if not np.all(np.isfinite(np.asarray(a, dtype=float))):
            raise InputError(f"{p}: {label}: coordinates must be finite numbers")


def _chain_paths(chains: list[Chain], where: str) -> list[list[tuple[Chain, bool]]]:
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
    for m in members.values():
        if len(m) > 2:
            names = ", ".join(chains[i // 2].label for i in m[:6])
            raise InputError(f"{where}: {len(m)} ends meet at {_fmt_pt(ends[m[0]])} ({names}): a contour must not "
                             "branch; remove the extra entities or move them apart")
    # walk: each path from its first chain in file order, forward, then (if not closed) backward
    done = [False] * n
    paths: list[list[tuple[Chain, bool]]] = []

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
            nxt = other(cur)
            if nxt is None:
                break
            done[nxt // 2] = True
            fwd.append((nxt // 2, nxt % 2 == 1))  # arriving at its end: it runs reversed
            cur = nxt - 1 if nxt % 2 == 1 else nxt + 1
        back: list[tuple[int, bool]] = []
        if node[cur] != node[2 * first]:  # open: extend backward from the first chain's start
            cur = 2 * first
            while True:
                nxt = other(cur)
                if nxt is None:
                    break
                done[nxt // 2] = True
                back.append((nxt // 2, nxt % 2 == 0))  # it must end here: arriving at its start, reversed
                cur = nxt + 1 if nxt % 2 == 0 else nxt - 1
        seq = list(reversed(back)) + fwd
        paths.append([(chains[ci], rev) for ci, rev in seq])
    return paths


def _path_label(path: list[tuple[Chain, bool]]) -> tuple[str, np.ndarray, float]:
    """(description, start point, length) of a chained path, for listing several."""
    pieces = [q for ch, _ in path for q in ch.pieces]
    counts = piece_counts(pieces)
    first, rev = path[0]
    start = first.end if rev else first.start
    last, lrev = path[-1]
    end = last.start if lrev else last.end
    closed = np.linalg.norm(end - start) <= JOIN_TOL_M
    what = ", ".join(f"{n} {k}{'s' if n != 1 else ''}" for k, n in counts.items() if n)
    length = float(sum(q.length for q in pieces))
    return f"{'closed' if closed else 'open'}, {what}, from {first.label}", start, length


def build_path(source: str, chains: list[Chain], opts: ContourOptions, info: dict[str, Any]) -> Contour:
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
    pieces: list[Piece] = []
    where: list[str] = []
    dense_ok: list[bool] = []
    points = 0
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
    if extent > geo.MAX_COORD_M:
        raise InputError(f"{source}: the contour spans {extent:.3g} m from its start ({info['units']} from "
                         f"{info['units_from']}); the arms reach about 0.5 m: check the units (--units)")
    pieces, where, fits = curves_from_runs(pieces, where, dense_ok, opts, source)
    pieces, stops, joins = _joins(pieces, where, closed, opts, source)
    counts = piece_counts(pieces)
    summary: dict[str, Any] = {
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


def _snap(pieces: list[Piece], where: list[str], dense_ok: list[bool],
          closed: bool) -> tuple[list[Piece], list[str], list[bool]]:
    """Make consecutive pieces meet exactly where a line can move its end; drop pieces of no length."""
    out: list[Piece] = []
    ow: list[str] = []
    od: list[bool] = []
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


def _ends(q: Piece) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(point, tangent, curvature vector) at the start and at the end of a piece."""
    p, t, k = q.derivatives(np.array([0.0, q.length]))
    return (p[0], t[0], k[0]), (p[1], t[1], k[1])


def _turn(t1: np.ndarray, t2: np.ndarray) -> tuple[float, float]:
    cross = float(t1[0] * t2[1] - t1[1] * t2[0])
    return math.atan2(abs(cross), float(t1 @ t2)), cross


def _joins(pieces: list[Piece], where: list[str], closed: bool, opts: ContourOptions,
           source: str) -> tuple[list[Piece], list[float], dict[str, int]]:
    """Corners and kinks at the joins rounded, blended or kept as stops (module docstring, step 3)."""
    n = len(pieces)
    corner = math.radians(opts.corner_angle_deg)
    ends = [_ends(q) for q in pieces]
    trim = [[0.0, 0.0] for _ in range(n)]
    blends: dict[int, Piece] = {}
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
    out: list[Piece] = []
    stops_idx: list[int] = []
    for i, q in enumerate(pieces):
        kept = _trim(q, trim[i][0], trim[i][1])
        if kept is not None:
            out.append(kept)
        if i in blends:
            out.append(blends[i])
        if i in stop_after:
            stops_idx.append(len(out))
    bounds = np.cumsum([0.0] + [q.length for q in out])
    stops = [float(bounds[k]) for k in stops_idx if 0 < bounds[k] < bounds[-1]]
    return out, stops, stats


def _fillet(v: np.ndarray, u1: np.ndarray, u2: np.ndarray, d_fit: float, tol: float) -> tuple[float, Arc | None]:
    """The tangent arc between two lines meeting at v (directions u1, u2) that passes within tol of v,
    made smaller where its tangent points would go beyond d_fit along either line: (d, arc)."""
    cross = u1[0] * u2[1] - u1[1] * u2[0]
    theta = math.atan2(abs(cross), float(u1 @ u2))
    half = theta / 2
    rho = fillet_radius(theta, tol, d_fit)
    if rho <= 0:
        return 0.0, None
    d = rho * math.tan(half)
    start = v - d * u1
    normal = np.array([-u1[1], u1[0]]) * (1.0 if cross > 0 else -1.0)
    center = start + rho * normal
    th0 = math.atan2(start[1] - center[1], start[0] - center[0])
    return d, Arc(tuple(center), rho, th0, theta if cross > 0 else -theta)


def _quintic(A: np.ndarray, TA: np.ndarray, KA: np.ndarray, B: np.ndarray, TB: np.ndarray,
             KB: np.ndarray) -> np.ndarray:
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


def _blend(a: Piece, b: Piece, v: np.ndarray, tol: float) -> tuple[float, Curve]:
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


def _trim(q: Piece, d0: float, d1: float) -> Piece | None:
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
