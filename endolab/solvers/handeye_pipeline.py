"""The shared pipeline of the hand-eye family: closed form -> (robust) -> ML -> diagnostics.

:func:`run_pipeline` runs it for :func:`~endolab.solvers.handeye.solve_hand_eye`,
:func:`~endolab.solvers.robot_world.solve_robot_world` and :func:`~endolab.solvers.axbyc.solve_axbyc`;
each brings its closed form (a :data:`ClosedForm`). Shared here:

* the checked inputs of one problem in the absolute form ``D_i X C_i = Y`` (:func:`check_inputs`,
  with the camera poses estimated from the corners when not given, :func:`initial_camera_poses`) and
  the checked options (:func:`check_options`);
* the absolute form ``A_i X C_i = Y`` solved rotation first (:func:`ayc_rotation_first`): the
  ``"kronecker"`` method of AX = XB and AX = YB, the RANSAC hypotheses and the diagnostics;
* the maximum-likelihood refinement (Levenberg-Marquardt with the per-pose nuisances eliminated by
  their Schur complement) on the measurement model of :mod:`endolab.solvers.handeye_model`;
* the robust option (RANSAC over minimal pose sets, chi-square re-classification);
* the reports :class:`MLReport` and :class:`HandEyeDiagnostics`.

The methods, the refinement and the robust option are described in :mod:`endolab.solvers.handeye`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, cast

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import chi2 as _chi2

from .. import se3
from .._validate import check_rng, check_same_length
from ..camera import undistort_points
from ..errors import ConvergenceError, DegenerateInputError, InputError
from . import bounds
from ._common import check_count
from .handeye_model import (
    CornerCamera,
    CornerObservations,
    HandEyeProblem,
    PoseCamera,
    PoseNoise,
    boxplus,
    check_poses,
    linearize,
    log_rotation,
    polar,
    schur,
    sqrt_information,
)
from .pnp import initial_pose

__all__ = [
    "HandEyeInputs",
    "SolveOptions",
    "check_inputs",
    "initial_camera_poses",
    "check_options",
    "AYCSolution",
    "ayc_rotation_first",
    "kronecker_closed_form",
    "MLReport",
    "HandEyeDiagnostics",
    "ClosedForm",
    "run_pipeline",
]


# ==================================================================================================
# checked inputs and options of one solve


@dataclass(frozen=True)
class HandEyeInputs:
    """Checked inputs of one hand-eye problem in the absolute form ``D_i X C_i = Y``."""

    A: np.ndarray  # T_tracker_scope
    B: np.ndarray | None  # T_tracker_gridmarker (AX=BYC) or None
    C: np.ndarray  # T_cam_grid (measured, or from the corners)
    D: np.ndarray  # A (AX=XB, AX=YB) or T_gridmarker_scope = B^-1 A (AX=BYC)
    tracker_noise: PoseNoise | None
    gridmarker_noise: PoseNoise | None
    camera_noise: PoseNoise | None
    corners: CornerObservations | None


@dataclass(frozen=True)
class SolveOptions:
    """Checked options of one solve (see :func:`check_options`)."""

    refine: bool
    robust: bool
    rng: np.random.Generator | None
    outlier_alpha: float
    max_iterations: int


def check_inputs(
    T_tracker_scope: ArrayLike,
    T_cam_grid: ArrayLike | None,
    *,
    T_tracker_gridmarker: ArrayLike | None = None,
    tracker_noise: PoseNoise | None,
    camera_noise: PoseNoise | None,
    corners: CornerObservations | None,
    gridmarker_noise: PoseNoise | None = None,
) -> HandEyeInputs:
    """Check the measurements of one hand-eye problem and bring it to the absolute form.

    Parameters
    ----------
    T_tracker_scope : array_like, shape (N, 4, 4)
    T_cam_grid : array_like, shape (N, 4, 4), or None
        None: estimated from ``corners`` (:func:`initial_camera_poses`).
    T_tracker_gridmarker : array_like, shape (N, 4, 4), optional
        AX = BYC only.
    tracker_noise, camera_noise, gridmarker_noise : PoseNoise or None
        ``gridmarker_noise`` defaults to ``tracker_noise``.
    corners : CornerObservations or None

    Returns
    -------
    HandEyeInputs

    Raises
    ------
    InputError
        Shapes, non-rigid poses, mismatched lengths, wrong noise or corner types.
    """
    A = check_poses(T_tracker_scope, "T_tracker_scope")
    B = None if T_tracker_gridmarker is None else check_poses(T_tracker_gridmarker, "T_tracker_gridmarker")
    if corners is not None and not isinstance(corners, CornerObservations):
        raise InputError(
            f"corners must be an endolab.solvers.handeye.CornerObservations; got {type(corners).__name__}"
        )
    for name, noise in (
        ("tracker_noise", tracker_noise),
        ("camera_noise", camera_noise),
        ("gridmarker_noise", gridmarker_noise),
    ):
        if noise is not None and not isinstance(noise, PoseNoise):
            raise InputError(f"{name} must be a PoseNoise or None; got {type(noise).__name__}")
    if T_cam_grid is None:
        if corners is None:
            raise InputError("pass T_cam_grid (N, 4, 4), or corners=CornerObservations(...) to estimate them")
        C = initial_camera_poses(corners)
    else:
        C = check_poses(T_cam_grid, "T_cam_grid")
    lengths = {"T_tracker_scope": A, "T_cam_grid": C}
    if B is not None:
        lengths["T_tracker_gridmarker"] = B
    if corners is not None:
        lengths["corners (views)"] = np.empty(corners.n_views)
    check_same_length(**lengths)
    D = A if B is None else se3.inv(B, check=False) @ A
    gm = gridmarker_noise if gridmarker_noise is not None else tracker_noise
    return HandEyeInputs(A, B, C, D, tracker_noise, gm, camera_noise, corners)


def initial_camera_poses(obs: CornerObservations) -> np.ndarray:
    """``T_cam_grid`` (N, 4, 4) per view from its corners: undistort, then
    :func:`~endolab.solvers.pnp.initial_pose` (IPPE for a planar pattern, else SQPnP) on the corners
    inside the camera model's validity region, mm."""
    xy = undistort_points(obs.uv, obs.camera, outside="nan")
    out = np.empty((obs.n_views, 4, 4))
    for i in range(obs.n_views):
        sel = obs.view == i
        P, q = obs.p_grid[sel], xy[sel]
        ok_rows = np.all(np.isfinite(q), axis=1)
        # planar relative to the largest coordinate (solve_pnp's own test is relative to the spread)
        planar = np.linalg.svd(P - P.mean(0), compute_uv=False)[2] < 1e-6 * np.abs(P).max()
        try:
            out[i] = initial_pose(P[ok_rows], q[ok_rows], method="ippe" if planar else "sqpnp")
        except DegenerateInputError:
            raise DegenerateInputError(
                f"corners: no pattern pose found in view {i}; check its corner matching"
            ) from None
    return out


