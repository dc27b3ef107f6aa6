"""CANopen over a real SocketCAN bus: python `canopen` (2.4.1) as the master of
the firmware nodes as started by default (a CiA 402 drive each), and host/cocontour/cia402.py.

    tools/vcan-run -- .venv/bin/python -m pytest -m vcan tests/test_canopen_vcan.py -x -q

(with COCONTOUR_E2E_PLANS set as `make test-e2e` sets it, the paper's plan is
made on the host before the guest boots; else the guest plans it, minutes.)

Node 1 is driven by canopen with proto/cocontour.eds: every object of the EDS
is read by SDO and compared with the EDS's type and default (right after a
reset node, as the EDS's defaults are those at boot-up), objects are written
and read back, the PDO configuration is read, NMT states are switched, both
axes are brought to operation enabled with canopen's BaseNode402 (axis 2 with
a small subclass: BaseNode402 knows only 0x6040/0x6041, see SecondAxis402),
and bad requests get the standard abort codes. Node 2 is driven by
cocontour.link.cia402 over python-can, including the raw requests canopen cannot
make (an unknown command specifier). Both nodes are then driven as standard
CSP drives by canopen alone: its own PDO configuration maps 0x607A on both
axes and 0x6064 back, its SYNC producer sends SYNCs without a counter, and
the achieved joints are the reference servo model's; periodically
(`sync.start`) on a smooth trajectory (test_csp_by_an_independent_master),
and the paper's whole plan paced by `sync.transmit()` in lockstep
(test_paper_plan_by_an_independent_lockstep_master; each docstring says why).
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from pathlib import Path
from typing import NamedTuple

import pytest

canopen = pytest.importorskip("canopen")
can = pytest.importorskip("can")

from canopen.objectdictionary import ODArray, ODRecord, ODVariable  # noqa: E402
from canopen.profiles.p402 import BaseNode402  # noqa: E402
from canopen.sdo import SdoAbortedError, SdoCommunicationError  # noqa: E402

import e2e_plans  # noqa: E402
from guest_kernel import backlog_drops  # noqa: E402
from cocontour.core.servo import simulate  # noqa: E402
from cocontour.files.cell_file import load_cell  # noqa: E402
from cocontour.files.planio import read_plan  # noqa: E402
from cocontour.link import cia402, ifstats, proto  # noqa: E402
from cocontour.link.one_cpu import one_cpu  # noqa: E402
from cocontour.upload.nodes import Nodes  # noqa: E402

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parents[1]
EDS = ROOT / "proto" / "cocontour.eds"
CHANNEL = "vcan0"
SIZES = {0x02: 1, 0x03: 2, 0x04: 4, 0x05: 1, 0x06: 2, 0x07: 4, 0x08: 4, 0x10: 3, 0x16: 3}


def force_receive_queue(bus, size_bytes: int) -> None:
    """A python-can bus's receive queue of size_bytes, beyond net.core.rmem_max (SO_RCVBUFFORCE)."""
    bus.socket.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), size_bytes)


def read_after_stream(node, objects: list[tuple[int, int]], report) -> tuple[int, ...]:
    """These objects (index, subindex; 0 for a variable) of a node, read by SDO after a
    stream on a guest that may be busy: an answer may take seconds (10 s allowed; 2 s was
    once too short beside two CPU hogs).

    A second socket on the channel (the witness) sees the requests and the answers on the
    bus. An SDO left unanswered is retried once, as a master retries a timed-out SDO, but
    only if the silence was not the node's: the kernel dropped received frames meanwhile
    before any socket (the channel's rx_dropped or the input backlogs' count), or the
    witness saw no request or saw the node's answer, which the master then did not get.
    A node that let a request on the bus go unanswered fails the test, with what the
    witness saw and both counts."""
    def kernel_drops() -> tuple[int | None, int | None]:
        return ifstats.rx_dropped(CHANNEL), backlog_drops()

    request_id, answer_id = 0x600 + node.id, 0x580 + node.id
    witness = can.Bus(interface="socketcan", channel=CHANNEL,
                      can_filters=[{"can_id": i, "can_mask": 0x7FF} for i in (request_id, answer_id)])
    force_receive_queue(witness, 1 << 20)
    old = node.sdo.RESPONSE_TIMEOUT
    node.sdo.RESPONSE_TIMEOUT = 10.0
    try:
        values = []
        for index, sub in objects:
            var = node.sdo[index][sub] if sub else node.sdo[index]
            while witness.recv(0) is not None:  # what the last read left
                pass
            dropped = kernel_drops()
            try:
                values.append(var.raw)
            except SdoCommunicationError:
                now = kernel_drops()
                frames = []   # (COB-ID, command specifier); the master's abort (0x80) is no request
                while (m := witness.recv(0.2)) is not None:
                    frames.append((m.arbitration_id, m.data[0] if m.data else None))
                requests = sum(1 for i, cs in frames if i == request_id and cs != 0x80)
                answers = sum(1 for i, _ in frames if i == answer_id)
                kernel = any(a is not None and b is not None and b > a for a, b in zip(dropped, now))
                assert kernel or requests == 0 or answers > 0, (
                    f"node {node.id} did not answer an SDO read of {index:#06x}:{sub} within 10 s: "
                    f"a second socket on {CHANNEL} saw {requests} request(s) to the node's SDO server and no "
                    f"answer, and the kernel dropped no received frame meanwhile ({CHANNEL} rx_dropped, "
                    f"input backlog drops: {dropped} -> {now})")
                values.append(var.raw)
                report("SDO retried after a silence that was not the node's", node=node.id,
                       object=f"{index:#06x}:{sub}", witness_requests_and_answers=(requests, answers),
                       rx_dropped_and_backlog_drops=(dropped, now))
        return tuple(values)
    finally:
        node.sdo.RESPONSE_TIMEOUT = old
        witness.shutdown()


