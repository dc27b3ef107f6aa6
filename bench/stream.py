"""Streaming benchmark: the paper's plan over vcan to both real firmware nodes.

Needs a SocketCAN bus (bench/bus.py): inside tools/vcan-run's guest here.
The real `cocontour upload` streams the real `cocontour plan` to both
build/cocontour-node processes. Lockstep: the streaming phase, first
setpoint to last feedback in the candump log, gives cycles per second and
the ratio to real time at Ts = 1 ms. Real-time (--realtime's code path, a SYNC
every Ts at absolute deadlines): the SYNC period and its jitter |period - Ts|
from the candump log's kernel timestamps of the SYNC frames (an observer
separate from the host's socket), and the cycles lost (a feedback that never
came). Frames per cycle and the bus load at 1 Mbit/s and 500 kbit/s with
worst-case stuffing (55 + 10 n bits for n data bytes) are counted from the
real-time run's candump log, beside the nominal figure of proto/README.md.

Where there is no bus (this host), the host part still times the upload's
own loop (cocontour.upload.stream.stream_lockstep / stream_realtime) against an
in-process stand-in that answers like the two nodes: the ceiling the Python
host sets, without kernel or firmware.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import numpy as np

from cocontour.link import proto
from cocontour.upload.collector import Collector
from cocontour.upload.setpoints import JOINTS, build_setpoints
from cocontour.upload.stream import stream_lockstep, stream_realtime
from cocontour.link import frames
from cocontour.link.bus import CanBus
from cocontour.files.cell_file import load_cell
from cocontour.core.contour import s_curve
from cocontour.plan.paper import PlannerOptions, plan_paper
from cocontour.core.profile import Trapezoid

from . import bus
from .report import Section

QUICK_CYCLES = 400
LOOP_RUNS = 3               # the stand-in's figures: the median of this many runs
WHERE_NOTE = "guest"


def nominal(ts_s: float = 1e-3) -> dict:
    """proto/README.md's per-cycle traffic: SYNC + 2 setpoints + 2 feedbacks (+ TPDO2, heartbeats)."""
    core = proto.frame_bits(1) + 2 * proto.frame_bits(8) + 2 * proto.frame_bits(7)
    # TPDO2 of both nodes every 100th cycle; three heartbeats (2 nodes, host) every 100 ms
    extra = 2 * proto.frame_bits(8) / 100 + 3 * proto.frame_bits(1) * ts_s / 0.1
    bits = core + extra
    return {"frames_per_cycle": 5 + 2 / 100 + 3 * ts_s / 0.1, "bits_per_cycle": bits,
            "bus_load_1mbit": bits / (ts_s * 1e6), "bus_load_500kbit": bits / (ts_s * 5e5),
            "core_bits_per_cycle": core}


def standin_nodes(sock: socket.socket, codec: proto.Codec, nodes: tuple[int, int]) -> None:
    """The stand-in's other end, in its own process: for every SYNC record read, both
    nodes' feedback for that cycle (prepacked struct can_frame records); exits on EOF."""
    fb = {c: [frames.pack(*codec.encode(proto.Feedback(n, 1000 * n, -1000 * n, c, 0))) for n in nodes]
          for c in range(proto.CYCLE_MODULUS)}
    while True:
        record = sock.recv(frames.CANFD_MTU)
        if not record:
            return
        cob, data = frames.unpack(record)
        if cob == proto.SYNC_COB_ID:
            a, b = fb[data[0] % proto.CYCLE_MODULUS]
            sock.send(a)
            sock.send(b)


def loopback_run(qs: np.ndarray, ts_s: float, realtime: bool, window: int = 1,
                 log_path: Path | None = None) -> dict:
    """The upload loop on the stand-in bus: wall time, the host's CPU time, the SYNC periods.

    The stand-in is the real CanBus (link/bus.py: its send, recv_many and
    candump log) over a Unix socketpair that carries the same struct
    can_frame records, with both nodes played by a second process
    (standin_nodes). So the host's whole cost per cycle is counted, system
    calls included, in the host process alone (time.process_time), and no
    kernel CAN is needed; the firmware and vcan are left out.
    """
    nodes = (1, 2)
    codec = proto.codec()
    raws = proto.quantise_array(np.asarray(qs, float), JOINTS)
    setpoints = build_setpoints(codec, raws, nodes)
    col = Collector(len(setpoints), nodes, codec)
    host_end, node_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    pid = os.fork()
    if pid == 0:                                         # the stand-in nodes
        host_end.close()
        try:
            standin_nodes(node_end, codec, nodes)
        finally:
            os._exit(0)
    node_end.close()
    b = CanBus.over_socket(host_end, "standin", log_path)
    sync_times: list[float] = []
    send_cycles = b.send_cycles

    def timed_send(cycles, k0: int, k1: int) -> None:   # realtime: one cycle (its SYNC last) a call
        sync_times.append(time.perf_counter())
        send_cycles(cycles, k0, k1)
    b.send_cycles = timed_send                           # type: ignore[method-assign]
    t0, c0 = time.perf_counter(), time.process_time()
    late = 0
    try:
        if realtime:
            late = stream_realtime(b, col, setpoints, ts_s, 1.0, clock=time.perf_counter, node_timeout_s=None)
        else:
            stream_lockstep(b, col, setpoints, 1.0, "standin", clock=time.perf_counter, window=window,
                            node_timeout_s=None)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        b.close()
        os.waitpid(pid, 0)
    periods = np.diff(np.array(sync_times))
    jit = np.abs(periods - ts_s)
    return {"cycles": len(setpoints), "wall_s": wall, "cycles_per_s": len(setpoints) / wall,
            "cpu_us_per_cycle": 1e6 * cpu / len(setpoints), "window": window, "log": log_path is not None,
            "lost": col.lost(), "late_syncs": late,
            "period_s": {"median": float(np.median(periods)), "p99": float(np.percentile(periods, 99)),
                         "max": float(periods.max())},
            "jitter_s": {"median": float(np.median(jit)), "p99": float(np.percentile(jit, 99)),
                         "max": float(jit.max())}}


