"""Contours in the relative coordinates of eq. (5), parameterised by arc length.

A contour is a chain of pieces: straight lines, circular arcs and smooth
curves (polynomial B-splines, `Curve`, used by arc length through an
arc-length table), so that positions along it and the normal distance of any
point to it are exact (to ~1e-12 m on curves): the distance is the
independent oracle for the contour error. Every piece gives its position,
unit tangent dp/ds and curvature vector d2p/ds2 (`derivatives`); `Contour`
evaluates them, and the distance, vectorised across pieces (lines and arcs
as arrays, curves as one table of polynomial spans; the distance prefiltered
by bounding boxes), so that contours of thousands of pieces stay fast.
A contour may keep sharp corners where the motion must stop (`stops`).

Every contour starts at (0, 0); the planner places it where the cell's tools
start (only the contour's shape and size matter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from .errors import InputError


# Gauss-Legendre nodes and weights on [-1, 1] for the arc length of curves
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_TINY_SPEED = 1e-300


def _line_eval(p0: np.ndarray, u: np.ndarray, s: np.ndarray):
    """Position, unit tangent and d2p/ds2 on lines from p0 (n, 2) along unit u (n, 2) at arc lengths s (n,)."""
    return p0 + s[:, None] * u, u + 0.0 * s[:, None], np.zeros((len(s), 2))


def _arc_eval(center: np.ndarray, radius: np.ndarray, theta0: np.ndarray, sg: np.ndarray, s: np.ndarray):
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


# --------------------------------------------------------------------------- smooth curves


def _poly_mul_linear(poly: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """poly (..., m) power coefficients times (a + b tau), a and b broadcast against poly[..., 0]."""
    out = np.zeros(poly.shape[:-1] + (poly.shape[-1] + 1,))
    out[..., :-1] += a[..., None] * poly
    out[..., 1:] += b[..., None] * poly
    return out


def bspline_spans(knots: np.ndarray, coefs: np.ndarray, degree: int, u0: float, u1: float):
    """The B-spline (knots, coefs (n, 2), degree) on [u0, u1] as polynomial spans.

    Returns breaks (S + 1,) and power coefficients (S, degree + 1, 2) such that on
    [breaks[i], breaks[i + 1]] the curve is sum_j coef[i, j] tau^j with tau the
    span's own parameter in [0, 1] (Cox-de Boor recursion on polynomials).
    """
    t, c, k = knots, coefs, degree
    inner = t[(t > u0) & (t < u1)]
    breaks = np.unique(np.concatenate([[u0], inner, [u1]]))
    a, b = breaks[:-1], breaks[1:]
    h = b - a
    n = len(c)
    # knot span index i with t[i] <= a < t[i + 1], within the valid range k .. n - 1
    idx = np.clip(np.searchsorted(t, a, side="right") - 1, k, n - 1)
    S = len(a)
    # basis[:, r, :] = power coefficients (in tau) of N_{idx - p + r, p}
    basis = np.ones((S, 1, 1))
    for p in range(1, k + 1):
        new = np.zeros((S, p + 1, p + 1))
        for r in range(p + 1):
            j = idx - p + r  # N_{j, p} = w_{j, p} N_{j, p-1} + (1 - w_{j+1, p}) N_{j+1, p-1}
            if r >= 1:  # N_{j, p-1} is basis[:, r - 1]
                den = t[j + p] - t[j]
                safe = np.where(den > 0, den, 1.0)
                alpha = np.where(den > 0, (a - t[j]) / safe, 0.0)
                beta = np.where(den > 0, h / safe, 0.0)
                new[:, r, :] += _poly_mul_linear(basis[:, r - 1, :], alpha, beta)[:, : p + 1]
            if r <= p - 1:  # N_{j+1, p-1} is basis[:, r]
                den = t[j + p + 1] - t[j + 1]
                safe = np.where(den > 0, den, 1.0)
                alpha = np.where(den > 0, (t[j + p + 1] - a) / safe, 0.0)
                beta = np.where(den > 0, -h / safe, 0.0)
                new[:, r, :] += _poly_mul_linear(basis[:, r, :], alpha, beta)[:, : p + 1]
        basis = new
    ctrl = c[idx[:, None] - k + np.arange(k + 1)[None, :]]  # (S, k + 1, 2)
    poly = np.einsum("srj,srd->sjd", basis, ctrl)
    return breaks, poly


def _horner(coef: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """coef (n, m, 2) power coefficients, tau (n,) or (n, q) -> (n, 2) or (n, q, 2)."""
    squeeze = tau.ndim == 1
    tt = tau[:, None] if squeeze else tau
    out = np.broadcast_to(coef[:, None, -1, :], tt.shape + (2,)).copy()
    for j in range(coef.shape[1] - 2, -1, -1):
        out = out * tt[..., None] + coef[:, None, j, :]
    return out[:, 0] if squeeze else out


def _derivative_coefs(poly: np.ndarray) -> np.ndarray:
    """Power coefficients of d/dtau (keeps at least one column)."""
    m = poly.shape[1]
    if m == 1:
        return np.zeros_like(poly)
    return poly[:, 1:] * np.arange(1, m)[None, :, None]


def _pad(poly: np.ndarray, m: int) -> np.ndarray:
    if poly.shape[1] >= m:
        return poly
    return np.concatenate([poly, np.zeros((poly.shape[0], m - poly.shape[1], 2))], axis=1)


def _hv(cT: np.ndarray, si: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Component-major Horner: cT (m, 2, S) coefficients, spans si (n,), tau (n,) or (q, n)
    -> (2, n) or (2, q, n)."""
    g = cT[:, :, si]
    if tau.ndim == 2:
        g = g[:, :, None, :]
    out = np.empty((2,) + tau.shape)
    out[...] = g[-1]
    for j in range(cT.shape[0] - 2, -1, -1):
        out *= tau
        out += g[j]
    return out


