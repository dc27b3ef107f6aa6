"""Faults over a real SocketCAN bus, with the firmware binaries: what each does to a run.

Run through tools/vcan-run (make test-e2e does), as root inside its guest:
some tests create interfaces (vcan1 if vcan-run did not, cctest-down0).

- a node killed mid-run (kill -9): the upload finds it within three of the
  nodes' heartbeat periods, stops the other node and keeps every cycle;
- the host killed mid-run: both nodes send EMCY 0x8130 within their host
  heartbeat timeout, hold, and a new upload runs the whole plan;
- a channel that is down or missing: a clear error with the fix;
- lost setpoints (tools/lossy-relay between host and nodes): exactly the
  dropped cycles are flagged MISSED, none lost, interpolated or repeated;
- another sender's NMT start and far setpoint mid-upload (issue 15): refused;
- long runs: nothing lost and memory flat (VmRSS from /proc/PID/status).
  test_long_run (600,000 cycles, 10 min of Ts = 1 ms) exists only with
  COCONTOUR_LONG=1 (marker `long`), so a plain run neither runs nor counts
  it; CI runs test_long_run_short (20,000 cycles).

Each test writes its measured figures on one line, "measured ...", into pytest's output.
"""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cocontour.link import proto
from cocontour.files.cell_file import load_cell
import e2e_plans
from guest_kernel import backlog_drops, timer_stall_s
from cocontour.cli import main
from cocontour.upload.nodes import DEFAULT_BINARY, Nodes
from cocontour.upload.options import DEFAULT_WINDOW
from cocontour.files.planio import write_plan
from cocontour.core.acceptance import EXIT_NOT_ACCEPTED
from cocontour.core.servo import simulate

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parents[1]
RELAY = ROOT / "tools" / "lossy-relay"
QUANTUM_RAD = 5e-7
HEARTBEAT_PERIOD_S = 0.1           # the nodes' --heartbeat-ms default
HOST_TIMEOUT_S = 0.5               # the nodes' --host-timeout-ms default
CAN_FRAME = struct.Struct("=IB3x8s")
JOINTS = ("alpha_A", "beta_A", "alpha_B", "beta_B")


# --- helpers -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cell():
    return load_cell(None)


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    # made by the real CLI; by make test-e2e on the host before the guest boots (see e2e_plans.py)
    return e2e_plans.provide(tmp_path_factory.mktemp("plans"), ["coop.csv"]) / "coop.csv"


def read_run(path: Path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    cycles = [int(r["cycle"]) for r in rows]
    qs = np.array([[float(r[j]) for j in JOINTS] for r in rows]) if rows else np.empty((0, 4))
    st = np.array([[int(r["status_A"]), int(r["status_B"])] for r in rows], dtype=int).reshape(-1, 2)
    return cycles, qs, st, json.loads(path.with_suffix(".json").read_text())


def plan_qs(path: Path) -> np.ndarray:
    with open(path, newline="") as f:
        return np.array([[float(r[j]) for j in JOINTS] for r in csv.DictReader(f)])


read_log = proto.read_candump_log

# The fault tests' bus record: candump -L of vcan0 into a file. Two things make it an oracle:
# - Its socket queue is forced past the kernel's default (CAP_NET_ADMIN, the guest's root), and
#   -d puts any drop into the log. With the default 208 KiB, candump in the guest dropped 18,631
#   of an upload's 22,000 frames (its log on the shared folder). 32 MiB holds a whole upload of
#   the paper's plan unread; a smaller queue (no CAP_NET_ADMIN) would show as drops.
# - Its log lags the bus: stopped 0.5 s after an upload, with that queue, it held 1,211 of the
#   upload's 4,348 SYNCs and no drop. So the log is read up to a marker frame, once that is in
#   it (log_through).
CANDUMP_RCVBUF = 32 << 20
MARK_COB_ID = 0x6F0          # no node's and not the host's: the nodes' kernel filters drop it


def candump_to(path: Path) -> subprocess.Popen:
    """candump -L of vcan0 into path, line-buffered (stdbuf) so that it can be read mid-run."""
    with path.open("w") as f:
        return subprocess.Popen(["stdbuf", "-oL", "candump", "-d", "-r", str(CANDUMP_RCVBUF), "-L", "vcan0"],
                                stdout=f, stderr=subprocess.STDOUT)


def log_through(dump: subprocess.Popen, path: Path, timeout_s: float = 120.0) -> list[tuple[float, int, bytes]]:
    """The frames of candump's log at path up to a marker frame sent now, once candump (dump)
    has written it: candump writes in order, so these are all the frames on the bus before
    this call. Fails if candump reported a drop, a log with holes being no oracle, or exited."""
    mark = os.urandom(8)
    with raw_socket("vcan0") as s:
        send_frame(s, MARK_COB_ID, mark)
    needle = f"{MARK_COB_ID:03X}#{mark.hex().upper()}\n"
    end = time.monotonic() + timeout_s
    while needle not in (text := path.read_text()):
        assert dump.poll() is None, f"candump exited (status {dump.returncode}): {text[-500:]}"
        assert time.monotonic() < end, f"candump's log {path} lacks the marker frame sent {timeout_s} s ago"
        time.sleep(0.05)
    text = text[:text.index(needle) + len(needle)]
    drops = [line for line in text.splitlines() if "DROPCOUNT" in line]
    assert not drops, f"candump's log {path} has holes, so it cannot be checked against: {drops[:3]}"
    return proto.parse_candump_log(text)


class Upload:
    """`cocontour upload` as a child process; its stderr progress lines read as they come."""

    def __init__(self, plan: Path, run: Path, *extra: str, channel: str = "vcan0") -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "cocontour.cli", "upload", str(plan), "--channel", channel, "-o", str(run),
             *extra], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[tuple[float, str]] = []
        self.cycle = 0
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            m = re.match(r"upload: cycle (\d+)/", line)
            with self._cond:
                self.lines.append((time.monotonic(), line.rstrip("\n")))
                if m:
                    self.cycle = int(m.group(1))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_cycles(self, n: int, timeout_s: float = 300.0) -> int:
        """Block until a progress line says at least n cycles went out; return that count."""
        with self._cond:
            ok = self._cond.wait_for(lambda: self.cycle >= n or self.proc.poll() is not None, timeout_s)
        assert ok and self.cycle >= n, f"the upload did not reach cycle {n}: {self.stderr()}"
        return self.cycle

    def finish(self, timeout_s: float = 900.0) -> tuple[int, str, str]:
        """Wait for the exit: (status, stdout, stderr). Not communicate(): it would read stderr too."""
        out = self.proc.stdout.read()             # until the process closes it, i.e. exits
        self.proc.wait(timeout=timeout_s)
        self._reader.join(timeout=30)
        return self.proc.returncode, out, self.stderr()

    def stderr(self) -> str:
        with self._cond:
            return "\n".join(line for _, line in self.lines)


