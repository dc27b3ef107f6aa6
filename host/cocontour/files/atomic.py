"""Files written atomically: every output of the host (plans, runs, reports) goes through here.

Each file is written to a temporary file beside it (same folder, so the
rename cannot cross file systems), named `.NAME.XXXXXXXX.tmp` (hidden, and
recognisable as a leftover), with the mode an ordinary new file would get
(0666 less the umask, not mkstemp's 0600). `commit()` flushes and fsyncs
every temporary first and only then renames them onto their paths, so a
failure before the renames changes no output, and no file is ever seen half
written; after the renames, each file is complete (the folder itself is not
fsynced: a power cut right after may lose a rename, never a file's content).
`abort()` closes and removes whatever temporaries are left (a no-op after
commit); only a process killed outright (SIGKILL) can leave one behind.

Errors are the OSError of the call that failed: the callers word them for
what they were writing.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Any, BinaryIO, Mapping, TextIO


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class AtomicFiles:
    """Temporary files beside each path, renamed onto them all by commit(), removed by abort().

        files = AtomicFiles()
        try:
            f = files.open_text(path)
            ...
            files.commit()
        finally:
            files.abort()
    """

    def __init__(self) -> None:
        self._pending: list[tuple[Path, Path]] = []  # (final path, its temporary)
        self._handles: list[IO[Any]] = []

    def open_text(self, path: str | Path) -> TextIO:
        """A UTF-8 text handle (newlines written as given) on a new temporary beside path."""
        return self._open(path, "w", newline="", encoding="utf-8")

    def open_binary(self, path: str | Path) -> BinaryIO:
        """A binary handle on a new temporary beside path."""
        return self._open(path, "wb")

    def _open(self, path: str | Path, mode: str, **kwargs: Any) -> Any:
        fd = self._temporary(Path(path))
        try:
            f = os.fdopen(fd, mode, **kwargs)
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise
        self._handles.append(f)
        return f

    def _temporary(self, path: Path) -> int:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        self._pending.append((path, Path(tmp)))
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
        except BaseException:
            os.close(fd)
            raise
        return fd

    @property
    def temp_paths(self) -> list[Path]:
        """The temporaries not yet renamed or removed, in the order they were opened."""
        return [tmp for _, tmp in self._pending]

    def commit(self) -> None:
        """Flush, fsync and close every temporary; then rename each onto its path."""
        for h in self._handles:
            h.flush()
            os.fsync(h.fileno())
            h.close()
        for path, tmp in self._pending:
            os.replace(tmp, path)
        self._pending.clear()

    def abort(self) -> None:
        """Close and remove the temporaries left (nothing happens after commit)."""
        for h in self._handles:
            if not h.closed:
                with contextlib.suppress(OSError):
                    h.close()
        for _, tmp in self._pending:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self._pending.clear()


def write_files(contents: Mapping[Path, bytes]) -> list[Path]:
    """Write every file's bytes, then rename them all into place (none on a failure before the
    renames); returns the paths written. Raises the OSError that stopped it."""
    files = AtomicFiles()
    try:
        for path, data in contents.items():
            files.open_binary(path).write(data)
        files.commit()
    finally:
        files.abort()
    return list(contents)
