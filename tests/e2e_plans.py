"""The plans the end-to-end tests upload, made by the real CLI.

Planning is tested natively by the unit tests; in the QEMU guest of
tools/vcan-run (software emulation) it costs minutes. So `make test-e2e`
makes these plans on the host first (`python tests/e2e_plans.py DIR`) and
hands the folder into the guest as COCONTOUR_E2E_PLANS; the tests copy them
from there. Run without it, the tests make the plans themselves.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

from cocontour.cli import main

# file -> the `cocontour plan` options that make it (the paper's case otherwise)
PLANS = {
    "coop.csv": [],                          # compensated for the servo lag (the default)
    "mono.csv": ["--mono"],
    "balanced.csv": ["--method", "balanced"],
    "coop-uncompensated.csv": ["--no-compensation"],
    "short.csv": ["--contour", "line", "--length", "0.001"],   # about 450 cycles: the --pdo standard runs
}
STAMP = "e2e-plans.json"                     # what each file was made with


def make(folder: Path, names: list[str] | None = None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names or list(PLANS):
        assert main(["plan", *PLANS[name], "-o", str(folder / name)]) == 0, name
    (folder / STAMP).write_text(json.dumps({n: PLANS[n] for n in names or PLANS}))


def provide(folder: Path, names: list[str]) -> Path:
    """The plans `names` in folder: copied from COCONTOUR_E2E_PLANS where it holds them
    made with today's options (plan and metadata file), else planned here."""
    src = os.environ.get("COCONTOUR_E2E_PLANS")
    made = {}
    if src and (Path(src) / STAMP).is_file():
        made = json.loads((Path(src) / STAMP).read_text())
    for name in names:
        if made.get(name) == PLANS[name]:
            for f in Path(src).glob(Path(name).stem + ".*"):   # the plan and its .json
                if f.name != STAMP:
                    shutil.copy(f, folder / f.name)
        else:
            make(folder, [name])
    return folder


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python tests/e2e_plans.py DIR")
    make(Path(sys.argv[1]))
