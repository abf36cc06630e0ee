"""The text headers of PLUS sequence files: MetaIO (``.mha``/``.mhd``) and NRRD (``.nrrd``/``.nhdr``).

Both are read the way PLUS reads them [IGSIO ``vtkIGSIOMetaImageSequenceIO::ReadImageHeader`` and
``vtkIGSIONrrdSequenceIO::ReadImageHeader``]:

* MetaIO: ``Name = Value`` lines up to and including ``ElementDataFile``, the last header line; the
  pixels follow it (``LOCAL``) or are in the file it names, beside the header.
* NRRD: a ``NRRD000x`` magic line, then ``field: value`` fields, ``key:=value`` pairs and ``#``
  comments, up to an empty line after which the pixels follow -- or, with a ``data file:`` field,
  are in that file (the header may then end at the end of the file).

In both, a name ``Seq_Frame<index>_<Field>`` is a field of frame ``<index>`` (``Seq_Frame0012_Timestamp``);
every other name is a global field. Where PLUS reads leniently (it skips a line without ``=`` with
a warning, and a repeated field silently replaces the first), this reader refuses: a damaged line
is named by its number, so no damaged header is read as good.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import DataError, InputError

__all__ = ["Header", "read_header", "FRAME_FIELD"]

#: A frame field's name: ``Seq_Frame<index>_<Field>``.
FRAME_FIELD = re.compile(r"Seq_Frame(\d+)_(.+)")

#: NRRD field names Teem also accepts without their space.
_NRRD_ALIASES = {"datafile": "data file", "lineskip": "line skip", "byteskip": "byte skip"}


@dataclass
class Header:
    """A sequence file's header.

    Attributes
    ----------
    path : pathlib.Path
        The header file.
    kind : {"metaimage", "nrrd"}
    fields : dict of str -> str
        Global fields (NRRD fields and key/value pairs alike), values stripped.
    frames : dict of int -> dict of str -> str
        Fields of each frame, by frame index.
    lines : dict
        Line number of each field: ``lines[name]`` for a global one, ``lines[(index, name)]`` for a
        frame field (for messages that point at the line).
    data_offset : int or None
        Where the pixels start in ``path`` (attached data); None when they are in ``data_file``.
    data_file : pathlib.Path or None
        The detached data file.
    """

    path: Path
    kind: str
    fields: dict = field(default_factory=dict)
    frames: dict = field(default_factory=dict)
    lines: dict = field(default_factory=dict)
    data_offset: int | None = None
    data_file: Path | None = None

    def where(self, name: str, index: int | None = None) -> str:
        """``"<file> line <n> (<field>)"`` for a message about one field."""
        key = name if index is None else (index, name)
        full = name if index is None else f"Seq_Frame{index:04d}_{name}"
        n = self.lines.get(key)
        return f"{self.path} line {n} ({full})" if n else f"{self.path} ({full})"

    def put(self, name: str, value: str, n: int) -> None:
        """Store one field read on line ``n``; a field given twice is damage."""
        m = FRAME_FIELD.fullmatch(name)
        if name.startswith("Seq_Frame") and not m:
            raise DataError(
                f"{self.path} line {n}: {name[:60]!r} is not a frame field Seq_Frame<index>_<Field>"
            )
        key = (int(m.group(1)), m.group(2)) if m else name
        if key in self.lines:
            raise DataError(
                f"{self.path} line {n}: {name[:60]} is given twice (first on line {self.lines[key]})"
            )
        self.lines[key] = n
        if m:
            self.frames.setdefault(key[0], {})[key[1]] = value
        else:
            self.fields[name] = value


def _data_file(header: Header, name: str, value: str) -> None:
    if not value:
        raise DataError(f"{header.where(name)} is empty; it must name the data file (or be LOCAL)")
    if "%" in value or value.split()[0].upper() == "LIST":
        raise InputError(
            f"{header.where(name)}: a list of data files ({value[:40]!r}) is not supported; write the "
            "pixels into one data file"
        )
    header.data_file = header.path.parent / value
    header.data_offset = None


def _lines(fh, path: Path):
    """``(number, text, complete)`` for each header line; ``complete`` is False for a cut last line."""
    n = 0
    for raw in iter(fh.readline, b""):
        n += 1
        yield n, raw.decode("latin-1").rstrip("\r\n"), raw.endswith(b"\n")


def _read_metaio(fh, header: Header) -> None:
    for n, line, complete in _lines(fh, header.path):
        if not line.strip():
            continue
        if "=" not in line:
            raise DataError(
                f"{header.path} line {n}: {line[:60]!r} is not 'Name = Value'; the header is damaged"
            )
        name, value = (s.strip() for s in line.split("=", 1))
        header.put(name, value, n)
        if name == "ElementDataFile":
            if not complete:
                break  # reported below: a header cut inside its last line
            if value.upper() == "LOCAL":
                header.data_offset = fh.tell()
            else:
                _data_file(header, name, value)
            return
    raise DataError(
        f"{header.path}: the header ends without a complete 'ElementDataFile' line (cut short, or not a "
        "MetaIO sequence file)"
    )


def _read_nrrd(fh, header: Header) -> None:
    for n, line, complete in _lines(fh, header.path):
        if n == 1:
            if not line.startswith("NRRD000"):
                raise DataError(f"{header.path} line 1: {line[:20]!r} is not a NRRD magic line 'NRRD000x'")
            continue
        if not complete and header.data_file is None:
            break
        if line == "":
            if header.data_file is None:
                header.data_offset = fh.tell()
            return
        if line.startswith("#"):
            continue
        if ":=" in line:
            name, value = line.split(":=", 1)
        elif ": " in line:
            name, value = line.split(": ", 1)
            name = _NRRD_ALIASES.get(name.strip(), name)
        else:
            raise DataError(
                f"{header.path} line {n}: {line[:60]!r} is not 'field: value' or 'key:=value'; the header "
                "is damaged"
            )
        name, value = name.strip(), value.strip()
        header.put(name, value, n)
        if name == "data file":
            _data_file(header, name, value)
    if header.data_file is None:
        raise DataError(
            f"{header.path}: the header ends without the empty line that ends a NRRD header (cut short)"
        )


def read_header(path) -> Header:
    """Read the header of a MetaIO or NRRD sequence file (the kind is told by the first bytes).

    Raises
    ------
    InputError
        The file does not exist, or names a list of data files.
    DataError
        The header is cut short or damaged (the message names the line).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(
            f"{path} does not exist; pass a PLUS sequence file (.seq.mha, .igs.mha, .seq.nrrd ...)"
        )
    with open(path, "rb") as fh:
        nrrd = fh.read(7) == b"NRRD000"
        fh.seek(0)
        header = Header(path, "nrrd" if nrrd else "metaimage")
        (_read_nrrd if nrrd else _read_metaio)(fh, header)
    if not nrrd and header.fields.get("ObjectType", "").lower() != "image":
        raise DataError(
            f"{path}: no 'ObjectType = Image' line: not a MetaIO image (a PLUS sequence file starts with it)"
        )
    return header
