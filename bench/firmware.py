"""Firmware benchmark: instructions per cycle (callgrind) and heap use.

Instructions: bench/cycle_driver.c, compiled here with `cc -O2` against
the firmware's pure modules (firmware/src/*.c but main.c, cli.c and the
port: servo, proto, node and what node.c needs), runs N lockstep cycles of
node 1 through
node_on_frame / node_process / node_pop_tx. It runs under
`valgrind --tool=callgrind` for two N; callgrind_annotate's inclusive cost
of each function, differenced between the two runs and divided by the
difference in N, is its cost per cycle (start-up and exit cancel out). The
counts are exact and repeatable (no timing involved).

Heap: the same driver under memcheck for a few and for many cycles (its
"total heap usage" line), and, on a bus, the real build/cocontour-node with
an LD_PRELOAD malloc counter (bench/malloc_count.c) for a short and a long
lockstep upload: the difference is what the cycles allocate.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from pathlib import Path

from .report import Section

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "firmware" / "src"
BENCH = ROOT / "bench"
CFLAGS = ["-std=c11", "-O2", "-g"]

# wrapper in cycle_driver.c -> (label, calls per cycle)
WRAPPERS = {
    "on_own_setpoint": ("frame handler, own setpoint (RPDO1 0x201)", 1.0),
    "on_sync": ("frame handler, SYNC (servo steps + feedback)", 1.0),
    "on_foreign": ("frame handler, another node's frame (0x202, 0x182)", 2.0),
    "on_host_heartbeat": ("frame handler, host heartbeat (every 100th cycle)", 0.01),
    "process_timers": ("node_process (after every frame)", 4.01),
    "drain_tx": ("node_pop_tx drain (after every frame)", 4.01),
}
NODE_API = ("node_on_frame", "node_process", "node_pop_tx")


NOT_PURE = {"main.c", "cli.c", "port_socketcan.c"}  # argument parsing, the clock and signals, the socket


def pure_sources() -> list[Path]:
    """firmware/src/*.c without the program and the port: servo.c, proto.c, node.c, ..."""
    return sorted(p for p in SRC.glob("*.c") if p.name not in NOT_PURE)


def build(out_dir: Path) -> tuple[Path, Path]:
    """Compile the cycle driver and the malloc counter; (driver, malloc-count.so)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    driver, so = out_dir / "cycle-driver", out_dir / "malloc-count.so"
    srcs = [BENCH / "cycle_driver.c"] + pure_sources()
    subprocess.run(["cc", *CFLAGS, f"-I{SRC}", *map(str, srcs), "-lm", "-o", str(driver)], check=True)
    subprocess.run(["cc", "-std=c11", "-O2", "-shared", "-fPIC", str(BENCH / "malloc_count.c"), "-o", str(so), "-ldl"],
                   check=True)
    return driver, so


_LINE = re.compile(r"^\s*([\d,]+)\s+\(\s*[\d.]+%\)\s+(.*)$")


def callgrind(driver: Path, n: int, out_dir: Path) -> tuple[int, dict[str, int], str]:
    """(total Ir, {function: inclusive Ir}, driver's stdout) of one run of N cycles."""
    out = out_dir / f"callgrind.out.{n}"
    r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(driver), str(n)],
                       capture_output=True, text=True, check=True)
    ann = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                         capture_output=True, text=True, check=True).stdout
    total, funcs = 0, {}
    for line in ann.splitlines():
        m = _LINE.match(line)
        if not m:
            continue
        ir, rest = int(m.group(1).replace(",", "")), m.group(2)
        if rest.startswith("PROGRAM TOTALS"):
            total = ir
            continue
        name = rest.split(" [", 1)[0].rsplit(":", 1)[-1]
        funcs[name] = max(funcs.get(name, 0), ir)
    return total, funcs, r.stdout.strip()


def heap_usage(driver: Path, n: int) -> dict:
    r = subprocess.run(["valgrind", "--tool=memcheck", "--error-exitcode=3", str(driver), str(n)],
                       capture_output=True, text=True)
    m = re.search(r"total heap usage: ([\d,]+) allocs, ([\d,]+) frees, ([\d,]+) bytes allocated", r.stderr)
    if r.returncode != 0 or not m:
        raise RuntimeError(f"memcheck on the cycle driver failed ({r.returncode}): {r.stderr[-500:]}")
    allocs, frees, nbytes = (int(g.replace(",", "")) for g in m.groups())
    return {"cycles": n, "allocs": allocs, "frees": frees, "bytes": nbytes}


def _check_driver_output(text: str, n: int) -> None:
    m = dict(re.findall(r"(\w+) (\S+)", text))
    want = {"cycles": n, "syncs": n, "accepted": n, "missed": 0, "rejected": 0, "limit": 0}
    bad = {k: m.get(k) for k, v in want.items() if m.get(k) != str(v)}
    if bad:
        raise RuntimeError(f"the cycle driver did not run clean cycles ({bad}): {text}")


def host_part(quick: bool, out_dir: Path) -> Section:
    sec = Section("firmware", "python -m bench firmware" + (" --quick" if quick else ""))
    t0 = time.perf_counter()
    driver, so = build(out_dir)
    missing = [t for t in ("valgrind", "callgrind_annotate") if shutil.which(t) is None]
    if missing:
        sec.not_run.append(f"instructions and heap of the node code: {', '.join(missing)} not found; "
                           "install valgrind (Debian: apt-get install valgrind)")
        return sec
    n1, n2 = (100, 600) if quick else (1000, 11000)
    tot1, f1, o1 = callgrind(driver, n1, out_dir)
    tot2, f2, o2 = callgrind(driver, n2, out_dir)
    _check_driver_output(o1, n1)
    _check_driver_output(o2, n2)
    dn = n2 - n1

    def per_cycle(name: str) -> float:
        return (f2.get(name, 0) - f1.get(name, 0)) / dn

    node = sum(per_cycle(f) for f in NODE_API)
    sec.add("node per cycle: node_on_frame + node_process + node_pop_tx (4 frames + 1/100 heartbeat)",
            node, "instructions", fmt="{:.0f}")
    sec.add("servo_step per call (2 joints: 2 calls per cycle)", per_cycle("servo_step") / 2, "instructions",
            fmt="{:.1f}")
    for w, (label, calls) in WRAPPERS.items():
        sec.add(f"{label}, per frame", per_cycle(w) / calls, "instructions", fmt="{:.0f}")
    sec.add("setpoint CRC check (proto_setpoint_crc_ok) per setpoint", per_cycle("proto_setpoint_crc_ok"),
            "instructions", fmt="{:.0f}")
    sec.add("whole driver per cycle (incl. building the frames)", (tot2 - tot1) / dn, "instructions", fmt="{:.0f}")
    sec.details["callgrind"] = {
        "cycles": [n1, n2], "totals": [tot1, tot2], "cflags": " ".join(CFLAGS),
        "sources": [p.name for p in pure_sources()],
        "per_cycle": {k: per_cycle(k) for k in sorted(set(f1) | set(f2)) if per_cycle(k) > 0},
        "driver_output": [o1, o2],
    }
    h1, h2 = heap_usage(driver, 10), heap_usage(driver, n2)
    sec.add(f"heap: cycle driver under memcheck, allocs for 10 vs {n2} cycles",
            f"{h1['allocs']} vs {h2['allocs']} (the one is stdout's buffer)")
    sec.add("heap: allocations per cycle in the node code (memcheck, driver)", (h2["allocs"] - h1["allocs"]) / (n2 - 10),
            fmt="{:.3g}")
    sec.details["heap_driver"] = [h1, h2]
    sec.wall_s = time.perf_counter() - t0
    return sec


def _read_counts(path: Path) -> list[dict]:
    rows = []
    if path.exists():
        for line in path.read_text().splitlines():
            m = re.match(r"malloc-count pid (\d+): (.*)$", line)
            if m:
                d = {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", m.group(2))}
                d["pid"] = int(m.group(1))
                rows.append(d)
    return rows


def bus_part(sec: Section, quick: bool, work: Path, where: str) -> None:
    """The real cocontour-node's heap calls for a short and a long lockstep upload."""
    from cocontour.files.cell_file import load_cell

    from . import bus

    so = work.parent / "bin" / "malloc-count.so"
    if not so.exists():
        build(so.parent)
    cell = load_cell(None)
    results = {}
    for name in ("tiny", "short" if quick else "medium"):
        plan = bus.ensure_plan(work, name)
        out = work / f"malloc-count-{name}.txt"
        out.unlink(missing_ok=True)
        run = bus.upload_run(cell, plan, realtime=False, work=work, candump=False,
                             env_extra={"LD_PRELOAD": str(so), "COCONTOUR_MALLOC_COUNT_OUT": str(out)},
                             tag=f"heap-{name}")
        rows = _read_counts(out)
        if len(rows) != 2:
            raise RuntimeError(f"expected two malloc-count lines (one per node) in {out}, got {len(rows)}")
        calls = [sum(r[k] for k in ("malloc", "calloc", "realloc", "memalign")) for r in rows]
        results[name] = {"cycles": run.cycles, "calls": calls, "rows": rows, "node_exit": run.node_exit,
                         "lost": run.run.get("cycles_lost")}
    a, b = results["tiny"], results["short" if quick else "medium"]
    sec.add(f"heap: real cocontour-node (LD_PRELOAD counter), heap calls of each node for {a['cycles']} vs "
            f"{b['cycles']} cycles", f"{a['calls']} vs {b['calls']}", where=where)
    per = max(b["calls"][i] - a["calls"][i] for i in range(2)) / max(1, b["cycles"] - a["cycles"])
    sec.add("heap: allocations per cycle after start-up, real node (must be 0)", per, fmt="{:.3g}", where=where)
    sec.details["heap_real_node"] = results
