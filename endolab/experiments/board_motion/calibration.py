"""Paper 001's calibrations on observations: the camera's intrinsics by Zhang from the board's views
(:func:`calibrate_intrinsics`, :func:`pixel_sigma_from`), the three formulations with each solver set
(:func:`solve_method`: AX = XB, AX = YB, AX = BYC; the paper's solvers, endolab's closed forms, ML), and
every trial of a protocol solved and scored by Eq. 10/11 (:func:`score_trials`, :func:`run_trials`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

from ... import se3
from ...camera import CameraModel
from ...errors import ConvergenceError, DegenerateInputError, InputError
from ...sim.trackers import (
    GENERIC_4_MARKER_TOOL,
    GENERIC_SCOPE_TOOL,
    POLARIS_SPECTRA,
    OpticalTracker,
    OpticalTrackerSpec,
    ToolGeometry,
)
from ...solvers import (
    CornerObservations,
    PoseNoise,
    calibrate_camera,
    solve_axbyc,
    solve_hand_eye,
    solve_robot_world,
)
from ...solvers.bounds import axbyc_bound, hand_eye_bound
from ...solvers.handeye_model import MIN_AXIS_SPREAD_DEG, MIN_ROTATION_DEG, check_diversity
from .equations import eq10_project, eq11_error_px
from .params import (
    EVAL_TRIAL,
    METHODS,
    MOTION_OF,
    MOTIONS,
    MOUNT_OF_SOLVERS,
    MOUNT_SWEEP_FORMS,
    SOLVERS,
    Layout,
    Params,
    build_layout,
    mount_relabelling,
    mounted_T_scope_cam,
)
from .simulation import Acquisition, Protocol, intrinsic_views, progress_bar, simulate_protocol, usable_views

# --------------------------------------------------------------------------------------------------
# the camera calibration (paper 2.4, 3)


def corner_observations(params: Params, uv: np.ndarray, camera: CameraModel, sigma_px: float):
    """:class:`~endolab.solvers.CornerObservations` of the corners found in each view."""
    P = params.board.points_grid
    found = np.isfinite(uv).all(-1)
    return CornerObservations(
        [P[f] for f in found], [u[f] for u, f in zip(uv, found, strict=True)], camera, float(sigma_px)
    )


def calibrate_views(params: Params, uv: np.ndarray):
    """Zhang's camera calibration (a CameraCalibration) from the corners of the usable views.

    Parameters
    ----------
    params : Params
    uv : numpy.ndarray, shape (V, K, 2)
        Corners of the calibration views, px (NaN: not found; views with fewer than 12 are left out).
    """
    ok = usable_views(uv)
    if ok.sum() < 3:
        raise DegenerateInputError(
            f"only {int(ok.sum())} of {len(uv)} calibration views were detected; need >= 3"
        )
    P = params.board.points_grid
    found = np.isfinite(uv[ok]).all(-1)
    return calibrate_camera(
        [P[f] for f in found], [u[f] for u, f in zip(uv[ok], found, strict=True)], tuple(params.image_size)
    )


def calibrate_intrinsics(params: Params, rng: np.random.Generator | None = None):
    """Zhang on ``n_intrinsic_views`` views (paper 2.4), corners per ``params.corners``.

    Returns
    -------
    CameraCalibration
    """
    return calibrate_views(params, intrinsic_views(params, rng)[1])


def pixel_sigma_from(calibration) -> float:
    """Per-coordinate corner noise (px) implied by a Zhang calibration's RMS, as a user would estimate it.

    ``rms_px`` is the RMS image distance over all points; per coordinate that is ``rms / sqrt(2)``,
    corrected for the degrees of freedom the calibration fitted (9 intrinsics and 6 per view).
    """
    n_obs = 2 * int(calibration.n_points)
    n_par = 4 + len(calibration.camera.dist) + 6 * len(calibration.T_cam_grid)
    if n_obs <= n_par:
        raise DegenerateInputError(f"the calibration has {n_obs} coordinates for {n_par} parameters")
    return float(calibration.rms_px / math.sqrt(2.0) * math.sqrt(n_obs / (n_obs - n_par)))


# --------------------------------------------------------------------------------------------------
# the three formulations, solved and scored


def solver_methods(params: Params, solver: str) -> tuple[str, str, str]:
    """The AX = XB, AX = YB and AX = BYC methods of a solver set (:data:`SOLVERS`, :data:`SOLVER_SETS`).

    An AX = YB method ``"paper001"`` is paper 001's Eq. 2-7 as printed (:func:`paper_axyb`); the
    others are :func:`~endolab.solvers.solve_robot_world`'s (``"li"``: Li et al.'s system set up as
    OpenCV does, the camera pose on the left).
    """
    if solver == "paper":
        return params.axxb_method, params.axyb_method, params.axbyc_method
    if solver == "rxpi-li":
        return params.axxb_method, "li", params.axbyc_method
    if solver in ("endolab", "ml"):
        return "kronecker", "kronecker", "rotation-first"
    raise InputError(f"solver must be one of {SOLVERS}; got {solver!r}")


def solver_mount_deg(params: Params, solver: str) -> float:
    """The mounting (deg, :func:`~.params.mount_relabelling`) a solver set is scored at."""
    if solver not in SOLVERS:
        raise InputError(f"solver must be one of {SOLVERS}; got {solver!r}")
    return float(MOUNT_OF_SOLVERS.get(solver, params.scope_mount_deg))


def mounted(acq: Acquisition, P: np.ndarray) -> Acquisition:
    """The acquisition with the scope marker's poses in the marker frame of the relabelling ``P``.

    ``T_tracker_mounted = T_tracker_scope P`` (measured and true); the board's poses and the corners do
    not change. ``P`` the identity (the simulated mounting) returns ``acq`` itself.
    """
    if np.array_equal(P, np.eye(4)):
        return acq
    return dataclasses.replace(
        acq, T_tracker_scope=acq.T_tracker_scope @ P, T_tracker_scope_true=acq.T_tracker_scope_true @ P
    )


def mounted_tool(tool: ToolGeometry, P: np.ndarray) -> ToolGeometry:
    """The same spheres in the marker frame of the relabelling ``P``: ``p' = inv(P) p`` (tool frame)."""
    if np.array_equal(P, np.eye(4)):
        return tool
    R = P[:3, :3]
    return ToolGeometry(tool.name, tool.p_tool_markers @ R, tool.normal_tool @ R, tool.note)


