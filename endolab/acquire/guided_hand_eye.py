"""Guided hand-eye calibration, live: a tracked scope moved by hand, views taken when it is held still.

The live form of :mod:`endolab.experiments.guided_acquisition` (``docs/guidance.md``, section "Live").
A tracker source and a video source (:mod:`endolab.acquire.sources`, :mod:`endolab.acquire.video`:
live, emulated or replayed) are read together; for every video frame:

1. **Pose at the frame time.** The tracker is polled between frames, in the calling thread, until its
   newest sample is not older than the frame; the frame is paired with the nearest sample of the scope
   within :attr:`~endolab.acquire.view_gate.ViewRule.max_gap_s`. Every sample enters the motion window.
2. **State** (:mod:`endolab.acquire.view_gate`): scope not seen, moving, too close to a view already
   taken, no pattern (the pattern's ``detect``, run only on frames whose pose passed), hold still, or
   accepted (still for the hold time with the whole pattern found, and distinct).
3. **After an accepted view**: the pattern's pose ``T_cam_grid`` by PnP with the camera calibration
   (:func:`endolab.solvers.pnp.solve_pnp`); from 3 views on, the hand-eye re-solved as the guided
   experiment solves it (:func:`endolab.solvers.handeye.solve_hand_eye`: closed form, then maximum
   likelihood on the corners and the tracker poses), the guidance
   (:func:`endolab.solvers.guidance.hand_eye_guidance`: the predicted tip error now, the best feasible
   move in words) and the stop (the predicted error ``<= tolerance_mm``, or ``max_views``). Before the
   third view the instructions are fixed: tilt about the camera's x axis, then about its y axis
   (``FIRST_TILT_DEG``), so that the first three views rotate about two axes.

A plain chessboard whose ``inner_cols + inner_rows`` is even looks the same turned by half a turn, so
its corner labels are ambiguous; each view's labelling (as detected or half-turned) is the one whose
camera motions to the earlier views match the tracker's motions in rotation angle (the angle of ``A``
equals the angle of ``B`` in ``AX = XB``): measured quantities only (:func:`choose_half_turn`).

The library never prints: every frame gives a :class:`FrameStatus` (with the latest
:class:`ViewStatus`), which :func:`status_line` turns into one terminal line. The result is a
:class:`GuidedHandEyeRun`, a :class:`~endolab.acquire.calibrate.CalibrationRun` made by
:func:`~endolab.acquire.calibrate_handeye.calibrate_hand_eye_poses` (with the corners) and
:func:`~endolab.acquire.calibrate_images.add_pnp_to_report`, so its record and report are those of
``endolab calibrate hand-eye``, plus the views and the status history.

Defaults are those of the guided experiment's scene (``docs/guidance.md``): the pattern 70-150 mm from
the camera, the viewing axis within 50 deg of the pattern's normal, every corner 5 px inside the image;
candidate tilts of 15/30/45 deg, rolls up to 180 deg, translations of 20/40 mm; corner noise 0.2 px;
the tracker noise ``TRACKER_SIGMA`` rounded from the experiment's pooled Polaris Spectra model.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterator

import numpy as np

from .. import se3
from .._validate import as_float_array, check_positive
from ..camera import CameraModel
from ..errors import ConvergenceError, DegenerateInputError, DetectionError, EndolabError, InputError
from ..io.tracking import EndOfStream
from ..solvers.guidance import Move, Workspace, candidate_moves, hand_eye_guidance
from ..solvers.handeye import CornerObservations, PoseNoise, solve_hand_eye
from ..solvers.pnp import solve_pnp
from .calibrate import describe_pattern
from .guided_status import FrameStatus, GuidedHandEyeRun, GuidedView, ViewStatus, status_line
from .half_turn import choose_half_turn, half_turn_permutation
from .view_gate import ACCEPTED, HOLDING, MOVING, SCOPE_NOT_SEEN, TOO_CLOSE, ViewGate, ViewRule

__all__ = [
    "TRACKER_SIGMA",
    "PIXEL_SIGMA_PX",
    "VIEW_DISTANCE_MM",
    "MAX_VIEW_ANGLE_DEG",
    "MARGIN_PX",
    "ROTATIONS_DEG",
    "TRANSLATIONS_MM",
    "ROLLS_DEG",
    "FIRST_TILT_DEG",
    "MAX_VIEWS",
    "guidance_workspace",
    "host_frame_time_s",
    "host_pose_time_s",
    "GuidedView",
    "ViewStatus",
    "FrameStatus",
    "GuidedHandEyeRun",
    "GuidedHandEye",
    "calibrate_hand_eye_guided",
    "status_line",
]

TRACKER_SIGMA = (0.1, 0.0007)
"""Default tracker noise ``(translation mm, rotation rad)`` per axis: the guided experiment's noise model
(:func:`endolab.experiments.guided_acquisition.noise_model`, the Polaris Spectra model pooled over 8
devices: 0.07, 0.07, 0.15 mm and 0.0007, 0.0007, 0.0004 rad), rounded to isotropic values."""
PIXEL_SIGMA_PX = 0.2
"""Default corner noise (px), the guided experiment's."""
VIEW_DISTANCE_MM = (70.0, 150.0)
MAX_VIEW_ANGLE_DEG = 50.0
MARGIN_PX = 5.0
ROTATIONS_DEG = (15.0, 30.0, 45.0)
TRANSLATIONS_MM = (20.0, 40.0)
ROLLS_DEG = (15.0, 30.0, 45.0, 90.0, 135.0, 180.0)
FIRST_TILT_DEG = 30.0
MAX_VIEWS = 40


