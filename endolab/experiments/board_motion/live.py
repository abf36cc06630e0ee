"""Paper 001 live: one layout's protocol from a tracker and a camera (``run(params, "live", live={...})``).

:class:`LiveAcquisition` takes the protocol one capture at a time, so that a notebook can drive it step
by step: the camera-calibration views (``params.n_intrinsic_views``), then -- in the recorded session's
order -- the evaluation set (``params.n_eval_poses``) and each of ``params.n_trials`` trials
(``params.n_poses``), each as moving the endoscope (AX = XB, AX = YB) and moving the board (AX = BYC).
:attr:`~LiveAcquisition.step` says what to do next and how many captures are taken;
:meth:`~LiveAcquisition.capture` takes one now (after a prompt or a pedal),
:meth:`~LiveAcquisition.capture_when_still` when the tools are held still at a new place
(:class:`endolab.acquire.StillDetector`). A capture is one poll of the protocol's tools, ``scope`` and
``gridmarker`` as :func:`~.sources.recording_scene` names them (``tool_names`` maps them to the
tracker's names; the tracker's frame is the reference), and one camera frame
(:meth:`endolab.acquire.VideoSource.read_latest`) whose corners are detected as the recorded session's
were (:func:`~.simulation.detect_corners`). A capture with a tool not tracked or the board not found is
refused and taken again (the step stays; the session notes the retake) -- what a real operator does,
where the motion script of the simulation loses the view instead.

Everything is recorded as it comes (:class:`~endolab.io.session.Recorder`: every poll, every frame,
one event per capture with its corners) in the format of :func:`~.sources.record_dataset`, and
:func:`~.run.run` reads the session back by :func:`~.sources.load_session`: the solvers, tables and
figures are the recorded source's code. :func:`acquire_live` runs the whole protocol from a tracker URL
(or a ready tracker source), a camera (index, file or URL with its capture options) and a ``trigger``
(``input``) or the stillness detector; :func:`~.live_emulated.emulated_live` gives the settings of a
run through the NDI emulator and a rendered video file.

What stays unsupported: several layouts in one live run (record each layout as its own session); a
reference marker (the tracker's frame is the reference, as in the paper). A live session has no truth:
the errors of X and Y against it are NaN, and ``Results.solutions`` holds the calibrations themselves
in the tracker's marker frame (``scope_mount_deg`` is set to 180 deg: the identity relabelling).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from ...errors import InputError
from ...io.session import Recorder, ending_of
from .params import EVAL_TRIAL, LAYOUTS, MOTIONS, SIMULATED_MOUNT_DEG, Params
from .simulation import detect_corners
from .sources import _uv_json

__all__ = ["PROTOCOL_TOOLS", "LiveStep", "CaptureResult", "LiveAcquisition", "live_plan", "acquire_live"]

PROTOCOL_TOOLS = ("scope", "gridmarker")
"""The protocol's tools (:func:`~.sources.recording_scene`'s names): the scope's and the board's marker."""

CAM = "cam0"
_STILL_OPTIONS = ("window_s", "max_mm", "max_deg", "rearm_mm", "rearm_deg")
_CAMERA_OPTIONS = ("backend", "width", "height", "fps", "fourcc", "cam")
_DO = {
    "camera": "show the whole board to the endoscope from a new angle and distance (tilted up to about "
    "35 deg, anywhere in the image) and hold it still",
    "endoscope": "the board rests; move the endoscope to a new view of the whole board and hold it still, "
    "both markers in the tracker's view",
    "board": "the endoscope rests in its holder; move the board to a new view of the whole board and hold "
    "it still, both markers in the tracker's view",
}


def live_plan(params: Params) -> list[tuple[str, int | None, int]]:
    """The acquisitions of a live run, in order: ``(kind, trial, n_captures)``.

    ``("camera", None, n_intrinsic_views)`` first, then for the evaluation set (trial -1) and each
    trial ``("endoscope", trial, n)`` and ``("board", trial, n)``: the recorded session's order.
    """
    plan = [("camera", None, params.n_intrinsic_views)]
    for trial in (EVAL_TRIAL, *range(params.n_trials)):
        n = params.n_eval_poses if trial == EVAL_TRIAL else params.n_poses
        plan += [(motion, trial, n) for motion in MOTIONS]
    return plan


def live_params(params: Params, layout: str) -> Params:
    """The parameters a live run of ``layout`` records and is analysed with: ``params`` with that one
    layout and the identity relabelling of the scope's marker frame (``scope_mount_deg`` 180 deg)."""
    return replace(params, layouts=(layout,), scope_mount_deg=SIMULATED_MOUNT_DEG)


