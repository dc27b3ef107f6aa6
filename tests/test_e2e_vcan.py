"""End to end over a real SocketCAN vcan bus, with both firmware binaries.

Run through tools/vcan-run (make test-e2e does): where the kernel has no CAN
that is a QEMU guest with a stock Debian kernel. Never python-can's virtual
or UDP buses: these tests open vcan0 through the socketcan interface or fail.
"""

import csv
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import cantools
import numpy as np
import pytest

import e2e_plans
from guest_kernel import backlog_drops
from log_order import in_cycle_order
from cocontour.cli import main
from cocontour.upload.nodes import DEFAULT_BINARY, Nodes
from cocontour.files.cell_file import load_cell
from cocontour.core.metrics import contour_errors
from cocontour.files.planio import read_plan
from cocontour.core import contour as contours
from cocontour.link import proto
from cocontour.core.servo import simulate
from cocontour.upload.configure import GAIN_OBJECTS, real32, writes

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "proto" / "cocontour.dbc"
QUANTUM_RAD = 5e-7
ASAN_BINARY = ROOT / "build" / "asan" / "cocontour-node"


def test_the_bus_is_real_socketcan():
    import socket

    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.bind(("vcan0",))  # fails unless vcan0 is a real SocketCAN interface
    s.close()


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    # made by the real CLI; by make test-e2e on the host before the guest boots (see e2e_plans.py)
    return e2e_plans.provide(tmp_path_factory.mktemp("plans"), list(e2e_plans.PLANS))


def read_rows(path):
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        return r.fieldnames, list(r)


def decode_log(log: Path, cli: bool) -> dict[int, list[tuple[float, float]]]:
    """Feedback positions per node, decoded with proto's DBC by cantools: by its CLI
    (`cantools decode`, about 50 s for the paper's run in the guest) or by its log reader and
    database in this process; each node's feedback in cycle order (in_cycle_order())."""
    fb: dict[int, list[tuple[int, float, float]]] = {1: [], 2: []}
    if not cli:
        db = cantools.database.load_file(str(DBC))
        node_of = {db.get_message_by_name(f"FEEDBACK_{n}").frame_id: n for n in fb}
        with log.open() as f:
            for _, frame in cantools.logreader.Parser(f).iterlines(keep_unknowns=False):
                if frame is not None and frame.frame_id in node_of:
                    msg = db.decode_message(frame.frame_id, frame.data)
                    fb[node_of[frame.frame_id]].append(
                        (msg["Cycle"], msg["Joint1ActualPosition"], msg["Joint2ActualPosition"]))
    else:
        out = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC)],
            stdin=log.open(), capture_output=True, text=True, check=True,
        ).stdout
        pat = re.compile(r"FEEDBACK_(\d)\(Joint1ActualPosition: ([-0-9.e]+) rad, "
                         r"Joint2ActualPosition: ([-0-9.e]+) rad, Cycle: (\d+)")
        for line in out.splitlines():
            m = pat.search(line)
            if m:
                fb[int(m.group(1))].append((int(m.group(4)), float(m.group(2)), float(m.group(3))))
    return {node: in_cycle_order(rows, node) for node, rows in fb.items()}


def upload(plan: Path, tmp: Path, binary: Path, name: str, *extra: str):
    cell = load_cell(None)
    run, log = tmp / f"{name}.csv", tmp / f"{name}.log"
    with Nodes(cell, "vcan0", binary) as nodes:
        code = main(["upload", str(plan), "--channel", "vcan0", "-o", str(run), "--log", str(log), *extra])
        statuses = nodes.stop()
    assert code == 0, nodes.stderr                 # the nodes' summaries count SYNC gaps and stale SYNCs
    assert statuses == {1: 0, 2: 0}, nodes.stderr  # both nodes shut down cleanly on SIGTERM
    return run, log


