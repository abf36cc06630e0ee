"""Rigid transforms in SE(3) as plain ``(4, 4)`` / ``(N, 4, 4)`` float64 arrays.

Naming: ``T_dst_src`` maps coordinates in frame ``src`` to frame ``dst``,
``p_dst = T_dst_src @ p_src``; a product is valid when the touching names match,
``T_a_b @ T_b_c -> T_a_c`` (see ``docs/conventions.md``). Translations are millimetres, angles are
radians inside code and degrees only in names that say so (``rot_err_deg``).

External conventions are translated here, once each:

* NDI trackers send scalar-first unit quaternions ``(q0, qx, qy, qz)`` and millimetres
  (:func:`from_quat_wxyz`, :func:`to_quat_wxyz`);
* OpenCV's ``rvec, tvec`` (``solvePnP``, ``calibrateCamera``) is ``T_cam_grid``
  (:func:`from_rvec_tvec`, :func:`to_rvec_tvec`).

Every public function checks its input (:func:`check_T`, :func:`check_R`) except the unchecked
kernels for inner loops on data already checked at a public boundary (pytransform3d's ``check=``
pattern): :func:`hat`, :func:`quat_from_R`, :func:`R_from_quat`, and :func:`inv` / :func:`from_R_t`
with ``check=False``.

Everything is vectorised over a leading stack axis. Rotation log/exp and quaternion conversions are
written out (Shepperd's method, a branch for angles near pi) instead of delegating to SciPy, whose
quaternion order changed across versions (``scalar_first`` exists only from SciPy 1.14).
"""

from __future__ import annotations

from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_float_array, check_positive, check_rng
from .errors import InputError

__all__ = [
    "check_T",
    "check_R",
    "inv",
    "compose",
    "transform_points",
    "from_R_t",
    "hat",
    "exp_so3",
    "log_so3",
    "quat_from_R",
    "R_from_quat",
    "from_quat_wxyz",
    "to_quat_wxyz",
    "from_rvec_tvec",
    "to_rvec_tvec",
    "rot_err_deg",
    "trans_err_mm",
    "rotation_angle_rad",
    "average_rotations",
    "average_transforms",
    "interpolate_poses",
    "random_T",
]

_EYE3 = np.eye(3)
_RIGID_TOL = 1e-6  # max |R^T R - I| and |det R - 1| accepted as rigid (float32 tracker data passes)


# --------------------------------------------------------------------------------------------------
# validation


def check_R(R: ArrayLike, name: str = "R", *, tol: float = _RIGID_TOL) -> np.ndarray:
    """Check a rotation matrix or a stack of them.

    Parameters
    ----------
    R : array_like, shape (3, 3) or (N, 3, 3)
    name : str
        Argument name used in error messages.
    tol : float
        Largest accepted deviation of ``R^T R`` from identity and of ``det R`` from 1.

    Returns
    -------
    numpy.ndarray, float64, same shape.
    """
    R = as_float_array(R, name, (3, 3), batch=True)
    _check_rotation_block(R, name, tol)
    return R


_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[[0, 1, 2], [1, 2, 0], [2, 0, 1]] = 1.0
_LEVI_CIVITA[[0, 2, 1], [2, 1, 0], [1, 0, 2]] = -1.0


def _check_rotation_block(R: np.ndarray, name: str, tol: float) -> None:
    """The rigidity test of :func:`check_R` on a checked float array (..., 3, 3); ``det`` as the triple
    product ``r_0 . (r_1 x r_2)`` of the rows (one contraction, no LAPACK call per check)."""
    orth_err = np.abs(np.swapaxes(R, -1, -2) @ R - _EYE3).max(axis=(-2, -1))
    det = np.einsum("ijk,...i,...j,...k->...", _LEVI_CIVITA, R[..., 0, :], R[..., 1, :], R[..., 2, :])
    bad = np.atleast_1d((orth_err > tol) | (np.abs(det - 1.0) > tol))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        where = f" (entry {i} of {bad.size})" if R.ndim == 3 else ""
        worst, det_i = float(np.atleast_1d(orth_err)[i]), float(np.atleast_1d(det)[i])
        raise InputError(
            f"{name} is not a rotation{where}: |R^T R - I| = {worst:.2e}, det = {det_i:.6f}; "
            "pass an orthonormal matrix with det +1 (re-orthonormalise with an SVD if it is a noisy estimate)"
        )


