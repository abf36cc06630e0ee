"""The procedures of ``endolab calibrate``, from data on disk to a calibration record and a report.

Each procedure collects its observations (pattern detections in a folder of images; a tool's poses
from a recorded session or a pose file), checks that they are enough for the procedure, calls the
solver, and returns a :class:`CalibrationRun`: the :class:`~endolab.io.calibration_files.CalibrationRecord`
to write, the solver's result, and a :class:`CalibrationReport` (per-view residuals, coverage of the
pose space, the Cramér-Rao bound of the achieved design, outliers flagged) that
:mod:`endolab.plotting.calibration_report` draws and :mod:`endolab.io.calibration_report` writes.
Nothing here writes a file.

=========  ===========================================  ===================================================
procedure  observations                                 solver; bound
=========  ===========================================  ===================================================
camera     :func:`detect_folder` (chessboard, ChArUco)  :func:`.camera_calib.calibrate_camera`; OpenCV's
                                                        predicted SD of the intrinsics
pivot      :func:`load_tool_poses`                      :func:`.pivot.solve_pivot`;
                                                        :func:`.bounds_points.crlb_pivot`
=========  ===========================================  ===================================================

Hand-eye (AX = XB, AX = YB, AX = BYC) is :mod:`.calibrate_handeye`, from pose files and images
(:mod:`.calibrate_images`); invariant-point, stereo and single-image have their modules beside it.

Outliers: a view (or pose) is flagged when its residual exceeds :data:`OUTLIER_FACTOR` times the
median; flagged views are reported, not removed (RANSAC pivot calibration removes its own).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import DetectionError, InputError

__all__ = [
    "OUTLIER_FACTOR",
    "CalibrationReport",
    "CalibrationRun",
    "FolderDetections",
    "describe_pattern",
    "detect_folder",
    "calibrate_camera_folder",
    "calibrate_camera_detections",
    "load_tool_poses",
    "calibrate_pivot_poses",
    "cone_deg",
    "timed_rows",
    "flag_outliers",
]

#: A view whose residual exceeds this many times the median is flagged as an outlier.
OUTLIER_FACTOR = 3.0
_MIN_CAMERA_VIEWS = 3
_MIN_PIVOT_POSES = 4

Progress = Callable[[int, int, str], None]


@dataclass(frozen=True)
class CalibrationReport:
    """What a calibration report shows; drawn by :func:`endolab.plotting.calibration_report.draw_report`.

    Attributes
    ----------
    title : str
    summary : tuple of (str, str)
        Label and value lines: the estimate, its RMS, the bound, the outliers.
    view_labels : tuple of str
        Name of each view (image file) or pose (index).
    residuals : numpy.ndarray, shape (V,)
        Residual of each view or pose (``residual_label`` says which and in which unit).
    residual_label : str
    outliers : numpy.ndarray of bool, shape (V,)
    coverage_kind : {"image", "direction", "circle"}
        ``"image"``: ``coverage_points`` are the detected corners of each view (px) in an image of
        ``image_size``; ``"direction"``: one (2,) point per pose, the tool's direction about the mean
        (deg), the cone the pivoting swept; ``"circle"``: one (2,) point per sample of a rotation in
        the plane of its fitted circle (mm), drawn with ``coverage_circle``.
    coverage_points : tuple of numpy.ndarray
    coverage_label : str
    image_size : tuple of int, or None
    columns : tuple of str
        Header of the per-view table.
    rows : tuple of tuple
        The per-view table (the HTML page shows it; flagged rows end in ``"outlier"``).
    coverage_outliers : numpy.ndarray of bool, optional
        Flags of the coverage points when they are not the views of ``residuals`` (default:
        ``outliers``).
    coverage_circle : ((float, float), float), optional
        ``"circle"``: the fitted circle's centre and radius in the coverage plane (mm).
    view_kind : str
        What a view is, for the residual panel's axis when there are too many to name (``"pose"``).
    """

    title: str
    summary: tuple
    view_labels: tuple
    residuals: np.ndarray
    residual_label: str
    outliers: np.ndarray
    coverage_kind: str
    coverage_points: tuple
    coverage_label: str
    image_size: tuple | None = None
    columns: tuple = ()
    rows: tuple = ()
    coverage_outliers: np.ndarray | None = None
    coverage_circle: tuple | None = None
    view_kind: str = "pose"


@dataclass(frozen=True)
class CalibrationRun:
    """A procedure's output: the record to write, the solver's result, the report, the bound."""

    record: object
    result: object
    report: CalibrationReport
    bound: dict = field(default_factory=dict)


def flag_outliers(residuals: np.ndarray, factor: float = OUTLIER_FACTOR) -> np.ndarray:
    """Residuals above ``factor`` times their median (never any when the median is 0)."""
    r = np.asarray(residuals, float)
    med = float(np.median(r)) if r.size else 0.0
    return r > factor * med if med > 0 else np.zeros(r.shape, bool)


# ---- camera --------------------------------------------------------------------------------------


def describe_pattern(pattern) -> str:
    """A short description of a chessboard or ChArUco board, as the command line names it."""
    from ..patterns import CharucoBoard, Chessboard

    if isinstance(pattern, Chessboard):
        return (
            f"chessboard of {pattern.inner_cols}x{pattern.inner_rows} inner corners, "
            f"{pattern.square_mm:g} mm squares"
        )
    if isinstance(pattern, CharucoBoard):
        return (
            f"ChArUco board of {pattern.squares_x}x{pattern.squares_y} squares of {pattern.square_mm:g} mm, "
            f"{pattern.marker_mm:g} mm {pattern.dictionary} markers"
        )
    raise InputError(f"pattern must be a Chessboard or CharucoBoard; got {type(pattern).__name__}")


@dataclass(frozen=True)
class FolderDetections:
    """The pattern found in a folder of images.

    Attributes
    ----------
    files : list of pathlib.Path
        Every image read, in order.
    detections : dict of str to Detection
        By file name, the images the pattern was found in.
    rejected : dict of str to str
        By file name, why the pattern was not used (the detector's message).
    image_size : tuple of int, or None
        ``(width, height)`` shared by every image the pattern was found in (None if none).
    """

    files: list
    detections: dict
    rejected: dict
    image_size: tuple


def detect_folder(folder, pattern, *, progress: Progress | None = None) -> FolderDetections:
    """Detect ``pattern`` in every image of ``folder``.

    Raises
    ------
    InputError
        No images, or pattern images of different sizes (two cameras, or a resized copy).
    DataError
        An image that cannot be decoded.
    """
    from ..io.calibration_inputs import image_files, read_image

    describe_pattern(pattern)
    files = image_files(folder)
    detections, rejected, size = {}, {}, None
    for i, path in enumerate(files):
        if progress is not None:
            progress(i, len(files), path.name)
        img = read_image(path)
        try:
            det = pattern.detect(img)
        except DetectionError as exc:
            rejected[path.name] = str(exc)
            continue
        this = (int(img.shape[1]), int(img.shape[0]))
        if size is None:
            size, first = this, path.name
        elif this != size:
            raise InputError(
                f"{path.name} is {this[0]}x{this[1]} px but {first} is {size[0]}x{size[1]}: calibrate one "
                "camera's images, at one resolution, at a time"
            )
        detections[path.name] = det
    if progress is not None:
        progress(len(files), len(files), "")
    return FolderDetections(files, detections, rejected, size)


def _check_camera_views(found: FolderDetections, pattern, folder) -> None:
    n, k = len(found.files), len(found.detections)
    what = describe_pattern(pattern)
    if k == 0:
        raise DetectionError(
            f"the {what} was not found in any of the {n} images in {folder}; check --chessboard (inner "
            "corners: a board of 10x7 squares is 9x6) or --charuco (squares) and --dictionary"
        )
    if k < _MIN_CAMERA_VIEWS:
        raise InputError(
            f"the {what} was found in {k} of the {n} images in {folder}; a camera calibration needs at least "
            f"{_MIN_CAMERA_VIEWS} views: add images with the board tilted towards different sides"
        )


def calibrate_camera_folder(
    folder,
    pattern,
    *,
    n_dist: int = 5,
    fix_aspect_ratio: bool = False,
    fix_principal_point: bool = False,
    progress: Progress | None = None,
) -> CalibrationRun:
    """Zhang's calibration from the images of ``folder`` showing ``pattern``.

    Parameters
    ----------
    folder : str or pathlib.Path
    pattern : Chessboard or CharucoBoard
    n_dist : {0, 4, 5, 8}
        Distortion coefficients (OpenCV's order).
    fix_aspect_ratio, fix_principal_point : bool
        Passed to :func:`~endolab.solvers.camera_calib.calibrate_camera`.
    progress : callable(i, n, name), optional
        Called before each image and once at the end.

    Returns
    -------
    CalibrationRun
        ``bound`` holds the predicted standard deviations of the intrinsics (px).

    Raises
    ------
    InputError
        No images, fewer than 3 views with the pattern, images of different sizes.
    DegenerateInputError
        All the board planes parallel.
    DetectionError
        The pattern found in no image.
    """
    from ..io.calibration_inputs import files_sha256

    found = detect_folder(folder, pattern, progress=progress)
    _check_camera_views(found, pattern, folder)
    return calibrate_camera_detections(
        found,
        pattern,
        n_dist=n_dist,
        fix_aspect_ratio=fix_aspect_ratio,
        fix_principal_point=fix_principal_point,
        data_sha256=files_sha256(found.files),
    )


def calibrate_camera_detections(
    found: FolderDetections,
    pattern,
    *,
    n_dist: int = 5,
    fix_aspect_ratio: bool = False,
    fix_principal_point: bool = False,
    data_sha256: str | None = None,
) -> CalibrationRun:
    """Zhang's calibration from detections already made (a folder's, or a session's views).

    Parameters
    ----------
    found : FolderDetections
        At least 3 views with the pattern (``files`` may name views that are not files).
    pattern : Chessboard or CharucoBoard
    n_dist, fix_aspect_ratio, fix_principal_point
        As :func:`calibrate_camera_folder`.
    data_sha256 : str, optional
        Checksum of the data the detections came from.

    Returns
    -------
    CalibrationRun
    """
    from ..io.calibration_files import from_results
    from ..solvers.camera_calib import calibrate_camera

    names = list(found.detections)
    dets = [found.detections[n] for n in names]
    result = calibrate_camera(
        [d.object_points for d in dets],
        [d.image_points for d in dets],
        found.image_size,
        n_dist=n_dist,
        fix_aspect_ratio=fix_aspect_ratio,
        fix_principal_point=fix_principal_point,
        outlier_factor=OUTLIER_FACTOR,
    )
    bound = {
        "name": "Cramer-Rao SD at the estimate (pixel noise from the residuals; OpenCV "
        "stdDeviationsIntrinsics)",
        **{f"sd_{k}": v for k, v in result.std_intrinsics.items()},
    }
    extra = {
        "procedure": "camera",
        "pattern": describe_pattern(pattern),
        "views": names,
        "views_rejected": dict(found.rejected),
        "outlier_views": [n for n, o in zip(names, result.outlier_views, strict=True) if o],
    }
    record = from_results(result, data_sha256=data_sha256, bound=bound, extra=extra)
    report = _camera_report(result, names, dets, found, pattern)
    return CalibrationRun(record, result, report, bound)


def _camera_report(result, names, dets, found: FolderDetections, pattern) -> CalibrationReport:
    cam = result.camera
    K, sd = cam.K, result.std_intrinsics
    out = np.asarray(result.outlier_views, bool)
    summary = [
        ("pattern", describe_pattern(pattern)),
        ("views used", f"{len(names)} of {len(found.files)} images ({result.n_points} corners)"),
        ("image size", f"{found.image_size[0]} x {found.image_size[1]} px"),
        ("RMS reprojection error", f"{result.rms_px:.3f} px"),
        ("fx, fy", f"{K[0, 0]:.2f} +/- {sd['fx']:.2f}, {K[1, 1]:.2f} +/- {sd['fy']:.2f} px"),
        ("cx, cy", f"{K[0, 2]:.2f} +/- {sd['cx']:.2f}, {K[1, 2]:.2f} +/- {sd['cy']:.2f} px"),
        ("distortion", " ".join(f"{v:.4g}" for v in cam.dist) or "none"),
        ("Cramer-Rao SD (at the estimate)", ", ".join(f"{k} {v:.3g}" for k, v in sd.items())),
        ("board tilt spread", f"{result.normal_spread_deg:.1f} deg between the most different normals"),
        (
            f"outliers (> {OUTLIER_FACTOR:g} x median RMS)",
            ", ".join(n for n, o in zip(names, out, strict=True) if o) or "none",
        ),
    ]
    if found.rejected:
        summary.append(("pattern not found in", ", ".join(found.rejected)))
    rows = [
        (n, len(d.ids), f"{r:.3f}", "outlier" if o else "")
        for n, d, r, o in zip(names, dets, result.per_view_rms_px, out, strict=True)
    ]
    rows += [(n, 0, "", "not used: pattern not found") for n in found.rejected]
    return CalibrationReport(
        title=f"Camera calibration: {len(names)} views, RMS {result.rms_px:.3f} px",
        summary=tuple(summary),
        view_labels=tuple(names),
        residuals=np.asarray(result.per_view_rms_px, float),
        residual_label="RMS reprojection error (px)",
        outliers=out,
        coverage_kind="image",
        coverage_points=tuple(np.asarray(d.image_points) for d in dets),
        coverage_label="detected corners in the image",
        image_size=tuple(found.image_size),
        columns=("view", "corners", "RMS (px)", "flag"),
        rows=tuple(rows),
    )


# ---- pivot ---------------------------------------------------------------------------------------


def load_tool_poses(
    *, session=None, poses=None, tool: str | None = None, dev: str = "ndi0", tool_option: str = "--tool"
):
    """One tool's poses from a recorded session (``session``) or a pose file or folder (``poses``).

    ``tool_option`` is the command-line option that names ``tool``, for the messages.

    A PLUS sequence file (``.seq.mha``, ``.seq.nrrd`` ...) takes any ``<X>To<Y>Transform`` as
    ``tool``: its full name (``ProbeToReference``) or its unique ``X`` (``Probe``); the poses are then
    ``T_<y>_<x>`` and ``ToolPoses.frame`` is ``Y`` (:func:`~endolab.io.calibration_inputs.read_tool_poses`).

    Returns
    -------
    endolab.io.calibration_inputs.ToolPoses
        NaN where the tool was not tracked.

    Raises
    ------
    InputError
        Neither or both sources, no such tool, several tools and no ``tool``.
    DataError
        A damaged session or file, or one with no tool recorded.
    """
    from ..io.calibration_inputs import ToolPoses, read_tool_poses

    if (session is None) == (poses is None):
        raise InputError(
            "give one source of poses: a recorded session (--session DIR) or a pose file (--poses)"
        )
    if poses is not None:
        return read_tool_poses(poses, tool, tool_option=tool_option)
    from .session_views import open_session, pick_session_tool

    s = open_session(session)
    tool = pick_session_tool(s, tool, dev, tool_option=tool_option)
    t, T, _, _ = s.track(tool, dev)
    tools = tuple(dict.fromkeys(t for f in s.tracker_frames(dev) for t in f.tools))
    return ToolPoses(T, t - (t[0] if len(t) else 0.0), tool, tools, "session")


def _valid_poses(poses) -> tuple[np.ndarray, np.ndarray]:
    T = np.asarray(poses.T_tracker_tool, float)
    ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1) if len(T) else np.zeros(0, bool)
    if ok.sum() < _MIN_PIVOT_POSES:
        raise InputError(
            f"tool {poses.tool!r} has {int(ok.sum())} tracked poses of {len(T)}; pivot calibration needs at "
            f"least {_MIN_PIVOT_POSES} (in practice a few hundred): record the tool while pivoting it about "
            "its tip"
        )
    return T[ok], np.flatnonzero(ok)


def calibrate_pivot_poses(
    poses,
    method: str = "algebraic",
    *,
    rng: np.random.Generator | None = None,
    sigma_trans_mm: float = 0.25,
    sigma_rot_rad: float = 0.005,
) -> CalibrationRun:
    """Pivot calibration of one tool's poses (:func:`load_tool_poses`), with its Cramér-Rao bound.

    Parameters
    ----------
    poses : endolab.io.calibration_inputs.ToolPoses
        Untracked (NaN) poses are dropped.
    method : {"algebraic", "sphere", "ransac", "weighted"}
        See :mod:`endolab.solvers.pivot`; ``"ransac"`` needs ``rng``.
    sigma_trans_mm, sigma_rot_rad : float
        The tracker noise model of the bound (and of ``"weighted"``): 0.25 mm (NDI Polaris RMS) and
        0.005 rad by default.

    Returns
    -------
    CalibrationRun
        ``bound``: the Cramér-Rao RMS errors of the tip and the pivot (mm) for these poses.

    Raises
    ------
    InputError
        Fewer than 4 tracked poses.
    DegenerateInputError
        The tool only translated or turned about one axis.
    """
    from ..io.calibration_files import from_results
    from ..solvers.bounds_points import crlb_pivot
    from ..solvers.pivot import solve_pivot

    T, idx = _valid_poses(poses)
    result = solve_pivot(T, method, rng=rng, sigma_trans_mm=sigma_trans_mm, sigma_rot_rad=sigma_rot_rad)
    crb = crlb_pivot(
        T[result.inliers], result.p_tool_tip, sigma_trans_mm=sigma_trans_mm, sigma_rot_rad=sigma_rot_rad
    )
    bound = {
        "name": "Cramer-Rao bound of the recorded poses",
        "sigma_trans_mm": float(sigma_trans_mm),
        "sigma_rot_rad": float(sigma_rot_rad),
        "rmse_p_tool_tip_mm": crb.rmse["p_tool_tip_mm"],
        "rmse_p_tracker_pivot_mm": crb.rmse["p_tracker_pivot_mm"],
    }
    res = np.linalg.norm(result.residuals_mm, axis=1)
    out = flag_outliers(res) | ~result.inliers
    extra = {
        "procedure": "pivot",
        "tool": poses.tool,
        "source": poses.source,
        "n_poses_read": int(len(poses.T_tracker_tool)),
        "n_poses_untracked": int(len(poses.T_tracker_tool) - len(T)),
        "n_outliers": int(out.sum()),
    }
    record = from_results(result, bound=bound, extra=extra)
    report = _pivot_report(result, poses, T, idx, res, out, bound)
    return CalibrationRun(record, result, report, bound)


def timed_rows(labels, t_s, residuals, outliers) -> tuple:
    """The report table's rows of a pose procedure: label, time (s), residual (mm), outlier flag."""
    return tuple(
        (lab, f"{t:.3f}", f"{r:.3f}", "outlier" if o else "")
        for lab, t, r, o in zip(labels, t_s, residuals, outliers, strict=True)
    )


def cone_deg(d: np.ndarray) -> np.ndarray:
    """Directions ``d`` (N, 3) as two angles (deg) about their mean direction: the cone they sweep."""
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    mean = d.mean(axis=0)
    mean /= np.linalg.norm(mean)
    e1 = np.cross(mean, [1.0, 0.0, 0.0] if abs(mean[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(mean, e1)
    return np.degrees(np.arctan2(np.stack([d @ e1, d @ e2], axis=1), (d @ mean)[:, None]))


def _pivot_report(result, poses, T, idx, res, out, bound) -> CalibrationReport:
    cone = cone_deg(T[:, :3, 3] - result.p_tracker_pivot)
    p, q = result.p_tool_tip, result.p_tracker_pivot
    spread = result.rotation_spread_deg
    t_s = np.asarray(poses.t_s, float)[idx]
    summary = (
        ("tool", f"{poses.tool} ({poses.source}; {len(T)} tracked poses of {len(poses.T_tracker_tool)})"),
        ("method", result.method),
        (
            "tip in the tool frame",
            f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) mm, |p| = {np.linalg.norm(p):.2f} mm",
        ),
        (f"pivot in the {poses.frame} frame", f"({q[0]:.2f}, {q[1]:.2f}, {q[2]:.2f}) mm"),
        ("RMS tip residual", f"{result.rms_mm:.3f} mm ({result.rms_per_axis_mm:.3f} mm per axis)"),
        (
            "Cramer-Rao bound (these poses)",
            f"tip {bound['rmse_p_tool_tip_mm']:.3f} mm, pivot {bound['rmse_p_tracker_pivot_mm']:.3f} mm RMS "
            f"for tracker noise {bound['sigma_trans_mm']:g} mm, {bound['sigma_rot_rad']:g} rad",
        ),
        ("rotation spread", ", ".join(f"{s:.1f}" for s in spread) + " deg (smallest first)"),
        (f"outliers (> {OUTLIER_FACTOR:g} x median residual)", f"{int(out.sum())} of {len(T)} poses"),
    )
    labels = tuple(str(int(i)) for i in idx)
    rows = timed_rows(labels, t_s, res, out)
    return CalibrationReport(
        title=f"Pivot calibration of {poses.tool}: {len(T)} poses, RMS {result.rms_mm:.3f} mm",
        summary=summary,
        view_labels=labels,
        residuals=res,
        residual_label="tip residual (mm)",
        outliers=out,
        coverage_kind="direction",
        coverage_points=tuple(cone),
        coverage_label="tool direction about the mean (deg)",
        columns=("pose", "time (s)", "residual (mm)", "flag"),
        rows=rows,
    )
