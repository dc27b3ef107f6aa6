"""Configuring each node by SDO before the first SYNC (`cocontour upload`, issue 14).

After the NMT reset (so every communication parameter is at its boot-up
value) and before the NMT start, the host writes, node by node, in this order:

  0x1006 = 0, 0x1019 = 240, 0x1006 = Ts in µs
        the SYNC counter 1..240 the host's SYNCs carry (the node lets 0x1019
        change only while 0x1006 is 0), then the plan's cycle period: a node
        started with another --ts-us refuses it (abort 0x06090030);
  0x1017 = 100 ms       the node's heartbeat, which --node-timeout assumes;
  0x1016:1 = 0x007F0000 | --host-timeout-ms
        the node consumes the host's heartbeat (node id 127);
  the PDOs of --pdo, each by the CiA 301 procedure: COB-ID with bit 31 set
  (not valid), 0x16xx/0x1Axx:0 = 0, the entries, :0 = their count, the
  transmission type, the COB-ID valid again:
    protected  RPDO1 0x2010:1, 0x2010:2, 0x2011, 0x2012 (positions, counter, CRC),
               TPDO1 0x2000:1, 0x2000:2, 0x2001 (positions, cycle and status nibbles),
               TPDO2 0x2020:1..5 every 100th SYNC (node status): the firmware's
               own defaults, so the run is the one before this step existed;
    standard   RPDO1 0x607A, 0x687A (targets, INTEGER32 increments of 5e-7 rad),
               TPDO1 0x6064, 0x6864 (position actual values), TPDO2 0x6041,
               0x6841 (statuswords), both TPDOs at every SYNC;
    and in both RPDO2 0x6040, 0x6840 (the controlwords the end of a run sends);
  0x6060 = 0x6860 = 8   cyclic synchronous position on both axes;
and then reads 0x60C2:1/2 and 0x68C2:1/2 (each axis's interpolation period,
value x 10^index s, const on this node: derived from its Ts) and checks
they are the plan's Ts, and reads the gains the node runs, 0x2030 Kp, 0x2031
Kv, 0x2032 Ts (REAL32), and checks they are the plan's cell's: a plan made
for other gains is refused (its servo model, and so its compensation and
the run's acceptance, would be another servo's).

Every write is confirmed by the node; an abort or a silence stops the upload
before any SYNC with ConfigError naming the node, the object (index:sub and
its name in proto/cocontour.eds), the value and the abort code with its
CiA 301 meaning.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Callable

from ..core.errors import BusError
from ..link import cia402, eds as eds_file, proto
from ..link.port import BusLike, Clock
from .collector import ROBOTS
from .options import DEFAULT_HOST_TIMEOUT_MS, PDO_MODES

SYNC_OVERFLOW = proto.SYNC_COUNTER_MAX      # the host's SYNC counter runs 1..240
NODE_HEARTBEAT_MS = 100                     # what DEFAULT_NODE_TIMEOUT_S (two periods) rests on
MODE_CSP = 8
COB_NOT_VALID = 0x80000000
COB_NO_RTR = 0x40000000
RPDO1_COMM, RPDO2_COMM, TPDO1_COMM, TPDO2_COMM = 0x1400, 0x1401, 0x1800, 0x1801
MAPPING_OFFSET = 0x200                      # 0x1400 -> 0x1600, 0x1800 -> 0x1A00
STATUS_PERIOD_SYNCS = 100                   # the protected TPDO2, every 100th SYNC
IP_PERIODS = (0x60C2, 0x68C2)               # interpolation time period of axis 1 and axis 2 (read, const here)
GAIN_OBJECTS = ((0x2030, "Kp", "1/s", "--kp"), (0x2031, "Kv", "1/s", "--kv"), (0x2032, "Ts", "s", "--ts-us"))
GAIN_RTOL = 1e-6                            # REAL32 carries about 7 significant digits


def map_entry(index: int, sub: int, bits: int) -> int:
    """A PDO mapping entry: index << 16 | sub << 8 | length in bits."""
    return index << 16 | sub << 8 | bits


@dataclass(frozen=True)
class Pdo:
    comm: int                    # 0x1400.. / 0x1800..
    cob_base: int                # its COB-ID without the node id
    entries: tuple[int, ...]
    trans_type: int

    @property
    def tpdo(self) -> bool:
        return self.comm >= TPDO1_COMM


RPDO2 = Pdo(RPDO2_COMM, 0x300, (map_entry(0x6040, 0, 16), map_entry(0x6840, 0, 16)), 255)
PDO_LAYOUTS: dict[str, tuple[Pdo, ...]] = {
    "protected": (
        Pdo(RPDO1_COMM, proto.RPDO1_BASE, (map_entry(0x2010, 1, 24), map_entry(0x2010, 2, 24),
                                           map_entry(0x2011, 0, 8), map_entry(0x2012, 0, 8)), 1),
        RPDO2,
        Pdo(TPDO1_COMM, proto.TPDO1_BASE, (map_entry(0x2000, 1, 24), map_entry(0x2000, 2, 24),
                                           map_entry(0x2001, 0, 8)), 1),
        Pdo(TPDO2_COMM, proto.TPDO2_BASE, tuple(map_entry(0x2020, s, 8 if s <= 2 else 16) for s in range(1, 6)),
            STATUS_PERIOD_SYNCS),
    ),
    "standard": (
        Pdo(RPDO1_COMM, proto.RPDO1_BASE, (map_entry(0x607A, 0, 32), map_entry(0x687A, 0, 32)), 1),
        RPDO2,
        Pdo(TPDO1_COMM, proto.TPDO1_BASE, (map_entry(0x6064, 0, 32), map_entry(0x6864, 0, 32)), 1),
        Pdo(TPDO2_COMM, proto.TPDO2_BASE, (map_entry(0x6041, 0, 16), map_entry(0x6841, 0, 16)), 1),
    ),
}


@dataclass(frozen=True)
class Write:
    index: int
    sub: int
    value: int


class ConfigError(BusError):
    """A node refused (or did not answer) a write of the configuration, or does not run at the plan's Ts."""

    def __init__(self, message: str, node: int) -> None:
        super().__init__(message)
        self.node = node


