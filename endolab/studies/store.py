"""The result store of a study: an append-only directory of Parquet part files and a JSON manifest.

Layout (``<root>`` is the store root: ``$ENDOLAB_STUDIES_DIR`` if set, else ``studies/`` under the
working directory)::

    <root>/<name>-<study_id>/
        manifest.json                 schema_version, study_id, the definition, versions, times
        parts/part-<ns>-<pid>-<n>-<sha>.parquet   one per flushed batch of trials (<sha>: of its bytes)
        parts/quarantine/             parts found damaged or foreign, moved aside, with why
        claims/                       which run computes which trials (endolab.studies.claims)

Every part is written atomically (a hidden temporary file in ``parts/``, fsync, then ``os.replace``;
the files are read and written by :mod:`endolab.io.study_files`), so a study killed at any instant
leaves only whole parts: the trials of the batch being written are simply run again on resume, and
none is stored twice.
Nothing is ever rewritten in place; a trial re-run with ``retry_errors`` adds a newer row and
:meth:`StudyStore.load` keeps the newest row of each trial (parts sort by their write time).

Every part is checked as it is read: its bytes against the hash in its name, that it parses, that it
belongs to this study (its metadata's and its rows' ``study_id``), that it has the bookkeeping
columns and that every row's ``(grid_index, trial_index)`` lies in the study. A part that fails
(empty, cut, flipped bytes, junk, another study's) is moved into ``parts/quarantine/`` with a
``.reason.txt`` and named in :attr:`StudyStore.quarantined`; its trials count as not done, so the
next run computes them again. Parts written before parts were named by their hash are checked all
the same, except for the hash.

Columns of a part (schema version 1)
------------------------------------
the grid parameters (one column each), the trial's result columns, and :data:`~endolab.studies.core.
RESERVED_COLUMNS`: ``study_id``; ``grid_index``, ``trial_index`` (the coordinates); ``seed_entropy``
and ``spawn_key`` (the trial's ``SeedSequence(entropy, spawn_key)``); ``status`` (``"ok"`` or
``"error"``), ``error_type``, ``error_message``; ``elapsed_s`` (the trial's own run time on its worker,
s); ``worker`` (``host:pid``); ``code_version`` (endolab's version), ``git_commit`` and ``git_dirty`` (of
the checkout that ran the study, None outside one); ``finished_utc`` (when the batch was stored).
The Parquet key-value metadata carries ``endolab.studies.schema_version`` and ``...study_id``.

Schema versions
---------------
Each part says which version wrote it, and :meth:`StudyStore.load` upgrades older parts as it reads
them, so results written by an older endolab keep loading (a newer version than this code knows is
refused with a message saying to upgrade endolab). **Version 0** is the pre-release layout of the
first prototype: manifest key ``version``; columns ``seed`` (entropy), ``ok`` (bool), ``error``
(``"Type: message"``), ``duration_s``, ``version`` (endolab's); no ``spawn_key``, worker or git columns.
No released endolab wrote it; it is read so that the upgrade path is exercised from the first release.
"""

from __future__ import annotations

import datetime as _dt
import itertools
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError, InputError
from ..io import study_files
from ..io.provenance import jsonable
from .core import RESERVED_COLUMNS, Study

__all__ = ["SCHEMA_VERSION", "StudyStore", "store_path", "default_store", "DEFAULT_STORE"]

#: Version of the store layout this code writes.
SCHEMA_VERSION = 1
#: Default store root (relative to the working directory) when ``$ENDOLAB_STUDIES_DIR`` is not set.
DEFAULT_STORE = "studies"

_META_VERSION = b"endolab.studies.schema_version"
_META_ID = b"endolab.studies.study_id"
_META_VERSION_V0 = b"endolab.studies.version"
_MANIFEST = "manifest.json"
_PARTS = "parts"
_counter = itertools.count()


def default_store() -> Path:
    """The store root used when none is given: ``$ENDOLAB_STUDIES_DIR`` if set, else ``./studies``."""
    env = os.environ.get("ENDOLAB_STUDIES_DIR", "").strip()
    return Path(env).expanduser() if env else Path(DEFAULT_STORE)


