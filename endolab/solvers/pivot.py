"""Pivot calibration: the tip of a tracked tool from poses recorded while it pivots about its tip.

Model (``docs/conventions.md``): ``T_tracker_tool[i] @ p_tool_tip == p_tracker_pivot`` for every pose
``i``, i.e. ``R_i p_tool_tip + t_i = p_tracker_pivot``: six unknowns, three equations per pose.

Methods (Yaniv 2015, "Which pivot calibration?", Proc. SPIE 9415, 941527):

``"algebraic"``
    Algebraic one step (Yaniv 2015, section 2.1.2): linear least squares on
    ``[R_i, -I] (p_tool_tip, p_tracker_pivot) = -t_i``. SciKit-Surgery's ``pivot_calibration_aos``.
``"sphere"``
    Sphere fitting (Yaniv 2015, section 2.1.1): the tool origins ``t_i`` lie on a sphere about the
    pivot. A geometric (orthogonal-distance) sphere fit by Gauss-Newton from Kasa's algebraic fit
    gives ``p_tracker_pivot``; the tip is the mean of ``R_i^T (p_tracker_pivot - t_i)``.
``"ransac"``
    RANSAC over minimal 3-pose samples of the algebraic system, inliers by tip residual, then the
    algebraic fit on the inliers; needs ``rng``.
``"weighted"``
    Generalised least squares under a tracker noise model. A pose error ``(w, rho)`` (the
    convention of :class:`~endolab.solvers.noise_models.PoseNoise`: ``R exp([w])``, ``t + rho``) moves
    the tip residual by ``G_i (w, rho)``, ``G_i = [-R_i [p]_x, I]``, so pose ``i``'s residual has
    covariance ``Sigma_i = G_i C_i G_i^T`` for a pose covariance ``C_i``. With the isotropic
    sigmas (``sigma_trans_mm``, ``sigma_rot_rad``: ``Sigma_i = sigma_rot^2 [R_i p]_x [R_i p]_x^T +
    sigma_trans^2 I``, a rotation error of the marker moves a tip at distance ``|p|`` by
    ``sigma_rot |p|`` across the tool axis, not along it) the weights are iterated because ``Sigma_i``
    depends on ``p`` (the fixed point of reweighting, as endolab always computed it). With
    ``tracker_noise`` (a :class:`~endolab.solvers.noise_models.PoseNoise`: isotropic, a full
    ``(6, 6)`` or ``(N, 6, 6)`` covariance or a function of the pose) the estimate minimises
    ``sum_i e_i^T Sigma_i(p)^-1 e_i`` itself, the dependence of ``Sigma_i`` on ``p`` included (the
    Gauss-Helmert cost: the maximum-likelihood estimate to first order in the noise, with the true
    poses as nuisances); reweighting stops short of it by a few per cent of the bound. It reaches the
    Cramer-Rao bound of :func:`endolab.solvers.bounds_points.crlb_pivot`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .. import se3
from .._validate import check_positive, check_rng
from ..errors import ConvergenceError, DegenerateInputError, InputError
from ._common import check_choice, sample_triples
from .noise_models import PoseNoise

__all__ = [
    "PivotResult",
    "solve_pivot",
    "pivot_rotation_spread_deg",
    "tip_covariances",
    "tip_pose_jacobian",
    "PIVOT_METHODS",
]

PIVOT_METHODS = ("algebraic", "sphere", "ransac", "weighted")
_MIN_POSES = 4
_MIN_SPREAD_DEG = 2.0  # rotation spread (deg) below which a direction of the tip is unobservable
_SIGMA_TRANS_MM, _SIGMA_ROT_RAD = 0.25, 0.005  # the default isotropic model of "weighted"


@dataclass(frozen=True)
class PivotResult:
    """Result of :func:`solve_pivot`.

    Attributes
    ----------
    p_tool_tip : numpy.ndarray, shape (3,)
        Tip in the tool (marker) frame, mm.
    p_tracker_pivot : numpy.ndarray, shape (3,)
        Pivot point in the tracker frame, mm.
    rms_mm : float
        RMS over the used poses of the Euclidean tip residual ``|R_i p_tool_tip + t_i - p_tracker_pivot|``
        (mm). SciKit-Surgery's ``residual_error`` is the RMS per coordinate, ``rms_mm / sqrt(3)``.
    rms_per_axis_mm : float
        ``rms_mm / sqrt(3)``, SciKit-Surgery's definition.
    residuals_mm : numpy.ndarray, shape (N, 3)
        Tip residuals of every pose in the tracker frame (mm), outliers included.
    inliers : numpy.ndarray of bool, shape (N,)
        Poses used in the final fit (all of them except for ``"ransac"``).
    rotation_spread_deg : numpy.ndarray, shape (3,)
        RMS rotation of the poses about their mean, per principal direction, smallest first (deg);
        the smallest must be well above zero (rotations about at least two axes).
    method : str
    n_poses : int
    """

    p_tool_tip: np.ndarray
    p_tracker_pivot: np.ndarray
    rms_mm: float
    rms_per_axis_mm: float
    residuals_mm: np.ndarray
    inliers: np.ndarray
    rotation_spread_deg: np.ndarray
    method: str
    n_poses: int


def solve_pivot(
    T_tracker_tool: ArrayLike,
    method: str | None = None,
    *,
    rng: np.random.Generator | None = None,
    inlier_threshold_mm: float | None = None,
    n_iter: int = 200,
    sigma_trans_mm: float | None = None,
    sigma_rot_rad: float | None = None,
    tracker_noise: PoseNoise | None = None,
) -> PivotResult:
    """Pivot calibration from tracked tool poses (Yaniv 2015).

    Parameters
    ----------
    T_tracker_tool : array_like, shape (N, 4, 4)
        Tool poses: map tool coordinates (mm) to tracker coordinates (mm); N >= 4.
    method : {"algebraic", "sphere", "ransac", "weighted"}, optional
        See the module docstring. Default ``"weighted"`` with ``tracker_noise``, else ``"algebraic"``.
    rng : numpy.random.Generator, optional
        Required for ``"ransac"``.
    inlier_threshold_mm : float, optional
        ``"ransac"``: a pose is an inlier when its tip residual is below this (mm). Default: three
        times the median residual of the algebraic fit (the residual scales with the tip length, so a
        fixed number does not suit every tool).
    n_iter : int
        ``"ransac"``: number of minimal samples.
    sigma_trans_mm, sigma_rot_rad : float, optional
        ``"weighted"``: isotropic tracker noise model (translation, mm; rotation per axis, rad), the
        shortcut of ``tracker_noise``. Only their ratio matters for the estimate. Defaults: 0.25 mm
        (NDI Polaris RMS, data sheet) and 0.005 rad (0.25 mm marker noise over a 50 mm marker baseline).
    tracker_noise : PoseNoise, optional
        ``"weighted"``: the tracker's pose noise (any form of
        :class:`~endolab.solvers.noise_models.PoseNoise`; a function of the pose is evaluated at the
        measured poses); the estimate is then the maximum-likelihood one (module docstring).

    Returns
    -------
    PivotResult

    Raises
    ------
    InputError
        Shapes, NaN, non-rigid matrices, fewer than 4 poses, unknown method, missing ``rng``.
    DegenerateInputError
        The tool only translated, or rotated about a single axis (a direction of the tip is then
        not observable), or RANSAC found no consensus.
    """
    T = se3.check_T(T_tracker_tool, "T_tracker_tool")
    if T.ndim != 3 or len(T) < _MIN_POSES:
        got = 1 if T.ndim == 2 else len(T)
        raise InputError(
            f"T_tracker_tool needs at least {_MIN_POSES} poses (N, 4, 4); got {got}. Record the tool "
            "while pivoting it about its tip"
        )
    method = _check_noise_options(method, sigma_trans_mm, sigma_rot_rad, tracker_noise)
    spread = rotation_spread_deg(T[:, :3, :3])
    _check_spread(spread)
    inl = np.ones(len(T), dtype=bool)
    if method == "algebraic":
        p, q = _algebraic(T)
    elif method == "sphere":
        p, q = _sphere(T)
    elif method == "ransac":
        rng = check_rng(rng)
        if inlier_threshold_mm is None:
            thr = 3.0 * float(np.median(np.linalg.norm(_residuals(T, *_algebraic(T)), axis=1)))
        else:
            thr = check_positive(inlier_threshold_mm, "inlier_threshold_mm")
        p, q, inl = _ransac(T, rng, thr, int(n_iter))
    elif tracker_noise is not None:
        p, q = _maximum_likelihood(T, tracker_noise.covariances(T))
    else:
        p, q = _weighted(
            T,
            check_positive(
                _SIGMA_TRANS_MM if sigma_trans_mm is None else sigma_trans_mm,
                "sigma_trans_mm",
                allow_zero=True,
            ),
            check_positive(
                _SIGMA_ROT_RAD if sigma_rot_rad is None else sigma_rot_rad, "sigma_rot_rad", allow_zero=True
            ),
        )
    res = _residuals(T, p, q)
    rms = float(np.sqrt(np.mean(np.sum(res[inl] ** 2, axis=1))))
    return PivotResult(p, q, rms, rms / np.sqrt(3.0), res, inl, spread, method, len(T))


def _check_noise_options(
    method: str | None, sigma_trans_mm: float | None, sigma_rot_rad: float | None, tracker_noise: object
) -> str:
    """The method, after checking that the noise options fit it."""
    if tracker_noise is None:
        return check_choice("algebraic" if method is None else method, PIVOT_METHODS, "method")
    if not isinstance(tracker_noise, PoseNoise):
        raise InputError(f"tracker_noise must be a PoseNoise; got {type(tracker_noise).__name__}")
    if method not in (None, "weighted"):
        raise InputError(f"tracker_noise is used by method='weighted' only; got method={method!r}")
    if sigma_trans_mm is not None or sigma_rot_rad is not None:
        raise InputError(
            "give tracker_noise or the isotropic sigma_trans_mm / sigma_rot_rad, not both "
            "(PoseNoise(rot_sigma_rad=..., trans_sigma_mm=...) is the isotropic model)"
        )
    return "weighted"


def pivot_rotation_spread_deg(T_tracker_tool: ArrayLike) -> np.ndarray:
    """RMS rotation of the poses about their chordal mean along each principal axis, smallest first (deg).

    The tip component along a direction ``a`` (tool frame) is observable only if the tool rotates
    about an axis other than ``a``: the eigenvalues of ``mean_i (R_i - R_bar)^T (R_i - R_bar)`` are the
    mean squared displacement (per unit length) of a tool-frame vector in each principal direction.
    All three are zero for a pure translation; the smallest is zero when all rotations share one
    axis (that axis' direction does not move).

    Parameters
    ----------
    T_tracker_tool : array_like, shape (N, 4, 4)

    Returns
    -------
    numpy.ndarray, shape (3,), deg
    """
    return rotation_spread_deg(se3.check_T(T_tracker_tool, "T_tracker_tool")[..., :3, :3])


def rotation_spread_deg(R: np.ndarray) -> np.ndarray:
    """:func:`pivot_rotation_spread_deg` for an already checked rotation stack (N, 3, 3)."""
    D = R - R.mean(axis=0)
    M = np.einsum("nki,nkj->ij", D, D) / len(R)
    ev = np.clip(np.linalg.eigvalsh(M), 0.0, None)
    return np.degrees(np.sqrt(ev))


def _check_spread(spread: np.ndarray) -> None:
    if spread[-1] < _MIN_SPREAD_DEG:
        raise DegenerateInputError(
            f"the tool hardly rotated (largest rotation spread {spread[-1]:.2f} deg): pure translation does "
            "not "
            f"determine the tip; pivot the tool about its tip by +-20 deg or more in two directions"
        )
    if spread[0] < _MIN_SPREAD_DEG:
        raise DegenerateInputError(
            "the tool rotated about one axis only (a tool-frame direction moved by "
            f"{spread[0]:.2f} deg RMS): "
            "the tip offset along that axis is not determined; pivot it about a second, non-parallel axis"
        )


def _residuals(T: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.einsum("nij,j->ni", T[:, :3, :3], p) + T[:, :3, 3] - q


def _design(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = len(T)
    A = np.concatenate([T[:, :3, :3], -np.broadcast_to(np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    return A, -T[:, :3, 3].reshape(3 * n)


def _algebraic(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaniv 2015, section 2.1.2: least squares on ``[R_i, -I] x = -t_i``."""
    A, b = _design(T)
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    return x[:3], x[3:]


def _sphere(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaniv 2015, section 2.1.1: geometric sphere fit to the tool origins, then the mean tip."""
    t = T[:, :3, 3]
    c = _fit_sphere(t)
    p = np.einsum("nji,nj->i", T[:, :3, :3], c - t) / len(T)
    return p, c


def _fit_sphere(x: np.ndarray, n_iter: int = 50) -> np.ndarray:
    """Orthogonal-distance sphere fit (Gauss-Newton on ``|x_i - c| - r``) from Kasa's algebraic fit."""
    A = np.column_stack((2 * x, np.ones(len(x))))
    sol = np.linalg.lstsq(A, np.sum(x * x, axis=1), rcond=None)[0]
    c = sol[:3]
    r = np.sqrt(max(sol[3] + c @ c, 1e-12))
    for _ in range(n_iter):
        d = x - c
        dist = np.linalg.norm(d, axis=1)
        J = np.column_stack((-d / dist[:, None], -np.ones(len(x))))
        step = np.linalg.lstsq(J, -(dist - r), rcond=None)[0]
        c, r = c + step[:3], r + step[3]
        if np.linalg.norm(step) < 1e-12 * max(1.0, r):
            break
    return c


def _ransac(
    T: np.ndarray, rng: np.random.Generator, thr: float, n_iter: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC over minimal 3-pose samples, vectorised: batched normal equations, batched residuals."""
    n, k = len(T), max(int(n_iter), 1)
    idx = sample_triples(rng, n, k)  # (K, 3)
    k = len(idx)
    R, t = T[idx, :3, :3], T[idx, :3, 3]  # (K, 3, 3, 3), (K, 3, 3)
    A = np.concatenate([R, -np.broadcast_to(np.eye(3), R.shape)], axis=3).reshape(k, 9, 6)
    b = -t.reshape(k, 9)
    H = np.swapaxes(A, 1, 2) @ A
    ok = np.linalg.cond(H) < 1e12
    if not ok.any():
        raise DegenerateInputError(
            "every RANSAC sample of 3 poses was degenerate; pivot the tool more widely"
        )
    x = np.linalg.solve(H[ok], np.einsum("kmi,km->ki", A[ok], b[ok])[..., None])[..., 0]
    Rp = (T[:, :3, :3].reshape(-1, 3) @ x[:, :3].T).reshape(n, 3, -1)  # (N, 3, K), via BLAS
    res = np.moveaxis(Rp, 2, 0) + T[None, :, :3, 3] - x[:, None, 3:]
    counts = (np.linalg.norm(res, axis=2) < thr).sum(axis=1)
    best = np.linalg.norm(res[np.argmax(counts)], axis=1) < thr
    if best.sum() < _MIN_POSES:
        raise DegenerateInputError(
            f"RANSAC pivot found no consensus of >= {_MIN_POSES} poses within {thr:.3g} mm in {n_iter} "
            "samples; "
            "raise inlier_threshold_mm or check that the tip stayed in the divot"
        )
    for _ in range(3):  # refit on the inliers, re-classify, until stable
        p, q = _algebraic(T[best])
        new = np.linalg.norm(_residuals(T, p, q), axis=1) < thr
        if new.sum() < _MIN_POSES or np.array_equal(new, best):
            break
        best = new
    p, q = _algebraic(T[best])
    return p, q, best


def tip_covariances(
    T: np.ndarray, p_tool_tip: np.ndarray, sigma_trans_mm: float, sigma_rot_rad: float
) -> np.ndarray:
    """Covariance (N, 3, 3) mm^2 of each pose's tip residual under the tracker noise model.

    ``Sigma_i = sigma_rot^2 [R_i p]_x [R_i p]_x^T + sigma_trans^2 I``: the pose error is a small
    rotation ``exp([w]) R_i`` with ``w ~ N(0, sigma_rot^2 I)`` in the tracker frame plus a translation
    ``N(0, sigma_trans^2 I)``.
    """
    v = np.einsum("nij,j->ni", T[:, :3, :3], p_tool_tip)
    vv = np.einsum("ni,ni->n", v, v)
    S = sigma_rot_rad**2 * (vv[:, None, None] * np.eye(3) - np.einsum("ni,nj->nij", v, v))
    return S + sigma_trans_mm**2 * np.eye(3)


def tip_pose_jacobian(T: np.ndarray, p_tool_tip: np.ndarray) -> np.ndarray:
    """``G_i = d e_i / d (w, rho) = [-R_i [p]_x, I]`` (N, 3, 6): how a pose error moves the tip residual.

    The pose error is that of :class:`~endolab.solvers.noise_models.PoseNoise` (``R exp([w])``,
    ``t + rho``), so a pose covariance ``C_i`` gives the tip residual covariance ``G_i C_i G_i^T``.
    """
    R = T[:, :3, :3]
    return np.concatenate([-R @ se3.hat(p_tool_tip), np.broadcast_to(np.eye(3), (len(T), 3, 3))], axis=2)


def _normal_matrix(R: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``sum_i [R_i, -I]^T W_i [R_i, -I]`` (6, 6)."""
    RtW = np.einsum("nji,njk->nik", R, W)
    H = np.zeros((6, 6))
    H[:3, :3] = np.einsum("nij,njk->ik", RtW, R)
    H[:3, 3:] = -RtW.sum(0)
    H[3:, :3] = H[:3, 3:].T
    H[3:, 3:] = W.sum(0)
    return H


def _maximum_likelihood(T: np.ndarray, C: np.ndarray, max_iter: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Minimise ``f = sum_i e_i^T V_i(p)^-1 e_i``, ``V_i = G_i C_i G_i^T``, by Gauss-Newton with the exact
    gradient (the dependence of ``V_i`` on ``p`` included), from the algebraic fit.

    With ``u_i = V_i^-1 e_i``, ``y_i = R_i^T u_i`` and ``z_i`` the rotation part of ``C_i G_i^T u_i``,
    ``(1/2) df/dp = sum_i (R_i^T u_i - y_i x z_i)`` and ``(1/2) df/dq = -sum_i u_i``; the step uses the
    Gauss-Newton matrix ``sum_i J_i^T V_i^-1 J_i``, ``J_i = [R_i, -I]``.
    """
    p, q = _algebraic(T)
    R = T[:, :3, :3]
    for _ in range(max_iter):
        G = tip_pose_jacobian(T, p)
        W = np.linalg.inv(G @ C @ np.swapaxes(G, 1, 2))
        u = np.einsum("nij,nj->ni", W, _residuals(T, p, q))
        y = np.einsum("nji,nj->ni", R, u)
        z = np.einsum("nij,nkj,nk->ni", C[:, :3], G, u)
        g = np.r_[y.sum(0) - np.cross(y, z).sum(0), -u.sum(0)]
        d = np.linalg.solve(_normal_matrix(R, W), -g)
        p, q = p + d[:3], q + d[3:]
        if np.linalg.norm(d) < 1e-12 * max(1.0, float(np.linalg.norm(p)), float(np.linalg.norm(q))):
            return p, q
    raise ConvergenceError(f"weighted pivot calibration did not converge in {max_iter} iterations")


def _weighted(T: np.ndarray, s_t: float, s_r: float, n_iter: int = 10) -> tuple[np.ndarray, np.ndarray]:
    if s_t == 0 and s_r == 0:
        raise InputError("sigma_trans_mm and sigma_rot_rad cannot both be 0 for method='weighted'")
    p, q = _algebraic(T)
    R = T[:, :3, :3]
    for _ in range(n_iter):
        W = np.linalg.inv(tip_covariances(T, p, max(s_t, 1e-9 * s_r), s_r))
        # normal equations of sum_i |[R_i, -I] x + t_i|^2_{W_i}
        H = _normal_matrix(R, W)
        RtW = np.einsum("nji,njk->nik", R, W)
        t = T[:, :3, 3]
        g = np.r_[-np.einsum("nij,nj->i", RtW, t), np.einsum("nij,nj->i", W, t)]
        x = np.linalg.solve(H, g)
        done = np.linalg.norm(x[:3] - p) < 1e-10 * max(1.0, float(np.linalg.norm(p)))
        p, q = x[:3], x[3:]
        if done:
            break
    return p, q
