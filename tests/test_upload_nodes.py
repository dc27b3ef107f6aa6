"""`python -m cocontour.upload.nodes`: the firmware command lines it starts, with and without
--pin-cpu (the nodes replaced by a recorder: starting them needs a CAN bus)."""

from __future__ import annotations

import sys

import pytest

from cocontour.files.cell_file import load_cell
from cocontour.upload import nodes as nodes_mod


class Recorder:
    made: list[dict] = []

    def __init__(self, cell, channel, binary, extra=None, **_):
        self.cmds = {i: nodes_mod.node_command(cell, i, channel, binary, extra) for i in cell.node_ids}
        Recorder.made.append({"channel": channel, "cmds": self.cmds})
        self.stderr = {i: "" for i in cell.node_ids}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def stop(self, timeout_s: float = 5.0):
        return {i: 0 for i in self.cmds}


@pytest.mark.parametrize("flag, pinned", [([], False), (["--pin-cpu"], True)])
def test_pin_cpu_reaches_every_node_command_line(monkeypatch, flag, pinned):
    Recorder.made = []
    monkeypatch.setattr(nodes_mod, "Nodes", Recorder)
    assert nodes_mod.main([*flag, "--channel", "vcan9", "--", sys.executable, "-c", "pass"]) == 0
    (made,) = Recorder.made
    cell = load_cell(None)
    assert made["channel"] == "vcan9" and sorted(made["cmds"]) == sorted(cell.node_ids)
    for cmd in made["cmds"].values():
        assert ("--pin-cpu" in cmd) is pinned
        assert cmd[cmd.index("--channel") + 1] == "vcan9"
