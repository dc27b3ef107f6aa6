"""The run, the plan it followed and the desired contour of a report (`Case`), found and checked.

    load_case(RUN.csv, plan_path or None, hint) -> Case

Both files are read in one pass, block by block (planio.RunBlocks and PlanBlocks), and
each motion's metrics and figure series are taken as the blocks go (motion.MotionStream):
memory does not grow with the run's length. Bad files get the whole-file readers' errors.

The plan is --plan if given, else RUN.json's "plan" (as written, then
relative to the run's folder). A run must have the plan's Ts and sample
count, except an upload that stopped early ("complete": false), which is
reported against the first part of its plan. The metrics of both are those
of `motion_metrics`: a plan is a commanded stream at rest before and after
(at_rest=True), a run an achieved motion (at_rest=False).

A run's accelerations are second differences over its stride m (`AccelStride`):
the one its RUN.json's metrics used ("accel_stride"),
else for an upload (feedback quantised to proto.QUANTUM_RAD) the one `upload`
uses, `quantised_stride(QUANTUM_RAD, Ts)`, else 1 (`simulate`: floating-point
joints). A plan's are second differences at Ts.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.cell import Cell
from ..core.contour import Contour, from_spec
from ..core.errors import InputError
from ..core.metrics import quantisation_bound, quantised_stride
from ..files.planio import PlanBlocks, RunBlock, RunBlocks, meta_path
from ..link.proto import QUANTUM_RAD
from .motion import Motion, MotionStream
from . import series
from .series import Envelope


def compare_label(i: int, n: int) -> str:
    """How the i-th (0-based) of n compare runs is named in titles, legends and notes."""
    return "compare run" if n == 1 else f"compare run {i + 1}"


@dataclass(frozen=True)
class AccelStride:
    """How a run's accelerations are taken: (q[k+m] - 2 q[k] + q[k-m]) / (m Ts)^2.

    stride: m. origin: where m comes from ("RUN.json", "feedback quantum",
    "default"), with ", shortened to fit the run" when the run has too few
    samples for it. source: RUN.json's "source". quantum_rad: the step of the
    run's joints (upload feedback: proto.QUANTUM_RAD), None for floating-point
    joints (simulate) or a source whose step is not known.
    """

    stride: int
    ts_s: float
    origin: str
    source: str
    quantum_rad: float | None

    @property
    def bound_rad_s2(self) -> float | None:
        """4 q / (m Ts)^2: the most quantisation can move one of these accelerations; None unquantised."""
        return None if self.quantum_rad is None else quantisation_bound(self.quantum_rad, self.ts_s, self.stride)

    def label(self, sep: str = " ") -> str:
        """What the accelerations are, for the summary; sep "\n" breaks it in two for a figure."""
        what = ("second difference at Ts" if self.stride == 1
                else f"second difference over m = {self.stride} samples")
        if self.bound_rad_s2 is None:
            why = "simulated joints, not quantised" if self.source == "simulate" else \
                f"source {self.source}: no quantisation bound known"
        else:
            why = f"±{self.bound_rad_s2:.2g} rad/s² quantisation bound"
        return f"acceleration: {what}{sep}({why})"


def _stride_of(meta: dict[str, Any], where: Path, ts_s: float) -> tuple[int, str, str, float | None]:
    """(stride, origin, source, quantum) from RUN.json's metrics' "accel_stride", else for an upload
    the stride `upload` uses for its feedback, else 1; not yet shortened to the run's length."""
    source = str(meta.get("source", "?"))
    quantum = QUANTUM_RAD if source == "upload" else None
    metrics = meta.get("metrics")
    stride = metrics.get("accel_stride") if isinstance(metrics, dict) else None
    if stride is not None:
        if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
            raise InputError(f"{meta_path(where)}: metrics' 'accel_stride' must be a whole number of samples "
                             f"≥ 1, got {stride!r}")
        origin = "RUN.json"
    elif quantum is not None:
        stride, origin = quantised_stride(quantum, ts_s), "feedback quantum"
    else:
        stride, origin = 1, "default"
    return int(stride), origin, source, quantum


