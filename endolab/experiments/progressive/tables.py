"""Paper 002's tables from the progressive runs: each iteration's forward (Eq. 2) and backward (Eq. 4)
errors (Figs. 5 and 6), the minima and the outlier beside the paper's numbers, and what the paper does
not give: batch calibration on the same frames, the Cramer-Rao bound, and the frames a tolerance needs.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ... import se3
from ...camera import project_points
from ...sim.endoscopes import STEREO_002
from ...solvers.bounds_points import crlb_invariant_point
from ...solvers.invariant_point import solve_invariant_point
from ..fidelity import AGREEMENT_FACTOR
from .calibration import (
    Acquisition,
    DotMeasurements,
    Estimate,
    Failed,
    GroundTruthPoint,
    inject_outlier,
    split_frames,
)
from .equations import eq2_forward_residuals, eq4_backward_residual
from .params import JUMP_FACTOR, PUBLISHED, VARIANTS, ErrorSources, Params

ERROR_COLUMNS = (
    "forward_error_mm",
    "forward_x_mm",
    "forward_y_mm",
    "forward_z_mm",
    "backward_error_px",
    "backward_u_px",
    "backward_v_px",
    "q_error_mm",
    "rot_error_deg",
    "trans_error_mm",
)
"""The columns of :func:`estimate_errors`."""


def estimate_errors(
    est: Estimate | Failed | None,
    acq: Acquisition,
    dots: DotMeasurements,
    gt: GroundTruthPoint,
    params: Params,
) -> dict:
    """One estimate's errors: forward (Eq. 2, mm) over the test frames, backward (Eq. 4, px) in the
    base frame, and against the simulation's truth.

    Parameters
    ----------
    est : Estimate, Failed or None
        NaN errors for anything but an :class:`Estimate`.
    acq : Acquisition
    dots : DotMeasurements
    gt : GroundTruthPoint
    params : Params

    Returns
    -------
    dict
        :data:`ERROR_COLUMNS`: ``forward_error_mm`` the RMS over the test frames of the distance to the
        probed point, ``forward_x/y/z_mm`` the RMS of each component (so ``total^2 = x^2 + y^2 + z^2``);
        ``backward_error_px`` and its signed ``u``/``v``; ``q_error_mm``, ``rot_error_deg``,
        ``trans_error_mm`` against the truth (NaN without one).
    """
    nan = dict.fromkeys(list(ERROR_COLUMNS), np.nan)
    if not isinstance(est, Estimate):
        return nan
    test, _ = split_frames(params)
    X = est.T_scope_left
    d = eq2_forward_residuals(acq.T_tracker_scope[test], X, dots.p_left_mm[test], gt.p_tracker_dot_mm)
    comp = np.sqrt(np.mean(d**2, axis=0))
    b = eq4_backward_residual(
        acq.T_tracker_scope[test[0]], X, est.p_tracker_point, acq.rig.camera_left, dots.uv_left_px[test[0]]
    )
    tr = acq.truth
    return {
        "forward_error_mm": float(np.linalg.norm(comp)),
        "forward_x_mm": comp[0],
        "forward_y_mm": comp[1],
        "forward_z_mm": comp[2],
        "backward_error_px": float(np.linalg.norm(b)),
        "backward_u_px": b[0],
        "backward_v_px": b[1],
        "q_error_mm": float(np.linalg.norm(est.p_tracker_point - tr["p_tracker_dot"])) if tr else np.nan,
        "rot_error_deg": float(se3.rot_err_deg(X, tr["T_scope_left"])) if tr else np.nan,
        "trans_error_mm": float(se3.trans_err_mm(X, tr["T_scope_left"])) if tr else np.nan,
    }


def iteration_rows(
    runs: dict, acq: Acquisition, dots: DotMeasurements, gt: GroundTruthPoint, params: Params
) -> pd.DataFrame:
    """One row per (variant, iteration): errors, their components, truth errors, outlier flags."""
    rows = []
    k = params.outlier_iteration - 1
    for name, ests in runs.items():
        for i, est in enumerate(ests):
            ok = isinstance(est, Estimate)
            flagged = bool(ok and est.inliers is not None and len(est.inliers) > k and not est.inliers[k])
            rows.append(
                {
                    "variant": name,
                    "iteration": i + 1,
                    "n_frames": i + 1,
                    "injected_outlier_in_buffer": (not name.endswith("_clean")) and i >= k,
                    "outlier_flagged": flagged,
                    "n_flagged": int((~est.inliers).sum()) if ok and est.inliers is not None else 0,
                    "solve_failed": isinstance(est, Failed),
                    **estimate_errors(est, acq, dots, gt, params),
                }
            )
    df = pd.DataFrame(rows)
    df["meets_tolerance"] = (df.forward_error_mm <= params.tolerance_mm) & (
        df.backward_error_px <= params.tolerance_px
    )
    return df


def _final(ests: list) -> Estimate:
    return ests[-1]


def batch_table(
    runs: dict, acq: Acquisition, dots: DotMeasurements, gt: GroundTruthPoint, params: Params
) -> pd.DataFrame:
    """Batch :func:`~endolab.solvers.invariant_point.solve_invariant_point` on all 60 calibration frames
    beside the last progressive iteration, with and without the outlier."""
    _, cal = split_frames(params)
    rows = []
    for tag, T in (
        ("with outlier", inject_outlier(acq.T_tracker_scope[cal], params)),
        ("clean", acq.T_tracker_scope[cal]),
    ):
        for loss in ("linear", "cauchy"):
            r = solve_invariant_point(T, dots.p_left_mm[cal], loss=loss)
            rows.append(
                {
                    "data": tag,
                    "method": f"batch ({loss})",
                    **estimate_errors(
                        Estimate(r.T_scope_cam, r.p_tracker_point, r.inliers), acq, dots, gt, params
                    ),
                }
            )
        suffix = "" if tag == "with outlier" else "_clean"
        for name in VARIANTS:
            rows.append(
                {
                    "data": tag,
                    "method": f"progressive {name}, iteration {params.n_iterations}",
                    **estimate_errors(_final(runs[name + suffix]), acq, dots, gt, params),
                }
            )
    return pd.DataFrame(rows)


def tracker_sigmas(acq: Acquisition) -> tuple[float, float]:
    """Per-axis translation (mm) and rotation (rad) error of the marker poses, from the ground truth."""
    T, Tt = acq.T_tracker_scope, acq.truth["T_tracker_scope_true"]
    dt = T[:, :3, 3] - Tt[:, :3, 3]
    dr = se3.log_so3(np.swapaxes(Tt[:, :3, :3], 1, 2) @ T[:, :3, :3])
    return float(np.sqrt(np.mean(dt**2))), float(np.sqrt(np.mean(dr**2)))


def crlb_table(
    iterations: pd.DataFrame, acq: Acquisition, dots: DotMeasurements, params: Params
) -> pd.DataFrame:
    """Cramer-Rao bound on ``q`` and ``X`` after N frames (true poses, triangulation covariances, marker
    noise measured against the truth) beside the errors of the clean runs."""
    _, cal = split_frames(params)
    s_t, s_r = tracker_sigmas(acq)
    tr = acq.truth
    rows = []
    for n in range(5, params.n_iterations + 1):
        b = crlb_invariant_point(
            tr["T_tracker_scope_true"][cal][:n],
            tr["T_scope_left"],
            tr["p_tracker_dot"],
            cov_cam_point=dots.cov_left_mm2[cal][:n],
            sigma_tracker_trans_mm=s_t,
            sigma_tracker_rot_rad=s_r,
        )
        row = {
            "n_frames": n,
            "crlb_q_mm": b.rmse["p_tracker_point_mm"],
            "crlb_rot_deg": b.rmse["rot_deg"],
            "crlb_t_mm": b.rmse["t_scope_cam_mm"],
        }
        for name in ("paper_clean", "endolab_robust_clean"):
            r = iterations[(iterations.variant == name) & (iterations.iteration == n)].iloc[0]
            row[f"{name}_q_error_mm"] = r.q_error_mm
            row[f"{name}_rot_error_deg"] = r.rot_error_deg
        rows.append(row)
    return pd.DataFrame(rows)


def tolerance_table(
    iterations: pd.DataFrame, tolerances_mm=(3.0, 2.0, 1.5, 1.0), tolerances_px=(3.0, 2.0, 1.0, 0.5)
) -> pd.DataFrame:
    """First iteration (= frames) at which each tolerance is met, per variant (NaN: never)."""
    rows = []
    for name, g in iterations.groupby("variant", sort=False):
        for kind, col, tols in (
            ("forward_mm", "forward_error_mm", tolerances_mm),
            ("backward_px", "backward_error_px", tolerances_px),
        ):
            for tol in tols:
                hit = g[g[col] <= tol]
                rows.append(
                    {
                        "variant": name,
                        "error": kind,
                        "tolerance": tol,
                        "first_iteration": float(hit.iteration.min()) if len(hit) else np.nan,
                    }
                )
    return pd.DataFrame(rows)


def minimum_table(iterations: pd.DataFrame) -> pd.DataFrame:
    """Minimum forward and backward errors and their iterations, per variant."""
    rows = []
    for name, g in iterations.groupby("variant", sort=False):
        f, b = g.loc[g.forward_error_mm.idxmin()], g.loc[g.backward_error_px.idxmin()]
        rows.append(
            {
                "variant": name,
                "min_forward_error_mm": f.forward_error_mm,
                "at_iteration_fwd": int(f.iteration),
                "min_backward_error_px": b.backward_error_px,
                "at_iteration_bwd": int(b.iteration),
                "final_forward_error_mm": g.forward_error_mm.iloc[-1],
                "final_backward_error_px": g.backward_error_px.iloc[-1],
            }
        )
    return pd.DataFrame(rows)


def _band(clean: pd.Series) -> pd.Series:
    """The clean run's error band: 1.5 x its error + 0.25 mm (or px). ASSUMPTION: our definition."""
    return 1.5 * clean + 0.25


