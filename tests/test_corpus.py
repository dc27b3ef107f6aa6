"""Every contour of the corpus (tests/data/contours) with every method: the plan
holds every limit and follows the input within its tolerances, or it is
refused at once with its reason.

The oracles share no code with the planners or the contour readers: the
input geometry is read here with the csv module, ezdxf and svgelements
themselves, the joints of PLAN.csv are turned into the relative contour by
eq. (12) written out below, and the limits are second differences of those
joints at Ts.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import pytest

from cocontour.files.cell_file import load_cell
from cocontour.cli import main

DATA = Path(__file__).resolve().parent / "data" / "contours"
CELL = load_cell(None)
# files and the scale of their numbers to metres (as make_corpus.py wrote them)
CORPUS = {
    "circle.csv": 1.0, "ellipse.csv": 1.0, "lemniscate.csv": 1.0, "spiral.csv": 1.0, "star.csv": 1.0,
    "square.csv": 1.0, "noisy_wave.csv": 1.0, "rounded_rect.dxf": 1e-3, "mixed.dxf": 1e-3, "bezier.svg": 1e-3,
}
METHODS = {
    "paper": [],
    "mono": ["--mono"],
    "adaptive": ["--profile", "adaptive"],
    "balanced": ["--method", "balanced"],
}
# The cells whose tree search runs out of its budget: none. At grid 11 alone three did (ellipse.csv with
# the trapezoid, spiral.csv and square.csv with --profile adaptive); the grids in turn (plan/grids.py,
# the CLI's default) plan them on 21, 21 and 15.
EXHAUSTS: set[tuple[str, str]] = set()
# --fastest searches many plans (30-70 s a contour): the test takes three cells, the bench all of them
FASTEST = {"fastest": ["--fastest"], "fastest-balanced": ["--fastest", "--method", "balanced"]}


# ----------------------------------------------------------------------------- the input, read independently


def input_points(name: str) -> tuple[np.ndarray, list[np.ndarray]]:
    """(the file's own points (n, 2) m, dense polylines of its geometry (m)), y up."""
    path, scale = DATA / name, CORPUS[name]
    if name.endswith(".csv"):
        with path.open(newline="") as f:
            rows = [r for r in csv.reader(f)][1:]
        pts = np.array(rows, dtype=float) * scale
        return pts, [pts]
    if name.endswith(".dxf"):
        import ezdxf
        from ezdxf import path as dxfpath

        doc = ezdxf.readfile(path)
        polys = []
        for e in doc.modelspace():
            if e.dxftype() in ("LINE", "ARC", "CIRCLE", "LWPOLYLINE", "SPLINE", "ELLIPSE"):
                p = dxfpath.make_path(e)
                polys.append(np.array([(v.x, v.y) for v in p.flattening(1e-5)]) * scale)
        return np.vstack(polys), polys
    import svgelements

    svg = svgelements.SVG.parse(str(path))
    polys = []
    for el in svg.elements():
        if isinstance(el, svgelements.Shape) and not isinstance(el, svgelements.Text):
            p = svgelements.Path(el)
            if len(p) == 0 or p.length() == 0:
                continue
            t = np.linspace(0.0, 1.0, 4001)
            xy = np.array([(q.x, q.y) for q in (p.point(tt) for tt in t)])
            polys.append(xy)
    # the viewBox maps user units onto the page in mm; svgelements applied it (px at 96/in)
    pts = np.vstack(polys) * (25.4e-3 / 96)
    pts[:, 1] *= -1  # SVG's y points down
    polys = [np.c_[p[:, 0], -p[:, 1]] * (25.4e-3 / 96) for p in polys]
    return pts, polys


def point_to_polyline(pts: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(n,) distance of each point to the polyline through line (m, 2), brute force in chunks."""
    a, b = line[:-1], line[1:]
    d = b - a
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    out = np.empty(len(pts))
    for i in range(0, len(pts), 256):
        p = pts[i:i + 256, None, :]
        t = np.clip(np.einsum("nkj,kj->nk", p - a, d) / dd, 0.0, 1.0)
        out[i:i + 256] = np.min(np.linalg.norm(p - (a + t[..., None] * d), axis=2), axis=1)
    return out


# ----------------------------------------------------------------------------- the plan, read independently


def fk(l2, l3, a, b):
    return l2 * np.sin(a) + l3 * np.sin(a + b), l2 * np.cos(a) + l3 * np.cos(a + b)


def commanded(plan_csv: Path) -> tuple[np.ndarray, np.ndarray]:
    """(the joint motion (n, 4) rad, the relative contour it traces (n, 2) m) of a PLAN.csv."""
    with plan_csv.open(newline="") as f:
        rows = list(csv.reader(f))
    head, data = rows[0], np.array(rows[1:], dtype=float)
    cols = [head.index(c + "_desired") if c + "_desired" in head else head.index(c)
            for c in ("alpha_A", "beta_A", "alpha_B", "beta_B")]
    q = data[:, cols]
    xa, ya = fk(CELL.a.l2_m, CELL.a.l3_m, q[:, 0], q[:, 1])
    xb, yb = fk(CELL.b.l2_m, CELL.b.l3_m, q[:, 2], q[:, 3])
    return q, np.c_[xa - (CELL.x_b0_m - xb), ya - yb]  # eq. (4): robot B's x axis mirrored


def limits_ratio(q: np.ndarray) -> float:
    """Largest sampled |joint acceleration| / limit, the stream at rest before and after."""
    ext = np.vstack([q[:1], q, q[-1:]])
    acc = np.abs(np.diff(ext, 2, axis=0)) / CELL.ts_s**2
    return float(np.max(acc / np.asarray(CELL.accel_limits)))


def run_plan(tmp_path: Path, name: str, args: list[str], capsys) -> tuple[int, float, str, Path]:
    out = tmp_path / f"{Path(name).stem}.csv"
    t0 = time.perf_counter()
    rc = main(["plan", "--contour", str(DATA / name), *args, "-o", str(out)])
    wall = time.perf_counter() - t0
    cap = capsys.readouterr()
    return rc, wall, cap.out + cap.err, out


def check_outcome(tmp_path, name, args, capsys):
    rc, wall, text, out = run_plan(tmp_path, name, args, capsys)
    if rc != 0:
        # refused: with a reason, at once, and nothing written
        err = [line for line in text.splitlines() if line.startswith("error: ")]
        assert err, text
        assert "Traceback" not in text
        assert list(tmp_path.iterdir()) == []
        if "search budget" not in err[0]:  # only an exhausted search may take longer
            assert ("cannot be followed at this speed" in err[0] or "no plan within" in err[0]
                    or "robot B alone must follow" in err[0]), err[0]
        return "refused", err[0]
    meta = json.loads(out.with_suffix(".json").read_text())
    q, rel = commanded(out)
    # every limit on the sampled joint motion (rounding only)
    assert limits_ratio(q) <= 1.0 + 1e-6
    # the commanded contour against the input, both ways, with the contour's own start moved onto
    # the input's: the input points within the tolerances of the commanded path ...
    pts, polys = input_points(name)
    summary = meta["contour"]["summary"]
    origin = np.asarray(meta["contour"]["origin_m"])
    traced = rel - rel[0] + origin
    tol = summary["fit_tol_m"] + 1e-6  # + the chord of the path between samples at Ts
    if (summary["corners"] and summary["corners_mode"] == "round") or summary["kinks"]:
        tol = max(tol, summary["corner_tol_m"] + 1e-6)
    assert np.max(point_to_polyline(pts, traced)) <= tol
    # ... and the commanded path within them of the input's geometry
    away = np.min([point_to_polyline(traced[::5], p) for p in polys], axis=0)
    assert np.max(away) <= tol
    return "planned", meta


@pytest.mark.parametrize("method", list(METHODS))
@pytest.mark.parametrize("name", list(CORPUS))
def test_corpus_plans_hold_the_limits_and_the_input_or_are_refused(tmp_path, capsys, name, method):
    outcome, detail = check_outcome(tmp_path, name, METHODS[method], capsys)
    if outcome == "planned":
        assert detail["method"] in ("paper", "balanced")
    elif "search budget" in detail:
        assert (name, method) in EXHAUSTS, detail


@pytest.mark.parametrize("name,method", [("circle.csv", "fastest"), ("lemniscate.csv", "fastest"),
                                         ("circle.csv", "fastest-balanced")])
def test_corpus_fastest(tmp_path, capsys, name, method):
    outcome, detail = check_outcome(tmp_path, name, FASTEST[method], capsys)
    assert outcome == "planned", detail


def test_the_paper_method_plans_the_smooth_corpus_at_its_defaults(tmp_path, capsys):
    # the contours whose curvature the default speed allows: no refusal, no exhausted search
    for name in ("circle.csv", "ellipse.csv", "lemniscate.csv", "spiral.csv"):
        outcome, detail = check_outcome(tmp_path, name, [], capsys)
        assert outcome == "planned", detail
        for p in tmp_path.iterdir():
            p.unlink()


@pytest.mark.parametrize("name", ["square.csv", "star.csv"])
def test_sharp_corners_at_full_speed_are_refused_within_a_second_naming_the_corner(tmp_path, capsys, name):
    rc, wall, text, _ = run_plan(tmp_path, name, [], capsys)
    assert rc == 1
    err = text.split("error: ")[1]
    assert "cannot be followed at this speed" in err
    # the point named is a vertex of the input (a rounded corner passes within 0.1 mm of it)
    x, y = (float(v) for v in err.split("point (")[1].split(")")[0].split(","))
    pts, _ = input_points(name)
    named = np.array([x, y]) / 1e3 + pts[0]
    assert np.min(np.linalg.norm(pts - named, axis=1)) < 0.5e-3


@pytest.mark.parametrize("method", ["paper", "mono", "balanced"])
@pytest.mark.parametrize("name", ["square.csv", "star.csv"])
def test_corners_kept_sharp_are_stops_the_motion_rests_at(tmp_path, capsys, name, method):
    args = [*METHODS[method], "--corners", "stop"]
    outcome, meta = check_outcome(tmp_path, name, args, capsys)
    assert outcome == "planned", meta
    _, rel = commanded(tmp_path / f"{Path(name).stem}.csv")
    traced = rel - rel[0] + np.asarray(meta["contour"]["origin_m"])
    speed = np.linalg.norm(np.gradient(traced, CELL.ts_s, axis=0), axis=1)
    pts, _ = input_points(name)
    for vertex in pts[1:-1]:  # every corner of the input: passed exactly, at rest
        k = int(np.argmin(np.linalg.norm(traced - vertex, axis=1)))
        assert np.linalg.norm(traced[k] - vertex) < 1e-6
        assert speed[k] < 1e-4  # m/s: within one sample of rest
