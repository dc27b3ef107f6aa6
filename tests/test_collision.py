"""The collision model: segment distance against brute force, link capsules, the named error."""

import dataclasses
import json
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cocontour.core import collision
from cocontour.core.cell import DEFAULT_LINK_RADIUS_M, DEFAULT_MIN_CLEARANCE_M, DEFAULT_TOOL_LENGTH_M
from cocontour.files.cell_file import default_cell_text, load_cell
from cocontour.cli import main
from cocontour.core.errors import CollisionError, InfeasibleError, InputError


def brute_segment_distance(p0, p1, q0, q1, n=2001):
    """Both segments sampled densely; min over all pairs of points. Within (L1 + L2) / (2 (n - 1)) of the truth."""
    u = np.linspace(0.0, 1.0, n)[:, None]
    a = p0 + u * (p1 - p0)
    b = q0 + u * (q1 - q0)
    d2 = np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=2)
    return float(np.sqrt(d2.min()))


coord = st.floats(-1.0, 1.0, allow_nan=False)
point = st.tuples(coord, coord).map(np.array)


@settings(max_examples=150, deadline=None)
@given(p0=point, p1=point, q0=point, q1=point, kind=st.sampled_from(["free", "parallel", "point", "touching"]))
def test_segment_distance_against_dense_sampling(p0, p1, q0, q1, kind):
    if kind == "parallel":  # q1 - q0 parallel to p1 - p0 (collinear too, sometimes)
        q1 = q0 + 0.7 * (p1 - p0)
    elif kind == "point":
        q1 = q0.copy()
    elif kind == "touching":  # q0 lies on the first segment
        q0 = p0 + 0.3 * (p1 - p0)
    n = 1001
    got = float(collision.segment_distance(p0, p1, q0, q1))
    brute = brute_segment_distance(p0, p1, q0, q1, n)
    slack = (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0)) / (2 * (n - 1))
    assert got <= brute + 1e-12  # exact: never more than any sampled pair
    assert brute - got <= slack + 1e-12
    if kind == "touching":
        assert got < 1e-12
    # symmetric in the two segments and in each segment's direction
    assert float(collision.segment_distance(q1, q0, p1, p0)) == pytest.approx(got, abs=1e-12)


def test_segment_distance_closed_forms():
    d = collision.segment_distance
    o = np.zeros(2)
    x, y = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    assert d(o, x, 0.5 * x - y, 0.5 * x + y) == 0.0  # crossing
    assert d(o, x, 0.3 * y, x + 0.3 * y) == pytest.approx(0.3)  # parallel, overlapping
    assert d(o, x, 3 * x, 5 * x) == pytest.approx(2.0)  # collinear, apart
    assert d(o, x, 2 * x + y, 2 * x + 2 * y) == pytest.approx(math.sqrt(2))  # end to end
    assert d(o, o, 3 * y, 3 * y) == pytest.approx(3.0)  # two points
    assert d(o, x, 0.5 * x + 0.2 * y, 0.5 * x + 0.2 * y) == pytest.approx(0.2)  # a point over a segment
    # vectorised over a leading shape
    ps = np.stack([o, o])
    out = d(ps, np.stack([x, x]), np.stack([3 * x, 0.3 * y]), np.stack([5 * x, x + 0.3 * y]))
    np.testing.assert_allclose(out, [2.0, 0.3])


def links_by_hand(cell, q):
    """The four checked segments of one configuration, written out here from eq. (12) and eq. (4)."""
    aA, bA, aB, bB = q
    A, B = cell.a, cell.b
    elbow_a = np.array([A.l2_m * math.sin(aA), A.l2_m * math.cos(aA)])
    end_a = elbow_a + (A.l3_m - A.tool_length_m) * np.array([math.sin(aA + bA), math.cos(aA + bA)])
    base_b = np.array([cell.x_b0_m, 0.0])
    elbow_b = base_b + np.array([-B.l2_m * math.sin(aB), B.l2_m * math.cos(aB)])
    end_b = elbow_b + (B.l3_m - B.tool_length_m) * np.array([-math.sin(aB + bB), math.cos(aB + bB)])
    return {("A", 2): (np.zeros(2), elbow_a), ("A", 3): (elbow_a, end_a), ("B", 2): (base_b, elbow_b),
            ("B", 3): (elbow_b, end_b)}


def test_clearances_of_a_configuration_against_brute_force(cell):
    rng = np.random.default_rng(7)
    qs = np.array(cell.start_q_rad) + rng.uniform(-0.3, 0.3, size=(6, 4))
    got = collision.clearances(cell, qs)
    r = cell.a.link_radius_m + cell.b.link_radius_m
    for k, q in enumerate(qs):
        seg = links_by_hand(cell, q)
        for j, (la, lb) in enumerate(collision.PAIRS):
            want = brute_segment_distance(*seg[("A", la)], *seg[("B", lb)], n=1501) - r
            assert got[k, j] <= want + 1e-12
            assert want - got[k, j] <= 0.5 / 1500 + 1e-12  # links < 0.5 m


def test_paper_cell_tool_ends_are_left_out(cell):
    """At the start the tools touch; the checked capsules keep the tool lengths' margin."""
    q0 = np.array([cell.start_q_rad])
    full = dataclasses.replace(cell, a=dataclasses.replace(cell.a, tool_length_m=0.0),
                               b=dataclasses.replace(cell.b, tool_length_m=0.0))
    r = cell.a.link_radius_m + cell.b.link_radius_m
    assert collision.clearances(full, q0)[0, 3] == pytest.approx(-r, abs=1e-12)  # whole links 3 meet at the tools
    assert collision.clearances(cell, q0)[0, 3] > 0.05  # the paper cell: about 57 mm


