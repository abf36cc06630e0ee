"""Record a tracker (and optionally a camera) into a crash-safe session folder.

The tracker is polled on the calling thread; video is captured on its own thread (grab and encode
never wait for the tracker, spec C.6); both append to one :class:`~endolab.io.session.Recorder`
under a lock. The loop stops at ``duration_s`` / ``n_polls``, when a finite source ends, when
``stop`` is set, or on Ctrl-C -- and in every case the session is closed properly.
"""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..io.session import Recorder, ending_of
from ..io.tracking import EndOfStream

__all__ = ["record_session", "RecordingSummary", "CLOCK_INTERVAL_S"]

#: Seconds between clock records of a recording (spec C.4: "every 1 s"); one more is written at the end.
CLOCK_INTERVAL_S = 1.0


@dataclass(frozen=True)
class RecordingSummary:
    """What a recording wrote: folder, polls, video frames (per camera: a stereo pair counts once),
    seconds, duplicates, how it stopped."""

    path: Path
    n_polls: int
    n_video_frames: int
    duration_s: float
    n_dup_polls: int
    stopped_by: str


def _video_loop(
    video, rec: Recorder, lock: threading.Lock, stop: threading.Event, counts: dict, on_video
) -> None:
    try:
        while not stop.is_set():
            try:
                views = video.read_views()
            except EndOfStream:
                return
            with lock:
                for f in views:  # one view per camera; a stereo source's two views are one frame
                    rec.write_video_frame(
                        f.cam, f.image, t_grab_ns=f.t_grab_ns, t_retrieve_ns=f.t_retrieve_ns
                    )
            counts["video"] += 1
            if on_video is not None:
                on_video(views)
    except Exception as exc:  # noqa: BLE001 -- reported to the main thread through counts
        counts["video_error"] = exc
    finally:
        counts["video_done"] = True


