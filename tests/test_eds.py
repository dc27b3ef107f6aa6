"""proto/cocontour.eds against the rules of CiA 306 and against the firmware's
object dictionary (the table of firmware/src/od.c), so that neither can drift.

CiA 306 (EDS 4.0): every object is a section [IIII] or [IIIIsubS]; a VAR
(ObjectType 0x7) has a DataType of four hex digits naming a CiA 301 type, an
AccessType of ro, wo, rw, rwr, rww or const, and PDOMapping 0 or 1 (1 only
when the access lets a PDO read or write it); a DefaultValue is an integer
(decimal, 0x hex, or $NODEID+ one) within its type's range, or for REAL32 a
decimal number a 32-bit float holds exactly; an ARRAY or
RECORD (0x8, 0x9) says its SubNumber; the object lists [MandatoryObjects]
(0x1000, 0x1001, 0x1018), [OptionalObjects] (other 0x1000-0x1FFF and
0x6000-0x9FFF) and [ManufacturerObjects] (0x2000-0x5FFF) count their
entries and together name exactly the objects present.

The firmware side is read from the source, independently of how od.c reads
it: its table rows `{index, sub, type, access, var, joint, pdo, value}`, the
two PDO macros, and axis 2 as axis 1's 0x6000 objects + 0x800. The C test
firmware/tests/test_od.c reads every EDS object through the SDO server and
compares the value; this test compares the declarations, and the servo
model objects 0x2030..0x2032 with the defaults of node.c.
"""

from __future__ import annotations

import configparser
import math
import re
import struct
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EDS = REPO / "proto" / "cocontour.eds"
OD_C = REPO / "firmware" / "src" / "od.c"
NODE_C = REPO / "firmware" / "src" / "node.c"

# CiA 301 data types: size in bits (VISIBLE_STRING: none) and integer range.
TYPES = {
    0x0001: ("BOOLEAN", 1, 0, 1),
    0x0002: ("INTEGER8", 8, -(1 << 7), (1 << 7) - 1),
    0x0003: ("INTEGER16", 16, -(1 << 15), (1 << 15) - 1),
    0x0004: ("INTEGER32", 32, -(1 << 31), (1 << 31) - 1),
    0x0005: ("UNSIGNED8", 8, 0, (1 << 8) - 1),
    0x0006: ("UNSIGNED16", 16, 0, (1 << 16) - 1),
    0x0007: ("UNSIGNED32", 32, 0, (1 << 32) - 1),
    0x0008: ("REAL32", 32, None, None),
    0x0009: ("VISIBLE_STRING", None, None, None),
    0x0010: ("INTEGER24", 24, -(1 << 23), (1 << 23) - 1),
    0x0016: ("UNSIGNED24", 24, 0, (1 << 24) - 1),
}
ACCESS = {"ro", "wo", "rw", "rwr", "rww", "const"}
# A PDO reads what can be read, writes what can be written (CiA 306 4.6.3).
TPDO_ACCESS = {"ro", "rw", "rwr"}
RPDO_ACCESS = {"rw", "rww", "wo"}
# AccessType is the SDO access; CiA 306 has no value for an object that only an RPDO
# writes (rww and wo say an SDO may write it). The protected setpoint 0x2010..0x2012
# is such an object (od.c's A_RPDO): `ro` with PDOMapping=1, mapped by the default
# RPDO1, is how the EDS says it (README, "CANopen"), and only these may be `ro` in an RPDO.
OD_ACCESS = {"A_RO": "ro", "A_CONST": "const", "A_RW": "rw", "A_RPDO": "ro"}
OD_TYPES = {"OD_INTEGER8": 0x02, "OD_INTEGER16": 0x03, "OD_INTEGER32": 0x04,
            "OD_UNSIGNED8": 0x05, "OD_UNSIGNED16": 0x06, "OD_UNSIGNED32": 0x07,
            "OD_REAL32": 0x08, "OD_VISIBLE_STRING": 0x09, "OD_INTEGER24": 0x10}
SECTION = re.compile(r"^([0-9A-F]{4})(?:sub([0-9A-F]+))?$", re.IGNORECASE)


