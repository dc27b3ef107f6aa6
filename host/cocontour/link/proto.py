"""Frame encoding and decoding for the cocontour CAN protocol.

proto/cocontour.dbc is the single source of truth for the layouts; this
module packs and unpacks through cantools from it and adds what a DBC cannot
say: the setpoint CRC, the COB-ID scheme, the SYNC counter and position
quantisation. proto/README.md is the prose description, proto/vectors.txt the
golden frames both this module and the firmware are tested against.

Positions travel as signed 24-bit integers of QUANTUM_RAD = 5e-7 rad ("raw"
below), range -4.194304 .. +4.1943035 rad. Frame objects carry the raw
integers, so that a decoded frame compares exactly; ``*_rad`` properties
give radians.

The DBC defines nodes 1 and 2. A frame of another node id (1..127) is packed
with node 1's layout on its own COB-ID; cantools' CLI will not name it.
"""

from __future__ import annotations

import enum
import functools
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Union, cast

import cantools
import numpy as np

from ..core.errors import InputError

_CANDUMP_LINE = re.compile(r"^\((\d+\.\d+)\)\s+\S+\s+([0-9A-Fa-f]{3,8})#([0-9A-Fa-f]*)")


def read_candump_log(path: str | Path) -> list[tuple[float, int, bytes]]:
    """(timestamp s, COB-ID, data) of every data frame of a candump -L log (candump's, or
    the host's --log), in order; other lines are skipped."""
    return parse_candump_log(Path(path).read_text())


def parse_candump_log(text: str) -> list[tuple[float, int, bytes]]:
    """read_candump_log of a log's text."""
    out = []
    for line in text.splitlines():
        m = _CANDUMP_LINE.match(line)
        if m:
            out.append((float(m.group(1)), int(m.group(2), 16), bytes.fromhex(m.group(3))))
    return out

# The repo root is three levels up from this file: host/cocontour/proto.py.
DBC_PATH = Path(__file__).resolve().parents[3] / "proto" / "cocontour.dbc"

# --- COB-IDs (CiA 301 predefined connection set) -------------------------------
NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE = 0x080
TPDO1_BASE = 0x180   # feedback
RPDO1_BASE = 0x200   # setpoint
TPDO2_BASE = 0x280   # status
HEARTBEAT_BASE = 0x700
HOST_NODE_ID = 127
HOST_HEARTBEAT_COB_ID = HEARTBEAT_BASE + HOST_NODE_ID   # 0x77F
HOST_HEARTBEAT_PERIOD_S = 0.100

NODE_ID_MIN, NODE_ID_MAX = 1, 127

# --- SYNC counter ---------------------------------------------------------------
SYNC_COUNTER_MAX = 240      # CiA 301 counter overflow value: 1..240, then 1
CYCLE_MODULUS = 16          # the feedback carries the SYNC counter mod 16

# --- positions ------------------------------------------------------------------
QUANTUM_RAD = 5e-7
RAW_PER_RAD = 2_000_000     # 1 / QUANTUM_RAD exactly: raw_to_rad divides by it
RAW_MIN = -(1 << 23)
RAW_MAX = (1 << 23) - 1
POSITION_MIN_RAD = RAW_MIN * QUANTUM_RAD    # -4.194304
POSITION_MAX_RAD = RAW_MAX * QUANTUM_RAD    # +4.1943035

# --- bus load (worst-case bit stuffing, classical CAN, 11-bit id) ---------------
BITRATE_BIT_S = 1_000_000


def frame_bits(n_data_bytes: int) -> int:
    """Worst-case bits on the wire of a standard frame with n data bytes: 55 + 10 n."""
    return 55 + 10 * n_data_bytes