def store_path(study: Study, root=None) -> Path:
    """Directory of ``study``'s results under the store root ``root``: ``<root>/<name>-<study_id>``.

    ``root=None``: :func:`default_store`.
    """
    return Path(default_store() if root is None else root) / f"{study.name}-{study.study_id}"


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


class StudyStore:
    """The result directory of one study (see the module docstring).

    Parameters
    ----------
    path : str or pathlib.Path
        The study's directory (``<root>/<name>-<study_id>``); see :meth:`for_study`.
    """

    def __init__(self, path):
        self.path = Path(path)
        #: Parts this object moved into ``parts/quarantine/``, one line each (which and why).
        self.quarantined: list[str] = []

    @classmethod
    def for_study(cls, study: Study, root=None) -> StudyStore:
        """The store of ``study`` under the root directory ``root`` (default :func:`default_store`)."""
        if not isinstance(study, Study):
            raise InputError(f"study must be an endolab.studies.Study; got {type(study).__name__}")
        return cls(store_path(study, root))

    def __repr__(self) -> str:
        return f"StudyStore({str(self.path)!r})"

    # ---- manifest --------------------------------------------------------------------------------

    @property
    def exists(self) -> bool:
        """True once the manifest has been written."""
        return (self.path / _MANIFEST).is_file()

    def manifest(self) -> dict:
        """The manifest, upgraded to the current schema's keys (an :class:`InputError` if missing)."""
        f = self.path / _MANIFEST
        raw = study_files.read_json_file(f, "store")
        if raw is None:
            raise InputError(
                f"store {str(self.path)!r} has no {_MANIFEST}: it is not a study store (or empty)"
            )
        if not isinstance(raw, dict):
            raise DataError(f"{f} is a JSON {type(raw).__name__}, not a study manifest; the store is damaged")
        return _upgrade_manifest(raw, f)

    def open(self, study: Study, *, description: str = "") -> dict:
        """Create the directory and manifest for ``study``, or check that they belong to it.

        An older manifest is rewritten in the current layout (parts are never rewritten).
        """
        study_files.make_store_dir(self.path / _PARTS)
        if self.exists:
            man = self.manifest()
            if man["study_id"] != study.study_id:
                raise InputError(
                    f"store {str(self.path)!r} holds study {man['study_id']}, not {study.study_id} "
                    f"({study.name}); use another store directory"
                )
            stored = study_files.read_json_file(self.path / _MANIFEST, "store")
            if stored.get("schema_version") != SCHEMA_VERSION:
                self._write_manifest({**man, "updated_utc": _utc_now()})
            return man
        man = {
            "schema_version": SCHEMA_VERSION,
            "study_id": study.study_id,
            "definition": study.definition(),
            "description": description or study.description,
            "n_trials": study.n_trials,
            "parameters": study.parameter_names,
            "created_utc": _utc_now(),
            "updated_utc": _utc_now(),
        }
        self._write_manifest(man)
        return man

    def _write_manifest(self, man: dict) -> None:
        study_files.write_json_file(self.path / _MANIFEST, jsonable(man, "manifest"))

    # ---- parts -----------------------------------------------------------------------------------

    def part_files(self) -> list[Path]:
        """Every complete part, oldest first (temporary files of an interrupted write are ignored)."""
        return study_files.list_part_files(self.path / _PARTS)

    def append(self, rows: list[dict], *, study_id: str) -> Path | None:
        """Write ``rows`` (one dict per trial) as a new part, atomically; returns its path (None if empty)."""
        if not rows:
            return None
        meta = {_META_VERSION: str(SCHEMA_VERSION).encode(), _META_ID: study_id.encode()}
        name = f"part-{time.time_ns():020d}-{os.getpid()}-{next(_counter):06d}.parquet"
        return study_files.write_part(self.path / _PARTS / name, rows, meta)  # the name gets its hash

    def quarantine(self) -> list[tuple[Path, str]]:
        """The parts in ``parts/quarantine/`` (moved there by any run) and why each was."""
        return study_files.list_quarantine(self.path / _PARTS)

    def done_keys(self, *, include_errors: bool = True, study: Study | None = None) -> set[tuple[int, int]]:
        """Coordinates ``(grid_index, trial_index)`` of the trials stored (optionally only the ok ones)."""
        df = self.load(columns=["grid_index", "trial_index", "status"], study=study)
        if not include_errors:
            df = df[df.status == "ok"]
        return set(zip(df.grid_index.astype(int), df.trial_index.astype(int), strict=True))

    def load(
        self, *, columns: list[str] | None = None, dedupe: bool = True, study: Study | None = None
    ) -> pd.DataFrame:
        """Every stored trial as one DataFrame, sorted by ``(grid_index, trial_index)``.

        Each part is checked first (see the module docstring); a damaged or foreign one is moved into
        ``parts/quarantine/`` and left out (:attr:`quarantined` says which and why).

        Parameters
        ----------
        columns : list of str, optional
            Read only these columns (after upgrading old parts).
        dedupe : bool
            Keep only the newest row of each trial (rows repeat only after ``retry_errors``).
        study : Study, optional
            What the parts must belong to when the store has no manifest (else the manifest says).

        Raises
        ------
        DataError
            The store has parts but no manifest, and no ``study`` to check them against.
        """
        parts = self.part_files()
        man = self._identity(study, parts)
        keys = ["grid_index", "trial_index"]
        read = None if columns is None else list(dict.fromkeys([*keys, *columns]))
        frames = [f for f in (self._checked_part(p, man, read) for p in parts) if f is not None and len(f)]
        if not frames:
            return pd.DataFrame({c: [] for c in (columns or RESERVED_COLUMNS)})
        df = pd.concat(frames, ignore_index=True, sort=False)
        if dedupe:
            df = df.drop_duplicates(keys, keep="last")
        df = df.sort_values(keys, kind="stable").reset_index(drop=True)
        return df if columns is None else df[[c for c in columns if c in df.columns]]

    def _identity(self, study: Study | None, parts: list[Path]) -> dict:
        """The manifest, or (without one) the definition of ``study``, to check parts against."""
        if self.exists:
            return self.manifest()
        if study is not None:
            return {"study_id": study.study_id, "definition": study.definition()}
        if parts:
            raise DataError(
                f"store {str(self.path)!r} has {len(parts)} parts but no {_MANIFEST} (deleted or lost): "
                "'endolab study run' writes it again from the study and checks the parts against it"
            )
        return {"study_id": None, "definition": {"grid": [], "trials": 0}}

    def _checked_part(self, path: Path, manifest: dict, columns) -> pd.DataFrame | None:
        """A part's rows, or None after moving a damaged or foreign part into quarantine."""
        try:
            part = study_files.read_part_file(path)
            df = _read_part(part, manifest, columns)
        except DataError as exc:
            reason = str(exc).removeprefix(f"{path}: ")
            if study_files.quarantine_part(path, reason) is not None:
                self.quarantined.append(f"{path.name}: {reason}; moved to {_PARTS}/quarantine/")
            return None
        return df


