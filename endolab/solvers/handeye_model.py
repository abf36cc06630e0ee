"""The measurement model of the hand-eye family (AX = XB, AX = YB, AX = BYC), shared openly.

The solvers :func:`~endolab.solvers.handeye.solve_hand_eye`,
:func:`~endolab.solvers.robot_world.solve_robot_world` and :func:`~endolab.solvers.axbyc.solve_axbyc`
(through :mod:`endolab.solvers.handeye_pipeline`) and the Cramér-Rao bounds of
:mod:`endolab.solvers.bounds` use this one model; the module docstring of
:mod:`endolab.solvers.handeye` states it. Here live:

* what was measured and how noisy: :class:`PoseNoise` (tracked and camera poses; defined in
  :mod:`endolab.solvers.noise_models` with the other noise models) and :class:`CornerObservations`
  (raw corners through a camera model);
* the perturbation of the noise model, ``T (+) (w, rho) = (R exp(w), t + rho)`` (:func:`boxplus`,
  :func:`boxminus`), and its SO(3) kernels (:func:`log_rotation`, :func:`polar`,
  :func:`quat_multiply`);
* the checks of the pose stacks and of their rotation content (:func:`check_poses`,
  :func:`check_diversity`, :func:`motion_diversity`);
* the predicted camera measurements with the true tracked poses as nuisance parameters
  (:class:`HandEyeProblem`, with the camera terms :class:`PoseCamera` and :class:`CornerCamera`), their
  analytic linearisation (:func:`chain_jacobians`, :func:`linearize`) and the Schur complement that
  eliminates the per-pose nuisances (:func:`schur`).

Arrays passed between these functions are not validated again: the public solvers and bounds check
their inputs first (:func:`check_poses`, :func:`endolab.solvers.handeye_pipeline.check_inputs`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from .. import se3
from .._validate import as_float_array, check_positive
from ..camera import CameraModel, project_points
from ..errors import ConvergenceError, DegenerateInputError, InputError
from ._common import check_threshold
from .noise_models import PoseNoise, sqrt_information

__all__ = [
    "MIN_ROTATION_DEG",
    "MIN_AXIS_SPREAD_DEG",
    "PoseNoise",
    "CornerObservations",
    "sqrt_information",
    "log_rotation",
    "boxplus",
    "boxminus",
    "polar",
    "quat_multiply",
    "check_poses",
    "motion_diversity",
    "check_diversity",
    "PoseCamera",
    "CornerCamera",
    "HandEyeProblem",
    "Linearization",
    "chain_jacobians",
    "linearize",
    "schur",
]


MIN_ROTATION_DEG = 2.0  # a largest relative rotation below this is "pure translation"
MIN_AXIS_SPREAD_DEG = 2.0  # rotation axes closer than this are "one axis only"
_H_TRANS = 1e-4  # finite-difference step of the corner Jacobians, mm


# ==================================================================================================
# noise models and raw observations


@dataclass(frozen=True, eq=False)
class CornerObservations:
    """Raw corner detections of the calibration pattern, one set per view, for the ML refinement.

    Parameters
    ----------
    object_points : array_like, shape (M, 3), or sequence of N arrays (M_i, 3)
        Pattern points in the ``grid`` frame, mm; one array shared by all views, or one per view
        (partial views of the pattern).
    image_points : array_like, shape (N, M, 2), or sequence of N arrays (M_i, 2)
        Their detected positions in the (distorted) image, px.
    camera : CameraModel
        Calibrated intrinsics, used as exact.
    pixel_sigma_px : float
        Standard deviation of each detected coordinate, px (> 0).
    """

    object_points: object
    image_points: object
    camera: CameraModel
    pixel_sigma_px: float
    n_views: int = field(init=False)
    p_grid: np.ndarray = field(init=False, repr=False)  # (P, 3) concatenated
    uv: np.ndarray = field(init=False, repr=False)  # (P, 2)
    view: np.ndarray = field(init=False, repr=False)  # (P,) view index, sorted
    starts: np.ndarray = field(init=False, repr=False)  # (N,) first row of each view

    def __post_init__(self) -> None:
        if not isinstance(self.camera, CameraModel):
            raise InputError(
                f"corners.camera must be an endolab.camera.CameraModel; got {type(self.camera).__name__}"
            )
        check_positive(self.pixel_sigma_px, "pixel_sigma_px")
        uv = _as_views(self.image_points, "image_points", 2)
        P = _object_views(self.object_points, len(uv))
        for i, (p, u) in enumerate(zip(P, uv, strict=True)):
            if len(p) != len(u):
                raise InputError(f"view {i}: object_points has {len(p)} points but image_points has {len(u)}")
            if len(p) < 4:
                raise InputError(f"view {i} has {len(p)} corners; each view needs at least 4")
        counts = np.array([len(u) for u in uv])
        object.__setattr__(self, "n_views", len(uv))
        object.__setattr__(self, "p_grid", np.concatenate(P))
        object.__setattr__(self, "uv", np.concatenate(uv))
        object.__setattr__(self, "view", np.repeat(np.arange(len(uv)), counts))
        object.__setattr__(self, "starts", np.r_[0, np.cumsum(counts)[:-1]])

    @property
    def counts(self) -> np.ndarray:
        """Number of corners per view, shape (N,)."""
        return np.bincount(self.view, minlength=self.n_views)

    def subset(self, idx: ArrayLike) -> CornerObservations:
        """The observations of views ``idx`` (an index array), in that order."""
        idx = np.asarray(idx, dtype=int)
        P = [self.p_grid[self.view == i] for i in idx]
        U = [self.uv[self.view == i] for i in idx]
        return CornerObservations(P, U, self.camera, self.pixel_sigma_px)


def _as_views(value: object, name: str, width: int) -> list[np.ndarray]:
    if isinstance(value, np.ndarray) and value.ndim == 3:
        value = list(value)
    if not isinstance(value, (list, tuple)) or not value:
        raise InputError(f"{name} must be a non-empty sequence of (M_i, {width}) arrays, one per view")
    return [as_float_array(v, f"{name}[{i}]", (None, width)) for i, v in enumerate(value)]


def _object_views(value: object, n: int) -> list[np.ndarray]:
    arr = np.asarray(value, dtype=object) if isinstance(value, (list, tuple)) else value
    if isinstance(arr, np.ndarray) and arr.dtype != object and arr.ndim == 2:
        shared = as_float_array(arr, "object_points", (None, 3))
        return [shared] * n
    views = _as_views(value, "object_points", 3)
    if len(views) != n:
        raise InputError(f"object_points has {len(views)} views but image_points has {n}; pass one per view")
    return views


# ==================================================================================================
# SE(3) perturbation kernels (no validation: inputs were checked at the public boundary)


def _angle_terms(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``theta^2``, ``theta`` made safe to divide by (1 where small) and the small-angle mask of
    rotation vectors ``phi`` (..., 3), each shaped (..., 1, 1) to scale stacked 3 x 3 matrices."""
    th2 = np.sum(phi * phi, axis=-1)[..., None, None]
    small = th2 < 1e-8
    return th2, np.where(small, 1.0, np.sqrt(th2)), small


