"""The usable views of a recorded session, picked for a calibration: detected, still, distinct, spread.

A *view* is one video frame of a camera (a stereo pair: the two cameras' frames nearest in time, or
the two halves of one combined frame). :func:`select_views` walks a session's frames in time order
through the rules of :mod:`endolab.acquire.view_rules` (:class:`~endolab.acquire.view_rules.ViewPicker`):
the tracked tool's pose at each frame's time comes from
:func:`~endolab.acquire.align.align_poses_to_frames` (interpolated between the two OK samples around
the frame, no further apart than ``max_gap_s``; never bridged over a dropout), its stillness from
:func:`~endolab.acquire.view_rules.pose_motion`; with a tracked board, both tools' poses, and the
stillness of the body that moves (:func:`~endolab.acquire.view_rules.frame_poses`). Every frame not
used is counted by reason, and the
session's stream timing (:func:`~endolab.acquire.align.measure_alignment`) and each view's distance to
its nearest tracker sample are reported beside the views, so a calibration says what it was made of.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError, DetectionError, InputError
from ..io.session import Session
from .view_rules import REASONS, ViewCriteria, ViewPicker, frame_poses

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
        Tracked: each view's time minus its nearest tracker sample's, absolute (s; with a board, the
        larger of the two tools').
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
    board_tool : str or None
        A tracked board's tool (hand-eye's ``tracked-board``, ``moving-board``).
    T_tracker_board : numpy.ndarray, shape (V, 4, 4), or None
        The board marker's pose ``T_tracker_gridmarker`` at each view's time (mm).
    board_moves : bool
        The rules judged the board relative to the tool (the tool held still), not the tool.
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
    board_tool: str | None = None
    T_tracker_board: np.ndarray | None = None
    board_moves: bool = False

    @property
    def moving_body(self) -> str:
        """The body whose stillness and distinctness picked the views, as the messages name it."""
        if self.board_moves:
            return f"{self.board_tool} (relative to the {self.tool})"
        return str(self.tool)

    def summary(self) -> tuple:
        """Report lines ``(label, value)``: the session, the views kept and why the others were not."""
        where = f"{self.session} (camera {'+'.join(self.cams)}{', ' + self.split if self.split else ''})"
        lines = [
            ("session", where),
            ("views picked", f"{len(self.labels)} of {self.n_frames} frames; " + describe_rejections(self)),
        ]
        if self.pose_offset_s is not None and len(self.pose_offset_s):
            off = np.asarray(self.pose_offset_s) * 1e3
            tools = self.tool if self.board_tool is None else f"{self.tool} and {self.board_tool}"
            lines.append(
                (
                    f"{tools} pose at the frame times",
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
            "session_board_tool": self.board_tool,
            "session_moving_body": self.moving_body if self.tool is not None else None,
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


def _session_tools(s: Session, dev: str) -> list:
    """The tools tracker ``dev`` of session ``s`` recorded, in order (refused: no such tracker, none)."""
    if dev not in s.trackers:
        have = ", ".join(s.trackers) or "none"
        raise InputError(f"session {s.path} has no tracker {dev!r} (it has: {have}); check --dev")
    tools = list(dict.fromkeys(t for f in s.tracker_frames(dev) for t in f.tools))
    if not tools:
        raise DataError(f"session {s.path} recorded no tool on {dev}; record it with the tool in view")
    return tools


def pick_session_tool(
    s,
    tool: str | None,
    dev: str = "ndi0",
    *,
    tool_option: str = "--tool",
    besides: str | None = None,
    tools=None,
) -> str:
    """The tool of session ``s`` to calibrate: ``tool``, or the only one tracked on ``dev``.

    ``tool_option`` is the command-line option that names ``tool``, for the messages; ``besides``
    another tool already picked (a tracked board's), which the default is not; ``tools`` the tools
    tracked, if already read.

    Raises
    ------
    InputError
        No tracker ``dev`` (``--dev``), no tool ``tool``, several tools and no ``tool``.
    DataError
        The tracker recorded no tool.
    """
    tools = _session_tools(s, dev) if tools is None else list(tools)
    if tool is None:
        if besides is not None:
            tools = [t for t in tools if t != besides]
            if not tools:
                raise InputError(
                    f"session {s.path} tracked only {besides!r} on {dev}, no other tool; record the scope's "
                    "tool too, or check --board-tool"
                )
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


def _tracks(s: Session, tool: str | None, board_tool: str | None, dev: str):
    """The names and ``(t_s, T)`` samples of the tool (and of the board)."""
    tools, board = _session_tools(s, dev), None
    if board_tool is not None:
        board = pick_session_tool(s, board_tool, dev, tool_option="--board-tool", tools=tools)
    name = pick_session_tool(s, tool, dev, besides=board, tools=tools)
    if name == board:
        raise InputError(
            f"--tool and --board-tool both name {name!r}: the scope's and the board's markers are two tools"
        )
    names = [n for n in (name, board) if n is not None]
    tracks = s.tracks(names, dev)  # one reading of the polls for both
    return name, board, [tracks[n][:2] for n in names]


def select_views(
    session,
    detect,
    *,
    cams: tuple,
    split: str | None = None,
    tracked: bool = False,
    tool: str | None = None,
    board_tool: str | None = None,
    board_moves: bool = False,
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
        The tracked tool (needed when the session tracked several besides ``board_tool``).
    board_tool : str, optional
        Tracked: a tracked board's tool; a view then needs its pose too, kept in
        :attr:`SessionViews.T_tracker_board`.
    board_moves : bool
        With ``board_tool``: rules 1-2 judge the board relative to ``tool`` (the board moved, the tool
        held still) instead of ``tool``.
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
    from .align import measure_alignment

    c = criteria or ViewCriteria()
    s = open_session(session)
    frames = _frames(s, cams, split, c.max_pair_s)
    if (board_tool is not None or board_moves) and not tracked:
        raise InputError("board_tool and board_moves are rules of a tracked procedure: pass tracked=True")
    if board_moves and board_tool is None:
        raise InputError(
            "board_moves judges the board relative to the tool: name the board's tool (board_tool)"
        )
    name, board = None, None
    if tracked:
        name, board, tracks = _tracks(s, tool, board_tool, dev)
        fp = frame_poses(tracks, [f[0] for f in frames], c, board_moves=board_moves)
    picker = ViewPicker(detect, c, tracked)
    for i, (t, label, load) in enumerate(frames):
        if progress is not None:
            progress(i, len(frames), label)
        if tracked:
            motion = (float(fp.motion_mm[i]), float(fp.motion_deg[i]))
            picker.offer(t, label, load, fp.T_judged[i], motion, fp.offset_s[i], poses=fp.T[i])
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
        T_tracker_tool=np.array([k.poses[0] for k in kept]).reshape(-1, 4, 4) if tracked else None,
        pose_offset_s=np.array([k.offset_s for k in kept], float) if tracked else None,
        image_size=picker.image_size,
        n_frames=len(frames),
        rejected=rejected,
        tool=name,
        alignment=alignment,
        last_failure=picker.last_failure,
        board_tool=board,
        T_tracker_board=np.array([k.poses[1] for k in kept]).reshape(-1, 4, 4) if board else None,
        board_moves=board_moves,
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
    body = views.moving_body
    seen = "it" if views.board_tool is None else f"the {views.tool} and the {views.board_tool}"
    if unstill > max(close, missed):
        fix = (
            f"hold the {body} still at each view (< {c.still_mm:g} mm and {c.still_deg:g} deg over "
            f"+-{c.still_window_s:g} s; or raise --still-mm / --still-deg) and keep {seen} in the tracker's "
            "view"
        )
    elif close >= missed and views.tool is not None:
        apart = f"{c.min_change_deg:g} deg or {c.min_change_mm:g} mm"
        fix = f"hold the {body} at more poses (each {apart} from the others)"
        if views.board_tool is not None and not views.board_moves:
            fix += (
                f"; or, if the {views.board_tool} was the one moved, in front of a still {views.tool}: "
                "--setup moving-board"
            )
    else:
        fix = f"show the {what} at more positions and tilts"
    raise InputError(
        f"{len(views.labels)} usable views in {where} ({views.n_frames} frames; "
        f"{describe_rejections(views)}); {needed_for} needs at least {min_views}: {fix}"
    )
