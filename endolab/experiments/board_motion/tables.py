"""Paper 001's tables from the results: the trials' summary and the one-sided t-tests (Fig. 6a),
acquisition times (Fig. 6b), the corners, the mechanism (Fig. 4), the real data, the layouts, the solver
sets, the real scopes' mountings and the mounting sweep reduced. The paper's conclusions judged on these
tables are in :mod:`.findings`; one trial of the sweeps beyond the paper (poses, distance) is in
:mod:`.study`.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd
from scipy import stats

from ... import se3
from ...camera import project_points
from ...errors import DegenerateInputError, InputError
from ...io.datasets import load_niftk_handeye, load_viking_handeye
from ...sim.trackers import OpticalTracker
from .calibration import solve_poses, solver_methods, solver_mount_deg
from .params import (
    METHODS,
    SIMULATED_MOUNT_DEG,
    SOLVER_SETS,
    Params,
    build_layout,
    make_tracker,
    relative_views,
    true_camera,
)
from .simulation import (
    Protocol,
    detect_corners,
    render_view,
)

# --------------------------------------------------------------------------------------------------
# the trials: their summary and the one-sided t-tests (Fig. 6a)


def one_sided_ttest(a, b, *, alpha: float = 0.05, paired: bool = False) -> dict:
    """One-sided t-test of H1 ``mean(a) < mean(b)``.

    Unpaired: Welch's test (unequal variances); paired: the t-test of ``a - b``. Returns t, the
    degrees of freedom, the one-sided p value and whether it is below ``alpha``.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if paired:
        r = stats.ttest_rel(a, b, alternative="less")
        dof = len(a) - 1
    else:
        r = stats.ttest_ind(a, b, equal_var=False, alternative="less")
        va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
        dof = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    return {
        "t": float(r.statistic),
        "dof": float(dof),
        "p_one_sided": float(r.pvalue),
        "significant": bool(r.pvalue < alpha),
        "test": "paired" if paired else "Welch",
    }


def summary_table(trials: pd.DataFrame) -> pd.DataFrame:
    """Mean, standard deviation and maximum of Eq. 11 and of the X errors per layout and method."""
    g = trials.groupby(["solver", "layout", "method"], sort=False)
    out = g.agg(
        eq11_mean_px=("eq11_px", "mean"),
        eq11_std_px=("eq11_px", "std"),
        eq11_max_px=("eq11_px", "max"),
        X_rot_err_mean_deg=("X_rot_err_deg", "mean"),
        X_trans_err_mean_mm=("X_trans_err_mm", "mean"),
        n_trials=("eq11_px", "count"),
    )
    return out.reset_index()


def ttest_table(trials: pd.DataFrame, alpha: float = 0.05, column: str = "eq11_px") -> pd.DataFrame:
    """AX = BYC against each moving-the-endoscope method, per layout (one-sided Welch at ``alpha``)."""
    rows = []
    for (solver, name), d in trials.groupby(["solver", "layout"], sort=False):
        byc = d.loc[d.method == "AX=BYC", column].dropna().to_numpy()
        for other in ("AX=XB", "AX=YB"):
            o = d.loc[d.method == other, column].dropna().to_numpy()
            if min(len(byc), len(o)) < 2:
                r = {"t": np.nan, "dof": np.nan, "p_one_sided": np.nan, "significant": False, "test": "Welch"}
            else:
                r = one_sided_ttest(byc, o, alpha=alpha)
            rows.append({"solver": solver, "layout": name, "H1": f"AX=BYC < {other}", "score": column, **r})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------------
# acquisition times (Fig. 6b) and the corners


def acquisition_time_table(protocol: Protocol) -> pd.DataFrame:
    """Time to acquire each trial's poses (Fig. 6b), from the capture times of the protocol.

    For a recorded protocol the capture times are the host timestamps of the session (the recorder's
    clock runs on the emulator's virtual clock), for a simulated one the script's; either way they are
    the motion script's times (module docstring), not a person's.

    Returns
    -------
    pandas.DataFrame
        Per (layout, motion, trial >= 0): ``n_images``, ``time_s`` (start to the last image),
        ``per_pose_s``, ``n_abandoned`` (poses visited but not tracked) and the source.
    """
    rows = []
    for (name, motion, trial), t in protocol.times_s.items():
        if trial < 0:
            continue
        rows.append(
            {
                "layout": name,
                "motion": motion,
                "trial": trial,
                "n_images": len(t),
                "time_s": float(t[-1]),
                "per_pose_s": float(t[-1] / len(t)),
                "n_abandoned": protocol.losses[(name, motion, trial)]["abandoned_not_tracked"],
                "source": protocol.source,
            }
        )
    return pd.DataFrame(rows).sort_values(["layout", "motion", "trial"], ignore_index=True)