def check_options(
    inp: HandEyeInputs,
    refine: bool | None,
    robust: bool,
    rng: np.random.Generator | None,
    outlier_alpha: float,
    max_iterations: int,
) -> SolveOptions:
    """Check the refinement and robust options of a solve against the noise models of ``inp``.

    ``refine=None`` means "refine whenever a noise model is given". Raises :class:`InputError` for
    ``refine`` / ``robust`` without a noise model, ``robust`` without ``rng``, ``outlier_alpha``
    outside ``(0, 0.5)`` or ``max_iterations < 1``.
    """
    have_noise = inp.tracker_noise is not None and (inp.camera_noise is not None or inp.corners is not None)
    if refine is None:
        refine = have_noise
    if (refine or robust) and not have_noise:
        what = "robust=True" if robust else "refine=True"
        raise InputError(
            f"{what} needs a noise model: pass tracker_noise=PoseNoise(rot_sigma_rad, trans_sigma_mm) and "
            "camera_noise=PoseNoise(...) or corners=CornerObservations(...)"
        )
    if robust:
        rng = check_rng(rng, "rng")
    alpha = float(outlier_alpha)
    if not 0.0 < alpha < 0.5:
        raise InputError(f"outlier_alpha must be in (0, 0.5); got {outlier_alpha!r}")
    return SolveOptions(bool(refine), bool(robust), rng, alpha, check_count(max_iterations, "max_iterations"))


