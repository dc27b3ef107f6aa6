"""Memory benchmark: peak RSS and wall time of `cocontour simulate`, `report` and `upload` on long plans.

Each size runs the real CLI in its own process; its peak resident set is
that child's ru_maxrss (os.wait4), its wall time the parent's clock around
it. The plan is synthetic but a real one: the paper's S-curve plan
(`cocontour plan --no-compensation`, 4,348 rows), traced forward and back
as many times as the size needs, so every row is a valid, limit-keeping
setpoint and the run is judged as any other (five columns; a compensated
plan's nine only parse longer). Plans are cached in out/bench/memory/.

report: `cocontour report` of the run simulate has just written (RUN.csv and
the plan, read in one streaming pass; the figures and summary written to
out/bench/memory/report-N/), in its own process as simulate is.

upload: the peak RSS and wall time of `cocontour upload` up to the moment
it opens the bus (the plan read, checked, quantised and packed: all the
plan costs it; the stream itself keeps a window of 16 cycles and a chunk
of 1024 rows, upload/run.py), measured in the child from /proc VmHWM by
an open_bus that stops the run there. No bus is needed. With
COCONTOUR_BENCH_MEMORY_FAKE=1 the whole upload runs too, on tests/fakes.py's
FakeNodes (about 250 us a cycle, the fake's own Python: 1,000,000 rows in
about 4 min).

Sizes: --quick 100,000 and 1,000,000 rows, report at 100,000 only (its 1,000,000 took 245 s of the
376 s of a --quick run under heavy load, so make test leaves it to the full run); the full run has
every size for all three and adds 10,000,000 (COCONTOUR_BENCH_MEMORY_ROWS=N,M,... chooses others).
COCONTOUR_BENCH_MEMORY_ONLY=report runs simulate (to make the run) and report only. Memory
bounded by design means the peak stays flat as the rows grow, and the
time per million rows stays about the same (linear time).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cocontour.files.cell_file import cell_from_dict

from .report import Section

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / "out" / "bench" / "memory"
QUICK_ROWS = (100_000, 1_000_000)
QUICK_REPORT_ROWS_MAX = 100_000
FULL_ROWS = (100_000, 1_000_000, 10_000_000)
CLI = "import sys; from cocontour.cli import main; sys.exit(main(sys.argv[1:]))"
# upload.run up to open_bus, which prints VmHWM (kB) and the wall time so far, then stops the run
UPLOAD_TO_BUS = """
import argparse, json, sys, time
t = time.perf_counter()
from cocontour.upload import run as upload
from cocontour.upload.options import add_arguments
class Opened(Exception):
    pass
def probe(channel, log_path, **kw):
    hwm = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM'))
    print(json.dumps({'vmhwm_kb': hwm, 'wall_s': time.perf_counter() - t}), flush=True)
    raise Opened
ap = argparse.ArgumentParser()
add_arguments(ap)
try:
    upload.run(ap.parse_args(sys.argv[1:]), open_bus=probe)
except Opened:
    pass
"""


def _env() -> dict[str, str]:
    host = str(ROOT / "host")
    old = os.environ.get("PYTHONPATH")
    return os.environ | {"PYTHONPATH": host if not old else f"{host}{os.pathsep}{old}"}


def cli(args: list[str]) -> tuple[int, float, float]:
    """Run `cocontour ARGS` in a child process: (exit code, wall s, peak RSS MB of that child)."""
    t = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", CLI, *args], env=_env(), stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, wall, usage.ru_maxrss / 1024.0           # Linux: ru_maxrss in KiB


# the whole upload on tests/fakes.py's FakeNodes (keep_sent=False: the fake keeps no frames),
# as tests/test_upload_run.py drives it; prints VmHWM at the bus and at the end (stderr, JSON)
UPLOAD_ON_FAKE = """
import argparse, json, sys, time
t = time.perf_counter()
from cocontour.upload import run as upload
from cocontour.upload.options import add_arguments
from cocontour.files.cell_file import load_cell
from fakes import FakeNodes

