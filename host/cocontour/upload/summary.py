"""The run's figures: bus loads (measured and nominal), the summary stored in RUN.json,
and its printout."""

from __future__ import annotations

import sys
from typing import Any

from ..core.acceptance import verdict_line
from ..link import proto
from .collector import CYCLE_LIST_MAX, ROBOTS, Collector, node_label

CYCLE_FRAME_BITS = (proto.frame_bits(1) + 2 * proto.frame_bits(8) + 2 * proto.frame_bits(7))
CYCLE_FRAMES = 5            # SYNC, 2 setpoints, 2 feedbacks
# --pdo standard: SYNC, 2 target RPDOs (8 bytes), 2 position TPDOs (8), 2 statusword TPDOs (4)
STANDARD_CYCLE_FRAME_BITS = (proto.frame_bits(1) + 4 * proto.frame_bits(8) + 2 * proto.frame_bits(4))
STANDARD_CYCLE_FRAMES = 7


def _cycle(standard: bool) -> tuple[int, int]:
    """(frames, worst-case bits) of every cycle of a run of this PDO layout."""
    return (STANDARD_CYCLE_FRAMES, STANDARD_CYCLE_FRAME_BITS) if standard else (CYCLE_FRAMES, CYCLE_FRAME_BITS)


def bus_load(col: Collector, ts_s: float) -> tuple[float, float]:
    """(frames per cycle, bus load 0..1 at 1 Mbit/s) of the cycles sent.

    The 5 frames of every cycle (worst-case stuffing, 55 + 10 n bits) plus the
    TPDO2, EMCY and heartbeat frames seen while streaming, over cycles x Ts.
    """
    if col.sent == 0:
        return 0.0, 0.0
    n_frames, n_bits = _cycle(col.standard)
    frames = (n_frames * col.sent + col.other_frames) / col.sent
    bits = n_bits * col.sent + col.other_bits
    return frames, bits / (col.sent * ts_s * proto.BITRATE_BIT_S)


HEARTBEAT_PERIOD_S = 0.1    # the nodes' and the host's heartbeat period
STATUS_EVERY = 100          # a TPDO2 after every 100th SYNC


def nominal_bus_load(ts_s: float, standard: bool = False) -> tuple[float, float]:
    """(frames per cycle, bus load 0..1 at 1 Mbit/s) of the protocol's cycle at Ts.

    The 5 frames of every cycle, both TPDO2s every 100th cycle and three
    heartbeats every 100 ms, worst-case stuffing: the design figure, which a
    lockstep run slower than real time cannot measure (its heartbeats follow
    the wall clock, its cycles do not). standard (--pdo standard): the 7
    frames of its cycle (the statusword TPDO2s are in every cycle) and the
    heartbeats.
    """
    hb_per_cycle = 3 * ts_s / HEARTBEAT_PERIOD_S
    n_frames, n_bits = _cycle(standard)
    status = 0.0 if standard else 2 / STATUS_EVERY
    frames = n_frames + status + hb_per_cycle
    bits = n_bits + status * proto.frame_bits(8) + hb_per_cycle * proto.frame_bits(1)
    return frames, bits / (ts_s * proto.BITRATE_BIT_S)


def summary(col: Collector, ts_s: float, realtime: bool, late_syncs: int,
            metrics: dict[str, Any] | None, window: int = 1, dropped: int = 0) -> dict[str, Any]:
    """The run's figures, as stored in RUN.json and printed (dropped: frames the host's
    receive queue dropped, window: lockstep cycles in flight)."""
    frames, load = bus_load(col, ts_s)
    nominal_frames, nominal_load = nominal_bus_load(ts_s, col.standard)
    names = [b.name for b in proto.StatusBit]
    return {
        "mode": "realtime" if realtime else "lockstep",
        "window": None if realtime else window,
        "cycles_planned": col.n_cycles,
        "cycles_sent": col.sent,
        "cycles_received": {f"node_{n}": col.received[i] for i, n in enumerate(col.nodes)},
        "cycles_lost": col.lost(),
        "status_flags": {f"node_{n}": dict(zip(names, map(int, col.flag_counts[i])))
                         for i, n in enumerate(col.nodes)},
        "duplicate_feedback": {f"node_{n}": col.duplicates[i] for i, n in enumerate(col.nodes)},
        "flagged_cycles": {f"node_{n}": {names[bit]: list(col.flagged[i][bit]) for bit in range(4)
                                         if col.flagged[i][bit]}
                           for i, n in enumerate(col.nodes)},
        "stray_feedback": col.strays,
        "late_feedback": col.late,
        "malformed_frames": col.malformed,
        "late_syncs": late_syncs,
        "rx_dropped": dropped,
        "foreign_master_frames": col.foreign_master,
        "frames_per_cycle": frames,
        "bus_load_1mbit": load,
        "frames_per_cycle_nominal": nominal_frames,
        "bus_load_1mbit_nominal": nominal_load,
        "last_status": {f"node_{n}": vars(s) for n, s in col.status_frames.items()},
        "nmt_states_seen": [{"node": n, "state": st, "after_cycles": k} for k, n, st in col.state_changes],
        "emcy": [{"node": e.node, "code": e.code, "register": e.register, "joint": e.joint,
                  "sync_counter": e.sync_counter, "after_cycles": k} for k, e in col.emcys],
        "metrics": metrics,
    }


