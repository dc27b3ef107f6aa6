"""The segment check before the paper's tree search (plan/segment.py).

- Right where it refuses: on the segment it names, an oracle of its own (the
  arms' kinematics written out here, robot A moving with a constant joint
  acceleration over the segment, as in the search's stream) finds no
  acceleration of robot A, on a grid finer than the search's and for a range
  of entering velocities, that keeps robot B's sampled accelerations within
  the limits. The same oracle does find some on a segment the check passes.
- Refuses at once, naming the point, and the speed it names does plan.
- (Against exhaustive search on small random cases: tests/test_planner_lookahead.py.)
"""

from pathlib import Path

import numpy as np
import pytest

from cocontour.core import profile as profiles
from cocontour.core.errors import InfeasibleError
from cocontour.files.cell_file import load_cell
from cocontour.files.contour_file import load_contour
from cocontour.plan import paper, segment

DATA = Path(__file__).resolve().parent / "data" / "contours"
CELL = load_cell(None)


def fk(l2, l3, a, b):
    return l2 * np.sin(a) + l3 * np.sin(a + b), l2 * np.cos(a) + l3 * np.cos(a + b)


def ik(l2, l3, x, y, elbow):
    c = (x * x + y * y - l2 * l2 - l3 * l3) / (2 * l2 * l3)
    b = elbow * np.arccos(np.clip(c, -1, 1))
    return np.arctan2(x, y) - np.arctan2(l3 * np.sin(b), l2 + l3 * np.cos(b)), b


def relative_samples(contour, prof, n):
    """(n, 2) the relative position the contour asks for at t = k Ts, from the cell's start."""
    q = np.array(CELL.start_q_rad)
    xa, ya = fk(CELL.a.l2_m, CELL.a.l3_m, q[0], q[1])
    xb, yb = fk(CELL.b.l2_m, CELL.b.l3_m, q[2], q[3])
    c0 = np.array([xa - (CELL.x_b0_m - xb), ya - yb])
    return contour.points(prof.s(np.arange(n) * CELL.ts_s)) + c0


SPEEDS = np.linspace(-0.06, 0.06, 5)  # rad/s, robot A entering the segment


def best_choice(contour, prof, i, speeds=SPEEDS, grid=21):
    """Over entering velocities of robot A (speeds^2) and its constant accelerations (grid x grid in
    the limits), the smallest largest |robot B sampled acceleration| / limit inside segment i."""
    N, ts = CELL.segment_factor, CELL.ts_s
    rel = relative_samples(contour, prof, (i + 1) * N + 1)[i * N:]  # samples i N .. (i + 1) N
    q = np.array(CELL.start_q_rad)
    tau = np.arange(N + 1) * ts
    k = np.linspace(-1, 1, grid) * CELL.accel_limits[0]
    a1, a2, v1, v2 = np.meshgrid(k, k * CELL.accel_limits[1] / CELL.accel_limits[0], speeds, speeds, indexing="ij")
    a1, a2, v1, v2 = (x.reshape(-1, 1) for x in (a1, a2, v1, v2))
    qa1 = q[0] + v1 * tau + 0.5 * a1 * tau**2
    qa2 = q[1] + v2 * tau + 0.5 * a2 * tau**2
    xa, ya = fk(CELL.a.l2_m, CELL.a.l3_m, qa1, qa2)
    xb_own = CELL.x_b0_m - (xa - rel[:, 0])  # robot B's own frame (eq. 4): x_B = x_B0 - X_B
    qb = ik(CELL.b.l2_m, CELL.b.l3_m, xb_own, ya - rel[:, 1], 1 if q[3] >= 0 else -1)
    worst = np.max([np.max(np.abs(np.diff(qj, 2, axis=1)), axis=1) / (ts**2 * lim)
                    for qj, lim in zip(qb, CELL.accel_limits[2:4])], axis=0)
    return float(worst.min())


def test_where_it_refuses_no_constant_acceleration_of_robot_a_lets_robot_b_follow():
    contour = load_contour(str(DATA / "noisy_wave.csv"))
    prof = profiles.trapezoids(contour.length, contour.stops, 0.02, 0.02)
    n = paper.segment_count(CELL, prof)
    d = segment.segment_demand(CELL, paper.contour_samples(CELL, contour, prof, n * CELL.segment_factor + 1), n)
    i = int(np.argmax(d.max(axis=1)))
    assert d[i].max() > 1 + segment.MARGIN
    assert best_choice(contour, prof, i) > 1.0  # the oracle: nothing works on that segment
    ok = int(np.argmin(np.abs(d.max(axis=1) - 0.5)))  # a segment the check passes, half the demand
    assert d[ok].max() < 1.0
    assert best_choice(contour, prof, ok) <= 1.0  # the oracle can pass


@pytest.mark.parametrize("name", ["noisy_wave.csv", "mixed.dxf"])
def test_refused_before_the_search_naming_the_point_and_a_speed_that_plans(name):
    contour = load_contour(str(DATA / name))
    prof = profiles.trapezoids(contour.length, contour.stops, 0.02, 0.02)
    stats = {}
    with pytest.raises(InfeasibleError, match="robot B alone must follow") as err:
        paper.plan_paper(CELL, contour, prof, paper.PlannerOptions(progress=lambda *a: stats.update(a=a)))
    assert stats == {}  # no node was expanded
    msg = str(err.value)
    s_mm = float(msg.split("at s = ")[1].split(" mm")[0])
    x, y = (float(v) for v in msg.split("point (")[1].split(")")[0].split(","))
    assert np.allclose(contour.points(s_mm / 1e3)[0] * 1e3, [x, y], atol=0.01)
    v = float(msg.split("Try --speed ")[1].split(" ")[0])
    slower = profiles.trapezoids(contour.length, contour.stops, v, 0.02)
    plan = paper.plan_paper(CELL, contour, slower)
    assert plan.qs.shape[0] == paper.segment_count(CELL, slower) * CELL.segment_factor + 1

