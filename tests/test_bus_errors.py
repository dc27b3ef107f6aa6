"""bus.py's errors, its candump log, and upload's streaming logic.

The streaming tests run upload's functions against FakeNodes, a mock bus
object defined here that plays both nodes (apply the setpoint at SYNC, answer
with feedback). It is a unit-test double only: no python-can interface
(virtual, udp_multicast) stands in for a real bus anywhere. End-to-end tests
over vcan run the real firmware through tools/vcan-run.
"""

from __future__ import annotations

import argparse
import errno
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from cocontour.link import bus as busmod
from cocontour.link import cia402
from cocontour.link import proto
from cocontour.upload.collector import Collector, WINDOW
from cocontour.upload.options import add_arguments
from cocontour.upload.record import AchievedMetrics, feedback_accel_stride, ROW_CHUNK
from cocontour.upload.setpoints import build_setpoints
from cocontour.upload.stops import FeedbackTimeout, NodeFault, NodeLost, NodeReset
from cocontour.upload.stream import Progress, stream_lockstep, stream_realtime
from cocontour.upload.summary import bus_load, nominal_bus_load, print_summary, summary
from cocontour.upload.watch import NodeWatch, start_nodes, wait_for_nodes
from cocontour.upload import run as upload_run
from cocontour.core.errors import BusError, InputError
from cocontour.files.planio import read_run

CREATE = "sudo modprobe vcan; sudo ip link add dev {ch} type vcan; sudo ip link set up {ch}"


# --- bus.py: opening a channel that is not there -------------------------------------

def test_missing_channel_gives_the_commands_that_create_it():
    # This machine's kernel has no CAN (errno 97); elsewhere the interface is absent (19).
    ch = "cctest-none0"
    with pytest.raises(BusError) as info:
        busmod.CanBus(ch)
    msg = str(info.value)
    assert f"cannot open CAN channel {ch}" in msg
    assert CREATE.format(ch=ch) in msg
    assert "tools/vcan-run --" in msg
    assert isinstance(info.value.__cause__, OSError)
    assert info.value.__cause__.errno in (errno.EAFNOSUPPORT, errno.ENODEV)


def test_vcan0_on_a_kernel_without_can():
    try:
        b = busmod.CanBus("vcan0")
    except BusError as err:
        if err.__cause__.errno != errno.EAFNOSUPPORT:
            pytest.skip("this kernel has CAN; vcan0 is just absent")
        assert "this kernel has no SocketCAN" in str(err)
        assert "Address family not supported" in str(err)
        assert CREATE.format(ch="vcan0") in str(err)
    else:
        b.close()
        pytest.skip("vcan0 exists here")


@pytest.mark.parametrize("code,words,fix", [
    (errno.EAFNOSUPPORT, "this kernel has no SocketCAN", CREATE.format(ch="vcan7")),
    (errno.ENODEV, "no such network interface", CREATE.format(ch="vcan7")),
    (errno.EPROTONOSUPPORT, "lacks CAN raw/BCM sockets", "sudo modprobe -a can-raw can-bcm"),
    (errno.EPERM, "ip link show vcan7", CREATE.format(ch="vcan7")),
])
def test_open_error_messages(code, words, fix):
    err = busmod._open_error("vcan7", OSError(code, "boom"))
    assert isinstance(err, BusError)
    assert words in str(err) and fix in str(err)


def test_log_path_in_a_missing_folder_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot write the CAN log"):
        busmod.CandumpLog(tmp_path / "no" / "run.log", "vcan0")


# --- bus.py: the candump log and cantools decode -----------------------------------------

def test_candump_log_is_what_cantools_decode_reads(tmp_path):
    path = tmp_path / "run.log"
    log = busmod.CandumpLog(path, "vcan0")
    sent = [proto.Sync(1), proto.Setpoint(1, 246913, -246913, 1), proto.Setpoint(2, 0, 0, 1)]
    got = [proto.Feedback(1, 246913, -246913, 1, 0), proto.Feedback(2, 0, 0, 1, 5),
           proto.Status(2, 5, 1, 2, 3, 0x8130), proto.Heartbeat(1, 5)]
    t = 1700000000.0
    for i, f in enumerate(sent + got):
        log.write_frame(t + i * 1e-3, *proto.encode(f), transmitted=f in sent)
    log.close()
    lines = path.read_text().splitlines()
    assert lines[0] == "(1700000000.000000) vcan0 080#01 T"
    assert lines[3].startswith("(1700000000.003000) vcan0 181#81C4037F3BFC01 R")
    with path.open() as f:
        out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                              str(proto.DBC_PATH)], stdin=f, capture_output=True, text=True,
                             check=True).stdout.splitlines()
    assert len(out) == len(lines)
    assert "SYNC(Counter: 1)" in out[0]
    assert "SETPOINT_1(Joint1TargetPosition: 0.1234565 rad, Joint2TargetPosition: -0.1234565 rad" in out[1]
    assert "FEEDBACK_2(" in out[4] and "Missed: 1, Rejected: 0, Limit: 1, Fault: 0" in out[4]
    assert "STATUS_2(NmtState: OPERATIONAL" in out[5]
    assert "HEARTBEAT_1(NmtState: OPERATIONAL)" in out[6]
    # and proto's reader gives back every frame as written, in order
    assert proto.read_candump_log(path) == [
        (pytest.approx(t + i * 1e-3, abs=1e-6), *proto.encode(f)) for i, f in enumerate(sent + got)]


# --- a mock bus playing both nodes (unit tests only) ----------------------------------------

class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@dataclass
class Rx:
    cob_id: int
    data: bytes