def print_summary(s: dict[str, Any], col: Collector, ts_s: float, out=None,
                  verdict: dict[str, Any] | None = None) -> None:
    def p(text: str) -> None:
        print(text, file=out or sys.stdout)

    if verdict is not None:
        p(verdict_line(f"upload ({s['mode']})", verdict))
    p(f"upload ({s['mode']}): {s['cycles_sent']}/{s['cycles_planned']} cycles sent at Ts = {ts_s * 1e3:g} ms")
    p("  cycles received: " + ", ".join(
        f"{node_label(n, i)} {col.received[i]}" for i, n in enumerate(col.nodes)))
    p(f"  cycles lost: {s['cycles_lost']}")
    for i, n in enumerate(col.nodes):
        flags = s["status_flags"][f"node_{n}"]
        p(f"  status flags, {node_label(n, i)}: " + ", ".join(f"{k} {v}" for k, v in flags.items())
          + (" (standard PDOs: FAULT from the statuswords; the others are not carried)" if col.standard else ""))
        for name, ks in s.get("flagged_cycles", {}).get(f"node_{n}", {}).items():
            more = flags[name] - min(len(ks), 10)
            p(f"    {name} at cycle{'s' if flags[name] > 1 else ''} " + ", ".join(map(str, ks[:10]))
              + (f" and {more} more (RUN.csv status_{ROBOTS[i]}; RUN.json lists the first {CYCLE_LIST_MAX})"
                 if more > 0 else ""))
    extra = [f"{k.replace('_', ' ')} {v}" for k, v in
             (("stray_feedback", s["stray_feedback"]), ("late_feedback", s.get("late_feedback", 0)),
              ("malformed_frames", s["malformed_frames"]),
              ("late_syncs", s["late_syncs"]),
              ("frames dropped by the host's receive queue", s.get("rx_dropped", 0)),
              ("frames of another master (NMT, SYNC, setpoints, controlwords, SDO)", s.get("foreign_master_frames", 0))) if v]
    dups = sum(s["duplicate_feedback"].values())
    if dups:
        extra.append(f"duplicate feedback {dups}")
    if extra:
        p("  anomalies: " + ", ".join(extra))
    for e in s["emcy"]:
        p(f"  EMCY from node {e['node']}: code 0x{e['code']:04X}, register 0x{e['register']:02X}, "
          f"joint {e['joint']}, SYNC counter {e['sync_counter']} (after {e['after_cycles']} cycles)")
    for e in s["nmt_states_seen"]:
        try:
            state = proto.NmtState(e["state"]).name.lower().replace("_", "-")
        except ValueError:
            state = f"0x{e['state']:02X}"
        if e["state"] != proto.NmtState.OPERATIONAL or e["after_cycles"] > 1:
            p(f"  node {e['node']} reported NMT state {state} after {e['after_cycles']} cycles")
    for key, st in s["last_status"].items():
        p(f"  last TPDO2 of {key.replace('_', ' ')}: NMT state 0x{st['nmt_state']:02X}, flags 0x{st['flags']:02X}, "
          f"rejected {st['rejected']}, missed {st['missed']}, last EMCY 0x{st['last_emcy']:04X}")
    p(f"  bus load at 1 Mbit/s (worst-case stuffing): {s['frames_per_cycle_nominal']:.2f} frames per cycle "
      f"= {100 * s['bus_load_1mbit_nominal']:.1f} % at Ts = {ts_s * 1e3:g} ms by design; measured in this run "
      f"{s['frames_per_cycle']:.3f} frames per cycle = {100 * s['bus_load_1mbit']:.1f} % "
      f"({'real time' if s['mode'] == 'realtime' else 'lockstep: heartbeats follow the wall clock'})")
    m = s["metrics"]
    if m:
        p(f"  contour error of the achieved run: max {m['contour_error_max_m'] * 1e6:.4g} um, "
          f"rms {m['contour_error_rms_m'] * 1e6:.4g} um")
    else:
        p("  contour error: not available (too few cycles received, or no contour in the plan)")
