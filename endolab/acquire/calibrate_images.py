"""``endolab calibrate`` procedures that pose a pattern in images: hand-eye from a folder of images.

The pattern (chessboard or ChArUco) is detected in every image of a folder
(:func:`endolab.acquire.calibrate.detect_folder`) and posed in the camera by PnP with a known camera
calibration (:func:`endolab.solvers.pnp.solve_pnp`: OpenCV's IPPE, refined through the camera model).
The views are paired by order with the scope's (and a tracked board's) poses and handed to
:func:`endolab.acquire.calibrate_handeye.calibrate_hand_eye_poses`, in any of its set-ups. Nothing here
writes a file.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConvergenceError, DegenerateInputError, DetectionError, InputError
from .calibrate import CalibrationRun, Progress, describe_pattern, detect_folder

__all__ = [
    "PatternPoses",
    "pose_folder",
    "pose_detections",
    "calibrate_hand_eye_images",
    "calibrate_hand_eye_posed",
    "add_pnp_to_report",
]


@dataclass(frozen=True)
class PatternPoses:
    """The pattern's pose in the camera for each image of a folder.

    Attributes
    ----------
    files : list of pathlib.Path
        Every image read, in natural name order (the order views are paired in).
    T_cam_grid : numpy.ndarray, shape (N, 4, 4)
        Pattern (mm) to camera (mm) per image; NaN where the image gave no pose.
    rms_px : numpy.ndarray, shape (N,)
        PnP reprojection RMS per image (px); NaN where no pose.
    n_points : numpy.ndarray of int, shape (N,)
        Pattern points used per image (0 where no pose).
    rejected : dict of str to str
        By file name, why the image gave no pose.
    image_size : tuple of int, or None
        ``(width, height)`` px of the images the pattern was found in.
    """

    files: list
    T_cam_grid: np.ndarray
    rms_px: np.ndarray
    n_points: np.ndarray
    rejected: dict
    image_size: tuple | None


def pose_folder(folder, pattern, camera, *, progress: Progress | None = None) -> PatternPoses:
    """Detect ``pattern`` in each image of ``folder`` and find its pose ``T_cam_grid`` by PnP.

    Parameters
    ----------
    folder : str or pathlib.Path
    pattern : Chessboard or CharucoBoard
    camera : endolab.camera.CameraModel
        The camera's calibration (intrinsics and distortion, px), of the images' size.
    progress : callable(i, n, name), optional

    Returns
    -------
    PatternPoses
        A view is rejected (NaN pose) when the pattern is not found, when its placement on the board
        is ambiguous (a symmetric or partial chessboard: ``Detection.absolute_ids`` False), or when
        PnP finds no usable pose (edge-on).

    Raises
    ------
    InputError
        No images, images of different sizes, images of another size than ``camera``'s.
    DataError
        An image that cannot be decoded.
    """
    found = detect_folder(folder, pattern, progress=progress)
    return pose_detections(found, camera, where=f"the images in {folder}")


def pose_detections(found, camera, *, where: str) -> PatternPoses:
    """The pattern's pose ``T_cam_grid`` by PnP in each view of ``found`` that detected it.

    Parameters
    ----------
    found : endolab.acquire.calibrate.FolderDetections
        Views in order (``files``; a session's views are named, not files), their detections by name.
    camera : endolab.camera.CameraModel
    where : str
        The views, as the error names them (``"the images in views/"``).

    Returns
    -------
    PatternPoses
        As :func:`pose_folder`.

    Raises
    ------
    InputError
        The views are of another size than ``camera``'s.
    """
    from ..solvers.pnp import solve_pnp

    size = found.image_size
    if size is not None and camera.image_size is not None and tuple(camera.image_size) != tuple(size):
        raise InputError(
            f"{where} are {size[0]}x{size[1]} px but the camera calibration is for "
            f"{camera.image_size[0]}x{camera.image_size[1]} px; pass this camera's calibration (--camera)"
        )
    n = len(found.files)
    T = np.full((n, 4, 4), np.nan)
    rms, npts = np.full(n, np.nan), np.zeros(n, int)
    rejected = dict(found.rejected)
    for i, path in enumerate(found.files):
        det = found.detections.get(path.name)
        if det is None:
            continue
        if not det.absolute_ids:
            rejected[path.name] = "the pattern's placement is ambiguous (symmetric or partial board)"
            continue
        try:
            r = solve_pnp(det.object_points, det.image_points, camera)
        except (DegenerateInputError, ConvergenceError) as exc:
            rejected[path.name] = str(exc)
            continue
        T[i], rms[i], npts[i] = r.T_cam_grid, r.rms_px, r.n_points
    return PatternPoses(found.files, T, rms, npts, rejected, size)


def calibrate_hand_eye_images(
    scope,
    folder,
    pattern,
    camera,
    method: str | None = None,
    *,
    board=None,
    setup: str = "moving-scope",
    progress: Progress | None = None,
    **noise,
) -> CalibrationRun:
    """Hand-eye calibration from the scope's (and board's) poses and a folder of its images of a pattern.

    Parameters
    ----------
    scope : endolab.io.calibration_inputs.ToolPoses
        ``T_tracker_scope`` per image (mm), in the images' natural name order.
    folder : str or pathlib.Path
        The scope camera's images of a chessboard or ChArUco board, one per scope pose.
    pattern : Chessboard or CharucoBoard
    camera : endolab.camera.CameraModel
        The scope camera's calibration, for PnP.
    method, board, setup
        As :func:`endolab.acquire.calibrate_handeye.calibrate_hand_eye_poses` (``board``:
        ``T_tracker_gridmarker`` per image).
    progress : callable(i, n, name), optional
    **noise
        ``tracker_sigma``, ``camera_sigma``, ``still_tol``, passed to
        :func:`~endolab.acquire.calibrate_handeye.calibrate_hand_eye_poses`.

    Returns
    -------
    CalibrationRun
        The set-up's transforms (``T_scope_cam`` and ``T_tracker_grid`` or ``T_gridmarker_grid``); the
        report adds each view's PnP RMS (px) and the images that gave no pose. Views without a pose or
        a tracked marker are left out.

    Raises
    ------
    InputError
        A different number of images and scope poses; fewer than 3 views with every pose; the errors
        of :func:`~endolab.acquire.calibrate_handeye.calibrate_hand_eye_poses`.
    DetectionError
        The pattern posed in no image.
    DegenerateInputError
        Rotations about one axis only, or pure translations.
    """
    from ..io.calibration_inputs import files_sha256
    from .calibrate_handeye import check_setup

    method = check_setup(setup, method, board is not None)  # before the images are read
    poses = pose_folder(folder, pattern, camera, progress=progress)
    n = len(poses.files)
    for what, tool in (("scope", scope), ("board", board)):
        m = n if tool is None else len(tool.T_tracker_tool)
        if n != m:
            raise InputError(
                f"{n} images in {folder} but {m} {what} poses; the views are paired by order (images by "
                f"name), so give one {what} pose per image"
            )
    where, sha = f"images in {folder}", files_sha256(poses.files)
    return calibrate_hand_eye_posed(
        scope, poses, pattern, method, where, sha, board=board, setup=setup, **noise
    )


def calibrate_hand_eye_posed(
    scope,
    poses: PatternPoses,
    pattern,
    method: str | None = None,
    where: str = "views",
    data_sha256: str | None = None,
    *,
    board=None,
    setup: str = "moving-scope",
    **noise,
) -> CalibrationRun:
    """Hand-eye calibration from the scope's (and board's) poses and the pattern's PnP poses, view by view.

    Parameters
    ----------
    scope : endolab.io.calibration_inputs.ToolPoses
        ``T_tracker_scope`` per view (mm), as many as ``poses.files``.
    poses : PatternPoses
        From :func:`pose_folder` or :func:`pose_detections`.
    pattern, method, board, setup, **noise
        As :func:`calibrate_hand_eye_images`.
    where : str
        The views, as the errors name them (``"images in views/"``).
    data_sha256 : str, optional

    Returns
    -------
    CalibrationRun

    Raises
    ------
    DetectionError
        The pattern posed in no view.
    """
    from ..io.calibration_inputs import ToolPoses
    from .calibrate_handeye import calibrate_hand_eye_poses

    n = len(poses.files)
    ok = np.isfinite(poses.rms_px)
    if not ok.any():
        raise DetectionError(
            f"the {describe_pattern(pattern)} gave a pose in none of the {n} {where}; check the "
            "pattern options (--chessboard counts inner corners) and that the board is fully in view"
        )
    names = [p.name for p in poses.files]
    camera_poses = ToolPoses(poses.T_cam_grid, np.arange(n, dtype=float), "camera", ("camera",), "images")
    extra = {
        "camera_source": "images",
        "pattern": describe_pattern(pattern),
        "images": names,
        "pnp_rms_px": [None if not o else float(r) for r, o in zip(poses.rms_px, ok, strict=True)],
        "views_rejected": dict(poses.rejected),
    }
    run = calibrate_hand_eye_poses(
        scope,
        camera_poses,
        method,
        board=board,
        setup=setup,
        view_names=names,
        extra=extra,
        data_sha256=data_sha256,
        **noise,
    )
    return add_pnp_to_report(run, names, poses.rms_px, poses.rejected, pattern)


def add_pnp_to_report(run: CalibrationRun, names, pnp_rms_px, rejected: dict, pattern) -> CalibrationRun:
    """A hand-eye run's report with each view's PnP reprojection RMS and the views that gave no pose.

    Parameters
    ----------
    run : CalibrationRun
        Of :func:`endolab.acquire.calibrate.calibrate_hand_eye_poses`, with ``names`` as its view names.
    names : sequence of str
        Every view's name, in order.
    pnp_rms_px : array_like, shape (N,)
        PnP reprojection RMS per view (px); NaN where the view gave no pose.
    rejected : dict of str to str
        By view name, why it gave no pose.
    pattern : Chessboard or CharucoBoard

    Returns
    -------
    CalibrationRun
        The same record, result and bound; the report's summary adds the PnP line (and the views
        without a pose), its table a ``PnP RMS (px)`` column.
    """
    rms_all = np.asarray(pnp_rms_px, float)
    ok = np.isfinite(rms_all)
    rms = rms_all[ok]
    summary = (
        *run.report.summary,
        ("pattern", describe_pattern(pattern)),
        (
            "PnP reprojection RMS",
            f"median {np.median(rms):.3f} px, largest {np.max(rms):.3f} px ({int(ok.sum())} of {len(names)} "
            "images)",
        ),
    )
    if rejected:
        summary += (("no pose from", ", ".join(rejected)),)
    by_name = dict(zip(names, rms_all, strict=True))
    rows = tuple((*r[:3], f"{by_name[r[0]]:.3f}", r[3]) for r in run.report.rows)
    rows += tuple((name, "", "", "", f"not used: {why}") for name, why in rejected.items())
    columns = ("view", "residual (mm)", "residual (deg)", "PnP RMS (px)", "flag")
    report = replace(run.report, summary=summary, rows=rows, columns=columns)
    return CalibrationRun(run.record, run.result, report, run.bound)
