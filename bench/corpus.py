"""The contour corpus (tests/data/contours) planned by every method: outcome and time.

Each cell is one `cocontour plan --contour FILE [method options]` run in this
process (the CLI's own path: reading the file, the speed check, the search,
compensation, the collision check, writing the plan), timed as a whole. The
outcome is "planned" with the plan's duration, or the first words of the
error. The README's corpus table is this section's "table" detail.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
import time
from pathlib import Path

from cocontour.cli import main

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "contours"
FILES = ("circle.csv", "ellipse.csv", "lemniscate.csv", "spiral.csv", "noisy_wave.csv", "star.csv",
         "square.csv", "rounded_rect.dxf", "mixed.dxf", "bezier.svg")
FILES_QUICK = ("circle.csv", "square.csv")
METHODS = {
    "paper": [],
    "paper, adaptive": ["--profile", "adaptive"],
    "mono": ["--mono"],
    "balanced": ["--method", "balanced"],
    "--fastest": ["--fastest"],
    "--fastest balanced": ["--fastest", "--method", "balanced"],
}
METHODS_QUICK = ("paper", "balanced")


def plan_once(name: str, args: list[str]) -> tuple[bool, float, str]:
    """(planned, wall seconds, what happened) of one plan of a corpus file."""
    with tempfile.TemporaryDirectory() as tmp:
        out, err = io.StringIO(), io.StringIO()
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(["plan", "--contour", str(DATA / name), *args, "-o", str(Path(tmp) / "p.csv")])
        wall = time.perf_counter() - t0
    if rc == 0:
        dur = next((line.split(", ")[-1] for line in out.getvalue().splitlines() if " samples at Ts" in line), "")
        return True, wall, f"planned, {dur}"
    msg = next((line[len("error: "):] for line in err.getvalue().splitlines() if line.startswith("error: ")), "?")
    return False, wall, "refused: " + _short(msg)


def _short(msg: str) -> str:
    for key, text in (("cannot be followed at this speed", "speed beyond the pair's capability"),
                      ("robot B alone must follow", "a segment robot B cannot follow alone"),
                      ("search budget", "search budget ran out"), ("leaves the cell's reach", "out of reach"),
                      ("no plan within the joint limits", "no plan within the limits")):
        if key in msg:
            return text
    return msg[:60]


def add_to(sec, quick: bool) -> None:
    files = FILES_QUICK if quick else FILES
    methods = {k: v for k, v in METHODS.items() if not quick or k in METHODS_QUICK}
    rows = []
    for name in files:
        cells = []
        for label, args in methods.items():
            ok, wall, what = plan_once(name, args)
            cells.append(f"{what} ({wall:.2g} s)")
            sec.add(f"corpus {name}, {label}: wall", wall, "s", fmt="{:.3g}")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    head = "| contour | " + " | ".join(methods) + " |\n|---|" + "---|" * len(methods)
    table = head + "\n" + "\n".join(rows)
    sec.details["corpus_table"] = table
    sec.notes.append("corpus (cocontour plan --contour FILE, in process, wall incl. file, check, search, "
                     "compensation, writing):\n" + table)
