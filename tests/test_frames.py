"""link/frames.py and CanBus's short paths, against python-can's own code as the oracle:
struct can_frame packing (build_can_frame / dissect_can_frame), the ancillary data of
recvmsg, and the candump -L line of CanutilsLogWriter."""

from __future__ import annotations

import io
import random
import struct

import can
import pytest
from can.interfaces.socketcan import socketcan as pcan

from cocontour.link import bus as busmod
from cocontour.link import frames, proto

RNG = random.Random(20261217)
FRAMES = [(RNG.randrange(0x800), bytes(RNG.randrange(256) for _ in range(RNG.randrange(9))))
          for _ in range(300)] + [(0x000, b""), (0x7FF, b"\xff" * 8), (0x080, b"\x01")]


@pytest.mark.parametrize("cob,data", FRAMES[:40])
def test_pack_is_python_cans_struct_can_frame(cob, data):
    msg = can.Message(arbitration_id=cob, data=data, is_extended_id=False)
    assert frames.pack(cob, data) == pcan.build_can_frame(msg)


def test_unpack_inverts_pack_and_agrees_with_python_can():
    for cob, data in FRAMES:
        record = frames.pack(cob, data)
        assert frames.unpack(record) == (cob, data)
        can_id, length, _, pdata = pcan.dissect_can_frame(record)
        assert (can_id, bytes(pdata[:length])) == (cob, data)


def test_unpack_keeps_the_flag_bits_and_reads_fd_records():
    rec = struct.pack("=IBBxB8s", 0x123 | frames.CAN_RTR_FLAG, 0, 0, 0, bytes(8))
    assert frames.unpack(rec) == (0x123 | frames.CAN_RTR_FLAG, b"")
    fd = struct.pack("=IBBxx64s", 0x181, 12, 0, bytes(range(64)))
    assert frames.unpack(fd) == (0x181, bytes(range(12)))


def test_ancillary_reads_the_timestamp_and_the_drop_count():
    ts = struct.pack("@ll", 1700000000, 123456789)
    got = frames.ancillary([(frames.SOL_SOCKET, frames.SO_TIMESTAMPNS, ts),
                            (frames.SOL_SOCKET, frames.SO_RXQ_OVFL, struct.pack("=I", 42))])
    assert got == (pytest.approx(1700000000.123456789, abs=1e-6), 42)
    assert frames.ancillary([]) == (None, None)
    assert frames.ancillary([(99, frames.SO_RXQ_OVFL, struct.pack("=I", 1))]) == (None, None)


def writer_line(ts, cob, data, tx, channel="vcan0"):
    buf = io.StringIO()
    w = can.CanutilsLogWriter(buf, channel=channel)
    w.on_message_received(can.Message(timestamp=ts, arbitration_id=cob, data=data,
                                      is_extended_id=False, is_rx=not tx))
    return buf.getvalue()


def test_candump_line_is_the_writers_line_byte_for_byte():
    for i, (cob, data) in enumerate(FRAMES):
        ts = 1700000000.0 + RNG.random() * 1e5
        tx = i % 2 == 0
        assert frames.candump_line(ts, "vcan1", cob, data, tx) == writer_line(ts, cob, data, tx, "vcan1")


def test_candump_log_short_path_keeps_the_writers_clock_rule(tmp_path):
    # CanutilsLogWriter never writes a timestamp older than its first frame's: nor does write_frame
    ours, theirs = tmp_path / "ours.log", tmp_path / "theirs.log"
    log = busmod.CandumpLog(ours, "vcan0")
    ref = can.CanutilsLogWriter(theirs, channel="vcan0")
    for ts, cob, data, tx in [(10.0, 0x80, b"\x01", True), (9.5, 0x181, bytes(7), False),
                              (10.25, 0x77F, b"\x05", True), (10.2, 0x201, bytes(8), True)]:
        log.write_frame(ts, cob, data, transmitted=tx)
        ref.on_message_received(can.Message(timestamp=ts, arbitration_id=cob, data=data,
                                            is_extended_id=False, is_rx=not tx))
    log.close()
    ref.stop()
    assert ours.read_text() == theirs.read_text()
    assert [line.split()[0] for line in ours.read_text().splitlines()] == [
        "(10.000000)", "(10.000000)", "(10.250000)", "(10.200000)"]


def test_the_host_listens_to_every_id_it_reads_and_not_to_a_flood_on_others():
    ids = set(proto.host_receive_ids((1, 2)))
    needed = {0x000, 0x080, 0x77F} | {base + n for n in (1, 2)
                                      for base in (0x080, 0x180, 0x280, 0x200, 0x300, 0x580, 0x600, 0x700)}
    assert ids == needed
    assert 0x001 not in ids and 0x003 not in ids and 0x181 + 2 not in ids    # the flood id: 0x001
    assert len(proto.host_receive_ids((5, 9))) == 3 + 16