def raw_socket(channel: str, timeout_s: float = 2.0) -> socket.socket:
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.bind((channel,))
    s.settimeout(timeout_s)
    return s


def next_frame(s: socket.socket, cob_id: int, deadline_s: float) -> bytes:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        can_id, length, data = CAN_FRAME.unpack(s.recv(CAN_FRAME.size))
        if can_id == cob_id:
            return data[:length]
    raise AssertionError(f"no frame 0x{cob_id:03X} within {deadline_s} s")


def send_frame(s: socket.socket, cob_id: int, data: bytes) -> None:
    s.send(CAN_FRAME.pack(cob_id, len(data), data.ljust(8, b"\0")))


def ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


def interface_up(name: str) -> bool:
    return "UP" in re.findall(r"<([^>]*)>", ip("link", "show", "dev", name).stdout + "<>")[0].split(",")


@pytest.fixture(scope="module")
def vcan1():
    """A second vcan interface for the host side of the relay: vcan-run's, or made here (as root)."""
    name, made = "vcan1", False
    if ip("link", "show", "dev", name).returncode != 0:
        r = ip("link", "add", "dev", name, "type", "vcan")
        if r.returncode != 0:
            pytest.fail(f"needs a second vcan interface {name}: run through "
                        f"`tools/vcan-run --channels vcan0,vcan1 -- ...` ({r.stderr.strip()})")
        made = True
    if not interface_up(name):
        assert ip("link", "set", "up", "dev", name).returncode == 0, f"cannot bring {name} up"
    yield name
    if made:
        ip("link", "del", "dev", name)


# Through the relay every node frame takes a hop through a Python process, which the
# guest may not schedule for a while; these tests are not about finding a dead node.
RELAYED = ("--node-timeout", "1")


class Relay:
    """tools/lossy-relay as a child process, host side on `host`, nodes on `nodes`."""

    def __init__(self, host: str, nodes: str, drop: float, seed: int, record: Path,
                 only_node: int | None = None) -> None:
        self.record = record
        only = [] if only_node is None else ["--only-node", str(only_node)]
        self.proc = subprocess.Popen(
            [sys.executable, str(RELAY), "--host", host, "--nodes", nodes, "--drop-setpoints", str(drop),
             "--seed", str(seed), "--record", str(record), *only],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        first = self.proc.stderr.readline()
        assert first.startswith("lossy-relay: forwarding"), first + self.proc.stderr.read()

    def stop(self) -> tuple[int, str, list[dict]]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        _, err = self.proc.communicate(timeout=30)
        drops = [json.loads(line) for line in self.record.read_text().splitlines()]
        return self.proc.returncode, err, drops


WINDOW = DEFAULT_WINDOW      # lockstep cycles in flight: their feedback may be missing when a run stops


def trailing_lost(status: np.ndarray) -> int:
    """How many cycles at the end of a run have no feedback (-1), with none missing before."""
    lost = np.flatnonzero(status == -1)
    n = 0
    while n < len(lost) and lost[len(lost) - 1 - n] == len(status) - 1 - n:
        n += 1
    assert n == len(lost), f"feedback missing before the last cycles: {lost[:10]}"
    return n


def held_setpoints(qs: np.ndarray, missed: np.ndarray) -> np.ndarray:
    """The setpoints a node applied: where missed[k], the last applied one is held (MISSED)."""
    out = qs.copy()
    for k in np.flatnonzero(missed):
        if k > 0:
            out[k] = out[k - 1]
    return out


# --- a node killed mid-run ---------------------------------------------------------------

MAX_MISSED = 20                    # the nodes' --max-missed default


def test_a_node_without_setpoints_stops_after_max_missed_and_the_host_says_why(plan, cell, vcan1, tmp_path,
                                                                             capsys, report):
    """Every setpoint of node 2 lost: after 20 SYNCs in a row it goes to quick stop (EMCY 0x8250)."""
    run, log = tmp_path / "run.csv", tmp_path / "run.log"
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path) as nodes:
        relay = Relay(vcan1, "vcan0", 1.0, 1, tmp_path / "drops.jsonl", only_node=2)
        try:
            code = main(["upload", str(plan), "--channel", vcan1, "-o", str(run), "--log", str(log), *RELAYED])
        finally:
            rcode, _, drops = relay.stop()
        statuses = nodes.stop()
    assert rcode == 0 and statuses == {1: 0, 2: 0}, nodes.stderr
    message = capsys.readouterr().err.splitlines()[-1]
    assert code == 1, message
    assert message.startswith("error: node 2 (robot B) reported FAULT (quick stop)") and "--max-missed" in message
    assert "setpoint timeout" in nodes.stderr[2], nodes.stderr[2]
    cycles, qs, st, meta = read_run(run)
    assert meta["complete"] is False and meta["reason"] == "node_fault"
    assert cycles == list(range(len(cycles)))                                  # nothing lost on the host
    # node 1 followed throughout; its feedback of the last cycles (the window in flight) may
    # still be missing when node 2's FAULT stops the run (-1, as in the node-kill test)
    in_flight = trailing_lost(st[:, 0])
    assert in_flight <= WINDOW and np.all(st[: len(st) - in_flight, 0] == 0)
    fault = np.flatnonzero(st[:, 1] & proto.StatusBit.FAULT)
    assert np.all(st[:MAX_MISSED - 1, 1] == proto.StatusBit.MISSED)          # held, said so, went on
    assert fault.size and fault[0] == MAX_MISSED - 1                          # the 20th SYNC in a row
    emcy = [proto.decode(cob, d) for _, cob, d in read_log(log) if cob == proto.emcy_cob_id(2)]
    assert any(e.code == 0x8250 for e in emcy)
    report("setpoint timeout", dropped=len(drops), fault_at_cycle=int(fault[0]), cycles_kept=len(cycles),
           error=message[:120])
    # holding: node 2 never moved from where its reset left it (it never latched a setpoint)
    assert np.all(np.ptp(qs[: fault[0] + 1, 2:], axis=0) == 0)


