"""link/frames.py, link/outbox.py and CanBus's short paths, against python-can's own code as
the oracle: struct can_frame packing (build_can_frame / dissect_can_frame), the ancillary
data of recvmsg, the candump -L line of CanutilsLogWriter; and a stream's bursts
(CanBus.send_cycles) against frames.pack, frame by frame, over a socketpair."""

from __future__ import annotations

import io
import random
import struct

import can
import numpy as np
import pytest
from can.interfaces.socketcan import socketcan as pcan

from cocontour.link import bus as busmod
from cocontour.core.errors import BusError
from cocontour.link import frames, mmsg, outbox, proto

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


# --- link/outbox.py and CanBus.send_cycles: a stream's frames packed ahead, a burst a call ---------

def plan_cycles(n=2100, block=1024):
    # more cycles than a block, data lengths 8, 8 and 1 (setpoints and SYNC), a 240-row SYNC column
    rng = np.random.default_rng(7)
    a, b = rng.integers(0, 256, (n, 8), dtype=np.uint8), rng.integers(0, 256, (n, 8), dtype=np.uint8)
    syncs = np.arange(1, 241, dtype=np.uint8).reshape(240, 1)
    return outbox.CycleFrames([(0x201, a), (0x202, b), (0x080, syncs)], n, block), a, b


def test_cycle_frames_are_packs_records_and_the_writers_lines():
    cf, a, b = plan_cycles()
    for k in (0, 1, 239, 240, 1023, 1024, 1025, 2099):
        assert cf.frames(k) == [(0x201, a[k].tobytes()), (0x202, b[k].tobytes()), (0x080, bytes([k % 240 + 1]))]
        base = cf.load(k)
        f = cf.per_cycle
        i = (k - base) * f
        assert [bytes(cf.record(i + j)) for j in range(f)] == [frames.pack(*fr) for fr in cf.frames(k)]
        ts = 1700000000.0 + k * 1e-3
        want = "".join(writer_line(ts, cob, data, True) for cob, data in cf.frames(k))
        assert cf.text(i, i + f, f"({ts:f}) vcan0 ") == want
        assert cf.text(i + 1, i + 2, f"({ts:f}) vcan0 ") == writer_line(ts, *cf.frames(k)[1], True)


@pytest.mark.parametrize("batched", [True, False], ids=["sendmmsg", "send"])
def test_send_cycles_sends_every_frame_in_order_and_logs_them(tmp_path, monkeypatch, batched):
    import socket

    if not batched:
        monkeypatch.setattr(mmsg, "SENDMMSG", None)
    elif mmsg.SENDMMSG is None:
        pytest.skip("no sendmmsg in this C library")
    cf, _, _ = plan_cycles(n=1100, block=1024)
    host, peer = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    log = tmp_path / "run.log"
    bus = busmod.CanBus.over_socket(host, "vcan0", log)
    got = []
    try:
        bursts = [(0, 1), (1, 9)] + [(k, k + 10) for k in range(9, 1099, 10)] + [(1099, 1100)]   # 1019..1029 spans two blocks
        for k0, k1 in bursts:
            bus.send_cycles(cf, k0, k1)
            while len(got) < 3 * k1:
                got.append(peer.recv(frames.CANFD_MTU))
    finally:
        bus.close()
        peer.close()
    assert got == [frames.pack(*fr) for k in range(1100) for fr in cf.frames(k)]
    lines = log.read_text().splitlines()
    assert len(lines) == 3 * 1100
    for k in (0, 5, 1023, 1024, 1099):
        for j, (cob, data) in enumerate(cf.frames(k)):
            ts = float(lines[3 * k + j].split()[0][1:-1])
            assert lines[3 * k + j] + "\n" == writer_line(ts, cob, data, True)


def test_send_cycles_says_how_many_frames_went_out_when_it_fails():
    import socket

    cf, _, _ = plan_cycles(n=10)
    host, peer = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    peer.close()
    bus = busmod.CanBus.over_socket(host, "vcan0")
    try:
        with pytest.raises(BusError, match="cannot send frame 0x201 on vcan0") as err:
            bus.send_cycles(cf, 2, 5)
        assert err.value.frames_sent == 0
    finally:
        bus.close()


def test_received_frames_logged_a_batch_at_a_time_are_the_writers_lines(tmp_path):
    ours, theirs = tmp_path / "ours.log", tmp_path / "theirs.log"
    log = busmod.CandumpLog(ours, "vcan0")
    ref = can.CanutilsLogWriter(theirs, channel="vcan0")
    batches = [[(10.0, 0x181, bytes(7)), (9.5, 0x182, b"\x01\x02")], [(10.25, 0x77F, b"\x05"), (10.2, 0x701, b"\x05")]]
    for batch in batches:
        log.write_frames(batch, 0x77F)
        for ts, cob, data in batch:
            ref.on_message_received(can.Message(timestamp=ts, arbitration_id=cob, data=data,
                                                is_extended_id=False, is_rx=cob != 0x77F))
    log.close()
    ref.stop()
    assert ours.read_text() == theirs.read_text()


# --- CanBus.recv_many: one recvmmsg a read (link/mmsg.Inbox), or recvmsg frame by frame -----------

