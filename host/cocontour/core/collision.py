"""Jamming and collision: the distance between the two arms' links over a motion.

The model. Each arm is two capsules (a segment swept by a disc of the arm's
``link_radius_m``): link 2 from its base to its elbow, and link 3 from its
elbow towards its tool, stopped ``tool_length_m`` short of the tool point.
That end of link 3 is the tool (robot A) or the workpiece holder (robot B):
the tool of A touches the workpiece held by B at the contour, so those two
ends always meet and are left out. Four pairs are checked, each link of A
against each link of B (an arm's own links do not count):

    clearance = |closest points of the two segments| - r_A - r_B      (m)

and a plan keeps the cell's ``min_clearance_m`` when every pair does at every
sample of its stream at Ts. Between samples the links move by at most
(peak joint speed x reach x Ts): about 0.1 mm in the paper's case, far
below its margin; the check does not interpolate.

Segment-segment distance (`segment_distance`) is exact in the plane: 0 where
the segments cross, else the least of the four end-to-segment distances;
vectorised over any leading shape, and correct for parallel, near-parallel
and zero-length segments.

Arrays: positions are (..., 2) in metres in the global frame (robot A's base
at the origin, robot B's at (x_B0, 0), eq. 4); joint streams (n, 4) rad in
the order [alpha_A, beta_A, alpha_B, beta_B].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cell import Arm, Cell
from .errors import CollisionError

# The four pairs (link of A, link of B), in the column order of `clearances`.
PAIRS = ((2, 2), (2, 3), (3, 2), (3, 3))

_EPS = 1e-30  # squared length (m^2) at or below which a segment is a point (1e-15 m)


def _point_segment(px, py, ax, ay, dx, dy):
    """Distance from points (px, py) to segments a + u d, u in [0, 1] (zero-length: the point a)."""
    dd = dx * dx + dy * dy
    u = np.where(dd > _EPS, ((px - ax) * dx + (py - ay) * dy) / np.where(dd > _EPS, dd, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    return np.hypot(px - ax - u * dx, py - ay - u * dy)


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Distance (m) between segments p0-p1 and q0-q1; inputs (..., 2), output (...,).

    In the plane two segments either cross (distance 0) or are nearest at an
    end of one of them: the result is the least of the four end-to-segment
    distances, or 0 where the ends of each lie strictly on both sides of the
    other. No division by a near-zero sine, so near-parallel segments are as
    exact as any others.
    """
    ax, ay, bx, by = p0[..., 0], p0[..., 1], p1[..., 0], p1[..., 1]
    cx, cy, ex, ey = q0[..., 0], q0[..., 1], q1[..., 0], q1[..., 1]
    dpx, dpy, dqx, dqy = bx - ax, by - ay, ex - cx, ey - cy
    d = np.minimum(
        np.minimum(_point_segment(cx, cy, ax, ay, dpx, dpy), _point_segment(ex, ey, ax, ay, dpx, dpy)),
        np.minimum(_point_segment(ax, ay, cx, cy, dqx, dqy), _point_segment(bx, by, cx, cy, dqx, dqy)),
    )
    o1 = dpx * (cy - ay) - dpy * (cx - ax)  # sides of q0, q1 against the line of p
    o2 = dpx * (ey - ay) - dpy * (ex - ax)
    o3 = dqx * (ay - cy) - dqy * (ax - cx)  # sides of p0, p1 against the line of q
    o4 = dqx * (by - cy) - dqy * (bx - cx)
    cross = (np.sign(o1) * np.sign(o2) < 0) & (np.sign(o3) * np.sign(o4) < 0)
    return np.where(cross, 0.0, d)


def _arm_points(arm: Arm, base_x: float, mirror: bool, alpha: np.ndarray, beta: np.ndarray):
    """Base, elbow and the end of link 3's checked part (each (n, 2)) of one arm, global frame."""
    sx = -1.0 if mirror else 1.0
    n = np.shape(alpha)
    base = np.broadcast_to(np.array([base_x, 0.0]), n + (2,))
    elbow = base + np.stack([sx * arm.l2_m * np.sin(alpha), arm.l2_m * np.cos(alpha)], axis=-1)
    u = np.stack([sx * np.sin(alpha + beta), np.cos(alpha + beta)], axis=-1)
    end = elbow + (arm.l3_m - arm.tool_length_m) * u
    return base, elbow, end