@pytest.mark.parametrize(
    "which, binary",
    [("coop", DEFAULT_BINARY), ("mono", DEFAULT_BINARY), ("coop", ASAN_BINARY), ("balanced", DEFAULT_BINARY),
     ("coop-uncompensated", DEFAULT_BINARY)],
    ids=["cooperative", "mono", "cooperative-asan-ubsan", "balanced", "cooperative-uncompensated"],
)
def test_lockstep_upload_reproduces_the_reference_servo_model(plans, tmp_path, which, binary):
    plan = plans / f"{which}.csv"
    run, log = upload(plan, tmp_path, binary, which)

    _, prow = read_rows(plan)
    header, rows = read_rows(run)
    assert header == ["t", "cycle", "alpha_A", "beta_A", "alpha_B", "beta_B", "X_in", "Y_in", "status_A", "status_B"]
    # every cycle of the plan exactly once, in order, with no status bit set (no LIMIT: the
    # firmware accepts every setpoint of the plan, compensated or not)
    assert [int(r["cycle"]) for r in rows] == list(range(len(prow)))
    assert all(r["status_A"] == "0" and r["status_B"] == "0" for r in rows)
    assert json.loads(run.with_suffix(".json").read_text())["complete"] is True

    # achieved joints = the reference servo model of the plan, within one quantum
    qs_plan = np.array([[float(r[k]) for k in ("alpha_A", "beta_A", "alpha_B", "beta_B")] for r in prow])
    qs_run = np.array([[float(r[k]) for k in ("alpha_A", "beta_A", "alpha_B", "beta_B")] for r in rows])
    ref = simulate(qs_plan, 25.0, 150.0, 1e-3)
    assert np.max(np.abs(qs_run - ref)) <= QUANTUM_RAD

    # the CiA 402 drives (as the nodes run by default): both axes of both nodes enabled by
    # SDO (controlwords 0x06, 0x07, 0x0F) before the first SYNC, disabled by RPDO2 after the last
    frames = [(cob, d) for _, cob, d in proto.read_candump_log(log)]
    syncs = [i for i, (cob, _) in enumerate(frames) if cob == 0x080]
    stops = [i for i, (cob, d) in enumerate(frames) if cob == 0x000 and d[0] == 0x02]
    for node in (1, 2):
        for index in (0x6040, 0x6840):
            cws = [(i, int.from_bytes(d[4:6], "little")) for i, (cob, d) in enumerate(frames)
                   if cob == 0x600 + node and d[0] == 0x2B and int.from_bytes(d[1:3], "little") == index]
            assert [cw for _, cw in cws] == [0x06, 0x07, 0x0F] and cws[-1][0] < syncs[0]
        answers = [d for cob, d in frames[: syncs[0]] if cob == 0x580 + node]
        # the configuration (upload/configure.py: its writes, 0x60C2:1/2 and 0x68C2:1/2 read, and
        # the gains 0x2030..0x2032 read), then per axis a statusword read and 3 writes each checked
        # by a read: 14 answers; no abort
        assert len(answers) == len(writes(node, "protected", 1000)) + 4 + len(GAIN_OBJECTS) + 14
        assert not any(d[0] == 0x80 for d in answers)
        gains = {int.from_bytes(d[1:3], "little"): real32(int.from_bytes(d[4:8], "little"))
                 for d in answers if d[0] == 0x43 and 0x2030 <= int.from_bytes(d[1:3], "little") <= 0x2032}
        assert gains == {0x2030: 25.0, 0x2031: 150.0, 0x2032: pytest.approx(1e-3, rel=1e-7)}, gains
        off = [i for i, (cob, d) in enumerate(frames) if cob == 0x300 + node]
        assert len(off) == 1 and syncs[-1] < off[0] < stops[0] and frames[off[0]][1] == bytes(4)

    # the achieved contour: within 1 um of the desired one when compensated for the servo's
    # lag; the servo's lag (about 22 um) without
    p = read_plan(plan)
    err = contour_errors(p.cell, contours.from_spec(p.meta["contour"]), qs_run)
    if p.compensated:
        assert np.max(err) <= 1e-6, np.max(err)
    else:
        assert 20e-6 <= np.max(err) <= 25e-6, np.max(err)
    print(f"{which}: achieved contour error over vcan max {np.max(err) * 1e6:.4g} um, "
          f"rms {np.sqrt(np.mean(err**2)) * 1e6:.4g} um ({len(rows)} cycles)")

    # the candump log decodes with cantools and proto's DBC, and agrees with RUN.csv: by the
    # CLI a user would run once, by cantools' own log reader for the other plans
    fb = decode_log(log, cli=which == "coop" and binary == DEFAULT_BINARY)
    assert len(fb[1]) == len(fb[2]) == len(rows)
    np.testing.assert_allclose(np.array(fb[1]), qs_run[:, 0:2], atol=1e-9)
    np.testing.assert_allclose(np.array(fb[2]), qs_run[:, 2:4], atol=1e-9)


def test_every_window_gives_the_run_of_strict_lockstep_bit_for_bit(plans, tmp_path, report):
    # Each node handles its frames in bus order, so cycles in flight change nothing but the
    # speed: RUN.csv of window 1 (strict lockstep), the default and the largest are the same bytes.
    runs, rates = {}, {}
    for window in (1, 8, 15):
        t0 = time.monotonic()
        run, _ = upload(plans / "coop.csv", tmp_path, DEFAULT_BINARY, f"w{window}", "--window", str(window))
        rates[window] = time.monotonic() - t0
        meta = json.loads(run.with_suffix(".json").read_text())
        assert meta["complete"] is True and meta["summary"]["window"] == window
        assert meta["summary"]["cycles_lost"] == 0 and meta["summary"]["rx_dropped"] == 0
        runs[window] = run.read_bytes()
    assert runs[1] == runs[8] == runs[15]
    n = len(runs[1].splitlines()) - 1
    report("window", cycles=n, **{f"upload_s_window_{w}": round(t, 2) for w, t in rates.items()})
    print("lockstep upload of the paper's plan (s, nodes' start included): "
          + ", ".join(f"window {w}: {t:.1f}" for w, t in rates.items()))