@pytest.mark.parametrize("batched", [True, False], ids=["recvmmsg", "recvmsg"])
def test_recv_many_returns_every_classical_frame_in_order_with_its_kernel_time(tmp_path, monkeypatch, batched):
    import socket
    import time

    if not batched:
        monkeypatch.setattr(mmsg, "RECVMMSG", None)
    elif mmsg.RECVMMSG is None:
        pytest.skip("no recvmmsg in this C library")
    host, peer = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    log = tmp_path / "run.log"
    bus = busmod.CanBus.over_socket(host, "vcan0", log)
    odd = [struct.pack("=IBBxB8s", 0x123 | frames.CAN_RTR_FLAG, 0, 0, 0, bytes(8)),   # remote
           struct.pack("=IBBxB8s", 0x004 | frames.CAN_ERR_FLAG, 8, 0, 8, bytes(8)),   # error frame
           struct.pack("=IBBxx64s", 0x181, 7, 0, bytes(range(64))),                  # FD, 7 bytes
           struct.pack("=IBBxB8s", 0x1ABCDE | frames.CAN_EFF_FLAG, 2, 0, 2, b"\x01\x02" + bytes(6))]
    sent = FRAMES[:262]                       # more than one read takes (RECV_BATCH_MAX), less than the socket holds
    got = []
    try:
        t0 = time.time()
        for j, (cob, data) in enumerate(sent):
            peer.send(frames.pack(cob, data))
            if j % 67 == 5:                       # each odd frame once
                peer.send(odd[j % len(odd)])
        t1 = time.time()
        time.sleep(0.05)                       # a time read at the read would be later than t1
        first = bus.recv_many(0.0)
        assert busmod.RECV_BATCH_MAX - len(odd) <= len(first) <= busmod.RECV_BATCH_MAX
        got = first
        while len(got) < len(sent) and (more := bus.recv_many(0.5)):
            got += more
        assert bus.recv_many(0.0) == []
        peer.send(frames.pack(0x701, b"\x05"))     # a second read after the buffers were used
        got += bus.recv_many(0.5)
    finally:
        bus.close()
        peer.close()
    assert [(r.cob_id, r.data) for r in got] == sent + [(0x701, b"\x05")]
    assert all(t0 - 1e-3 <= r.timestamp_s <= t1 + 1e-3 for r in got[:-1])      # the kernel's time (SO_TIMESTAMPNS)
    assert all(a.timestamp_s <= b.timestamp_s for a, b in zip(got, got[1:]))
    assert (bus.error_frames, bus.other_frames) == (1, 3)
    lines = log.read_text().splitlines()
    assert len(lines) == len(sent) + 1 + 4
    classical = [ln for ln in lines if "#R" not in ln and "##" not in ln and len(ln.split()[2].split("#")[0]) == 3]
    assert [ln.split(maxsplit=1)[1] for ln in classical] == \
        [writer_line(0.0, cob, data, False).split(maxsplit=1)[1].rstrip("\n") for cob, data in sent + [(0x701, b"\x05")]]


def test_listen_drops_what_came_in_before_the_filter_and_keeps_the_ids_it_listens_to():
    # Frames of any id can be queued in the moment between bind and python-can's first
    # filter (CLOSED); listen() reads them out and keeps only the ids it was given, in order,
    # as the kernel filter would have. A stand-in for python-can's set_filters here; the
    # kernel side is the vcan test test_a_flood_before_listen_fills_no_queue.
    import socket

    class Filters:
        def __init__(self):
            self.set = []

        def set_filters(self, f):
            self.set.append(f)

        def shutdown(self):
            pass

    host, peer = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    bus = busmod.CanBus.over_socket(host, "vcan0")
    bus._bus = stand_in = Filters()
    queued = [(0x001, bytes([j])) for j in range(busmod.RECV_BATCH_MAX)] + [(0x701, b"\x05"), (0x001, b"\xff"), (0x181, b"\x01")]
    try:
        for cob, data in queued:
            peer.send(frames.pack(cob, data))
        bus.listen([0x181, 0x701, 0x181])
        peer.send(frames.pack(0x182, b"\x02"))    # after listen: the kernel filter's, not listen's, to judge
        got = bus.recv_many(0.5)
        got += bus.recv_many(0.5)
        assert bus.recv_many(0.0) == []
    finally:
        bus.close()
        peer.close()
    assert stand_in.set == [[{"can_id": i, "can_mask": frames.CAN_SFF_MASK, "extended": False} for i in (0x181, 0x701)]]
    assert [(r.cob_id, r.data) for r in got] == [(0x701, b"\x05"), (0x181, b"\x01"), (0x182, b"\x02")]


def test_cmsgs_walks_the_control_messages_as_the_cmsg_macros_lay_them_out():
    import socket

    ts, drops = struct.pack("@ll", 1700000000, 5), struct.pack("=I", 42)

    def cmsg(level, kind, data):          # CMSG_LEN's header, padded to CMSG_SPACE (Python's own macros)
        head = struct.pack("@NiI", socket.CMSG_LEN(len(data)), level, kind)
        return (head + data).ljust(socket.CMSG_SPACE(len(data)), b"\0")

    buf = b"junk" + cmsg(frames.SOL_SOCKET, frames.SO_TIMESTAMPNS, ts) + cmsg(frames.SOL_SOCKET, frames.SO_RXQ_OVFL, drops)
    items = mmsg.cmsgs(buf, 4, len(buf) - 4)
    assert items == [(frames.SOL_SOCKET, frames.SO_TIMESTAMPNS, ts), (frames.SOL_SOCKET, frames.SO_RXQ_OVFL, drops)]
    assert frames.ancillary(items) == (pytest.approx(1700000000.000000005), 42)
    assert mmsg.cmsgs(buf, 4, socket.CMSG_SPACE(len(ts))) == items[:1]          # the length bounds the walk
    bad = struct.pack("@NiI", 3, frames.SOL_SOCKET, frames.SO_RXQ_OVFL) + bytes(8)   # cmsg_len shorter than its header
    assert mmsg.cmsgs(buf[4:4 + socket.CMSG_SPACE(len(ts))] + bad, 0, socket.CMSG_SPACE(len(ts)) + len(bad)) == items[:1]