def link_segments(cell: Cell, qs: np.ndarray) -> dict[tuple[str, int], tuple[np.ndarray, np.ndarray]]:
    """The checked segments {("A", 2): (start, end), ...}, each (n, 2) m, for joints qs (n, 4)."""
    qs = np.asarray(qs, dtype=float)
    ba, ea, ta = _arm_points(cell.a, 0.0, False, qs[..., 0], qs[..., 1])
    bb, eb, tb = _arm_points(cell.b, cell.x_b0_m, True, qs[..., 2], qs[..., 3])
    return {("A", 2): (ba, ea), ("A", 3): (ea, ta), ("B", 2): (bb, eb), ("B", 3): (eb, tb)}


def clearances(cell: Cell, qs: np.ndarray) -> np.ndarray:
    """(n, 4) capsule clearance (m, negative where they overlap) of each pair in PAIRS."""
    seg = link_segments(cell, qs)
    r = cell.a.link_radius_m + cell.b.link_radius_m

    def ends(robot: str, links: list[int], end: int) -> np.ndarray:  # (n, 4, 2): one end of each pair's link
        return np.stack([seg[(robot, link)][end] for link in links], axis=-2)

    la, lb = [a for a, _ in PAIRS], [b for _, b in PAIRS]
    # the four pairs side by side: one vectorised call
    return segment_distance(ends("A", la, 0), ends("A", la, 1), ends("B", lb, 0), ends("B", lb, 1)) - r


@dataclass(frozen=True)
class Clearance:
    """The smallest clearance over a motion and where it happens."""

    min_m: float  # smallest clearance over every pair and sample (m)
    t_s: float  # when (s)
    sample: int
    link_a: int  # the link of robot A (2 or 3) and of robot B in that pair
    link_b: int
    required_m: float  # the cell's min_clearance_m
    series_m: np.ndarray  # (n,) the smallest clearance of the four pairs at each sample

    @property
    def ok(self) -> bool:
        return self.min_m >= self.required_m

    @property
    def links(self) -> str:
        return f"robot A link {self.link_a} and robot B link {self.link_b}"

    def to_dict(self) -> dict:
        """For a plan's metadata."""
        return {
            "min_m": self.min_m,
            "t_s": self.t_s,
            "links": {"A": self.link_a, "B": self.link_b},
            "required_m": self.required_m,
            "ok": self.ok,
        }


def min_clearance(cell: Cell, qs: np.ndarray) -> Clearance:
    """The minimum clearance of a joint stream sampled at the cell's Ts (rows with NaN skipped)."""
    c = clearances(cell, qs)
    c = np.where(np.isfinite(c), c, np.inf)
    series = c.min(axis=1)
    k = int(np.argmin(series))
    j = int(np.argmin(c[k]))
    la, lb = PAIRS[j]
    return Clearance(float(series[k]), k * cell.ts_s, k, la, lb, cell.min_clearance_m, series)


def describe(c: Clearance) -> str:
    """"robot A link 3 and robot B link 2 come within 3.1 mm at t = 2.350 s (minimum clearance 5 mm)"."""
    depth = "overlap by" if c.min_m < 0 else "come within"
    return (f"{c.links} {depth} {abs(c.min_m) * 1e3:.3g} mm at t = {c.t_s:.3f} s "
            f"(minimum clearance {c.required_m * 1e3:.3g} mm)")


def check(cell: Cell, qs: np.ndarray, what: str = "the plan") -> Clearance:
    """The minimum clearance of qs; raises CollisionError when it is below the cell's minimum."""
    c = min_clearance(cell, qs)
    if not c.ok:
        where = ("the start configuration itself is too close: move robot B's base (x_b0_m) or the start "
                 "(meeting_point_m)" if c.sample == 0 else
                 "move robot B's base (x_b0_m) or the start (meeting_point_m), or try --method balanced, "
                 "which keeps the clearance")
        raise CollisionError(
            f"{what}: {describe(c)}; link radii {cell.a.link_radius_m * 1e3:.3g} and "
            f"{cell.b.link_radius_m * 1e3:.3g} mm; {where}"
        )
    return c
