"""proto.py against the golden vectors, the DBC and independent oracles.

Oracles: proto/vectors.txt (packed by proto/make_vectors.py both with cantools
and by hand from the README's byte layout), the published CRC-8 SAE J1850
check value and AUTOSAR's CRC library examples, and exact integer arithmetic
for the quantisation.
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cocontour.link import proto
from cocontour.core.errors import InputError

REPO = Path(__file__).resolve().parents[1]
VECTORS = REPO / "proto" / "vectors.txt"
FRAME_NAMES = {"nmt", "sync", "emcy", "feedback", "status", "setpoint", "heartbeat", "host_heartbeat"}
KEYS = {
    "nmt": ["command", "node"],
    "sync": ["counter"],
    "emcy": ["node", "code", "register", "joint", "sync_counter"],
    "feedback": ["node", "joint1_rad", "joint2_rad", "cycle", "status"],
    "status": ["node", "nmt_state", "flags", "rejected", "missed", "last_emcy"],
    "setpoint": ["node", "joint1_rad", "joint2_rad", "counter"],
    "heartbeat": ["node", "state"],
    "host_heartbeat": ["state"],
}


def raw_of(text: str) -> int:
    """Exact raw integer of a position written in the vectors (a multiple of 5e-7)."""
    q = Fraction(text) / Fraction(5, 10**7)
    assert q.denominator == 1, f"{text} is not a multiple of 5e-7"
    return int(q)


def parse_vectors() -> list[tuple[int, str, int, bytes, dict[str, str]]]:
    rows = []
    for lineno, line in enumerate(VECTORS.read_text(encoding="ascii").splitlines(), 1):
        if line.startswith("#"):
            continue
        name, cob, dlc, data, *pairs = line.split(" ")
        keys = dict(p.split("=", 1) for p in pairs)
        assert name in FRAME_NAMES, f"line {lineno}: unknown frame {name}"
        assert list(keys) == KEYS[name], f"line {lineno}: keys {list(keys)}"
        assert cob.startswith("0x")
        raw = bytes.fromhex(data)
        assert len(raw) == int(dlc), f"line {lineno}: dlc {dlc} but {len(raw)} bytes"
        rows.append((lineno, name, int(cob, 16), raw, keys))
    return rows


ROWS = parse_vectors()


def expected_frame(name: str, k: dict[str, str]) -> proto.Frame:
    i = {key: int(v) for key, v in k.items() if not key.endswith("_rad")}
    if name == "nmt":
        return proto.Nmt(i["command"], i["node"])
    if name == "sync":
        return proto.Sync(i["counter"])
    if name == "emcy":
        return proto.Emcy(i["node"], i["code"], i["register"], i["joint"], i["sync_counter"])
    if name == "feedback":
        return proto.Feedback(i["node"], raw_of(k["joint1_rad"]), raw_of(k["joint2_rad"]),
                              i["cycle"], i["status"])
    if name == "status":
        return proto.Status(i["node"], i["nmt_state"], i["flags"], i["rejected"], i["missed"],
                            i["last_emcy"])
    if name == "setpoint":
        return proto.Setpoint(i["node"], raw_of(k["joint1_rad"]), raw_of(k["joint2_rad"]),
                              i["counter"])
    if name == "heartbeat":
        return proto.Heartbeat(i["node"], i["state"])
    return proto.HostHeartbeat(i["state"])


# --- the golden vectors ------------------------------------------------------------

@pytest.mark.parametrize("lineno,name,cob,data,keys", ROWS, ids=[f"line{r[0]}-{r[1]}" for r in ROWS])
def test_vector_encodes_to_its_bytes(lineno, name, cob, data, keys):
    assert proto.encode(expected_frame(name, keys)) == (cob, data)


@pytest.mark.parametrize("lineno,name,cob,data,keys", ROWS, ids=[f"line{r[0]}-{r[1]}" for r in ROWS])
def test_vector_decodes_to_its_values(lineno, name, cob, data, keys):
    frame = proto.decode(cob, data)
    want = expected_frame(name, keys)
    if isinstance(frame, proto.Setpoint):
        assert frame.crc == data[7] and frame.crc_ok
        frame = proto.Setpoint(frame.node, frame.joint1_raw, frame.joint2_raw, frame.counter)
    assert frame == want
    if name in ("feedback", "setpoint"):       # radians as written, to the last digit
        assert f"{frame.joint1_rad:.7f}" == keys["joint1_rad"]
        assert f"{frame.joint2_rad:.7f}" == keys["joint2_rad"]


def test_vectors_cover_the_edge_cases():
    by = {n: [r for r in ROWS if r[1] == n] for n in FRAME_NAMES}
    assert all(by[n] for n in FRAME_NAMES), "every frame kind has a vector"
    positions = {k[j] for _, n, _, _, k in ROWS if n in ("feedback", "setpoint")
                 for j in ("joint1_rad", "joint2_rad")}
    assert {"0.0000000", "-4.1943040", "4.1943035", "0.0000005", "-0.0000005"} <= positions
    assert {"1", "240"} <= {r[4]["counter"] for r in by["setpoint"]}
    assert {"1", "240"} <= {r[4]["counter"] for r in by["sync"]}
    assert {"0", "1", "2", "4", "8", "15"} <= {r[4]["status"] for r in by["feedback"]}
    assert {"1", "2", "4", "8", "15"} <= {r[4]["flags"] for r in by["status"]}
    for n in ("feedback", "status", "setpoint", "heartbeat", "emcy"):
        assert {"1", "2"} <= {r[4]["node"] for r in by[n]}, f"{n}: nodes 1 and 2"


def test_vectors_file_is_what_make_vectors_generates():
    spec = importlib.util.spec_from_file_location("make_vectors", REPO / "proto" / "make_vectors.py")
    mv = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mv)
    assert mv.generate(proto.codec().db) == VECTORS.read_text(encoding="ascii"), \
        "proto/vectors.txt is stale: run python proto/make_vectors.py and review the diff"


def test_cantools_cli_decodes_the_vectors(tmp_path):
    # A candump -L log of every vector, decoded by `cantools decode` with the DBC.
    log = tmp_path / "vectors.log"
    log.write_text("".join(f"(1700000000.{i:06d}) vcan0 {cob:03X}#{data.hex().upper()}\n"
                           for i, (_, _, cob, data, _) in enumerate(ROWS)))
    with log.open() as f:
        out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                              str(proto.DBC_PATH)], stdin=f, capture_output=True, text=True,
                             check=True).stdout.splitlines()
    assert len(out) == len(ROWS)
    for line, (_, name, _cob, _, keys) in zip(out, ROWS):
        message = line.split(" :: ")[1].split("(")[0]
        prefix = {"nmt": "NMT", "sync": "SYNC", "host_heartbeat": "HOST_HEARTBEAT"}.get(name)
        assert message == (prefix or f"{name.upper()}_{keys['node']}"), line


# --- DBC round trips ---------------------------------------------------------------

nodes = st.sampled_from([1, 2, 3, 64, 126])
raws = st.integers(proto.RAW_MIN, proto.RAW_MAX)
u8, u16 = st.integers(0, 255), st.integers(0, 65535)
counters = st.integers(1, proto.SYNC_COUNTER_MAX)
states = st.sampled_from(list(proto.NmtState))

frames = st.one_of(
    st.builds(proto.Nmt, st.sampled_from(list(proto.NmtCommand)), st.integers(0, 127)),
    st.builds(proto.Sync, counters),
    st.builds(proto.Emcy, nodes, u16, u8, st.sampled_from([0, 1, 255]), st.integers(0, 240)),
    st.builds(proto.Feedback, nodes, raws, raws, st.integers(0, 15), st.integers(0, 15)),
    st.builds(proto.Status, nodes, states, st.integers(0, 15), u16, u16, u16),
    st.builds(proto.Setpoint, nodes, raws, raws, counters),
    st.builds(proto.Heartbeat, nodes, states),
    st.builds(proto.HostHeartbeat, states),
)


@given(frames)
def test_every_frame_round_trips(frame):
    cob, data = proto.encode(frame)
    back = proto.decode(cob, data)
    if isinstance(frame, proto.Setpoint):
        assert back.crc_ok
        back = proto.Setpoint(back.node, back.joint1_raw, back.joint2_raw, back.counter)
    assert back == frame


@given(st.builds(proto.Feedback, st.sampled_from([1, 2]), raws, raws, st.integers(0, 15), st.integers(0, 15)))
def test_dbc_scaling_gives_radians(frame):
    # cantools' physical decode (factor 5e-7, unit rad) agrees with raw * 5e-7.
    cob, data = proto.encode(frame)
    msg = proto.codec().db.get_message_by_frame_id(cob)
    phys = msg.decode(data)
    assert msg.get_signal_by_name("Joint1ActualPosition").unit == "rad"
    assert phys["Joint1ActualPosition"] == pytest.approx(frame.joint1_rad, abs=1e-12)
    assert phys["Joint2ActualPosition"] == pytest.approx(frame.joint2_rad, abs=1e-12)


def test_dbc_frame_table_matches_the_readme():
    db = proto.codec().db
    table = {"NMT": (0x000, 2), "SYNC": (0x080, 1), "HOST_HEARTBEAT": (0x77F, 1)}
    for n in (1, 2):
        table |= {f"EMCY_{n}": (0x080 + n, 8), f"FEEDBACK_{n}": (0x180 + n, 7),
                  f"STATUS_{n}": (0x280 + n, 8), f"SETPOINT_{n}": (0x200 + n, 8),
                  f"HEARTBEAT_{n}": (0x700 + n, 1), f"CONTROLWORDS_{n}": (0x300 + n, 4),
                  f"SDO_REQUEST_{n}": (0x600 + n, 8), f"SDO_RESPONSE_{n}": (0x580 + n, 8)}
    assert {m.name: (m.frame_id, m.length) for m in db.messages} == table
    for m in db.messages:
        assert all(s.byte_order == "little_endian" for s in m.signals), m.name


@pytest.mark.parametrize("node", [1, 2])
def test_every_pdo_of_the_eds_is_a_dbc_message_with_the_same_layout(node):
    """The EDS (read by the canopen library) and the DBC describe the same PDO frames.

    For RPDO1/2 and TPDO1/2: the DBC message with the EDS's COB-ID for this
    node is as long as the mapped objects, and its signals tile exactly the
    bit ranges of the mapped objects (a signal may split one, as the cycle and
    status nibbles split TPDO1's byte 6, but never straddles two).
    """
    import canopen

    od = canopen.import_od(str(REPO / "proto" / "cocontour.eds"), node_id=node)
    db = proto.codec().db
    for comm in (0x1400, 0x1401, 0x1800, 0x1801):
        cob = od[comm][1].default & 0x7FF
        mapping = od[comm + 0x200]
        lengths = [mapping[i].default & 0xFF for i in range(1, mapping[0].default + 1)]
        msg = db.get_message_by_frame_id(cob)
        assert msg.length * 8 == sum(lengths), (hex(comm), msg.name)
        edges = {sum(lengths[:i]) for i in range(len(lengths) + 1)}
        covered = []
        for sig in sorted(msg.signals, key=lambda sg: sg.start):
            start, end = sig.start, sig.start + sig.length
            covered.append((start, end))
            inside = [e for e in edges if start < e < end]
            assert not inside, (msg.name, sig.name, "straddles two mapped objects")
        assert covered[0][0] == 0 and covered[-1][1] == msg.length * 8, msg.name
        assert all(a[1] == b[0] for a, b in zip(covered, covered[1:])), (msg.name, covered)
        assert edges <= {c[0] for c in covered} | {msg.length * 8}, (msg.name, "a mapped object not split at")


def test_unknown_cob_id_and_wrong_length():
    assert proto.decode(0x601, bytes(8)) is None          # SDO: not ours
    with pytest.raises(InputError, match="0x181 has 8 data bytes, FEEDBACK_1 has 7"):
        proto.decode(0x181, bytes(8))


def test_encode_refuses_out_of_range_fields():
    with pytest.raises(InputError, match="Counter"):
        proto.encode(proto.Sync(0))
    with pytest.raises(InputError, match="node id 128"):
        proto.encode(proto.Heartbeat(128, 5))


def test_missing_dbc_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match=r"protocol file .*nowhere\.dbc is missing"):
        proto.Codec(tmp_path / "nowhere.dbc")


def test_dbc_path_is_the_repo_proto_folder():
    assert proto.DBC_PATH == REPO / "proto" / "cocontour.dbc"


# --- CRC -----------------------------------------------------------------------------

def test_crc_check_value():
    assert proto.crc8_j1850(b"123456789") == 0x4B


@pytest.mark.parametrize("data,crc", [
    # AUTOSAR SWS CRC Library, Crc_CalculateCRC8 (SAE J1850) check values.
    ("00000000", 0x59), ("f20183", 0x37), ("0faa0055", 0x79), ("00ff5511", 0xB8),
    ("332255aabbccddeeff", 0xCB), ("926b55", 0x8C), ("ffffffff", 0x74),
])
def test_crc_autosar_examples(data, crc):
    assert proto.crc8_j1850(bytes.fromhex(data)) == crc


def bitwise_crc(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


@given(st.binary(max_size=16))
def test_table_crc_equals_bitwise_crc(data):
    assert proto.crc8_j1850(data) == bitwise_crc(data)


def test_setpoint_crc_covers_the_cob_id_first():
    cob, data = proto.encode(proto.Setpoint(1, 2000000, 1000000, 7))
    assert data[7] == bitwise_crc(bytes([0x01, 0x02]) + data[:7])
    # The same payload on node 2's COB-ID fails the CRC.
    assert not proto.decode(0x202, data).crc_ok


@pytest.mark.parametrize("row", [r for r in ROWS if r[1] == "setpoint"], ids=lambda r: f"line{r[0]}")
def test_any_corrupted_bit_fails_the_crc(row):
    _, _, cob, data, _ = row
    for byte in range(8):
        for bit in range(8):
            bad = bytearray(data)
            bad[byte] ^= 1 << bit
            assert not proto.decode(cob, bytes(bad)).crc_ok, f"byte {byte} bit {bit}"


@given(st.integers(0, 6), st.integers(1, 255))
def test_a_corrupted_byte_changes_the_crc(byte, flip):
    _, data = proto.encode(proto.Setpoint(1, 246913, -246913, 3))
    bad = bytearray(data[:7])
    bad[byte] ^= flip
    assert proto.setpoint_crc(0x201, bytes(bad)) != data[7]


# --- quantisation ----------------------------------------------------------------------

@given(st.floats(proto.POSITION_MIN_RAD, proto.POSITION_MAX_RAD))
def test_quantisation_error_is_at_most_half_a_quantum(value):
    raw = proto.quantise(value)
    # Exact arithmetic: |raw * 5e-7 - value| <= 2.5e-7 (plus the float's own rounding).
    err = abs(Fraction(raw) * Fraction(5, 10**7) - Fraction(value))
    assert err <= Fraction(25, 10**8) + Fraction(1, 10**15)
    assert proto.RAW_MIN <= raw <= proto.RAW_MAX


@given(st.integers(proto.RAW_MIN, proto.RAW_MAX))
def test_quantisation_is_exact_on_multiples(raw):
    assert proto.quantise(raw * 5e-7) == raw


@pytest.mark.parametrize("value", [4.1943038, -4.1943043, 10.0, -math.pi * 2])
def test_out_of_range_is_refused_naming_the_joint(value):
    with pytest.raises(InputError, match=r"beta_B at sample 7 = .* rad is outside"):
        proto.quantise(value, "beta_B at sample 7")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_is_refused(value):
    with pytest.raises(InputError, match="alpha_A"):
        proto.quantise(value, "alpha_A")


def test_range_ends_round_into_range():
    assert proto.quantise(4.19430352) == proto.RAW_MAX     # rounds down to +4.1943035
    assert proto.quantise(-4.19430424) == proto.RAW_MIN


def test_quantise_array_names_column_and_sample():
    qs = [[0.1, 0.2, 0.3, 0.4]] * 5 + [[0.1, 0.2, 5.0, 0.4]]
    with pytest.raises(InputError, match=r"alpha_B at sample 5 = 5 rad"):
        proto.quantise_array(qs, ("alpha_A", "beta_A", "alpha_B", "beta_B"))
    assert proto.quantise_array([[0.1234565, -0.0000005]]).tolist() == [[246913, -1]]


# --- counters and COB-IDs --------------------------------------------------------------

def test_sync_counter_wraps_at_240_and_the_nibble_follows_k():
    assert [proto.sync_counter(k) for k in (0, 1, 239, 240, 479, 480)] == [1, 2, 240, 1, 240, 1]
    for k in range(2000):
        assert proto.feedback_cycle(proto.sync_counter(k)) == (k + 1) % 16


def test_cob_ids():
    assert (proto.feedback_cob_id(2), proto.setpoint_cob_id(1), proto.status_cob_id(2),
            proto.heartbeat_cob_id(1), proto.emcy_cob_id(2)) == (0x182, 0x201, 0x282, 0x701, 0x082)
    assert proto.codec().classify(0x77F) == (proto.HostHeartbeat, 0)
    assert proto.codec().classify(0x080) == (proto.Sync, 0)
    with pytest.raises(InputError, match="node id 0"):
        proto.setpoint_cob_id(0)


def test_frame_bits_and_the_readme_bus_load():
    per_cycle = proto.frame_bits(1) + 2 * proto.frame_bits(8) + 2 * proto.frame_bits(7)
    assert per_cycle == 585                                   # 58.5 % at 1 Mbit/s, Ts = 1 ms
    with_extras = per_cycle + (2 * proto.frame_bits(8)) / 100 + 3 * proto.frame_bits(1) / 100
    assert round(100 * with_extras / 1000, 1) == 59.0
