"""The files of a study's result store: its JSON manifest and its Parquet part files.

:class:`endolab.studies.StudyStore` decides *what* is stored (keys, deduplication, schema versions and
their upgrades); this module is the only code that reads and writes those files, as the rest of
``endolab.io`` is for sessions and figures. Rows travel as lists of dicts (one per trial) on the way
in and as :class:`pandas.DataFrame` on the way out; Arrow stays inside this module.

Writes are atomic (:func:`endolab.io.provenance.write_bytes`), so a store killed at any instant holds
only whole parts and a whole manifest. A part's name ends in the first 16 hex digits of its sha256
(``part-<ns>-<pid>-<n>-<sha>.parquet``), so that a changed byte anywhere in it is found when it is read
(:func:`read_part_file`); a damaged part is moved aside into ``quarantine/`` (:func:`quarantine_part`).

Concurrent runs on one store share its trials through claims (:mod:`endolab.studies.claims`); the
locks they take are here: :func:`locked` (a short critical section) and :func:`hold_lock` (held for
a run's life, released by the kernel when its process dies), both ``flock`` on Linux and macOS.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import DataError
from .provenance import write_bytes, write_text

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock, so runs on one store do not share work
    fcntl = None

__all__ = [
    "temporary_store",
    "make_store_dir",
    "read_json_file",
    "write_json_file",
    "list_part_files",
    "write_part",
    "read_part_metadata",
    "read_part",
    "PartFile",
    "read_part_file",
    "quarantine_part",
    "list_quarantine",
    "locks_supported",
    "locked",
    "hold_lock",
    "lock_is_held",
    "remove_file",
]

_HASHED = re.compile(r"part-.*-([0-9a-f]{16})\.parquet")


@contextlib.contextmanager
def temporary_store():
    """A fresh, empty store root for the ``with`` block (a temporary directory, deleted afterwards)."""
    with tempfile.TemporaryDirectory(prefix="endolab-study-") as root:
        yield Path(root)


def make_store_dir(path) -> Path:
    """Create the directory ``path`` (and its parents) if it does not exist; returns it as a Path."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    return path


def read_json_file(path, what: str = "file") -> dict | None:
    """The JSON document at ``path``, or None if there is no such file.

    Raises
    ------
    DataError
        The file exists but is not valid JSON (the message names the file and says the store is
        damaged).
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_bytes())
    except (ValueError, RecursionError) as exc:
        raise DataError(f"{path} is not valid JSON ({exc}); the {what} is damaged") from None


def write_json_file(path, obj, *, durable: bool = True) -> Path:
    """Write ``obj`` as indented JSON (with a final newline) to ``path`` atomically.

    ``durable=False``: compact, and without the fsync (for what a power cut may lose, such as claims).
    """
    if durable:
        return write_text(path, json.dumps(obj, indent=2) + "\n")
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, separators=(",", ":")) + "\n")
    os.replace(tmp, path)
    return path


def list_part_files(folder, pattern: str = "part-*.parquet") -> list[Path]:
    """The complete part files in ``folder`` matching ``pattern``, sorted by name (oldest first).

    Hidden files (the temporary files of an interrupted atomic write) are ignored; a missing folder
    has no parts.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.glob(pattern) if not p.name.startswith("."))


def write_part(path, rows: list[dict], metadata: dict[bytes, bytes]) -> Path:
    """Write ``rows`` (one dict per trial) as one zstd-compressed Parquet file, atomically.

    Parameters
    ----------
    path : str or pathlib.Path
        The part file to create, without its hash (``parts/part-<ns>-<pid>-<n>.parquet``): the file
        written is ``...-<sha>.parquet``, with the first 16 hex digits of its sha256. Its folder must
        exist.
    rows : list of dict
        Every key becomes a column (in first-seen order); a value missing from a row is null.
    metadata : dict of bytes to bytes
        The Parquet key-value metadata of the file (the store's schema version and study id).

    Returns
    -------
    pathlib.Path
        The part written (its name carries the hash).
    """
    table = _table(rows).replace_schema_metadata(metadata)
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    data = buf.getvalue()
    path = Path(path)
    sha = hashlib.sha256(data).hexdigest()[:16]
    return write_bytes(path.with_name(f"{path.stem}-{sha}{path.suffix}"), data)


def read_part_metadata(path) -> tuple[dict[bytes, bytes], list[str]]:
    """A part's key-value metadata and column names, without reading its rows."""
    schema = pq.read_schema(path)
    return dict(schema.metadata or {}), list(schema.names)


