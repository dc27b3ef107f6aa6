"""Servo-lag compensation: setpoints whose servo response is the desired joints.

The servo of eq. (8) (servo.py) is, per joint, the discrete system

    x[k+1] = Phi x[k] + Gamma u[k],   y[k] = x[k][0]   (position; x[1] = velocity)

whose transfer function from u to y is

    G(z) = (b1 z + b2) / (z^2 + a1 z + a2),   b1 = Gamma1,
    b2 = Phi12 Gamma2 - Phi22 Gamma1.

Its zero -b2/b1 is the *sampling zero* of the zero-order hold (the continuous
model has none): at Kp 25/s, Kv 150/s, Ts 1 ms it is at -0.9512, inside the
unit circle but close to -1. We invert the model exactly, one step at a
time: knowing the state x[k], the setpoint

    u[k] = (r[k+1] - Phi11 p[k] - Phi12 v[k]) / Gamma1

puts the position at the target r[k+1] one sample later, so y = r exactly.
What is left free is the velocity, which then follows the zero dynamics
v[k+1] = z0 v[k] + (forced by r): a mode that alternates in sign and decays
as |z0|^k (0.951 per sample, 1/e in 20 samples). Exact inversion is stable
because |z0| < 1; it is refused (InputError) where the sampling zero is not
well inside the unit circle (|z0| > MAX_ZERO_ABS), where ZPETC's
approximate inverse would be needed instead.

Ends. The servo starts at rest at its first setpoint (y[0] = u[0]), so
y[1] = u[0] whatever comes next: the first desired sample is therefore held
for one more sample (the target is r = q_d[0], q_d[0], q_d[1], ...), which
delays the motion by one Ts and makes y = r exact from the first sample.
The plan ends at rest, but the alternating mode is still ringing in the
setpoints when the desired joints stop: the target is held at q_d[-1] for as
many samples as it takes the mode's velocity to decay below the settling
bound (tens to a few hundred samples), then the setpoint is q_d[-1] itself,
held. The bound is END_VEL_RAD_S (1e-9 rad/s: from there the servo, fed
q_d[-1], moves at most about v / 30 s^-1 < 1e-10 rad, a tenth of
RESPONSE_TOL_RAD), or the inversion's own rounding floor if that is larger:
the velocity is recomputed from positions each step, so it cannot decay
below about 2 eps |q| / Ts (1.1e-12 rad/s for beta_A of the paper's plan);
FLOOR_FACTOR times that keeps the test clear of it at any scale. So the compensated stream is longer than the desired one
by 1 + pad samples, and its desired joints are r over the same rows. A
joint whose desired motion is constant (robot B in the mono plan) gets that
constant as its setpoint, exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.servo import linear_recurrence, simulate, zoh

# Exact inversion is used only with a sampling zero at most this far from 0.
MAX_ZERO_ABS = 0.99
# The end pad lasts until the ringing mode's velocity is below this (rad/s),
# or below FLOOR_FACTOR times the inversion's rounding floor 2 eps |q| / Ts.
END_VEL_RAD_S = 1e-9
FLOOR_FACTOR = 64.0
# The servo's simulated response must reproduce the plan within this.
RESPONSE_TOL_RAD = 1e-9
# At most this many samples of end pad (never reached for a stable zero:
# a decay of 0.99 per sample takes about 2800 samples from 1 rad/s).
MAX_PAD = 20_000


@dataclass
class Compensation:
    """A compensated stream: setpoints us to send, desired joints qds they produce."""

    us: np.ndarray  # (N, j) rad, setpoints
    qds: np.ndarray  # (N, j) rad, desired joints (the servo's response to us)
    zero: float  # the sampling zero -b2/b1
    pad_start: int  # samples added before the desired joints (1)
    pad_end: int  # samples added after them
    response_error: float = float("nan")  # max |servo response - qds|, rad (compensate_plan checks it)

    def info(self) -> dict:
        """What PLAN.json records under 'compensation'."""
        return {
            "method": "exact-inversion",
            "sampling_zero": self.zero,
            "pad_start": self.pad_start,
            "pad_end": self.pad_end,
            "max_lead_rad": float(np.max(np.abs(self.us - self.qds))),
            "max_step_rad": float(np.max(np.abs(np.diff(self.us, axis=0)))) if len(self.us) > 1 else 0.0,
            "response_error_rad": self.response_error,
        }


def sampling_zero(kp_1_s: float, kv_1_s: float, ts_s: float) -> float:
    """The zero -b2/b1 of the ZOH transfer function of eq. (8)."""
    phi, gamma = zoh(kp_1_s, kv_1_s, ts_s)
    b1 = gamma[0]
    b2 = phi[0, 1] * gamma[1] - phi[1, 1] * gamma[0]
    return float(-b2 / b1)


def settle_bound(qds: np.ndarray, ts_s: float) -> float:
    """The end pad's settling bound on the ringing velocity (rad/s): see the module text."""
    floor = 2.0 * np.finfo(float).eps * max(1.0, float(np.max(np.abs(qds)))) / ts_s
    return max(END_VEL_RAD_S, FLOOR_FACTOR * floor)