def pose_time_table(protocol: Protocol) -> pd.DataFrame:
    """Per image: the time since the previous one (the first: since the start), s."""
    rows = []
    for (name, motion, trial), t in protocol.times_s.items():
        if trial < 0:
            continue
        dt = np.diff(np.r_[0.0, t])
        rows += [
            {
                "layout": name,
                "motion": motion,
                "trial": trial,
                "pose": i,
                "t_s": float(t[i]),
                "dt_s": float(dt[i]),
            }
            for i in range(len(t))
        ]
    return pd.DataFrame(rows)


_CORNER_ERROR_COLUMNS = (
    "layout",
    "motion",
    "n_views",
    "n_corners",
    "corners_missing",
    "rms_per_axis_px",
    "bias_u_px",
    "bias_v_px",
    "max_px",
    "n_views_not_detected",
    "corners",
)


def corner_error_table(protocol: Protocol) -> pd.DataFrame:
    """The corners against the truth: RMS per axis, bias and maximum (px), per layout and motion.

    Compares each acquisition's corners with the projection of the 20 board points at the true
    ``T_cam_grid`` through the true camera: for projected corners this returns the assumed noise;
    for rendered and detected corners it measures the renderer-plus-detector chain. No rows for a protocol
    without truth (live).
    """
    P = protocol.params.board.points_grid
    cam = true_camera()
    rows = []
    for (name, motion, trial), acq in protocol.acquisitions.items():
        if not len(acq) or not np.isfinite(acq.T_cam_grid_true).all():
            continue
        true = np.array([project_points(se3.transform_points(V, P), cam) for V in acq.T_cam_grid_true])
        e = (acq.uv - true).reshape(-1, 2)
        rows.append({"layout": name, "motion": motion, "trial": trial, "e": e[np.isfinite(e).all(1)]})
    if not rows:
        return pd.DataFrame(columns=list(_CORNER_ERROR_COLUMNS))
    out = []
    for (name, motion), d in pd.DataFrame(rows).groupby(["layout", "motion"], sort=False):
        e = np.concatenate(list(d["e"]))
        lost = sum(protocol.losses[(name, motion, k)]["lost_not_detected"] for k in d["trial"])
        n_views = sum(len(protocol.acquisitions[(name, motion, k)]) for k in d["trial"])
        out.append(
            {
                "layout": name,
                "motion": motion,
                "n_views": n_views,
                "n_corners": len(e),
                "corners_missing": n_views * len(P) - len(e),
                "rms_per_axis_px": float(np.sqrt(np.mean(e**2))),
                "bias_u_px": float(e[:, 0].mean()),
                "bias_v_px": float(e[:, 1].mean()),
                "max_px": float(np.abs(e).max()),
                "n_views_not_detected": int(lost),
                "corners": protocol.params.corners
                if protocol.source == "simulate"
                else "rendered (recorded)",
            }
        )
    return pd.DataFrame(out)


def corner_comparison_table(rendered: pd.DataFrame, projected: pd.DataFrame) -> pd.DataFrame:
    """The same trials scored with rendered and with projected corners, side by side.

    Trials with the same (layout, trial) index have the same script, tracker measurements and
    tremor in both runs (:func:`layout_protocol`); only the corners (and the camera calibrated from
    them) differ. Paired differences per (solver, layout, method), mean over the common trials.
    """
    keys = ["solver", "layout", "method", "trial"]
    cols = ["eq11_px", "X_rot_err_deg", "X_trans_err_mm"]
    m = rendered[keys + cols].merge(projected[keys + cols], on=keys, suffixes=("_rendered", "_projected"))
    g = m.groupby(["solver", "layout", "method"], sort=False)
    out = g.agg(
        n_trials=("trial", "count"),
        **{f"{c}_{s}": (f"{c}_{s}", "mean") for c in cols for s in ("rendered", "projected")},
    ).reset_index()
    out["eq11_rendered_minus_projected_px"] = out["eq11_px_rendered"] - out["eq11_px_projected"]
    return out


