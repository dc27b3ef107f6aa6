"""How a contour file is read and shaped: `ContourOptions` (the CLI's plan options) and the defaults
and tolerances every contour reader shares (contour_file.py, dxf.py, svg.py, fit.py, path.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..core import contour as geo
from ..core.errors import InputError

# The fit tolerance: how far the smooth curve may pass from the points of a
# dense polyline. 5 um is 5-50 times CAD/CAM export rounding (0.1-1 um), and
# far below what the cell can show (its contour errors are microns, the
# protocol resolves 0.35 um per joint quantum at the tool).
DEFAULT_FIT_TOL_M = 5e-6
# Joins turning by more than this are corners: 20 degrees is far above the
# turn between samples of any curve sampled densely enough to be fitted
# (a circle of radius 1 cm sampled every 1 mm turns 5.7 degrees a vertex) and
# below the corners people draw (90 degrees for rectangles, 36+ for stars).
DEFAULT_CORNER_ANGLE_DEG = 20.0
DEFAULT_CORNER_TOL_M = geo.DEFAULT_CORNER_TOL_M
JOIN_TOL_M = 1e-7  # ends closer than this meet (after units)
SMOOTH_RAD = 1e-9  # a join turning by less is smooth

UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254, "um": 1e-6}
CORNER_MODES = ("round", "stop")


@dataclass(frozen=True)
class ContourOptions:
    """How `load_contour` reads and shapes a contour (the CLI's plan options)."""

    radius: float = 0.01  # s-curve and circle, m
    length: float = 0.04  # line, m
    corner_tol_m: float = DEFAULT_CORNER_TOL_M
    corner_angle_deg: float = DEFAULT_CORNER_ANGLE_DEG
    corners: str = "round"  # "round" or "stop"
    fit_tol_m: float = DEFAULT_FIT_TOL_M
    units: str | None = None  # m, mm, cm, in, um: the file's units (overrides what the file says)
    path: int | None = None  # 1-based: which of several disjoint paths

    @classmethod
    def from_args(cls, args: Any) -> ContourOptions:
        return cls(radius=args.radius, length=args.length, corner_tol_m=args.corner_tolerance,
                   corner_angle_deg=args.corner_angle, corners=args.corners, fit_tol_m=args.fit_tolerance,
                   units=args.units, path=args.path)

    def check(self) -> None:
        if not (math.isfinite(self.corner_tol_m) and self.corner_tol_m >= 0):
            raise InputError(f"--corner-tolerance must be a finite length >= 0 (m), got {self.corner_tol_m!r}")
        if not (math.isfinite(self.corner_angle_deg) and 0 < self.corner_angle_deg < 180):
            raise InputError(f"--corner-angle must be between 0 and 180 degrees, got {self.corner_angle_deg!r}")
        if self.corners not in CORNER_MODES:
            raise InputError(f"--corners must be one of {', '.join(CORNER_MODES)}, got {self.corners!r}")
        if not (math.isfinite(self.fit_tol_m) and 1e-9 <= self.fit_tol_m <= 1e-3):
            raise InputError(f"--fit-tolerance must be a length from 1e-9 to 1e-3 m, got {self.fit_tol_m!r}")
        if self.units is not None and self.units not in UNITS:
            raise InputError(f"--units must be one of {', '.join(UNITS)}, got {self.units!r}")
        if self.path is not None and self.path < 1:
            raise InputError(f"--path counts from 1, got {self.path}")
