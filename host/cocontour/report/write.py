"""Figures and a summary of a run and its plan: the paper's Figs. 5-8.

    write_report(RUN.csv, plan_path=None, compare_path=None, out_dir=OUT) -> [written paths]

compare_path is one RUN.csv or a list of them (`--compare` given more than
once): e.g. the paper method's run, compared with the balanced method's and
the mono run. Each compare run adds its columns to the summary and its
traces to the figures.

writes into OUT:

  fig5_plan_joints.png     commanded joints of the plan (Fig. 5): positions,
                           velocities, accelerations of robots A and B, with
                           the acceleration limits of eq. (3)
  fig6_run_joints.png      the same for the achieved motion of the run (Fig. 6)
  fig7_compare_joints.png  with a compare run only: the compare run's plan
                           (Fig. 7, the mono plan in the paper); a second
                           compare run's is fig7_compare2_joints.png, etc.
  fig8_contours.png        desired, achieved and compare relative contours
                           (Fig. 8), with the normal error magnified, and the
                           signed normal error along the contour
  contour_error.png        normal contour error over time
  clearance.png            the clearance between the two arms' link capsules
                           (`collision`) over time, commanded and achieved,
                           each minimum marked, and the cell's minimum
  summary.md, summary.json metrics side by side, planner statistics, run status

Velocities and accelerations are those of `metrics` (differences at Ts): a
plan is a commanded stream at rest before and after (at_rest=True), a run
an achieved motion (at_rest=False). A run's accelerations are second
differences over its stride m, (q[k+m] - 2 q[k] + q[k-m]) / (m Ts)^2: the
one `upload` used for its RUN.json (15 samples at Ts = 1 ms, for feedback
quantised to 0.5 urad), 1 for `simulate` (`cases.run_accel_stride`); fig6
names it and summary.md gives it with its quantisation bound 4 q / (m Ts)^2. Cycles whose feedback was lost (joints
NaN, status -1) show as gaps in the figures, shaded; `motion_metrics` leaves
every difference touching them out of the summary's numbers (a note says so). A run must have
the plan's Ts and sample count, except an upload that stopped early
("complete": false), which is reported against the first part of its plan.

Memory does not grow with the run: each run and its plan are read in one
pass, block by block, and every number and drawn series is taken as the
blocks go. Every number is of every sample; a series of more than 8,192
samples is drawn as bins of its min and max (peaks kept), which the figure's
title and the summary's notes say.

The parts: cases.py finds each run and its plan and reads them in one pass,
motion.py takes a motion's metrics and series block by block, series.py the
differences and min/max envelopes it uses, figures.py renders the figures
(the only module that imports matplotlib), summary.py makes the summary;
this module prepares OUT and writes the files. Every
figure is rendered in memory first; the files are then written atomically
(files/atomic.py: temporaries in OUT, fsynced, renamed), so an error leaves
no half-written figure. OUT is created if its parent exists; a fig7 left in
OUT by an earlier report with more compare runs is removed, so the folder
never mixes two reports.
"""

from __future__ import annotations

import contextlib
import gc
import json
from pathlib import Path

from ..core.errors import InputError
from ..files.atomic import write_files
from ..files.outputs import check_distinct
from ..files.planio import meta_path
from .cases import Case, compare_label, load_case
from .figures import clearance_figure, contour_figure, error_figure, joint_figure
from .summary import (CLEARANCE, ERR, FIG5, FIG6, FIG8, SUMMARY_JSON, SUMMARY_MD, build_summary, fig7_name,
                      finite_or_none, markdown)


def _prepare_out_dir(out_dir: Path) -> bool:
    """Check the output folder; True when it has to be created."""
    if out_dir.exists():
        if not out_dir.is_dir():
            raise InputError(f"-o {out_dir}: exists and is not a folder; name a folder for the report")
        return False
    parent = out_dir.parent
    if not parent.is_dir():
        raise InputError(f"-o {out_dir}: the folder {parent} does not exist; create it first")
    return True


def _write_all(out_dir: Path, contents: dict[str, bytes]) -> list[Path]:
    """Write every file atomically, all renamed together (none on a failure before that)."""
    try:
        return write_files({out_dir / name: data for name, data in contents.items()})
    except OSError as err:
        raise InputError(f"{out_dir}: cannot write the report: {err.strerror or err}") from err


