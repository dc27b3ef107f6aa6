"""Choosing the split Λ of the relative motion between the two robots: shared
by the balanced planner and the time-optimal one (topp).

Λ (2 x 2) gives robot A's share of the relative motion; these are the search
tools over it: a plain deterministic Nelder-Mead, the mirror starts, and a tie
break towards the even split.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..core.cell import Cell
from ..core.kinematics import jacobian


def tie_break(x: np.ndarray) -> float:
    """A tiny pull towards the even split Λ = I / 2: it settles the parts of Λ that the motion never
    uses (a straight contour leaves one column free) without moving the optimum measurably."""
    return 1e-7 * float(np.sum(np.square(x - np.array([0.5, 0.0, 0.0, 0.5]))))


def nelder_mead(f: Callable[[np.ndarray], float], x0: np.ndarray, step: float, iters: int) -> tuple[np.ndarray, float]:
    """A plain Nelder-Mead simplex search (deterministic), minimising f from x0."""
    n = len(x0)
    pts = [np.array(x0, dtype=float)] + [np.array(x0, dtype=float) + step * np.eye(n)[i] for i in range(n)]
    vals = [f(p) for p in pts]
    for _ in range(iters):
        order = np.argsort(vals)
        pts, vals = [pts[i] for i in order], [vals[i] for i in order]
        if np.max(np.abs(np.array(pts) - pts[0])) < 1e-7:  # the simplex has shrunk onto a point
            break
        centre = np.mean(pts[:-1], axis=0)
        xr = centre + (centre - pts[-1])
        fr = f(xr)
        if fr < vals[0]:
            xe = centre + 2.0 * (centre - pts[-1])
            fe = f(xe)
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = centre + 0.5 * (pts[-1] - centre)
            fc = f(xc)
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                pts = [pts[0] + 0.5 * (p - pts[0]) for p in pts]
                vals = [vals[0]] + [f(p) for p in pts[1:]]
    i = int(np.argmin(vals))
    return pts[i], float(vals[i])


def mirror_splits(cell: Cell) -> list[np.ndarray]:
    """Splits under which robot B's joint motion is a signed permutation of A's, to first order.

    With qdot_A = A Pdot_A and qdot_B = B Pdot_B at the start (A = J_A^-1, B = J_B^-1 M,
    M the mirror of eq. 4), Λ = A^-1 (B A^-1 - P)^-1 B gives qdot_B = P qdot_A: the two
    robots' peak joint speeds are then equal (H = 0 to first order). Starting points only.
    """
    q0 = cell.start_q_rad
    try:
        A = np.linalg.inv(jacobian(cell.a, q0[0], q0[1]))
        B = np.linalg.inv(jacobian(cell.b, q0[2], q0[3])) @ np.diag([-1.0, 1.0])
        G = B @ np.linalg.inv(A)
    except np.linalg.LinAlgError:  # an arm starts stretched out or folded: no such start
        return []
    out = []
    for perm in (np.eye(2), np.array([[0.0, 1.0], [1.0, 0.0]])):
        for sg in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            P = np.diag(sg) @ perm
            with np.errstate(all="ignore"):
                try:
                    lam = np.linalg.solve(A, np.linalg.solve(G - P, B))
                except np.linalg.LinAlgError:
                    continue
            if np.all(np.isfinite(lam)) and np.max(np.abs(lam)) < 10:
                out.append(lam)
    return out
