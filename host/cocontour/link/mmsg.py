"""sendmmsg(2) and recvmmsg(2) on python-can's own socket, through ctypes: a burst of
frames in one system call each way.

Python's socket module has neither. Both are called on the file descriptor
of the raw CAN socket python-can opened (bus.CanBus), with struct mmsghdr
arrays built once in numpy buffers, so that a call costs no per-frame
Python. Where the C library lacks one, SENDMMSG or RECVMMSG is None and
bus.CanBus goes frame by frame with socket.send or socket.recvmsg.

- outbox.CycleFrames builds the sending side's arrays over its records.
- libc_function loads a C library function (one_cpu.py's sched_getcpu too).
- Inbox below is the receiving side: `capacity` records of CANFD_MTU bytes,
  each followed by room for its ancillary data (SO_TIMESTAMPNS, SO_RXQ_OVFL),
  read by one recvmmsg and handed back as one bytes.
"""

from __future__ import annotations

import ctypes
import errno
import socket
import struct
import time
from typing import Any

import numpy as np

from . import frames


class _MsgHdr(ctypes.Structure):         # struct msghdr (sys/socket.h)
    _fields_ = [("name", ctypes.c_void_p), ("namelen", ctypes.c_uint32), ("iov", ctypes.c_void_p),
                ("iovlen", ctypes.c_size_t), ("control", ctypes.c_void_p), ("controllen", ctypes.c_size_t),
                ("flags", ctypes.c_int)]


class MMsgHdr(ctypes.Structure):         # struct mmsghdr (sys/socket.h)
    _fields_ = [("hdr", _MsgHdr), ("len", ctypes.c_uint)]


class IOVec(ctypes.Structure):           # struct iovec (sys/uio.h)
    _fields_ = [("base", ctypes.c_void_p), ("len", ctypes.c_size_t)]


def libc_function(name: str, argtypes: list[Any] | None) -> Any:
    """The C library's function `name`, returning int, or None where it has none."""
    try:
        fn = getattr(ctypes.CDLL(None, use_errno=True), name)
    except (OSError, AttributeError):
        return None
    fn.argtypes = argtypes
    fn.restype = ctypes.c_int
    return fn


SENDMMSG = libc_function("sendmmsg", [ctypes.c_int, ctypes.c_void_p, ctypes.c_uint, ctypes.c_int])
RECVMMSG = libc_function("recvmmsg", None)      # no argtypes: ints and a c_void_p go as they are, faster
MMSG_SIZE = ctypes.sizeof(MMsgHdr)

_CMSG_HEAD = struct.Struct("@NiI")       # struct cmsghdr: size_t len, int level, int type
_ALIGN = ctypes.sizeof(ctypes.c_size_t)  # CMSG_ALIGN


def cmsgs(buf: bytes, offset: int, length: int) -> list[tuple[int, int, bytes]]:
    """The control messages in buf[offset:offset + length] as socket.recvmsg gives them,
    (level, type, data) each."""
    out = []
    p, end = offset, offset + length
    while p + _CMSG_HEAD.size <= end:
        clen, level, kind = _CMSG_HEAD.unpack_from(buf, p)
        if clen < _CMSG_HEAD.size or p + clen > end:
            break                            # malformed: what came before stands
        out.append((level, kind, buf[p + _CMSG_HEAD.size:p + clen]))
        p += (clen + _ALIGN - 1) & ~(_ALIGN - 1)
    return out


def headers(base: int, stride: int, count: int, length: int) -> tuple[np.ndarray, np.ndarray]:
    """(iovecs, mmsghdrs) for count records of length bytes, the first at address base and
    the next every stride bytes: one struct iovec onto each, one struct mmsghdr holding it.
    The caller keeps both arrays (and the records) alive while the kernel may use them."""
    iov = np.zeros(count, dtype=np.dtype(IOVec))
    iov["base"] = base + stride * np.arange(count, dtype=np.uint64)
    iov["len"] = length
    mmsg = np.zeros(count, dtype=np.dtype(MMsgHdr))
    mmsg["hdr"]["iov"] = iov.ctypes.data + iov.itemsize * np.arange(count, dtype=np.uint64)
    mmsg["hdr"]["iovlen"] = 1
    return iov, mmsg


def sendmmsg(fd: int, mmsg_address: int, i0: int, count: int, flags: int) -> int:
    """sendmmsg(2) of the struct mmsghdr i0 .. i0+count-1 of the array at mmsg_address
    (outbox.CycleFrames.mmsg_address()); how many went out, or -errno."""
    got = SENDMMSG(fd, mmsg_address + i0 * MMSG_SIZE, count, flags)
    return got if got >= 0 else -(ctypes.get_errno() or errno.EIO)


