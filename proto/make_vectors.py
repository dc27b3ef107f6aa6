#!/usr/bin/env python3
"""Generate proto/vectors.txt, the golden frames, from proto/cocontour.dbc.

Every frame is encoded from its physical values with cantools from the DBC,
then packed a second time by hand from the byte layout of proto/README.md
(int.to_bytes, no cantools), and decoded back; the script stops if the three
disagree, so the vectors check the DBC as well as the C and Python codecs.
The setpoint CRC comes from the bit-by-bit CRC-8 SAE J1850 below, itself
checked against the standard check value 0x4B over ASCII "123456789".

    python proto/make_vectors.py            # rewrite proto/vectors.txt
    python proto/make_vectors.py --check    # exit 1 if the file is stale
    python proto/make_vectors.py -o -       # print to stdout

The committed vectors.txt is the reviewed output: regenerate it only when the
protocol changes, and review the diff.
"""

from __future__ import annotations

import argparse
import sys
from decimal import Decimal
from pathlib import Path
from typing import Any

import cantools

HERE = Path(__file__).resolve().parent
DBC_PATH = HERE / "cocontour.dbc"
VECTORS_PATH = HERE / "vectors.txt"

QUANTUM = Decimal("0.0000005")          # rad per LSB of a position
RAW_MIN, RAW_MAX = -(1 << 23), (1 << 23) - 1

# Status bit -> DBC signal name; the nibble value uses bit0 = MISSED ... bit3 = FAULT.
STATUS_SIGNALS = ("Missed", "Rejected", "Limit", "Fault")


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, no reflection, final XOR 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def setpoint_crc(cob_id: int, payload7: bytes) -> int:
    """CRC of a setpoint: data id (COB-ID low byte, high byte), then bytes 0..6."""
    return crc8_j1850(bytes([cob_id & 0xFF, cob_id >> 8]) + payload7)


def rad_text(raw: int) -> str:
    """The exact decimal of raw * 5e-7 rad, 7 decimals (e.g. 0.1234565)."""
    return f"{Decimal(raw) * QUANTUM:.7f}"


def rad(raw: int) -> float:
    return float(Decimal(raw) * QUANTUM)


def le(value: int, n: int) -> bytes:
    """Two's complement little-endian of `value` in n bytes."""
    return (value & ((1 << (8 * n)) - 1)).to_bytes(n, "little")


def status_bits(nibble: int) -> dict[str, int]:
    return {name: (nibble >> i) & 1 for i, name in enumerate(STATUS_SIGNALS)}


class Generator:
    def __init__(self, db: cantools.database.can.Database) -> None:
        self.db = db
        self.lines: list[str] = []

    def comment(self, text: str = "") -> None:
        self.lines.append(f"# {text}".rstrip())

    def frame(self, kind: str, message: str, signals: dict[str, Any],
              by_hand: bytes, keys: dict[str, Any]) -> bytes:
        msg = self.db.get_message_by_name(message)
        data = msg.encode(signals, strict=True)
        if data != by_hand:
            raise SystemExit(f"make_vectors: {message} {keys}: cantools packs {data.hex()}, "
                             f"the README layout gives {by_hand.hex()}: fix the DBC")
        decoded = msg.decode(data, decode_choices=False)
        for name, value in signals.items():
            if isinstance(value, float):
                ok = abs(decoded[name] - value) < 1e-12
            else:
                ok = decoded[name] == value
            if not ok:
                raise SystemExit(f"make_vectors: {message}.{name}: encoded {value}, "
                                 f"decoded {decoded[name]}")
        fields = " ".join(f"{k}={v}" for k, v in keys.items())
        self.lines.append(f"{kind} 0x{msg.frame_id:03x} {msg.length} {data.hex()} {fields}")
        return data

    # --- one method per frame kind -------------------------------------------------

    def nmt(self, command: int, node: int) -> None:
        self.frame("nmt", "NMT", {"Command": command, "NodeId": node},
                   bytes([command, node]), {"command": command, "node": node})

    def sync(self, counter: int) -> None:
        self.frame("sync", "SYNC", {"Counter": counter}, bytes([counter]),
                   {"counter": counter})

    def emcy(self, node: int, code: int, register: int, joint: int, sync_counter: int) -> None:
        self.frame("emcy", f"EMCY_{node}",
                   {"ErrorCode": code, "ErrorRegister": register, "Joint": joint,
                    "SyncCounter": sync_counter, "Reserved": 0},
                   le(code, 2) + bytes([register, joint, sync_counter, 0, 0, 0]),
                   {"node": node, "code": code, "register": register, "joint": joint,
                    "sync_counter": sync_counter})

    def feedback(self, node: int, raw1: int, raw2: int, cycle: int, status: int) -> None:
        self.frame("feedback", f"FEEDBACK_{node}",
                   {"Joint1ActualPosition": rad(raw1), "Joint2ActualPosition": rad(raw2),
                    "Cycle": cycle, **status_bits(status)},
                   le(raw1, 3) + le(raw2, 3) + bytes([cycle | status << 4]),
                   {"node": node, "joint1_rad": rad_text(raw1), "joint2_rad": rad_text(raw2),
                    "cycle": cycle, "status": status})

    def status(self, node: int, nmt_state: int, flags: int, rejected: int, missed: int,
               last_emcy: int) -> None:
        self.frame("status", f"STATUS_{node}",
                   {"NmtState": nmt_state, **status_bits(flags & 0x0F),
                    "FlagsReserved": flags >> 4, "RejectedFrames": rejected,
                    "MissedSetpoints": missed, "LastEmcyCode": last_emcy},
                   bytes([nmt_state, flags]) + le(rejected, 2) + le(missed, 2) + le(last_emcy, 2),
                   {"node": node, "nmt_state": nmt_state, "flags": flags,
                    "rejected": rejected, "missed": missed, "last_emcy": last_emcy})

    def setpoint(self, node: int, raw1: int, raw2: int, counter: int) -> None:
        cob_id = 0x200 + node
        head = le(raw1, 3) + le(raw2, 3) + bytes([counter])
        crc = setpoint_crc(cob_id, head)
        self.frame("setpoint", f"SETPOINT_{node}",
                   {"Joint1TargetPosition": rad(raw1), "Joint2TargetPosition": rad(raw2),
                    "Counter": counter, "Crc": crc},
                   head + bytes([crc]),
                   {"node": node, "joint1_rad": rad_text(raw1), "joint2_rad": rad_text(raw2),
                    "counter": counter})

    def heartbeat(self, node: int, state: int) -> None:
        self.frame("heartbeat", f"HEARTBEAT_{node}", {"NmtState": state}, bytes([state]),
                   {"node": node, "state": state})

    def host_heartbeat(self, state: int) -> None:
        self.frame("host_heartbeat", "HOST_HEARTBEAT", {"NmtState": state}, bytes([state]),
                   {"state": state})


