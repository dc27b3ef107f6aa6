"""The loaders of cell TOML, contour CSV and plan CSV against bad files, and the CLI around them.

Each loader has table-driven cases (a message that names the file, line or
key) and a property-based test (hypothesis, 1,000 generated files each)
that drives the CLI's main([...]) and checks: exit 0 or 1; on 1, stderr is
one `error: ...` line and no traceback; and when it fails no output file,
nor a temporary one, is left.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cocontour.files.cell_file import default_cell_text, load_cell
from cocontour.cli import main
from cocontour.files.contour_file import read_csv as read_contour_csv
from cocontour.core.acceptance import EXIT_NOT_ACCEPTED
from cocontour.core.errors import InputError
from cocontour.files.planio import PlanBlocks, read_plan, write_plan

PROPERTY = settings(max_examples=1000, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                           HealthCheck.data_too_large])
FAST_PLAN = ["--grid", "3", "--budget", "20"]        # a cell or contour that loads plans fast


@pytest.fixture(autouse=True, scope="module")
def no_fsync():
    """The outputs' fsync is for durability, not atomicity; 3,000 of them would only cost time."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("cocontour.files.atomic.os.fsync", lambda fd: None)
        yield


def run_cli(argv: list[str]) -> tuple[int, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(argv)
    return code, err.getvalue()


def check_outcome(code: int, err: str, folder: Path, outputs: list[str]) -> None:
    """Exit 0 with the outputs; exit 3 with the outputs of a run marked not accepted, with
    its reasons; or exit 1 with one error line and nothing written."""
    assert "Traceback" not in err
    leftovers = [p.name for p in folder.iterdir() if p.name.startswith(".") and p.name.endswith(".tmp")]
    assert leftovers == [], leftovers
    if code in (0, EXIT_NOT_ACCEPTED):
        assert all((folder / o).exists() for o in outputs)
        for o in outputs:
            if o.endswith(".json") and code == EXIT_NOT_ACCEPTED:
                meta = json.loads((folder / o).read_text())
                assert meta["accepted"] is False and meta["acceptance"]["reasons"], meta
        return
    assert code == 1, (code, err)
    lines = [line for line in err.splitlines() if not line.startswith(("plan:", "upload:"))]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert not any((folder / o).exists() for o in outputs), err


def clean(folder: Path, keep: set[str]) -> None:
    for p in folder.iterdir():
        if p.name not in keep:
            p.unlink()


# --- a small TOML writer for generated cells ---------------------------------------------------

def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_text(d: dict) -> str:
    lines = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{json.dumps(k)}]")
            lines += [f"{json.dumps(kk)} = {toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


BASE_CELL = tomllib.loads(default_cell_text())
CELL_PATHS = [(t, k) for t, table in BASE_CELL.items() for k in table] + [(t, None) for t in BASE_CELL]

bad_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 0.0, -0.0, -1, -1e-9, 1e-300, 1e300, math.nan, math.inf, -math.inf]),
    st.integers(-10, 10 ** 6),
)
scalars = st.one_of(bad_numbers, st.booleans(), st.text(max_size=4))
values = st.one_of(scalars, st.lists(scalars, max_size=5), st.lists(bad_numbers, min_size=2, max_size=2),
                   st.lists(bad_numbers, min_size=4, max_size=4), st.dictionaries(st.text(max_size=3), scalars, max_size=2))


@st.composite
def cell_files(draw) -> bytes:
    kind = draw(st.sampled_from(["mutated"] * 8 + ["text", "bytes"]))
    if kind == "text":
        return draw(st.text(max_size=200)).encode("utf-8", "surrogatepass")
    if kind == "bytes":
        return draw(st.binary(max_size=200))
    d = json.loads(json.dumps(BASE_CELL))
    for _ in range(draw(st.integers(1, 4))):
        table, key = draw(st.sampled_from(CELL_PATHS))
        op = draw(st.sampled_from(["set", "set", "del", "add"]))
        if table not in d or not isinstance(d[table], dict):
            continue
        if key is None:
            if op == "del":
                del d[table]
            elif op == "set":
                d[table] = draw(scalars)
            else:
                d[draw(st.text(min_size=1, max_size=6))] = {}
        elif op == "del":
            d[table].pop(key, None)
        elif op == "set":
            d[table][key] = draw(values)
        else:
            d[table][draw(st.text(min_size=1, max_size=6))] = draw(scalars)
    return toml_text(d).encode("utf-8", "surrogatepass")