@dataclass(frozen=True)
class LiveStep:
    """What to do next in a live acquisition, and how far it has come.

    Attributes
    ----------
    layout : str
    kind : {"camera", "endoscope", "board"}
        A camera-calibration view, or the body moved.
    trial : int or None
        The trial (-1: the evaluation set; None for a camera view).
    i, n : int
        Captures of this acquisition taken so far, and needed.
    taken, total : int
        Captures of the whole protocol taken so far, and needed.
    """

    layout: str
    kind: str
    trial: int | None
    i: int
    n: int
    taken: int
    total: int

    @property
    def acquisition(self) -> str:
        """``"camera calibration"`` or e.g. ``"layout 1, moving the board, trial 0"``."""
        if self.kind == "camera":
            return "camera calibration"
        which = "evaluation set" if self.trial == EVAL_TRIAL else f"trial {self.trial}"
        return f"{self.layout}, moving the {self.kind}, {which}"

    @property
    def instruction(self) -> str:
        """What the operator does for this capture."""
        return f"{self.acquisition}, capture {self.i + 1} of {self.n}: {_DO[self.kind]}"

    def __str__(self) -> str:  # the prompt of a trigger such as ``input``
        return f"[{self.taken + 1}/{self.total}] {self.instruction} "


@dataclass(frozen=True)
class CaptureResult:
    """One capture: the step it was for, whether it was kept, why not, the corners found."""

    step: LiveStep
    accepted: bool
    reason: str = ""
    n_corners: int = 0

    @property
    def message(self) -> str:
        s = self.step
        if self.accepted:
            return f"taken: {s.acquisition}, {s.i + 1} of {s.n} ({self.n_corners} corners)"
        return f"refused, take it again: {s.acquisition}, {s.i + 1} of {s.n}: {self.reason}"

    def __str__(self) -> str:
        return self.message


def _tool_names(tool_names) -> dict:
    names = {t: t for t in PROTOCOL_TOOLS} if tool_names is None else dict(tool_names)
    if set(names) != set(PROTOCOL_TOOLS) or not all(isinstance(v, str) and v for v in names.values()):
        raise InputError(
            f"tool_names must map the protocol's tools {list(PROTOCOL_TOOLS)} (the scope's marker and the "
            f"board's) to the names the tracker reports; got {tool_names!r}"
        )
    return names


def _gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    return img if img.ndim == 2 else cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)