def test_a_flood_on_other_ids_does_not_stop_a_lockstep_run(plans, tmp_path, report):
    # cangen floods id 0x001 as fast as it can (the id is no node's): the host's and the
    # nodes' kernel filters keep it out of their queues, and the run is the one without it.
    # The flood runs on another CPU than the run: on vcan every frame passes the sending
    # CPU's input backlog (1,000 frames) before any socket, and a flood sharing it with the
    # run overflowed it in a busy guest (1,120 frames dropped there, one of them a cycle's:
    # a lost frame, which upload names as lost on the bus). That is the kernel's receive
    # path, not the filters this test is about; the backlog's drops are reported.
    cpus = sorted(os.sched_getaffinity(0))
    run_cpus, flood_cpus = ({cpus[0]}, set(cpus[1:])) if len(cpus) > 1 else (set(cpus), set(cpus))
    ref, _ = upload(plans / "coop.csv", tmp_path, DEFAULT_BINARY, "quiet")
    flood = subprocess.Popen(["cangen", "vcan0", "-g", "0", "-i", "-I", "1", "-L", "8", "-D", "i"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.sched_setaffinity(flood.pid, flood_cpus)
    dump = subprocess.Popen(["candump", "-n", "20000", "vcan0,001:7FF"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    os.sched_setaffinity(dump.pid, flood_cpus)
    backlog0 = backlog_drops()
    try:
        time.sleep(0.5)
        assert flood.poll() is None, flood.stderr.read() if flood.stderr else ""
        os.sched_setaffinity(0, run_cpus)     # the host, and the nodes it starts
        try:
            run, _ = upload(plans / "coop.csv", tmp_path, DEFAULT_BINARY, "flooded")
        finally:
            os.sched_setaffinity(0, cpus)
    finally:
        flood.kill()
        flood.wait()
        dump.kill()
        seen = dump.communicate()[0].count("\n")
    backlog1 = backlog_drops()
    meta = json.loads(run.with_suffix(".json").read_text())
    report("flood", flood_frames_seen_by_candump=seen, cycles=meta["cycles"], run_cpus=sorted(run_cpus),
           flood_cpus=sorted(flood_cpus),
           input_backlog_drops=None if backlog0 is None or backlog1 is None else backlog1 - backlog0)
    assert meta["complete"] is True and meta["summary"]["rx_dropped"] == 0
    assert run.read_bytes() == ref.read_bytes()
    assert seen > 1000                        # the flood did run while the plan streamed



def test_a_flood_before_listen_fills_no_queue(report):
    # The host's socket takes nothing between opening and listen(): a flood then (here
    # 0.2 s of it, far longer than upload leaves) neither drops a frame nor stands
    # before the frames of the run's ids. Opened with python-can's default (receive
    # all), the same sequence dropped 13,021 frames and lost heartbeats behind them.
    from cocontour.link.bus import CanBus
    flood = subprocess.Popen(["cangen", "vcan0", "-g", "0", "-i", "-I", "1", "-L", "8", "-D", "i"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    beats = subprocess.Popen(["cangen", "vcan0", "-g", "10", "-I", "701", "-L", "1", "-D", "05"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        time.sleep(0.3)
        assert flood.poll() is None and beats.poll() is None
        with CanBus("vcan0") as bus:
            time.sleep(0.2)
            bus.listen([0x701])
            got, t0 = [], time.monotonic()
            while time.monotonic() - t0 < 1.0:
                got += bus.recv_many(0.05)
            dropped = bus.dropped_frames()
    finally:
        for p in (flood, beats):
            p.kill()
            p.wait()
    assert dropped == 0
    assert got and {f.cob_id for f in got} == {0x701}
    gaps = np.diff([f.timestamp_s for f in got])
    assert len(got) >= 20 and gaps.max() < 0.5    # cangen's 10 ms heartbeats, none held behind a full queue
    report("flood before listen", heartbeats_read=len(got), largest_gap_s=round(float(gaps.max()), 4))


def test_can_utils_talk_to_the_running_nodes(tmp_path):
    cell = load_cell(None)

    def heartbeats(n: int) -> list[str]:
        """The NMT states in node 1's next n heartbeats (100 ms apart), by candump."""
        try:
            out = subprocess.run(["candump", "-L", "-n", str(n), "vcan0,701:7FF"], capture_output=True,
                                 text=True, timeout=20).stdout
        except subprocess.TimeoutExpired as err:
            out = err.stdout.decode() if isinstance(err.stdout, bytes) else (err.stdout or "")
        return [line.split("#")[1].strip()[:2] for line in out.splitlines() if "#" in line]

    # a long host-heartbeat timeout: no host heartbeat is sent in this test
    with Nodes(cell, "vcan0", DEFAULT_BINARY, extra=["--host-timeout-ms", "60000"]):
        before = heartbeats(2)
        subprocess.run(["cansend", "vcan0", "000#0101"], check=True)  # NMT start, node 1
        # After cansend returned, not during a fixed window: a loaded guest once took more
        # than the 1 s of 10 heartbeats to start cansend, and every one read 7F.
        after = heartbeats(3)
    # pre-operational before the NMT start (its boot-up, 00, may be the first frame read)
    assert set(before) <= {"00", "7F"} and before[-1] == "7F", before
    assert after and after[-1] == "05", after  # operational after it