def read_part(path, columns: list[str] | None = None) -> pd.DataFrame:
    """A part's rows (only ``columns``, those of them it has, if given)."""
    if columns is None:
        return pq.read_table(path).to_pandas()
    return pq.read_table(path, columns=columns).to_pandas()


@dataclass(frozen=True)
class PartFile:
    """A part read whole and checked: its key-value metadata, column names and table."""

    path: Path
    metadata: dict
    columns: list
    table: pa.Table

    def frame(self, columns: list[str] | None = None) -> pd.DataFrame:
        """The rows (only ``columns``, those of them the part has, if given) as a DataFrame."""
        t = self.table if columns is None else self.table.select([c for c in columns if c in self.columns])
        return t.to_pandas()


def read_part_file(path) -> PartFile:
    """Read a whole part and check it: its hash (if its name carries one) and that it parses.

    Raises
    ------
    DataError
        The part is empty, cut, changed or not Parquet (the message names it and says what is wrong).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not data:
        raise DataError(f"{path}: empty (0 bytes)")
    named = _HASHED.fullmatch(path.name)
    if named and hashlib.sha256(data).hexdigest()[:16] != named.group(1):
        raise DataError(f"{path}: its content does not match the sha256 in its name (changed or cut)")
    try:
        table = pq.read_table(pa.BufferReader(data))
    except (pa.ArrowException, OSError, ValueError, IndexError, KeyError, TypeError) as exc:
        raise DataError(f"{path}: not a readable Parquet file ({exc})") from None
    return PartFile(path, dict(table.schema.metadata or {}), list(table.schema.names), table)


def quarantine_part(path, reason: str) -> Path | None:
    """Move a damaged or foreign part into ``quarantine/`` beside it, with ``<name>.reason.txt``.

    Returns
    -------
    pathlib.Path or None
        Where it went; None if it was gone already (another run moved it first).
    """
    path = Path(path)
    folder = path.parent / "quarantine"
    folder.mkdir(exist_ok=True)
    dest = folder / path.name
    try:
        os.replace(path, dest)
    except FileNotFoundError:
        return None
    write_text(folder / f"{path.name}.reason.txt", reason + "\n")
    return dest


def list_quarantine(parts_folder) -> list[tuple[Path, str]]:
    """The parts in ``<parts_folder>/quarantine/`` and why each was moved there."""
    folder = Path(parts_folder) / "quarantine"
    out = []
    for p in sorted(folder.glob("*.parquet")) if folder.is_dir() else []:
        why = folder / f"{p.name}.reason.txt"
        out.append((p, why.read_text().strip() if why.is_file() else "(no reason recorded)"))
    return out


# ---- locks for runs that share a store -------------------------------------------------------------


def locks_supported() -> bool:
    """True where ``flock`` exists (Linux, macOS): concurrent runs on one store then share its trials."""
    return fcntl is not None


@contextlib.contextmanager
def locked(path):
    """Hold an exclusive lock on the file ``path`` (created if missing) for the ``with`` block."""
    with open(path, "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


class _HeldLock:
    def __init__(self, path: Path):
        self.path = path
        self.fh = open(path, "a+b")  # noqa: SIM115 -- held until release(), not a with block
        fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)

    def release(self) -> None:
        """Unlock and delete the lock file."""
        if self.fh is not None:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            self.fh.close()  # closing releases the lock
            self.fh = None


def hold_lock(path) -> _HeldLock:
    """Take an exclusive lock on a new file ``path`` and hold it until ``.release()`` or the process ends."""
    return _HeldLock(Path(path))


def lock_is_held(path) -> bool:
    """True if some process (this one included, through another open file) holds a lock on ``path``."""
    try:
        fh = open(path, "rb")  # noqa: SIM115
    except FileNotFoundError:
        return False
    with fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        return False


def remove_file(path) -> None:
    """Delete ``path`` if it exists."""
    with contextlib.suppress(FileNotFoundError):
        Path(path).unlink()


def _table(rows: list[dict]) -> pa.Table:
    names = list(dict.fromkeys(k for r in rows for k in r))
    return pa.table({n: _column([r.get(n) for r in rows]) for n in names})


def _column(values: list) -> pa.Array:
    """One column; values of mixed kinds (say a number in one trial, a string in another) become text."""
    if all(isinstance(v, list) or v is None for v in values) and any(v is not None for v in values):
        return pa.array(values, type=pa.list_(pa.int64()))
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):
        return pa.array([None if v is None else str(v) for v in values], type=pa.string())
