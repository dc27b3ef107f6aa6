"""Figures, the printed table and the JSON file."""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FORMAT = "cocontour-bench/1"


@dataclass
class Figure:
    name: str
    value: Any            # a number, or a short text
    unit: str = ""
    where: str = "host"   # key into the JSON's "machines"
    fmt: str = "{:.4g}"
    stored_text: str | None = None  # the text read back from a JSON file

    def text(self) -> str:
        if self.stored_text is not None:
            return self.stored_text
        if isinstance(self.value, bool) or not isinstance(self.value, (int, float)):
            return str(self.value)
        if isinstance(self.value, float) and not math.isfinite(self.value):
            return str(self.value)
        v = self.fmt.format(self.value)
        return f"{v} {self.unit}".strip()


@dataclass
class Section:
    """One benchmark's result."""

    name: str
    command: str
    figures: list[Figure] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    not_run: list[str] = field(default_factory=list)   # parts skipped, with why
    wall_s: float = 0.0

    def add(self, name: str, value: Any, unit: str = "", where: str = "host", fmt: str = "{:.4g}") -> None:
        self.figures.append(Figure(name, value, unit, where, fmt))

    def to_json(self) -> dict[str, Any]:
        return {
            "command": self.command,
            "wall_s": self.wall_s,
            "figures": [{"name": f.name, "value": f.value, "unit": f.unit, "where": f.where, "text": f.text()}
                        for f in self.figures],
            "notes": self.notes,
            "not_run": self.not_run,
            "details": _clean(self.details),
        }

    @classmethod
    def from_json(cls, name: str, d: dict[str, Any]) -> "Section":
        s = cls(name, d["command"], details=d.get("details", {}), notes=d.get("notes", []),
                not_run=d.get("not_run", []), wall_s=d.get("wall_s", 0.0))
        for f in d.get("figures", []):
            s.figures.append(Figure(f["name"], f["value"], f.get("unit", ""), f.get("where", "host"),
                                    stored_text=f.get("text")))
        return s


def _clean(x: Any) -> Any:
    """JSON-safe: numpy scalars and arrays to Python, non-finite floats to None."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if np is not None:
        if isinstance(x, np.ndarray):
            return _clean(x.tolist())
        if isinstance(x, np.generic):
            return _clean(x.item())
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def print_table(sections: list[Section], machines: dict[str, dict], out=None) -> None:
    """A Markdown table of every figure, with where it ran and the command."""
    from .machine import label

    out = out or sys.stdout
    print("", file=out)
    print("Machines:", file=out)
    for m in machines.values():
        print(f"  {label(m)}", file=out)
    print("", file=out)
    print("| benchmark | figure | value | where | command |", file=out)
    print("|---|---|---|---|---|", file=out)
    for s in sections:
        for f in s.figures:
            print(f"| {s.name} | {_cell(f.name)} | {_cell(f.text())} | {f.where} | `{s.command}` |", file=out)
        for why in s.not_run:
            print(f"| {s.name} | (not run) | {_cell(why)} | - | `{s.command}` |", file=out)
    notes = [(s.name, n) for s in sections for n in s.notes]
    if notes:
        print("", file=out)
        print("Notes:", file=out)
        for name, n in notes:
            print(f"  [{name}] {n}", file=out)


def _cell(text: str) -> str:
    """A Markdown table cell: a literal | must be escaped."""
    return text.replace("|", "\\|")


def write_json(path: Path, sections: list[Section], machines: dict[str, dict], quick: bool,
               merge: bool = True) -> None:
    """Write (or update: sections run now replace the same ones) the JSON file."""
    data: dict[str, Any] = {"format": FORMAT, "machines": {}, "benchmarks": {}}
    if merge and path.exists():
        try:
            old = json.loads(path.read_text())
            if old.get("format") == FORMAT:
                data = old
        except (OSError, ValueError):
            pass
    data["written"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    data["quick"] = quick
    data["machines"].update(_clean(machines))
    for s in sections:
        data["benchmarks"][s.name] = s.to_json() | {"quick": quick, "written": data["written"]}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
