"""Contours in the relative coordinates of eq. (5), parameterised by arc length.

A contour is a chain of pieces (straight lines and circular arcs), so that
positions along it and the normal distance of any point to it are exact: the
distance is the independent oracle for the contour error.

Every contour starts at (0, 0); the planner places it where the cell's tools
start (only the contour's shape and size matter).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .errors import InputError


@dataclass(frozen=True)
class Line:
    p0: tuple[float, float]
    p1: tuple[float, float]

    @property
    def length(self) -> float:
        return math.dist(self.p0, self.p1)

    def point(self, s: np.ndarray) -> np.ndarray:
        u = (np.asarray(self.p1) - np.asarray(self.p0)) / self.length
        return np.asarray(self.p0) + s[:, None] * u

    def distance(self, pts: np.ndarray) -> np.ndarray:
        a, b = np.asarray(self.p0), np.asarray(self.p1)
        d = b - a
        t = np.clip(((pts - a) @ d) / (d @ d), 0.0, 1.0)
        return np.linalg.norm(pts - (a + t[:, None] * d), axis=1)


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


@dataclass(frozen=True)
class Contour:
    """A chain of pieces; s is the arc length from the start (m)."""

    pieces: tuple[Line | Arc, ...]
    spec: dict[str, Any]  # how it was made, for the plan's metadata

    @property
    def length(self) -> float:
        return float(sum(p.length for p in self.pieces))

    def points(self, s) -> np.ndarray:
        """(N, 2) positions at arc lengths s (clipped to [0, length])."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        out = np.empty((s.size, 2))
        bounds = np.cumsum([0.0] + [p.length for p in self.pieces])
        idx = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, len(self.pieces) - 1)
        for i, piece in enumerate(self.pieces):
            m = idx == i
            if np.any(m):
                out[m] = piece.point(s[m] - bounds[i])
        return out

    def distance(self, pts) -> np.ndarray:
        """(N,) normal distance of points (N, 2) to the contour (m)."""
        pts = np.atleast_2d(np.asarray(pts, dtype=float))
        d = np.full(len(pts), np.inf)
        for piece in self.pieces:
            d = np.minimum(d, piece.distance(pts))
        return d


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
        rho = corner_tol_m / (1 / math.cos(half) - 1) if half < math.pi / 2 - 1e-12 else 0.0
        d_fit = 0.5 * min(steps[i - 1], steps[i])
        rho = min(rho, d_fit / math.tan(half))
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
        if i < len(arcs) and arcs[i] is not None and arcs[i].radius > 0:
            pieces.append(arcs[i])
    return Contour(
        tuple(pieces),
        {"kind": "polyline", "source": source, "corner_tol_m": corner_tol_m, "points_m": rel.tolist()},
    )


# A CSV contour's points: within +-MAX_COORD_M of the origin (the arms reach
# about 0.5 m; a larger number is a unit mistake), and at least MIN_STEP_M
# apart (closer points are a repeat: the protocol resolves 0.35 um).
MAX_COORD_M = 10.0
MIN_STEP_M = 1e-9


def read_contour_csv(path: str | Path, corner_tol_m: float = DEFAULT_CORNER_TOL_M) -> Contour:
    """A polyline from a CSV file with header `x,y` (metres), first row = start.

    Blank lines are skipped and a UTF-8 byte-order mark is allowed. Refused,
    naming the line: a wrong header or column count, a value that is not a
    finite number or lies beyond +-10 m, a point within 1 nm of the previous
    one, and a point that turns straight back (a 180 degree corner, which no
    arc can round).
    """
    p = Path(path)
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
                    x, y = float(row[0]), float(row[1])
                except ValueError:
                    raise InputError(f"{p}: line {line_no}: not a number: {','.join(row)!r}") from None
                if not (math.isfinite(x) and math.isfinite(y)):
                    raise InputError(f"{p}: line {line_no}: coordinates must be finite, got {','.join(row)!r}")
                if abs(x) > MAX_COORD_M or abs(y) > MAX_COORD_M:
                    raise InputError(f"{p}: line {line_no}: coordinates must be within +-{MAX_COORD_M:g} m "
                                     f"(they are metres), got {','.join(row)!r}")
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
    return polyline(np.array(rows), str(p), corner_tol_m)


def _turns_back(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> bool:
    """True if the polyline a -> b -> c reverses at b (a turn within 1e-9 rad of 180 degrees)."""
    u = (b[0] - a[0], b[1] - a[1])
    v = (c[0] - b[0], c[1] - b[1])
    cross = u[0] * v[1] - u[1] * v[0]
    dot = u[0] * v[0] + u[1] * v[1]
    return math.atan2(abs(cross), dot) > math.pi - 1e-9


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
        return polyline(np.array(spec["points_m"]), spec.get("source", "polyline"), spec.get("corner_tol_m", DEFAULT_CORNER_TOL_M))
    raise InputError(f"unknown contour kind {kind!r} in the plan's metadata")


def make(name: str, radius: float = 0.01, length: float = 0.04, corner_tol_m: float = DEFAULT_CORNER_TOL_M) -> Contour:
    """A contour by CLI name: s-curve, circle, line, or a CSV file path."""
    if name == "s-curve":
        return s_curve(radius)
    if name == "circle":
        return circle(radius)
    if name == "line":
        return line(length)
    if name.lower().endswith(".csv") or Path(name).exists():
        return read_contour_csv(name, corner_tol_m)
    raise InputError(f"--contour: unknown contour {name!r}; use s-curve, circle, line or a CSV file path")


def _check_size(v: float, what: str) -> None:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise InputError(f"{what} must be a finite length > 0 (m), got {v!r}")