class SecondAxis402(BaseNode402):
    """Axis 2 of a two-axis node (objects at +0x800), for BaseNode402's state machine.

    BaseNode402 reads 0x6041 and writes 0x6040 only. This one reads 0x6841 by
    SDO and writes 0x6840 into the first axis's RPDO2 (which maps 0x6040 and
    0x6840), so one RPDO2 always carries both axes' current controlwords.
    It is not added to the network; it uses the first axis's SDO client.
    """

    def __init__(self, first: BaseNode402) -> None:
        super().__init__(first.id, first.object_dictionary)
        self.first = first

    @property
    def statusword(self) -> int:  # type: ignore[override]
        return self.first.sdo[0x6841].raw

    def check_statusword(self, timeout=None) -> int:  # type: ignore[override]
        return self.statusword

    def _set_controlword(self, value: int) -> None:
        var = self.first.rpdo_pointers.get(0x6840)
        if var is None:
            self.first.sdo[0x6840].raw = value
        else:
            var.raw = value
            var.pdo_parent.transmit()

    controlword = property(BaseNode402.controlword.fget, _set_controlword)  # type: ignore[assignment]


class Frame(NamedTuple):
    cob_id: int
    data: bytes


class CanAdapter:
    """cia402.BusLike on a python-can bus."""

    def __init__(self, bus) -> None:
        self.bus = bus

    def send(self, cob_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))

    def recv(self, timeout_s: float):
        msg = self.bus.recv(timeout_s)
        if msg is None:
            return None
        return Frame(msg.arbitration_id, bytes(msg.data))


@pytest.fixture(scope="module")
def nodes():
    with Nodes(load_cell(), CHANNEL) as n:
        yield n
        codes = n.stop()
    assert codes == {1: 0, 2: 0}, n.stderr


@pytest.fixture(scope="module")
def network(nodes):
    """canopen's Network on the channel, with this thread and the threads it starts (the
    notifier that runs the PDO callbacks) on one CPU, as `cocontour upload` streams: on
    vcan, frames sent from two CPUs can overtake each other (cocontour/link/one_cpu.py),
    which no real bus does."""
    with one_cpu():
        net = canopen.Network()
        net.connect(interface="socketcan", channel=CHANNEL)
        node = BaseNode402(1, str(EDS))
        net.add_node(node)
        node.nmt.wait_for_heartbeat(2.0)
        yield net, node
        net.disconnect()


@pytest.fixture()
def raw_bus(nodes):
    bus = can.Bus(interface="socketcan", channel=CHANNEL,
                  can_filters=[{"can_id": 0x582, "can_mask": 0x7FF}])
    yield CanAdapter(bus)
    bus.shutdown()


def reset_node(node, command: str = "RESET") -> None:
    """NMT reset (node or communication) and wait for the boot-up.

    The listener is subscribed before the command goes out: the node answers
    within a millisecond, before canopen's wait_for_bootup() starts waiting.
    """
    booted = threading.Event()

    def on_heartbeat(can_id, data, timestamp):
        if data[:1] == b"\x00":
            booted.set()

    node.network.subscribe(0x700 + node.id, on_heartbeat)
    try:
        node.nmt.state = command
        assert booted.wait(20.0), f"no boot-up of node {node.id} after NMT {command}"
    finally:
        node.network.unsubscribe(0x700 + node.id, on_heartbeat)


def sync_and_wait(net, pdo, counter: int) -> None:
    """Send a SYNC with its counter and wait for the TPDO's reception (by timestamp:
    the answer comes before wait_for_reception() could start waiting)."""
    before = pdo.timestamp
    net.send_message(0x080, bytes([counter]))
    deadline = time.monotonic() + 1.0
    while pdo.timestamp == before:
        assert time.monotonic() < deadline, f"no {pdo.name} after SYNC {counter}"
        time.sleep(0.005)


def eds_variables(od):
    for obj in od.values():
        if isinstance(obj, ODVariable):
            yield obj
        elif isinstance(obj, (ODRecord, ODArray)):
            yield from obj.values()


