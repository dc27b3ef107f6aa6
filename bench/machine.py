"""Where a figure came from: the machine, and whether a CAN bus is here."""

from __future__ import annotations

import os
import platform
import socket
from pathlib import Path


def in_guest() -> bool:
    """True inside the QEMU guest of tools/vcan-run (virtme-ng marks its kernel command line)."""
    if os.environ.get("COCONTOUR_BENCH_IN_GUEST") == "1":
        return True
    try:
        return "virtme" in Path("/proc/cmdline").read_text()
    except OSError:
        return False


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def describe() -> dict:
    """nproc, CPU model, kernel, Python, and whether this is the QEMU guest."""
    guest = in_guest()
    try:
        nproc = len(os.sched_getaffinity(0))
    except AttributeError:
        nproc = os.cpu_count() or 0
    d = {
        "where": "guest" if guest else "host",
        "in_guest": guest,
        "nproc": nproc,
        "cpu_model": cpu_model(),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "loadavg_1min_at_start": round(os.getloadavg()[0], 2),
    }
    if guest:
        d["note"] = ("QEMU guest of tools/vcan-run: software emulation (TCG, no KVM), "
                     "so everything runs several times slower than on the host")
    return d


def label(m: dict) -> str:
    g = " (QEMU guest, TCG emulation)" if m.get("in_guest") else ""
    load = m.get("loadavg_1min_at_start")
    busy = "" if load is None else f", load average {load} at start"
    return f"{m['where']}: {m['nproc']} CPUs, {m['cpu_model']}, Linux {m['kernel']}, Python {m['python']}{busy}{g}"


def vcan_here(channel: str = "vcan0") -> tuple[bool, str]:
    """(True, "") if a SocketCAN channel can be opened here, else (False, why)."""
    af_can = getattr(socket, "AF_CAN", None)
    if af_can is None:
        return False, "this Python has no socket.AF_CAN"
    try:
        s = socket.socket(af_can, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as err:
        return False, f"this kernel has no SocketCAN (socket(AF_CAN) failed: {err.strerror})"
    try:
        s.bind((channel,))
    except OSError as err:
        return False, f"no {channel} here ({err.strerror})"
    finally:
        s.close()
    return True, ""
