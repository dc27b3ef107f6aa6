"""The host side of the nodes' CiA 402 drives: SDO reads and writes, and the
drive state machine of both axes (firmware/src/od.h, proto/cocontour.eds).

Talks to any `bus` with send(cob_id, data) and recv(timeout_s) -> frame with
.cob_id and .data, or None (port.BusLike; bus.CanBus is the real one), so
it needs no python-can. Frames that are not the awaited SDO answer go to the
`on_other(cob_id, data)` callback when one is given (upload's
Collector.on_frame), else they are dropped. SDO deadlines are on `clock`
(time.monotonic unless one is given: port.Clock).

    read(bus, node, 0x6041)                     -> int (expedited, or segmented for strings)
    write(bus, node, 0x6040, 0x000F, size=2)
    enable_operation(bus, node)                 # both axes: 0x06, 0x07, 0x0F, statusword checked
    switch_on_disabled(bus, node)               # both axes: 0x00 (disable voltage)
    enable_all(bus, nodes)                      # for `cocontour upload`, before the first SYNC
    disable_all_now(bus, nodes)                 # ... and after the last: one RPDO2 per node
    disable_all(bus, nodes)                     # the same by SDO, each statusword checked

Axis 1 is joint 1 at 0x6000.., axis 2 joint 2 at 0x6800.. (CiA 402
multi-axis convention, +0x800). Positions in the 402 objects are INTEGER32
increments of 5e-7 rad, the quantum of the PDOs.

Failures raise SdoError (an abort: it names node, index, sub-index and the
abort code with its meaning), SdoTimeout (no answer) or DriveStateError (a
state not reached, or a fault), all BusError.
"""

from __future__ import annotations

import struct
import time
from typing import Any, Callable

from ..core.errors import BusError
from .port import BusLike, Clock

SDO_RX_BASE = 0x600          # requests to the node (its server receives)
SDO_TX_BASE = 0x580          # the node's answers
RPDO2_BASE = 0x300           # the controlwords of both axes, u16 each (proto/README.md)
AXIS_OFFSET = 0x800
AXES = (1, 2)
# Per SDO exchange. The node answers within a millisecond, but an emulated guest
# under a flood of frames took more than 0.5 s (test_a_flood_on_other_ids...).
DEFAULT_TIMEOUT_S = 2.0

CONTROLWORD = 0x6040
STATUSWORD = 0x6041
CW_DISABLE_VOLTAGE = 0x0000
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080

ABORT_MEANING = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "command specifier not valid or unknown",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write-only object",
    0x06010002: "attempt to write a read-only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "the number and length of the objects to be mapped would exceed the PDO length",
    0x06040043: "general parameter incompatibility reason",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06070012: "data type does not match, length of service parameter too high",
    0x06070013: "data type does not match, length of service parameter too low",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000022: "data cannot be transferred or stored because of the present device state",
}

# statusword (mask, value) -> state, as CiA 402-2 table 30
STATES = (
    (0x4F, 0x00, "not ready to switch on"),
    (0x4F, 0x40, "switch on disabled"),
    (0x6F, 0x21, "ready to switch on"),
    (0x6F, 0x23, "switched on"),
    (0x6F, 0x27, "operation enabled"),
    (0x6F, 0x07, "quick stop active"),
    (0x4F, 0x0F, "fault reaction active"),
    (0x4F, 0x08, "fault"),
)

_HEADER = struct.Struct("<BHB")     # command, index, sub-index
_U32 = struct.Struct("<I")


class SdoError(BusError):
    """The node aborted an SDO transfer."""

    def __init__(self, node: int, index: int, sub: int, code: int, action: str) -> None:
        meaning = ABORT_MEANING.get(code, "unknown abort code")
        super().__init__(f"node {node}: SDO {action} of 0x{index:04X}:{sub} aborted with "
                         f"0x{code:08X} ({meaning})")
        self.node = node
        self.index = index
        self.sub = sub
        self.code = code


class SdoTimeout(BusError):
    """The node did not answer an SDO request in time."""

    def __init__(self, node: int, index: int, sub: int, action: str, timeout_s: float) -> None:
        super().__init__(f"node {node}: no answer to the SDO {action} of 0x{index:04X}:{sub} "
                         f"within {timeout_s:g} s (is node {node} on the bus, and not stopped?)")
        self.node = node
        self.index = index
        self.sub = sub


class DriveStateError(BusError):
    """An axis did not reach the state asked for."""


def axis_index(index: int, axis: int) -> int:
    """The index of a 402 object (0x60xx) for axis 1 or 2."""
    if axis not in AXES:
        raise ValueError(f"axis must be 1 or 2, got {axis}")
    return index + AXIS_OFFSET * (axis - 1)


def state_name(statusword: int) -> str:
    """The CiA 402 state a statusword shows ('unknown' for none)."""
    for mask, value, name in STATES:
        if statusword & mask == value:
            return name
    return "unknown"