def corner_timing(params: Params, n_views: int = 10) -> pd.DataFrame:
    """Measured time per view (ms) of each corner model on this machine: project, render, detect.

    Not a benchmark (one run, whatever else the machine is doing); it decides how many views full
    mode can afford to render.
    """
    rng = np.random.default_rng([params.seed, 13])
    V = relative_views(params, rng, n_views)
    P = params.board.points_grid
    t0 = time.perf_counter()
    for T in V:
        project_points(se3.transform_points(T, P), true_camera())
    t1 = time.perf_counter()
    images = [render_view(params, T, np.random.default_rng(i)) for i, T in enumerate(V)]
    t2 = time.perf_counter()
    found = sum(detect_corners(params, im) is not None for im in images)
    t3 = time.perf_counter()
    ms = 1e3 / n_views
    return pd.DataFrame(
        [
            {"step": "project 20 corners", "ms_per_view": (t1 - t0) * ms, "views": n_views, "detected": ""},
            {"step": "render 720 x 576", "ms_per_view": (t2 - t1) * ms, "views": n_views, "detected": ""},
            {
                "step": "detect (SB seed, growth)",
                "ms_per_view": (t3 - t2) * ms,
                "views": n_views,
                "detected": found,
            },
        ]
    )


# --------------------------------------------------------------------------------------------------
# the mechanism (Fig. 4) and the real data


def movement_table(params: Params, tracker: OpticalTracker | None = None) -> pd.DataFrame:
    """Fig. 4: how far each marker travels, and the tracker's error envelope where it goes.

    For 30 poses of each motion in each layout: the RMS distance of the moving marker from its mean
    position (mm), its depth range (mm), and the RMS of the tracker's systematic-error envelope at its
    spheres (mm); plus the tip error expected from an orientation error: lever arm x angle.
    """
    tracker = make_tracker(params) if tracker is None else tracker
    rows = []
    for li, name in enumerate(params.layouts):
        lay = build_layout(params, name)
        rng = np.random.default_rng([params.seed, li, 999])
        V = relative_views(params, rng, params.n_poses)
        X, Y = lay.T_scope_cam, lay.T_gridmarker_grid
        for motion in ("endoscope", "board"):
            if motion == "endoscope":
                T = lay.T_tracker_grid0 @ se3.inv(V) @ se3.inv(X)
                tool = lay.scope_tool
                # marker to the pattern centre at the nominal pose
                p_centre = se3.transform_points(lay.T_tracker_grid0, params.board.points_grid.mean(0))
                lever = float(np.linalg.norm(p_centre - (lay.T_tracker_cam0 @ se3.inv(X))[:3, 3]))
            else:
                T = lay.T_tracker_cam0 @ V @ se3.inv(Y)
                tool, lever = lay.board_tool, float(params.board_marker_offset_mm)
            p = T[:, :3, 3]
            spheres = np.einsum("nij,kj->nki", T[:, :3, :3], tool.p_tool_markers) + p[:, None]
            env = tracker.systematic_envelope_rms_mm(spheres.reshape(-1, 3))
            rows.append(
                {
                    "layout": name,
                    "motion": motion,
                    "marker": tool.name,
                    "marker_rms_travel_mm": float(np.sqrt(np.mean(np.sum((p - p.mean(0)) ** 2, 1)))),
                    "marker_depth_min_mm": float(-p[:, 2].max()),
                    "marker_depth_max_mm": float(-p[:, 2].min()),
                    "tracker_error_envelope_rms_mm": float(np.sqrt(np.mean(env**2))),
                    "lever_marker_to_target_mm": lever,
                    "tip_error_per_0.1deg_mm": lever * math.radians(0.1),
                }
            )
    return pd.DataFrame(rows)