def test_a_killed_node_is_found_within_three_heartbeats_and_the_run_kept(plan, cell, tmp_path, report):
    run, log = tmp_path / "run.csv", tmp_path / "run.log"
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path) as nodes:
        up = Upload(plan, run, "--log", str(log))
        at = up.wait_cycles(200)
        t_kill = time.time()
        nodes.kill(2)
        code, out, err = up.finish()
        listen = raw_socket("vcan0")
        state_1 = next_frame(listen, proto.heartbeat_cob_id(1), 1.0)[0]   # node 1 after the run
        listen.close()
        statuses = nodes.stop()
    assert statuses[2] == -signal.SIGKILL and statuses[1] == 0
    assert code == 1, out + err
    assert err.splitlines()[-1].startswith("error: node 2 (robot B) lost: nothing of it (heartbeat 0x702, "
                                           "feedback) for 0.2 s on vcan0"), err
    assert "node 1 (robot A) was stopped (NMT stop)" in err
    assert state_1 == proto.NmtState.STOPPED

    frames = read_log(log)
    stop_1 = [t for t, cob, d in frames if cob == 0 and d == bytes((proto.NmtCommand.STOP, 1))]
    node_2 = [t for t, cob, _ in frames if cob & 0x7F == 2 and cob >> 7 in (1, 3, 5, 14)]
    assert len(stop_1) == 1
    after_last_frame = stop_1[0] - node_2[-1]
    after_kill = stop_1[0] - t_kill
    # Within three heartbeat periods of the machine's running time: a guest that did not run
    # (its own timer's host heartbeats came late, as the host's socket timestamped them) gives
    # the watch that much more, as the watch itself does (upload/watch.py, MIN_HOST_BEATS).
    beats = [t for t, cob, _ in frames if cob == proto.HOST_HEARTBEAT_COB_ID]
    stalled = timer_stall_s(beats, min(node_2[-1], t_kill), stop_1[0], proto.HOST_HEARTBEAT_PERIOD_S)
    report("node kill", cycles_before_kill=at, detection_after_kill_s=round(after_kill, 3),
           detection_after_last_frame_of_node_s=round(after_last_frame, 3), guest_timer_stalled_s=round(stalled, 3))
    assert after_kill <= 3 * HEARTBEAT_PERIOD_S + stalled and after_last_frame <= 3 * HEARTBEAT_PERIOD_S + stalled

    cycles, qs, st, meta = read_run(run)
    assert meta["complete"] is False and meta["reason"] == "node_lost"
    assert meta["error"].startswith("node 2 (robot B) lost") and meta["cycles"] == len(cycles)
    assert cycles == list(range(len(cycles))) and len(cycles) >= at          # every cycle sent, once
    assert np.all(st[:, 0] == 0)
    in_flight = trailing_lost(st[:, 1])                                          # only those in flight
    assert 1 <= in_flight <= WINDOW and np.all(st[: len(st) - in_flight, 1] == 0)
    feedback_2 = sum(1 for _, cob, _ in frames if cob == proto.feedback_cob_id(2))
    assert feedback_2 == len(cycles) - in_flight
    ref = simulate(plan_qs(plan)[: len(cycles)], cell.kp_1_s, cell.kv_1_s, cell.ts_s)
    assert np.max(np.abs(qs[:, :2] - ref[:, :2])) <= QUANTUM_RAD
    kept = len(cycles) - in_flight
    assert np.max(np.abs(qs[:kept, 2:] - ref[:kept, 2:])) <= QUANTUM_RAD and np.all(np.isnan(qs[kept:, 2:]))


# --- the host killed mid-run ---------------------------------------------------------------

