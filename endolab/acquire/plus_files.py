"""PLUS sequence files as tracker and video sources, and sessions written as PLUS files and back.

:class:`PlusFileTrackerSource` and :class:`PlusFileVideoSource` replay a PLUS file
(:func:`endolab.io.seqfile.read_plus_sequence`) behind the acquisition interfaces: they yield the same
:class:`~endolab.io.tracking.TrackerFrame` and :class:`~endolab.acquire.video.VideoFrame` objects as
an NDI device and a camera, so :func:`~endolab.acquire.record.record_session`, the calibrations and
every consumer of a replayed session take them unchanged.

Translation (once, here): PLUS's ``<X>To<Y>Transform`` is ``T_<y>_<x>``; ``names`` maps the PLUS
names to endolab tool names (``{"ProbeToReference": "scope"}``), and the tools of one source must
share their ``Y`` frame, which takes the place of the tracker frame. Statuses (:data:`FROM_PLUS`):
``OK`` -> ``OK``, ``OUT_OF_VOLUME`` -> ``OOV`` (a pose whose accuracy is unknown), every other PLUS
status -> ``MISSING`` (only OK is a valid pose in PLUS too). A frame's ``Timestamp`` (or
``UnfilteredTimestamp``) in exact nanoseconds becomes ``t_tx_ns = t_rx_ns`` / ``t_grab_ns =
t_retrieve_ns``; ``FrameNumber`` is every tool's frame number, and a tool whose frame number repeats
its previous one is marked ``dup`` as the NDI driver does.

:func:`export_session_plus` writes a session losslessly (unlike ``export_session_seq_mha``, which
resamples poses at the video frames): one PLUS frame per tracker poll (its transforms, no image:
``ImageStatus = INVALID``) and one per video frame (the image, no transform), in time order, with
exact nanosecond timestamps and the decoded images. endolab states PLUS has no word for (``DISABLED``,
``UNOCCUPIED``) are written ``INVALID`` plus a ``<X>To<Y>EndolabState`` frame field, read back here.
:func:`session_from_plus_file` records a PLUS file into a new session.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import se3
from ..errors import DataError, InputError
from ..io.seqfile import PlusSequence, read_plus_sequence, split_transform_name, write_plus_sequence
from ..io.session import Recorder, Session
from ..io.tracking import TOOL_STATES, EndOfStream, TrackerFrame, poses_from_quaternions
from .record import RecordingSummary
from .sources import TrackerSource
from .video import VideoFrame, VideoSource

__all__ = [
    "FROM_PLUS",
    "TO_PLUS",
    "PlusFileTrackerSource",
    "PlusFileVideoSource",
    "export_session_plus",
    "session_from_plus_file",
    "plus_file_sources",
    "record_plus_sources",
]

#: endolab tool state of each PLUS status not listed: MISSING.
FROM_PLUS = {"OK": "OK", "OUT_OF_VOLUME": "OOV"}
#: PLUS status written for each endolab state (DISABLED, UNOCCUPIED also get an EndolabState field).
TO_PLUS = {
    "OK": "OK",
    "OOV": "OUT_OF_VOLUME",
    "MISSING": "MISSING",
    "DISABLED": "INVALID",
    "UNOCCUPIED": "INVALID",
}
_STATE_FIELD = "EndolabState"
_RIGID_TOL = 1e-4  # PLUS prints matrices to 6 digits: |R^T R - I| up to ~1e-6, a scaled one is far off


def _open(path, timestamp: str, images: bool) -> tuple[PlusSequence, np.ndarray]:
    if timestamp not in ("Timestamp", "UnfilteredTimestamp"):
        raise InputError(f"timestamp must be 'Timestamp' or 'UnfilteredTimestamp'; got {timestamp!r}")
    seq = read_plus_sequence(path, images=images)
    return seq, seq.timestamps_ns(timestamp) if len(seq) else np.zeros(0, np.int64)


class _Paced:
    """Replay pacing: ``asfast``, or ``realtime`` at ``speed`` times the recorded rate."""

    def _pace_init(self, mode: str, speed: float) -> None:
        if mode not in ("asfast", "realtime"):
            raise InputError(f"mode must be 'asfast' or 'realtime'; got {mode!r}")
        if not speed > 0:
            raise InputError(f"speed must be > 0; got {speed!r}")
        self.mode, self.speed, self._t0_host = mode, float(speed), time.monotonic()

    def _pace(self, t_ns: int, t0_ns: int) -> None:
        if self.mode == "realtime":
            delay = self._t0_host + (t_ns - t0_ns) * 1e-9 / self.speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)


def _tool_names(seq: PlusSequence, names: dict | None) -> dict[str, str]:
    """PLUS transform name -> endolab tool name, every name resolved in the file."""
    if names is None:
        names = {n: n for n in seq.transforms}
    if not isinstance(names, dict) or not names:
        raise InputError(
            f"names must map PLUS transform names to tool names; {seq.path} has {list(seq.transforms)}"
        )
    out = {seq.resolve(k): str(v) for k, v in names.items()}
    frames = sorted({split_transform_name(n)[1] for n in out})
    if len(frames) > 1:
        raise InputError(
            f"{seq.path}: the transforms {list(out)} are in {len(frames)} frames ({', '.join(frames)}); a "
            "tracker frame's poses share one: pass names= with transforms of one 'To' frame"
        )
    if len(set(out.values())) != len(out):
        raise InputError(f"names gives two transforms one tool name: {names}")
    return out


def _state(seq: PlusSequence, name: str, i: int) -> str:
    override = seq.frame_fields[i].get(name + _STATE_FIELD)
    if override is not None:
        if override not in TOOL_STATES:
            raise DataError(
                f"{seq.path}: frame {i}: {name}{_STATE_FIELD} = {override!r} is not one of {TOOL_STATES}"
            )
        return override
    return FROM_PLUS.get(seq.status[name][i], "MISSING")


class PlusFileTrackerSource(_Paced, TrackerSource):
    """The transforms of a PLUS sequence file as tracker frames (see the module docstring).

    Parameters
    ----------
    path : str or pathlib.Path
        ``.seq.mha``, ``.igs.mha``, ``.mhd``, ``.seq.nrrd``, ``.nhdr`` ...
    names : dict of str -> str, optional
        PLUS transform name (or its unique ``X`` part) -> tool name, e.g. ``{"ProbeToReference":
        "scope"}``; default every transform under its PLUS name (they must share their ``To`` frame).
    dev : str
    timestamp : {"Timestamp", "UnfilteredTimestamp"}
        The PLUS time that becomes the host receive time.
    mode : {"asfast", "realtime"}
    speed : float
        Real-time playback speed factor.

    Frames that carry none of the named transforms (a video-only frame) are skipped.
    """

    def __init__(
        self, path, names=None, *, dev: str = "ndi0", timestamp: str = "Timestamp", mode="asfast", speed=1.0
    ):
        self._pace_init(mode, speed)
        self.path, self.names_arg, self.dev, self.timestamp = Path(path), names, dev, timestamp
        self.err_kind = ""
        self._frames: list[TrackerFrame] = []
        self._i = 0
        self.frame_name = ""

    def start(self) -> None:
        seq, t_ns = _open(self.path, self.timestamp, images=False)
        names = _tool_names(seq, self.names_arg)
        self.frame_name = split_transform_name(next(iter(names)))[1]
        last: dict[str, int] = {}
        self._frames = []
        for i in range(len(seq)):
            here = [n for n in names if seq.status[n][i] != ""]
            if here:
                self._frames.append(self._frame(seq, i, here, names, int(t_ns[i]), last))
        if not self._frames:
            raise InputError(f"{self.path} has no frame with the transforms {list(names)}")
        self._i, self._t0_host = 0, time.monotonic()

    def _frame(self, seq, i, here, names, t_ns, last) -> TrackerFrame:
        k = len(here)
        states = tuple(_state(seq, n, i) for n in here)
        q, t = np.full((k, 4), np.nan), np.full((k, 3), np.nan)
        T = np.full((k, 4, 4), np.nan)
        for j, (n, s) in enumerate(zip(here, states, strict=True)):
            if s in ("OK", "OOV"):
                M = seq.transforms[n][i]
                try:
                    se3.check_T(M, f"{n}Transform", tol=_RIGID_TOL)
                    q[j], t[j] = se3.quat_from_R(M[:3, :3]), M[:3, 3]
                except InputError as exc:
                    raise DataError(f"{seq.path}: frame {i}: {exc}; a tracker pose must be rigid") from None
                if s == "OK":
                    T[j] = M
        fn = int(seq.frame_numbers[i])
        dup = np.array([fn >= 0 and last.get(n) == fn for n in here], bool)
        last.update({n: fn for n in here})
        return TrackerFrame(
            seq=len(self._frames),
            t_tx_ns=t_ns,
            t_rx_ns=t_ns,
            dev=self.dev,
            tools=tuple(names[n] for n in here),
            handles=(0,) * k,
            state=states,
            q_wxyz=q,
            t_mm=t,
            error=np.full(k, np.nan),
            port_status=np.full(k, -1, np.int64),
            frame=np.full(k, fn, np.int64),
            system_status=0,
            reply="PLUS",
            dup=dup,
            T_tracker_tool=T,
        )

    def __len__(self) -> int:
        return len(self._frames)

    def poll(self) -> TrackerFrame:
        if not self._frames:
            raise InputError("the source is not started; use it in a 'with' block or call start()")
        if self._i >= len(self._frames):
            raise EndOfStream(f"replay of {self.path} ended after {len(self._frames)} frames")
        f = self._frames[self._i]
        self._pace(f.t_rx_ns, self._frames[0].t_rx_ns)
        self._i += 1
        return f

    def describe(self) -> dict:
        return {
            "kind": "tracker",
            "source": "plus-file",
            "path": str(self.path),
            "plus_frame": self.frame_name,
            "timestamp": self.timestamp,
        }


class PlusFileVideoSource(_Paced, VideoSource):
    """The images of a PLUS sequence file as video frames (BGR; grey repeated into three channels).

    Parameters
    ----------
    path : str or pathlib.Path
    cam : str
    timestamp : {"Timestamp", "UnfilteredTimestamp"}
        The PLUS time that becomes ``t_grab_ns`` and ``t_retrieve_ns``.
    mode : {"asfast", "realtime"}
    speed : float

    Frames whose ``ImageStatus`` is not OK (a tracking-only frame) are skipped; ``VideoFrame.index``
    counts the frames read.
    """

    def __init__(self, path, *, cam: str = "cam0", timestamp: str = "Timestamp", mode="asfast", speed=1.0):
        self._pace_init(mode, speed)
        self.path, self.cam, self.timestamp = Path(path), cam, timestamp
        self._seq: PlusSequence | None = None
        self._which, self._t_ns, self._i = np.zeros(0, int), np.zeros(0, np.int64), 0

    def start(self) -> None:
        self._seq, self._t_ns = _open(self.path, self.timestamp, images=True)
        if self._seq.images is None or not self._seq.image_ok.any():
            raise InputError(
                f"{self.path} holds no images (a tracking-only PLUS file); use PlusFileTrackerSource"
            )
        self._which = np.flatnonzero(self._seq.image_ok)
        self._i, self._t0_host = 0, time.monotonic()

    def __len__(self) -> int:
        return len(self._which)

    def read(self) -> VideoFrame:
        if self._seq is None:
            raise InputError("the video source is not started; use it in a 'with' block or call start()")
        if self._i >= len(self._which):
            raise EndOfStream(f"replay of {self.path} ended after {len(self._which)} frames")
        k = int(self._which[self._i])
        t = int(self._t_ns[k])
        self._pace(t, int(self._t_ns[self._which[0]]))
        self._i += 1
        return VideoFrame(self.cam, self._i - 1, self._seq.bgr(k), t, t)

    def stop(self) -> None:
        self._seq = None

    def describe(self) -> dict:
        d = {"kind": "video", "source": "plus-file", "path": str(self.path), "timestamp": self.timestamp}
        if self._seq is not None:
            d.update(width=int(self._seq.images.shape[2]), height=int(self._seq.images.shape[1]))
            d.update(orientation=self._seq.orientation or "MF", image_type=self._seq.image_type)
        return d


# ---- sessions -> PLUS files -> sessions -------------------------------------------------------------


class _Images:
    """A session camera's frames, decoded one at a time as the writer asks for them."""

    def __init__(self, session: Session, cam: str, entries: list, at: list):
        self.session, self.cam, self.entries, self.at = session, cam, entries, at

    def __len__(self) -> int:
        return len(self.at)

    def __getitem__(self, i: int) -> np.ndarray:
        k = self.at[i]
        return self.session.read_image(self.cam, self.entries[k if k >= 0 else 0])