class LiveAcquisition:
    """One layout's protocol from ``tracker`` and ``camera``, one capture at a time, recorded.

    Parameters
    ----------
    params : Params
        The protocol's counts (``n_intrinsic_views``, ``n_eval_poses``, ``n_trials``, ``n_poses``),
        the board (``board_cols``, ``board_rows``, ``board_spacing_mm``) and the camera's
        ``image_size`` (checked against its frames).
    tracker : endolab.acquire.TrackerSource
        Reports the tools of ``tool_names``; started and stopped here.
    camera : endolab.acquire.VideoSource
        The endoscope's camera; started and stopped here.
    layout : str
        The layout set up (a name of :data:`~.params.LAYOUTS`: a label of the recording here).
    out : str or Path
        Folder the session folder is created in.
    tool_names : dict, optional
        ``{"scope": name, "gridmarker": name}`` as the tracker reports them (default those names).
    session_id : str, optional
        The session folder's name (default: the time and a random suffix).
    still : dict, optional
        :class:`~endolab.acquire.StillDetector` thresholds (``window_s``, ``max_mm``, ``max_deg``,
        ``rearm_mm``, ``rearm_deg``) for :meth:`capture_when_still`.

    Use it as a context manager (or :meth:`start`, then :meth:`finish` or :meth:`stop`).
    """

    def __init__(self, params, tracker, camera, *, layout, out, tool_names=None, session_id=None, still=None):
        from ...acquire import StillDetector

        if not isinstance(params, Params):
            raise InputError(f"params must be a board_motion.Params; got {type(params).__name__}")
        if layout not in LAYOUTS:
            raise InputError(f"layout must be one of {list(LAYOUTS)}; got {layout!r}")
        if out is None:
            raise InputError("out: name the folder the live session is recorded into (e.g. 'sessions')")
        bad = sorted(set(still or {}) - set(_STILL_OPTIONS))
        if bad:
            raise InputError(f"still options {bad} are unknown; use {list(_STILL_OPTIONS)}")
        self.params, self.layout = live_params(params, layout), layout
        self.tracker, self.camera = tracker, camera
        self.tool_names = _tool_names(tool_names)
        self.out, self.session_id = Path(out), session_id
        self.plan = live_plan(self.params)
        self.detector = StillDetector([self.tool_names[t] for t in PROTOCOL_TOOLS], **dict(still or {}))
        self.rec: Recorder | None = None
        self._a = self._i = self._taken = 0
        self._intrinsic: list = []
        self._stills: set = set()

    # ---- the session's life ----------------------------------------------------------------------

    def _metadata(self) -> dict:
        return {
            "experiment": "paper001_board_motion",
            "simulated": self.tracker.describe().get("source") == "emulated",
            "board_motion": {
                "params": json.loads(json.dumps(asdict(self.params))),
                "recorded_trials": self.params.n_trials,
                "layouts": {self.layout: self.tracker.dev},
                "live": {"layout": self.layout, "tool_names": dict(self.tool_names)},
                "note": "LIVE: the tracker's polls and the camera's frames as taken, one capture per step",
            },
        }

    def start(self) -> None:
        """Create the session folder, start the tracker and the camera."""
        if self.rec is not None:
            raise InputError("the live acquisition was started already")
        self.rec = Recorder(self.out, session_id=self.session_id, metadata=self._metadata())
        try:
            self.tracker.start()
            self.camera.start()
            self.rec.add_tracker(self.tracker.dev, **self.tracker.describe(), layout=self.layout)
            self.rec.add_camera(CAM, **self.camera.describe())
        except BaseException:
            self._release()
            self.rec.discard()  # a start that failed leaves no session folder
            self.rec = None
            raise
        self._begin_acquisition()

    def _release(self) -> None:
        for source in (self.tracker, self.camera):
            source.stop()

    def stop(self, *, ended: str = "stopped by user") -> None:
        """Stop the devices and close the session, recording how it ended (idempotent)."""
        if self.rec is None or self.rec.closed:
            return
        events = self.tracker.drain_events()
        try:
            self._release()
        finally:
            self.rec.write_events(events)
            self.rec.close(ended=ended)

    def finish(self) -> Path:
        """Close the complete session; returns its folder.

        Raises
        ------
        InputError
            Captures are still to take (:meth:`stop` ends a session early).
        """
        if not self.done:
            raise InputError(
                f"the live acquisition is not complete: {self._total() - self._taken} captures to take, "
                f"next: {self.step.instruction}; stop() ends it early"
            )
        self.stop(ended="finished")
        return self.path

    def __enter__(self) -> LiveAcquisition:
        self.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.stop(ended="finished" if self.done else "stopped by user")
        else:
            self.stop(ended="stopped by user" if issubclass(exc_type, KeyboardInterrupt) else ending_of(exc))

    # ---- where it stands -------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The session folder."""
        if self.rec is None:
            raise InputError("the live acquisition is not started: no session folder yet")
        return self.rec.path

    @property
    def done(self) -> bool:
        return self._a >= len(self.plan)

    def _total(self) -> int:
        return sum(n for _, _, n in self.plan)

    @property
    def step(self) -> LiveStep | None:
        """The next capture to take (None once the protocol is complete)."""
        if self.done:
            return None
        kind, trial, n = self.plan[self._a]
        return LiveStep(self.layout, kind, trial, self._i, n, self._taken, self._total())

    @property
    def counts(self) -> dict:
        """``{acquisition: (taken, needed)}`` of every acquisition of the protocol, in order."""
        out = {}
        for a, (kind, trial, n) in enumerate(self.plan):
            label = LiveStep(self.layout, kind, trial, 0, n, 0, 0).acquisition
            out[label] = (n if a < self._a else self._i if a == self._a else 0, n)
        return out

    # ---- captures --------------------------------------------------------------------------------

    def _current(self) -> LiveStep:
        if self.rec is None or self.rec.closed:
            raise InputError("the live acquisition is not running; use it in a 'with' block or call start()")
        if self.done:
            raise InputError("the live acquisition is complete; call finish()")
        return self.step

    def _record_poll(self, frame) -> None:
        missing = [v for v in self.tool_names.values() if v not in frame.tools]
        if missing:
            raise InputError(
                f"the tracker reports no tool {missing} (tool_names {self.tool_names}); it reports "
                f"{list(frame.tools)}: map the protocol's tools to those names"
            )
        self.rec.write_frame(frame, err_kind=self.tracker.err_kind)

    def capture_when_still(self, *, timeout_s: float | None = None) -> CaptureResult:
        """Poll until the tools are still at a new place (:attr:`detector`), then :meth:`capture`.

        Raises
        ------
        InputError
            No such pose within ``timeout_s`` (s; None: wait).
        """
        from ...acquire import poll_until_still

        self._current()
        frame = poll_until_still(self.tracker, self.detector, timeout_s=timeout_s, on_frame=self._record_poll)
        return self.capture(frame)

    def capture(self, frame=None) -> CaptureResult:
        """Take the current step's capture now: a tracker poll (or ``frame``, a poll taken already) and
        the camera's newest frame; kept if both tools are tracked and the board is found.

        Returns
        -------
        CaptureResult
            Not accepted: the step stays (take it again); the reason says what was missing.
        """
        step = self._current()
        t_press_ns = time.monotonic_ns()
        tracked = step.kind != "camera"
        if tracked and frame is None:
            frame = self.tracker.poll_latest()
            self._record_poll(frame)
        view = self.camera.read_latest()
        gray = self._checked_gray(view.image)
        vi = self.rec.write_video_frame(
            CAM, view.image, t_grab_ns=view.t_grab_ns, t_retrieve_ns=view.t_retrieve_ns
        )
        uv = detect_corners(self.params, gray)
        n = 0 if uv is None else int(np.isfinite(uv).all(-1).sum())
        lost = [
            f"{name} ({frame.state[frame.index(name)]})"
            for name in (self.tool_names[t] for t in PROTOCOL_TOOLS)
            if tracked and not np.isfinite(frame.pose(name)).all()
        ]
        if lost or uv is None:
            reason = "; ".join(
                ([f"not tracked: {', '.join(lost)}"] if lost else [])
                + (["the board was not found (fewer than 12 corners, or not labelled)"] if uv is None else [])
            )
            self._event(step, "board_motion_retake", t_press_ns, not_tracked=lost, reason=reason, video=vi)
            result = CaptureResult(step, False, reason, n)
        else:
            self._keep(step, frame, view, uv, vi, t_press_ns, gray)
            result = CaptureResult(step, True, "", n)
        if frame is not None:  # the next hands-free capture needs a move away from this pose
            self.detector.mark(frame)
        return result

    def _checked_gray(self, image) -> np.ndarray:
        gray = _gray(image)
        size = (gray.shape[1], gray.shape[0])
        if size != tuple(self.params.image_size):
            raise InputError(
                f"the camera gives {size[0]} x {size[1]} images; params.image_size is "
                f"{tuple(self.params.image_size)}: pass Params(image_size={size}) or set the camera's "
                "width and height"
            )
        return gray

    def _event(self, step: LiveStep, kind: str, t_ns: int, **detail) -> None:
        self._write_event(kind, t_ns, step.kind, step.trial, i=step.i, **detail)

    def _write_event(self, kind: str, t_ns: int, motion: str, trial, **detail) -> None:
        d = {"layout": self.layout, "motion": motion, "trial": trial, **detail}
        self.rec.write_events([{"t_ns": int(t_ns), "dev": self.tracker.dev, "type": kind, "detail": d}])

    def _keep(self, step, frame, view, uv, vi, t_press_ns, gray) -> None:
        if step.kind == "camera":
            self._intrinsic.append((_uv_json(uv), vi))
            rows, index = zip(*self._intrinsic, strict=True)
            self.rec.write_json("intrinsic_views.json", {"uv": list(rows), "video_index": list(index)})
            self._still_once("intrinsics", gray)
        else:
            scope = self.tool_names["scope"]
            cap = {"seq": frame.seq, "frame": int(frame.frame[frame.index(scope)]), "t_press_ns": t_press_ns}
            self._event(step, "board_motion_capture", view.t_grab_ns, **cap, uv=_uv_json(uv), video=vi)
            if step.kind == "board" and step.trial == EVAL_TRIAL:
                self._still_once("capture", gray)
        self._taken += 1
        self._i += 1
        if self._i == self.plan[self._a][2]:
            self._a, self._i = self._a + 1, 0
            self._begin_acquisition()

    def _still_once(self, name: str, gray) -> None:
        if name not in self._stills:
            self.rec.write_still(name, gray, 0)
            self._stills.add(name)

    def _begin_acquisition(self) -> None:
        """The acquisition now current starts (its ``board_motion_segment`` event; none for the camera)."""
        if self.done or self.plan[self._a][0] == "camera":
            return
        kind, trial, n = self.plan[self._a]
        self._write_event("board_motion_segment", time.monotonic_ns(), kind, trial, n_images=n)