def test_a_killed_host_leaves_both_nodes_holding_and_a_new_upload_recovers(plan, cell, tmp_path, report):
    run1, run2, dump_path = tmp_path / "run1.csv", tmp_path / "run2.csv", tmp_path / "dump.log"
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path) as nodes:
        dump = candump_to(dump_path)
        try:
            time.sleep(0.3)
            up = Upload(plan, run1)
            up.wait_cycles(200)
            up.proc.send_signal(signal.SIGKILL)
            t_kill = time.time()
            code, _, _ = up.finish()
            time.sleep(HOST_TIMEOUT_S + 0.7)
            # Both nodes are in FAULT now. Hold: node 1 ignores a setpoint 0.5 rad away.
            time.sleep(0.2)
            frames = log_through(dump, dump_path)   # its last SYNC is the last the nodes saw
            syncs = [d[0] for _, cob, d in frames if cob == proto.SYNC_COB_ID]
            last_sp = [proto.decode(cob, d) for _, cob, d in frames if cob == proto.setpoint_cob_id(1)][-1]
            s = raw_socket("vcan0")
            c = syncs[-1]
            fbs = []
            for _ in range(10):
                c = c % proto.SYNC_COUNTER_MAX + 1
                far = proto.Setpoint(1, last_sp.joint1_raw + 1_000_000, last_sp.joint2_raw, c)
                send_frame(s, *proto.encode(far))
                send_frame(s, *proto.encode(proto.Sync(c)))
                fbs.append(proto.decode(proto.feedback_cob_id(1), next_frame(s, proto.feedback_cob_id(1), 2.0)))
            s.close()
            assert main(["upload", str(plan), "-o", str(run2)]) == 0        # a new host: the whole plan
            frames = log_through(dump, dump_path)   # all: its last host heartbeat is the bus's
        finally:
            dump.send_signal(signal.SIGINT)
            dump.wait(timeout=10)
        statuses = nodes.stop()
    assert code == -signal.SIGKILL and statuses == {1: 0, 2: 0}
    assert not run1.exists()                      # nothing renamed into place by a killed upload
    hb = [t for t, cob, _ in frames if cob == proto.HOST_HEARTBEAT_COB_ID and t < t_kill + 1.0]
    t_hb = max(t for t in hb if t <= t_kill + 0.05)
    emcy = {}
    for t, cob, d in frames:
        if t > t_hb and cob in (proto.emcy_cob_id(1), proto.emcy_cob_id(2)) and cob & 0x7F not in emcy:
            e = proto.decode(cob, d)
            if e.code == 0x8130:
                emcy[e.node] = t - t_hb
    report("host kill", emcy_after_last_host_heartbeat_s={n: round(v, 3) for n, v in sorted(emcy.items())},
           last_host_heartbeat_before_kill_s=round(t_kill - t_hb, 3))
    assert set(emcy) == {1, 2}
    for dt in emcy.values():
        assert HOST_TIMEOUT_S <= dt <= HOST_TIMEOUT_S + 0.15
    assert not any(cob in (0x081, 0x082) and d[:2] == b"\x50\x82" for t, cob, d in frames if t_kill < t < t_kill + 2)
    # holding: FAULT in every feedback, and the servo stays at the last setpoint it applied
    assert all(fb.status & proto.StatusBit.FAULT for fb in fbs)
    # (with a compensated plan the servo still moves when it is stopped, so it need not close
    # in on the held setpoint monotonically: only "near it, not 0.5 rad away" is checked)
    assert abs(fbs[-1].joint1_raw - last_sp.joint1_raw) < 10_000             # 5 mrad, not 0.5 rad
    cycles, _, st, meta = read_run(run2)
    assert meta["complete"] is True and cycles == list(range(len(plan_qs(plan)))) and np.all(st == 0)


