"""Plan and run files: a CSV of samples plus a JSON of metadata beside it.

PLAN.csv   t,alpha_A,beta_A,alpha_B,beta_B            (s, rad), one row per Ts
           the setpoints to send; a plan compensated for the servo's lag
           (compensate.py) adds alpha_A_desired,beta_A_desired,alpha_B_desired,
           beta_B_desired: the joint motion those setpoints produce
PLAN.json  cell, contour, profile, method, compensation, metrics, planner statistics
RUN.csv    t,cycle,alpha_A,beta_A,alpha_B,beta_B,X_in,Y_in,status_A,status_B
RUN.json   source (simulate or upload), plan, complete, summary

Every file is written atomically (atomic.py): to a temporary file in the
same folder, fsynced, then renamed, so a failure leaves no half-written
output. RunWriter writes RUN.csv row by row while a run goes (upload streams
into it), so a long run costs disk, not memory; only a process killed
outright (SIGKILL) can leave its hidden temporary file (.RUN.csv.*.tmp) behind.

The readers refuse, naming the file and line: a wrong header or column
count, a value that is not a number, non-finite or out-of-range values, time
that does not start at 0 and step by Ts, an empty file, text that is not
UTF-8, and a PLAN.json whose cell or contour cannot be rebuilt.

PlanBlocks reads PLAN.csv PLAN_BLOCK_ROWS rows at a time (simulate and upload
stream with it) and refuses a bad file with read_plan's very message and
line: both feed the same checks (_PlanChecks), which keep the first line of
each kind of fault and report them in one order, whatever the blocks.
RunBlocks does the same for RUN.csv (report streams with it).
"""

from __future__ import annotations

import array
import contextlib
import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, TextIO

import numpy as np

from ..core.cell import Cell
from ..core.errors import InputError
from ..core.kinematics import relative
from .atomic import AtomicFiles
from .cell_file import cell_from_dict

PLAN_HEADER = ["t", "alpha_A", "beta_A", "alpha_B", "beta_B"]
DESIRED_HEADER = ["alpha_A_desired", "beta_A_desired", "alpha_B_desired", "beta_B_desired"]
COMPENSATED_PLAN_HEADER = PLAN_HEADER + DESIRED_HEADER
# A plan's joints are angles in rad: beyond 16 turns a file is not a plan (and
# would overflow the metrics); upload refuses more than +-4.19 rad anyway.
MAX_JOINT_RAD = 100.0
RUN_HEADER = ["t", "cycle", "alpha_A", "beta_A", "alpha_B", "beta_B", "X_in", "Y_in", "status_A", "status_B"]


def meta_path(csv_path: str | Path) -> Path:
    """PLAN.csv -> PLAN.json (the metadata beside a CSV)."""
    return Path(csv_path).with_suffix(".json")


def _open_temps(paths: tuple[str | Path, ...]) -> tuple[AtomicFiles, list[TextIO]]:
    """Temporary text files beside each path (atomic.py), refused with InputError naming the path."""
    files = AtomicFiles()
    handles: list[TextIO] = []
    try:
        for p in map(Path, paths):
            if not p.parent.exists():
                raise InputError(f"{p}: the folder {p.parent} does not exist; create it first")
            try:
                handles.append(files.open_text(p))
            except OSError as err:
                raise InputError(f"{p}: cannot write in {p.parent}: {err.strerror}") from err
    except BaseException:
        files.abort()
        raise
    return files, handles


@contextlib.contextmanager
def atomic_files(*paths: str | Path) -> Iterator[list[TextIO]]:
    """Open temporary files beside each path; rename them all only on success."""
    files, handles = _open_temps(paths)
    try:
        try:
            yield handles
            files.commit()
        except OSError as err:       # disk full, quota, I/O error: no traceback, no partial file
            raise InputError(f"{paths[0]}: cannot write it: {err.strerror or err}; free space on its "
                             "disk or choose another output path") from err
    finally:
        files.abort()


def _fmt(x: float) -> str:
    return repr(float(x))


