"""``endolab calibrate stereo``: both cameras of a stereo scope and their relative pose, from images.

The views are pairs of images: two folders (left and right, paired in natural name order) or one folder
of frames holding both images side by side (left half = left camera) or top and bottom (top = left).
The pattern (chessboard or ChArUco) is detected in both images of a pair; the points found in both are
kept, and :func:`endolab.solvers.camera_calib.calibrate_stereo` calibrates each camera and then both
jointly (``cv2.stereoCalibrateExtended``). Nothing here writes a file.
"""

from __future__ import annotations

import numpy as np

from .. import se3
from ..errors import DetectionError, InputError
from .calibrate import (
    OUTLIER_FACTOR,
    CalibrationReport,
    CalibrationRun,
    Progress,
    describe_pattern,
    flag_outliers,
)

__all__ = ["SPLITS", "split_frame", "detect_pair", "calibrate_stereo_images", "calibrate_stereo_views"]

#: How one frame holds both images: ``side-by-side`` (left | right), ``top-bottom`` (left over right).
SPLITS = ("side-by-side", "top-bottom")
_MIN_PAIRS = 3


def split_frame(img: np.ndarray, split: str) -> tuple[np.ndarray, np.ndarray]:
    """The left and right images of a stereo frame ``img`` (H, W[, 3]) split as ``split`` says."""
    if split == "side-by-side":
        w = img.shape[1] // 2
        return img[:, :w], img[:, w : 2 * w]
    if split == "top-bottom":
        h = img.shape[0] // 2
        return img[:h], img[h : 2 * h]
    raise InputError(f"--split must be one of {', '.join(SPLITS)}; got {split!r}")


def _pairs(left, right, split):
    """``[(name, left image, right image)]`` lazily, and the number of pairs."""
    from ..io.calibration_inputs import image_files, read_image

    if split is not None:
        if right is not None:
            raise InputError("give two folders (--left, --right) or one folder with --split, not both")
        files = image_files(left)
        return files, ((p.name, *split_frame(read_image(p), split)) for p in files)
    if right is None:
        raise InputError("give the right camera's folder (--right DIR), or --split for side-by-side frames")
    fl, fr = image_files(left), image_files(right)
    if len(fl) != len(fr):
        raise InputError(
            f"{len(fl)} images in {left} but {len(fr)} in {right}; the pairs are matched by sorted name, so "
            "give one right image per left image"
        )
    return fl + fr, (
        (f"{a.name}|{b.name}", read_image(a), read_image(b)) for a, b in zip(fl, fr, strict=True)
    )


def _common(dl, dr):
    """The ids detected in both images, their object points and both images' points."""
    ids, il, ir = np.intersect1d(np.asarray(dl.ids), np.asarray(dr.ids), return_indices=True)
    obj = np.asarray(dl.object_points)[il]
    return ids, obj, np.asarray(dl.image_points)[il], np.asarray(dr.image_points)[ir]