def check_T(T: ArrayLike, name: str = "T", *, tol: float = _RIGID_TOL) -> np.ndarray:
    """Check a rigid transform ``(4, 4)`` or a stack ``(N, 4, 4)``.

    Checks shape, finiteness, the bottom row ``[0, 0, 0, 1]`` and that the rotation block is
    orthonormal with determinant +1 (within ``tol``).

    Parameters
    ----------
    T : array_like, shape (4, 4) or (N, 4, 4)
        Transform(s) ``T_dst_src``; translation in mm.
    name : str
        Argument name used in error messages.
    tol : float
        Tolerance of the rigidity test.

    Returns
    -------
    numpy.ndarray
        float64 copy-free view of the input when possible.

    Raises
    ------
    InputError
        With the argument name, the failing entry and what to change.
    """
    T = as_float_array(T, name, (4, 4), batch=True)
    bottom = T[..., 3, :]
    bad_row = np.atleast_1d(np.abs(bottom - [0.0, 0.0, 0.0, 1.0]).max(axis=-1) > tol)
    if bad_row.any():
        i = int(np.flatnonzero(bad_row)[0])
        where = f" (entry {i} of {bad_row.size})" if T.ndim == 3 else ""
        raise InputError(f"{name} must have bottom row [0, 0, 0, 1]{where}; got {np.atleast_2d(bottom)[i]}")
    _check_rotation_block(T[..., :3, :3], f"{name}[..., :3, :3]", tol)  # T is finite float64 already
    return T


# --------------------------------------------------------------------------------------------------
# group operations


def inv(T: ArrayLike, *, check: bool = True) -> np.ndarray:
    """Inverse of rigid transform(s): ``inv(T_a_b) -> T_b_a``.

    Uses ``[R^T, -R^T t]`` (exact for rigid input, unlike ``numpy.linalg.inv``).

    Parameters
    ----------
    T : array_like, shape (4, 4) or (N, 4, 4)
        ``T_a_b``; translation in mm.
    check : bool
        Check ``T`` with :func:`check_T` first (the default). ``check=False`` is the unchecked kernel
        for inner loops on transforms already checked at a public boundary: ``T`` must then be a
        float64 array whose rotation block is orthonormal; nothing is converted or checked.

    Returns
    -------
    numpy.ndarray, float64, shape of ``T``
        ``T_b_a``, a new C-ordered array.

    Raises
    ------
    InputError
        With ``check=True``: ``T`` is not a rigid transform (or stack of them).
    """
    if check:
        T = check_T(T, "T")
    else:
        T = cast(np.ndarray, T)  # unchecked kernel: the caller passes a float64 array
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return from_R_t(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]), check=False)


def compose(*transforms: ArrayLike) -> np.ndarray:
    """Product of transforms left to right, broadcasting stacks: ``compose(T_a_b, T_b_c) -> T_a_c``.

    Each argument is ``(4, 4)`` or ``(N, 4, 4)``; stacks must have equal ``N`` (a single transform
    broadcasts against a stack).
    """
    if not transforms:
        raise InputError("compose needs at least one transform")
    Ts = [check_T(T, f"transforms[{i}]") for i, T in enumerate(transforms)]
    lengths = {T.shape[0] for T in Ts if T.ndim == 3}
    if len(lengths) > 1:
        raise InputError(
            f"compose: stacks have different lengths {sorted(lengths)}; pass equal-length stacks"
        )
    out = Ts[0]
    for T in Ts[1:]:
        out = out @ T
    return out


def transform_points(T_dst_src: ArrayLike, p_src: ArrayLike) -> np.ndarray:
    """Apply ``T_dst_src`` to points: ``p_dst = R p_src + t``.

    Parameters
    ----------
    T_dst_src : array_like, shape (4, 4) or (N, 4, 4)
    p_src : array_like, shape (3,) or (M, 3) [mm]; with a stack of N transforms, (N, 3) pairs each
        transform with one point.

    Returns
    -------
    numpy.ndarray, shape of the broadcast result, (..., 3) mm.
    """
    T = check_T(T_dst_src, "T_dst_src")
    p = as_float_array(p_src, "p_src", (3,), batch=True)
    if T.ndim == 3 and p.ndim == 2 and len(p) != len(T):
        raise InputError(
            f"p_src has {len(p)} points but T_dst_src has {len(T)} transforms; pass one point per transform"
        )
    if T.ndim == 2:
        return p @ T[:3, :3].T + T[:3, 3]
    # a stack of transforms: (N, 3) pairs point n with transform n; (3,) goes through every transform
    spec = "nij,j->ni" if p.ndim == 1 else "nij,nj->ni"
    return np.einsum(spec, T[:, :3, :3], p) + T[:, :3, 3]