_CHUNK = 4096  # samples per step of the vectorised curve evaluation (keeps the temporaries in cache)


@dataclass
class _SpanTable:
    """A chain of polynomial spans with an arc-length table (one Curve, or every Curve of a contour).

    Sub-interval m lies in span si[m], between span parameters t0[m] and t1[m]; s0[m] is
    the arc length at its start (along its own curve) and ln[m] its length.
    """

    p: np.ndarray  # (S, K + 1, 2) power coefficients of each span in tau in [0, 1]
    si: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    s0: np.ndarray
    ln: np.ndarray
    v0: np.ndarray  # |dp/dtau| at t0, t1
    v1: np.ndarray
    newton: np.ndarray | None = None  # per sub-interval: the Hermite inverse is not good enough there
    dsi: np.ndarray | None = None  # the distance's parts: span, tau from, tau to
    dt0: np.ndarray | None = None
    dt1: np.ndarray | None = None

    def __post_init__(self) -> None:
        d1 = _derivative_coefs(self.p)
        d2 = _derivative_coefs(d1)
        self.pT = np.ascontiguousarray(self.p.transpose(1, 2, 0))
        self.d1T = np.ascontiguousarray(d1.transpose(1, 2, 0))
        self.d2T = np.ascontiguousarray(d2.transpose(1, 2, 0))

    def speed(self, si: np.ndarray, tau: np.ndarray) -> np.ndarray:
        d = _hv(self.d1T, si, tau)
        return np.sqrt(d[0] * d[0] + d[1] * d[1])

    def arc(self, si: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Arc length from tau a to tau b in spans si (8-point Gauss-Legendre)."""
        half = (b - a) / 2
        x = (a + b)[None, :] / 2 + _GL_X[:, None] * half[None, :]
        return half * (_GL_W @ self.speed(si, x))

    def hermite(self, m: np.ndarray, ds: np.ndarray) -> np.ndarray:
        """The cubic Hermite interpolant of tau(s) on sub-interval m at ds past its start (slopes
        ln / |p_tau| at both ends, capped where |p_tau| ~ 0)."""
        t0, t1, ln = self.t0[m], self.t1[m], self.ln[m]
        sig = np.where(ln > 0, ds / np.where(ln > 0, ln, 1.0), 0.0)
        dt = t1 - t0
        m0 = np.minimum(ln / np.maximum(self.v0[m], _TINY_SPEED), 3 * dt)
        m1 = np.minimum(ln / np.maximum(self.v1[m], _TINY_SPEED), 3 * dt)
        s2 = sig * sig
        s3 = s2 * sig
        return np.clip(t0 + (3 * s2 - 2 * s3) * dt + (s3 - 2 * s2 + sig) * m0 + (s3 - s2) * m1, t0, t1)

    def invert(self, m: np.ndarray, ds: np.ndarray) -> np.ndarray:
        """Span parameter tau at arc length ds past the start of sub-interval m.

        The table's sub-intervals are fine enough for the Hermite interpolant to be within
        2e-13 m (checked where it is built); where that could not be had (`newton`), Newton
        steps on the quadrature follow."""
        if len(m) > _CHUNK:
            return np.concatenate([self.invert(m[i : i + _CHUNK], ds[i : i + _CHUNK])
                                   for i in range(0, len(m), _CHUNK)])
        ds = np.clip(ds, 0.0, self.ln[m])
        tau = self.hermite(m, ds)
        act = np.flatnonzero(self.newton[m]) if self.newton is not None else np.arange(len(m))
        for _ in range(12):
            if act.size == 0:
                break
            mm = m[act]
            a = self.si[mm]
            g = self.arc(a, self.t0[mm], tau[act]) - ds[act]
            v = self.speed(a, tau[act])
            new = np.clip(tau[act] - g / np.maximum(v, _TINY_SPEED), self.t0[mm], self.t1[mm])
            step = np.abs(new - tau[act]) * v
            tau[act] = new
            act = act[step > 1e-9 * self.ln[mm] + 1e-16]
        return tau

    def position(self, si: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """(n, 2) positions at span parameters tau in spans si."""
        return _hv(self.pT, si, tau).T

    def frame(self, si: np.ndarray, tau: np.ndarray):
        """(p, dp/ds, d2p/ds2), each (n, 2), at span parameters tau in spans si."""
        p = _hv(self.pT, si, tau).T
        pt = _hv(self.d1T, si, tau).T
        ptt = _hv(self.d2T, si, tau).T
        v = np.linalg.norm(pt, axis=1)
        vs = np.maximum(v, _TINY_SPEED)
        tan = pt / vs[:, None]
        zero = v <= _TINY_SPEED  # a stationary point: the direction of the second derivative
        if np.any(zero):
            tan[zero] = ptt[zero] / np.maximum(np.linalg.norm(ptt[zero], axis=1), _TINY_SPEED)[:, None]
        normal_acc = ptt - np.sum(ptt * tan, axis=1)[:, None] * tan
        return p, tan, normal_acc / (vs * vs)[:, None]


def _split(si: np.ndarray, t0: np.ndarray, t1: np.ndarray, bad: np.ndarray):
    """The sub-intervals with the bad ones halved, in order."""
    mid = (t0 + t1) / 2
    keep = ~bad
    si = np.concatenate([si[keep], si[bad], si[bad]])
    nt0 = np.concatenate([t0[keep], t0[bad], mid[bad]])
    nt1 = np.concatenate([t1[keep], mid[bad], t1[bad]])
    order = np.lexsort((nt0, si))
    return si[order], nt0[order], nt1[order]


def _turning(tab: _SpanTable, si: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """How far the tangent turns over each sub-interval (rad, 8-point Gauss-Legendre of |curvature| ds)."""
    half = (t1 - t0) / 2
    x = (t0 + t1)[None, :] / 2 + _GL_X[:, None] * half[None, :]
    pt = _hv(tab.d1T, si, x)
    ptt = _hv(tab.d2T, si, x)
    cross = np.abs(pt[0] * ptt[1] - pt[1] * ptt[0])
    v2 = pt[0] * pt[0] + pt[1] * pt[1]
    return half * (_GL_W @ np.where(v2 > 0, cross / np.where(v2 > 0, v2, 1.0), 0.0))


def _build_table(poly: np.ndarray) -> _SpanTable:
    """Sub-intervals of the spans, fine enough for the arc-length quadrature (relative 1e-13),
    for at most pi/8 of tangent turning each, for at most 1/64 of the curve's length, and for
    s -> tau by Hermite interpolation; and coarser parts for the distance (pi/8 of turning each)."""
    S = len(poly)
    si = np.arange(S)
    t0, t1 = np.zeros(S), np.ones(S)
    tab = _SpanTable(poly, si, t0, t1, np.zeros(S + 1), np.zeros(S), np.zeros(S), np.zeros(S))
    # the distance's parts: the foot of a normal is unique enough where the tangent turns little
    dsi, dt0, dt1 = si, t0, t1
    for _ in range(40):
        bad = (_turning(tab, dsi, dt0, dt1) > math.pi / 8) & ((dt1 - dt0) > 1e-9)
        if not np.any(bad):
            break
        dsi, dt0, dt1 = _split(dsi, dt0, dt1, bad)
    si, t0, t1 = dsi, dt0, dt1
    for _ in range(40):
        mid = (t0 + t1) / 2
        full = tab.arc(si, t0, t1)
        halves = tab.arc(si, t0, mid) + tab.arc(si, mid, t1)
        total = float(np.sum(halves))
        bad = (np.abs(full - halves) > 1e-13 * halves + 1e-18) | (halves > total / 64)
        bad &= (t1 - t0) > 1e-9
        if not np.any(bad):
            break
        si, t0, t1 = _split(si, t0, t1, bad)
    # then fine enough for s -> tau by the Hermite interpolant alone: within 2e-13 m where checked
    # (a quarter, half and three quarters in), which the error's smooth shape makes the worst places
    sig = np.array([0.25, 0.5, 0.75])

    def rebuild(tab, si, t0, t1):
        """The table on these sub-intervals, and each one's worst Hermite error (m) where checked."""
        ln = tab.arc(si, t0, t1)
        tab = _SpanTable(poly, si, t0, t1, np.concatenate([[0.0], np.cumsum(ln)]), ln,
                         tab.speed(si, t0), tab.speed(si, t1))
        m = np.repeat(np.arange(len(si)), 3)
        ds = np.tile(sig, len(si)) * ln[m]
        return tab, np.abs(tab.arc(si[m], t0[m], tab.hermite(m, ds)) - ds).reshape(-1, 3).max(axis=1)

    for _ in range(16):
        tab, err = rebuild(tab, si, t0, t1)
        bad = (err > 2e-13) & ((t1 - t0) > 1e-9)
        if not np.any(bad):
            break
        si, t0, t1 = _split(si, t0, t1, bad)
    else:
        tab, err = rebuild(tab, si, t0, t1)
    tab.newton = err > 2e-13
    tab.dsi, tab.dt0, tab.dt1 = dsi, dt0, dt1
    return tab


@dataclass(frozen=True)
class Curve:
    """A smooth (non-rational, polynomial) B-spline in the plane, used by arc length.

    knots (n + degree + 1,), coefs (n, 2): a scipy/FITPACK-style B-spline
    p(u) = sum_i coefs[i] B_{i,degree}(u), taken on [u0, u1] (by default its
    whole domain [knots[degree], knots[n]]). Internally it is split into
    polynomial spans and sub-intervals with an arc-length table (8-point
    Gauss-Legendre per sub-interval, sub-intervals refined until the
    quadrature agrees with its two halves to 1e-13 relative); s -> u is a
    safeguarded Newton iteration on that table (to ~1e-14 m).
    """

    knots: tuple[float, ...]
    coefs: tuple[tuple[float, float], ...]
    degree: int
    u0: float | None = None
    u1: float | None = None

    def __post_init__(self) -> None:
        k, n = self.degree, len(self.coefs)
        if not (isinstance(k, int) and 1 <= k <= 15):
            raise InputError(f"a curve's degree must be a whole number 1 .. 15, got {k!r}")
        if n < k + 1 or len(self.knots) != n + k + 1:
            raise InputError(f"a degree-{k} curve with {n} coefficients needs {n + k + 1} knots, got {len(self.knots)}")
        t = np.asarray(self.knots, dtype=float)
        c = np.asarray(self.coefs, dtype=float)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(c)) and c.shape == (n, 2)):
            raise InputError("a curve's knots and coefficients must be finite (x, y) numbers")
        if np.any(np.diff(t) < 0):
            raise InputError("a curve's knots must not decrease")
        a, b = self.domain
        if not (t[k] <= a < b <= t[n]):
            raise InputError(f"a curve's range [{a!r}, {b!r}] must lie within its knots' [{t[k]!r}, {t[n]!r}]")
        object.__setattr__(self, "u0", a)  # explicit, so that equal curves compare equal
        object.__setattr__(self, "u1", b)

    @property
    def domain(self) -> tuple[float, float]:
        k, n = self.degree, len(self.coefs)
        a = float(self.knots[k]) if self.u0 is None else float(self.u0)
        b = float(self.knots[n]) if self.u1 is None else float(self.u1)
        return a, b

    @cached_property
    def spans(self) -> tuple[np.ndarray, np.ndarray]:
        """(breaks (S + 1,), power coefficients (S, degree + 1, 2)), see `bspline_spans`."""
        a, b = self.domain
        return bspline_spans(np.asarray(self.knots, dtype=float), np.asarray(self.coefs, dtype=float),
                             self.degree, a, b)

    @cached_property
    def table(self) -> _SpanTable:
        return _build_table(self.spans[1])

    @cached_property
    def length(self) -> float:
        return float(self.table.s0[-1])

    def _locate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tab = self.table
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        m = np.clip(np.searchsorted(tab.s0, s, side="right") - 1, 0, len(tab.ln) - 1)
        return tab.si[m], tab.invert(m, s - tab.s0[m])

    def param(self, s) -> np.ndarray:
        """The B-spline parameter u at arc lengths s."""
        si, tau = self._locate(s)
        br = self.spans[0]
        return br[si] + tau * (br[si + 1] - br[si])

    def point(self, s) -> np.ndarray:
        si, tau = self._locate(s)
        return self.table.position(si, tau)

    def derivatives(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, dp/ds, d2p/ds2), each (n, 2), at arc lengths s from the curve's start (clipped)."""
        si, tau = self._locate(s)
        return _chunked_frame(self.table, si, tau)

    def at_param(self, u) -> np.ndarray:
        """(n, 2) positions at B-spline parameters u (within the curve's range)."""
        u = np.atleast_1d(np.asarray(u, dtype=float))
        br, poly = self.spans
        i = np.clip(np.searchsorted(br, u, side="right") - 1, 0, len(br) - 2)
        return _horner(poly[i], (u - br[i]) / (br[i + 1] - br[i]))

    def distance(self, pts) -> np.ndarray:
        return Contour((self,), {}).distance(pts)

    def trimmed(self, u0: float, u1: float) -> Curve:
        return Curve(self.knots, self.coefs, self.degree, float(u0), float(u1))

    def to_dict(self) -> dict[str, Any]:
        a, b = self.domain
        return {"kind": "curve", "degree": int(self.degree), "knots": [float(v) for v in self.knots],
                "coefs": [[float(x), float(y)] for x, y in self.coefs], "u0": a, "u1": b}


