"""The one module that talks to python-can: a SocketCAN channel for the host.

    with CanBus("vcan0", log_path=Path("run.log")) as bus:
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
- receive_own_messages=True sets CAN_RAW_RECV_OWN_MSGS, so the frames this
  socket sends come back in the receive queue in bus order; frames of other
  local sockets (the kernel's BCM heartbeat, the firmware processes) come
  back through the default local loopback. Reading one socket therefore sees
  every frame of the run, which is what the candump log records.
- bus.send_periodic(msg, period) uses the kernel's broadcast manager (CAN_BCM)
  on socketcan; bus.shutdown() stops every periodic task and closes the
  sockets.
- can.CanutilsLogWriter writes the `candump -L` format,
  ``(1700000000.123456) vcan0 201#81C4037F3BFC0399 T``, whose trailing R/T
  (receive/transmit) `cantools decode` accepts (cantools 45.1.0 logreader:
  the candump -l pattern ends in an optional R or T, cantools PR #630).

Only classical data frames with 11-bit ids are returned by recv(); error,
remote and extended frames are logged and counted, not returned.
"""

from __future__ import annotations

import errno
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import can

from . import proto
from ..core.errors import BusError, InputError

CREATE_VCAN = "sudo modprobe vcan; sudo ip link add dev {ch} type vcan; sudo ip link set up {ch}"
VCAN_RUN = ("run the command through tools/vcan-run -- <command>, which boots a kernel "
            "with CAN (and vcan0) under QEMU")


@dataclass(frozen=True)
class Received:
    """One classical CAN data frame as read from the bus."""

    timestamp_s: float   # kernel receive time, seconds since the epoch
    cob_id: int
    data: bytes


