"""Independent reference implementations ("anchors") that endolab's solvers are measured against.

Each anchor is written from its method's paper or library documentation with numpy, scipy and OpenCV
only: no endolab code (a shared helper would hide a shared mistake). Each takes and returns what the
endolab solver it anchors takes and returns, with endolab's frame names (``docs/conventions.md``,
``T_dst_src @ p_src = p_dst``; mm, rad):

==================  ========================================  ============================
anchor              compared with                             returns
==================  ========================================  ============================
opencv_hand_eye     solve_hand_eye tsai, park, daniilidis     T_scope_cam
opencv_robot_world  solve_robot_world shah, li                T_scope_cam, T_tracker_grid
kronecker_hand_eye  solve_hand_eye kronecker                  T_scope_cam
ml_hand_eye         solve_hand_eye with noise models (ML)     T_scope_cam, T_tracker_grid
ml_pivot            solve_pivot weighted                      p_tool_tip, p_tracker_pivot
ml_invariant_point  solve_invariant_point with cov_cam_point  T_scope_cam, p_tracker_point
==================  ========================================  ============================

Pose noise (the convention of endolab's ``PoseNoise``): a measured pose is ``(R exp([w]), t + rho)`` of
the true ``(R, t)``, ``(w [rad], rho [mm]) ~ N(0, Sigma)``, ``Sigma`` 6 x 6, rotation first, ``w`` in
the body (``src``) frame and ``rho`` in the ``dst`` frame; one per pose ``(N, 6, 6)`` or shared.

The maximum-likelihood anchors treat the true tracked poses as nuisance parameters and eliminate them
to first order: with a measurement residual ``r_i(theta)`` (zero for the true poses and parameters)
and the tracker-noise Jacobian ``G_i = d r_i / d xi_i``, the profile likelihood of ``theta`` is
``sum_i r_i^T (S_i + G_i Sigma_i G_i^T)^-1 r_i`` (``S_i`` the covariance of the other measurement),
the Gauss-Helmert / total-least-squares cost, exact to first order in the noise. It is minimised by
``scipy.optimize.least_squares`` (MINPACK Levenberg-Marquardt, finite-difference Jacobian) with the
covariance re-evaluated at every parameter value.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

__all__ = [
    "HandEyeAnchor",
    "PivotAnchor",
    "InvariantPointAnchor",
    "opencv_hand_eye",
    "opencv_robot_world",
    "kronecker_hand_eye",
    "ml_hand_eye",
    "ml_pivot",
    "ml_invariant_point",
]

_LSQ = dict(method="lm", x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000)


@dataclass(frozen=True)
class HandEyeAnchor:
    """``T_scope_cam`` (4, 4) mm, ``T_tracker_grid`` (4, 4) mm (None for AX = XB closed forms), the
    cost evaluations of an iterative anchor (0 for a closed form)."""

    T_scope_cam: np.ndarray
    T_tracker_grid: np.ndarray | None
    nfev: int = 0


@dataclass(frozen=True)
class PivotAnchor:
    """``p_tool_tip`` (3,) mm in the tool frame, ``p_tracker_pivot`` (3,) mm, cost evaluations."""

    p_tool_tip: np.ndarray
    p_tracker_pivot: np.ndarray
    nfev: int


@dataclass(frozen=True)
class InvariantPointAnchor:
    """``T_scope_cam`` (4, 4) mm, ``p_tracker_point`` (3,) mm, cost evaluations."""

    T_scope_cam: np.ndarray
    p_tracker_point: np.ndarray
    nfev: int


# --------------------------------------------------------------------------------------------------
# small SE(3) pieces (own copies on purpose)


def _T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = np.zeros(R.shape[:-2] + (4, 4))
    out[..., :3, :3], out[..., :3, 3], out[..., 3, 3] = R, t, 1.0
    return out


def _inv(T: np.ndarray) -> np.ndarray:
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return _T(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def _nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation closest to ``M`` in the Frobenius norm (SVD, reflection removed)."""
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def _skew(v: np.ndarray) -> np.ndarray:
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


