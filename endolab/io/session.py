"""Crash-safe, append-only recording sessions (spec ``ndi_acquisition.md`` Part C) and their reader.

Layout of a session folder (format ``endolab-session`` v1)::

    <session>/
      manifest.json                 written at start ("recording"), atomically replaced at close ("closed")
      CLOSED                        created last; its absence means the recording did not finish
      tracker/<dev>.poses.jsonl     one JSON object per (poll, tool)
      tracker/<dev>.events.jsonl    errors, recoveries, warnings, re-enumerations
      tracker/roms/<sha256>.rom     tool definition files used
      video/<cam>.json              camera description
      video/<cam>.<seg>.mjpeg       concatenated JPEG frames, append-only, rolled every segment_frames
      video/<cam>.<seg>.index.jsonl one line per frame: offset, length, CRC32, host timestamps
      video/stills/<cam>.<i>.png    lossless snapshots (calibration captures)
      sync/clock.jsonl              clock pairs and each tracker's frame-clock fit, about every second

Crash safety: every record is one ``write()`` of a complete line to a file opened unbuffered, so a
killed process leaves at most a torn last line, which the reader drops. ``fsync`` runs every
``flush_interval_s`` or ``flush_records`` records; a video segment's data is fsynced *before* the
index lines that point into it are written, so no index entry can point past durable data. The
manifest is replaced by write-temp, fsync, rename, fsync(dir); at close it records every file's size
and sha256, the line counts, and how the recording ended (``ended``: ``finished``, ``stopped by
user`` or ``error: <message>``; ``stopped_by``). :class:`Session` reads finished and unfinished
sessions alike and checks what it reads (:mod:`endolab.io.session_check`): the files against the
manifest, every line's structure, every video frame's length and CRC32; damage refuses the session
unless the caller asks for the readable part.

Pose records (``poses.jsonl``)::

    {"seq": 1042, "t_tx_ns": ..., "t_rx_ns": ..., "dev": "ndi0", "tool": "scope", "ph": "0A", "frame": 223416,
     "state": "OK", "q": [q0, qx, qy, qz], "t_mm": [x, y, z], "err": 0.57, "err_kind": "indicator",
     "port_status": 49, "sys_status": 0, "reply": "BX", "dup": false, "poll_size": 2}

``q`` and ``t_mm`` are exactly as received (null without a transform); times are host
``time.monotonic_ns()``; ``poll_size`` is the number of lines of the poll (one per tool), so a reader
knows a poll that lost lines (sessions recorded before it was added have none).

Clock records (``sync/clock.jsonl``, spec C.4/C.7): ``{"t_mono_ns", "t_real_ns", "dev", "frame_fit":
{"a_ns", "b_ns_per_frame", "n", "resid_ns_rms", "b_se_ns", "drift_ppm", ...}}`` -- the live model
``host time ~= a + b * frame`` of :mod:`endolab.io.ndi.timesync`; the wall-clock pair converts
monotonic times to UTC. :meth:`Session.frame_times_ns` refits the model on the whole recording.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform
import secrets
import shutil
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError, InputError
from . import session_check as check
from .session_lock import hold_writer_lock, recording_now, release_writer_lock
from .tracking import TrackerFrame

__all__ = [
    "Recorder",
    "Session",
    "VideoIndexEntry",
    "FORMAT",
    "FORMAT_VERSION",
    "atomic_write_json",
    "session_checksum",
    "session_size_bytes",
    "replace_session_folder",
    "ending_of",
    "DAMAGED_MODES",
]

FORMAT, FORMAT_VERSION = "endolab-session", 1


def _session_files(path) -> list[Path]:
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"path must be a session folder; {str(root)!r} is not a directory")
    return sorted(q for q in root.rglob("*") if q.is_file())


def session_checksum(path) -> str:
    """sha256 of a session folder's content: over the sorted ``relative path:sha256`` lines of every file
    but ``manifest.json`` (which holds the recording time, not content); the value ``data/README.md``
    lists for each shipped session.

    Parameters
    ----------
    path : str or pathlib.Path
        The session folder.

    Returns
    -------
    str
        64 hex digits.
    """
    root = Path(path)
    h = hashlib.sha256()
    for p in _session_files(root):
        if p.name != "manifest.json":
            h.update(f"{p.relative_to(root)}:{hashlib.sha256(p.read_bytes()).hexdigest()}\n".encode())
    return h.hexdigest()


def session_size_bytes(path) -> int:
    """Total size of the files of a session folder, bytes."""
    return sum(p.stat().st_size for p in _session_files(path))


def replace_session_folder(path, *, force: bool) -> Path:
    """Make room for a new session at ``path``: an existing folder is deleted if ``force``, else refused.

    Parameters
    ----------
    path : str or pathlib.Path
        The session folder a recording is about to create.
    force : bool
        Delete an existing folder (``--force`` of ``endolab record-dataset``).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    InputError
        ``path`` exists and ``force`` is False (nothing is deleted), or it is a file, not a folder.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{path} is a file, not a session folder; choose another path")
        if not force:
            raise InputError(f"{path} exists; pass --force to replace it")
        shutil.rmtree(path)
    return path