def _open_error(channel: str, err: OSError) -> BusError:
    """A BusError for a failed open, with the commands that fix it."""
    create = CREATE_VCAN.format(ch=channel)
    if err.errno == errno.EAFNOSUPPORT:
        return BusError(
            f"cannot open CAN channel {channel}: this kernel has no SocketCAN "
            f"(socket(AF_CAN) failed: {err.strerror}). Here, {VCAN_RUN}; on a kernel "
            f"with CAN, create the channel with: {create}")
    if err.errno == errno.ENODEV:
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
    """

    def __init__(self, path: Path, channel: str) -> None:
        self.path = path
        try:
            self._writer = can.CanutilsLogWriter(path, channel=channel)
        except OSError as err:
            raise InputError(f"cannot write the CAN log {path}: {err.strerror}; "
                             "choose another --log path") from err

    def write(self, msg: can.Message) -> None:
        """Log a python-can message as it is (its is_rx flag gives R or T)."""
        self._writer.on_message_received(msg)

    def write_frame(self, timestamp_s: float, cob_id: int, data: bytes, transmitted: bool) -> None:
        """Log a classical data frame with an 11-bit id."""
        self.write(can.Message(timestamp=timestamp_s, arbitration_id=cob_id, data=data,
                               is_extended_id=False, is_rx=not transmitted))

    def close(self) -> None:
        self._writer.stop()


class CanBus:
    """A SocketCAN channel: send, receive with a timeout, host heartbeat, candump log.

    Every frame seen on the channel while the bus is open (the host's own
    ones included) is written to log_path, if given, in `candump -L` format;
    frames this bus sent are marked T, the others R.
    """

    def __init__(self, channel: str, log_path: Path | None = None) -> None:
        self.channel = channel
        self.error_frames = 0     # error frames seen (logged, not returned)
        self.other_frames = 0     # remote or extended frames seen (logged, not returned)
        self._sent_ids: set[int] = set()
        self._heartbeat: can.broadcastmanager.CyclicSendTaskABC | None = None
        self._log_file: CandumpLog | None = None
        try:
            self._bus = can.Bus(interface="socketcan", channel=channel,
                                receive_own_messages=True)
        except OSError as err:
            raise _open_error(channel, err) from err
        except can.CanError as err:
            raise BusError(f"cannot open CAN channel {channel}: {err}") from err
        try:
            check_interface(channel)
        except BusError:
            self._bus.shutdown()
            raise
        if log_path is not None:
            try:
                self._log_file = CandumpLog(log_path, channel)
            except InputError:
                self._bus.shutdown()
                raise

    # --- sending ---------------------------------------------------------------

    def send(self, cob_id: int, data: bytes, timeout_s: float = 0.1) -> None:
        """Send one classical data frame; BusError if it cannot go out within timeout_s."""
        msg = can.Message(arbitration_id=cob_id, data=data, is_extended_id=False)
        self._sent_ids.add(cob_id)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self._bus.send(msg, timeout=timeout_s)
                return
            except can.CanOperationError as err:
                code = err.error_code
                if code == errno.ENOBUFS and time.monotonic() < deadline:
                    time.sleep(0.0005)      # transmit queue full: let it drain
                    continue
                raise self._send_error(cob_id, err, code) from err

    def _send_error(self, cob_id: int, err: Exception, code: int | None) -> BusError:
        if code == errno.ENETDOWN:
            return BusError(f"cannot send frame 0x{cob_id:03X} on {self.channel}: the interface "
                            f"is down: sudo ip link set up {self.channel}")
        return BusError(f"cannot send frame 0x{cob_id:03X} on {self.channel}: {err}")

    def start_heartbeat(self, cob_id: int = proto.HOST_HEARTBEAT_COB_ID,
                        data: bytes = bytes((proto.NmtState.OPERATIONAL,)),
                        period_s: float = proto.HOST_HEARTBEAT_PERIOD_S) -> None:
        """Send the host heartbeat now and then every period_s, from the kernel (BCM).

        The kernel keeps the period whatever this process does; the first
        frame is sent here so that nodes see the host at once.
        """
        if self._heartbeat is not None:
            return
        msg = can.Message(arbitration_id=cob_id, data=data, is_extended_id=False)
        self._sent_ids.add(cob_id)
        self.send(cob_id, data)
        try:
            self._heartbeat = self._bus.send_periodic(msg, period_s)
        except OSError as err:
            raise BusError(
                f"cannot start the host heartbeat on {self.channel}: the kernel's CAN "
                f"broadcast manager is unavailable ({err.strerror}): sudo modprobe can-bcm") from err
        except can.CanError as err:
            raise BusError(f"cannot start the host heartbeat on {self.channel}: {err}") from err

    def stop_heartbeat(self) -> None:
        """Stop the host heartbeat (nodes then fault after their heartbeat timeout)."""
        task, self._heartbeat = self._heartbeat, None
        if task is not None:
            try:
                task.stop()
            except (OSError, can.CanError):
                pass    # the socket is gone already: nothing more is sent

    # --- receiving -------------------------------------------------------------

    def recv(self, timeout_s: float) -> Received | None:
        """The next classical data frame, or None after timeout_s seconds (0 = poll)."""
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while True:
            remaining = max(deadline - time.monotonic(), 0.0)
            try:
                msg = self._bus.recv(timeout=remaining)
            except can.CanOperationError as err:
                if err.error_code == errno.ENETDOWN:
                    raise BusError(f"cannot receive on {self.channel}: the interface went down: "
                                   f"sudo ip link set up {self.channel}") from err
                raise BusError(f"cannot receive on {self.channel}: {err}; check it is up: "
                               f"ip link show {self.channel}") from err
            if msg is None:
                return None
            self._log(msg)
            if msg.is_error_frame:
                self.error_frames += 1
            elif msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
                self.other_frames += 1
            else:
                return Received(msg.timestamp, msg.arbitration_id, bytes(msg.data))
            if remaining <= 0.0:
                return None

    def drain(self, quiet_s: float = 0.05, max_s: float = 0.25) -> int:
        """Read (and log) frames until none came for quiet_s, at most max_s; return how many."""
        n = 0
        end = time.monotonic() + max_s
        while (left := end - time.monotonic()) > 0 and self.recv(min(quiet_s, left)) is not None:
            n += 1
        return n

    def _log(self, msg: can.Message) -> None:
        if self._log_file is None:
            return
        # SocketCAN marks every locally generated frame (MSG_DONTROUTE) as not
        # received, the firmware's too on vcan; mark by who sent it instead.
        msg.is_rx = msg.is_error_frame or msg.arbitration_id not in self._sent_ids
        self._log_file.write(msg)

    # --- closing ---------------------------------------------------------------

    def close(self) -> None:
        """Stop the heartbeat, close the log and the sockets. Safe to call twice."""
        self.stop_heartbeat()
        log_file, self._log_file = self._log_file, None
        try:
            if log_file is not None:
                log_file.close()
        finally:
            bus, self._bus = self._bus, None  # type: ignore[assignment]
            if bus is not None:
                bus.shutdown()

    def __enter__(self) -> "CanBus":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def open_bus(channel: str, log_path: Path | None = None) -> CanBus:
    """Open a SocketCAN channel (BusError with the fix when it is missing)."""
    return CanBus(channel, log_path)