def export_session_plus(
    session, path, *, dev: str = "ndi0", cam: str | None = None, names=None, compress=True
):
    """Write a session's tracker polls (and camera ``cam``'s frames) to a PLUS file, losslessly.

    Parameters
    ----------
    session : Session or str or Path
    path : str or Path
        ``.seq.mha``, ``.seq.nrrd``, ``.mhd`` or ``.nhdr`` (:func:`~endolab.io.seqfile.write_plus_sequence`).
    dev : str
        The tracker.
    cam : str, optional
        The camera whose frames are written too (decoded, bit for bit what
        :meth:`~endolab.io.session.Session.read_image` gives).
    names : dict of str -> str, optional
        Tool -> PLUS transform name; default ``scope`` -> ``ScopeToTracker``.
    compress : bool
        zlib / gzip the pixels (the tracker frames' blank images then cost almost nothing).

    Returns
    -------
    pathlib.Path

    What is kept: every poll (duplicates too) with its host receive time ``t_rx_ns`` exactly, each
    tool's pose as its 4x4 matrix (float64, exactly as the session computes it), its state, and the
    poll's largest device frame number; every video frame with ``t_grab_ns`` exactly. Not kept: send
    times, marker RMS errors, port and system status words (PLUS has no field for them).
    """
    s = session if isinstance(session, Session) else Session(session)
    polls = s.tracker_frames(dev) if dev in s.trackers else []
    tools = list(dict.fromkeys(t for f in polls for t in f.tools))
    plus = {t: (names or {}).get(t, t[:1].upper() + t[1:] + "ToTracker") for t in tools}
    entries = s.video_index(cam) if cam is not None else []
    if cam is not None and cam not in s.cameras:
        raise InputError(f"cam {cam!r} is not a camera of {s.path}; its cameras are {s.cameras or 'none'}")
    events = sorted(
        [(f.t_rx_ns, 0, k) for k, f in enumerate(polls)]
        + [(e.t_grab_ns, 1, k) for k, e in enumerate(entries)]
    )
    if not events:
        raise InputError(f"{s.path} has no tracker poll of {dev!r} and no video frame to export")
    n = len(events)
    T = {p: np.full((n, 4, 4), np.nan) for p in plus.values()}
    status = {p: np.full(n, "", "<U14") for p in plus.values()}
    state_field = {p + _STATE_FIELD: [""] * n for p in plus.values()}
    fn = np.full(n, -1, np.int64)
    for i, (_, kind, k) in enumerate(events):
        if kind == 1:
            fn[i] = entries[k].i
            continue
        f = polls[k]
        fn[i] = int(f.frame.max()) if len(f) else -1
        M = _reported_poses(f)
        for j, tool in enumerate(f.tools):
            p = plus[tool]
            T[p][i], status[p][i] = M[j], TO_PLUS[f.state[j]]
            if f.state[j] in ("DISABLED", "UNOCCUPIED"):
                state_field[p + _STATE_FIELD][i] = f.state[j]
    image_ok = np.array([kind == 1 for _, kind, _ in events]) if cam is not None else None
    images = _Images(s, cam, entries, [k if kind == 1 else -1 for _, kind, k in events]) if entries else None
    return write_plus_sequence(
        path,
        t_ns=np.array([t for t, _, _ in events], np.int64),
        transforms=T,
        status=status,
        images=images,
        image_ok=image_ok if images is not None else None,
        frame_numbers=fn,
        fields={k: v for k, v in state_field.items() if any(v)},
        compress=compress,
    )