def _fit_stride(stride: int, origin: str, rows: int) -> tuple[int, str]:
    """At most (n - 1) // 2 for n rows, so that a short run still has a second difference."""
    fit = max(1, (rows - 1) // 2)
    return (fit, origin + ", shortened to fit the run") if stride > fit else (stride, origin)


@dataclass
class RunHead:
    """A run as the report keeps it: its files, RUN.json and its length (rows)."""

    path: Path
    meta: dict[str, Any]
    rows: int


@dataclass
class PlanHead:
    """A plan as the report keeps it: its files, PLAN.json, cell and length (rows)."""

    path: Path
    meta: dict[str, Any]
    cell: Cell
    rows: int

    @property
    def ts_s(self) -> float:
        return self.cell.ts_s


@dataclass
class RunStatus:
    """A run's statuses counted, per node A and B: cycles with a non-zero status (lost ones included),
    lost cycles (-1, no feedback), cycles without both nodes' joints; flags: an envelope of the four
    indicators (A lost, A other non-zero, B lost, B other non-zero) that fig6 shades."""

    nonzero: tuple[int, int]
    lost: tuple[int, int]
    without_joints: int
    flags: Envelope


@dataclass
class Case:
    """A run, the plan it followed, the desired contour and their metrics; accel: the run's
    acceleration stride (its metrics use it). plan_motion and run_motion hold the metrics and
    the series the figures draw (motion.Motion), all taken in one pass over both files."""

    run: RunHead
    plan: PlanHead
    contour: Contour
    plan_motion: Motion
    run_motion: Motion
    accel: AccelStride
    status: RunStatus

    @property
    def plan_metrics(self) -> dict[str, Any]:
        return self.plan_motion.metrics

    @property
    def run_metrics(self) -> dict[str, Any]:
        return self.run_motion.metrics

    @property
    def cell(self) -> Cell:
        return self.plan.cell

    @property
    def mono(self) -> bool:
        return bool(self.plan.meta.get("mono", False))

    @property
    def mode(self) -> str:
        return "mono" if self.mono else "cooperative"

    @property
    def holds_still(self) -> str:
        """The robot the plan keeps still: "B" in the mono case (the planner's convention), else ""."""
        return "B" if self.mono else ""

    @property
    def name(self) -> str:
        """What planned it: "paper", "balanced", "mono (paper)"."""
        method = str(self.plan.meta.get("method", "?"))
        return f"mono ({method})" if self.mono else method


def _plan_candidates(run_path: Path, meta: dict[str, Any]) -> list[Path]:
    """Where RUN.json's "plan" may be: as written (cwd or absolute), then beside the run."""
    name = meta.get("plan")
    if name is None:
        return []
    if not isinstance(name, str) or not name:
        raise InputError(f"{meta_path(run_path)}: key 'plan' must be the path of a PLAN.csv, got {name!r}")
    p = Path(name)
    out = [p]
    if not p.is_absolute():
        out.append(run_path.parent / p)
    seen: list[Path] = []
    for c in out:
        if all(os.path.abspath(c) != os.path.abspath(s) for s in seen):
            seen.append(c)
    return seen


def _find_plan(run: RunBlocks, plan_path: Path | None, hint: str, block_rows: int | None) -> PlanBlocks:
    if plan_path is not None:
        if not Path(plan_path).is_file():
            raise InputError(f"--plan {plan_path}: no such plan file")
        return PlanBlocks(plan_path, block_rows)
    tried = _plan_candidates(run.path, run.meta)
    for c in tried:
        if c.is_file():
            return PlanBlocks(c, block_rows)
    if not tried:
        raise InputError(f"{run.path}: {meta_path(run.path).name} names no plan (key 'plan'); {hint}")
    raise InputError(
        f"{run.path}: the plan it followed was not found; tried {', '.join(map(str, tried))}; {hint}"
    )


def _contour_of(meta: dict[str, Any], path: Path) -> Contour:
    spec = meta.get("contour")
    if not isinstance(spec, dict):
        raise InputError(f"{meta_path(path)}: key 'contour' is missing or not an object")
    try:
        return from_spec(spec)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"{meta_path(path)}: key 'contour' is malformed: {err!r}") from None