def outlier_table(iterations: pd.DataFrame, params: Params) -> pd.DataFrame:
    """The injected outlier: errors at its iteration, whether it was flagged, and when each variant is
    back within the band of its clean run (and stays there)."""
    k = params.outlier_iteration
    rows = []
    for name in VARIANTS:
        g = iterations[iterations.variant == name].set_index("iteration")
        c = iterations[iterations.variant == name + "_clean"].set_index("iteration")
        inside = (g.forward_error_mm <= _band(c.forward_error_mm)) & (
            g.backward_error_px <= _band(c.backward_error_px)
        )
        after = inside[inside.index >= k]
        bad = after[~after]
        back = int(bad.index.max() + 1) if len(bad) else k
        rows.append(
            {
                "variant": name,
                "outlier_iteration": k,
                "forward_error_mm": g.forward_error_mm[k],
                "backward_error_px": g.backward_error_px[k],
                "clean_forward_error_mm": c.forward_error_mm[k],
                "flagged": bool(g.outlier_flagged[k:].any()),
                "back_in_band_from_iteration": back if back <= g.index.max() else np.nan,
            }
        )
    return pd.DataFrame(rows)


def comparison_table(minimum: pd.DataFrame, outlier: pd.DataFrame) -> pd.DataFrame:
    """Ours (the paper's scheme, with the injected outlier) beside the paper's numbers."""
    m = minimum.set_index("variant").loc["paper"]
    o = outlier.set_index("variant").loc["paper"]
    rows = [
        ("minimum forward error (mm)", PUBLISHED["min_forward_error_mm"], m.min_forward_error_mm),
        ("iteration of the forward minimum", PUBLISHED["min_error_iteration"], m.at_iteration_fwd),
        ("minimum backward error (px)", PUBLISHED["min_backward_error_px"], m.min_backward_error_px),
        ("iteration of the backward minimum", PUBLISHED["min_error_iteration"], m.at_iteration_bwd),
        (
            "forward error at the outlier iteration (mm)",
            PUBLISHED["outlier_forward_error_mm"],
            o.forward_error_mm,
        ),
        (
            "backward error at the outlier iteration (px)",
            PUBLISHED["outlier_backward_error_px"],
            o.backward_error_px,
        ),
    ]
    return pd.DataFrame(rows, columns=["quantity", "paper", "ours"])


