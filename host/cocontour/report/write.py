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
an achieved motion (at_rest=False). Cycles whose feedback was lost (joints
NaN, status -1) show as gaps in the figures, shaded; `motion_metrics` leaves
every difference touching them out of the summary's numbers (a note says so). A run must have
the plan's Ts and sample count, except an upload that stopped early
("complete": false), which is reported against the first part of its plan.

This is the only module that imports matplotlib, inside functions, with the
Agg canvas and no pyplot (no global backend state). Every figure is rendered
in memory first; the files are then written to temporaries in OUT and
renamed, so an error leaves no half-written figure. OUT is created if its
parent exists; a fig7 left in OUT by an earlier report with more compare
runs is removed, so the folder never mixes two reports.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core import collision
from ..core import contour as contours
from ..plan.balanced import peak_jerks
from ..core.cell import Cell
from ..core.contour import Contour
from ..core.errors import InputError
from ..core.kinematics import relative
from ..core.metrics import JOINTS, accelerations, contour_errors, motion_metrics, velocities
from ..files.atomic import write_files
from ..files.planio import PlanFile, RunFile, meta_path, read_plan, read_run

FIG5 = "fig5_plan_joints.png"
FIG6 = "fig6_run_joints.png"
FIG7 = "fig7_compare_joints.png"
CLEARANCE = "clearance.png"
FIG8 = "fig8_contours.png"
ERR = "contour_error.png"
SUMMARY_MD = "summary.md"
SUMMARY_JSON = "summary.json"
FILE_NOTES = {
    FIG5: "commanded joint positions, velocities and accelerations of the plan (cf. Fig. 5)",
    FIG6: "achieved joint positions, velocities and accelerations of the run (cf. Fig. 6)",
    FIG7: "commanded joint motion of the compare run's plan (cf. Fig. 7)",
    FIG8: "desired and achieved relative contours, the normal error magnified and along the contour (cf. Fig. 8)",
    ERR: "normal contour error over time",
    CLEARANCE: "clearance between the two arms' link capsules over time, the minimum marked",
    SUMMARY_MD: "this summary",
    SUMMARY_JSON: "the same numbers, machine-readable",
}

DPI = 110
# Colours: joint 1 / joint 2 of a robot; and one per motion in the contour figures.
JOINT_COLOURS = ("tab:blue", "tab:orange")
DESIRED_COLOUR = "black"
RUN_COLOUR = "tab:blue"
COMPARE_COLOUR = "tab:red"
PLAN_COLOUR = "tab:green"
# the second, third, ... compare run
MORE_COMPARE_COLOURS = ("tab:purple", "tab:brown", "tab:olive", "tab:cyan")
MORE_COMPARE_STYLES = ("-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)))


def _fig7_name(i: int) -> str:
    """fig7 of the i-th compare run (0-based)."""
    return FIG7 if i == 0 else f"fig7_compare{i + 1}_joints.png"


def _compare_style(i: int) -> tuple[str, Any]:
    return (COMPARE_COLOUR, "--") if i == 0 else (MORE_COMPARE_COLOURS[(i - 1) % 4], MORE_COMPARE_STYLES[(i - 1) % 4])


def _compare_label(i: int, n: int) -> str:
    return "compare run" if n == 1 else f"compare run {i + 1}"


@dataclass
class _Case:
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


# --------------------------------------------------------------------------- inputs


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
        return contours.from_spec(spec)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"{meta_path(plan.path)}: key 'contour' is malformed: {err!r}") from None


def _load(run_path: Path, plan_path: Path | None, hint: str) -> _Case:
    run = read_run(run_path)
    plan = _find_plan(run, plan_path, hint)
    _check_match(run, plan, hint)
    contour = _contour_of(plan)
    valid = int(np.sum(np.all(np.isfinite(run.qs), axis=1)))
    if valid < 3:
        raise InputError(f"{run.path}: only {valid} cycles have feedback from both nodes; a report needs 3 or more")
    return _Case(
        run,
        plan,
        contour,
        motion_metrics(plan.cell, contour, plan.desired, at_rest=True),
        motion_metrics(plan.cell, contour, run.qs, at_rest=False),
    )