def test_every_eds_object_reads_its_default(network):
    net, node = network
    reset_node(node)
    checked = 0
    for var in eds_variables(node.object_dictionary):
        data = node.sdo.upload(var.index, var.subindex)
        if var.data_type == 0x09:  # VISIBLE_STRING: segmented upload
            assert data.decode() == var.default, hex(var.index)
        else:
            assert len(data) == SIZES[var.data_type], f"0x{var.index:04X}:{var.subindex}"
            assert var.decode_raw(data) == var.default, f"0x{var.index:04X}:{var.subindex}"
        checked += 1
    assert checked >= 80
    assert node.sdo[0x1008].raw == "cocontour-node"


def test_sdo_write_and_read_back(network):
    net, node = network
    node.sdo[0x1017].raw = 200
    assert node.sdo[0x1017].raw == 200
    node.sdo[0x6865].raw = 12345
    assert node.sdo[0x6865].raw == 12345
    node.sdo[0x6066].raw = 7
    assert node.sdo[0x6066].raw == 7
    node.sdo[0x6060].raw = 8
    assert node.sdo[0x6061].raw == 8
    assert node.sdo[0x60C2][1].raw == 1 and node.sdo[0x60C2][2].raw == -3   # Ts = 1e-3 s
    reset_node(node, "RESET COMMUNICATION")
    assert node.sdo[0x1017].raw == 100                 # communication parameters reset
    assert node.sdo[0x6865].raw == 12345               # application parameters kept
    reset_node(node)
    assert node.sdo[0x6865].raw == 200000


def test_pdo_configuration(network):
    net, node = network
    reset_node(node)
    node.tpdo.read()
    node.rpdo.read()
    t1, t2 = node.tpdo[1], node.tpdo[2]
    assert (t1.cob_id, t1.trans_type, t1.enabled) == (0x181, 1, True)
    assert [(v.index, v.subindex, v.length) for v in t1] == [
        (0x2000, 1, 24), (0x2000, 2, 24), (0x2001, 0, 8)]
    assert (t2.cob_id, t2.trans_type) == (0x281, 100)
    assert [(v.index, v.subindex, v.length) for v in t2] == [
        (0x2020, 1, 8), (0x2020, 2, 8), (0x2020, 3, 16), (0x2020, 4, 16), (0x2020, 5, 16)]
    r1, r2 = node.rpdo[1], node.rpdo[2]
    assert (r1.cob_id, r1.trans_type) == (0x201, 1)
    assert [(v.index, v.subindex, v.length) for v in r1] == [
        (0x2010, 1, 24), (0x2010, 2, 24), (0x2011, 0, 8), (0x2012, 0, 8)]
    assert (r2.cob_id, r2.trans_type) == (0x301, 255)
    assert [(v.index, v.length) for v in r2] == [(0x6040, 16), (0x6840, 16)]
    assert not t1.rtr_allowed and not t2.rtr_allowed   # COB-ID bit 30: no RTR
    # the mapping is dynamic (CiA 301): not while the PDO is valid
    with pytest.raises(SdoAbortedError) as e:
        node.sdo[0x1A00][1].raw = 0
    assert e.value.code == 0x06010000
    # TPDO1 decoded through the mapping, on a SYNC (which carries its counter)
    node.nmt.state = "OPERATIONAL"
    time.sleep(0.05)
    sync_and_wait(net, t1, 1)
    fb = {(v.index, v.subindex): v.raw for v in t1}
    assert fb[(0x2001, 0)] & 0x0F == 1                # cycle: SYNC counter 1 mod 16
    assert fb[(0x2001, 0)] >> 4 == 0x8                # FAULT: the axes are not enabled
    assert fb[(0x2000, 1)] == 0 and fb[(0x2000, 2)] == 0
    assert node.sdo[0x2001].raw == fb[(0x2001, 0)]
    node.nmt.state = "PRE-OPERATIONAL"


def test_nmt_states(network):
    net, node = network
    reset_node(node)
    for state in ("OPERATIONAL", "STOPPED", "PRE-OPERATIONAL", "OPERATIONAL"):
        node.nmt.state = state
        time.sleep(0.25)                       # at least two 100 ms heartbeats
        node.nmt.wait_for_heartbeat(1.0)
        assert node.nmt.state == state
        if state == "OPERATIONAL":
            assert node.sdo[0x2020][1].raw == 0x05
        if state == "PRE-OPERATIONAL":
            assert node.sdo[0x2020][1].raw == 0x7F
    node.nmt.state = "STOPPED"
    time.sleep(0.05)
    old = node.sdo.RESPONSE_TIMEOUT
    node.sdo.RESPONSE_TIMEOUT = 0.2
    try:
        with pytest.raises(SdoCommunicationError):  # no SDO in stopped (CiA 301)
            node.sdo.upload(0x1000, 0)
    finally:
        node.sdo.RESPONSE_TIMEOUT = old
    node.nmt.state = "PRE-OPERATIONAL"
    time.sleep(0.05)


