"""The summary of a report: its numbers as a dict (summary.json) and as markdown (summary.md).

    build_summary(main, compares, files) -> dict    metrics side by side, planner statistics, run status
    markdown(summary) -> str

Also the names of the report's files and what each holds (listed in the
summary). Numbers that are not finite become null (`finite_or_none`), so the
JSON stays strict. A run's accelerations are over its stride m
(`cases.AccelStride`): each run's "acceleration" holds m, where it came from,
the quantum of its joints and the quantisation bound 4 q / (m Ts)^2, and
summary.md gives m and the bound beside the peak |acc| / limit row.
"""

from __future__ import annotations

import json
import math
from typing import Any, Callable

from ..core.metrics import JOINTS
from .cases import AccelStride, Case, PlanHead, compare_label
from .motion import Motion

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
    FIG6: "achieved joint positions, velocities and accelerations (over the run's stride) of the run (cf. Fig. 6)",
    FIG7: "commanded joint motion of the compare run's plan (cf. Fig. 7)",
    FIG8: "desired and achieved relative contours, the normal error magnified and along the contour (cf. Fig. 8)",
    ERR: "normal contour error over time",
    CLEARANCE: "clearance between the two arms' link capsules over time, the minimum marked",
    SUMMARY_MD: "this summary",
    SUMMARY_JSON: "the same numbers, machine-readable",
}


def fig7_name(i: int) -> str:
    """fig7 of the i-th compare run (0-based)."""
    return FIG7 if i == 0 else f"fig7_compare{i + 1}_joints.png"


def _run_info(c: Case) -> dict[str, Any]:
    run, st = c.run, c.status
    info: dict[str, Any] = {
        "path": str(run.path),
        "source": run.meta.get("source"),
        "complete": run.meta.get("complete"),
        "cycles": run.meta.get("cycles", run.rows),
        "rows": int(run.rows),
        "plan_samples": int(c.plan.rows),
        "nonzero_status_cycles": {"A": st.nonzero[0], "B": st.nonzero[1]},
        "lost_cycles": {"A": st.lost[0], "B": st.lost[1]},
        "cycles_without_joints": st.without_joints,
    }
    if "bus" in run.meta:
        info["bus"] = run.meta["bus"]
    return info


def _plan_info(plan: PlanHead) -> dict[str, Any]:
    return {
        "path": str(plan.path),
        "mono": plan.meta.get("mono"),
        "method": plan.meta.get("method"),
        "contour": plan.meta.get("contour"),
        "samples": int(plan.rows),
        "ts_s": plan.ts_s,
        "planner": plan.meta.get("planner"),
        "compensation": plan.meta.get("compensation", {"method": "none"}),
    }


def _accel_info(a: AccelStride) -> dict[str, Any]:
    return {
        "stride": a.stride,
        "stride_from": a.origin,
        "quantum_rad": a.quantum_rad,
        "quantisation_bound_rad_s2": a.bound_rad_s2,
        "label": a.label(),
    }


def _extras(motion: Motion) -> dict[str, Any]:
    """What motion_metrics does not hold: the clearance, and for a commanded stream the peak jerk."""
    out: dict[str, Any] = {"clearance": dict(motion.clearance.to_dict())}
    if motion.peak_jerk is not None:
        out["peak_jerk_rad_s3"] = dict(zip(JOINTS, map(float, motion.peak_jerk)))
    return out


def build_summary(main: Case, compares: list[Case], files: list[str]) -> dict[str, Any]:
    def case(c: Case) -> dict[str, Any]:
        return {
            "run": {**_run_info(c), "metrics": c.run_metrics, "acceleration": _accel_info(c.accel),
                    **_extras(c.run_motion)},
            "plan": {**_plan_info(c.plan), "metrics": c.plan_metrics, **_extras(c.plan_motion)},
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
            notes.append(f"the {compare_label(i, len(compares))}'s plan follows a different contour than the run's "
                         "plan")
    named = [("run", main)] + [(compare_label(i, len(compares)), c) for i, c in enumerate(compares)]
    for name, c in named:
        gaps = c.status.without_joints
        if gaps:
            notes.append(
                f"the {name} has {gaps} cycles without feedback; its peaks and H leave out every "
                f"difference that touches one of them (fig. 6 shows the gaps as they are)"
            )
    for name, c in named:
        for what, m in ((f"the {name}'s plan", c.plan_motion), (f"the {name}", c.run_motion)):
            if m.decimated:
                d = m.q.drawn()
                fig8 = "" if m.along_s is None else \
                    f" (fig. 8: the smallest and largest normal error in each of {m.along_s.bins:,} stretches of contour)"
                notes.append(f"{what} has {m.rows:,} samples: its figures draw each series as {d.bins:,} bins of "
                             f"{d.w:,} samples, each bin's smallest and largest value{fig8}; peaks are kept, and "
                             "every number here is of every sample")
    if notes:
        out["notes"] = notes
    out["files"] = files
    return out


def finite_or_none(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_none(v) for v in x]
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


def markdown(summary: dict[str, Any]) -> str:
    cols = [("plan (commanded)", summary["plan"]), ("run (achieved)", summary["run"])]
    n = len(summary["compares"])
    for i, comp in enumerate(summary["compares"]):
        tag = "compare" if n == 1 else f"compare {i + 1}"
        cols += [(f"{tag} plan (commanded)", comp["plan"]), (f"{tag} run (achieved)", comp["run"])]
    plans = [summary["plan"]] + [c["plan"] for c in summary["compares"]]
    rows: list[tuple[str, list[str]]] = []

    def metric(label: str, get: Callable[[dict[str, Any]], Any], scale: float = 1.0) -> None:
        rows.append((label, [_fmt(get(c["metrics"]), scale) for _, c in cols]))

    def joint_metric(label: str, key: str, joint: str) -> None:
        metric(label, lambda m: m[key][joint])

    def method(p: dict[str, Any]) -> str:
        return f"{p['method']}, mono" if p["mono"] else str(p["method"])

    rows.append(("method", [method(p) for p in plans for _ in (0, 1)]))

    metric("samples", lambda m: m["samples"])
    metric("duration (s)", lambda m: m["duration_s"])
    for j in JOINTS:
        joint_metric(f"peak \\|vel\\| {j} (rad/s)", "peak_vel_rad_s", j)
    for j in JOINTS:
        joint_metric(f"peak \\|acc\\| {j} (rad/s²)", "peak_acc_rad_s2", j)
    metric("peak \\|acc\\| / limit (eq. 3)", lambda m: m["peak_acc_over_limit"])
    metric("acceleration stride m (samples)", lambda m: m["accel_stride"])
    rows.append(("quantisation bound 4q/(m Ts)² (rad/s²)",
                 [_fmt((c.get("acceleration") or {}).get("quantisation_bound_rad_s2")) for _, c in cols]))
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
              "(cycles without feedback left out). Velocities are first differences at Ts. Accelerations are "
              "second differences: at Ts for a plan, over the run's stride m for a run, "
              "(q[k+m] − 2 q[k] + q[k−m]) / (m Ts)²; for joints quantised to q (upload feedback) quantisation "
              "moves each by at most 4q/(m Ts)², the bound given under the peak \\|acc\\| / limit.", ""]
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
        acc = info["acceleration"]
        lines.append(f"- {acc['label']}; stride from {acc['stride_from']}"
                     + ("" if acc["quantum_rad"] is None else f"; joints quantised to {acc['quantum_rad']:g} rad"))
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


