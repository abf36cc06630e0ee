"""The procedures of ``endolab calibrate`` from a recorded session (``--session DIR``).

Each picks its views with :func:`endolab.acquire.session_views.select_views` and hands them to the
same computation as the folder form, so a session and a folder of the same views give the same file:

================  ===============================  ===================================================
procedure         views                            computation
================  ===============================  ===================================================
camera            pattern detected, distinct by    :func:`.calibrate.calibrate_camera_detections`
                  image
hand-eye          scope still, distinct by pose,   :func:`.calibrate_images.pose_detections` (PnP
                  pattern detected (absolute ids)  with ``camera``), then
                  (a tracked board: both tools     :func:`.calibrate_images.calibrate_hand_eye_posed`
                  tracked; the moving body still   in the set-up (AX = XB, AX = YB, AX = BYC)
                  and distinct)
stereo            pattern in both images of a      :func:`.calibrate_stereo.calibrate_stereo_views`
                  pair, distinct by image
single-image      the frame with most corners      :func:`.calibrate_sic.calibrate_single_image_detection`
invariant-point   scope still, distinct by pose,   the dot (:func:`endolab.patterns.detect_dot`) in
                  the dot in both images           both images, its centre corrected with the stereo
                                                   normal and triangulated into the left camera
                                                   (paper 002, Sec. 2.2-2.3), then
                                                   :func:`.calibrate_points.calibrate_invariant_point`
================  ===============================  ===================================================

The record's provenance and the report gain the session's part (:meth:`SessionViews.provenance`,
:meth:`SessionViews.summary`: the views kept, the frames refused by reason, the stream timing and the
pose-to-frame offsets); ``data_sha256`` is the session's checksum. Nothing here writes a file.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import PurePosixPath

import numpy as np

from ..errors import DegenerateInputError, DetectionError, InputError
from .calibrate import CalibrationRun, FolderDetections
from .session_views import SessionViews, open_session, select_views, session_cameras
from .view_rules import PatternDetector, ViewCriteria

__all__ = [
    "StereoPatternDetector",
    "StereoDotDetector",
    "ViewSelection",
    "calibrate_camera_session",
    "check_session_setup",
    "calibrate_hand_eye_session",
    "calibrate_stereo_session",
    "calibrate_single_image_session",
    "calibrate_invariant_point_session",
]


@dataclass(frozen=True)
class StereoObservation:
    """The pattern's points seen in both images of a pair: ids, grid (mm), left and right pixels."""

    ids: np.ndarray
    object_points: np.ndarray
    image_points: np.ndarray
    image_points_right: np.ndarray


@dataclass(frozen=True)
class StereoPatternDetector(PatternDetector):
    """Detect the pattern in both images of a pair (:func:`.calibrate_stereo.detect_pair`)."""

    def __call__(self, images) -> StereoObservation:
        from .calibrate_stereo import detect_pair

        return StereoObservation(*detect_pair(self.pattern, images[0], images[1]))


@dataclass(frozen=True)
class DotObservationPair:
    """The dot in a stereo pair: its corrected pixels and its position in the left camera (mm)."""

    uv_left_px: np.ndarray
    uv_right_px: np.ndarray
    p_cam_mm: np.ndarray


@dataclass(frozen=True)
class StereoDotDetector:
    """Paper 002's dot in both images of a pair, triangulated into the left camera.

    Parameters
    ----------
    camera_left, camera_right : endolab.camera.CameraModel
    T_right_left : numpy.ndarray, shape (4, 4)
        Left-camera mm to right-camera mm (a stereo calibration's).
    smoothing_sigma_px : float
        Gaussian smoothing before detection (paper 002: "smoothed"), px.
    """

    camera_left: object
    camera_right: object
    T_right_left: np.ndarray
    smoothing_sigma_px: float = 1.0

    what = "dot"
    hint = "check that the dot is in both images, alone (one dark blob) and in focus, and --stereo"

    def __call__(self, images) -> DotObservationPair:
        from ..patterns import detect_dot, dot_centre_from_normal, stereo_normal
        from ..solvers.camera_calib import triangulate

        s = self.smoothing_sigma_px
        ol = detect_dot(images[0], self.camera_left, smoothing_sigma_px=s)
        orr = detect_dot(images[1], self.camera_right, smoothing_sigma_px=s)
        R = np.asarray(self.T_right_left, float)[:3, :3]
        n = stereo_normal(ol.conic, orr.conic, R)  # paper 002 Sec. 2.2: the circle's plane from both views
        uvl = dot_centre_from_normal(ol.conic, n, self.camera_left)
        uvr = dot_centre_from_normal(orr.conic, R @ n, self.camera_right)
        try:
            p = triangulate(uvl[None], uvr[None], self.camera_left, self.camera_right, self.T_right_left)
        except DegenerateInputError as exc:  # parallel rays, behind a camera: not this pair's dot
            raise DetectionError(f"the dot does not triangulate: {exc}") from None
        return DotObservationPair(uvl, uvr, p[0])