def test_a_rogue_nmt_start_and_a_far_setpoint_mid_upload_are_refused(cell, tmp_path, report):
    """Issue 15: during a lockstep upload another sender sends NMT start to node 1, a setpoint
    50 mrad from the joint with a correct CRC and the next SYNC itself (the start used to restart
    the counter rule). The node keeps what it knows of its servo's motion over the start, so it
    refuses the setpoint (EMCY 0xFF01, LIMIT in its feedback to that SYNC) and its joint never
    takes the step (it accelerated at 89 rad/s^2 before); the host reads the NMT command, a frame
    only it may send, and stops the run naming another master. Node 2 is paused for 30 ms so that
    the host cannot send that SYNC's setpoint first. A short synthetic plan keeps the wall time down."""
    plan, run, dump_path = tmp_path / "plan.csv", tmp_path / "run.csv", tmp_path / "dump.log"
    n = 20_000            # the run stops at the attack; a short plan could end before it
    synthetic_plan(plan, cell, n)
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path) as nodes:
        dump = candump_to(dump_path)
        try:
            time.sleep(0.3)
            # strict lockstep: nothing in flight after a SYNC; node 2's pause (tens of ms, more
            # in a busy guest) is not a lost node here
            up = Upload(plan, run, "--window", "1", "--node-timeout", "2", "--timeout", "5")
            up.wait_cycles(100)
            s = raw_socket("vcan0", timeout_s=0.05)
            sp, c = None, None

            def read_all() -> None:      # the last setpoint of node 1 and the last SYNC counter
                nonlocal sp, c
                try:
                    while True:
                        can_id, length, data = CAN_FRAME.unpack(s.recv(CAN_FRAME.size))
                        if can_id == proto.setpoint_cob_id(1):
                            sp = proto.decode(can_id, data[:length])
                        elif can_id == proto.SYNC_COB_ID:
                            c = data[0]
                except socket.timeout:
                    pass

            # both on the bus since this socket opened, before node 2 stops: else its pause
            # could catch a cycle sent just before, and the bus would be quiet from the start
            deadline = time.monotonic() + 10.0
            while (sp is None or c is None) and time.monotonic() < deadline:
                try:
                    can_id, length, data = CAN_FRAME.unpack(s.recv(CAN_FRAME.size))
                except socket.timeout:
                    continue
                if can_id == proto.setpoint_cob_id(1):
                    sp = proto.decode(can_id, data[:length])
                elif can_id == proto.SYNC_COB_ID:
                    c = data[0]
            assert sp is not None and c is not None, f"no setpoint or SYNC on the bus at cycle {up.cycle} of {n}"
            t_attack, at_cycle = time.time(), up.cycle
            # Node 2 paused: the host waits for its feedback, so no SYNC comes and the next
            # one's setpoint is not sent yet; the rogue's frames come first, for that SYNC.
            # (read_all returns at the first 50 ms without a frame: only once the bus is quiet.)
            # The host is paused too while the rogue sends: it would otherwise read the NMT start
            # and stop node 1 (NMT stop) before the far setpoint reached it, and the node's own
            # refusal, which this test is about, would never be asked for.
            nodes.procs[2].send_signal(signal.SIGSTOP)
            try:
                time.sleep(0.03)
                read_all()
                assert up.proc.poll() is None, "the upload ended before the attack"
                assert sp is not None and c is not None
                counter = c % proto.SYNC_COUNTER_MAX + 1
                far = proto.Setpoint(1, sp.joint1_raw + 100_000, sp.joint2_raw, counter)
                up.proc.send_signal(signal.SIGSTOP)
                try:
                    send_frame(s, *proto.encode(proto.Nmt(proto.NmtCommand.START, 1)))
                    send_frame(s, *proto.encode(far))
                    send_frame(s, *proto.encode(proto.Sync(counter)))
                    time.sleep(0.05)                 # node 1 handles the three before the host wakes
                finally:
                    up.proc.send_signal(signal.SIGCONT)
                time.sleep(0.01)
            finally:
                nodes.procs[2].send_signal(signal.SIGCONT)
            s.close()
            code, out, err = up.finish()
            whole = log_through(dump, dump_path)  # all: consecutive feedback
        finally:
            dump.send_signal(signal.SIGINT)
            dump.wait(timeout=10)
        statuses = nodes.stop()
    assert code == 1 and statuses == {1: 0, 2: 0}, (err.splitlines()[-3:], out.splitlines()[:12], nodes.stderr)
    assert "another master is on vcan0: it sent NMT (0x000#0101)" in err, (err[-1000:], out[-2000:])
    _, _, _, meta = read_run(run)
    assert meta["complete"] is False and meta["accepted"] is False and meta["reason"] == "foreign_nmt"
    frames = [(t, cob, d) for t, cob, d in whole if t >= t_attack - 0.05]
    emcy = [proto.decode(cob, d) for t, cob, d in frames if cob == proto.emcy_cob_id(1)]
    fbs = [proto.decode(cob, d) for t, cob, d in whole if cob == proto.feedback_cob_id(1)]
    answer = [fb for fb in fbs if fb.cycle == proto.feedback_cycle(counter)]
    # the joint's motion: second differences of node 1's feedback over the whole run (the
    # synthetic plan's are 2e-8 rad, the feedback quantum's up to 1e-6 rad; the step 9e-5 rad)
    ys = np.array([(fb.joint1_raw, fb.joint2_raw) for fb in fbs], dtype=float) / proto.RAW_PER_RAD
    d2 = np.abs(np.diff(ys, n=2, axis=0))
    report("rogue NMT start", attack_from_cycle=at_cycle, counter=counter, emcy=[hex(e.code) for e in emcy],
           max_second_difference_rad=float(d2.max()),
           max_acceleration_rad_s2=round(float(d2.max()) / cell.ts_s ** 2, 2))
    assert any(e.code == 0xFF01 and e.joint == 0 for e in emcy), (emcy, nodes.stderr)
    assert any(fb.status & proto.StatusBit.LIMIT for fb in answer), answer[-3:]
    assert not any(cob == proto.emcy_cob_id(2) and d[:2] == b"\x01\xff" for t, cob, d in frames)   # node 2: no limit
    assert d2.max() <= 10 * QUANTUM_RAD                                 # 5 rad/s^2 at Ts, not 89


def start_line(nodes: Nodes, node_id: int, timeout_s: float = 30.0) -> str:
    """A node's start line, waited for until it is whole: its kernel filter is set by then."""
    deadline = time.monotonic() + timeout_s
    while not (m := re.search(rf"^cocontour-node: node {node_id} on vcan0: .*\n", nodes.log_path(node_id).read_text(),
                              re.M)):
        assert time.monotonic() < deadline, f"node {node_id} printed no start line within {timeout_s:g} s"
        time.sleep(0.05)
    return m.group(0).rstrip("\n")


