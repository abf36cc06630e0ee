"""Hand-eye calibration AX = XB of a tracked endoscope; the model and methods of the hand-eye family.

The measurement model that AX = XB, AX = YB (:mod:`.robot_world`), AX = BYC (:mod:`.axbyc`) and the
bounds (:mod:`.bounds`) share lives in :mod:`.handeye_model`, their common pipeline (closed form ->
robust -> ML -> diagnostics) in :mod:`.handeye_pipeline`; this module holds :func:`solve_hand_eye`
and its pair-based closed forms, and re-exports the public types of the two.

Frames (``docs/conventions.md``): the tracker reports ``T_tracker_scope[i]``, the camera sees the
static pattern at ``T_cam_grid[i]`` (OpenCV's extrinsic ``rvec, tvec``), the unknown is
``T_scope_cam`` (OpenCV's ``cam2gripper``). With motion pairs ``A_ij = T_scopej_scopei`` and
``B_ij = T_camj_cami`` the equation is

    T_scopej_scopei @ T_scope_cam == T_scope_cam @ T_camj_cami          (AX = XB)

and, because the pattern is static in the tracker, every pose also satisfies the absolute form

    T_tracker_scope[i] @ T_scope_cam @ T_cam_grid[i] == T_tracker_grid  (A_i X C_i = Y)

Closed forms (``method=``)
--------------------------
``"tsai"``
    Tsai & Lenz 1989, Eq. 12-15: modified Rodrigues vectors ``2 sin(theta/2) axis`` of the pairs,
    ``skew(Pg + Pc) Pcg' = Pc - Pg``, then ``(R_A - I) t_X = R_X t_B - t_A``, over the pairs of
    ``pairs=`` that rotate by at most ``max_pair_rotation_deg`` (175 deg by default, see "Motion
    pairs" below). Quaternions here always have ``w >= 0`` (the branch-dependent signs of OpenCV's
    ``rot2quatMinimal`` break pairs rotated by more than 120 deg).
``"park"``
    Park & Martin 1994: ``M = sum b a^T`` of the log rotations, ``R_X = (M^T M)^(-1/2) M^T``; the
    translation as for Tsai. As OpenCV's ``CALIB_HAND_EYE_PARK`` where no pair rotates by more than
    ``max_pair_rotation_deg`` (OpenCV's Park uses every pair).
``"daniilidis"``
    Daniilidis 1999, Eq. 31-35: dual quaternions, SVD of the stacked ``6 x 8`` blocks and the
    quadratic in the two null-space coefficients. As OpenCV's ``CALIB_HAND_EYE_DANIILIDIS`` where no
    pair rotates by more than ``max_pair_rotation_deg`` (OpenCV's uses every pair).
``"kronecker"`` (endolab's, the default; all pairs, no selection)
    All ``N(N-1)/2`` pairs at O(N) cost. With row-major ``vec`` and ``G_i = R_Ai (x) R_Ci^T`` the pair
    equation ``R_Aij R_X R_Bij^T = R_X`` reads ``(I - G_j^T G_i) vec(R_X) = 0`` with
    ``R_Aij = R_Aj^T R_Ai``, ``R_Bij = R_Cj R_Ci^T``. Summing ``(I - K)^T (I - K) = 2 I - K - K^T`` over
    all pairs gives ``(2P + N) I - S^T S`` with ``S = sum_i G_i``, so the all-pairs least-squares
    rotation is the top right singular vector of the 9 x 9 matrix ``S`` (the absolute form's
    Kronecker system, as in Shah 2013). It is projected on SO(3) (SVD, ``det = +1``),
    ``R_Y = polar(sum R_Ai R_X R_Ci)``, and the translations are solved jointly by linear least
    squares at a reference point fitted to the data: every point ``q`` fixed in the camera gives
    ``R_Ai t_X - t_Y = R_Y R_Ci^T (q - t_Ci) - t_Ai - R_Ai R_X q``; on the line ``q = lambda t_Ci``
    from the camera centre (``lambda = 0``, Tsai's Eq. 15, where the camera's rotation error acts on
    the camera-to-pattern lever) to the grid origin (``lambda = 1``, where the tracker's acts on the
    longer marker-to-pattern one) the residual is linear in ``lambda``, and the ``lambda`` with the
    smallest residual is taken (:func:`~endolab.solvers.handeye_pipeline.ayc_rotation_first`). So the
    translation adapts to whichever sensor's rotation error dominates; with the rotation fixed the
    all-pairs translation equations of Tsai's form are the ``lambda = 0`` case and the absolute form's
    at the grid origin the ``lambda = 1`` case. Dimensionless rotation rows are never mixed with
    millimetre rows, so the result does not depend on the unit of length. O(N) in time and memory.
``"opencv-tsai"``, ``"opencv-park"``, ``"opencv-horaud"``, ``"opencv-andreff"``, ``"opencv-daniilidis"``
    ``cv2.calibrateHandEye`` with ``R/t_gripper2base = T_tracker_scope`` and
    ``R/t_target2cam = T_cam_grid``; its ``cam2gripper`` is ``T_scope_cam`` (translated here, once).

Motion pairs
------------
The pair-based methods (``tsai``, ``park``, ``daniilidis``) use the pairs ``i < j`` of ``pairs=``
(``"all"``, OpenCV's choice, or ``"consecutive"``) that rotate by at least ``min_pair_rotation_deg``
(0 by default) and at most ``max_pair_rotation_deg`` (175 deg by default), the tracker's motion
``A_ij`` and the camera's ``B_ij`` alike. Near a half turn the sign of a pair's quaternion (Tsai's
``2 sin(theta/2) axis``, Daniilidis' dual quaternion) and the direction of its rotation vector (Park)
are decided by the noise, separately for the tracker and the camera, so such a pair enters Tsai's
Eq. 12 with the wrong sign: 180 deg is Tsai's singular point for motions. With a wide rotation range
(N = 100 poses, up to ~175 pairs beyond 175 deg) the published all-pairs Tsai then fails where the
selection does not; ``max_pair_rotation_deg=180`` restores it. The diagnostics report the pairs used
(``n_pairs``), dropped by either bound (``n_pairs_dropped``) and beyond the upper one
(``n_pairs_above_max``). This is about the motions between poses, not about the scope-to-camera
mounting ``T_scope_cam`` itself. OpenCV >= 4.10's ``CALIB_HAND_EYE_TSAI`` (opencv/opencv#24897;
``calibrateHandEyeTsai`` in calib3d's ``calibration_handeye.cpp``) forms all pairs ``i < j`` with
``Hg_ij = inv(Hg_j) Hg_i`` and ``Hc_ij = Hc_j inv(Hc_i)`` and skips every pair whose
``|2 rot2quatMinimal|`` of either motion is below 0.3 or above 1.7 (a rotation outside about
17.2-116.4 deg) before Eq. 12 and, with the same pairs, Eq. 15; its Park and Daniilidis use every
pair. ``min_pair_rotation_deg=17.2531, max_pair_rotation_deg=116.4218`` (``2 asin(0.15)``, ``2 asin(0.85)``)
gives OpenCV's Tsai.

Maximum likelihood on the raw measurements
------------------------------------------
The closed forms treat one side as exact. The refinement (``refine=True``, the default when a noise
model is given) maximises the likelihood of everything that was measured, with the true tracker poses
as nuisance parameters (they are never treated as exact):

* tracker: ``R_meas = R_true exp(w)``, ``t_meas = t_true + rho`` with ``(w [rad], rho [mm])``
  Gaussian, covariance from :class:`PoseNoise`;
* camera, either the poses ``T_cam_grid`` with a :class:`PoseNoise` (``camera_noise=``), or the raw
  corners (``corners=``, :class:`CornerObservations`): ``u_ij = project(T_cam_grid_i p_j) + e``,
  ``e ~ N(0, sigma_px^2 I)`` through the :class:`~endolab.camera.CameraModel` (any distortion model,
  image rotation included), with the predicted ``T_cam_grid_i = X^-1 A_i^-1 Y``.

The unknowns are ``X = T_scope_cam``, ``Y = T_tracker_grid`` (12) and the N true tracker poses
(6 N). Levenberg-Marquardt eliminates the per-pose blocks by their Schur complement (as bundle
adjustment does), so an iteration costs O(N). At convergence the inverse of the reduced normal matrix
is the covariance of ``(X, Y)`` in the perturbation coordinates ``X = X_hat (+) (w, rho)``, i.e.
``R = R_hat exp(w)``, ``t = t_hat + rho``; it is the Cramér-Rao bound evaluated at the estimate
(:mod:`endolab.solvers.bounds`).

Robust option
-------------
``robust=True`` (needs ``rng=``): RANSAC over minimal sets of 3 poses (the ``"kronecker"`` closed
form), each pose scored by the chi-square of its pose-level consistency residual under the noise model
(the tracker-pose nuisance eliminated to first order), MSAC scoring and a local-optimisation refit on
the inliers; then the ML refinement on the inliers, and every pose re-classified at the ML estimate
against the chi-square quantile ``1 - outlier_alpha`` of its own residual count (re-fit until the
inlier set is stable). ``diagnostics.outlier_flags`` says which poses were rejected. With corner input
the RANSAC stage uses the camera poses with the covariance their corners imply.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from .. import se3
from ..errors import DegenerateInputError, InputError
from ._common import check_choice, check_threshold
from .handeye_model import (
    MIN_AXIS_SPREAD_DEG,
    MIN_ROTATION_DEG,
    CornerObservations,
    PoseNoise,
    check_diversity,
    log_rotation,
    motion_diversity,
    polar,
    quat_multiply,
)
from .handeye_pipeline import (
    ClosedForm,
    HandEyeDiagnostics,
    HandEyeInputs,
    MLReport,
    check_inputs,
    check_options,
    kronecker_closed_form,
    run_pipeline,
)

__all__ = [
    "PoseNoise",
    "CornerObservations",
    "MLReport",
    "HandEyeDiagnostics",
    "HandEyeResult",
    "HAND_EYE_METHODS",
    "MAX_PAIR_ROTATION_DEG",
    "solve_hand_eye",
    "motion_diversity",
]


HAND_EYE_METHODS = (
    "kronecker",
    "tsai",
    "park",
    "daniilidis",
    "opencv-tsai",
    "opencv-park",
    "opencv-horaud",
    "opencv-andreff",
    "opencv-daniilidis",
)
_PAIR_SELECTIONS = ("all", "consecutive")
MAX_PAIR_ROTATION_DEG = 175.0  # pair methods skip motions near a half turn (module docstring, "Motion pairs")


# ==================================================================================================
# results


@dataclass(frozen=True, eq=False)
class HandEyeResult:
    """Result of :func:`solve_hand_eye`.

    Attributes
    ----------
    T_scope_cam : numpy.ndarray, shape (4, 4)
        Camera to scope marker (OpenCV's ``cam2gripper``), mm.
    T_tracker_grid : numpy.ndarray, shape (4, 4)
        The static pattern in the tracker, a by-product (ML nuisance, or the chordal mean of
        ``T_tracker_scope[i] @ T_scope_cam @ T_cam_grid[i]`` for a closed form), mm.
    method : str
    refined : bool
        True if the ML refinement produced the estimate.
    diagnostics : HandEyeDiagnostics
    """

    T_scope_cam: np.ndarray
    T_tracker_grid: np.ndarray
    method: str
    refined: bool
    diagnostics: HandEyeDiagnostics


# ==================================================================================================
# public solver


def solve_hand_eye(
    T_tracker_scope: ArrayLike,
    T_cam_grid: ArrayLike | None = None,
    *,
    method: str = "kronecker",
    tracker_noise: PoseNoise | None = None,
    camera_noise: PoseNoise | None = None,
    corners: CornerObservations | None = None,
    refine: bool | None = None,
    robust: bool = False,
    rng: np.random.Generator | None = None,
    pairs: str = "all",
    min_pair_rotation_deg: float = 0.0,
    max_pair_rotation_deg: float = MAX_PAIR_ROTATION_DEG,
    min_rotation_deg: float = MIN_ROTATION_DEG,
    min_axis_spread_deg: float = MIN_AXIS_SPREAD_DEG,
    outlier_alpha: float = 1e-3,
    max_iterations: int = 50,
) -> HandEyeResult:
    """Hand-eye calibration ``T_scope_cam`` of a tracked endoscope viewing a static pattern (AX = XB).

    ``T_scopej_scopei @ T_scope_cam == T_scope_cam @ T_camj_cami`` for every motion pair; see the
    module docstring for the methods (Tsai & Lenz 1989; Park & Martin 1994; Daniilidis 1999; the
    all-pairs Kronecker method; OpenCV's five), the ML refinement and the robust option.

    Parameters
    ----------
    T_tracker_scope : array_like, shape (N, 4, 4)
        Scope-marker poses reported by the tracker (OpenCV's ``gripper2base``), mm; N >= 3.
    T_cam_grid : array_like, shape (N, 4, 4), optional
        Pattern poses in the camera (OpenCV's ``rvec, tvec`` = ``target2cam``), mm. May be omitted
        when ``corners`` is given (then estimated per view from the corners).
    method : str
        Closed form, one of :data:`HAND_EYE_METHODS`; also the start of the ML refinement.
    tracker_noise : PoseNoise, optional
        Noise of ``T_tracker_scope``. Needed for the refinement, the covariance and the robust option.
    camera_noise : PoseNoise, optional
        Noise of ``T_cam_grid`` (pose input).
    corners : CornerObservations, optional
        Raw corners per view with the camera model and pixel noise (raw input; used by the ML
        instead of ``T_cam_grid``). Give this or ``camera_noise``.
    refine : bool, optional
        Maximum-likelihood refinement on the raw measurements; default: whenever a noise model is
        given.
    robust : bool
        RANSAC over minimal pose sets, then ML on the inliers with re-classification (needs ``rng``
        and a noise model).
    rng : numpy.random.Generator, optional
        Randomness of the robust option.
    pairs : {"all", "consecutive"}
        Motion pairs of the pair-based methods (``tsai``, ``park``, ``daniilidis``); ``all`` is
        OpenCV's choice. ``kronecker`` always uses all pairs (through the absolute form).
    min_pair_rotation_deg, max_pair_rotation_deg : float
        Pair-based methods drop pairs whose tracker or camera motion rotates less than the first or
        more than the second, deg (module docstring, "Motion pairs"); ``kronecker`` and OpenCV's
        methods ignore them.
    min_rotation_deg, min_axis_spread_deg : float
        Degeneracy thresholds (see :func:`motion_diversity`), deg.
    outlier_alpha : float
        False-alarm probability of the per-pose chi-square outlier test.
    max_iterations : int
        Iteration limit of the refinement.

    Returns
    -------
    HandEyeResult

    Raises
    ------
    InputError
        Shapes, NaN, non-rigid matrices, mismatched lengths, fewer than 3 poses, unknown method,
        a missing noise model for ``refine`` / ``robust``.
    DegenerateInputError
        Pure translations, rotations about one axis only ("rotate the endoscope about a second
        axis", with the measured axis spread), or no consistent pose set (robust).
    ConvergenceError
        The refinement did not converge, or moved a corner out of the camera model's validity region.
    """
    check_choice(method, HAND_EYE_METHODS, "method")
    check_choice(pairs, _PAIR_SELECTIONS, "pairs")
    inp = check_inputs(
        T_tracker_scope, T_cam_grid, tracker_noise=tracker_noise, camera_noise=camera_noise, corners=corners
    )
    opt = check_options(inp, refine, robust, rng, outlier_alpha, max_iterations)
    info = check_diversity(inp.A[:, :3, :3], "T_tracker_scope", min_rotation_deg, min_axis_spread_deg)
    bounds = _pair_bounds(min_pair_rotation_deg, max_pair_rotation_deg)
    closed = _hand_eye_closed_form(method, pairs, bounds, info)
    X, Y, refined, diag = run_pipeline(inp, closed, opt, info)
    return HandEyeResult(X, Y, method, refined, diag)


def _pair_bounds(min_deg: float, max_deg: float) -> tuple[float, float]:
    lo = check_threshold(min_deg, "min_pair_rotation_deg")
    hi = check_threshold(max_deg, "max_pair_rotation_deg")
    if not lo < hi:
        raise InputError(
            f"min_pair_rotation_deg ({lo:g}) must be below max_pair_rotation_deg ({hi:g}); "
            "widen the range of pair rotations"
        )
    return lo, hi


def _hand_eye_closed_form(method: str, pairs: str, bounds: tuple[float, float], info: dict) -> ClosedForm:
    def closed(inp: HandEyeInputs, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if method == "kronecker":
            return kronecker_closed_form(inp, idx, info)
        A, C = inp.A[idx], inp.C[idx]
        if method.startswith("opencv-"):
            X = _opencv_hand_eye(A, C, method)
            info.update(pair_selection="all")
        else:
            pr = _motion_pairs(A, C, pairs, *bounds)
            X = {"tsai": _tsai, "park": _park, "daniilidis": _daniilidis}[method](pr)
            info.update(
                pair_selection=pairs,
                n_pairs=len(pr.i),
                n_pairs_dropped=pr.n_dropped,
                n_pairs_above_max=pr.n_above_max,
                pair_rotation_deg_median=float(np.median(pr.angle_deg)),
            )
        return X, _mean_T(A @ X @ C)

    return closed


def _mean_T(T: np.ndarray) -> np.ndarray:
    R = polar(T[:, :3, :3].sum(0))  # chordal L2 mean
    return se3.from_R_t(R, T[:, :3, 3].mean(0), check=False)


# ==================================================================================================
# closed forms for AX = XB (motion pairs)


@dataclass(frozen=True)
class _Pairs:
    i: np.ndarray
    j: np.ndarray
    RA: np.ndarray  # (P, 3, 3) T_scopej_scopei
    tA: np.ndarray
    RB: np.ndarray  # (P, 3, 3) T_camj_cami
    tB: np.ndarray
    angle_deg: np.ndarray
    n_dropped: int
    n_above_max: int


def _motion_pairs(A: np.ndarray, C: np.ndarray, selection: str, min_deg: float, max_deg: float) -> _Pairs:
    """OpenCV's pairs: ``A_ij = inv(A_j) A_i`` (T_scopej_scopei), ``B_ij = C_j inv(C_i)`` (T_camj_cami),
    kept where both motions rotate by ``min_deg`` to ``max_deg``."""
    n = len(A)
    if selection == "all":
        i, j = np.triu_indices(n, 1)
    else:
        i, j = np.arange(n - 1), np.arange(1, n)
    Aij = se3.inv(A[j], check=False) @ A[i]
    Bij = C[j] @ se3.inv(C[i], check=False)
    ang = np.degrees(np.linalg.norm(log_rotation(Aij[:, :3, :3]), axis=1))
    ang_B = np.degrees(np.linalg.norm(log_rotation(Bij[:, :3, :3]), axis=1))
    above = (ang > max_deg) | (ang_B > max_deg)
    keep = (ang >= min_deg) & (ang_B >= min_deg) & ~above
    if keep.sum() < 2:
        raise DegenerateInputError(
            f"only {int(keep.sum())} motion pair(s) rotate by {min_deg:g}-{max_deg:g} deg "
            "(min_pair_rotation_deg, max_pair_rotation_deg); widen the range or add poses with other "
            "rotations"
        )
    Aij, Bij = Aij[keep], Bij[keep]
    return _Pairs(
        i[keep],
        j[keep],
        Aij[:, :3, :3],
        Aij[:, :3, 3],
        Bij[:, :3, :3],
        Bij[:, :3, 3],
        ang[keep],
        int((~keep).sum()),
        int(above.sum()),
    )


def _pair_translation(pr: _Pairs, R: np.ndarray) -> np.ndarray:
    """Least squares ``(R_A - I) t_X = R_X t_B - t_A`` over the pairs (Tsai & Lenz Eq. 15)."""
    M = (pr.RA - np.eye(3)).reshape(-1, 3)
    b = (pr.tB @ R.T - pr.tA).reshape(-1)
    return np.linalg.lstsq(M, b, rcond=None)[0]


def _tsai(pr: _Pairs) -> np.ndarray:
    Pg = 2.0 * se3.quat_from_R(pr.RA)[:, 1:]
    Pc = 2.0 * se3.quat_from_R(pr.RB)[:, 1:]
    Pcg_ = np.linalg.lstsq(se3.hat(Pg + Pc).reshape(-1, 3), (Pc - Pg).reshape(-1), rcond=None)[0]  # Eq. 12
    q = Pcg_ / np.sqrt(1.0 + Pcg_ @ Pcg_)  # Eq. 14, Pcg / 2
    w = np.sqrt(max(1.0 - q @ q, 0.0))
    R = 2.0 * np.outer(q, q) + 2.0 * w * se3.hat(q) + (1.0 - 2.0 * q @ q) * np.eye(3)
    return se3.from_R_t(R, _pair_translation(pr, R), check=False)


def _park(pr: _Pairs) -> np.ndarray:
    a, b = log_rotation(pr.RA), log_rotation(pr.RB)
    M = b.T @ a  # sum b a^T
    lam, V = np.linalg.eigh(M.T @ M)
    if lam[0] <= 1e-12 * lam[2]:
        raise DegenerateInputError("Park-Martin: M^T M is singular; rotate the endoscope about a second axis")
    R = V @ np.diag(lam**-0.5) @ V.T @ M.T
    return se3.from_R_t(R, _pair_translation(pr, R), check=False)


def _dual_quat(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = se3.quat_from_R(R)
    qt = np.concatenate([np.zeros(t.shape[:-1] + (1,)), t], -1)
    return q, 0.5 * quat_multiply(qt, q)


def _daniilidis(pr: _Pairs) -> np.ndarray:
    qa, qa_ = _dual_quat(pr.RA, pr.tA)
    qb, qb_ = _dual_quat(pr.RB, pr.tB)
    a, b, a_, b_ = qa[:, 1:], qb[:, 1:], qa_[:, 1:], qb_[:, 1:]
    T = np.zeros((len(a), 6, 8))  # Eq. 31
    T[:, :3, 0], T[:, :3, 1:4] = a - b, se3.hat(a + b)
    T[:, 3:, 0], T[:, 3:, 1:4] = a_ - b_, se3.hat(a_ + b_)
    T[:, 3:, 4], T[:, 3:, 5:8] = a - b, se3.hat(a + b)
    v = np.linalg.svd(T.reshape(-1, 8), full_matrices=False)[2].T
    u1, v1, u2, v2 = v[:4, 6], v[4:, 6], v[:4, 7], v[4:, 7]
    ca, cb, cc = u1 @ v1, u1 @ v2 + u2 @ v1, u2 @ v2  # Eq. 34, 35
    disc = np.sqrt(max(cb * cb - 4 * ca * cc, 0.0))
    if abs(ca) < 1e-300:
        raise DegenerateInputError("Daniilidis: degenerate quadratic; add poses rotating about a second axis")
    roots = ((-cb + disc) / (2 * ca), (-cb - disc) / (2 * ca))
    vals = [s * s * (u1 @ u1) + 2 * s * (u1 @ u2) + u2 @ u2 for s in roots]
    k = int(np.argmax(vals))
    lam2 = np.sqrt(1.0 / vals[k])
    dq = roots[k] * lam2 * v[:, 6] + lam2 * v[:, 7]
    q, q_ = dq[:4], dq[4:]
    R = se3.R_from_quat(q / np.linalg.norm(q))  # normalised first
    t = 2.0 * quat_multiply(q_, q * [1, -1, -1, -1])[1:]
    return se3.from_R_t(R, t, check=False)


_OPENCV_HAND_EYE = {
    "opencv-tsai": "CALIB_HAND_EYE_TSAI",
    "opencv-park": "CALIB_HAND_EYE_PARK",
    "opencv-horaud": "CALIB_HAND_EYE_HORAUD",
    "opencv-andreff": "CALIB_HAND_EYE_ANDREFF",
    "opencv-daniilidis": "CALIB_HAND_EYE_DANIILIDIS",
}


def _opencv_hand_eye(A: np.ndarray, C: np.ndarray, method: str) -> np.ndarray:
    # OpenCV's gripper2base is T_tracker_scope, target2cam is T_cam_grid, cam2gripper is T_scope_cam
    R, t = cv2.calibrateHandEye(
        list(A[:, :3, :3].copy()),
        list(A[:, :3, 3:4].copy()),
        list(C[:, :3, :3].copy()),
        list(C[:, :3, 3:4].copy()),
        method=getattr(cv2, _OPENCV_HAND_EYE[method]),
    )
    T = se3.from_R_t(np.asarray(R, float), np.asarray(t, float).reshape(3), check=False)
    if not np.all(np.isfinite(T)):
        raise DegenerateInputError(f"cv2.calibrateHandEye ({method}) returned NaN; the poses are degenerate")
    return T