# --- cell TOML ---------------------------------------------------------------------------

@pytest.mark.parametrize("edit, match", [
    (lambda t: "", r"table \[robot_a\] is missing"),
    (lambda t: t.replace("kv_1_s = 150.0", "kv_1_s = 0.0"), r"\[servo\]: key 'kv_1_s' must be > 0"),
    (lambda t: t.replace("ts_s = 0.001", "ts_s = -0.001"), r"\[servo\]: key 'ts_s' must be > 0"),
    (lambda t: t.replace("ts_s = 0.001", "ts_s = inf"), r"key 'ts_s' must be finite"),
    (lambda t: t.replace("ts_s = 0.001", "ts_s = 0.0012345"), r"key 'ts_s' must be a whole number of microseconds"),
    (lambda t: t.replace("ts_s = 0.001", "ts_s = 2.0"), r"key 'ts_s' must be within 1e-06 .. 1 s"),
    (lambda t: t.replace("accel_limit_rad_s2 = [0.63, 0.63]", "accel_limit_rad_s2 = [0.63, -0.63]", 1),
     r"\[robot_a\]: key 'accel_limit_rad_s2' must be > 0"),
    (lambda t: t.replace("accel_limit_rad_s2 = [0.63, 0.63]", "accel_limit_rad_s2 = [0.63, nan]", 1),
     r"\[robot_a\]: key 'accel_limit_rad_s2' must be finite"),
    (lambda t: t.replace("accel_limit_rad_s2 = [0.63, 0.63]", "accel_limit_rad_s2 = [0.63]", 1),
     r"key 'accel_limit_rad_s2' must be a list of 2 numbers"),
    (lambda t: t.replace("# vel_limit_rad_s = [1.0, 1.0]", "vel_limit_rad_s = [1.0, 0.0]"),
     r"\[robot_a\]: key 'vel_limit_rad_s' must be > 0"),
    (lambda t: t.replace("segment_factor = 50", "segment_factor = 0"), r"'segment_factor' must be a whole number >= 1"),
    (lambda t: t.replace("segment_factor = 50", ""),
     r"'segment_factor' must be a whole number >= 1 \(at most 100000\), got nothing"),
    (lambda t: t.replace("l3_m = 0.23", "l3_m = \"0.23\""), r"\[robot_a\]: key 'l3_m' must be a number"),
    (lambda t: t.replace("[servo]", "[servo]\n[servo]"), r"not valid TOML"),
    (lambda t: t.replace("meeting_point_m = [0.30, 0.30]", "meeting_point_m = [0.30, 0.30]\n"
                         "start_joints_rad = [0, 1, 0, 1]"), r"give exactly one of"),
    (lambda t: t.replace("meeting_point_m = [0.30, 0.30]", "start_joints_rad = [0, 1, 0, 1e9]"),
     r"key 'start_joints_rad' must be within"),
    (lambda t: t.replace("elbow = 1", "elbow = 0", 1), r"key 'elbow' must be 1 or -1"),
    (lambda t: t.replace("l2_m = 0.27", "l2_m = 270.0"), r"\[robot_a\]: key 'l2_m' must be within \+-10 m"),
    (lambda t: t.replace("kp_1_s = 25.0", "kp_1_s = 1e300"), r"key 'kp_1_s' must be within \+-100000 1/s"),
    (lambda t: t.replace("x_b0_m = 0.60", "x_b0_m = 0.60\n\"c\\nd\" = 1"), r"unknown key 'placement.c\\nd'"),
])
def test_bad_cells_name_the_file_and_key(tmp_path, edit, match):
    f = tmp_path / "cell.toml"
    f.write_text(edit(default_cell_text()))
    with pytest.raises(InputError) as info:
        load_cell(f)
    assert str(f) in str(info.value) and re.search(match, str(info.value)), str(info.value)


def test_a_cell_that_is_not_text_is_an_input_error(tmp_path):
    f = tmp_path / "cell.toml"
    f.write_bytes(b"\xff\xfe[robot_a]\n")
    with pytest.raises(InputError, match="not UTF-8 text"):
        load_cell(f)
    with pytest.raises(InputError, match="cannot read the cell file"):
        load_cell(tmp_path)