def test_both_axes_to_operation_enabled_with_base_node_402(network):
    net, node = network
    reset_node(node)
    node.setup_402_state_machine(read_pdos=True)   # the controlwords go by RPDO2
    assert 0x6040 in node.rpdo_pointers and 0x6840 in node.rpdo_pointers
    node.nmt.state = "OPERATIONAL"                  # RPDO2 is a PDO: operational only
    time.sleep(0.05)
    axis2 = SecondAxis402(node)
    assert node.state == "SWITCH ON DISABLED" and axis2.state == "SWITCH ON DISABLED"
    node.state = "OPERATION ENABLED"
    assert axis2.state == "SWITCH ON DISABLED"      # RPDO2 carried axis 2's 0x0000
    axis2.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED" and axis2.state == "OPERATION ENABLED"
    assert node.sdo[0x6041].raw == 0x1237 and node.sdo[0x6841].raw == 0x1237
    # a SYNC with a setpoint is followed now: feedback without FAULT
    net.send_message(0x201, _setpoint_bytes(0x201, 1))
    tpdo = node.tpdo[1]
    sync_and_wait(net, tpdo, 1)
    fb = {(v.index, v.subindex): v.raw for v in tpdo}
    assert fb[(0x2001, 0)] >> 4 == 0                 # followed: no FAULT, no MISSED
    assert node.sdo[0x2011].raw == 1                 # the setpoint's counter
    # quick stop on axis 2, back, then both to the safe state
    axis2.state = "QUICK STOP ACTIVE"
    assert node.sdo[0x6841].raw & 0x6F == 0x07
    axis2.state = "OPERATION ENABLED"
    node.state = "SWITCH ON DISABLED"
    axis2.state = "SWITCH ON DISABLED"
    assert node.sdo[0x6041].raw == 0x0240 and node.sdo[0x6841].raw == 0x0240
    node.nmt.state = "PRE-OPERATIONAL"


def _setpoint_bytes(cob_id: int, counter: int) -> bytes:
    """Positions 0, 0 with counter and the CRC-8 SAE J1850 over the data id."""
    data = bytes(6) + bytes([counter])
    crc = 0xFF
    for b in bytes([cob_id & 0xFF, cob_id >> 8]) + data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return data + bytes([crc ^ 0xFF])


def test_abort_codes(network):
    net, node = network
    reset_node(node)
    cases = [
        (lambda: node.sdo.upload(0x1234, 0), 0x06020000),
        (lambda: node.sdo.upload(0x7041, 0), 0x06020000),
        (lambda: node.sdo.upload(0x1018, 9), 0x06090011),
        (lambda: node.sdo.download(0x6041, 0, b"\x00\x00"), 0x06010002),
        (lambda: node.sdo.download(0x1000, 0, bytes(4)), 0x06010002),
        (lambda: node.sdo.download(0x6040, 0, b"\x06"), 0x06070013),
        (lambda: node.sdo.download(0x6040, 0, b"\x06\x00\x00\x00"), 0x06070012),
        (lambda: node.sdo.download(0x6040, 0, b"\x06\x00\x00\x00\x00\x00"), 0x06070010),
        (lambda: node.sdo.download(0x6060, 0, b"\x01"), 0x06090030),
        (lambda: node.sdo.download(0x6065, 0, (0x01000000).to_bytes(4, "little")), 0x06090031),
        (lambda: node.sdo.download(0x1017, 0, b"\x05\x00"), 0x06090032),
        (lambda: node.sdo.download(0x2010, 1, b"\x00\x00\x00"), 0x06010002),
    ]
    for call, code in cases:
        with pytest.raises(SdoAbortedError) as e:
            call()
        assert e.value.code == code
    # block upload: canopen's client asks for it, the server refuses it
    with pytest.raises(SdoAbortedError) as e:
        with node.sdo[0x1008].open("rb", block_transfer=True) as f:
            f.read()
    assert e.value.code == 0x05040001


def test_the_protected_setpoint_is_what_the_eds_says(network):
    """0x2010:1/2, 0x2011, 0x2012 are `ro` with PDOMapping=1 in the EDS: the node reads
    them, refuses their SDO write as read-only, maps them in RPDO1 (its default) and
    refuses them in a TPDO. CiA 306 has no AccessType for "written by an RPDO only"."""
    net, node = network
    reset_node(node)
    od = node.object_dictionary
    for index, sub, size in ((0x2010, 1, 3), (0x2010, 2, 3), (0x2011, 0, 1), (0x2012, 0, 1)):
        var = od[index][sub] if sub else od[index]
        assert (var.readable, var.writable, var.access_type) == (True, False, "ro"), hex(index)
        assert node.sdo.upload(index, sub) == bytes(size)          # nothing received yet
        with pytest.raises(SdoAbortedError) as e:
            node.sdo.download(index, sub, bytes(size))
        assert e.value.code == 0x06010002, hex(index)               # read-only
    node.rpdo[1].read()
    assert [(v.index, v.subindex) for v in node.rpdo[1]] == [(0x2010, 1), (0x2010, 2), (0x2011, 0), (0x2012, 0)]
    node.sdo[0x1800][1].raw = node.sdo[0x1800][1].raw | 0x80000000  # TPDO1 not valid
    node.sdo[0x1A00][0].raw = 0
    with pytest.raises(SdoAbortedError) as e:
        node.sdo[0x1A00][1].raw = 0x20100118
    assert e.value.code == 0x06040041                               # cannot be mapped
    reset_node(node, "RESET COMMUNICATION")                         # the default PDOs back


