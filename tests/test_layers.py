"""The host's layers, held by walking its imports (ast, nothing imported).

    core  <-  plan, files, link  <-  upload, report  <-  cli

A module imports only from its own sub-package or from a layer below its own;
no import circle between modules; no private name (`_x`) imported from
another module. The checks run on the real package, and on small made-up
graphs that break each rule (so a check that could never fail would show).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "host" / "cocontour"
LAYER = {"core": 0, "plan": 1, "files": 1, "link": 1, "upload": 2, "report": 2, "cli": 3}
MAX_LINES = 650   # "about 600": a file beyond this has more than one job


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path, text: str | None = None) -> list[tuple[str, list[str], int]]:
    """(imported module, names taken from it, line) for every import in the file (or in text,
    as if it were that file), at any depth."""
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text() if text is None else text, str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names if a.name.split(".")[0] == "cocontour"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "cocontour":
                continue
            names = [a.name for a in node.names]
            # `from pkg import mod` imports the module pkg.mod
            mods = [f"{target}.{n}" for n in names if is_module(f"{target}.{n}")]
            if mods:
                out += [(m, [], node.lineno) for m in mods]
            else:
                out.append((target, names, node.lineno))
    return out


def is_module(dotted: str) -> bool:
    where = PKG.parent / dotted.replace(".", "/")
    return where.with_suffix(".py").exists() or (where / "__init__.py").exists()


def graph() -> dict[str, list[tuple[str, list[str], int]]]:
    return {module_name(p): imports(p) for p in sorted(PKG.rglob("*.py"))}


def layer_of(module: str) -> tuple[str, int | None]:
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else ""
    return top, LAYER.get(top)


def layer_violations(g: dict) -> list[str]:
    bad = []
    for mod, imps in g.items():
        top, lv = layer_of(mod)
        if lv is None:          # the package's own __init__: a docstring and the version
            continue
        for target, _, line in imps:
            ttop, tlv = layer_of(target)
            if target == "cocontour" or ttop == top:
                continue
            if tlv is None or tlv >= lv:
                bad.append(f"{mod}:{line} imports {target} ({ttop or 'top'} is not below {top})")
    return bad


def private_imports(g: dict) -> list[str]:
    return [f"{mod}:{line} takes {n} from {target}" for mod, imps in g.items() for target, names, line in imps
            for n in names if n.startswith("_") and not n.startswith("__") and target != mod]


def circles(g: dict) -> list[list[str]]:
    """Every strongly connected group of more than one module (Tarjan)."""
    edges = {m: sorted({t for t, _, _ in imps if t in g and t != m}) for m, imps in g.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in edges:
        if v not in index:
            visit(v)
    return out


# --- the real package --------------------------------------------------------------------------

def test_every_module_sits_in_a_layer():
    g = graph()
    assert len(g) > 20
    loose = [m for m in g if m != "cocontour" and layer_of(m)[1] is None]
    assert loose == [], f"modules outside the layers {sorted(LAYER)}: {loose}"


def test_no_import_runs_up_or_sideways():
    assert layer_violations(graph()) == []


def test_no_import_circle():
    assert circles(graph()) == []


def test_no_private_name_crosses_modules():
    assert private_imports(graph()) == []


def test_files_are_short():
    long = {module_name(p): n for p in PKG.rglob("*.py") if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}, f"over {MAX_LINES} lines: {long}"


# --- the checks themselves, on graphs made to break them -----------------------------------------

def test_the_checks_catch_what_they_are_for():
    g = {
        "cocontour.core.metrics": [("cocontour.plan.paper", ["h_objective"], 3)],        # up
        "cocontour.plan.paper": [("cocontour.files.planio", ["read_plan"], 4),           # sideways
                                 ("cocontour.core.metrics", ["_extend"], 5)],             # private
        "cocontour.plan.topp": [("cocontour.plan.paper", ["Plan"], 6)],                  # own package: fine
        "cocontour.cli": [("cocontour.upload.run", [], 7), ("cocontour", ["__version__"], 8)],
    }
    assert layer_violations(g) == [
        "cocontour.core.metrics:3 imports cocontour.plan.paper (plan is not below core)",
        "cocontour.plan.paper:4 imports cocontour.files.planio (files is not below plan)",
    ]
    assert private_imports(g) == ["cocontour.plan.paper:5 takes _extend from cocontour.core.metrics"]
    assert circles(g) == [["cocontour.core.metrics", "cocontour.plan.paper"]]


@pytest.mark.parametrize("source, expected", [
    ("from ..core.cell import Cell", [("cocontour.core.cell", ["Cell"])]),
    ("from .paper import Plan", [("cocontour.plan.paper", ["Plan"])]),
    ("from ..core import collision", [("cocontour.core.collision", [])]),
    ("def f():\n    from .. import __version__", [("cocontour", ["__version__"])]),
    ("import numpy as np", []),
])
def test_imports_are_resolved_as_python_does(source, expected):
    f = PKG / "plan" / "paper.py"       # the file's place decides what a relative import means
    assert [(t, n) for t, n, _ in imports(f, source)] == expected