def _with_session(run: CalibrationRun, views: SessionViews) -> CalibrationRun:
    """``run`` with the session's provenance in its record and its lines in its report."""
    from ..io.provenance import jsonable
    from ..io.session import session_checksum

    prov = {**run.record.provenance, **views.provenance(), "data_sha256": session_checksum(views.session)}
    record = replace(run.record, provenance=jsonable(prov, "provenance"))
    report = replace(run.report, summary=(*run.report.summary, *views.summary()))
    return CalibrationRun(record, run.result, report, run.bound)


def _found(views: SessionViews) -> FolderDetections:
    """The views as a folder's detections (named by frame, not file)."""
    files = [PurePosixPath(label) for label in views.labels]
    return FolderDetections(
        files, dict(zip(views.labels, views.observations, strict=True)), {}, views.image_size
    )


@dataclass(frozen=True)
class ViewSelection:
    """Which frames of a session to read, and the rules that pick the views among them.

    Attributes
    ----------
    cam : str, optional
        The camera (``--cam``); ``"LEFT,RIGHT"`` for a stereo procedure (default ``left,right``), or
        the one combined camera with ``split``. Default: the session's only camera.
    split : {"side-by-side", "top-bottom"}, optional
        One camera's frames hold both images of a stereo pair.
    tool, dev : str
        Tracked procedures: the tool (``--tool``; the only one tracked by default) and its tracker.
    board_tool : str, optional
        Hand-eye with a tracked board: the board marker's tool (``--board-tool``).
    criteria : ViewCriteria, optional
    progress : callable(i, n, label), optional
    """

    cam: str | None = None
    split: str | None = None
    tool: str | None = None
    dev: str = "ndi0"
    criteria: ViewCriteria | None = None
    progress: object = None
    board_tool: str | None = None


def _pick(
    session, detector, sel: ViewSelection | None, *, stereo=False, tracked=False, **rules
) -> SessionViews:
    """:func:`select_views` of ``session`` by ``sel``; ``stereo``: two cameras, or one with ``sel.split``."""
    sel = sel or ViewSelection()
    s = open_session(session)
    cams = session_cameras(s, sel.cam, stereo=stereo, split=sel.split)
    opts = {"tool": sel.tool, "dev": sel.dev, "criteria": sel.criteria, "progress": sel.progress}
    if sel.board_tool is not None:
        opts["board_tool"] = sel.board_tool
    return select_views(s, detector, cams=cams, split=sel.split, tracked=tracked, **opts, **rules)


def calibrate_camera_session(
    session,
    pattern,
    select: ViewSelection | None = None,
    *,
    n_dist: int = 5,
    fix_aspect_ratio: bool = False,
    fix_principal_point: bool = False,
) -> CalibrationRun:
    """Zhang's calibration from the views of one camera of a session.

    Parameters
    ----------
    session : Session or str or pathlib.Path
    pattern : Chessboard or CharucoBoard
    select : ViewSelection, optional
        The camera (the session's only one by default) and the rules.
    n_dist, fix_aspect_ratio, fix_principal_point
        As :func:`endolab.acquire.calibrate.calibrate_camera_folder`.

    Returns
    -------
    CalibrationRun

    Raises
    ------
    InputError
        Not a session, no such camera, fewer than 3 distinct views with the pattern.
    DetectionError
        The pattern in no frame scanned.
    """
    from .calibrate import calibrate_camera_detections

    views = _pick(session, PatternDetector(pattern), select, min_views=3, needed_for="a camera calibration")
    opts = {"fix_aspect_ratio": fix_aspect_ratio, "fix_principal_point": fix_principal_point}
    run = calibrate_camera_detections(_found(views), pattern, n_dist=n_dist, **opts)
    return _with_session(run, views)


