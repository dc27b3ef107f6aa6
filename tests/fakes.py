"""A mock bus playing both nodes, for the unit tests of link and upload.

FakeNodes plays both nodes behind a bus object (apply the setpoint at SYNC,
answer with feedback) on a FakeClock; streamed() runs upload's steps on it.
It is a unit-test double only: no python-can interface (virtual,
udp_multicast) stands in for the nodes' bus anywhere (python-can's virtual
interface is opened only to test link/bus.py's own PythonCanBus, in
test_upload_configure.py). End-to-end tests over vcan run the real firmware
through tools/vcan-run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cocontour.link import proto
from cocontour.upload.collector import Collector
from cocontour.upload.setpoints import build_setpoints
from cocontour.upload.stream import stream_lockstep, stream_realtime
from cocontour.upload.watch import start_nodes, wait_for_nodes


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

    y_k = u_k (an ideal servo), so the achieved run must equal the quantised plan;
    after follow_servo(kp, kv, ts) y_k is the eq. (8) servo's instead, as the firmware's.
    Each node sends a heartbeat every 100 ms of the fake clock, as the
    firmware does. latency_s delays each feedback; drop(node, k) and
    silent_from[node] make a live node lose feedback (its heartbeat goes
    on); dead_from[node] = k kills it at SYNC k (no feedback, no heartbeat);
    fault_from[node] = (k, code) puts it in quick stop at SYNC k (EMCY code
    first, then FAULT in every feedback); stall[node] = (t0, t1) is a node
    not scheduled from t0 to t1 of the fake clock: nothing of it goes out
    then (no heartbeat), and what it answered meanwhile goes out at t1.

    Each node is also a two-axis CiA 402 drive, as the firmware is by
    default: an expedited SDO server for the controlwords 0x6040/0x6840
    (0x00 -> switch on disabled, 0x06 -> ready to switch on, 0x07 -> switched
    on, 0x0F -> operation enabled) and the statuswords 0x6041/0x6841 (the
    standard values of those states). With gated (set for upload.run.run, which
    drives the state machine) setpoints are followed only while both axes
    are operation enabled: otherwise the feedback holds and says MISSED.

    Any other expedited SDO write is stored in `od[node]` and confirmed,
    unless refuse[(node, index, sub)] names an abort code for it; reads of
    0x60C2:1/2 and 0x68C2:1/2 give ip_period (value, exponent: 1 ms by default) and any
    stored object its value. A node whose RPDO1 mapping was written as
    0x607A, 0x687A (--pdo standard) takes 8-byte target RPDOs and answers
    each SYNC with TPDO1 = 0x6064, 0x6864 and TPDO2 = 0x6041, 0x6841.
    """

    STATUSWORD = {0x00: 0x0040, 0x06: 0x0021, 0x07: 0x0023, 0x0F: 0x0027}

    def __init__(self, clock: FakeClock | None = None, nodes=(1, 2), boot_states=(0, 127),
                 latency_s: float = 0.0, drop=lambda node, k: False, silent_from=None,
                 ts_s: float = 0.001, dead_from=None, fault_from=None, heartbeat_s: float | None = 0.1,
                 refuse=None, ip_period=(1, -3), stall=None) -> None:
        self.clock = clock or FakeClock()
        self.stall = stall or {}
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
        self.dropped = 0                    # the real bus: frames its receive queue dropped
        self.listening: set[int] | None = None   # listen(): only these ids are read, as the kernel filters
        self.heartbeat_started = False
        self.controlword = {(n, axis): 0x00 for n in nodes for axis in (1, 2)}
        self.held = {n: (0, 0) for n in nodes}
        self.gated = False
        self.servo: tuple[np.ndarray, np.ndarray] | None = None   # follow_servo()
        self.servo_state: dict[int, np.ndarray] = {}
        self.refuse = refuse or {}
        self.ip_period = ip_period
        self.od: dict[int, dict[tuple[int, int], int]] = {n: {} for n in nodes}
        self.set_gains(25.0, 150.0, ts_s)          # the firmware's defaults
        for n in nodes:
            for state in boot_states:
                self._push(0.0, *proto.encode(proto.Heartbeat(n, state)))

    def _stalled(self, node: int, t: float) -> bool:
        t0, t1 = self.stall.get(node, (0.0, 0.0))
        return t0 <= t < t1

    def _push(self, delay: float, cob: int, data: bytes) -> None:
        due = self.clock.now + delay
        if self._stalled(cob & 0x7F, due):
            due = self.stall[cob & 0x7F][1]
        self.queue.append((due, cob, data))
        self.queue.sort(key=lambda e: e[0])

    # the bus interface upload uses
    def send(self, cob_id: int, data: bytes) -> None:
        assert not self.closed
        if self.keep_sent:
            self.sent.append((self.clock.now, cob_id, data))
        if cob_id - 0x600 in self.nodes:
            self._sdo(cob_id - 0x600, data)
            return
        if cob_id - 0x300 in self.nodes and len(data) == 4 and self.state[cob_id - 0x300] == 5:   # RPDO2
            for axis in (1, 2):
                self.controlword[(cob_id - 0x300, axis)] = int.from_bytes(data[2 * axis - 2: 2 * axis], "little")
            return
        if cob_id - 0x200 in self.nodes and self.standard(cob_id - 0x200):      # standard RPDO1
            assert len(data) == 8
            n = cob_id - 0x200
            self.pending[n] = proto.Setpoint(n, int.from_bytes(data[0:4], "little", signed=True),
                                             int.from_bytes(data[4:8], "little", signed=True), -1)
            return
        frame = proto.decode(cob_id, data)
        if isinstance(frame, proto.Nmt):
            for n in self.nodes:
                if frame.node in (0, n):
                    self.state[n] = {proto.NmtCommand.START: 5, proto.NmtCommand.STOP: 4,
                                     proto.NmtCommand.ENTER_PRE_OPERATIONAL: 127}.get(frame.command, 127)
                    if frame.command == proto.NmtCommand.RESET_NODE:  # boot-up, then pre-operational
                        self.od[n].clear()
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
                if sp is not None and sp.counter == -1:
                    sp = proto.Setpoint(n, sp.joint1_raw, sp.joint2_raw, frame.counter)   # standard: any SYNC
                status = 0 if sp is not None and sp.counter == frame.counter else proto.StatusBit.MISSED
                if n in self.fault_from and self.k >= self.fault_from[n][0]:
                    if self.k == self.fault_from[n][0]:
                        self._push(self.latency_s, *proto.encode(proto.Emcy(n, self.fault_from[n][1], 0x11, 0xFF,
                                                                            frame.counter)))
                    status |= proto.StatusBit.FAULT
                if sp is None:
                    sp = proto.Setpoint(n, *self.held[n], frame.counter)
                self.held[n] = (sp.joint1_raw, sp.joint2_raw)
                y1, y2 = self._servo_step(n, sp.joint1_raw, sp.joint2_raw)
                if self.standard(n):
                    sw = 0x0218 if status & proto.StatusBit.FAULT or not self.enabled(n) else 0x1237
                    self._push(self.latency_s, 0x180 + n, y1.to_bytes(4, "little", signed=True)
                               + y2.to_bytes(4, "little", signed=True))
                    self._push(self.latency_s, 0x280 + n, sw.to_bytes(2, "little") * 2)
                    continue
                fb = proto.Feedback(n, y1, y2, proto.feedback_cycle(frame.counter), status)
                self._push(self.latency_s, *proto.encode(fb))
                if (self.k + 1) % 100 == 0 and not self.standard(n):
                    self._push(self.latency_s, *proto.encode(proto.Status(n, 5, status, 0, 0, 0)))
            self.k += 1

    def set_gains(self, kp_1_s: float, kv_1_s: float, ts_s: float) -> None:
        """The gains each node reports in 0x2030 Kp, 0x2031 Kv, 0x2032 Ts (REAL32), as the firmware
        (read-only: a reset keeps them)."""
        import struct

        self.gains = {(index, 0): int.from_bytes(struct.pack("<f", v), "little")
                      for index, v in zip((0x2030, 0x2031, 0x2032), (kp_1_s, kv_1_s, ts_s))}

    def follow_servo(self, kp_1_s: float, kv_1_s: float, ts_s: float) -> None:
        """From now on each axis answers with its eq. (8) servo's position (zero-order hold,
        from rest at its first setpoint, rounded to the quantum), as the firmware, not y = u,
        and reports these gains."""
        from cocontour.core.servo import zoh

        self.servo = zoh(kp_1_s, kv_1_s, ts_s)
        self.set_gains(kp_1_s, kv_1_s, ts_s)

    def _servo_step(self, n: int, u1: int, u2: int) -> tuple[int, int]:
        """(y1, y2) raw reported at this SYNC for setpoints (u1, u2) raw; the servo then moves."""
        if self.servo is None:
            return u1, u2
        phi, gamma = self.servo
        u = np.array([u1, u2], dtype=float) * proto.QUANTUM_RAD
        x = self.servo_state.get(n)
        if x is None:
            x = np.stack([u, np.zeros(2)])          # (position, velocity) x axis
        y = np.rint(x[0] / proto.QUANTUM_RAD).astype(int)
        self.servo_state[n] = phi @ x + gamma[:, None] * u[None, :]
        return int(y[0]), int(y[1])

    def standard(self, n: int) -> bool:
        """RPDO1 mapped as 0x607A, 0x687A (by the SDO writes of upload/configure.py)."""
        od = self.od[n]
        return od.get((0x1600, 0)) == 2 and od.get((0x1600, 1)) == 0x607A0020 and od.get((0x1600, 2)) == 0x687A0020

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
        elif (n, index, sub) in self.refuse:
            reply[0] = 0x80
            reply[4:8] = self.refuse[(n, index, sub)].to_bytes(4, "little")
        elif data[0] in (0x23, 0x27, 0x2B, 0x2F):                          # any other expedited write
            size = 4 - (data[0] >> 2 & 3)
            self.od[n][(index, sub)] = int.from_bytes(data[4:4 + size], "little")
            reply[0] = 0x60
        elif data[0] == 0x40 and index in (0x60C2, 0x68C2) and sub in (1, 2):
            reply[0] = 0x4F
            reply[4] = self.ip_period[sub - 1] & 0xFF
        elif data[0] == 0x40 and (index, sub) in self.gains:
            reply[0] = 0x43
            reply[4:8] = self.gains[(index, sub)].to_bytes(4, "little")
        elif data[0] == 0x40 and (index, sub) in self.od[n]:
            reply[0] = 0x43
            reply[4:8] = self.od[n][(index, sub)].to_bytes(4, "little")
        else:
            reply[0] = 0x80
            reply[4:8] = (0x06020000).to_bytes(4, "little")
        if self.state[n] in (5, 127) and n not in self.dead:
            self._push(self.latency_s, 0x580 + n, bytes(reply))

    def dropped_frames(self) -> int:
        return self.dropped

    def listen(self, cob_ids) -> None:
        self.listening = set(cob_ids)

    def recv_many(self, timeout_s: float):
        """As the real bus: every frame due now; if none, the first within timeout_s and all due then."""
        first = self.recv(timeout_s)
        if first is None:
            return []
        out = [first]
        while (rx := self.recv(0.0)) is not None:
            out.append(rx)
        return out

    def recv(self, timeout_s: float):
        if self.listening is not None:
            self.queue = [e for e in self.queue if e[1] in self.listening]
        while self.heartbeat_s and self.next_heartbeat <= self.clock.now + max(timeout_s, 0.0):
            for n in self.nodes:
                if n not in self.dead and not self._stalled(n, self.next_heartbeat):
                    # its state is read when it goes out (recv below), as a node's heartbeat carries it
                    self.queue.append((self.next_heartbeat, proto.heartbeat_cob_id(n), None))
            if self.heartbeat_started:       # the kernel's BCM heartbeat, read back like any frame
                self.queue.append((self.next_heartbeat, *proto.encode(proto.HostHeartbeat())))
            self.queue.sort(key=lambda e: e[0])
            self.next_heartbeat += self.heartbeat_s
        if self.queue and self.queue[0][0] <= self.clock.now + timeout_s:
            t, cob, data = self.queue.pop(0)
            self.clock.now = max(self.clock.now, t)
            if data is None:
                data = proto.encode(proto.Heartbeat(cob - 0x700, self.state[cob - 0x700]))[1]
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


def streamed(fake: FakeNodes, n: int, realtime: bool = False, timeout_s: float = 1.0, ts_s: float = 0.001,
             window: int = 1, node_timeout_s: float | None = 0.2):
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
        stream_lockstep(fake, col, sps, timeout_s, "vcan0", clock=fake.clock, window=window,
                        node_timeout_s=node_timeout_s)
    return col, raws, late
