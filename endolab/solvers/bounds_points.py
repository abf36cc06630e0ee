"""Cramer-Rao lower bounds of the point problems: pivot, invariant point, circle centre.

Each problem has independent Gaussian per-pose (or per-point) residuals ``e_i(theta)`` with covariance
``Sigma_i``, so the Fisher information is the sum ``F = sum_i J_i^T Sigma_i^-1 J_i`` (Kay 1993,
*Fundamentals of Statistical Signal Processing*, Eq. 3.31, block-diagonal noise) and any unbiased
estimator has ``cov(theta_hat) >= F^-1``. Nuisance parameters (the per-point angles of a circle) are
eliminated by the Schur complement, which for a single scalar nuisance per point is the projector
removing that point's tangent direction. Evaluated at the true parameters (simulation) these are the
CRLB; at an estimate with the measured poses, the predicted covariance of that estimate. The generic
machinery of :mod:`endolab.solvers.bounds` works on dense Jacobians; these bounds use the
block structure directly so that thousands of poses cost microseconds.

With ``correlated=`` (a :class:`~endolab.solvers.noise_models.SystematicField`) the tracker errors
of different poses are correlated through ``G_i``: the pivot and invariant-point bounds then give the
sandwich covariance of the ML solver that ignores the correlation, or the CRLB of the correlated
model (``estimator=``; the statistics are in :mod:`endolab.solvers.bounds`, "Correlated noise").

The residual models are those of the ML estimators:

* pivot (:func:`endolab.solvers.pivot.solve_pivot`, ``method="weighted"``):
  ``e_i = R_i p_tool_tip + t_i - p_tracker_pivot``, ``Sigma_i = G_i C_i G_i^T`` with the pose
  covariance ``C_i`` of ``tracker_noise`` and ``G_i = [-R_i [p]_x, I]``
  (:func:`~endolab.solvers.pivot.tip_pose_jacobian`); the isotropic shortcut
  ``Sigma_i = s_r^2 [R_i p]_x [R_i p]_x^T + s_t^2 I``;
* invariant point (:func:`endolab.solvers.invariant_point.solve_invariant_point` with
  ``cov_cam_point``): ``e_i = T_i X p_i - q``, ``Sigma_i = R_i R_X C_i R_X^T R_i^T + G_i S_i G_i^T``
  with the scope pose covariance ``S_i`` and ``G_i = [-[q - t_i]_x R_i, I]``
  (:func:`point_pose_jacobian`; or the isotropic tracker sigmas); parameters
  ``(w [rad], t_X [mm], q [mm])`` with ``R_X <- exp([w]) R_X``;
* circle centre (:func:`endolab.solvers.rotation_centre.fit_rotation_circle`, ``"geometric"``):
  ``p_k = c + r (cos phi_k e1 + sin phi_k e2) + N(0, sigma^2 I)``, parameters ``(c, two tilts of the
  normal, r)`` and nuisances ``phi_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .. import se3
from .._validate import as_float_array, check_positive
from ..errors import DegenerateInputError, InputError
from ._invariant_point_lm import pose_jacobian as point_pose_jacobian
from .bounds import check_correlated, correlated_cholesky, noise_excess, sandwich_covariance
from .noise_models import PoseNoise, SystematicField
from .pivot import tip_covariances, tip_pose_jacobian

__all__ = [
    "PointBound",
    "crlb_pivot",
    "crlb_invariant_point",
    "crlb_circle_centre",
    "information_sum",
    "point_pose_jacobian",
]


@dataclass(frozen=True)
class PointBound:
    """A Cramer-Rao bound: covariance and the RMS errors it implies per parameter block.

    Attributes
    ----------
    covariance : numpy.ndarray, shape (P, P)
        Lower bound on the covariance of an unbiased estimate (units squared as in ``names``).
    names : tuple of str
        Parameter names, in order, with units.
    rmse : dict of str to float
        ``sqrt(trace)`` of each block: the smallest achievable RMS error of that block (its unit in
        the key, e.g. ``"p_tool_tip_mm"``, ``"rot_deg"``).
    kind : str
        ``"crlb"`` (independent noise), ``"sandwich"`` (the covariance of the ML solver under
        correlated noise) or ``"crlb-correlated"`` (the bound of the correlated model).
    """

    covariance: np.ndarray
    names: tuple
    rmse: dict
    kind: str = "crlb"


def information_sum(J: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``sum_i J_i^T W_i J_i`` for stacks ``J`` (N, d, P) and ``W`` (N, d, d)."""
    n, d, p = J.shape
    JtW = np.swapaxes(J, 1, 2) @ W
    return np.swapaxes(JtW, 0, 1).reshape(p, n * d) @ J.reshape(n * d, p)