plan, out = sys.argv[1], sys.argv[2]
fake = FakeNodes()
fake.keep_sent = False
fake.gated = True
cell = load_cell()
fake.follow_servo(cell.kp_1_s, cell.kv_1_s, cell.ts_s)
hwm_at_bus = {}
def open_bus(channel, log_path, **kw):
    hwm_at_bus["kb"] = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM'))
    hwm_at_bus["s"] = time.perf_counter() - t
    return fake
ap = argparse.ArgumentParser(); add_arguments(ap)
code = upload.run(ap.parse_args([plan, "-o", out]), open_bus=open_bus, clock=fake.clock)
hwm = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM'))
print(json.dumps({"code": code, "wall_s": time.perf_counter() - t, "vmhwm_mb": hwm / 1024,
                  "at_bus_mb": hwm_at_bus["kb"] / 1024, "at_bus_s": hwm_at_bus["s"]}), file=sys.stderr)
"""


def upload_on_fake(plan: Path, out: Path) -> dict:
    """The whole `cocontour upload` of PLAN on the fake nodes: {wall_s, vmhwm_mb, at_bus_mb, ...}."""
    env = _env()
    env["PYTHONPATH"] += os.pathsep + str(ROOT / "tests")
    r = subprocess.run([sys.executable, "-c", UPLOAD_ON_FAKE, str(plan), str(out)], env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = [x for x in r.stderr.splitlines() if x.startswith("{")]
    if r.returncode != 0 or not lines:
        raise RuntimeError(f"upload on the fake exited {r.returncode}: {r.stderr.strip()[-300:]}")
    return json.loads(lines[-1])


def upload_to_bus(plan: Path, out: Path) -> tuple[float, float]:
    """(wall s, peak RSS MB) of `cocontour upload PLAN` up to the moment it opens the bus."""
    r = subprocess.run([sys.executable, "-c", UPLOAD_TO_BUS, str(plan), "-o", str(out)], env=_env(),
                       capture_output=True, text=True)
    lines = [x for x in r.stdout.splitlines() if x.startswith("{")]
    if r.returncode != 0 or not lines:
        raise RuntimeError(f"upload exited {r.returncode}: {r.stderr.strip()[-300:]}")
    d = json.loads(lines[-1])
    return d["wall_s"], d["vmhwm_kb"] / 1024.0


def synthetic_plan(rows: int, work: Path = WORK) -> Path:
    """PLAN.csv (and .json) of `rows` rows: the paper's uncompensated plan forward and back, cached."""
    work.mkdir(parents=True, exist_ok=True)
    path = work / f"plan-{rows}.csv"
    if path.exists() and path.with_suffix(".json").exists():
        return path
    seed = work / "paper-raw.csv"
    if not seed.exists():
        code, _, _ = cli(["plan", "--no-compensation", "-o", str(seed)])
        if code != 0:
            raise RuntimeError(f"cocontour plan exited {code}")
    data = np.loadtxt(seed, delimiter=",", skiprows=1)
    meta = json.loads(seed.with_suffix(".json").read_text())
    ts_s = cell_from_dict(meta["cell"], str(seed)).ts_s
    qs, n = data[:, 1:5], len(data)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w") as f:
        f.write("t,alpha_A,beta_A,alpha_B,beta_B\n")
        for k0 in range(0, rows, 65536):
            k = np.arange(k0, min(rows, k0 + 65536))
            m = k % (2 * n)
            idx = np.where(m < n, m, 2 * n - 1 - m)   # forward, then back: at rest at each turn
            block = np.hstack([(k * ts_s)[:, None], qs[idx]]).tolist()
            f.write("".join(",".join(map(repr, r)) + "\n" for r in block))
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    tmp.rename(path)
    return path


def _sizes(quick: bool) -> tuple[int, ...]:
    env = os.environ.get("COCONTOUR_BENCH_MEMORY_ROWS")
    if env:
        return tuple(int(x.replace("_", "")) for x in env.split(","))
    return QUICK_ROWS if quick else FULL_ROWS