def _utc() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_json(path: Path, obj) -> None:
    """Write ``obj`` as JSON to ``path`` atomically and durably (temp, fsync, rename, fsync dir)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=1, sort_keys=False)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _num(v: float):
    return None if v is None or not np.isfinite(v) else float(v)


class _AppendFile:
    """An unbuffered append-only file: one ``write`` per record."""

    def __init__(self, path: Path):
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        self.size = os.fstat(self.fd).st_size
        self.unsynced = 0

    def write(self, data: bytes) -> int:
        off = self.size
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]
        self.size += len(data)
        self.unsynced += 1
        return off

    def sync(self) -> None:
        if self.unsynced:
            os.fsync(self.fd)
            self.unsynced = 0

    def close(self) -> None:
        self.sync()
        os.close(self.fd)


class _VideoStream:
    def __init__(self, folder: Path, cam: str, segment_frames: int):
        self.folder, self.cam, self.segment_frames = folder, cam, segment_frames
        self.seg, self.n, self.in_seg = -1, 0, 0
        self.data = self.index = None
        self.pending: list[bytes] = []
        self._roll()

    def _roll(self) -> None:
        self.flush()
        if self.data is not None:
            self.data.close()
            self.index.close()
        self.seg += 1
        self.in_seg = 0
        stem = self.folder / f"{self.cam}.{self.seg:06d}"
        self.data = _AppendFile(Path(f"{stem}.mjpeg"))
        self.index = _AppendFile(Path(f"{stem}.index.jsonl"))

    def add(self, jpeg: bytes, meta: dict) -> int:
        if self.in_seg >= self.segment_frames:
            self._roll()
        off = self.data.write(jpeg)
        rec = {"i": self.n, "seg": self.seg, "off": off, "len": len(jpeg), "crc32": zlib.crc32(jpeg), **meta}
        self.pending.append((json.dumps(rec) + "\n").encode())
        self.n += 1
        self.in_seg += 1
        return self.n - 1

    def flush(self) -> None:
        if self.data is None:
            return
        self.data.sync()  # the data first: no index line may point past durable bytes
        if self.pending:
            self.index.write(b"".join(self.pending))
            self.pending.clear()
        self.index.sync()

    def close(self) -> None:
        self.flush()
        self.data.close()
        self.index.close()


class Recorder:
    """Write one session folder; safe to kill at any moment.

    Parameters
    ----------
    root : str or Path
        Parent directory; the session folder ``root/<session_id>`` is created.
    session_id : str, optional
        Default: UTC time plus a random suffix, e.g. ``2025-06-03T14-05-22Z_7f3a``.
    flush_interval_s : float
        Longest time between fsyncs (s).
    flush_records : int
        Most records between fsyncs of one file.
    segment_frames : int
        Video frames per MJPEG segment.
    jpeg_quality : int
        Quality of frames given as images (JPEG bytes are stored as given).
    metadata : dict, optional
        Extra manifest entries (e.g. ``{"experiment": "pivot"}``).
    """

    def __init__(
        self,
        root,
        *,
        session_id: str | None = None,
        flush_interval_s: float = 0.25,
        flush_records: int = 64,
        segment_frames: int = 1800,
        jpeg_quality: int = 95,
        metadata: dict | None = None,
    ):
        if session_id is None:
            session_id = time.strftime("%Y-%m-%dT%H-%M-%SZ", time.gmtime()) + "_" + secrets.token_hex(2)
        self.path = Path(root) / session_id
        if self.path.exists():
            raise InputError(f"session folder {self.path} exists; choose another session_id or root")
        root = Path(root)
        self._made = [d for d in (root, *root.parents) if not d.exists()]  # removed again by discard()
        for sub in ("tracker/roms", "video/stills", "sync"):
            (self.path / sub).mkdir(parents=True)
        self._lock = hold_writer_lock(self.path)
        self.flush_interval_s, self.flush_records = float(flush_interval_s), int(flush_records)
        self.segment_frames, self.jpeg_quality = int(segment_frames), int(jpeg_quality)
        self._files: dict[str, _AppendFile] = {}
        self._video: dict[str, _VideoStream] = {}
        self._counts: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self.closed = False
        self.manifest = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "session_id": session_id,
            "status": "recording",
            "created_utc": _utc(),
            "software": _software(),
            "timebase": {"primary": "host_monotonic_ns", "host": platform.node()},
            "devices": {},
            "calibration": {"temporal_offset_s": {}, "refs": []},
            "counts": {},
            **(metadata or {}),
        }
        atomic_write_json(self.path / "manifest.json", self.manifest)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        """Close the session, recording how it ended: an exception leaving the block is its end."""
        if exc_type is None:
            self.close()
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close(ended="stopped by user", stopped_by="interrupt")
        else:
            self.close(ended=ending_of(exc), stopped_by="error")

    # ---- devices -----------------------------------------------------------------------------------

    def add_tracker(self, dev: str, **info) -> None:
        """Declare a tracker ``dev`` (profile, transport, tools, frame rate ...; JSON-able values)."""
        self.manifest["devices"][dev] = {"kind": "tracker", **info}
        atomic_write_json(self.path / "manifest.json", self.manifest)

    def add_camera(self, cam: str, **info) -> None:
        """Declare a camera ``cam`` (width, height, fps, source ...); opens its first segment."""
        if cam in self._video:
            raise InputError(f"camera {cam!r} was already added")
        desc = {"kind": "video", "codec": "jpeg", "file_pattern": f"video/{cam}.*.mjpeg", **info}
        self.manifest["devices"][cam] = desc
        atomic_write_json(self.path / "video" / f"{cam}.json", desc)
        atomic_write_json(self.path / "manifest.json", self.manifest)
        self._video[cam] = _VideoStream(self.path / "video", cam, self.segment_frames)

    def add_rom(self, rom: bytes) -> str:
        """Store a tool definition file, content-addressed; returns its sha256."""
        sha = hashlib.sha256(rom).hexdigest()
        path = self.path / "tracker" / "roms" / f"{sha}.rom"
        if not path.exists():
            path.write_bytes(rom)
        return sha

    # ---- records -----------------------------------------------------------------------------------

    def _file(self, rel: str) -> _AppendFile:
        f = self._files.get(rel)
        if f is None:
            f = self._files[rel] = _AppendFile(self.path / rel)
        return f

    def _append(self, rel: str, lines: list[str], key: str) -> None:
        f = self._file(rel)
        f.write("".join(lines).encode())
        self._counts[key] = self._counts.get(key, 0) + len(lines)
        if f.unsynced >= self.flush_records:
            f.sync()
        self._maybe_flush()

    def write_frame(self, frame: TrackerFrame, *, err_kind: str = "") -> None:
        """Append one tracker poll: one line per tool."""
        lines = []
        for i, tool in enumerate(frame.tools):
            has = bool(np.isfinite(frame.q_wxyz[i]).all())
            rec = {
                "seq": frame.seq,
                "t_tx_ns": frame.t_tx_ns,
                "t_rx_ns": frame.t_rx_ns,
                "dev": frame.dev,
                "tool": tool,
                "ph": f"{frame.handles[i]:02X}",
                "frame": int(frame.frame[i]) if frame.frame[i] >= 0 else None,
                "state": frame.state[i],
                "q": frame.q_wxyz[i].tolist() if has else None,
                "t_mm": frame.t_mm[i].tolist() if has else None,
                "err": _num(frame.error[i]),
                "err_kind": err_kind,
                "port_status": int(frame.port_status[i]) if frame.port_status[i] >= 0 else None,
                "sys_status": frame.system_status,
                "reply": frame.reply,
                "dup": bool(frame.dup[i]),
                "poll_size": len(frame.tools),
            }
            lines.append(json.dumps(rec) + "\n")
        if lines:
            self._append(f"tracker/{frame.dev}.poses.jsonl", lines, f"{frame.dev}.poses")

    def write_events(self, events) -> None:
        """Append driver events (dicts with ``t_ns``, ``dev``, ``type``, ``detail``)."""
        by_dev: dict[str, list[str]] = {}
        for e in events:
            by_dev.setdefault(e.get("dev", "ndi0"), []).append(json.dumps(e, default=str) + "\n")
        for dev, lines in by_dev.items():
            self._append(f"tracker/{dev}.events.jsonl", lines, f"{dev}.events")

    def write_clock(self, dev: str, frame_fit=None) -> None:
        """Append a clock record: host monotonic and wall-clock time now, and ``dev``'s frame-clock fit.

        ``frame_fit`` is a :class:`~endolab.io.ndi.timesync.FrameClockFit` (or its ``to_json()``
        dict), or None when the tracker has no fit yet (the clock pair alone is still recorded).
        """
        fit = frame_fit.to_json() if hasattr(frame_fit, "to_json") else frame_fit
        rec = {"t_mono_ns": time.monotonic_ns(), "t_real_ns": time.time_ns(), "dev": dev, "frame_fit": fit}
        self._append("sync/clock.jsonl", [json.dumps(rec) + "\n"], "clock")

    def write_video_frame(
        self,
        cam: str,
        image=None,
        *,
        jpeg: bytes | None = None,
        t_grab_ns: int,
        t_retrieve_ns: int | None = None,
        **meta,
    ) -> int:
        """Append one video frame (a BGR image (H, W, 3) uint8, or its JPEG bytes); returns its index."""
        stream = self._video.get(cam)
        if stream is None:
            raise InputError(f"camera {cam!r} was not added; call add_camera({cam!r}, ...) first")
        if jpeg is None:
            jpeg = _encode_jpeg(image, self.jpeg_quality)
        h, w = image.shape[:2] if image is not None else (meta.pop("h", None), meta.pop("w", None))
        i = stream.add(
            jpeg,
            {
                "t_grab_ns": int(t_grab_ns),
                "t_retrieve_ns": int(t_retrieve_ns or t_grab_ns),
                "w": w,
                "h": h,
                **meta,
            },
        )
        self._counts[f"{cam}.frames"] = stream.n
        self._maybe_flush()
        return i

    def write_still(self, cam: str, image, index: int) -> Path:
        """Save a lossless PNG snapshot ``video/stills/<cam>.<index>.png`` (atomic)."""
        import cv2

        ok, buf = cv2.imencode(".png", np.asarray(image), [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise InputError("image could not be encoded as PNG; pass a (H, W) or (H, W, 3) uint8 array")
        path = self.path / "video" / "stills" / f"{cam}.{int(index):06d}.png"
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(buf.tobytes())
        os.replace(tmp, path)
        return path

    def write_json(self, name: str, obj) -> Path:
        """Write a side document ``<session>/<name>`` (JSON, atomic and durable); returns its path.

        For what belongs to an experiment rather than to the tracker and video streams (detected
        corners, a stereo calibration, the simulation's truth); :meth:`Session.read_json` reads it.
        """
        path = self.path / _side_name(name)
        atomic_write_json(path, obj)
        return path

    # ---- durability --------------------------------------------------------------------------------

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """fsync every stream now (video data before its index)."""
        for f in self._files.values():
            f.sync()
        for v in self._video.values():
            v.flush()
        self._last_flush = time.monotonic()

    def __del__(self):
        release_writer_lock(getattr(self, "_lock", None))  # a recorder nobody can reach writes no more

    def discard(self) -> None:
        """Close every file and delete the session folder: for a recording that never started.

        A failed start must not leave a folder that looks like a (empty) session.
        """
        for f in self._files.values():
            f.close()
        for v in self._video.values():
            v.close()
        self._files, self._video = {}, {}
        self.closed = True
        release_writer_lock(self._lock)
        self._lock = None
        shutil.rmtree(self.path, ignore_errors=True)
        for d in self._made:  # the --out folders this recorder made, deepest first, if still empty
            try:
                d.rmdir()
            except OSError:
                break

    def close(self, *, ended: str = "finished", stopped_by: str | None = None) -> None:
        """Flush, finalise the manifest (``"closed"``, counts, sizes, hashes) and create ``CLOSED``.

        Parameters
        ----------
        ended : str
            How the recording ended, recorded as the manifest's ``ended``: ``"finished"``, ``"stopped
            by user"`` or ``"error: <message>"`` (:func:`ending_of`).
        stopped_by : str, optional
            What stopped it, in the recorder's words (``limit``, ``end_of_source``, ``stop``,
            ``interrupt``, ``error``), recorded as ``stopped_by``.
        """
        if self.closed:
            return
        if ended not in check.ENDINGS[:2] and not ended.startswith("error: "):
            raise InputError(
                f"ended must be 'finished', 'stopped by user' or 'error: <message>'; got {ended!r}"
            )
        for f in self._files.values():
            f.close()
        for v in self._video.values():
            v.close()
        integrity = {}
        for p in sorted(self.path.rglob("*")):
            if p.is_file() and p.name != "manifest.json":
                integrity[str(p.relative_to(self.path))] = {
                    "bytes": p.stat().st_size,
                    "sha256": hashlib.sha256(p.read_bytes()).hexdigest(),
                }
        self.manifest.update(
            status="closed", closed_utc=_utc(), counts=dict(self._counts), integrity={"files": integrity}
        )
        self.manifest["ended"] = ended
        if stopped_by is not None:
            self.manifest["stopped_by"] = stopped_by
        atomic_write_json(self.path / "manifest.json", self.manifest)
        (self.path / "CLOSED").touch()
        _fsync_dir(self.path)
        self.closed = True
        release_writer_lock(self._lock)
        self._lock = None


def ending_of(exc: BaseException) -> str:
    """The manifest's ``ended`` for a recording ended by ``exc``: ``"error: <type>: <message>"``, one line."""
    text = " ".join(str(exc).split()) or "(no message)"
    return f"error: {type(exc).__name__}: {text}"[:2000]