def summary(acq: Acquisition, dots: DotMeasurements, gt: GroundTruthPoint) -> dict:
    """The error sources of a session: stereo RMS (px), pixel noise (px), pivot RMS and probe scatter
    (mm), the probe's and the dot detector's errors against the truth, and the marker-pose noise."""
    tr = acq.truth
    uv_true = project_points(tr["T_left_grid_true"][:, :3, 3], STEREO_002.left) if tr else None
    d_corr = np.linalg.norm(dots.uv_left_px - uv_true, axis=1) if tr else np.nan
    d_cent = np.linalg.norm(dots.uv_left_centroid_px - uv_true, axis=1) if tr else np.nan
    return {
        "source": acq.source,
        "stereo_rms_px": acq.rig.rms_px,
        "sigma_px": dots.sigma_px,
        "pivot_rms_mm": gt.pivot_rms_mm,
        "probe_sd_mm": gt.probe_sd_mm,
        "probe_error_mm": float(np.linalg.norm(gt.p_tracker_dot_mm - tr["p_tracker_dot"])) if tr else np.nan,
        "dot_error_corrected_rms_px": float(np.sqrt(np.mean(d_corr**2))),
        "dot_error_centroid_rms_px": float(np.sqrt(np.mean(d_cent**2))),
        "marker_sigma_mm_rad": tracker_sigmas(acq) if tr else (np.nan, np.nan),
    }


