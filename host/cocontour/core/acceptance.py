"""Acceptance: is the run that was recorded the motion the plan asked for?

`upload` and `simulate` judge every run they write by three checks, on the
cycles recorded (a lost cycle, a NaN row, is not judged: the summary counts
those):

  servo band     every achieved joint within `band_rad` of the reference servo
                 model (eq. 8, from rest at the plan's first sample) driven by
                 the plan's setpoints as sent; over CAN the feedback is
                 rounded to the protocol's quantum, so the default band is one
                 quantum. A node that took other setpoints, other gains, a
                 forged feedback or a held setpoint leaves this band.
  joint limits   the peak |acceleration| of the achieved joints (the run's
                 metrics: second differences over its accel stride, the
                 report's filter) within each joint's limit, plus what the
                 feedback's rounding alone can add (metrics.quantisation_bound).
  contour error  the largest achieved contour error within `contour_max_m`
                 (`--max-contour-error`, by default the cell's
                 [acceptance] contour_error_max_m).
The run's metrics need the plan's contour: for a plan that names none (one
made outside `cocontour plan`) only the servo band is judged.

A run fails acceptance when any check fails, or when it is incomplete; the
verdict goes into RUN.json as "accepted" and "acceptance" (the reasons, and
each check's figure and bound), and the command exits EXIT_NOT_ACCEPTED.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .metrics import JOINTS, quantisation_bound
from .servo import linear_recurrence, zoh

EXIT_NOT_ACCEPTED = 3   # distinct from 1 (an error, or an incomplete run) and 2 (a usage error)
LIMIT_RTOL = 1e-6       # a planned peak exactly at the limit, to rounding


def check_contour_bound(bound_m: float | None) -> None:
    """--max-contour-error: None (the cell's) or a length >= 0 in metres; InputError otherwise."""
    import math

    from .errors import InputError

    if bound_m is not None and not (math.isfinite(bound_m) and bound_m >= 0):
        raise InputError(f"--max-contour-error must be a length in metres >= 0, got {bound_m!r} "
                         "(default: the cell's [acceptance] contour_error_max_m)")


def contour_bound(cell: Any, bound_m: float | None) -> float:
    """The contour-error bound of a run: --max-contour-error (checked), else the cell's."""
    check_contour_bound(bound_m)
    return cell.contour_error_max_m if bound_m is None else bound_m


class ServoReference:
    """The reference servo model of a plan, one chunk of cycles at a time (constant memory).

    outputs(us) gives y for the next len(us) cycles from their setpoints us
    (n, 4): y[k] depends on u[0] .. u[k-1], and the servo starts at rest at
    the first setpoint, as core.servo.simulate.
    """

    def __init__(self, kp_1_s: float, kv_1_s: float, ts_s: float) -> None:
        self.phi, self.gamma = zoh(kp_1_s, kv_1_s, ts_s)
        self.state: np.ndarray | None = None        # (2, 4): position, velocity

    def outputs(self, us: np.ndarray) -> np.ndarray:
        us = np.asarray(us, dtype=float)
        if len(us) == 0:
            return np.empty((0, us.shape[1] if us.ndim == 2 else 4))
        if self.state is None:
            self.state = np.stack([us[0], np.zeros(us.shape[1])])
        xs = linear_recurrence(self.phi, self.state, self.gamma[None, :, None] * us[:, None, :])
        self.state = xs[-1].copy()          # not a view that keeps the chunk alive
        return xs[:-1, 0, :]


class Acceptance:
    """The servo-band check of a run fed in chunks of consecutive cycles, and the verdict.

    plan_us: (N, 4) setpoints (rad) as the nodes received them (already
    quantised), or anything whose [a:b] gives those rows (upload/plan_raws.py).
    update(k0, achieved) compares achieved (n, 4) for cycles k0 .. k0 + n - 1
    with the reference; chunks must come in cycle order from 0 without gaps
    (NaN rows for lost cycles).
    """

    def __init__(self, plan_us: Any, kp_1_s: float, kv_1_s: float, ts_s: float, band_rad: float) -> None:
        self.plan_us = plan_us
        self.band_rad = band_rad
        self.ts_s = ts_s
        self.reference = ServoReference(kp_1_s, kv_1_s, ts_s)
        self.next_k = 0
        self.deviation = np.zeros(4)              # per joint, max |achieved - reference|
        self.worst_cycle = -1
        self.judged = 0

    def update(self, k0: int, achieved: np.ndarray) -> None:
        if len(achieved) == 0:
            return
        if k0 != self.next_k:
            raise ValueError(f"acceptance: cycles {k0}.. came after {self.next_k - 1}: chunks must be consecutive")
        achieved = np.asarray(achieved, dtype=float)
        ref = self.reference.outputs(np.asarray(self.plan_us[k0:k0 + len(achieved)], dtype=float))
        self.next_k = k0 + len(achieved)
        ok = np.all(np.isfinite(achieved), axis=1)
        if not ok.any():
            return
        dev = np.abs(achieved[ok] - ref[ok])
        self.judged += int(ok.sum())
        worst = np.max(dev, axis=0)
        if np.max(worst) > np.max(self.deviation):
            self.worst_cycle = int(k0 + np.flatnonzero(ok)[np.argmax(np.max(dev, axis=1))])
        self.deviation = np.maximum(self.deviation, worst)

    def verdict(self, metrics: dict[str, Any] | None, accel_limits: np.ndarray, contour_max_m: float,
                quantum_rad: float | None = None, incomplete: str | None = None,
                has_contour: bool = True) -> dict[str, Any]:
        """{"accepted", "reasons", "checks"}: the servo band judged here, then motion_verdict's
        checks (its arguments)."""
        reasons: list[str] = []
        if incomplete is not None:
            reasons.append(f"the run is incomplete ({incomplete})")
        dev = float(np.max(self.deviation))
        checks: dict[str, Any] = {
            "servo_band": {"deviation_max_rad": dev, "band_rad": self.band_rad,
                           "deviation_rad": dict(zip(JOINTS, map(float, self.deviation))),
                           "worst_cycle": self.worst_cycle, "cycles_judged": self.judged}}
        if self.judged == 0:
            reasons.append("no cycle's feedback was recorded: the servo band cannot be judged")
        elif dev > self.band_rad:
            j = int(np.argmax(self.deviation))
            reasons.append(f"the achieved joints left the reference servo model's band: {JOINTS[j]} by "
                           f"{dev:.3g} rad at cycle {self.worst_cycle} (band {self.band_rad:.3g} rad)")
        motion = motion_verdict(metrics, accel_limits, contour_max_m, self.ts_s, quantum_rad, has_contour)
        return {"accepted": not (reasons or motion["reasons"]), "reasons": reasons + motion["reasons"],
                "checks": {**checks, **motion["checks"]}}


def motion_verdict(metrics: dict[str, Any] | None, accel_limits: np.ndarray, contour_max_m: float, ts_s: float,
                   quantum_rad: float | None = None, has_contour: bool = True) -> dict[str, Any]:
    """{"accepted", "reasons", "checks"} of the joint limits and the contour error alone (a
    simulated run, which is the servo model itself, has no servo band). metrics is the run's
    (core.metrics / record's; None where the plan names no contour, has_contour False, or too
    few cycles came), accel_limits (4,) rad/s^2, quantum_rad the feedback's rounding (None: exact)."""
    reasons: list[str] = []
    checks: dict[str, Any] = {}
    if metrics is None:
        checks["joint_limits"] = checks["contour_error"] = "not judged: " + (
            "the plan names no contour" if not has_contour else "fewer than 3 cycles recorded")
        if has_contour:
            reasons.append("fewer than 3 cycles recorded: the joint limits cannot be judged")
        return {"accepted": not reasons, "reasons": reasons, "checks": checks}
    stride = int(metrics.get("accel_stride", 1))
    margin = 0.0 if quantum_rad is None else quantisation_bound(quantum_rad, ts_s, stride)
    peaks = np.array([metrics["peak_acc_rad_s2"][j] for j in JOINTS])
    bounds = np.asarray(accel_limits, dtype=float) * (1 + LIMIT_RTOL) + margin
    checks["joint_limits"] = {"peak_acc_rad_s2": dict(zip(JOINTS, map(float, peaks))),
                              "bound_rad_s2": dict(zip(JOINTS, map(float, bounds))),
                              "accel_stride": stride}
    for j in range(4):
        if peaks[j] > bounds[j]:
            reasons.append(f"{JOINTS[j]} accelerated at {peaks[j]:.4g} rad/s^2, over its limit "
                           f"{accel_limits[j]:.4g} (+{margin:.2g} for the feedback's rounding)")
    if "contour_error_max_m" in metrics:
        err = float(metrics["contour_error_max_m"])
        checks["contour_error"] = {"max_m": err, "bound_m": contour_max_m}
        if err > contour_max_m:
            reasons.append(f"the achieved contour error reached {err * 1e6:.4g} um, over the bound "
                           f"{contour_max_m * 1e6:.4g} um (--max-contour-error)")
    return {"accepted": not reasons, "reasons": reasons, "checks": checks}


def verdict_line(what: str, verdict: dict[str, Any]) -> str:
    """The first line of a run's summary: accepted, or not and why (core/acceptance.py)."""
    if verdict["accepted"]:
        judged = [k.replace("_", " ") for k, v in verdict["checks"].items() if isinstance(v, dict)]
        return f"{what}: run accepted ({', '.join(judged)} within bounds)"
    return f"{what}: run NOT ACCEPTED: " + "; ".join(verdict["reasons"])
