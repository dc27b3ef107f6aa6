"""A network interface's own counters (Linux sysfs, /sys/class/net/IF/statistics).

rx_dropped counts received frames the kernel dropped before any socket saw them: on
vcan, an input backlog that overflowed (a flood, or a machine that did not run the
kernel's receive work in time); on a CAN controller, what its driver dropped. No
socket's drop count (SO_RXQ_OVFL) shows those.
"""

from __future__ import annotations

from pathlib import Path

SYSFS_NET = Path("/sys/class/net")


def rx_dropped(channel: str, root: Path = SYSFS_NET) -> int | None:
    """The interface's rx_dropped counter, or None where there is none to read (not Linux,
    no such interface, a python-can interface that is not a kernel one)."""
    try:
        return int((root / channel / "statistics" / "rx_dropped").read_text())
    except (OSError, ValueError):
        return None