def guidance_workspace(camera: CameraModel, pattern, **marker_checks) -> Workspace:
    """The admissible poses of the guided experiment's scene, for this camera and pattern.

    Parameters
    ----------
    camera : CameraModel
        The scope camera's calibration (``image_size`` set).
    pattern : Chessboard or CharucoBoard
    **marker_checks
        ``marker_in_volume``, ``marker_distance_mm``, ``marker_normal_scope``, ``max_marker_angle_deg``
        of :class:`~endolab.solvers.guidance.Workspace` (none by default: the tracker's volume is not
        checked).

    Returns
    -------
    Workspace
    """
    return Workspace(
        camera,
        pattern.points_grid,
        distance_mm=VIEW_DISTANCE_MM,
        max_view_angle_deg=MAX_VIEW_ANGLE_DEG,
        margin_px=MARGIN_PX,
        **marker_checks,
    )


def host_frame_time_s(frame) -> float:
    """A video frame's time: its host grab time (s, ``time.monotonic`` base)."""
    return frame.t_grab_ns * 1e-9


def host_pose_time_s(frame) -> float:
    """A tracker frame's time: the middle of its request and reply (s, ``time.monotonic`` base)."""
    return 0.5 * (frame.t_tx_ns + frame.t_rx_ns) * 1e-9


MAX_POLLS_PER_FRAME = 16
"""Most tracker polls between two frames (a replayed tracker catching up with a replayed video)."""