def record_session(
    root,
    tracker,
    video=None,
    *,
    duration_s: float | None = None,
    n_polls: int | None = None,
    session_id: str | None = None,
    progress=None,
    progress_interval_s: float = 0.5,
    stop: threading.Event | None = None,
    recorder_options: dict | None = None,
    poll_rate_hz: float | None = None,
    wire: bool = False,
    on_poll=None,
    on_video=None,
) -> RecordingSummary:
    """Record until a limit, the end of a source, ``stop``, or Ctrl-C.

    Parameters
    ----------
    root : str or Path
        Parent folder of the new session folder.
    tracker : TrackerSource or None
        Started or not (it is started here if needed and stopped at the end). None: a camera alone
        (``video`` is then needed), recorded until a limit, ``stop``, Ctrl-C or the end of the video.
    video : VideoSource, optional
        Every view of :meth:`~endolab.acquire.VideoSource.read_views` is recorded as its own camera
        (a stereo source: two cameras, e.g. ``left`` and ``right``).
    duration_s : float, optional
        Wall-clock length of the recording (s).
    n_polls : int, optional
        Stop after this many tracker polls.
    session_id : str, optional
    progress : callable, optional
        Called every ``progress_interval_s`` with a dict (``elapsed_s``, ``polls``, ``video_frames``,
        ``rate_hz``, ``states``, ``stats``).
    stop : threading.Event, optional
        Set it from another thread to end the recording.
    recorder_options : dict, optional
        Passed to :class:`~endolab.io.session.Recorder` (flush cadence, segment size ...).
    poll_rate_hz : float, optional
        Poll at most this often (Hz); None: as fast as the link allows. Two to four times the
        device's frame rate sees every frame without filling the log with repeated frames.
    wire : bool
        Also keep the wire transcript, ``tracker/<dev>.wire.jsonl``: every byte to and from the
        tracker with its host time (spec B.10, C.3), for bug reports and byte-exact replay. Needs a
        live or emulated source, not yet started.
    on_poll : callable(TrackerFrame), optional
        Called after each poll is written (on the polling thread; keep it short).
    on_video : callable(tuple of VideoFrame), optional
        Called after each video frame (all its views) is written (on the video thread; keep it short).
        With ``stop``, these let a caller end the recording when it has what it needs.

    Returns
    -------
    RecordingSummary
    """
    if duration_s is None and n_polls is None and stop is None:
        raise InputError(
            "give duration_s, n_polls or a stop event: a recording needs a way to end (Ctrl-C also stops it)"
        )
    if tracker is None and video is None:
        raise InputError("give a tracker, a video source or both: there is nothing to record")
    if tracker is None and n_polls is not None:
        raise InputError("n_polls counts tracker polls: without a tracker, end the recording by duration_s")
    stop = stop or threading.Event()
    set_wire = getattr(tracker, "set_transcript", None)
    if wire and set_wire is None:
        raise InputError(
            f"wire=True needs a live or emulated tracker source; {type(tracker).__name__} has no wire to log"
        )
    if wire and getattr(tracker, "tracker", None) is not None:
        raise InputError("wire=True needs a tracker source that is not started yet (the log starts at INIT)")
    rec = Recorder(root, session_id=session_id, **(recorder_options or {}))
    wire_file = f"tracker/{tracker.dev}.wire.jsonl" if wire else None  # (wire needs a tracker: above)
    if wire:
        set_wire(rec.path / wire_file)
    lock = threading.Lock()
    counts = {"polls": 0, "video": 0, "dup": 0}
    try:
        _start(tracker, video, rec, wire_file)
    except BaseException:
        _abandon(tracker, video, rec)  # no session folder is left behind by a start that failed
        raise
    thread = None
    stopped_by, error = "limit", None
    t0 = time.monotonic()
    try:
        if video is not None:
            thread = threading.Thread(
                target=_video_loop, args=(video, rec, lock, stop, counts, on_video), daemon=True
            )
            thread.start()
        limits = _Limits(t0, duration_s, n_polls, progress, progress_interval_s)
        if tracker is None:
            stopped_by = _wait_loop(stop, counts, limits)
        else:
            stopped_by = _poll_loop(tracker, rec, lock, stop, counts, limits, poll_rate_hz, on_poll)
    except KeyboardInterrupt:
        stopped_by = "interrupt"
    except Exception as exc:  # recorded in the session as how it ended, then raised again
        stopped_by, error = "error", exc
        raise
    finally:
        stop.set()
        if thread is not None:
            thread.join(5.0)
        error = error or counts.get("video_error")
        _finish(tracker, video, rec, lock, stopped_by if error is None else "error", error)
    if "video_error" in counts:
        raise counts["video_error"]
    return RecordingSummary(
        rec.path, counts["polls"], counts["video"], time.monotonic() - t0, counts["dup"], stopped_by
    )


#: How each way of stopping reads in the manifest's ``ended``.
_ENDED = {
    "limit": "finished",
    "end_of_source": "finished",
    "stop": "stopped by user",
    "interrupt": "stopped by user",
}


def _finish(tracker, video, rec: Recorder, lock: threading.Lock, stopped_by: str, error) -> None:
    """Stop the sources and close the session, recording how it ended (and the fatal error, if any)."""
    if stopped_by != "interrupt" and tracker is not None:
        _write_clock(tracker, rec, lock)
    events = tracker.drain_events() if tracker is not None else []
    if error is not None:
        dev = tracker.dev if tracker is not None else "video"
        detail = {"error": type(error).__name__, "message": str(error)}
        events.append({"t_ns": time.monotonic_ns(), "dev": dev, "type": "error", "detail": detail})
    try:
        try:
            if tracker is not None:
                tracker.stop()  # before the manifest hashes the files: the wire transcript is complete
        except Exception:
            if error is None:
                raise  # a stop that fails after a fatal error must not hide that error
    finally:
        with lock:
            rec.write_events(events)
            rec.close(ended=_ENDED.get(stopped_by) or ending_of(error), stopped_by=stopped_by)
        if video is not None:
            video.stop()