class Inbox:
    """Buffers for one recvmmsg(2) of up to `capacity` frames, each with control_size bytes of
    ancillary data.

    Message i has one slot of slot_size bytes: its record (up to
    frames.CANFD_MTU bytes, record_lengths()[i] of them) at i * slot_size, its
    ancillary data (control_length(i) bytes) right after, at RECORD_SPACE.
    read() fills them and returns the count; slots() gives those read as one
    bytes, so that a frame's fields come out of one struct unpack.
    """

    RECORD_SPACE = frames.CANFD_MTU           # a multiple of 8: the control messages stay aligned
    # a slot's struct can_frame can_id and len; after the record, the first struct cmsghdr
    # (size_t len, int level, int type) and its struct timespec, when that is SO_TIMESTAMPNS's
    _SLOT = struct.Struct(f"@IB{RECORD_SPACE - 5}xNiIll")
    _STAMP_ONLY = socket.CMSG_SPACE(16)       # the ancillary length of a receive time alone

    def __init__(self, capacity: int, control_size: int) -> None:
        self.capacity, self.control_size = capacity, control_size
        self.slot_size = size = self.RECORD_SPACE + control_size
        self._slots = np.zeros((capacity, size), dtype=np.uint8)
        self._iov, self._mmsg = headers(self._slots.ctypes.data, size, capacity, frames.CANFD_MTU)
        hdr = self._mmsg["hdr"]
        hdr["control"] = self._iov["base"] + self.RECORD_SPACE
        hdr["controllen"] = control_size
        # what read() touches, as memoryviews (a numpy slice costs a microsecond): the bytes of
        # the slots, and each mmsghdr's msg_controllen (size_t) and msg_len (unsigned int)
        self._bytes = memoryview(self._slots.data).cast("B")
        raw, item = memoryview(self._mmsg.data).cast("B"), self._mmsg.itemsize
        word = ctypes.sizeof(ctypes.c_ulong)     # size_t is unsigned long on Linux
        self._controllen = raw.cast("L")[(MMsgHdr.hdr.offset + _MsgHdr.controllen.offset) // word::item // word]
        self._len = raw.cast("I")[MMsgHdr.len.offset // 4::item // 4]
        self._address = ctypes.c_void_p(int(self._mmsg.ctypes.data))
        self.count = 0

    def read(self, fd: int, flags: int) -> int:
        """recvmmsg(2) of what is queued, up to capacity; the count, or -errno (-EAGAIN: none)."""
        controllen, room = self._controllen, self.control_size
        for i in range(self.count):             # the kernel shortened these: room again
            controllen[i] = room
        self.count = 0
        got = RECVMMSG(fd, self._address, self.capacity, flags, None)
        if got < 0:
            return -(ctypes.get_errno() or errno.EIO)
        self.count = got
        return got

    def frames(self) -> tuple[list[frames.Received], list[tuple[bytes, int, bytes, float]], int | None]:
        """What read() read: the classical data frames (11-bit id), the others as (record, can_id,
        data, timestamp_s), and the receive queue's drop count (SO_RXQ_OVFL), None if not given.
        A frame's time is the kernel's (SO_TIMESTAMPNS), else the time of this call."""
        n, size, lengths = self.count, self.slot_size, self._len
        slots = bytes(self._bytes[:n * size])
        # frames.unpack and frames.ancillary, inlined: this runs for every frame read
        unpack, new, received, now = self._SLOT.unpack_from, tuple.__new__, frames.Received, time.time
        odd_flags, mtu, stamp, sol = frames.ODD_FLAGS, frames.CAN_MTU, frames.SO_TIMESTAMPNS, frames.SOL_SOCKET
        out: list[frames.Received] = []
        odd: list[tuple[bytes, int, bytes, float]] = []
        for i in range(n):
            off = i * size
            can_id, length, _, level, kind, sec, nsec = unpack(slots, off)
            data = slots[off + 8:off + 8 + length]
            # SO_TIMESTAMPNS comes first (and alone unless the queue has dropped frames)
            ts = sec + nsec * 1e-9 if kind == stamp and level == sol else now()
            if can_id & odd_flags or lengths[i] > mtu:
                odd.append((slots[off:off + lengths[i]], can_id, data, ts))
            else:
                out.append(new(received, (ts, can_id, data)))
        # the drop count a frame carries is the queue's at its arrival: the last one's is the latest
        dropped = None
        if n and (used := self._controllen[n - 1]) > self._STAMP_ONLY:
            dropped = frames.ancillary(cmsgs(slots, (n - 1) * size + self.RECORD_SPACE, used))[1]
        return out, odd, dropped
