"""Write the contour corpus of tests/test_contour_input.py (deterministic; run from anywhere):

    python tests/data/contours/make_corpus.py

Sizes are those of the paper's cell (contours of 1-4 cm; the cell starts both
tools at its meeting point and places the contour's first point there).
CSV files are in metres rounded to 1 um (6 decimals), like a CAD/CAM export;
DXF files in mm ($INSUNITS 4) unless said; SVG files in mm through the
viewBox. Files named bad_* are refused on purpose (the error tests).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def write_csv(name: str, pts: np.ndarray, decimals: int = 6) -> None:
    lines = ["x,y"] + [f"{x:.{decimals}f},{y:.{decimals}f}" for x, y in pts]
    (HERE / name).write_text("\n".join(lines) + "\n")


def closed(pts: np.ndarray) -> np.ndarray:
    return np.vstack([pts, pts[:1]])


def csv_files() -> None:
    # a circle of radius 1 cm sampled every 0.5 degree, closed (721 rows: the last repeats the first)
    t = np.linspace(0, 2 * math.pi, 721)
    write_csv("circle.csv", np.c_[0.01 * np.cos(t), 0.01 * np.sin(t)])
    # an ellipse 40 x 20 mm, 601 rows, closed
    t = np.linspace(0, 2 * math.pi, 601)
    write_csv("ellipse.csv", np.c_[0.02 * np.cos(t), 0.01 * np.sin(t)])
    # Bernoulli's lemniscate, 40 mm tip to tip, 1201 rows, closed (it crosses itself at its centre)
    t = np.linspace(0, 2 * math.pi, 1201)
    d = 1 + np.sin(t) ** 2
    write_csv("lemniscate.csv", np.c_[0.02 * np.cos(t) / d, 0.02 * np.sin(t) * np.cos(t) / d])
    # an Archimedean spiral from 3 mm to 15 mm over 2 turns, open, 4001 rows
    t = np.linspace(0, 4 * math.pi, 4001)
    r = 0.003 + 0.012 * t / t[-1]
    write_csv("spiral.csv", np.c_[r * np.cos(t), r * np.sin(t)])
    # a five-pointed star, outer radius 15 mm, inner 6 mm, closed: 10 sharp corners
    a = math.pi / 2 + np.arange(10) * math.pi / 5
    rr = np.where(np.arange(10) % 2 == 0, 0.015, 0.006)
    write_csv("star.csv", closed(np.c_[rr * np.cos(a), rr * np.sin(a)]))
    # a 20 mm square from 5 points (the last closes it)
    write_csv("square.csv", closed(np.array([[0, 0], [0.02, 0], [0.02, 0.02], [0, 0.02]])))
    # a dense open wave with 1 um (sigma) noise, seeded: a smooth curve to fit through noise
    rng = np.random.default_rng(11)
    x = np.linspace(0, 0.03, 2001)
    y = 0.004 * np.sin(2 * math.pi * x / 0.015) + 0.002 * np.sin(2 * math.pi * x / 0.04)
    write_csv("noisy_wave.csv", np.c_[x, y] + rng.normal(0, 1e-6, (len(x), 2)), decimals=7)
    # bad inputs
    (HERE / "bad_empty.csv").write_text("")
    (HERE / "bad_nan.csv").write_text("x,y\n0,0\n0.01,0\nnan,0.01\n")


class Dxf:
    """A minimal DXF (R2000 header and entities, as ezdxf and CAD programs read them), written by hand
    so that the same script writes the same bytes (ezdxf's own writer orders its objects at random)."""

    def __init__(self, units: int | None = 4) -> None:
        self.units = units
        self.entities: list[list[str]] = []

    def _add(self, kind: str, groups: list) -> None:
        handle = f"{0x20 + len(self.entities):X}"
        self.entities.append(["0", kind, "5", handle, "8", "0"] + [str(g) for g in groups])

    def line(self, a, b) -> None:
        self._add("LINE", [10, a[0], 20, a[1], 30, 0, 11, b[0], 21, b[1], 31, 0])

    def arc(self, c, r, a0, a1) -> None:
        self._add("ARC", [10, c[0], 20, c[1], 30, 0, 40, r, 50, a0, 51, a1])

    def circle(self, c, r) -> None:
        self._add("CIRCLE", [10, c[0], 20, c[1], 30, 0, 40, r])

    def lwpolyline(self, pts, closed: bool = False) -> None:
        g = [100, "AcDbEntity", 100, "AcDbPolyline", 90, len(pts), 70, 1 if closed else 0]
        for p in pts:
            g += [10, p[0], 20, p[1]] + ([42, p[2]] if len(p) > 2 and p[2] else [])
        self._add("LWPOLYLINE", g)

    def spline(self, ctrl, degree: int = 3) -> None:
        n = len(ctrl)
        knots = [0.0] * (degree + 1) + [i / (n - degree) for i in range(1, n - degree)] + [1.0] * (degree + 1)
        g = [100, "AcDbEntity", 100, "AcDbSpline", 70, 8, 71, degree, 72, len(knots), 73, n, 74, 0]
        g += sum(([40, k] for k in knots), [])
        g += sum(([10, x, 20, y, 30, 0] for x, y in ctrl), [])
        self._add("SPLINE", g)

    def text(self, at, words: str) -> None:
        self._add("TEXT", [10, at[0], 20, at[1], 30, 0, 40, 2.5, 1, words])

    def save(self, name: str) -> None:
        out = ["0", "SECTION", "2", "HEADER", "9", "$ACADVER", "1", "AC1015"]
        if self.units is not None:
            out += ["9", "$INSUNITS", "70", str(self.units)]
        out += ["0", "ENDSEC", "0", "SECTION", "2", "ENTITIES"]
        for e in self.entities:
            out += e
        out += ["0", "ENDSEC", "0", "EOF"]
        (HERE / name).write_text("\n".join(out) + "\n")


def dxf_files() -> None:
    # a rounded rectangle 30 x 20 mm, corner radius 4 mm: LINE and ARC entities, shuffled and some reversed
    d = Dxf()
    w, h, r = 30.0, 20.0, 4.0
    d.line((w - r, 0), (r, 0))  # drawn right to left
    d.arc((w - r, h - r), r, 0, 90)
    d.line((w, r), (w, h - r))
    d.arc((r, r), r, 180, 270)
    d.line((0, h - r), (0, r))
    d.arc((w - r, r), r, 270, 360)
    d.line((w - r, h), (r, h))
    d.arc((r, h - r), r, 90, 180)
    d.text((0, -5), "rounded rectangle 30 x 20 mm")  # ignored
    d.save("rounded_rect.dxf")

    # lines, arcs, a polyline with a bulge and a SPLINE, closed, in mm:
    # (0, 0) -> (20, 0) a line; a bulge-0.5 arc (106.26 degrees, radius 6.25) to (20, 10), a 36.87
    # degree corner at each end; a line to (10, 10); a quarter arc (centre (10, 15), radius 5) to
    # (5, 15), tangent; a cubic spline up and round to (0.5, 5), tangent at its start; a line to
    # (0, 0) with a 12.2 degree kink (below the corner angle) where it leaves the spline.
    d = Dxf()
    d.line((0, 0), (20, 0))
    d.lwpolyline([(20, 0, 0.5), (20, 10), (10, 10)])
    d.arc((10, 15), 5, 180, 270)  # counter-clockwise from (5, 15) to (10, 10): chained reversed
    d.spline([(5, 15), (5, 19), (-1, 19), (0.5, 5)])
    d.line((0.5, 5), (0, 0))
    d.save("mixed.dxf")

    # bad: two separate closed squares
    d = Dxf()
    d.lwpolyline([(0, 0), (10, 0), (10, 10), (0, 10)], closed=True)
    d.lwpolyline([(20, 0), (25, 0), (25, 5), (20, 5)], closed=True)
    d.save("bad_two_paths.dxf")
    # bad: no units
    d = Dxf(units=None)
    d.line((0, 0), (10, 0))
    d.save("bad_no_units.dxf")
    # bad: not a DXF
    (HERE / "bad_corrupt.dxf").write_text("0\nSECTION\n2\nENTITIES\n0\nLINE\n10\nnot-a-number\n")


SVG_BEZIER = """<svg xmlns="http://www.w3.org/2000/svg" width="40mm" height="30mm" viewBox="0 0 40 30">
  <!-- an open path in mm (the viewBox): a line, a cubic, a quadratic, a smooth quadratic (T) and a
       circular arc (radius 4), smooth (G1) at every join but at the arc: a corner -->
  <path d="M 2 25 L 12 25 C 17 25 20 20 20 15 Q 20 8 27 8 T 34 10 A 4 4 0 0 1 38 14"
        fill="none" stroke="black" stroke-width="0.2"/>
  <text x="2" y="29" font-size="2">cubic, quadratic and an arc</text>
</svg>
"""

SVG_NO_PATH = """<svg xmlns="http://www.w3.org/2000/svg" width="40mm" height="30mm" viewBox="0 0 40 30">
  <text x="2" y="10">no contour here</text>
</svg>
"""


def svg_files() -> None:
    (HERE / "bezier.svg").write_text(SVG_BEZIER)
    (HERE / "bad_no_path.svg").write_text(SVG_NO_PATH)


if __name__ == "__main__":
    csv_files()
    dxf_files()
    svg_files()
    for f in sorted(HERE.iterdir()):
        if f.suffix in (".csv", ".dxf", ".svg"):
            print(f"{f.name:20s} {f.stat().st_size:8d} bytes")
