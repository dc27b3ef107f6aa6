"""FK/IK against each other and against geometry (eqs. 4, 5, 12, 14)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cocontour.core import kinematics as K
from cocontour.core.errors import UnreachableError


@settings(max_examples=300, deadline=None)
@given(
    alpha=st.floats(-math.pi, math.pi),
    beta=st.floats(0.05, math.pi - 0.05),
    elbow=st.sampled_from([1, -1]),
    robot=st.sampled_from(["a", "b"]),
)
def test_ik_inverts_fk_on_both_branches_in_every_quadrant(cell, alpha, beta, elbow, robot):
    arm = cell.a if robot == "a" else cell.b
    beta = elbow * beta
    x, y = K.fk_arm_local(arm, alpha, beta)
    a2, b2 = K.ik_arm_local(arm, x, y, elbow)
    assert b2 == pytest.approx(beta, abs=1e-7)
    # compare angles modulo 2 pi
    assert math.cos(a2 - alpha) == pytest.approx(1.0, abs=1e-12)


def test_fk_matches_link_geometry(cell):
    # alpha = 0 points link 2 along +Y; beta = pi/2 turns link 3 towards +X
    x, y = K.fk_arm_local(cell.a, 0.0, math.pi / 2)
    assert (x, y) == pytest.approx((cell.a.l3_m, cell.a.l2_m))


def test_robot_b_is_mirrored_about_its_base(cell):
    xa, ya = K.fk_arm_local(cell.b, 0.3, 0.7)
    xg, yg = K.fk_b(cell, 0.3, 0.7)
    assert xg == pytest.approx(cell.x_b0_m - xa)
    assert yg == pytest.approx(ya)


def test_paper_arcsin_form_agrees_where_defined(cell):
    # eq. (14) as printed, valid for y > 0 with principal arcsin values
    arm = cell.b
    for alpha, beta in [(0.2, 0.9), (0.5, 0.4), (-0.3, 1.2)]:
        x, y = K.fk_arm_local(arm, alpha, beta)
        r = math.hypot(x, y)
        b = math.acos((r * r - arm.l2_m**2 - arm.l3_m**2) / (2 * arm.l2_m * arm.l3_m))
        a = math.asin(x / r) - math.asin(arm.l3_m * math.sin(b) / r)
        a2, b2 = K.ik_arm_local(arm, x, y, 1)
        assert (a2, b2) == pytest.approx((a, b), abs=1e-12)


def test_unreachable_point_names_point_and_reach(cell):
    with pytest.raises(UnreachableError, match=r"reaches 0\.04 \.\. 0\.5 m"):
        K.ik_arm_local(cell.a, 0.6, 0.0, 1)


def test_relative_position_is_eq5(cell):
    q = np.array([0.1, 1.0, 0.4, 0.8])
    X, Y = K.relative(cell, q)
    xa, ya = K.fk_arm_local(cell.a, 0.1, 1.0)
    xb, yb = K.fk_arm_local(cell.b, 0.4, 0.8)  # robot B's own frame
    assert X == pytest.approx(xa + xb - cell.x_b0_m)
    assert Y == pytest.approx(ya - yb)


def test_default_cell_tools_meet(cell):
    X, Y = K.relative(cell, np.array(cell.start_q_rad))
    assert abs(X) < 1e-12 and abs(Y) < 1e-12