def paper_axyb(T_tracker_scope, T_cam_grid) -> tuple[np.ndarray, np.ndarray]:
    """AX = YB by paper 001's Eq. 2-7 as printed: ``(X = T_scope_cam, T_tracker_grid)``.

    Sect. 2.1 defines AX = YB with ``A`` "defined by the pose data from OTS" and ``B`` "by the
    traditional camera calibration", and Sect. 2.3 solves ``D X = Y C`` (``D`` from the tracker) by
    Eq. 2-7, "the previous methods to solve the AX = YB equation": the tracker pose on the left. That is
    :func:`~endolab.solvers.solve_axbyc`'s literal Eq. 7-9 (``method="paper001"``) with the board
    marker replaced by the tracker (``B = I``, so ``D = A`` and ``Y = T_tracker_grid``). Li et al.'s
    own set-up, which OpenCV follows, puts the camera pose on the left instead
    (``solve_robot_world(method="li")``); the paper's text supports this one.
    """
    A = np.asarray(T_tracker_scope, float)
    # solve_robot_world's check of the moving side (solve_axbyc would name inv(B) A, here A itself)
    check_diversity(A[:, :3, :3], "T_tracker_scope", MIN_ROTATION_DEG, MIN_AXIS_SPREAD_DEG)
    r = solve_axbyc(A, np.broadcast_to(np.eye(4), A.shape), T_cam_grid, method="paper001", refine=False)
    return r.T_scope_cam, r.T_gridmarker_grid


