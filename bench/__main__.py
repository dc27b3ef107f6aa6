"""python -m bench [--quick] [--json PATH] [planner] [fastest] [stream] [firmware] [memory]

Runs the named benchmarks (all five by default), prints their figures as a
Markdown table with the machine each came from, and writes them to
out/bench/bench.json (--quick: out/bench/bench-quick.json). Sections run now
replace the same sections in that file; the others are kept.

The bus parts (stream; the firmware's heap count of the real node) need a
SocketCAN vcan0. Where there is one (inside tools/vcan-run's guest, or on a
kernel with vcan) they run here. Where there is none, the full run boots
tools/vcan-run's QEMU guest once for all of them; --quick does not, and
says that they were not run and why.

--quick is for CI: tiny sizes and few repeats, all of it within a minute.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import traceback
from pathlib import Path

from . import machine
from .report import Section, print_table, write_json

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "bench"
NAMES = ("planner", "fastest", "stream", "firmware", "memory")
BUS_NAMES = ("stream", "firmware")


def _host_part(name: str, quick: bool) -> Section:
    if name == "planner":
        from . import planner
        return planner.run(quick)
    if name == "fastest":
        from . import fastest
        return fastest.run(quick)
    if name == "stream":
        from . import stream
        return stream.host_part(quick)
    if name == "memory":
        from . import memory
        return memory.run(quick)
    from . import firmware
    return firmware.host_part(quick, OUT / "bin")


def _bus_part(sec: Section, quick: bool, where: str) -> None:
    work = OUT / "bus"
    work.mkdir(parents=True, exist_ok=True)
    if sec.name == "stream":
        from . import stream
        stream.bus_part(sec, quick, work, where)
    else:
        from . import firmware
        firmware.bus_part(sec, quick, work, where)


def _prepare_bus(names: list[str], quick: bool) -> None:
    """The bus runs' plans, made here by `cocontour plan` (in the guest it is ~10x slower)."""
    from . import bus

    wanted = set()
    if "stream" in names:
        wanted |= {"short"} if quick else {"paper", "medium"}
    if "firmware" in names:
        wanted |= {"tiny", "short" if quick else "medium"}
    for name in sorted(wanted):
        bus.ensure_plan(OUT / "bus", name, fresh=True)


def _failed(name: str, quick: bool, err: BaseException) -> Section:
    sec = Section(name, f"python -m bench {name}" + (" --quick" if quick else ""))
    sec.not_run.append(f"failed: {type(err).__name__}: {err}")
    traceback.print_exc()
    return sec


def bus_only(names: list[str], quick: bool, json_path: Path) -> int:
    """Inside the guest (or wherever vcan0 is): the bus parts only, into json_path."""
    here = machine.describe()
    ok, why = machine.vcan_here()
    sections, status = [], 0
    for name in names:
        sec = Section(name, f"python -m bench {name}" + (" --quick" if quick else ""))
        t = time.perf_counter()
        try:
            if not ok:
                raise RuntimeError(why)
            _bus_part(sec, quick, here["where"])
        except Exception as err:  # noqa: BLE001 - report and go on with the next part
            traceback.print_exc()
            sec.not_run.append(f"bus part failed: {type(err).__name__}: {err}")
            status = 1
        sec.wall_s = time.perf_counter() - t
        sections.append(sec)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps({"machine": here, "sections": {s.name: s.to_json() for s in sections}}, indent=2))
    return status


def _merge(host: Section, guest: dict) -> None:
    g = Section.from_json(host.name, guest)
    host.figures += g.figures
    host.details.update({f"bus_{k}" if k in host.details else k: v for k, v in g.details.items()})
    host.notes += g.notes
    host.not_run += g.not_run
    host.wall_s += g.wall_s