class FakeNodes:
    """Two nodes behind a mock bus object: apply the setpoint at SYNC, answer with feedback.

    y_k = u_k (an ideal servo), so the achieved run must equal the quantised plan.
    Each node sends a heartbeat every 100 ms of the fake clock, as the
    firmware does. latency_s delays each feedback; drop(node, k) and
    silent_from[node] make a live node lose feedback (its heartbeat goes
    on); dead_from[node] = k kills it at SYNC k (no feedback, no heartbeat);
    fault_from[node] = (k, code) puts it in quick stop at SYNC k (EMCY code
    first, then FAULT in every feedback).

    Each node is also a two-axis CiA 402 drive, as the firmware is by
    default: an expedited SDO server for the controlwords 0x6040/0x6840
    (0x00 -> switch on disabled, 0x06 -> ready to switch on, 0x07 -> switched
    on, 0x0F -> operation enabled) and the statuswords 0x6041/0x6841 (the
    standard values of those states). With gated (set for upload.run.run, which
    drives the state machine) setpoints are followed only while both axes
    are operation enabled: otherwise the feedback holds and says MISSED.
    """

    STATUSWORD = {0x00: 0x0040, 0x06: 0x0021, 0x07: 0x0023, 0x0F: 0x0027}

    def __init__(self, clock: FakeClock | None = None, nodes=(1, 2), boot_states=(0, 127),
                 latency_s: float = 0.0, drop=lambda node, k: False, silent_from=None,
                 ts_s: float = 0.001, dead_from=None, fault_from=None, heartbeat_s: float | None = 0.1) -> None:
        self.clock = clock or FakeClock()
        self.nodes = nodes
        self.latency_s = latency_s
        self.drop = drop
        self.silent_from = silent_from or {}
        self.dead_from = dead_from or {}
        self.fault_from = fault_from or {}
        self.dead: set[int] = set()
        self.heartbeat_s = heartbeat_s
        self.keep_sent = True               # False: forget sent frames (memory tests)
        self.next_heartbeat = self.clock.now + (heartbeat_s or 0.0)
        self.sent: list[tuple[float, int, bytes]] = []
        self.queue: list[tuple[float, int, bytes]] = []
        self.state = {n: boot_states[-1] or 0x7F for n in nodes}   # periodic heartbeats: never boot-up
        self.pending: dict[int, proto.Setpoint] = {}
        self.k = 0
        self.closed = False
        self.heartbeat_started = False
        self.controlword = {(n, axis): 0x00 for n in nodes for axis in (1, 2)}
        self.held = {n: (0, 0) for n in nodes}
        self.gated = False
        for n in nodes:
            for state in boot_states:
                self._push(0.0, *proto.encode(proto.Heartbeat(n, state)))

    def _push(self, delay: float, cob: int, data: bytes) -> None:
        self.queue.append((self.clock.now + delay, cob, data))
        self.queue.sort(key=lambda e: e[0])

    # the bus interface upload uses
    def send(self, cob_id: int, data: bytes) -> None:
        assert not self.closed
        if self.keep_sent:
            self.sent.append((self.clock.now, cob_id, data))
        self.queue.append((self.clock.now, cob_id, data))    # own echo, as with receive_own
        if cob_id - 0x600 in self.nodes:
            self._sdo(cob_id - 0x600, data)
            return
        if cob_id - 0x300 in self.nodes and len(data) == 4 and self.state[cob_id - 0x300] == 5:   # RPDO2
            for axis in (1, 2):
                self.controlword[(cob_id - 0x300, axis)] = int.from_bytes(data[2 * axis - 2: 2 * axis], "little")
            return
        frame = proto.decode(cob_id, data)
        if isinstance(frame, proto.Nmt):
            for n in self.nodes:
                if frame.node in (0, n):
                    self.state[n] = {proto.NmtCommand.START: 5, proto.NmtCommand.STOP: 4,
                                     proto.NmtCommand.ENTER_PRE_OPERATIONAL: 127}.get(frame.command, 127)
                    if frame.command == proto.NmtCommand.RESET_NODE:  # boot-up, then pre-operational
                        self._push(self.latency_s, *proto.encode(proto.Heartbeat(n, 0)))
        elif isinstance(frame, proto.Setpoint):
            assert frame.crc_ok
            self.pending[frame.node] = frame
        elif isinstance(frame, proto.Sync):
            for n in self.nodes:
                sp = self.pending.pop(n, None)
                if self.k >= self.dead_from.get(n, 1 << 60) and n not in self.dead:
                    self.dead.add(n)           # and the heartbeats already queued for later never come
                    hb = proto.heartbeat_cob_id(n)
                    self.queue = [e for e in self.queue if e[1] != hb or e[0] <= self.clock.now]
                if n in self.dead or self.state[n] != 5 or self.drop(n, self.k) \
                        or self.k >= self.silent_from.get(n, 1 << 60):
                    continue
                if not self.enabled(n):
                    sp = None                  # a drive not enabled ignores its setpoints and holds
                status = 0 if sp is not None and sp.counter == frame.counter else proto.StatusBit.MISSED
                if n in self.fault_from and self.k >= self.fault_from[n][0]:
                    if self.k == self.fault_from[n][0]:
                        self._push(self.latency_s, *proto.encode(proto.Emcy(n, self.fault_from[n][1], 0x11, 0xFF,
                                                                            frame.counter)))
                    status |= proto.StatusBit.FAULT
                if sp is None:
                    sp = proto.Setpoint(n, *self.held[n], frame.counter)
                self.held[n] = (sp.joint1_raw, sp.joint2_raw)
                fb = proto.Feedback(n, sp.joint1_raw, sp.joint2_raw, proto.feedback_cycle(frame.counter), status)
                self._push(self.latency_s, *proto.encode(fb))
                if (self.k + 1) % 100 == 0:
                    self._push(self.latency_s, *proto.encode(proto.Status(n, 5, status, 0, 0, 0)))
            self.k += 1

    def enabled(self, n: int) -> bool:
        return not self.gated or all(self.controlword[(n, axis)] == 0x0F for axis in (1, 2))

    def _sdo(self, n: int, data: bytes) -> None:
        index, sub = int.from_bytes(data[1:3], "little"), data[3]
        axis = 1 + (index & 0x800) // 0x800
        reply = bytearray(8)
        reply[1:4] = data[1:4]
        if data[0] == 0x2B and index & ~0x800 == 0x6040 and sub == 0:      # write 2 bytes
            self.controlword[(n, axis)] = int.from_bytes(data[4:6], "little")
            reply[0] = 0x60
        elif data[0] == 0x40 and index & ~0x800 == 0x6041 and sub == 0:    # read
            reply[0] = 0x4B
            reply[4:6] = self.STATUSWORD.get(self.controlword[(n, axis)], 0x0008).to_bytes(2, "little")
        else:
            reply[0] = 0x80
            reply[4:8] = (0x06020000).to_bytes(4, "little")
        if self.state[n] in (5, 127) and n not in self.dead:
            self._push(self.latency_s, 0x580 + n, bytes(reply))

    def recv(self, timeout_s: float):
        while self.heartbeat_s and self.next_heartbeat <= self.clock.now + max(timeout_s, 0.0):
            for n in self.nodes:
                if n not in self.dead:
                    self.queue.append((self.next_heartbeat, *proto.encode(proto.Heartbeat(n, self.state[n]))))
            if self.heartbeat_started:       # the kernel's BCM heartbeat, read back like any frame
                self.queue.append((self.next_heartbeat, *proto.encode(proto.HostHeartbeat())))
            self.queue.sort(key=lambda e: e[0])
            self.next_heartbeat += self.heartbeat_s
        if self.queue and self.queue[0][0] <= self.clock.now + timeout_s:
            t, cob, data = self.queue.pop(0)
            self.clock.now = max(self.clock.now, t)
            return Rx(cob, data)
        self.clock.now += max(timeout_s, 0.0)
        return None

    def start_heartbeat(self) -> None:
        self.heartbeat_started = True

    def stop_heartbeat(self) -> None:
        self.heartbeat_started = False

    def drain(self, *a) -> int:
        n = len(self.queue)
        self.queue.clear()
        return n

    def close(self) -> None:
        self.stop_heartbeat()
        self.closed = True

    # helpers for the tests
    def sent_frames(self):
        """The frames sent, decoded; SDO requests (0x600 + node) left out."""
        return [proto.decode(cob, data) for _, cob, data in self.sent
                if cob - 0x600 not in self.nodes and cob - 0x300 not in self.nodes]