def _reported_poses(f: TrackerFrame) -> np.ndarray:
    """The frame's poses (K, 4, 4): ``T_tracker_tool`` where OK, the reported transform where OOV."""
    M = np.array(f.T_tracker_tool, float)
    oov = np.array([s == "OOV" for s in f.state], bool)
    if oov.any():
        M[oov] = poses_from_quaternions(f.q_wxyz[oov], f.t_mm[oov], np.ones(int(oov.sum()), bool))
    return M


def session_from_plus_file(
    path,
    root,
    *,
    names=None,
    dev: str = "ndi0",
    cam: str = "cam0",
    session_id: str | None = None,
    jpeg_quality: int = 95,
) -> Path:
    """Record a PLUS file into a new session folder under ``root`` (every frame, in file order).

    The tracker frames come from :class:`PlusFileTrackerSource` (``names`` as there) and, if the
    file has images, the video frames from :class:`PlusFileVideoSource`; the session stores the
    images as JPEG of ``jpeg_quality``, as every session does (the one lossy step of the round trip).

    Returns
    -------
    pathlib.Path
        The session folder.
    """
    tracker, video = plus_file_sources(path, names, dev=dev, cam=cam)
    return record_plus_sources(root, tracker, video, session_id=session_id, jpeg_quality=jpeg_quality).path