def _encode_jpeg(image, quality: int) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", np.asarray(image), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise InputError("image could not be encoded as JPEG; pass a (H, W) or (H, W, 3) uint8 array")
    return buf.tobytes()


def _software() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name, dist in (
        ("endolab", "endolab"),
        ("numpy", "numpy"),
        ("pyserial", "pyserial"),
        ("opencv", "opencv-python-headless"),
    ):
        try:
            out[name] = version(dist)
        except PackageNotFoundError:
            pass
    return out


# --------------------------------------------------------------------------------------------------
# reading

#: What :class:`Session` does with a damaged session: refuse it (raise DataError) or read what is intact.
DAMAGED_MODES = ("refuse", "readable")


@dataclass(frozen=True)
class VideoIndexEntry:
    """One indexed video frame (see the module docstring)."""

    i: int
    seg: int
    off: int
    len: int
    crc32: int
    t_grab_ns: int
    t_retrieve_ns: int
    w: int | None
    h: int | None


class Session:
    """Read a session folder, finished or not (crash-tolerant, nothing is repaired on disk).

    A closed session checks itself when it is opened: every file the manifest lists must be there
    with its recorded size, and no file may have been added (the fast check); ``verify=True`` also
    compares every file's sha256 and line counts with the manifest and reads every line and video
    frame (:meth:`verify`). Each line is checked as it is read (a pose record without ``seq``, a JSON
    scalar, ``"ph": null`` are damage, named by file and line), and each video frame by its CRC32.
    A torn last line is dropped only in an unfinished session (the crash rule); in a closed one the
    file was cut.

    Damage refuses the session (``DataError``) unless the caller asks for what is intact:
    ``Session(path, damaged="readable")`` reads every line and frame that passes, drops the polls a
    damaged line may have belonged to, and lists what it found in :attr:`problems`. A line whose
    value was changed but stays well formed (a digit for a digit) passes every check but its file's
    hash: the file is named in :attr:`problems`, and its lines are read as they are.

    Parameters
    ----------
    path : str or Path
        The session folder.
    verify : bool
        Check sha256 hashes, line counts and every line and frame now (reads every byte).
    damaged : {"refuse", "readable"}
        ``"refuse"`` (default): damage raises :class:`~endolab.errors.DataError` naming the file and
        line or frame. ``"readable"``: damage is listed in :attr:`problems` and skipped.

    Attributes
    ----------
    manifest : dict
    closed : bool
        True if the recording was closed (``CLOSED`` exists).
    ending : str
        How the recording ended: ``finished``, ``stopped by user``, ``error: <message>``, or
        ``unfinished: the recorder was killed at about t=... s`` (see :meth:`summary`).
    problems : list of str
        Damage found so far, one line each, naming the file and the line or frame.
    notes : list of str
        What could not be checked (a manifest without sizes and hashes).

    Raises
    ------
    InputError
        ``path`` is not a session folder (no ``manifest.json``).
    DataError
        The manifest is damaged, or (with ``damaged="refuse"``) a file is.
    """

    def __init__(self, path, *, verify: bool = False, damaged: str = "refuse"):
        if damaged not in DAMAGED_MODES:
            raise InputError(f"damaged must be 'refuse' or 'readable'; got {damaged!r}")
        self.path = Path(path)
        mpath = self.path / "manifest.json"
        if not mpath.is_file():
            raise InputError(f"{self.path} is not an endolab session: manifest.json is missing")
        manifest, why = check.parse_manifest(mpath.read_bytes(), str(mpath), FORMAT, FORMAT_VERSION)
        if manifest is None:
            raise DataError(f"{why}; the session cannot be read")
        self.manifest = manifest
        self.closed = (self.path / "CLOSED").exists()
        self.damaged = damaged
        self.problems: list[str] = []
        self.notes: list[str] = []
        self._damaged_files: set[str] = set()
        self._video_cache: dict[str, list[VideoIndexEntry]] = {}
        self.ending = check.describe_ending(self.path, manifest, self.closed, live=recording_now(self.path))
        if self.finalised:
            problems, self.notes = check.integrity_problems(self.path, manifest, hashes=False)
            self._damage(problems)
        elif self.closed:
            self._damage(["CLOSED exists but manifest.json says 'recording': the manifest was not finalised"])
        if verify:
            self.verify()

    @property
    def finalised(self) -> bool:
        """True when the manifest was finalised (``"status": "closed"``): its sizes and hashes apply."""
        return self.manifest.get("status") == "closed"

    def _damage(self, problems: list[str], files=()) -> None:
        """Refuse the session (``damaged="refuse"``) or note ``problems`` (``"readable"``)."""
        if not problems:
            return
        self._damaged_files.update(files or (p.split(":")[0] for p in problems))
        new = [p for p in problems if p not in self.problems]
        self.problems.extend(new)
        if self.damaged == "refuse":
            more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
            raise DataError(
                f"session {self.path} is damaged: {problems[0]}{more}. 'endolab verify {self.path}' "
                "lists every problem; Session(path, damaged='readable') (replay --readable) reads the rest"
            )

    def verify(self) -> list[str]:
        """Check everything: sizes, sha256 hashes and line counts against the manifest, every line and
        every video frame.

        Returns
        -------
        list of str
            Every problem found (also in :attr:`problems`), one line each; empty when the session is
            whole.

        Raises
        ------
        DataError
            With ``damaged="refuse"``, at the first damage found.
        """
        if self.finalised:
            problems, _ = check.integrity_problems(self.path, self.manifest, hashes=True)
            self._damage(problems + check.count_problems(self.path, self.manifest))
        for dev in self.trackers:
            self.tracker_frames(dev)
            self.events(dev)
        self._read("sync/clock.jsonl", check.check_clock_record)
        for cam in self.cameras:
            self.video_index(cam)
        return list(self.problems)

    def summary(self) -> str:
        """What the session holds, how the recording ended first (several lines, no trailing newline)."""
        lines = [f"session {self.path}: {self.ending}"]
        for dev in self.trackers:
            frames = self.tracker_frames(dev)
            tools = list(dict.fromkeys(t for f in frames for t in f.tools))
            lines.append(f"  tracker {dev}: {len(frames)} polls of {', '.join(tools) or 'no tool'}")
        lines += [f"  camera {cam}: {len(self.video_index(cam))} frames" for cam in self.cameras]
        lines += [f"  note: {n}" for n in self.notes]
        lines += [f"  damaged: {p}" for p in self.problems]
        return "\n".join(lines)

    # ---- streams -----------------------------------------------------------------------------------

    def _bytes(self, rel: str) -> bytes | None:
        """The content of ``<session>/<rel>`` (None if there is no such file), checked against its
        sha256 in the manifest of a closed session: whatever is read is read as recorded."""
        path = self.path / rel
        if not path.is_file():
            return None
        data = path.read_bytes()
        why = None if rel in self._damaged_files else check.hash_problem(self.manifest, rel, data)
        self._damage([why] if why else [], [rel])
        return data

    def _read(self, rel: str, checker) -> check.JsonlRead:
        read = check.read_jsonl(self._bytes(rel), rel, checker, torn_ok=not self.finalised)
        self._damage(read.problems, [rel])
        return read

    @property
    def trackers(self) -> list[str]:
        """Tracker device names, from the manifest and from the pose files present."""
        names = {k for k, v in self.manifest.get("devices", {}).items() if v.get("kind") == "tracker"}
        names |= {p.name.split(".")[0] for p in (self.path / "tracker").glob("*.poses.jsonl")}
        return sorted(names)

    @property
    def cameras(self) -> list[str]:
        """Camera names, from the manifest and from the video index files present."""
        names = {k for k, v in self.manifest.get("devices", {}).items() if v.get("kind") == "video"}
        names |= {p.name.split(".")[0] for p in (self.path / "video").glob("*.index.jsonl")}
        return sorted(names)

    def pose_records(self, dev: str = "ndi0") -> list[dict]:
        """Every complete pose record of tracker ``dev``, in file order (checked, see the class)."""
        return self._read(f"tracker/{dev}.poses.jsonl", check.check_pose_record).records

    def events(self, dev: str = "ndi0") -> list[dict]:
        """The events of tracker ``dev`` (``tracker/<dev>.events.jsonl``), in order."""
        return self._read(f"tracker/{dev}.events.jsonl", check.check_event).records

    def clock_records(self, dev: str = "ndi0") -> list[dict]:
        """The ``sync/clock.jsonl`` records of tracker ``dev`` (online fits as recorded), in order."""
        return [
            r for r in self._read("sync/clock.jsonl", check.check_clock_record).records if r["dev"] == dev
        ]

    def frame_clock(self, dev: str = "ndi0"):
        """Refit the frame clock (spec C.7) on every new frame number of the recording.

        Returns
        -------
        FrameClockFit
            Fitted on the first receive time of each frame number; ``nominal_ns_per_frame`` from the
            last recorded online fit, if any.
        """
        from .ndi.timesync import FrameClock, fit_frame_clock

        clock = FrameClock(window=1 << 30, refit_every=1 << 30)
        obs_f, obs_t = [], []
        for f in self.tracker_frames(dev):
            new = clock.observe(f.frame.tolist(), f.t_rx_ns)
            if new is not None:
                obs_f.append(new)
                obs_t.append(f.t_rx_ns)
        fits = [r["frame_fit"] for r in self.clock_records(dev) if r.get("frame_fit")]
        nominal = fits[-1].get("nominal_ns_per_frame") if fits else None
        return fit_frame_clock(obs_f, obs_t, nominal_ns_per_frame=nominal)

    def tracker_frames(self, dev: str = "ndi0") -> list[TrackerFrame]:
        """The recorded polls as :class:`~endolab.io.tracking.TrackerFrame` objects, as the source gave them.

        A poll whose lines were cut by a crash is dropped whole; so is (with ``damaged="readable"``)
        every poll a damaged line may have belonged to.
        """
        rel = f"tracker/{dev}.poses.jsonl"
        read = self._read(rel, check.check_pose_record)
        damaged = rel in self._damaged_files
        groups, problems = check.poll_groups(read, rel, damaged=damaged, crashed=not self.closed)
        self._damage(problems, [rel])
        return [_frame_from_records([read.records[k] for k in g]) for g in groups]

    def track(self, tool: str, dev: str = "ndi0", *, include_dup: bool = False):
        """One tool's samples as arrays.

        Returns
        -------
        t_s : numpy.ndarray, shape (N,)
            Host receive times (s, monotonic clock).
        T_tracker_tool : numpy.ndarray, shape (N, 4, 4)
            Poses (mm), NaN where the state is not OK.
        state : numpy.ndarray of str, shape (N,)
        frame : numpy.ndarray of int64, shape (N,)
            Device frame numbers (-1 where none).
        """
        return _track_of(self.tracker_frames(dev), tool, include_dup)

    def tracks(self, tools, dev: str = "ndi0", *, include_dup: bool = False) -> dict:
        """Several tools' samples from one reading of the polls: ``{tool: track(tool)}`` (:meth:`track`)."""
        frames = self.tracker_frames(dev)
        return {tool: _track_of(frames, tool, include_dup) for tool in tools}

    # ---- video ---------------------------------------------------------------------------------------

    def video_index(self, cam: str) -> list[VideoIndexEntry]:
        """Indexed frames of ``cam`` whose bytes are present and pass their CRC32.

        A frame that fails is damage (the index is written only after the bytes it points at are on
        disk, so not even a crash leaves one): refused, or (``damaged="readable"``) skipped and listed.
        """
        if cam in self._video_cache:
            return self._video_cache[cam]
        out = []
        for ipath in sorted((self.path / "video").glob(f"{cam}.*.index.jsonl")):
            read = self._read(str(ipath.relative_to(self.path)), check.check_index_entry)
            seg = ipath.with_name(ipath.name.replace(".index.jsonl", ".mjpeg"))
            out += self._verified_frames(seg, read.records)
        self._video_cache[cam] = out
        return out

    def _verified_frames(self, seg: Path, records: list[dict]) -> list[VideoIndexEntry]:
        rel = str(seg.relative_to(self.path))
        data = self._bytes(rel)
        if data is None:
            self._damage([f"{rel}: missing, but its index lists {len(records)} frames"] if records else [])
            return []
        out, bad = [], []
        for r in records:
            off, n = r["off"], r["len"]
            chunk = data[off : off + n]
            if len(chunk) != n:
                bad.append(
                    f"{rel}: frame {r['i']} (bytes {off}-{off + n}) is cut off: the file has {len(data)}"
                )
            elif zlib.crc32(chunk) != r["crc32"]:
                bad.append(
                    f"{rel}: frame {r['i']} (bytes {off}-{off + n}) fails its CRC32 (its bytes changed)"
                )
            else:
                out.append(
                    VideoIndexEntry(
                        r["i"],
                        r["seg"],
                        off,
                        n,
                        r["crc32"],
                        r["t_grab_ns"],
                        r.get("t_retrieve_ns", r["t_grab_ns"]),
                        r.get("w"),
                        r.get("h"),
                    )
                )
        more = [f"{rel}: {len(bad) - 20} more damaged frames"] if len(bad) > 20 else []
        self._damage(bad[:20] + more, [rel])
        return out

    def read_jpeg(self, cam: str, entry: VideoIndexEntry) -> bytes:
        with open(self.path / "video" / f"{cam}.{entry.seg:06d}.mjpeg", "rb") as fh:
            fh.seek(entry.off)
            return fh.read(entry.len)

    def read_image(self, cam: str, entry: VideoIndexEntry) -> np.ndarray:
        """Decode one frame to a BGR image (H, W, 3) uint8."""
        import cv2

        img = cv2.imdecode(np.frombuffer(self.read_jpeg(cam, entry), np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise DataError(
                f"{self.path}: frame {entry.i} of {cam} is not a decodable JPEG; the session is damaged"
            )
        return img

    def stills(self, cam: str) -> list[Path]:
        """The PNG stills of ``cam`` (``video/stills/<cam>.<index>.png``), by index."""
        return sorted((self.path / "video" / "stills").glob(f"{cam}.*.png"))

    def read_stills(self, cam: str) -> list[np.ndarray]:
        """Every PNG still of ``cam``, by index, decoded as stored (uint8 or uint16, grey or BGR).

        Raises
        ------
        DataError
            A still is not a readable PNG (the message names the file).
        """
        return [self._read_png(p) for p in self.stills(cam)]

    def read_still(self, cam: str, index: int | None = None) -> np.ndarray:
        """One PNG still of ``cam``: the one of ``index``, or the first (``index=None``).

        Raises
        ------
        InputError
            The session has no such still; DataError if it is not a readable PNG.
        """
        paths = self.stills(cam)
        if index is not None:
            paths = [q for q in paths if q.name == f"{cam}.{int(index):06d}.png"]
        if not paths:
            which = "" if index is None else f" {int(index)}"
            raise InputError(f"{self.path} has no still {cam!r}{which}")
        return self._read_png(paths[0])

    def read_json(self, name: str):
        """A side document of the session (``<session>/<name>``, written by :meth:`Recorder.write_json`).

        Raises
        ------
        InputError
            The session has no such document; DataError if it is not valid JSON (naming the file).
        """
        path = self.path / _side_name(name)
        data = self._bytes(path.name)
        if data is None:
            raise InputError(f"{self.path} has no {name}; it was not recorded with this document")
        try:
            return json.loads(data)
        except (ValueError, RecursionError) as exc:
            raise DataError(f"{path} is not valid JSON ({exc}); the session is damaged") from None

    def _read_png(self, path: Path) -> np.ndarray:
        import cv2

        data = self._bytes(str(path.relative_to(self.path))) or b""
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
        if img is None:
            raise DataError(f"{path} is not a readable PNG; the session is damaged")
        return img


def _side_name(name: str) -> str:
    """A side document's file name, checked: one plain ``*.json`` name in the session folder."""
    if (
        not isinstance(name, str)
        or not name.endswith(".json")
        or "/" in name
        or "\\" in name
        or name in ("manifest.json",)
        or name.startswith(".")
    ):
        raise InputError(
            f"name must be a plain '<name>.json' file name in the session folder (not manifest.json); "
            f"got {name!r}"
        )
    return name


def _frame_from_records(g: list[dict]) -> TrackerFrame:
    k = len(g)
    q = np.array([r["q"] if r["q"] is not None else [np.nan] * 4 for r in g], float).reshape(k, 4)
    t = np.array([r["t_mm"] if r["t_mm"] is not None else [np.nan] * 3 for r in g], float).reshape(k, 3)
    return TrackerFrame(
        seq=g[0]["seq"],
        t_tx_ns=g[0]["t_tx_ns"],
        t_rx_ns=g[0]["t_rx_ns"],
        dev=g[0]["dev"],
        tools=tuple(r["tool"] for r in g),
        handles=tuple(int(r["ph"], 16) for r in g),
        state=tuple(r["state"] for r in g),
        q_wxyz=q,
        t_mm=t,
        error=np.array([np.nan if r["err"] is None else r["err"] for r in g], float),
        port_status=np.array([-1 if r["port_status"] is None else r["port_status"] for r in g], np.int64),
        frame=np.array([-1 if r["frame"] is None else r["frame"] for r in g], np.int64),
        system_status=g[0]["sys_status"],
        reply=g[0]["reply"],
        dup=np.array([r["dup"] for r in g], bool),
    )


def _track_of(frames, tool: str, include_dup: bool):
    """:meth:`Session.track` of ``tool`` from the polls ``frames``."""
    frames = [f for f in frames if tool in f.tools]
    idx = [f.index(tool) for f in frames]
    keep = [include_dup or not f.dup[i] for f, i in zip(frames, idx, strict=True)]
    frames = [f for f, k in zip(frames, keep, strict=True) if k]
    idx = [i for i, k in zip(idx, keep, strict=True) if k]
    t = np.array([f.t_rx_ns for f in frames], float) * 1e-9
    T = (
        np.stack([f.T_tracker_tool[i] for f, i in zip(frames, idx, strict=True)])
        if frames
        else np.zeros((0, 4, 4))
    )
    state = np.array([f.state[i] for f, i in zip(frames, idx, strict=True)], dtype=str)
    frame = np.array([f.frame[i] for f, i in zip(frames, idx, strict=True)], np.int64)
    return t, T, state, frame
