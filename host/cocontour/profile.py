"""The cooperative speed profile along the contour (eqs. 1 and 2).

Trapezoidal: accelerate at a_lim^c to v_lim^c, cruise, decelerate to rest;
triangular (peak speed sqrt(a L)) when the contour of length L is shorter than
v^2 / a. Starts and ends at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError


class PiecewiseProfile:
    """s(t), v(t), a(t) of a profile that evaluates them as one piecewise
    function, `_eval(t, order)` with order 0, 1, 2 (balanced.SCurve, topp.ToppProfile)."""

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