# ==================================================================================================
# the absolute form A_i X C_i = Y, rotation first (shared by AX=XB, AX=YB and AX=BYC)


@dataclass(frozen=True)
class AYCSolution:
    """``X``, ``Y`` (4, 4) of :func:`ayc_rotation_first` with the conditioning of its two systems."""

    X: np.ndarray
    Y: np.ndarray
    rotation_gap: float  # (s1 - s2) / s1 of the 9 x 9 Kronecker sum: 0 = rotation undetermined
    translation_condition: float  # 2-norm condition number of the translation system
    translation_point: float  # lambda of the reference point q_i = lambda t_Ci (1: the grid origin)


def ayc_rotation_first(A: np.ndarray, C: np.ndarray, *, fit_point: bool = True) -> AYCSolution:
    """Solve ``A_i X C_i = Y`` (all (N, 4, 4)) rotation first, then the translations.

    The rotations: ``S = sum R_Ai (x) R_Ci^T`` (row-major vec: ``vec(R_A R_X R_C) = (R_A (x) R_C^T)
    vec(R_X) = vec(R_Y)``), ``R_X`` from its top right singular vector, ``R_Y = polar(sum R_Ai R_X
    R_Ci)``. The translations by least squares at the reference point :func:`_ayc_translation` fits
    (``fit_point=False``: the grid origin, as the minimal sets of the robust option use).
    """
    RA, RC = A[:, :3, :3], C[:, :3, :3]
    n = len(A)
    # kron(RA, RC^T) summed: S[3i+k, 3j+l] = sum_n RA[n,i,j] RC[n,l,k], one (9 x N) (N x 9) product
    S = (RA.reshape(n, 9).T @ RC.reshape(n, 9)).reshape(3, 3, 3, 3).transpose(0, 3, 1, 2).reshape(9, 9)
    _, s, Vt = np.linalg.svd(S)
    RX = polar(Vt[0].reshape(3, 3))
    RY = polar((RA @ RX @ RC).sum(0))
    tX, tY, lam, cond = _ayc_translation(A, C, RX, RY, fit_point)
    return AYCSolution(
        se3.from_R_t(RX, tX, check=False),
        se3.from_R_t(RY, tY, check=False),
        float((s[0] - s[1]) / s[0]),
        cond,
        lam,
    )