def _exp(w: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(w).as_matrix()


def _log(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


def _chol_whiten(S: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``L^-1 r`` per pose with ``L L^T = S`` (N, d, d), flattened: unit-variance residuals."""
    return np.linalg.solve(np.linalg.cholesky(S), r[..., None])[..., 0].ravel()


def _covariances(cov: np.ndarray, n: int, d: int, name: str) -> np.ndarray:
    c = np.asarray(cov, float)
    c = np.broadcast_to(c, (n, d, d)) if c.shape == (d, d) else c
    if c.shape != (n, d, d):
        raise ValueError(f"{name} must be ({d}, {d}) or ({n}, {d}, {d}); got {np.shape(cov)}")
    return c


# --------------------------------------------------------------------------------------------------
# OpenCV


_CV_HAND_EYE = {
    "TSAI": cv2.CALIB_HAND_EYE_TSAI,
    "PARK": cv2.CALIB_HAND_EYE_PARK,
    "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


def _cv_rotvecs_and_translations(T: np.ndarray) -> tuple[list, list]:
    return [r.reshape(3, 1) for r in _log(T[:, :3, :3])], [t.reshape(3, 1) for t in T[:, :3, 3]]


def opencv_hand_eye(
    T_tracker_scope: np.ndarray, T_cam_grid: np.ndarray, method: str = "TSAI"
) -> HandEyeAnchor:
    """``cv2.calibrateHandEye`` (AX = XB) in endolab's frames.

    OpenCV's names (its calib3d documentation): ``gripper2base`` maps gripper coordinates to the robot
    base, so it is ``T_tracker_scope`` (the scope marker is the gripper, the tracker the base);
    ``target2cam`` maps the target into the camera, ``T_cam_grid`` (OpenCV's ``rvec, tvec``); the result
    ``cam2gripper`` is ``T_scope_cam``. The rotations are passed as rotation vectors (3, 1), the form
    ``cv2.solvePnP`` returns, so this path does not share endolab's 3 x 3 hand-over.

    Parameters
    ----------
    T_tracker_scope, T_cam_grid : numpy.ndarray, shape (N, 4, 4)
        Measured poses, mm; N >= 3.
    method : {"TSAI", "PARK", "DANIILIDIS"}

    Returns
    -------
    HandEyeAnchor
        ``T_scope_cam``; ``T_tracker_grid`` is None.
    """
    rA, tA = _cv_rotvecs_and_translations(np.asarray(T_tracker_scope, float))
    rC, tC = _cv_rotvecs_and_translations(np.asarray(T_cam_grid, float))
    R, t = cv2.calibrateHandEye(rA, tA, rC, tC, method=_CV_HAND_EYE[method])
    return HandEyeAnchor(_T(np.asarray(R, float), np.asarray(t, float).ravel()), None)


def opencv_robot_world(
    T_tracker_scope: np.ndarray, T_cam_grid: np.ndarray, method: str = "SHAH"
) -> HandEyeAnchor:
    """``cv2.calibrateRobotWorldHandEye`` (AX = ZB) in endolab's frames.

    OpenCV solves ``world2cam_i @ base2world = gripper2cam @ base2gripper_i``. With the pattern as the
    world, the tracker as the base and the scope marker as the gripper: ``world2cam = T_cam_grid``,
    ``base2gripper = T_scope_tracker = inv(T_tracker_scope)``; it returns ``base2world = T_grid_tracker``
    and ``gripper2cam = T_cam_scope``, inverted here into ``T_tracker_grid`` and ``T_scope_cam``.

    Parameters
    ----------
    T_tracker_scope, T_cam_grid : numpy.ndarray, shape (N, 4, 4)
        Measured poses, mm; N >= 3.
    method : {"SHAH", "LI"}

    Returns
    -------
    HandEyeAnchor
    """
    flag = {"SHAH": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "LI": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}[method]
    rW, tW = _cv_rotvecs_and_translations(np.asarray(T_cam_grid, float))
    rB, tB = _cv_rotvecs_and_translations(_inv(np.asarray(T_tracker_scope, float)))
    R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(rW, tW, rB, tB, method=flag)
    T_grid_tracker = _T(np.asarray(R_bw, float), np.asarray(t_bw, float).ravel())
    T_cam_scope = _T(np.asarray(R_gc, float), np.asarray(t_gc, float).ravel())
    return HandEyeAnchor(_inv(T_cam_scope), _inv(T_grid_tracker))


# --------------------------------------------------------------------------------------------------
# Kronecker null space


def kronecker_hand_eye(
    T_tracker_scope: np.ndarray, T_cam_grid: np.ndarray, pairs: str = "all"
) -> HandEyeAnchor:
    """AX = XB by the Kronecker product: the rotation from a null space, then the translation.

    Motion pairs ``A = T_scopej_scopei = inv(T_tracker_scope[j]) T_tracker_scope[i]`` and
    ``B = T_camj_cami = T_cam_grid[j] inv(T_cam_grid[i])`` satisfy ``A X = X B``. With the column-stacking
    ``vec``, ``vec(R_A R_X) = (I (x) R_A) vec(R_X)`` and ``vec(R_X R_B) = (R_B^T (x) I) vec(R_X)``, so
    ``vec(R_X)`` spans the null space of the stacked ``(I (x) R_A - R_B^T (x) I)`` (9 P x 9): the right
    singular vector of its smallest singular value, scaled to ``det = +1`` and projected on SO(3). Then
    ``(R_A - I) t_X = R_X t_B - t_A`` by linear least squares over the pairs (Andreff et al. 2001).

    Parameters
    ----------
    T_tracker_scope, T_cam_grid : numpy.ndarray, shape (N, 4, 4)
        As :func:`opencv_hand_eye`.
    pairs : {"all", "consecutive"}
        The motion pairs: every ``i < j`` (OpenCV's choice) or neighbours only.

    Returns
    -------
    HandEyeAnchor
        ``T_scope_cam`` only.
    """
    A_abs, C_abs = np.asarray(T_tracker_scope, float), np.asarray(T_cam_grid, float)
    n = len(A_abs)
    i, j = np.triu_indices(n, 1) if pairs == "all" else (np.arange(n - 1), np.arange(1, n))
    A = _inv(A_abs[j]) @ A_abs[i]
    B = C_abs[j] @ _inv(C_abs[i])
    RA, RB, I3 = A[:, :3, :3], B[:, :3, :3], np.eye(3)
    # kron(I, R_A)[3a+k, 3b+l] = I[a, b] R_A[k, l];  kron(R_B^T, I)[3a+k, 3b+l] = R_B[b, a] I[k, l]
    K = np.einsum("ab,pkl->pakbl", I3, RA) - np.einsum("pba,kl->pakbl", RB, I3)
    v = np.linalg.svd(K.reshape(-1, 9), full_matrices=False)[2][-1]
    M = v.reshape(3, 3, order="F")  # column-stacking vec
    M *= np.sign(np.linalg.det(M))
    R = _nearest_rotation(M)
    lhs = (RA - I3).reshape(-1, 3)
    rhs = (B[:, :3, 3] @ R.T - A[:, :3, 3]).ravel()
    t = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return HandEyeAnchor(_T(R, t), None)


# --------------------------------------------------------------------------------------------------
# maximum likelihood (scipy.optimize.least_squares)


def _he_residuals(X: np.ndarray, Y: np.ndarray, A: np.ndarray, C: np.ndarray):
    """Camera-pose residuals ``C_meas (-) inv(X) inv(A) Y`` (N, 6) and their tracker Jacobians (N, 6, 6).

    With ``s_i = R_A^T (t_Y - t_A)``: perturbing ``A -> (R_A exp(dw), t_A + drho)`` moves the residual by
    ``G = [[R_Y^T R_A, 0], [-R_X^T [s]_x, R_X^T R_A^T]] (dw, drho)`` (first order; the residual
    rotation is small).
    """
    P = _inv(X) @ _inv(A) @ Y
    r = np.concatenate(
        [_log(np.swapaxes(P[:, :3, :3], 1, 2) @ C[:, :3, :3]), C[:, :3, 3] - P[:, :3, 3]], axis=1
    )
    RA, RXt = A[:, :3, :3], X[:3, :3].T
    s = np.einsum("nji,nj->ni", RA, Y[:3, 3] - A[:, :3, 3])
    G = np.zeros((len(A), 6, 6))
    G[:, :3, :3] = Y[:3, :3].T @ RA
    G[:, 3:, :3] = -RXt @ _skew(s)
    G[:, 3:, 3:] = RXt @ np.swapaxes(RA, 1, 2)
    return r, G


def ml_hand_eye(
    T_tracker_scope: np.ndarray,
    T_cam_grid: np.ndarray,
    *,
    tracker_cov: np.ndarray,
    camera_cov: np.ndarray,
    T_scope_cam0: np.ndarray | None = None,
    T_tracker_grid0: np.ndarray | None = None,
) -> HandEyeAnchor:
    """Maximum likelihood of ``T_scope_cam`` and ``T_tracker_grid`` (static pattern) given both pose noises.

    Model: ``T_cam_grid[i] = inv(X) inv(A_i) Y`` for the true scope poses ``A_i``, both measured with
    full per-pose covariances; the residual ``r_i = T_cam_grid[i] (-) inv(X) inv(T_tracker_scope[i]) Y``
    has covariance ``camera_cov[i] + G_i tracker_cov[i] G_i^T`` (``G_i`` in :func:`_he_residuals`), and
    ``sum_i r_i^T (..)^-1 r_i`` is minimised over ``X = X0 (+) (w_X, rho_X)``, ``Y = Y0 (+) (w_Y, rho_Y)``.

    Parameters
    ----------
    T_tracker_scope, T_cam_grid : numpy.ndarray, shape (N, 4, 4)
        Measured poses, mm.
    tracker_cov, camera_cov : numpy.ndarray, shape (6, 6) or (N, 6, 6)
        Their noise covariances (rad^2, rad mm, mm^2), the convention of the module docstring.
    T_scope_cam0, T_tracker_grid0 : numpy.ndarray, shape (4, 4), optional
        Start; default :func:`kronecker_hand_eye` and the chordal mean of ``A_i X C_i``.

    Returns
    -------
    HandEyeAnchor
    """
    A, C = np.asarray(T_tracker_scope, float), np.asarray(T_cam_grid, float)
    n = len(A)
    SA, SC = _covariances(tracker_cov, n, 6, "tracker_cov"), _covariances(camera_cov, n, 6, "camera_cov")
    X0 = kronecker_hand_eye(A, C).T_scope_cam if T_scope_cam0 is None else np.asarray(T_scope_cam0, float)
    if T_tracker_grid0 is None:
        Ys = A @ X0 @ C
        Y0 = _T(_nearest_rotation(Ys[:, :3, :3].sum(0)), Ys[:, :3, 3].mean(0))
    else:
        Y0 = np.asarray(T_tracker_grid0, float)

    def unpack(th):
        X = _T(X0[:3, :3] @ _exp(th[:3]), X0[:3, 3] + th[3:6])
        return X, _T(Y0[:3, :3] @ _exp(th[6:9]), Y0[:3, 3] + th[9:])

    def fun(th):
        r, G = _he_residuals(*unpack(th), A, C)
        return _chol_whiten(SC + G @ SA @ np.swapaxes(G, 1, 2), r)

    sol = least_squares(fun, np.zeros(12), **_LSQ)
    X, Y = unpack(sol.x)
    return HandEyeAnchor(X, Y, int(sol.nfev))


def ml_pivot(T_tracker_tool: np.ndarray, *, tracker_cov: np.ndarray) -> PivotAnchor:
    """Maximum likelihood pivot calibration given the full tracker pose covariance.

    ``e_i = R_i p_tool_tip + t_i - p_tracker_pivot`` vanishes for the true poses; a pose error
    ``(w, rho)`` moves it by ``G_i (w, rho)``, ``G_i = [-R_i [p_tool_tip]_x, I]``, so
    ``sum_i e_i^T (G_i Sigma_i G_i^T)^-1 e_i`` is minimised, from the algebraic least squares
    ``[R_i, -I] (p, q) = -t_i``.

    Parameters
    ----------
    T_tracker_tool : numpy.ndarray, shape (N, 4, 4)
        Measured tool poses, mm.
    tracker_cov : numpy.ndarray, shape (6, 6) or (N, 6, 6)

    Returns
    -------
    PivotAnchor
    """
    T = np.asarray(T_tracker_tool, float)
    n = len(T)
    S = _covariances(tracker_cov, n, 6, "tracker_cov")
    R, t = T[:, :3, :3], T[:, :3, 3]
    design = np.concatenate([R, -np.broadcast_to(np.eye(3), (n, 3, 3))], axis=2).reshape(-1, 6)
    x0 = np.linalg.lstsq(design, -t.ravel(), rcond=None)[0]

    def fun(x):
        p, q = x[:3], x[3:]
        G = np.concatenate([-R @ _skew(p), np.broadcast_to(np.eye(3), (n, 3, 3))], axis=2)
        return _chol_whiten(G @ S @ np.swapaxes(G, 1, 2), R @ p + t - q)

    sol = least_squares(fun, x0, **_LSQ)
    return PivotAnchor(sol.x[:3].copy(), sol.x[3:].copy(), int(sol.nfev))


def _ip_start(R: np.ndarray, t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear start: ``R_i (M p_i + t_X) - q = -t_i`` in ``(M, t_X, q)`` (15 unknowns), ``M`` made a rotation,
    then ``t_X, q`` again with it fixed."""
    n = len(p)
    kron = np.einsum("nab,nc->nabc", R, p).reshape(n, 3, 9)  # d(R_i M p_i)/d M (row-major M)
    neg_eye = -np.broadcast_to(np.eye(3), (n, 3, 3))
    sol = np.linalg.lstsq(np.concatenate([kron, R, neg_eye], axis=2).reshape(-1, 15), -t.ravel(), rcond=None)[
        0
    ]
    Rx = _nearest_rotation(sol[:9].reshape(3, 3))
    rhs = -(np.einsum("nij,nj->ni", R, p @ Rx.T) + t).ravel()
    tq = np.linalg.lstsq(np.concatenate([R, neg_eye], axis=2).reshape(-1, 6), rhs, rcond=None)[0]
    return Rx, tq[:3], tq[3:]


def ml_invariant_point(
    T_tracker_scope: np.ndarray,
    p_cam_point: np.ndarray,
    *,
    cov_cam_point: np.ndarray,
    tracker_cov: np.ndarray,
) -> InvariantPointAnchor:
    """Maximum likelihood invariant-point hand-eye calibration (paper 002, Eq. 3) given both noises.

    Camera-frame residual ``r_i = p_cam_point[i] - inv(T_i X) q`` (the triangulated point against the
    invariant point carried into the camera). With ``s_i = R_i^T (q - t_i)`` a tracker pose error
    ``(w, rho)`` moves ``inv(T_i) q`` by ``[s_i]_x w - R_i^T rho``, so ``r_i`` has covariance
    ``C_i + R_X^T G_i Sigma_i G_i^T R_X``, ``G_i = [[s_i]_x, -R_i^T]``; the cost is minimised over
    ``R_X = R_X0 exp(w_X)``, ``t_X``, ``q`` from a linear start.

    Parameters
    ----------
    T_tracker_scope : numpy.ndarray, shape (N, 4, 4)
        Measured scope poses, mm.
    p_cam_point : numpy.ndarray, shape (N, 3)
        The triangulated point in the camera per frame, mm.
    cov_cam_point : numpy.ndarray, shape (3, 3) or (N, 3, 3)
        Its covariance, mm^2.
    tracker_cov : numpy.ndarray, shape (6, 6) or (N, 6, 6)
        The scope pose noise.

    Returns
    -------
    InvariantPointAnchor
    """
    T, p = np.asarray(T_tracker_scope, float), np.asarray(p_cam_point, float)
    R, t = T[:, :3, :3], T[:, :3, 3]
    Cp = _covariances(cov_cam_point, len(T), 3, "cov_cam_point")
    S = _covariances(tracker_cov, len(T), 6, "tracker_cov")
    R0, tx0, q0 = _ip_start(R, t, p)

    def fun(x):
        Rx, tx, q = R0 @ _exp(x[:3]), tx0 + x[3:6], q0 + x[6:]
        s = np.einsum("nji,nj->ni", R, q - t)  # inv(T_i) q, scope frame
        r = p - (s - tx) @ Rx  # R_X^T (s - t_X) as rows
        G = Rx.T @ np.concatenate([_skew(s), -np.swapaxes(R, 1, 2)], axis=2)
        return _chol_whiten(Cp + G @ S @ np.swapaxes(G, 1, 2), r)

    sol = least_squares(fun, np.zeros(9), **_LSQ)
    x = sol.x
    return InvariantPointAnchor(_T(R0 @ _exp(x[:3]), tx0 + x[3:6]), q0 + x[6:], int(sol.nfev))