def paper_plan():
    cell = load_cell(None)
    c = s_curve(0.01)
    return cell, plan_paper(cell, c, Trapezoid(c.length, 0.02, 0.02), PlannerOptions(grid=11))


def prepare(work: Path, quick: bool) -> None:
    """Make the bus runs' plans here (on the host, before the guest boots)."""
    bus.ensure_plan(work, "short" if quick else "paper", fresh=True)


def host_part(quick: bool) -> Section:
    """What needs no bus: the nominal traffic figures."""
    sec = Section("stream", "python -m bench stream" + (" --quick" if quick else ""))
    n = nominal()
    sec.add("nominal frames per cycle (proto/README.md)", n["frames_per_cycle"], fmt="{:.3f}", where="computed")
    sec.add("nominal bus load at 1 Mbit/s, Ts = 1 ms (worst-case stuffing)", 100 * n["bus_load_1mbit"], "%",
            fmt="{:.1f}", where="computed")
    sec.add("nominal bus load at 500 kbit/s, Ts = 1 ms (worst-case stuffing)", 100 * n["bus_load_500kbit"], "%",
            fmt="{:.1f}", where="computed")
    sec.details["nominal"] = n

    cell, plan = paper_plan()
    qs = plan.qs[:QUICK_CYCLES] if quick else plan.qs
    runs = {}
    try:
        for name, kw in (("lockstep", {}), ("lockstep_w8", {"window": 8}),
                         ("lockstep_w8_log", {"window": 8, "log_path": Path(os.devnull)}),
                         ("realtime", {"realtime": True})):
            kw.setdefault("realtime", False)
            # the median run of LOOP_RUNS (by host CPU; realtime by its p99 jitter): one run
            # of this machine's is often off by a third
            key = (lambda r: r["jitter_s"]["p99"]) if kw["realtime"] else (lambda r: r["cpu_us_per_cycle"])
            tries = sorted((loopback_run(qs, cell.ts_s, **kw) for _ in range(LOOP_RUNS)), key=key)
            runs[name] = dict(tries[len(tries) // 2], runs=LOOP_RUNS, all=[key(r) for r in tries])
    except Exception as err:  # noqa: BLE001 - cocontour.upload's internals move; the bus part does not use them
        sec.not_run.append(f"host loop alone: {type(err).__name__}: {err}")
        return sec
    where = "host, stand-in bus (socketpair, no kernel CAN, no firmware)"
    for name, what in (("lockstep", "strict lockstep"), ("lockstep_w8", "lockstep, window 8"),
                       ("lockstep_w8_log", "lockstep, window 8, --log")):
        r = runs[name]
        sec.add(f"host loop alone: {what}, {r['cycles']} cycles: host CPU per cycle (median of {LOOP_RUNS} runs)",
                r["cpu_us_per_cycle"], "us", fmt="{:.1f}", where=where)
        sec.add(f"host loop alone: {what}: cycles per second",
                f"{r['cycles_per_s']:.0f} cycles/s ({r['cycles_per_s'] * cell.ts_s:.2f} x real time)", where=where)
    rt = runs["realtime"]
    j = rt["jitter_s"]
    sec.add(f"host loop alone: realtime at 1 kHz, {rt['cycles']} cycles ({rt['cycles'] * cell.ts_s:.3g} s): "
            f"SYNC send-time jitter median / p99 / max (the run of median p99 of {LOOP_RUNS})",
            f"{j['median'] * 1e6:.0f} / {j['p99'] * 1e6:.0f} / {j['max'] * 1e6:.0f} us, "
            f"{rt['late_syncs']} SYNCs > Ts late, {rt['lost']} lost", where=where)
    sec.details["host_loopback"] = runs
    return sec


def bus_part(sec: Section, quick: bool, work: Path, where: str) -> None:
    """Both upload modes on the real bus; figures tagged with where."""
    t0 = time.perf_counter()
    cell = load_cell(None)
    ts = cell.ts_s
    plan = bus.ensure_plan(work, "short" if quick else "paper")
    what = "a 1 mm line (quick)" if quick else "the paper's plan"
    # realtime: a 2 cm line (2 s of motion) in the full run; under TCG a cycle
    # takes tens of ms, so the paper's 4151 cycles would take minutes
    rt_plan = plan if quick else bus.ensure_plan(work, "medium")
    rt_what = what if quick else "a 2 cm line"

    lock = bus.upload_run(cell, plan, realtime=False, work=work)
    lt = bus.traffic(lock.candump, ts)
    rate = lt["syncs"] / lt["window_s"]
    sec.add(f"lockstep: {lt['syncs']} cycles of {what}, first setpoint to last feedback (candump)",
            f"{lt['window_s']:.3g} s, lost {lock.run.get('cycles_lost')}", where=where)
    sec.add("lockstep: cycles per second", rate, "cycles/s", fmt="{:.0f}", where=where)
    sec.add("lockstep: ratio to real time at Ts = 1 ms", rate * ts, "x real time", fmt="{:.3f}", where=where)

    rt = bus.upload_run(cell, rt_plan, realtime=True, work=work)
    tr = bus.traffic(rt.candump, ts)
    dur = tr["syncs"] * ts
    sec.add(f"realtime at 1 kHz: {tr['syncs']} cycles of {rt_what} ({dur:.3g} s planned), "
            "first setpoint to last feedback", tr["window_s"], "s", where=where)
    p, j = tr["sync_period_s"], tr["sync_jitter_s"]
    sec.add("realtime: SYNC period median / p99 / max (candump timestamps)",
            f"{p['median'] * 1e3:.3f} / {p['p99'] * 1e3:.3f} / {p['max'] * 1e3:.3f} ms", where=where)
    sec.add("realtime: SYNC jitter |period - Ts| median / p99 / max",
            f"{j['median'] * 1e6:.0f} / {j['p99'] * 1e6:.0f} / {j['max'] * 1e6:.0f} us", where=where)
    sec.add("realtime: SYNC periods longer than 2 Ts", tr["periods_over_2ts"], where=where)
    flags = rt.run.get("status_flags", {})
    missed = ", ".join(f"{k.replace('_', ' ')} {v.get('MISSED', 0)}" for k, v in flags.items())
    sec.add("realtime: cycles lost (a node's feedback never came) / SYNCs sent > Ts late (RUN.json)",
            f"{rt.run.get('cycles_lost')} / {rt.run.get('late_syncs')} of {rt.cycles}", where=where)
    sec.add("realtime: feedbacks flagged MISSED", missed or "n/a", where=where)
    sec.add("realtime: the run accepted (exit 0) or not (exit 3: its contour error beyond the band)",
            "accepted" if rt.upload_exit == 0 else "not accepted (realtime-upload.log says why)", where=where)
    sec.add("realtime: frames per cycle (candump)", tr["frames_per_cycle"], fmt="{:.3f}", where=where)
    sec.add("realtime: bus load at 1 Mbit/s, Ts = 1 ms (worst-case stuffing, counted frames)",
            100 * tr["bus_load_1mbit"], "%", fmt="{:.1f}", where=where)
    sec.add("realtime: bus load at 500 kbit/s, Ts = 1 ms (worst-case stuffing, counted frames)",
            100 * tr["bus_load_500kbit"], "%", fmt="{:.1f}", where=where)
    sec.details["lockstep"] = {"plan": str(plan), "cycles_per_s": rate, "realtime_ratio": rate * ts,
                               "node_exit": lock.node_exit, "run_summary": lock.run, "traffic": lt}
    sec.details["realtime"] = {"plan": str(rt_plan), "planned_s": dur, "node_exit": rt.node_exit,
                               "run_summary": rt.run, "traffic": tr}
    sec.details["bus_wall_s"] = time.perf_counter() - t0
    sec.details["node_options"] = bus.NODE_EXTRA
    sec.details["upload_options"] = bus.UPLOAD_EXTRA
    sec.notes.append(
        "bus runs: nodes with " + " ".join(bus.NODE_EXTRA) + ", upload with " + " ".join(bus.UPLOAD_EXTRA)
        + ": the guest's clock jumps when the host is busy, which trips the default liveness timeouts; "
        "the per-cycle work is the same")
    exits = {f"lockstep node {n}": c for n, c in lock.node_exit.items()}
    exits.update({f"realtime node {n}": c for n, c in rt.node_exit.items()})
    bad = {k: c for k, c in exits.items() if c != 0}
    if bad:
        sec.notes.append(f"a node exited non-zero: {bad}")