# --------------------------------------------------------------------------- geometry


def _start_rel(cell: Cell) -> np.ndarray:
    """(2,) relative position (eq. 5) at the cell's start: where the desired contour's (0, 0) is."""
    return np.array(relative(cell, np.array(cell.start_q_rad)))


def _along_contour(contour: Contour, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc length s (m), signed normal error d (m, + left of travel) and unit normal of pts (N, 2).

    The foot is found coarse to fine: the nearest of 400 points along the
    contour, then the nearest of 121 points within 1.5 coarse spacings of it
    (s good to ~L/30000; the normal there is good to far better than the
    errors it shows). |d| is the exact distance of `Contour.distance`. NaN
    points give NaN.
    """
    n = len(pts)
    s_out, d_out, n_out = np.full(n, np.nan), np.full(n, np.nan), np.full((n, 2), np.nan)
    idx = np.flatnonzero(np.all(np.isfinite(pts), axis=1))
    if idx.size == 0:
        return s_out, d_out, n_out
    p = pts[idx]
    length = contour.length
    coarse = np.linspace(0.0, length, 400)
    cps = contour.points(coarse)
    step = coarse[1] - coarse[0]
    offsets = np.linspace(-1.5 * step, 1.5 * step, 121)
    s = np.empty(len(p))
    for lo in range(0, len(p), 2048):  # chunks keep the (chunk, 400) and (chunk, 121) arrays small
        c = p[lo : lo + 2048]
        k = np.argmin(np.sum((c[:, None, :] - cps[None, :, :]) ** 2, axis=2), axis=1)
        fine = np.clip(coarse[k][:, None] + offsets[None, :], 0.0, length)
        fps = contour.points(fine.ravel()).reshape(len(c), -1, 2)
        kk = np.argmin(np.sum((fps - c[:, None, :]) ** 2, axis=2), axis=1)
        s[lo : lo + 2048] = fine[np.arange(len(c)), kk]
    h = 1e-6 * length
    tang = contour.points(np.minimum(s + h, length)) - contour.points(np.maximum(s - h, 0.0))
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    normals = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    side = np.sum((p - contour.points(s)) * normals, axis=1)
    s_out[idx] = s
    d_out[idx] = np.where(side < 0, -1.0, 1.0) * contour.distance(p)
    n_out[idx] = normals
    return s_out, d_out, n_out


def _nice_magnification(extent_m: float, max_err_m: float) -> float:
    """1, 2 or 5 x 10^k so that the largest error shows as about 6% of the contour's extent."""
    if not (max_err_m > 0 and math.isfinite(max_err_m)):
        return 1.0
    raw = 0.06 * extent_m / max_err_m
    if raw <= 1:
        return 1.0
    e = math.floor(math.log10(raw))
    for m in (5, 2, 1):
        if m * 10**e <= raw:
            return float(m * 10**e)
    return float(10**e)


# --------------------------------------------------------------------------- figures


def _new_figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, pil_kwargs={"compress_level": 3})  # faster than zlib 6; ~15% larger
    return buf.getvalue()