def pdo_writes(pdo: Pdo, node: int) -> list[Write]:
    """The CiA 301 procedure for one PDO of a node."""
    cob = pdo.cob_base + node | (COB_NO_RTR if pdo.tpdo else 0)
    mapping = pdo.comm + MAPPING_OFFSET
    out = [Write(pdo.comm, 1, cob | COB_NOT_VALID), Write(mapping, 0, 0)]
    out += [Write(mapping, i, e) for i, e in enumerate(pdo.entries, start=1)]
    out += [Write(mapping, 0, len(pdo.entries)), Write(pdo.comm, 2, pdo.trans_type), Write(pdo.comm, 1, cob)]
    return out


def writes(node: int, mode: str, ts_us: int, host_timeout_ms: int = DEFAULT_HOST_TIMEOUT_MS) -> list[Write]:
    """Every SDO write of one node's configuration, in order (the module docstring)."""
    if mode not in PDO_LAYOUTS:
        raise ValueError(f"PDO mode {mode!r}: one of {', '.join(PDO_MODES)}")
    out = [Write(0x1006, 0, 0), Write(0x1019, 0, SYNC_OVERFLOW), Write(0x1006, 0, ts_us),
           Write(0x1017, 0, NODE_HEARTBEAT_MS),
           Write(0x1016, 1, proto.HOST_NODE_ID << 16 | host_timeout_ms)]
    for pdo in PDO_LAYOUTS[mode]:
        out += pdo_writes(pdo, node)
    return out + [Write(0x6060, 0, MODE_CSP), Write(0x6860, 0, MODE_CSP)]


def _value_text(value: int, size: int) -> str:
    return f"{value} (0x{value % (1 << 8 * size):0{2 * size}X})"


def _hint(w: Write, code: int | None) -> str:
    if w.index == 0x1006 and w.value and code == 0x06090030:
        return ("the node runs at another cycle period than the plan's Ts (its --ts-us); start it with "
                f"--ts-us {w.value} or plan with the node's Ts")
    if code == 0x06040041 or code == 0x06040043:
        return "the firmware does not accept this PDO mapping; use --pdo protected, or a firmware that maps it"
    if code == 0x06020000 or code == 0x06090011:
        return "the node lacks this object: is it a cocontour node of this checkout (proto/cocontour.eds)?"
    return "check the node's firmware and its options against proto/cocontour.eds"


def label(node: int, slot: int | None) -> str:
    return f"node {node}" + (f" (robot {ROBOTS[slot]})" if slot is not None else "")


