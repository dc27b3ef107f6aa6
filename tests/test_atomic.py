"""files/atomic.py: the one atomic writer behind plans, runs and reports."""

from __future__ import annotations

import os
import stat

import pytest

from cocontour.files import atomic
from cocontour.files.atomic import AtomicFiles, write_files


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_nothing_is_renamed_before_every_file_is_written_and_fsynced(tmp_path, monkeypatch):
    synced, renamed = [], []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd))[1])
    monkeypatch.setattr(atomic.os, "replace",
                        lambda a, b: (renamed.append((len(synced), b)), real_replace(a, b))[1])
    (tmp_path / "b.txt").write_text("old")
    written = write_files({tmp_path / "a.bin": b"\x00\x01", tmp_path / "b.txt": b"new"})
    assert written == [tmp_path / "a.bin", tmp_path / "b.txt"]
    assert [n for n, _ in renamed] == [2, 2]  # both fsynced before the first rename
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01" and (tmp_path / "b.txt").read_text() == "new"
    assert leftovers(tmp_path) == []


def test_a_failure_before_the_renames_changes_nothing_and_leaves_no_temporary(tmp_path, monkeypatch):
    (tmp_path / "a.txt").write_text("old")

    def boom(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", boom)
    with pytest.raises(OSError, match="No space"):
        write_files({tmp_path / "a.txt": b"new", tmp_path / "b.txt": b"new"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    assert (tmp_path / "a.txt").read_text() == "old"


def test_temporaries_are_hidden_beside_their_file_and_get_an_ordinary_mode(tmp_path):
    files = AtomicFiles()
    try:
        f = files.open_text(tmp_path / "run.csv")
        f.write("t\n")
        (tmp,) = files.temp_paths
        assert tmp.parent == tmp_path and tmp.name.startswith(".run.csv.") and tmp.name.endswith(".tmp")
        files.commit()
        assert files.temp_paths == []
    finally:
        files.abort()  # a no-op after commit
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE((tmp_path / "run.csv").stat().st_mode) == 0o666 & ~mask
    assert (tmp_path / "run.csv").read_text() == "t\n"


def test_abort_removes_what_was_opened(tmp_path):
    files = AtomicFiles()
    files.open_binary(tmp_path / "a.png").write(b"png")
    files.open_text(tmp_path / "b.md").write("md")
    assert len(leftovers(tmp_path)) == 2
    files.abort()
    assert list(tmp_path.iterdir()) == []


def test_a_missing_folder_is_the_oserror_of_the_call(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_files({tmp_path / "no" / "such.txt": b"x"})