# --------------------------------------------------------------------------------------------------
# the whole protocol from a tracker URL and a camera


def _tracker_source(tracker, tools):
    from ...acquire import LiveTrackerSource, TrackerSource
    from ...io.ndi import ToolSpec

    if isinstance(tracker, TrackerSource):
        if tools:
            raise InputError("tools are for a tracker URL; a tracker source brings its own")
        return tracker
    if not isinstance(tracker, str) or not tracker:
        raise InputError(
            "tracker must be a tracker URL (serial path, or socket://host:8765) or an endolab.acquire "
            f"TrackerSource (e.g. EmulatedTrackerSource); got {tracker!r}"
        )
    if isinstance(tools, dict):  # {name: .rom path or None}
        tools = [ToolSpec(name, rom=rom) for name, rom in tools.items()]
    return LiveTrackerSource(tracker, list(tools or ()))


def _camera_source(camera, options):
    from ...acquire import CaptureVideoSource, VideoSource

    if isinstance(camera, VideoSource):
        if options:
            raise InputError("camera_options are for a camera index, file or URL; a VideoSource is set up")
        return camera
    if camera is None or isinstance(camera, bool):
        raise InputError(
            "camera: give the endoscope's camera, a device index, video file or URL (with camera_options "
            f"width, height, fps, fourcc, backend), or an endolab.acquire VideoSource; got {camera!r}"
        )
    bad = sorted(set(options or {}) - set(_CAMERA_OPTIONS))
    if bad:
        raise InputError(f"camera_options {bad} are unknown; use {list(_CAMERA_OPTIONS)}")
    return CaptureVideoSource(camera, **dict(options or {}))