def _collected(png: bytes) -> bytes:
    """A figure's PNG once the figure is gone: a figure is a web of reference cycles that only the
    collector frees, so the report's peak memory is one figure's, not the sum of them all."""
    gc.collect()
    return png


def _note(*parts: str) -> str:
    return "\n".join(p for p in parts if p)


def write_report(
    run_path: str | Path,
    plan_path: str | Path | None = None,
    compare_path: str | Path | list[str | Path] | tuple[str | Path, ...] | None = None,
    *,
    out_dir: str | Path,
) -> list[Path]:
    """Write the figures and summaries of a run (see the module docstring); returns the paths written.

    plan_path: the PLAN.csv the run followed (default: RUN.json's "plan", as
    written or relative to the run's folder). compare_path: another RUN.csv,
    or a list of them, each of whose plans is found the same way. Raises InputError for a plan that
    cannot be found, or one the run did not follow (other Ts or sample count).
    """
    out = Path(out_dir)
    create = _prepare_out_dir(out)
    main = load_case(Path(run_path), None if plan_path is None else Path(plan_path),
                     "pass the PLAN.csv the run followed with --plan")
    if compare_path is None:
        compare_paths: list[str | Path] = []
    elif isinstance(compare_path, (list, tuple)):
        compare_paths = list(compare_path)
    else:
        compare_paths = [compare_path]
    compares: list[Case] = []
    for cp in compare_paths:
        cmeta = meta_path(cp)
        compares.append(load_case(Path(cp), None,
                                  f"the compare run's plan is found only through the key 'plan' in {cmeta}: make "
                                  f"it name the PLAN.csv that run followed"))

    figs: dict[str, bytes] = {}
    figs[FIG5] = _collected(joint_figure(
        f"Commanded joint motion of the plan ({main.mode}, method {main.plan.meta.get('method', '?')}), "
        "cf. the paper's Fig. 5",
        main.plan_motion, main.cell, at_rest=True, holds_still=main.holds_still,
        note=_note(str(main.plan.path), main.plan_motion.decimation("drawn decimated")),
    ))
    lost = main.status.without_joints
    figs[FIG6] = _collected(joint_figure(
        f"Achieved joint motion of the run ({main.mode} plan, source {main.run.meta.get('source', '?')}), "
        f"cf. the paper's Fig. 6",
        main.run_motion, main.cell, at_rest=False, holds_still=main.holds_still,
        note=_note(str(main.run.path) + (f"; {lost} cycles without feedback show as gaps" if lost else ""),
                   main.run_motion.decimation("drawn decimated")),
        status=main.status, accel=main.accel,
    ))
    for i, compare in enumerate(compares):
        figs[fig7_name(i)] = _collected(joint_figure(
            f"Commanded joint motion of the {compare_label(i, len(compares))}'s plan ({compare.mode}, method "
            f"{compare.plan.meta.get('method', '?')}), cf. the paper's Fig. 7",
            compare.plan_motion, compare.cell, at_rest=True, holds_still=compare.holds_still,
            note=_note(str(compare.plan.path), compare.plan_motion.decimation("drawn decimated")),
        ))
    figs[FIG8] = _collected(contour_figure(main, compares))
    figs[ERR] = _collected(error_figure(main, compares))
    figs[CLEARANCE] = _collected(clearance_figure(main, compares))
    names = list(figs) + [SUMMARY_MD, SUMMARY_JSON]
    summary = finite_or_none(build_summary(main, compares, names))
    contents = dict(figs)
    contents[SUMMARY_MD] = markdown(summary).encode()
    contents[SUMMARY_JSON] = (json.dumps(summary, indent=2, allow_nan=False, ensure_ascii=False) + "\n").encode()

    inputs = []
    for label, case in [("the run", main)] + [(f"compare run {i + 1}", c) for i, c in enumerate(compares)]:
        for what, path in ((label, case.run.path), (f"{label}'s plan", case.plan.path)):
            inputs += [(what, path), (f"{what}'s metadata", meta_path(path))]
    check_distinct(inputs, [("the report's", out / name) for name in contents])
    if create:
        try:
            out.mkdir()
        except OSError as err:
            raise InputError(f"-o {out}: cannot create the folder: {err.strerror or err}") from err
    try:
        written = _write_all(out, contents)
    except InputError:
        if create:
            with contextlib.suppress(OSError):
                out.rmdir()
        raise
    for stale in out.glob("fig7_compare*_joints.png"):  # from an earlier report with more compare runs
        if stale.name not in contents:
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()
    return written
