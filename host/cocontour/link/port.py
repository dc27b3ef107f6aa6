"""The ports the host's logic talks through: a bus, and a clock.

cia402 needs only send and recv (BusLike); `cocontour upload` also sets the
receive filter, reads in batches, starts the host heartbeat, drains and
closes the channel (HostBus). bus.CanBus is the
real one and satisfies both structurally (mypy checks it where upload.run
opens the bus); tests pass a fake and a fake clock instead. This module
imports nothing of python-can or cantools.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Callable, Protocol, runtime_checkable

Clock = Callable[[], float]        # seconds on a monotonic clock: time.monotonic


class FrameLike(Protocol):
    """A received classical data frame (bus.Received is one)."""

    @property
    def cob_id(self) -> int: ...

    @property
    def data(self) -> bytes: ...


@runtime_checkable
class BusLike(Protocol):
    """Send a frame; receive the next one within timeout_s seconds (0 = poll), or None."""

    def send(self, cob_id: int, data: bytes) -> None: ...

    def recv(self, timeout_s: float) -> FrameLike | None: ...


@runtime_checkable
class HostBus(BusLike, Protocol):
    """The host's channel for a whole run: also a receive filter, batched reads, its
    heartbeat, the count of frames its receive queue dropped, a last read, and closing."""

    def dropped_frames(self) -> int: ...

    def listen(self, cob_ids: Iterable[int]) -> None: ...

    def recv_many(self, timeout_s: float) -> Sequence[FrameLike]: ...

    def start_heartbeat(self) -> None: ...

    def drain(self) -> int: ...

    def close(self) -> None: ...


class OpenBus(Protocol):
    """open_bus(channel, log_path, interface=, bitrate=): bus.open_bus."""

    def __call__(self, channel: str, log_path: Path | None, *, interface: str = "socketcan",
                 bitrate: int | None = None) -> HostBus: ...
