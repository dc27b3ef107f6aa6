"""Output paths that cannot destroy an input or another output of the same command.

Each command lists what it reads and what it writes (with the metadata file
beside each CSV); two names are the same file when their resolved paths are
equal or, for files that exist, their device and inode are (a hard link, a
bind mount, a symlink that resolve() did not see through).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from ..core.errors import InputError

Named = tuple[str, "str | os.PathLike[str] | None"]


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    pa, pb = Path(a), Path(b)
    if pa.resolve() == pb.resolve():
        return True
    try:
        sa, sb = pa.stat(), pb.stat()
    except OSError:
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def check_distinct(inputs: Sequence[Named], outputs: Sequence[Named]) -> None:
    """InputError when an output names an input, or another output (None entries are skipped)."""
    ins = [(name, p) for name, p in inputs if p is not None]
    outs = [(name, p) for name, p in outputs if p is not None]
    for i, (name, out) in enumerate(outs):
        for in_name, inp in ins:
            if same_file(out, inp):
                raise InputError(f"{name} {out} is {in_name} {inp}: writing it would destroy what this "
                                 "command reads; choose another output path")
        for other_name, other in outs[:i]:
            if same_file(out, other):
                raise InputError(f"{name} {out} and {other_name} {other} are the same file: one would "
                                 "overwrite the other; give them different names")