def load_eds() -> configparser.ConfigParser:
    eds = configparser.ConfigParser(interpolation=None, strict=True)
    eds.optionxform = str  # keys as written
    eds.read(EDS, encoding="ascii")
    return eds


def objects(eds):
    """{(index, sub): section} for every VAR; sub None for a top-level VAR."""
    out = {}
    for name in eds.sections():
        m = SECTION.match(name)
        if not m or eds[name].get("ObjectType", "0x7").lower() not in ("0x7", "7"):
            continue
        index = int(m.group(1), 16)
        sub = int(m.group(2), 16) if m.group(2) is not None else 0
        out[(index, sub)] = eds[name]
    return out


def top_level(eds) -> set[int]:
    return {int(m.group(1), 16) for n in eds.sections() if (m := SECTION.match(n)) and not m.group(2)}


def as_real32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def parse_int(text: str, node_id: int = 1) -> int:
    text = text.strip().replace(" ", "")
    if "$NODEID" in text.upper():
        return int(re.sub(r"\+?\$NODEID\+?", "", text, flags=re.IGNORECASE), 0) + node_id
    return int(text, 0)


# --- CiA 306 --------------------------------------------------------------------------

def test_every_var_has_a_valid_type_access_mapping_and_default():
    eds = load_eds()
    checked = 0
    for (index, sub), sec in objects(eds).items():
        where = f"0x{index:04X}:{sub}"
        assert sec.get("ParameterName"), where
        dt = sec["DataType"]
        assert re.fullmatch(r"0x[0-9A-F]{4}", dt), f"{where}: DataType {dt}"
        assert int(dt, 16) in TYPES, f"{where}: unknown DataType {dt}"
        access = sec["AccessType"]
        assert access in ACCESS, f"{where}: AccessType {access}"
        mapping = sec.get("PDOMapping", "0")
        assert mapping in ("0", "1"), f"{where}: PDOMapping {mapping}"
        if mapping == "1":
            assert access in TPDO_ACCESS | RPDO_ACCESS, f"{where}: {access} cannot be mapped"
        if "DefaultValue" in sec:
            name, _, lo, hi = TYPES[int(dt, 16)]
            if lo is not None:
                default = sec["DefaultValue"]
                assert re.fullmatch(r"(\$NODEID\+)?(-?\d+|0x[0-9A-F]+)", default), \
                    f"{where}: DefaultValue {default}"
                v = parse_int(default)
                assert lo <= v <= hi, f"{where}: {v} outside {name}"
            elif name == "REAL32":
                v = float(sec["DefaultValue"])
                assert math.isfinite(v) and as_real32(v) == v, f"{where}: {v} is no REAL32"
        checked += 1
    assert checked >= 100


def test_arrays_and_records_say_their_sub_number():
    eds = load_eds()
    for name in eds.sections():
        m = SECTION.match(name)
        if not m or m.group(2):
            continue
        ot = eds[name]["ObjectType"].lower()
        assert ot in ("0x7", "0x8", "0x9"), name
        subs = [s for s in eds.sections() if s.upper().startswith(name.upper() + "SUB")]
        if ot == "0x7":
            assert not subs, name
        else:
            assert int(eds[name]["SubNumber"], 0) == len(subs), name
            assert f"{name}sub0" in subs, name
            count = parse_int(eds[f"{name}sub0"]["DefaultValue"])
            assert count <= len(subs) - 1 or name[:2] in ("16", "1A"), name


def test_object_lists_name_exactly_the_objects_present():
    eds = load_eds()
    lists = {}
    for key in ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects"):
        sec = eds[key]
        n = int(sec["SupportedObjects"], 0)
        assert sorted(k for k in sec if k != "SupportedObjects") == sorted(str(i) for i in range(1, n + 1)), key
        lists[key] = [int(sec[str(i)], 0) for i in range(1, n + 1)]
        assert len(set(lists[key])) == n, f"{key}: an object twice"
    assert set(lists["MandatoryObjects"]) == {0x1000, 0x1001, 0x1018}
    assert all(0x2000 <= i <= 0x5FFF for i in lists["ManufacturerObjects"])
    assert all(i < 0x2000 or i >= 0x6000 for i in lists["OptionalObjects"])
    named = set().union(*map(set, lists.values()))
    assert named == top_level(eds)
    assert sum(map(len, lists.values())) == len(named)


