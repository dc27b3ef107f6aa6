"""One motion of a report (a plan's commanded joints or a run's achieved ones) taken block by block:
its metrics and what its figures draw, in memory that does not grow with its length.

    m = MotionStream(cell, contour, at_rest, stride, jerk=..., along=...)
    m.update(qs [, rel]) ...         blocks (n, 4) rad in sample order, NaN rows (lost cycles) in place
    m.finish() -> Motion             metrics, clearance, peak jerk, and the figures' envelopes

The numbers are those of `metrics.motion_metrics` (with accel_stride), `metrics.peak_jerks` and
`collision.min_clearance` on the whole array: the same differences (series.Diffs carries the rows
a window needs over into the next block, so none is missed and none spans a gap), the same
contour errors; peaks and the minimum clearance are equal bit for bit, the means (H, RMS) to
rounding. The figures get each series as a min/max envelope (series.Envelope): every sample up to
2 * MAX_BINS of them, bins of w samples beyond.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import collision
from ..core.cell import Cell
from ..core.contour import Contour
from ..core.kinematics import relative
from ..core.metrics import JOINTS, SegmentH, contour_errors
from .series import MAX_BINS, ByPosition, Diffs, Envelope


def _nanmax_abs(x: np.ndarray) -> np.ndarray:
    """Per-column max of |x| over the finite entries (0 where there are none); as metrics does."""
    a = np.abs(x)
    return np.max(np.where(np.isfinite(a), a, -np.inf), axis=0, initial=0.0)


def start_rel(cell: Cell) -> np.ndarray:
    """(2,) relative position (eq. 5) at the cell's start: where the desired contour's (0, 0) is."""
    return np.array(relative(cell, np.array(cell.start_q_rad)))


def along_contour(contour: Contour, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc length s (m), signed normal error d (m, + left of travel) and unit normal of pts (N, 2).

    The foot is found coarse to fine: the nearest of 400 points along the
    contour, then the nearest of 121 points within 1.5 coarse spacings of it
    (s good to ~L/30000; the normal there is good to far better than the
    errors it shows). |d| is the exact distance of `Contour.distance`. NaN
    points give NaN.
    """
    n = len(pts)
    s_out, d_out, n_out = np.full(n, np.nan), np.full(n, np.nan), np.full((n, 2), np.nan)
    idx = np.flatnonzero(np.all(np.isfinite(pts), axis=1))
    if idx.size == 0:
        return s_out, d_out, n_out
    p = pts[idx]
    length = contour.length
    coarse = np.linspace(0.0, length, 400)
    cps = contour.points(coarse)
    step = coarse[1] - coarse[0]
    offsets = np.linspace(-1.5 * step, 1.5 * step, 121)
    s = np.empty(len(p))
    for lo in range(0, len(p), 2048):  # chunks keep the (chunk, 400) and (chunk, 121) arrays small
        c = p[lo : lo + 2048]
        k = np.argmin(np.sum((c[:, None, :] - cps[None, :, :]) ** 2, axis=2), axis=1)
        fine = np.clip(coarse[k][:, None] + offsets[None, :], 0.0, length)
        fps = contour.points(fine.ravel()).reshape(len(c), -1, 2)
        kk = np.argmin(np.sum((fps - c[:, None, :]) ** 2, axis=2), axis=1)
        s[lo : lo + 2048] = fine[np.arange(len(c)), kk]
    h = 1e-6 * length
    tang = contour.points(np.minimum(s + h, length)) - contour.points(np.maximum(s - h, 0.0))
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    normals = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    side = np.sum((p - contour.points(s)) * normals, axis=1)
    s_out[idx] = s
    d_out[idx] = np.where(side < 0, -1.0, 1.0) * contour.distance(p)
    n_out[idx] = normals
    return s_out, d_out, n_out


