"""The report of ``endolab calibrate oblique``: what paper 000's steps 1-4 found, how well, and what
bounds their precision (:func:`oblique_report`, :func:`oblique_bound`).

The figure (:mod:`endolab.plotting.calibration_report`) shows the two single-image calibrations'
reprojection errors per corner (the corners each fit's MAD rejection dropped in red) and step 1's sweep
in the plane of its circle about ``O_EMS1`` with the fitted circle (flagged samples in red). Wu's RANSAC
scores candidate centres by the spread of the distances and rejects no sample, so a sample is flagged
here, as in every ``endolab calibrate`` report, when its distance from the fitted circle exceeds
:data:`~endolab.acquire.calibrate.OUTLIER_FACTOR` times the median; flagged samples are reported, not
removed.

Precision, where the library has a bound
----------------------------------------
* ``O_EMS1``: the Cramér-Rao bound of a circle's centre from the achieved sweep
  (:func:`endolab.solvers.bounds_points.crlb_circle_centre`) with the point noise estimated from the
  residuals (``sigma = rms / sqrt(2)`` per axis: a residual is a distance in the two directions normal
  to the circle). Wu's 3-point estimate does not reach it along the axis (module docstring of
  :mod:`endolab.solvers.rotation_centre`).
* ``O_IMG``: each SIC's predicted SD of its principal point (``sigma^2 (J^T J)^-1``) through Eq. 2:
  ``sd(O_IMG) = sqrt(sd(C1)^2 + sd(C2)^2) / 2`` per axis (the two images are independent). An
  ``O_IMG`` error ``d`` moves the corrected image by ``|(I - R_theta) d| = 2 sin(theta / 2) |d|``:
  nothing at the Initial Pose, twice ``|d|`` at 180 deg.
* Both are bounds of noise: a systematic error of the EM field (metal nearby) biases ``O_EMS1`` and
  the angle beyond them.
* Not bounded: the head angle (EM error through Eq. 6) and the hand-eye ``T_ems1_cam`` (one image and
  the plate sensor): the library has no bound for them, and the report says so.
"""

from __future__ import annotations

import math

import numpy as np

from ...acquire.calibrate import OUTLIER_FACTOR, CalibrationReport, flag_outliers

__all__ = ["oblique_bound", "oblique_report", "sweep_in_plane"]


def _fmt(v, digits: int = 1) -> str:
    return "(" + ", ".join(f"{x:.{digits}f}" for x in np.asarray(v, float)) + ")"


def sweep_in_plane(cal) -> np.ndarray:
    """Step 1's EMS2 positions in the plane of its circle (mm), (N, 2): origin ``O_EMS1``, x towards
    EMS2 at the Initial Pose, y = normal x x (so the angle ``atan2(y, x)`` is right-handed about the
    normal)."""
    c, n = cal.circle.centre, cal.circle.normal / np.linalg.norm(cal.circle.normal)
    e1 = cal.initial.p_ems1_head - c
    e1 = e1 - (e1 @ n) * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    d = np.asarray(cal.p_sweep_mm, float) - c
    return np.column_stack([d @ e1, d @ e2])


