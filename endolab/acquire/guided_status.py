"""The records of a live guided hand-eye session, and the one-line text a terminal shows of them.

:class:`FrameStatus` is given for every video frame (its state and the latest :class:`ViewStatus`);
:class:`ViewStatus` after every accepted view; :class:`GuidedView` is a view's measurements; and
:class:`GuidedHandEyeRun` is the session's result. :func:`status_line` is what a command line writes
after ``\\r`` on every frame. See :mod:`endolab.acquire.guided_hand_eye`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..solvers.guidance import Guidance, Move
from .calibrate import CalibrationRun

__all__ = ["GuidedView", "ViewStatus", "FrameStatus", "GuidedHandEyeRun", "status_line"]


@dataclass(frozen=True, eq=False)
class GuidedView:
    """One accepted view.

    Attributes
    ----------
    t_s : float
        The frame's time (s, the session's time base).
    frame_index : int
        The video frame's index.
    T_tracker_scope : numpy.ndarray, shape (4, 4)
        The scope's tracked pose paired with the frame (mm).
    T_cam_grid : numpy.ndarray, shape (4, 4)
        The pattern's pose in the camera by PnP (mm).
    object_points, image_points : numpy.ndarray, shape (M, 3) mm and (M, 2) px
        The detected corners, in the labelling chosen (:func:`choose_half_turn`).
    pnp_rms_px : float
        PnP reprojection RMS (px).
    """

    t_s: float
    frame_index: int
    T_tracker_scope: np.ndarray
    T_cam_grid: np.ndarray
    object_points: np.ndarray
    image_points: np.ndarray
    pnp_rms_px: float


@dataclass(frozen=True, eq=False)
class ViewStatus:
    """Where the calibration stands after a view, and what to do next.

    Attributes
    ----------
    n_views : int
    predicted_tip_mm : float
        Predicted RMS tip error (mm) of the current estimate (the CRLB formula at the estimate and the
        measured poses); NaN before 3 views or while the views do not determine the calibration.
    tolerance_mm : float
    reached : bool
        ``predicted_tip_mm <= tolerance_mm``.
    stop : bool
        Reached, or ``max_views`` views taken.
    instruction : str
        What to do next, in words (or why to stop).
    move : Move or None
        The move the instruction describes (camera frame), None at the stop.
    predicted_after_mm : float
        The predicted tip error after that move (mm; NaN when not predicted).
    residual_rms_mm, residual_rms_deg : float
        RMS consistency residual of the estimate over the views (``inv(Y) A_i X C_i`` against the
        identity), mm and deg: the achieved-error proxy available without the truth. NaN before 3 views.
    reproj_rms_px : float
        RMS corner reprojection error of the ML estimate (px; NaN before 3 views).
    change_mm : float
        How far the estimate's camera centre moved with this view (mm; NaN until two estimates): the
        estimate's consistency.
    pnp_rms_px : float
        The view's PnP reprojection RMS (px).
    T_scope_cam, T_tracker_grid : numpy.ndarray, shape (4, 4), or None
        The current estimate (mm).
    guidance : Guidance or None
        The full guidance (every candidate move and its predicted error).
    """

    n_views: int
    predicted_tip_mm: float
    tolerance_mm: float
    reached: bool
    stop: bool
    instruction: str
    move: Move | None
    predicted_after_mm: float
    residual_rms_mm: float
    residual_rms_deg: float
    reproj_rms_px: float
    change_mm: float
    pnp_rms_px: float
    T_scope_cam: np.ndarray | None
    T_tracker_grid: np.ndarray | None
    guidance: Guidance | None = None


@dataclass(frozen=True, eq=False)
class FrameStatus:
    """One video frame's state, with the latest view status (what a live display shows).

    Attributes
    ----------
    frame_index : int
    t_s : float
        The frame's time (s).
    state : str
        One of :data:`endolab.acquire.view_gate.STATES`.
    detail : str
        The state in words for the user (``"hold still 0.2 / 0.5 s"``, ``"moving 6.1 mm/s"`` ...).
    speed_mm_s, speed_deg_s : float
        The scope's speed over the motion window (NaN when unknown).
    held_s, hold_s : float
        How long the view has been held, of the hold time needed (s).
    n_corners : int
        Corners detected in this frame (0 when detection did not run).
    accepted : bool
        This frame became a view; ``view`` is its status.
    n_views : int
    view : ViewStatus or None
        The status after the latest view (None before the first).
    T_tracker_scope : numpy.ndarray, shape (4, 4), or None
        The scope's tracked pose paired with the frame (mm; None when the scope was not seen).
    image : numpy.ndarray, shape (H, W) or (H, W, 3), or None
        The frame's image as the video source gave it (not copied: a caller that keeps many statuses
        should drop it, e.g. ``dataclasses.replace(status, image=None)``).
    image_points : numpy.ndarray, shape (N, 2), or None
        The pattern points detected in the frame (px), also when too few for a view; None when the
        detection did not run or found nothing.
    """

    frame_index: int
    t_s: float
    state: str
    detail: str
    speed_mm_s: float
    speed_deg_s: float
    held_s: float
    hold_s: float
    n_corners: int
    accepted: bool
    n_views: int
    view: ViewStatus | None
    T_tracker_scope: np.ndarray | None = None
    image: np.ndarray | None = None
    image_points: np.ndarray | None = None

    @property
    def stop(self) -> bool:
        """The session is over: the latest view reached the tolerance or the view cap."""
        return self.view is not None and self.view.stop


@dataclass(frozen=True, eq=False)
class GuidedHandEyeRun(CalibrationRun):
    """A :class:`~endolab.acquire.calibrate.CalibrationRun` of the views taken, with the session.

    ``record``, ``result``, ``report`` and ``bound`` are those of ``endolab calibrate hand-eye``
    (:func:`~endolab.acquire.calibrate_handeye.calibrate_hand_eye_poses` with the corners).

    Attributes
    ----------
    views : tuple of GuidedView
    history : tuple of ViewStatus
        The status after each view.
    reached : bool
        The predicted tip error reached the tolerance.
    """

    views: tuple = ()
    history: tuple = ()
    reached: bool = False


def status_line(record: FrameStatus, width: int | None = None) -> str:
    """One line for a live terminal (written after ``\\r``): views, predicted error, next move, frame state.

    Parameters
    ----------
    record : FrameStatus
    width : int, optional
        Cut the line to this many characters (a terminal's width), so that ``\\r`` overwrites it.

    Returns
    -------
    str
        E.g. ``"7 views | predicted 0.214 mm (tolerance 0.125) | residual 0.08 mm | hold still 0.2/0.5 s
        | next: tilt about ..."``; no newline.
    """
    v = record.view
    parts = [f"{record.n_views} view{'s' if record.n_views != 1 else ''}"]
    if v is not None and math.isfinite(v.predicted_tip_mm):
        parts.append(f"predicted {v.predicted_tip_mm:.3f} mm (tolerance {v.tolerance_mm:g})")
    if v is not None and math.isfinite(v.residual_rms_mm):
        parts.append(f"residual {v.residual_rms_mm:.2f} mm")
    if v is None or not v.stop:
        parts.append(record.detail)  # the frame's state first: a cut line keeps it
    if v is not None:
        parts.append(v.instruction if v.stop else f"next: {v.instruction}")
    line = " | ".join(parts)
    if width is not None and len(line) > width:
        line = line[: max(int(width) - 3, 0)] + "..."
    return line