def _invert(F: np.ndarray, what: str) -> np.ndarray:
    w = np.linalg.eigvalsh(F)
    if w[0] <= 1e-12 * w[-1]:
        raise DegenerateInputError(
            f"the {what} information matrix is singular (condition {w[-1] / max(w[0], 1e-300):.3g}): "
            "the poses do not determine every parameter"
        )
    return np.linalg.inv(F)


def _block_rmse(cov: np.ndarray, blocks: dict) -> dict:
    return {k: float(np.sqrt(max(np.trace(cov[s, s]), 0.0)) * f) for k, (s, f) in blocks.items()}


def _tracker_covariances(
    tracker_noise: PoseNoise | None, s_t: float | None, s_r: float | None, T: np.ndarray, names: tuple
) -> np.ndarray | None:
    """The per-pose covariances (N, 6, 6) of ``tracker_noise``, or None for the isotropic shortcut."""
    if tracker_noise is None:
        return None
    if not isinstance(tracker_noise, PoseNoise):
        raise InputError(f"tracker_noise must be a PoseNoise or None; got {type(tracker_noise).__name__}")
    if s_t or s_r:
        raise InputError(f"give tracker_noise or {names[0]} / {names[1]}, not both")
    return tracker_noise.covariances(T)


def _block_diagonal(blocks: np.ndarray) -> np.ndarray:
    """The (N a, N b) block-diagonal matrix of (N, a, b) blocks."""
    n, a, b = blocks.shape
    out = np.zeros((n, a, n, b))
    out[np.arange(n), :, np.arange(n), :] = blocks
    return out.reshape(n * a, n * b)


