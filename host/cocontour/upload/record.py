"""The run file, as it goes: final rows to RUN.csv's temporary file (RunRows) and the
achieved metrics accumulated from the same rows (AchievedMetrics)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..core.errors import CocontourError
from ..link import proto

ROW_CHUNK = 1024            # final rows buffered before they go to RUN.csv's temporary file


def _nanmax_abs(x: np.ndarray) -> np.ndarray:
    """Per-column max of |x| over the finite entries (0 where there are none); as metrics does."""
    a = np.abs(x)
    return np.max(np.where(np.isfinite(a), a, -np.inf), axis=0, initial=0.0)


class AchievedMetrics:
    """metrics.motion_metrics(cell, contour, qs, at_rest=False, accel_stride) of a run, fed in chunks.

    Chunks (n, 4) come in cycle order, NaN rows (lost cycles) in place. The
    same building blocks as metrics.py, so the result equals motion_metrics
    on the whole array (to rounding in the means): differences run over the
    previous chunk's last two rows too, so none is missed and none spans a
    gap (2 * accel_stride rows are carried over); H uses every
    segment_factor-th row. Memory stays constant.
    None from result() without a contour or with fewer than 3 complete rows.
    """

    def __init__(self, cell: Any, contour: Any | None, accel_stride: int = 1) -> None:
        self.cell, self.contour = cell, contour
        self.stride = int(accel_stride)
        self.n = 0
        self.finite = 0
        self._tail = np.empty((0, 4))
        self.peak_vel = np.zeros(4)
        self.peak_acc = np.zeros(4)
        self.err_max, self.err_sq, self.err_n = 0.0, 0.0, 0
        from ..core.metrics import SegmentH

        self.h = SegmentH(cell.segment_factor, cell.ts_s)   # H of eq. (9), block by block

    def update(self, qs: np.ndarray) -> None:
        from ..core import metrics

        qs = np.asarray(qs, dtype=float)
        if len(qs) == 0:
            return
        ts_s = self.cell.ts_s
        ok = np.all(np.isfinite(qs), axis=1)
        self.finite += int(ok.sum())
        if self.contour is not None:
            ext = np.vstack([self._tail, qs])
            if len(ext) >= 2:
                self.peak_vel = np.maximum(self.peak_vel, _nanmax_abs(metrics.velocities(ext, ts_s, at_rest=False)))
            if len(ext) > 2 * self.stride:
                acc = metrics.accelerations(ext, ts_s, False, self.stride) if self.stride > 1 else \
                    metrics.accelerations(ext, ts_s, at_rest=False)
                self.peak_acc = np.maximum(self.peak_acc, _nanmax_abs(acc))
            if ok.any():
                err = metrics.contour_errors(self.cell, self.contour, qs[ok])
                self.err_max = max(self.err_max, float(err.max()))
                self.err_sq += float(np.sum(np.square(err)))
                self.err_n += len(err)
            self.h.add(qs)
            self._tail = ext[-max(2, 2 * self.stride):]
        self.n += len(qs)

    def result(self, min_complete: int = 3) -> dict[str, Any] | None:
        """The metrics; None without a contour or with fewer than min_complete complete rows (a
        run's feedback: 3, the fewest an acceleration needs; a simulated run: 1, as motion_metrics)."""
        if self.contour is None or self.finite < max(1, min_complete):
            return None
        from ..core.metrics import JOINTS as names

        return {
            "samples": int(self.n),
            "duration_s": float((self.n - 1) * self.cell.ts_s),
            "peak_vel_rad_s": dict(zip(names, map(float, self.peak_vel))),
            "peak_acc_rad_s2": dict(zip(names, map(float, self.peak_acc))),
            "peak_acc_over_limit": float(np.max(self.peak_acc / self.cell.accel_limits)),
            "accel_stride": self.stride,
            "H_max_rad_s": self.h.max,
            "H_mean_rad_s": self.h.mean,
            "contour_error_max_m": self.err_max,
            "contour_error_rms_m": math.sqrt(self.err_sq / self.err_n),
        }


class RunRows:
    """The row sink of a Collector: final cycles to RUN.csv's temporary file, to the metrics
    and to the acceptance's servo band.

    Rows are buffered ROW_CHUNK at a time; flush() writes what is buffered.
    """

    def __init__(self, writer: Any, ts: Any, metrics: AchievedMetrics, acceptance: Any = None) -> None:
        from .plan_raws import PlanTimes

        # ts: each cycle's t (s), an array or the plan's PlanTimes (no array when exactly k Ts)
        self.writer, self.metrics = writer, metrics
        self.ts = ts if isinstance(ts, PlanTimes) else np.asarray(ts, dtype=float)
        self.acceptance = acceptance        # core.acceptance.Acceptance, fed the same rows
        self._k = np.empty(ROW_CHUNK, dtype=np.int64)
        self._q = np.empty((ROW_CHUNK, 4))
        self._st = np.empty((ROW_CHUNK, 2), dtype=np.int64)
        # flat views of the same buffers: a store per value, no numpy conversion of a row's list
        self._kv, self._qv, self._sv = (memoryview(a.data).cast("B").cast(a.dtype.char)  # type: ignore[arg-type]
                                        for a in (self._k, self._q, self._st))
        self._n = 0
        self.rows = 0

    def __call__(self, k: int, q: Any, st: Any) -> None:
        """One final cycle: its joints (4) and status nibbles (2), lists or arrays."""
        n = self._n
        qv, sv = self._qv, self._sv
        self._kv[n] = k
        qv[4 * n], qv[4 * n + 1], qv[4 * n + 2], qv[4 * n + 3] = q
        sv[2 * n], sv[2 * n + 1] = st
        self._n = n + 1
        if self._n == ROW_CHUNK:
            self.flush()

    def flush(self) -> None:
        n, self._n = self._n, 0
        if n:
            ks = self._k[:n]
            self.writer.write(self.ts[ks], ks, self._q[:n], self._st[:n])
            self.metrics.update(self._q[:n])
            if self.acceptance is not None:
                self.acceptance.update(int(ks[0]), self._q[:n])
            self.rows += n


def feedback_accel_stride(ts_s: float) -> int:
    """The acceleration stride for feedback quantised to 5e-7 rad (metrics.quantised_stride)."""
    from ..core.metrics import quantised_stride

    return quantised_stride(proto.QUANTUM_RAD, ts_s)


def plan_contour(plan: Any) -> Any | None:
    """The plan's contour from its metadata, or None where it has none (or a broken one)."""
    if "contour" not in plan.meta:
        return None
    try:
        from ..core import contour as contours

        return contours.from_spec(plan.meta["contour"])
    except (CocontourError, KeyError, ValueError, TypeError, AttributeError):
        return None