@PROPERTY
@given(text=cell_files())
def test_no_cell_file_gives_a_traceback_or_a_partial_plan(tmp_path, text):
    clean(tmp_path, set())
    f = tmp_path / "cell.toml"
    f.write_bytes(text)
    try:
        load_cell(f)
    except InputError as err:
        assert str(f) in str(err)
    code, err = run_cli(["plan", "--cell", str(f), "--contour", "line", "--length", "0.001", *FAST_PLAN,
                         "-o", str(tmp_path / "p.csv")])
    check_outcome(code, err, tmp_path, ["p.csv", "p.json"])


# --- contour CSV -------------------------------------------------------------------------

@pytest.mark.parametrize("text, match", [
    ("", r"the file is empty"),
    ("x,y\n", r"a contour needs at least 2 points, got 0"),
    ("x,y\n0,0\n", r"a contour needs at least 2 points, got 1"),
    ("x;y\n0;0\n1;1\n", r"line 1: the header must be 'x,y'"),
    ("x,y,z\n0,0,0\n", r"line 1: the header must be 'x,y'"),
    ("x,y\n0,0\n0.01\n", r"line 3: expected 2 columns x,y, got 1"),
    ("x,y\n0,0\n0.01,0,0\n", r"line 3: expected 2 columns x,y, got 3"),
    ("x,y\n0,0\nnan,0.01\n", r"line 3: coordinates must be finite"),
    ("x,y\n0,0\n0.01,inf\n", r"line 3: coordinates must be finite"),
    ("x,y\n0,0\n0.01,abc\n", r"line 3: not a number"),
    ("x,y\n0,0\n0.01,0\n0.01,0\n", r"line 4: repeats the previous point"),
    ("x,y\n0,0\n0.01,0\n0.01,1e-13\n", r"line 4: \(0.01, 1e-13\) is within 1e-09 m of the previous point"),
    ("x,y\n0,0\n0.01,0\n0,0\n", r"line 4: \(0.0, 0.0\) turns back on itself at line 3"),
    ("x,y\n0,0\n1e6,0\n", r"line 3: coordinates must be within"),
])
def test_bad_contours_name_the_file_and_line(tmp_path, text, match):
    f = tmp_path / "c.csv"
    f.write_text(text)
    with pytest.raises(InputError) as info:
        read_contour_csv(f)
    assert str(f) in str(info.value) and re.search(match, str(info.value)), str(info.value)


def test_a_contour_with_a_bom_and_blank_lines_reads(tmp_path):
    f = tmp_path / "c.csv"
    f.write_bytes("\ufeffx,y\n0,0\n\n0.01,0\n0.01,0.01\n".encode())
    assert read_contour_csv(f).length == pytest.approx(0.02, abs=1e-3)


coords = st.one_of(st.floats(-0.02, 0.02), st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, -0.0, 1e-13, 5e-324, math.nan, math.inf, 1e300]))
csv_cells = st.one_of(coords.map(repr), st.text(max_size=4), st.sampled_from(["", " ", "1e", "0x1", "1_0", "nan"]))


@st.composite
def contour_files(draw) -> bytes:
    kind = draw(st.sampled_from(["rows"] * 8 + ["text", "bytes"]))
    if kind == "text":
        return draw(st.text(max_size=200)).encode("utf-8", "surrogatepass")
    if kind == "bytes":
        return draw(st.binary(max_size=200))
    header = draw(st.sampled_from(["x,y"] * 6 + ["y,x", "x", "x,y,z", "X,Y", "\ufeffx,y", " x , y ", ""]))
    lines = [header]
    pts = [(0.0, 0.0)]
    for _ in range(draw(st.integers(0, 12))):
        how = draw(st.sampled_from(["point"] * 6 + ["repeat", "back", "cells", "blank", "tiny"]))
        if how == "point":
            pts.append((draw(coords), draw(coords)))
            lines.append(f"{pts[-1][0]!r},{pts[-1][1]!r}")
        elif how == "repeat":
            lines.append(f"{pts[-1][0]!r},{pts[-1][1]!r}")
        elif how == "back" and len(pts) >= 2:
            lines.append(f"{pts[-2][0]!r},{pts[-2][1]!r}")
        elif how == "tiny":
            lines.append(f"{pts[-1][0] + 1e-12!r},{pts[-1][1]!r}")
        elif how == "cells":
            lines.append(",".join(draw(st.lists(csv_cells, min_size=0, max_size=3))))
        else:
            lines.append("")
    return ("\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n"]))).encode("utf-8", "surrogatepass")