class _PlanRows:
    """The rows of PlanBlocks taken n at a time, whatever its blocks: (k0, ts, desired)."""

    def __init__(self, blocks: PlanBlocks) -> None:
        self._it = iter(blocks)
        self._ts, self._q = np.empty(0), np.empty((0, 4))
        self.k = 0

    def take(self, n: int | None) -> tuple[int, np.ndarray, np.ndarray]:
        """Up to n rows (None: the next block's); fewer only at the end of the plan."""
        while n is None and len(self._ts) == 0 or n is not None and len(self._ts) < n:
            b = next(self._it, None)   # InputError: the plan's fault, as read_plan reports it
            if b is None:
                break
            self._ts = np.concatenate([self._ts, b.ts])
            self._q = np.concatenate([self._q, b.desired])
            if n is None:
                break
        m = len(self._ts) if n is None else min(n, len(self._ts))
        k0, ts, q = self.k, self._ts[:m], self._q[:m]
        self._ts, self._q = self._ts[m:], self._q[m:]
        self.k += m
        return k0, ts, q


class _RunPass:
    """What the report takes from a run, block by block: the stride is known once the run has
    2 m + 1 rows (or has ended shorter, and m is shortened to fit), so the first rows wait."""

    def __init__(self, cell: Cell, contour: Contour | None, stride: int, origin: str, max_bins: int) -> None:
        self.cell, self.contour, self.max_bins = cell, contour, max_bins
        self.stride, self.origin = stride, origin
        self.motion: MotionStream | None = None
        self._wait: list[RunBlock] = []
        self.n = 0
        self.nonzero, self.lost, self.without = np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64), 0
        self.flags = Envelope(4, max_bins=max_bins)

    def add(self, b: RunBlock) -> None:
        st = b.statuses
        self.nonzero += np.sum(st != 0, axis=0)
        self.lost += np.sum(st == -1, axis=0)
        self.without += int(np.sum(~np.all(np.isfinite(b.qs), axis=1)))
        self.flags.add(b.k0, np.column_stack([st[:, 0] == -1, (st[:, 0] != 0) & (st[:, 0] != -1),
                                              st[:, 1] == -1, (st[:, 1] != 0) & (st[:, 1] != -1)]))
        self.n += len(b.ts)
        if self.motion is None:
            self._wait.append(b)
            if self.n >= 2 * self.stride + 1:
                self._start()
        else:
            self.motion.update(b.qs, b.rel)

    def _start(self) -> None:
        self.stride, self.origin = _fit_stride(self.stride, self.origin, self.n)
        self.motion = MotionStream(self.cell, self.contour, at_rest=False, stride=self.stride, along=True,
                                   max_bins=self.max_bins)
        for w in self._wait:
            self.motion.update(w.qs, w.rel)
        self._wait = []

    def finish(self) -> Motion:
        if self.motion is None:
            self._start()
        assert self.motion is not None
        return self.motion.finish()