def compensate(qds: np.ndarray, kp_1_s: float, kv_1_s: float, ts_s: float) -> Compensation:
    """Setpoints for desired joints qds (n, j) rad, at rest at both ends (see the module text)."""
    qds = np.asarray(qds, dtype=float)
    if qds.ndim != 2 or len(qds) < 1:
        raise InputError(f"compensation needs desired joints shaped (n, joints), got {qds.shape}")
    if not np.all(np.isfinite(qds)):
        raise InputError("compensation needs finite desired joints")
    z0 = sampling_zero(kp_1_s, kv_1_s, ts_s)
    if not abs(z0) <= MAX_ZERO_ABS:
        raise InputError(
            f"the servo model (Kp {kp_1_s:g}/s, Kv {kv_1_s:g}/s, Ts {ts_s:g} s) has its sampling zero at {z0:.4f}, "
            f"too close to the unit circle (|z| > {MAX_ZERO_ABS}) for exact inversion; plan with --no-compensation"
        )
    phi, gamma = zoh(kp_1_s, kv_1_s, ts_s)
    n, nj = qds.shape
    end = qds[-1]
    # target r: the first sample held once more, then the desired joints
    targets = np.vstack([qds[:1], qds])
    # With the position put on target every sample (p[k] = r[k]), the setpoint
    #   u[k] = (r[k+1] - Phi11 r[k] - Phi12 v[k]) / Gamma1                       (k >= 1)
    # leaves the velocity the first-order recurrence (its pole is the sampling zero)
    #   v[k+1] = z0 v[k] + c1 r[k] + c2 r[k+1],  c1 = Phi21 - Gamma2 Phi11 / Gamma1, c2 = Gamma2 / Gamma1,
    # from v[1] = 0 (u[0] = r[0] holds the servo at rest). Past the targets r stays at the end.
    zr = phi[1, 1] - gamma[1] * phi[0, 1] / gamma[0]
    c1, c2 = phi[1, 0] - gamma[1] * phi[0, 0] / gamma[0], gamma[1] / gamma[0]
    settled = settle_bound(qds, ts_s)

    def velocities(rs: np.ndarray, v1: np.ndarray) -> np.ndarray:
        """v[1 ..] for targets rs = r[1 ..], from v[1] = v1."""
        bs = (c1 * rs[:-1] + c2 * rs[1:])[:, None, :]
        return linear_recurrence(np.array([[zr]]), v1[None, :], bs)[:, 0, :]

    vel = velocities(targets[1:], np.zeros(nj))  # v[1] .. v[n]
    rs = targets
    if np.max(np.abs(vel[-1])) > settled:  # the end pad: the ringing mode decays as |z0|^k
        steps = math.log(settled / np.max(np.abs(vel[-1]))) / math.log(abs(zr))
        pad = min(MAX_PAD, int(math.ceil(steps)) + 2)
        tail = velocities(np.vstack([end, np.broadcast_to(end, (pad, nj))]), vel[-1])[1:]
        done = np.flatnonzero(np.max(np.abs(tail), axis=1) <= settled)
        if not done.size:
            raise InputError(
                f"compensation: the servo's ringing mode (sampling zero {z0:.4f}) still moves at "
                f"{np.max(np.abs(tail[-1])):.3g} rad/s after {pad} samples of end pad, above the settling bound "
                f"{settled:.3g} rad/s; plan with --no-compensation")
        vel = np.vstack([vel, tail[: done[0] + 1]])
        rs = np.vstack([targets, np.broadcast_to(end, (done[0] + 1, nj))])
    # u[0] = r[0]; u[k] for k = 1 .. K - 1 (K = len(vel): the first settled sample); then the end
    # position itself, the last setpoint, held after the stream
    us = np.vstack([qds[:1], (rs[2:] - phi[0, 0] * rs[1:-1] - phi[0, 1] * vel[:-1]) / gamma[0], end[None]])
    still = np.all(qds == qds[0], axis=0)
    us[:, still] = qds[0, still]  # a joint that holds still: exactly, not to the inversion's rounding
    qd_out = np.vstack([targets, np.broadcast_to(end, (len(us) - len(targets), nj))])
    return Compensation(us=us, qds=qd_out, zero=z0, pad_start=1, pad_end=len(us) - len(targets))


def compensate_plan(cell, qds: np.ndarray) -> Compensation:
    """compensate() with the cell's servo, checked: the servo's response is the plan.

    The joints then move as qds does (delayed one sample, then held), so the
    planner's limit checks on qds are checks on the joint motion; the
    response is simulated here (servo.py, independent code) and must equal
    qds within RESPONSE_TOL_RAD, and its accelerations must keep the cell's
    limits (within rounding).
    """
    comp = compensate(qds, cell.kp_1_s, cell.kv_1_s, cell.ts_s)
    ys = simulate(comp.us, cell.kp_1_s, cell.kv_1_s, cell.ts_s)
    err = float(np.max(np.abs(ys - comp.qds)))
    if not err <= RESPONSE_TOL_RAD:
        raise InputError(f"compensation: the servo's response is {err:.3g} rad off the plan (tolerance "
                         f"{RESPONSE_TOL_RAD:g}); plan with --no-compensation")
    acc = np.abs(np.diff(np.vstack([ys[:1], ys, ys[-1:]]), 2, axis=0)) / cell.ts_s**2
    over = acc > np.asarray(cell.accel_limits) * (1 + 1e-6) + 1e-9
    if np.any(over):
        k, j = map(int, np.argwhere(over)[0])
        raise InputError(f"compensation: the servo's response would accelerate joint {j} at {acc[k, j]:.4g} rad/s^2 "
                         f"at t = {k * cell.ts_s:.3f} s, beyond its limit; plan with --no-compensation")
    comp.response_error = err
    return comp