def plus_file_sources(path, names=None, *, dev: str = "ndi0", cam: str = "cam0", video: bool = True):
    """The tracker and video sources of a PLUS file: ``(PlusFileTrackerSource or None,
    PlusFileVideoSource or None)``, None for what the file does not hold (``video=False``: no video).

    Raises
    ------
    InputError
        The file holds neither transforms nor images (or, with ``video=False``, no transforms).
    """
    seq = read_plus_sequence(path, images=False)
    tracker = PlusFileTrackerSource(path, names, dev=dev) if seq.transforms else None
    camera = PlusFileVideoSource(path, cam=cam) if video and seq.image_ok.any() else None
    if tracker is None and camera is None:
        held = "neither transforms nor images" if video else "no transforms"
        raise InputError(f"{path} has {held}: nothing to record")
    return tracker, camera


def record_plus_sources(root, tracker, video, *, session_id: str | None = None, jpeg_quality: int = 95):
    """Record every frame of a PLUS file's sources (:func:`plus_file_sources`) into a new session: the
    tracker frames, then the video frames (each view of a split source as its camera), in file order.

    Unlike :func:`~endolab.acquire.record.record_session`, which records live streams side by side
    until one ends, this reads both to their ends, as fast as they go.

    Returns
    -------
    RecordingSummary
        ``stopped_by`` ``"end_of_source"``.
    """
    t0 = time.monotonic()
    n_polls = n_video = n_dup = 0
    with Recorder(root, session_id=session_id, jpeg_quality=jpeg_quality) as rec:
        if tracker is not None:
            with tracker:
                rec.add_tracker(tracker.dev, **tracker.describe())
                for f in tracker:
                    rec.write_frame(f)
                    n_polls += 1
                    n_dup += int(f.dup.all()) if len(f) else 0
        if video is not None:
            with video:
                for c in video.cams:
                    rec.add_camera(c, **video.describe_cam(c))
                for views in _all_views(video):
                    for v in views:
                        t = {"t_grab_ns": v.t_grab_ns, "t_retrieve_ns": v.t_retrieve_ns}
                        rec.write_video_frame(v.cam, v.image, **t)
                    n_video += 1
    return RecordingSummary(rec.path, n_polls, n_video, time.monotonic() - t0, n_dup, "end_of_source")


def _all_views(video):
    """Every :meth:`~endolab.acquire.VideoSource.read_views` of a finite source, to its end."""
    while True:
        try:
            yield video.read_views()
        except EndOfStream:
            return