def check_session_setup(setup: str, method: str | None, board_tool: str | None) -> str:
    """:func:`~endolab.acquire.calibrate_handeye.check_setup` for a session or a live recording, whose
    tracked board is its tool ``board_tool`` (``--board-tool``; None: no board): returns the method,
    or raises :class:`~endolab.errors.InputError` naming ``--setup``, ``--board-tool`` or ``--method``.
    """
    from .calibrate_handeye import check_setup

    where = "--board-tool NAME (its tool in the session; NAME=ROM with --url)"
    return check_setup(setup, method, board_tool is not None, board_option=where)


def calibrate_hand_eye_session(
    session,
    pattern,
    camera,
    method: str | None = None,
    select: ViewSelection | None = None,
    *,
    setup: str = "moving-scope",
    tracker_sigma: tuple[float, float] = (0.25, 0.005),
    camera_sigma: tuple[float, float] = (0.5, 0.005),
    still_tol: tuple[float, float] | None = None,
) -> CalibrationRun:
    """Hand-eye calibration from a session's tracked poses and video, in one of paper 001's set-ups.

    ``moving-scope`` (AX = XB): the scope's tool moved, the pattern still and untracked; the views are
    the scope still and distinct. ``tracked-board`` (AX = YB) and ``moving-board`` (AX = BYC): the
    board marker is tracked too (``select.board_tool``); a view needs both tools' poses at its time,
    and the body that moves -- the scope (tracked-board), the board relative to the scope
    (moving-board) -- still and distinct (:func:`endolab.acquire.view_rules.frame_poses`). Both poses,
    interpolated at the frame's time, are paired with the pattern's PnP pose; the still body's check
    of :func:`~endolab.acquire.calibrate_handeye.calibrate_hand_eye_poses` then applies.

    Parameters
    ----------
    session : Session or str or pathlib.Path
    pattern : Chessboard or CharucoBoard
        Posed by PnP in each view; its ids must be absolute (a ChArUco board, or a whole chessboard).
    camera : endolab.camera.CameraModel
        The scope camera's calibration (``--camera``).
    method : str, optional
        A closed form of the set-up (None: its default).
    select : ViewSelection, optional
        The camera, the scope's tool (and the board's, ``board_tool``), the tracker, the rules.
    setup : {"moving-scope", "tracked-board", "moving-board"}
    tracker_sigma, camera_sigma, still_tol
        As :func:`endolab.acquire.calibrate_handeye.calibrate_hand_eye_poses`.

    Returns
    -------
    CalibrationRun
        ``T_scope_cam`` and the set-up's ``T_tracker_grid`` / ``T_gridmarker_grid``.

    Raises
    ------
    InputError
        Not a session, no such camera or tool, the set-up and ``board_tool`` do not agree, fewer than 3
        still, distinct views with the pattern (and both tools), the still body moved.
    DetectionError
        The pattern in no frame scanned, or posed in none.
    DegenerateInputError
        Rotations about one axis only.
    """
    from .calibrate_images import calibrate_hand_eye_posed, pose_detections

    sel = select or ViewSelection()
    method = check_session_setup(setup, method, sel.board_tool)
    detector = PatternDetector(pattern, absolute=True)
    rules = {"min_views": 3, "needed_for": "a hand-eye calibration", "board_moves": setup == "moving-board"}
    views = _pick(session, detector, sel, tracked=True, **rules)
    where = f"views of session {views.session}"
    poses = pose_detections(_found(views), camera, where=where)
    board = None if views.board_tool is None else _tool_poses(views, views.T_tracker_board, views.board_tool)
    opts = {"tracker_sigma": tracker_sigma, "camera_sigma": camera_sigma, "still_tol": still_tol}
    run = calibrate_hand_eye_posed(
        _scope(views), poses, pattern, method, where, board=board, setup=setup, **opts
    )
    return _with_session(run, views)


def _scope(views: SessionViews):
    """The tracked tool's poses at the views, as a pose file's."""
    return _tool_poses(views, views.T_tracker_tool, views.tool)


def _tool_poses(views: SessionViews, T, name: str):
    """A tool's poses ``T`` (V, 4, 4) at the views, as a pose file's."""
    from ..io.calibration_inputs import ToolPoses

    t = views.t_s - views.t_s[0]
    return ToolPoses(T, t, name, (name,), "session")


