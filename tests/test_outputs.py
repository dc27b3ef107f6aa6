"""files/outputs.py and the write errors: no output may destroy an input or another output,
and a full disk is an error line with the path, exit 1 and no file.

Oracles: the inputs' bytes before and after; hard links for the inode rule;
an ENOSPC injected under the atomic writer's handles.
"""

from __future__ import annotations

import errno
import os
import shutil

import pytest

from cocontour.cli import main
from cocontour.core.errors import InputError
from cocontour.files import atomic
from cocontour.files.outputs import check_distinct, same_file
from cocontour.upload import run as upload_run
from test_upload_run import upload_args


@pytest.fixture(scope="module")
def paper_plan(tmp_path_factory):
    d = tmp_path_factory.mktemp("plan")
    assert main(["plan", "-o", str(d / "plan.csv")]) == 0
    return d / "plan.csv"


@pytest.fixture
def plan(tmp_path, paper_plan):
    for suffix in (".csv", ".json"):
        shutil.copy(paper_plan.with_suffix(suffix), tmp_path / f"plan{suffix}")
    return tmp_path / "plan.csv"


def snapshot(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


@pytest.mark.parametrize("out", ["plan.csv", "plan.txt", "./sub/../plan.csv"])
def test_simulate_refuses_an_output_that_is_its_plan(tmp_path, plan, capsys, out):
    (tmp_path / "sub").mkdir()
    before = snapshot(tmp_path)
    assert main(["simulate", str(plan), "-o", str(tmp_path / out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: -o") and "is the plan" in err and "choose another output path" in err, err
    assert snapshot(tmp_path) == before


def test_a_hard_link_to_the_plan_is_the_plan(tmp_path, plan, capsys):
    os.link(plan, tmp_path / "other.csv")
    assert same_file(plan, tmp_path / "other.csv") and not same_file(plan, plan.with_suffix(".json"))
    before = snapshot(tmp_path)
    assert main(["simulate", str(plan), "-o", str(tmp_path / "other.csv")]) == 1
    assert "is the plan" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_plan_refuses_to_write_over_its_cell_file(tmp_path, capsys):
    cell = tmp_path / "cell.csv"
    main(["cell"])
    cell.write_text(capsys.readouterr().out)
    before = snapshot(tmp_path)
    assert main(["plan", "--cell", str(cell), "-o", str(cell)]) == 1
    assert "-o" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("kw,words", [
    ({"log": "run.csv"}, "--log .* and -o .* are the same file"),
    ({"log": "run.json"}, "--log .* and -o's metadata .* are the same file"),
    ({"log": "plan.csv"}, "--log .* is the plan"),
    ({"log": "plan.json"}, "--log .* is the plan's metadata"),
])
def test_upload_refuses_colliding_outputs_before_the_bus(tmp_path, plan, kw, words):
    args = upload_args(plan, tmp_path / "run.csv", **{k: str(tmp_path / v) for k, v in kw.items()})
    with pytest.raises(InputError, match=words):
        upload_run.run(args, open_bus=lambda *a, **k: pytest.fail("bus opened"))


def test_report_refuses_to_write_over_its_run(tmp_path, plan, capsys):
    run = tmp_path / "summary.csv"                       # its RUN.json is the report's summary.json
    assert main(["simulate", str(plan), "-o", str(run)]) == 0
    capsys.readouterr()
    before = snapshot(tmp_path)
    assert main(["report", str(run), "-o", str(tmp_path)]) == 1
    assert "is the run's metadata" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_two_outputs_and_missing_files():
    check_distinct([("in", "a.csv"), ("none", None)], [("out", "b.csv"), ("log", None)])
    with pytest.raises(InputError, match="are the same file"):
        check_distinct([], [("one", "x/../b.csv"), ("two", "b.csv")])


@pytest.mark.parametrize("argv", [["plan", "-o", "{d}/p.csv"], ["simulate", "{plan}", "-o", "{d}/r.csv"]])
def test_a_full_disk_is_an_error_with_the_path_and_leaves_nothing(tmp_path, plan, capsys, monkeypatch, argv):
    out = tmp_path / "out"
    out.mkdir()
    real_open = atomic.AtomicFiles.open_text

    def open_text(self, path):
        f = real_open(self, path)
        budget = [4096]

        def write(text, _write=f.write):
            budget[0] -= len(text)
            if budget[0] < 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return _write(text)

        f.write = write
        return f

    monkeypatch.setattr(atomic.AtomicFiles, "open_text", open_text)
    code = main([a.format(d=out, plan=plan) for a in argv])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    assert err.splitlines()[-1].startswith(f"error: {out}/") and "No space left on device" in err, err
    assert list(out.iterdir()) == []                       # no output, no temporary