# ---- reading and upgrading ----------------------------------------------------------------------


def _part_version(meta: dict, path: Path) -> int:
    raw = meta.get(_META_VERSION, meta.get(_META_VERSION_V0))
    if raw is None:
        raise DataError(f"{path}: has no {_META_VERSION.decode()} metadata: it was not written by endolab")
    try:
        version = int(raw)
    except ValueError:
        raise DataError(f"{path}: its schema version {raw!r} is not a number") from None
    if version > SCHEMA_VERSION:
        raise InputError(
            f"{path} was written with store schema {version}, newer than this endolab reads "
            f"({SCHEMA_VERSION}); upgrade endolab to load it"
        )
    return version


_CHECKED = ["study_id", "grid_index", "trial_index", "status"]


def _read_part(part: study_files.PartFile, manifest: dict, columns) -> pd.DataFrame:
    """The rows of a part that belongs to the study of ``manifest`` (upgraded); DataError if it does not."""
    version = _part_version(part.metadata, part.path)
    expected = manifest.get("study_id")
    owner = part.metadata.get(_META_ID)
    if version >= 1 and owner is not None and owner.decode(errors="replace") != expected:
        raise DataError(f"{part.path}: belongs to study {owner.decode(errors='replace')}, not {expected}")
    if version == SCHEMA_VERSION:
        _check_rows(part.frame(_CHECKED), manifest, part.path)
        return part.frame(columns)
    df = part.frame()
    while version < SCHEMA_VERSION:
        df = _UPGRADES[version](df, manifest)
        version += 1
    _check_rows(df, manifest, part.path)
    return df if columns is None else df[[c for c in columns if c in df.columns]]