def plan_raws(n: int) -> np.ndarray:
    k = np.arange(n)[:, None]
    qs = np.array([0.27, 1.12, 0.39, 0.84]) + 1e-3 * np.sin(k * np.array([1.0, 2.0, 3.0, 4.0]) / 50)
    return proto.quantise_array(qs)


def streamed(fake: FakeNodes, n: int, realtime: bool = False, timeout_s: float = 1.0, ts_s: float = 0.001):
    codec = proto.codec()
    raws = plan_raws(n)
    col = Collector(n, (1, 2), codec)
    states = wait_for_nodes(fake, col, 5.0, "vcan0", clock=fake.clock)
    start_nodes(fake, col, states)
    sps = build_setpoints(codec, raws, (1, 2))
    late = 0
    if realtime:
        late = stream_realtime(fake, col, sps, ts_s, timeout_s, clock=fake.clock)
    else:
        stream_lockstep(fake, col, sps, timeout_s, "vcan0", clock=fake.clock)
    return col, raws, late


# --- upload: lockstep ------------------------------------------------------------------

def test_lockstep_streams_every_cycle_in_order_across_the_counter_wrap():
    fake = FakeNodes()
    col, raws, _ = streamed(fake, 500)
    assert col.sent == 500 and col.lost() == 0 and col.received == [500, 500]
    np.testing.assert_array_equal(np.rint(col.qs / 5e-7).astype(int), raws)   # y_k = u_k
    assert np.all(col.statuses == 0)
    frames = [f for f in fake.sent_frames() if not isinstance(f, proto.Nmt)]
    assert len(frames) == 3 * 500
    for k in range(500):
        a, b, sync = frames[3 * k: 3 * k + 3]
        c = k % 240 + 1
        assert (a.node, b.node, a.counter, b.counter, sync.counter) == (1, 2, c, c, c)
        assert (a.joint1_raw, a.joint2_raw, b.joint1_raw, b.joint2_raw) == tuple(raws[k])
    assert [f.counter for f in frames[2::3]][238:242] == [239, 240, 1, 2]


def test_lockstep_sends_the_next_sync_only_after_both_feedbacks():
    fake = FakeNodes(latency_s=0.2)      # each feedback 200 ms late
    col, _, _ = streamed(fake, 5)
    sync_times = [t for t, cob, _ in fake.sent if cob == proto.SYNC_COB_ID]
    assert np.all(np.diff(sync_times) >= 0.2 - 1e-9)
    assert col.lost() == 0


def test_lockstep_timeout_names_the_node_and_cycle():
    fake = FakeNodes(silent_from={2: 300})
    with pytest.raises(BusError, match=r"no feedback from node 2 \(robot B\) for cycle 300 "
                                       r"\(SYNC counter 61, cycle nibble 13\) within 0.5 s on vcan0"):
        streamed(fake, 1000, timeout_s=0.5)


def test_lockstep_partial_run_keeps_what_came():
    fake = FakeNodes(silent_from={1: 30})
    codec = proto.codec()
    col = Collector(100, (1, 2), codec)
    start_nodes(fake, col, wait_for_nodes(fake, col, 1.0, "vcan0", clock=fake.clock))
    with pytest.raises(BusError, match="node 1 \\(robot A\\) for cycle 30"):
        stream_lockstep(fake, col, build_setpoints(codec, plan_raws(100), (1, 2)),
                               0.1, "vcan0", clock=fake.clock)
    assert col.sent == 31 and col.received == [30, 31] and col.lost() == 1
    assert np.all(col.statuses[30] == [-1, 0])


def test_late_and_repeated_feedback_is_not_taken_for_the_current_cycle():
    fake = FakeNodes()
    col, raws, _ = streamed(fake, 20)
    # A stale frame carrying cycle 5's nibble again must not overwrite cycle 4.
    before = col.qs.copy()
    col.on_frame(*proto.encode(proto.Feedback(1, 0, 0, proto.feedback_cycle(proto.sync_counter(4)), 15)))
    assert col.duplicates == [1, 0]
    np.testing.assert_array_equal(col.qs, before)


def test_feedback_before_any_sync_is_a_stray():
    col = Collector(3, (1, 2), proto.codec())
    col.on_frame(*proto.encode(proto.Feedback(1, 0, 0, 1, 0)))
    assert col.strays == 1 and col.received == [0, 0]