def _exchange(bus: BusLike, node: int, request: bytes, index: int, sub: int, action: str,
              timeout_s: float, on_other: Callable[[int, bytes], Any] | None,
              clock: Clock | None = None) -> bytes:
    """Send one SDO request, return the answer's 8 bytes (raises on abort or silence)."""
    clock = clock or time.monotonic
    bus.send(SDO_RX_BASE + node, request)
    deadline = clock() + timeout_s
    while True:
        frame = bus.recv(max(deadline - clock(), 0.0))
        if frame is None:                   # a verdict only after a read that found nothing
            if clock() >= deadline:
                raise SdoTimeout(node, index, sub, action, timeout_s)
            continue
        data = bytes(frame.data)
        if frame.cob_id != SDO_TX_BASE + node or len(data) != 8:
            if on_other is not None:
                on_other(frame.cob_id, data)
            continue
        if data[0] == 0x80:
            _, a_index, a_sub = _HEADER.unpack_from(data)
            raise SdoError(node, a_index if a_index else index, a_sub if a_index else sub,
                           _U32.unpack_from(data, 4)[0], action)
        return data


def read_bytes(bus: BusLike, node: int, index: int, sub: int = 0,
               timeout_s: float = DEFAULT_TIMEOUT_S,
               on_other: Callable[[int, bytes], Any] | None = None,
               clock: Clock | None = None) -> bytes:
    """Upload an object: expedited, or segmented when the node says so."""
    data = _exchange(bus, node, _HEADER.pack(0x40, index, sub) + bytes(4), index, sub, "read",
                     timeout_s, on_other, clock)
    scs = data[0] >> 5
    if scs != 2 or _HEADER.unpack_from(data)[1:] != (index, sub):
        raise BusError(f"node {node}: unexpected answer {data.hex()} to the SDO read of "
                       f"0x{index:04X}:{sub}")
    if data[0] & 0x02:                               # expedited
        n = 4 - ((data[0] >> 2) & 3) if data[0] & 0x01 else 4
        return data[4:4 + n]
    size = _U32.unpack_from(data, 4)[0] if data[0] & 0x01 else None
    out = bytearray()
    toggle = 0
    while True:
        seg = _exchange(bus, node, bytes([0x60 | toggle << 4]) + bytes(7), index, sub, "read",
                        timeout_s, on_other, clock)
        if seg[0] >> 5 != 0 or (seg[0] >> 4) & 1 != toggle:
            raise BusError(f"node {node}: bad segment {seg.hex()} in the SDO read of "
                           f"0x{index:04X}:{sub}")
        out += seg[1:8 - ((seg[0] >> 1) & 7)]
        if seg[0] & 0x01:
            break
        toggle ^= 1
    if size is not None and len(out) != size:
        raise BusError(f"node {node}: SDO read of 0x{index:04X}:{sub} gave {len(out)} bytes, "
                       f"{size} announced")
    return bytes(out)


def read(bus: BusLike, node: int, index: int, sub: int = 0, signed: bool = False,
         timeout_s: float = DEFAULT_TIMEOUT_S,
         on_other: Callable[[int, bytes], Any] | None = None,
         clock: Clock | None = None) -> int:
    """Upload an integer object (little-endian, of the size the node gives)."""
    return int.from_bytes(read_bytes(bus, node, index, sub, timeout_s, on_other, clock), "little",
                          signed=signed)


def write(bus: BusLike, node: int, index: int, value: int, size: int, sub: int = 0,
          timeout_s: float = DEFAULT_TIMEOUT_S,
          on_other: Callable[[int, bytes], Any] | None = None,
          clock: Clock | None = None) -> None:
    """Expedited download of an integer of `size` bytes (1..4), size indicated."""
    if size not in (1, 2, 3, 4):
        raise ValueError(f"size must be 1..4 bytes, got {size}")
    payload = (value % (1 << (8 * size))).to_bytes(size, "little") + bytes(4 - size)
    request = _HEADER.pack(0x23 | (4 - size) << 2, index, sub) + payload
    data = _exchange(bus, node, request, index, sub, "write", timeout_s, on_other, clock)
    if data[0] != 0x60 or _HEADER.unpack_from(data)[1:] != (index, sub):
        raise BusError(f"node {node}: unexpected answer {data.hex()} to the SDO write of "
                       f"0x{index:04X}:{sub}")


def statusword(bus: BusLike, node: int, axis: int, **kw: Any) -> int:
    return read(bus, node, axis_index(STATUSWORD, axis), **kw)


