"""The host's own frames of a stream, packed ahead (CycleFrames), and sendmmsg(2), which
sends a burst of them in one system call.

A cycle's frames are the same COB-IDs in the same order every cycle (the
stream's: both setpoints, then the SYNC). CycleFrames packs them a block of
cycles at a time into struct can_frame records, byte for byte frames.pack's,
and, for the log, into the tails of their candump -L lines (``201#81C4...99 T``,
frames.candump_line's), so that sending cycles k0..k1 costs no per-frame
Python: CanBus.send_cycles hands the block's records to sendmmsg at once and
writes the burst's log lines with one timestamp (the time after the send).
A bus without send_cycles gets the frames one by one (sender() below).

sendmmsg (mmsg.py) is called on python-can's own socket; where the C
library has none, the records go out by socket.send, one a frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Callable

import numpy as np

from . import frames
from .mmsg import headers

BLOCK_CYCLES = 1024          # cycles packed at a time
_HEX = np.frombuffer(b"0123456789ABCDEF", dtype=np.uint8)
_MARK = "\0"                 # starts every line tail in a block's text: replaced by the line's prefix


class CycleFrames:
    """The frames every cycle sends, as records and log-line tails, a block of cycles at a time.

    columns: (cob_id, data) in send order; data is a (P, L) uint8 array, and
    cycle k's frame on that id carries row k mod P (P = n_cycles for a plan's
    setpoints, 240 for the SYNC's counter), L <= 8 data bytes.
    """

    def __init__(self, columns: Sequence[tuple[int, Any]], n_cycles: int,
                 block_cycles: int = BLOCK_CYCLES) -> None:
        self.n = n_cycles
        self.cob_ids = [int(cob) for cob, _ in columns]
        self.data = [np.asarray(d, dtype=np.uint8).reshape(len(d), -1) for _, d in columns]
        if any(d.shape[1] > 8 for d in self.data) or any(len(d) == 0 for d in self.data):
            raise ValueError("a classical CAN frame has 0 to 8 data bytes, in at least one row")
        self.per_cycle = f = len(columns)
        self.block_cycles = b = max(1, min(block_cycles, n_cycles))
        self.records = np.zeros((b, f, frames.CAN_MTU), dtype=np.uint8)
        for c, (cob, d) in enumerate(zip(self.cob_ids, self.data)):
            self.records[:, c, :8] = np.frombuffer(frames.pack(cob, bytes(d.shape[1]))[:8], dtype=np.uint8)
        self.block = -1                       # the block now in records
        self._text: str | None = None         # that block's log tails, each after a _MARK
        self._widths = [len(_MARK) + 4 + 2 * d.shape[1] + 3 for d in self.data]   # _MARK + "201#" + hex + " T\n"
        self._starts = [sum(self._widths[:c]) for c in range(f + 1)]
        self._mmsg: np.ndarray | None = None  # struct mmsghdr of every record, built once
        self._mmsg_address = 0

    def __len__(self) -> int:
        return self.n

    def frames(self, k: int) -> list[tuple[int, bytes]]:
        """Cycle k's frames, (cob_id, data) in send order."""
        return [(cob, d[k % len(d)].tobytes()) for cob, d in zip(self.cob_ids, self.data)]

    def load(self, k: int) -> int:
        """Make cycle k's block the current one; return the block's first cycle."""
        blk = k // self.block_cycles
        k0 = blk * self.block_cycles
        if blk != self.block:
            k1 = min(self.n, k0 + self.block_cycles)
            for c, d in enumerate(self.data):
                rows = d[k0:k1] if len(d) == self.n else d[np.arange(k0, k1) % len(d)]
                self.records[:k1 - k0, c, 8:8 + d.shape[1]] = rows
            self.block, self._text = blk, None
        return k0

    def record(self, i: int) -> memoryview:
        """Record i (cycle i // per_cycle, frame i % per_cycle) of the current block."""
        return memoryview(self.records.reshape(-1, frames.CAN_MTU)[i])

    def mmsg(self) -> np.ndarray:
        """A struct mmsghdr per record of the block buffer, each with one iovec onto its record."""
        if self._mmsg is None:
            m = self.block_cycles * self.per_cycle
            # both stay alive as long as self
            self._iov, self._mmsg = headers(self.records.ctypes.data, frames.CAN_MTU, m, frames.CAN_MTU)
            self._mmsg_address = int(self._mmsg.ctypes.data)
        return self._mmsg

    def mmsg_address(self) -> int:
        """The address of mmsg()'s array (numpy's .ctypes costs microseconds a call)."""
        if self._mmsg is None:
            self.mmsg()
        return self._mmsg_address

    def text(self, i0: int, i1: int, prefix: str) -> str:
        """The candump -L lines of records i0 .. i1-1 of the current block, each after prefix
        ("(1700000000.123456) vcan0 ")."""
        if self._text is None:
            self._text = self._block_text()
        f = self.per_cycle
        w = self._starts[f]
        a = (i0 // f) * w + self._starts[i0 % f]
        b = (i1 // f) * w + self._starts[i1 % f]
        return self._text[a:b].replace(_MARK, prefix)

    def _block_text(self) -> str:
        k0 = self.block * self.block_cycles
        n = min(self.n, k0 + self.block_cycles) - k0
        chars = np.empty((n, self._starts[-1]), dtype=np.uint8)
        for c, (cob, d) in enumerate(zip(self.cob_ids, self.data)):
            s, length = self._starts[c], d.shape[1]
            data = self.records[:n, c, 8:8 + length]
            chars[:, s:s + 5] = np.frombuffer(f"{_MARK}{cob:03X}#".encode(), dtype=np.uint8)
            chars[:, s + 5:s + 5 + 2 * length:2] = _HEX[data >> 4]
            chars[:, s + 6:s + 6 + 2 * length:2] = _HEX[data & 0x0F]
            chars[:, s + 5 + 2 * length:s + self._widths[c]] = np.frombuffer(b" T\n", dtype=np.uint8)
        return chars.tobytes().decode("ascii")


def sender(bus: Any) -> Callable[[CycleFrames, int, int], None]:
    """send(cycles, k0, k1) for this bus: bus.send_cycles (one system call a burst) where it has
    one, else frame by frame through bus.send. A BusError on the way says in frames_sent how
    many of those frames went out."""
    fast = getattr(bus, "send_cycles", None)
    if fast is not None:
        return fast

    def send(cycles: CycleFrames, k0: int, k1: int) -> None:
        sent = 0
        try:
            for k in range(k0, k1):
                for cob, data in cycles.frames(k):
                    bus.send(cob, data)
                    sent += 1
        except Exception as err:
            err.frames_sent = sent          # type: ignore[attr-defined]
            raise
    return send

