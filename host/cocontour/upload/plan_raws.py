"""The plan as upload holds it: raw int32 positions and the time grid, read in blocks.

upload needs of a plan only what it sends and what it judges the run by:
the setpoints quantised to 5e-7 rad (proto.quantise), 16 bytes a cycle as
int32, and each cycle's time t for RUN.csv. read_raw_plan reads PLAN.csv
block by block (planio.PlanBlocks, with read_plan's checks and messages)
and keeps only those: no float copy of the plan, no desired columns. The
time column is not kept either when it is exactly k * Ts (every plan
`cocontour plan` writes); otherwise it is kept as read, 8 bytes a cycle, so
RUN.csv's t is the plan's either way.

A position out of the protocol's range is refused (InputError naming the
joint and sample) only after the whole file has been read and checked, so
a file with a fault and an out-of-range position gives read_plan's message,
as before.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.cell import Cell
from ..core.errors import InputError
from ..files.planio import PlanBlocks
from ..link import proto

QUANTUM_RAD = proto.QUANTUM_RAD


class PlanTimes:
    """Each cycle's t (s): times[ks] for an int array ks. None as `values`: exactly k * Ts."""

    def __init__(self, ts_s: float, values: np.ndarray | None) -> None:
        self.ts_s, self.values = ts_s, values

    def __getitem__(self, ks: Any) -> np.ndarray:
        if self.values is not None:
            return self.values[ks]
        return np.asarray(ks) * self.ts_s


class QuantisedSetpoints:
    """The setpoints as the nodes receive them (rad): us[a:b] = raws[a:b] * 5e-7, a block at a
    time, for core.acceptance.Acceptance."""

    def __init__(self, raws: np.ndarray) -> None:
        self.raws = raws

    def __len__(self) -> int:
        return len(self.raws)

    def __getitem__(self, s: slice) -> np.ndarray:
        return self.raws[s].astype(float) * QUANTUM_RAD


@dataclass
class RawPlan:
    path: Path
    cell: Cell
    meta: dict[str, Any]
    raws: np.ndarray          # (N, 4) int32: the setpoints in 5e-7 rad, JOINTS order
    times: PlanTimes

    @property
    def ts_s(self) -> float:
        return self.cell.ts_s

    @property
    def setpoints_rad(self) -> QuantisedSetpoints:
        return QuantisedSetpoints(self.raws)


def _count_lines(path: Path) -> int:
    """Newlines in the file (+1): at least the number of data rows, to size the arrays once."""
    n = 1
    try:
        with path.open("rb") as f:
            while chunk := f.read(1 << 20):
                n += chunk.count(b"\n")
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror}") from err
    return n


def read_raw_plan(path: str | Path, names: tuple[str, ...], check_cell: Any = None) -> RawPlan:
    """Read PLAN.csv in blocks, keeping its quantised setpoints (int32) and, unless exactly k * Ts,
    its times. check_cell(cell), if given, runs once the file has been read and checked, before an
    out-of-range position is refused (upload's option checks that need the cell)."""
    blocks = PlanBlocks(path)
    cell = blocks.cell
    cap = _count_lines(blocks.path)
    raws = np.empty((cap, 4), dtype=np.int32)
    times: np.ndarray | None = None
    range_error: InputError | None = None
    n = 0
    for b in blocks:
        k = len(b.ts)
        if n + k > len(raws):                        # more rows than newlines: cannot be, but be safe
            raws = np.concatenate([raws, np.empty((n + k, 4), dtype=np.int32)])
            if times is not None:
                times = np.concatenate([times, np.empty(n + k)])
        if range_error is None:
            try:
                raws[n:n + k] = proto.quantise_array(b.qs, names, first=b.k0)
            except InputError as err:
                range_error = err
        if times is None and not np.array_equal(b.ts, np.arange(b.k0, b.k0 + k) * cell.ts_s):
            times = np.empty(len(raws))
            times[:n] = np.arange(n) * cell.ts_s
        if times is not None:
            if len(times) < len(raws):
                times = np.concatenate([times, np.empty(len(raws) - len(times))])
            times[n:n + k] = b.ts
        n += k
    if check_cell is not None:
        check_cell(cell)
    if range_error is not None:
        raise range_error
    # a view of the first n rows; the spare rows (blank lines, the last newline) are a few bytes
    return RawPlan(blocks.path, cell, blocks.meta, raws[:n], PlanTimes(cell.ts_s, None if times is None
                                                                            else times[:n]))