def test_status_bits_are_counted_per_node():
    col = Collector(16, (1, 2), proto.codec())
    col.sent = 16
    for k in range(16):
        c = proto.feedback_cycle(proto.sync_counter(k))
        col.on_frame(*proto.encode(proto.Feedback(1, 0, 0, c, k)))        # every nibble 0..15
        col.on_frame(*proto.encode(proto.Feedback(2, 0, 0, c, 0)))
    assert col.flag_counts.tolist() == [[8, 8, 8, 8], [0, 0, 0, 0]]
    s = summary(col, 0.001, False, 0, None)
    assert s["status_flags"]["node_1"] == {"MISSED": 8, "REJECTED": 8, "LIMIT": 8, "FAULT": 8}


def test_missed_setpoint_is_flagged():
    fake = FakeNodes()
    codec = proto.codec()
    col = Collector(3, (1, 2), codec)
    start_nodes(fake, col, wait_for_nodes(fake, col, 1.0, "vcan0", clock=fake.clock))
    sps = build_setpoints(codec, plan_raws(3), (1, 2))
    sps[1] = (sps[1][0], sps[1][1][:7] + bytes([sps[1][1][7] ^ 0xFF]))   # corrupt B's CRC...
    orig_send = fake.send

    def send(cob, data):            # ...and let the fake node drop it, as the firmware would
        if cob == 0x202 and not proto.decode(cob, data).crc_ok:
            fake.sent.append((fake.clock.now, cob, data))
            return
        orig_send(cob, data)

    fake.send = send
    stream_lockstep(fake, col, sps, 1.0, "vcan0", clock=fake.clock)
    assert col.statuses.tolist() == [[0, 0], [0, 1], [0, 0]]
    assert summary(col, 0.001, False, 0, None)["status_flags"]["node_2"]["MISSED"] == 1


# --- upload: waiting for the nodes, starting them -------------------------------------------

def test_boot_up_and_pre_operational_count_as_present():
    fake = FakeNodes(boot_states=(0,))
    col = Collector(1, (1, 2), proto.codec())
    assert wait_for_nodes(fake, col, 1.0, "vcan0", clock=fake.clock) == {1: 0, 2: 0}


def test_a_node_that_never_appears_is_named():
    fake = FakeNodes(nodes=(1,))
    col = Collector(1, (1, 2), proto.codec())
    with pytest.raises(BusError, match=r"node 2 \(robot B\) sent no heartbeat \(0x702\) on vcan0 within 2 s"):
        wait_for_nodes(fake, col, 2.0, "vcan0", clock=fake.clock)


def test_nodes_are_reset_and_booted_before_start():
    # a node keeps its servo state across stop and start: every upload resets it first
    fake = FakeNodes(boot_states=(5,))
    col = Collector(1, (1, 2), proto.codec())
    start_nodes(fake, col, wait_for_nodes(fake, col, 1.0, "vcan0", clock=fake.clock), clock=fake.clock)
    cmds = [(f.command, f.node) for f in fake.sent_frames()]
    assert cmds == [(0x81, 1), (0x81, 2), (1, 1), (1, 2)]
    assert col.boot_ups == {1, 2}


def test_a_node_that_never_boots_after_reset_is_named():
    fake = FakeNodes(boot_states=(0x7F,), nodes=(1,))
    col = Collector(1, (1, 2), proto.codec())
    col.heartbeats.update({1: 0x7F, 2: 0x7F})
    with pytest.raises(BusError, match=r"node 2 \(robot B\) sent no boot-up heartbeat"):
        start_nodes(fake, col, {1: 0x7F, 2: 0x7F}, timeout_s=1.0, clock=fake.clock)


# --- upload: real time ---------------------------------------------------------------------

def test_realtime_paces_syncs_at_absolute_deadlines():
    fake = FakeNodes(latency_s=0.0035)           # feedback 3.5 cycles late: still matched right
    col, raws, late = streamed(fake, 600, realtime=True, ts_s=0.001)
    syncs = np.array([t for t, cob, _ in fake.sent if cob == proto.SYNC_COB_ID])
    np.testing.assert_allclose(syncs - syncs[0], np.arange(600) * 0.001, atol=1e-9)
    assert late == 0 and col.lost() == 0
    np.testing.assert_array_equal(np.rint(col.qs / 5e-7).astype(int), raws)


def test_realtime_counts_lost_cycles():
    fake = FakeNodes(drop=lambda node, k: node == 2 and k % 10 == 3)
    col, _, _ = streamed(fake, 100, realtime=True)
    assert col.lost() == 10 and col.received == [100, 90]
    assert np.all(col.statuses[3::10, 1] == -1)
    assert np.all(np.isnan(col.qs[3::10, 2:]))


# --- upload: bus load, progress -------------------------------------------------------------

def test_bus_load_counts_the_cycle_frames_and_what_else_was_seen():
    col = Collector(1000, (1, 2), proto.codec())
    col.sent = 1000
    assert bus_load(col, 0.001) == pytest.approx((5.0, 0.585))
    col.streaming = True
    for _ in range(10):                       # 10 TPDO2s per node, 3 heartbeats per 100 ms
        for n in (1, 2):
            col.on_frame(*proto.encode(proto.Status(n, 5, 0, 0, 0, 0)))
            col.on_frame(*proto.encode(proto.Heartbeat(n, 5)))
        col.on_frame(*proto.encode(proto.HostHeartbeat()))
    frames, load = bus_load(col, 0.001)
    assert frames == pytest.approx(5.05)
    assert round(100 * load, 1) == 59.0       # proto/README.md's figure


def test_progress_prints_about_ten_lines(capsys):
    clock = FakeClock()
    col = Collector(1000, (1, 2), proto.codec())
    prog = Progress(1000, stream=sys.stderr, clock=clock)
    for k in range(1, 1001):
        clock.now += 1e-4
        prog(k, col)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 10 and lines[-1].startswith("upload: cycle 1000/1000 (100 %)")


def test_progress_prints_every_two_seconds_when_slow(capsys):
    clock = FakeClock()
    col = Collector(100, (1, 2), proto.codec())
    prog = Progress(100, stream=sys.stderr, clock=clock)
    for k in range(1, 6):
        clock.now += 1.0
        prog(k, col)
    assert len(capsys.readouterr().err.splitlines()) == 2


# --- upload.run.run with the mock bus in place of CanBus -----------------------------------------