def kronecker_closed_form(inp: HandEyeInputs, idx: np.ndarray, info: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(X, Y)`` of the poses ``idx`` by :func:`ayc_rotation_first` (the ``"kronecker"`` method of
    AX = XB and AX = YB); a solve on all poses is kept in ``info["ayc_all"]`` for the diagnostics."""
    every = len(idx) == len(inp.A)  # the active poses are all poses, in order (run_pipeline)
    sol = ayc_rotation_first(inp.A, inp.C) if every else ayc_rotation_first(inp.A[idx], inp.C[idx])
    if every:
        info["ayc_all"] = sol
    return sol.X, sol.Y


_MAX_POINT = 10.0  # |lambda| bound: the reference point stays within ten grid distances of the camera


def _ayc_translation(
    A: np.ndarray, C: np.ndarray, RX: np.ndarray, RY: np.ndarray, fit_point: bool
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """``(t_X, t_Y)`` of ``A_i X C_i = Y`` with the rotations fixed, mm; the point's lambda; the condition.

    Any point ``q`` fixed in camera ``i`` satisfies ``A_i X q = Y inv(C_i) q``, i.e.
    ``R_Ai t_X - t_Y = R_Y R_Ci^T (q - t_Ci) - t_Ai - R_Ai R_X q``. At the grid origin (``q = t_Ci``,
    ``lambda = 1``) the tracker's rotation error acts on the marker-to-pattern lever and the camera's
    rotation error not at all; at the camera centre (``q = 0``, ``lambda = 0``; the point of Tsai &
    Lenz's Eq. 15) the camera's acts on the camera-to-pattern lever and the tracker's on the shorter
    marker-to-camera one. The right-hand side is linear in ``lambda`` for ``q_i = lambda t_Ci`` and the
    design matrix ``[R_Ai, -I]`` does not depend on it, so the residual is ``(1 - lambda) r_0 + lambda
    r_1`` and the ``lambda`` that minimises it (the point whose equations the data fit best, bounded by
    ``_MAX_POINT``) costs one more right-hand side. ``t_Y`` is eliminated (``t_Y = mean(R_Ai t_X -
    b_i)``), so the 3 x 3 system ``(I - Rbar^T Rbar) t_X = mean R_Ai^T (b_i - bbar)`` (``Rbar = mean
    R_Ai``) is solved; ``[R_Ai, -I]``'s normal matrix has the eigenvalues ``N (1 +- s_k(Rbar))``, hence
    the condition ``sqrt((1 + s_1) / (1 - s_1))``.
    """
    n, RA, tA, tC = len(A), A[:, :3, :3], A[:, :3, 3], C[:, :3, 3]
    b = np.empty((2, n, 3))  # the camera centre (lambda = 0) and the grid origin (lambda = 1)
    b[0] = -tA - (tC[:, None, :] @ C[:, :3, :3])[:, 0] @ RY.T
    b[1] = -tA - (RA @ (RX @ tC.T).T[..., None])[..., 0]
    Rbar = RA.sum(0) / n
    h, V = np.linalg.eigh(np.eye(3) - Rbar.T @ Rbar)  # eigenvalues 1 - s_k(Rbar)^2
    h_min = float(h[0])
    if h_min <= 1e-15:
        raise DegenerateInputError(
            "the translation system is singular: all relative rotations share one axis; "
            "rotate about a second axis"
        )
    db = (b - b.sum(1, keepdims=True) / n).reshape(2, -1)  # (2, 3N)
    g = db @ RA.reshape(-1, 3) / n  # (2, 3): mean R_Ai^T (b_i - bbar)
    gV = g @ V
    tX = (gV / h) @ V.T  # (I - Rbar^T Rbar) t_X = g
    # residual Gram matrix of the two right-hand sides: |db|^2 - N t^T H t = |db|^2 - N g H^-1 g^T
    rr = db @ db.T - n * (gV / h) @ gV.T
    dd = rr[0, 0] - 2.0 * rr[0, 1] + rr[1, 1]  # |r_0 - r_1|^2
    lam = 1.0
    if fit_point and dd > (1e-12 * float(np.abs(b).max())) ** 2 * db.shape[1]:
        lam = min(max(float((rr[0, 0] - rr[0, 1]) / dd), -_MAX_POINT), _MAX_POINT)
    t = (1.0 - lam) * tX[0] + lam * tX[1]
    tY = Rbar @ t - ((1.0 - lam) * b[0] + lam * b[1]).sum(0) / n
    s1 = np.sqrt(1.0 - h_min)
    return t, tY, lam, float(np.sqrt((1.0 + s1) / (1.0 - s1)))


# ==================================================================================================
# maximum likelihood: Levenberg-Marquardt with Schur elimination


@dataclass(frozen=True)
class _MLState:
    X: np.ndarray
    Y: np.ndarray
    loc: np.ndarray
    cost: float
    iterations: int
    converged: bool
    information: np.ndarray  # (12, 12) reduced Fisher information of (X, Y) at the estimate
    pose_cost: np.ndarray


def _ml(prob: HandEyeProblem, X: np.ndarray, Y: np.ndarray, *, max_iterations: int = 50) -> _MLState:
    loc = np.zeros((prob.n, prob.nl))
    lin = linearize(prob, X, Y, loc)
    cost, mu, it, converged = float(lin.cost.sum()), 1e-8, 0, False
    for it in range(1, max_iterations + 1):  # noqa: B007 - 'it' is reported
        S, rhs, Uinv_W, Uinv_b = schur(lin, mu)
        try:
            dg = np.linalg.solve(S, rhs)
        except np.linalg.LinAlgError:
            raise DegenerateInputError(
                "the ML normal equations are singular; the poses do not determine "
                "the calibration (rotate about a second axis)"
            ) from None
        dl = Uinv_b - Uinv_W @ dg
        Xn, Yn, ln = boxplus(X, dg[:6]), boxplus(Y, dg[6:]), loc + dl
        new = float(prob.cost(Xn, Yn, ln).sum())
        step = max(np.abs(dg).max(), np.abs(dl).max())
        if new <= cost or abs(cost - new) <= 1e-12 * cost:
            done = cost - new <= 1e-10 * cost or step < 1e-11
            X, Y, loc, cost, mu = Xn, Yn, ln, min(new, cost), max(mu / 10.0, 1e-12)
            lin = linearize(prob, X, Y, loc)
            if done:
                converged = True
                break
        else:
            mu *= 10.0
            if mu > 1e6:
                converged = step < 1e-9  # no descent left: at the minimum to rounding
                break
    info, _, _, _ = schur(lin, 0.0)
    return _MLState(X, Y, loc, cost, it, converged, 0.5 * (info + info.T), lin.cost)


def _pose_chi2(
    prob: HandEyeProblem, X: np.ndarray, Y: np.ndarray, loc: np.ndarray | None = None
) -> np.ndarray:
    """Per-pose chi-square with that pose's tracker nuisance eliminated (one Gauss-Newton step)."""
    loc = np.zeros((prob.n, prob.nl)) if loc is None else loc
    lin = linearize(prob, X, Y, loc)
    b = lin.bl
    return lin.cost - np.einsum("ni,ni->n", b, np.linalg.solve(lin.U, b[..., None])[..., 0])


# ==================================================================================================
# reports


@dataclass(frozen=True, eq=False)
class MLReport:
    """Maximum-likelihood refinement report.

    Attributes
    ----------
    converged : bool
    iterations : int
    cost : float
        Sum of squared whitened residuals at the optimum (dimensionless; about ``dof`` if the noise
        model is right).
    dof : int
        Residual count minus parameter count.
    covariance : numpy.ndarray, shape (12, 12)
        Covariance of ``(w_X rad, rho_X mm, w_Y rad, rho_Y mm)`` in the perturbation coordinates
        ``X = X_hat (+) (w, rho)``: the inverse reduced Fisher information at the estimate.
    reproj_rms_px : float or None
        RMS corner reprojection error of the poses used, px (corner input only).
    """

    converged: bool
    iterations: int
    cost: float
    dof: int
    covariance: np.ndarray
    reproj_rms_px: float | None


@dataclass(frozen=True, eq=False)
class HandEyeDiagnostics:
    """Diagnostics shared by the hand-eye solvers.

    Attributes
    ----------
    n_poses : int
    pair_selection : str
        ``"all"``, ``"consecutive"``, or ``"absolute"`` (methods on the absolute form, which use
        every pose once and are equivalent to all pairs).
    n_pairs : int
        Motion pairs used (``N (N - 1) / 2`` for ``"absolute"``).
    n_pairs_dropped : int
        Pairs dropped by ``min_pair_rotation_deg`` or ``max_pair_rotation_deg``.
    n_pairs_above_max : int
        Of those, the pairs whose tracker or camera motion rotates by more than
        ``max_pair_rotation_deg`` (near a half turn, see :mod:`endolab.solvers.handeye`).
    pair_rotation_deg_median : float
        Median relative rotation of the pairs used, deg.
    max_rotation_deg : float
        Largest relative rotation between two poses, deg.
    axis_spread_deg : float
        Spread of the relative rotation axes (see :func:`~endolab.solvers.handeye.motion_diversity`), deg.
    rotation_gap : float
        ``(s_1 - s_2) / s_1`` of the 9 x 9 Kronecker rotation system: near 0 the rotation is poorly
        determined.
    translation_condition : float
        Condition number of the translation least-squares system (dimensionless).
    rot_residual_deg, trans_residual_mm : numpy.ndarray, shape (N,)
        Per-pose consistency residual of the absolute form (``Y^-1 A_i X C_i`` or
        ``Y^-1 D_i X C_i`` against identity): angle, deg, and translation, mm.
    chi2 : numpy.ndarray, shape (N,) or None
        Per-pose chi-square under the noise model at the estimate (None without a noise model).
    outlier_flags : numpy.ndarray of bool, shape (N,)
        Poses flagged as outliers (chi-square above the ``1 - outlier_alpha`` quantile); with
        ``robust=True`` these were excluded from the estimate. All False without a noise model.
    robust : bool
    ransac_hypotheses : int
        RANSAC hypotheses evaluated (0 unless ``robust``).
    ml : MLReport or None
        The ML refinement (None if not refined).
    covariance : numpy.ndarray, shape (12, 12) or None
        Covariance of the estimate (see :class:`MLReport`); predicted from the noise model at the
        estimate, also for an unrefined closed form. None without a noise model.
    rot_std_deg, trans_std_mm : float or None
        ``sqrt(trace)`` of the rotation (deg) and translation (mm) blocks of ``covariance`` for
        ``T_scope_cam``: the predicted RMS error.
    """

    n_poses: int
    pair_selection: str
    n_pairs: int
    n_pairs_dropped: int
    n_pairs_above_max: int
    pair_rotation_deg_median: float
    max_rotation_deg: float
    axis_spread_deg: float
    rotation_gap: float
    translation_condition: float
    rot_residual_deg: np.ndarray
    trans_residual_mm: np.ndarray
    chi2: np.ndarray | None
    outlier_flags: np.ndarray
    robust: bool
    ransac_hypotheses: int
    ml: MLReport | None
    covariance: np.ndarray | None
    rot_std_deg: float | None
    trans_std_mm: float | None


# ==================================================================================================
# the shared pipeline: closed form -> (robust) -> ML -> diagnostics


def _build_problem(inp: HandEyeInputs, *, pose_level: bool = False) -> HandEyeProblem | None:
    if inp.tracker_noise is None or (inp.camera_noise is None and inp.corners is None):
        return None
    n = len(inp.A)
    WA = inp.tracker_noise.sqrt_information(n, inp.A)
    # gridmarker_noise defaults to tracker_noise (check_inputs): never None here
    WB = None if inp.B is None else cast(PoseNoise, inp.gridmarker_noise).sqrt_information(n, inp.B)
    camera: PoseCamera | CornerCamera
    if inp.corners is not None and not pose_level:
        camera = CornerCamera(inp.corners)
    elif inp.camera_noise is not None:
        camera = PoseCamera(inp.C, inp.camera_noise.sqrt_information(n, inp.C))
    else:  # corners, pose level: the covariance of each camera pose implied by its corners
        _, H, _ = CornerCamera(cast(CornerObservations, inp.corners)).normal(inp.C)
        camera = PoseCamera(inp.C, sqrt_information(H + 1e-12 * np.eye(6)))
    return HandEyeProblem(inp.A, WA, inp.B, WB, camera)


#: A closed form: ``(inputs, pose indices) -> (X, Y)``, each (4, 4).
ClosedForm = Callable[[HandEyeInputs, np.ndarray], tuple[np.ndarray, np.ndarray]]


def run_pipeline(
    inp: HandEyeInputs, closed_form: ClosedForm, opt: SolveOptions, info: dict
) -> tuple[np.ndarray, np.ndarray, bool, HandEyeDiagnostics]:
    """Closed form -> (robust) -> ML -> diagnostics on checked inputs.

    Parameters
    ----------
    inp : HandEyeInputs
        From :func:`check_inputs`.
    closed_form : ClosedForm
        The solver's closed form on the poses it is given.
    opt : SolveOptions
        From :func:`check_options`.
    info : dict
        From :func:`~endolab.solvers.handeye_model.check_diversity`; the closed form may update it.

    Returns
    -------
    X, Y : numpy.ndarray, shape (4, 4)
    refined : bool
    diagnostics : HandEyeDiagnostics
    """
    n = len(inp.A)
    prob = _build_problem(inp)
    active = np.arange(n)
    hyps = 0
    # refine and robust need a noise model (check_options), so the problems exist when they are used
    if opt.robust:
        active, hyps = _ransac(inp, cast(HandEyeProblem, _build_problem(inp, pose_level=True)), opt)
    X, Y = closed_form(inp, active)
    ml: MLReport | None
    chi2: np.ndarray | None
    ml = chi2 = None
    if opt.refine:
        X, Y, ml, active, chi2 = _refine(cast(HandEyeProblem, prob), X, Y, active, opt)
    elif prob is not None:
        chi2 = _pose_chi2(prob, X, Y)
    return X, Y, ml is not None, _diagnostics(inp, prob, X, Y, ml, active, chi2, opt, hyps, info)


def _refine(
    prob: HandEyeProblem, X: np.ndarray, Y: np.ndarray, active: np.ndarray, opt: SolveOptions
) -> tuple[np.ndarray, np.ndarray, MLReport, np.ndarray, np.ndarray]:
    thr = _chi2_threshold(prob, opt.outlier_alpha)
    for rnd in range(4):
        st = _ml(prob.subset(active), X, Y, max_iterations=opt.max_iterations)
        if not st.converged:
            raise ConvergenceError(
                f"the ML refinement did not converge in {st.iterations} iterations (cost {st.cost:.6g}); "
                "check the noise model and the pose pairing, or raise max_iterations"
            )
        X, Y = st.X, st.Y
        chi2 = _all_chi2(prob, st, active)
        if not opt.robust:
            break
        inliers = np.flatnonzero(chi2 <= thr)
        if len(inliers) < 3 or np.array_equal(inliers, active) or rnd == 3:
            break
        active = inliers
    sub = prob.subset(active)
    dof = int(sub.camera.m.sum()) - 12
    rms = None
    if isinstance(prob.camera, CornerCamera):
        o = cast(CornerCamera, sub.camera).obs  # a subset keeps the camera term's type
        rms = float(
            np.sqrt(np.sum(sub.camera.cost(sub.predict(X, Y, st.loc))) * o.pixel_sigma_px**2 / len(o.uv))
        )
    cov = bounds.covariance_from_information(st.information)
    return X, Y, MLReport(st.converged, st.iterations, st.cost, dof, cov, rms), active, chi2


def _all_chi2(prob: HandEyeProblem, st: _MLState, active: np.ndarray) -> np.ndarray:
    """Per-pose chi-square at the ML estimate: the pose's own cost where it was used, its cost with
    the tracker nuisance eliminated (one Gauss-Newton step) where it was excluded."""
    chi2 = np.empty(prob.n)
    chi2[active] = st.pose_cost
    others = np.setdiff1d(np.arange(prob.n), active)
    if len(others):
        chi2[others] = _pose_chi2(prob.subset(others), st.X, st.Y)
    return chi2


def _chi2_threshold(prob: HandEyeProblem, alpha: float) -> np.ndarray:
    m = prob.camera.m
    return (
        np.array([_chi2_quantile(1.0 - alpha, int(k)) for k in m])
        if len(set(m)) > 1
        else np.full(len(m), _chi2_quantile(1.0 - alpha, int(m[0])))
    )


@lru_cache(maxsize=256)
def _chi2_quantile(p: float, dof: int) -> float:
    return float(_chi2.ppf(p, dof))


# -- robust: RANSAC over minimal pose sets in pose space -------------------------------------------


def _ransac(inp: HandEyeInputs, prob: HandEyeProblem, opt: SolveOptions) -> tuple[np.ndarray, int]:
    n = len(inp.A)
    thr = 9.0 * _chi2_quantile(1.0 - opt.outlier_alpha, 6)  # loose: minimal-set hypotheses are noisy
    best, best_score, k_max, k = None, np.inf, 200, 0
    while k < k_max:
        k += 1
        s = cast(np.random.Generator, opt.rng).choice(n, 3, replace=False)  # robust: checked in check_options
        try:
            sol = ayc_rotation_first(inp.D[s], inp.C[s], fit_point=False)
        except DegenerateInputError:
            continue
        c2 = _pose_chi2(prob, sol.X, sol.Y)
        score = float(np.minimum(c2, thr).sum())  # MSAC
        if score < best_score:
            best, best_score = c2 <= thr, score
            w = max(best.mean(), 1e-3)
            k_max = min(200, max(20, int(np.ceil(np.log(1e-3) / np.log(max(1.0 - w**3, 1e-12))))))
    if best is None or best.sum() < 3:
        raise DegenerateInputError(
            "robust: no consistent set of >= 3 poses found; check the data for gross errors"
        )
    inl = best
    for _ in range(3):  # local optimisation: refit on all inliers, re-classify
        sol = ayc_rotation_first(inp.D[inl], inp.C[inl], fit_point=False)
        new = _pose_chi2(prob, sol.X, sol.Y) <= thr
        if new.sum() < 3 or np.array_equal(new, inl):
            break
        inl = new
    return np.flatnonzero(inl), k


# -- diagnostics ------------------------------------------------------------------------------------


def _diagnostics(
    inp: HandEyeInputs,
    prob: HandEyeProblem | None,
    X: np.ndarray,
    Y: np.ndarray,
    ml: MLReport | None,
    active: np.ndarray,
    chi2: np.ndarray | None,
    opt: SolveOptions,
    hyps: int,
    info: dict,
) -> HandEyeDiagnostics:
    n = len(inp.A)
    E = se3.inv(Y, check=False) @ inp.D @ X @ inp.C
    w, t = log_rotation(E[:, :3, :3]), E[:, :3, 3]
    rot_res = np.degrees(np.sqrt(np.einsum("ni,ni->n", w, w)))
    trans_res = np.sqrt(np.einsum("ni,ni->n", t, t))
    ayc = info.get("ayc_all") or ayc_rotation_first(inp.D, inp.C)
    flags = cov = None
    if prob is not None:
        flags = chi2 > _chi2_threshold(prob, opt.outlier_alpha)
        cov = ml.covariance if ml is not None else _covariance_at(prob.subset(active), X, Y)
    if opt.robust:
        flags = np.ones(n, bool)
        flags[active] = False
    rot_std = trans_std = None
    if cov is not None:
        rot_std, trans_std = bounds.pose_rmse(cov[:6, :6])
    return HandEyeDiagnostics(
        n_poses=n,
        pair_selection=info["pair_selection"],
        n_pairs=info["n_pairs"],
        n_pairs_dropped=info.get("n_pairs_dropped", 0),
        n_pairs_above_max=info.get("n_pairs_above_max", 0),
        pair_rotation_deg_median=info["pair_rotation_deg_median"],
        max_rotation_deg=info["max_rotation_deg"],
        axis_spread_deg=info["axis_spread_deg"],
        rotation_gap=ayc.rotation_gap,
        translation_condition=ayc.translation_condition,
        rot_residual_deg=rot_res,
        trans_residual_mm=trans_res,
        chi2=chi2,
        outlier_flags=np.zeros(n, bool) if flags is None else flags,
        robust=opt.robust,
        ransac_hypotheses=hyps,
        ml=ml,
        covariance=cov,
        rot_std_deg=rot_std,
        trans_std_mm=trans_std,
    )


def _covariance_at(prob: HandEyeProblem, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Predicted covariance of (X, Y) at an estimate: the inverse reduced Fisher information."""
    info, _, _, _ = schur(linearize(prob, X, Y, np.zeros((prob.n, prob.nl))), 0.0)
    return bounds.covariance_from_information(0.5 * (info + info.T))