def live_layout(params: Params, layout: str | None) -> str:
    """The one layout of a live run: ``layout``, or ``params.layouts`` if it names only one."""
    if layout is None:
        if len(params.layouts) != 1:
            raise InputError(
                f"several layouts in one live run are not supported (params.layouts is {params.layouts}): "
                "a live run records one layout; pass live['layout'] (one of "
                f"{list(LAYOUTS)}) or Params(layouts=(one,)), and record each layout as its own session"
            )
        layout = params.layouts[0]
    if not isinstance(layout, str):
        raise InputError(
            f"several layouts in one live run are not supported: layout must be one name of {list(LAYOUTS)}; "
            f"got {layout!r} (record each layout as its own session)"
        )
    return layout


def acquire_live(
    params: Params,
    *,
    tracker=None,
    camera=None,
    out,
    layout: str | None = None,
    tools=None,
    tool_names=None,
    camera_options=None,
    session_id: str | None = None,
    trigger=None,
    feedback=None,
    still=None,
    timeout_s: float | None = None,
    igtl: str | None = None,
    igtl_names: dict | None = None,
    igtl_image: str | None = None,
) -> Path:
    """Record one layout's live protocol (:class:`LiveAcquisition`); returns the session folder.

    Parameters
    ----------
    params : Params
    tracker : str or endolab.acquire.TrackerSource
        A real tracker's URL (serial path or ``socket://host:8765``; with ``tools``) or a ready source
        (e.g. :class:`~endolab.acquire.EmulatedTrackerSource`).
    camera : int or str or endolab.acquire.VideoSource
        The endoscope's camera: a device index, video file or URL (``cv2.VideoCapture``, with
        ``camera_options`` ``width``, ``height``, ``fps``, ``fourcc``, ``backend``), or a source.
    out : str or Path
        Folder the session folder is created in.
    layout : str, optional
        The layout set up (default: ``params.layouts`` if it names one).
    tools : sequence of ToolSpec or dict, optional
        A tracker URL's tools: ``ToolSpec``s, or ``{name: .rom path}`` (None for a wired tool).
    tool_names : dict, optional
        ``{"scope": name, "gridmarker": name}`` as the tracker reports them.
    camera_options : dict, optional
    session_id : str, optional
    trigger : callable, optional
        ``trigger(step)`` before each capture, which is taken when it returns (``input`` works: the
        prompt is the :class:`LiveStep`). None: each capture is taken when the tools are still at a new
        place (:meth:`LiveAcquisition.capture_when_still`, ``still`` thresholds, ``timeout_s``).
    feedback : callable, optional
        ``feedback(result)`` after each capture with its :class:`CaptureResult` (``print`` works).
    still : dict, optional
    timeout_s : float, optional
        Longest wait for a still pose (s; None: no limit).
    igtl : str, optional
        Instead of ``tracker``: PlusServer's (or Slicer's) OpenIGTLink server, ``"host:port"``
        (:func:`endolab.acquire.igtl_live.igtl_live`).
    igtl_names : dict, optional
        ``igtl``: PLUS name to tracker tool name, e.g. ``{"ScopeToTracker": "scope", "BoardToTracker":
        "gridmarker"}`` (then ``tool_names`` may stay the default).
    igtl_image : str, optional
        ``igtl``: the IMAGE device that is the camera (PlusServer: ``"Image_Reference"``), instead of
        ``camera``.

    Returns
    -------
    Path
    """
    from ...acquire.igtl_live import igtl_live

    layout = live_layout(params, layout)
    over = igtl_live(igtl, igtl_names, igtl_image, camera=camera, other="tracker" if tracker else None)
    if over is None:
        src, cam = _tracker_source(tracker, tools), _camera_source(camera, camera_options)
    else:
        if tools or (camera_options and igtl_image is not None):
            raise InputError(
                "tools and camera_options are for a tracker URL and a camera index, file or URL; an "
                "OpenIGTLink server's tools are its igtl_names, its images come as sent"
            )
        src, cam = over[0], over[1] if igtl_image is not None else _camera_source(camera, camera_options)
    acq = LiveAcquisition(
        params, src, cam, layout=layout, out=out, tool_names=tool_names, session_id=session_id, still=still
    )
    with acq:
        while not acq.done:
            if trigger is not None:
                trigger(acq.step)
                result = acq.capture()
            else:
                result = acq.capture_when_still(timeout_s=timeout_s)
            if feedback is not None:
                feedback(result)
        return acq.finish()