def configure_node(bus: BusLike, node: int, mode: str, ts_s: float,
                   host_timeout_ms: int = DEFAULT_HOST_TIMEOUT_MS, slot: int | None = None,
                   timeout_s: float = cia402.DEFAULT_TIMEOUT_S,
                   on_other: Callable[[int, bytes], Any] | None = None,
                   clock: Clock | None = None, gains: tuple[float, float, float] | None = None) -> int:
    """Write one node's configuration (see the module docstring); return how many writes.
    gains (Kp, Kv, Ts) of the plan's cell: checked against the node's 0x2030..0x2032.

    ConfigError on the first write the node refuses or leaves unanswered, or
    when its 0x60C2 is not the plan's Ts.
    """
    eds = eds_file.load()
    ts_us = round(ts_s * 1e6)
    who = label(node, slot)
    todo = writes(node, mode, ts_us, host_timeout_ms)
    for w in todo:
        entry = eds.entry(w.index, w.sub)
        what = (f"{who}: SDO write of 0x{w.index:04X}:{w.sub} ({entry.name}) = "
                f"{_value_text(w.value, entry.size)} for --pdo {mode}")
        try:
            cia402.write(bus, node, w.index, w.value, entry.size, sub=w.sub, timeout_s=timeout_s,
                         on_other=on_other, clock=clock)
        except cia402.SdoError as err:
            meaning = cia402.ABORT_MEANING.get(err.code, "an abort code CiA 301 does not define")
            raise ConfigError(f"{what} aborted with 0x{err.code:08X} ({meaning}): {_hint(w, err.code)}; "
                              "no SYNC was sent", node) from err
        except cia402.SdoTimeout as err:
            raise ConfigError(f"{what}: no answer within {timeout_s:g} s; is {who} running and not stopped? "
                              "No SYNC was sent", node) from err
    for index in IP_PERIODS:                     # both axes' interpolation time period
        value = cia402.read(bus, node, index, 1, timeout_s=timeout_s, on_other=on_other, clock=clock)
        exponent = cia402.read(bus, node, index, 2, signed=True, timeout_s=timeout_s, on_other=on_other,
                               clock=clock)
        period = value * 10.0 ** exponent
        if not math.isclose(period, ts_s, rel_tol=1e-9, abs_tol=1e-12):
            raise ConfigError(
                f"{who}: its interpolation time period 0x{index:04X} ({eds.name(index, 1)} {value}, "
                f"{eds.name(index, 2)} {exponent}) is {period:g} s, not the plan's Ts = {ts_s:g} s: the node "
                f"cannot interpolate this plan exactly; start it with --ts-us {ts_us}. No SYNC was sent", node)
    if gains is not None:
        check_gains(bus, node, who, gains, timeout_s, on_other, clock)
    return len(todo)


def real32(raw: int) -> float:
    """The value of a REAL32 object read as its 4 bytes (little-endian, IEEE 754 single)."""
    return float(struct.unpack("<f", (raw & 0xFFFFFFFF).to_bytes(4, "little"))[0])


def check_gains(bus: BusLike, node: int, who: str, gains: tuple[float, float, float], timeout_s: float,
                on_other: Callable[[int, bytes], Any] | None, clock: Clock | None) -> None:
    """ConfigError unless the node's Kp, Kv, Ts (0x2030..0x2032) are the plan's (kp, kv, ts_s)."""
    for (index, name, unit, option), want in zip(GAIN_OBJECTS, gains):
        got = real32(cia402.read(bus, node, index, 0, timeout_s=timeout_s, on_other=on_other, clock=clock))
        if not math.isclose(got, want, rel_tol=GAIN_RTOL):
            node_opt = f"{option} {round(want * 1e6)}" if option == "--ts-us" else f"{option} {want:g}"
            raise ConfigError(
                f"{who} runs {name} = {got:.7g} {unit} (0x{index:04X}), the plan was made for {name} = "
                f"{want:.7g} {unit} (its cell's [servo]): the run would be another servo's than the plan "
                f"expects. Start the node with {node_opt}, or plan with a cell of the node's gains. "
                "No SYNC was sent", node)


def configure_all(bus: BusLike, nodes: tuple[int, int], mode: str, ts_s: float,
                  host_timeout_ms: int = DEFAULT_HOST_TIMEOUT_MS,
                  on_other: Callable[[int, bytes], Any] | None = None,
                  clock: Clock | None = None, gains: tuple[float, float, float] | None = None) -> int:
    """configure_node for robot A's node, then robot B's; the number of writes."""
    return sum(configure_node(bus, n, mode, ts_s, host_timeout_ms, slot, on_other=on_other, clock=clock,
                              gains=gains)
               for slot, n in enumerate(nodes))