@pytest.fixture
def plan_file(tmp_path, cell):
    from cocontour.core import contour
    from cocontour.files.planio import write_plan

    n = 300
    ts = np.arange(n) * cell.ts_s
    qs = np.array(cell.start_q_rad) + 1e-3 * np.sin(np.arange(n)[:, None] / 40.0 * np.array([1, 2, 3, 4]))
    path = tmp_path / "plan.csv"
    write_plan(path, ts, qs, {"cell": cell.to_dict(), "contour": contour.s_curve(0.01).spec})
    return path


def upload_args(plan: Path, out: Path, **kw) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    argv = [str(plan), "-o", str(out)]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])
    return p.parse_args(argv)


def on_fake(fake: FakeNodes) -> dict:
    """run()'s bus and clock: the fake, its drives gated (run() drives their state machine)."""
    fake.gated = True
    return {"open_bus": lambda channel, log_path: fake, "clock": fake.clock}


def test_run_writes_a_complete_run_and_stops_the_nodes(tmp_path, plan_file, capsys):
    fake = FakeNodes()
    port = on_fake(fake)
    out = tmp_path / "run.csv"
    assert upload_run.run(upload_args(plan_file, out), **port) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["source"] == "upload" and meta["complete"] is True and meta["cycles"] == 300
    assert meta["summary"]["cycles_lost"] == 0
    assert meta["metrics"]["contour_error_max_m"] >= 0
    rows = out.read_text().splitlines()
    assert rows[0] == "t,cycle,alpha_A,beta_A,alpha_B,beta_B,X_in,Y_in,status_A,status_B"
    assert len(rows) == 301
    last = [f for f in fake.sent_frames() if isinstance(f, proto.Nmt)][-2:]
    assert [(f.command, f.node) for f in last] == [(2, 1), (2, 2)]
    assert fake.closed
    stdout = capsys.readouterr().out
    assert "cycles lost: 0" in stdout and "bus load at 1 Mbit/s" in stdout and "contour error" in stdout


def test_run_enables_both_drives_before_the_first_sync_and_disables_them_before_nmt_stop(tmp_path, plan_file):
    fake = FakeNodes()
    port = on_fake(fake)
    assert upload_run.run(upload_args(plan_file, tmp_path / "run.csv"), **port) == 0
    first_sync = next(i for i, (_, cob, _) in enumerate(fake.sent) if cob == proto.SYNC_COB_ID)
    last_sync = max(i for i, (_, cob, _) in enumerate(fake.sent) if cob == proto.SYNC_COB_ID)
    stop = next(i for i, (_, cob, d) in enumerate(fake.sent) if cob == 0 and d[0] == 0x02)
    cws = [(i, cob - 0x600, int.from_bytes(d[1:3], "little"), int.from_bytes(d[4:6], "little"))
           for i, (_, cob, d) in enumerate(fake.sent) if cob in (0x601, 0x602) and d[0] == 0x2B]
    rpdo2 = [(i, cob - 0x300, d) for i, (_, cob, d) in enumerate(fake.sent) if cob in (0x301, 0x302)]
    for node in (1, 2):
        for index in (0x6040, 0x6840):
            seq = [(i, cw) for i, n, ix, cw in cws if n == node and ix == index]
            assert [cw for i, cw in seq] == [0x06, 0x07, 0x0F] and seq[-1][0] < first_sync
    # disabled by one RPDO2 per node (both controlwords 0x0000) after the last SYNC, then NMT stop
    assert [(n, d) for i, n, d in rpdo2] == [(1, bytes(4)), (2, bytes(4))]
    assert all(last_sync < i < stop for i, _, _ in rpdo2)
    assert fake.controlword == {(n, a): 0x00 for n in (1, 2) for a in (1, 2)}
    run = read_run(tmp_path / "run.csv")
    assert len(run.cycles) == 300 and np.all(run.statuses == 0)   # every setpoint followed: enabled in time


