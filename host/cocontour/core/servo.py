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


# Steps per block of `linear_recurrence`.
BLOCK = 32


def linear_recurrence(a: np.ndarray, x0: np.ndarray, bs: np.ndarray) -> np.ndarray:
    """x (n + 1, d, j) of x[0] = x0, x[k+1] = a x[k] + bs[k], for a (d, d), x0 (d, j), bs (n, d, j).

    In blocks of BLOCK steps: within a block x[k0 + i] = a^i x[k0] + sum_{m<i} a^(i-1-m) bs[k0 + m],
    the sums for every block at once, then one pass over the blocks' first states. The same
    recurrence as a loop over k, to rounding (a few eps per block), in numpy's time instead of
    Python's.
    """
    a, x0, bs = np.asarray(a, float), np.asarray(x0, float), np.asarray(bs, float)
    n, d, j = bs.shape
    nb = -(-n // BLOCK)
    pad = np.zeros((nb * BLOCK - n, d, j))
    blocks = np.concatenate([bs, pad]).reshape(nb, BLOCK, d, j)
    powers = np.empty((BLOCK + 1, d, d))
    powers[0] = np.eye(d)
    for i in range(BLOCK):
        powers[i + 1] = a @ powers[i]
    # kernel[i, m] = a^(i - m) for m <= i (the input of step m, seen i - m steps later)
    idx = np.arange(BLOCK)
    lag = idx[:, None] - idx[None, :]
    kernel = np.where((lag >= 0)[:, :, None, None], powers[np.clip(lag, 0, BLOCK)], 0.0)  # (i, m, d, e)
    kernel = kernel.transpose(0, 2, 1, 3).reshape(BLOCK * d, BLOCK * d)
    # forced[b, i] = x[k0+i+1] - a^(i+1) x[k0], as one matrix product per block
    forced = (kernel @ blocks.reshape(nb, BLOCK * d, j)).reshape(nb, BLOCK, d, j)
    firsts = np.empty((nb + 1, d, j))
    firsts[0] = x0
    last = powers[BLOCK]
    for b in range(nb):
        firsts[b + 1] = last @ firsts[b] + forced[b, -1]
    free = (powers[1:].reshape(BLOCK * d, d) @ firsts[:-1]).reshape(nb, BLOCK, d, j)
    return np.concatenate([x0[None], (free + forced).reshape(nb * BLOCK, d, j)[:n]])


def simulate(us: np.ndarray, kp_1_s: float, kv_1_s: float, ts_s: float) -> np.ndarray:
    """Servo outputs y (n, j) for setpoints us (n, j) rad, one servo per column (from rest at us[0])."""
    us = np.asarray(us, dtype=float)
    squeeze = us.ndim == 1
    if squeeze:
        us = us[:, None]
    phi, gamma = zoh(kp_1_s, kv_1_s, ts_s)
    x0 = np.stack([us[0], np.zeros(us.shape[1])])
    xs = linear_recurrence(phi, x0, gamma[None, :, None] * us[:-1, None, :])
    ys = xs[:, 0, :]
    return ys[:, 0] if squeeze else ys


# The gains the nodes accept at Ts (the firmware's servo.h derives the bounds): the loop
# damped (1/sqrt(2) <= zeta <= 3), Ts small against its fastest pole, and its slowest
# decay within the 4096 samples its limit rule sums.
ZETA_MIN, ZETA_MAX = 1.0 / np.sqrt(2.0), 3.0
FAST_TS_MAX = 0.25
SLOW_TS_MIN = 4.0744e-3


def gains_problem(kp_1_s: float, kv_1_s: float, ts_s: float) -> str | None:
    """Why a node refuses Kp, Kv (> 0) at Ts, with what to change; None when it takes them.

    Found from the closed loop's poles, the roots of s^2 + Kv s + Kp Kv."""
    zeta = 0.5 * float(np.sqrt(kv_1_s / kp_1_s))
    if zeta < ZETA_MIN:
        return f"damping ratio sqrt(Kv/Kp)/2 = {zeta:.3g} is below 0.707: the servo would ring (need Kv >= 2 Kp)"
    if zeta > ZETA_MAX:
        return f"damping ratio sqrt(Kv/Kp)/2 = {zeta:.3g} is above 3: the servo would creep (need Kv <= 36 Kp)"
    poles = np.roots([1.0, kv_1_s, kp_1_s * kv_1_s])
    fast, slow = float(np.max(np.abs(poles))) * ts_s, float(np.min(-poles.real)) * ts_s
    if fast > FAST_TS_MAX:
        return (f"the fastest closed-loop pole times Ts is {fast:.3g}, above {FAST_TS_MAX}: Ts is not small "
                "against the servo's time constants (a shorter ts_s, or smaller gains)")
    if slow < SLOW_TS_MIN:
        return (f"the slowest closed-loop decay rate times Ts is {slow:.3g}, below {SLOW_TS_MIN:.3g}: the "
                "servo's response would not die out within the 4096 samples the nodes' limit rule sums "
                "(a longer ts_s, or larger gains)")
    return None