def write_plan(path: str | Path, ts: np.ndarray, qs: np.ndarray, meta: dict[str, Any],
               desired: np.ndarray | None = None) -> None:
    """Write PLAN.csv (full double precision) and PLAN.json.

    qs (n, 4): the setpoints to send; desired (n, 4), for a compensated plan
    only: the joint motion they produce (written as the extra columns).
    """
    header = PLAN_HEADER if desired is None else COMPENSATED_PLAN_HEADER
    cols = [np.asarray(ts, dtype=float)[:, None], np.asarray(qs, dtype=float)]
    if desired is not None:
        cols.append(np.asarray(desired, dtype=float))
    rows = np.hstack(cols).tolist()  # Python floats: repr is the shortest exact form
    with atomic_files(path, meta_path(path)) as (f, g):
        f.write(",".join(header) + "\n")
        for i in range(0, len(rows), 4096):
            f.write("".join(",".join(map(repr, row)) + "\n" for row in rows[i:i + 4096]))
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
    writer = RunWriter(path, cell)
    try:
        writer.write(ts, cycles, qs, statuses)
        writer.commit(meta)
    finally:
        writer.abort()


class RunWriter:
    """RUN.csv written as a run goes, RUN.json at the end, both atomically.

    The rows go to a temporary file beside RUN.csv as they are given
    (write(), any number of times, in chunks of any size); commit(meta)
    writes RUN.json and renames both into place; abort() (also a no-op after
    commit) removes the temporary files. Memory does not grow with the run.

        w = RunWriter("run.csv", cell)
        try:
            for chunk in ...: w.write(ts, cycles, qs, statuses)
            w.commit(meta)
        finally:
            w.abort()
    """

    def __init__(self, path: str | Path, cell: Cell) -> None:
        self.path = Path(path)
        self.cell = cell
        self.rows = 0
        self._temps, (self._csv, self._json) = _open_temps((self.path, meta_path(self.path)))
        self._put(",".join(RUN_HEADER) + "\n")

    @property
    def temp_path(self) -> Path | None:
        """The temporary RUN.csv being written (None once committed or aborted)."""
        temps = self._temps.temp_paths
        return temps[0] if temps else None

    def _put(self, text: str) -> None:
        try:
            self._csv.write(text)
        except OSError as err:
            raise InputError(f"{self.path}: cannot write the run: {err.strerror}; free space or "
                             "choose another -o") from err

    def write(self, ts: np.ndarray, cycles: np.ndarray, qs: np.ndarray, statuses: np.ndarray) -> None:
        """Append rows: ts (n,), cycles (n,), qs (n, 4) rad (NaN where lost), statuses (n, 2)."""
        qs = np.asarray(qs, dtype=float)
        if len(qs) == 0:
            return
        X, Y = relative(self.cell, qs)
        lines = []
        for t, c, q, x, y, s in zip(np.asarray(ts).tolist(), np.asarray(cycles).tolist(), qs.tolist(),
                                    X.tolist(), Y.tolist(), np.asarray(statuses).tolist()):
            lines.append(",".join([_fmt(t), str(int(c)), *map(_fmt, q), _fmt(x), _fmt(y),
                                   str(int(s[0])), str(int(s[1]))]) + "\n")
        self._put("".join(lines))
        self.rows += len(lines)

    def commit(self, meta: dict[str, Any]) -> None:
        """Write RUN.json, then rename both files into place."""
        try:
            json.dump(meta, self._json, indent=2, allow_nan=False)
            self._json.write("\n")
            self._temps.commit()
        except OSError as err:
            raise InputError(f"{self.path}: cannot write the run: {err.strerror}") from err

    def abort(self) -> None:
        """Remove the temporary files (nothing happens after commit)."""
        self._temps.abort()


@dataclass
class PlanFile:
    path: Path
    ts: np.ndarray  # (n,) s
    qs: np.ndarray  # (n, 4) rad, the setpoints to send
    cell: Cell
    meta: dict[str, Any]
    desired: np.ndarray  # (n, 4) rad, the joint motion they produce (qs unless compensated)

    @property
    def ts_s(self) -> float:
        return self.cell.ts_s

    @property
    def compensated(self) -> bool:
        return self.desired is not self.qs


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
        text = mp.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{mp}: not UTF-8 text: the metadata is a JSON file") from None
    except FileNotFoundError:
        raise InputError(f"{mp}: the metadata file beside {path.name} is missing; plans and runs are written "
                         "with it") from None
    except OSError as err:
        raise InputError(f"{mp}: cannot read: {err.strerror}") from err
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(f"{mp}: line {err.lineno}: not valid JSON: {err.msg}") from err
    if not isinstance(meta, dict):
        raise InputError(f"{mp}: must hold a JSON object")
    return meta


