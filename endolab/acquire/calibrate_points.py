"""``endolab calibrate invariant-point``: hand-eye from a fixed point seen by the moving scope (paper 002).

A fixed dot is triangulated in the (left) camera while the tracked scope moves around it; with
``X = T_scope_cam`` and ``q = p_tracker_point`` every frame satisfies ``T_tracker_scope[i] X p_cam[i] = q``
(paper 002, Eq. 2-3). The scope poses and the camera points are paired by order; frames where either
is missing (NaN) are dropped. :func:`endolab.solvers.invariant_point.solve_invariant_point` solves it,
from its closed-form start, called as paper 002's batch table calls it (plain least squares unless a
robust ``loss`` is asked for). The bound is :func:`endolab.solvers.bounds_points.crlb_invariant_point`
of the recorded poses at the estimate, with an isotropic camera-point noise (given, or estimated from
the residuals) and an optional tracker noise. Nothing here writes a file.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .calibrate import OUTLIER_FACTOR, CalibrationReport, CalibrationRun, cone_deg, flag_outliers, timed_rows

__all__ = ["calibrate_invariant_point"]

_MIN_FRAMES = 5
_N_PARAMS = 9


def _paired_frames(scope, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    T = np.asarray(scope.T_tracker_tool, float)
    p = np.asarray(points, float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"the points must be (N, 3) mm, one per frame; got shape {p.shape}")
    if len(T) != len(p):
        raise InputError(
            f"{len(T)} scope poses but {len(p)} points; invariant-point calibration pairs them by order, "
            "so give one point (the dot in the camera, mm) per scope pose"
        )
    ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1) & np.all(np.isfinite(p), axis=1)
    if ok.sum() < _MIN_FRAMES:
        raise InputError(
            f"{int(ok.sum())} frames with both a scope pose and a point; invariant-point calibration needs "
            f"at least {_MIN_FRAMES} (in practice 20-60, the scope turned about the dot)"
        )
    return T[ok], p[ok], np.flatnonzero(ok)


def _noise_sd(result, sigma_point_mm: float | None) -> tuple[float, str]:
    if sigma_point_mm is not None:
        if not sigma_point_mm > 0:
            raise InputError(f"--sigma-point-mm must be > 0; got {sigma_point_mm}")
        return float(sigma_point_mm), "given"
    r = result.residuals_mm[result.inliers]
    dof = max(3 * len(r) - _N_PARAMS, 1)
    return float(np.sqrt(np.sum(r**2) / dof)), "from the residuals"


def calibrate_invariant_point(
    scope,
    points,
    *,
    loss: str = "linear",
    sigma_point_mm: float | None = None,
    tracker_sigma: tuple[float, float] = (0.0, 0.0),
    data_sha256: str | None = None,
) -> CalibrationRun:
    """Invariant-point hand-eye calibration from scope poses and the dot's camera positions.

    Parameters
    ----------
    scope : endolab.io.calibration_inputs.ToolPoses
        ``T_tracker_scope`` per frame.
    points : array_like, shape (N, 3)
        The dot triangulated in the camera per frame (mm), same order; NaN where it was not found.
    loss : {"linear", "huber", "cauchy"}
        :func:`~endolab.solvers.invariant_point.solve_invariant_point`'s loss; a robust one flags and
        drops inconsistent frames.
    sigma_point_mm : float, optional
        Camera-point noise per axis for the bound (mm); by default estimated from the residuals (which
        then hold the tracker noise too: leave ``tracker_sigma`` at 0).
    tracker_sigma : (float, float)
        Tracker noise ``(translation mm, rotation rad)`` added to the bound.
    data_sha256 : str, optional
        Checksum of the files read.

    Returns
    -------
    CalibrationRun
        The record holds ``T_scope_cam`` and ``T_tracker_point`` (the dot, a translation); ``bound``
        the Cramér-Rao RMS errors of the rotation (deg), ``t_scope_cam`` and the point (mm).

    Raises
    ------
    InputError
        Different numbers of poses and points, fewer than 5 complete frames, a bad option.
    DegenerateInputError
        The scope only translated or turned about one axis; too many outliers.
    """
    from ..io.calibration_files import from_results
    from ..solvers.bounds_points import crlb_invariant_point
    from ..solvers.invariant_point import solve_invariant_point

    T, p, idx = _paired_frames(scope, points)
    result = solve_invariant_point(T, p, loss=loss)
    sd, how = _noise_sd(result, sigma_point_mm)
    inl = result.inliers
    crb = crlb_invariant_point(
        T[inl],
        result.T_scope_cam,
        result.p_tracker_point,
        cov_cam_point=sd**2 * np.eye(3),
        sigma_tracker_trans_mm=tracker_sigma[0],
        sigma_tracker_rot_rad=tracker_sigma[1],
    )
    bound = {
        "name": "Cramer-Rao bound of the recorded poses",
        "sigma_point_mm": sd,
        "sigma_point_source": how,
        "tracker_sigma_mm_rad": list(map(float, tracker_sigma)),
        "rmse_rot_deg": crb.rmse["rot_deg"],
        "rmse_t_scope_cam_mm": crb.rmse["t_scope_cam_mm"],
        "rmse_p_tracker_point_mm": crb.rmse["p_tracker_point_mm"],
    }
    res = np.linalg.norm(result.residuals_mm, axis=1)
    out = flag_outliers(res) | ~inl
    extra = {
        "procedure": "invariant-point",
        "scope_tool": scope.tool,
        "source": scope.source,
        "n_frames_read": int(len(scope.T_tracker_tool)),
        "n_frames_incomplete": int(len(scope.T_tracker_tool) - len(T)),
        "n_outliers": int(out.sum()),
    }
    record = from_results(result, bound=bound, extra=extra, data_sha256=data_sha256)
    report = _report(result, scope, T, idx, res, out, bound)
    return CalibrationRun(record, result, report, bound)


def _report(result, scope, T, idx, res, out, bound) -> CalibrationReport:
    from ..solvers.pivot import pivot_rotation_spread_deg

    X, q = result.T_scope_cam, result.p_tracker_point
    cam_centres = (T @ X)[:, :3, 3]  # the camera in the tracker frame: its direction from the dot
    spread = pivot_rotation_spread_deg(T)
    n_read = len(scope.T_tracker_tool)
    summary = (
        ("frames", f"{len(T)} of {n_read} ({scope.tool} poses paired by order with the dot's positions)"),
        ("loss", result.loss),
        ("T_scope_cam translation", "(" + ", ".join(f"{v:.2f}" for v in X[:3, 3]) + ") mm"),
        ("invariant point in the tracker frame", "(" + ", ".join(f"{v:.2f}" for v in q) + ") mm"),
        ("RMS residual (paper 002 Eq. 3)", f"{result.rms_mm:.3f} mm"),
        (
            "Cramer-Rao bound (these poses)",
            f"rotation {bound['rmse_rot_deg']:.3f} deg, t_scope_cam {bound['rmse_t_scope_cam_mm']:.3f} mm, "
            f"point {bound['rmse_p_tracker_point_mm']:.3f} mm RMS for point noise "
            f"{bound['sigma_point_mm']:.3g} mm per axis ({bound['sigma_point_source']})",
        ),
        ("rotation spread", ", ".join(f"{s:.1f}" for s in spread) + " deg (smallest first)"),
        (f"outliers (> {OUTLIER_FACTOR:g} x median residual)", f"{int(out.sum())} of {len(T)} frames"),
    )
    labels = tuple(str(int(i)) for i in idx)
    t_s = np.asarray(scope.t_s, float)[idx]
    rows = timed_rows(labels, t_s, res, out)
    return CalibrationReport(
        title=f"Invariant-point calibration: {len(T)} frames, RMS {result.rms_mm:.3f} mm",
        summary=summary,
        view_labels=labels,
        residuals=res,
        residual_label="residual of Eq. 3 (mm)",
        outliers=out,
        coverage_kind="direction",
        coverage_points=tuple(cone_deg(cam_centres - q)),
        coverage_label="camera direction from the dot, about the mean (deg)",
        columns=("frame", "time (s)", "residual (mm)", "flag"),
        rows=rows,
    )