def oblique_bound(cal) -> dict:
    """The predicted precision of ``O_EMS1`` and ``O_IMG`` (module docstring), JSON-safe.

    Returns
    -------
    dict
        ``name``, ``sigma_sweep_mm``, ``o_ems1_crlb_mm`` (3-D RMS) with ``o_ems1_crlb_in_plane_mm`` and
        ``o_ems1_crlb_axial_mm``, ``sd_c_px`` (each pose's principal point), ``sd_f_px``,
        ``o_img_sd_px`` (Eq. 2) and ``not_bounded``.
    """
    from ...solvers.bounds_points import crlb_circle_centre

    c = cal.circle
    xy = sweep_in_plane(cal)
    sigma = max(float(c.rms_mm) / math.sqrt(2.0), 1e-6)
    crb = crlb_circle_centre(c.centre, c.normal, c.radius_mm, np.arctan2(xy[:, 1], xy[:, 0]), sigma_mm=sigma)
    sd_c = [np.asarray(f.sic.sd_c_px, float) for f in cal.calibrations]
    return {
        "name": "Cramer-Rao bound of O_EMS1 at the achieved sweep (noise from the residuals); the SICs' "
        "predicted principal-point SDs through Eq. 2 for O_IMG",
        "sigma_sweep_mm": sigma,
        "o_ems1_crlb_mm": crb.rmse["centre_mm"],
        "o_ems1_crlb_in_plane_mm": crb.rmse["centre_in_plane_mm"],
        "o_ems1_crlb_axial_mm": crb.rmse["centre_axial_mm"],
        "sd_c_px": [s.tolist() for s in sd_c],
        "sd_f_px": [float(f.sic.sd_f_px) for f in cal.calibrations],
        "o_img_sd_px": (0.5 * np.hypot(sd_c[0], sd_c[1])).tolist(),
        "not_bounded": "the head angle (EM error through Eq. 6) and the hand-eye T_ems1_cam",
    }


def _pose_line(f, k: int, initial: bool) -> str:
    s = f.sic
    dropped = int((~np.asarray(s.inliers, bool)).sum())
    return (
        f"SIC {s.model} RMS {f.rms_px:.3f} px over {f.n_corners} corners ({dropped} dropped), f "
        f"{s.f_px:.1f} px, C{k} {_fmt(f.c_px)} px{' -- the Initial Calibration' if initial else ''}"
    )


def _summary(cal, bound: dict, flagged: np.ndarray, source: str) -> list:
    c, th, cam = cal.circle, cal.theta12_rad, cal.initial.camera
    o, ox = cal.o_img("eq2"), cal.o_img("exact", "screw")
    t = cal.initial.T_ems1_cam[:3, 3]
    tilt = math.degrees(
        math.acos(min(1.0, abs(float(c.normal @ cal.axis_tip_ems1) / np.linalg.norm(c.normal))))
    )
    sd = bound["o_img_sd_px"]
    return [
        ("source", source),
        (
            "step 1: O_EMS1",
            f"{_fmt(c.centre, 2)} mm in EMS1; EMS2 {c.radius_mm:.2f} +/- {c.distance_sd_mm:.2f} "
            f"mm from it; {len(c.inliers)} samples over {c.arc_deg:.0f} deg (Wu's RANSAC)",
        ),
        ("step 1 residuals", f"RMS {c.rms_mm:.3f} mm from the fitted circle; Wu's RANSAC keeps every sample"),
        (
            "rotation axis",
            f"screw fit {_fmt(cal.axis_tip_ems1, 3)} in EMS1 (towards the tip), "
            f"{tilt:.2f} deg from the circle's normal; screw RMS {cal.screw.rms_mm:.3f} mm",
        ),
        ("Pose 1", _pose_line(cal.calibrations[0], 1, cal.initial_index == 0)),
        ("Pose 2", _pose_line(cal.calibrations[1], 2, cal.initial_index == 1)),
        (
            "head turn Pose 1 -> 2",
            f"{math.degrees(th['circle']):.2f} deg (circle, Eq. 6), "
            f"{math.degrees(th['screw']):.2f} deg (screw axis)",
        ),
        ("O_IMG", f"{_fmt(o, 2)} px (Eq. 2); {_fmt(ox, 2)} px (exact, signed angle)"),
        (
            "camera (Initial)",
            f"{cam.model}, f {cam.fx:.2f} px, c {_fmt((cam.cx, cam.cy), 2)} px, distortion "
            + " ".join(f"{v:.4g}" for v in cam.dist),
        ),
        ("T_ems1_cam translation", f"{_fmt(t, 2)} mm"),
        (
            "Cramer-Rao bound, O_EMS1",
            f"{bound['o_ems1_crlb_mm']:.3f} mm (in plane "
            f"{bound['o_ems1_crlb_in_plane_mm']:.3f}, axial {bound['o_ems1_crlb_axial_mm']:.3f}) at "
            f"{bound['sigma_sweep_mm']:.3f} mm noise per axis; noise only (a distorted field's bias is "
            "not in it), and Wu's fit does not reach it along the axis",
        ),
        (
            "predicted SD, O_IMG",
            f"({sd[0]:.2f}, {sd[1]:.2f}) px from the SICs' principal points (Eq. 2); "
            "moves the corrected image by 2 sin(theta/2) times that: up to 2x at 180 deg; noise only (a "
            "radial model's bias on a lens with tangential terms is not in it)",
        ),
        (
            "not bounded",
            "the head angle's error (EM noise through Eq. 6) and the hand-eye: no bound in the library",
        ),
        (
            f"flagged sweep samples (> {OUTLIER_FACTOR:g} x median)",
            ", ".join(str(i) for i in np.flatnonzero(flagged)) or "none",
        ),
    ]