def tracker_pose_noise(
    tool: ToolGeometry, T_tracker_tool, spec: OpticalTrackerSpec = POLARIS_SPECTRA
) -> PoseNoise:
    """Pose noise of a rigid marker fit, as a user would model it from the data sheet (per pose).

    Each sphere is taken as measured with white, isotropic error of the data sheet's RMS
    (``sqrt(accuracy^2 + jitter^2) / sqrt(3)`` per axis, mm); the least-squares fit of the tool's
    spheres then has, to first order, the covariance ``sigma^2 (sum_k J_k^T J_k)^-1`` with
    ``J_k = [-R [p_k]x, I]`` for the perturbation ``R_meas = R exp(w)`` (w in the tool frame, rad),
    ``t_meas = t + rho`` (mm, tracker frame) of :class:`~endolab.solvers.PoseNoise`.

    Parameters
    ----------
    tool : ToolGeometry
        The spheres (tool frame, mm).
    T_tracker_tool : array_like, shape (N, 4, 4)
        The (measured) poses, mm: the translation covariance turns with the tool.
    spec : OpticalTrackerSpec

    Returns
    -------
    PoseNoise
        One (6, 6) covariance per pose.
    """
    T = np.asarray(T_tracker_tool, float)
    T = T[None] if T.ndim == 2 else T
    sigma = math.sqrt(spec.accuracy_rms_mm**2 + spec.jitter_rms_mm**2) / math.sqrt(3.0)
    P = np.asarray(tool.p_tool_markers, float)
    cov = np.empty((len(T), 6, 6))
    for i, Ti in enumerate(T):
        R = Ti[:3, :3]
        J = np.concatenate([np.hstack([-R @ se3.hat(p), np.eye(3)]) for p in P])
        cov[i] = sigma**2 * np.linalg.inv(J.T @ J)
    return PoseNoise(covariance=0.5 * (cov + np.swapaxes(cov, 1, 2)))


def solve_method(
    method: str,
    acq: Acquisition,
    params: Params,
    solver: str = "paper",
    *,
    camera: CameraModel | None = None,
    pixel_sigma_px: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(X = T_scope_cam, Y = T_gridmarker_grid)`` of one formulation on one acquisition.

    AX = XB: Tsai (``params.axxb_method``), then ``Y = mean_i inv(B_i) A_i X inv(C_i)``. AX = YB:
    Eq. 2-7 with the tracker pose on the left (``params.axyb_method``, :func:`paper_axyb`; Li's
    camera-left set-up for the ``"rxpi-li"`` set), then ``Y = inv(mean_i B_i) T_tracker_grid``. AX = BYC:
    the paper's Eq. 7-9 (``params.axbyc_method``), which gives Y itself. The poses are taken in the
    marker frame they come in (:func:`mounted` relabels them). ``solver="endolab"`` swaps in the
    unit-independent closed forms; ``solver="ml"`` refines those by maximum likelihood on the raw
    tracked poses (:func:`tracker_pose_noise`) and corners (``camera`` and ``pixel_sigma_px``, default
    ``params.corner_noise_px``, are then required).
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}; got {method!r}")
    closed_form = solver_methods(params, solver)[METHODS.index(method)]
    ml = {}
    if solver == "ml":
        if camera is None:
            raise InputError("solver 'ml' refines on the corners: pass camera= (the calibrated CameraModel)")
        sigma = params.corner_noise_px if pixel_sigma_px is None else pixel_sigma_px
        if not sigma > 0:
            raise InputError(f"solver 'ml' needs pixel_sigma_px > 0 (the corner noise, px); got {sigma!r}")
        corners = corner_observations(params, acq.uv, camera, float(sigma))
        scope_tool = mounted_tool(GENERIC_SCOPE_TOOL, mount_relabelling(solver_mount_deg(params, solver)))
        ml = {"corners": corners, "tracker_noise": tracker_pose_noise(scope_tool, acq.T_tracker_scope)}
        if method == "AX=BYC":
            ml["gridmarker_noise"] = tracker_pose_noise(GENERIC_4_MARKER_TOOL, acq.T_tracker_gridmarker)
    return solve_formulation(method, closed_form, acq, ml)