def _exp(w: np.ndarray) -> np.ndarray:
    th2, ts, small = _angle_terms(w)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    W = se3.hat(w)
    return np.eye(3) + a * W + b * (W @ W)


def log_rotation(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (rad) of rotation matrices, unchecked: the model's SO(3) log.

    From the antisymmetric part (accurate for small angles), through the quaternion
    (:func:`endolab.se3.quat_from_R`) near pi. :func:`endolab.se3.log_so3` is the checked log of the
    package; the two differ in the last bits, and the hand-eye family keeps this one.

    Parameters
    ----------
    R : numpy.ndarray, shape (..., 3, 3)

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        Axis times angle, angle in ``[0, pi]``, rad.
    """
    s = _vee_skew(R)
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    sn = np.linalg.norm(s, axis=-1)
    th = np.arctan2(sn, c)
    small = sn < 1e-7
    w = s * np.where(small, 1.0 + th**2 / 6.0, th / np.where(small, 1.0, sn))[..., None]
    near_pi = c < -0.99  # the antisymmetric part loses the axis near pi: use the quaternion there
    if np.any(near_pi):
        q = se3.quat_from_R(R[near_pi])  # w >= 0
        v = q[:, 1:]
        vn = np.linalg.norm(v, axis=1, keepdims=True)
        w[near_pi] = v * (2.0 * np.arctan2(vn, q[:, :1]) / vn)
    return w


def _vee_skew(M: np.ndarray) -> np.ndarray:
    return 0.5 * np.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], -1
    )


def boxplus(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``T (+) (w, rho)``: ``R exp(w)``, ``t + rho`` (the perturbation of the noise model).

    Parameters
    ----------
    T : numpy.ndarray, shape (..., 4, 4)
    xi : numpy.ndarray, shape (..., 6)
        ``(w rad, rho mm)``.

    Returns
    -------
    numpy.ndarray, shape (..., 4, 4)
    """
    return se3.from_R_t(T[..., :3, :3] @ _exp(xi[..., :3]), T[..., :3, 3] + xi[..., 3:], check=False)


def boxminus(T1: np.ndarray, T0: np.ndarray) -> np.ndarray:
    """``(w, rho)`` with ``T1 = T0 (+) (w, rho)``: the inverse of :func:`boxplus`.

    Parameters
    ----------
    T1, T0 : numpy.ndarray, shape (..., 4, 4)

    Returns
    -------
    numpy.ndarray, shape (..., 6)
        ``(w rad, rho mm)``.
    """
    dR = np.swapaxes(T0[..., :3, :3], -1, -2) @ T1[..., :3, :3]
    return np.concatenate([log_rotation(dR), T1[..., :3, 3] - T0[..., :3, 3]], -1)


def polar(M: np.ndarray) -> np.ndarray:
    """Nearest rotation to ``sign(det M) M`` (OpenCV's ``normalizeRotation``: SVD, reflection fixed).

    Parameters
    ----------
    M : numpy.ndarray, shape (3, 3)
        A rotation estimate (e.g. a sum of rotations, or a least-squares block).

    Returns
    -------
    numpy.ndarray, shape (3, 3)

    Raises
    ------
    DegenerateInputError
        ``M`` is singular: the poses do not determine the rotation.
    """
    if not np.isfinite(M).all():
        raise DegenerateInputError(
            "the rotation estimate is not finite; the poses do not determine the rotation"
        )
    U, s, Vt = np.linalg.svd(M)
    if s[0] * s[1] * s[2] < np.finfo(float).eps * max(s[0] ** 3, 1e-300):
        raise DegenerateInputError(
            "the rotation estimate is singular; the poses do not determine the rotation"
        )
    R = U @ Vt  # the orthogonal polar factor of M; of sign(det M) M it is sign(det M) R
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    return R if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) > 0 else -R