HEADER = """\
cocontour golden CAN frames. GENERATED by proto/make_vectors.py from
proto/cocontour.dbc: do not edit by hand; regenerate and review the diff.
Checked by firmware/tests (C) and tests/test_proto.py (Python).

Format: blank lines are absent; a line starting with '#' is a comment; every
other line is one frame, fields separated by single spaces:
  <frame> <cob-id> <dlc> <data> <key>=<value> ...
  frame   nmt sync emcy feedback status setpoint heartbeat host_heartbeat
  cob-id  hexadecimal with 0x prefix, lowercase (0x201)
  dlc     decimal, the number of data bytes
  data    2*dlc lowercase hex digits, byte 0 first, no spaces
  value   integers in decimal; positions (*_rad) are exact multiples of
          5e-7 rad written with 7 decimals (decode: round(value / 5e-7))
Keys per frame (in this order):
  nmt            command node                 (node 0 = all nodes)
  sync           counter
  emcy           node code register joint sync_counter   (joint 255 = node)
  feedback       node joint1_rad joint2_rad cycle status
  status         node nmt_state flags rejected missed last_emcy
  setpoint       node joint1_rad joint2_rad counter      (byte 7 is the CRC)
  heartbeat      node state
  host_heartbeat state
feedback status is the high nibble of byte 6 as 0..15: bit0 MISSED,
bit1 REJECTED, bit2 LIMIT, bit3 FAULT; status flags uses the same bits.
Setpoint CRC: CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF, check
0x4B over ASCII 123456789) over COB-ID low byte, COB-ID high byte, bytes 0..6."""