# Rows per block of the block readers: a multiple of core.servo.BLOCK, so that the servo
# model run block by block (core.acceptance.ServoReference) gives the whole-array bits.
PLAN_BLOCK_ROWS = 32768


def _table_blocks(path: Path, header: list[str], int_cols: frozenset[str] = frozenset(),
                  alt_header: list[str] | None = None, block_rows: int = PLAN_BLOCK_ROWS) -> Iterator[np.ndarray]:
    """Rows of a CSV with exactly `header`, as blocks of (<= block_rows, len(header)) floats
    (NaN and inf parse; callers check). The errors come in line order, as the file is read;
    an empty table raises after the header.

    Values are gathered in a flat array of doubles, 8 bytes each, so a block does not cost a
    Python object per value.
    """
    try:
        f = path.open(newline="", encoding="utf-8-sig")
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror}") from err
    values = array.array("d")
    rows = 0
    with f:
        reader = csv.reader(f)
        try:
            got = next(reader, None)
            if got is None or not any(c.strip() for c in got):
                raise InputError(f"{path}: the file is empty (or its first line is); expected the header "
                                 f"{','.join(header)}")
            names = [h.strip() for h in got]
            if alt_header is not None and names == alt_header:
                header = alt_header
            elif names != header:
                also = f" (or {','.join(alt_header)})" if alt_header is not None else ""
                raise InputError(f"{path}: line 1: the header must be {','.join(header)}{also}, got {','.join(got)!r}")
            ncols = len(header)
            block_values = block_rows * ncols
            for row in reader:
                ln = reader.line_num
                if len(row) != ncols:
                    raise InputError(f"{path}: line {ln}: expected {ncols} columns ({','.join(header)}), "
                                     f"got {len(row)}")
                for name, cell in zip(header, row):
                    try:
                        v = float(cell)
                    except ValueError:
                        raise InputError(f"{path}: line {ln}: column {name}: not a number: {cell!r}") from None
                    if name in int_cols and math.isfinite(v) and v != int(v):
                        raise InputError(f"{path}: line {ln}: column {name}: must be a whole number, got {cell!r}")
                    values.append(v)
                if len(values) >= block_values:
                    rows += block_rows
                    yield np.frombuffer(values, dtype=float).reshape(-1, ncols).copy()
                    values = array.array("d")
        except csv.Error as err:
            raise InputError(f"{path}: line {reader.line_num}: {err}") from err
        except UnicodeDecodeError as err:
            raise InputError(f"{path}: not UTF-8 text (byte 0x{err.object[err.start]:02X}): "
                             "a CSV file is expected") from None
        except OSError as err:
            raise InputError(f"{path}: cannot read: {err.strerror}") from err
    if not values and not rows:
        raise InputError(f"{path}: no data rows after the header")
    if values:
        yield np.frombuffer(values, dtype=float).reshape(-1, ncols).copy()


def _read_table(path: Path, header: list[str], int_cols: frozenset[str] = frozenset(),
                alt_header: list[str] | None = None) -> np.ndarray:
    """Rows of a CSV with exactly `header`, as (n, len(header)) floats (NaN and inf parse; callers check)."""
    blocks = list(_table_blocks(path, header, int_cols, alt_header))
    return blocks[0] if len(blocks) == 1 else np.concatenate(blocks)


def _time_error(path: Path, ts: np.ndarray, ts_s: float, k0: int = 0) -> str | None:
    """The message for the first row of ts (rows k0.. of the file) off the time grid, or None."""
    if not np.all(np.isfinite(ts)):
        i = int(np.argmin(np.isfinite(ts)))
        return f"{path}: line {k0 + i + 2}: column t must be finite"
    expect = np.arange(k0, k0 + len(ts)) * ts_s
    bad = np.abs(ts - expect) > 1e-9 + 1e-12 * np.abs(expect)
    if np.any(bad):
        i = int(np.argmax(bad))
        return (f"{path}: line {k0 + i + 2}: t = {float(ts[i])!r} s, expected {float(expect[i])!r} s: time must "
                f"start at 0 and step by the cell's Ts = {ts_s} s")
    return None


