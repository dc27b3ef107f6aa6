"""The discrete servo model of eq. (8), the reference for the firmware.

Per joint, G(s) = Kp Kv / (s^2 + Kv s + Kp Kv), i.e. the state
x = [position, velocity] obeys x' = A x + B u with

    A = [[0, 1], [-Kp Kv, -Kv]],   B = [0, Kp Kv]^T.

Discretised exactly under a zero-order hold at Ts:

    x[k+1] = Phi x[k] + Gamma u[k],   Phi = expm(A Ts),
    Gamma = integral_0^Ts expm(A s) ds B,
    y[k] = position of x[k].

Timing (proto/README.md): the servo starts at rest at its first setpoint,
y[0] = u[0], so y[k] depends on u[0] .. u[k-1].

Phi and Gamma come here from Van Loan's block matrix expm([[A, B], [0, 0]] Ts),
evaluated by scaling and squaring a Taylor series; the firmware derives them
in closed form instead, so the two implementations check each other.
"""

from __future__ import annotations

import numpy as np


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a 20-term Taylor series."""
    norm = np.max(np.sum(np.abs(m), axis=1))
    squarings = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0.5 else 0
    a = m / 2.0**squarings
    term = np.eye(len(m))
    out = np.eye(len(m))
    for n in range(1, 21):
        term = term @ a / n
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def zoh(kp_1_s: float, kv_1_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi (2, 2), Gamma (2,)) of the zero-order-hold discretisation."""
    k = kp_1_s * kv_1_s
    m = np.zeros((3, 3))
    m[0, 1] = 1.0
    m[1, 0], m[1, 1], m[1, 2] = -k, -kv_1_s, k
    e = _expm(m * ts_s)
    return e[:2, :2], e[:2, 2]


def simulate(us: np.ndarray, kp_1_s: float, kv_1_s: float, ts_s: float) -> np.ndarray:
    """Servo outputs y (n, j) for setpoints us (n, j) rad, one servo per column."""
    us = np.asarray(us, dtype=float)
    squeeze = us.ndim == 1
    if squeeze:
        us = us[:, None]
    phi, gamma = zoh(kp_1_s, kv_1_s, ts_s)
    pos, vel = us[0].copy(), np.zeros(us.shape[1])
    ys = np.empty_like(us)
    for k in range(len(us)):
        ys[k] = pos
        pos, vel = phi[0, 0] * pos + phi[0, 1] * vel + gamma[0] * us[k], phi[1, 0] * pos + phi[1, 1] * vel + gamma[1] * us[k]
    return ys[:, 0] if squeeze else ys