def _consistency(X, Y, A, B, C) -> tuple[np.ndarray, np.ndarray]:
    """Per-view (trans mm, rot deg) of the predicted ``X^-1 A^-1 B Y`` (or ``X^-1 A^-1 Y``) vs C."""
    pred = se3.inv(X) @ se3.inv(A) @ (Y if B is None else B @ Y)
    return se3.trans_err_mm(pred, C), se3.rot_err_deg(pred, C)


def real_data_table(params: Params | None = None) -> pd.DataFrame:
    """Viking (all three) and NifTK (AX = XB, AX = YB) solved, with pose-consistency residuals.

    In-sample: solved on all views, residual of each view. Leave-one-out: each view's residual when it
    is left out of the solve. No image points of held-out views ship with these sets, so Eq. 11
    cannot be computed: these residuals are pose-level (mm, deg). For Viking the AX = YB residual uses
    the board marker's mean pose (the pattern moved or not: the data do not say which body moved).
    """

    params = Params() if params is None else params
    solvers = [sv for sv in params.solvers if sv in ("paper", "endolab")]  # no corners ship for ML
    sets = [("Viking", load_viking_handeye(), True)]
    sets += [(f"NifTK session {s}", load_niftk_handeye(s), False) for s in (0, 1)]
    rows = []
    for name, d, tracked in sets:
        A, C = d.T_tracker_scope, d.T_cam_grid
        B = d.T_tracker_gridmarker if tracked else None
        for solver, method in ((sv, m) for sv in solvers for m in METHODS):
            if method == "AX=BYC" and not tracked:
                continue
            base = {"data": name, "solver": solver, "method": method, "n_views": len(A)}
            try:
                X, Y = solve_poses(method, A, B, C, params, solver)
            except (InputError, DegenerateInputError) as exc:  # reported in the table, not hidden
                rows.append({**base, "error": str(exc)[:120]})
                continue
            t_in, r_in = _consistency(X, Y, A, B, C)
            loo_t, loo_r = [], []
            if len(A) >= 5:
                for i in range(len(A)):
                    keep = np.arange(len(A)) != i
                    try:
                        Xi, Yi = solve_poses(
                            method, A[keep], None if B is None else B[keep], C[keep], params, solver
                        )
                    except (InputError, DegenerateInputError):
                        continue
                    ti, ri = _consistency(
                        Xi, Yi, A[i : i + 1], None if B is None else B[i : i + 1], C[i : i + 1]
                    )
                    loo_t.append(float(ti[0]))
                    loo_r.append(float(ri[0]))
            ref = d.saved.get("T_scope_cam", d.saved.get("T_scope_cam/tsai"))
            rows.append(
                {
                    **base,
                    "error": "",
                    "residual_mean_mm": float(np.mean(t_in)),
                    "residual_mean_deg": float(np.mean(r_in)),
                    "loo_residual_mean_mm": float(np.mean(loo_t)) if loo_t else float("nan"),
                    "loo_residual_mean_deg": float(np.mean(loo_r)) if loo_r else float("nan"),
                    "X_vs_published_mm": float(se3.trans_err_mm(X, ref)) if ref is not None else float("nan"),
                    "X_vs_published_deg": float(se3.rot_err_deg(X, ref)) if ref is not None else float("nan"),
                    "eq11_px": float("nan"),
                }
            )
    return pd.DataFrame(rows)


def layout_table(params: Params) -> pd.DataFrame:
    """The layouts as placed: nominal depths of the board and of the scope marker (mm)."""
    rows = []
    for name in params.layouts:
        lay = build_layout(params, name)
        rows.append(
            {
                "layout": name,
                "description": lay.description,
                "board_marker_depth_mm": lay.board_depth_mm,
                "scope_marker_depth_mm": lay.scope_marker_depth_mm,
                "board_marker_offset_mm": params.board_marker_offset_mm,
            }
        )
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------------
# the layouts, the solver sets and the marker's mounting


