"""The figures of a report (the paper's Figs. 5-8, the contour error and the clearance), as PNG bytes.

    joint_figure(...)                  Figs. 5-7: joint positions, velocities, accelerations of A and B
    contour_figure(main, compares)     Fig. 8: the relative contours, the normal error magnified and along
    error_figure(main, compares)       the normal contour error over time
    clearance_figure(main, compares)   the clearance between the arms' link capsules over time

This is the only module that imports matplotlib, inside functions, with the
Agg canvas and no pyplot (no global backend state). Each figure is rendered
in memory; write.py writes the files. Velocities and accelerations are those
of `metrics`: differences at Ts, a run's accelerations over its stride
(`cases.AccelStride`, named over the acceleration panels). Cycles whose
feedback was lost (joints NaN, status -1) show as gaps, shaded.

Every series comes from the one pass of `cases.load_case` as a min/max
envelope (`series.Envelope`): a motion of up to 8,192 samples is drawn
sample for sample; a longer one as 4,096 to 8,192 bins of w samples, each
drawn as its smallest and largest value in time order, so peaks, spikes and
the envelope show as with every sample (a gap shows where a whole bin has
no feedback; the shading still marks every lost cycle's bin). Fig. 8 of such
a run, a path that passes the same stretch of contour many times, is drawn
by position instead (`series.ByPosition`): the achieved point of smallest
and of largest normal error in each of 2,048 stretches, two lines. A figure that
draws a decimated series says so under its title, and the numbers in
labels (peaks, maxima, minimum clearance) are of every sample.
"""

from __future__ import annotations

import io
import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ..core.cell import Cell
from .cases import AccelStride, Case, RunStatus, compare_label
from .motion import Motion

if TYPE_CHECKING:  # matplotlib itself is imported where a figure is made
    from matplotlib.artist import Artist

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


def _compare_style(i: int) -> tuple[str, Any]:
    return (COMPARE_COLOUR, "--") if i == 0 else (MORE_COMPARE_COLOURS[(i - 1) % 4], MORE_COMPARE_STYLES[(i - 1) % 4])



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