class NmtCommand(enum.IntEnum):
    """NMT command specifier (byte 0 of the NMT frame)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(enum.IntEnum):
    """NMT state, as a heartbeat carries it."""

    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


class StatusBit(enum.IntFlag):
    """Status nibble: high nibble of TPDO1 byte 6, low nibble of TPDO2 flags."""

    MISSED = 1      # no valid setpoint for this SYNC: the last one was held
    REJECTED = 2    # at least one frame rejected since the previous feedback
    LIMIT = 4       # a setpoint was refused (not finite, beyond the joint limits)
    FAULT = 8       # the node does not follow setpoints


_STATUS_SIGNALS = ("Missed", "Rejected", "Limit", "Fault")   # bit 0 .. bit 3


# --- CRC-8 SAE J1850 -------------------------------------------------------------

def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) if crc & 0x80 else (crc << 1)
        table.append(crc & 0xFF)
    return tuple(table)


_CRC8_TABLE = _crc8_table(0x1D)


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850: polynomial 0x1D, initial 0xFF, final XOR 0xFF, no reflection.

    The check value over ASCII "123456789" is 0x4B.
    """
    crc = 0xFF
    for byte in data:
        crc = _CRC8_TABLE[crc ^ byte]
    return crc ^ 0xFF


def setpoint_crc(cob_id: int, payload7: bytes) -> int:
    """CRC of a setpoint frame (byte 7).

    Computed over the data id, the COB-ID low byte then high byte (not sent),
    followed by data bytes 0..6.
    """
    if len(payload7) != 7:
        raise ValueError(f"setpoint CRC covers 7 data bytes, got {len(payload7)}")
    return crc8_j1850(bytes((cob_id & 0xFF, (cob_id >> 8) & 0xFF)) + bytes(payload7))


_CRC8_ARRAY = np.array(_CRC8_TABLE, dtype=np.uint8)


def setpoint_crcs(cob_id: int, payloads7: np.ndarray) -> np.ndarray:
    """setpoint_crc of every row of an (n, 7) uint8 array at once, with numpy: (n,) uint8.

    For packing a whole plan's setpoints (upload.setpoints); the same CRC,
    table and byte order as setpoint_crc.
    """
    data = np.asarray(payloads7, dtype=np.uint8)
    if data.ndim != 2 or data.shape[1] != 7:
        raise ValueError(f"setpoint CRCs cover (n, 7) data bytes, got shape {data.shape}")
    crc = np.full(len(data), 0xFF, dtype=np.uint8)
    for col in [np.uint8(cob_id & 0xFF), np.uint8((cob_id >> 8) & 0xFF)] + [data[:, b] for b in range(7)]:
        crc = _CRC8_ARRAY[crc ^ col]
    return crc ^ 0xFF


# --- COB-IDs and counters ---------------------------------------------------------

def check_node_id(node: int) -> int:
    """Return node if it is a valid CANopen node id (1..127), else raise InputError."""
    if not isinstance(node, (int, np.integer)) or not NODE_ID_MIN <= node <= NODE_ID_MAX:
        raise InputError(f"node id {node!r} is not a CANopen node id: use 1..127")
    return int(node)


def emcy_cob_id(node: int) -> int:
    """COB-ID of a node's EMCY (0x080 + node)."""
    return EMCY_BASE + check_node_id(node)


def feedback_cob_id(node: int) -> int:
    """COB-ID of a node's TPDO1 feedback (0x180 + node)."""
    return TPDO1_BASE + check_node_id(node)


def setpoint_cob_id(node: int) -> int:
    """COB-ID of a node's RPDO1 setpoint (0x200 + node)."""
    return RPDO1_BASE + check_node_id(node)


def status_cob_id(node: int) -> int:
    """COB-ID of a node's TPDO2 status (0x280 + node)."""
    return TPDO2_BASE + check_node_id(node)


def heartbeat_cob_id(node: int) -> int:
    """COB-ID of a node's heartbeat (0x700 + node)."""
    return HEARTBEAT_BASE + check_node_id(node)