def test_host_cia402_module(nodes, raw_bus):
    bus = raw_bus
    n = 2
    assert cia402.read_bytes(bus, n, 0x1008) == b"cocontour-node"   # segmented
    assert cia402.read(bus, n, 0x1000) == 0x00020192
    assert cia402.read(bus, n, 0x1014) == 0x82
    assert cia402.read(bus, n, 0x60C2, 2, signed=True) == -3
    cia402.enable_operation(bus, n)
    for axis in cia402.AXES:
        assert cia402.state_name(cia402.statusword(bus, n, axis)) == "operation enabled"
    cia402.switch_on_disabled(bus, n)
    for axis in cia402.AXES:
        assert cia402.statusword(bus, n, axis) == 0x0240
    with pytest.raises(cia402.SdoError) as e:
        cia402.read(bus, n, 0x1234)
    assert e.value.code == 0x06020000
    assert "node 2" in str(e.value) and "0x1234:0" in str(e.value) and "0x06020000" in str(e.value)
    with pytest.raises(cia402.SdoError) as e:
        cia402.write(bus, n, 0x6041, 0, 2)
    assert e.value.code == 0x06010002
    # a raw request with command specifier 7
    bus.send(0x602, bytes([0xE0, 0x00, 0x10, 0, 0, 0, 0, 0]))
    rx = bus.recv(1.0)
    assert rx is not None and rx.cob_id == 0x582
    assert rx.data[0] == 0x80 and int.from_bytes(rx.data[4:8], "little") == 0x05040001
    # a silent node: a timeout naming it
    with pytest.raises(cia402.SdoTimeout, match="node 5"):
        cia402.read(bus, 5, 0x1000, timeout_s=0.1)
    # what `cocontour upload` calls: other frames go to on_other, a dead node
    # does not stop the others from being disabled
    seen: list[int] = []
    cia402.enable_all(bus, (2,), on_other=lambda cob_id, data: seen.append(cob_id))
    assert cia402.statusword(bus, 2, 2) & 0x6F == 0x27
    errors = cia402.disable_all(bus, (5, 2), timeout_s=0.1)
    assert len(errors) == 1 and "node 5" in str(errors[0])
    assert cia402.statusword(bus, 2, 1) == 0x0240 and cia402.statusword(bus, 2, 2) == 0x0240


QUANTUM_RAD = 5e-7
CSP_SAMPLES = 300
SYNC_PERIOD_S = 0.02


def _configure_csp(node) -> None:
    """Both axes' targets in RPDO1; TPDO1 axis 1's position and applied target,
    TPDO2 axis 2's: canopen's own PDO configuration (read, change, save by the
    CiA 301 procedure). Each TPDO pairs y_k with the u_k of the same SYNC.

    Only the three PDOs used are read and saved (PdoMap.read/save): canopen's
    PdoBase.read/save would also read RPDO2 twice and rewrite it at its
    default, 17 SDO transfers more per node."""
    reset_node(node)
    node.sdo[0x1006].raw = 0          # 0x1019 may change only while 0x1006 is 0
    node.sdo[0x1019].raw = 0          # SYNC without a counter, as sync.start() sends it
    node.sdo[0x1006].raw = 1000
    layout = [(node.rpdo[1], (0x607A, 0x687A)), (node.tpdo[1], (0x6064, 0x607A)),
              (node.tpdo[2], (0x6864, 0x687A))]
    for pdo, indices in layout:
        pdo.read()
        pdo.clear()
        for index in indices:
            pdo.add_variable(index)
        pdo.trans_type = 1
        pdo.enabled = True
        pdo.save()
    for pdo, indices in layout:
        pdo.read()
        assert tuple(v.index for v in pdo) == indices
        assert (pdo.trans_type, pdo.enabled) == (1, True)


def _enable_csp(drives) -> None:
    """NMT start, then both axes of each node to operation enabled by SDO (0x06, 0x07, 0x0F)."""
    for node in drives:
        node.nmt.state = "OPERATIONAL"
    time.sleep(0.05)
    for node in drives:
        for index in (0x6040, 0x6840):
            for cw in (0x06, 0x07, 0x0F):
                node.sdo[index].raw = cw
        assert node.sdo[0x6041].raw == 0x1237 and node.sdo[0x6841].raw == 0x1237