def test_device_info_matches_the_pdos():
    eds = load_eds()
    info = eds["DeviceInfo"]
    present = top_level(eds)
    assert int(info["NrOfRXPDO"]) == len([i for i in present if 0x1400 <= i < 0x1600])
    assert int(info["NrOfTXPDO"]) == len([i for i in present if 0x1800 <= i < 0x1A00])
    dynamic = all(objects(eds)[(i, 0)]["AccessType"] == "rw"
                  for i in present if 0x1600 <= i < 0x1800 or 0x1A00 <= i < 0x1C00)
    assert (int(info["Granularity"]) > 0) == dynamic  # 0 = mapping cannot be changed


def test_default_pdo_mappings_map_mappable_objects_of_their_length():
    eds = load_eds()
    objs = objects(eds)
    for mapping in sorted(i for i in top_level(eds) if 0x1600 <= i < 0x1800 or 0x1A00 <= i < 0x1C00):
        rpdo = mapping < 0x1800
        count = parse_int(objs[(mapping, 0)]["DefaultValue"])
        bits = 0
        for s in range(1, count + 1):
            entry = parse_int(objs[(mapping, s)]["DefaultValue"])
            index, sub, length = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
            target = objs[(index, sub)]
            assert target["PDOMapping"] == "1", f"0x{mapping:04X}:{s}"
            if rpdo and (index, sub) in rpdo_only_objects():
                assert target["AccessType"] == "ro", f"0x{mapping:04X}:{s}"
            else:
                assert target["AccessType"] in (RPDO_ACCESS if rpdo else TPDO_ACCESS), f"0x{mapping:04X}:{s}"
            assert TYPES[int(target["DataType"], 16)][1] == length, f"0x{mapping:04X}:{s}"
            bits += length
        assert bits <= 64
        cob = parse_int(objs[(mapping - 0x200, 1)]["DefaultValue"])
        if not rpdo:
            assert cob & (1 << 30), f"0x{mapping - 0x200:04X}: RTR is not answered (bit 30)"


# --- the firmware's dictionary --------------------------------------------------------

def firmware_table() -> dict[tuple[int, int], tuple[int, str, bool]]:
    """{(index, sub): (data type, access, mappable)} from od.c's table."""
    src = OD_C.read_text()
    body = src[src.index("static const od_entry_t od_table[] = {"):]
    body = body[:body.index("};")]
    rows: dict[tuple[int, int], tuple[int, str, bool]] = {}
    order = [int(m.group(1), 16) for m in re.finditer(r"(?:\{|PDO_COMM\(|PDO_MAPPING\()(0x[0-9A-F]{4})", body)]
    assert order == sorted(order), "od.c's table must be in ascending index order (lookup() bisects it)"
    row = re.compile(r"\{(0x[0-9A-F]{4}),\s*(\d+),\s*(OD_\w+),\s*(A_\w+),\s*\w+,\s*[^,]+,\s*(P_\w+),")
    for m in row.finditer(body):
        index, sub = int(m.group(1), 16), int(m.group(2))
        rows[(index, sub)] = (OD_TYPES[m.group(3)], OD_ACCESS[m.group(4)], m.group(5) != "P_NO")
    for m in re.finditer(r"PDO_COMM\((0x[0-9A-F]{4}),", body):
        i = int(m.group(1), 16)
        rows[(i, 0)] = (0x05, "const", False)
        rows[(i, 1)] = (0x07, "rw", False)
        rows[(i, 2)] = (0x05, "rw", False)
    for m in re.finditer(r"PDO_MAPPING\((0x[0-9A-F]{4}),", body):
        i = int(m.group(1), 16)
        rows[(i, 0)] = (0x05, "rw", False)
        for s in range(1, 9):
            rows[(i, s)] = (0x07, "rw", False)
    for (index, sub), v in list(rows.items()):
        if 0x6000 <= index < 0x6800:
            rows[(index + 0x800, sub)] = v
    return rows