def _rows(cal, xy: np.ndarray, flagged: np.ndarray) -> tuple:
    rows = []
    for k, f in enumerate(cal.calibrations):
        rows.append(
            (
                f"Pose {k + 1}",
                "fCalib: SIC + plate hand-eye",
                f"{f.sic.model}, {f.n_corners} corners, C {_fmt(f.c_px)} px",
                f"{f.rms_px:.3f} px RMS",
                "initial" if k == cal.initial_index else "",
            )
        )
    ang = np.degrees(np.arctan2(xy[:, 1], xy[:, 0]))
    for i, (a, r, res, o) in enumerate(
        zip(ang, np.hypot(*xy.T), cal.circle.residuals_mm, flagged, strict=True)
    ):
        rows.append(
            (
                f"sample {i}",
                "step 1 sweep",
                f"{a:.1f} deg from the Initial Pose, {r:.2f} mm from O_EMS1",
                f"{res:.3f} mm",
                "outlier" if o else "",
            )
        )
    return tuple(rows)


def oblique_report(cal, bound: dict, source: str) -> CalibrationReport:
    """The report of an :class:`~.calibration.ObliqueCalibration` (module docstring).

    Parameters
    ----------
    cal : ObliqueCalibration
    bound : dict
        :func:`oblique_bound` of ``cal``.
    source : str
        Where the data came from, in words.

    Returns
    -------
    CalibrationReport
        Residuals: every corner of both SICs (px); coverage: the sweep in its circle's plane (mm).
    """
    res, out, labels = [], [], []
    for k, f in enumerate(cal.calibrations):
        r = np.asarray(f.sic.residuals_px, float)
        res.append(np.hypot(r[:, 0], r[:, 1]))
        out.append(~np.asarray(f.sic.inliers, bool))
        labels += [f"{k + 1}:{i}" for i in range(len(r))]
    xy = sweep_in_plane(cal)
    flagged = flag_outliers(cal.circle.residuals_mm)
    th = math.degrees(abs(cal.theta12_rad["circle"]))
    return CalibrationReport(
        title=f"Oblique-scope calibration (paper 000): {len(xy)} sweep samples, poses {th:.1f} deg apart, "
        f"O_IMG {_fmt(cal.o_img('eq2'))} px",
        summary=tuple(_summary(cal, bound, flagged, source)),
        view_labels=tuple(labels),
        residuals=np.concatenate(res),
        residual_label="reprojection error per corner (px)",
        outliers=np.concatenate(out),
        coverage_kind="circle",
        coverage_points=tuple(xy),
        coverage_label="step 1: EMS2 about O_EMS1 in the circle's plane (mm)",
        columns=("item", "what", "value", "residual", "flag"),
        rows=_rows(cal, xy, flagged),
        coverage_outliers=flagged,
        coverage_circle=((0.0, 0.0), float(cal.circle.radius_mm)),
        view_kind="corner (Pose 1, then Pose 2)",
    )
