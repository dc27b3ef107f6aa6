"""How fast can two robots go: cocontour.plan.fastest and cocontour.plan.topp against TOPP-RA's mono optimum.

On the paper's case (S-curve r = 1 cm, the paper's cell, its joint
acceleration limits), the fastest cooperative plan (the paper's tree search)
and the fastest paper mono plan (robot B still) are searched over
(v_lim^c, a_lim^c) by cocontour.plan.fastest; cocontour.plan.topp plans the pair's
time-optimal traversal on a split chosen for time (`cocontour plan --fastest
--method balanced`), and, for comparison, on the balanced method's split
(chosen for the lowest peak acceleration) and on Λ = I (robot A alone);
TOPP-RA computes the time-optimal traversal by robot A alone (bench/topp.py).
Every stream is checked independently (second differences at Ts against the
limits). The issue's goal: the cooperative traversal at most GOAL times
TOPP-RA's mono optimum.
"""

from __future__ import annotations

import time

import numpy as np

from cocontour.files.cell_file import load_cell
from cocontour.core.contour import s_curve
from cocontour.plan.balanced import BalancedOptions, plan_balanced
from cocontour.plan.fastest import cooperative_planner, fastest, mono_planner, stream_limit_ratios
from cocontour.core.profile import Trapezoid
from cocontour.plan.topp import FastestOptions, plan_fastest

from .report import Section
from .topp import topp_mono

RADIUS_M = 0.01
GOAL = 0.55  # cooperative / TOPP-RA mono, issue 6
JOINTS = ("alpha_A", "beta_A", "alpha_B", "beta_B")


def _peaks(cell, qs) -> dict:
    r = stream_limit_ratios(cell, qs)
    ext = np.vstack([qs[:1], qs, qs[-1:]])
    acc = np.abs(np.diff(ext, 2, axis=0)) / cell.ts_s**2 / cell.accel_limits
    j = int(np.argmax(r["accel"]))
    return {
        "accel_over_limit": dict(zip(JOINTS, map(float, r["accel"]))),
        "vel_over_limit": None if r["vel"] is None else dict(zip(JOINTS, map(float, r["vel"]))),
        "limiting_joint": JOINTS[j],
        "limiting_at_s": float(np.argmax(acc[:, j]) * cell.ts_s),
    }


def _search_text(r) -> str:
    return (f"{r.duration_s:.4g} s (v {r.v_m_s:.4g} m/s, a {r.a_m_s2:.4g} m/s^2, stream "
            f"{r.stream_duration_s:.4g} s), {r.plans} plans ({r.feasible_plans} feasible)")


def _winner(sec: Section, cell, streams: dict) -> None:
    """The shortest of streams {name: (duration, qs)}, checked independently of its planner."""
    winner = min(streams, key=lambda k: streams[k][0])
    r = stream_limit_ratios(cell, streams[winner][1])
    worst = float(np.max(r["accel"])) if r["vel"] is None else max(float(np.max(r["accel"])), float(np.max(r["vel"])))
    sec.add(f"winner ({winner}): independent check of its stream, peak abs(accel) / limit per joint",
            "  ".join(f"{j} {v:.4f}" for j, v in zip(JOINTS, r["accel"]))
            + ("" if r["vel"] is None else "; vel " + "  ".join(f"{v:.4f}" for v in r["vel"])))
    sec.add(f"winner ({winner}): within every limit", bool(worst <= 1.0 + 1e-6))
    sec.details["winner"] = {"name": winner, "duration_s": streams[winner][0], "worst_ratio": worst}


