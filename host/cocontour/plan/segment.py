"""What the paper's segment structure demands of the derived robot: a check before the tree search.

In the paper's method robot A's joint accelerations are constant over each
segment of T (eq. 10: one k per segment), so over a segment robot A's tool
acceleration changes only through its own configuration and speed, which
move little in 50 ms. Whatever the *change* of the relative acceleration the
contour asks for within one segment, robot B has to supply it by itself. In
B's joint space, with d(t) robot B's joint acceleration when it follows the
contour alone (robot A held at its start), B's acceleration in a plan is
about d(t) + c over a segment, with c (what A adds) constant over it, so per
joint of robot B

    demand = (max d(t) - min d(t)) / (2 a_lim)   over the samples inside one segment

must be at most 1, for any choice of robot A's k on that segment: there is no
c that puts both ends of a range wider than 2 a_lim within [-a_lim, a_lim].
The samples are those of the search's own stream (the profile at Ts, the
segments at multiples of T), second differences at Ts centred strictly
inside a segment (at a knot, A's acceleration changes).

The model neglects how the velocity-product terms and both arms' Jacobians
change within one segment when robot A moves too; the check refuses only a
demand above 1 + MARGIN (README, the planner's choices). `check_segments`
raises InfeasibleError naming the point and what would pass this check (a
lower --speed, --profile adaptive) before any search.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.cell import Cell
from ..core.contour import Contour
from ..core.errors import InfeasibleError
from ..core.kinematics import Robot, relative
from ..core.profile import limited, trapezoids

# A segment's demand above 1 + MARGIN is refused. The corpus's plans reach 0.88 (star.csv, adaptive),
# the search got through segments of 0.97 (noisy_wave.csv); the cells it could not plan were at 1.43
# and 2.52, at the very segments where it ran out of budget.
MARGIN = 0.1


def segment_count(cell: Cell, profile) -> int:
    """Segments of length T covering the profile's duration."""
    return max(1, math.ceil(profile.duration_s / cell.segment_s - 1e-9))


def contour_samples(cell: Cell, contour: Contour, profile, n_samples: int) -> np.ndarray:
    """(n, 2) desired relative position at t = k Ts, placed at the cell's start."""
    t = np.arange(n_samples) * cell.ts_s
    c0 = np.array(relative(cell, np.array(cell.start_q_rad)))
    return contour.points(profile.s(t)) + c0


def segment_demand(cell: Cell, crel: np.ndarray, n_seg: int) -> np.ndarray:
    """(n_seg, 2) per segment and joint of robot B: the range of its joint acceleration following
    the contour alone, over the samples inside the segment, over 2 a_lim (module text).

    crel: (n_seg N + 1, 2) the desired relative position at the stream's samples (paper.contour_samples).
    """
    n_sub, ts = cell.segment_factor, cell.ts_s
    q0 = np.array(cell.start_q_rad, dtype=float)
    rob_a, rob_b = Robot(cell.a, None, 1 if q0[1] >= 0 else -1), Robot(cell.b, cell.x_b0_m, 1 if q0[3] >= 0 else -1)
    qb, ok = rob_b.ik(rob_a.fk(q0[0:2]) - crel)  # robot B alone: X_B = X_A - X_in
    if n_sub < 3 or not np.all(ok):  # nothing inside a segment, or out of B's reach alone: no verdict
        return np.zeros((n_seg, 2))
    acc = np.diff(qb, 2, axis=0) / ts**2  # row k: centred at sample k + 1 (the last at the last knot but one)
    acc = np.vstack([acc, acc[-1:]])  # (n_seg N, 2); the padding row is centred at the last knot: left out
    inner = acc.reshape(n_seg, n_sub, 2)[:, : n_sub - 1]  # centres i N + 1 .. i N + N - 1
    return (inner.max(axis=1) - inner.min(axis=1)) / (2.0 * np.asarray(cell.accel_limits[2:4], dtype=float))


def check_segments(cell: Cell, contour: Contour, profile, crel: np.ndarray, n_seg: int) -> None:
    """Refuse (InfeasibleError) a profile whose change of acceleration within a segment robot B
    cannot follow by itself (module text), naming the point and what passes this check."""
    d = segment_demand(cell, crel, n_seg)
    worst = d.max(axis=1)
    i = int(np.argmax(worst))
    if worst[i] <= 1.0 + MARGIN:
        return
    j = int(np.argmax(d[i]))
    n_sub, T = cell.segment_factor, cell.segment_s
    k = i * n_sub + 1 + int(np.argmax(_inner_range_centre(cell, crel, i, j)))
    t = k * cell.ts_s
    s = float(np.asarray(profile.s(t)))
    p = contour.points(s)[0]
    raise InfeasibleError(
        f"the paper's method cannot follow the contour with this profile: at s = {s * 1e3:.4g} mm of "
        f"{contour.length * 1e3:.4g} mm, point ({p[0] * 1e3:.4g}, {p[1] * 1e3:.4g}) mm from the contour's start "
        f"(segment {i + 1} of {n_seg}, t = {i * T:.2f} .. {(i + 1) * T:.2f} s), robot A's joint accelerations are "
        f"constant over the segment of {T * 1e3:g} ms, so robot B alone must follow how the contour's acceleration "
        f"changes within it, and that needs {worst[i]:.3g} times the range of its {('alpha', 'beta')[j]}_B "
        f"acceleration limit. Try " + "; or ".join(_hints(cell, contour, profile)))


def _inner_range_centre(cell: Cell, crel: np.ndarray, i: int, j: int) -> np.ndarray:
    """|deviation from the segment's mid-range| of robot B's joint j acceleration inside segment i."""
    n_sub = cell.segment_factor
    q0 = np.array(cell.start_q_rad, dtype=float)
    rob_a, rob_b = Robot(cell.a, None, 1 if q0[1] >= 0 else -1), Robot(cell.b, cell.x_b0_m, 1 if q0[3] >= 0 else -1)
    qb, _ = rob_b.ik(rob_a.fk(q0[0:2]) - crel[i * n_sub : (i + 1) * n_sub + 1])
    acc = np.diff(qb[:, j], 2)
    return np.abs(acc - 0.5 * (acc.max() + acc.min()))


def _hints(cell: Cell, contour: Contour, profile) -> list[str]:
    """What passes this check: a lower cruise speed of the same profile, the adaptive profile, balanced."""

    def passes(prof) -> bool:
        n = segment_count(cell, prof)
        crel = contour_samples(cell, contour, prof, n * cell.segment_factor + 1)
        return float(segment_demand(cell, crel, n).max()) <= 1.0 + MARGIN

    hints = []
    v, a = getattr(profile, "v_lim_m_s", None), getattr(profile, "a_lim_m_s2", None)
    kind = getattr(profile, "kind", "trapezoid")
    if v is not None and a is not None:
        for f in (0.8, 0.65, 0.5, 0.4, 0.3, 0.2):
            v_try = float(f"{f * v:.2g}")
            try:  # the adaptive profile at a lower v_lim is the same two passes under the lower cap
                prof = (limited(profile.knots_m, np.sqrt(np.maximum(profile.xs, 0.0)), v_try, a) if kind == "adaptive"
                        else trapezoids(contour.length, contour.stops, v_try, a))
            except InfeasibleError:
                continue
            if passes(prof):
                hints.append(f"--speed {v_try:g} (passes this check)")
                break
    if kind != "adaptive":
        hints.append("--profile adaptive (slows down where the contour is tight)")
    hints.append("--method balanced (splits the motion between the robots at every sample)")
    return hints
