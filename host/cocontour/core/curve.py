"""The smooth contour piece: a polynomial B-spline (`Curve`) used by arc length.

A curve is split into polynomial spans (`bspline_spans`, Cox-de Boor on
polynomials) and the spans into sub-intervals with an arc-length table
(`SpanTable`: 8-point Gauss-Legendre per sub-interval, refined until the
quadrature agrees with its two halves to 1e-13 relative); s -> tau is a cubic
Hermite interpolant on that table, with safeguarded Newton steps where that
is not good to 2e-13 m. For the exact distance the spans are cut into coarser
parts that turn by at most pi/8 each, boxed by their Bézier control points
(`bezier_hull`), and the foot of the normal in a part is found by a
safeguarded Newton iteration (`curve_distance`). `Contour` evaluates the
tables of all its curves as one (`SpanTable.concatenate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from .errors import InputError
from .nearest import BoxIndex

# Gauss-Legendre nodes and weights on [-1, 1] for the arc length of curves
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_TINY_SPEED = 1e-300
CHUNK = 4096  # samples per step of the vectorised curve evaluation (keeps the temporaries in cache)

Frame = tuple[np.ndarray, np.ndarray, np.ndarray]  # (p, dp/ds, d2p/ds2), each (n, 2)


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


@dataclass
class SpanTable:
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
    newton: np.ndarray  # per sub-interval: the Hermite inverse is not good enough there (True: Newton follows)
    dsi: np.ndarray  # the distance's parts (coarser, each turning by at most pi/8): span, tau from, tau to
    dt0: np.ndarray
    dt1: np.ndarray
    # component-major coefficients of p, dp/dtau and d2p/dtau2, (K + 1, 2, S), for `_hv`
    pT: np.ndarray = field(init=False, repr=False)
    d1T: np.ndarray = field(init=False, repr=False)
    d2T: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        d1 = _derivative_coefs(self.p)
        d2 = _derivative_coefs(d1)
        self.pT = np.ascontiguousarray(self.p.transpose(1, 2, 0))
        self.d1T = np.ascontiguousarray(d1.transpose(1, 2, 0))
        self.d2T = np.ascontiguousarray(d2.transpose(1, 2, 0))

    @classmethod
    def concatenate(cls, tabs: list[SpanTable]) -> SpanTable:
        """One table of several curves' tables, in order (spans padded to the highest degree); s0
        stays each curve's own arc length at the start of each sub-interval."""
        m = max(t.p.shape[1] for t in tabs)
        span_off = np.cumsum([0] + [len(t.p) for t in tabs])[:-1]
        return cls(
            np.concatenate([_pad(t.p, m) for t in tabs]),
            np.concatenate([t.si + o for t, o in zip(tabs, span_off)]),
            np.concatenate([t.t0 for t in tabs]), np.concatenate([t.t1 for t in tabs]),
            np.concatenate([t.s0[:-1] for t in tabs]), np.concatenate([t.ln for t in tabs]),
            np.concatenate([t.v0 for t in tabs]), np.concatenate([t.v1 for t in tabs]),
            np.concatenate([t.newton for t in tabs]),
            np.concatenate([t.dsi + o for t, o in zip(tabs, span_off)]),
            np.concatenate([t.dt0 for t in tabs]), np.concatenate([t.dt1 for t in tabs]),
        )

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
        if len(m) > CHUNK:
            return np.concatenate([self.invert(m[i : i + CHUNK], ds[i : i + CHUNK])
                                   for i in range(0, len(m), CHUNK)])
        ds = np.clip(ds, 0.0, self.ln[m])
        tau = self.hermite(m, ds)
        act = np.flatnonzero(self.newton[m])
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

    def frame(self, si: np.ndarray, tau: np.ndarray) -> Frame:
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

    def part_boxes(self, parts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Boxes lo, hi (n, 2) of the distance parts `parts` (their Bézier hulls), and two anchors on
        each, its start and its middle (n, 2, 2): the primitives of `BoxIndex`."""
        sp, lo_t, hi_t = self.dsi[parts], self.dt0[parts], self.dt1[parts]
        lo, hi = bezier_hull(self.p[sp], lo_t, hi_t)
        start = self.position(sp, lo_t)
        mid = self.position(sp, (lo_t + hi_t) / 2)
        return lo, hi, np.stack([start, mid], axis=1)


def _split(si: np.ndarray, t0: np.ndarray, t1: np.ndarray, bad: np.ndarray):
    """The sub-intervals with the bad ones halved, in order."""
    mid = (t0 + t1) / 2
    keep = ~bad
    si = np.concatenate([si[keep], si[bad], si[bad]])
    nt0 = np.concatenate([t0[keep], t0[bad], mid[bad]])
    nt1 = np.concatenate([t1[keep], mid[bad], t1[bad]])
    order = np.lexsort((nt0, si))
    return si[order], nt0[order], nt1[order]


def _turning(tab: SpanTable, si: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """How far the tangent turns over each sub-interval (rad, 8-point Gauss-Legendre of |curvature| ds)."""
    half = (t1 - t0) / 2
    x = (t0 + t1)[None, :] / 2 + _GL_X[:, None] * half[None, :]
    pt = _hv(tab.d1T, si, x)
    ptt = _hv(tab.d2T, si, x)
    cross = np.abs(pt[0] * ptt[1] - pt[1] * ptt[0])
    v2 = pt[0] * pt[0] + pt[1] * pt[1]
    return half * (_GL_W @ np.where(v2 > 0, cross / np.where(v2 > 0, v2, 1.0), 0.0))


def _build_table(poly: np.ndarray) -> SpanTable:
    """Sub-intervals of the spans, fine enough for the arc-length quadrature (relative 1e-13),
    for at most pi/8 of tangent turning each, for at most 1/64 of the curve's length, and for
    s -> tau by Hermite interpolation; and coarser parts for the distance (pi/8 of turning each)."""
    S = len(poly)
    si = np.arange(S)
    t0, t1 = np.zeros(S), np.ones(S)
    # a table for the quadrature and the turning only (no arc lengths yet, the parts are the spans)
    tab = SpanTable(poly, si, t0, t1, np.zeros(S + 1), np.zeros(S), np.zeros(S), np.zeros(S),
                    np.ones(S, dtype=bool), si, t0, t1)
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

    def rebuild(tab: SpanTable, si: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> tuple[SpanTable, np.ndarray]:
        """The table on these sub-intervals, and each one's worst Hermite error (m) where checked."""
        ln = tab.arc(si, t0, t1)
        tab = SpanTable(poly, si, t0, t1, np.concatenate([[0.0], np.cumsum(ln)]), ln,
                        tab.speed(si, t0), tab.speed(si, t1), np.ones(len(si), dtype=bool), dsi, dt0, dt1)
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
    def table(self) -> SpanTable:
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
        return chunked_frame(self.table, si, tau)

    def at_param(self, u) -> np.ndarray:
        """(n, 2) positions at B-spline parameters u (within the curve's range)."""
        u = np.atleast_1d(np.asarray(u, dtype=float))
        br, poly = self.spans
        i = np.clip(np.searchsorted(br, u, side="right") - 1, 0, len(br) - 2)
        return _horner(poly[i], (u - br[i]) / (br[i + 1] - br[i]))

    @cached_property
    def nearest(self) -> BoxIndex:
        """The distance's search over the curve's parts."""
        return BoxIndex.build(*self.table.part_boxes(np.arange(len(self.table.dsi))))

    def distance(self, pts) -> np.ndarray:
        """(N,) normal distance of points (N, 2) to the curve (m); NaN for points that are not finite."""
        tab = self.table

        def exact(q: np.ndarray, qi: np.ndarray, parts: np.ndarray, d: np.ndarray) -> None:
            if parts.size:
                np.minimum.at(d, qi, curve_distance(tab, q[qi], parts))

        return self.nearest.distance(np.atleast_2d(np.asarray(pts, dtype=float)), exact)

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


def bezier_hull(poly: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def curve_distance(tab: SpanTable, p: np.ndarray, sub: np.ndarray) -> np.ndarray:
    """Distance of points p to the curve's distance parts sub (each turning by at most pi/8): the
    nearer end, or the foot of the normal inside (a safeguarded Newton iteration on
    (c(tau) - p) . c'(tau) = 0 where that changes sign from - to +)."""
    if len(sub) > CHUNK:
        return np.concatenate([curve_distance(tab, p[i : i + CHUNK], sub[i : i + CHUNK])
                               for i in range(0, len(sub), CHUNK)])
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


def chunked_frame(tab: SpanTable, si: np.ndarray, tau: np.ndarray):
    if len(si) <= CHUNK:
        return tab.frame(si, tau)
    parts = [tab.frame(si[i : i + CHUNK], tau[i : i + CHUNK]) for i in range(0, len(si), CHUNK)]
    return tuple(np.concatenate([q[j] for q in parts]) for j in range(3))
