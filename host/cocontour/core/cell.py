"""The two-robot cell: link lengths, base placement, start configuration,
joint limits and servo parameters (``files.cell_file`` reads them from TOML).

The default cell is the paper's Section 3.1 (``data/paper.toml``); the values
the paper does not give are filled in there and explained in the README.

The collision model (see ``collision``) is optional in a cell file: each arm's
``link_radius_m`` (its links are capsules of that radius) and
``tool_length_m`` (the end of link 3 that is the tool or the workpiece holder,
left out of the check because the two tools meet at the contour), and
``[collision] min_clearance_m``. Where a file leaves them out, the defaults
below (the paper cell's values) hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np




# The collision model's defaults, for cell files that leave it out (data/paper.toml documents them).
DEFAULT_LINK_RADIUS_M = 0.02  # a 40 mm wide link
DEFAULT_TOOL_LENGTH_M = 0.05  # the last 50 mm of link 3 is the tool / the workpiece holder
DEFAULT_MIN_CLEARANCE_M = 0.005
# The largest achieved contour error a run may have and be accepted (core/acceptance.py).
DEFAULT_CONTOUR_ERROR_MAX_M = 1e-4

# Ts as the firmware takes it (--ts-us 1..1000000), and the start joints within
# the CAN protocol's position range (signed 24 bits of 5e-7 rad).
TS_MIN_S, TS_MAX_S = 1e-6, 1.0
MAX_START_JOINT_RAD = 4.194304
# Robot A's and robot B's firmware node ids where a cell file names none ([robot_a] node_id).
DEFAULT_NODE_IDS = (1, 2)
NODE_ID_MAX = 126           # 127 is the host's heartbeat id


@dataclass(frozen=True)
class Arm:
    """One planar 2-link arm: link lengths (m), joint limits, elbow branch."""

    l2_m: float
    l3_m: float
    accel_limit_rad_s2: tuple[float, float]
    vel_limit_rad_s: tuple[float, float] | None
    elbow: int  # sign of beta at the start: +1 or -1
    link_radius_m: float = DEFAULT_LINK_RADIUS_M  # the links are capsules of this radius
    tool_length_m: float = DEFAULT_TOOL_LENGTH_M  # end of link 3 left out of the collision check
    node_id: int | None = None  # its firmware node's CANopen id; None: the default (Cell.node_ids)

    @property
    def reach_m(self) -> float:
        return self.l2_m + self.l3_m

    @property
    def inner_reach_m(self) -> float:
        return abs(self.l2_m - self.l3_m)


@dataclass(frozen=True)
class Cell:
    """The cooperative cell of the paper's Fig. 1.

    Joint vector order everywhere: ``[alpha_A, beta_A, alpha_B, beta_B]`` (rad).
    """

    a: Arm
    b: Arm
    x_b0_m: float
    start_q_rad: tuple[float, float, float, float]
    kp_1_s: float
    kv_1_s: float
    ts_s: float
    segment_factor: int
    min_clearance_m: float = DEFAULT_MIN_CLEARANCE_M  # between the two arms' link capsules
    contour_error_max_m: float = DEFAULT_CONTOUR_ERROR_MAX_M  # acceptance of a run
    source: str = "built-in paper cell"
    raw: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def node_ids(self) -> tuple[int, int]:
        """The CANopen node ids of robot A's and robot B's firmware node (defaults 1 and 2)."""
        return (DEFAULT_NODE_IDS[0] if self.a.node_id is None else self.a.node_id,
                DEFAULT_NODE_IDS[1] if self.b.node_id is None else self.b.node_id)

    @property
    def segment_s(self) -> float:
        """The paper's segmentation interval T = segment_factor * Ts (s)."""
        return self.segment_factor * self.ts_s

    @property
    def accel_limits(self) -> np.ndarray:
        """(4,) joint acceleration limits of eq. (3), rad/s^2."""
        return np.array(self.a.accel_limit_rad_s2 + self.b.accel_limit_rad_s2)

    @property
    def vel_limits(self) -> np.ndarray | None:
        """(4,) joint velocity limits, rad/s, or None where not set (inf)."""
        if self.a.vel_limit_rad_s is None and self.b.vel_limit_rad_s is None:
            return None
        va = self.a.vel_limit_rad_s or (math.inf, math.inf)
        vb = self.b.vel_limit_rad_s or (math.inf, math.inf)
        return np.array(va + vb)

    def to_dict(self) -> dict[str, Any]:
        """The cell as the TOML structure it came from (start resolved to joints)."""

        def arm(x: Arm) -> dict[str, Any]:
            d: dict[str, Any] = {
                "l2_m": x.l2_m,
                "l3_m": x.l3_m,
                "accel_limit_rad_s2": list(x.accel_limit_rad_s2),
                "elbow": x.elbow,
                "link_radius_m": x.link_radius_m,
                "tool_length_m": x.tool_length_m,
            }
            if x.vel_limit_rad_s is not None:
                d["vel_limit_rad_s"] = list(x.vel_limit_rad_s)
            if x.node_id is not None:
                d["node_id"] = x.node_id
            return d

        return {
            "robot_a": arm(self.a),
            "robot_b": arm(self.b),
            "placement": {"x_b0_m": self.x_b0_m, "start_joints_rad": list(self.start_q_rad)},
            "servo": {
                "kp_1_s": self.kp_1_s,
                "kv_1_s": self.kv_1_s,
                "ts_s": self.ts_s,
                "segment_factor": self.segment_factor,
            },
            "collision": {"min_clearance_m": self.min_clearance_m},
            "acceptance": {"contour_error_max_m": self.contour_error_max_m},
        }
