"""Paper 002's equations: the forward error (Eq. 2), the residual of the progressive solve (Eq. 3) and
its linear form (endolab's closed-form start), the backward error (Eq. 4 and the projection the paper
leaves implicit).

Frames: ``T_tracker_scope`` the marker pose, ``X = T_scope_left`` the hand-eye transform, ``p_left`` the
triangulated dot in the left camera (mm), ``q = X_tracker_point`` the dot in the tracker (mm).
"""

from __future__ import annotations

import numpy as np

from ... import se3
from ...camera import CameraModel, project_points


def eq2_forward_residuals(
    T_tracker_scope: np.ndarray, T_scope_left: np.ndarray, p_left_mm: np.ndarray, p_tracker_dot_mm: np.ndarray
) -> np.ndarray:
    """Eq. 2: each frame's triangulated dot mapped to the tracker minus the probed point.

    Parameters
    ----------
    T_tracker_scope : numpy.ndarray, shape (N, 4, 4)
        Marker poses (mm).
    T_scope_left : numpy.ndarray, shape (4, 4)
        The hand-eye estimate ``X`` (mm).
    p_left_mm : numpy.ndarray, shape (N, 3)
        The dot in the left camera (mm).
    p_tracker_dot_mm : numpy.ndarray, shape (3,)
        The probed dot ``X_tracker_base`` (mm).

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        ``T_tracker_scope[i] X p_left[i] - X_tracker_base`` (mm).
    """
    T_tc = T_tracker_scope @ T_scope_left  # Eq. 2
    return np.einsum("nij,nj->ni", T_tc[:, :3, :3], p_left_mm) + T_tc[:, :3, 3] - p_tracker_dot_mm


def eq3_residuals(x: np.ndarray, T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Paper 002 Eq. 3 for ``x = (r, t, q)``: ``T_i X p_i - q`` (3N,), mm.

    Parameters
    ----------
    x : numpy.ndarray, shape (9,)
        The rotation vector ``r`` of ``X`` (rad), its translation ``t`` (mm) and ``q`` (mm).
    T : numpy.ndarray, shape (N, 4, 4)
        ``T_tracker_scope`` of the buffer's frames (mm).
    p : numpy.ndarray, shape (N, 3)
        The dot in the left camera (mm).
    """
    R = se3.exp_so3(x[:3])
    pc = p @ R.T + x[3:6]
    return (np.einsum("nij,nj->ni", T[:, :3, :3], pc) + T[:, :3, 3] - x[6:]).ravel()


def closed_form_start(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """endolab's start: Eq. 3 is linear in ``(vec R, t, q)`` (15 unknowns, N >= 5 frames); ``R`` is projected
    onto SO(3) and ``t, q`` re-solved. Returns ``x = (r, t, q)``.

    ``R_i R p_i + R_i t - q = -t_i`` with ``R_i R p_i = (p_i^T kron R_i) vec(R)`` (column-major ``vec``).
    """
    n = len(T)
    R_i, t_i = T[:, :3, :3], T[:, :3, 3]
    A = np.concatenate(
        [np.einsum("nj,nab->najb", p, R_i).reshape(n, 3, 9), R_i, -np.broadcast_to(np.eye(3), (n, 3, 3))],
        axis=2,
    ).reshape(3 * n, 15)
    sol = np.linalg.lstsq(A, -t_i.reshape(-1), rcond=None)[0]
    U, _, Vt = np.linalg.svd(sol[:9].reshape(3, 3, order="F"))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    B = np.concatenate([R_i, -np.broadcast_to(np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    tq = np.linalg.lstsq(B, (-t_i - np.einsum("nab,bc,nc->na", R_i, R, p)).reshape(-1), rcond=None)[0]
    return np.r_[se3.log_so3(R), tq]


def eq4_backward_residual(
    T_tracker_scope_base: np.ndarray,
    T_scope_left: np.ndarray,
    p_tracker_point: np.ndarray,
    camera: CameraModel,
    uv_base_px: np.ndarray,
) -> np.ndarray:
    """Eq. 4: the estimated ``q`` mapped into the base frame's left camera and projected, minus the base
    image's dot.

    Parameters
    ----------
    T_tracker_scope_base : numpy.ndarray, shape (4, 4)
        The base frame's marker pose (mm).
    T_scope_left : numpy.ndarray, shape (4, 4)
        The hand-eye estimate ``X`` (mm).
    p_tracker_point : numpy.ndarray, shape (3,)
        The estimated ``q`` (mm).
    camera : CameraModel
        The left camera.
    uv_base_px : numpy.ndarray, shape (2,)
        The dot detected in the base image (px).

    Returns
    -------
    numpy.ndarray, shape (2,)
        Signed ``(u, v)`` error (px); NaN if ``q`` projects behind or outside the image.
    """
    T_cam_tracker = se3.inv(T_tracker_scope_base @ T_scope_left)  # Eq. 4, base frame
    pc = T_cam_tracker[:3, :3] @ p_tracker_point + T_cam_tracker[:3, 3]
    uv = project_points(pc[None], camera, behind="nan", outside="nan")[0]
    return uv - uv_base_px


def forward_error_mm(
    T_tracker_scope: np.ndarray, T_scope_left: np.ndarray, p_left_mm: np.ndarray, p_tracker_dot_mm: np.ndarray
) -> float:
    """The forward error (paper 3, Eq. 2) of an estimate ``X``: the RMS over the test frames of the
    distance between each triangulated dot mapped to the tracker and the probed point (mm), computed as
    :func:`~.tables.estimate_errors` reports it (the norm of the per-axis RMS).

    Parameters are those of :func:`eq2_forward_residuals`.
    """
    d = eq2_forward_residuals(T_tracker_scope, T_scope_left, p_left_mm, p_tracker_dot_mm)
    return float(np.linalg.norm(np.sqrt(np.mean(d**2, axis=0))))