# Function codes of the CiA 301 predefined connection set that a node uses:
# EMCY, TPDO1..2, RPDO1..2, SDO answer and request, heartbeat.
NODE_FUNCTION_BASES = (EMCY_BASE, TPDO1_BASE, TPDO2_BASE, RPDO1_BASE, 0x300, 0x580, 0x600, HEARTBEAT_BASE)


def host_receive_ids(nodes: tuple[int, ...]) -> list[int]:
    """Every COB-ID the host reads during a run: the broadcast ones (NMT, SYNC, its own
    heartbeat from the kernel) and each node's whole connection set.

    The host's own frames (NMT, SYNC, setpoints, SDO requests, RPDO2) are in
    it too: its socket does not see what it sends, so any such frame it reads
    comes from another master on the bus.
    """
    ids = {NMT_COB_ID, SYNC_COB_ID, HOST_HEARTBEAT_COB_ID}
    for n in nodes:
        ids.update(base + check_node_id(n) for base in NODE_FUNCTION_BASES)
    return sorted(ids)


def sync_counter(k: int) -> int:
    """SYNC counter of cycle k (k = 0, 1, ...): (k mod 240) + 1."""
    return k % SYNC_COUNTER_MAX + 1


def feedback_cycle(counter: int) -> int:
    """Cycle nibble a node puts in its feedback for SYNC counter c: c mod 16."""
    return counter % CYCLE_MODULUS


# --- positions ------------------------------------------------------------------

def quantise(value_rad: float, what: str = "position") -> int:
    """Round a position (rad) to the nearest 5e-7 rad; return the raw integer.

    Raises InputError naming `what` and the value when it is not finite or
    when the rounded value falls outside -4.194304 .. +4.1943035 rad.
    """
    value = float(value_rad)
    if not math.isfinite(value):
        raise InputError(f"{what} is {value}: positions must be finite")
    raw = round(value / QUANTUM_RAD)
    if not RAW_MIN <= raw <= RAW_MAX:
        raise InputError(
            f"{what} = {value:.9g} rad is outside the protocol's position range "
            f"{POSITION_MIN_RAD:.7f} .. {POSITION_MAX_RAD:.7f} rad (signed 24-bit of 5e-7 rad): "
            "bring the joint into range (e.g. wrap it by 2*pi) or change the plan")
    return raw


def quantise_array(qs_rad: Any, names: tuple[str, ...] | None = None, first: int = 0) -> np.ndarray:
    """Quantise an (N, J) array of positions (rad) to raw int64, all or nothing.

    names[j] names column j in the error message (e.g. "alpha_A"). Raises
    InputError for the first sample that is not finite or out of range; the
    message counts samples from `first` (a block of a longer plan).
    """
    qs = np.asarray(qs_rad, dtype=float)
    if qs.ndim != 2:
        raise InputError(f"positions must be an (N, J) array, got shape {qs.shape}")
    with np.errstate(invalid="ignore"):
        raws = np.rint(qs / QUANTUM_RAD)
        bad = ~np.isfinite(raws) | (raws < RAW_MIN) | (raws > RAW_MAX)
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        name = names[j] if names is not None and j < len(names) else f"column {j}"
        quantise(qs[i, j], f"{name} at sample {first + i}")   # raises with the message
    return raws.astype(np.int64)


def raw_to_rad(raw: int) -> float:
    """Radians of a raw position: the double nearest to raw * 5e-7 exactly.

    (raw / 2e6 is one correctly rounded division; raw * 5e-7 would carry the
    representation error of 5e-7 too, e.g. 1.1195009999999999 for 1.119501.)
    """
    return raw / RAW_PER_RAD


# --- frames ---------------------------------------------------------------------

@dataclass(frozen=True)
class Nmt:
    """NMT module control (host -> node; node 0 addresses all nodes)."""

    command: int
    node: int


@dataclass(frozen=True)
class Sync:
    """SYNC with its counter 1..240."""

    counter: int


@dataclass(frozen=True)
class Emcy:
    """Emergency of a node; joint 0 or 1, or 255 for the node as a whole."""

    node: int
    code: int
    register: int
    joint: int
    sync_counter: int