class GuidedHandEye:
    """A live guided hand-eye session: frames and poses in, frame states out, a calibration at the end.

    :meth:`run` reads the sources; :meth:`add_pose` and :meth:`add_frame` are its two halves, for
    callers that read the sources themselves. :meth:`result` calibrates from the views taken so far.

    Parameters
    ----------
    tool : str
        The scope's tool name in the tracker's frames.
    pattern : Chessboard or CharucoBoard
        The static pattern the scope looks at.
    camera : CameraModel
        The scope camera's calibration (intrinsics, distortion, ``image_size``), for PnP, the ML
        refinement and the guidance.
    tolerance_mm : float
        Stop when the predicted RMS tip error is at most this (mm, > 0).
    max_views : int
        Stop after this many views (>= 3) even if the tolerance is not reached.
    tracker_sigma : (float, float)
        Tracker noise ``(translation mm, rotation rad)`` per axis, of the ML solve, the guidance and
        the bound (default :data:`TRACKER_SIGMA`).
    pixel_sigma_px : float
        Corner noise (px).
    method : str
        Closed form that starts the ML solve (:data:`endolab.solvers.handeye.HAND_EYE_METHODS`).
    workspace : Workspace, optional
        The admissible poses of the guidance (default :func:`guidance_workspace`).
    rule : ViewRule, optional
        When a view is taken (default :class:`~endolab.acquire.view_gate.ViewRule`).
    p_cam_tip : array_like, shape (3,)
        The tip whose error is predicted, in the camera frame (mm; default the camera centre).
    frame_time_s, pose_time_s : callable, optional
        The time (s) of a :class:`~endolab.acquire.video.VideoFrame` and of a
        :class:`~endolab.io.tracking.TrackerFrame` in one time base; default the host's
        (:func:`host_frame_time_s`, :func:`host_pose_time_s`). Sources on a virtual clock (an emulator
        and a simulated camera in scene time) pass the scene time of each.
    """

    def __init__(
        self,
        tool: str,
        pattern,
        camera: CameraModel,
        *,
        tolerance_mm: float,
        max_views: int = MAX_VIEWS,
        tracker_sigma: tuple[float, float] = TRACKER_SIGMA,
        pixel_sigma_px: float = PIXEL_SIGMA_PX,
        method: str = "kronecker",
        workspace: Workspace | None = None,
        rule: ViewRule | None = None,
        p_cam_tip=(0.0, 0.0, 0.0),
        frame_time_s: Callable | None = None,
        pose_time_s: Callable | None = None,
    ) -> None:
        _check_args(tool, pattern, camera, tolerance_mm, max_views, tracker_sigma, method)
        self.tool, self.pattern, self.camera, self.method = tool, pattern, camera, method
        self.tolerance_mm, self.max_views = float(tolerance_mm), int(max_views)
        self.tracker_sigma = (float(tracker_sigma[0]), float(tracker_sigma[1]))
        self.noise = PoseNoise(rot_sigma_rad=self.tracker_sigma[1], trans_sigma_mm=self.tracker_sigma[0])
        self.pixel_sigma_px = check_positive(pixel_sigma_px, "pixel_sigma_px")
        self.workspace = guidance_workspace(camera, pattern) if workspace is None else workspace
        if not isinstance(self.workspace, Workspace):
            raise InputError(f"workspace must be a Workspace; got {type(self.workspace).__name__}")
        self.gate = ViewGate(rule)
        self.p_cam_tip = as_float_array(p_cam_tip, "p_cam_tip", (3,))
        self.frame_time_s = frame_time_s or host_frame_time_s
        self.pose_time_s = pose_time_s or host_pose_time_s
        self._perm = half_turn_permutation(pattern)
        self._recent: deque = deque(maxlen=MAX_POLLS_PER_FRAME + 1)
        self.views: list[GuidedView] = []
        self.history: list[ViewStatus] = []

    # ---- the loop -------------------------------------------------------------------------------

    def run(self, tracker, video) -> Iterator[FrameStatus]:
        """Read both sources (started) frame by frame until the stop or the end of the video.

        Parameters
        ----------
        tracker : TrackerSource
            Started (inside its ``with`` block); polled between frames.
        video : VideoSource
            Started; read frame by frame.

        Yields
        ------
        FrameStatus
            One per frame; the last has ``stop`` True unless a source ended first.
        """
        while True:
            try:
                frame = video.read()
                t_f = float(self.frame_time_s(frame))
                self._poll(tracker, t_f)
            except EndOfStream:
                return
            status = self.add_frame(t_f, frame.image, frame.index)
            yield status
            if status.stop:
                return

    def _poll(self, tracker, t_frame_s: float) -> None:
        for _ in range(MAX_POLLS_PER_FRAME):
            f = tracker.poll()
            t = float(self.pose_time_s(f))
            self.add_pose(t, f.pose(self.tool))
            if t >= t_frame_s:
                return

    def add_pose(self, t_s: float, T_tracker_scope) -> None:
        """One tracker sample of the scope: time (s) and pose (4, 4) mm, NaN when not tracked."""
        T = np.asarray(T_tracker_scope, float)
        self._recent.append((float(t_s), T))
        self.gate.add_pose(t_s, T)

    def add_frame(self, t_s: float, image, frame_index: int = -1) -> FrameStatus:
        """One video frame (time s, BGR or grey uint8 image): its state, and a view if it is accepted."""
        T = self._paired(t_s)
        state, why, uv, view = self.gate.pose_state(t_s, T), "", None, None
        if state is None:
            det, uv, why = self._detect(image)
            state = self.gate.hold_state(t_s, det is not None)
            if state == ACCEPTED:
                try:
                    view = self._view(t_s, frame_index, T, det)
                except (DegenerateInputError, ConvergenceError) as exc:
                    state, why = self.gate.hold_state(t_s, False), f"no pose from the pattern: {exc}"
        if view is not None:
            self.gate.take(T)
            self.views.append(view)
            self.history.append(self._update())
        latest = self.history[-1] if self.history else None
        return FrameStatus(
            int(frame_index),
            float(t_s),
            state,
            self._detail(state, why),
            self.gate.speed_mm_s,
            self.gate.speed_deg_s,
            self.gate.held_s,
            self.gate.rule.hold_s,
            0 if uv is None else len(uv),
            view is not None,
            len(self.views),
            latest,
            T,
            image,
            uv,
        )

    def _paired(self, t_s: float) -> np.ndarray | None:
        if not self._recent:
            return None
        t, T = min(self._recent, key=lambda s: abs(s[0] - t_s))
        return T if abs(t - t_s) <= self.gate.rule.max_gap_s and np.isfinite(T).all() else None

    def _detect(self, image):
        """``(detection or None when no view can come of it, the points found (N, 2) px or None, why)``."""
        try:
            det = self.pattern.detect(image)
        except DetectionError:
            return None, None, "the pattern is not in view"
        n, m, uv = det.n_corners, self.pattern.n_points, det.image_points
        if det.coverage < self.gate.rule.min_coverage:
            return None, uv, f"{n} of {m} pattern points found: bring the whole pattern into view"
        if not det.absolute_ids:
            return None, uv, "the pattern's placement is ambiguous (a partial board): show all of it"
        return det, uv, ""

    def _detail(self, state: str, why: str) -> str:
        g = self.gate
        if state == MOVING:
            if math.isnan(g.speed_mm_s):
                return "moving (settling)"
            return f"moving {g.speed_mm_s:.1f} mm/s, {g.speed_deg_s:.1f} deg/s: hold the scope still"
        if state == HOLDING:
            return f"hold still {g.held_s:.1f}/{g.rule.hold_s:.1f} s"
        if state == ACCEPTED:
            return f"view {len(self.views)} taken"
        if state == TOO_CLOSE:
            return f"too close to view {g.closest_view + 1}: make the next move"
        if state == SCOPE_NOT_SEEN:
            return "the tracker does not see the scope's marker"
        return why or state

    # ---- a view ---------------------------------------------------------------------------------

    def _view(self, t_s: float, frame_index: int, T: np.ndarray, det) -> GuidedView:
        """The view's labelling and its pattern pose by PnP."""
        uv = det.image_points
        cands = [det.object_points]
        if self._perm is not None:  # the half-turned labelling of a board that looks the same turned
            cands.append(self.pattern.points_grid[self._perm[det.ids]])
        pnp = [solve_pnp(P, uv, self.camera) for P in cands]
        k = 0
        if len(pnp) > 1 and self.views:
            A_prev = [v.T_tracker_scope for v in self.views]
            C_prev = [v.T_cam_grid for v in self.views]
            k = choose_half_turn(A_prev, C_prev, T, [r.T_cam_grid for r in pnp])
        return GuidedView(
            float(t_s),
            int(frame_index),
            T.copy(),
            pnp[k].T_cam_grid,
            cands[k],
            uv.copy(),
            float(pnp[k].rms_px),
        )

    def _corners(self) -> CornerObservations:
        return CornerObservations(
            [v.object_points for v in self.views],
            [v.image_points for v in self.views],
            self.camera,
            self.pixel_sigma_px,
        )

    def _update(self) -> ViewStatus:
        """Re-solve the hand-eye with the new view and ask the guidance what to do next."""
        n, pnp_rms = len(self.views), self.views[-1].pnp_rms_px
        if n < 3:
            return self._first_status(n, pnp_rms)
        A = np.array([v.T_tracker_scope for v in self.views])
        C = np.array([v.T_cam_grid for v in self.views])
        stop_cap = n >= self.max_views
        try:
            res = solve_hand_eye(A, C, method=self.method, tracker_noise=self.noise, corners=self._corners())
        except (DegenerateInputError, ConvergenceError) as exc:
            text = f"the views do not determine the calibration yet ({exc}); take a view tilted another way"
            return self._status(n, math.nan, stop_cap, text, None, math.nan, pnp_rms)
        X, Y, d = res.T_scope_cam, res.T_tracker_grid, res.diagnostics
        try:
            g = hand_eye_guidance(
                A,
                X,
                Y,
                tracker_noise=self.noise,
                workspace=self.workspace,
                pixel_sigma_px=self.pixel_sigma_px,
                tolerance_mm=self.tolerance_mm,
                p_cam_tip=self.p_cam_tip,
                rotations_deg=ROTATIONS_DEG,
                translations_mm=TRANSLATIONS_MM,
                rolls_deg=ROLLS_DEG,
            )
        except EndolabError as exc:  # the estimate puts the pattern outside a view: no prediction yet
            text = f"no prediction at this estimate ({exc}); take another view"
            return self._status(n, math.nan, stop_cap, text, None, math.nan, pnp_rms, res)
        stop = g.reached or stop_cap
        text = g.instruction
        if stop and not g.reached:
            text = (
                f"stop: {n} views, the cap; the predicted tip error {g.predicted_tip_mm:.3f} mm is above "
                f"the {self.tolerance_mm:g} mm tolerance"
            )
        move = None if stop else g.best
        after = g.predicted_after_mm if move is not None else math.nan
        rms = (
            float(np.sqrt(np.mean(np.square(d.trans_residual_mm)))),
            float(np.sqrt(np.mean(np.square(d.rot_residual_deg)))),
        )
        return self._status(n, g.predicted_tip_mm, stop, text, move, after, pnp_rms, res, rms, g)

    def _status(self, n, pred, stop, text, move, after, pnp_rms, res=None, rms=(math.nan,) * 2, g=None):
        X = None if res is None else res.T_scope_cam
        Y = None if res is None else res.T_tracker_grid
        prev = next((h.T_scope_cam for h in reversed(self.history) if h.T_scope_cam is not None), None)
        change = math.nan if X is None or prev is None else float(np.linalg.norm(X[:3, 3] - prev[:3, 3]))
        reproj = math.nan if res is None or res.diagnostics.ml is None else res.diagnostics.ml.reproj_rms_px
        return ViewStatus(
            n_views=n,
            predicted_tip_mm=float(pred),
            tolerance_mm=self.tolerance_mm,
            reached=bool(pred <= self.tolerance_mm),
            stop=bool(stop),
            instruction=text,
            move=move,
            predicted_after_mm=float(after),
            residual_rms_mm=rms[0],
            residual_rms_deg=rms[1],
            reproj_rms_px=float(reproj),
            change_mm=change,
            pnp_rms_px=float(pnp_rms),
            T_scope_cam=X,
            T_tracker_grid=Y,
            guidance=g,
        )

    def _first_status(self, n: int, pnp_rms: float) -> ViewStatus:
        """Views 1 and 2: tilt about the camera's x, then its y axis (two rotation axes for the solver)."""
        move = self._first_move("x" if n == 1 else "y")
        text = f"view {n + 1} of the first 3: {move.instruction}"
        return self._status(n, math.nan, False, text, move, math.nan, pnp_rms)

    def _first_move(self, axis: str) -> Move:
        """The tilt about ``axis`` by ``FIRST_TILT_DEG`` whose sign leaves the pattern less oblique."""
        C = self.views[-1].T_cam_grid
        depth = float(se3.transform_points(C, self.pattern.points_grid.mean(0)[None])[0, 2])
        moves = candidate_moves(
            max(depth, 1.0), rotations_deg=(FIRST_TILT_DEG,), translations_mm=(), rolls_deg=(FIRST_TILT_DEG,)
        )
        tilts = [m for m in moves if m.kind == "rotate" and m.axis == axis]
        return min(tilts, key=lambda m: -abs((se3.inv(m.T_cam_camnew) @ C)[2, 2]))

    # ---- the result ------------------------------------------------------------------------------

    def result(self) -> GuidedHandEyeRun:
        """The calibration of the views taken so far, as ``endolab calibrate hand-eye`` makes it.

        Returns
        -------
        GuidedHandEyeRun
            :func:`~endolab.acquire.calibrate_handeye.calibrate_hand_eye_poses` of the views' scope and
            pattern poses with their corners (ML), its report with each view's PnP RMS
            (:func:`~endolab.acquire.calibrate_images.add_pnp_to_report`) and a line on the guidance;
            the record's ``extra`` holds the frame times, the PnP RMS and the predicted error per view.

        Raises
        ------
        InputError
            Fewer than 3 views.
        DegenerateInputError, ConvergenceError
            The views do not determine the calibration.
        """
        from dataclasses import replace

        from ..io.calibration_inputs import ToolPoses
        from .calibrate_handeye import calibrate_hand_eye_poses
        from .calibrate_images import add_pnp_to_report

        n = len(self.views)
        if n < 3:
            raise InputError(
                f"{n} views taken; a hand-eye calibration needs at least 3: hold the scope still with the "
                "whole pattern in view at 3 poses tilted about two different axes"
            )
        A = np.array([v.T_tracker_scope for v in self.views])
        C = np.array([v.T_cam_grid for v in self.views])
        t = np.array([v.t_s for v in self.views])
        names = [f"view {i + 1}" for i in range(n)]
        last = self.history[-1]
        run = calibrate_hand_eye_poses(
            ToolPoses(A, t, self.tool, (self.tool,), "guided"),
            ToolPoses(C, t, "camera", ("camera",), "guided"),
            self.method,
            tracker_sigma=self.tracker_sigma,
            view_names=names,
            extra=self._extra(),
            corners=self._corners(),
        )
        run = add_pnp_to_report(run, names, [v.pnp_rms_px for v in self.views], {}, self.pattern)
        pred = last.predicted_tip_mm
        words = "reached" if last.reached else "not reached"
        line = (
            "guidance",
            f"{n} views; predicted tip error {pred:.3f} mm, {self.tolerance_mm:g} mm tolerance {words}",
        )
        report = replace(run.report, summary=(*run.report.summary, line))
        return GuidedHandEyeRun(
            run.record, run.result, report, run.bound, tuple(self.views), tuple(self.history), last.reached
        )

    def _extra(self) -> dict:
        def num(x: float):
            return float(x) if math.isfinite(x) else None

        return {
            "camera_source": "live video, guided",
            "pattern": describe_pattern(self.pattern),
            "frame_index": [v.frame_index for v in self.views],
            "frame_t_s": [v.t_s for v in self.views],
            "pnp_rms_px": [v.pnp_rms_px for v in self.views],
            "guidance": {
                "tolerance_mm": self.tolerance_mm,
                "max_views": self.max_views,
                "reached": bool(self.history[-1].reached),
                "predicted_tip_mm": [num(h.predicted_tip_mm) for h in self.history],
                "pixel_sigma_px": self.pixel_sigma_px,
            },
        }