def load_case(run_path: Path, plan_path: Path | None, hint: str, block_rows: int | None = None,
              max_bins: int | None = None) -> Case:
    """The run, its plan (plan_path, else the one RUN.json names) and their metrics; hint ends every
    error about the plan (how to name the right one).

    One pass over both files, block by block (RunBlocks, PlanBlocks: block_rows rows at a time),
    memory independent of their length. A bad file is refused with the error the whole-file
    readers gave, in their order: the run's file first (its fault wins wherever it is), then
    the plan's, then a run that does not follow the plan (sample count, then time), the
    contour, too few cycles with feedback, the stride in RUN.json. max_bins: the figures'
    envelopes (series.Envelope; default series.MAX_BINS).
    """
    max_bins = series.MAX_BINS if max_bins is None else max_bins
    run = RunBlocks(run_path, block_rows)
    later: list[InputError] = []   # errors of the plan, raised after the whole run has been read
    try:
        plan: PlanBlocks | None = _find_plan(run, plan_path, hint, block_rows)
    except InputError as err:
        plan, later = None, [err]
    cell = plan.cell if plan is not None else None
    contour: Contour | None = None
    stride_err: InputError | None = None
    if plan is not None and cell is not None:
        spec = plan.meta.get("contour")
        try:
            contour = from_spec(spec) if isinstance(spec, dict) else None
        except Exception:  # PlanBlocks refuses the spec at the end of the plan, with read_plan's message
            contour = None
        try:
            stride, origin, source, quantum = _stride_of(run.meta, run.path, cell.ts_s)
        except InputError as err:
            stride_err, (stride, origin, source, quantum) = err, (1, "default", "?", None)
        rows = _PlanRows(plan)
        plan_stream = MotionStream(cell, contour, at_rest=True, jerk=True, max_bins=max_bins)
        runs = _RunPass(cell, contour, stride, origin, max_bins)
    mismatch: tuple[int, float, float] | None = None   # the first row off the plan's time: (i, t_run, t_plan)
    t_first = t_last = float("nan")
    n = 0
    for b in run:                                     # InputError: the run's file (read_run's message)
        if n == 0:
            t_first = float(b.ts[0])
        t_last = float(b.ts[-1])
        n += len(b.ts)
        if later:
            continue                                  # the plan is bad: only the run's own checks go on
        try:
            k0, pts, pqs = rows.take(len(b.ts))
        except InputError as err:
            later.append(err)
            continue
        plan_stream.update(pqs)
        m = len(pts)
        if mismatch is None and m:
            bad = np.abs(b.ts[:m] - pts) > 1e-9 + 1e-12 * np.abs(pts)
            if np.any(bad):
                i = int(np.argmax(bad))
                mismatch = (k0 + i, float(b.ts[i]), float(pts[i]))
        runs.add(b)
    if not later:
        try:
            while True:                               # the rest of the plan (a run that stopped early)
                _, pts, pqs = rows.take(None)
                if not len(pts):
                    break
                plan_stream.update(pqs)
        except InputError as err:
            later.append(err)
    if later:
        raise later[0]
    assert plan is not None and cell is not None
    m = rows.k
    if n != m and not (run.meta.get("complete") is False and n < m):
        raise InputError(
            f"{run.path} has {n} samples but the plan {plan.path} has {m}: the run did not follow this plan; {hint}"
        )
    if mismatch is not None:
        i, t_run, t_plan = mismatch
        ts_run = (t_last - t_first) / (n - 1) if n > 1 else float("nan")
        raise InputError(
            f"{run.path}: line {i + 2}: t = {t_run!r} s, but the plan {plan.path} has t = {t_plan!r} s "
            f"there (run Ts {ts_run:g} s, plan Ts {plan.cell.ts_s:g} s): the run did not follow this plan; {hint}"
        )
    contour = _contour_of(plan.meta, plan.path)
    run_motion = runs.finish()
    if run_motion.finite < 3:
        raise InputError(f"{run.path}: only {run_motion.finite} cycles have feedback from both nodes; a report "
                         "needs 3 or more")
    if stride_err is not None:
        raise stride_err
    status = RunStatus((int(runs.nonzero[0]), int(runs.nonzero[1])), (int(runs.lost[0]), int(runs.lost[1])),
                       runs.without, runs.flags)
    return Case(RunHead(run.path, run.meta, n), PlanHead(plan.path, plan.meta, cell, m), contour,
                plan_stream.finish(), run_motion, AccelStride(runs.stride, cell.ts_s, runs.origin, source, quantum),
                status)