@dataclass(frozen=True)
class Feedback:
    """TPDO1: actual joint positions (raw), cycle nibble, status nibble."""

    node: int
    joint1_raw: int
    joint2_raw: int
    cycle: int
    status: int

    @property
    def joint1_rad(self) -> float:
        return raw_to_rad(self.joint1_raw)

    @property
    def joint2_rad(self) -> float:
        return raw_to_rad(self.joint2_raw)


@dataclass(frozen=True)
class Status:
    """TPDO2: NMT state, flags (low nibble = StatusBit), saturating counters."""

    node: int
    nmt_state: int
    flags: int
    rejected: int
    missed: int
    last_emcy: int


@dataclass(frozen=True)
class Setpoint:
    """RPDO1: target joint positions (raw) for the SYNC with this counter.

    crc None means "compute it" when encoding; a decoded frame carries the
    received CRC (see crc_ok).
    """

    node: int
    joint1_raw: int
    joint2_raw: int
    counter: int
    crc: int | None = None

    @classmethod
    def from_rad(cls, node: int, joint1_rad: float, joint2_rad: float, counter: int) -> "Setpoint":
        """A setpoint from positions in rad, rounded to 5e-7 rad (InputError out of range)."""
        return cls(node, quantise(joint1_rad, f"node {node} joint 1"),
                   quantise(joint2_rad, f"node {node} joint 2"), counter)

    @property
    def joint1_rad(self) -> float:
        return raw_to_rad(self.joint1_raw)

    @property
    def joint2_rad(self) -> float:
        return raw_to_rad(self.joint2_raw)

    @property
    def crc_ok(self) -> bool:
        """True if crc is absent or matches the frame's data id and bytes 0..6."""
        if self.crc is None:
            return True
        return self.crc == codec().encode(replace(self, crc=None), strict=False)[1][7]


@dataclass(frozen=True)
class Heartbeat:
    """Heartbeat of a node (state 0 is the boot-up message)."""

    node: int
    state: int


@dataclass(frozen=True)
class HostHeartbeat:
    """Heartbeat of the host, node id 127."""

    state: int = NmtState.OPERATIONAL


Frame = Union[Nmt, Sync, Emcy, Feedback, Status, Setpoint, Heartbeat, HostHeartbeat]

# Frame kind -> (DBC message name prefix, COB-ID base or fixed COB-ID, per node?)
_NODE_KINDS: dict[type, tuple[str, int]] = {
    Emcy: ("EMCY", EMCY_BASE),
    Feedback: ("FEEDBACK", TPDO1_BASE),
    Status: ("STATUS", TPDO2_BASE),
    Setpoint: ("SETPOINT", RPDO1_BASE),
    Heartbeat: ("HEARTBEAT", HEARTBEAT_BASE),
}
_FIXED_KINDS: dict[type, tuple[str, int]] = {
    Nmt: ("NMT", NMT_COB_ID),
    Sync: ("SYNC", SYNC_COB_ID),
    HostHeartbeat: ("HOST_HEARTBEAT", HOST_HEARTBEAT_COB_ID),
}