def run(quick: bool) -> Section:
    sec = Section("memory", "python -m bench memory" + (" --quick" if quick else ""))
    rows_done: dict[str, list[tuple[int, float, float]]] = {}
    only = os.environ.get("COCONTOUR_BENCH_MEMORY_ONLY", "")
    for rows in _sizes(quick):
        plan = synthetic_plan(rows)
        out = WORK / f"run-{rows}.csv"
        code, wall, rss = cli(["simulate", str(plan), "-o", str(out)])
        if code not in (0, 3):
            sec.not_run.append(f"simulate, {rows:,} rows: exited {code}")
            continue
        rows_done.setdefault("simulate", []).append((rows, wall, rss))
        sec.add(f"simulate, {rows:,} rows: peak RSS", rss, "MB", fmt="{:.0f}")
        sec.add(f"simulate, {rows:,} rows: wall time", wall, "s", fmt="{:.1f}")
        sec.add(f"simulate, {rows:,} rows: wall time per million rows", wall / rows * 1e6, "s", fmt="{:.1f}")
        if only in ("", "report") and (not quick or rows <= QUICK_REPORT_ROWS_MAX or only == "report"):
            report_dir = WORK / f"report-{rows}"
            shutil.rmtree(report_dir, ignore_errors=True)
            code, wall, rss = cli(["report", str(out), "-o", str(report_dir)])   # the run simulate just wrote
            if code != 0:
                sec.not_run.append(f"report, {rows:,} rows: exited {code}")
            else:
                rows_done.setdefault("report", []).append((rows, wall, rss))
                sec.add(f"report, {rows:,} rows: peak RSS", rss, "MB", fmt="{:.0f}")
                sec.add(f"report, {rows:,} rows: wall time", wall, "s", fmt="{:.1f}")
                sec.add(f"report, {rows:,} rows: wall time per million rows", wall / rows * 1e6, "s", fmt="{:.1f}")
        out.unlink(missing_ok=True)
        out.with_suffix(".json").unlink(missing_ok=True)
        if only == "report":
            continue
        try:
            wall, rss = upload_to_bus(plan, out)
        except RuntimeError as err:
            sec.not_run.append(f"upload, {rows:,} rows: {err}")
            continue
        rows_done.setdefault("upload_to_bus", []).append((rows, wall, rss))
        sec.add(f"upload up to the bus, {rows:,} rows: peak RSS", rss, "MB", fmt="{:.0f}")
        sec.add(f"upload up to the bus, {rows:,} rows: wall time", wall, "s", fmt="{:.1f}")
        if os.environ.get("COCONTOUR_BENCH_MEMORY_FAKE") == "1":     # ~250 us a cycle: opt-in
            try:
                d = upload_on_fake(plan, out)
            except RuntimeError as err:
                sec.not_run.append(f"upload on the fake nodes, {rows:,} rows: {err}")
                continue
            rows_done.setdefault("upload_on_fake", []).append((rows, d["wall_s"], d["vmhwm_mb"]))
            sec.add(f"upload on the fake nodes, {rows:,} rows: peak RSS", d["vmhwm_mb"], "MB", fmt="{:.0f}")
            sec.add(f"upload on the fake nodes, {rows:,} rows: wall time", d["wall_s"], "s", fmt="{:.1f}")
            out.unlink(missing_ok=True)
            out.with_suffix(".json").unlink(missing_ok=True)
    sec.details["runs"] = {k: [{"rows": r, "wall_s": w, "peak_rss_mb": m} for r, w, m in v]
                           for k, v in rows_done.items()}
    sec.notes.append("report: of simulate's run of the same plan, in one pass over RUN.csv and PLAN.csv")
    sec.notes.append("peak RSS: the child process's ru_maxrss (the Python interpreter and numpy are ~40 MB "
                     "of it); plan: the paper's uncompensated S-curve plan forward and back")
    return sec