def generate(db: cantools.database.can.Database) -> str:
    g = Generator(db)
    for line in HEADER.splitlines():
        g.comment(line)

    g.comment()
    g.comment("NMT: 1 start, 2 stop, 128 enter pre-operational, 129 reset node, "
              "130 reset communication")
    g.nmt(1, 1)
    g.nmt(1, 2)
    g.nmt(1, 0)
    g.nmt(2, 1)
    g.nmt(2, 2)
    g.nmt(128, 0)
    g.nmt(129, 1)
    g.nmt(130, 2)

    g.comment()
    g.comment("SYNC: counter 1..240, then 1 again")
    for counter in (1, 2, 15, 16, 17, 239, 240):
        g.sync(counter)

    g.comment()
    g.comment("RPDO1 setpoints: zero, one quantum, 0.1234565, both range ends "
              "(-4.1943040 / +4.1943035), counters 1 and 240, node 2")
    g.setpoint(1, 0, 0, 1)
    g.setpoint(1, 1, -1, 2)
    g.setpoint(1, 246913, -246913, 3)
    g.setpoint(1, RAW_MAX, RAW_MIN, 240)
    g.setpoint(1, RAW_MIN, RAW_MAX, 1)
    g.setpoint(1, 3141593, -1570796, 120)
    g.setpoint(2, 0, 0, 1)
    g.setpoint(2, 1, -1, 2)
    g.setpoint(2, 246913, -246913, 3)
    g.setpoint(2, RAW_MAX, RAW_MIN, 240)
    g.setpoint(2, RAW_MIN, RAW_MAX, 1)
    g.setpoint(2, -2468024, 1357911, 16)
    g.comment("the same positions and counter on both nodes give different CRCs "
              "(the COB-ID is in the CRC):")
    g.setpoint(1, 2000000, 1000000, 7)
    g.setpoint(2, 2000000, 1000000, 7)

    g.comment()
    g.comment("TPDO1 feedback: every status bit alone, all four, cycles 0..15, "
              "range ends, node 2")
    g.feedback(1, 0, 0, 1, 0)
    g.feedback(1, 246913, -246913, 2, 1)
    g.feedback(1, -1, 1, 3, 2)
    g.feedback(1, 1000000, -3000000, 4, 4)
    g.feedback(1, 2999999, 8000000, 5, 8)
    g.feedback(1, RAW_MAX, RAW_MIN, 0, 15)
    g.feedback(1, RAW_MIN, RAW_MAX, 15, 0)
    g.feedback(2, 0, 0, 1, 0)
    g.feedback(2, RAW_MIN, RAW_MAX, 0, 1)
    g.feedback(2, RAW_MAX, RAW_MIN, 15, 2)
    g.feedback(2, 123457, -7654321, 8, 4)
    g.feedback(2, -2468024, 1357911, 9, 8)
    g.feedback(2, 5, -5, 10, 15)
    g.feedback(2, 4194304, -4194304, 7, 3)

    g.comment()
    g.comment("TPDO2 status: NMT states 5 operational, 127 pre-operational, 4 stopped; "
              "saturated counters 65535")
    g.status(1, 5, 0, 0, 0, 0)
    g.status(1, 5, 1, 0, 3, 0)
    g.status(1, 5, 2, 1, 0, 0)
    g.status(1, 5, 4, 2, 0, 0x8250)
    g.status(1, 5, 8, 0, 100, 0x8130)
    g.status(1, 127, 15, 65535, 65535, 0xFFFF)
    g.status(2, 5, 0, 0, 0, 0)
    g.status(2, 4, 8, 300, 12, 0x8130)
    g.status(2, 127, 3, 256, 513, 0x8210)

    g.comment()
    g.comment("EMCY: code 33072 = 0x8130 heartbeat error, 33360 = 0x8250 RPDO timeout, "
              "33296 = 0x8210 PDO length error, 0 = error reset")
    g.emcy(1, 0x8130, 0x11, 255, 17)
    g.emcy(1, 0x0000, 0x00, 255, 18)
    g.emcy(1, 0x8250, 0x11, 0, 240)
    g.emcy(2, 0x8210, 0x11, 1, 1)
    g.emcy(2, 0xFF01, 0x81, 255, 0)

    g.comment()
    g.comment("heartbeats: 0 boot-up, 4 stopped, 5 operational, 127 pre-operational")
    g.heartbeat(1, 0)
    g.heartbeat(1, 127)
    g.heartbeat(1, 5)
    g.heartbeat(1, 4)
    g.heartbeat(2, 0)
    g.heartbeat(2, 127)
    g.heartbeat(2, 5)
    g.heartbeat(2, 4)
    g.host_heartbeat(5)
    return "\n".join(g.lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(VECTORS_PATH),
                        help="file to write, '-' for stdout (default: %(default)s)")
    parser.add_argument("--check", action="store_true",
                        help="do not write; exit 1 if the output file differs")
    args = parser.parse_args(argv)

    check = crc8_j1850(b"123456789")
    if check != 0x4B:
        print(f"make_vectors: error: CRC-8 J1850 check value is 0x{check:02X}, "
              "expected 0x4B", file=sys.stderr)
        return 1
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    text = generate(db)

    if args.check:
        try:
            old = Path(args.output).read_text(encoding="ascii")
        except OSError as err:
            print(f"make_vectors: error: cannot read {args.output}: {err}", file=sys.stderr)
            return 1
        if old != text:
            print(f"make_vectors: {args.output} is stale: run python proto/make_vectors.py "
                  "and review the diff", file=sys.stderr)
            return 1
        return 0
    if args.output == "-":
        sys.stdout.write(text)
        return 0
    out = Path(args.output)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(text, encoding="ascii")
    tmp.replace(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