def _run_guest(names: list[str], quick: bool) -> tuple[dict | None, float, str]:
    """Boot tools/vcan-run's guest once for the bus parts; (its JSON, wall s, error)."""
    path = OUT / "guest.json"
    path.unlink(missing_ok=True)
    cmd = [str(ROOT / "tools" / "vcan-run"), "--channels", "vcan0", "--",
           sys.executable, "-m", "bench", "--bus-only", "--json", str(path)] + (["--quick"] if quick else []) + names
    print(f"bench: booting the QEMU guest for {', '.join(names)}: {' '.join(cmd)}", flush=True)
    t = time.perf_counter()
    # The guest's vCPUs are tools/vcan-run's (2) unless the caller chose: with
    # windowed lockstep the host and the two nodes overlap, and 2 vCPUs stream
    # faster than 1 (lockstep 1,334 / 1,398 cycles/s against 535 / 488; realtime
    # SYNC period median 1.1 ms against 2.5), where strict lockstep paid a
    # cross-vCPU wake-up per cycle and 1 vCPU was faster.
    env = os.environ | {"COCONTOUR_BENCH_IN_GUEST": "1"}
    r = subprocess.run(cmd, cwd=ROOT, env=env)
    wall = time.perf_counter() - t
    if not path.exists():
        return None, wall, f"tools/vcan-run exited {r.returncode} without writing {path}"
    return json.loads(path.read_text()), wall, "" if r.returncode == 0 else f"the guest part exited {r.returncode}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n\n")[1])
    ap.add_argument("names", nargs="*", metavar="NAME",
                    help=f"benchmarks to run: {', '.join(NAMES)} (default: all)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes and few repeats (CI: under a minute)")
    ap.add_argument("--json", type=Path, help="JSON file to write (default: out/bench/bench.json, "
                                              "--quick: out/bench/bench-quick.json)")
    ap.add_argument("--bus-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    bad = [n for n in args.names if n not in NAMES]
    if bad:
        ap.error(f"unknown benchmark {bad[0]!r}; choose from {', '.join(NAMES)}")
    names = [n for n in NAMES if n in args.names] or list(NAMES)
    if args.bus_only:
        return bus_only([n for n in names if n in BUS_NAMES], args.quick, args.json or OUT / "guest.json")

    t_start = time.perf_counter()
    here = machine.describe()
    machines = {here["where"]: here}
    print(f"bench: {machine.label(here)}", flush=True)
    sections: dict[str, Section] = {}
    status = 0
    for name in names:
        print(f"bench: {name} ...", flush=True)
        try:
            sections[name] = _host_part(name, args.quick)
        except Exception as err:  # noqa: BLE001 - report and go on with the next benchmark
            sections[name] = _failed(name, args.quick, err)
            status = 1

    bus = [n for n in names if n in BUS_NAMES and not any(w.startswith("failed") for w in sections[n].not_run)]
    if bus:
        ok, why = machine.vcan_here()
        if ok or not args.quick:
            try:
                _prepare_bus(bus, args.quick)
            except Exception as err:  # noqa: BLE001
                for name in bus:
                    sections[name].not_run.append(f"bus part: cannot make its plans: {err}")
                bus, status = [], 1
    if bus:
        if ok:
            for name in bus:
                try:
                    _bus_part(sections[name], args.quick, here["where"])
                except Exception as err:  # noqa: BLE001
                    traceback.print_exc()
                    sections[name].not_run.append(f"bus part failed: {type(err).__name__}: {err}")
                    status = 1
        elif args.quick:
            for name in bus:
                sections[name].not_run.append(
                    f"bus part not run: {why}; --quick boots no guest (the full `make bench` runs it "
                    "in tools/vcan-run's QEMU guest, or run it there: tools/vcan-run -- "
                    f".venv/bin/python -m bench --quick {name})")
        else:
            guest, wall, err = _run_guest(bus, args.quick)
            if guest is not None:
                machines["guest"] = guest["machine"]
                for name, d in guest["sections"].items():
                    _merge(sections[name], d)
                boot = wall - sum(d.get("wall_s", 0.0) for d in guest["sections"].values())
                for name in bus:
                    sections[name].details["guest_wall_s"] = wall
                sections[bus[0]].notes.append(
                    f"the QEMU guest took {wall:.0f} s in all, of which about {boot:.0f} s boot and set-up")
            if err:
                status = 1
                for name in bus:
                    sections[name].not_run.append(f"guest: {err}")

    ordered = [sections[n] for n in names]
    print_table(ordered, machines)
    path = args.json or OUT / ("bench-quick.json" if args.quick else "bench.json")
    write_json(path, ordered, machines, args.quick)
    print(f"\nbench: wrote {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}; "
          f"{time.perf_counter() - t_start:.0f} s in all", flush=True)
    return status


if __name__ == "__main__":
    sys.exit(main())
