"""Kinematics of the two planar arms (the paper's eqs. 4, 5, 12 and 14).

Angles are measured as in eq. (12): from the arm's Y axis, towards its X axis,

    x = l2 sin(alpha) + l3 sin(alpha + beta)
    y = l2 cos(alpha) + l3 cos(alpha + beta)

Robot A's frame is the global frame. Robot B's own frame [x_B, y_B] has its
origin at (x_B0, 0) and its x axis pointing the other way (eq. 4):
X_B = x_B0 - x_B, Y_B = y_B. So robot B is robot A's mirror image, and the
same arm formulas hold for both in their own frames.

Inverse kinematics (eq. 14) is written with atan2 so that it holds in every
quadrant:

    beta  = elbow * acos((x^2 + y^2 - l2^2 - l3^2) / (2 l2 l3))
    alpha = atan2(x, y) - atan2(l3 sin(beta), l2 + l3 cos(beta))

which equals the paper's arcsin form wherever that one is defined
(y > 0 and the arcsin arguments in their principal range).

Every function broadcasts over numpy arrays.
"""

from __future__ import annotations

import numpy as np

from .cell import Arm, Cell
from .errors import UnreachableError

# Points this close to the workspace boundary (|cos beta| > 1 by rounding
# only) are clipped onto it instead of being declared unreachable.
BOUNDARY_TOL = 1e-12


def fk_arm_local(arm: Arm, alpha, beta):
    """Tool position (x, y) in the arm's own frame (m), eq. (12)."""
    return (
        arm.l2_m * np.sin(alpha) + arm.l3_m * np.sin(alpha + beta),
        arm.l2_m * np.cos(alpha) + arm.l3_m * np.cos(alpha + beta),
    )


def jacobian(arm: Arm, alpha, beta) -> np.ndarray:
    """(..., 2, 2) d(x, y)/d(alpha, beta) of eq. (12) in the arm's own frame."""
    alpha, beta = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
    c1, s1, c12, s12 = np.cos(alpha), np.sin(alpha), np.cos(alpha + beta), np.sin(alpha + beta)
    jac = np.empty(np.broadcast(alpha, beta).shape + (2, 2))
    jac[..., 0, 0], jac[..., 0, 1] = arm.l2_m * c1 + arm.l3_m * c12, arm.l3_m * c12
    jac[..., 1, 0], jac[..., 1, 1] = -arm.l2_m * s1 - arm.l3_m * s12, -arm.l3_m * s12
    return jac


def ik_cos_beta(arm: Arm, x, y):
    """cos(beta) for a tool point (x, y) in the arm's frame; |.| > 1 is out of reach."""
    return (np.square(x) + np.square(y) - arm.l2_m**2 - arm.l3_m**2) / (2.0 * arm.l2_m * arm.l3_m)


def ik_arm_local_unchecked(arm: Arm, x, y, elbow: int):
    """Inverse kinematics without a reach check: returns (alpha, beta, reachable).

    Unreachable points give NaN angles and reachable == False.
    """
    c = ik_cos_beta(arm, x, y)
    reachable = np.abs(c) <= 1.0 + BOUNDARY_TOL
    with np.errstate(invalid="ignore"):
        beta = elbow * np.arccos(np.where(reachable, np.clip(c, -1.0, 1.0), np.nan))
        alpha = np.arctan2(x, y) - np.arctan2(arm.l3_m * np.sin(beta), arm.l2_m + arm.l3_m * np.cos(beta))
    return alpha, beta, reachable


def ik_arm_local(arm: Arm, x, y, elbow: int):
    """Inverse kinematics (alpha, beta) on the given elbow branch, eq. (14).

    Raises UnreachableError naming the first point outside the annulus
    |l2 - l3| <= r <= l2 + l3.
    """
    alpha, beta, ok = ik_arm_local_unchecked(arm, x, y, elbow)
    if not np.all(ok):
        i = int(np.argmin(np.ravel(ok)))
        xs, ys = np.ravel(np.broadcast_to(x, np.shape(ok))), np.ravel(np.broadcast_to(y, np.shape(ok)))
        r = float(np.hypot(xs[i], ys[i]))
        raise UnreachableError(
            f"point ({xs[i]:.6g}, {ys[i]:.6g}) m in the arm's frame is {r:.6g} m from its base; "
            f"the arm reaches {arm.inner_reach_m:.6g} .. {arm.reach_m:.6g} m"
        )
    return alpha, beta


def fk_a(cell: Cell, alpha, beta):
    """Robot A's tool (X_A, Y_A) in the global frame (m)."""
    return fk_arm_local(cell.a, alpha, beta)


def fk_b(cell: Cell, alpha, beta):
    """Robot B's tool (X_B, Y_B) in the global frame (m), eq. (4)."""
    x, y = fk_arm_local(cell.b, alpha, beta)
    return cell.x_b0_m - x, y


def global_to_b(cell: Cell, X, Y):
    """A global point in robot B's own frame (x_B, y_B), eq. (4) inverted."""
    return cell.x_b0_m - X, Y


def relative(cell: Cell, qs):
    """Relative position of A's tool to B's tool, eq. (5), for qs shaped (..., 4).

    X_in = X_A - X_B = x_A + x_B - x_B0,  Y_in = Y_A - Y_B = y_A - y_B.
    """
    qs = np.asarray(qs, dtype=float)
    xa, ya = fk_a(cell, qs[..., 0], qs[..., 1])
    xb, yb = fk_b(cell, qs[..., 2], qs[..., 3])
    return xa - xb, ya - yb


class Robot:
    """One arm in global coordinates: robot A's frame is global, B's mirrored."""

    def __init__(self, arm: Arm, x0: float | None, elbow: int):
        self.arm, self.x0, self.elbow = arm, x0, elbow  # x0 None: robot A

    def fk(self, q: np.ndarray) -> np.ndarray:
        x, y = fk_arm_local(self.arm, q[..., 0], q[..., 1])
        if self.x0 is not None:
            x = self.x0 - x
        return np.stack([x, y], axis=-1)

    def ik(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = p[..., 0] if self.x0 is None else self.x0 - p[..., 0]
        a, b, ok = ik_arm_local_unchecked(self.arm, x, p[..., 1], self.elbow)
        return np.stack([a, b], axis=-1), ok
