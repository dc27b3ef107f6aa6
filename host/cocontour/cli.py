"""The `cocontour` command: one function per subcommand.

  cocontour plan      plan the paper's case (or your cell and contour) -> PLAN.csv
  cocontour simulate  run the reference servo model on a plan -> RUN.csv
  cocontour upload    stream a plan to the two firmware nodes over CAN -> RUN.csv
  cocontour report    figures and a summary of a run (and its plan)
  cocontour cell      print the default cell file

Errors print as `error: <what, where, what to do>` and exit 1. A run that
`simulate` or `upload` wrote but did not accept (core/acceptance.py) exits 3.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .core import contour as contours
from .files.cell_file import default_cell_text, load_cell
from .core.errors import CocontourError, InputError
from .core.metrics import motion_metrics
from .files.planio import meta_path, write_plan
from .plan.paper import DEFAULT_BUDGET
from .core.profile import DEFAULT_JERK_RAD_S3, KnotProfile, Trapezoid

# The paper's "2 [rad/s]" and "2.0 [rad/s^2]" on its 1 cm S-curve, read as
# angular rates along the arcs: v = 2 rad/s * 0.01 m, a = 2 rad/s^2 * 0.01 m.
DEFAULT_SPEED_M_S = 0.02
DEFAULT_ACCEL_M_S2 = 0.02
DEFAULT_RADIUS_M = 0.01
DEFAULT_LINE_M = 0.04


def _progress_printer(label: str):
    last = [0.0]

    def show(depth: int, total: int, expansions: int) -> None:
        now = time.monotonic()
        if now - last[0] >= 1.0 or depth == total:
            last[0] = now
            print(f"{label}: segment {depth}/{total}, {expansions} nodes expanded", file=sys.stderr)

    return show


def cmd_plan(args: argparse.Namespace) -> int:
    from .core import collision
    from .plan import speed
    from .core import profile as profiles
    from .core.metrics import JOINTS, peak_jerks
    from .plan.grids import GRIDS, plan_grids
    from .plan.paper import PlannerOptions, plan_paper

    from .files.outputs import check_distinct

    contour_file = args.contour if args.contour is not None and Path(args.contour).is_file() else None
    check_distinct([("--cell", args.cell), ("--contour", contour_file)],
                   [("-o", args.output), ("-o's metadata", meta_path(args.output))])
    cell = load_cell(args.cell)
    from .files.contour_file import ContourOptions, describe, load_contour

    contour = load_contour(args.contour, ContourOptions.from_args(args))
    print(describe(contour))
    if args.grid is not None and args.grid < 2:
        raise InputError(f"--grid must be at least 2, got {args.grid}")
    if args.budget < 1:
        raise InputError(f"--budget must be at least 1, got {args.budget}")
    stops = contour.stops
    if args.fastest:
        speed.reach(cell, contour, mono=args.mono)
        plan = _plan_fastest(args, cell, contour)
    elif args.method == "balanced":
        if args.mono:
            raise InputError("--mono is the paper's mono-robot baseline: use it with --method paper")
        if args.profile == "adaptive":
            raise InputError("--profile adaptive is the paper method's; --method balanced uses s-curve "
                             "(which slows down where the contour demands it) or trapezoid")
        limits = Trapezoid(contour.length, args.speed, args.accel)
        if args.profile == "trapezoid":  # a constant cruise speed: check it before the search
            speed.check(cell, contour, profiles.trapezoids(contour.length, stops, args.speed, args.accel))
        else:
            speed.reach(cell, contour)
        from .plan.balanced import BalancedOptions, plan_balanced  # only here: the other methods start without it

        bopts = BalancedOptions(jerk_rad_s3=args.jerk, profile=args.profile or "s-curve",
                                progress=lambda msg: print(f"plan: {msg}", file=sys.stderr))
        plan = plan_balanced(cell, contour, limits, bopts)
    else:
        if args.profile == "s-curve":
            raise InputError("--profile s-curve is for --method balanced; the paper's method uses trapezoid "
                             "(the default) or adaptive")
        profile: Trapezoid | KnotProfile
        if args.profile == "adaptive":
            profile = speed.adaptive_profile(cell, contour, args.speed, args.accel, mono=args.mono)
            print(f"plan: adaptive profile, {profile.duration_s:.3f} s (the trapezoid would take "
                  f"{profiles.trapezoids(contour.length, stops, args.speed, args.accel).duration_s:.3f} s)",
                  file=sys.stderr)
        else:
            profile = profiles.trapezoids(contour.length, stops, args.speed, args.accel)
        speed.check(cell, contour, profile, mono=args.mono)  # refuses at once what no search can plan
        opts = PlannerOptions(grid=args.grid or GRIDS[0], budget=args.budget, mono=args.mono,
                              progress=_progress_printer("plan"))
        if args.grid is None and not args.mono:   # the grids take turns (plan/grids.py)
            plan = plan_grids(cell, contour, profile, opts, progress=lambda msg: print(f"plan: {msg}", file=sys.stderr))
        else:
            plan = plan_paper(cell, contour, profile, opts)
    label = f"{'mono' if plan.mono else 'cooperative'} plan (method {plan.method})"
    clearance = collision.check(cell, plan.qs, f"the {label}")  # raises before anything is written
    metrics = motion_metrics(cell, contour, plan.qs)
    jerk = peak_jerks(plan.qs, cell.ts_s)
    bound = plan.stats.get("jerk_bound_rad_s3")
    meta = {
        "format": "cocontour-plan/1",
        "cell": cell.to_dict(),
        "cell_source": cell.source,
        "contour": contour.spec,
        "profile": plan.profile.to_dict() if isinstance(plan.profile, KnotProfile) else {
            "kind": "trapezoid" if isinstance(plan.profile, Trapezoid) else "s-curve",
            "speed_m_s": plan.profile.v_lim_m_s if args.fastest else args.speed,
            "accel_m_s2": plan.profile.a_lim_m_s2 if args.fastest else args.accel,
            "length_m": contour.length,
            "duration_s": plan.profile.duration_s,
            "triangular": plan.profile.triangular,
            **({} if isinstance(plan.profile, Trapezoid) else {"path_jerk_m_s3": plan.profile.j_lim_m_s3}),
        },
        "method": plan.method,
        "mono": plan.mono,
        "planner": {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in plan.stats.items()},
        "H_search_max_rad_s": float(plan.hs.max()),
        "H_search_mean_rad_s": float(plan.hs.mean()),
        "metrics": metrics,
        "jerk": {"peak_rad_s3": dict(zip(JOINTS, map(float, jerk))), "bound_rad_s3": bound},
        "clearance": clearance.to_dict(),
        "knots": {"t": plan.knot_ts.tolist(), "qs": plan.knot_qs.tolist(), "ks": plan.ks.tolist(), "H": plan.hs.tolist()},
    }
    us, desired = plan.qs, None
    if args.compensation:
        from .plan.compensate import compensate_plan

        comp = compensate_plan(cell, plan.qs)
        us, desired = comp.us, comp.qds  # metrics stay those of the planned joint motion, plan.qs
        meta["compensation"] = comp.info()
        # the joints move as desired: plan.qs one sample later, then held (the same clearance, 1 ms later)
        clearance = collision.check(cell, desired, f"the {label}")
        meta["clearance"] = clearance.to_dict()
    else:
        meta["compensation"] = {"method": "none"}
    write_plan(args.output, np.arange(len(us)) * cell.ts_s, us, meta, desired)
    _print_metrics(f"plan ({'mono' if plan.mono else 'cooperative'}, method {plan.method})", metrics, cell)
    if desired is not None:
        ci = meta["compensation"]
        print(f"  servo-lag compensation: exact inversion (sampling zero {ci['sampling_zero']:.4f}), "
              f"{ci['pad_start']} + {ci['pad_end']} held samples; setpoints lead the joints by up to "
              f"{ci['max_lead_rad'] * 1e3:.3g} mrad, step by up to {ci['max_step_rad'] * 1e3:.3g} mrad")
    else:
        print("  servo-lag compensation: off (--no-compensation): the setpoints are the joint motion")
    print("  peak |joint jerk| rad/s3:        " + "  ".join(f"{k} {v:.4g}" for k, v in zip(JOINTS, jerk))
          + (f"  (bound {bound:g})" if bound is not None else "  (no bound)"))
    print(f"  clearance between the arms: min {clearance.min_m * 1e3:.4g} mm at t = {clearance.t_s:.3f} s "
          f"({clearance.links}; minimum {clearance.required_m * 1e3:g} mm)")
    st = plan.stats
    if plan.method in ("time-optimal", "balanced"):
        lam = np.array(st["split_matrix"])
        if plan.method == "time-optimal":
            stretched = f", stretched {st['stretch']:.5f} x to hold the limits at Ts" if st["stretch"] > 1 else ""
            how = f"time-optimal profile on {st['grid_intervals']} intervals{stretched}"
        else:
            slowed = f" (slowed {st['slowdown']:.3g} x to hold the limits)" if st["slowdown"] > 1 else ""
            how = f"{st['profile']['kind']} profile {plan.profile.duration_s:.3f} s{slowed}"
        print(
            f"  planner: split P_A = P_A0 + L dC, P_B = P_B0 + (L - I) dC with L = [[{lam[0, 0]:.4f}, {lam[0, 1]:.4f}], "
            f"[{lam[1, 0]:.4f}, {lam[1, 1]:.4f}]], {how}, {st['split_evaluations']} split evaluations, {st['wall_s']:.3f} s"
        )
    else:
        print(
            f"  planner: {st['segments']} segments of T = {cell.segment_s * 1e3:g} ms, grid {st['grid']}x{st['grid']}, "
            f"{st['nodes_expanded']} nodes expanded, {st['fold_backs']} fold-backs, {st['wall_s']:.3f} s"
            + (f" (grids in turn: {st['expansions_all_grids']} expansions in all, "
               + ", ".join(f"{g}: {n}" for g, n in st["grids_tried"].items()) + ")"
               if len(st.get("grids_tried", ())) > 1 else "")
        )
    if args.fastest:
        print(f"  fastest traversal found: {plan.profile.duration_s:.4f} s ({st['fastest']})")
    print(f"  wrote {args.output} and {meta_path(args.output)}")
    return 0


# --fastest: what each method searches, and the options it leaves to the search
FASTEST_METHODS = {
    "paper": "the trapezoid's v_lim^c and a_lim^c searched for the paper's tree search (or its --mono baseline)",
    "balanced": "a split chosen for time on its time-optimal speed profile (TOPP-style forward/backward pass)",
}


def _plan_fastest(args: argparse.Namespace, cell, contour):
    """cocontour plan --fastest: the shortest traversal within every joint limit (FASTEST_METHODS)."""
    from .core import collision
    from .plan import speed
    from .plan.fastest import cooperative_planner, fastest, mono_planner
    from .plan.topp import FastestOptions, plan_fastest

    def say(msg: str) -> None:
        print(f"plan --fastest: {msg}", file=sys.stderr, flush=True)

    if args.profile is not None:
        raise InputError(f"--profile does not apply to --fastest: method {args.method} with --fastest uses "
                         + ("the paper's trapezoid" if args.method == "paper" else "its own time-optimal profile")
                         + "; leave --profile out")
    unused = [("--accel", args.accel != DEFAULT_ACCEL_M_S2), ("--budget", args.budget != DEFAULT_BUDGET),
              ("--jerk", args.jerk != DEFAULT_JERK_RAD_S3)]
    if args.method == "balanced":
        unused += [("--speed", args.speed != DEFAULT_SPEED_M_S), ("--grid", args.grid is not None)]
        if args.mono:
            raise InputError("--mono is the paper's mono-robot baseline: with --fastest use it with --method paper")
    given = [name for name, set_ in unused if set_]
    if given:
        raise InputError(f"{', '.join(given)}: not used by --fastest with --method {args.method} (the search "
                         f"chooses the speed profile{'; --speed only seeds it' if args.method == 'paper' else ''}); "
                         "leave " + ("it" if len(given) == 1 else "them") + " out")
    if args.method == "balanced":
        plan = plan_fastest(cell, contour, FastestOptions(progress=say))
        plan.stats["fastest"] = (f"time-optimal for the pair, stretch {plan.stats['stretch']:.5f}, "
                                 f"stream peak / limit {plan.stats['stream_peak_over_limit']:.6f}")
        return plan
    last = [0.0]

    def show(trial, best_s: float) -> None:
        now = time.monotonic()
        if now - last[0] >= 1.0:
            last[0] = now
            say(f"{len(trials)} plans; v {trial.v_m_s:.4g} m/s, a {trial.a_m_s2:.4g} m/s^2 "
                f"{'feasible' if trial.feasible else 'infeasible'}; best so far "
                + (f"{best_s:.4f} s" if np.isfinite(best_s) else "none"))

    trials: list = []
    grid = args.grid or 11                    # --fastest searches one grid: the paper's, unless given
    search = mono_planner() if args.mono else cooperative_planner(grid=grid)

    def planner(cell, contour, profile):  # a trapezoid the pair cannot follow costs no search
        speed.check(cell, contour, profile, mono=args.mono)
        plan = search(cell, contour, profile)
        collision.check(cell, plan.qs, "the plan")   # CollisionError: an infeasible probe, the search goes on
        return plan

    say(f"searching the trapezoid for the {'mono baseline' if args.mono else f'tree search (grid {grid})'}")
    def progress(trial, best) -> None:
        trials.append(trial)
        show(trial, best)

    result = fastest(cell, contour, planner, v0_m_s=args.speed, progress=progress)
    plan = result.plan
    plan.stats["fastest"] = (f"trapezoid search: v_lim^c {result.v_m_s:.4g} m/s, a_lim^c {result.a_m_s2:.4g} m/s^2, "
                             f"{result.plans} plans, {result.feasible_plans} feasible"
                             + (", out of plans" if result.out_of_plans else ""))
    return plan


def _print_metrics(title: str, m: dict, cell) -> None:
    print(f"{title}: {m['samples']} samples at Ts = {cell.ts_s * 1e3:g} ms, {m['duration_s']:.3f} s")
    print("  peak |joint velocity| rad/s:     " + "  ".join(f"{k} {v:.4f}" for k, v in m["peak_vel_rad_s"].items()))
    print("  peak |joint acceleration| rad/s2: " + "  ".join(f"{k} {v:.4f}" for k, v in m["peak_acc_rad_s2"].items()))
    print(f"  H (eq. 9) over segments: max {m['H_max_rad_s']:.4g} rad/s, mean {m['H_mean_rad_s']:.4g} rad/s")
    print(
        f"  contour error: max {m['contour_error_max_m'] * 1e6:.4g} um, rms {m['contour_error_rms_m'] * 1e6:.4g} um"
    )


def cmd_simulate(args: argparse.Namespace) -> int:
    """The reference servo model over the plan, streamed: PLAN.csv is read, simulated, written
    and measured one block at a time (planio.PlanBlocks), so memory does not grow with the plan."""
    from .core.acceptance import EXIT_NOT_ACCEPTED, ServoReference, contour_bound, motion_verdict, verdict_line
    from .files.outputs import check_distinct
    from .files.planio import PlanBlocks, RunWriter
    from .upload.record import AchievedMetrics

    plan = PlanBlocks(args.plan)
    cell = plan.cell
    if "contour" not in plan.meta:
        raise InputError(f"{meta_path(args.plan)}: no \"contour\" entry, which simulate needs for the contour "
                         "error; a plan written by `cocontour plan` has one (copy its \"contour\" entry)")
    contour_max = contour_bound(cell, args.max_contour_error)
    check_distinct([("the plan", args.plan), ("the plan's metadata", meta_path(args.plan))],
                   [("-o", args.output), ("-o's metadata", meta_path(args.output))])
    contour = contours.from_spec(plan.meta["contour"])
    servo = ServoReference(cell.kp_1_s, cell.kv_1_s, cell.ts_s)
    achieved = AchievedMetrics(cell, contour)          # motion_metrics(at_rest=False), in blocks
    writer = RunWriter(args.output, cell)
    try:
        for block in plan:                             # InputError (file, line) on a bad plan
            ys = servo.outputs(block.qs)
            n = len(ys)
            writer.write(block.ts, np.arange(block.k0, block.k0 + n), ys, np.zeros((n, 2), dtype=int))
            achieved.update(ys)
        metrics = achieved.result(min_complete=1)     # a plan has >= 1 row, all finite
        assert metrics is not None
        # the run is the reference model itself: no servo band; limits and contour error are judged
        verdict = motion_verdict(metrics, cell.accel_limits, contour_max, cell.ts_s)
        meta = {
            "format": "cocontour-run/1",
            "source": "simulate",
            "plan": str(args.plan),
            "complete": True,
            "accepted": verdict["accepted"],
            "cycles": writer.rows,
            "metrics": metrics,
            "acceptance": {"reasons": verdict["reasons"], **verdict["checks"]},
        }
        writer.commit(meta)
    finally:
        writer.abort()
    print(verdict_line("simulate", verdict))
    _print_metrics("simulated run (reference servo model, eq. 8)", metrics, cell)
    print(f"  wrote {args.output} and {meta_path(args.output)}")
    return 0 if verdict["accepted"] else EXIT_NOT_ACCEPTED


def cmd_report(args: argparse.Namespace) -> int:
    from .report.write import write_report

    written = write_report(args.run, plan_path=args.plan, compare_path=args.compare, out_dir=args.output)
    for p in written:
        print(f"  wrote {p}")
    return 0


def cmd_upload(args: argparse.Namespace) -> int:
    from .upload import run as upload

    return upload.run(args)


def cmd_cell(args: argparse.Namespace) -> int:
    sys.stdout.write(default_cell_text())
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cocontour", description=__doc__.split("\n")[0])
    ap.add_argument("--version", action="version", version=f"cocontour {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("plan", help="plan a cooperative (or mono) contour motion")
    p.add_argument("--cell", type=Path, help="cell TOML file (default: the paper's cell; see `cocontour cell`)")
    from .files.contour_file import CORNER_MODES, DEFAULT_CORNER_ANGLE_DEG, DEFAULT_FIT_TOL_M, UNITS

    p.add_argument("--contour", default="s-curve",
                   help="s-curve, circle, line, or a contour file: .csv (header x,y; metres unless --units), "
                        ".dxf (LINE, ARC, CIRCLE, LWPOLYLINE, SPLINE, ELLIPSE) or .svg (paths and shapes)")
    p.add_argument("--radius", type=float, default=DEFAULT_RADIUS_M, help="arc radius of s-curve and circle, m (default 0.01)")
    p.add_argument("--length", type=float, default=DEFAULT_LINE_M, help="length of the line contour, m (default 0.04)")
    p.add_argument(
        "--corner-tolerance", type=float, default=contours.DEFAULT_CORNER_TOL_M,
        help="contour files: how far (m) a rounded corner or blended kink may pass from its vertex (default 1e-4)",
    )
    p.add_argument(
        "--corner-angle", type=float, default=DEFAULT_CORNER_ANGLE_DEG,
        help=f"contour files: a join turning by more than this many degrees is a corner (default {DEFAULT_CORNER_ANGLE_DEG:g})",
    )
    p.add_argument(
        "--corners", choices=CORNER_MODES, default="round",
        help="contour files: round the corners within --corner-tolerance (default), or keep them sharp and stop there",
    )
    p.add_argument(
        "--fit-tolerance", type=float, default=DEFAULT_FIT_TOL_M,
        help=f"contour files: how far (m) the smooth curve fitted to a dense polyline may pass from its points "
             f"(default {DEFAULT_FIT_TOL_M:g})",
    )
    p.add_argument("--units", choices=list(UNITS),
                   help="contour files: the file's length unit (CSV: default m; DXF: default its $INSUNITS; "
                        "SVG: one user unit; default from its width/height)")
    p.add_argument("--path", type=int, help="contour files with several separate paths: take path N (from 1)")
    p.add_argument("--speed", type=float, default=DEFAULT_SPEED_M_S, help="cooperative speed limit v_lim^c, m/s (default 0.02)")
    p.add_argument("--accel", type=float, default=DEFAULT_ACCEL_M_S2,
                   help="cooperative acceleration limit a_lim^c, m/s^2 (default 0.02)")
    p.add_argument(
        "--method", choices=["paper", "balanced"], default="paper",
        help="paper: the paper's tree search (default); balanced: a linear split that minimises the larger "
             "peak joint acceleration, on a jerk-limited profile",
    )
    p.add_argument(
        "--jerk", type=float, default=DEFAULT_JERK_RAD_S3,
        help=f"balanced: bound on every joint's jerk (third difference at Ts), rad/s^3 (default {DEFAULT_JERK_RAD_S3:g})",
    )
    p.add_argument(
        "--profile", choices=["s-curve", "trapezoid", "adaptive"], default=None,
        help="speed profile: the paper's method uses the trapezoid (default) or adaptive (slows down where the "
             "contour's curvature or corners demand it); balanced uses the jerk-limited s-curve by default "
             "(trapezoid: no jerk bound, for comparison)",
    )
    p.add_argument("--mono", action="store_true", help="the paper's mono-robot baseline: robot B holds still")
    p.add_argument("--grid", type=int, default=None,
                   help="k1 x k2 grid points per axis in [-1, 1] (default: 11, the paper's, then 21, 15, 13, 17, 9 "
                        "and 19 in turn if 11 does not plan at once; with --fastest 11)")
    p.add_argument("--budget", type=int, default=DEFAULT_BUDGET,
                   help=f"node expansions before the search gives up (default {DEFAULT_BUDGET})")
    p.add_argument(
        "--fastest", action="store_true",
        help="the shortest traversal within every joint limit: with --method paper (default) a search of the "
             "trapezoid's speed and acceleration for the tree search (--speed seeds it; --mono allowed); with "
             "--method balanced a split chosen for time on a time-optimal speed profile",
    )
    p.add_argument(
        "--no-compensation", dest="compensation", action="store_false",
        help="send the joint motion itself as setpoints (the servos then lag it); by default the setpoints are "
             "compensated for the servo model's lag (eq. 8, exact inversion)",
    )
    p.add_argument("-o", "--output", type=Path, required=True, help="PLAN.csv to write (PLAN.json beside it)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("simulate", help="run the reference servo model (eq. 8) on a plan")
    p.add_argument("plan", type=Path, help="PLAN.csv")
    p.add_argument("-o", "--output", type=Path, required=True, help="RUN.csv to write (RUN.json beside it)")
    from .upload.options import add_acceptance_arguments

    add_acceptance_arguments(p, servo_band=False)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("upload", help="stream a plan to the two firmware nodes over SocketCAN")
    from .upload.options import add_arguments

    add_arguments(p)  # upload.py, with cantools and python-can, is imported only when it runs
    p.set_defaults(func=cmd_upload)

    p = sub.add_parser("report", help="figures and a summary of a run")
    p.add_argument("run", type=Path, help="RUN.csv (from simulate or upload)")
    p.add_argument("--plan", type=Path, help="the PLAN.csv the run followed (default: the one named in RUN.json)")
    p.add_argument("--compare", type=Path, action="append",
                   help="another RUN.csv to compare with (e.g. the mono run); give it again for more runs")
    p.add_argument("-o", "--output", type=Path, required=True, help="folder for the figures and summary")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("cell", help="print the default (paper's) cell file, to copy and edit")
    p.set_defaults(func=cmd_cell)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CocontourError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