def test_a_node_says_how_many_frames_its_full_receive_queue_dropped(cell, tmp_path, report):
    """A stopped node's socket queue overflows under a burst of SYNCs; running again, its summary
    counts the kernel's drops (SO_RXQ_OVFL). Oracle: once node 1's kernel filter is set (its
    start line), it passes only frames this test sends (no host runs, node 2's frames are not
    for it), so every one sent is received (rx) or dropped, exactly. Frames of node 2 that came
    before the filter are in rx as foreign; a frame the guest's input backlog dropped reaches
    no socket, so at most those go uncounted."""
    sent = 5_000
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path) as nodes:
        start_line(nodes, 1)
        backlog0 = backlog_drops()
        nodes.procs[1].send_signal(signal.SIGSTOP)
        try:
            with raw_socket("vcan0") as s:
                for k in range(sent - 1):
                    send_frame(s, *proto.encode(proto.Sync(k % proto.SYNC_COUNTER_MAX + 1)))
                    if k % 100 == 99:
                        time.sleep(0.002)         # paced: the input backlog holds 1,000
        finally:
            nodes.procs[1].send_signal(signal.SIGCONT)
        time.sleep(0.5)
        with raw_socket("vcan0") as s:            # the kernel reports drops with the next frame queued
            send_frame(s, *proto.encode(proto.Sync(1)))
        time.sleep(0.5)
        backlog1 = backlog_drops()
        statuses = nodes.stop()
    assert statuses == {1: 0, 2: 0}, nodes.stderr
    summary = nodes.stderr[1]
    counts = {}
    for name, pattern in (("rx", r" rx (\d+):"), ("foreign", r"foreign (\d+)"), ("drops", r"rx queue drops (\d+)")):
        m = re.search(pattern, summary)
        assert m, f"no '{pattern}' in node 1's summary: {summary}"
        counts[name] = int(m.group(1))
    lost = backlog1 - backlog0 if backlog0 is not None and backlog1 is not None else 0
    report("full receive queue", sent=sent, backlog_drops=lost, **counts)
    assert counts["drops"] > 0, summary
    assert sent - lost <= counts["rx"] - counts["foreign"] + counts["drops"] <= sent, summary


def start_line_and_cpus(nodes: Nodes, node_id: int) -> tuple[str, set[int]]:
    """A node's start line (waited for, whole) and the CPUs the kernel lets it run on."""
    return start_line(nodes, node_id), os.sched_getaffinity(nodes.procs[node_id].pid)


def test_a_node_keeps_to_one_cpu_only_with_pin_cpu(cell, tmp_path, report):
    """With --pin-cpu a node sends every frame from one CPU, so that on vcan (which queues a
    frame on the sending CPU) its frames reach the bus in the order sent (port.h,
    port_pin_cpu()); without it the kernel may move it. Oracle: the kernel's own record of
    each node's CPU set (sched_getaffinity of its pid) against the CPU its start line names."""
    allowed = os.sched_getaffinity(0)
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path / "free") as nodes:
        for node_id in (1, 2):
            line, kernel_says = start_line_and_cpus(nodes, node_id)
            assert line.endswith(", any CPU") or line.endswith(", any CPU (no CAN FD reception)"), line
            assert kernel_says == allowed, (node_id, kernel_says, allowed)
        assert nodes.stop() == {1: 0, 2: 0}, nodes.stderr
    cpus: dict[int, int] = {}
    with Nodes(cell, "vcan0", DEFAULT_BINARY, extra=["--pin-cpu"], log_dir=tmp_path / "pinned") as nodes:
        for node_id in (1, 2):
            line, kernel_says = start_line_and_cpus(nodes, node_id)
            m = re.search(r", on CPU (\d+)", line)
            assert m, line
            cpus[node_id] = int(m.group(1))
            assert kernel_says == {cpus[node_id]} and cpus[node_id] in allowed, (line, kernel_says, allowed)
        assert nodes.stop() == {1: 0, 2: 0}, nodes.stderr
    report("node cpus", pinned=cpus, allowed=sorted(allowed))


def test_a_second_device_with_node_2s_id_stops_the_upload_naming_it(cell, tmp_path, report):
    """Issue 15: mid-upload another device with node id 2 starts sending only heartbeats
    (0x702#05, operational, every 100 ms, as a drive that is not in this run would): no frame
    the host alone may send, no feedback. One node sends one heartbeat a period, so the host
    stops the run naming a duplicate node id, and both real nodes keep running."""
    plan, run = tmp_path / "plan.csv", tmp_path / "run.csv"
    synthetic_plan(plan, cell, 20_000)
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path) as nodes:
        up = Upload(plan, run)
        at = up.wait_cycles(200)
        stop = threading.Event()
        s = raw_socket("vcan0")
        t_first = time.time()

        def beat() -> None:
            while not stop.is_set():
                send_frame(s, proto.heartbeat_cob_id(2), bytes((proto.NmtState.OPERATIONAL,)))
                stop.wait(HEARTBEAT_PERIOD_S)

        beater = threading.Thread(target=beat, daemon=True)
        beater.start()
        try:
            code, out, err = up.finish()
            t_end = time.time()
        finally:
            stop.set()
            beater.join(timeout=2)
            s.close()
        statuses = nodes.stop()
    assert code == 1 and statuses == {1: 0, 2: 0}, (err.splitlines()[-3:], nodes.stderr)
    assert "another device on the bus uses node id 2 (a duplicate node id)" in err.splitlines()[-1], err[-1000:]
    _, _, _, meta = read_run(run)
    assert meta["complete"] is False and meta["accepted"] is False and meta["reason"] == "duplicate_node_id"
    assert meta["cycles"] < 20_000
    report("duplicate node id (heartbeats only)", from_cycle=at, stopped_at_cycle=meta["cycles"],
           upload_end_after_first_duplicate_heartbeat_s=round(t_end - t_first, 2))


# --- a channel that is down or missing --------------------------------------------------