# ---- the error sources' defaults and their sources (issue 15, item 4) ----------------------------------


def error_source_defaults(webcam_rms_px: tuple[float, float] | None = None) -> pd.DataFrame:
    """Each :class:`~.params.ErrorSources` field: its default, today's value (:meth:`ErrorSources.none`)
    and the default's source (the class docstring). ``webcam_rms_px`` (``(without the flagged views,
    with them)``, :func:`~.calibration.webcam_calibration_rms`) adds the recomputed calibration RMS that
    sets ``corner_sigma_px``."""
    d, z = ErrorSources(), ErrorSources.none()
    src = {
        "landing_mm": "the radius of the paper's 1 mm dot (2.1): the tip seen on the dot, not where on it",
        "landing_distribution": "uniform over that disc",
        "corner_sigma_px": "a real calibration of the same 640 x 480 webcam (bard-data), RMS / sqrt(2)",
        "sync_offset_s": "no source for the paper's rig: today's (0); PLUS: up to a few hundred ms",
        "sync_jitter_s": "one Polaris Spectra frame (60 Hz): the pose is the tracker's latest frame",
        "defocus_sigma_px": "no source: today's (0)",
        "specular_dn": "no source for the paper's lighting or paper: today's (0)",
        "specular_exponent": "ASSUMPTION: a broad lobe of glossy paper",
    }
    rows = [
        {"field": k, "default": getattr(d, k), "today": getattr(z, k), "source": v} for k, v in src.items()
    ]
    out = pd.DataFrame(rows)
    if webcam_rms_px is not None:
        good, every = webcam_rms_px
        out["recomputed"] = [
            f"bard-data RMS {good:.3f} px ({every:.3f} px with the flagged views)"
            if k == "corner_sigma_px"
            else ""
            for k in out.field
        ]
    return out


# ---- the paper's recovery after the outlier (paper section 4) ----------------------------------------