def from_R_t(R: ArrayLike, t_mm: ArrayLike, *, check: bool = True) -> np.ndarray:
    """Build ``T`` from rotation(s) ``R`` and translation(s) ``t_mm``, broadcasting stacks.

    Parameters
    ----------
    R : array_like, shape (3, 3) or (N, 3, 3)
        Rotation block(s) of ``T_dst_src``.
    t_mm : array_like, shape (3,) or (N, 3)
        Translation(s), mm.
    check : bool
        Check ``R`` with :func:`check_R` and ``t_mm`` for shape and finiteness first (the default).
        ``check=False`` is the unchecked kernel for inner loops: ``R`` and ``t_mm`` are used as they
        are (arrays of the shapes above; ``R`` is not tested for orthonormality).

    Returns
    -------
    numpy.ndarray, float64, shape (4, 4) or (N, 4, 4)
        A new C-ordered array with bottom row ``[0, 0, 0, 1]``.

    Raises
    ------
    InputError
        With ``check=True``: ``R`` is not a rotation, ``t_mm`` has the wrong shape or NaN.
    """
    if check:
        R = check_R(R, "R")
        t_mm = as_float_array(t_mm, "t_mm", (3,), batch=True)
    sR, st = np.shape(R)[:-2], np.shape(t_mm)[:-1]
    shape = sR if sR == st else np.broadcast_shapes(sR, st)
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t_mm
    T[..., 3, 3] = 1.0
    return T


# --------------------------------------------------------------------------------------------------
# rotation vectors


def hat(w: ArrayLike) -> np.ndarray:
    """Skew-symmetric cross-product matrices: ``hat(w) @ v == numpy.cross(w, v)`` (unchecked kernel).

    Parameters
    ----------
    w : array_like, shape (..., 3)
        Vectors (e.g. rotation vectors, rad, or points, mm); not checked.

    Returns
    -------
    numpy.ndarray, float64, shape (..., 3, 3)
        ``[[0, -w_z, w_y], [w_z, 0, -w_x], [-w_y, w_x, 0]]`` per vector.
    """
    w = np.asarray(w)
    W = np.zeros(w.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2] = -w[..., 2], w[..., 1]
    W[..., 1, 0], W[..., 1, 2] = w[..., 2], -w[..., 0]
    W[..., 2, 0], W[..., 2, 1] = -w[..., 1], w[..., 0]
    return W


def exp_so3(rotvec_rad: ArrayLike) -> np.ndarray:
    """Rotation matrices from rotation vectors (axis times angle, rad), Rodrigues' formula.

    Parameters
    ----------
    rotvec_rad : array_like, shape (3,) or (N, 3)

    Returns
    -------
    numpy.ndarray, shape (3, 3) or (N, 3, 3)
    """
    w = as_float_array(rotvec_rad, "rotvec_rad", (3,), batch=True)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = hat(w)
    small = th < 1e-4
    th_safe = np.where(small, 1.0, th)
    # Taylor series near 0 keep full precision: sin(t)/t, (1-cos t)/t^2
    a = np.where(small, 1.0 - th**2 / 6.0 + th**4 / 120.0, np.sin(th_safe) / th_safe)
    b = np.where(small, 0.5 - th**2 / 24.0 + th**4 / 720.0, (1.0 - np.cos(th_safe)) / th_safe**2)
    return np.eye(3) + a * W + b * (W @ W)


def log_so3(R: ArrayLike) -> np.ndarray:
    """Rotation vectors (rad) of rotation matrices; the angle is in ``[0, pi]``.

    Goes through the unit quaternion, which is accurate near 0 and near pi alike.

    Parameters
    ----------
    R : array_like, shape (3, 3) or (N, 3, 3)

    Returns
    -------
    numpy.ndarray, shape (3,) or (N, 3)
    """
    q = quat_from_R(check_R(R, "R"))
    w, v = q[..., 0], q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, w)  # w >= 0, so angle in [0, pi]
    small = s < 1e-12
    scale = np.where(small, 2.0 / np.where(w == 0, 1.0, w), angle / np.where(small, 1.0, s))
    return v * scale[..., None]