def test_min_clearance_names_time_and_pair(cell):
    """A stream where robot B's elbow swings towards A: the minimum is found where brute force says."""
    n = 400
    qs = np.tile(np.array(cell.start_q_rad), (n, 1))
    qs[:, 2] += 0.6 * np.sin(np.linspace(0, math.pi, n))  # alpha_B swings out and back
    qs[:, 3] -= 0.9 * np.sin(np.linspace(0, math.pi, n))
    c = collision.min_clearance(cell, qs)
    r = cell.a.link_radius_m + cell.b.link_radius_m
    brute = np.array([[brute_segment_distance(*links_by_hand(cell, q)[("A", la)], *links_by_hand(cell, q)[("B", lb)],
                                              n=301) - r for la, lb in collision.PAIRS] for q in qs[::10]])
    k = int(np.argmin(brute.min(axis=1)))
    assert abs(c.sample - 10 * k) <= 10
    assert (c.link_a, c.link_b) == collision.PAIRS[int(np.argmin(brute[k]))]
    assert c.min_m == pytest.approx(brute.min(), abs=2e-3)
    assert c.t_s == pytest.approx(c.sample * cell.ts_s)
    assert c.series_m.shape == (n,)


def test_check_raises_a_named_collision_error(cell):
    n = 100
    qs = np.tile(np.array(cell.start_q_rad), (n, 1))
    qs[:, 0:2] += np.outer(np.linspace(0.0, 0.6, n), [1.0, -1.0])  # robot A's link 3 swings into B's
    c = collision.min_clearance(cell, qs)
    assert not c.ok
    with pytest.raises(CollisionError) as info:
        collision.check(cell, qs, "the test plan")
    msg = str(info.value)
    assert isinstance(info.value, InfeasibleError)
    assert re.search(rf"robot A link {c.link_a} and robot B link {c.link_b} (come within|overlap by) [\d.]+ mm "
                     rf"at t = {c.t_s:.3f} s \(minimum clearance 5 mm", msg), msg
    assert collision.check(cell, qs[:1]).ok  # the start alone is clear


# --------------------------------------------------------------------------- the cell file


def test_collision_keys_default_when_absent():
    text = default_cell_text()
    for key in ("link_radius_m", "tool_length_m", "min_clearance_m"):
        text = "\n".join(line for line in text.splitlines() if not line.startswith(key))
    text = text.replace("[collision]", "")
    import tomllib

    from cocontour.files.cell_file import cell_from_dict

    c = cell_from_dict(tomllib.loads(text), "test")
    assert (c.a.link_radius_m, c.b.tool_length_m, c.min_clearance_m) == (
        DEFAULT_LINK_RADIUS_M, DEFAULT_TOOL_LENGTH_M, DEFAULT_MIN_CLEARANCE_M)
    assert dataclasses.replace(c, source="") == dataclasses.replace(load_cell(), source="")  # paper.toml states them
    assert load_cell().to_dict()["collision"] == {"min_clearance_m": DEFAULT_MIN_CLEARANCE_M}


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace("link_radius_m = 0.02 ", "link_radius_m = -0.01 ", 1), r"'link_radius_m' must be >= 0"),
    (lambda t: t.replace("tool_length_m = 0.05 ", "tool_length_m = 0.3 ", 1),
     r"'tool_length_m' is 0.3 m, but must be shorter than link 3"),
    (lambda t: t.replace("min_clearance_m = 0.005", "min_clearance_m = 0.005\nmargin = 1"), r"unknown key 'collision.margin'"),
    (lambda t: t.replace("min_clearance_m = 0.005", "min_clearance_m = \"5 mm\""), r"'min_clearance_m' must be a number"),
])
def test_bad_collision_keys_name_the_key(tmp_path, edit, match):
    f = tmp_path / "cell.toml"
    f.write_text(edit(default_cell_text()))
    with pytest.raises(InputError, match=match):
        load_cell(f)


# --------------------------------------------------------------------------- every plan is checked


def tight_cell_file(tmp_path, radius="0.025", clearance="0.009"):
    """Fatter links and a larger minimum: the paper's plan comes within 8.7 mm at t = 3.98 s."""
    text = default_cell_text().replace("link_radius_m = 0.02 ", f"link_radius_m = {radius} ")
    text = text.replace("link_radius_m = 0.02\n", f"link_radius_m = {radius}\n")
    text = text.replace("min_clearance_m = 0.005", f"min_clearance_m = {clearance}")
    f = tmp_path / "tight.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize("extra, what", [([], "cooperative plan (method paper)"), (["--mono"], "mono plan (method paper)")])
def test_paper_plans_that_collide_are_a_named_error_and_write_nothing(tmp_path, capsys, extra, what):
    cell_file = tight_cell_file(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    code = main(["plan", "--cell", str(cell_file), *extra, "-o", str(out / "p.csv")])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"error: the {what}: robot A link 3 and robot B link 3 come within "), line
    assert re.search(r"within [\d.]+ mm at t = \d\.\d{3} s \(minimum clearance 9 mm", line), line
    assert list(out.iterdir()) == []


def test_plan_metadata_records_the_minimum_clearance(tmp_path):
    plan = tmp_path / "p.csv"
    assert main(["plan", "-o", str(plan)]) == 0
    meta = json.loads(plan.with_suffix(".json").read_text())
    c = meta["clearance"]
    assert c["ok"] is True and c["required_m"] == 0.005 and c["links"] == {"A": 3, "B": 3}
    from cocontour.files.planio import read_plan

    p = read_plan(plan)
    want = collision.min_clearance(p.cell, p.desired)  # the joint motion (compensated: not the setpoints)
    assert (c["min_m"], c["t_s"]) == (want.min_m, want.t_s)
    assert 0.01 < c["min_m"] < 0.03
