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


def timer_stall_s(beats: list[float], t0: float, t1: float, period_s: float) -> float:
    """How long the kernel's own periodic timer ran late between t0 and t1: the host
    heartbeat (BCM, every period_s) as the host's socket timestamped it (beats, in order).
    Each gap between t0, the beats inside (t0, t1] and one another, beyond period_s, is time
    in which the guest did not run its timers, so neither could the host run its watch."""
    inside = [t for t in beats if t0 < t <= t1]
    marks = [t0, *inside]
    return sum(max(0.0, b - a - period_s) for a, b in zip(marks, marks[1:]))
