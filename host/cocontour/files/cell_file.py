"""The cell file: a TOML file read and validated into a ``core.cell.Cell``.

Every error names the file, the key and what to write instead.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..core.cell import (DEFAULT_CONTOUR_ERROR_MAX_M, DEFAULT_LINK_RADIUS_M, DEFAULT_MIN_CLEARANCE_M,
                         DEFAULT_NODE_IDS, DEFAULT_TOOL_LENGTH_M, MAX_START_JOINT_RAD, NODE_ID_MAX, TS_MAX_S,
                         TS_MIN_S, Arm, Cell)
from ..core.errors import InputError, UnreachableError
from ..core.kinematics import ik_arm_local
from ..core.servo import gains_problem

DEFAULT_CELL_NAME = "paper.toml"
_ROBOT_KEYS = {"l2_m", "l3_m", "accel_limit_rad_s2", "vel_limit_rad_s", "elbow", "link_radius_m", "tool_length_m",
               "node_id"}
_PLACEMENT_KEYS = {"x_b0_m", "meeting_point_m", "start_joints_rad"}
_SERVO_KEYS = {"kp_1_s", "kv_1_s", "ts_s", "segment_factor"}
_COLLISION_KEYS = {"min_clearance_m"}
_ACCEPTANCE_KEYS = {"contour_error_max_m"}
_TOP_KEYS = {"robot_a", "robot_b", "placement", "servo"}
_OPTIONAL_TOP_KEYS = {"collision", "acceptance"}


def _where(source: str, key: str) -> str:
    return f"{source}: key '{key}'"


# Upper bounds of |value| per key: far beyond any cell of two such arms, they
# catch a unit mistake (mm for m) and keep the planner and the servo model
# away from overflow.
MAX_LENGTH_M = 10.0
_LIMITS: dict[str, tuple[float, str]] = {
    **{k: (MAX_LENGTH_M, "m") for k in ("l2_m", "l3_m", "x_b0_m", "meeting_point_m", "link_radius_m",
                                        "tool_length_m", "min_clearance_m", "contour_error_max_m")},
    "kp_1_s": (1e5, "1/s"), "kv_1_s": (1e5, "1/s"),
    "accel_limit_rad_s2": (1e4, "rad/s^2"), "vel_limit_rad_s": (1e3, "rad/s"),
}
MAX_SEGMENT_FACTOR = 100_000


def _printable(key: Any) -> str:
    """A key as it can be shown on one line (control characters escaped)."""
    text = str(key)
    return text if text.isprintable() else text.encode("unicode_escape").decode("ascii")


def _number(d: dict, key: str, source: str, *, positive: bool = True, nonnegative: bool = False) -> float:
    if key not in d:
        raise InputError(f"{_where(source, key)} is missing; add it (see the default cell: `cocontour cell`)")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{_where(source, key)} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise InputError(f"{_where(source, key)} must be finite, got {v!r}")
    if positive and v <= 0:
        raise InputError(f"{_where(source, key)} must be > 0, got {v!r}")
    if nonnegative and v < 0:
        raise InputError(f"{_where(source, key)} must be >= 0, got {v!r}")
    if key in _LIMITS and abs(v) > _LIMITS[key][0]:
        bound, unit = _LIMITS[key]
        raise InputError(f"{_where(source, key)} must be within +-{bound:g} {unit}, got {v!r}: "
                         f"check the unit ({unit})")
    return v


def _pair(d: dict, key: str, source: str, n: int = 2, positive: bool = True) -> tuple[float, ...]:
    if key not in d:
        raise InputError(f"{_where(source, key)} is missing; add it as a list of {n} numbers")
    v = d[key]
    if not isinstance(v, list) or len(v) != n:
        raise InputError(f"{_where(source, key)} must be a list of {n} numbers, got {v!r}")
    return tuple(_number({key: x}, key, source, positive=positive) for x in v)


def _check_keys(d: Any, allowed: set[str], source: str, table: str) -> None:
    if not isinstance(d, dict):
        raise InputError(f"{source}: '{table}' must be a table, got {d!r}")
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise InputError(
            f"{source}: unknown key '{table}.{_printable(unknown[0])}'; allowed keys are {', '.join(sorted(allowed))}"
        )


def _arm(d: Any, source: str, name: str) -> Arm:
    _check_keys(d, _ROBOT_KEYS, source, name)
    where = f"{source} [{name}]"
    elbow = d.get("elbow", 1)
    if elbow not in (1, -1) or isinstance(elbow, bool):
        raise InputError(f"{_where(where, 'elbow')} must be 1 or -1, got {elbow!r}")
    vel = _pair(d, "vel_limit_rad_s", where) if "vel_limit_rad_s" in d else None
    l3 = _number(d, "l3_m", where)
    radius = _optional_length(d, "link_radius_m", where, DEFAULT_LINK_RADIUS_M)
    tool = _optional_length(d, "tool_length_m", where, DEFAULT_TOOL_LENGTH_M)
    if tool >= l3:
        raise InputError(
            f"{_where(where, 'tool_length_m')} is {tool:g} m{'' if 'tool_length_m' in d else ' (the default)'}, "
            f"but must be shorter than link 3 (l3_m = {l3:g} m): it is the end of link 3 left out of the "
            "collision check; set it below l3_m"
        )
    node_id = d.get("node_id")
    if node_id is not None and (isinstance(node_id, bool) or not isinstance(node_id, int)
                                or not 1 <= node_id <= NODE_ID_MAX):
        raise InputError(f"{_where(where, 'node_id')} must be a CANopen node id 1..{NODE_ID_MAX} "
                         f"(127 is the host's), got {node_id!r}")
    return Arm(
        node_id=node_id,
        l2_m=_number(d, "l2_m", where),
        l3_m=l3,
        accel_limit_rad_s2=_pair(d, "accel_limit_rad_s2", where),  # type: ignore[arg-type]
        vel_limit_rad_s=vel,  # type: ignore[arg-type]
        elbow=int(elbow),
        link_radius_m=radius,
        tool_length_m=tool,
    )


def _optional_length(d: dict, key: str, where: str, default: float) -> float:
    """An optional length >= 0 (m), or the default where the key is absent."""
    return _number(d, key, where, positive=False, nonnegative=True) if key in d else default


def cell_from_dict(d: dict[str, Any], source: str) -> Cell:
    """Build and validate a Cell from a parsed TOML structure."""
    _check_keys(d, _TOP_KEYS | _OPTIONAL_TOP_KEYS, source, "(top level)")
    for t in ("robot_a", "robot_b", "placement", "servo"):      # _TOP_KEYS, in the file's order
        if t not in d:
            raise InputError(f"{source}: table [{t}] is missing; see the default cell (`cocontour cell`)")
    a = _arm(d["robot_a"], source, "robot_a")
    b = _arm(d["robot_b"], source, "robot_b")
    ids = (a.node_id if a.node_id is not None else DEFAULT_NODE_IDS[0],
           b.node_id if b.node_id is not None else DEFAULT_NODE_IDS[1])
    if ids[0] == ids[1]:
        raise InputError(f"{source}: robot_a and robot_b both have node_id {ids[0]} (with the defaults "
                         f"{DEFAULT_NODE_IDS[0]} and {DEFAULT_NODE_IDS[1]} where none is given): the two "
                         "firmware nodes need different ids")
    _check_keys(d["placement"], _PLACEMENT_KEYS, source, "placement")
    _check_keys(d["servo"], _SERVO_KEYS, source, "servo")
    pl, sv = d["placement"], d["servo"]
    where_pl, where_sv = f"{source} [placement]", f"{source} [servo]"
    x_b0 = _number(pl, "x_b0_m", where_pl, positive=False)
    col = d.get("collision", {})
    _check_keys(col, _COLLISION_KEYS, source, "collision")
    min_clearance = _optional_length(col, "min_clearance_m", f"{source} [collision]", DEFAULT_MIN_CLEARANCE_M)
    acc = d.get("acceptance", {})
    _check_keys(acc, _ACCEPTANCE_KEYS, source, "acceptance")
    contour_max = _optional_length(acc, "contour_error_max_m", f"{source} [acceptance]", DEFAULT_CONTOUR_ERROR_MAX_M)

    n = sv.get("segment_factor")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_SEGMENT_FACTOR:
        got = "nothing (the key is missing)" if "segment_factor" not in sv else repr(n)
        raise InputError(f"{_where(where_sv, 'segment_factor')} must be a whole number >= 1 "
                         f"(at most {MAX_SEGMENT_FACTOR}), got {got}")

    has_meet, has_joints = "meeting_point_m" in pl, "start_joints_rad" in pl
    if has_meet == has_joints:
        raise InputError(f"{where_pl}: give exactly one of 'meeting_point_m' or 'start_joints_rad'")
    if has_joints:
        q0 = _pair(pl, "start_joints_rad", where_pl, n=4, positive=False)
        if max(map(abs, q0)) > MAX_START_JOINT_RAD:
            raise InputError(
                f"{_where(where_pl, 'start_joints_rad')} must be within +-{MAX_START_JOINT_RAD} rad (the CAN "
                f"protocol's position range), got {list(q0)!r}: angles are in rad; wrap them by 2*pi")
    else:
        X, Y = _pair(pl, "meeting_point_m", where_pl, positive=False)
        try:
            qa = ik_arm_local(a, np.array(X), np.array(Y), a.elbow)
            qb = ik_arm_local(b, np.array(x_b0 - X), np.array(Y), b.elbow)
        except UnreachableError as err:
            raise InputError(
                f"{_where(where_pl, 'meeting_point_m')}: ({X}, {Y}) m is outside a robot's reach: {err}"
            ) from None
        q0 = (float(qa[0]), float(qa[1]), float(qb[0]), float(qb[1]))
    kp, kv, ts = _number(sv, "kp_1_s", where_sv), _number(sv, "kv_1_s", where_sv), _sample_time(sv, where_sv)
    if (why := gains_problem(kp, kv, ts)) is not None:
        raise InputError(f"{where_sv}: kp_1_s = {kp:g}, kv_1_s = {kv:g} at ts_s = {ts:g}: {why}; "
                         "the nodes refuse such gains at start-up")
    return Cell(
        a=a,
        b=b,
        x_b0_m=x_b0,
        start_q_rad=q0,  # type: ignore[arg-type]
        kp_1_s=kp,
        kv_1_s=kv,
        ts_s=ts,
        segment_factor=n,
        min_clearance_m=min_clearance,
        contour_error_max_m=contour_max,
        source=source,
        raw=d,
    )


def _sample_time(sv: dict, where: str) -> float:
    """Ts: a whole number of microseconds within 1 us .. 1 s (the firmware's --ts-us takes microseconds)."""
    ts = _number(sv, "ts_s", where)
    us = ts * 1e6
    if not TS_MIN_S <= ts <= TS_MAX_S:
        raise InputError(f"{_where(where, 'ts_s')} must be within {TS_MIN_S:g} .. {TS_MAX_S:g} s, got {ts!r}")
    if abs(us - round(us)) > 1e-6 * us:
        raise InputError(f"{_where(where, 'ts_s')} must be a whole number of microseconds (the nodes run at "
                         f"--ts-us), got {ts!r} s = {us:.6g} us")
    return ts


def default_cell_text() -> str:
    return resources.files("cocontour").joinpath("data", DEFAULT_CELL_NAME).read_text()


def load_cell(path: str | Path | None = None) -> Cell:
    """Load a cell TOML file, or the built-in paper cell when path is None."""
    if path is None:
        return cell_from_dict(tomllib.loads(default_cell_text()), "built-in paper cell")
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"{p}: not UTF-8 text (byte 0x{err.object[err.start]:02X}): a cell is a TOML file; "
                         "see `cocontour cell`") from None
    except OSError as err:
        raise InputError(f"{p}: cannot read the cell file: {err.strerror}") from err
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{p}: not valid TOML: {err}") from err
    return cell_from_dict(d, str(p))
