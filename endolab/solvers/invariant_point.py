"""Invariant-point hand-eye calibration (paper 002, Shao, Luo et al., "Progressive hand-eye calibration
for laparoscopic surgery navigation"), batch and progressive.

A fixed point (a 1 mm dot) is triangulated in the camera while the tracked scope moves around it
(paper 002, section 2.2). With ``X = T_scope_cam`` and ``q = p_tracker_point`` (paper Eq. 2-3)::

    T_tracker_scope[i] @ T_scope_cam @ p_cam_point[i] == p_tracker_point

Nine unknowns: the rotation (3) and translation (3) of ``T_scope_cam`` and ``p_tracker_point`` (3); the
paper solves Eq. 3 by Levenberg-Marquardt from ``X = I``, ``q = 0``. endolab

* starts from a **closed form** (the equation is linear in ``vec(R_X), t_X, q``: a 15-unknown least
  squares, ``R_X`` projected onto SO(3), then ``t_X, q`` re-solved), or from the paper's identity start
  (``init="identity"``), or from a given estimate (warm start);
* minimises the paper's tracker-frame residual ``E_i = T_i X p_i - q`` (Eq. 3) by LM on SO(3) x R^6.
  With a camera-point covariance ``C_i`` (triangulation noise: much larger along the viewing ray) the
  residual is whitened by ``Sigma_i = R_i R_X C_i R_X^T R_i^T`` (+ an optional tracker noise term); this
  equals the camera-frame Mahalanobis residual ``p_cam_point[i] - (T_i X)^-1 q``, so the estimate is the
  maximum-likelihood one under Gaussian point noise and reaches
  :func:`endolab.solvers.bounds_points.crlb_invariant_point`. The tracker noise is either isotropic
  (``sigma_tracker_trans_mm``, ``sigma_tracker_rot_rad``) or any
  :class:`~endolab.solvers.noise_models.PoseNoise` (``tracker_noise``: a full ``(6, 6)`` or
  ``(N, 6, 6)`` covariance, or a function of the pose): its term is ``G_i S_i G_i^T`` with
  ``G_i = [-[q - t_i]_x R_i, I]``, and with ``tracker_noise`` the final stage minimises the weighted
  cost with the weights' dependence on ``(R_X, q)`` included (the Gauss-Helmert cost, maximum
  likelihood to first order with the true poses as nuisances), where the isotropic options keep the
  fixed point of reweighting, as endolab always computed it;
* optionally uses a robust loss (Huber or Cauchy, iteratively reweighted; with unknown noise the
  scale is re-estimated at every iteration from the camera-frame residuals, per axis, by the MAD, so
  the fixed point does not depend on the start and anisotropic triangulation noise is not mistaken for
  outliers), flags frames whose standardised residual exceeds ``outlier_sigma`` (default 5; chi with
  3 dof has its 99.9 % point at 4.03) and refits the plain (or weighted) least-squares problem on the
  inliers. Measured on ``endolab.sim.synthetic.points`` scenes with one 5 mm tracker glitch (200 trials
  each): good frames wrongly flagged 3.5 % (8 frames; a scale from so few residuals is unreliable),
  2 % (10), 0 % (20 and 60); the glitch caught in 94 % (8), 99 % (10) and 100 % (>= 20) of trials.

:class:`ProgressiveInvariantPoint` is the paper's progressive scheme (section 2.2, Fig. 3): frames
are added to a buffer, each iteration is warm-started from the previous estimate, forward error
(mm; Eq. 2 applied to base data) and backward error (px; Eq. 4 and projection) are reported per
iteration, and the calibration stops at a tolerance. It runs the solver of :func:`solve_invariant_point`
(each frame checked once, when it is added), so on the same frames it gives the batch result. The
Levenberg-Marquardt kernel of both is :mod:`endolab.solvers._invariant_point_lm`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from .. import se3
from .._validate import as_float_array, check_positive, check_same_length
from ..camera import CameraModel, project_points
from ..errors import DegenerateInputError, InputError
from ._common import check_choice
from ._invariant_point_lm import Noise, Params, flag, lm, residuals
from .noise_models import PoseNoise
from .pivot import rotation_spread_deg

__all__ = [
    "InvariantPointResult",
    "solve_invariant_point",
    "InvariantPointBase",
    "ProgressiveStep",
    "ProgressiveInvariantPoint",
]

_MIN_FRAMES = 5
_MIN_SPREAD_DEG = 2.0
_MIN_POINT_SPREAD_MM = 0.5
LOSSES = ("linear", "huber", "cauchy")


@dataclass(frozen=True)
class InvariantPointResult:
    """Result of :func:`solve_invariant_point`.

    Attributes
    ----------
    T_scope_cam : numpy.ndarray, shape (4, 4)
        Hand-eye transform: camera coordinates (mm) to scope-marker coordinates (mm).
    p_tracker_point : numpy.ndarray, shape (3,)
        The invariant point in the tracker frame (mm).
    residuals_mm : numpy.ndarray, shape (N, 3)
        Paper 002 Eq. 3 residual ``T_tracker_scope[i] @ T_scope_cam @ p_cam_point[i] - p_tracker_point``
        of every frame (mm), outliers included.
    rms_mm : float
        RMS over the inlier frames of ``|residuals_mm|`` (mm).
    inliers : numpy.ndarray of bool, shape (N,)
        Frames used in the final fit.
    covariance : numpy.ndarray, shape (9, 9)
        Covariance of ``(rotation [rad, tracker-side perturbation of R_scope_cam], t_scope_cam [mm],
        p_tracker_point [mm])``: from the given noise model, or scaled by the residual variance when
        no covariance was given.
    sd_p_tracker_point_mm : float
        ``sqrt(trace)`` of the covariance of ``p_tracker_point`` (mm).
    n_iter : int
        LM iterations of the final stage.
    n_frames : int
    loss : str
    """

    T_scope_cam: np.ndarray
    p_tracker_point: np.ndarray
    residuals_mm: np.ndarray
    rms_mm: float
    inliers: np.ndarray
    covariance: np.ndarray
    sd_p_tracker_point_mm: float
    n_iter: int
    n_frames: int
    loss: str


# --------------------------------------------------------------------------------------------------
# batch solver


def solve_invariant_point(
    T_tracker_scope: ArrayLike,
    p_cam_point: ArrayLike,
    *,
    cov_cam_point: ArrayLike | None = None,
    sigma_tracker_trans_mm: float = 0.0,
    sigma_tracker_rot_rad: float = 0.0,
    tracker_noise: PoseNoise | None = None,
    loss: str = "linear",
    outlier_sigma: float = 5.0,
    init: str = "linear",
    T_scope_cam0: ArrayLike | None = None,
    p_tracker_point0: ArrayLike | None = None,
    max_iter: int = 100,
) -> InvariantPointResult:
    """Invariant-point hand-eye calibration (paper 002, Eq. 2-3) by Levenberg-Marquardt.

    Parameters
    ----------
    T_tracker_scope : array_like, shape (N, 4, 4)
        Scope-marker poses: scope (mm) to tracker (mm); N >= 5.
    p_cam_point : array_like, shape (N, 3)
        The invariant point triangulated in the (left) camera frame for each pose (mm).
    cov_cam_point : array_like, shape (3, 3) or (N, 3, 3), optional
        Covariance of ``p_cam_point`` (mm^2), e.g. from the stereo triangulation. Default: isotropic
        with unknown variance (the paper's plain least squares).
    sigma_tracker_trans_mm, sigma_tracker_rot_rad : float
        Optional tracker pose noise (translation mm, rotation per axis rad) added to the residual
        covariance (it moves the point by ``w x (q - t_i)``): the shortcut of ``tracker_noise``.
    tracker_noise : PoseNoise, optional
        The scope pose noise, any form (a function of the pose is evaluated at the measured poses);
        the estimate is then the maximum-likelihood one (module docstring). Not with the sigmas.
    loss : {"linear", "huber", "cauchy"}
        Robust loss on the whitened per-frame residual norm (iteratively reweighted).
    outlier_sigma : float
        With a robust loss, frames whose whitened residual exceeds this many noise standard deviations
        are flagged and the final least-squares fit excludes them.
    init : {"linear", "identity"}
        Start: the closed form, or the paper's ``X = I, q = 0``. Ignored when ``T_scope_cam0`` is given.
    T_scope_cam0 : array_like, shape (4, 4), optional
    p_tracker_point0 : array_like, shape (3,), optional
        Warm start (both or neither).
    max_iter : int
        Iteration limit of each LM stage.

    Returns
    -------
    InvariantPointResult

    Raises
    ------
    InputError
        Shapes, NaN, non-rigid poses, mismatched lengths, fewer than 5 frames, bad options.
    DegenerateInputError
        The scope only translated or rotated about one axis; the point stayed at one place in the
        camera (its camera positions are collinear); too many outliers.
    ConvergenceError
        LM did not converge.
    """
    T, p = _check_frames(T_tracker_scope, p_cam_point)
    C = _check_cov(cov_cam_point, len(T))
    s_t = check_positive(sigma_tracker_trans_mm, "sigma_tracker_trans_mm", allow_zero=True)
    s_r = check_positive(sigma_tracker_rot_rad, "sigma_tracker_rot_rad", allow_zero=True)
    _check_tracker_noise(tracker_noise, s_t, s_r)
    S = None if tracker_noise is None else np.ascontiguousarray(tracker_noise.covariances(T))
    check_choice(loss, LOSSES, "loss")
    check_positive(outlier_sigma, "outlier_sigma")
    x0 = _start(T, p, init, T_scope_cam0, p_tracker_point0)
    noise = Noise(C, s_t, s_r, cov_cam_point is not None, S)
    return _solve(T, p, x0, noise, loss, outlier_sigma, max_iter)


def _check_tracker_noise(tracker_noise: object, s_t: float, s_r: float) -> None:
    if tracker_noise is None:
        return
    if not isinstance(tracker_noise, PoseNoise):
        raise InputError(f"tracker_noise must be a PoseNoise or None; got {type(tracker_noise).__name__}")
    if s_t or s_r:
        raise InputError(
            "give tracker_noise or sigma_tracker_trans_mm / sigma_tracker_rot_rad, not both "
            "(PoseNoise(rot_sigma_rad=..., trans_sigma_mm=...) is the isotropic model)"
        )


def _solve(
    T: np.ndarray, p: np.ndarray, x0: Params, noise: Noise, loss: str, outlier_sigma: float, max_iter: int
) -> InvariantPointResult:
    """Robust stage and flagging (robust loss only), then least squares on the inliers; inputs checked."""
    inl = np.ones(len(T), dtype=bool)
    if loss != "linear":
        x0, _, _ = lm(T, p, x0, noise, inl, loss, max_iter)
        inl = flag(T, p, x0, noise, outlier_sigma)
        if inl.sum() < _MIN_FRAMES:
            raise DegenerateInputError(
                f"only {int(inl.sum())} of {len(T)} frames are consistent (within {outlier_sigma} sd); "
                "check the tracking and the point detection"
            )
    x, n_iter, cov = lm(T, p, x0, noise, inl, "linear", max_iter)
    return _result(T, p, x, inl, cast(np.ndarray, cov), n_iter, loss)  # the linear stage returns one


def _check_frames(T_tracker_scope: ArrayLike, p_cam_point: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    T = se3.check_T(T_tracker_scope, "T_tracker_scope")
    if T.ndim != 3:
        raise InputError(f"T_tracker_scope must be a stack (N, 4, 4); got shape {T.shape}")
    p = as_float_array(p_cam_point, "p_cam_point", (None, 3))
    check_same_length(T_tracker_scope=T, p_cam_point=p)
    if len(T) < _MIN_FRAMES:
        raise InputError(
            f"invariant-point calibration needs at least {_MIN_FRAMES} frames; got {len(T)}. "
            "Image the point from more scope poses"
        )
    _check_geometry(T, p)
    return T, p


def _check_geometry(T: np.ndarray, p: np.ndarray) -> None:
    """Raise unless the scope rotated about two axes and the point moved across the image."""
    spread = rotation_spread_deg(T[:, :3, :3])
    if spread[-1] < _MIN_SPREAD_DEG:
        raise DegenerateInputError(
            f"the scope hardly rotated (rotation spread {spread[-1]:.2f} deg): pure translation leaves "
            "t_scope_cam and the point's position undetermined; rotate the scope around the point (a cone of "
            "about 60 deg, paper 002 Fig. 2)"
        )
    if spread[0] < _MIN_SPREAD_DEG:
        raise DegenerateInputError(
            "the scope rotated about one axis only (a scope-frame direction moved by "
            f"{spread[0]:.2f} deg RMS); "
            "rotate it about a second, non-parallel axis"
        )
    sv = np.linalg.svd(p - p.mean(0), compute_uv=False) / np.sqrt(len(p))
    if sv[1] < _MIN_POINT_SPREAD_MM:
        raise DegenerateInputError(
            "the point's camera positions are (nearly) collinear (second principal spread "
            f"{sv[1]:.3f} mm, need >= {_MIN_POINT_SPREAD_MM} mm): the camera rotation is not determined; "
            "move the scope so the point "
            "appears at different places across the image, not only along one line"
        )


def _check_cov(cov: ArrayLike | None, n: int) -> np.ndarray:
    if cov is None:
        return np.broadcast_to(np.eye(3), (n, 3, 3))
    C = as_float_array(cov, "cov_cam_point", (3, 3), batch=True)
    if C.ndim == 2:
        C = np.broadcast_to(C, (n, 3, 3))
    if len(C) != n:
        raise InputError(f"cov_cam_point must be (3, 3) or one (3, 3) per frame ({n}); got {len(C)}")
    if np.any(np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, 1, 2)))[:, 0] <= 0):
        raise InputError("cov_cam_point must be symmetric positive definite (mm^2)")
    return C


def _start(T: np.ndarray, p: np.ndarray, init: str, T0: ArrayLike | None, q0: ArrayLike | None) -> Params:
    if (T0 is None) != (q0 is None):
        raise InputError("pass both T_scope_cam0 and p_tracker_point0 for a warm start, or neither")
    if T0 is not None:
        T0 = se3.check_T(T0, "T_scope_cam0")
        if T0.ndim != 2:
            raise InputError(f"T_scope_cam0 must be one (4, 4) transform; got {T0.shape}")
        return (T0[:3, :3].copy(), T0[:3, 3].copy(), as_float_array(q0, "p_tracker_point0", (3,)).copy())
    if init == "identity":
        return (np.eye(3), np.zeros(3), np.zeros(3))
    if init != "linear":
        raise InputError(f"init must be 'linear' or 'identity'; got {init!r}")
    return _closed_form(T, p)


def _closed_form(T: np.ndarray, p: np.ndarray) -> Params:
    """Linear least squares on ``R_i R_X p_i + R_i t_X - q = -t_i`` in ``(vec R_X, t_X, q)``, then SO(3)."""
    n = len(T)
    R, t = T[:, :3, :3], T[:, :3, 3]
    kron = np.einsum("nj,nab->najb", p, R).reshape(n, 3, 9)  # (p^T kron R_i) vec(R_X), vec column-major
    A = np.concatenate([kron, R, -np.broadcast_to(np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 15)
    sol = np.linalg.lstsq(A, -t.reshape(-1), rcond=None)[0]
    M = sol[:9].reshape(3, 3, order="F")
    M = _complete_planar(M, p)
    U, _, Vt = np.linalg.svd(M)
    Rx = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return (Rx,) + _solve_translations(T, p, Rx)


def _complete_planar(M: np.ndarray, p: np.ndarray) -> np.ndarray:
    """If the camera points are (nearly) coplanar, ``M n`` along the plane normal is not observed by the
    linear system: replace it by the cross product of the two observed columns (rotation structure)."""
    _, s, vt = np.linalg.svd(p - p.mean(0))
    if s[2] > 1e-3 * s[0]:
        return M
    a, b, nrm = M @ vt[0], M @ vt[1], vt[2]
    c = np.cross(a, b)
    c *= np.sqrt(np.linalg.norm(a) * np.linalg.norm(b)) / max(np.linalg.norm(c), 1e-300)
    if np.linalg.det(np.column_stack((vt[0], vt[1], nrm))) < 0:
        c = -c
    return np.column_stack((a, b, c)) @ np.vstack((vt[0], vt[1], nrm))


def _solve_translations(T: np.ndarray, p: np.ndarray, Rx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = len(T)
    R, t = T[:, :3, :3], T[:, :3, 3]
    A = np.concatenate([R, -np.broadcast_to(np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    b = -(np.einsum("nij,nj->ni", R, p @ Rx.T) + t).reshape(-1)
    sol = np.linalg.lstsq(A, b, rcond=None)[0]
    return sol[:3], sol[3:]


def _result(
    T: np.ndarray, p: np.ndarray, x: Params, inl: np.ndarray, cov: np.ndarray, n_iter: int, loss: str
) -> InvariantPointResult:
    Rx, tx, q = x
    res = residuals(T, p, x)
    rms = float(np.sqrt(np.mean(np.sum(res[inl] ** 2, axis=1))))
    return InvariantPointResult(
        T_scope_cam=se3.from_R_t(Rx, tx),
        p_tracker_point=q.copy(),
        residuals_mm=res,
        rms_mm=rms,
        inliers=inl.copy(),
        covariance=cov,
        sd_p_tracker_point_mm=float(np.sqrt(max(np.trace(cov[6:, 6:]), 0.0))),
        n_iter=int(n_iter),
        n_frames=len(T),
        loss=loss,
    )


# --------------------------------------------------------------------------------------------------
# progressive calibration (paper 002, section 2.2 and Fig. 3)


@dataclass(frozen=True)
class InvariantPointBase:
    """Ground-truth / base data for paper 002's forward and backward errors (section 3).

    Attributes
    ----------
    T_tracker_scope : numpy.ndarray, shape (M, 4, 4)
        Scope poses of the base frame(s).
    p_cam_point : numpy.ndarray, shape (M, 3) or None
        The dot triangulated in the camera at those poses (mm): ``X_L_test`` for the forward error.
    p_tracker_point : numpy.ndarray, shape (3,) or None
        The dot located with a tracked probe (mm): ``X_tracker_base``.
    uv_px : numpy.ndarray, shape (M, 2) or None
        The dot detected in the base image(s) (px): ``X_L_base`` for the backward error.
    """

    T_tracker_scope: np.ndarray
    p_cam_point: np.ndarray | None = None
    p_tracker_point: np.ndarray | None = None
    uv_px: np.ndarray | None = None

    def __post_init__(self) -> None:
        T = se3.check_T(self.T_tracker_scope, "base.T_tracker_scope")
        T = T[None] if T.ndim == 2 else T
        object.__setattr__(self, "T_tracker_scope", T)
        if self.p_cam_point is not None:
            pc = np.atleast_2d(as_float_array(self.p_cam_point, "base.p_cam_point", (3,), batch=True))
            check_same_length(**{"base.T_tracker_scope": T, "base.p_cam_point": pc})
            object.__setattr__(self, "p_cam_point", pc)
        if self.p_tracker_point is not None:
            object.__setattr__(
                self, "p_tracker_point", as_float_array(self.p_tracker_point, "base.p_tracker_point", (3,))
            )
        if self.uv_px is not None:
            uv = np.atleast_2d(as_float_array(self.uv_px, "base.uv_px", (2,), batch=True))
            check_same_length(**{"base.T_tracker_scope": T, "base.uv_px": uv})
            object.__setattr__(self, "uv_px", uv)


@dataclass(frozen=True)
class ProgressiveStep:
    """One iteration of :class:`ProgressiveInvariantPoint`.

    Attributes
    ----------
    iteration : int
        1-based index of the frame just added.
    n_frames : int
        Frames in the buffer.
    solved : bool
        False while fewer than ``min_frames`` frames are buffered (then the errors are NaN).
    forward_error_mm : float
        Mean over base frames of ``|T_base X p_cam_base - p_tracker_base|`` (paper 002, Eq. 2); NaN
        without base ``p_cam_point`` / ``p_tracker_point``.
    backward_error_px : float
        Mean over base frames of the distance between ``project(X^-1 T_base^-1 q_est)`` and the base
        image point (paper 002, Eq. 4); NaN without a camera or base ``uv_px``.
    sd_p_tracker_point_mm : float
        Predicted uncertainty of the point (mm), always available once solved.
    n_outliers : int
        Frames flagged as outliers in this iteration.
    stop : bool
        The tolerance is met: the operator can stop collecting frames.
    result : InvariantPointResult or None
        The estimate of this iteration (None while not solved).
    """

    iteration: int
    n_frames: int
    solved: bool
    forward_error_mm: float
    backward_error_px: float
    sd_p_tracker_point_mm: float
    n_outliers: int
    stop: bool
    result: InvariantPointResult | None = field(default=None, repr=False)


class ProgressiveInvariantPoint:
    """Progressive invariant-point hand-eye calibration (paper 002, section 2.2, Fig. 3).

    Each :meth:`add` appends one frame to the buffer and re-solves the whole buffer as
    :func:`solve_invariant_point` does, warm-started from the previous iteration's estimate (paper 002: "the
    hand-eye transform of the i-th iteration was initialized with the results of i-1 iteration"). A
    robust loss (default Cauchy) with outlier flagging makes a glitched frame (the paper's iteration 5,
    41.95 mm) harmless instead of needing a manual re-initialisation.

    Parameters
    ----------
    camera : CameraModel, optional
        The (left) camera, for the backward error.
    base : InvariantPointBase, optional
        Base data for the forward/backward errors (paper 002, section 3).
    tolerance_mm : float, optional
        Stop when the forward error (or, without base data for it, the predicted uncertainty
        ``sd_p_tracker_point_mm``) is at or below this.
    tolerance_px : float, optional
        Stop when the backward error is at or below this (needs ``camera`` and ``base.uv_px``).
    min_frames : int
        Frames needed before the first solve (>= 5; default 8: the robust scale estimate needs some
        redundancy, and paper 002 reached its best error at iteration 8).
    loss, outlier_sigma, cov_cam_point, sigma_tracker_trans_mm, sigma_tracker_rot_rad, max_iter :
        Passed to :func:`solve_invariant_point` (``cov_cam_point`` here is one (3, 3) for all frames;
        per-frame covariances can be given to :meth:`add`). Few frames with an outlier can need
        several hundred LM iterations: raise ``max_iter`` there.
    tracker_noise : PoseNoise, optional
        Passed to :func:`solve_invariant_point`: isotropic, one (6, 6) covariance, or a function of
        the pose (evaluated once per frame, at :meth:`add`); not a per-frame (N, 6, 6) stack, since
        the frames arrive one at a time.
    """

    def __init__(
        self,
        *,
        camera: CameraModel | None = None,
        base: InvariantPointBase | None = None,
        tolerance_mm: float | None = None,
        tolerance_px: float | None = None,
        min_frames: int = 8,
        loss: str = "cauchy",
        outlier_sigma: float = 5.0,
        cov_cam_point: ArrayLike | None = None,
        sigma_tracker_trans_mm: float = 0.0,
        sigma_tracker_rot_rad: float = 0.0,
        max_iter: int = 100,
        tracker_noise: PoseNoise | None = None,
    ) -> None:
        if camera is not None and not isinstance(camera, CameraModel):
            raise InputError(
                f"camera must be an endolab.camera.CameraModel or None; got {type(camera).__name__}"
            )
        if base is not None and not isinstance(base, InvariantPointBase):
            raise InputError(f"base must be an InvariantPointBase or None; got {type(base).__name__}")
        if int(min_frames) < _MIN_FRAMES:
            raise InputError(f"min_frames must be >= {_MIN_FRAMES}; got {min_frames}")
        if tolerance_px is not None and (camera is None or base is None or base.uv_px is None):
            raise InputError(
                "tolerance_px needs camera= and base= with uv_px (the backward error's ground truth)"
            )
        self._camera, self._base = camera, base
        self._tol_mm = None if tolerance_mm is None else check_positive(tolerance_mm, "tolerance_mm")
        self._tol_px = None if tolerance_px is None else check_positive(tolerance_px, "tolerance_px")
        self._min = int(min_frames)
        self._cov0 = None if cov_cam_point is None else _check_cov(cov_cam_point, 1)[0]
        # checked once here and each frame once in add(): a solve re-checks only the buffer's geometry
        self._loss = check_choice(loss, LOSSES, "loss")
        self._outlier_sigma = check_positive(outlier_sigma, "outlier_sigma")
        self._s_t = check_positive(sigma_tracker_trans_mm, "sigma_tracker_trans_mm", allow_zero=True)
        self._s_r = check_positive(sigma_tracker_rot_rad, "sigma_tracker_rot_rad", allow_zero=True)
        _check_tracker_noise(tracker_noise, self._s_t, self._s_r)
        if tracker_noise is not None and not tracker_noise.is_function:
            if cast(np.ndarray, tracker_noise.covariance).ndim == 3:
                raise InputError(
                    "ProgressiveInvariantPoint takes tracker_noise with one (6, 6) covariance or a "
                    "function of the pose: the frames arrive one at a time"
                )
        self._tracker_noise = tracker_noise
        self._S = np.empty((0, 6, 6))
        self._max_iter = int(max_iter)
        self._T = np.empty((0, 4, 4))
        self._p = np.empty((0, 3))
        self._C = np.empty((0, 3, 3))
        self._n = 0
        self._has_cov: bool | None = None
        self._history: list[ProgressiveStep] = []
        self._last: InvariantPointResult | None = None

    # -- state ---------------------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        """Frames in the buffer."""
        return self._n

    @property
    def history(self) -> tuple[ProgressiveStep, ...]:
        """Every iteration so far."""
        return tuple(self._history)

    @property
    def stopped(self) -> bool:
        """Whether some iteration met the tolerance."""
        return any(s.stop for s in self._history)

    @property
    def result(self) -> InvariantPointResult:
        """The latest estimate.

        Raises
        ------
        InputError
            Fewer than ``min_frames`` frames have been added.
        """
        if self._last is None:
            raise InputError(f"no estimate yet: add at least {self._min} frames (have {self.n_frames})")
        return self._last

    def frames(self) -> tuple[np.ndarray, np.ndarray]:
        """The buffer: ``(T_tracker_scope (N, 4, 4), p_cam_point (N, 3))``."""
        return self._T[: self._n].copy(), self._p[: self._n].copy()

    # -- update --------------------------------------------------------------------------------------
    def add(
        self, T_tracker_scope: ArrayLike, p_cam_point: ArrayLike, cov_cam_point: ArrayLike | None = None
    ) -> ProgressiveStep:
        """Add one frame and re-solve the buffer (warm start).

        Parameters
        ----------
        T_tracker_scope : array_like, shape (4, 4)
            Scope pose of the frame.
        p_cam_point : array_like, shape (3,)
            The triangulated point (mm).
        cov_cam_point : array_like, shape (3, 3), optional
            Its covariance (mm^2); default the constructor's.

        Returns
        -------
        ProgressiveStep
        """
        T = se3.check_T(T_tracker_scope, "T_tracker_scope")
        if T.ndim != 2:
            raise InputError(f"add() takes one (4, 4) pose; got shape {T.shape}")
        p = as_float_array(p_cam_point, "p_cam_point", (3,))
        C = self._cov0 if cov_cam_point is None else _check_cov(cov_cam_point, 1)[0]
        if self._has_cov is not None and (C is not None) != self._has_cov:
            raise InputError("give cov_cam_point for every frame or for none")
        self._has_cov = C is not None
        if self._tracker_noise is not None:
            self._append_tracker(self._tracker_noise.covariances(T[None])[0])
        self._append(T, p, np.eye(3) if C is None else C)
        step = self._solve()
        self._history.append(step)
        return step

    def _append_tracker(self, S: np.ndarray) -> None:
        """Store the tracker covariance (6, 6) of the frame about to be appended (buffers doubling)."""
        if self._n == len(self._S):
            self._S = np.concatenate([self._S, np.zeros((max(16, 2 * len(self._S)) - len(self._S), 6, 6))])
        self._S[self._n] = S

    def _append(self, T: np.ndarray, p: np.ndarray, C: np.ndarray) -> None:
        """Amortised O(1) append: the buffers double when full."""
        if self._n == len(self._T):
            cap = max(16, 2 * len(self._T))
            self._T = np.concatenate([self._T, np.zeros((cap - len(self._T), 4, 4))])
            self._p = np.concatenate([self._p, np.zeros((cap - len(self._p), 3))])
            self._C = np.concatenate([self._C, np.zeros((cap - len(self._C), 3, 3))])
        self._T[self._n], self._p[self._n], self._C[self._n] = T, p, C
        self._n += 1

    def _solve(self) -> ProgressiveStep:
        n = self.n_frames
        if n < self._min:
            return ProgressiveStep(n, n, False, np.nan, np.nan, np.nan, 0, False, None)
        T, p = self._T[:n], self._p[:n]
        _check_geometry(T, p)
        C = self._C[:n] if self._has_cov else np.broadcast_to(np.eye(3), (n, 3, 3))
        last = self._last
        x0 = (  # the previous estimate, exactly as solve_invariant_point's warm start takes it
            _closed_form(T, p)
            if last is None
            else (
                last.T_scope_cam[:3, :3].copy(),
                last.T_scope_cam[:3, 3].copy(),
                last.p_tracker_point.copy(),
            )
        )
        S = None if self._tracker_noise is None else self._S[:n]
        noise = Noise(C, self._s_t, self._s_r, bool(self._has_cov), S)
        res = _solve(T, p, x0, noise, self._loss, self._outlier_sigma, self._max_iter)
        self._last = res
        fwd, bwd = self._errors(res)
        stop = self._meets_tolerance(fwd, bwd, res.sd_p_tracker_point_mm)
        return ProgressiveStep(
            n, n, True, fwd, bwd, res.sd_p_tracker_point_mm, int((~res.inliers).sum()), stop, res
        )

    def _errors(self, res: InvariantPointResult) -> tuple[float, float]:
        b = self._base
        if b is None:
            return np.nan, np.nan
        fwd = bwd = np.nan
        if b.p_cam_point is not None and b.p_tracker_point is not None:
            X = b.T_tracker_scope @ res.T_scope_cam  # T_tracker_cam of each base frame, Eq. 2
            est = np.einsum("mij,mj->mi", X[:, :3, :3], b.p_cam_point) + X[:, :3, 3]
            fwd = float(np.mean(np.linalg.norm(est - b.p_tracker_point, axis=1)))
        if self._camera is not None and b.uv_px is not None:
            T_cam_tracker = se3.inv(b.T_tracker_scope @ res.T_scope_cam)  # Eq. 4
            pc = (
                np.einsum("mij,j->mi", T_cam_tracker[:, :3, :3], res.p_tracker_point)
                + T_cam_tracker[:, :3, 3]
            )
            uv = project_points(pc, self._camera, behind="nan", outside="nan")
            bwd = float(np.mean(np.linalg.norm(uv - b.uv_px, axis=1)))
        return fwd, bwd

    def _meets_tolerance(self, fwd: float, bwd: float, sd: float) -> bool:
        checks = []
        if self._tol_mm is not None:
            checks.append((fwd if np.isfinite(fwd) else sd) <= self._tol_mm)
        if self._tol_px is not None:
            checks.append(np.isfinite(bwd) and bwd <= self._tol_px)
        return bool(checks) and all(checks)
