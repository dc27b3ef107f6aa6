"""SocketCAN's frame records as bytes, and the candump -L line of a frame.

The host's streaming loop reads and writes python-can's own raw socket
directly (bus.CanBus), so that a cycle costs a few system calls and no
python-can Message objects. What that needs is here, as pure functions
with no python-can import:

- struct can_frame (linux/can.h): u32 can_id with the EFF/RTR/ERR flags
  in its top bits, u8 len, two pad bytes, u8 len8_dlc, 8 data bytes: 16
  bytes, packed as python-can's build_can_frame packs them;
- the ancillary data of recvmsg() on a socket with SO_TIMESTAMPNS (struct
  timespec, the kernel's receive time) and SO_RXQ_OVFL (u32, the number of
  frames this socket's receive queue has dropped so far);
- the line python-can's CanutilsLogWriter writes for a classical data frame,
  ``(1700000000.123456) vcan0 201#81C4037F3BFC0399 T`` (tests compare the two
  byte for byte; error, remote and extended frames still go through
  python-can's writer).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

CAN_EFF_FLAG = 0x80000000     # extended frame format (29-bit id)
CAN_RTR_FLAG = 0x40000000     # remote transmission request
CAN_ERR_FLAG = 0x20000000     # error frame
CAN_SFF_MASK = 0x000007FF
CAN_EFF_MASK = 0x1FFFFFFF
CAN_MTU = 16                  # sizeof(struct can_frame)
CANFD_MTU = 72                # sizeof(struct canfd_frame)

ODD_FLAGS = CAN_ERR_FLAG | CAN_EFF_FLAG | CAN_RTR_FLAG   # not a classical data frame with an 11-bit id

SOL_SOCKET = 1
SO_TIMESTAMPNS = 35           # asm-generic/socket.h
SO_RXQ_OVFL = 40


class Received(NamedTuple):
    """One classical CAN data frame as read from the bus."""

    timestamp_s: float   # kernel receive time, seconds since the epoch
    cob_id: int
    data: bytes


_FRAME = struct.Struct("=IBB1xB8s")     # can_id, len, flags, pad, len8_dlc, data: as python-can packs it
_TIMESPEC = struct.Struct("@ll")
_U32 = struct.Struct("=I")


def pack(cob_id: int, data: bytes) -> bytes:
    """The 16-byte struct can_frame of a classical data frame with an 11-bit id."""
    n = len(data)
    return _FRAME.pack(cob_id, n, 0, n, data)


def unpack(record: bytes) -> tuple[int, bytes]:
    """(can_id with its flag bits, data) of a struct can_frame or canfd_frame record."""
    can_id, length = _FRAME.unpack_from(record)[:2]
    return can_id, bytes(record[8:8 + length])


def ancillary(items: list[tuple[int, int, bytes]]) -> tuple[float | None, int | None]:
    """(kernel receive time in s since the epoch, frames dropped so far) from recvmsg's ancillary data.

    Either is None when the socket did not deliver it.
    """
    ts: float | None = None
    dropped: int | None = None
    for level, kind, data in items:
        if level != SOL_SOCKET:
            continue
        if kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(data)
            ts = sec + nsec * 1e-9
        elif kind == SO_RXQ_OVFL and len(data) >= _U32.size:
            dropped = _U32.unpack_from(data)[0]
    return ts, dropped


def candump_line(timestamp_s: float, channel: str, cob_id: int, data: bytes, transmitted: bool) -> str:
    """CanutilsLogWriter's line for a classical data frame with an 11-bit id."""
    return f"({timestamp_s:f}) {channel} {cob_id:03X}#{data.hex().upper()} {'T' if transmitted else 'R'}\n"