def _options(
    tracker_noise: PoseNoise | None,
    weighting: PoseNoise | None,
    correlated: SystematicField | None,
    estimator: str,
    T: np.ndarray,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(Delta (6N, 6N) or None, the weighting's pose covariances (N, 6, 6) or None)``."""
    check_correlated(correlated, estimator, weighting)
    if tracker_noise is None:
        if correlated is not None or weighting is not None:
            raise InputError(
                "correlated= and weighting= need tracker_noise=PoseNoise(...), each pose's own noise"
            )
        return None, None
    delta = noise_excess(T, tracker_noise, weighting, correlated, estimator)
    if weighting is None or estimator != "independent":
        return delta, None
    return delta, weighting.covariances(T)


def _covariance(
    J: np.ndarray,
    S: np.ndarray,
    G: np.ndarray,
    delta: np.ndarray | None,
    estimator: str,
    what: str,
    S_w: np.ndarray | None = None,
) -> tuple[np.ndarray, str]:
    """Covariance of the parameters from per-pose residuals with Jacobian ``J`` (N, 3, P) and
    covariance ``S`` (N, 3, 3), the tracker errors entering through ``G`` (N, 3, 6), ``Delta`` of
    :func:`~endolab.solvers.bounds.noise_excess` in pose space and the residual covariances ``S_w``
    the estimate is weighted by (default ``S``); ``(cov, kind)``."""
    W = np.linalg.inv(S if S_w is None else S_w)
    F = information_sum(J, W)
    if delta is None:
        return _invert(F, what), "crlb"
    Gb = _block_diagonal(G)
    if estimator == "independent":
        B = np.concatenate(list(np.swapaxes(J, 1, 2) @ W), axis=1) @ Gb  # J^T W G, (P, 6N)
        return sandwich_covariance(F, B, delta), "sandwich"
    L = correlated_cholesky(_block_diagonal(S) + Gb @ delta @ Gb.T)
    Jw = np.linalg.solve(L, J.reshape(-1, J.shape[2]))
    return _invert(Jw.T @ Jw, what), "crlb-correlated"


# --------------------------------------------------------------------------------------------------


def crlb_pivot(
    T_tracker_tool: ArrayLike,
    p_tool_tip: ArrayLike,
    *,
    sigma_trans_mm: float | None = None,
    sigma_rot_rad: float | None = None,
    tracker_noise: PoseNoise | None = None,
    correlated: SystematicField | None = None,
    estimator: str = "independent",
    weighting: PoseNoise | None = None,
) -> PointBound:
    """CRLB of pivot calibration under the tracker noise model of ``solve_pivot(method="weighted")``.

    Parameters
    ----------
    T_tracker_tool : array_like, shape (N, 4, 4)
        True (simulation) or measured poses (mm).
    p_tool_tip : array_like, shape (3,)
        True (or estimated) tip in the tool frame (mm).
    sigma_trans_mm : float, optional
        Isotropic tracker translation noise per axis (mm), > 0 (the shortcut of ``tracker_noise``).
    sigma_rot_rad : float, optional
        Isotropic tracker rotation noise per axis (rad).
    tracker_noise : PoseNoise, optional
        The tracker's pose noise, any form (a function of the pose is evaluated at these poses);
        with ``correlated``, each pose's total (the field's share included).
    correlated : SystematicField, optional
        The systematic error shared by nearby poses (module docstring).
    estimator : {"independent", "correlated"}
        With ``correlated``: the sandwich covariance of ``solve_pivot(..., tracker_noise=...)``, which
        treats the poses as independent, or the CRLB of the correlated model.
    weighting : PoseNoise, optional
        The tracker noise the solver was given where it is not ``tracker_noise`` (its sandwich
        covariance, ``estimator="independent"``); see :func:`~endolab.solvers.bounds.hand_eye_bound`.

    Returns
    -------
    PointBound
        Parameters ``(p_tool_tip [mm] (3), p_tracker_pivot [mm] (3))``; ``rmse`` keys
        ``p_tool_tip_mm``, ``p_tracker_pivot_mm``.
    """
    T = se3.check_T(T_tracker_tool, "T_tracker_tool")
    if T.ndim != 3:
        raise InputError(f"T_tracker_tool must be a stack (N, 4, 4); got shape {T.shape}")
    p = as_float_array(p_tool_tip, "p_tool_tip", (3,))
    C = _tracker_covariances(
        tracker_noise, sigma_trans_mm, sigma_rot_rad, T, ("sigma_trans_mm", "sigma_rot_rad")
    )
    delta, Cw = _options(tracker_noise, weighting, correlated, estimator, T)
    G = tip_pose_jacobian(T, p)
    if C is not None:
        S = G @ C @ np.swapaxes(G, 1, 2)
    elif sigma_trans_mm is None or sigma_rot_rad is None:
        raise InputError("crlb_pivot needs tracker_noise=PoseNoise(...), or sigma_trans_mm and sigma_rot_rad")
    else:
        s_t = check_positive(sigma_trans_mm, "sigma_trans_mm")
        s_r = check_positive(sigma_rot_rad, "sigma_rot_rad", allow_zero=True)
        S = tip_covariances(T, p, s_t, s_r)
    J = np.concatenate([T[:, :3, :3], -np.broadcast_to(np.eye(3), (len(T), 3, 3))], axis=2)
    Sw = None if Cw is None else G @ Cw @ np.swapaxes(G, 1, 2)
    cov, kind = _covariance(J, S, G, delta, estimator, "pivot", Sw)
    names = (
        "p_tool_tip_x_mm",
        "p_tool_tip_y_mm",
        "p_tool_tip_z_mm",
        "p_tracker_pivot_x_mm",
        "p_tracker_pivot_y_mm",
        "p_tracker_pivot_z_mm",
    )
    return PointBound(
        cov,
        names,
        _block_rmse(cov, {"p_tool_tip_mm": (slice(0, 3), 1.0), "p_tracker_pivot_mm": (slice(3, 6), 1.0)}),
        kind,
    )


def crlb_invariant_point(
    T_tracker_scope: ArrayLike,
    T_scope_cam: ArrayLike,
    p_tracker_point: ArrayLike,
    *,
    cov_cam_point: ArrayLike,
    sigma_tracker_trans_mm: float = 0.0,
    sigma_tracker_rot_rad: float = 0.0,
    tracker_noise: PoseNoise | None = None,
    correlated: SystematicField | None = None,
    estimator: str = "independent",
    weighting: PoseNoise | None = None,
) -> PointBound:
    """CRLB of invariant-point hand-eye calibration (paper 002, Eq. 3) with camera-point noise.

    Parameters
    ----------
    T_tracker_scope : array_like, shape (N, 4, 4)
        Scope poses (mm).
    T_scope_cam : array_like, shape (4, 4)
        True (or estimated) hand-eye transform.
    p_tracker_point : array_like, shape (3,)
        True (or estimated) invariant point (mm).
    cov_cam_point : array_like, shape (3, 3) or (N, 3, 3)
        Covariance of the triangulated point in the camera frame (mm^2).
    sigma_tracker_trans_mm, sigma_tracker_rot_rad : float
        Optional isotropic tracker pose noise (the shortcut of ``tracker_noise``).
    tracker_noise : PoseNoise, optional
        The scope pose noise, any form (a function of the pose is evaluated at these poses); with
        ``correlated``, each pose's total.
    correlated : SystematicField, optional
        The systematic tracker error shared by nearby poses (module docstring); needs
        ``tracker_noise``.
    estimator : {"independent", "correlated"}
        With ``correlated``: the sandwich covariance of ``solve_invariant_point``, or the CRLB of the
        correlated model.
    weighting : PoseNoise, optional
        The tracker noise the solver was given where it is not ``tracker_noise`` (as for
        :func:`crlb_pivot`).

    Returns
    -------
    PointBound
        Parameters ``(w [rad] (3), t_scope_cam [mm] (3), p_tracker_point [mm] (3))``; ``rmse`` keys
        ``rot_deg``, ``t_scope_cam_mm``, ``p_tracker_point_mm``.
    """
    T = se3.check_T(T_tracker_scope, "T_tracker_scope")
    if T.ndim != 3:
        raise InputError(f"T_tracker_scope must be a stack (N, 4, 4); got shape {T.shape}")
    X = se3.check_T(T_scope_cam, "T_scope_cam")
    q = as_float_array(p_tracker_point, "p_tracker_point", (3,))
    C = as_float_array(cov_cam_point, "cov_cam_point", (3, 3), batch=True)
    C = np.broadcast_to(C, (len(T), 3, 3)) if C.ndim == 2 else C
    if len(C) != len(T):
        raise InputError(f"cov_cam_point must be (3, 3) or one per pose ({len(T)}); got {len(C)}")
    s_t = check_positive(sigma_tracker_trans_mm, "sigma_tracker_trans_mm", allow_zero=True)
    s_r = check_positive(sigma_tracker_rot_rad, "sigma_tracker_rot_rad", allow_zero=True)
    Cs = _tracker_covariances(tracker_noise, s_t, s_r, T, ("sigma_tracker_trans_mm", "sigma_tracker_rot_rad"))
    delta, Cw = _options(tracker_noise, weighting, correlated, estimator, T)
    R, Rx = T[:, :3, :3], X[:3, :3]
    T_cam_tracker = se3.inv(T @ X)
    p_cam = np.einsum("nij,j->ni", T_cam_tracker[:, :3, :3], q) + T_cam_tracker[:, :3, 3]
    RR = R @ Rx
    S = RR @ C @ np.swapaxes(RR, 1, 2)
    G = point_pose_jacobian(T, q)
    Sw = None if Cw is None else S + G @ Cw @ np.swapaxes(G, 1, 2)
    if Cs is not None:
        S = S + G @ Cs @ np.swapaxes(G, 1, 2)
    elif s_t or s_r:
        H = se3.hat(q - T[:, :3, 3])
        S = S + s_r**2 * H @ np.swapaxes(H, 1, 2) + s_t**2 * np.eye(3)
    J = np.empty((len(T), 3, 9))
    J[:, :, :3] = -R @ se3.hat(p_cam @ Rx.T)
    J[:, :, 3:6] = R
    J[:, :, 6:] = -np.eye(3)
    cov, kind = _covariance(J, S, G, delta, estimator, "invariant-point", Sw)
    names = (
        "w_x_rad",
        "w_y_rad",
        "w_z_rad",
        "t_scope_cam_x_mm",
        "t_scope_cam_y_mm",
        "t_scope_cam_z_mm",
        "p_tracker_point_x_mm",
        "p_tracker_point_y_mm",
        "p_tracker_point_z_mm",
    )
    blocks = {
        "rot_deg": (slice(0, 3), np.degrees(1.0)),
        "t_scope_cam_mm": (slice(3, 6), 1.0),
        "p_tracker_point_mm": (slice(6, 9), 1.0),
    }
    return PointBound(cov, names, _block_rmse(cov, blocks), kind)


def crlb_circle_centre(
    centre: ArrayLike, normal: ArrayLike, radius_mm: float, angles_rad: ArrayLike, *, sigma_mm: float
) -> PointBound:
    """CRLB of a 3-D circle's centre from noisy points at known true angles (nuisances marginalised).

    Parameters
    ----------
    centre : array_like, shape (3,)
        True centre (mm) (the bound does not depend on it, only on the geometry).
    normal : array_like, shape (3,)
        Unit normal of the circle's plane.
    radius_mm : float
    angles_rad : array_like, shape (N,)
        Angles of the points around the circle (rad), in any in-plane basis.
    sigma_mm : float
        Isotropic point noise per axis (mm).

    Returns
    -------
    PointBound
        Parameters ``(centre [mm] (3), tilt_1 [rad], tilt_2 [rad], radius [mm])``; ``rmse`` keys
        ``centre_mm`` (3-D), ``centre_in_plane_mm`` and ``centre_axial_mm`` (its components in and
        normal to the circle's plane), ``radius_mm``.
    """
    as_float_array(centre, "centre", (3,))
    n = as_float_array(normal, "normal", (3,))
    n = n / np.linalg.norm(n)
    r = check_positive(radius_mm, "radius_mm")
    phi = as_float_array(angles_rad, "angles_rad", (None,), min_rows=3)
    s = check_positive(sigma_mm, "sigma_mm")
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.5:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    c, sn = np.cos(phi), np.sin(phi)
    u = c[:, None] * e1 + sn[:, None] * e2  # radial
    t = -sn[:, None] * e1 + c[:, None] * e2  # tangent: d p / d phi / r
    J = np.empty((len(phi), 3, 6))
    J[:, :, :3] = np.eye(3)
    J[:, :, 3] = -r * c[:, None] * n
    J[:, :, 4] = -r * sn[:, None] * n
    J[:, :, 5] = u
    Pk = (np.eye(3) - np.einsum("ni,nj->nij", t, t)) / s**2  # Schur complement of phi_k
    cov = _invert(information_sum(J, Pk), "circle")
    Cc = cov[:3, :3]
    axial = float(n @ Cc @ n)
    rm = {
        "centre_mm": float(np.sqrt(np.trace(Cc))),
        "centre_in_plane_mm": float(np.sqrt(max(np.trace(Cc) - axial, 0.0))),
        "centre_axial_mm": float(np.sqrt(max(axial, 0.0))),
        "radius_mm": float(np.sqrt(cov[5, 5])),
    }
    names = ("centre_x_mm", "centre_y_mm", "centre_z_mm", "tilt_1_rad", "tilt_2_rad", "radius_mm")
    return PointBound(cov, names, rm)
