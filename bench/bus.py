"""Runs on a real SocketCAN bus: both firmware nodes, a candump observer, an upload.

Used by the stream benchmark and by the firmware benchmark's heap count of
the real node. Needs vcan0 (inside tools/vcan-run's guest, or on a kernel
with vcan). The plans come from the real `cocontour plan`, the run from the
real `cocontour upload` against both build/cocontour-node processes; the
streaming phase is timed from the candump log (kernel timestamps, first
setpoint to last feedback), so nothing inside the upload is instrumented.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cocontour.link import proto
from cocontour.core.acceptance import EXIT_NOT_ACCEPTED
from cocontour.core.cell import Cell
from cocontour.upload.nodes import Nodes

CHANNEL = "vcan0"
NODES = (1, 2)
class Candump:
    """`candump -L vcan0` into a file: an observer independent of the host's socket."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> "Candump":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._out = open(self.path, "w")
        self.proc = subprocess.Popen(["candump", "-L", CHANNEL], stdout=self._out, stderr=subprocess.PIPE)
        time.sleep(0.2)
        if self.proc.poll() is not None:
            raise RuntimeError(f"candump exited at start: {self.proc.stderr.read().decode().strip()}")
        return self

    def __exit__(self, *exc) -> None:
        time.sleep(0.2)  # let it read the last frames
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._out.close()


