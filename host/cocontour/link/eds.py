"""The nodes' electronic data sheet, proto/cocontour.eds (CiA 306), as the host needs it:
each object's name, data type (hence its size on an SDO write) and access.

    eds = load()                       # proto/cocontour.eds
    eds.name(0x1600, 1)                -> "RPDO1 mapping parameter: Mapped object 1"
    eds.size(0x1017, 0)                -> 2
    eds.entry(0x687A, 0).access        -> "rw"

A section [IIII] is an object (a VAR, or the record/array of its [IIIIsubS]
sections). Only what `cocontour upload` writes and reads is looked up; an
object the EDS lacks is an InputError naming it (the EDS and the firmware's
table are kept equal by tests/test_eds.py).
"""

from __future__ import annotations

import configparser
import functools
import re
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import InputError

EDS_PATH = Path(__file__).resolve().parents[3] / "proto" / "cocontour.eds"

# CiA 301 data types -> bytes
TYPE_SIZE = {0x01: 1, 0x02: 1, 0x03: 2, 0x04: 4, 0x05: 1, 0x06: 2, 0x07: 4, 0x10: 3, 0x16: 3}
SIGNED_TYPES = {0x02, 0x03, 0x04, 0x10}

_SECTION = re.compile(r"^([0-9A-Fa-f]{4})(?:sub([0-9A-Fa-f]+))?$")


@dataclass(frozen=True)
class Entry:
    index: int
    sub: int
    name: str            # the object's name, and the sub-entry's after a colon
    data_type: int
    access: str

    @property
    def size(self) -> int:
        return TYPE_SIZE[self.data_type]

    @property
    def signed(self) -> bool:
        return self.data_type in SIGNED_TYPES


class Eds:
    """The VAR entries of an EDS file, by (index, sub-index)."""

    def __init__(self, path: Path = EDS_PATH) -> None:
        parser = configparser.ConfigParser(interpolation=None, strict=False)
        parser.optionxform = str  # type: ignore[assignment,method-assign]
        try:
            with open(path, encoding="latin-1") as f:
                parser.read_file(f)
        except OSError as err:
            raise InputError(f"cannot read the nodes' EDS {path}: {err.strerror}; it lives in proto/ "
                             "of the cocontour repository") from err
        except configparser.Error as err:
            raise InputError(f"the nodes' EDS {path} is not an INI file: {err}") from err
        self.path = path
        self._entries: dict[tuple[int, int], Entry] = {}
        for section in parser.sections():
            m = _SECTION.match(section)
            if m is None:
                continue
            s = parser[section]
            if s.get("ObjectType", "0x7").strip().lower() not in ("0x7", "7"):
                continue
            index = int(m.group(1), 16)
            sub = int(m.group(2), 16) if m.group(2) else 0
            name = s.get("ParameterName", "?").strip()
            if m.group(2) and parser.has_section(m.group(1)):
                name = f"{parser[m.group(1)].get('ParameterName', '?').strip()}: {name}"
            try:
                data_type = int(s.get("DataType", ""), 0)
            except ValueError as err:
                raise InputError(f"the nodes' EDS {path}: [{section}] has no valid DataType") from err
            self._entries[(index, sub)] = Entry(index, sub, name, data_type, s.get("AccessType", "").strip())

    def entry(self, index: int, sub: int = 0) -> Entry:
        try:
            return self._entries[(index, sub)]
        except KeyError:
            raise InputError(f"the nodes' EDS {self.path} has no object 0x{index:04X}:{sub}: the host "
                             "and proto/cocontour.eds disagree; use the EDS of this checkout") from None

    def name(self, index: int, sub: int = 0) -> str:
        return self.entry(index, sub).name

    def size(self, index: int, sub: int = 0) -> int:
        return self.entry(index, sub).size


@functools.lru_cache(maxsize=4)
def load(path: Path = EDS_PATH) -> Eds:
    return Eds(path)