def solve_formulation(
    method: str, closed_form: str, acq: Acquisition, ml: dict | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``(X = T_scope_cam, Y = T_gridmarker_grid)`` of one formulation by one named closed form.

    Parameters
    ----------
    method : {"AX=XB", "AX=YB", "AX=BYC"}
    closed_form : str
        :func:`~endolab.solvers.solve_hand_eye`'s method (AX = XB), ``"paper001"`` (:func:`paper_axyb`)
        or :func:`~endolab.solvers.solve_robot_world`'s (AX = YB), :func:`~endolab.solvers.solve_axbyc`'s
        (AX = BYC).
    acq : Acquisition
        In the marker frame X is wanted in (:func:`mounted`).
    ml : dict, optional
        The maximum-likelihood refinement's ``corners``, ``tracker_noise`` (and for AX = BYC
        ``gridmarker_noise``); None or empty: the closed form alone.
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}; got {method!r}")
    A, B, C = acq.T_tracker_scope, acq.T_tracker_gridmarker, acq.T_cam_grid
    ml = {**ml, "refine": True} if ml else {}
    if method == "AX=XB":
        X = (
            solve_hand_eye(A, C, method=closed_form, **ml).T_scope_cam
            if ml
            else solve_hand_eye(A, C, method=closed_form, refine=False).T_scope_cam
        )
        Y = se3.average_transforms(se3.inv(B) @ A @ X @ C)
    elif method == "AX=YB":
        ml.pop("gridmarker_noise", None)
        X, T_tg = _solve_axyb(closed_form, A, C, ml)
        Y = se3.inv(se3.average_transforms(B)) @ T_tg
    else:
        if ml:
            r = solve_axbyc(A, B, C, method=closed_form, **ml)
        else:
            r = solve_axbyc(A, B, C, method=closed_form, refine=False)
        X, Y = r.T_scope_cam, r.T_gridmarker_grid
    return X, Y