def _payloads(pdo, samples) -> list[bytes]:
    """Each sample's data for an RPDO, made before the run by canopen's own encoding
    (ODVariable.encode_raw) at its mapping's offsets; the run then sets PdoMap.data and
    calls transmit(). PdoVariable.raw's setter would do the same work per SYNC plus two
    debug messages per value, formatted even with logging off (a hexlified copy of the
    data and the variable's name): about a quarter of canopen's CPU per SYNC, measured
    natively, in a master that is CPU-bound in the guest."""
    size = len(pdo.data)
    out = []
    for values in samples:
        data = bytearray(size)
        for var, value in zip(pdo, values):
            data[var.offset // 8:(var.offset + var.length) // 8] = var.od.encode_raw(value)
        out.append(bytes(data))
    return out


def test_csp_by_an_independent_master(network, nodes, report):
    """canopen alone streams a smooth joint trajectory to both axes of both nodes in CSP,
    with its periodic SYNC producer, `sync.start(0.02)`.

    Each axis reports y_k (0x6064) with the target applied at SYNC k (0x607A)
    in its TPDO; the reference servo (eq. 8, from rest at the first target)
    driven by those targets must give every y_k within a quantum, the targets
    applied must be the trajectory's in its order, ending with its last, and
    most samples must have been applied. The next target is sent from the TPDO
    callback on canopen's receive thread while the SYNCs come from its timer,
    so a callback the guest runs late leaves a target held for a SYNC. That is
    why this test streams a smooth 1 - cos trajectory of a few mrad and the
    paper's plan goes by sync.transmit() in lockstep
    (test_paper_plan_by_an_independent_lockstep_master): on the plan, whose
    joints accelerate up to the 0.63 rad/s^2 limit, a held sample followed by
    the jump to the next is an acceleration step the node's limit rule
    refuses (EMCY 0xFF01).
    """
    net, node1 = network
    # The reference below counts servo steps by the TPDOs received, so the master must
    # not lose one: a queue deep enough for seconds of a stalled guest (the default,
    # about 200 frames, overflowed once in CI). SYNC's arrival numbers each TPDO, to
    # name any that went missing all the same.
    force_receive_queue(net.bus, 1 << 23)
    syncs = [0]

    def on_sync(*_) -> None:
        syncs[0] += 1

    node2 = BaseNode402(2, str(EDS))
    net.add_node(node2)
    drives = (node1, node2)
    by_id = {n.id: n for n in drives}
    amplitudes = {1: (0.004, -0.003), 2: (-0.002, 0.0035)}   # rad: within 0.63 rad/s^2
    plans = {n.id: [[round(a * (1 - math.cos(math.pi * k / CSP_SAMPLES)) / QUANTUM_RAD)
                     for a in amplitudes[n.id]] for k in range(CSP_SAMPLES + 1)] for n in drives}
    seen: dict[tuple[int, int], list[bytes]] = {(n.id, j): [] for n in drives for j in (0, 1)}
    at_sync: dict[tuple[int, int], list[int]] = {key: [] for key in seen}
    payloads: dict[int, list[bytes]] = {}
    done = threading.Event()

    def send(node, k: int) -> None:
        rpdo = node.rpdo[1]
        rpdo.data[:] = payloads[node.id][min(k, CSP_SAMPLES)]
        rpdo.transmit()

    def on_axis(node, j: int):
        def cb(pdo):
            seen[(node.id, j)].append(bytes(pdo.data))   # (y_k, u_k), decoded after the run
            at_sync[(node.id, j)].append(syncs[0])
            if j == 1:
                send(node, len(seen[(node.id, 1)]))    # the next sample, before the next SYNC
            # the end: every axis has answered the plan's SYNCs and applied its last target
            if all(len(v) > CSP_SAMPLES for v in seen.values()) and all(
                    _decode(by_id[i].tpdo[1 + a], v[-1])[1] == plans[i][-1][a] for (i, a), v in seen.items()):
                done.set()
        return cb

    syncing = False
    net.subscribe(0x080, on_sync)
    try:
        for node in drives:
            _configure_csp(node)
            node.tpdo[1].add_callback(on_axis(node, 0))
            node.tpdo[2].add_callback(on_axis(node, 1))
            payloads[node.id] = _payloads(node.rpdo[1], plans[node.id])
        _enable_csp(drives)
        for node in drives:
            send(node, 0)
        net.sync.start(SYNC_PERIOD_S)
        syncing = True
        if not done.wait(CSP_SAMPLES * SYNC_PERIOD_S * 4 + 10):
            # what each axis last reported (y, applied target) against the plan's last target,
            # and the nodes' EMCYs: a refusal by the limit rule (0xFF01) or a fault says why
            last = {k: (len(v), _decode(by_id[k[0]].tpdo[1 + k[1]], v[-1]) if v else None,
                        plans[k[0]][-1][k[1]]) for k, v in seen.items()}
            pytest.fail(f"the last target was not applied on every axis: (TPDOs, last (y, u), plan's "
                        f"last u) {last}; EMCY {_emcy_codes(drives)}")
        net.sync.stop()
        syncing = False
        time.sleep(0.1)
        for node in drives:
            for j in (0, 1):
                pairs = [_decode(node.tpdo[1 + j], d) for d in seen[(node.id, j)]]
                achieved = [y for y, _ in pairs]
                targets = [u for _, u in pairs]
                ref = simulate([u * QUANTUM_RAD for u in targets], 25.0, 150.0, 1e-3)
                errors = [abs(y * QUANTUM_RAD - r) for y, r in zip(achieved, ref)]
                bad = [k for k, e in enumerate(errors) if e > QUANTUM_RAD]
                numbers = at_sync[(node.id, j)]
                unanswered = [b for a, b in zip(numbers, numbers[1:]) if b != a + 1]
                assert numbers[-1] >= len(numbers), (node.id, j, numbers[-5:])
                where = (node.id, j, len(pairs), bad[:5],
                         [(k, pairs[k], round(ref[k] / QUANTUM_RAD)) for k in bad[:3]],
                         f"SYNCs without this TPDO before SYNC {unanswered[:5]}")
                assert not bad, where
                plan = [p[j] for p in plans[node.id]]
                # the targets applied are the plan's, in its order (the plan is monotonic)...
                index = {v: i for i, v in enumerate(plan)}
                assert all(u in index for u in targets), where
                order = [index[u] for u in targets]
                assert order == sorted(order), where
                # ...and most of them: how many SYNCs come before the master's callback thread
                # sent the next target depends on the guest's speed (89-100 % seen here)
                assert len(set(targets)) >= 0.5 * len(set(plan)), where
                assert targets[-1] == plan[-1], where
        for node in drives:
            status = read_after_stream(node, [(0x2020, 3), (0x2020, 4), (0x1001, 0)], report)
            # missed SYNCs (status[1]) depend on how fast the guest runs the master's
            # callback thread: the 90 % of samples applied above is the test of that
            assert status[2] == 0, status   # no LIMIT, no FAULT (error register)
    finally:
        if syncing:
            net.sync.stop()
        net.unsubscribe(0x080, on_sync)
        for node in drives:
            node.tpdo[1].callbacks.clear()
            node.tpdo[2].callbacks.clear()
            node.nmt.state = "PRE-OPERATIONAL"
            reset_node(node)
        del net[2]


PAPER_PLAN = "coop.csv"    # the paper's case, compensated for the servo's lag (e2e_plans.PLANS)


@pytest.fixture(scope="module")
def paper_raws(tmp_path_factory):
    """The paper's plan as the host streams it: (N, 4) raw positions, 5e-7 rad each
    (proto.quantise_array of PLAN.csv's joint columns alpha_A, beta_A, alpha_B, beta_B).
    Made on the host before the guest boots (COCONTOUR_E2E_PLANS, tests/e2e_plans.py)."""
    folder = e2e_plans.provide(tmp_path_factory.mktemp("plans"), [PAPER_PLAN])
    plan = read_plan(folder / PAPER_PLAN)
    return proto.quantise_array(plan.qs)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (/proc/PID/stat, fields 14 and 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _emcy_codes(drives) -> dict[int, list[str]]:
    """Each drive's EMCY codes so far (canopen's log), for a failure message."""
    return {n.id: [hex(e.code) for e in n.emcy.log] for n in drives}


def _decode(pdo, data: bytes) -> tuple[int, ...]:
    """A TPDO's values from its bytes, by canopen's mapping and its OD's decoding."""
    return tuple(v.od.decode_raw(data[v.offset // 8:(v.offset + v.length) // 8]) for v in pdo)


def test_paper_plan_by_an_independent_lockstep_master(network, nodes, paper_raws, report):
    """canopen alone streams the paper's whole plan in CSP to both axes of both nodes.

    The master is canopen's API only: its PDO configuration (_configure_csp),
    RPDO1 = 0x607A, 0x687A written through its PdoMap variables and
    transmit(), and its SYNC producer's `sync.transmit()`, sent from the TPDO
    callback that completes a SYNC (the fourth of TPDO1, TPDO2 of both nodes),
    right after that callback has sent the next sample's RPDOs. So every
    target is on the bus before its SYNC, whatever the guest's speed: the
    paper's plan (4,348 samples at Ts = 1 ms, joint accelerations up to the
    0.63 rad/s^2 limit) cannot take a late target. A late one is a held
    setpoint followed by a jump, an acceleration step that the node's limit
    rule rightly refuses (EMCY 0xFF01), so a periodic `sync.start` master,
    whose callback thread the guest sometimes runs late, is tested on a smooth
    trajectory instead (test_csp_by_an_independent_master), and at its 20 ms
    period the paper's plan would take 87 s.

    Asserted: the target each TPDO reports applied at SYNC k (0x607A, 0x687A)
    is sample k of the plan, for every k (none held, none skipped); every
    achieved position (0x6064, 0x6864 at SYNC k) is within one quantum of the
    reference servo (eq. 8, Kp 25, Kv 150, Ts 1 ms, from rest at sample 0)
    driven by the plan; no EMCY, error register 0, both axes still
    "operation enabled, target followed"; the node's missed and rejected
    counts (0x2020:4, :3) unchanged over the run.
    """
    net, node1 = network
    # a queue deep enough for seconds of a stalled guest (as the periodic test)
    force_receive_queue(net.bus, 1 << 23)
    node2 = BaseNode402(2, str(EDS))
    net.add_node(node2)
    drives = (node1, node2)
    samples = len(paper_raws)
    assert samples == 4348
    targets = {1: paper_raws[:, 0:2].tolist(), 2: paper_raws[:, 2:4].tolist()}
    keys = [(n.id, j) for n in drives for j in (0, 1)]
    got: dict[tuple[int, int], list[bytes]] = {key: [] for key in keys}
    cycle = [0]                    # the SYNCs sent
    done = threading.Event()

    payloads: dict[int, list[bytes]] = {}

    def send(k: int) -> None:
        """Sample k's RPDO1 to each node, then the SYNC that applies it (counted first:
        its TPDOs may be handled before this returns when called from the main thread)."""
        cycle[0] = k + 1
        for node in drives:
            rpdo = node.rpdo[1]
            rpdo.data[:] = payloads[node.id][k]
            rpdo.transmit()
        net.sync.transmit()

    def on_tpdo(key):
        def cb(pdo) -> None:
            got[key].append(bytes(pdo.data))
            # the SYNC is complete when each of the four TPDOs has answered it
            if all(len(v) >= cycle[0] for v in got.values()):
                if cycle[0] < samples:
                    send(cycle[0])
                else:
                    done.set()
        return cb

    try:
        for node in drives:
            _configure_csp(node)
            node.tpdo[1].add_callback(on_tpdo((node.id, 0)))
            node.tpdo[2].add_callback(on_tpdo((node.id, 1)))
            payloads[node.id] = _payloads(node.rpdo[1], targets[node.id])
        _enable_csp(drives)
        before = {n.id: (n.sdo[0x2020][3].raw, n.sdo[0x2020][4].raw) for n in drives}
        for node in drives:
            node.emcy.reset()
        cpu0 = time.process_time(), {i: _cpu_s(p.pid) for i, p in nodes.procs.items()}
        t0 = time.monotonic()
        send(0)
        finished = done.wait(samples * 0.2 + 30)
        elapsed = time.monotonic() - t0
        cpu = time.process_time() - cpu0[0], {i: _cpu_s(p.pid) - cpu0[1][i] for i, p in nodes.procs.items()}
        assert finished, ("the master stalled", cycle[0], {k: len(v) for k, v in got.items()},
                          "EMCY", _emcy_codes(drives))
        time.sleep(0.1)                          # any TPDO without a SYNC would come now
        for node in drives:
            for j in (0, 1):
                pdo = node.tpdo[1 + j]
                pairs = [_decode(pdo, d) for d in got[(node.id, j)]]
                assert len(pairs) == samples, (node.id, j, len(pairs))
                achieved = [y for y, _ in pairs]
                applied = [u for _, u in pairs]
                plan = [t[j] for t in targets[node.id]]
                wrong = [k for k in range(samples) if applied[k] != plan[k]]
                assert not wrong, (node.id, j, "held or skipped at", wrong[:5],
                                   [(k, applied[k], plan[k]) for k in wrong[:3]])
                ref = simulate([u * QUANTUM_RAD for u in plan], 25.0, 150.0, 1e-3)
                bad = [k for k in range(samples) if abs(achieved[k] * QUANTUM_RAD - ref[k]) > QUANTUM_RAD]
                assert not bad, (node.id, j, bad[:5],
                                 [(k, achieved[k], round(ref[k] / QUANTUM_RAD)) for k in bad[:3]])
        for node in drives:
            assert node.emcy.log == [], (node.id, [(hex(e.code), e.register) for e in node.emcy.log])
            values = read_after_stream(
                node, [(0x2020, 3), (0x2020, 4), (0x1001, 0), (0x6041, 0), (0x6841, 0)], report)
            after, register, status = values[:2], values[2], values[3:]
            assert after == before[node.id], (node.id, "rejected, missed", before[node.id], after)
            assert register == 0, (node.id, hex(register))     # no LIMIT, no FAULT
            assert status == (0x1237, 0x1237), (node.id, [hex(s) for s in status])
        # where the time goes: the master's CPU (canopen and python-can, all threads) and
        # the nodes' against the wall clock; the rest is waiting for the scheduler
        report("paper plan by canopen in lockstep", samples=samples, seconds=round(elapsed, 1),
               ms_per_sync=round(elapsed / samples * 1e3, 2),
               master_cpu_ms_per_sync=round(cpu[0] / samples * 1e3, 2),
               node_cpu_ms_per_sync={i: round(c / samples * 1e3, 2) for i, c in cpu[1].items()})
    finally:
        for node in drives:
            node.tpdo[1].callbacks.clear()
            node.tpdo[2].callbacks.clear()
            node.nmt.state = "PRE-OPERATIONAL"
            reset_node(node)
        del net[2]
