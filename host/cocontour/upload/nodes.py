"""Starting and stopping the two firmware nodes (robot A node 1, robot B node 2).

`node_command` turns a cell into the node's command line (the node needs the
joint limits, Kp, Kv and Ts; not the link lengths). `Nodes` runs both as child
processes and stops them with SIGTERM, checking that each exits cleanly.

    python -m cocontour.upload.nodes [--plan PLAN.csv | --cell CELL.toml] [--channel vcan0] -- COMMAND ...

runs COMMAND with both nodes up (what `make sim` and `make demo` use).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

from ..core.cell import Cell
from ..files.cell_file import load_cell
from ..core.errors import BusError, CocontourError

ROOT = Path(__file__).resolve().parents[3]
DEFAULT_BINARY = ROOT / "build" / "cocontour-node"


def node_command(cell: Cell, node_id: int, channel: str, binary: Path = DEFAULT_BINARY,
                 extra: list[str] | None = None, robot: int | None = None) -> list[str]:
    """The firmware command line for robot A (robot 0) or B (1) of a cell, as node node_id;
    robot None: the robot whose cell node id it is (cell.node_ids), else robot B."""
    if robot is None:
        robot = 0 if node_id == cell.node_ids[0] else 1
    arm = cell.a if robot == 0 else cell.b
    cmd = [
        str(binary),
        "--node-id", str(node_id),
        "--channel", channel,
        "--kp", repr(cell.kp_1_s),
        "--kv", repr(cell.kv_1_s),
        "--ts-us", str(round(cell.ts_s * 1e6)),
        "--accel-limit", ",".join(map(repr, arm.accel_limit_rad_s2)),
    ]
    if arm.vel_limit_rad_s is not None:
        cmd += ["--vel-limit", ",".join(map(repr, arm.vel_limit_rad_s))]
    return cmd + list(extra or [])


class Nodes:
    """Both firmware nodes as child processes; a context manager.

    Each node's stderr goes to log_dir/node<i>.log when log_dir is given, else
    to a pipe; either way it is in .stderr[i] after stop(). env_extra is added
    to the environment of the nodes (the bench's LD_PRELOAD heap counter).
    """

    def __init__(self, cell: Cell, channel: str = "vcan0", binary: Path = DEFAULT_BINARY,
                 ids: tuple[int, int] | None = None, extra: list[str] | None = None, log_dir: Path | None = None,
                 env_extra: dict[str, str] | None = None):
        if not Path(binary).exists():
            raise BusError(f"{binary}: the firmware is not built; run `make firmware`")
        ids = ids or cell.node_ids              # robot A's node, then robot B's
        self.cmds = {i: node_command(cell, i, channel, binary, extra, robot) for robot, i in enumerate(ids)}
        self.procs: dict[int, subprocess.Popen] = {}
        self.log_dir = log_dir
        self.env = os.environ | env_extra if env_extra else None
        self.stderr: dict[int, str] = {}

    def log_path(self, node_id: int) -> Path | None:
        return self.log_dir / f"node{node_id}.log" if self.log_dir else None

    def __enter__(self) -> "Nodes":
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        for i, cmd in self.cmds.items():
            path = self.log_path(i)
            if path is None:
                self.procs[i] = self._start(cmd, subprocess.PIPE)
            else:
                with open(path, "w") as err:    # closed here: the child has its own descriptor
                    self.procs[i] = self._start(cmd, err)
        time.sleep(0.05)
        for i, p in self.procs.items():
            if p.poll() is not None:
                self.stop()
                raise BusError(f"firmware node {i} exited at start (status {p.returncode}): "
                               f"{self.stderr.get(i, '').strip()}")
        return self

    def _start(self, cmd: list[str], stderr: IO[str] | int) -> subprocess.Popen:
        return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr,
                                text=True, env=self.env)

    def kill(self, node_id: int, sig: int = signal.SIGKILL) -> None:
        self.procs[node_id].send_signal(sig)

    def stop(self, timeout_s: float = 10.0) -> dict[int, int]:
        """SIGTERM both, wait, return their exit statuses (SIGKILL after the timeout)."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        codes = {}
        for i, p in self.procs.items():
            try:
                out, err = p.communicate(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                out, err = p.communicate()
            path = self.log_path(i)
            self.stderr[i] = err if err is not None else path.read_text() if path is not None else ""
            codes[i] = p.returncode
        return codes

    def __exit__(self, *exc) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cocontour.upload.nodes",
                                 description="run COMMAND with both firmware nodes up")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--plan", type=Path, help="take the cell from this plan's metadata")
    src.add_argument("--cell", type=Path, help="cell TOML (default: the paper's cell)")
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--binary", type=Path, default=DEFAULT_BINARY)
    ap.add_argument("--pin-cpu", action="store_true",
                    help="keep each node on the CPU it starts on (the firmware's --pin-cpu): on vcan its "
                         "frames then reach the bus in the order sent, as `--pdo standard --realtime` needs")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND ... (default: wait for Ctrl-C)")
    args = ap.parse_args(argv)
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    try:
        if args.plan:
            from ..files.planio import read_plan

            cell = read_plan(args.plan).cell
        else:
            cell = load_cell(args.cell)
        nodes = Nodes(cell, args.channel, args.binary, extra=["--pin-cpu"] if args.pin_cpu else None)
        with nodes:
            a, b = cell.node_ids
            print(f"nodes: robot A (node {a}) and robot B (node {b}) running on {args.channel}", file=sys.stderr)
            if cmd:
                status = subprocess.call(cmd)
            else:
                print("nodes: stop them with Ctrl-C", file=sys.stderr)
                try:
                    signal.pause()
                except KeyboardInterrupt:
                    pass
                status = 0
            codes = nodes.stop()
        for i, c in codes.items():
            if c != 0:
                print(f"error: firmware node {i} exited with status {c}: {nodes.stderr[i].strip()}", file=sys.stderr)
                status = status or 1
        return status
    except CocontourError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