def _joint_figure(title: str, ts: np.ndarray, qs: np.ndarray, cell: Cell, at_rest: bool, holds_still: str = "",
                  note: str = "", statuses: np.ndarray | None = None) -> bytes:
    """The 3 x 2 grid of Figs. 5-7: rows position / velocity / acceleration, columns robot A / B.

    holds_still: "A" or "B" for a robot that does not move (the mono case), named in its column title.
    statuses (n, 2): a run's status of node A and B; cycles whose feedback was lost (-1) and cycles
    with another non-zero status are shaded in that robot's column.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    ts_s = cell.ts_s
    vs = velocities(qs, ts_s, at_rest)
    accs = accelerations(qs, ts_s, at_rest)
    if at_rest:  # one step before the first sample and after the last; centred on each sample
        t_v = (np.arange(len(vs)) - 0.5) * ts_s
        t_a = ts
    else:
        t_v = 0.5 * (ts[:-1] + ts[1:])
        t_a = ts[1:-1]
    q0 = np.array(cell.start_q_rad)
    limits = cell.accel_limits
    vlimits = cell.vel_limits
    one_limit = bool(np.all(np.isclose(limits, limits[0])))
    ls_colours = ("0.3", "0.3") if one_limit else JOINT_COLOURS

    fig = _new_figure(12.0, 9.5)
    fig.suptitle(title + (f"\n{note}" if note else ""), fontsize=12)
    axes = fig.subplots(3, 2, sharex=True)
    handles = [
        Line2D([], [], color=JOINT_COLOURS[0], lw=1.5, label=r"joint 1 ($\alpha$)"),
        Line2D([], [], color=JOINT_COLOURS[1], lw=1.5, label=r"joint 2 ($\beta$)"),
    ]
    if one_limit:
        handles.append(Line2D([], [], color="0.3", ls="--", lw=1.0,
                              label=f"acceleration limit ±{limits[0]:g} rad/s² (eq. 3)"))
    else:
        handles += [Line2D([], [], color=c, ls="--", lw=1.0, label=f"joint {k + 1} acceleration limit (eq. 3)")
                    for k, c in enumerate(JOINT_COLOURS)]
    if vlimits is not None:
        handles += [Line2D([], [], color=c, ls="-.", lw=1.0, label=f"joint {k + 1} velocity limit")
                    for k, c in enumerate(JOINT_COLOURS)]
    for col, robot in enumerate("AB"):
        js = [2 * col, 2 * col + 1]
        ax_q, ax_v, ax_a = axes[:, col]
        for c, j in zip(JOINT_COLOURS, js):
            ax_q.plot(ts, qs[:, j] - q0[j], color=c, lw=1.2)
            ax_v.plot(t_v, vs[:, j], color=c, lw=1.2)
            ax_a.plot(t_a, accs[:, j], color=c, lw=0.9)
        for c, j in zip(ls_colours, js):
            for sgn in (1, -1):
                ax_a.axhline(sgn * limits[j], color=c, ls="--", lw=1.0)
                if vlimits is not None and math.isfinite(vlimits[j]):
                    ax_v.axhline(sgn * vlimits[j], color=c, ls="-.", lw=1.0)
        if statuses is not None:
            for mask, colour, what in (
                (statuses[:, col] == -1, "tab:red", "feedback lost (status −1)"),
                ((statuses[:, col] != 0) & (statuses[:, col] != -1), "0.5", "other status ≠ 0"),
            ):
                if np.any(mask):
                    for ax in (ax_q, ax_v, ax_a):
                        ax.fill_between(ts, 0, 1, where=mask, step="mid", color=colour, alpha=0.45, lw=0,
                                        transform=ax.get_xaxis_transform())
                    handles.append(Patch(color=colour, alpha=0.45,
                                         label=f"node {robot}: {what}, {int(mask.sum())} cycles"))
        finite = accs[:, js][np.isfinite(accs[:, js])]
        amax = max(float(np.max(np.abs(finite))) if finite.size else 0.0, float(limits[js].max()))
        ax_a.set_ylim(-1.15 * amax, 1.15 * amax)
        head = f"robot {robot}" + (" (holds still)" if holds_still == robot else "")
        start = (f"start $\\alpha_{robot}$ = {q0[js[0]]:.3f} rad, $\\beta_{robot}$ = {q0[js[1]]:.3f} rad")
        lims = "" if one_limit else f"; limits ±{limits[js[0]]:g}, ±{limits[js[1]]:g} rad/s²"
        ax_q.set_title(f"{head}\n{start}{lims}", fontsize=10)
        ax_q.set_ylabel("position − start (rad)")
        ax_v.set_ylabel("velocity (rad/s)")
        ax_a.set_ylabel("acceleration (rad/s²)")
        ax_a.set_xlabel("time (s)")
        for ax in (ax_q, ax_v, ax_a):
            ax.grid(True, alpha=0.3)
    # A robot that holds still moves by rounding only (~1e-14 rad): do not blow that up to full scale.
    for row in axes[:2]:
        ref = max(abs(v) for ax in row for line in ax.get_lines() for v in _finite_extent(line.get_ydata()))
        for ax in row:
            ys = [v for line in ax.get_lines() for v in _finite_extent(line.get_ydata())]
            if ref > 0 and ys and max(ys) - min(ys) < 0.02 * ref:
                ax.set_ylim(-1.05 * ref, 1.05 * ref)
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4), fontsize=9, frameon=False)
    return _png(fig)


def _finite_extent(ys) -> tuple[float, ...]:
    ys = np.asarray(ys, dtype=float)
    ys = ys[np.isfinite(ys)]
    return (float(ys.min()), float(ys.max())) if ys.size else ()


def _joint_tex(name: str) -> str:
    joint, robot = name.split("_")
    return f"$\\{joint}_{robot}$"


def _contour_figure(main: _Case, compares: list[_Case]) -> bytes:
    """Fig. 8: the relative contours in mm, errors magnified along the normal; the error along the contour."""
    contour = main.contour
    cases = [(main, RUN_COLOUR, "-", f"run ({main.name})")]
    for i, c in enumerate(compares):
        cases.append((c, *_compare_style(i), f"{_compare_label(i, len(compares))} ({c.name})"))
    traces = []
    for case, colour, ls, label in cases:
        pts = case.run.rel - _start_rel(case.cell)
        s, d, normals = _along_contour(case.contour, pts)
        traces.append((colour, ls, label, pts, s, d, normals))
    max_err = max(float(np.nanmax(np.abs(t[5]))) for t in traces)
    desired = contour.points(np.linspace(0.0, contour.length, 2000))
    span = np.ptp(desired, axis=0)
    extent = float(max(span.max(), 1e-9))
    mag = _nice_magnification(extent, max_err)

    # The contour panel keeps the data's aspect (equal scale): size the figure to fit it.
    width_in = 11.0
    aspect = float(np.clip((1.12 * span[1] + 0.02 * extent) / (1.12 * span[0] + 0.02 * extent), 0.15, 0.8))
    top_in = 9.8 * aspect + 1.4  # the axes' width times the aspect (margins 6%), + titles and the legend below
    fig = _new_figure(width_in, top_in + 4.5)
    ax_c, ax_e = fig.subplots(2, 1, height_ratios=[top_in, 3.0])
    fig.suptitle("Relative contour (eq. 5): desired, achieved and compared, cf. the paper's Fig. 8", fontsize=12)
    ax_c.plot(desired[:, 0] * 1e3, desired[:, 1] * 1e3, color=DESIRED_COLOUR, lw=3.0, alpha=0.3,
              label="desired contour")
    for colour, ls, label, pts, s, d, normals in traces:
        ax_c.plot(pts[:, 0] * 1e3, pts[:, 1] * 1e3, color=colour, ls=ls, lw=1.0, label=f"{label}, achieved")
    if mag > 1:
        for colour, ls, label, pts, s, d, normals in traces:
            shown = pts + (mag - 1.0) * d[:, None] * normals
            ax_c.plot(shown[:, 0] * 1e3, shown[:, 1] * 1e3, color=colour, ls=ls, lw=1.4,
                      label=f"{label}, normal error ×{mag:g}")
    for s0, mk, name in ((0.0, "o", "start"), (contour.length, "s", "end")):
        p = contour.points(s0)[0] * 1e3
        ax_c.plot(*p, marker=mk, color=DESIRED_COLOUR, ls="none", ms=6, label=name)
    ax_c.set_aspect("equal", adjustable="box")
    ax_c.margins(0.06)
    ax_c.set_xlabel("$X_{in}$ − start (mm)")
    ax_c.set_ylabel("$Y_{in}$ − start (mm)")
    ax_c.set_title(
        f"equal scale: achieved and desired coincide (errors ≤ {max_err * 1e6:.3g} µm)"
        + (f";\nthe normal error drawn ×{mag:g} shows where the contour is left, and to which side" if mag > 1 else ""),
        fontsize=10,
    )
    ax_c.grid(True, alpha=0.3)
    ax_c.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncols=3, fontsize=9, frameon=False)

    for colour, ls, label, pts, s, d, normals in traces:
        ax_e.plot(s * 1e3, d * 1e6, color=colour, ls=ls, lw=1.3,
                  label=f"{label}: max |error| {np.nanmax(np.abs(d)) * 1e6:.3g} µm")
    ax_e.axhline(0.0, color=DESIRED_COLOUR, lw=0.8, alpha=0.5)
    ax_e.set_xlabel("arc length along the desired contour (mm)")
    ax_e.set_ylabel("normal error (µm)\n+ = left of travel")
    ax_e.set_title("signed normal contour error along the contour", fontsize=10)
    ax_e.grid(True, alpha=0.3)
    ax_e.legend(loc="best", fontsize=9)
    return _png(fig)


def _error_figure(main: _Case, compares: list[_Case]) -> bytes:
    """Normal contour error (µm) over time of the commanded stream, the run and the compare runs."""
    fig = _new_figure(11.0, 5.5)
    ax = fig.subplots()
    fig.suptitle("Normal contour error over time", fontsize=12)
    series = [
        (main.plan.ts, contour_errors(main.cell, main.contour, main.plan.desired), PLAN_COLOUR, "-",
         f"commanded ({main.name} plan)"),
        (main.run.ts, contour_errors(main.cell, main.contour, main.run.qs), RUN_COLOUR, "-", f"run ({main.name})"),
    ]
    for i, c in enumerate(compares):
        series.append((c.run.ts, contour_errors(c.cell, c.contour, c.run.qs), *_compare_style(i),
                       f"{_compare_label(i, len(compares))} ({c.name})"))
    for ts, errs, colour, ls, label in series:
        e_max = float(np.nanmax(errs)) * 1e6 if np.any(np.isfinite(errs)) else float("nan")
        ax.plot(ts, errs * 1e6, color=colour, ls=ls, lw=1.3, label=f"{label}: max {e_max:.3g} µm")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("normal contour error (µm)")
    top = ax.get_ylim()[1]
    ax.set_ylim(-0.02 * top, top)  # a commanded error of ~0 stays visible above the axis
    ax.grid(True, alpha=0.3)
    fig.legend(loc="outside lower center", ncols=min(len(series), 3), fontsize=9, frameon=False)
    return _png(fig)


def _clearance_figure(main: _Case, compares: list[_Case]) -> bytes:
    """Clearance (mm) between the arms' link capsules over time: each plan (commanded) and run (achieved),
    the minimum of each marked and named, and the cell's minimum clearance."""
    fig = _new_figure(11.0, 5.5)
    ax = fig.subplots()
    fig.suptitle("Clearance between the two arms' link capsules (tool ends left out)", fontsize=12)
    cases = [(main, RUN_COLOUR, "-", main.name)]
    for i, c in enumerate(compares):
        cases.append((c, _compare_style(i)[0], "-", f"{_compare_label(i, len(compares))}: {c.name}"))
    required = set()
    for case, colour, _, label in cases:
        required.add(case.cell.min_clearance_m)
        for qs, ls, what in ((case.plan.desired, "-", "commanded"), (case.run.qs, ":", "achieved")):
            ts = np.arange(len(qs)) * case.cell.ts_s
            c = collision.min_clearance(case.cell, qs)
            ax.plot(ts, c.series_m * 1e3, color=colour, ls=ls, lw=1.3 if ls == "-" else 1.6,
                    label=f"{label}, {what}: min {c.min_m * 1e3:.3g} mm at {c.t_s:.2f} s (A{c.link_a}-B{c.link_b})")
            if what == "commanded":
                ax.plot([c.t_s], [c.min_m * 1e3], marker="o", color=colour, ms=6, ls="none")
                ax.annotate(f"{c.min_m * 1e3:.3g} mm", (c.t_s, c.min_m * 1e3), textcoords="offset points",
                            xytext=(6, -12), fontsize=8, color=colour)
    for r in sorted(required):
        ax.axhline(r * 1e3, color="0.2", ls="--", lw=1.0, label=f"minimum clearance {r * 1e3:g} mm (cell)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("clearance (mm)")
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    ax.grid(True, alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    return _png(fig)


# --------------------------------------------------------------------------- summary


def _run_info(run: RunFile, plan: PlanFile) -> dict[str, Any]:
    st = run.statuses
    info: dict[str, Any] = {
        "path": str(run.path),
        "source": run.meta.get("source"),
        "complete": run.meta.get("complete"),
        "cycles": run.meta.get("cycles", len(run.ts)),
        "rows": int(len(run.ts)),
        "plan_samples": int(len(plan.ts)),
        "nonzero_status_cycles": {"A": int(np.sum(st[:, 0] != 0)), "B": int(np.sum(st[:, 1] != 0))},
        "lost_cycles": {"A": int(np.sum(st[:, 0] == -1)), "B": int(np.sum(st[:, 1] == -1))},
        "cycles_without_joints": int(np.sum(~np.all(np.isfinite(run.qs), axis=1))),
    }
    if "bus" in run.meta:
        info["bus"] = run.meta["bus"]
    return info


def _plan_info(plan: PlanFile) -> dict[str, Any]:
    return {
        "path": str(plan.path),
        "mono": plan.meta.get("mono"),
        "method": plan.meta.get("method"),
        "contour": plan.meta.get("contour"),
        "samples": int(len(plan.ts)),
        "ts_s": plan.ts_s,
        "planner": plan.meta.get("planner"),
        "compensation": plan.meta.get("compensation", {"method": "none"}),
    }


def _extras(cell: Cell, qs: np.ndarray, at_rest: bool) -> dict[str, Any]:
    """What motion_metrics does not hold: the clearance, and for a commanded stream the peak jerk."""
    c = collision.min_clearance(cell, qs)
    out: dict[str, Any] = {"clearance": {k: v for k, v in c.to_dict().items()}}
    if at_rest:
        out["peak_jerk_rad_s3"] = dict(zip(JOINTS, map(float, peak_jerks(qs, cell.ts_s))))
    return out


def _summary(main: _Case, compares: list[_Case], files: list[str]) -> dict[str, Any]:
    def case(c: _Case) -> dict[str, Any]:
        return {
            "run": {**_run_info(c.run, c.plan), "metrics": c.run_metrics, **_extras(c.cell, c.run.qs, False)},
            "plan": {**_plan_info(c.plan), "metrics": c.plan_metrics, **_extras(c.cell, c.plan.desired, True)},
        }

    out: dict[str, Any] = {
        "format": "cocontour-report/1",
        **case(main),
        "compare": case(compares[0]) if compares else None,  # the first, as before several were allowed
        "compares": [case(c) for c in compares],
    }
    notes = []
    for i, c in enumerate(compares):
        if c.plan.meta.get("contour") != main.plan.meta.get("contour"):
            notes.append(f"the {_compare_label(i, len(compares))}'s plan follows a different contour than the run's plan")
    named = [("run", main)] + [(_compare_label(i, len(compares)), c) for i, c in enumerate(compares)]
    for name, c in named:
        gaps = int(np.sum(~np.all(np.isfinite(c.run.qs), axis=1)))
        if gaps:
            notes.append(
                f"the {name} has {gaps} cycles without feedback; its peaks and H leave out every "
                f"difference that touches one of them (fig. 6 shows the gaps as they are)"
            )
    if notes:
        out["notes"] = notes
    out["files"] = files
    return out


def _finite_or_none(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    return x


def _fmt(x: Any, scale: float = 1.0, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return f"{x * scale:.{digits}g}" if math.isfinite(x) else "—"
    return str(x)


def _markdown(summary: dict[str, Any]) -> str:
    cols = [("plan (commanded)", summary["plan"]), ("run (achieved)", summary["run"])]
    n = len(summary["compares"])
    for i, comp in enumerate(summary["compares"]):
        tag = "compare" if n == 1 else f"compare {i + 1}"
        cols += [(f"{tag} plan (commanded)", comp["plan"]), (f"{tag} run (achieved)", comp["run"])]
    plans = [summary["plan"]] + [c["plan"] for c in summary["compares"]]
    rows: list[tuple[str, list[str]]] = []

    def metric(label: str, get, scale: float = 1.0) -> None:
        rows.append((label, [_fmt(get(c["metrics"]), scale) for _, c in cols]))

    def method(p: dict[str, Any]) -> str:
        return f"{p['method']}, mono" if p["mono"] else str(p["method"])

    rows.append(("method", [method(p) for p in plans for _ in (0, 1)]))

    metric("samples", lambda m: m["samples"])
    metric("duration (s)", lambda m: m["duration_s"])
    for j in JOINTS:
        metric(f"peak \\|vel\\| {j} (rad/s)", lambda m, j=j: m["peak_vel_rad_s"][j])
    for j in JOINTS:
        metric(f"peak \\|acc\\| {j} (rad/s²)", lambda m, j=j: m["peak_acc_rad_s2"][j])
    metric("peak \\|acc\\| / limit (eq. 3)", lambda m: m["peak_acc_over_limit"])
    metric("H max, eq. 9 (rad/s)", lambda m: m["H_max_rad_s"])
    metric("H mean, eq. 9 (rad/s)", lambda m: m["H_mean_rad_s"])
    metric("contour error max (µm)", lambda m: m["contour_error_max_m"], 1e6)
    metric("contour error RMS (µm)", lambda m: m["contour_error_rms_m"], 1e6)
    rows.append(("peak \\|jerk\\|, largest joint (rad/s³)",
                 [_fmt(max(c["peak_jerk_rad_s3"].values())) if "peak_jerk_rad_s3" in c else "—" for _, c in cols]))
    rows.append(("min clearance (mm)", [_fmt(c["clearance"]["min_m"], 1e3) for _, c in cols]))
    rows.append(("min clearance at t (s)", [_fmt(c["clearance"]["t_s"], 1.0, 4) for _, c in cols]))
    for label, key in (("planner nodes expanded", "nodes_expanded"), ("planner fold-backs", "fold_backs"),
                       ("planner wall time (s)", "wall_s")):
        rows.append((label, [_fmt((c.get("planner") or {}).get(key)) if "planner" in c else "—" for _, c in cols]))

    lines = ["# cocontour report", ""]
    lines.append(f"Run `{summary['run']['path']}` following plan `{summary['plan']['path']}` "
                 f"({'mono' if summary['plan']['mono'] else 'cooperative'}, method {summary['plan']['method']}, "
                 f"contour {_contour_text(summary['plan']['contour'])}).")
    for c in summary["compares"]:
        lines.append(f"Compared with run `{c['run']['path']}` following plan `{c['plan']['path']}` "
                     f"({'mono' if c['plan']['mono'] else 'cooperative'}, method {c['plan']['method']}).")
    for note in summary.get("notes", []):
        lines.append(f"\n**Note:** {note}.")
    lines += ["", "## Metrics", "",
              "Commanded: the plan's stream, at rest before and after it. Achieved: the run's own samples "
              "(cycles without feedback left out). Velocities and accelerations are differences at Ts.", ""]
    lines.append("| quantity | " + " | ".join(name for name, _ in cols) + " |")
    lines.append("|---|" + "---:|" * len(cols))
    for label, vals in rows:
        lines.append(f"| {label} | " + " | ".join(vals) + " |")
    sections = [("Run", summary["run"])]
    for i, c in enumerate(summary["compares"]):
        sections.append(("Compare run" if n == 1 else f"Compare run {i + 1}", c["run"]))
    for title, info in sections:
        lines += ["", f"## {title}", ""]
        lines.append(f"- file: `{info['path']}`")
        lines.append(f"- source: {_fmt(info['source'])}")
        lines.append(f"- complete: {_fmt(info['complete'])}")
        lines.append(
            f"- cycles: {_fmt(info['cycles'])} ({info['rows']} rows; the plan has {info['plan_samples']} samples)"
        )
        nz, lost = info["nonzero_status_cycles"], info["lost_cycles"]
        lines.append(f"- cycles with a non-zero status (lost ones included): node A {nz['A']}, node B {nz['B']}")
        lines.append(f"- lost cycles (status −1, no feedback): node A {lost['A']}, node B {lost['B']}")
        lines.append(f"- cycles without both nodes' joints (left out of the metrics): {info['cycles_without_joints']}")
        if "bus" in info:
            bus = info["bus"]
            if isinstance(bus, dict):
                lines.append("- bus:")
                for k, v in bus.items():
                    lines.append(f"  - {k}: {json.dumps(v, ensure_ascii=False)}")
            else:
                lines.append(f"- bus: {json.dumps(bus, ensure_ascii=False)}")
    lines += ["", "## Files", ""] + [f"- `{f}`: {_file_note(f)}" for f in summary["files"]] + [""]
    return "\n".join(lines)


def _file_note(name: str) -> str:
    if name in FILE_NOTES:
        return FILE_NOTES[name]
    return FILE_NOTES[FIG7].replace("the compare run's", f"compare run {name[len('fig7_compare'):].split('_')[0]}'s")


def _contour_text(spec: Any) -> str:
    if not isinstance(spec, dict):
        return "?"
    extra = ", ".join(f"{k} {v:g}" for k, v in spec.items() if k != "kind" and isinstance(v, (int, float)))
    return f"{spec.get('kind')}" + (f" ({extra})" if extra else "")


# --------------------------------------------------------------------------- writing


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
    main = _load(Path(run_path), None if plan_path is None else Path(plan_path),
                 "pass the PLAN.csv the run followed with --plan")
    if compare_path is None:
        compare_paths: list = []
    elif isinstance(compare_path, (list, tuple)):
        compare_paths = list(compare_path)
    else:
        compare_paths = [compare_path]
    compares = []
    for cp in compare_paths:
        cmeta = meta_path(cp)
        compares.append(_load(Path(cp), None,
                              f"the compare run's plan is found only through the key 'plan' in {cmeta}: make it "
                              f"name the PLAN.csv that run followed"))

    figs: dict[str, bytes] = {}
    figs[FIG5] = _joint_figure(
        f"Commanded joint motion of the plan ({main.mode}, method {main.plan.meta.get('method', '?')}), "
        "cf. the paper's Fig. 5",
        main.plan.ts, main.plan.desired, main.cell, at_rest=True, holds_still=main.holds_still, note=str(main.plan.path),
    )
    lost = int(np.sum(~np.all(np.isfinite(main.run.qs), axis=1)))
    figs[FIG6] = _joint_figure(
        f"Achieved joint motion of the run ({main.mode} plan, source {main.run.meta.get('source', '?')}), "
        f"cf. the paper's Fig. 6",
        main.run.ts, main.run.qs, main.cell, at_rest=False, holds_still=main.holds_still,
        note=str(main.run.path) + (f"; {lost} cycles without feedback show as gaps" if lost else ""),
        statuses=main.run.statuses,
    )
    for i, compare in enumerate(compares):
        figs[_fig7_name(i)] = _joint_figure(
            f"Commanded joint motion of the {_compare_label(i, len(compares))}'s plan ({compare.mode}, method "
            f"{compare.plan.meta.get('method', '?')}), cf. the paper's Fig. 7",
            compare.plan.ts, compare.plan.desired, compare.cell, at_rest=True, holds_still=compare.holds_still,
            note=str(compare.plan.path),
        )
    figs[FIG8] = _contour_figure(main, compares)
    figs[ERR] = _error_figure(main, compares)
    figs[CLEARANCE] = _clearance_figure(main, compares)
    names = list(figs) + [SUMMARY_MD, SUMMARY_JSON]
    summary = _finite_or_none(_summary(main, compares, names))
    contents = dict(figs)
    contents[SUMMARY_MD] = _markdown(summary).encode()
    contents[SUMMARY_JSON] = (json.dumps(summary, indent=2, allow_nan=False, ensure_ascii=False) + "\n").encode()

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