def real_mounting_table() -> pd.DataFrame:
    """The rotation angle of ``T_scope_cam`` of the real tracked scopes endolab ships (deg).

    The angle Tsai-Lenz's parametrisation depends on (singular at 180 deg); ``Params.scope_mount_deg``
    takes the Viking laparoscope's, the scope :data:`~endolab.sim.endoscopes.FORWARD_0`'s camera and
    lever arm come from. Each row: ``data``, ``calibration`` (the saved result), ``X_rotation_deg``,
    ``X_translation_mm`` (the camera's distance from its marker).
    """
    rows = []
    sets = [("Viking (scikit-surgerycalibration)", load_viking_handeye())]
    sets += [(f"NifTK session {k} (UCL MPHY0026)", load_niftk_handeye(k)) for k in (0, 1)]
    for name, d in sets:
        for key, T in d.saved.items():
            T = np.asarray(T, float)
            if not key.startswith("T_scope_cam") or T.shape != (4, 4):
                continue
            rows.append(
                {
                    "data": name,
                    "calibration": key,
                    "X_rotation_deg": float(np.degrees(np.linalg.norm(se3.log_so3(T[:3, :3])))),
                    "X_translation_mm": float(np.linalg.norm(T[:3, 3])),
                }
            )
    return pd.DataFrame(rows)


def mounting_table(rows: pd.DataFrame) -> pd.DataFrame:
    """The mounting sweep (:func:`~.calibration.score_mountings`' rows) per (layout, mounting, closed form).

    Returns
    -------
    pandas.DataFrame
        Layouts and closed forms in the rows' order, mountings ascending: ``X_rot_err_mean_deg``,
        ``X_rot_err_max_deg``, ``X_trans_err_mean_mm``, ``eq11_mean_px``, ``eq11_max_px``, ``n_trials``
        (solves that succeeded): what ``plot_mounting_sweep``, :func:`reading_table` and
        :func:`mounting_marks`' figure take.
    """
    need = [
        "layout",
        "scope_mount_deg",
        "method",
        "closed_form",
        "eq11_px",
        "X_rot_err_deg",
        "X_trans_err_mm",
    ]
    missing = [c for c in need if c not in rows]
    if missing:
        raise InputError(f"mounting_table needs score_mountings' rows; these lack {missing}")
    t = rows.sort_values("scope_mount_deg", kind="stable")
    t = t.assign(_layout=t.layout.map({n: i for i, n in enumerate(dict.fromkeys(rows.layout))}))
    t = t.sort_values(["_layout", "scope_mount_deg"], kind="stable")
    g = t.groupby(["layout", "scope_mount_deg", "method", "closed_form"], sort=False)
    out = g.agg(
        X_rot_err_mean_deg=("X_rot_err_deg", "mean"),
        X_rot_err_max_deg=("X_rot_err_deg", "max"),
        X_trans_err_mean_mm=("X_trans_err_mm", "mean"),
        eq11_mean_px=("eq11_px", "mean"),
        eq11_max_px=("eq11_px", "max"),
        n_trials=("eq11_px", "count"),
    )
    return out.reset_index()


def solver_sets_table(params: Params | None = None) -> pd.DataFrame:
    """The solver sets of ``params.solvers``: each formulation's closed form and the mounting it is
    scored at (deg), with :data:`~.params.SOLVER_SETS`' description (the tables' ``solver`` column)."""
    params = Params() if params is None else params
    rows = []
    for sv in params.solvers:
        forms = solver_methods(params, sv)
        rows.append(
            {
                "solver": sv,
                **{m: f + (" + ML" if sv == "ml" else "") for m, f in zip(METHODS, forms, strict=True)},
                "scope_mount_deg": solver_mount_deg(params, sv),
                "what": SOLVER_SETS[sv],
            }
        )
    return pd.DataFrame(rows)


def mounting_marks(params: Params | None = None) -> dict:
    """``{label: angle_deg}`` for the mounting sweep's figure: this run's mounting, the simulator's own,
    and the mean of the NifTK laparoscope's saved Tsai calibrations (:func:`real_mounting_table`)."""
    params = Params() if params is None else params
    real = real_mounting_table()
    niftk = real[real.data.str.startswith("NifTK") & (real.calibration == "T_scope_cam/tsai")]
    return {
        f"this run's mounting, {params.scope_mount_deg:g}° (Viking laparoscope)": params.scope_mount_deg,
        "the simulator's Rx(180°)": SIMULATED_MOUNT_DEG,
        f"NifTK laparoscope, {niftk.X_rotation_deg.mean():.0f}°": float(niftk.X_rotation_deg.mean()),
    }
