"""Setpoint packing: both nodes' RPDO1 data bytes of every cycle of a plan, packed
once (SetpointFrames)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..link import proto

JOINTS = ("alpha_A", "beta_A", "alpha_B", "beta_B")   # the plan's joint columns, in setpoint order (robot A, robot B)


PACK_ROWS = 1 << 16    # cycles packed at a time


class _FramePairs(Sequence):
    """Both nodes' RPDO1 data bytes of every cycle, held as one array: data[k, slot] is the
    8 bytes of that node's frame in cycle k."""

    data: np.ndarray

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, k: int) -> tuple[bytes, bytes]:  # type: ignore[override]
        if not -len(self.data) <= k < len(self.data):
            raise IndexError(k)
        return self.data[k, 0].tobytes(), self.data[k, 1].tobytes()


class SetpointFrames(_FramePairs):
    """Both nodes' RPDO1 data bytes for every cycle, 16 bytes a cycle.

    frames[k] is (node A's 8 bytes, node B's 8 bytes) of cycle k: positions
    int24, counter c_k = (k mod 240) + 1, CRC-8 over the data id and bytes
    0..6. They are packed once with numpy in the DBC's layout (checked:
    bytes 0..2 and 3..5 little-endian signed, counter byte 6, CRC byte 7)
    and compared with cantools' encoding on a sample of cycles; if the DBC
    ever says otherwise, every frame is packed through cantools instead.
    """

    def __init__(self, codec: proto.Codec, raws: np.ndarray, nodes: tuple[int, int]) -> None:
        raws = np.asarray(raws)
        if not np.issubdtype(raws.dtype, np.integer):
            raws = raws.astype(np.int64)
        n = len(raws)
        self.nodes = nodes
        self.data = np.zeros((n, 2, 8), dtype=np.uint8)
        for k0 in range(0, n, PACK_ROWS):            # in blocks: the temporaries stay small
            self._pack(raws[k0:k0 + PACK_ROWS].astype(np.int64), k0)
        check = sorted({0, n - 1, *np.linspace(0, n - 1, num=min(n, 32)).astype(int).tolist()}) if n else []
        if any(self._encoded(codec, raws, k) != self[k] for k in check):
            for k in range(n):                    # the DBC changed its layout: trust cantools
                self[k] = self._encoded(codec, raws, k)

    def _pack(self, raws: np.ndarray, k0: int) -> None:
        n = len(raws)
        data = self.data[k0:k0 + n]
        counters = ((k0 + np.arange(n)) % proto.SYNC_COUNTER_MAX + 1).astype(np.uint8)
        for slot in (0, 1):
            for j in (0, 1):
                v = raws[:, 2 * slot + j] & 0xFFFFFF
                for b in range(3):
                    data[:, slot, 3 * j + b] = (v >> (8 * b)) & 0xFF
            data[:, slot, 6] = counters
            data[:, slot, 7] = proto.setpoint_crcs(proto.setpoint_cob_id(self.nodes[slot]), data[:, slot, :7])

    def _encoded(self, codec: proto.Codec, raws: np.ndarray, k: int) -> tuple[bytes, bytes]:
        c = proto.sync_counter(k)
        row = raws[k].tolist()
        return (codec.encode(proto.Setpoint(self.nodes[0], row[0], row[1], c))[1],
                codec.encode(proto.Setpoint(self.nodes[1], row[2], row[3], c))[1])

    def __setitem__(self, k: int, frames: tuple[bytes, bytes]) -> None:
        for slot in (0, 1):
            if len(frames[slot]) != 8:
                raise ValueError("a setpoint has 8 data bytes")
            self.data[k, slot] = np.frombuffer(frames[slot], dtype=np.uint8)


def build_setpoints(codec: proto.Codec, raws: np.ndarray, nodes: tuple[int, int]) -> SetpointFrames:
    """Data bytes of both setpoints of every cycle, from raw positions (N, 4)."""
    return SetpointFrames(codec, raws, nodes)


class StandardSetpoints(_FramePairs):
    """Both nodes' standard RPDO1 data bytes for every cycle (--pdo standard): the
    targets 0x607A and 0x687A of each node as INTEGER32 little-endian increments of
    5e-7 rad, 8 bytes a node, no counter and no CRC (upload/configure.py maps them)."""

    def __init__(self, raws: np.ndarray) -> None:
        raws = np.asarray(raws)
        if raws.ndim != 2 or raws.shape[1] != 4:
            raise ValueError(f"raw positions must be (N, 4), got shape {raws.shape}")
        # int32 raws (upload's) are the frames' bytes already: a view, no copy
        self.data = np.ascontiguousarray(raws.astype("<i4", copy=False)).reshape(len(raws), 2, 2)


def build_standard_setpoints(raws: np.ndarray) -> StandardSetpoints:
    """Data bytes of both standard RPDO1s (0x607A, 0x687A) of every cycle, from raw positions (N, 4)."""
    return StandardSetpoints(raws)
