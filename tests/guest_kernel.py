"""What the vcan tests read of the guest's kernel."""

from __future__ import annotations

from pathlib import Path


def backlog_drops() -> int | None:
    """Frames the kernel's per-CPU input backlogs dropped so far (/proc/net/softnet_stat, the
    second column, hex): every vcan frame is delivered through them, so a guest that
    gets no CPU can lose frames there that no socket's drop count shows."""
    try:
        rows = Path("/proc/net/softnet_stat").read_text().split("\n")
        return sum(int(row.split()[1], 16) for row in rows if row.strip())
    except (OSError, ValueError, IndexError):
        return None