@PROPERTY
@given(text=contour_files())
def test_no_contour_file_gives_a_traceback_or_a_partial_plan(tmp_path, text):
    clean(tmp_path, set())
    f = tmp_path / "c.csv"
    f.write_bytes(text)
    try:
        read_contour_csv(f)
    except InputError as err:
        assert str(f) in str(err)
    code, err = run_cli(["plan", "--contour", str(f), *FAST_PLAN, "-o", str(tmp_path / "p.csv")])
    check_outcome(code, err, tmp_path, ["p.csv", "p.json"])


# --- plan CSV ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def plan_meta(tmp_path_factory) -> str:
    """A real plan's PLAN.json (the paper's cell, a line), to go beside generated CSVs."""
    d = tmp_path_factory.mktemp("meta")
    assert run_cli(["plan", "--contour", "line", "--length", "0.002", "--no-compensation",
                    "-o", str(d / "p.csv")])[0] == 0
    return (d / "p.json").read_text()


def plan_text(n: int = 5, ts: float = 0.001) -> list[str]:
    cell = load_cell()
    return ["t,alpha_A,beta_A,alpha_B,beta_B"] + [
        ",".join(map(repr, [k * ts, *cell.start_q_rad])) for k in range(n)]


@pytest.mark.parametrize("edit, match", [
    (lambda r: [], r"the file is empty"),
    (lambda r: r[:1], r"no data rows after the header"),
    (lambda r: ["t,alpha_A,beta_A,alpha_B"] + r[1:], r"line 1: the header must be"),
    (lambda r: r[:2] + [r[2] + ",0"] + r[3:], r"line 3: expected 5 columns"),
    (lambda r: r[:2] + [r[2].rsplit(",", 1)[0]] + r[3:], r"line 3: expected 5 columns"),
    (lambda r: r[:3] + ["nan" + r[3][r[3].index(","):]] + r[4:], r"line 4: column t must be finite"),
    (lambda r: r[:3] + [r[3].rsplit(",", 1)[0] + ",inf"] + r[4:], r"line 4: joint positions must be finite"),
    (lambda r: r[:3] + [r[3].rsplit(",", 1)[0] + ",1e9"] + r[4:], r"line 4: a joint position beyond"),
    (lambda r: r[:3] + [r[2]] + r[4:], r"line 4: t = 0.001 s, expected 0.002 s"),           # repeated row
    (lambda r: r[:2] + [r[3], r[2]] + r[4:], r"line 3: t = 0.002 s, expected 0.001 s"),    # not monotonic
    (lambda r: r[:3] + ["0.0025" + r[3][r[3].index(","):]] + r[4:], r"line 4: t = 0.0025 s"),  # irregular
    (lambda r: r[:2] + ["0.001,x,1,1,1"] + r[3:], r"line 3: column alpha_A: not a number"),
    (lambda r: r[:2] + [""] + r[3:], r"line 3: expected 5 columns"),
])
def test_bad_plans_name_the_file_and_line(tmp_path, plan_meta, edit, match):
    f = tmp_path / "p.csv"
    (tmp_path / "p.json").write_text(plan_meta)
    f.write_text("\n".join(edit(plan_text())) + "\n")
    with pytest.raises(InputError) as info:
        read_plan(f)
    assert str(f) in str(info.value) and re.search(match, str(info.value)), str(info.value)


@pytest.mark.parametrize("meta, match", [
    ("{", r"p.json: line 1: not valid JSON"),
    ("[]", r"p.json: must hold a JSON object"),
    ("{}", r"p.json: key 'cell' is missing"),
    ('{"cell": 1}', r"'\(top level\)' must be a table"),
])
def test_bad_plan_metadata_names_the_file(tmp_path, meta, match):
    f = tmp_path / "p.csv"
    f.write_text("\n".join(plan_text()) + "\n")
    (tmp_path / "p.json").write_text(meta)
    with pytest.raises(InputError, match=match):
        read_plan(f)


def test_a_broken_contour_in_plan_metadata_is_an_input_error(tmp_path, plan_meta):
    f = tmp_path / "p.csv"
    f.write_text("\n".join(plan_text()) + "\n")
    meta = json.loads(plan_meta)
    for spec in ({"kind": "line"}, {"kind": "circle", "radius_m": -1}, {"kind": "spiral"}, "line",
                 {"kind": "polyline", "points_m": [[0, 0]]}):
        meta["contour"] = spec
        (tmp_path / "p.json").write_text(json.dumps(meta))
        with pytest.raises(InputError, match=r"p.json: key 'contour'"):
            read_plan(f)