def bezier(ctrl) -> Curve:
    """The Bézier curve of control points ctrl ((degree + 1, 2)), as a Curve on [0, 1]."""
    c = np.asarray(ctrl, dtype=float)
    k = len(c) - 1
    return Curve(tuple([0.0] * (k + 1) + [1.0] * (k + 1)), tuple(map(tuple, c.tolist())), k)


def _bezier_hull(poly: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding boxes (lo, hi), each (M, 2), of polynomials poly (M, m, 2) on tau in [t0, t1]:
    those of their Bézier control points (the convex hull property)."""
    M, m, _ = poly.shape
    n = m - 1
    dt = t1 - t0
    # power coefficients in sigma, tau = t0 + dt sigma
    q = np.zeros_like(poly)
    for j in range(m):
        for i in range(j + 1):
            q[:, i] += math.comb(j, i) * (t0 ** (j - i) * dt**i)[:, None] * poly[:, j]
    b = np.zeros_like(poly)
    for i in range(m):
        for j in range(i + 1):
            b[:, i] += (math.comb(i, j) / math.comb(n, j)) * q[:, j]
    return b.min(axis=1), b.max(axis=1)


# --------------------------------------------------------------------------- the contour


@dataclass(frozen=True)
class Contour:
    """A chain of pieces; s is the arc length from the start (m).

    stops: arc lengths strictly inside (0, length) where the contour keeps a
    sharp corner, so that the motion must come to rest there (empty: none).
    """

    pieces: tuple[Line | Arc | Curve, ...]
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
        self.tab: _SpanTable | None = None
        if curves:
            tabs = [c.table for _, c in curves]
            m = max(t.p.shape[1] for t in tabs)
            span_off = np.cumsum([0] + [len(t.p) for t in tabs])
            sub_piece = np.concatenate([np.full(len(t.ln), i) for (i, _), t in zip(curves, tabs)])
            self.tab = _SpanTable(
                np.concatenate([_pad(t.p, m) for t in tabs]),
                np.concatenate([t.si + o for t, o in zip(tabs, span_off[:-1])]),
                np.concatenate([t.t0 for t in tabs]), np.concatenate([t.t1 for t in tabs]),
                np.concatenate([t.s0[:-1] for t in tabs]), np.concatenate([t.ln for t in tabs]),
                np.concatenate([t.v0 for t in tabs]), np.concatenate([t.v1 for t in tabs]),
                np.concatenate([t.newton for t in tabs]),
                np.concatenate([t.dsi + o for t, o in zip(tabs, span_off[:-1])]),
                np.concatenate([t.dt0 for t in tabs]), np.concatenate([t.dt1 for t in tabs]),
            )
            self.part_piece = np.concatenate([np.full(len(t.dsi), i) for (i, _), t in zip(curves, tabs)])
            self.sub_piece = sub_piece
            self.sub_start = self.bounds[sub_piece] + self.tab.s0  # contour arc length at each sub-interval
            first = np.searchsorted(sub_piece, np.arange(n), side="left")
            last = np.searchsorted(sub_piece, np.arange(n), side="right") - 1
            self.sub_first, self.sub_last = first, last
        self._prims: dict[str, Any] | None = None

    # ---- evaluation

    def evaluate(self, s, side: str, frame: bool):
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        if len(s) > 4 * _CHUNK:
            parts = [self.evaluate(s[i : i + 4 * _CHUNK], side, frame) for i in range(0, len(s), 4 * _CHUNK)]
            return tuple(np.concatenate([q[j] for q in parts]) for j in range(len(parts[0])))
        idx = np.searchsorted(self.bounds, s, side="right" if side == "right" else "left") - 1
        idx = np.clip(idx, 0, len(self.kind) - 1)
        sl = np.clip(s - self.bounds[idx], 0.0, self.plen[idx])
        kind = self.kind[idx]
        pts = np.empty((len(s), 2))
        d1 = np.empty((len(s), 2)) if frame else None
        d2 = np.empty((len(s), 2)) if frame else None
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
        return (pts, d1, d2) if frame else (pts,)

    def _curve_eval(self, piece: np.ndarray, sl: np.ndarray, s: np.ndarray, frame: bool):
        tab = self.tab
        sub = np.searchsorted(self.sub_start, s, side="right") - 1
        sub = np.clip(sub, self.sub_first[piece], self.sub_last[piece])
        tau = tab.invert(sub, sl - tab.s0[sub])
        si = tab.si[sub]
        if frame:
            return _chunked_frame(tab, si, tau)
        return (tab.position(si, tau),)

    # ---- distance

    def prims(self) -> dict[str, Any]:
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
            tab = self.tab
            subs = np.flatnonzero(self.part_piece == i)  # the distance's parts of this curve
            sp, lo_t, hi_t = tab.dsi[subs], tab.dt0[subs], tab.dt1[subs]
            blo, bhi = _bezier_hull(tab.p[sp], lo_t, hi_t)
            a = tab.position(sp, lo_t)
            mid = tab.position(sp, (lo_t + hi_t) / 2)
            pieces.append(np.full(len(subs), i))
            kinds.append(np.full(len(subs), 2))
            refs.append(subs)
            lo.append(blo)
            hi.append(bhi)
            anchors.append(np.stack([a, mid], axis=1))
        order = np.lexsort((np.concatenate(refs), np.concatenate(pieces)))  # contour order
        out_kinds = [np.concatenate(kinds)[order]]
        out_refs = [np.concatenate(refs)[order]]
        out_lo, out_hi = [np.concatenate(lo)[order]], [np.concatenate(hi)[order]]
        out_anchor = [np.concatenate(anchors)[order]]
        arcs = {"center": arc_c, "radius": arc_r, "theta0": arc_t0, "sweep": arc_sw}
        kind = np.concatenate(out_kinds)
        pad = 1e-13 * max(1.0, float(np.max(np.abs(np.concatenate(out_lo + out_hi)))))
        P = len(kind)
        block = max(8, math.ceil(math.sqrt(P)))
        nb = math.ceil(P / block)
        plo = np.concatenate(out_lo) - pad
        phi = np.concatenate(out_hi) + pad
        anc = np.concatenate(out_anchor)  # (P, 2, 2)
        blo = np.full((nb, 2), np.inf)
        bhi = np.full((nb, 2), -np.inf)
        bid = np.arange(P) // block
        np.minimum.at(blo, bid, plo)
        np.maximum.at(bhi, bid, phi)
        banc = np.full((nb, 2 * block, 2), np.nan)
        slot = np.arange(P) % block
        banc[bid, 2 * slot] = anc[:, 0]
        banc[bid, 2 * slot + 1] = anc[:, 1]
        # the last block's unused anchors repeat its first one (anchors must be on the contour)
        empty = np.isnan(banc[..., 0])
        banc[empty] = np.broadcast_to(banc[:, :1], banc.shape)[empty]
        self._prims = {
            "kind": kind, "ref": np.concatenate(out_refs), "lo": plo, "hi": phi, "block": block,
            "blo": blo, "bhi": bhi, "banc": banc,
            "arc_center": arcs["center"], "arc_radius": arcs["radius"],
            "arc_theta0": arcs["theta0"], "arc_sweep": arcs["sweep"],
        }
        return self._prims

    def distance(self, pts: np.ndarray) -> np.ndarray:
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must be (N, 2), got shape {pts.shape}")
        out = np.full(len(pts), np.nan)
        ok = np.flatnonzero(np.all(np.isfinite(pts), axis=1))
        pr = self.prims()
        chunk = 2048
        for lo in range(0, len(ok), chunk):
            sel = ok[lo : lo + chunk]
            out[sel] = self._distance_chunk(pts[sel], pr)
        return out

    def _distance_chunk(self, q: np.ndarray, pr: dict[str, Any]) -> np.ndarray:
        n = len(q)
        block, P = pr["block"], len(pr["kind"])
        # 1. lower bounds to every block's box; in the nearest box, the nearest anchor's primitive
        #    and its neighbours give an upper bound (exact distances to points of the contour)
        lb_block = _box_distance(q[:, None, :], pr["blo"][None], pr["bhi"][None])  # (n, B)
        best = np.argmin(lb_block, axis=1)
        near = np.argmin(np.sum((pr["banc"][best] - q[:, None, :]) ** 2, axis=2), axis=1)
        first = best * block + near // 2
        qi = np.repeat(np.arange(n), 3)
        prim = np.clip(np.repeat(first, 3) + np.tile([-1, 0, 1], n), 0, P - 1)
        d = np.full(n, np.inf)
        self._exact(q, qi, prim, d, pr)
        slack = d * (1 + 1e-12) + 1e-15
        # 2. candidate blocks, then candidate primitives within them: exact distances
        qi, bi = np.nonzero(lb_block <= slack[:, None])
        prim = (bi[:, None] * block + np.arange(block)[None, :]).ravel()
        qi = np.repeat(qi, block)
        keep = prim < P
        qi, prim = qi[keep], prim[keep]
        keep = _box_distance(q[qi], pr["lo"][prim], pr["hi"][prim]) <= slack[qi]
        self._exact(q, qi[keep], prim[keep], d, pr)
        return d

    def _exact(self, q, qi, prim, d, pr) -> None:
        """d[qi] = min(d[qi], exact distance of q[qi] to primitives prim)."""
        kind, ref = pr["kind"][prim], pr["ref"][prim]
        for k in (0, 1, 2):
            m = kind == k
            if not np.any(m):
                continue
            qq, rr = q[qi[m]], ref[m]
            if k == 0:
                a = self.p0[rr]
                b = a + self.plen[rr][:, None] * self.u[rr]
                dk = _segment_distance(qq, a, b)
            elif k == 1:
                dk = _arc_distance(qq, pr["arc_center"][rr], pr["arc_radius"][rr], pr["arc_theta0"][rr],
                                   pr["arc_sweep"][rr])
            else:
                dk = _curve_distance(self.tab, qq, rr)
            np.minimum.at(d, qi[m], dk)


def _box_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    dx = np.maximum(np.maximum(lo[..., 0] - p[..., 0], p[..., 0] - hi[..., 0]), 0.0)
    dy = np.maximum(np.maximum(lo[..., 1] - p[..., 1], p[..., 1] - hi[..., 1]), 0.0)
    return np.hypot(dx, dy)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    dd = np.sum(d * d, axis=1)
    t = np.clip(np.sum((p - a) * d, axis=1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * d), axis=1)


def _arc_distance(p, center, radius, theta0, sweep) -> np.ndarray:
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


def _curve_distance(tab: _SpanTable, p: np.ndarray, sub: np.ndarray) -> np.ndarray:
    """Distance of points p to the curve's distance parts sub (each turning by at most pi/8): the
    nearer end, or the foot of the normal inside (a safeguarded Newton iteration on
    (c(tau) - p) . c'(tau) = 0 where that changes sign from - to +)."""
    if len(sub) > _CHUNK:
        return np.concatenate([_curve_distance(tab, p[i : i + _CHUNK], sub[i : i + _CHUNK])
                               for i in range(0, len(sub), _CHUNK)])
    si, lo, hi = tab.dsi[sub], tab.dt0[sub].copy(), tab.dt1[sub].copy()
    a = _hv(tab.pT, si, lo)
    b = _hv(tab.pT, si, hi)
    px, py = p[:, 0], p[:, 1]
    d = np.minimum(np.hypot(a[0] - px, a[1] - py), np.hypot(b[0] - px, b[1] - py))
    da, db = _hv(tab.d1T, si, lo), _hv(tab.d1T, si, hi)
    fa = (a[0] - px) * da[0] + (a[1] - py) * da[1]
    fb = (b[0] - px) * db[0] + (b[1] - py) * db[1]
    act = np.flatnonzero((fa < 0) & (fb > 0))
    if act.size == 0:
        return d
    si, lo, hi, px, py = si[act], lo[act], hi[act], px[act], py[act]
    fa, fb = fa[act], fb[act]
    x = lo - fa * (hi - lo) / (fb - fa)
    run = np.arange(len(act))
    for _ in range(60):
        xs, ss = x[run], si[run]
        c = _hv(tab.pT, ss, xs)
        ct = _hv(tab.d1T, ss, xs)
        ctt = _hv(tab.d2T, ss, xs)
        rx, ry = c[0] - px[run], c[1] - py[run]
        f = rx * ct[0] + ry * ct[1]
        fp = ct[0] * ct[0] + ct[1] * ct[1] + rx * ctt[0] + ry * ctt[1]
        lo[run] = np.where(f < 0, xs, lo[run])
        hi[run] = np.where(f >= 0, xs, hi[run])
        newton = xs - f / np.where(fp != 0, fp, 1.0)
        good = (fp > 0) & (newton >= lo[run]) & (newton <= hi[run])
        new = np.where(good, newton, (lo[run] + hi[run]) / 2)
        x[run] = new
        run = run[(np.abs(new - xs) > 1e-15) & (hi[run] - lo[run] > 1e-15)]
        if run.size == 0:
            break
    c = _hv(tab.pT, si, x)
    d[act] = np.minimum(d[act], np.hypot(c[0] - px, c[1] - py))
    return d


def _chunked_frame(tab: _SpanTable, si: np.ndarray, tau: np.ndarray):
    if len(si) <= _CHUNK:
        return tab.frame(si, tau)
    parts = [tab.frame(si[i : i + _CHUNK], tau[i : i + _CHUNK]) for i in range(0, len(si), _CHUNK)]
    return tuple(np.concatenate([q[j] for q in parts]) for j in range(3))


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
    if kind == "pieces":
        return _from_pieces_spec(spec)
    raise InputError(f"unknown contour kind {kind!r} in the plan's metadata")


def piece_from_dict(d: dict[str, Any]) -> Line | Arc | Curve:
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
        q = Line(pt("p0"), pt("p1"))
        if not q.length > 0:
            raise InputError("contour piece line: p0 and p1 must differ")
        return q
    if kind == "arc":
        q = Arc(pt("center"), num("radius"), num("theta0"), num("sweep"))
        if not (q.radius > 0 and q.sweep != 0):
            raise InputError("contour piece arc: radius must be > 0 and sweep not 0")
        return q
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
