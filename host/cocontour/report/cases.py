"""The run, the plan it followed and the desired contour of a report (`Case`), found and checked.

    load_case(RUN.csv, plan_path or None, hint) -> Case

The plan is --plan if given, else RUN.json's "plan" (as written, then
relative to the run's folder). A run must have the plan's Ts and sample
count, except an upload that stopped early ("complete": false), which is
reported against the first part of its plan. The metrics of both are those
of `motion_metrics`: a plan is a commanded stream at rest before and after
(at_rest=True), a run an achieved motion (at_rest=False).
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
from ..core.metrics import motion_metrics
from ..files.planio import PlanFile, RunFile, meta_path, read_plan, read_run


def compare_label(i: int, n: int) -> str:
    """How the i-th (0-based) of n compare runs is named in titles, legends and notes."""
    return "compare run" if n == 1 else f"compare run {i + 1}"


@dataclass
class Case:
    """A run, the plan it followed, the desired contour and their metrics."""

    run: RunFile
    plan: PlanFile
    contour: Contour
    plan_metrics: dict[str, Any]
    run_metrics: dict[str, Any]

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
    return Case(
        run,
        plan,
        contour,
        motion_metrics(plan.cell, contour, plan.desired, at_rest=True),
        motion_metrics(plan.cell, contour, run.qs, at_rest=False),
    )
