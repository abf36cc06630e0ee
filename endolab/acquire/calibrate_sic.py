"""``endolab calibrate single-image``: paper 000's single-image calibration (SIC) from one image file.

The pattern (a chessboard or ChArUco board; paper 000's plate is a ChArUco board) is detected in the
image, :func:`endolab.solvers.sic.calibrate_single_image` fits the square-pixel camera, its radial
model (div1, or a 2-parameter model chosen by BIC among those asked for) and the pattern's pose, and
the result becomes a :class:`~endolab.acquire.calibrate.CalibrationRun`: a record holding the camera
in its own model (``camera_model``: ``division1``, ``division2``, ``kannala_brandt`` or, for poly2,
``radtan``) and ``T_cam_grid``, and a report of the per-corner residuals, the coverage of the image,
the outliers (the corners the fit's MAD rejection dropped) and the fit's predicted standard deviations
(``sigma^2 (J^T J)^-1`` at the estimate, sigma from the residuals; spec 6.8), which is the Cramér-Rao
bound of this one view under Gaussian corner noise. Nothing here writes a file.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .calibrate import CalibrationReport, CalibrationRun, describe_pattern

__all__ = ["SIC_MODELS", "sic_models", "calibrate_single_image_file", "calibrate_single_image_detection"]

#: ``--model`` names and the radial models of :data:`endolab.solvers.sic.RADIAL_MODELS` they ask for.
SIC_MODELS = {"div1": "div1", "div2": "div2", "kb": "kb2", "poly2": "poly2"}


def sic_models(models) -> tuple[str, ...]:
    """The 2-parameter models to try after div1, from ``--model`` names (div1 is always fitted)."""
    names = tuple(models)
    bad = [m for m in names if m not in SIC_MODELS]
    if bad or not names:
        raise InputError(f"--model takes one or more of {', '.join(SIC_MODELS)}; got {list(names)}")
    return tuple(dict.fromkeys(SIC_MODELS[m] for m in names if m != "div1"))


def calibrate_single_image_file(path, pattern, *, models=("div1", "div2", "kb", "poly2")) -> CalibrationRun:
    """Single-image calibration from the image at ``path`` showing ``pattern``.

    Parameters
    ----------
    path : str or pathlib.Path
        One image (any format OpenCV reads; grey or colour).
    pattern : Chessboard or CharucoBoard
    models : iterable of str
        Among ``"div1", "div2", "kb", "poly2"``: div1 is always fitted; each 2-parameter model named
        is fitted too and kept if it lowers BIC by more than 10 (spec 1.5). ``("div1",)`` keeps div1.

    Returns
    -------
    CalibrationRun
        ``bound`` holds the predicted standard deviations of ``f``, ``cx``, ``cy`` (px).

    Raises
    ------
    InputError
        A missing file, too few corners, or a fit rejected by SIC's acceptance gates
        (:class:`~endolab.solvers.sic.SICRejectedError`, naming each gate and what to change).
    DataError
        A file OpenCV cannot decode.
    DetectionError
        The pattern is not in the image.
    """
    from pathlib import Path

    from ..io.calibration_inputs import files_sha256, read_image

    sic_models(models)
    describe_pattern(pattern)
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path} does not exist (or is not a file); give one image with --image")
    img = read_image(path)
    det = pattern.detect(img)
    size = (int(img.shape[1]), int(img.shape[0]))
    return calibrate_single_image_detection(det, size, path.name, pattern, models, files_sha256([path]))


def calibrate_single_image_detection(
    det, size, name: str, pattern, models=("div1", "div2", "kb", "poly2"), data_sha256: str | None = None
) -> CalibrationRun:
    """Single-image calibration from the pattern detected in one image (a file's, or a session's frame).

    Parameters
    ----------
    det : endolab.patterns.detection.Detection
    size : tuple of int
        ``(width, height)`` px of the image.
    name : str
        The image, as the report names it.
    pattern, models
        As :func:`calibrate_single_image_file`.
    data_sha256 : str, optional

    Returns
    -------
    CalibrationRun
    """
    from ..io.calibration_files import from_results
    from ..solvers.sic import calibrate_single_image

    try_models = sic_models(models)
    result = calibrate_single_image(det.object_points, det.image_points, size, models=try_models)
    bound = {
        "name": "Cramer-Rao SD at the estimate (sigma^2 (J^T J)^-1, corner noise from the residuals; "
        "single-image calibration spec 6.8)",
        "sd_f": result.sd_f_px,
        "sd_cx": float(result.sd_c_px[0]),
        "sd_cy": float(result.sd_c_px[1]),
    }
    extra = {
        "procedure": "single-image",
        "pattern": describe_pattern(pattern),
        "image": name,
        "models_tried": ["div1", *try_models],
        "bic": {k: float(v) for k, v in result.bic.items()},
        "gates": {k: list(v) for k, v in result.gates.items()},
        "outlier_corners": [int(i) for i in np.asarray(det.ids)[~result.inliers]],
    }
    record = from_results(result, data_sha256=data_sha256, bound=bound, extra=extra)
    return CalibrationRun(record, result, _report(result, det, name, size, pattern), bound)


def _report(result, det, name: str, size: tuple[int, int], pattern) -> CalibrationReport:
    err = np.hypot(result.residuals_px[:, 0], result.residuals_px[:, 1])
    out = ~np.asarray(result.inliers, bool)
    ids = [int(i) for i in np.asarray(det.ids)]
    cam = result.camera
    f, (cx, cy) = result.f_px, result.c_px
    summary = [
        ("pattern", describe_pattern(pattern)),
        ("image", f"{name}, {size[0]} x {size[1]} px, {len(ids)} corners ({int(result.inliers.sum())} kept)"),
        (
            "radial model",
            f"{result.model} (camera model {cam.model}); BIC "
            + ", ".join(f"{k} {v:.1f}" for k, v in result.bic.items()),
        ),
        ("RMS reprojection error", f"{result.rms_px:.3f} px (kept corners)"),
        ("f", f"{f:.2f} +/- {result.sd_f_px:.2f} px (square pixels, no skew)"),
        ("cx, cy", f"{cx:.2f} +/- {result.sd_c_px[0]:.2f}, {cy:.2f} +/- {result.sd_c_px[1]:.2f} px"),
        ("distortion", " ".join(f"{v:.4g}" for v in cam.dist)),
        (
            "Cramer-Rao SD (at the estimate)",
            f"f {result.sd_f_px:.3g}, cx {result.sd_c_px[0]:.3g}, cy {result.sd_c_px[1]:.3g} px",
        ),
        ("coverage", f"{result.coverage:.2f} of the image (convex hull of the kept corners)"),
        ("pattern tilt", f"{result.tilt_deg:.1f} deg from fronto-parallel"),
        ("outliers (MAD rejection)", ", ".join(str(i) for i, o in zip(ids, out, strict=True) if o) or "none"),
    ]
    rows = tuple(
        (str(i), f"{u:.2f}", f"{v:.2f}", f"{e:.3f}", "outlier" if o else "")
        for i, (u, v), e, o in zip(ids, det.image_points, err, out, strict=True)
    )
    return CalibrationReport(
        title=f"Single-image calibration: {result.model}, {len(ids)} corners, RMS {result.rms_px:.3f} px",
        summary=tuple(summary),
        view_labels=tuple(str(i) for i in ids),
        residuals=err,
        residual_label="reprojection error per corner (px)",
        outliers=out,
        coverage_kind="image",
        coverage_points=tuple(np.asarray(det.image_points, float)[:, None, :]),  # one per corner
        coverage_label="detected corners in the image",
        image_size=size,
        columns=("corner", "u (px)", "v (px)", "error (px)", "flag"),
        rows=rows,
    )