def _check_rows(df: pd.DataFrame, manifest: dict, path: Path) -> None:
    """DataError unless every row is a trial of the manifest's study (coordinates, id, status)."""
    missing = [c for c in _CHECKED if c not in df.columns]
    if missing:
        raise DataError(f"{path}: has no column {', '.join(map(repr, missing))}: it is not a part of a study")
    d = manifest.get("definition") or {}
    n_points, trials = len(d.get("grid", [])), d.get("trials", 0)
    g, t = df["grid_index"], df["trial_index"]
    in_grid = pd.api.types.is_integer_dtype(g) and pd.api.types.is_integer_dtype(t)
    if not in_grid or not ((g >= 0) & (g < n_points) & (t >= 0) & (t < trials)).all():
        raise DataError(
            f"{path}: holds trials outside this study's {n_points} grid points x {trials} trials "
            "(another study's part?)"
        )
    if not (df["study_id"] == manifest.get("study_id")).all():
        other = next(v for v in df["study_id"] if v != manifest.get("study_id"))
        raise DataError(f"{path}: holds rows of study {other}, not {manifest.get('study_id')}")
    if not df["status"].isin(["ok", "error"]).all():
        raise DataError(f"{path}: has a status other than 'ok' and 'error'")


def _split_error(text) -> tuple:
    if not isinstance(text, str) or not text:
        return None, None
    kind, sep, msg = text.partition(": ")
    return (kind, msg) if sep else ("Exception", text)


def _v0_to_v1(df: pd.DataFrame, manifest: dict) -> pd.DataFrame:
    """Schema 0 -> 1: rename and split the bookkeeping columns (see the module docstring)."""
    out = df.drop(columns=["seed", "ok", "error", "duration_s", "version"])
    err = [_split_error(e) for e in df["error"]]
    out["study_id"] = manifest.get("study_id")
    out["seed_entropy"] = df["seed"].astype("int64")
    out["spawn_key"] = [
        np.array([g, t], dtype=np.int64) for g, t in zip(df.grid_index, df.trial_index, strict=True)
    ]
    out["status"] = np.where(df["ok"].astype(bool), "ok", "error")
    out["error_type"] = [e[0] for e in err]
    out["error_message"] = [e[1] for e in err]
    out["elapsed_s"] = df["duration_s"].astype(float)
    out["worker"] = None
    out["code_version"] = df["version"]
    out["git_commit"] = None
    out["git_dirty"] = None
    out["finished_utc"] = None
    return out


_UPGRADES = {0: _v0_to_v1}


def _upgrade_manifest(raw: dict, path: Path) -> dict:
    version = raw.get("schema_version", raw.get("version"))
    if not isinstance(version, int):
        raise DataError(f"{path} has no schema_version; it is not a study manifest")
    if version > SCHEMA_VERSION:
        raise InputError(
            f"{path} has store schema {version}, newer than this endolab reads ({SCHEMA_VERSION}); "
            "upgrade endolab"
        )
    if version == 0:
        d = raw.get("study")
        if (
            not isinstance(d, dict)
            or not isinstance(d.get("grid"), list)
            or not isinstance(d.get("trials"), int)
        ):
            raise DataError(f"{path} has no study definition (grid, trials); the store is damaged")
        raw = {
            "schema_version": SCHEMA_VERSION,
            "study_id": raw.get("study_id"),
            "definition": d,
            "description": "",
            "n_trials": len(d["grid"]) * int(d["trials"]),
            "parameters": list(dict.fromkeys(k for p in d["grid"] for k in p)),
            "created_utc": raw.get("created_utc"),
            "updated_utc": raw.get("created_utc"),
            "upgraded_from": 0,
        }
    d = raw.get("definition")
    ok = isinstance(raw.get("study_id"), str) and isinstance(d, dict)
    if not ok or not isinstance(d.get("grid"), list) or not isinstance(d.get("trials"), int):
        raise DataError(f"{path} has no study_id or definition (grid, trials); the store is damaged")
    return raw