def test_run_refuses_a_drive_that_does_not_reach_operation_enabled(tmp_path, plan_file):
    fake = FakeNodes()
    port = on_fake(fake)
    fake.STATUSWORD = {**FakeNodes.STATUSWORD, 0x0F: 0x0023}     # node stays "switched on"
    with pytest.raises(cia402.DriveStateError, match="node 1 axis 1.*switched on.*operation enabled"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv"), **port)
    assert not any(cob == proto.SYNC_COB_ID for _, cob, _ in fake.sent)     # nothing streamed
    assert not (tmp_path / "run.csv").exists()
    assert fake.closed


def test_run_timeout_writes_the_partial_run_marked_incomplete(tmp_path, plan_file):
    fake = FakeNodes(silent_from={2: 120})
    port = on_fake(fake)
    out = tmp_path / "run.csv"
    with pytest.raises(BusError, match="node 2 \\(robot B\\) for cycle 120"):
        upload_run.run(upload_args(plan_file, out, timeout=0.2), **port)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["complete"] is False and meta["cycles"] == 121
    assert "cycle 120" in meta["error"]
    assert out.read_text().splitlines()[-1].endswith(",0,-1")
    assert fake.closed and [f.command for f in fake.sent_frames()[-2:]] == [2, 2]


def test_run_cleans_up_on_ctrl_c(tmp_path, plan_file):
    fake = FakeNodes()
    port = on_fake(fake)
    real_recv = fake.recv

    def recv(timeout_s):
        if fake.k == 50:
            raise KeyboardInterrupt
        return real_recv(timeout_s)

    fake.recv = recv
    out = tmp_path / "run.csv"
    with pytest.raises(KeyboardInterrupt):
        upload_run.run(upload_args(plan_file, out), **port)
    assert fake.closed and [f.command for f in fake.sent_frames()[-2:]] == [2, 2]
    assert json.loads(out.with_suffix(".json").read_text())["complete"] is False


def test_run_refuses_an_out_of_range_plan_before_opening_the_bus(tmp_path, cell):
    from cocontour.files.planio import write_plan

    path = tmp_path / "plan.csv"
    qs = np.tile(cell.start_q_rad, (5, 1))
    qs[3, 1] = 4.5
    write_plan(path, np.arange(5) * cell.ts_s, qs, {"cell": cell.to_dict()})
    with pytest.raises(InputError, match="beta_A at sample 3 = 4.5 rad is outside"):
        upload_run.run(upload_args(path, tmp_path / "run.csv"),
                       open_bus=lambda *a, **k: pytest.fail("bus opened"))


def test_run_on_a_missing_channel_gives_the_bus_error(tmp_path, plan_file):
    with pytest.raises(BusError, match="sudo modprobe vcan"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv", channel="cctest-none0"))
    assert not (tmp_path / "run.csv").exists()


@pytest.mark.parametrize("kw,words", [
    ({"node_a": 2}, "both 2"), ({"node_b": 127}, "127 is the host"), ({"timeout": 0}, "--timeout"),
])
def test_run_checks_its_options(tmp_path, plan_file, kw, words):
    with pytest.raises(InputError, match=words):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv", **kw))


def test_run_output_folder_must_exist(tmp_path, plan_file):
    with pytest.raises(InputError, match="does not exist"):
        upload_run.run(upload_args(plan_file, tmp_path / "nope" / "run.csv"))


def test_a_node_leaving_operational_mid_run_is_reported(capsys):
    col = Collector(10, (1, 2), proto.codec())
    col.heartbeats = {1: 127, 2: 127}
    col.streaming, col.sent = True, 1
    col.on_frame(*proto.encode(proto.Heartbeat(1, 5)))          # the start taking effect
    col.sent = 7
    col.on_frame(*proto.encode(proto.Heartbeat(1, 0)))          # a reset: boot-up
    s = summary(col, 0.001, False, 0, None)
    assert s["nmt_states_seen"] == [{"node": 1, "state": 5, "after_cycles": 1},
                                    {"node": 1, "state": 0, "after_cycles": 7}]
    print_summary(s, col, 0.001)
    out = capsys.readouterr().out
    assert "node 1 reported NMT state boot-up after 7 cycles" in out
    assert "state operational" not in out


def test_nominal_bus_load_is_the_protocols_design_figure():
    # proto/README.md: 585 bits per cycle, 59.0 % with TPDO2s and heartbeats, at Ts = 1 ms
    frames, load = nominal_bus_load(0.001)
    assert frames == pytest.approx(5 + 0.02 + 0.03)
    assert load == pytest.approx((65 + 2 * 135 + 2 * 125 + 2 * 135 / 100 + 3 * 65 / 100) / 1000)
    assert load < 0.60


# --- upload: a node that dies, faults or restarts mid-run -------------------------------------

def streamed_watched(fake: FakeNodes, n: int, realtime: bool = False, node_timeout_s: float = 0.2):
    """Like streamed(), with the host heartbeat on (its echoes pace the node watch)."""
    fake.start_heartbeat()
    codec = proto.codec()
    col = Collector(n, (1, 2), codec)
    start_nodes(fake, col, wait_for_nodes(fake, col, 5.0, "vcan0", clock=fake.clock),
                       clock=fake.clock)
    sps = build_setpoints(codec, plan_raws(n), (1, 2))
    if realtime:
        stream_realtime(fake, col, sps, 0.001, 1.0, clock=fake.clock, node_timeout_s=node_timeout_s)
    else:
        stream_lockstep(fake, col, sps, 1.0, "vcan0", clock=fake.clock, node_timeout_s=node_timeout_s)
    return col


def sync_time(fake: FakeNodes, k: int) -> float:
    return [t for t, cob, _ in fake.sent if cob == proto.SYNC_COB_ID][k]


@pytest.mark.parametrize("realtime", [False, True], ids=["lockstep", "realtime"])
def test_a_dead_node_is_found_within_the_node_timeout(realtime):
    fake = FakeNodes(dead_from={2: 400})      # killed just before SYNC 400
    with pytest.raises(NodeLost) as info:
        streamed_watched(fake, 2000, realtime=realtime)
    detected = fake.clock.now - sync_time(fake, 399)   # its last feedback answered SYNC 399
    assert 0.2 <= detected <= 0.2 + 0.002
    msg = str(info.value)
    assert msg.startswith("node 2 (robot B) lost: nothing of it (heartbeat 0x702, feedback) for 0.2 s on vcan0")
    assert "node 1 (robot A) was stopped (NMT stop)" in msg and "--node-timeout" in msg
    assert info.value.reason == "node_lost" and info.value.node == 2


def test_a_live_node_without_feedback_is_a_feedback_timeout_not_a_lost_node():
    fake = FakeNodes(silent_from={1: 50})     # heartbeats go on
    with pytest.raises(FeedbackTimeout, match=r"no feedback from node 1 \(robot A\) for cycle 50"):
        streamed_watched(fake, 200)
    assert fake.clock.now - sync_time(fake, 50) == pytest.approx(1.0, abs=0.01)


def test_a_paused_host_is_not_taken_for_a_dead_node():
    # The whole machine stops for 2 s (a guest not scheduled): no frame of anyone, and
    # afterwards the host must wait for its own heartbeats before it calls a node lost.
    fake = FakeNodes()
    fake.start_heartbeat()
    col = Collector(10, (1, 2), proto.codec())
    watch = NodeWatch((1, 2), 0.2, fake.clock)
    fake.clock.now += 2.0
    assert watch.silent() == [] and watch.wait_s([1, 2]) == float("inf")
    for _ in range(2):
        watch.saw(proto.HostHeartbeat())
    assert watch.silent() == [1, 2]
    watch.saw(proto.Heartbeat(1, 5))
    assert watch.silent() == [2] and col.lost() == 0


def test_a_node_in_quick_stop_stops_the_run_with_its_emcy():
    fake = FakeNodes(fault_from={1: (120, 0x8250)})
    with pytest.raises(NodeFault) as info:
        streamed_watched(fake, 500)
    msg = str(info.value)
    assert msg.startswith("node 1 (robot A) reported FAULT (quick stop)")
    assert "setpoint timeout, quick stop (EMCY 0x8250)" in msg and "stopped at cycle 120" in msg
    assert info.value.reason == "node_fault"


def test_a_node_that_boots_mid_run_stops_it():
    fake = FakeNodes()
    orig = fake.send

    def send(cob, data):
        orig(cob, data)
        if cob == proto.SYNC_COB_ID and fake.k == 30:
            fake._push(0.0, *proto.encode(proto.Heartbeat(2, 0)))    # node 2 restarted
    fake.send = send
    with pytest.raises(NodeReset, match=r"node 2 \(robot B\) sent a boot-up message after 31 cycles"):
        streamed_watched(fake, 100)


def test_the_node_watch_can_be_switched_off():
    fake = FakeNodes(dead_from={2: 40})
    with pytest.raises(FeedbackTimeout, match="node 2"):
        streamed_watched(fake, 100, node_timeout_s=None)


def test_run_with_a_dead_node_keeps_every_cycle_and_says_why(tmp_path, plan_file, capsys):
    fake = FakeNodes(dead_from={2: 150})
    port = on_fake(fake)
    out = tmp_path / "run.csv"
    with pytest.raises(NodeLost, match=r"^node 2 \(robot B\) lost"):
        upload_run.run(upload_args(plan_file, out), **port)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["complete"] is False and meta["reason"] == "node_lost"
    assert meta["error"].startswith("node 2 (robot B) lost") and meta["cycles"] == 151
    rows = [line.split(",") for line in out.read_text().splitlines()[1:]]
    assert [int(r[1]) for r in rows] == list(range(151))              # every cycle once, in order
    assert all(r[8:] == ["0", "0"] for r in rows[:150]) and rows[150][8:] == ["0", "-1"]
    assert [(f.command, f.node) for f in fake.sent_frames()[-2:]] == [(2, 1), (2, 2)]   # NMT stop
    assert "(incomplete run: node_lost)" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.csv", "plan.json", "run.csv", "run.json"]


def test_a_run_that_never_started_writes_nothing(tmp_path, plan_file):
    fake = FakeNodes(nodes=(1,))
    port = on_fake(fake)
    with pytest.raises(BusError, match="node 2 .* sent no heartbeat"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv", boot_timeout=0.5), **port)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.csv", "plan.json"]


def test_node_timeout_option_is_checked(tmp_path, plan_file):
    with pytest.raises(InputError, match="--node-timeout"):
        upload_run.run(upload_args(plan_file, tmp_path / "run.csv", node_timeout="nan"))


# --- upload: the run is written as it goes ----------------------------------------------------

def test_setpoint_frames_are_the_dbcs_bytes():
    rng = np.random.default_rng(7)
    raws = rng.integers(proto.RAW_MIN, proto.RAW_MAX + 1, size=(600, 4))
    raws[:4] = [[proto.RAW_MIN, proto.RAW_MAX, 0, -1]] * 4
    codec = proto.codec()
    for nodes in ((1, 2), (5, 126)):
        sps = build_setpoints(codec, raws, nodes)
        assert len(sps) == 600
        for k in range(600):
            c = proto.sync_counter(k)
            assert sps[k] == (codec.encode(proto.Setpoint(nodes[0], *raws[k, :2].tolist(), c))[1],
                              codec.encode(proto.Setpoint(nodes[1], *raws[k, 2:].tolist(), c))[1])
    assert sps.data.nbytes == 16 * 600


def test_window_collector_gives_the_same_rows_as_keeping_everything():
    def run(keep_all):
        rows = []
        fake = FakeNodes(drop=lambda node, k: (node, k % 37) in ((1, 3), (2, 11)), latency_s=0.0035)
        codec = proto.codec()
        col = Collector(700, (1, 2), codec, keep_all=keep_all,
                               sink=lambda k, q, st: rows.append((k, q.copy(), st.copy())))
        start_nodes(fake, col, wait_for_nodes(fake, col, 5.0, "vcan0", clock=fake.clock),
                           clock=fake.clock)
        stream_realtime(fake, col, build_setpoints(codec, plan_raws(700), (1, 2)), 0.001, 1.0,
                               clock=fake.clock, node_timeout_s=None)
        col.finish()
        return col, rows

    full, rows_full = run(True)
    win, rows_win = run(False)
    assert [k for k, _, _ in rows_win] == list(range(700))
    for (k1, q1, s1), (k2, q2, s2) in zip(rows_full, rows_win):
        assert k1 == k2 and np.array_equal(s1, s2) and np.array_equal(q1, q2, equal_nan=True)
    assert win.lost() == full.lost() == 19 + 19 and win.received == full.received
    assert win._q.shape == (WINDOW, 4)
    with pytest.raises(AttributeError):
        win.qs


def test_achieved_metrics_in_chunks_equal_motion_metrics(cell, s_curve):
    from cocontour.core.metrics import motion_metrics

    rng = np.random.default_rng(3)
    n = 2345
    t = np.arange(n)[:, None] * cell.ts_s
    qs = np.array(cell.start_q_rad) + 1e-2 * np.sin(t * np.array([1.0, 2.0, 0.5, 1.5]))
    qs[rng.choice(n, 60, replace=False)] = np.nan             # lost cycles
    qs[rng.choice(n, 30, replace=False), 2:] = np.nan         # one node's feedback lost
    for stride in (1, feedback_accel_stride(cell.ts_s)):
        want = motion_metrics(cell, s_curve, qs, at_rest=False, accel_stride=stride)
        for chunk in (1, 7, 50, 1024, n):
            acc = AchievedMetrics(cell, s_curve, stride)
            for i in range(0, n, chunk):
                acc.update(qs[i:i + chunk])
            got = acc.result()
            assert got.keys() == want.keys()
            for key, v in want.items():
                if isinstance(v, dict):
                    assert got[key] == pytest.approx(v, rel=1e-12, abs=1e-18), (stride, chunk, key)
                else:
                    assert got[key] == pytest.approx(v, rel=1e-9), (stride, chunk, key)
    assert AchievedMetrics(cell, None).result() is None


def test_run_rows_reach_the_temporary_file_during_the_run(tmp_path, cell, monkeypatch):
    from cocontour.core import contour
    from cocontour.files.planio import write_plan

    n = 6000
    path = tmp_path / "plan.csv"
    qs = np.array(cell.start_q_rad) + 1e-3 * np.sin(np.arange(n)[:, None] / 40.0 * np.array([1, 2, 3, 4]))
    write_plan(path, np.arange(n) * cell.ts_s, qs, {"cell": cell.to_dict(), "contour": contour.line(0.01).spec})
    fake = FakeNodes()
    port = on_fake(fake)
    seen = {}
    real_progress = Progress.__call__

    def progress(self, sent, col):
        if sent == 4000:
            temps = list(tmp_path.glob(".run.csv.*.tmp"))
            seen["rows"] = len(temps[0].read_text().splitlines()) - 1 if len(temps) == 1 else None
            seen["final"] = not (tmp_path / "run.csv").exists()
        real_progress(self, sent, col)

    monkeypatch.setattr(Progress, "__call__", progress)
    out = tmp_path / "run.csv"
    assert upload_run.run(upload_args(path, out), **port) == 0
    # 4000 sent, 16 in the window, the rest final: whole chunks of 1024 are on disk
    assert seen == {"rows": 3 * ROW_CHUNK, "final": True}
    assert len(out.read_text().splitlines()) == n + 1
    assert not list(tmp_path.glob(".*.tmp"))


def test_run_memory_does_not_grow_with_the_cycles(tmp_path, cell, monkeypatch):
    # What the host side (cocontour's own code) allocates between 25 % and 100 % of a
    # run and still holds at the end: a RUN row kept per cycle would be >= 48 bytes a cycle.
    import tracemalloc

    from cocontour.files.planio import write_plan

    n = 4000
    path = tmp_path / "plan.csv"
    qs = np.tile(np.array(cell.start_q_rad), (n, 1))
    write_plan(path, np.arange(n) * cell.ts_s, qs, {"cell": cell.to_dict()})
    fake = FakeNodes()
    fake.keep_sent = False
    port = on_fake(fake)
    held = {}
    real_progress = Progress.__call__

    def progress(self, sent, col):
        if sent == n // 4:
            tracemalloc.start()
        elif sent == n:
            snap = tracemalloc.take_snapshot().filter_traces([tracemalloc.Filter(True, "*/host/cocontour/*")])
            held["bytes"] = sum(t.size for t in snap.traces)
            held["top"] = [str(t) for t in snap.statistics("lineno")[:5]]
            tracemalloc.stop()
        real_progress(self, sent, col)

    monkeypatch.setattr(Progress, "__call__", progress)
    try:
        assert upload_run.run(upload_args(path, tmp_path / "run.csv"), **port) == 0
    finally:
        tracemalloc.stop()
    assert held["bytes"] < 16 * (n - n // 4), held    # a kept row would be >= 48 bytes a cycle


def test_summary_lists_the_flagged_cycles(capsys):
    fake = FakeNodes(drop=lambda node, k: False)
    codec = proto.codec()
    col = Collector(40, (1, 2), codec, keep_all=False)
    start_nodes(fake, col, wait_for_nodes(fake, col, 5.0, "vcan0", clock=fake.clock), clock=fake.clock)
    sps = build_setpoints(codec, plan_raws(40), (1, 2))
    for k in (3, 17, 18):                              # corrupt B's CRC; the fake node drops it
        a, b = sps[k]
        sps[k] = (a, b[:7] + bytes([b[7] ^ 1]))
    orig = fake.send

    def send(cob, data):
        if cob == 0x202 and not proto.decode(cob, data).crc_ok:
            fake.sent.append((fake.clock.now, cob, data))
            return
        orig(cob, data)
    fake.send = send
    stream_lockstep(fake, col, sps, 1.0, "vcan0", clock=fake.clock)
    col.finish()
    s = summary(col, 0.001, False, 0, None)
    assert s["flagged_cycles"] == {"node_1": {}, "node_2": {"MISSED": [3, 17, 18]}}
    print_summary(s, col, 0.001)
    assert "    MISSED at cycles 3, 17, 18" in capsys.readouterr().out


# --- bus.py: an interface that exists but is down ----------------------------------------------

def fake_sysfs(tmp_path, name, kind, flags):
    d = tmp_path / name
    d.mkdir()
    (d / "type").write_text(f"{kind}\n")
    (d / "flags").write_text(f"0x{flags:x}\n")
    return tmp_path


def test_a_down_interface_is_refused_with_the_command_that_brings_it_up(tmp_path):
    sysfs = fake_sysfs(tmp_path, "vcan1", 280, 0x80)     # NOARP, not UP
    with pytest.raises(BusError, match=r"CAN channel vcan1 exists but is down.*sudo ip link set up vcan1"):
        busmod.check_interface("vcan1", sysfs)


def test_an_up_can_interface_passes_and_a_missing_one_is_left_to_the_socket(tmp_path):
    sysfs = fake_sysfs(tmp_path, "vcan0", 280, 0xC1)
    busmod.check_interface("vcan0", sysfs)
    busmod.check_interface("vcan9", sysfs)


def test_a_non_can_interface_is_refused(tmp_path):
    sysfs = fake_sysfs(tmp_path, "eth0", 1, 0x1003)
    with pytest.raises(BusError, match="eth0: it is a network interface but not a CAN one"):
        busmod.check_interface("eth0", sysfs)


# --- tools/lossy-relay: which frames it drops --------------------------------------------------

def load_relay():
    import importlib.machinery
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "tools" / "lossy-relay"
    loader = importlib.machinery.SourceFileLoader("lossy_relay", str(path))
    spec = importlib.util.spec_from_loader("lossy_relay", loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


def test_relay_drops_a_seeded_fraction_of_setpoints_and_records_their_cycle():
    relay = load_relay()
    codec = proto.codec()
    sps = build_setpoints(codec, plan_raws(5000), (1, 2))

    def run(seed):
        d = relay.Dropper(0.01, seed)
        assert d.host_frame(*proto.encode(proto.Nmt(1, 1))) is None
        for k in range(5000):
            for cob, data in ((0x201, sps[k][0]), (0x202, sps[k][1])):
                rec = d.host_frame(cob, data)
                if rec is not None:
                    assert rec["cycle"] == k and rec["counter"] == proto.sync_counter(k)
                    assert rec["node"] == cob - 0x200 and bytes.fromhex(rec["data"]) == data
            assert d.host_frame(*proto.encode(proto.Sync(proto.sync_counter(k)))) is None
            assert d.host_frame(*proto.encode(proto.HostHeartbeat())) is None
        return d

    a, b, c = run(1), run(1), run(2)
    assert a.dropped == b.dropped != c.dropped
    assert a.setpoints == 10000 and 60 <= len(a.dropped) <= 140
    only = relay.Dropper(1.0, 1, only_node=2)
    assert only.host_frame(0x201, sps[0][0]) is None and only.host_frame(0x202, sps[0][1]) is not None