@dataclass
class Motion:
    """A motion's numbers and drawn series, from `MotionStream.finish`.

    metrics: motion_metrics' dict; clearance: collision.Clearance (series_m empty: the figure
    draws `clr`); peak_acc: per joint; peak_jerk: (4,) for a commanded stream, else None. Envelopes, by sample index:
    q (4 joints), v and a (their index j is at time (j + v_off) Ts, (j + a_off) Ts), err (contour
    error), clr (clearance), along (signed normal error d with payload x, y, s, nx, ny of the
    relative contour; runs only; along_s: the same by arc length), finite: rows with all four joints.
    """

    metrics: dict[str, Any]
    clearance: collision.Clearance
    peak_acc: np.ndarray  # (4,) rad/s^2, as metrics' peak_acc_rad_s2
    peak_jerk: np.ndarray | None
    q: Envelope
    v: Envelope
    a: Envelope
    v_off: float
    a_off: float
    err: Envelope
    clr: Envelope
    along: Envelope | None
    along_s: ByPosition | None  # the same d binned by arc length (what Fig. 8 draws of a long run)
    err_max_d: float  # largest |signed normal error| of `along` (m), nan without
    rows: int
    finite: int

    @property
    def decimated(self) -> bool:
        return self.q.decimated

    def decimation(self, what: str) -> str:
        """'' when every sample is drawn, else what a figure says about it."""
        if not self.decimated:
            return ""
        return (f"{what}: {self.rows:,} samples drawn as {self.q.drawn().bins:,} bins of {self.q.drawn().w:,}, each bin's "
                "smallest and largest value (peaks kept)")