class _PlanChecks:
    """The checks of a plan's values after its table has parsed, fed block by block in file order.

    Each kind of fault keeps its first line; first() gives the message read_plan raises for the
    whole file: the compensation columns against PLAN.json, then time, then finite and in-range
    setpoints, then desired joints, then (finish) the contour spec. read_plan and PlanBlocks both
    use it, so they refuse a file with the same message and line.
    """

    KINDS = ("time", "joint positions finite", "joint positions big",
             "desired joint positions finite", "desired joint positions big")

    def __init__(self, path: Path, cell: Cell, meta: dict[str, Any]) -> None:
        self.path, self.cell, self.meta = path, cell, meta
        self.found: dict[str, str] = {}
        self.compensated: bool | None = None

    def update(self, k0: int, ts: np.ndarray, qs: np.ndarray, desired: np.ndarray) -> None:
        p = self.path
        self.compensated = desired is not qs
        if "time" not in self.found:
            msg = _time_error(p, ts, self.cell.ts_s, k0)
            if msg is not None:
                self.found["time"] = msg
        for what, arr in (("joint positions", qs), ("desired joint positions", desired)):
            ok = np.all(np.isfinite(arr), axis=1)
            if not np.all(ok) and f"{what} finite" not in self.found:
                i = int(np.argmin(ok))
                self.found[f"{what} finite"] = (f"{p}: line {k0 + i + 2}: {what} must be finite, got "
                                                f"{','.join(map(repr, arr[i].tolist()))}")
            with np.errstate(invalid="ignore"):
                big = np.any(np.abs(arr) > MAX_JOINT_RAD, axis=1)
            if np.any(big) and f"{what} big" not in self.found:
                i = int(np.argmax(big))
                self.found[f"{what} big"] = (f"{p}: line {k0 + i + 2}: a joint position beyond +-{MAX_JOINT_RAD:g} "
                                             f"rad ({','.join(map(repr, arr[i].tolist()))}) is not a plan; "
                                             "positions are in rad")

    def first(self) -> str | None:
        """The message read_plan gives for the blocks seen so far (None: none of these faults)."""
        mp = meta_path(self.path)
        comp = self.meta.get("compensation", {"method": "none"})
        method = comp.get("method") if isinstance(comp, dict) else None
        if method not in ("none", "exact-inversion"):
            return f"{mp}: key 'compensation': method must be none or exact-inversion, got {comp!r}"[:300]
        if self.compensated is not None and (method == "none") == self.compensated:
            return (f"{self.path}: {'the' if self.compensated else 'no'} desired joint columns, but {mp.name} "
                    f"says compensation {method}: the two files do not belong together; write the plan again")
        for kind in self.KINDS:
            if kind in self.found:
                return self.found[kind]
        return None

    def finish(self) -> None:
        """Raise read_plan's error for the whole file, if there is one."""
        msg = self.first()
        if msg is not None:
            raise InputError(msg)
        if "contour" in self.meta:
            _check_contour_spec(meta_path(self.path), self.meta["contour"])


def _plan_head(path: str | Path) -> tuple[Path, dict[str, Any], Cell]:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such plan file; write one with `cocontour plan -o {p.name}`")
    meta = _read_meta(p)
    if "cell" not in meta:
        raise InputError(f"{meta_path(p)}: key 'cell' is missing")
    cell = cell_from_dict(meta["cell"], f"{meta_path(p)} (cell)")
    return p, meta, cell


def read_plan(path: str | Path) -> PlanFile:
    """Read and validate PLAN.csv and its PLAN.json."""
    p, meta, cell = _plan_head(path)
    data = _read_table(p, PLAN_HEADER, alt_header=COMPENSATED_PLAN_HEADER)
    ts, qs = data[:, 0], data[:, 1:5]
    desired = data[:, 5:9] if data.shape[1] == 9 else qs
    checks = _PlanChecks(p, cell, meta)
    checks.update(0, ts, qs, desired)
    checks.finish()
    return PlanFile(p, ts, qs, cell, meta, desired)


@dataclass
class PlanBlock:
    k0: int              # the first row's cycle (its line in PLAN.csv is k0 + 2)
    ts: np.ndarray       # (n,) s
    qs: np.ndarray       # (n, 4) rad, the setpoints to send
    desired: np.ndarray  # (n, 4) rad (qs itself unless compensated)