def test_a_down_channel_is_refused_with_the_command_that_brings_it_up(plan, tmp_path, capsys, report):
    name = "cctest-down0"
    ip("link", "del", "dev", name)
    assert ip("link", "add", "dev", name, "type", "vcan").returncode == 0
    try:
        assert ip("link", "set", "up", "dev", name).returncode == 0
        assert ip("link", "set", "down", "dev", name).returncode == 0
        assert main(["upload", str(plan), "--channel", name, "-o", str(tmp_path / "run.csv")]) == 1
    finally:
        ip("link", "del", "dev", name)
    err = capsys.readouterr().err
    report("channel down", message=err.strip())
    assert err.startswith(f"error: CAN channel {name} exists but is down") and "Traceback" not in err
    assert f"sudo ip link set up {name}" in err
    assert list(tmp_path.iterdir()) == []


def test_a_missing_channel_gives_the_commands_that_create_it(plan, tmp_path, capsys, report):
    assert main(["upload", str(plan), "--channel", "cctest-none0", "-o", str(tmp_path / "run.csv")]) == 1
    err = capsys.readouterr().err
    report("channel missing", message=err.strip())
    assert err.startswith("error: cannot open CAN channel cctest-none0: no such network interface")
    assert "sudo modprobe vcan; sudo ip link add dev cctest-none0 type vcan; sudo ip link set up cctest-none0" in err
    assert list(tmp_path.iterdir()) == []


def test_a_channel_going_down_mid_run_stops_it_with_the_fix(plan, cell, vcan1, tmp_path, report):
    run = tmp_path / "run.csv"
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path):
        relay = Relay(vcan1, "vcan0", 0.0, 1, tmp_path / "drops.jsonl")
        try:
            up = Upload(plan, run, *RELAYED, channel=vcan1)
            up.wait_cycles(200)
            assert ip("link", "set", "down", "dev", vcan1).returncode == 0
            code, _, err = up.finish()
        finally:
            ip("link", "set", "up", "dev", vcan1)
            relay.stop()
    assert code == 1
    last = err.splitlines()[-1]
    report("channel down mid-run", message=last)
    assert last.startswith("error: cannot ") and f"sudo ip link set up {vcan1}" in last, err
    cycles, _, _, meta = read_run(run)
    assert meta["complete"] is False and cycles == list(range(len(cycles))) and len(cycles) >= 200


# --- lost setpoints ------------------------------------------------------------------------

def test_one_percent_lost_setpoints_are_each_flagged_and_nothing_else(plan, cell, vcan1, tmp_path, capsys, report):
    run, log = tmp_path / "run.csv", tmp_path / "run.log"
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path) as nodes:
        relay = Relay(vcan1, "vcan0", 0.01, 7, tmp_path / "drops.jsonl")
        try:
            code = main(["upload", str(plan), "--channel", vcan1, "-o", str(run), "--log", str(log), *RELAYED])
        finally:
            rcode, rerr, drops = relay.stop()
        statuses = nodes.stop()
    out, err = capsys.readouterr()
    if code not in (0, EXIT_NOT_ACCEPTED):
        print(out, err[-3000:])
    # exit 3 where a held setpoint moved the servo by more than the band (checked below)
    assert code in (0, EXIT_NOT_ACCEPTED) and rcode == 0 and statuses == {1: 0, 2: 0}, \
        (err.splitlines()[-1:], rerr, nodes.stderr)
    cycles, qs, st, meta = read_run(run)
    n = len(plan_qs(plan))
    assert meta["complete"] is True and cycles == list(range(n))             # none lost or repeated
    assert np.all(st >= 0) and np.all((st & ~proto.StatusBit.MISSED) == 0)   # only MISSED, no -1
    dropped = {node: sorted(d["cycle"] for d in drops if d["node"] == node) for node in (1, 2)}
    report("1 % setpoint loss", setpoints=2 * n, dropped={k: len(v) for k, v in dropped.items()},
           relay=rerr.strip().splitlines()[-1])
    assert 0.005 * n <= len(dropped[1]) <= 0.02 * n and 0.005 * n <= len(dropped[2]) <= 0.02 * n
    for slot, node in enumerate((1, 2)):
        assert np.flatnonzero(st[:, slot] & proto.StatusBit.MISSED).tolist() == dropped[node]
        assert meta["summary"]["status_flags"][f"node_{node}"]["MISSED"] == len(dropped[node])
        assert meta["summary"]["flagged_cycles"][f"node_{node}"]["MISSED"] == dropped[node]
    assert meta["summary"]["cycles_lost"] == 0
    assert "    MISSED at cycles " + ", ".join(map(str, dropped[1][:10])) in out
    # The feedback is the servo driven by what each node applied: the plan, with the last
    # setpoint held wherever one was dropped (no interpolation, no repeat on the host).
    held = plan_qs(plan)
    held[:, :2] = held_setpoints(held[:, :2], st[:, 0] & proto.StatusBit.MISSED)
    held[:, 2:] = held_setpoints(held[:, 2:], st[:, 1] & proto.StatusBit.MISSED)
    assert np.max(np.abs(qs - simulate(held, cell.kp_1_s, cell.kv_1_s, cell.ts_s))) <= QUANTUM_RAD
    # ...so the run is not quite the plan's motion: the acceptance measured how far, against
    # the reference of the plan as sent (the test's own figure: the held servo's deviation)
    ref = simulate(np.rint(plan_qs(plan) / QUANTUM_RAD) * QUANTUM_RAD, cell.kp_1_s, cell.kv_1_s, cell.ts_s)
    want = np.max(np.abs(simulate(held, cell.kp_1_s, cell.kv_1_s, cell.ts_s) - ref))
    band = meta["acceptance"]["servo_band"]
    assert abs(band["deviation_max_rad"] - want) <= QUANTUM_RAD, (band, want)
    assert meta["accepted"] is (code == 0) is (band["deviation_max_rad"] <= QUANTUM_RAD)
    report("1 % setpoint loss: acceptance", deviation_max_rad=band["deviation_max_rad"], accepted=meta["accepted"])
    # the relay's record names the frames the host sent for those cycles (its log is on vcan1)
    sent = {}
    k = 0
    for _, cob, d in read_log(log):
        if cob in (0x201, 0x202):
            sent[(k, cob - 0x200)] = d
        elif cob == proto.SYNC_COB_ID:
            k += 1
    assert len(sent) == 2 * n
    assert all(sent[(d["cycle"], d["node"])].hex() == d["data"] for d in drops)