def rotation_angle_rad(R: ArrayLike) -> np.ndarray:
    """Rotation angle in ``[0, pi]`` of rotation matrices (…, 3, 3), accurate at 0 and pi."""
    return np.linalg.norm(log_so3(R), axis=-1)


# --------------------------------------------------------------------------------------------------
# quaternions (scalar first, as NDI trackers send them)


def _shepperd_table() -> np.ndarray:
    """(9, 16): the entries of Shepperd's candidate matrix as linear combinations of ``R.flat``."""
    t = np.zeros((3, 3, 4, 4))
    for k in range(4):  # trace terms of the diagonal: 1 + tr, 1 + 2 m_kk - tr
        for i in range(3):
            t[i, i, k, k] = 1.0 if k == 0 or k - 1 == i else -1.0
    for a, (i, j) in enumerate(((2, 1), (0, 2), (1, 0)), start=1):  # m_ij - m_ji: w with x, y, z
        t[i, j, 0, a] = t[i, j, a, 0] = 1.0
        t[j, i, 0, a] = t[j, i, a, 0] = -1.0
    for a, b in ((1, 2), (1, 3), (2, 3)):  # m_ij + m_ji: the products of two vector components
        i, j = a - 1, b - 1
        t[i, j, a, b] = t[j, i, a, b] = t[i, j, b, a] = t[j, i, b, a] = 1.0
    return t.reshape(9, 16)


_SHEPPERD = _shepperd_table()
_DIAG4 = np.arange(4)