class Codec:
    """Packs and unpacks frames with cantools from the DBC file at `path`."""

    def __init__(self, path: Path = DBC_PATH) -> None:
        try:
            db = cantools.database.load_file(str(path), strict=True)
        except FileNotFoundError as err:
            raise InputError(
                f"protocol file {path} is missing: it lives in proto/ of the cocontour "
                "repository; run from a checkout (pip install -e .) so that it is found") from err
        except OSError as err:
            raise InputError(f"cannot read protocol file {path}: {err.strerror}") from err
        except cantools.database.UnsupportedDatabaseFormatError as err:
            raise InputError(f"protocol file {path} is not a valid DBC: {err}") from err
        if not isinstance(db, cantools.database.can.Database):   # load_file also reads diagnostics files
            raise InputError(f"protocol file {path} is not a CAN database (DBC): it holds no CAN messages")
        self.db = db
        self.path = path
        names = {m.name for m in self.db.messages}
        wanted = [name for name, _ in _FIXED_KINDS.values()] + [
            f"{prefix}_{n}" for prefix, _ in _NODE_KINDS.values() for n in (1, 2)]
        missing = [n for n in wanted if n not in names]
        if missing:
            raise InputError(f"protocol file {path} lacks the message(s) {', '.join(missing)}")
        crc = self.db.get_message_by_name("SETPOINT_1").get_signal_by_name("Crc")
        if (crc.start, crc.length) != (56, 8):
            raise InputError(f"protocol file {path}: SETPOINT_1.Crc must be byte 7 (bits 56..63)")
        # COB-ID -> (frame kind, node) for every COB-ID the protocol uses.
        self._by_id: dict[int, tuple[type, int]] = {
            cob: (kind, 0) for kind, (_, cob) in _FIXED_KINDS.items()}
        for kind, (_, base) in _NODE_KINDS.items():
            for node in range(NODE_ID_MIN, NODE_ID_MAX + 1):
                if not (kind is Heartbeat and node == HOST_NODE_ID):
                    self._by_id.setdefault(base + node, (kind, node))

    def _message(self, kind: type, node: int) -> cantools.database.can.Message:
        if kind in _FIXED_KINDS:
            return self.db.get_message_by_name(_FIXED_KINDS[kind][0])
        prefix = _NODE_KINDS[kind][0]
        return self.db.get_message_by_name(f"{prefix}_{node if node in (1, 2) else 1}")

    def cob_id(self, frame: Frame) -> int:
        """The COB-ID a frame is sent on."""
        kind = type(frame)
        if kind in _FIXED_KINDS:
            return _FIXED_KINDS[kind][1]
        return _NODE_KINDS[kind][1] + check_node_id(frame.node)  # type: ignore[union-attr]

    def encode(self, frame: Frame, strict: bool = True) -> tuple[int, bytes]:
        """(COB-ID, data bytes) of a frame; InputError if a field is out of range.

        strict=False packs fields outside their DBC range as they are (a
        decoded frame with, say, counter 0 re-packs to its own bytes).
        """
        cob = self.cob_id(frame)
        node = getattr(frame, "node", 0)
        msg = self._message(type(frame), node)
        signals = self._signals(frame)
        try:
            data = msg.encode(signals, scaling=False, strict=strict)
        except (cantools.database.EncodeError, ValueError) as err:
            raise InputError(f"cannot encode {frame}: {err}") from err
        if isinstance(frame, Setpoint):
            crc = setpoint_crc(cob, data[:7]) if frame.crc is None else frame.crc
            data = data[:7] + bytes((crc,))
        return cob, data

    @staticmethod
    def _signals(frame: Frame) -> dict[str, int]:
        if isinstance(frame, Nmt):
            return {"Command": frame.command, "NodeId": frame.node}
        if isinstance(frame, Sync):
            return {"Counter": frame.counter}
        if isinstance(frame, Emcy):
            return {"ErrorCode": frame.code, "ErrorRegister": frame.register,
                    "Joint": frame.joint, "SyncCounter": frame.sync_counter, "Reserved": 0}
        if isinstance(frame, Feedback):
            return {"Joint1ActualPosition": frame.joint1_raw,
                    "Joint2ActualPosition": frame.joint2_raw, "Cycle": frame.cycle,
                    **_status_signals(frame.status)}
        if isinstance(frame, Status):
            return {"NmtState": frame.nmt_state, **_status_signals(frame.flags & 0x0F),
                    "FlagsReserved": (frame.flags >> 4) & 0x0F,
                    "RejectedFrames": frame.rejected, "MissedSetpoints": frame.missed,
                    "LastEmcyCode": frame.last_emcy}
        if isinstance(frame, Setpoint):
            return {"Joint1TargetPosition": frame.joint1_raw,
                    "Joint2TargetPosition": frame.joint2_raw, "Counter": frame.counter,
                    "Crc": 0}
        if isinstance(frame, (Heartbeat, HostHeartbeat)):
            return {"NmtState": frame.state}
        raise TypeError(f"not a protocol frame: {frame!r}")

    def classify(self, cob_id: int) -> tuple[type, int] | None:
        """(frame kind, node) of a COB-ID, node 0 for NMT/SYNC/host heartbeat; None if unknown."""
        return self._by_id.get(cob_id)

    def decode(self, cob_id: int, data: bytes) -> Frame | None:
        """Decode a frame; None for a COB-ID the protocol does not use.

        Raises InputError when the data length does not match the frame's DLC.
        """
        found = self._by_id.get(cob_id)
        if found is None:
            return None
        kind, node = found
        msg = self._message(kind, node)
        if len(data) != msg.length:
            raise InputError(f"frame 0x{cob_id:03X} has {len(data)} data bytes, "
                             f"{msg.name} has {msg.length}")
        s = _raw_signals(msg, bytes(data))
        if kind is Nmt:
            return Nmt(s["Command"], s["NodeId"])
        if kind is Sync:
            return Sync(s["Counter"])
        if kind is HostHeartbeat:
            return HostHeartbeat(s["NmtState"])
        if kind is Heartbeat:
            return Heartbeat(node, s["NmtState"])
        if kind is Emcy:
            return Emcy(node, s["ErrorCode"], s["ErrorRegister"], s["Joint"], s["SyncCounter"])
        if kind is Feedback:
            return Feedback(node, s["Joint1ActualPosition"], s["Joint2ActualPosition"],
                            s["Cycle"], _status_nibble(s))
        if kind is Status:
            return Status(node, s["NmtState"], _status_nibble(s) | s["FlagsReserved"] << 4,
                          s["RejectedFrames"], s["MissedSetpoints"], s["LastEmcyCode"])
        return Setpoint(node, s["Joint1TargetPosition"], s["Joint2TargetPosition"],
                        s["Counter"], s["Crc"])


