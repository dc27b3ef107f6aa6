"""Plan and run files: a CSV of samples plus a JSON of metadata beside it.

PLAN.csv   t,alpha_A,beta_A,alpha_B,beta_B            (s, rad), one row per Ts
PLAN.json  cell, contour, profile, method, metrics, planner statistics
RUN.csv    t,cycle,alpha_A,beta_A,alpha_B,beta_B,X_in,Y_in,status_A,status_B
RUN.json   source (simulate or upload), plan, complete, summary

Every file is written atomically: to a temporary file in the same folder,
then renamed, so a failure leaves no half-written output.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .cell import Cell, cell_from_dict
from .errors import InputError
from .kinematics import relative

PLAN_HEADER = ["t", "alpha_A", "beta_A", "alpha_B", "beta_B"]
RUN_HEADER = ["t", "cycle", "alpha_A", "beta_A", "alpha_B", "beta_B", "X_in", "Y_in", "status_A", "status_B"]


def meta_path(csv_path: str | Path) -> Path:
    """PLAN.csv -> PLAN.json (the metadata beside a CSV)."""
    return Path(csv_path).with_suffix(".json")


@contextlib.contextmanager
def atomic_files(*paths: str | Path) -> Iterator[list[io.TextIOBase]]:
    """Open temporary files beside each path; rename them all only on success."""
    temps: list[tuple[Path, str]] = []
    handles = []
    try:
        for p in map(Path, paths):
            if p.parent and not p.parent.exists():
                raise InputError(f"{p}: the folder {p.parent} does not exist; create it first")
            fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent or ".")
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
            temps.append((p, tmp))
            handles.append(os.fdopen(fd, "w", newline=""))
        yield handles
        for h in handles:
            h.flush()
            os.fsync(h.fileno())
            h.close()
        for p, tmp in temps:
            os.replace(tmp, p)
        temps.clear()
    finally:
        for h in handles:
            if not h.closed:
                h.close()
        for _, tmp in temps:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fmt(x: float) -> str:
    return repr(float(x))


def write_plan(path: str | Path, ts: np.ndarray, qs: np.ndarray, meta: dict[str, Any]) -> None:
    """Write PLAN.csv (full double precision) and PLAN.json."""
    with atomic_files(path, meta_path(path)) as (f, g):
        f.write(",".join(PLAN_HEADER) + "\n")
        for t, q in zip(ts, qs):
            f.write(",".join(map(_fmt, (t, *q))) + "\n")
        json.dump(meta, g, indent=2, allow_nan=False)
        g.write("\n")


def write_run(
    path: str | Path,
    ts: np.ndarray,
    cycles: np.ndarray,
    qs: np.ndarray,
    cell: Cell,
    statuses: np.ndarray,
    meta: dict[str, Any],
) -> None:
    """Write RUN.csv (achieved joints and the relative contour of eq. 5) and RUN.json.

    statuses (n, 2): the feedback status nibble of node A and B, -1 where
    that node's feedback for the cycle never came (its joints are then NaN).
    """
    X, Y = relative(cell, qs)
    with atomic_files(path, meta_path(path)) as (f, g):
        f.write(",".join(RUN_HEADER) + "\n")
        for t, c, q, x, y, s in zip(ts, cycles, qs, X, Y, statuses):
            f.write(",".join([_fmt(t), str(int(c)), *map(_fmt, q), _fmt(x), _fmt(y), str(int(s[0])), str(int(s[1]))]) + "\n")
        json.dump(meta, g, indent=2, allow_nan=False)
        g.write("\n")


@dataclass
class PlanFile:
    path: Path
    ts: np.ndarray  # (n,) s
    qs: np.ndarray  # (n, 4) rad
    cell: Cell
    meta: dict[str, Any]

    @property
    def ts_s(self) -> float:
        return self.cell.ts_s


@dataclass
class RunFile:
    path: Path
    ts: np.ndarray
    cycles: np.ndarray
    qs: np.ndarray
    rel: np.ndarray  # (n, 2) X_in, Y_in
    statuses: np.ndarray  # (n, 2)
    meta: dict[str, Any]


def _read_meta(path: Path) -> dict[str, Any]:
    mp = meta_path(path)
    try:
        text = mp.read_text()
    except FileNotFoundError:
        raise InputError(f"{mp}: the metadata file beside {path.name} is missing; plans and runs are written with it") from None
    except OSError as err:
        raise InputError(f"{mp}: cannot read: {err.strerror}") from err
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(f"{mp}: line {err.lineno}: not valid JSON: {err.msg}") from err
    if not isinstance(meta, dict):
        raise InputError(f"{mp}: must hold a JSON object")
    return meta


def _read_table(path: Path, header: list[str], int_cols: set[str] = frozenset()) -> np.ndarray:
    """Rows of a CSV with exactly `header`, all finite; (n, len(header)) floats."""
    try:
        f = path.open(newline="")
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror}") from err
    rows: list[list[float]] = []
    with f:
        reader = csv.reader(f)
        try:
            got = next(reader, None)
            if got is None:
                raise InputError(f"{path}: the file is empty; expected the header {','.join(header)}")
            if [h.strip() for h in got] != header:
                raise InputError(f"{path}: line 1: the header must be {','.join(header)}, got {','.join(got)}")
            for row in reader:
                ln = reader.line_num
                if len(row) != len(header):
                    raise InputError(f"{path}: line {ln}: expected {len(header)} columns, got {len(row)}")
                vals = []
                for name, cell in zip(header, row):
                    try:
                        v = float(cell)
                    except ValueError:
                        raise InputError(f"{path}: line {ln}: column {name}: not a number: {cell!r}") from None
                    if name in int_cols and math.isfinite(v) and v != int(v):
                        raise InputError(f"{path}: line {ln}: column {name}: must be a whole number, got {cell!r}")
                    vals.append(v)
                rows.append(vals)
        except csv.Error as err:
            raise InputError(f"{path}: line {reader.line_num}: {err}") from err
    if not rows:
        raise InputError(f"{path}: no data rows after the header")
    return np.array(rows)


def _check_times(path: Path, ts: np.ndarray, ts_s: float) -> None:
    if not np.all(np.isfinite(ts)):
        i = int(np.argmin(np.isfinite(ts)))
        raise InputError(f"{path}: line {i + 2}: column t must be finite")
    expect = np.arange(len(ts)) * ts_s
    bad = np.abs(ts - expect) > 1e-9 + 1e-12 * np.abs(expect)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise InputError(
            f"{path}: line {i + 2}: t = {float(ts[i])!r} s, expected {float(expect[i])!r} s: time must start at 0 and "
            f"step by the cell's Ts = {ts_s} s"
        )


def read_plan(path: str | Path) -> PlanFile:
    """Read and validate PLAN.csv and its PLAN.json."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such plan file; write one with `cocontour plan -o {p.name}`")
    meta = _read_meta(p)
    if "cell" not in meta:
        raise InputError(f"{meta_path(p)}: key 'cell' is missing")
    cell = cell_from_dict(meta["cell"], f"{meta_path(p)} (cell)")
    data = _read_table(p, PLAN_HEADER)
    ts, qs = data[:, 0], data[:, 1:5]
    _check_times(p, ts, cell.ts_s)
    if not np.all(np.isfinite(qs)):
        i = int(np.argmin(np.all(np.isfinite(qs), axis=1)))
        raise InputError(f"{p}: line {i + 2}: joint positions must be finite")
    return PlanFile(p, ts, qs, cell, meta)


def read_run(path: str | Path) -> RunFile:
    """Read RUN.csv and its RUN.json (joints may be NaN where feedback was lost)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such run file; write one with `cocontour simulate` or `cocontour upload`")
    meta = _read_meta(p)
    data = _read_table(p, RUN_HEADER, {"cycle", "status_A", "status_B"})
    if not np.all(np.isfinite(data[:, [0, 1, 8, 9]])):
        raise InputError(f"{p}: columns t, cycle, status_A, status_B must be finite")
    return RunFile(p, data[:, 0], data[:, 1].astype(int), data[:, 2:6], data[:, 6:8], data[:, 8:10].astype(int), meta)