def quat_from_R(R: ArrayLike) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)``, scalar first, with ``w >= 0``, of rotation matrices (unchecked
    kernel; :func:`to_quat_wxyz` is the checked conversion of transforms).

    Shepperd's method, vectorised: the largest of ``4 q_k^2`` picks the numerically safe formula.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Rotation matrices; not checked for orthonormality.

    Returns
    -------
    numpy.ndarray, float64, shape (..., 4)
        Normalised ``(q0, qx, qy, qz)`` with ``q0 >= 0``.
    """
    m = np.asarray(R, float)
    # (..., 4 candidates, 4 components) = m.flat @ _SHEPPERD + 1 on the diagonal; candidate k has
    # component k = 4 q_k^2
    cands = (m.reshape(m.shape[:-2] + (9,)) @ _SHEPPERD).reshape(m.shape[:-2] + (4, 4)) + np.eye(4)
    k = np.argmax(cands[..., _DIAG4, _DIAG4], axis=-1)
    q = np.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def R_from_quat(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions ``(w, x, y, z)``, scalar first (unchecked kernel; the
    Hamilton, active convention of :func:`from_quat_wxyz`).

    Parameters
    ----------
    q_wxyz : numpy.ndarray, shape (..., 4)
        Unit quaternions; neither checked nor normalised (a non-unit ``q`` gives a non-rotation).

    Returns
    -------
    numpy.ndarray, float64, shape (..., 3, 3)
    """
    w, x, y, z = np.moveaxis(q_wxyz, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def from_quat_wxyz(q_wxyz: ArrayLike, t_mm: ArrayLike, *, norm_tol: float = 1e-3) -> np.ndarray:
    """Transform(s) from scalar-first quaternions and translations, as NDI trackers report them.

    Parameters
    ----------
    q_wxyz : array_like, shape (4,) or (N, 4)
        ``(q0, qx, qy, qz)``. NDI replies are rounded (TX: 1e-4 per component), so the norm is
        checked to ``norm_tol`` and then normalised.
    t_mm : array_like, shape (3,) or (N, 3)
        Translation in mm.
    norm_tol : float
        Largest accepted ``| |q| - 1 |``.

    Returns
    -------
    numpy.ndarray, shape (4, 4) or (N, 4, 4): ``T_tracker_tool`` for an NDI tool pose.
    """
    q = as_float_array(q_wxyz, "q_wxyz", (4,), batch=True)
    n = np.linalg.norm(q, axis=-1)
    if np.any(np.abs(n - 1.0) > norm_tol):
        worst = float(np.max(np.abs(n - 1.0)))
        raise InputError(
            f"q_wxyz must be unit quaternions (scalar first, q0 qx qy qz); worst | |q| - 1 | = {worst:.3g} "
            f"exceeds norm_tol={norm_tol}; check the component order and units"
        )
    R = R_from_quat(q / n[..., None])
    return from_R_t(R, t_mm)


def to_quat_wxyz(T: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Scalar-first unit quaternion(s) ``(q0, qx, qy, qz)`` with ``q0 >= 0`` and translation(s) in mm."""
    T = check_T(T, "T")
    return quat_from_R(T[..., :3, :3]), T[..., :3, 3].copy()


# --------------------------------------------------------------------------------------------------
# OpenCV rvec / tvec


def from_rvec_tvec(rvec: ArrayLike, tvec: ArrayLike) -> np.ndarray:
    """``T_cam_grid`` from OpenCV's ``rvec, tvec`` (``solvePnP``, ``calibrateCamera``).

    Accepts OpenCV's shapes: (3,), (3, 1), (1, 3), or stacks (N, 3) / (N, 3, 1).
    """
    r = _as_vec3_stack(rvec, "rvec")
    t = _as_vec3_stack(tvec, "tvec")
    if r.shape != t.shape:
        raise InputError(f"rvec and tvec must have the same number of vectors; got {r.shape} and {t.shape}")
    return from_R_t(exp_so3(r), t)


def to_rvec_tvec(T_cam_grid: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV ``rvec, tvec`` (each (3, 1), or (N, 3, 1) for a stack) from ``T_cam_grid``."""
    T = check_T(T_cam_grid, "T_cam_grid")
    return log_so3(T[..., :3, :3])[..., None], T[..., :3, 3][..., None].copy()


def _as_vec3_stack(v: ArrayLike, name: str) -> np.ndarray:
    a = as_float_array(v, name)
    if a.shape in ((3,), (3, 1), (1, 3)):
        return a.reshape(3)
    if a.ndim in (2, 3) and a.shape[1] == 3 and (a.ndim == 2 or a.shape[2] == 1):
        return a.reshape(-1, 3)
    if a.ndim == 3 and a.shape[1:] == (1, 3):
        return a.reshape(-1, 3)
    raise InputError(f"{name} must be a 3-vector ((3,), (3, 1)) or a stack (N, 3); got shape {a.shape}")


# --------------------------------------------------------------------------------------------------
# distances


def rot_err_deg(T_a: ArrayLike, T_b: ArrayLike) -> np.ndarray:
    """Angle (deg) of the relative rotation ``R_a^T R_b``; accepts transforms (4, 4) or rotations (3, 3).

    Broadcasts over stacks. Never a Frobenius norm.
    """
    Ra, Rb = _rot_part(T_a, "T_a"), _rot_part(T_b, "T_b")
    return np.degrees(rotation_angle_rad(np.swapaxes(Ra, -1, -2) @ Rb))


def trans_err_mm(T_a: ArrayLike, T_b: ArrayLike) -> np.ndarray:
    """Euclidean distance (mm) between the translations of two transforms (or stacks)."""
    Ta, Tb = check_T(T_a, "T_a"), check_T(T_b, "T_b")
    return np.linalg.norm(Ta[..., :3, 3] - Tb[..., :3, 3], axis=-1)


def _rot_part(T: ArrayLike, name: str) -> np.ndarray:
    a = np.asarray(T)
    if a.shape[-2:] == (3, 3):
        return check_R(a, name)
    return check_T(a, name)[..., :3, :3]


# --------------------------------------------------------------------------------------------------
# averaging and interpolation


def average_rotations(R: ArrayLike, weights: ArrayLike | None = None) -> np.ndarray:
    """Chordal L2 mean of rotations (Markley et al. 2007: dominant eigenvector of ``sum w q q^T``).

    Parameters
    ----------
    R : array_like, shape (N, 3, 3)
    weights : array_like, shape (N,), optional
        Non-negative weights (default: equal).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
    """
    R = check_R(R, "R")
    if R.ndim != 3 or len(R) == 0:
        raise InputError(f"R must be a non-empty stack (N, 3, 3); got shape {R.shape}")
    w = np.ones(len(R)) if weights is None else as_float_array(weights, "weights", (len(R),))
    if np.any(w < 0) or w.sum() <= 0:
        raise InputError("weights must be non-negative with a positive sum")
    q = quat_from_R(R)
    M = np.einsum("n,ni,nj->ij", w, q, q)
    _, vecs = np.linalg.eigh(M)
    return R_from_quat(vecs[:, -1])


def average_transforms(T: ArrayLike, weights: ArrayLike | None = None) -> np.ndarray:
    """Mean of rigid transforms (N, 4, 4): chordal mean rotation, weighted mean translation (mm)."""
    T = check_T(T, "T")
    if T.ndim != 3:
        raise InputError(f"T must be a stack (N, 4, 4); got shape {T.shape}")
    w = np.ones(len(T)) if weights is None else as_float_array(weights, "weights", (len(T),))
    R = average_rotations(T[:, :3, :3], w)
    return from_R_t(R, (w[:, None] * T[:, :3, 3]).sum(0) / w.sum())


def interpolate_poses(
    t_s: ArrayLike, T: ArrayLike, t_query_s: ArrayLike, *, max_gap_s: float | None = None
) -> np.ndarray:
    """Poses at query times: slerp of rotation, linear translation (aligns tracker samples to frames).

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Strictly increasing sample times (s).
    T : array_like, shape (N, 4, 4)
        Poses at ``t_s``.
    t_query_s : array_like, shape (M,)
        Query times (s), inside ``[t_s[0], t_s[-1]]``.
    max_gap_s : float, optional
        If given, querying between two samples further apart than this raises (a tracking dropout
        must not be bridged silently).

    Returns
    -------
    numpy.ndarray, shape (M, 4, 4)
    """
    t = as_float_array(t_s, "t_s", (None,), min_rows=2)
    T = check_T(T, "T")
    if T.ndim != 3 or len(T) != len(t):
        raise InputError(f"T must be a stack (N, 4, 4) with N = len(t_s) = {len(t)}; got shape {T.shape}")
    if np.any(np.diff(t) <= 0):
        raise InputError("t_s must be strictly increasing; sort the samples and drop duplicates")
    tq = as_float_array(t_query_s, "t_query_s", (None,))
    outside = (tq < t[0]) | (tq > t[-1])
    if outside.any():
        raise InputError(
            f"t_query_s has {int(outside.sum())} time(s) outside the samples' range [{t[0]}, {t[-1]}] s; "
            "extrapolation is not supported: trim the query times"
        )
    i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
    if max_gap_s is not None:
        gap = t[i + 1] - t[i]
        if np.any(gap > check_positive(max_gap_s, "max_gap_s")):
            raise InputError(
                f"t_query_s falls in a gap of {gap.max():.3g} s between samples, over max_gap_s={max_gap_s}; "
                "drop those frames or raise max_gap_s"
            )
    u = ((tq - t[i]) / (t[i + 1] - t[i]))[:, None]
    R0, R1 = T[i, :3, :3], T[i + 1, :3, :3]
    dR = exp_so3(u * log_so3(np.swapaxes(R0, -1, -2) @ R1))
    return from_R_t(R0 @ dR, (1 - u) * T[i, :3, 3] + u * T[i + 1, :3, 3])


# --------------------------------------------------------------------------------------------------
# random transforms


def random_T(
    rng: np.random.Generator,
    n: int | None = None,
    *,
    max_angle_rad: float = np.pi,
    max_trans_mm: float = 100.0,
) -> np.ndarray:
    """Random rigid transforms: uniform axis, angle uniform in ``[0, max_angle_rad]``, translation
    uniform in a ball of radius ``max_trans_mm``.

    With ``max_angle_rad = pi`` the rotation is uniformly distributed (Haar) instead.

    Parameters
    ----------
    rng : numpy.random.Generator
    n : int, optional
        Number of transforms; ``None`` returns a single (4, 4).

    Returns
    -------
    numpy.ndarray, shape (4, 4) or (n, 4, 4)
    """
    rng = check_rng(rng)
    m = 1 if n is None else int(n)
    if m < 1:
        raise InputError(f"n must be a positive integer or None; got {n!r}")
    check_positive(max_angle_rad, "max_angle_rad", allow_zero=True)
    check_positive(max_trans_mm, "max_trans_mm", allow_zero=True)
    if max_angle_rad >= np.pi:
        q = rng.standard_normal((m, 4))
        R = R_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True))
    else:
        axis = rng.standard_normal((m, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        R = exp_so3(axis * rng.uniform(0, max_angle_rad, (m, 1)))
    d = rng.standard_normal((m, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = d * max_trans_mm * rng.uniform(0, 1, (m, 1)) ** (1 / 3)
    T = from_R_t(R, t)
    return T[0] if n is None else T