def _solve_axyb(method: str, A, C, ml: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(X, T_tracker_grid)`` of AX = YB by ``method`` (``"paper001"``: :func:`paper_axyb`)."""
    if method == "paper001":
        if ml:
            raise InputError("AX=YB 'paper001' (Eq. 2-7) is a closed form; ML starts from 'kronecker'")
        return paper_axyb(A, C)
    r = (
        solve_robot_world(A, C, method=method, **ml)
        if ml
        else solve_robot_world(A, C, method=method, refine=False)
    )
    return r.T_scope_cam, r.T_tracker_grid


def solve_poses(method: str, A, B, C, params: Params, solver: str) -> tuple[np.ndarray, np.ndarray]:
    """``(X = T_scope_cam, Y)`` of one formulation from poses alone, closed form (data without corners).

    ``A = T_tracker_scope``, ``C = T_cam_grid`` (N, 4, 4) and the board marker's ``B =
    T_tracker_gridmarker``, or None when the pattern carries no marker: then Y is ``T_tracker_grid``
    (AX = BYC needs B). AX = XB derives ``Y`` from ``mean_i A_i X C_i``, AX = YB from its
    ``T_tracker_grid`` through the board marker's mean pose.
    """
    m_xb, m_yb, m_byc = solver_methods(params, solver)
    if method == "AX=XB":
        X = solve_hand_eye(A, C, method=m_xb, refine=False).T_scope_cam
        Yt = se3.average_transforms(A @ X @ C)
        return X, (Yt if B is None else se3.average_transforms(se3.inv(B) @ Yt[None]))
    if method == "AX=YB":
        X, T_tg = _solve_axyb(m_yb, A, C, {})
        return X, (T_tg if B is None else se3.inv(se3.average_transforms(B)) @ T_tg)
    r = solve_axbyc(A, B, C, method=m_byc, refine=False)
    return r.T_scope_cam, r.T_gridmarker_grid


def x_bound(
    method: str,
    T_tracker_scope_true,
    T_tracker_gridmarker_true,
    layout: Layout,
    corners: CornerObservations,
    *,
    scope_noise: PoseNoise,
    gridmarker_noise: PoseNoise | None = None,
):
    """The Cramer-Rao bound of X (:mod:`endolab.solvers.bounds`) of one formulation on the true poses.

    AX = BYC: :func:`~endolab.solvers.bounds.axbyc_bound` with both markers' noise; AX = XB and AX = YB:
    :func:`~endolab.solvers.bounds.hand_eye_bound`, the grid fixed at the board marker's first pose.
    An efficient estimator's RMS error would reach it.
    """
    if method == "AX=BYC":
        return axbyc_bound(
            T_tracker_scope_true,
            T_tracker_gridmarker_true,
            layout.T_scope_cam,
            layout.T_gridmarker_grid,
            tracker_noise=scope_noise,
            gridmarker_noise=gridmarker_noise,
            corners=corners,
        )
    T_tg = T_tracker_gridmarker_true[0] @ layout.T_gridmarker_grid
    return hand_eye_bound(
        T_tracker_scope_true, layout.T_scope_cam, T_tg, tracker_noise=scope_noise, corners=corners
    )


def score_trials(
    params: Params,
    protocol: Protocol,
    camera: CameraModel,
    *,
    pixel_sigma_px: float | None = None,
    progress: bool = False,
    solutions: dict | None = None,
) -> pd.DataFrame:
    """Every trial of every layout, solver set and method of a protocol: one row each (Fig. 6a's data).

    Each method solves the trial's acquisition of its own motion and is scored by Eq. 10/11 on both
    evaluation sets (``eq11_px`` on its own motion's); X and Y are compared with the truth (NaN for a
    live protocol, ``protocol.source == "live"``, which has none). A solve that fails (a degenerate set,
    an ML that does not converge) gives a row with NaN errors and the reason in ``error``.
    ``solutions``, if given, receives ``(layout, trial, solver, method) -> (X, Y)``: ``T_scope_cam`` and
    ``T_gridmarker_grid`` (mm) in the marker frame of the solver's mounting.
    """
    rows = []
    keys = [
        (name, trial) for name in params.layouts for trial in protocol.trials(name) if trial < params.n_trials
    ]
    bar = progress_bar(progress, "paper 001 trials")
    for name, trial in keys if bar is None else bar(keys):
        lay = build_layout(params, name)
        for solver in params.solvers:
            mount = solver_mount_deg(params, solver)
            T_mount = mount_relabelling(mount)
            X_true = None if protocol.source == "live" else mounted_T_scope_cam(lay, T_mount)
            ev = {m: mounted(protocol.acquisitions[(name, m, EVAL_TRIAL)], T_mount) for m in MOTIONS}
            for method in METHODS:
                own = MOTION_OF[method]
                cal = mounted(protocol.acquisitions[(name, own, trial)], T_mount)
                row = {
                    "layout": name,
                    "trial": trial,
                    "solver": solver,
                    "method": method,
                    "motion": own,
                    "source": protocol.source,
                    "n_poses_used": len(cal),
                    "scope_mount_deg": mount,
                    "error": "",
                }
                try:
                    X, Y = solve_method(
                        method, cal, params, solver, camera=camera, pixel_sigma_px=pixel_sigma_px
                    )
                except (DegenerateInputError, ConvergenceError) as exc:  # reported in the table, not hidden
                    row.update(error=f"{type(exc).__name__}: {str(exc)[:100]}", eq11_px=np.nan)
                    rows.append(row)
                    continue
                if solutions is not None:
                    solutions[(name, trial, solver, method)] = (X, Y)
                rows.append({**row, **scored(X, Y, ev, own, X_true, lay, params, camera)})
    return pd.DataFrame(rows)


def scored(
    X, Y, ev: dict, own: str, X_true, lay: Layout, params: Params, camera: CameraModel, motions=MOTIONS
) -> dict:
    """Eq. 10/11 of ``(X, Y)`` on the evaluation sets ``ev`` (``{motion: Acquisition}``, in X's marker
    frame) of ``motions`` and the errors of X (against ``X_true``) and Y: the scores of a row of
    :func:`score_trials` (``own``: the method's own motion, whose Eq. 11 is ``eq11_px``). ``X_true``
    None (no truth: a live protocol): the errors of X and Y are NaN."""
    P = params.board.points_grid
    row = {}
    for m in motions:
        uv = eq10_project(
            X,
            Y,
            ev[m].T_tracker_scope,
            ev[m].T_tracker_gridmarker,
            P,
            camera,
            distortion=params.eq10_distortion,
        )
        row[f"eq11_{m}_eval_px"] = eq11_error_px(ev[m].uv, uv)
        if m == own:
            row["eq11_invalid_points"] = int((~np.isfinite(uv).all(-1)).sum())
    row["eq11_px"] = row[f"eq11_{own}_eval_px"]
    if X_true is None:
        return {**row, "X_rot_err_deg": np.nan, "X_trans_err_mm": np.nan, "Y_trans_err_mm": np.nan}
    row["X_rot_err_deg"] = float(se3.rot_err_deg(X, X_true))
    row["X_trans_err_mm"] = float(se3.trans_err_mm(X, X_true))
    row["Y_trans_err_mm"] = float(se3.trans_err_mm(Y, lay.T_gridmarker_grid))
    return row


def score_mountings(
    params: Params,
    protocol: Protocol,
    camera: CameraModel,
    mounts_deg,
    forms=MOUNT_SWEEP_FORMS,
    *,
    n_trials: int | None = None,
) -> pd.DataFrame:
    """Every trial of a protocol solved by each closed form at each marker mounting: the mounting sweep.

    ``mounts_deg``: the angles (deg, in [0, 180]; sorted, repeats dropped); ``n_trials``: the first trials
    of each layout (default ``params.n_trials``). At each mounting
    (:func:`~.params.mount_relabelling`) the same acquisitions are relabelled (:func:`mounted`), solved by
    each ``(formulation, closed form)`` of ``forms`` and scored by Eq. 11 on
    the evaluation set of the formulation's own motion, X against the truth in that frame (NaN for a live
    protocol, which has none). A closed form
    whose answer does not depend on the marker frame gives the same numbers at every mounting (to
    rounding); Tsai-Lenz's parametrisation of ``R_X`` by ``tan(theta / 2) n`` is singular at 180 deg.

    Returns
    -------
    pandas.DataFrame
        Per (layout, trial, mounting, formulation, closed form): ``eq11_px``, ``X_rot_err_deg``,
        ``X_trans_err_mm`` (NaN and ``error`` when the solve raised).
    """
    mounts = sorted({float(m) for m in mounts_deg})
    if not mounts or mounts[0] < 0.0 or mounts[-1] > 180.0:
        raise InputError(f"mounts_deg must be angles in [0, 180] deg; got {list(mounts_deg)}")
    rows = []
    for name in params.layouts:
        lay = build_layout(params, name)
        for trial in (k for k in protocol.trials(name) if k < (n_trials or params.n_trials)):
            for mount in mounts:
                T_mount = mount_relabelling(mount)
                X_true = None if protocol.source == "live" else mounted_T_scope_cam(lay, T_mount)
                ev = {m: mounted(protocol.acquisitions[(name, m, EVAL_TRIAL)], T_mount) for m in MOTIONS}
                for method, form in forms:
                    own = MOTION_OF[method]
                    cal = mounted(protocol.acquisitions[(name, own, trial)], T_mount)
                    row = {"layout": name, "trial": trial, "scope_mount_deg": mount, "method": method}
                    row.update(closed_form=form, error="")
                    try:
                        X, Y = solve_formulation(method, form, cal)
                    except (DegenerateInputError, ConvergenceError) as exc:  # reported, not hidden
                        nan = {"eq11_px": np.nan, "X_rot_err_deg": np.nan, "X_trans_err_mm": np.nan}
                        rows.append({**row, **nan, "error": f"{type(exc).__name__}: {str(exc)[:100]}"})
                        continue
                    sc = scored(X, Y, ev, own, X_true, lay, params, camera, motions=(own,))
                    rows.append({**row, **{q: sc[q] for q in ("eq11_px", "X_rot_err_deg", "X_trans_err_mm")}})
    return pd.DataFrame(rows)


def run_trials(
    params: Params,
    *,
    camera: CameraModel | None = None,
    tracker: OpticalTracker | None = None,
    pixel_sigma_px: float | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Every trial of every layout and method, directly simulated: one row each (Fig. 6a's data).

    ``camera`` defaults to :func:`calibrate_intrinsics` (and ``pixel_sigma_px`` to the corner noise its
    RMS implies); see :func:`simulate_protocol` (the simulated source: trials seeded like the recorded
    session) and :func:`score_trials`. Monte-Carlo trials from their own seeds are the study's
    (:func:`~endolab.experiments.board_motion.study.board_motion_trial`).
    """
    if camera is None:
        cal = calibrate_intrinsics(params)
        camera = cal.camera
        pixel_sigma_px = pixel_sigma_from(cal) if pixel_sigma_px is None else pixel_sigma_px
    proto = simulate_protocol(params, camera=camera, tracker=tracker, progress=progress)
    return score_trials(params, proto, camera, pixel_sigma_px=pixel_sigma_px, progress=progress)