def rpdo_only_objects() -> set[tuple[int, int]]:
    """The entries od.c declares A_RPDO: read-only by SDO, written by the protected RPDO1."""
    src = OD_C.read_text()
    return {(int(m.group(1), 16), int(m.group(2)))
            for m in re.finditer(r"\{(0x[0-9A-F]{4}),\s*(\d+),\s*OD_\w+,\s*A_RPDO,", src)}


def test_the_protected_setpoint_is_sdo_read_only_and_mapped_by_rpdo1_only():
    """0x2010:1/2, 0x2011, 0x2012: `ro`, PDOMapping=1, in the default RPDO1 (0x1600) and in
    no TPDO. That the node refuses their SDO write as read-only (0x06010002), reads them,
    and refuses them in a TPDO (0x06040041) is checked on the node: firmware/tests/test_od.c
    writes every `ro` object of this EDS, tests/test_canopen_vcan.py over vcan."""
    only = rpdo_only_objects()
    assert only == {(0x2010, 1), (0x2010, 2), (0x2011, 0), (0x2012, 0)}
    eds = load_eds()
    objs = objects(eds)
    for key in only:
        sec = objs[key]
        assert (sec["AccessType"], sec["PDOMapping"]) == ("ro", "1"), key
    mapped = {}
    for mapping in sorted(i for i in top_level(eds) if 0x1600 <= i < 0x1800 or 0x1A00 <= i < 0x1C00):
        for s in range(1, parse_int(objs[(mapping, 0)]["DefaultValue"]) + 1):
            entry = parse_int(objs[(mapping, s)]["DefaultValue"])
            mapped.setdefault((entry >> 16, (entry >> 8) & 0xFF), set()).add(mapping)
    for key in only:
        assert mapped.get(key) == {0x1600}, (key, mapped.get(key))


def test_the_eds_declares_exactly_the_firmware_objects():
    table = firmware_table()
    assert len(table) >= 100
    eds = {k: (int(s["DataType"], 16), s["AccessType"], s.get("PDOMapping", "0") == "1")
           for k, s in objects(load_eds()).items()}
    assert set(eds) == set(table), (sorted(set(eds) - set(table)), sorted(set(table) - set(eds)))
    for key in sorted(table):
        assert eds[key] == table[key], f"0x{key[0]:04X}:{key[1]}: EDS {eds[key]}, od.c {table[key]}"


@pytest.mark.parametrize("index,access", [(0x607A, "rw"), (0x687A, "rw"), (0x1006, "rw"),
                                          (0x1019, "rw"), (0x1600, "rw"), (0x1A00, "rw")])
def test_the_csp_objects_are_writable(index, access):
    objs = objects(load_eds())
    assert objs[(index, 0)]["AccessType"] == access
    if index in (0x607A, 0x687A):
        assert objs[(index, 0)]["PDOMapping"] == "1"
    assert objs[(0x1016, 1)]["AccessType"] == "rw"


def test_the_servo_objects_are_the_firmwares_default_model():
    """0x2030..0x2032, REAL32 read-only: Kp, Kv (1/s) and Ts (s) of node_config_default()."""
    src = NODE_C.read_text()
    body = src[src.index("void node_config_default("):]
    body = body[:body.index("\n}\n")]
    kp = float(re.search(r"->kp_per_s = ([0-9.eE+-]+);", body).group(1))
    kv = float(re.search(r"->kv_per_s = ([0-9.eE+-]+);", body).group(1))
    ts = int(re.search(r"->ts_us = (\d+);", body).group(1)) * 1e-6
    assert (kp, kv, ts) == (25.0, 150.0, 1e-3)
    objs = objects(load_eds())
    for index, want in ((0x2030, kp), (0x2031, kv), (0x2032, ts)):
        sec = objs[(index, 0)]
        assert (sec["DataType"], sec["AccessType"], sec["PDOMapping"]) == ("0x0008", "ro", "0"), hex(index)
        assert float(sec["DefaultValue"]) == as_real32(want), hex(index)