# --- long runs: nothing lost, memory flat ----------------------------------------------------

def synthetic_plan(path: Path, cell, n: int) -> None:
    """n cycles of a slow 1 - cos motion of every joint from the cell's start, at rest at t = 0."""
    t = np.arange(n) * cell.ts_s
    w = 2 * np.pi / 10.0                           # a 10 s period: 0.02 rad/s^2 peak, far within limits
    qs = np.array(cell.start_q_rad) + 0.05 * (1 - np.cos(w * t))[:, None] * np.array([1.0, -1.0, 0.5, -0.5])
    write_plan(path, t, qs, {"format": "cocontour-plan/1", "cell": cell.to_dict(), "method": "synthetic"})


def vm_kb(pid: int) -> tuple[int, int] | None:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    rss, hwm = re.search(r"VmRSS:\s+(\d+) kB", text), re.search(r"VmHWM:\s+(\d+) kB", text)
    if rss is None or hwm is None:
        return None                 # a zombie: exited, not yet reaped
    return int(rss.group(1)), int(hwm.group(1))


def long_run(cell, tmp_path: Path, n: int, report) -> dict:
    plan, run = tmp_path / "long.csv", tmp_path / "run.csv"
    synthetic_plan(plan, cell, n)
    samples: list[tuple[int, dict[str, tuple[int, int]]]] = []     # (cycle, {who: (rss, hwm)})
    # Not a test of fault detection (the tests above are): over minutes, a loaded guest
    # may not schedule a process for the 0.2 s / 0.5 s the timeouts allow.
    with Nodes(cell, "vcan0", DEFAULT_BINARY, log_dir=tmp_path, extra=["--host-timeout-ms", "3000"]) as nodes:
        up = Upload(plan, run, "--node-timeout", "2", "--host-timeout-ms", "3000")   # the nodes' 0x1016:1
        pids = {"host": up.proc.pid, "node 1": nodes.procs[1].pid, "node 2": nodes.procs[2].pid}
        drops_before = backlog_drops()
        t0 = time.monotonic()
        while up.proc.poll() is None:
            got = {who: vm_kb(pid) for who, pid in pids.items()}
            if all(got.values()):
                samples.append((up.cycle, got))      # type: ignore[arg-type]
            time.sleep(0.5)
        wall = time.monotonic() - t0
        code, out, err = up.finish()
        statuses = nodes.stop()
    drops = {"backlog_drops_before": drops_before, "backlog_drops_after": backlog_drops()}
    # a failure says what the kernel and the nodes saw (their summaries count SYNC gaps)
    seen = "\n".join([str(drops)] + [(tmp_path / f"node{i}.log").read_text()[-600:] for i in (1, 2)
                                      if (tmp_path / f"node{i}.log").exists()])
    assert code == 0 and statuses == {1: 0, 2: 0}, err + "\n" + seen
    cycles, _, st, meta = read_run(run)
    flagged = {int(c): tuple(int(v) for v in s) for c, s in zip(cycles, st) if np.any(s != 0)}
    assert meta["complete"] is True and cycles == list(range(n)) and not flagged, \
        f"cycles with a status flag (cycle: node 1, node 2) {dict(list(flagged.items())[:8])}\n{seen}"  # nothing lost
    assert meta["summary"]["cycles_lost"] == 0
    quarter = [s for c, s in samples if c >= n // 4]
    assert len(quarter) >= 4, "too few memory samples after 25 % of the run"
    growth = {}
    for who in pids:
        rss = [s[who][0] for s in quarter]
        growth[who] = {"rss_at_25%_kB": rss[0], "rss_max_after_kB": max(rss),
                       "hwm_growth_kB": quarter[-1][who][1] - quarter[0][who][1]}
    report(f"long run of {n} cycles", wall_s=round(wall, 1), cycles_per_s=round(n / wall, 1), memory=growth, **drops)
    return growth


def check_flat(growth: dict, host_kb: int, node_kb: int) -> None:
    for who, g in growth.items():
        limit = host_kb if who == "host" else node_kb
        assert g["rss_max_after_kB"] - g["rss_at_25%_kB"] <= limit, (who, g)
        assert g["hwm_growth_kB"] <= limit, (who, g)


def test_long_run_short(cell, tmp_path, report):
    """What CI runs: 20,000 cycles (20 s of Ts = 1 ms) in lockstep."""
    check_flat(long_run(cell, tmp_path, 20_000, report), host_kb=2048, node_kb=256)


if os.environ.get("COCONTOUR_LONG") == "1":
    @pytest.mark.long
    def test_long_run(cell, tmp_path, report):
        """600,000 cycles (10 min of Ts = 1 ms) in lockstep: a benchmark, not in CI.

        COCONTOUR_LONG_CYCLES=N runs N cycles instead (the guest does about 150 a second).
        """
        n = int(os.environ.get("COCONTOUR_LONG_CYCLES", "600000"))
        check_flat(long_run(cell, tmp_path, n, report), host_kb=4096, node_kb=256)