def _check_args(tool, pattern, camera, tolerance_mm, max_views, tracker_sigma, method) -> None:
    from ..solvers.handeye import HAND_EYE_METHODS

    if not isinstance(tool, str) or not tool:
        raise InputError(f"tool must be the scope's tool name in the tracker's frames; got {tool!r}")
    describe_pattern(pattern)
    if not isinstance(camera, CameraModel):
        raise InputError(
            f"camera must be an endolab.camera.CameraModel (the scope camera's calibration); got "
            f"{type(camera).__name__}"
        )
    if not (isinstance(tolerance_mm, (int, float)) and math.isfinite(tolerance_mm) and tolerance_mm > 0):
        raise InputError(f"tolerance_mm must be a positive tip error in mm (e.g. 0.25); got {tolerance_mm!r}")
    if isinstance(max_views, bool) or not isinstance(max_views, (int, np.integer)) or max_views < 3:
        raise InputError(f"max_views must be an integer >= 3; got {max_views!r}")
    if len(tuple(tracker_sigma)) != 2:
        raise InputError(f"tracker_sigma must be (translation mm, rotation rad); got {tracker_sigma!r}")
    if method not in HAND_EYE_METHODS:
        raise InputError(f"method must be one of {HAND_EYE_METHODS}; got {method!r}")


