"""Dense polylines are curves: the rule that tells samples of a smooth curve from lines and corners
(`dense_groups`), and the quintic B-spline fit of those samples (`fit_curve`).

A vertex of a run of straight segments whose turning angle exceeds the
corner angle is a corner; corners split the segments into runs. In a run, a
segment longer than `LONG_SEGMENT_RATIO` (4) times the run's median segment
is a straight line (a polygon's side, or the flat next to a sampled arc);
the other segments, in groups of at least `MIN_CURVE_SEGMENTS` (6)
consecutive ones, are samples of a smooth curve and are fitted by a quintic
B-spline (C4, so curvature and its rate are continuous) through both end
points exactly and within the fit tolerance of every point (checked
afterwards by the exact distance). Shorter groups stay exact lines. So a
5-point square or a star keeps its lines, a 721-point circle becomes one
curve. Curves a file gives that have no exact B-spline form (ellipses,
rational splines, elliptical arcs) are fitted the same way, tighter
(`sampled_curve`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.contour import Line, Piece
from ..core.curve import Curve
from ..core.errors import InputError
from .contour_options import SMOOTH_RAD, ContourOptions

MIN_CURVE_SEGMENTS = 6
LONG_SEGMENT_RATIO = 4.0
# Corners of a polyline are judged over this many fit tolerances before and after a vertex
CORNER_WINDOW = 20.0
# Curves that cannot be represented exactly (ellipses, rational splines) are
# fitted this much tighter than the fit tolerance.
EXACT_FIT_SHARE = 0.01


def sampled_curve(pts: np.ndarray, opts: ContourOptions, p: Path, label: str,
                  tangents: Sequence[np.ndarray] | None = None) -> Curve:
    """A curve through dense samples of an exact curve that has no exact B-spline form, with the
    exact curve's end tangents (directions) so that it joins its neighbours as smoothly as it did."""
    tol = max(opts.fit_tol_m * EXACT_FIT_SHARE, 1e-10)
    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-13]
    curve, _ = fit_curve(pts[keep], tol, f"{p}: {label}", exact=True, tangents=tangents)
    return curve


def fit_curve(pts: np.ndarray, tol: float, where: str, exact: bool = False,
              tangents: Sequence[np.ndarray] | None = None) -> tuple[Curve, float]:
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


def curves_from_runs(pieces: list[Piece], where: list[str], dense_ok: list[bool], opts: ContourOptions,
                     source: str) -> tuple[list[Piece], list[str], list[tuple[int, float]]]:
    """Runs of lines that sample a smooth curve, fitted (see the module docstring); dense_ok[i]: piece i
    may be such a sample (it came from a polyline).

    Returns the pieces, their labels, and (points, largest distance) of every fit."""
    out: list[Piece] = []
    ow: list[str] = []
    fits: list[tuple[int, float]] = []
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
        run = [q for q in pieces[i:j] if isinstance(q, Line)]  # all of them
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

