"""Cramér-Rao lower bounds: generic machinery, and the bounds of the hand-eye problems.

Generic part (any least-squares estimation problem)
---------------------------------------------------
For measurements ``z = h(theta) + e``, ``e ~ N(0, Sigma)``, the Fisher information is
``F = J^T Sigma^-1 J`` with ``J = dh/dtheta`` (Kay 1993, *Fundamentals of Statistical Signal
Processing*, Eq. 3.31). Any unbiased estimator has ``cov(theta_hat) >= F^-1``. When ``theta`` splits
into parameters of interest and nuisance parameters, the bound on the former is the inverse of the
Schur complement ``F_aa - F_ab F_bb^-1 F_ba`` (= the ``aa`` block of ``F^-1``):
:func:`marginal_information`.

* :func:`fisher_information` -- ``J^T Sigma^-1 J`` from a residual Jacobian and a noise covariance;
* :func:`crlb` -- the bound at the **true** parameters (simulation: the Jacobian evaluated at truth);
* :func:`predicted_covariance` -- the same formula at an **estimate** (real data: the predicted
  uncertainty of that estimate), optionally scaled by the a-posteriori variance factor
  ``chi^2 / dof`` (Förstner & Wrobel 2016, *Photogrammetric Computer Vision*, Sect. 4.2.3);
* :func:`pose_rmse` -- RMS rotation (deg) and translation (mm) errors implied by a 6 x 6 pose
  covariance in the perturbation coordinates ``R = R_hat exp(w)``, ``t = t_hat + rho``: the rotation
  error ``rot_err_deg`` is ``|w|`` to first order, so its RMS is ``sqrt(trace Sigma_ww)``;
* :func:`sandwich_covariance` -- the covariance of an estimate whose weights assume independent
  noise when the noise is correlated.

Correlated noise (``correlated=`` of the bounds)
------------------------------------------------
A tracker's systematic error is smooth over its volume (:class:`~endolab.solvers.noise_models.
SystematicField`), so poses near each other share it: the noise of the N poses has covariance
``Sigma = blockdiag(Sigma_i) + Delta``, ``Sigma_i`` each pose's own (``tracker_noise``, which holds the
field's share of it as well) and ``Delta`` the covariance *between* poses. A bound that treats the noise
as independent (``Delta = 0``) is not a bound then: the shared part is partly absorbed by parameters
it cannot be told from (a tracker-frame shift of the whole acquisition moves ``T_tracker_grid`` only),
and an estimate can land below it. Two references replace it (``estimator=``):

``"independent"`` (default)
    The covariance of the estimator that weights each pose by ``Sigma_i^-1`` and ignores ``Delta``,
    which is what endolab's maximum-likelihood solvers do: to first order the estimate is
    ``F^-1 J^T W e`` (``F = J^T W J``, ``W = blockdiag(Sigma_i^-1)``), so under ``Sigma``
    ``cov = F^-1 J^T W Sigma W J F^-1 = F^-1 + F^-1 (J^T W) Delta (W J) F^-1`` -- the sandwich
    covariance (Huber 1967; White 1982, *Econometrica* 50:1, Eq. 3.2). It is the right reference for
    those solvers: their error matches it, not the independent-noise bound. If the solver was given
    other per-pose covariances than the true ones (``weighting=``, e.g. a pooled estimate), ``W`` is
    theirs and ``Delta`` also holds ``blockdiag(Sigma_i - Sigma_w,i)``; the result is sensitive to
    the weights when the shared part dominates, so pass the ones the solver used.
``"correlated"``
    The Cramér-Rao bound of the correlated model, ``(J^T Sigma^-1 J)^-1`` (Kay 1993, Eq. 3.31 with a
    full covariance): the floor of any unbiased estimator, one that modelled ``Delta`` included; at
    most the sandwich.

Problem-specific part
---------------------
:func:`hand_eye_bound` (AX = XB and AX = YB: the same statistical model, a static pattern seen by a
tracked moving camera) and :func:`axbyc_bound` (paper 001's tracked board). They use the measurement
model of the ML refinement, :mod:`endolab.solvers.handeye_model` (tracker-pose noise on every tracked
pose, which are nuisance parameters; camera-pose noise or pixel noise on the corners through the
camera model) and marginalise the per-pose nuisances. Evaluated at the true parameters and poses they
are the CRLB; evaluated at an estimate and the measured poses they are its predicted covariance.
Pivot, invariant-point and circle-centre bounds live in ``bounds_points.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .. import se3
from .._validate import as_float_array
from ..camera import project_points
from ..errors import DegenerateInputError, InputError
from .handeye_model import (
    CornerCamera,
    CornerObservations,
    HandEyeProblem,
    Linearization,
    PoseCamera,
    PoseNoise,
    check_poses,
    linearize,
    schur,
)
from .noise_models import SystematicField

__all__ = [
    "fisher_information",
    "marginal_information",
    "covariance_from_information",
    "crlb",
    "predicted_covariance",
    "pose_rmse",
    "ESTIMATORS",
    "sandwich_covariance",
    "check_correlated",
    "noise_excess",
    "CalibrationBound",
    "hand_eye_bound",
    "robot_world_bound",
    "axbyc_bound",
]

_COND_LIMIT = 1e14  # information matrices worse conditioned than this are treated as singular
ESTIMATORS = ("independent", "correlated")  # the references of a bound under correlated noise


def fisher_information(jacobian: ArrayLike, noise_cov: ArrayLike | None = None) -> np.ndarray:
    """Fisher information ``J^T Sigma^-1 J`` of a Gaussian measurement model (Kay 1993, Eq. 3.31).

    Parameters
    ----------
    jacobian : array_like, shape (M, P)
        ``d h / d theta`` of the M predicted measurements w.r.t. the P parameters (units: measurement
        unit per parameter unit).
    noise_cov : array_like, shape (M, M) or (M,), optional
        Noise covariance, or the M variances of independent noise; None if the Jacobian is already
        whitened (unit variance).

    Returns
    -------
    numpy.ndarray, shape (P, P)
    """
    J = as_float_array(jacobian, "jacobian", (None, None))
    if noise_cov is None:
        return J.T @ J
    S = as_float_array(noise_cov, "noise_cov")
    m = J.shape[0]
    if S.shape == (m,):
        if np.any(S <= 0):
            raise InputError("noise_cov variances must be > 0")
        return J.T @ (J / S[:, None])
    if S.shape != (m, m):
        raise InputError(f"noise_cov must have shape ({m},) or ({m}, {m}) to match jacobian; got {S.shape}")
    L = np.linalg.cholesky(S)
    Jw = np.linalg.solve(L, J)
    return Jw.T @ Jw


def marginal_information(fisher: ArrayLike, keep: ArrayLike | slice) -> np.ndarray:
    """Information on the parameters ``keep`` with all others as nuisances: the Schur complement.

    Parameters
    ----------
    fisher : array_like, shape (P, P)
    keep : array_like of int, or slice
        Indices of the parameters of interest.

    Returns
    -------
    numpy.ndarray, shape (K, K)
        ``F_aa - F_ab F_bb^+ F_ba``.
    """
    F = as_float_array(fisher, "fisher", (None, None))
    idx = np.arange(F.shape[0])[keep] if isinstance(keep, slice) else np.asarray(keep, dtype=int)
    rest = np.setdiff1d(np.arange(F.shape[0]), idx)
    Faa = F[np.ix_(idx, idx)]
    if len(rest) == 0:
        return Faa
    Fab, Fbb = F[np.ix_(idx, rest)], F[np.ix_(rest, rest)]
    return Faa - Fab @ np.linalg.solve(Fbb, Fab.T)


def covariance_from_information(information: ArrayLike) -> np.ndarray:
    """Invert an information matrix, refusing a singular one.

    The test is scale-free: the matrix is first equilibrated by its diagonal (so mixing rad and mm
    does not matter).

    Raises
    ------
    DegenerateInputError
        If the (equilibrated) information is singular: some parameter is not determined by the data.
    """
    F = as_float_array(information, "information", (None, None))
    d = np.sqrt(np.abs(np.diag(F)))
    if np.any(d == 0):
        raise DegenerateInputError(f"parameters {np.flatnonzero(d == 0).tolist()} carry no information")
    Fs = F / np.outer(d, d)
    if np.linalg.cond(Fs) > _COND_LIMIT:
        raise DegenerateInputError(
            "the Fisher information is singular: the data do not determine every parameter "
            "(e.g. rotations about one axis only)"
        )
    C = np.linalg.inv(Fs) / np.outer(d, d)
    return 0.5 * (C + C.T)


def crlb(
    jacobian: ArrayLike, noise_cov: ArrayLike | None = None, keep: ArrayLike | slice | None = None
) -> np.ndarray:
    """Cramér-Rao lower bound on the covariance of an unbiased estimate of ``theta[keep]``.

    Evaluate ``jacobian`` at the **true** parameters (simulation).

    Parameters
    ----------
    jacobian : array_like, shape (M, P)
    noise_cov : array_like, shape (M, M) or (M,), optional
    keep : array_like of int or slice, optional
        Parameters of interest (default: all); the others are nuisances.

    Returns
    -------
    numpy.ndarray, shape (K, K)
    """
    F = fisher_information(jacobian, noise_cov)
    if keep is not None:
        F = marginal_information(F, keep)
    return covariance_from_information(F)


def predicted_covariance(
    jacobian: ArrayLike,
    noise_cov: ArrayLike | None = None,
    keep: ArrayLike | slice | None = None,
    *,
    residuals: ArrayLike | None = None,
) -> np.ndarray:
    """Predicted covariance of an estimate: the CRLB formula at the estimate.

    Parameters
    ----------
    jacobian : array_like, shape (M, P)
        Evaluated at the estimate.
    noise_cov : array_like, shape (M, M) or (M,), optional
    keep : array_like of int or slice, optional
    residuals : array_like, shape (M,), optional
        Residuals at the estimate (same units as the measurements). If given, the covariance is
        scaled by the a-posteriori variance factor ``r^T Sigma^-1 r / (M - P)``, which corrects a
        noise model that is uniformly too optimistic or pessimistic.

    Returns
    -------
    numpy.ndarray, shape (K, K)
    """
    cov = crlb(jacobian, noise_cov, keep)
    if residuals is None:
        return cov
    J = as_float_array(jacobian, "jacobian", (None, None))
    r = as_float_array(residuals, "residuals", (J.shape[0],))
    dof = J.shape[0] - J.shape[1]
    if dof <= 0:
        raise InputError("residuals: the variance factor needs more measurements than parameters")
    if noise_cov is None:
        chi2 = float(r @ r)
    elif np.ndim(noise_cov) == 1:
        chi2 = float(np.sum(r**2 / np.asarray(noise_cov, float)))
    else:
        chi2 = float(r @ np.linalg.solve(np.asarray(noise_cov, float), r))
    return cov * chi2 / dof


def pose_rmse(cov6: ArrayLike) -> tuple[float, float]:
    """RMS rotation error (deg) and translation error (mm) implied by a pose covariance.

    Parameters
    ----------
    cov6 : array_like, shape (6, 6)
        Covariance of ``(w rad, rho mm)``, ``R = R_hat exp(w)``, ``t = t_hat + rho``.

    Returns
    -------
    rot_rmse_deg, trans_rmse_mm : float
        ``sqrt(trace)`` of the two diagonal blocks (the expected ``rot_err_deg`` and
        ``trans_err_mm`` of an efficient estimator, to first order).
    """
    C = as_float_array(cov6, "cov6", (6, 6))
    return float(np.degrees(np.sqrt(np.trace(C[:3, :3])))), float(np.sqrt(np.trace(C[3:, 3:])))


def sandwich_covariance(information: ArrayLike, influence: ArrayLike, extra_cov: ArrayLike) -> np.ndarray:
    """Covariance of a weighted least-squares estimate under more noise covariance than its weights assume.

    ``F^-1 + F^-1 B Delta B^T F^-1`` (module docstring, ``"independent"``): ``F`` the information the
    estimator's weights imply, ``B = J^T W`` mapping the extra noise into its normal equations.

    Parameters
    ----------
    information : array_like, shape (P, P)
        ``F = J^T W J``.
    influence : array_like, shape (P, M)
        ``B = J^T W`` (whitened noise: ``J^T`` of the whitened Jacobian times the whitening).
    extra_cov : array_like, shape (M, M)
        ``Delta``, the noise covariance the weights leave out (mm, rad as the measurements).

    Returns
    -------
    numpy.ndarray, shape (P, P)

    Raises
    ------
    DegenerateInputError
        ``F`` is singular, or the result is not a covariance (``Delta`` larger than the noise the
        weights assume: the per-pose noise must include each pose's share of the correlated part).
    """
    Finv = covariance_from_information(information)
    B = as_float_array(influence, "influence", (Finv.shape[0], None))
    D = as_float_array(extra_cov, "extra_cov", (B.shape[1], B.shape[1]))
    K = Finv @ B
    cov = Finv + K @ D @ K.T
    cov = 0.5 * (cov + cov.T)
    d = np.sqrt(np.abs(np.diag(cov))) + 1e-300
    if np.linalg.eigvalsh(cov / np.outer(d, d))[0] <= 0:
        raise DegenerateInputError(
            "the correlated noise model is not a covariance: the per-pose tracker_noise must include "
            "each pose's share of the systematic field (SystematicField.with_white(white))"
        )
    return cov


def check_correlated(correlated: object, estimator: str, weighting: object = None) -> None:
    """Check the ``correlated=``, ``estimator=`` and ``weighting=`` options of a bound (raise
    :class:`InputError`)."""
    if correlated is not None and not isinstance(correlated, SystematicField):
        raise InputError(f"correlated must be a SystematicField or None; got {type(correlated).__name__}")
    if estimator not in ESTIMATORS:
        raise InputError(f"estimator must be one of {ESTIMATORS}; got {estimator!r}")
    if weighting is not None and not isinstance(weighting, PoseNoise):
        raise InputError(f"weighting must be a PoseNoise or None; got {type(weighting).__name__}")


def noise_excess(
    T: np.ndarray,
    tracker_noise: PoseNoise,
    weighting: PoseNoise | None,
    correlated: SystematicField | None,
    estimator: str,
) -> np.ndarray | None:
    """``Delta`` (6N, 6N): the pose-noise covariance at poses ``T`` beyond the per-pose covariances the
    estimate is weighted by -- the field's between-pose part and, for ``estimator="independent"``,
    ``tracker_noise - weighting`` on the diagonal blocks (module docstring). None when there is none
    (the classical bound)."""
    if correlated is None and (weighting is None or estimator == "correlated"):
        return None
    n = len(T)
    delta = (
        np.zeros((6 * n, 6 * n)) if correlated is None else correlated.covariance(T, between_poses_only=True)
    )
    if weighting is not None and estimator == "independent":
        d = delta.reshape(n, 6, n, 6)
        d[np.arange(n), :, np.arange(n), :] += tracker_noise.covariances(T) - weighting.covariances(T)
    return delta


def correlated_cholesky(cov: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a correlated noise covariance, refusing one that is not positive definite."""
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise DegenerateInputError(
            "the correlated noise covariance is not positive definite: the per-pose tracker_noise must "
            "include each pose's share of the systematic field (SystematicField.with_white(white))"
        ) from None


# ==================================================================================================
# hand-eye family


@dataclass(frozen=True, eq=False)
class CalibrationBound:
    """Cramér-Rao bound (or predicted covariance) of a two-transform calibration ``(X, Y)``.

    Attributes
    ----------
    covariance : numpy.ndarray, shape (12, 12)
        Of ``(w_X rad, rho_X mm, w_Y rad, rho_Y mm)``, perturbation coordinates.
    information : numpy.ndarray, shape (12, 12)
        The reduced Fisher information (tracker-pose nuisances marginalised).
    X_rot_rmse_deg, X_trans_rmse_mm : float
        Bound on the RMS error of ``X = T_scope_cam``.
    Y_rot_rmse_deg, Y_trans_rmse_mm : float
        Bound on the RMS error of ``Y`` (``T_tracker_grid`` or ``T_gridmarker_grid``).
    n_poses : int
    """

    covariance: np.ndarray
    information: np.ndarray
    X_rot_rmse_deg: float
    X_trans_rmse_mm: float
    Y_rot_rmse_deg: float
    Y_trans_rmse_mm: float
    n_poses: int
    kind: str = "crlb"


def _bound(
    prob: HandEyeProblem, X: np.ndarray, Y: np.ndarray, delta: np.ndarray | None = None, estimator: str = ""
) -> CalibrationBound:
    lin = linearize(prob, X, Y, np.zeros((prob.n, prob.nl)))
    S, _, Uinv_W, _ = schur(lin, 0.0)
    info = 0.5 * (S + S.T)
    kind = "crlb"
    if delta is None:
        cov = covariance_from_information(info)
    elif estimator == "independent":
        # the tracker prior of pose i enters the globals through P_i = Wb_i^T U_i^-1 W_i^T W_i (12 x 6)
        P = np.swapaxes(Uinv_W, 1, 2) @ prob.info_l
        cov, kind = sandwich_covariance(info, np.concatenate(list(P), axis=1), delta), "sandwich"
    else:
        info, kind = _correlated_information(lin, prob.info_l, delta), "crlb-correlated"
        cov = covariance_from_information(info)
    xr, xt = pose_rmse(cov[:6, :6])
    yr, yt = pose_rmse(cov[6:, 6:])
    return CalibrationBound(cov, info, xr, xt, yr, yt, prob.n, kind)


def _correlated_information(lin: Linearization, info_l: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Information on the globals with true poses as nuisances whose measurement noise is correlated:
    ``V - Wb^T (blockdiag(U_i - W_i^T W_i) + Sigma_A^-1)^-1 Wb``, ``Sigma_A = blockdiag(Sigma_i) + delta``."""
    n = len(info_l)
    blocks = np.zeros((n, 6, n, 6))
    blocks[np.arange(n), :, np.arange(n), :] = np.linalg.inv(info_l)
    L = correlated_cholesky(blocks.reshape(6 * n, 6 * n) + delta)
    Linv = np.linalg.solve(L, np.eye(6 * n))
    M = Linv.T @ Linv  # Sigma_A^-1
    M = M.reshape(n, 6, n, 6)
    M[np.arange(n), :, np.arange(n), :] += lin.U - info_l
    Wb = lin.Wb.reshape(6 * n, -1)
    F = lin.V - Wb.T @ np.linalg.solve(M.reshape(6 * n, 6 * n), Wb)
    return 0.5 * (F + F.T)


def _camera_model(
    C: np.ndarray, camera_noise: PoseNoise | None, corners: CornerObservations | None
) -> PoseCamera | CornerCamera:
    if (camera_noise is None) == (corners is None):
        raise InputError("give exactly one of camera_noise=PoseNoise(...) or corners=CornerObservations(...)")
    if camera_noise is not None:
        if not isinstance(camera_noise, PoseNoise):
            raise InputError(f"camera_noise must be a PoseNoise; got {type(camera_noise).__name__}")
        return PoseCamera(C, camera_noise.sqrt_information(len(C), C))
    if not isinstance(corners, CornerObservations):
        raise InputError(f"corners must be a CornerObservations; got {type(corners).__name__}")
    if corners.n_views != len(C):
        raise InputError(f"corners has {corners.n_views} views for {len(C)} poses; pass one per pose")
    o = corners
    p = np.einsum("pij,pj->pi", C[o.view, :3, :3], o.p_grid) + C[o.view, :3, 3]
    uv = project_points(p, o.camera)  # the information needs the geometry only: use exact detections
    P = [o.p_grid[o.view == i] for i in range(o.n_views)]
    U = [uv[o.view == i] for i in range(o.n_views)]
    return CornerCamera(CornerObservations(P, U, o.camera, o.pixel_sigma_px))


def hand_eye_bound(
    T_tracker_scope: ArrayLike,
    T_scope_cam: ArrayLike,
    T_tracker_grid: ArrayLike,
    *,
    tracker_noise: PoseNoise,
    camera_noise: PoseNoise | None = None,
    corners: CornerObservations | None = None,
    correlated: SystematicField | None = None,
    estimator: str = "independent",
    weighting: PoseNoise | None = None,
) -> CalibrationBound:
    """CRLB of ``T_scope_cam`` and ``T_tracker_grid`` for a static pattern (AX = XB and AX = YB).

    Model: ``T_tracker_scope[i]`` measured with ``tracker_noise``; the camera measures
    ``T_cam_grid[i] = inv(T_scope_cam) @ inv(T_tracker_scope[i]) @ T_tracker_grid`` either as a pose
    with ``camera_noise`` or through the corners of ``corners`` (pixel noise through the camera
    model). The true scope poses are nuisance parameters and are marginalised.

    Parameters
    ----------
    T_tracker_scope : array_like, shape (N, 4, 4)
        True scope poses (for the CRLB) or the measured ones (for the predicted covariance of an
        estimate), mm.
    T_scope_cam, T_tracker_grid : array_like, shape (4, 4)
        True parameters (CRLB) or an estimate (predicted covariance), mm.
    tracker_noise : PoseNoise
    camera_noise : PoseNoise, optional
    corners : CornerObservations, optional
        Only its object points, camera and ``pixel_sigma_px`` are used (the information depends on
        the geometry, not on the detections).
    correlated : SystematicField, optional
        The tracker's systematic error, shared by nearby scope poses: adds its covariance between
        poses (``tracker_noise`` is each pose's own total, the field's share included; see the
        module docstring). None: the poses' errors are independent (the classical bound).
    estimator : {"independent", "correlated"}
        With ``correlated``: the sandwich covariance of the ML solver that treats the poses as
        independent (``solve_hand_eye``; ``kind="sandwich"``), or the CRLB of the correlated model
        (``kind="crlb-correlated"``).
    weighting : PoseNoise, optional
        ``estimator="independent"``: the per-pose tracker noise the solver was given, where it is not
        ``tracker_noise`` (e.g. a covariance pooled over devices); the result is then that solver's
        sandwich covariance. Default: ``tracker_noise``.

    Returns
    -------
    CalibrationBound
        ``X`` is ``T_scope_cam``, ``Y`` is ``T_tracker_grid``.
    """
    A = check_poses(T_tracker_scope, "T_tracker_scope")
    X = se3.check_T(T_scope_cam, "T_scope_cam")
    Y = se3.check_T(T_tracker_grid, "T_tracker_grid")
    _check_noise(tracker_noise, "tracker_noise")
    check_correlated(correlated, estimator, weighting)
    C = se3.inv(X, check=False) @ se3.inv(A, check=False) @ Y
    delta = noise_excess(A, tracker_noise, weighting, correlated, estimator)
    weights = weighting if weighting is not None and estimator == "independent" else tracker_noise
    prob = HandEyeProblem(
        A, weights.sqrt_information(len(A), A), None, None, _camera_model(C, camera_noise, corners)
    )
    return _bound(prob, X, Y, delta, estimator)


robot_world_bound = hand_eye_bound  # AX = YB with a static pattern is the same statistical model


def axbyc_bound(
    T_tracker_scope: ArrayLike,
    T_tracker_gridmarker: ArrayLike,
    T_scope_cam: ArrayLike,
    T_gridmarker_grid: ArrayLike,
    *,
    tracker_noise: PoseNoise,
    gridmarker_noise: PoseNoise | None = None,
    camera_noise: PoseNoise | None = None,
    corners: CornerObservations | None = None,
) -> CalibrationBound:
    """CRLB of ``T_scope_cam`` and ``T_gridmarker_grid`` for paper 001's tracked board (AX = BYC).

    Model: both tracked poses are measured (``tracker_noise`` for the scope marker,
    ``gridmarker_noise`` for the board marker, default the same); the camera measures
    ``T_cam_grid[i] = inv(X) @ inv(T_tracker_scope[i]) @ T_tracker_gridmarker[i] @ Y`` (paper 001,
    Eq. 10) as a pose or through the corners. Both true tracked poses are nuisance parameters.

    Parameters
    ----------
    T_tracker_scope, T_tracker_gridmarker : array_like, shape (N, 4, 4)
        True (CRLB) or measured (predicted covariance) poses, mm.
    T_scope_cam, T_gridmarker_grid : array_like, shape (4, 4)
        True parameters or an estimate, mm.
    tracker_noise, gridmarker_noise : PoseNoise
    camera_noise : PoseNoise, optional
    corners : CornerObservations, optional

    Returns
    -------
    CalibrationBound
        ``X`` is ``T_scope_cam``, ``Y`` is ``T_gridmarker_grid``.
    """
    A = check_poses(T_tracker_scope, "T_tracker_scope")
    B = check_poses(T_tracker_gridmarker, "T_tracker_gridmarker")
    if len(A) != len(B):
        raise InputError(f"T_tracker_scope has {len(A)} poses but T_tracker_gridmarker has {len(B)}")
    X = se3.check_T(T_scope_cam, "T_scope_cam")
    Y = se3.check_T(T_gridmarker_grid, "T_gridmarker_grid")
    _check_noise(tracker_noise, "tracker_noise")
    gm = tracker_noise if gridmarker_noise is None else gridmarker_noise
    _check_noise(gm, "gridmarker_noise")
    C = se3.inv(X, check=False) @ se3.inv(A, check=False) @ B @ Y
    n = len(A)
    prob = HandEyeProblem(
        A,
        tracker_noise.sqrt_information(n, A),
        B,
        gm.sqrt_information(n, B),
        _camera_model(C, camera_noise, corners),
    )
    return _bound(prob, X, Y)


def _check_noise(noise: object, name: str) -> None:
    if not isinstance(noise, PoseNoise):
        raise InputError(
            f"{name} must be a PoseNoise(rot_sigma_rad, trans_sigma_mm); got {type(noise).__name__}"
        )
