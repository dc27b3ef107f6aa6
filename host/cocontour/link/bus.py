"""The one module that talks to python-can: a SocketCAN channel for the host.

    with CanBus("vcan0", log_path=Path("run.log")) as bus:
        bus.listen([0x701, 0x181])                # the receive queue takes nothing until then
        bus.start_heartbeat()                     # 0x77F = 05 every 100 ms (kernel BCM)
        bus.send(0x000, b"\\x01\\x01")             # NMT start node 1
        frame = bus.recv(timeout_s=1.0)           # Received or None

What it relies on (python-can 4.6.1, interface "socketcan"):
- can.Bus(interface="socketcan", channel=...) opens a raw CAN socket bound to
  the interface; it raises a bare OSError: errno EAFNOSUPPORT (97) when the
  kernel has no AF_CAN, ENODEV (19) when the interface does not exist. An
  interface that exists but is down binds without an error (sending then
  fails with ENETDOWN), so CanBus reads its flags in /sys/class/net and
  refuses it at once, with the command that brings it up.
- receive_own_messages=False: the frames this socket sends do not come back
  to it; frames of other local sockets (the kernel's BCM heartbeat, the
  firmware processes, any other master) come back through the default local
  loopback. Frames the host sends are logged when they are sent.
- bus.set_filters() sets the kernel's receive filter (CAN_RAW_FILTER):
  listen(ids) lets only the COB-IDs the host needs into the socket, so a
  flood on other ids neither wakes the host nor fills its receive queue.
  Until then the socket takes nothing (opened with can_filters=CLOSED, set
  by python-can right after bind: a flood before listen() once dropped 93 of
  a run's frames), and listen() drops what other ids slipped in before it.
- bus.socket is the raw socket itself. send(), send_cycles() and
  recv_many() use it directly with struct can_frame records (frames.py), no
  python-can Message on the streaming path: send_cycles() sends a burst in
  one sendmmsg(2) and recv_many() reads what is queued in one recvmmsg(2)
  (mmsg.py; frame by frame where the C library lacks them). SO_TIMESTAMPNS (set by
  python-can) gives each frame its kernel receive time; SO_RXQ_OVFL (set
  here) the count of frames the receive queue dropped, kept in `dropped`.
- bus.send_periodic(msg, period) uses the kernel's broadcast manager (CAN_BCM)
  on socketcan; bus.shutdown() stops every periodic task and closes the
  sockets.
- The log is `candump -L` format, ``(1700000000.123456) vcan0 201#81C4037F3BFC0399 T``,
  whose trailing R/T (receive/transmit) `cantools decode` accepts (cantools
  45.1.0 logreader: the candump -l pattern ends in an optional R or T,
  cantools PR #630). can.CanutilsLogWriter writes it; classical data frames
  are formatted by frames.candump_line, byte for byte the writer's line.

Only classical data frames with 11-bit ids are returned by recv(); error,
remote and extended frames are logged and counted, not returned.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import time
from collections import deque
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import can

from . import frames, mmsg, outbox, proto
from ..core.errors import BusError, InputError

CREATE_VCAN = "sudo modprobe vcan; sudo ip link add dev {ch} type vcan; sudo ip link set up {ch}"
VCAN_RUN = ("run the command through tools/vcan-run -- <command>, which boots a kernel "
            "with CAN (and vcan0) under QEMU")


Received = frames.Received   # one classical CAN data frame as read from the bus


def open_error(channel: str, err: OSError) -> BusError:
    """A BusError for a failed open, with the commands that fix it."""
    create = CREATE_VCAN.format(ch=channel)
    if err.errno == errno.EAFNOSUPPORT:
        return BusError(
            f"cannot open CAN channel {channel}: this kernel has no SocketCAN "
            f"(socket(AF_CAN) failed: {err.strerror}). Here, {VCAN_RUN}; on a kernel "
            f"with CAN, create the channel with: {create}")
    if err.errno == errno.ENODEV:
        check_interface(channel)          # there, but not CAN (bind gives ENODEV then too): says so
        return BusError(
            f"cannot open CAN channel {channel}: no such network interface. "
            f"Create it with: {create}; or, where the kernel has no CAN, {VCAN_RUN}")
    if err.errno in (errno.EPROTONOSUPPORT, errno.ENOPROTOOPT):
        return BusError(
            f"cannot open CAN channel {channel}: the kernel lacks CAN raw/BCM sockets "
            f"({err.strerror}): sudo modprobe -a can-raw can-bcm; or {VCAN_RUN}")
    return BusError(f"cannot open CAN channel {channel}: {err.strerror or err}. "
                    f"Check it exists and is up: ip link show {channel}; to create it: {create}")


ARPHRD_CAN = 280          # /sys/class/net/<if>/type of a CAN interface (linux/if_arp.h)
IFF_UP = 0x1             # /sys/class/net/<if>/flags: administratively up (linux/if.h)
SYSFS_NET = Path("/sys/class/net")


def check_interface(channel: str, sysfs: Path = SYSFS_NET) -> None:
    """BusError with the fix when `channel` exists but is down or is not a CAN interface.

    Reads /sys/class/net/<channel>/{type,flags}; says nothing when they
    cannot be read (no sysfs, or the interface is missing: opening the
    socket reports that one).
    """
    base = sysfs / channel
    try:
        kind = int((base / "type").read_text().strip())
        flags = int((base / "flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return
    if kind != ARPHRD_CAN:
        raise BusError(f"cannot use {channel}: it is a network interface but not a CAN one "
                       f"(link type {kind}, CAN is {ARPHRD_CAN}): name a CAN interface with --channel, "
                       f"e.g. one made with: {CREATE_VCAN.format(ch='vcan0')}")
    if not flags & IFF_UP:
        raise BusError(f"CAN channel {channel} exists but is down: no frame can be sent or received. "
                       f"Bring it up with: sudo ip link set up {channel}")


class CandumpLog:
    """A `candump -L` log file written by python-can's CanutilsLogWriter.

    One line a frame: ``(1700000000.123456) vcan0 181#81C4037F3BFC12 R``, the
    trailing R/T telling frames received from those the host transmitted.
    Classical data frames take the short path (frames.candump_line, the
    writer's own line and its rule that timestamps never go back).
    """

    def __init__(self, path: Path, channel: str) -> None:
        self.path = path
        self.channel = channel
        try:
            self._writer = can.CanutilsLogWriter(path, channel=channel)
        except OSError as err:
            raise InputError(f"cannot write the CAN log {path}: {err.strerror}; "
                             "choose another --log path") from err
        self._file = self._writer.file

    def write(self, msg: can.Message) -> None:
        """Log a python-can message as it is (its is_rx flag gives R or T)."""
        self._writer.on_message_received(msg)

    def write_frame(self, timestamp_s: float, cob_id: int, data: bytes, transmitted: bool) -> None:
        """Log a classical data frame with an 11-bit id."""
        self._file.write(frames.candump_line(self._clamped(timestamp_s), self.channel, cob_id, data, transmitted))

    def write_frames(self, received: Sequence[tuple[float, int, bytes]], transmitted_id: int) -> None:
        """Log classical data frames read, (timestamp_s, cob_id, data) each, in one write; those on
        transmitted_id (the host heartbeat, sent by the kernel for the host) marked T."""
        ch = self.channel
        first = self._clamped(received[0][0])
        first = self._writer.last_timestamp or first    # the writer's rule: never before its first frame's time
        line = frames.candump_line
        self._file.write("".join(line(ts if ts > first else first, ch, cob, data, cob == transmitted_id)
                                 for ts, cob, data in received))

    def write_sent(self, timestamp_s: float, cycles: outbox.CycleFrames, i0: int, i1: int) -> None:
        """Log records i0 .. i1-1 of cycles' current block, sent at timestamp_s (T)."""
        self._file.write(cycles.text(i0, i1, f"({self._clamped(timestamp_s):f}) {self.channel} "))

    def _clamped(self, timestamp_s: float) -> float:
        w = self._writer                 # the writer's rule: never before its first frame's time
        if w.last_timestamp is None:
            w.last_timestamp = timestamp_s or 0.0
        return w.last_timestamp if timestamp_s < w.last_timestamp else timestamp_s

    def close(self) -> None:
        self._writer.stop()


RECV_BATCH_MAX = 256          # frames read by one recv_many() call at most
CLOSED = [{"can_id": 0, "can_mask": frames.CAN_EFF_MASK, "extended": True}]   # extended id 0 only: no frame of ours
RCVBUF_BYTES = 1 << 20        # asked for the receive queue (the kernel caps it at net.core.rmem_max)
_ANC_SIZE = socket.CMSG_SPACE(16) + socket.CMSG_SPACE(4)   # timespec + u32 drop count


class _BusEnds:
    """What CanBus and PythonCanBus do alike: stop the heartbeat, drain the queue, close the
    log and python-can's bus (after the heartbeat), and `with`."""

    _bus: can.BusABC | None
    _log_file: CandumpLog | None
    _heartbeat: can.broadcastmanager.CyclicSendTaskABC | None

    def recv_many(self, timeout_s: float) -> list[Received]:
        raise NotImplementedError

    def stop_heartbeat(self) -> None:
        """Stop the host heartbeat (nodes then fault after their heartbeat timeout)."""
        task, self._heartbeat = self._heartbeat, None
        if task is not None:
            try:
                task.stop()
            except (OSError, can.CanError):
                pass    # the socket is gone already: nothing more is sent

    def drain(self, quiet_s: float = 0.05, max_s: float = 0.25) -> int:
        """Read (and log) frames until none came for quiet_s, at most max_s; return how many."""
        n = 0
        end = time.monotonic() + max_s
        while (left := end - time.monotonic()) > 0 and (got := self.recv_many(min(quiet_s, left))):
            n += len(got)
        return n

    def _close_log_and_bus(self) -> None:
        self.stop_heartbeat()
        log_file, self._log_file = self._log_file, None
        try:
            if log_file is not None:
                log_file.close()
        finally:
            bus, self._bus = self._bus, None
            if bus is not None:
                bus.shutdown()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        raise NotImplementedError


class CanBus(_BusEnds):
    """A SocketCAN channel: send, receive with a timeout, host heartbeat, candump log.

    Every frame the host sends or reads while the bus is open is written to
    log_path, if given, in `candump -L` format: the frames this bus sent and
    the host heartbeat (sent by the kernel for it) are marked T, the others R.
    dropped counts the frames the kernel dropped from this socket's receive
    queue (SO_RXQ_OVFL): frames the host needed and never read.
    """

    def __init__(self, channel: str, log_path: Path | None = None) -> None:
        try:
            bus = can.Bus(interface="socketcan", channel=channel, receive_own_messages=False,
                          can_filters=CLOSED)
        except OSError as err:
            raise open_error(channel, err) from err
        except can.CanError as err:
            raise BusError(f"cannot open CAN channel {channel}: {err}") from err
        try:
            check_interface(channel)
            self._setup(bus, bus.socket, channel, log_path)   # type: ignore[attr-defined]  # SocketcanBus
        except (BusError, InputError):
            bus.shutdown()
            raise

    @classmethod
    def over_socket(cls, sock: socket.socket, channel: str, log_path: Path | None = None) -> "CanBus":
        """A CanBus on a socket that carries struct can_frame records but is not CAN (a
        socketpair): the benchmark's stand-in bus where the kernel has no CAN. No kernel
        filter or heartbeat there; send, recv, recv_many, drain and the log work as on CAN."""
        self = cls.__new__(cls)
        try:
            sock.setsockopt(socket.SOL_SOCKET, frames.SO_TIMESTAMPNS, 1)   # as python-can sets it on CAN
        except OSError:
            pass
        self._setup(None, sock, channel, log_path)
        return self

    def _setup(self, bus: can.BusABC | None, sock: socket.socket, channel: str,
               log_path: Path | None) -> None:
        self.channel = channel
        self.error_frames = 0     # error frames seen (logged, not returned)
        self.other_frames = 0     # remote, extended or FD frames seen (logged, not returned)
        self.dropped = 0          # frames the receive queue dropped (kernel count): dropped_frames()
        self._queue: deque[Received] = deque()
        self._heartbeat: can.broadcastmanager.CyclicSendTaskABC | None = None
        self._heartbeat_id = -1
        self._log_file: CandumpLog | None = None
        self._bus = bus
        self._sock = sock
        try:
            sock.setsockopt(socket.SOL_SOCKET, frames.SO_RXQ_OVFL, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        except OSError:
            pass        # an old kernel or not a CAN socket: no drop count, the default queue
        self._rlist = [sock]
        self._inbox = mmsg.Inbox(RECV_BATCH_MAX, _ANC_SIZE) if mmsg.RECVMMSG is not None else None
        if log_path is not None:
            self._log_file = CandumpLog(log_path, channel)

    def dropped_frames(self) -> int:
        """Frames the kernel dropped from this socket's receive queue so far (SO_RXQ_OVFL)."""
        return self.dropped

    def listen(self, cob_ids: Iterable[int]) -> None:
        """Let only these 11-bit data-frame COB-IDs (and error frames) in, from now and before."""
        if self._bus is None:
            return                       # over_socket: no kernel filter
        ids = set(cob_ids)
        self._bus.set_filters([{"can_id": i, "can_mask": frames.CAN_SFF_MASK, "extended": False}
                               for i in sorted(ids)])
        while got := self._read_queued():     # queued before CLOSED was set (module docstring)
            self._queue.extend(f for f in got if f.cob_id in ids)

    # --- sending ---------------------------------------------------------------

    def send(self, cob_id: int, data: bytes, timeout_s: float = 0.1) -> None:
        """Send one classical data frame; BusError if it cannot go out within timeout_s."""
        record = frames.pack(cob_id, data)
        deadline = 0.0
        while True:
            try:
                self._sock.send(record, socket.MSG_DONTWAIT)
                break
            except OSError as err:
                if err.errno in (errno.ENOBUFS, errno.EAGAIN):     # transmit queue full: let it drain
                    now = time.monotonic()
                    deadline = deadline or now + timeout_s
                    if now < deadline:
                        time.sleep(0.0005)
                        continue
                raise self._send_error(cob_id, err, err.errno) from err
        if self._log_file is not None:
            self._log_file.write_frame(time.time(), cob_id, data, transmitted=True)

    def send_cycles(self, cycles: outbox.CycleFrames, k0: int, k1: int, timeout_s: float = 0.1) -> None:
        """Send cycles k0 .. k1-1 of cycles, a block's burst in one sendmmsg(2) (frame by frame
        where the C library has none), logged with one timestamp: the time after it went out.
        BusError as send()'s, whose frames_sent says how many of these frames went out."""
        f, done = cycles.per_cycle, 0
        while k0 < k1:
            base = cycles.load(k0)
            end = min(k1, base + cycles.block_cycles)
            start = i = (k0 - base) * f
            try:
                while i < (end - base) * f:
                    i += self._send_records(cycles, i, (end - base) * f, timeout_s)
            except BusError as err:
                err.frames_sent = done + i - start      # type: ignore[attr-defined]
                raise
            finally:
                if self._log_file is not None and i > start:
                    self._log_file.write_sent(time.time(), cycles, start, i)
            done += i - start
            k0 = end

    def _send_records(self, cycles: outbox.CycleFrames, i: int, end: int, timeout_s: float) -> int:
        """Send records i .. end-1 of the current block; how many went out (at least one)."""
        deadline = 0.0
        while True:
            if mmsg.SENDMMSG is not None:
                got = mmsg.sendmmsg(self._sock.fileno(), cycles.mmsg_address(), i, end - i, socket.MSG_DONTWAIT)
                if got > 0:
                    return got
                code = -got
            else:
                try:
                    self._sock.send(cycles.record(i), socket.MSG_DONTWAIT)
                    return 1
                except OSError as err:
                    code = err.errno or errno.EIO
            if code in (errno.ENOBUFS, errno.EAGAIN):     # transmit queue full: let it drain
                now = time.monotonic()
                deadline = deadline or now + timeout_s
                if now < deadline:
                    time.sleep(0.0005)
                    continue
            cob_id = cycles.cob_ids[i % cycles.per_cycle]
            raise self._send_error(cob_id, OSError(code, os.strerror(code)), code)

    def _send_error(self, cob_id: int, err: Exception, code: int | None) -> BusError:
        if code == errno.ENETDOWN:
            return BusError(f"cannot send frame 0x{cob_id:03X} on {self.channel}: the interface "
                            f"is down: sudo ip link set up {self.channel}")
        if code in (errno.ENOBUFS, errno.EAGAIN):
            return BusError(f"cannot send frame 0x{cob_id:03X} on {self.channel}: the transmit queue "
                            "stayed full (is the bus flooded or the controller bus-off?)")
        return BusError(f"cannot send frame 0x{cob_id:03X} on {self.channel}: {err}")

    def start_heartbeat(self, cob_id: int = proto.HOST_HEARTBEAT_COB_ID,
                        data: bytes = bytes((proto.NmtState.OPERATIONAL,)),
                        period_s: float = proto.HOST_HEARTBEAT_PERIOD_S) -> None:
        """Send the host heartbeat now and then every period_s, from the kernel (BCM).

        The kernel keeps the period whatever this process does; the first
        frame is sent here so that nodes see the host at once. The kernel's
        frames come back to this socket like any other's (logged T).
        """
        if self._heartbeat is not None or self._bus is None:
            return
        msg = can.Message(arbitration_id=cob_id, data=data, is_extended_id=False)
        self._heartbeat_id = cob_id
        self.send(cob_id, data)
        try:
            self._heartbeat = self._bus.send_periodic(msg, period_s)
        except OSError as err:
            raise BusError(
                f"cannot start the host heartbeat on {self.channel}: the kernel's CAN "
                f"broadcast manager is unavailable ({err.strerror}): sudo modprobe can-bcm") from err
        except can.CanError as err:
            raise BusError(f"cannot start the host heartbeat on {self.channel}: {err}") from err

    # --- receiving -------------------------------------------------------------

    def recv(self, timeout_s: float) -> Received | None:
        """The next classical data frame, or None after timeout_s seconds (0 = poll)."""
        if not self._queue:
            self._queue.extend(self.recv_many(timeout_s))
        return self._queue.popleft() if self._queue else None

    def recv_many(self, timeout_s: float) -> list[Received]:
        """Every classical data frame queued now (at most RECV_BATCH_MAX); when there is
        none, wait up to timeout_s seconds (0 = poll) for one and take what is queued then."""
        if self._queue:
            out = list(self._queue)
            self._queue.clear()
            return out
        out = self._read_queued()
        if out or timeout_s <= 0:
            return out
        deadline = time.monotonic() + timeout_s
        while True:        # error, remote and extended frames wake the wait but are not returned
            try:           # select: microseconds (poll's milliseconds would make --realtime late)
                ready, _, _ = select.select(self._rlist, (), (), timeout_s)
            except OSError as err:
                raise self._recv_error(err) from err
            if ready:
                out = self._read_queued()
                if out:
                    return out
            timeout_s = deadline - time.monotonic()
            if timeout_s <= 0:
                return []

    def _read_queued(self) -> list[Received]:
        """Every frame queued now, at most RECV_BATCH_MAX: one recvmmsg(2) where the C library
        has it (mmsg.Inbox), else recvmsg frame by frame. The frames that are not classical
        data frames are counted and logged here, not returned."""
        if self._inbox is None:
            out, odd, dropped = self._read_one_by_one()
        else:
            got = self._inbox.read(self._sock.fileno(), socket.MSG_DONTWAIT)
            if got <= 0:
                if got == 0 or -got in (errno.EAGAIN, errno.EINTR):
                    return []
                raise self._recv_error(OSError(-got, os.strerror(-got)))
            out, odd, dropped = self._inbox.frames()
        for record, can_id, data, ts in odd:
            self._odd_frame(record, can_id, data, ts)
        if dropped is not None:
            self.dropped = dropped
        if out and self._log_file is not None:
            self._log_file.write_frames(out, self._heartbeat_id)
        return out

    def _read_one_by_one(self) -> tuple[list[Received], list[tuple[bytes, int, bytes, float]], int | None]:
        """mmsg.Inbox.frames()'s three, read by recvmsg a frame at a time."""
        out: list[Received] = []
        odd: list[tuple[bytes, int, bytes, float]] = []
        dropped = None
        while len(out) < RECV_BATCH_MAX:
            try:
                record, anc, _, _ = self._sock.recvmsg(frames.CANFD_MTU, _ANC_SIZE, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as err:
                raise self._recv_error(err) from err
            can_id, data = frames.unpack(record)
            ts, drops = frames.ancillary(anc)
            ts = time.time() if ts is None else ts
            dropped = dropped if drops is None else drops
            if can_id & frames.ODD_FLAGS or len(record) > frames.CAN_MTU:
                odd.append((record, can_id, data, ts))
            else:
                out.append(Received(ts, can_id, data))
        return out, odd, dropped

    def _odd_frame(self, record: bytes, can_id: int, data: bytes, ts: float) -> None:
        """Count (and log through python-can's writer) an error, remote, extended or FD frame."""
        if can_id & frames.CAN_ERR_FLAG:
            self.error_frames += 1
        else:
            self.other_frames += 1
        if self._log_file is not None:
            extended = bool(can_id & frames.CAN_EFF_FLAG)
            self._log_file.write(can.Message(
                timestamp=ts, arbitration_id=can_id & (0x1FFFFFFF if extended else frames.CAN_SFF_MASK),
                is_extended_id=extended, is_remote_frame=bool(can_id & frames.CAN_RTR_FLAG),
                is_error_frame=bool(can_id & frames.CAN_ERR_FLAG), is_fd=len(record) > frames.CAN_MTU,
                data=data, is_rx=True))

    def _recv_error(self, err: OSError) -> BusError:
        if err.errno == errno.ENETDOWN:
            return BusError(f"cannot receive on {self.channel}: the interface went down: "
                            f"sudo ip link set up {self.channel}")
        return BusError(f"cannot receive on {self.channel}: {err.strerror or err}; check it is up: "
                        f"ip link show {self.channel}")

    # --- closing ---------------------------------------------------------------

    def close(self) -> None:
        """Stop the heartbeat, close the log and the sockets. Safe to call twice."""
        try:
            self._close_log_and_bus()
        finally:
            if self._sock is not None:
                self._sock.close()       # python-can's socket (closed by its shutdown), or ours
            self._sock = None  # type: ignore[assignment]


SOCKETCAN = "socketcan"
UNTESTED = ("pcan", "kvaser", "slcan", "socketcand")   # README: documented, never run here


class PythonCanBus(_BusEnds):
    """Any other python-can interface (--interface pcan, kvaser, slcan, socketcand, ...),
    through python-can's own Message API: send(), recv(), set_filters() and
    send_periodic() (python-can's thread where the interface has no cyclic
    sender). The same host interface as CanBus (port.HostBus) and the same
    log; no drop count (dropped_frames() is 0: python-can does not report one).

    Untested on hardware: the tests open it on python-can's "virtual"
    interface only (tests/test_bus.py). bitrate is passed to the interface
    when given (those that configure the controller use it).
    """

    def __init__(self, interface: str, channel: str, log_path: Path | None = None,
                 bitrate: int | None = None) -> None:
        self.channel = channel
        self.interface = interface
        kw: dict[str, Any] = {} if bitrate is None else {"bitrate": bitrate}
        try:
            self._bus: can.BusABC | None = can.Bus(interface=interface, channel=channel,
                                                   receive_own_messages=False, **kw)
        except Exception as err:   # a driver's own failure: OSError, ValueError, TypeError, ImportError,
            # CanError, even NameError (python-can 4.6.1's kvaser without canlib): all mean "cannot open"
            raise _interface_error(interface, channel, bitrate, err) from err
        self._queue: deque[Received] = deque()
        self._heartbeat: can.broadcastmanager.CyclicSendTaskABC | None = None
        self._log_file: CandumpLog | None = None
        self.error_frames = 0
        self.other_frames = 0
        try:
            if log_path is not None:
                self._log_file = CandumpLog(log_path, channel)
        except InputError:
            self._bus.shutdown()
            raise

    def dropped_frames(self) -> int:
        return 0

    def listen(self, cob_ids: Iterable[int]) -> None:
        if self._bus is not None:
            self._bus.set_filters([{"can_id": i, "can_mask": frames.CAN_SFF_MASK, "extended": False}
                                   for i in sorted(set(cob_ids))])

    def send(self, cob_id: int, data: bytes) -> None:
        msg = can.Message(arbitration_id=cob_id, data=data, is_extended_id=False)
        try:
            self._bus.send(msg, timeout=0.1)  # type: ignore[union-attr]
        except (can.CanError, OSError) as err:
            raise BusError(f"cannot send frame 0x{cob_id:03X} on {self.interface} channel "
                           f"{self.channel}: {err}") from err
        if self._log_file is not None:
            self._log_file.write_frame(time.time(), cob_id, data, transmitted=True)

    def start_heartbeat(self, cob_id: int = proto.HOST_HEARTBEAT_COB_ID,
                        data: bytes = bytes((proto.NmtState.OPERATIONAL,)),
                        period_s: float = proto.HOST_HEARTBEAT_PERIOD_S) -> None:
        if self._heartbeat is not None or self._bus is None:
            return
        self.send(cob_id, data)
        msg = can.Message(arbitration_id=cob_id, data=data, is_extended_id=False)
        try:
            self._heartbeat = self._bus.send_periodic(msg, period_s)
        except (can.CanError, OSError) as err:
            raise BusError(f"cannot start the host heartbeat on {self.interface} channel "
                           f"{self.channel}: {err}") from err

    def _take(self, msg: can.Message | None) -> Received | None:
        if msg is None:
            return None
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
            if msg.is_error_frame:
                self.error_frames += 1
            else:
                self.other_frames += 1
            if self._log_file is not None:
                self._log_file.write(msg)
            return None
        rx = Received(msg.timestamp, msg.arbitration_id, bytes(msg.data))
        if self._log_file is not None:
            self._log_file.write_frame(rx.timestamp_s, rx.cob_id, rx.data, transmitted=False)
        return rx

    def _recv(self, timeout_s: float) -> can.Message | None:
        try:
            return self._bus.recv(timeout_s)  # type: ignore[union-attr]
        except (can.CanError, OSError) as err:
            raise BusError(f"cannot receive on {self.interface} channel {self.channel}: {err}") from err

    def recv_many(self, timeout_s: float) -> list[Received]:
        out = list(self._queue)
        self._queue.clear()
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while not out:
            left = deadline - time.monotonic()
            msg = self._recv(max(left, 0.0))
            if msg is None:
                return out
            rx = self._take(msg)
            if rx is not None:
                out.append(rx)
            elif left <= 0:
                return out
        while len(out) < RECV_BATCH_MAX and (msg := self._recv(0.0)) is not None:
            rx = self._take(msg)
            if rx is not None:
                out.append(rx)
        return out

    def recv(self, timeout_s: float) -> Received | None:
        if not self._queue:
            self._queue.extend(self.recv_many(timeout_s))
        return self._queue.popleft() if self._queue else None

    def close(self) -> None:
        self._close_log_and_bus()


def _interface_error(interface: str, channel: str, bitrate: int | None, err: Exception) -> BusError:
    tested = f"only --interface {SOCKETCAN} is tested (README, 'Other CAN interfaces')"
    setting = f" at --bitrate {bitrate}" if bitrate is not None else ""
    return BusError(f"cannot open python-can interface {interface!r} channel {channel!r}{setting}: "
                    f"{type(err).__name__}: {err}. Check its driver is installed and the channel "
                    f"is the interface's own name for it (python-can's documentation); {tested}")


def open_bus(channel: str, log_path: Path | None = None, *, interface: str = SOCKETCAN,
             bitrate: int | None = None) -> CanBus | PythonCanBus:
    """Open the host's channel: SocketCAN by CanBus (BusError with the fix when it is
    missing; bitrate is not applied: the kernel interface has its own, `ip link`), any
    other python-can interface by PythonCanBus; an interface python-can does not know
    is a BusError that lists those it knows."""
    if interface == SOCKETCAN:
        return CanBus(channel, log_path)
    known = sorted(can.interfaces.VALID_INTERFACES)
    if interface not in known:
        raise BusError(f"--interface {interface}: python-can has no such interface; it knows "
                       f"{', '.join(known)}. Use {SOCKETCAN} (the default, the only one tested) "
                       f"or one of {', '.join(UNTESTED)} (untested, README)")
    return PythonCanBus(interface, channel, log_path, bitrate)