def quat_multiply(s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Hamilton product ``s t`` of quaternions ``(w, x, y, z)``, stacked.

    Parameters
    ----------
    s, t : numpy.ndarray, shape (..., 4)

    Returns
    -------
    numpy.ndarray, shape (..., 4)
    """
    s0, s1, s2, s3 = np.moveaxis(s, -1, 0)
    t0, t1, t2, t3 = np.moveaxis(t, -1, 0)
    return np.stack(
        [
            s0 * t0 - s1 * t1 - s2 * t2 - s3 * t3,
            s0 * t1 + s1 * t0 + s2 * t3 - s3 * t2,
            s0 * t2 - s1 * t3 + s2 * t0 + s3 * t1,
            s0 * t3 + s1 * t2 - s2 * t1 + s3 * t0,
        ],
        -1,
    )


# ==================================================================================================
# pose checks and pose diversity


def check_poses(T: ArrayLike, name: str, n_min: int = 3) -> np.ndarray:
    """A checked stack of poses for the hand-eye family.

    Parameters
    ----------
    T : array_like, shape (N, 4, 4)
        Rigid transforms (checked by :func:`endolab.se3.check_T`), mm.
    name : str
        Argument name for the messages.
    n_min : int
        Fewest poses accepted.

    Returns
    -------
    numpy.ndarray, float64, C-contiguous, shape (N, 4, 4)

    Raises
    ------
    InputError
        Not a rigid stack, or fewer than ``n_min`` poses.
    """
    T = se3.check_T(T, name)
    if T.ndim != 3:
        raise InputError(f"{name} must be a stack (N, 4, 4) of poses; got shape {T.shape}")
    if len(T) < n_min:
        raise InputError(
            f"{name} has {len(T)} poses; hand-eye calibration needs at least {n_min} poses with rotations "
            "about >= 2 non-parallel axes"
        )
    return np.ascontiguousarray(T)


def motion_diversity(T_tracker_scope: ArrayLike) -> tuple[float, float]:
    """Rotation content of a pose set: largest relative rotation and spread of the rotation axes.

    Over all pairs ``i < j`` the relative rotations ``R_j^T R_i`` (body frame) are written as
    ``p = 2 sin(theta/2) axis`` (Tsai & Lenz's vectors, so small rotations weigh little). With
    ``lambda_1 >= lambda_2`` the two largest eigenvalues of ``sum p p^T``, the axis spread is
    ``2 atan(sqrt(lambda_2 / lambda_1))``: the angle between two equally weighted axes (90 deg for
    orthogonal ones, 0 for rotations about one axis only).

    Parameters
    ----------
    T_tracker_scope : array_like, shape (N, 4, 4)
        Poses (any ``T_a_b`` stack; the rotations are used).

    Returns
    -------
    max_rotation_deg : float
        Largest relative rotation angle between two poses, deg.
    axis_spread_deg : float
        Spread of the relative rotation axes, deg, in ``[0, 90]``.
    """
    T = check_poses(T_tracker_scope, "T_tracker_scope", n_min=2)
    return _diversity(T[:, :3, :3])[:2]


_DIAG3 = np.arange(3)


@lru_cache(maxsize=16)
def _pair_index(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, 1)


def _diversity(R: np.ndarray) -> tuple[float, float, float]:
    """(largest, median) relative rotation of all pairs, deg, and the axis spread, deg.

    With unit quaternions ``q_i`` of ``R_i``, the pair ``R_j^T R_i`` has ``cos(theta/2) = |q_j . q_i|``
    and the vector part ``v_ij = L_j q_i``, ``L_j = [-v_j, w_j I - [v_j]_x]``. ``v_ji = -v_ij`` and
    ``v_ii = 0``, so ``sum_{i<j} p p^T`` (``p = 2 v``) is ``2 sum_j L_j Q L_j^T`` with ``Q = sum_i q_i
    q_i^T``: O(N) instead of a product per pair.
    """
    n = len(R)
    q = se3.quat_from_R(R)
    i, j = _pair_index(n)
    c = np.sort(np.minimum(np.abs(q @ q.T)[i, j], 1.0))  # cos(theta/2), largest rotation first
    mid = c[[(len(c) - 1) // 2, len(c) // 2]]
    max_deg = float(np.degrees(2.0 * np.arccos(c[0])))
    med_deg = float(np.degrees(np.arccos(mid).sum()))  # the mean of the two middle angles
    L = np.zeros((n, 3, 4))
    L[:, :, 0] = -q[:, 1:]
    L[:, _DIAG3, _DIAG3 + 1] = q[:, :1]
    x, y, z = q[:, 1], q[:, 2], q[:, 3]
    L[:, 0, 2], L[:, 0, 3], L[:, 1, 3] = z, -y, x  # w I - [v]_x off the diagonal
    L[:, 1, 1], L[:, 2, 1], L[:, 2, 2] = -z, y, -x
    lam = np.linalg.eigvalsh(2.0 * np.einsum("jak,jbk->ab", L @ (q.T @ q), L))
    if lam[2] <= 0:
        return max_deg, 0.0, med_deg
    return max_deg, float(np.degrees(2.0 * np.arctan(np.sqrt(max(lam[1], 0.0) / lam[2])))), med_deg


def check_diversity(
    R: np.ndarray, name: str, min_rotation_deg: float, min_axis_spread_deg: float, what: str = "the endoscope"
) -> dict:
    """Refuse pure translations and rotations about one axis (see :func:`motion_diversity`).

    Parameters
    ----------
    R : numpy.ndarray, shape (N, 3, 3)
        Rotations of the moving side (``T_tracker_scope`` or ``T_gridmarker_scope``).
    name : str
        What ``R`` is, for the messages.
    min_rotation_deg, min_axis_spread_deg : float
        Thresholds of the largest relative rotation and of the axis spread, deg.
    what : str
        What the user should rotate, for the messages.

    Returns
    -------
    dict
        ``max_rotation_deg``, ``axis_spread_deg``, ``pair_selection`` (``"absolute"``), ``n_pairs``
        and ``pair_rotation_deg_median``: the start of the diagnostics (closed forms update it).

    Raises
    ------
    DegenerateInputError
        Below either threshold, saying what to change.
    """
    min_rotation_deg = check_threshold(min_rotation_deg, "min_rotation_deg")
    min_axis_spread_deg = check_threshold(min_axis_spread_deg, "min_axis_spread_deg")
    max_deg, spread, med_deg = _diversity(R)
    if max_deg < min_rotation_deg:
        raise DegenerateInputError(
            f"{name}: the poses differ by translations only (largest relative rotation {max_deg:.2f} deg, "
            f"need >= {min_rotation_deg:g} deg); rotate {what} between poses, by 15-40 deg about two "
            "non-parallel axes"
        )
    if spread < min_axis_spread_deg:
        raise DegenerateInputError(
            f"{name}: all rotations are about one axis (axis spread {spread:.2f} deg, need >= "
            f"{min_axis_spread_deg:g} deg); rotate {what} about a second axis"
        )
    return {
        "max_rotation_deg": max_deg,
        "axis_spread_deg": spread,
        "pair_selection": "absolute",
        "n_pairs": len(R) * (len(R) - 1) // 2,
        "pair_rotation_deg_median": med_deg,
    }


# ==================================================================================================
# measurement model: camera terms, predicted poses, linearisation, Schur complement


class PoseCamera:
    """Camera poses ``T_cam_grid`` measured with Gaussian pose noise (whitened residuals)."""

    def __init__(self, C_meas: np.ndarray, W: np.ndarray) -> None:
        self.C, self.W = C_meas, W
        self.m = np.full(len(C_meas), 6)

    def subset(self, idx: np.ndarray) -> PoseCamera:
        """The camera term of poses ``idx``."""
        return PoseCamera(self.C[idx], self.W[idx])

    def residual(self, C: np.ndarray) -> np.ndarray:
        """Whitened residuals (N, 6) of the predicted poses ``C`` (N, 4, 4)."""
        return np.einsum("nij,nj->ni", self.W, boxminus(self.C, C))

    def cost(self, C: np.ndarray) -> np.ndarray:
        """Per-pose cost (N,): the squared whitened residuals summed."""
        return np.sum(self.residual(C) ** 2, axis=1)

    def normal(self, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-pose cost (N,), Gauss-Newton matrices ``J^T J`` (N, 6, 6) and gradients ``J^T r`` (N, 6)
        w.r.t. the perturbation ``c`` of ``C (+) c``."""
        e = boxminus(self.C, C)
        r0 = np.einsum("nij,nj->ni", self.W, e)
        J = np.zeros((len(C), 6, 6))  # d e / d c for C (+) c: -J_l^-1(e_w) and -I
        J[:, :3, :3] = -_left_jacobian_inv(e[:, :3])
        J[:, 3:, 3:] = -np.eye(3)
        J = self.W @ J
        return np.sum(r0**2, 1), np.einsum("nik,nil->nkl", J, J), np.einsum("nik,ni->nk", J, r0)


class CornerCamera:
    """Raw corners through the camera model; residuals ``(projected - detected) / sigma``."""

    def __init__(self, obs: CornerObservations) -> None:
        self.obs = obs
        self.m = 2 * obs.counts

    def subset(self, idx: ArrayLike) -> CornerCamera:
        """The camera term of views ``idx``."""
        return CornerCamera(self.obs.subset(idx))

    def _points(self, C: np.ndarray) -> np.ndarray:
        o = self.obs
        return np.einsum("pij,pj->pi", C[o.view, :3, :3], o.p_grid) + C[o.view, :3, 3]

    def _res_p(self, p_cam: np.ndarray) -> np.ndarray:
        uv = project_points(p_cam, self.obs.camera, behind="nan", outside="nan")
        return (uv - self.obs.uv) / self.obs.pixel_sigma_px

    def cost(self, C: np.ndarray) -> np.ndarray:
        """Per-view cost (N,) of the predicted poses ``C`` (N, 4, 4); inf where a corner is invalid."""
        r = self._res_p(self._points(C))
        c = np.add.reduceat(np.sum(r * r, axis=1), self.obs.starts)
        return np.where(np.isfinite(c), c, np.inf)

    def normal(self, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-view cost (N,), ``J^T J`` (N, 6, 6) and ``J^T r`` (N, 6) w.r.t. the perturbation of ``C``.

        Raises :class:`ConvergenceError` if a corner left the camera model's validity region.
        """
        p = self._points(C)
        r0 = self._res_p(p)
        if not np.all(np.isfinite(r0)):
            raise ConvergenceError("a pattern corner left the camera's validity region during the refinement")
        Jp = np.empty(r0.shape + (3,))  # d r / d p_cam by forward differences (any camera model)
        for k in range(3):
            dp = np.zeros(3)
            dp[k] = _H_TRANS
            Jp[..., k] = (self._res_p(p + dp) - r0) / _H_TRANS
        # p_cam = R_C exp(w) p_grid + t_C + rho: d/dw = -R_C [p_grid]x, d/drho = I
        o = self.obs
        Jc = np.concatenate([-Jp @ C[o.view, :3, :3] @ se3.hat(o.p_grid), Jp], axis=-1)
        st = o.starts
        H = np.add.reduceat(np.einsum("pak,pal->pkl", Jc, Jc), st)
        g = np.add.reduceat(np.einsum("pak,pa->pk", Jc, r0), st)
        return np.add.reduceat(np.sum(r0**2, 1), st), H, g


class HandEyeProblem:
    """Predicted ``T_cam_grid_i = X^-1 A_i^-1 Y`` (``B is None``) or ``X^-1 A_i^-1 B_i Y`` (AX=BYC),
    with the true tracker poses ``A_i = A_meas (+) a_i`` (and ``B_i = B_meas (+) b_i``) as nuisances."""

    def __init__(
        self,
        A: np.ndarray,
        WA: np.ndarray,
        B: np.ndarray | None,
        WB: np.ndarray | None,
        camera: PoseCamera | CornerCamera,
    ) -> None:
        self.A, self.WA, self.B, self.WB, self.camera = A, WA, B, WB, camera
        self.n = len(A)
        self.nl = 6 if B is None else 12
        info = np.zeros((self.n, self.nl, self.nl))
        info[:, :6, :6] = np.swapaxes(WA, 1, 2) @ WA
        if B is not None:
            WB = cast(np.ndarray, WB)  # given together with B
            info[:, 6:, 6:] = np.swapaxes(WB, 1, 2) @ WB
        self.info_l = info

    def subset(self, idx: ArrayLike) -> HandEyeProblem:
        """The problem of poses ``idx`` (itself when ``idx`` is every pose, in order)."""
        idx = np.asarray(idx, dtype=int)
        if np.array_equal(idx, np.arange(self.n)):
            return self
        B, WB = (None, None) if self.B is None else (self.B[idx], cast(np.ndarray, self.WB)[idx])
        return HandEyeProblem(self.A[idx], self.WA[idx], B, WB, self.camera.subset(idx))

    def predict(self, X: np.ndarray, Y: np.ndarray, loc: np.ndarray) -> np.ndarray:
        """Predicted ``T_cam_grid`` (N, 4, 4) at ``X``, ``Y`` (4, 4) and the locals ``loc`` (N, nl)."""
        chain = se3.inv(boxplus(self.A, loc[:, :6]), check=False)
        if self.B is not None:
            chain = chain @ boxplus(self.B, loc[:, 6:])
        return se3.inv(X, check=False) @ chain @ Y

    def cost(self, X: np.ndarray, Y: np.ndarray, loc: np.ndarray) -> np.ndarray:
        """Per-pose cost (N,): tracker prior on the locals plus the camera term."""
        return np.einsum("ni,nij,nj->n", loc, self.info_l, loc) + self.camera.cost(self.predict(X, Y, loc))


@dataclass
class Linearization:
    """Normal equations of :class:`HandEyeProblem` at one point, blocked for the Schur complement:
    locals ``U``, locals-globals ``Wb``, globals ``V`` and the right-hand sides ``bl``, ``bg``."""

    cost: np.ndarray  # (N,) per pose
    U: np.ndarray  # (N, nl, nl)
    Wb: np.ndarray  # (N, nl, 12)
    V: np.ndarray  # (12, 12)
    bl: np.ndarray  # (N, nl)
    bg: np.ndarray  # (12,)


def _right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3): ``exp(phi + d) = exp(phi) exp(J_r(phi) d)`` to first order, stacked."""
    th2, ts, small = _angle_terms(phi)
    a = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (ts - np.sin(ts)) / ts**3)
    P = se3.hat(phi)
    return np.eye(3) - a * P + b * (P @ P)


def _left_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian of SO(3): ``log(exp(d) exp(phi)) = phi + J_l^-1(phi) d`` to first order."""
    th2, ts, small = _angle_terms(phi)
    c = np.where(small, 1.0 / 12.0 + th2 / 720.0, 1.0 / ts**2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
    P = se3.hat(phi)
    return np.eye(3) + 0.5 * P + c * (P @ P)


def chain_jacobians(
    prob: HandEyeProblem, X: np.ndarray, Y: np.ndarray, loc: np.ndarray, C0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of the perturbation ``c`` of ``C = X^-1 A^-1 [B] Y`` (``C = C0 (+) c``) w.r.t. the
    global perturbations ``(x, y)`` (N, 6, 12) and the additive locals ``loc`` (N, 6, nl), analytic."""
    n = prob.n
    RXt, tX, RY, tY = X[:3, :3].T, X[:3, 3], Y[:3, :3], Y[:3, 3]
    RCt, tC = np.swapaxes(C0[:, :3, :3], 1, 2), C0[:, :3, 3]
    RAt = np.swapaxes(boxplus(prob.A, loc[:, :6])[:, :3, :3], 1, 2)
    Dg = np.zeros((n, 6, 12))
    Dg[:, :3, 0:3] = -RCt  # X (+) (w, rho): R_C -> exp(-R_C^T w) ..., t_C -> t_C + [t_C]x w - R_X^T rho
    Dg[:, 3:, 0:3] = se3.hat(tC)
    Dg[:, 3:, 3:6] = -RXt
    Dg[:, :3, 6:9] = np.eye(3)  # Y (+) (w, rho): R_C exp(w), t_C + R_C R_Y^T rho
    Dg[:, 3:, 9:12] = np.swapaxes(RCt, 1, 2) @ RY.T
    Dl = np.zeros((n, 6, prob.nl))
    Dl[:, :3, 0:3] = -RCt @ RXt  # A (+) (w, rho)
    Dl[:, 3:, 0:3] = RXt @ se3.hat(tX + tC @ RXt)
    Dl[:, 3:, 3:6] = -RXt @ RAt
    if prob.B is not None:  # B (+) (w, rho)
        RB = boxplus(prob.B, loc[:, 6:])[:, :3, :3]
        Dl[:, :3, 6:9] = RY.T
        Dl[:, 3:, 6:9] = -RXt @ RAt @ RB @ se3.hat(tY)
        Dl[:, 3:, 9:12] = RXt @ RAt
        Dl[:, :, 6:9] = Dl[:, :, 6:9] @ _right_jacobian(loc[:, 6:9])
    Dl[:, :, 0:3] = Dl[:, :, 0:3] @ _right_jacobian(loc[:, 0:3])  # the locals are additive
    return Dg, Dl


def linearize(prob: HandEyeProblem, X: np.ndarray, Y: np.ndarray, loc: np.ndarray) -> Linearization:
    """Gauss-Newton normal equations of ``prob`` at ``X``, ``Y`` (4, 4) and the locals ``loc`` (N, nl)."""
    C0 = prob.predict(X, Y, loc)
    cost_c, H, g = prob.camera.normal(C0)
    Dg, Dl = chain_jacobians(prob, X, Y, loc, C0)
    HDl, HDg = H @ Dl, H @ Dg
    info_l = prob.info_l
    return Linearization(
        cost=cost_c + np.einsum("ni,nij,nj->n", loc, info_l, loc),
        U=info_l + np.swapaxes(Dl, 1, 2) @ HDl,
        Wb=np.swapaxes(Dl, 1, 2) @ HDg,
        V=np.einsum("nki,nkj->ij", Dg, HDg),
        bl=-(np.einsum("nij,nj->ni", info_l, loc) + np.einsum("nki,nk->ni", Dl, g)),
        bg=-np.einsum("nki,nk->i", Dg, g),
    )


def schur(lin: Linearization, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reduced system for the 12 global parameters (locals eliminated), with Marquardt damping ``mu``."""
    U = lin.U + mu * (np.eye(lin.U.shape[1]) * np.einsum("nii->ni", lin.U)[:, None, :])
    Uinv_W = np.linalg.solve(U, lin.Wb)
    Uinv_b = np.linalg.solve(U, lin.bl[..., None])[..., 0]
    S = lin.V + mu * np.diag(np.diag(lin.V)) - np.einsum("nki,nkj->ij", lin.Wb, Uinv_W)
    rhs = lin.bg - np.einsum("nki,nk->i", lin.Wb, Uinv_b)
    return S, rhs, Uinv_W, Uinv_b