def calibrate_stereo_session(
    session, pattern, select: ViewSelection | None = None, *, n_dist: int = 5
) -> CalibrationRun:
    """Stereo calibration from a session's two cameras (``left``, ``right``) or one split camera.

    Parameters
    ----------
    session : Session or str or pathlib.Path
    pattern : Chessboard or CharucoBoard
    select : ViewSelection, optional
        ``cam`` ``"LEFT,RIGHT"`` (default ``"left,right"``), or one combined camera with ``split``.
    n_dist : {0, 4, 5, 8}

    Returns
    -------
    CalibrationRun
        As :func:`endolab.acquire.calibrate_stereo.calibrate_stereo_images`.
    """
    from .calibrate_stereo import calibrate_stereo_views

    detector = StereoPatternDetector(pattern)
    views = _pick(session, detector, select, stereo=True, min_views=3, needed_for="a stereo calibration")
    pairs = [
        (label, o.object_points, o.image_points, o.image_points_right)
        for label, o in zip(views.labels, views.observations, strict=True)
    ]
    split = views.split
    run = calibrate_stereo_views(
        pairs, pattern, views.image_size, n_pairs=len(pairs), split=split, n_dist=n_dist
    )
    return _with_session(run, views)


def calibrate_single_image_session(
    session, pattern, select: ViewSelection | None = None, *, models=("div1", "div2", "kb", "poly2")
) -> CalibrationRun:
    """Single-image calibration (paper 000's) from the session's frame showing the most corners.

    Every frame scanned (one per ``scan_interval_s``) that shows the pattern is a candidate; the one with
    the most corners is calibrated (ties: the earliest).

    Returns
    -------
    CalibrationRun
        As :func:`endolab.acquire.calibrate_sic.calibrate_single_image_file`.
    """
    from .calibrate_sic import calibrate_single_image_detection

    sel = select or ViewSelection()
    every = replace(sel.criteria or ViewCriteria(), min_change_px=0.0, max_views=1 << 30)
    views = _pick(
        session,
        PatternDetector(pattern),
        replace(sel, criteria=every),
        needed_for="a single-image calibration",
    )
    best = int(np.argmax([d.n_corners for d in views.observations]))
    one = replace(
        views,
        labels=views.labels[best : best + 1],
        t_s=views.t_s[best : best + 1],
        observations=views.observations[best : best + 1],
        rejected={**views.rejected, "fewer corners than the best": len(views.labels) - 1},
    )
    det = views.observations[best]
    run = calibrate_single_image_detection(det, views.image_size, views.labels[best], pattern, models)
    return _with_session(run, one)


def calibrate_invariant_point_session(
    session,
    stereo,
    select: ViewSelection | None = None,
    *,
    loss: str = "linear",
    sigma_point_mm: float | None = None,
    tracker_sigma: tuple[float, float] = (0.0, 0.0),
) -> CalibrationRun:
    """Paper 002's invariant-point hand-eye from a session: the dot triangulated in each still view.

    Parameters
    ----------
    session : Session or str or pathlib.Path
    stereo : endolab.io.calibration_files.CalibrationRecord
        A stereo calibration (``calibrate stereo``'s file): both cameras and ``T_right_left``.
    select : ViewSelection, optional
        The cameras (as :func:`calibrate_stereo_session`), the scope's tool and its tracker, the rules.
    loss, sigma_point_mm, tracker_sigma
        As :func:`endolab.acquire.calibrate_points.calibrate_invariant_point`.

    Returns
    -------
    CalibrationRun
        ``T_scope_cam`` and ``T_tracker_point``.

    Raises
    ------
    InputError
        Not a session or not a stereo calibration, fewer than 5 still, distinct views with the dot.
    DetectionError
        The dot in no pair scanned.
    """
    from .calibrate_points import calibrate_invariant_point

    if "T_right_left" not in stereo.transforms:
        raise InputError(
            "--stereo must be a stereo calibration (from 'calibrate stereo'): it has no T_right_left"
        )
    detector = StereoDotDetector(stereo.camera(), stereo.camera_right(), stereo.transforms["T_right_left"])
    rules = {"min_views": 5, "needed_for": "an invariant-point calibration"}
    views = _pick(session, detector, select, stereo=True, tracked=True, **rules)
    points = np.array([o.p_cam_mm for o in views.observations], float)
    opts = {"loss": loss, "sigma_point_mm": sigma_point_mm, "tracker_sigma": tracker_sigma}
    run = calibrate_invariant_point(_scope(views), points, **opts)
    return _with_session(run, views)