def _abandon(tracker, video, rec: Recorder) -> None:
    """After a failed start: stop what may have started and delete the session folder."""
    for source in (tracker, video):
        if source is not None:
            with contextlib.suppress(Exception):
                source.stop()
    rec.discard()


def _start(tracker, video, rec: Recorder, wire_file: str | None = None) -> None:
    if tracker is not None:
        if getattr(tracker, "tracker", None) is None and not getattr(tracker, "_frames", None):
            tracker.start()
        tools = getattr(tracker, "tools", ())
        roms = {t.name: rec.add_rom(t.rom_bytes()) for t in tools if t.rom is not None}
        extra = {"wire": wire_file} if wire_file else {}
        rec.add_tracker(tracker.dev, **tracker.describe(), rom_sha256=roms, **extra)
    if video is not None:
        video.start()
        for cam in video.cams:
            rec.add_camera(cam, **video.describe_cam(cam))


@dataclass(frozen=True)
class _Limits:
    """When a recording stops (``duration_s``, ``n_polls``) and how it reports (``progress``)."""

    t0: float
    duration_s: float | None
    n_polls: int | None
    progress: object
    interval_s: float

    def report(self, now: float, polls: int, video_frames: int, rate_hz: float, states, stats) -> None:
        if self.progress is not None:
            self.progress(
                {
                    "elapsed_s": now - self.t0,
                    "polls": polls,
                    "video_frames": video_frames,
                    "rate_hz": rate_hz,
                    "states": states,
                    "stats": stats,
                }
            )


def _wait_loop(stop, counts, limits: _Limits) -> str:
    """The main thread of a recording without a tracker: wait for a limit, ``stop`` or the video's end."""
    last_report = t0 = limits.t0
    while not stop.wait(0.02):
        now = time.monotonic()
        if limits.duration_s is not None and now - t0 >= limits.duration_s:
            return "limit"
        if counts.get("video_done"):
            return "end_of_source"
        if now - last_report >= limits.interval_s:
            last_report = now
            limits.report(now, 0, counts["video"], counts["video"] / max(now - t0, 1e-9), {}, {})
    return "stop"


def _poll_loop(tracker, rec, lock, stop, counts, limits: _Limits, poll_rate_hz=None, on_poll=None) -> str:
    t0, duration_s, n_polls = limits.t0, limits.duration_s, limits.n_polls
    last_report = last_clock = t0
    err_kind = getattr(tracker, "err_kind", "")
    while not stop.is_set():
        if duration_s is not None and time.monotonic() - t0 >= duration_s:
            return "limit"
        if n_polls is not None and counts["polls"] >= n_polls:
            return "limit"
        if poll_rate_hz:
            wait = t0 + counts["polls"] / poll_rate_hz - time.monotonic()  # one reading: never < 0
            if wait > 0:
                time.sleep(wait)
        try:
            frame = tracker.poll()
        except EndOfStream:
            return "end_of_source"
        with lock:
            rec.write_frame(frame, err_kind=err_kind)
            if counts["polls"] % 64 == 0:
                rec.write_events(tracker.drain_events())
        counts["polls"] += 1
        counts["dup"] += int(frame.dup.all()) if len(frame) else 0
        if on_poll is not None:
            on_poll(frame)
        now = time.monotonic()
        if now - last_clock >= CLOCK_INTERVAL_S:
            last_clock = now
            _write_clock(tracker, rec, lock)
        if now - last_report >= limits.interval_s:
            last_report = now
            stats = getattr(getattr(tracker, "tracker", None), "stats", None)
            limits.report(
                now,
                counts["polls"],
                counts["video"],
                counts["polls"] / max(now - t0, 1e-9),
                dict(zip(frame.tools, frame.state, strict=True)),
                stats.__dict__ if stats else {},
            )
    return "stop"


def _write_clock(tracker, rec: Recorder, lock: threading.Lock) -> None:
    """A ``sync/clock.jsonl`` record with the source's current frame-clock fit (live sources only)."""
    fit_of = getattr(tracker, "clock_fit", None)
    if fit_of is None:
        return
    with lock:
        rec.write_clock(tracker.dev, fit_of())
