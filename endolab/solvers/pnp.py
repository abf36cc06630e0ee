"""Pose of a known pattern from one image (perspective-n-point), for every endolab camera model.

OpenCV's ``solvePnP`` knows only its own distortion models and a pinhole ``K``; endolab cameras may
use the division or Kannala-Brandt models and an image rotation after ``K`` (paper 000, Eq. 3-5).
So the pose is found in two steps:

1. undistort the detected points to normalized coordinates with :func:`endolab.camera.undistort_points`
   and run ``cv2.solvePnP`` on them with ``K = I`` and no distortion (a start valid for any model);
2. refine the six pose parameters by Levenberg-Marquardt on the **pixel** residuals through
   :func:`endolab.camera.project_points`, so the result minimises the reprojection error in the image,
   where the detection noise lives.

Step 1 alone is public as :func:`initial_pose`, the fast path (no SciPy refinement, no diagnostics),
with the OpenCV method as a parameter; it is the one place in endolab that calls ``cv2.solvePnP``
and translates its ``rvec, tvec`` (``T_cam_grid``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from .. import se3
from .._validate import as_float_array, check_same_length
from ..camera import CameraModel, project_points, undistort_points
from ..errors import ConvergenceError, DegenerateInputError, InputError
from ._common import check_choice, check_not_collinear

__all__ = ["PnPResult", "PNP_METHODS", "solve_pnp", "initial_pose"]

PNP_METHODS = ("auto", "ippe", "sqpnp", "iterative")

_MAX_VIEW_ANGLE_DEG = 85.0  # a plane seen more obliquely than this determines its pose poorly
_CV_FLAGS = {"ippe": cv2.SOLVEPNP_IPPE, "sqpnp": cv2.SOLVEPNP_SQPNP, "iterative": cv2.SOLVEPNP_ITERATIVE}


@dataclass(frozen=True)
class PnPResult:
    """Pose of a pattern in the camera, with its fit diagnostics.

    Attributes
    ----------
    T_cam_grid : numpy.ndarray, shape (4, 4)
        Maps pattern coordinates (mm) to camera coordinates (mm).
    residuals_px : numpy.ndarray, shape (N, 2)
        ``projected - observed`` per point (px).
    rms_px : float
        Root-mean-square reprojection error (px).
    view_angle_deg : float
        Angle between a planar pattern's normal and the ray to its centroid (0 = fronto-parallel);
        NaN for non-planar object points.
    n_points : int
    """

    T_cam_grid: np.ndarray
    residuals_px: np.ndarray
    rms_px: float
    view_angle_deg: float
    n_points: int


def solve_pnp(object_points: ArrayLike, image_points: ArrayLike, camera: CameraModel) -> PnPResult:
    """Pose ``T_cam_grid`` of a pattern from matched points in one image.

    Parameters
    ----------
    object_points : array_like, shape (N, 3)
        Pattern points in the ``grid`` frame (mm); N >= 4 (planar) or N >= 6 (non-planar).
    image_points : array_like, shape (N, 2)
        Their detected image positions (px), in the distorted image.
    camera : CameraModel
        Intrinsics, distortion and optional image rotation.

    Returns
    -------
    PnPResult

    Raises
    ------
    InputError
        Shapes, NaN, too few points, mismatched lengths.
    DegenerateInputError
        Collinear points, or the pattern seen nearly edge-on (> 85 deg).
    ConvergenceError
        The refinement did not converge.
    """
    P = as_float_array(object_points, "object_points", (None, 3))
    uv = as_float_array(image_points, "image_points", (None, 2))
    n = check_same_length(object_points=P, image_points=uv)
    if not isinstance(camera, CameraModel):
        raise InputError(f"camera must be an endolab.camera.CameraModel; got {type(camera).__name__}")
    if n < 4:
        raise InputError(f"object_points needs at least 4 points for a pose; got {n}")
    check_not_collinear(P, "object_points are collinear: a pose needs points spanning a plane")
    check_not_collinear(
        uv,
        "image_points are collinear or coincident (the pattern seen edge-on, or one point repeated): no "
        "pose can be found; check the point matching",
    )
    T0 = initial_pose(P, undistort_points(uv, camera))
    T = _refine(P, uv, camera, T0)
    res = project_points(se3.transform_points(T, P), camera) - uv
    angle = _view_angle_deg(P, T)
    if angle > _MAX_VIEW_ANGLE_DEG:
        raise DegenerateInputError(
            f"the pattern is seen {angle:.1f} deg from fronto-parallel (nearly edge-on); "
            f"tilt it towards the camera (below {_MAX_VIEW_ANGLE_DEG:.0f} deg) for a usable pose"
        )
    rms = float(np.sqrt(np.mean(np.sum(res**2, axis=1))))
    return PnPResult(T, res, rms, angle, n)


def initial_pose(
    object_points: ArrayLike,
    image_points: ArrayLike,
    camera: CameraModel | None = None,
    *,
    method: str = "auto",
) -> np.ndarray:
    """Pose ``T_cam_grid`` by ``cv2.solvePnP`` alone: the start of :func:`solve_pnp`, and its fast path.

    No refinement through the camera model and no diagnostics, so it is about 100 times faster than
    :func:`solve_pnp`.

    Parameters
    ----------
    object_points : array_like, shape (N, 3)
        Pattern points in the ``grid`` frame, mm.
    image_points : array_like, shape (N, 2)
        Without ``camera``: undistorted normalised coordinates ``(X/Z, Y/Z)``
        (:func:`endolab.camera.undistort_points`), given to OpenCV with ``K = I`` and no distortion,
        so any camera model works. With ``camera``: detected positions in the distorted image, px.
    camera : CameraModel, optional
        A camera OpenCV can model (``"radtan"``, no image rotation): OpenCV gets its ``K`` and
        distortion coefficients.
    method : {"auto", "ippe", "sqpnp", "iterative"}
        OpenCV's solver: ``"ippe"`` (``SOLVEPNP_IPPE``, planar patterns), ``"sqpnp"``
        (``SOLVEPNP_SQPNP``), ``"iterative"`` (``SOLVEPNP_ITERATIVE``: Levenberg-Marquardt on the
        reprojection error). ``"auto"``: IPPE if the object points are planar (the smallest singular
        value of the centred points below 1e-6 of the largest), else SQPnP.

    Returns
    -------
    numpy.ndarray, shape (4, 4)
        ``T_cam_grid``, mm.

    Raises
    ------
    InputError
        Shapes, NaN, mismatched lengths, fewer than 4 points (3 for ``"sqpnp"``), an unknown
        ``method``, a camera OpenCV cannot model.
    DegenerateInputError
        ``cv2.solvePnP`` found no pose.
    """
    P = as_float_array(object_points, "object_points", (None, 3))
    xy = as_float_array(image_points, "image_points", (None, 2))
    n = check_same_length(object_points=P, image_points=xy)
    check_choice(method, PNP_METHODS, "method")
    n_min = 3 if method == "sqpnp" else 4
    if n < n_min:
        raise InputError(f"object_points needs at least {n_min} points for a pose; got {n}")
    K, dist = _opencv_intrinsics(camera)
    if method == "auto":
        method = "ippe" if _is_planar(P) else "sqpnp"
    ok, rvec, tvec = cv2.solvePnP(P, xy.reshape(-1, 1, 2), K, dist, flags=_CV_FLAGS[method])
    if not ok:
        raise DegenerateInputError("cv2.solvePnP found no pose for these points; check the point matching")
    return se3.from_rvec_tvec(rvec, tvec)


def _opencv_intrinsics(camera: CameraModel | None) -> tuple[np.ndarray, np.ndarray | None]:
    """``K`` and distortion coefficients as ``cv2.solvePnP`` takes them (``I`` and none without a camera)."""
    if camera is None:
        return np.eye(3), None
    if not isinstance(camera, CameraModel):
        raise InputError(f"camera must be an endolab.camera.CameraModel or None; got {type(camera).__name__}")
    if camera.model != "radtan" or camera.rotation is not None:
        raise InputError(
            f"camera: OpenCV's PnP models radtan cameras without image rotation; this one is {camera.model!r}"
            + ("" if camera.rotation is None else " with an image rotation")
            + ": pass undistorted normalised points (undistort_points) and camera=None, or use solve_pnp"
        )
    return camera.K, camera.dist


def _refine(P: np.ndarray, uv: np.ndarray, camera: CameraModel, T0: np.ndarray) -> np.ndarray:
    x0 = np.r_[se3.log_so3(T0[:3, :3]), T0[:3, 3]]

    def residuals(x: np.ndarray) -> np.ndarray:
        T = se3.from_R_t(se3.exp_so3(x[:3]), x[3:])
        return (project_points(se3.transform_points(T, P), camera, behind="nan", outside="nan") - uv).ravel()

    sol = least_squares(residuals, x0, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    if not sol.success or not np.all(np.isfinite(sol.fun)):
        raise ConvergenceError(f"PnP refinement did not converge ({sol.message}); check the point matching")
    return se3.from_R_t(se3.exp_so3(sol.x[:3]), sol.x[3:])


def _is_planar(P: np.ndarray) -> bool:
    s = np.linalg.svd(P - P.mean(0), compute_uv=False)
    return bool(s[2] < 1e-6 * s[0])


def _view_angle_deg(P: np.ndarray, T: np.ndarray) -> float:
    """Obliquity of a planar pattern (deg); NaN for a non-planar one."""
    if not _is_planar(P):
        return float("nan")
    _, _, vt = np.linalg.svd(P - P.mean(0))
    normal_cam = T[:3, :3] @ vt[2]
    ray = se3.transform_points(T, P.mean(0))
    c = abs(normal_cam @ ray) / np.linalg.norm(ray)
    return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))
