"""The usable views of a recorded session, picked for a calibration: detected, still, distinct, spread.

A *view* is one video frame of a camera (a stereo pair: the two cameras' frames nearest in time, or
the two halves of one combined frame). :func:`select_views` walks a session's frames in time order
through the rules of :mod:`endolab.acquire.view_rules` (:class:`~endolab.acquire.view_rules.ViewPicker`):
the tracked tool's pose at each frame's time comes from
:func:`~endolab.acquire.align.align_poses_to_frames` (interpolated between the two OK samples around
the frame, no further apart than ``max_gap_s``; never bridged over a dropout), its stillness from
:func:`~endolab.acquire.view_rules.pose_motion`. Every frame not used is counted by reason, and the
session's stream timing (:func:`~endolab.acquire.align.measure_alignment`) and each view's distance to
its nearest tracker sample are reported beside the views, so a calibration says what it was made of.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError, DetectionError, InputError
from ..io.session import Session
from .view_rules import REASONS, ViewCriteria, ViewPicker, pose_motion

__all__ = [
    "SessionViews",
    "open_session",
    "session_cameras",
    "pick_session_tool",
    "select_views",
    "describe_rejections",
]


@dataclass(frozen=True)
class SessionViews:
    """The views picked from a session.

    Attributes
    ----------
    session : pathlib.Path
    cams : tuple of str
        The camera (or the left and right cameras) the frames came from.
    split : str or None
        How one camera's frames held both images of a stereo pair (``"side-by-side"``, ``"top-bottom"``).
    labels : tuple of str
        Per view, ``"<cam>#<frame index>"`` (a pair: ``"left#i|right#j"``).
    t_s : numpy.ndarray, shape (V,)
        Frame times (s, the host's monotonic clock; the left frame's for a pair).
    observations : tuple
        Per view, what the detector returned (a :class:`~endolab.patterns.detection.Detection` ...).
    T_tracker_tool : numpy.ndarray, shape (V, 4, 4), or None
        Tracked: the tool's pose at each view's time (mm).
    pose_offset_s : numpy.ndarray, shape (V,), or None
        Tracked: each view's time minus its nearest tracker sample's, absolute (s).
    image_size : tuple of int
        ``(width, height)`` px of one image (a stereo pair: of each camera's).
    n_frames : int
        Frames (pairs) in the session.
    rejected : dict of str to int
        Frames not used, by reason (:data:`REASONS`, and ``"thinned to --max-views"``).
    tool : str or None
    alignment : tuple of str
        The session's stream timing, one line per stream and pair (``measure_alignment``).
    last_failure : str
        The detector's last message (why the pattern was not found), or ``""``.
    """

    session: Path
    cams: tuple
    split: str | None
    labels: tuple
    t_s: np.ndarray
    observations: tuple
    T_tracker_tool: np.ndarray | None
    pose_offset_s: np.ndarray | None
    image_size: tuple
    n_frames: int
    rejected: dict
    tool: str | None
    alignment: tuple = ()
    last_failure: str = ""

    def summary(self) -> tuple:
        """Report lines ``(label, value)``: the session, the views kept and why the others were not."""
        where = f"{self.session} (camera {'+'.join(self.cams)}{', ' + self.split if self.split else ''})"
        lines = [
            ("session", where),
            ("views picked", f"{len(self.labels)} of {self.n_frames} frames; " + describe_rejections(self)),
        ]
        if self.pose_offset_s is not None and len(self.pose_offset_s):
            off = np.asarray(self.pose_offset_s) * 1e3
            lines.append(
                (
                    f"{self.tool} pose at the frame times",
                    f"interpolated; frame to nearest tracker sample: median {np.median(off):.1f} ms, "
                    f"largest {off.max():.1f} ms",
                )
            )
        lines += [("timing", line) for line in self.alignment]
        return tuple(lines)

    def provenance(self) -> dict:
        """JSON-safe record of where the views came from, for the calibration file."""
        return {
            "session": str(self.session),
            "session_cams": list(self.cams),
            "session_split": self.split,
            "session_tool": self.tool,
            "session_views": list(self.labels),
            "session_frames": self.n_frames,
            "session_rejected": dict(self.rejected),
            "session_pose_offset_ms": None
            if self.pose_offset_s is None
            else [round(float(v) * 1e3, 3) for v in self.pose_offset_s],
        }


def open_session(path) -> Session:
    """The recorded session at ``path`` (``--session DIR``), refused in one line if it is not one.

    Raises
    ------
    InputError
        ``path`` is not a session folder.
    DataError
        The session is damaged (``endolab verify DIR`` lists the damage).
    """
    if isinstance(path, Session):
        return path
    p = Path(path)
    if not (p / "manifest.json").is_file():
        what = "does not exist" if not p.exists() else "has no manifest.json"
        raise InputError(
            f"--session {p} is not a recorded session (it {what}): give a folder written by 'endolab "
            "record' or by calibrate's --keep-session"
        )
    return Session(p)


def session_cameras(s: Session, cam: str | None, *, stereo: bool = False, split: str | None = None) -> tuple:
    """The camera(s) to read: ``cam`` (one, or ``"LEFT,RIGHT"``), or the session's only one.

    A stereo procedure reads one camera with ``split``, else two (``left`` and ``right`` by default).

    Raises
    ------
    InputError
        The session has no such camera, none, or several and ``cam`` does not say which.
    """
    have = list(s.cameras)
    names = tuple(n.strip() for n in cam.split(",")) if cam else ()
    if not names:
        if stereo and split is None:
            names = ("left", "right")
        elif len(have) == 1:
            names = (have[0],)
        else:
            raise InputError(
                f"session {s.path} has {len(have)} cameras ({', '.join(have) or 'none'}); pick one with "
                "--cam NAME"
            )
    want = 2 if (stereo and split is None) else 1
    if len(names) != want:
        form = "--cam LEFT,RIGHT (two cameras) or --cam NAME --split LAYOUT" if stereo else "--cam NAME"
        raise InputError(f"--cam {cam!r} names {len(names)} cameras; give {form}")
    missing = [n for n in names if n not in have]
    if missing:
        raise InputError(
            f"session {s.path} has no camera {missing[0]!r} (it has: {', '.join(have) or 'none'}); "
            "check --cam"
        )
    return names


def _frames(s: Session, cams: tuple, split: str | None, max_pair_s: float):
    """``[(t_s, label, load)]`` of a camera's frames, or of stereo pairs, in time order."""
    from .stereo import split_frame

    left = s.video_index(cams[0])
    if len(cams) == 1:

        def load(e):
            img = s.read_image(cams[0], e)
            return split_frame(img, split) if split else (img,)

        return [(e.t_grab_ns * 1e-9, f"{cams[0]}#{e.i}", lambda e=e: load(e)) for e in left]
    right = s.video_index(cams[1])
    if not right:
        return []
    tr = np.array([e.t_grab_ns for e in right], float) * 1e-9
    out = []
    for e in left:
        t = e.t_grab_ns * 1e-9
        j = int(np.argmin(np.abs(tr - t)))
        if abs(tr[j] - t) <= max_pair_s:
            r = right[j]
            load = lambda e=e, r=r: (s.read_image(cams[0], e), s.read_image(cams[1], r))  # noqa: E731
            out.append((t, f"{cams[0]}#{e.i}|{cams[1]}#{r.i}", load))
    return out


def pick_session_tool(s, tool: str | None, dev: str = "ndi0", *, tool_option: str = "--tool") -> str:
    """The tool of session ``s`` to calibrate: ``tool``, or the only one tracked on ``dev``.

    ``tool_option`` is the command-line option that names ``tool``, for the messages.

    Raises
    ------
    InputError
        No tracker ``dev`` (``--dev``), no tool ``tool``, several tools and no ``tool``.
    DataError
        The tracker recorded no tool.
    """
    if dev not in s.trackers:
        have = ", ".join(s.trackers) or "none"
        raise InputError(f"session {s.path} has no tracker {dev!r} (it has: {have}); check --dev")
    tools = list(dict.fromkeys(t for f in s.tracker_frames(dev) for t in f.tools))
    if not tools:
        raise DataError(f"session {s.path} recorded no tool on {dev}; record it with the tool in view")
    if tool is None:
        if len(tools) > 1:
            raise InputError(
                f"session {s.path} tracked {len(tools)} tools ({', '.join(tools)}); pick one with "
                f"{tool_option} NAME"
            )
        return tools[0]
    if tool not in tools:
        raise InputError(
            f"session {s.path} has no tool {tool!r} (it has: {', '.join(tools)}); check {tool_option}"
        )
    return tool


def _track(s: Session, tool: str | None, dev: str):
    name = pick_session_tool(s, tool, dev)
    t, T, _, _ = s.track(name, dev)
    return name, t, T


def select_views(
    session,
    detect,
    *,
    cams: tuple,
    split: str | None = None,
    tracked: bool = False,
    tool: str | None = None,
    dev: str = "ndi0",
    criteria: ViewCriteria | None = None,
    min_views: int = 1,
    needed_for: str = "the calibration",
    progress=None,
) -> SessionViews:
    """Pick the usable views of a recorded session (the rules of the module docstring).

    Parameters
    ----------
    session : Session or str or pathlib.Path
    detect : callable(images) -> observation
        E.g. :class:`PatternDetector`; ``what`` and ``hint`` attributes, if any, word the errors.
    cams : tuple of str
        One camera, or the left and right cameras (:func:`session_cameras`).
    split : {"side-by-side", "top-bottom"}, optional
        One camera's frames hold both images of a stereo pair.
    tracked : bool
        Pair each frame with the pose of ``tool`` (on tracker ``dev``) and apply rules 1-2.
    tool : str, optional
        The tracked tool (needed when the session tracked several).
    dev : str
    criteria : ViewCriteria, optional
    min_views : int
        Fewest views the procedure needs.
    needed_for : str
        The procedure, as the errors name it (``"a hand-eye calibration"``).
    progress : callable(i, n, label), optional

    Returns
    -------
    SessionViews

    Raises
    ------
    InputError
        Not a session, no such camera or tool, fewer than ``min_views`` usable views (the message says
        why the others were refused and what to change).
    DetectionError
        The detector found nothing in any frame it scanned.
    DataError
        A damaged session.
    """
    from .align import align_poses_to_frames, measure_alignment

    c = criteria or ViewCriteria()
    s = open_session(session)
    frames = _frames(s, cams, split, c.max_pair_s)
    name, T_at, motion_of, offsets = None, None, None, None
    if tracked:
        name, t_trk, T_trk = _track(s, tool, dev)
        aligned = align_poses_to_frames(t_trk, T_trk, [f[0] for f in frames], max_gap_s=c.max_gap_s)
        T_at, offsets = aligned.T, aligned.nearest_dt_s

        def motion_of(t):
            m = pose_motion(t_trk, T_trk, [t], window_s=c.still_window_s, max_gap_s=c.max_gap_s)
            return float(m[0][0]), float(m[1][0])

    picker = ViewPicker(detect, c, tracked)
    for i, (t, label, load) in enumerate(frames):
        if progress is not None:
            progress(i, len(frames), label)
        if tracked:
            ok = bool(np.all(np.isfinite(T_at[i])))
            motion = motion_of(t) if ok else (np.inf, np.inf)
            picker.offer(t, label, load, T_at[i] if ok else None, motion, offsets[i])
        else:
            picker.offer(t, label, load)
    if progress is not None:
        progress(len(frames), len(frames), "")
    kept = picker.spread()
    rejected = {k: picker.counts[k] for k in REASONS if picker.counts[k]}
    if len(kept) < len(picker.kept):
        rejected["thinned to --max-views"] = len(picker.kept) - len(kept)
    try:
        alignment = tuple(measure_alignment(s, dev=dev, cams=list(cams)).lines())
    except InputError:  # a single stream: nothing to align
        alignment = ()
    views = SessionViews(
        session=s.path,
        cams=tuple(cams),
        split=split,
        labels=tuple(k.label for k in kept),
        t_s=np.array([k.t_s for k in kept], float),
        observations=tuple(k.obs for k in kept),
        T_tracker_tool=np.array([k.T for k in kept]).reshape(-1, 4, 4) if tracked else None,
        pose_offset_s=np.array([k.offset_s for k in kept], float) if tracked else None,
        image_size=picker.image_size,
        n_frames=len(frames),
        rejected=rejected,
        tool=name,
        alignment=alignment,
        last_failure=picker.last_failure,
    )
    _check_enough(views, picker, detect, min_views, needed_for, c)
    return views


def describe_rejections(views: SessionViews) -> str:
    """Why the frames not used were not, as text (``"moving 12, not detected 3"``)."""
    return ", ".join(f"{why} {n}" for why, n in views.rejected.items()) or "none rejected"


def _check_enough(views: SessionViews, picker: ViewPicker, detect, min_views: int, needed_for, c) -> None:
    where = f"camera {'+'.join(views.cams)} of session {views.session}"
    what = getattr(detect, "what", "what the procedure needs")
    if not views.n_frames:
        raise InputError(
            f"{where} has no video frames{' in pairs' if len(views.cams) > 1 else ''}; check --cam"
        )
    counts = views.rejected
    unstill = counts.get("moving", 0) + counts.get("no tracked pose", 0)
    close, missed = counts.get("too close to a view kept", 0), counts.get("not detected", 0)
    if missed and not picker.n_detected:  # frames were scanned and none showed it: the options?
        raise DetectionError(
            f"the {what} was not found in any of the {missed} frames scanned of {where} "
            f"({picker.last_failure}); {getattr(detect, 'hint', 'check the options')}"
        )
    if len(views.labels) >= min_views:
        return
    if unstill > max(close, missed):
        fix = (
            f"hold the {views.tool} still at each view (< {c.still_mm:g} mm and {c.still_deg:g} deg over "
            f"+-{c.still_window_s:g} s; or raise --still-mm / --still-deg) and keep it in the tracker's view"
        )
    elif close >= missed and views.tool is not None:
        apart = f"{c.min_change_deg:g} deg or {c.min_change_mm:g} mm"
        fix = f"hold the {views.tool} at more poses (each {apart} from the others)"
    else:
        fix = f"show the {what} at more positions and tilts"
    raise InputError(
        f"{len(views.labels)} usable views in {where} ({views.n_frames} frames; "
        f"{describe_rejections(views)}); {needed_for} needs at least {min_views}: {fix}"
    )
