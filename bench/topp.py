"""TOPP-RA's time-optimal traversal of a contour by robot A alone (robot B still).

The mono case of the paper, solved exactly instead of by the tree search:
robot A's joint path is the inverse kinematics of the contour points (dense,
parameterised by arc length s in metres), robot B holds its start joints.
toppra (bench/requirements.txt; the cocontour package never imports it)
computes the time-optimal parameterisation under robot A's joint
acceleration limits (and velocity limits, if the cell sets them), starting
and ending at rest. Its trajectory is then sampled at Ts and checked
independently: second differences at Ts (at rest before and after) against
the limits. TOPP-RA enforces the limits at its grid points only; where the
sampled stream exceeds them, time is stretched by a factor lambda
(accelerations scale by 1 / lambda^2) until it is within them, and both
results are kept.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from cocontour.core.cell import Cell
from cocontour.core.contour import Contour
from cocontour.plan.fastest import CHECK_RTOL, worst_limit_ratio
from cocontour.core.kinematics import fk_arm_local, ik_arm_local


@dataclass
class ToppResult:
    duration_s: float           # TOPP-RA's own duration
    sampled_ratio: float        # independent check of its stream at Ts: max peak / limit
    scaled_duration_s: float    # after stretching time until the stream is within limits
    scaled_ratio: float
    stretch: float              # lambda (1.0 if no stretch was needed)
    qs: np.ndarray              # (n, 4) the stream within limits, at Ts
    path_points: int
    gridpoints: int
    wall_s: float
    scheme: str


def robot_a_joint_path(cell: Cell, contour: Contour, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """(ss (n,), qs_a (n, 2)): robot A's joints along the contour, B still at its start."""
    q0 = np.asarray(cell.start_q_rad, dtype=float)
    ss = np.linspace(0.0, contour.length, n_points)
    xa0, ya0 = fk_arm_local(cell.a, q0[0], q0[1])
    pts = contour.points(ss) + np.array([xa0, ya0])
    elbow = 1 if q0[1] >= 0 else -1
    alpha, beta = ik_arm_local(cell.a, pts[:, 0], pts[:, 1], elbow)
    qs = np.unwrap(np.stack([alpha, beta], axis=1), axis=0)
    return ss, qs


def sample(traj, duration_s: float, ts_s: float, stretch: float = 1.0) -> np.ndarray:
    """Joint positions of traj at t = k Ts on the stretched clock t' = t / stretch."""
    n = int(math.ceil(duration_s * stretch / ts_s - 1e-9)) + 1
    t = np.minimum(np.arange(n) * ts_s / stretch, duration_s)
    return np.asarray(traj(t))


def topp_mono(cell: Cell, contour: Contour, path_points: int = 2001, gridpoints: int = 1001,
              interpolation: bool = True) -> ToppResult:
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    t0 = time.perf_counter()
    ss, qa = robot_a_joint_path(cell, contour, path_points)
    path = ta.SplineInterpolator(ss, qa)
    scheme = constraint.DiscretizationType.Interpolation if interpolation else constraint.DiscretizationType.Collocation
    cons = [constraint.JointAccelerationConstraint(np.array(cell.a.accel_limit_rad_s2), discretization_scheme=scheme)]
    if cell.a.vel_limit_rad_s is not None:
        vl = np.array(cell.a.vel_limit_rad_s)
        cons.append(constraint.JointVelocityConstraint(np.stack([-vl, vl], axis=1)))
    grid = np.linspace(0.0, contour.length, gridpoints)
    inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory(0.0, 0.0)
    if traj is None:
        raise RuntimeError("toppra found no parameterisation (the path is infeasible at rest?)")
    duration = float(traj.duration)
    qb = np.asarray(cell.start_q_rad[2:4], dtype=float)

    def stream(stretch: float) -> np.ndarray:
        a = sample(traj, duration, cell.ts_s, stretch)
        return np.hstack([a, np.broadcast_to(qb, (len(a), 2))])

    qs = stream(1.0)
    ratio = worst_limit_ratio(cell, qs)
    stretch, qs_ok, ratio_ok = 1.0, qs, ratio
    if ratio > 1.0 + CHECK_RTOL:
        # bracket: accelerations scale about as 1 / stretch^2; then bisect to 1e-4
        lo, hi = 1.0, math.sqrt(ratio) * 1.001
        while worst_limit_ratio(cell, stream(hi)) > 1.0 + CHECK_RTOL:
            lo, hi = hi, hi * 1.05
        while hi / lo > 1.0 + 1e-4:
            mid = math.sqrt(lo * hi)
            if worst_limit_ratio(cell, stream(mid)) > 1.0 + CHECK_RTOL:
                lo = mid
            else:
                hi = mid
        stretch = hi
        qs_ok = stream(stretch)
        ratio_ok = worst_limit_ratio(cell, qs_ok)
    return ToppResult(
        duration_s=duration,
        sampled_ratio=ratio,
        scaled_duration_s=duration * stretch,
        scaled_ratio=ratio_ok,
        stretch=stretch,
        qs=qs_ok,
        path_points=path_points,
        gridpoints=gridpoints,
        wall_s=time.perf_counter() - t0,
        scheme="interpolation" if interpolation else "collocation",
    )