ts_cells = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=3),
                     st.sampled_from(["", "-0.0", "1e-3", "0.0010000000001"]))
joints = st.one_of(st.floats(-3, 3), st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([math.nan, math.inf, -math.inf, 1e300, 4.2, 101.0]))


@st.composite
def plan_files(draw) -> bytes:
    kind = draw(st.sampled_from(["rows"] * 8 + ["text", "bytes"]))
    if kind == "text":
        return draw(st.text(max_size=200)).encode("utf-8", "surrogatepass")
    if kind == "bytes":
        return draw(st.binary(max_size=200))
    header = draw(st.sampled_from(["t,alpha_A,beta_A,alpha_B,beta_B"] * 6 + [
        "t,alpha_A,beta_A,alpha_B", "alpha_A,t,beta_A,alpha_B,beta_B", "", "t,alpha_A,beta_A,alpha_B,beta_B,x"]))
    start = load_cell().start_q_rad
    lines = [header]
    for k in range(draw(st.integers(0, 25))):
        how = draw(st.sampled_from(["good"] * 10 + ["t", "joint", "cells", "blank", "repeat"]))
        row = [repr(k * 0.001), *map(repr, start)]
        if how == "t":
            row[0] = draw(ts_cells)
        elif how == "joint":
            row[draw(st.integers(1, 4))] = repr(draw(joints))
        elif how == "cells":
            row = draw(st.lists(ts_cells, max_size=7))
        elif how == "blank":
            row = []
        elif how == "repeat" and len(lines) > 1:
            lines.append(lines[-1])
            continue
        lines.append(",".join(row))
    return ("\n".join(lines) + draw(st.sampled_from(["\n", ""]))).encode("utf-8", "surrogatepass")


@PROPERTY
@given(text=plan_files())
def test_no_plan_file_gives_a_traceback_or_a_partial_run(tmp_path, plan_meta, text):
    clean(tmp_path, set())
    f = tmp_path / "p.csv"
    (tmp_path / "p.json").write_text(plan_meta)
    f.write_bytes(text)
    want, plan = None, None
    try:
        plan = read_plan(f)
    except InputError as err:
        assert str(f) in str(err)
        want = str(err)
    # the block reader (simulate's) refuses with read_plan's very message, whatever the blocks
    for rows in (1, 3, 32):
        try:
            blocks = list(PlanBlocks(f, block_rows=rows))
        except InputError as err:
            assert str(err) == want, (rows, str(err), want)
        else:
            assert want is None and plan is not None, (rows, want)
            assert [b.k0 for b in blocks] == list(range(0, len(plan.ts), rows))
            np.testing.assert_array_equal(np.concatenate([b.ts for b in blocks]), plan.ts)
            np.testing.assert_array_equal(np.concatenate([b.qs for b in blocks]), plan.qs)
    code, err = run_cli(["simulate", str(f), "-o", str(tmp_path / "r.csv")])
    check_outcome(code, err, tmp_path, ["r.csv", "r.json"])
    if want is not None:
        assert err.strip() == f"error: {want}", (err, want)


def test_write_plan_then_read_plan_round_trips(tmp_path, cell):
    n = 7
    ts = np.arange(n) * cell.ts_s
    qs = np.array(cell.start_q_rad) + 1e-3 * np.arange(n)[:, None]
    write_plan(tmp_path / "p.csv", ts, qs, {"cell": cell.to_dict()})
    got = read_plan(tmp_path / "p.csv")
    np.testing.assert_array_equal(got.qs, qs)
    np.testing.assert_array_equal(got.ts, ts)


def test_simulate_refuses_a_plan_without_a_contour_naming_the_file(tmp_path, capsys):
    from cocontour.cli import main

    plan = tmp_path / "plan.csv"
    assert main(["plan", "--contour", "line", "--length", "0.002", "--no-compensation", "-o", str(plan)]) == 0
    meta = json.loads(plan.with_suffix(".json").read_text())
    del meta["contour"]
    plan.with_suffix(".json").write_text(json.dumps(meta))
    capsys.readouterr()
    assert main(["simulate", str(plan), "-o", str(tmp_path / "run.csv")]) == 1
    err = capsys.readouterr().err
    assert "plan.json: no \"contour\" entry" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.csv", "plan.json"]    # nothing written