class MotionStream:
    """The metrics and figure series of one motion, fed in blocks (module docstring)."""

    def __init__(self, cell: Cell, contour: Contour | None, at_rest: bool, stride: int = 1, jerk: bool = False,
                 along: bool = False, max_bins: int = MAX_BINS) -> None:
        if at_rest and stride != 1:
            raise ValueError("a stride is for an achieved motion (at_rest=False) only")
        self.cell, self.contour, self.at_rest, self.stride = cell, contour, at_rest, int(stride)
        ts, m = cell.ts_s, self.stride
        pad = 1 if at_rest else 0
        self._vel = Diffs(2, lambda e: np.diff(e, axis=0) / ts, pad)
        if m == 1:
            self._acc = Diffs(3, lambda e: np.diff(e, 2, axis=0) / ts**2, pad)
        else:
            self._acc = Diffs(2 * m + 1, lambda e: (e[2 * m:] - 2 * e[m:-m] + e[: -2 * m]) / (m * ts) ** 2)
        self._jerk = Diffs(4, lambda e: np.diff(e, 3, axis=0) / ts**3, 2 if at_rest else 0) if jerk else None
        self.peak_vel, self.peak_acc, self.peak_jerk = np.zeros(4), np.zeros(4), np.zeros(4)
        self.q, self.v, self.a = (Envelope(4, max_bins=max_bins) for _ in range(3))
        self.err, self.clr = Envelope(1, max_bins=max_bins), Envelope(1, max_bins=max_bins)
        self.along = Envelope(1, payload=5, max_bins=max_bins) if along else None
        self.along_s = ByPosition(contour.length, 5) if along and contour is not None else None
        self.n = self.finite = 0
        self.err_max, self.err_sq, self.err_n = 0.0, 0.0, 0
        self.h = SegmentH(cell.segment_factor, cell.ts_s)
        self.clr_best = (np.inf, 0, 0)  # (value, sample, pair), the first of the smallest
        self.d_max = np.nan
        self._rel0 = start_rel(cell)

    def _diffs(self, got: tuple[int, np.ndarray] | None, which: str) -> None:
        if got is None:
            return
        j0, out = got
        if which == "jerk":
            self.peak_jerk = np.maximum(self.peak_jerk, _nanmax_abs(out))
            return
        env = self.v if which == "vel" else self.a
        if which == "vel":
            self.peak_vel = np.maximum(self.peak_vel, _nanmax_abs(out))
        else:
            self.peak_acc = np.maximum(self.peak_acc, _nanmax_abs(out))
        env.add(j0, out)

    def update(self, qs: np.ndarray, rel: np.ndarray | None = None) -> None:
        """The next rows: qs (n, 4) rad; rel (n, 2) m, the run's X_in, Y_in (along=True only)."""
        qs = np.asarray(qs, dtype=float)
        n = len(qs)
        if n == 0:
            return
        k0, cell = self.n, self.cell
        ok = np.all(np.isfinite(qs), axis=1)
        self.finite += int(ok.sum())
        self._diffs(self._vel.feed(qs), "vel")
        self._diffs(self._acc.feed(qs), "acc")
        if self._jerk is not None:
            self._diffs(self._jerk.feed(qs), "jerk")
        self.q.add(k0, qs)
        self.h.add(qs)                    # H (eq. 9) of the segments, every segment_factor-th sample a knot
        # the contour error of the complete rows; NaN (a gap in the figure) elsewhere
        errs = np.full(n, np.nan)
        if self.contour is not None and ok.any():
            e = contour_errors(cell, self.contour, qs[ok])
            self.err_max = max(self.err_max, float(e.max()))
            self.err_sq += float(np.sum(np.square(e)))
            self.err_n += len(e)
            errs[ok] = e
        self.err.add(k0, errs)
        # clearance: the smallest of the four pairs at each sample (collision.min_clearance)
        c = collision.clearances(cell, qs)
        c = np.where(np.isfinite(c), c, np.inf)
        series = c.min(axis=1)
        k = int(np.argmin(series))
        if series[k] < self.clr_best[0]:
            self.clr_best = (float(series[k]), k0 + k, int(np.argmin(c[k])))
        elif k0 == 0:
            self.clr_best = (float(series[k]), k, int(np.argmin(c[k])))
        self.clr.add(k0, series)
        if self.along is not None and rel is not None and self.contour is not None:
            pts = np.asarray(rel, dtype=float) - self._rel0
            s, d, normals = along_contour(self.contour, pts)
            if np.any(np.isfinite(d)):
                self.d_max = float(np.nanmax(np.abs(d))) if np.isnan(self.d_max) else \
                    max(self.d_max, float(np.nanmax(np.abs(d))))
            pay = np.column_stack([pts, s, normals])
            self.along.add(k0, d, pay)
            if self.along_s is not None:
                self.along_s.add(s, d, pay)
        self.n += n

    def finish(self) -> Motion:
        self._diffs(self._vel.finish(), "vel")
        self._diffs(self._acc.finish(), "acc")
        if self._jerk is not None:
            self._diffs(self._jerk.finish(), "jerk")
        cell, n = self.cell, self.n
        metrics = {
            "samples": int(n),
            "duration_s": float((n - 1) * cell.ts_s),
            "peak_vel_rad_s": dict(zip(JOINTS, map(float, self.peak_vel))),
            "peak_acc_rad_s2": dict(zip(JOINTS, map(float, self.peak_acc))),
            "peak_acc_over_limit": float(np.max(self.peak_acc / cell.accel_limits)),
            "accel_stride": self.stride,
            "H_max_rad_s": self.h.max,
            "H_mean_rad_s": self.h.mean,
            "contour_error_max_m": self.err_max if self.err_n else float("nan"),
            "contour_error_rms_m": float(np.sqrt(self.err_sq / self.err_n)) if self.err_n else float("nan"),
        }
        v, k, j = self.clr_best
        la, lb = collision.PAIRS[j]
        clearance = collision.Clearance(v, k * cell.ts_s, k, la, lb, cell.min_clearance_m, np.empty(0))
        if self.at_rest:
            v_off, a_off = -0.5, 0.0
        else:
            v_off, a_off = 0.5, float(self.stride)
        jerk = self.peak_jerk if self._jerk is not None else None
        return Motion(metrics, clearance, self.peak_acc.copy(), jerk, self.q, self.v, self.a, v_off, a_off,
                      self.err, self.clr, self.along, self.along_s, self.d_max, n, self.finite)