class PlanBlocks:
    """PLAN.csv read block by block (PLAN_BLOCK_ROWS rows at a time), validated as read_plan does.

    The constructor reads and checks PLAN.json (cell, meta) as read_plan does; iterating gives
    PlanBlock's in cycle order. A block is given only while the file so far has none of
    read_plan's faults; after the first fault the rest of the file is still parsed and checked
    (a parse error further on, or a fault of a kind read_plan checks first, is what it
    reports), then the InputError read_plan would raise,
    same message and line, ends the iteration. So a consumer that writes as it goes must write
    into a temporary file that it removes on error (RunWriter). Memory: one block.
    """

    def __init__(self, path: str | Path, block_rows: int | None = None) -> None:
        self.path, self.meta, self.cell = _plan_head(path)
        self.block_rows = int(PLAN_BLOCK_ROWS if block_rows is None else block_rows)
        self.rows = 0                      # rows given so far

    def __iter__(self) -> Iterator[PlanBlock]:
        checks = _PlanChecks(self.path, self.cell, self.meta)
        k0 = 0
        for data in _table_blocks(self.path, PLAN_HEADER, alt_header=COMPENSATED_PLAN_HEADER,
                                  block_rows=self.block_rows):
            ts, qs = data[:, 0], data[:, 1:5]
            desired = data[:, 5:9] if data.shape[1] == 9 else qs
            checks.update(k0, ts, qs, desired)       # also past a fault: a later one of a kind
            if checks.first() is None:               # read_plan checks first may be the one
                yield PlanBlock(k0, ts, qs, desired)
                self.rows = k0 + len(ts)
            k0 += len(ts)
        checks.finish()


def _check_contour_spec(where: Path, spec: Any) -> None:
    """A plan's contour spec must rebuild (report and upload measure the contour error with it)."""
    from ..core.contour import from_spec

    try:
        if not isinstance(spec, dict):
            raise TypeError(f"a table is expected, got {spec!r}"[:200])
        from_spec(spec)
    except InputError as err:
        raise InputError(f"{where}: key 'contour': {err}") from None
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        raise InputError(f"{where}: key 'contour' is not a contour this version can rebuild ({type(err).__name__}: "
                         f"{err}); write the plan again with `cocontour plan`") from None


_RUN_INT_COLS = frozenset({"cycle", "status_A", "status_B"})


def _run_head(path: str | Path) -> tuple[Path, dict[str, Any]]:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such run file; write one with `cocontour simulate` or `cocontour upload`")
    return p, _read_meta(p)


def _run_fault(p: Path) -> str:
    return f"{p}: columns t, cycle, status_A, status_B must be finite"


def read_run(path: str | Path) -> RunFile:
    """Read RUN.csv and its RUN.json (joints may be NaN where feedback was lost)."""
    p, meta = _run_head(path)
    data = _read_table(p, RUN_HEADER, _RUN_INT_COLS)
    if not np.all(np.isfinite(data[:, [0, 1, 8, 9]])):
        raise InputError(_run_fault(p))
    return RunFile(p, data[:, 0], data[:, 1].astype(int), data[:, 2:6], data[:, 6:8], data[:, 8:10].astype(int), meta)


@dataclass
class RunBlock:
    k0: int                # the first row's index (its line in RUN.csv is k0 + 2)
    ts: np.ndarray         # (n,) s
    cycles: np.ndarray     # (n,) int
    qs: np.ndarray         # (n, 4) rad, NaN where feedback was lost
    rel: np.ndarray        # (n, 2) X_in, Y_in
    statuses: np.ndarray   # (n, 2) int


class RunBlocks:
    """RUN.csv read block by block (PLAN_BLOCK_ROWS rows at a time), refused as read_run refuses it.

    The constructor reads RUN.json (meta) as read_run does; iterating gives RunBlock's in row
    order while the file so far has no fault; a non-finite t, cycle or status stops the blocks,
    the rest is still parsed (a parse error further on is what read_run reports), then
    read_run's InputError ends the iteration. Memory: one block.
    """

    def __init__(self, path: str | Path, block_rows: int | None = None) -> None:
        self.path, self.meta = _run_head(path)
        self.block_rows = int(PLAN_BLOCK_ROWS if block_rows is None else block_rows)

    def __iter__(self) -> Iterator[RunBlock]:
        k0, fault = 0, False
        for data in _table_blocks(self.path, RUN_HEADER, _RUN_INT_COLS, block_rows=self.block_rows):
            fault = fault or not np.all(np.isfinite(data[:, [0, 1, 8, 9]]))
            if not fault:
                yield RunBlock(k0, data[:, 0], data[:, 1].astype(int), data[:, 2:6], data[:, 6:8],
                               data[:, 8:10].astype(int))
            k0 += len(data)
        if fault:
            raise InputError(_run_fault(self.path))