def run(quick: bool = False) -> Section:
    sec = Section("fastest", "python -m bench fastest" + (" --quick" if quick else ""))
    t_start = time.perf_counter()
    cell = load_cell(None)
    contour = s_curve(RADIUS_M)
    if quick:
        grid, kw = 5, dict(rel_tol=0.05, phis=(1 / 8, 1 / 4), refine=0)
        topp_kw = dict(path_points=2001, gridpoints=1001)
    else:
        grid, kw = 11, dict(rel_tol=0.01)
        topp_kw = dict(path_points=16001, gridpoints=8001)

    searches = [(f"cooperative (paper, grid {grid})", cooperative_planner(grid=grid)),
                ("mono (paper)", mono_planner())]
    if not quick:  # the coarser grid is not slower to plan and, here, finds faster plans
        searches.insert(1, ("cooperative (paper, grid 5)", cooperative_planner(grid=5)))
    results = {}
    for label, pf in searches:
        t = time.perf_counter()
        r = fastest(cell, contour, pf, **kw)
        wall = time.perf_counter() - t
        results[label] = r
        sec.add(f"fastest {label}", _search_text(r))
        sec.add(f"fastest {label}: search wall time", wall, "s")
        sec.details[label] = {
            "v_m_s": r.v_m_s, "a_m_s2": r.a_m_s2, "phi": r.phi, "duration_s": r.duration_s,
            "stream_duration_s": r.stream_duration_s, "plans": r.plans, "feasible_plans": r.feasible_plans,
            "rel_tol": r.rel_tol, "search_wall_s": wall, "peaks": _peaks(cell, r.plan.qs),
            "trials": [vars(t) for t in r.trials],
        }
        print(f"bench fastest: {label}: {_search_text(r)}, {wall:.1f} s", flush=True)

    topt_kw = dict(search_grid=150, plan_grid=2000, iterations=150) if quick else \
        dict(search_grid=600, plan_grid=8000, iterations=300)
    t = time.perf_counter()
    topt = plan_fastest(cell, contour, FastestOptions(**topt_kw))
    topt_wall = time.perf_counter() - t
    st = topt.stats
    sec.add("time-optimal cooperative (split for time): duration", topt.profile.duration_s, "s")
    sec.add("time-optimal cooperative: split matrix, stretch, stream peak / limit (independent check)",
            f"{[[round(x, 4) for x in row] for row in st['split_matrix']]}, x{st['stretch']:.5f}, "
            f"{st['stream_peak_over_limit']:.6f}")
    sec.add("time-optimal cooperative: planning wall time", topt_wall, "s")
    sec.add("time-optimal cooperative: peak abs(jerk) (no bound)", st["peak_jerk_rad_s3"], "rad/s^3")
    print(f"bench fastest: time-optimal cooperative: {topt.profile.duration_s:.4f} s, {topt_wall:.1f} s",
          flush=True)
    # the same profile on the balanced method's split (chosen for the peak acceleration), and on robot A alone
    bal = plan_balanced(cell, contour, Trapezoid(contour.length, 0.02, 0.02), BalancedOptions())
    lam_bal = bal.stats["split_matrix"]
    fixed_kw = dict(plan_grid=topt_kw["plan_grid"])
    on_bal = plan_fastest(cell, contour, FastestOptions(split=lam_bal, **fixed_kw))
    on_mono = plan_fastest(cell, contour, FastestOptions(split=[[1.0, 0.0], [0.0, 1.0]], **fixed_kw))
    sec.add("time-optimal profile on the balanced split (chosen for peak acceleration): duration",
            on_bal.profile.duration_s, "s")
    sec.add("time-optimal profile on robot A alone (split I, cocontour.plan.topp): duration", on_mono.profile.duration_s, "s")
    sec.details["time_optimal"] = {
        "options": topt_kw, "duration_s": topt.profile.duration_s, "wall_s": topt_wall,
        "stats": st, "peaks": _peaks(cell, topt.qs),
        "on_balanced_split": {"split_matrix": lam_bal, "duration_s": on_bal.profile.duration_s,
                              "stretch": on_bal.stats["stretch"]},
        "on_robot_a_alone": {"duration_s": on_mono.profile.duration_s, "stretch": on_mono.stats["stretch"]},
    }

    mono = results["mono (paper)"]
    coops = {k: v for k, v in results.items() if k.startswith("cooperative")}
    coop_label = min(coops, key=lambda k: coops[k].duration_s)
    coop = coops[coop_label]
    sec.add(f"fastest cooperative of the searches: {coop_label}", coop.duration_s, "s")
    sec.add("ratio: fastest cooperative / fastest paper mono", coop.duration_s / mono.duration_s, fmt="{:.3f}")
    try:
        topp = topp_mono(cell, contour, **topp_kw)
        coll = topp_mono(cell, contour, interpolation=False, **topp_kw)
    except ImportError as err:
        sec.not_run.append(f"TOPP-RA part: {err}; install the bench's dependencies: "
                           ".venv/bin/pip install -r bench/requirements.txt")
        _winner(sec, cell, {"cooperative": (coop.duration_s, coop.plan.qs),
                            "time-optimal cooperative": (topt.profile.duration_s, topt.qs),
                            "paper mono": (mono.duration_s, mono.plan.qs)})
        sec.wall_s = time.perf_counter() - t_start
        return sec
    sec.add("TOPP-RA mono (robot A alone): time-optimal duration", topp.duration_s, "s")
    sec.add("TOPP-RA mono: its stream at Ts, peak / limit (independent check)", topp.sampled_ratio, fmt="{:.5f}")
    sec.add("TOPP-RA mono: duration stretched until the stream at Ts is within limits",
            f"{topp.scaled_duration_s:.4g} s (x{topp.stretch:.5f}, peak / limit {topp.scaled_ratio:.5f})")
    sec.add("TOPP-RA mono, collocation scheme: duration, stream peak / limit, stretched",
            f"{coll.duration_s:.4g} s, {coll.sampled_ratio:.4f}, {coll.scaled_duration_s:.4g} s")
    sec.details["topp_ra_mono"] = {
        "scheme": topp.scheme, "path_points": topp.path_points, "gridpoints": topp.gridpoints,
        "duration_s": topp.duration_s, "sampled_ratio": topp.sampled_ratio,
        "scaled_duration_s": topp.scaled_duration_s, "scaled_ratio": topp.scaled_ratio,
        "stretch": topp.stretch, "wall_s": topp.wall_s, "peaks": _peaks(cell, topp.qs),
        "collocation": {"duration_s": coll.duration_s, "sampled_ratio": coll.sampled_ratio,
                        "scaled_duration_s": coll.scaled_duration_s, "stretch": coll.stretch},
    }

    sec.add("ratio: fastest cooperative / TOPP-RA mono (within limits at Ts)",
            coop.duration_s / topp.scaled_duration_s, fmt="{:.3f}")
    sec.add("ratio: fastest cooperative / TOPP-RA mono (its own duration)",
            coop.duration_s / topp.duration_s, fmt="{:.3f}")
    sec.add("ratio: fastest paper mono / TOPP-RA mono (within limits at Ts)",
            mono.duration_s / topp.scaled_duration_s, fmt="{:.3f}")
    # the goal is judged against the shorter of TOPP-RA's two durations (its own, before the stretch that
    # its stream at Ts needs): the stricter reading
    ratio = topt.profile.duration_s / min(topp.duration_s, topp.scaled_duration_s)
    sec.add("ratio: time-optimal cooperative / TOPP-RA mono (within limits at Ts)",
            topt.profile.duration_s / topp.scaled_duration_s, fmt="{:.3f}")
    sec.add("ratio: time-optimal cooperative / TOPP-RA mono (its own duration)", ratio, fmt="{:.3f}")
    sec.add("ratio: cocontour.plan.topp on robot A alone / TOPP-RA mono (its own duration)",
            on_mono.profile.duration_s / topp.duration_s, fmt="{:.4f}")
    sec.add(f"goal: time-optimal cooperative <= {GOAL} x TOPP-RA mono (its own duration)", bool(ratio <= GOAL))
    sec.details["goal"] = {"ratio": ratio, "goal": GOAL, "met": bool(ratio <= GOAL)}
    print(f"bench fastest: time-optimal cooperative / TOPP-RA mono = {ratio:.3f}: goal {GOAL} "
          f"{'met' if ratio <= GOAL else 'NOT met'}", flush=True)

    _winner(sec, cell, {"cooperative": (coop.duration_s, coop.plan.qs),
                        "time-optimal cooperative": (topt.profile.duration_s, topt.qs),
                        "paper mono": (mono.duration_s, mono.plan.qs),
                        "TOPP-RA mono": (topp.scaled_duration_s, topp.qs)})
    vel = ("the cell sets none" if cell.vel_limits is None
           else "the cell's are checked too (planner, TOPP-RA and the independent check)")
    sec.notes.append(
        "durations are the profile's (the contour's traversal time); a paper plan's stream runs on to "
        f"the end of its last segment of T = 50 ms. Velocity limits: {vel}.")
    sec.notes.append(
        "time-optimal cooperative: cocontour.plan.topp (plan --fastest --method balanced), its split (2 x 2) chosen "
        "by Nelder-Mead for the duration on a coarse grid, then the profile on the fine grid; at the optimum all "
        "four joints reach their acceleration limits. Its jerk is not bounded (bang-bang accelerations).")
    sec.notes.append(
        "cooperative search: budget max(500, 5 x segments) node expansions per plan; an exhausted "
        "budget counts as infeasible. The tree search is not monotone in speed: faster (v, a) can "
        "succeed where slower ones failed, so the result is the best of the probes made.")
    sec.wall_s = time.perf_counter() - t_start
    return sec
