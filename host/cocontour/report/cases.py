"""The run, the plan it followed and the desired contour of a report (`Case`), found and checked.

    load_case(RUN.csv, plan_path or None, hint) -> Case

The plan is --plan if given, else RUN.json's "plan" (as written, then
relative to the run's folder). A run must have the plan's Ts and sample
count, except an upload that stopped early ("complete": false), which is
reported against the first part of its plan. The metrics of both are those
of `motion_metrics`: a plan is a commanded stream at rest before and after
(at_rest=True), a run an achieved motion (at_rest=False).

A run's accelerations are second differences over its stride m (`AccelStride`,
`run_accel_stride`): the one its RUN.json's metrics used ("accel_stride"),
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
from ..core.metrics import motion_metrics, quantisation_bound, quantised_stride
from ..files.planio import PlanFile, RunFile, meta_path, read_plan, read_run
from ..link.proto import QUANTUM_RAD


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


def run_accel_stride(run: RunFile, ts_s: float) -> AccelStride:
    """The stride of a run's accelerations: RUN.json's metrics' "accel_stride" if it has one, else for
    an upload the stride `upload` uses for its feedback, else 1. At most (n - 1) // 2 for n rows, so
    that a short run still has a second difference."""
    source = str(run.meta.get("source", "?"))
    quantum = QUANTUM_RAD if source == "upload" else None
    metrics = run.meta.get("metrics")
    stride = metrics.get("accel_stride") if isinstance(metrics, dict) else None
    if stride is not None:
        if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
            raise InputError(f"{meta_path(run.path)}: metrics' 'accel_stride' must be a whole number of samples "
                             f"≥ 1, got {stride!r}")
        origin = "RUN.json"
    elif quantum is not None:
        stride, origin = quantised_stride(quantum, ts_s), "feedback quantum"
    else:
        stride, origin = 1, "default"
    fit = max(1, (len(run.ts) - 1) // 2)
    if stride > fit:
        stride, origin = fit, origin + ", shortened to fit the run"
    return AccelStride(int(stride), ts_s, origin, source, quantum)


@dataclass
class Case:
    """A run, the plan it followed, the desired contour and their metrics; accel: the run's
    acceleration stride (its metrics use it)."""

    run: RunFile
    plan: PlanFile
    contour: Contour
    plan_metrics: dict[str, Any]
    run_metrics: dict[str, Any]
    accel: AccelStride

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


def _plan_candidates(run: RunFile) -> list[Path]:
    """Where RUN.json's "plan" may be: as written (cwd or absolute), then beside the run."""
    name = run.meta.get("plan")
    if name is None:
        return []
    if not isinstance(name, str) or not name:
        raise InputError(f"{meta_path(run.path)}: key 'plan' must be the path of a PLAN.csv, got {name!r}")
    p = Path(name)
    out = [p]
    if not p.is_absolute():
        out.append(run.path.parent / p)
    seen: list[Path] = []
    for c in out:
        if all(os.path.abspath(c) != os.path.abspath(s) for s in seen):
            seen.append(c)
    return seen


def _find_plan(run: RunFile, plan_path: Path | None, hint: str) -> PlanFile:
    if plan_path is not None:
        if not Path(plan_path).is_file():
            raise InputError(f"--plan {plan_path}: no such plan file")
        return read_plan(plan_path)
    tried = _plan_candidates(run)
    for c in tried:
        if c.is_file():
            return read_plan(c)
    if not tried:
        raise InputError(f"{run.path}: {meta_path(run.path).name} names no plan (key 'plan'); {hint}")
    raise InputError(
        f"{run.path}: the plan it followed was not found; tried {', '.join(map(str, tried))}; {hint}"
    )


def _check_match(run: RunFile, plan: PlanFile, hint: str) -> None:
    """The run must be sampled like the plan: same Ts and as many samples.

    An upload that stopped early ("complete": false) may have fewer: it is
    reported against that first part of the plan.
    """
    n, m = len(run.ts), len(plan.ts)
    incomplete = run.meta.get("complete") is False
    if n != m and not (incomplete and n < m):
        raise InputError(
            f"{run.path} has {n} samples but the plan {plan.path} has {m}: the run did not follow this plan; {hint}"
        )
    bad = np.abs(run.ts - plan.ts[:n]) > 1e-9 + 1e-12 * np.abs(plan.ts[:n])
    if np.any(bad):
        i = int(np.argmax(bad))
        ts_run = (run.ts[-1] - run.ts[0]) / (n - 1) if n > 1 else float("nan")
        raise InputError(
            f"{run.path}: line {i + 2}: t = {run.ts[i]!r} s, but the plan {plan.path} has t = {plan.ts[i]!r} s "
            f"there (run Ts {ts_run:g} s, plan Ts {plan.ts_s:g} s): the run did not follow this plan; {hint}"
        )


def _contour_of(plan: PlanFile) -> Contour:
    spec = plan.meta.get("contour")
    if not isinstance(spec, dict):
        raise InputError(f"{meta_path(plan.path)}: key 'contour' is missing or not an object")
    try:
        return from_spec(spec)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"{meta_path(plan.path)}: key 'contour' is malformed: {err!r}") from None


def load_case(run_path: Path, plan_path: Path | None, hint: str) -> Case:
    """The run, its plan (plan_path, else the one RUN.json names) and their metrics; hint ends every
    error about the plan (how to name the right one)."""
    run = read_run(run_path)
    plan = _find_plan(run, plan_path, hint)
    _check_match(run, plan, hint)
    contour = _contour_of(plan)
    valid = int(np.sum(np.all(np.isfinite(run.qs), axis=1)))
    if valid < 3:
        raise InputError(f"{run.path}: only {valid} cycles have feedback from both nodes; a report needs 3 or more")
    accel = run_accel_stride(run, plan.cell.ts_s)
    return Case(
        run,
        plan,
        contour,
        motion_metrics(plan.cell, contour, plan.desired, at_rest=True),
        motion_metrics(plan.cell, contour, run.qs, at_rest=False, accel_stride=accel.stride),
        accel,
    )