def _raw_signals(msg: cantools.database.can.Message, data: bytes) -> dict[str, int]:
    """msg.decode narrowed to what it gives for this protocol: {signal: raw integer}.

    cantools types a decode as a mapping to int | float | str | named value,
    or a list for container messages. Unscaled and without choices, a DBC
    of plain (non-float) integer signals and no containers, as this one,
    gives ints only: narrowed here, where the values enter.
    """
    decoded = msg.decode(data, decode_choices=False, scaling=False)
    if not isinstance(decoded, dict):
        raise InputError(f"{msg.name} decodes as a container message: the protocol has none")
    return cast(dict[str, int], decoded)


def _status_signals(nibble: int) -> dict[str, int]:
    return {name: (nibble >> bit) & 1 for bit, name in enumerate(_STATUS_SIGNALS)}


def _status_nibble(signals: dict[str, int]) -> int:
    return sum(int(signals[name]) << bit for bit, name in enumerate(_STATUS_SIGNALS))


@functools.lru_cache(maxsize=1)
def codec() -> Codec:
    """The codec of the repository's proto/cocontour.dbc, loaded once."""
    return Codec(DBC_PATH)


def encode(frame: Frame) -> tuple[int, bytes]:
    """(COB-ID, data) of a frame, with the repository's DBC."""
    return codec().encode(frame)


def decode(cob_id: int, data: bytes) -> Frame | None:
    """Decode (COB-ID, data) with the repository's DBC; None for a foreign COB-ID."""
    return codec().decode(cob_id, data)


def status_names(nibble: int) -> list[str]:
    """Names of the status bits set in a nibble, e.g. ["MISSED", "FAULT"]."""
    return [bit.name for bit in StatusBit if nibble & bit]  # type: ignore[misc]