def calibrate_hand_eye_guided(
    tracker,
    tool: str,
    video,
    pattern,
    camera: CameraModel,
    tolerance_mm: float,
    max_views: int = MAX_VIEWS,
    on_status: Callable[[FrameStatus], None] | None = None,
    *,
    tracker_sigma: tuple[float, float] = TRACKER_SIGMA,
    pixel_sigma_px: float = PIXEL_SIGMA_PX,
    method: str = "kronecker",
    workspace: Workspace | None = None,
    rule: ViewRule | None = None,
    frame_time_s: Callable | None = None,
    pose_time_s: Callable | None = None,
) -> GuidedHandEyeRun:
    """A guided hand-eye calibration from a live tracker and video, until the tolerance or ``max_views``.

    The session of :class:`GuidedHandEye` (see the module docstring), run to its end.

    Parameters
    ----------
    tracker : TrackerSource
        Started (inside its ``with`` block): a live NDI device, the emulator or a replay.
    tool : str
        The scope's tool name.
    video : VideoSource
        Started: the scope's camera (or a simulated or replayed one).
    pattern : Chessboard or CharucoBoard
    camera : CameraModel
        The scope camera's calibration.
    tolerance_mm : float
        Stop when the predicted RMS tip error is at most this (mm).
    max_views : int
        Stop after this many views (>= 3).
    on_status : callable(FrameStatus), optional
        Called on every frame (e.g. ``sys.stderr.write("\\r" + status_line(s))``); ``accepted`` says
        that a view was taken and ``view`` holds the instruction for the next.
    tracker_sigma, pixel_sigma_px, method, workspace, rule, frame_time_s, pose_time_s
        As :class:`GuidedHandEye`.

    Returns
    -------
    GuidedHandEyeRun
        The record and report of ``endolab calibrate hand-eye``; the views and the status history.

    Raises
    ------
    InputError
        A bad argument, or a video that ended before 3 views.
    DeviceError
        The tracker or the camera failed.
    """
    if on_status is not None and not callable(on_status):
        raise InputError(f"on_status must be a callable taking a FrameStatus, or None; got {on_status!r}")
    session = GuidedHandEye(
        tool,
        pattern,
        camera,
        tolerance_mm=tolerance_mm,
        max_views=max_views,
        tracker_sigma=tracker_sigma,
        pixel_sigma_px=pixel_sigma_px,
        method=method,
        workspace=workspace,
        rule=rule,
        frame_time_s=frame_time_s,
        pose_time_s=pose_time_s,
    )
    for status in session.run(tracker, video):
        if on_status is not None:
            on_status(status)
    return session.result()