def _command(bus: BusLike, node: int, axis: int, cw: int, want: str, timeout_s: float,
             on_other: Callable[[int, bytes], Any] | None, clock: Clock | None = None) -> None:
    write(bus, node, axis_index(CONTROLWORD, axis), cw, 2, timeout_s=timeout_s,
          on_other=on_other, clock=clock)
    sw = statusword(bus, node, axis, timeout_s=timeout_s, on_other=on_other, clock=clock)
    if state_name(sw) != want:
        raise DriveStateError(
            f"node {node} axis {axis}: controlword 0x{cw:04X} left the drive in "
            f"'{state_name(sw)}' (statusword 0x{sw:04X}), not '{want}'; a node started with "
            f"--no-cia402 does not obey the controlword")


def enable_operation(bus: BusLike, node: int, axes: tuple[int, ...] = AXES,
                     timeout_s: float = DEFAULT_TIMEOUT_S,
                     on_other: Callable[[int, bytes], Any] | None = None,
                     clock: Clock | None = None) -> None:
    """Bring the axes to 'operation enabled': shutdown, switch on, enable operation.

    An axis in fault is not reset here (that is the operator's decision):
    DriveStateError names it. One in quick stop active goes through switch on
    disabled first.
    """
    for axis in axes:
        sw = statusword(bus, node, axis, timeout_s=timeout_s, on_other=on_other, clock=clock)
        state = state_name(sw)
        if state in ("fault", "fault reaction active"):
            raise DriveStateError(f"node {node} axis {axis} is in {state} (statusword "
                                  f"0x{sw:04X}): reset the fault (controlword bit 7) first")
        if state == "operation enabled":
            continue
        if state == "quick stop active":
            _command(bus, node, axis, CW_DISABLE_VOLTAGE, "switch on disabled", timeout_s,
                     on_other, clock)
        _command(bus, node, axis, CW_SHUTDOWN, "ready to switch on", timeout_s, on_other, clock)
        _command(bus, node, axis, CW_SWITCH_ON, "switched on", timeout_s, on_other, clock)
        _command(bus, node, axis, CW_ENABLE_OPERATION, "operation enabled", timeout_s, on_other, clock)


def switch_on_disabled(bus: BusLike, node: int, axes: tuple[int, ...] = AXES,
                       timeout_s: float = DEFAULT_TIMEOUT_S,
                       on_other: Callable[[int, bytes], Any] | None = None,
                       clock: Clock | None = None) -> None:
    """The safe state: disable voltage on every axis (from any state but fault)."""
    for axis in axes:
        sw = statusword(bus, node, axis, timeout_s=timeout_s, on_other=on_other, clock=clock)
        if state_name(sw) in ("fault", "fault reaction active", "switch on disabled"):
            continue                                 # already holding, or a fault to report
        _command(bus, node, axis, CW_DISABLE_VOLTAGE, "switch on disabled", timeout_s,
                 on_other, clock)


def reset_fault(bus: BusLike, node: int, axis: int, timeout_s: float = DEFAULT_TIMEOUT_S,
                on_other: Callable[[int, bytes], Any] | None = None,
                clock: Clock | None = None) -> None:
    """Fault reset: controlword 0x00 then 0x80 (the rising edge of bit 7)."""
    write(bus, node, axis_index(CONTROLWORD, axis), CW_DISABLE_VOLTAGE, 2, timeout_s=timeout_s,
          on_other=on_other, clock=clock)
    _command(bus, node, axis, CW_FAULT_RESET, "switch on disabled", timeout_s, on_other, clock)


def enable_all(bus: BusLike, nodes: tuple[int, ...], timeout_s: float = DEFAULT_TIMEOUT_S,
               on_other: Callable[[int, bytes], Any] | None = None,
               clock: Clock | None = None) -> None:
    """Both axes of every node to operation enabled (after NMT start, before streaming)."""
    for node in nodes:
        enable_operation(bus, node, timeout_s=timeout_s, on_other=on_other, clock=clock)


def disable_all_now(bus: BusLike, nodes: tuple[int, ...]) -> None:
    """Disable voltage on both axes of every node by one RPDO2 each (0x300 + node, both
    controlwords 0x0000): no answer awaited, so nothing can hold it up (for the end of a
    run, just before NMT stop: a node acts on an RPDO2 at reception, in order)."""
    for node in nodes:
        bus.send(RPDO2_BASE + node, bytes(4))


def disable_all(bus: BusLike, nodes: tuple[int, ...], timeout_s: float = DEFAULT_TIMEOUT_S,
                on_other: Callable[[int, bytes], Any] | None = None,
                clock: Clock | None = None) -> list[BusError]:
    """Every node's axes to switch on disabled; never raises (for a `finally:`).

    Each node is tried, also after another failed (a dead node must not keep
    the live one enabled); the failures are returned.
    """
    errors: list[BusError] = []
    for node in nodes:
        try:
            switch_on_disabled(bus, node, timeout_s=timeout_s, on_other=on_other, clock=clock)
        except BusError as err:
            errors.append(err)
    return errors