RECOVERY_SCHEMES = ("paper", "paper_restart", "paper_recovery", "endolab_robust")
"""The schemes :func:`recovery_table` compares: the paper literal (plain least squares), its recovery read
two ways (:data:`~.params.VARIANTS`) and endolab's robust scheme."""


def recovery_table(iterations: pd.DataFrame, outlier: pd.DataFrame, params: Params) -> pd.DataFrame:
    """How each scheme recovers after the injected outlier (paper section 4: the error "would fall into an
    acceptable range during the next few iterations", the minima "at the 8th iteration").

    Returns
    -------
    pandas.DataFrame
        One row per :data:`RECOVERY_SCHEMES` entry: the forward error (mm) one iteration before the
        outlier, at it, one and three iterations after; the minimum forward and backward errors and their
        iterations; the frames dropped (or flagged, endolab's) by the last iteration;
        ``back_in_band_from_iteration`` (:func:`outlier_table`) and ``recovers_within_3`` (back in band by
        three iterations after the outlier, the paper's 8th).
    """
    k = params.outlier_iteration
    o = outlier.set_index("variant")
    rows = []
    for name in RECOVERY_SCHEMES:
        g = iterations[iterations.variant == name].set_index("iteration")
        f, b = g.forward_error_mm, g.backward_error_px
        back = o.loc[name, "back_in_band_from_iteration"]
        rows.append(
            {
                "scheme": name,
                f"forward_mm_at_{k - 1}": f[k - 1],
                f"forward_mm_at_{k}": f[k],
                f"forward_mm_at_{k + 1}": f[k + 1],
                f"forward_mm_at_{k + 3}": f[k + 3],
                "min_forward_mm": f.min(),
                "at_iteration_fwd": int(f.idxmin()),
                "min_backward_px": b.min(),
                "at_iteration_bwd": int(b.idxmin()),
                "frames_dropped": int(g.n_flagged.iloc[-1]),
                "back_in_band_from_iteration": back,
                "recovers_within_3": bool(np.isfinite(back) and back <= k + 3),
            }
        )
    return pd.DataFrame(rows)


def jump_rule_table(iterations: pd.DataFrame, params: Params) -> pd.DataFrame:
    """The recovery's outlier rule beside the data: the largest rise of the forward error from one iteration
    to the next in the outlier-free plain least-squares run, the injected outlier's rise, and
    :data:`~.params.JUMP_FACTOR`."""

    def rises(name):
        f = iterations[iterations.variant == name].set_index("iteration").forward_error_mm
        return (f / f.shift(1)).dropna()

    k = params.outlier_iteration
    return pd.DataFrame(
        [
            {
                "jump_factor": JUMP_FACTOR,
                "largest_clean_rise": float(rises("paper_clean").max()),
                "outlier_rise": float(rises("paper")[k]),
            }
        ]
    )


# ---- the fidelity table (issue 15, item 5) ------------------------------------------------------------


def agreement_band(value: float) -> tuple[float, float]:
    """The values that agree with ``value`` by the fidelity rule: ``value / f .. value * f``,
    ``f`` = :data:`~endolab.experiments.fidelity.AGREEMENT_FACTOR`."""
    return float(value) / AGREEMENT_FACTOR, float(value) * AGREEMENT_FACTOR


def floor_mechanism(error_summary: pd.DataFrame) -> pd.Series:
    """The error-source setting reported as the mechanism of the paper's floor: among the settings whose
    mean minimum forward error agrees with the paper's (fidelity rule), the one with the fewest sources on,
    then the ratio nearest 1; if none agrees, the setting with the largest floor. Reported, never adopted."""
    ok = error_summary[error_summary.agrees_with_paper]
    if ok.empty:
        return error_summary.loc[error_summary.min_forward_mm.idxmax()]
    key = ok.assign(dist=np.abs(np.log(ok.ratio_to_paper))).sort_values(["n_sources", "dist"], kind="stable")
    return key.iloc[0]