def detect_pair(pattern, left, right) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pattern's points seen in both images of a stereo pair.

    Parameters
    ----------
    pattern : Chessboard or CharucoBoard
    left, right : numpy.ndarray
        The two images.

    Returns
    -------
    ids : numpy.ndarray of int, shape (M,)
        The pattern's ids of the points, M >= 6.
    object_points : numpy.ndarray, shape (M, 3)
        Grid frame (mm).
    uv_left, uv_right : numpy.ndarray, shape (M, 2)
        Pixels (px).

    Raises
    ------
    DetectionError
        The pattern is not in both images, its placement is ambiguous, or fewer than 6 points are common.
    """
    dl, dr = pattern.detect(left), pattern.detect(right)
    if not (dl.absolute_ids and dr.absolute_ids):
        raise DetectionError("the pattern's placement is ambiguous (symmetric or partial board)")
    ids, obj, pl, pr = _common(dl, dr)
    if len(obj) < 6:
        raise DetectionError(f"only {len(obj)} points found in both images")
    return ids, obj, pl, pr


def _detect_pairs(pairs, n, pattern, progress):
    views, rejected, size = [], {}, None
    for i, (name, a, b) in enumerate(pairs):
        if progress is not None:
            progress(i, n, name)
        this = (int(a.shape[1]), int(a.shape[0]))
        if (b.shape[1], b.shape[0]) != this or (size is not None and this != size):
            raise InputError(
                f"{name}: images of {this[0]}x{this[1]} px beside others of another size; both cameras' "
                "images must share one resolution"
            )
        size = this
        try:
            views.append((name, *detect_pair(pattern, a, b)[1:]))
        except DetectionError as exc:
            rejected[name] = str(exc)
    if progress is not None:
        progress(n, n, "")
    return views, rejected, size


def calibrate_stereo_images(
    left,
    pattern,
    *,
    right=None,
    split: str | None = None,
    n_dist: int = 5,
    progress: Progress | None = None,
) -> CalibrationRun:
    """Stereo calibration from pairs of images of ``pattern``.

    Parameters
    ----------
    left : str or pathlib.Path
        The left camera's images, or (with ``split``) the folder of combined frames.
    pattern : Chessboard or CharucoBoard
    right : str or pathlib.Path, optional
        The right camera's images, paired with ``left``'s in natural name order.
    split : {"side-by-side", "top-bottom"}, optional
        How each frame of ``left`` holds both images (left half or top half = left camera).
    n_dist : {0, 4, 5, 8}
        Distortion coefficients per camera.
    progress : callable(i, n, name), optional

    Returns
    -------
    CalibrationRun
        The record's camera is the left one, ``K_right``, ``dist_right`` the right one, and
        ``T_right_left`` maps left-camera mm to right-camera mm. ``cv2.stereoCalibrate`` offers no
        covariance, so ``bound`` is empty.

    Raises
    ------
    InputError
        No images, different numbers of left and right images, both or neither of ``right`` and
        ``split``, images of different sizes, fewer than 3 pairs with the pattern in both images.
    DetectionError
        The pattern found in both images of no pair.
    """
    from ..io.calibration_inputs import files_sha256

    describe_pattern(pattern)
    files, pairs = _pairs(left, right, split)
    n = len(files) if split is not None else len(files) // 2
    views, rejected, size = _detect_pairs(pairs, n, pattern, progress)
    sha = files_sha256(files)
    return calibrate_stereo_views(
        views, pattern, size, n_pairs=n, rejected=rejected, split=split, n_dist=n_dist, data_sha256=sha
    )


def calibrate_stereo_views(
    views,
    pattern,
    size,
    *,
    n_pairs: int,
    rejected: dict | None = None,
    split: str | None = None,
    n_dist: int = 5,
    data_sha256: str | None = None,
) -> CalibrationRun:
    """Stereo calibration from the points detected in pairs (:func:`detect_pair`).

    Parameters
    ----------
    views : list of (str, numpy.ndarray, numpy.ndarray, numpy.ndarray)
        Per pair: its name, the object points (M, 3) mm and both images' points (M, 2) px.
    pattern : Chessboard or CharucoBoard
    size : tuple of int
        ``(width, height)`` px of each camera's images.
    n_pairs : int
        Pairs read (the report's denominator).
    rejected : dict of str to str, optional
        Pairs not used and why.
    split, n_dist
        As :func:`calibrate_stereo_images`.
    data_sha256 : str, optional

    Returns
    -------
    CalibrationRun
        As :func:`calibrate_stereo_images`.
    """
    from ..io.calibration_files import from_results
    from ..solvers.camera_calib import calibrate_stereo

    what, n, rejected = describe_pattern(pattern), n_pairs, dict(rejected or {})
    if not views:
        raise DetectionError(
            f"the {what} was found in both images of none of the {n} pairs; check the pattern options "
            "(--chessboard counts inner corners), and --split for combined frames"
        )
    if len(views) < _MIN_PAIRS:
        raise InputError(
            f"the {what} was found in both images of {len(views)} of the {n} pairs; a stereo calibration "
            f"needs at least {_MIN_PAIRS}: add pairs with the board tilted towards different sides"
        )
    names = [v[0] for v in views]
    result = calibrate_stereo(
        [v[1] for v in views], [v[2] for v in views], [v[3] for v in views], size, n_dist=n_dist
    )
    per_view = np.asarray(result.per_view_rms_px, float)
    res = np.sqrt(np.mean(per_view**2, axis=1))
    out = flag_outliers(res)
    extra = {
        "procedure": "stereo",
        "pattern": what,
        "split": split,
        "views": names,
        "views_rejected": rejected,
        "outlier_views": [v for v, o in zip(names, out, strict=True) if o],
    }
    record = from_results(result, data_sha256=data_sha256, extra=extra)
    report = _stereo_report(result, views, rejected, size, what, per_view, res, out, n)
    return CalibrationRun(record, result, report, {})


def _stereo_report(result, views, rejected, size, what, per_view, res, out, n) -> CalibrationReport:
    names = [v[0] for v in views]
    T = result.T_right_left
    angle = float(np.degrees(np.linalg.norm(se3.log_so3(T[:3, :3]))))
    kl, kr = result.camera_left.K, result.camera_right.K
    summary = [
        ("pattern", what),
        ("pairs used", f"{len(views)} of {n} ({sum(len(v[1]) for v in views)} points in both images)"),
        ("image size", f"{size[0]} x {size[1]} px per camera"),
        ("RMS reprojection error", f"{result.rms_px:.3f} px (both images)"),
        (
            "left fx, fy, cx, cy",
            ", ".join(f"{v:.2f}" for v in (kl[0, 0], kl[1, 1], kl[0, 2], kl[1, 2])) + " px",
        ),
        (
            "right fx, fy, cx, cy",
            ", ".join(f"{v:.2f}" for v in (kr[0, 0], kr[1, 1], kr[0, 2], kr[1, 2])) + " px",
        ),
        ("T_right_left translation", "(" + ", ".join(f"{v:.3f}" for v in T[:3, 3]) + ") mm"),
        ("baseline, rotation", f"{result.baseline_mm:.3f} mm, {angle:.3f} deg"),
        ("Cramer-Rao bound", "not offered by the stereo solver (cv2.stereoCalibrate gives no covariance)"),
        (
            f"outliers (> {OUTLIER_FACTOR:g} x median RMS)",
            ", ".join(v for v, o in zip(names, out, strict=True) if o) or "none",
        ),
    ]
    if rejected:
        summary.append(("pattern not found in both images of", ", ".join(rejected)))
    rows = [
        (v[0], len(v[1]), f"{a:.3f}", f"{b:.3f}", "outlier" if o else "")
        for v, (a, b), o in zip(views, per_view, out, strict=True)
    ]
    rows += [(name, 0, "", "", f"not used: {why}") for name, why in rejected.items()]
    return CalibrationReport(
        title=f"Stereo calibration: {len(views)} pairs, RMS {result.rms_px:.3f} px, baseline "
        f"{result.baseline_mm:.2f} mm",
        summary=tuple(summary),
        view_labels=tuple(names),
        residuals=res,
        residual_label="RMS reprojection error, both images (px)",
        outliers=out,
        coverage_kind="image",
        coverage_points=tuple(np.asarray(v[2]) for v in views),
        coverage_label="corners in the left image",
        image_size=tuple(size),
        columns=("pair", "points", "left RMS (px)", "right RMS (px)", "flag"),
        rows=tuple(rows),
    )