def read_candump(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(timestamps s, COB-IDs, data lengths) of every frame in a candump -L log."""
    frames = proto.read_candump_log(path)
    return (np.array([t for t, _, _ in frames]), np.array([c for _, c, _ in frames], dtype=np.int64),
            np.array([len(d) for _, _, d in frames], dtype=np.int64))


# Liveness timeouts for the bench's runs: the guest's clock follows the host's
# wall clock, so when the (loaded) host does not run QEMU's vCPU for a while
# the guest sees a jump; the default 500 ms host-heartbeat timeout then trips
# although nothing is wrong. Per-cycle work is unchanged.
NODE_EXTRA = ["--host-timeout-ms", "5000"]
UPLOAD_EXTRA = ["--timeout", "5", "--boot-timeout", "30", "--node-timeout", "5",
                "--host-timeout-ms", "5000"]     # upload writes it to each node's 0x1016:1

# plans made with the real `cocontour plan` (the paper's cell; line plans are short)
PLANS = {
    "paper": [],                                                   # the paper's case, 4151 cycles
    "short": ["--contour", "line", "--length", "0.001"],          # about 450 cycles
    "tiny": ["--contour", "line", "--length", "0.00001"],         # one segment, 51 cycles
    "medium": ["--contour", "line", "--length", "0.02"],          # about 2000 cycles
}


def cocontour_cmd() -> list[str]:
    return [str(Path(sys.executable).parent / "cocontour")]


def ensure_plan(work: Path, name: str, fresh: bool = False) -> Path:
    """work/plan-NAME.csv from `cocontour plan` (made again if fresh or missing)."""
    path = work / f"plan-{name}.csv"
    if fresh or not path.exists() or not path.with_suffix(".json").exists():
        work.mkdir(parents=True, exist_ok=True)
        subprocess.run(cocontour_cmd() + ["plan", *PLANS[name], "-o", str(path)], check=True,
                       stdout=subprocess.DEVNULL)
    return path


@dataclass
class UploadRun:
    mode: str
    cycles: int
    run: dict                  # RUN.json's summary (cycles_lost, late_syncs, status_flags, ...)
    node_exit: dict[int, int]
    upload_exit: int
    candump: Path | None = None


def upload_run(cell: Cell, plan: Path, realtime: bool, work: Path, candump: bool = True,
               env_extra: dict[str, str] | None = None, tag: str = "") -> UploadRun:
    """Both real nodes, a candump observer and the real `cocontour upload` of plan, once.

    The run's files (RUN.csv as it goes, the candump log) are written in a local
    temporary folder and copied into work afterwards: in the guest, work is on the
    folder shared with the host, where a write is a round trip to the host (the
    lockstep stream went from 336 to 487 cycles/s with this)."""
    name = tag or ("realtime" if realtime else "lockstep")
    with tempfile.TemporaryDirectory(prefix="cocontour-bench-") as local:
        run = _upload_run(cell, plan, realtime, Path(local), name, candump, env_extra, work)
        for path in Path(local).iterdir():
            shutil.copy2(path, work / path.name)
    run.candump = work / run.candump.name if run.candump else None
    return run


def _upload_run(cell: Cell, plan: Path, realtime: bool, local: Path, name: str, candump: bool,
                env_extra: dict[str, str] | None, work: Path) -> UploadRun:
    log = local / f"{name}.candump.log"
    out = local / f"{name}-run.csv"
    cmd = cocontour_cmd() + ["upload", str(plan), "--channel", CHANNEL, "-o", str(out), *UPLOAD_EXTRA]
    if realtime:
        cmd.append("--realtime")
    with Nodes(cell, CHANNEL, extra=NODE_EXTRA, log_dir=work / f"{name}-nodes", env_extra=env_extra) as procs:
        dump = Candump(log) if candump else None
        if dump:
            dump.__enter__()
        try:
            with open(work / f"{name}-upload.log", "w") as ulog:
                code = subprocess.run(cmd, stdout=ulog, stderr=subprocess.STDOUT).returncode
        finally:
            if dump:
                dump.__exit__(None, None, None)
        codes = procs.stop(timeout_s=20.0)
    meta = json.loads(out.with_suffix(".json").read_text()) if out.with_suffix(".json").exists() else {}
    if code not in (0, EXIT_NOT_ACCEPTED):    # completed and judged, not accepted: a figure, not a failure
        tail = (work / f"{name}-upload.log").read_text().strip().splitlines()[-3:]
        raise RuntimeError(f"cocontour upload exited {code}: {' '.join(tail)}")
    return UploadRun(
        mode="realtime" if realtime else "lockstep",
        cycles=int(meta.get("cycles", 0)),
        run=meta.get("summary", {}),
        node_exit=codes,
        upload_exit=code,
        candump=log if candump else None,
    )


def frame_bits(n_bytes: np.ndarray) -> np.ndarray:
    """Worst-case stuffed length of classical 11-bit frames (proto/README.md): 55 + 10 n."""
    return 55 + 10 * np.asarray(n_bytes)


def traffic(path: Path, ts_s: float) -> dict:
    """SYNC periods, frames per cycle and bus load of the streaming window of a candump log.

    The window runs from the first setpoint (0x201) to the last feedback
    after the last SYNC; NMT frames are left out (they are not cycle traffic).
    """
    t, ids, lens = read_candump(path)
    sync = ids == proto.SYNC_COB_ID
    if sync.sum() < 2:
        return {"syncs": int(sync.sum())}
    t_sync = t[sync]
    first = int(np.argmax(ids == proto.setpoint_cob_id(NODES[0])))
    last_sync = int(np.flatnonzero(sync)[-1])
    fb = np.flatnonzero((ids == 0x180 + NODES[0]) | (ids == 0x180 + NODES[1]))
    after = fb[fb > last_sync]
    last = int(after[min(1, len(after) - 1)]) if len(after) else last_sync
    win = np.zeros(len(t), bool)
    win[first:last + 1] = True
    win &= ids != 0x000
    n_sync = int(sync.sum())
    bits = int(frame_bits(lens[win]).sum())
    periods = np.diff(t_sync)
    jitter = np.abs(periods - ts_s)
    kinds = {}
    for cob, name in ((0x080, "SYNC"), (0x201, "setpoint A"), (0x202, "setpoint B"), (0x181, "feedback A"),
                      (0x182, "feedback B"), (0x281, "status A"), (0x282, "status B"), (0x701, "heartbeat A"),
                      (0x702, "heartbeat B"), (0x77F, "host heartbeat"), (0x081, "EMCY A"), (0x082, "EMCY B")):
        kinds[name] = int(np.sum(win & (ids == cob)))
    return {
        "syncs": n_sync,
        "window_s": float(t[last] - t[first]),
        "frames_in_window": int(win.sum()),
        "frames_per_cycle": float(win.sum() / n_sync),
        "bits_per_cycle": bits / n_sync,
        "bus_load_1mbit": bits / (n_sync * ts_s * 1e6),
        "bus_load_500kbit": bits / (n_sync * ts_s * 5e5),
        "frames_by_kind": kinds,
        "sync_period_s": {"median": float(np.median(periods)), "mean": float(np.mean(periods)),
                          "p99": float(np.percentile(periods, 99)), "max": float(periods.max()),
                          "min": float(periods.min())},
        "sync_jitter_s": {"median": float(np.median(jitter)), "p99": float(np.percentile(jitter, 99)),
                          "max": float(jitter.max())},
        "periods_over_2ts": int(np.sum(periods > 2 * ts_s)),
    }
