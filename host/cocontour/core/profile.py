"""The cooperative speed profile along the contour (eqs. 1 and 2).

Trapezoidal (`Trapezoid`, the paper's): accelerate at a_lim^c to v_lim^c,
cruise, decelerate to rest; triangular (peak speed sqrt(a L)) when the
contour of length L is shorter than v^2 / a. Starts and ends at rest.

Profiles with constant path acceleration between knots (`KnotProfile`):
- `trapezoids`: one such trapezoid between each two stops of the contour (its
  sharp corners kept with --corners stop), at rest at every stop;
- `limited`: the fastest profile under a speed cap that varies along the
  contour (what the pair can do there, see speed.py), with |s_ddot| <= a_lim^c:
  a backward pass (every knot's speed low enough to brake to the next one's)
  and a forward pass (high enough only as far as accelerating from the last
  one allows), the classic two-pass construction on a velocity limit curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import InfeasibleError, InputError

# The balanced method's S-curve: the bound on every joint's jerk (third difference at Ts), rad/s^3.
# Here, with the profiles, so that the command line reads its default without importing the planner.
DEFAULT_JERK_RAD_S3 = 20.0


class PiecewiseProfile:
    """s(t), v(t), a(t) of a profile that evaluates them as one piecewise
    function, `_eval(t, order)` with order 0, 1, 2 (balanced.SCurve, KnotProfile)."""

    def _eval(self, t, order: int) -> np.ndarray:
        raise NotImplementedError

    def s(self, t) -> np.ndarray:
        """Arc length s(t) (m); 0 before the start, L after the end."""
        return self._eval(t, 0)

    def v(self, t) -> np.ndarray:
        """Speed along the contour (m/s)."""
        return self._eval(t, 1)

    def a(self, t) -> np.ndarray:
        """Acceleration along the contour (m/s^2)."""
        return self._eval(t, 2)


@dataclass(frozen=True)
class Trapezoid:
    length_m: float
    v_lim_m_s: float
    a_lim_m_s2: float

    def __post_init__(self) -> None:
        for name, v in (("--speed", self.v_lim_m_s), ("--accel", self.a_lim_m_s2), ("contour length", self.length_m)):
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be finite and > 0, got {v!r}")

    @property
    def v_peak_m_s(self) -> float:
        return min(self.v_lim_m_s, math.sqrt(self.a_lim_m_s2 * self.length_m))

    @property
    def t_accel_s(self) -> float:
        return self.v_peak_m_s / self.a_lim_m_s2

    @property
    def t_cruise_s(self) -> float:
        return max(0.0, (self.length_m - self.v_peak_m_s * self.t_accel_s) / self.v_peak_m_s)

    @property
    def duration_s(self) -> float:
        return 2.0 * self.t_accel_s + self.t_cruise_s

    @property
    def triangular(self) -> bool:
        return self.v_peak_m_s < self.v_lim_m_s

    def s(self, t) -> np.ndarray:
        """Arc length s(t) (m); 0 before the start, L after the end."""
        t = np.asarray(t, dtype=float)
        a, v, ta, tc = self.a_lim_m_s2, self.v_peak_m_s, self.t_accel_s, self.t_cruise_s
        t1, t2, t3 = ta, ta + tc, 2 * ta + tc
        s_acc = 0.5 * a * np.square(np.clip(t, 0.0, t1))
        s_cru = v * np.clip(t - t1, 0.0, tc)
        td = np.clip(t - t2, 0.0, ta)
        s_dec = v * td - 0.5 * a * np.square(td)
        return np.where(t >= t3, self.length_m, np.clip(s_acc + s_cru + s_dec, 0.0, self.length_m))

    def v(self, t) -> np.ndarray:
        """Speed along the contour (m/s)."""
        t = np.asarray(t, dtype=float)
        a, v, ta, tc = self.a_lim_m_s2, self.v_peak_m_s, self.t_accel_s, self.t_cruise_s
        up = a * np.clip(t, 0.0, ta)
        down = a * np.clip(2 * ta + tc - t, 0.0, ta)
        return np.minimum(np.minimum(up, down), v)

    def a(self, t) -> np.ndarray:
        """Acceleration along the contour (m/s^2): +a_lim, 0 while cruising, -a_lim, 0 at rest."""
        t = np.asarray(t, dtype=float)
        ta, tc = self.t_accel_s, self.t_cruise_s
        return np.where((t > 0) & (t < ta), self.a_lim_m_s2,
                        np.where((t > ta + tc) & (t < 2 * ta + tc), -self.a_lim_m_s2, 0.0))


@dataclass(frozen=True)
class KnotProfile(PiecewiseProfile):
    """A speed profile s(t) with constant path acceleration between knots, from rest to rest.

    knots_m (N + 1,) arc lengths, xs (N + 1,) s_dot^2 at them (m^2/s^2), us (N,) s_ddot on each
    interval (m/s^2); time runs k times slower than the profile was computed for (`scaled`).
    kind names how it was made: "time-optimal" (topp.time_optimal), "trapezoids" (one
    trapezoid between each two stops, `trapezoids`), "adaptive" (`limited`).
    """

    knots_m: np.ndarray
    xs: np.ndarray
    us: np.ndarray
    stretch: float = 1.0
    kind: str = "time-optimal"
    v_lim_m_s: float | None = None  # the cruise and path acceleration limits it was made for, if any
    a_lim_m_s2: float | None = None
    _t: np.ndarray = field(init=False, repr=False, compare=False)  # (N + 1,) knot times, s

    def __post_init__(self) -> None:
        ds = np.diff(self.knots_m)
        vs = np.sqrt(np.maximum(self.xs, 0.0))
        den = vs[:-1] + vs[1:]
        if np.any(den <= 0):
            i = int(np.argmax(den <= 0))
            raise InfeasibleError(
                f"{self.kind} profile: the speed must be zero at s = {self.knots_m[i]:.4g} .. "
                f"{self.knots_m[i + 1]:.4g} m, so the contour cannot be traversed there within the joint "
                "limits (a singularity or a limit of 0?)")
        dt = 2.0 * ds / den
        object.__setattr__(self, "_t", self.stretch * np.concatenate([[0.0], np.cumsum(dt)]))

    @property
    def length_m(self) -> float:
        return float(self.knots_m[-1])

    @property
    def duration_s(self) -> float:
        return float(self._t[-1])

    @property
    def v_peak_m_s(self) -> float:
        return float(np.sqrt(np.max(self.xs))) / self.stretch

    @property
    def a_peak_m_s2(self) -> float:
        return float(np.max(np.abs(self.us))) / self.stretch**2

    @property
    def triangular(self) -> bool:
        return False  # no cruise limit: the speed is what the joint limits allow

    def _eval(self, t, order: int) -> np.ndarray:
        k = self.stretch
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self.us) - 1)
        tau = np.clip(t - self._t[i], 0.0, self._t[i + 1] - self._t[i]) / k
        v0, u = np.sqrt(np.maximum(self.xs[i], 0.0)), self.us[i]
        inside = (t > 0) & (t < self.duration_s)
        if order == 0:
            s = np.minimum(self.knots_m[i] + v0 * tau + 0.5 * u * tau**2, self.knots_m[i + 1])
            return np.where(t >= self.duration_s, self.length_m, np.where(t <= 0, 0.0, s))
        if order == 1:
            return np.where(inside, np.maximum(v0 + u * tau, 0.0) / k, 0.0)
        return np.where(inside, u / k**2, 0.0)

    def scaled(self, k: float) -> KnotProfile:
        """The same profile k times slower: s_k(t) = s(t / k)."""
        return KnotProfile(self.knots_m, self.xs, self.us, self.stretch * k, self.kind, self.v_lim_m_s,
                           self.a_lim_m_s2)

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "length_m": self.length_m,
            "duration_s": self.duration_s,
            "grid_intervals": len(self.us),
            "stretch": self.stretch,
            "speed_peak_m_s": self.v_peak_m_s,
            "accel_peak_m_s2": self.a_peak_m_s2,
            **({} if self.v_lim_m_s is None else {"speed_m_s": self.v_lim_m_s, "accel_m_s2": self.a_lim_m_s2}),
        }


def _check_rates(v_lim_m_s: float, a_lim_m_s2: float) -> None:
    for name, v in (("--speed", v_lim_m_s), ("--accel", a_lim_m_s2)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{name} must be finite and > 0, got {v!r}")


def trapezoids(length_m: float, stops_m, v_lim_m_s: float, a_lim_m_s2: float) -> Trapezoid | KnotProfile:
    """The paper's trapezoid; with stops (arc lengths in (0, L)), one trapezoid from each stop to the next.

    Each span's trapezoid is exact: knots at the ends of its acceleration and
    cruise phases, u = a_lim, 0, -a_lim on them (triangular where the span is
    shorter than v^2 / a).
    """
    stops = sorted(float(x) for x in stops_m)
    if not stops:
        return Trapezoid(length_m, v_lim_m_s, a_lim_m_s2)
    _check_rates(v_lim_m_s, a_lim_m_s2)
    ends = np.array([0.0, *stops, float(length_m)])
    if not np.all(np.diff(ends) > 0):
        raise InputError(f"stops must lie strictly inside (0, {length_m!r}) m and increase, got {stops!r}")
    knots, xs = [0.0], [0.0]
    for s0, s1 in zip(ends[:-1], ends[1:]):
        span = Trapezoid(float(s1 - s0), v_lim_m_s, a_lim_m_s2)
        d_acc = 0.5 * span.v_peak_m_s * span.t_accel_s
        x = span.v_peak_m_s**2
        if s1 - s0 - 2 * d_acc > 1e-12 * max(1.0, s1):
            knots += [s0 + d_acc, s1 - d_acc, s1]
            xs += [x, x, 0.0]
        else:
            knots += [0.5 * (s0 + s1), s1]
            xs += [x, 0.0]
    k, xk = np.array(knots), np.array(xs)
    return KnotProfile(k, xk, np.diff(xk) / (2.0 * np.diff(k)), kind="trapezoids", v_lim_m_s=v_lim_m_s,
                       a_lim_m_s2=a_lim_m_s2)


def limited(knots_m, caps_m_s, v_lim_m_s: float, a_lim_m_s2: float) -> KnotProfile:
    """The fastest rest-to-rest profile with |s_dot| <= min(v_lim, caps) at the knots and |s_ddot| <= a_lim.

    knots_m (N + 1,) increasing arc lengths from 0 to L; caps_m_s (N + 1,) the
    speed cap at each knot (0 where the motion must stop). Between knots the
    path acceleration is constant, so the cap holds at the knots; a cap that
    varies slowly against the knot spacing holds between them too.
    """
    _check_rates(v_lim_m_s, a_lim_m_s2)
    knots = np.asarray(knots_m, dtype=float)
    caps = np.minimum(np.asarray(caps_m_s, dtype=float), v_lim_m_s)
    ds = np.diff(knots)
    if knots.ndim != 1 or len(knots) < 2 or caps.shape != knots.shape or not np.all(ds > 0):
        raise InputError("a limited profile needs increasing knots and one cap per knot")
    if np.any(~np.isfinite(caps)) or np.any(caps < 0):
        raise InputError("a limited profile's speed caps must be finite and >= 0")
    x = np.square(caps)
    x[0] = x[-1] = 0.0
    two_a_ds = 2.0 * a_lim_m_s2 * ds
    for i in range(len(ds) - 1, -1, -1):  # backward: brake to the next knot's speed
        x[i] = min(x[i], x[i + 1] + two_a_ds[i])
    for i in range(len(ds)):  # forward: accelerate from the last knot's speed
        x[i + 1] = min(x[i + 1], x[i] + two_a_ds[i])
    stuck = (x[:-1] + x[1:]) <= 0
    if np.any(stuck):
        i = int(np.argmax(stuck))
        raise InfeasibleError(f"adaptive profile: the speed cap is zero on s = {knots[i]:.6g} .. {knots[i + 1]:.6g} m, "
                              "so the contour cannot be traversed there")
    return KnotProfile(knots, x, np.diff(x) / (2.0 * ds), kind="adaptive", v_lim_m_s=v_lim_m_s,
                       a_lim_m_s2=a_lim_m_s2)
