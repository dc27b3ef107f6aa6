"""Metrics of a joint motion sampled at Ts: peaks, H, contour error.

Velocities are first differences at Ts, accelerations second differences at
Ts. A commanded stream (at_rest=True) is at rest before its first and after
its last sample: the servos hold the first setpoint before a run and the
last one after it, so those steps count. An achieved motion (at_rest=False)
may still be moving when the run ends: only its own samples count.
"""

from __future__ import annotations

import numpy as np

from .cell import Cell
from .contour import Contour
from .kinematics import relative

JOINTS = ("alpha_A", "beta_A", "alpha_B", "beta_B")


def _extend(qs: np.ndarray, at_rest: bool) -> np.ndarray:
    return np.vstack([qs[:1], qs, qs[-1:]]) if at_rest else qs


def velocities(qs: np.ndarray, ts_s: float, at_rest: bool = True) -> np.ndarray:
    """First differences at Ts: (n+1, 4) at rest, else (n-1, 4)."""
    return np.diff(_extend(qs, at_rest), axis=0) / ts_s


def accelerations(qs: np.ndarray, ts_s: float, at_rest: bool = True, stride: int = 1) -> np.ndarray:
    """Second differences at Ts: (n, 4) centred on each sample at rest, else (n-2, 4).

    With stride m > 1 (an achieved motion only): (q[k+m] - 2 q[k] + q[k-m]) / (m Ts)^2,
    which divides the effect of position quantisation q by m^2 (it is at most
    4 q / (m Ts)^2 at Ts) and averages the acceleration over 2 m samples.
    """
    if stride == 1:
        return np.diff(_extend(qs, at_rest), 2, axis=0) / ts_s**2
    return (qs[2 * stride :] - 2 * qs[stride:-stride] + qs[: -2 * stride]) / (stride * ts_s) ** 2


def quantised_stride(quantum_rad: float, ts_s: float, resolution_rad_s2: float = 0.01) -> int:
    """The smallest stride whose quantisation effect 4 q / (m Ts)^2 is within the resolution."""
    return max(1, int(np.ceil(np.sqrt(4 * quantum_rad / resolution_rad_s2) / ts_s)))


def quantisation_bound(quantum_rad: float, ts_s: float, stride: int = 1) -> float:
    """4 q / (m Ts)^2 (rad/s^2): how far position errors within +-q can move a stride-m second difference."""
    return 4 * quantum_rad / (stride * ts_s) ** 2


def h_per_segment(qs: np.ndarray, ts_s: float, segment_factor: int) -> np.ndarray:
    """Eq. (9) for each segment, from the mean joint velocities over it."""
    knots = qs[::segment_factor]
    v = np.diff(knots, axis=0) / (segment_factor * ts_s)
    return h_objective(v[:, 0:2], v[:, 2:4])


class SegmentH:
    """H of eq. (9) per segment over a motion that comes in blocks (upload's and report's
    streams): every segment_factor-th row from the motion's first is a knot, and the last
    knot of a block is carried to the next, so the segments are h_per_segment's of the whole.
    Segments touching a NaN row (a lost cycle) are left out."""

    def __init__(self, segment_factor: int, ts_s: float) -> None:
        self.sf, self.ts_s = int(segment_factor), float(ts_s)
        self.rows = 0
        self.max, self.sum, self.count = 0.0, 0.0, 0
        self._knot: np.ndarray | None = None

    def add(self, qs: np.ndarray) -> None:
        knots = qs[(-self.rows) % self.sf :: self.sf]
        if self._knot is not None:
            knots = np.vstack([self._knot, knots])
        if len(knots) >= 2:
            hs = h_per_segment(knots, self.ts_s * self.sf, 1)
            hs = hs[np.isfinite(hs)]
            if hs.size:
                self.max = max(self.max, float(hs.max()))
                self.sum += float(hs.sum())
                self.count += hs.size
        if len(knots):
            self._knot = knots[-1:]
        self.rows += len(qs)

    @property
    def mean(self) -> float:
        return self.sum / self.count if self.count else 0.0


def contour_errors(cell: Cell, contour: Contour, qs: np.ndarray) -> np.ndarray:
    """(n,) normal distance (m) of the relative position (eq. 5) to the contour."""
    c0 = np.array(relative(cell, np.array(cell.start_q_rad)))
    X, Y = relative(cell, qs)
    return contour.distance(np.stack([X, Y], axis=1) - c0)


def motion_metrics(cell: Cell, contour: Contour, qs: np.ndarray, at_rest: bool = True, accel_stride: int = 1) -> dict:
    """Peaks per joint, H and contour error of one sampled motion (n, 4).

    Rows with NaN (cycles whose feedback never came) stay in place, so no
    difference spans a gap: every difference that touches one is left out.
    """
    vel = velocities(qs, cell.ts_s, at_rest)
    acc = accelerations(qs, cell.ts_s, at_rest, accel_stride)
    hs = h_per_segment(qs, cell.ts_s, cell.segment_factor)
    hs = hs[np.isfinite(hs)]
    err = contour_errors(cell, contour, qs[np.all(np.isfinite(qs), axis=1)])
    peak_acc = _nanmax_abs(acc)
    return {
        "samples": int(len(qs)),
        "duration_s": float((len(qs) - 1) * cell.ts_s),
        "peak_vel_rad_s": dict(zip(JOINTS, map(float, _nanmax_abs(vel)))),
        "peak_acc_rad_s2": dict(zip(JOINTS, map(float, peak_acc))),
        "peak_acc_over_limit": float(np.max(peak_acc / cell.accel_limits)),
        "accel_stride": int(accel_stride),
        "H_max_rad_s": float(hs.max()) if hs.size else 0.0,
        "H_mean_rad_s": float(hs.mean()) if hs.size else 0.0,
        "contour_error_max_m": float(err.max()),
        "contour_error_rms_m": float(np.sqrt(np.mean(np.square(err)))),
    }


def _nanmax_abs(x: np.ndarray) -> np.ndarray:
    """Per-column max of |x| over the finite entries (0 where there are none)."""
    a = np.abs(x)
    return np.max(np.where(np.isfinite(a), a, -np.inf), axis=0, initial=0.0)


def h_objective(vel_a: np.ndarray, vel_b: np.ndarray) -> np.ndarray:
    """Eq. (9): | max(|a1|, |a2|) - max(|b1|, |b2|) | over the last axis."""
    return np.abs(np.max(np.abs(vel_a), axis=-1) - np.max(np.abs(vel_b), axis=-1))


def jerks(qs: np.ndarray, ts_s: float, at_rest: bool = True) -> np.ndarray:
    """Third differences at Ts (rad/s^3): (n+1, 4) for a commanded stream at rest before and after, else (n-3, 4)."""
    ext = np.vstack([qs[:1], qs[:1], qs, qs[-1:], qs[-1:]]) if at_rest else qs
    return np.diff(ext, 3, axis=0) / ts_s**3


def peak_jerks(qs: np.ndarray, ts_s: float, at_rest: bool = True) -> np.ndarray:
    """(4,) peak |third difference| per joint over the finite entries."""
    a = np.abs(jerks(qs, ts_s, at_rest))
    return np.max(np.where(np.isfinite(a), a, -np.inf), axis=0, initial=0.0)