def joint_figure(title: str, motion: Motion, cell: Cell, at_rest: bool, holds_still: str = "",
                 note: str = "", status: RunStatus | None = None, accel: AccelStride | None = None) -> bytes:
    """The 3 x 2 grid of Figs. 5-7: rows position / velocity / acceleration, columns robot A / B.

    motion: the plan's or the run's `motion.Motion` (its envelopes: every sample of a short
    motion, each bin's min and max of a long one). holds_still: "A" or "B" for a robot that does
    not move (the mono case), named in its column title. status: a run's statuses; cycles whose
    feedback was lost (-1) and cycles with another non-zero status are shaded in that robot's column.
    accel: a run's acceleration stride (at_rest=False only), its label over each acceleration panel;
    None: second differences at Ts, unlabelled (a plan).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    ts_s = cell.ts_s
    stride = 1 if accel is None else accel.stride
    if at_rest and stride != 1:
        raise ValueError("a stride is for an achieved motion (at_rest=False) only")
    q0 = np.array(cell.start_q_rad)
    limits = cell.accel_limits
    vlimits = cell.vel_limits
    one_limit = bool(np.all(np.isclose(limits, limits[0])))
    ls_colours = ("0.3", "0.3") if one_limit else JOINT_COLOURS

    fig = _new_figure(12.0, 9.5)
    fig.suptitle(title + (f"\n{note}" if note else ""), fontsize=12)
    axes = fig.subplots(3, 2, sharex=True)
    handles: list[Artist] = [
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
            k, y, _ = motion.q.points(j)
            ax_q.plot(k * ts_s, y - q0[j], color=c, lw=1.2)
            k, y, _ = motion.v.points(j)
            ax_v.plot((k + motion.v_off) * ts_s, y, color=c, lw=1.2)
            k, y, _ = motion.a.points(j)
            ax_a.plot((k + motion.a_off) * ts_s, y, color=c, lw=0.9)
        for c, j in zip(ls_colours, js):
            for sgn in (1, -1):
                ax_a.axhline(sgn * limits[j], color=c, ls="--", lw=1.0)
                if vlimits is not None and math.isfinite(vlimits[j]):
                    ax_v.axhline(sgn * vlimits[j], color=c, ls="-.", lw=1.0)
        if status is not None:
            lost = status.lost[col]
            for flag, count, colour, what in (
                (2 * col, lost, "tab:red", "feedback lost (status −1)"),
                (2 * col + 1, status.nonzero[col] - lost, "0.5", "other status ≠ 0"),
            ):
                if count:
                    centre, hit = status.flags.maxima(flag)
                    mask = hit > 0
                    for ax in (ax_q, ax_v, ax_a):
                        ax.fill_between(centre * ts_s, 0, 1, where=mask, step="mid", color=colour, alpha=0.45,
                                        lw=0, transform=ax.get_xaxis_transform())
                    handles.append(Patch(color=colour, alpha=0.45, label=f"node {robot}: {what}, {count} cycles"))
        amax = max(float(max(motion.peak_acc[j] for j in js)), float(limits[js].max()))
        ax_a.set_ylim(-1.15 * amax, 1.15 * amax)
        head = f"robot {robot}" + (" (holds still)" if holds_still == robot else "")
        start = (f"start $\\alpha_{robot}$ = {q0[js[0]]:.3f} rad, $\\beta_{robot}$ = {q0[js[1]]:.3f} rad")
        lims = "" if one_limit else f"; limits ±{limits[js[0]]:g}, ±{limits[js[1]]:g} rad/s²"
        ax_q.set_title(f"{head}\n{start}{lims}", fontsize=10)
        ax_q.set_ylabel("position − start (rad)")
        ax_v.set_ylabel("velocity (rad/s)")
        ax_a.set_ylabel("acceleration (rad/s²)")
        if accel is not None:
            ax_a.set_title(accel.label("\n"), fontsize=9)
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


class _Trace(NamedTuple):
    """One run in Fig. 8: its style, its relative contour (n, 2), and along the desired contour its
    arc length s, signed normal error d and unit normal at each sample drawn (`motion.along_contour`:
    every sample of a short run, each bin's smallest and largest d of a long one)."""

    colour: str
    ls: Any
    label: str
    pts: np.ndarray
    s: np.ndarray
    d: np.ndarray
    normals: np.ndarray
    d_max: float  # the largest |d| of every sample (m), drawn or not


def contour_figure(main: Case, compares: list[Case]) -> bytes:
    """Fig. 8: the relative contours in mm, errors magnified along the normal; the error along the contour."""
    contour = main.contour
    cases = [(main, RUN_COLOUR, "-", f"run ({main.name})")]
    for i, c in enumerate(compares):
        cases.append((c, *_compare_style(i), f"{compare_label(i, len(compares))} ({c.name})"))
    traces = []
    for case, colour, ls, label in cases:
        along, by_s = case.run_motion.along, case.run_motion.along_s
        assert along is not None and by_s is not None
        stretches = by_s.bins
        if not along.decimated:   # every sample, in time order
            _, d, pay = along.points(0)
            parts = [(d, pay)]
        else:                     # a long run: the smallest and the largest d at each stretch of contour
            parts = list(by_s.curves())
        for k, (d, pay) in enumerate(parts):
            traces.append(_Trace(colour, ls, label if k == 0 else "", pay[:, 0:2], pay[:, 2], d, pay[:, 3:5],
                                 case.run_motion.err_max_d))
    max_err = max(t.d_max for t in traces)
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
    long = [f"{label}: {c.run_motion.rows:,} samples" for c, _, _, label in cases if c.run_motion.decimated]
    fig.suptitle("Relative contour (eq. 5): desired, achieved and compared, cf. the paper's Fig. 8"
                 + (f"\n({', '.join(long)}; drawn per stretch of contour, {stretches:,} of them: "
                    "the points of smallest and largest error there)"
                    if long else ""), fontsize=12)
    ax_c.plot(desired[:, 0] * 1e3, desired[:, 1] * 1e3, color=DESIRED_COLOUR, lw=3.0, alpha=0.3,
              label="desired contour")
    for t in traces:
        ax_c.plot(t.pts[:, 0] * 1e3, t.pts[:, 1] * 1e3, color=t.colour, ls=t.ls, lw=1.0,
                  label=f"{t.label}, achieved" if t.label else None)
    if mag > 1:
        for t in traces:
            shown = t.pts + (mag - 1.0) * t.d[:, None] * t.normals
            ax_c.plot(shown[:, 0] * 1e3, shown[:, 1] * 1e3, color=t.colour, ls=t.ls, lw=1.4,
                      label=f"{t.label}, normal error ×{mag:g}" if t.label else None)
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

    for t in traces:
        ax_e.plot(t.s * 1e3, t.d * 1e6, color=t.colour, ls=t.ls, lw=1.3,
                  label=f"{t.label}: max |error| {t.d_max * 1e6:.3g} µm" if t.label else None)
    ax_e.axhline(0.0, color=DESIRED_COLOUR, lw=0.8, alpha=0.5)
    ax_e.set_xlabel("arc length along the desired contour (mm)")
    ax_e.set_ylabel("normal error (µm)\n+ = left of travel")
    ax_e.set_title("signed normal contour error along the contour", fontsize=10)
    ax_e.grid(True, alpha=0.3)
    ax_e.legend(loc="best", fontsize=9)
    return _png(fig)


def error_figure(main: Case, compares: list[Case]) -> bytes:
    """Normal contour error (µm) over time of the commanded stream, the run and the compare runs."""
    fig = _new_figure(11.0, 5.5)
    ax = fig.subplots()
    series = [(main.plan_motion, PLAN_COLOUR, "-", f"commanded ({main.name} plan)"),
              (main.run_motion, RUN_COLOUR, "-", f"run ({main.name})")]
    for i, c in enumerate(compares):
        series.append((c.run_motion, *_compare_style(i), f"{compare_label(i, len(compares))} ({c.name})"))
    fig.suptitle("Normal contour error over time" + _decimation_note([(x[3], x[0]) for x in series]), fontsize=12)
    for motion, colour, ls, label in series:
        k, errs, _ = motion.err.points(0)
        e_max = motion.metrics["contour_error_max_m"] * 1e6
        ax.plot(k * main.cell.ts_s, errs * 1e6, color=colour, ls=ls, lw=1.3, label=f"{label}: max {e_max:.3g} µm")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("normal contour error (µm)")
    top = ax.get_ylim()[1]
    ax.set_ylim(-0.02 * top, top)  # a commanded error of ~0 stays visible above the axis
    ax.grid(True, alpha=0.3)
    fig.legend(loc="outside lower center", ncols=min(len(series), 3), fontsize=9, frameon=False)
    return _png(fig)


def _decimation_note(motions: list[tuple[str, Motion]]) -> str:
    """A second title line when a series is drawn decimated: how (series.Envelope), else ''."""
    long = [(label, m) for label, m in motions if m.decimated]
    if not long:
        return ""
    w = max(m.q.drawn().w for _, m in long)
    n = max(m.rows for _, m in long)
    return (f"\n(long series, up to {n:,} samples, drawn as bins of up to {w:,}: each bin's smallest and "
            "largest value)")


def clearance_figure(main: Case, compares: list[Case]) -> bytes:
    """Clearance (mm) between the arms' link capsules over time: each plan (commanded) and run (achieved),
    the minimum of each marked and named, and the cell's minimum clearance."""
    fig = _new_figure(11.0, 5.5)
    ax = fig.subplots()
    cases = [(main, RUN_COLOUR, "-", main.name)]
    for i, c in enumerate(compares):
        cases.append((c, _compare_style(i)[0], "-", f"{compare_label(i, len(compares))}: {c.name}"))
    fig.suptitle("Clearance between the two arms' link capsules (tool ends left out)" + _decimation_note(
        [(f"{label} {what}", m) for c, _, _, label in cases
         for what, m in (("plan", c.plan_motion), ("run", c.run_motion))]), fontsize=12)
    required = set()
    for case, colour, _, label in cases:
        required.add(case.cell.min_clearance_m)
        for motion, ls, what in ((case.plan_motion, "-", "commanded"), (case.run_motion, ":", "achieved")):
            k, series_m, _ = motion.clr.points(0)
            clr = motion.clearance
            ax.plot(k * case.cell.ts_s, series_m * 1e3, color=colour, ls=ls, lw=1.3 if ls == "-" else 1.6,
                    label=f"{label}, {what}: min {clr.min_m * 1e3:.3g} mm at {clr.t_s:.2f} s "
                          f"(A{clr.link_a}-B{clr.link_b})")
            if what == "commanded":
                ax.plot([clr.t_s], [clr.min_m * 1e3], marker="o", color=colour, ms=6, ls="none")
                ax.annotate(f"{clr.min_m * 1e3:.3g} mm", (clr.t_s, clr.min_m * 1e3), textcoords="offset points",
                            xytext=(6, -12), fontsize=8, color=colour)
    for r in sorted(required):
        ax.axhline(r * 1e3, color="0.2", ls="--", lw=1.0, label=f"minimum clearance {r * 1e3:g} mm (cell)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("clearance (mm)")
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    ax.grid(True, alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    return _png(fig)


