"""Multi-view camera calibration (Zhang), stereo calibration and triangulation.

* :func:`calibrate_camera` runs Zhang's plane-based calibration (Zhang 2000, "A flexible new technique
  for camera calibration", PAMI 22(11)) through OpenCV's ``calibrateCameraExtended``, which also returns
  the parameter standard deviations and the per-view RMS. endolab adds argument checks that say what to
  change, the poses as ``T_cam_grid`` stacks, a degeneracy check (all pattern planes parallel, i.e.
  pure translations of the board, leave the focal length undetermined: Zhang 2000, section 3.3) and a
  robust flag of outlier views.
* :func:`calibrate_stereo` runs ``stereoCalibrateExtended`` and names its result by frames:
  OpenCV's ``R, T`` map first-camera coordinates to second-camera coordinates, i.e. ``T_right_left``.
* :func:`triangulate` works for every endolab camera model: the pixels are undistorted with
  :func:`endolab.camera.undistort_points`, a linear (DLT) triangulation gives the start (Hartley &
  Zisserman 2004, section 12.2), and an optional Gauss-Newton refinement minimises the pixel
  reprojection error in both images (the maximum-likelihood point under isotropic pixel noise).

OpenCV 4.8 and 5.x are both supported (flags are looked up by name where they were renamed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, cast

import cv2
import numpy as np
from numpy.typing import ArrayLike

from .. import se3
from .._validate import as_float_array, check_positive, check_same_length
from ..camera import CameraModel, project_points, undistort_points
from ..errors import ConvergenceError, DegenerateInputError, InputError
from ._common import check_count, check_image_size, check_not_collinear

__all__ = [
    "CameraCalibration",
    "StereoCalibration",
    "calibrate_camera",
    "calibrate_stereo",
    "triangulate",
]

_MIN_VIEWS = 3  # Zhang 2000, section 3.1: 3 views determine all five intrinsics (2 if skew is fixed)
_MIN_POINTS = 6
_MIN_NORMAL_SPREAD_DEG = 5.0  # below this the board planes are (nearly) parallel: f is not observable
_MIN_OUTLIER_RMS_PX = 0.1  # a view reprojecting better than this is never flagged (noise-free data)
_INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
_FIX_TANGENT = getattr(cv2, "CALIB_FIX_TANGENT_DIST", getattr(cv2, "CALIB_ZERO_TANGENT_DIST", 8))


@dataclass(frozen=True)
class CameraCalibration:
    """Result of :func:`calibrate_camera`.

    Attributes
    ----------
    camera : CameraModel
        The calibrated camera (``model="radtan"``, OpenCV's coefficient order).
    rms_px : float
        Overall RMS reprojection error over all points (px), as ``cv2.calibrateCamera`` returns it.
    per_view_rms_px : numpy.ndarray, shape (V,)
        RMS reprojection error of each view (px).
    T_cam_grid : numpy.ndarray, shape (V, 4, 4)
        Pose of the pattern in each view: maps grid coordinates (mm) to camera coordinates (mm).
    std_intrinsics : dict of str to float
        Standard deviations (px for fx, fy, cx, cy; dimensionless for distortion) from OpenCV's
        ``stdDeviationsIntrinsics``, keyed ``fx, fy, cx, cy, k1, k2, p1, p2, k3, ...`` (only the
        coefficients that exist in ``camera.dist``).
    std_extrinsics : numpy.ndarray, shape (V, 6)
        Per-view standard deviations of ``(rvec [rad], tvec [mm])``.
    outlier_views : numpy.ndarray of bool, shape (V,)
        Views whose RMS exceeds ``max(outlier_factor * median, median + 4 * 1.4826 * MAD, 0.1 px)`` of
        the per-view RMS values: a mis-detected pattern, motion blur or a wrong corner ordering.
    normal_spread_deg : float
        Largest angle between the pattern normals of two views (deg); Zhang's method needs it well
        above zero.
    n_points : int
        Total number of points used.
    flags : int
        The OpenCV flags used.
    """

    camera: CameraModel
    rms_px: float
    per_view_rms_px: np.ndarray
    T_cam_grid: np.ndarray
    std_intrinsics: dict
    std_extrinsics: np.ndarray
    outlier_views: np.ndarray
    normal_spread_deg: float
    n_points: int
    flags: int


@dataclass(frozen=True)
class StereoCalibration:
    """Result of :func:`calibrate_stereo`.

    Attributes
    ----------
    camera_left, camera_right : CameraModel
        Intrinsics of the two cameras.
    T_right_left : numpy.ndarray, shape (4, 4)
        Maps left-camera coordinates (mm) to right-camera coordinates (mm): OpenCV's ``R, T``.
    rms_px : float
        Overall RMS reprojection error over both images (px), as ``cv2.stereoCalibrate`` returns it.
    per_view_rms_px : numpy.ndarray, shape (V, 2)
        RMS reprojection error of each view in the left and right image (px).
    T_left_grid : numpy.ndarray, shape (V, 4, 4)
        Pose of the pattern in the left camera for each view.
    essential : numpy.ndarray, shape (3, 3)
    fundamental : numpy.ndarray, shape (3, 3)
        OpenCV's E and F (``x_right^T F x_left = 0`` in pixels).
    baseline_mm : float
        ``|t|`` of ``T_right_left`` (mm).
    """

    camera_left: CameraModel
    camera_right: CameraModel
    T_right_left: np.ndarray
    rms_px: float
    per_view_rms_px: np.ndarray
    T_left_grid: np.ndarray
    essential: np.ndarray
    fundamental: np.ndarray
    baseline_mm: float


# --------------------------------------------------------------------------------------------------
# argument checks


def _check_views(
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
    names: tuple[str, str] = ("object_points", "image_points"),
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Lists of per-view arrays ``(N_i, 3)`` and ``(N_i, 2)``, float64, checked."""
    for value, name in zip((object_points, image_points), names, strict=True):
        if isinstance(value, np.ndarray) and value.ndim == 2:
            raise InputError(
                f"{name} must be a list with one array per view; got a single {value.shape} array: "
                f"pass [{name}] for one view"
            )
    try:
        n_obj, n_img = len(object_points), len(image_points)
    except TypeError:
        raise InputError(f"{names[0]} and {names[1]} must be lists of per-view arrays") from None
    if n_obj != n_img:
        raise InputError(
            f"{names[0]} and {names[1]} must have the same number of views; got {n_obj} and {n_img}"
        )
    obj, img = [], []
    for i, (P, uv) in enumerate(zip(object_points, image_points, strict=True)):
        P = as_float_array(P, f"{names[0]}[{i}]", (None, 3))
        uv = as_float_array(uv, f"{names[1]}[{i}]", (None, 2))
        if len(P) != len(uv):
            raise InputError(
                f"view {i}: {names[0]}[{i}] has {len(P)} points but {names[1]}[{i}] has {len(uv)}; "
                "pass matching corner lists"
            )
        check_not_collinear(
            uv,
            f"view {i}: the points of {names[1]}[{i}] are collinear or coincident (the pattern seen edge-on, "
            "or a detection that returned one point many times); drop the view or check its detection",
        )
        if len(P) < _MIN_POINTS:
            raise InputError(
                f"view {i} has {len(P)} points; each view needs at least {_MIN_POINTS} "
                "(drop views where the pattern was barely detected)"
            )
        obj.append(P)
        img.append(uv)
    return obj, img


def _check_planar_z0(obj: list[np.ndarray], name: str) -> None:
    for i, P in enumerate(obj):
        if np.abs(P[:, 2]).max() > 1e-9 * max(1.0, np.abs(P).max()):
            raise InputError(
                f"{name}[{i}] has non-zero z: Zhang's initialisation needs a planar pattern with "
                "z = 0 in the grid frame; express the pattern points in its own plane"
            )


# OpenCV 5 accepts CV_64F calibration points (float32 would cost ~1e-5 px of accuracy); OpenCV 4's
# collectCalibrationData rejects anything but float32 ("should contain vector of vectors of points of
# type Point3f"), so 4.x gets float32.
_CV_POINT_DTYPE = np.float64 if int(cv2.__version__.split(".")[0]) >= 5 else np.float32


def _as_cv(obj: list[np.ndarray], img: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    return (
        [np.ascontiguousarray(P, _CV_POINT_DTYPE).reshape(-1, 1, 3) for P in obj],
        [np.ascontiguousarray(uv, _CV_POINT_DTYPE).reshape(-1, 1, 2) for uv in img],
    )


# --------------------------------------------------------------------------------------------------
# mono


def calibrate_camera(
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
    image_size: tuple[int, int],
    *,
    n_dist: int = 5,
    fix_aspect_ratio: bool = False,
    fix_tangential: bool = False,
    fix_principal_point: bool = False,
    outlier_factor: float = 2.0,
    max_iter: int = 100,
) -> CameraCalibration:
    """Zhang's multi-view calibration of a pinhole camera with OpenCV's radial-tangential distortion.

    Minimises the pixel reprojection error over intrinsics, distortion and one pose per view
    (Zhang 2000, Eq. 10; OpenCV ``calibrateCameraExtended``), starting from Zhang's closed form.

    Parameters
    ----------
    object_points : list of array_like, each shape (N_i, 3)
        Pattern points of each view in the ``grid`` frame (mm), planar with z = 0.
    image_points : list of array_like, each shape (N_i, 2)
        Their detected pixel positions (px), same order.
    image_size : tuple of int
        ``(width, height)`` px.
    n_dist : {0, 4, 5, 8}
        Number of distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``; 8 is OpenCV's
        rational model.
    fix_aspect_ratio, fix_tangential, fix_principal_point : bool
        OpenCV's ``CALIB_FIX_ASPECT_RATIO`` (fx/fy fixed at 1), ``CALIB_ZERO_TANGENT_DIST`` /
        ``CALIB_FIX_TANGENT_DIST`` (p1 = p2 = 0), ``CALIB_FIX_PRINCIPAL_POINT`` (image centre).
    outlier_factor : float
        A view is flagged when its RMS exceeds ``outlier_factor`` times the median view RMS (and
        the median plus 4 robust standard deviations).
    max_iter : int
        Levenberg-Marquardt iteration limit.

    Returns
    -------
    CameraCalibration

    Raises
    ------
    InputError
        Mismatched or malformed views, fewer than 3 views, fewer than 6 points in a view, a non-planar
        pattern, NaN.
    DegenerateInputError
        All pattern planes parallel (the board only translated, or turned in its own plane).
    """
    obj, img = _check_views(object_points, image_points)
    if len(obj) < _MIN_VIEWS:
        raise InputError(
            f"calibrate_camera needs at least {_MIN_VIEWS} views of the pattern; got {len(obj)}. "
            "Add views with the board tilted in different directions, or use "
            "calibrate_single_image for one view"
        )
    _check_planar_z0(obj, "object_points")
    size = check_image_size(image_size)
    _check_in_image(img, size, "image_points")
    if n_dist not in (0, 4, 5, 8):
        raise InputError(f"n_dist must be 0, 4, 5 or 8 (OpenCV's coefficient counts); got {n_dist!r}")
    check_positive(outlier_factor, "outlier_factor")
    flags = _mono_flags(n_dist, fix_aspect_ratio, fix_tangential, fix_principal_point)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, check_count(max_iter, "max_iter"), 1e-12)
    ocv_obj, ocv_img = _as_cv(obj, img)
    # OpenCV's stubs type the in/out cameraMatrix and distCoeffs as required arrays; None is accepted
    rms, K, dist, rvecs, tvecs, std_in, std_ex, per_view = cv2.calibrateCameraExtended(  # type: ignore[call-overload]
        ocv_obj, ocv_img, size, None, None, flags=flags, criteria=criteria
    )
    n_keep = {0: 0, 4: 4, 5: 5, 8: 8}[n_dist]
    dist = np.asarray(dist, float).ravel()[:n_keep]
    camera = CameraModel(np.asarray(K, float), dist, size, "radtan")
    T = np.stack([se3.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs, strict=True)])
    spread = _normal_spread_deg(T)
    if spread < _MIN_NORMAL_SPREAD_DEG:
        raise DegenerateInputError(
            f"the pattern planes of all {len(T)} views are within {spread:.1f} deg of parallel (the board "
            "only "
            "translated or turned in its own plane), so the focal length is not determined; tilt the board "
            f"towards different sides by 20-50 deg (need > {_MIN_NORMAL_SPREAD_DEG:.0f} deg between normals)"
        )
    per_view = np.asarray(per_view, float).ravel()
    std_in = np.asarray(std_in, float).ravel()
    std = {name: float(std_in[i]) for i, name in enumerate(_INTRINSIC_NAMES[: 4 + n_keep])}
    return CameraCalibration(
        camera=camera,
        rms_px=float(rms),
        per_view_rms_px=per_view,
        T_cam_grid=T,
        std_intrinsics=std,
        std_extrinsics=np.asarray(std_ex, float).reshape(len(T), 6),
        outlier_views=_flag_outliers(per_view, outlier_factor),
        normal_spread_deg=spread,
        n_points=int(sum(len(P) for P in obj)),
        flags=int(flags),
    )


def _check_in_image(img: list[np.ndarray], size: tuple[int, int], name: str, margin_px: float = 1.0) -> None:
    """Refuse image points more than ``margin_px`` outside the ``(width, height)`` image."""
    w, h = size
    for i, uv in enumerate(img):
        out = (uv[:, 0] < -margin_px) | (uv[:, 0] > w + margin_px) | (uv[:, 1] < -margin_px)
        out |= uv[:, 1] > h + margin_px
        if out.any():
            j = int(np.argmax(out))
            raise InputError(
                f"{name}[{i}]: {int(out.sum())} point(s) lie outside the {w} x {h} px image (e.g. point {j} "
                f"at {uv[j].round(1).tolist()} px); check image_size and the points' units (px)"
            )


def _mono_flags(n_dist: int, fix_aspect: bool, fix_tangential: bool, fix_pp: bool) -> int:
    flags = 0
    if n_dist == 8:
        flags |= cv2.CALIB_RATIONAL_MODEL
    if n_dist <= 4:
        flags |= cv2.CALIB_FIX_K3
    if n_dist == 0:
        flags |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | _FIX_TANGENT
    if fix_aspect:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if fix_tangential:
        flags |= _FIX_TANGENT
    if fix_pp:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    return flags


def _normal_spread_deg(T_cam_grid: np.ndarray) -> float:
    n = T_cam_grid[:, :3, 2]  # the grid's z axis (its normal) in camera coordinates
    c = np.clip(np.abs(n @ n.T), 0.0, 1.0)
    return float(np.degrees(np.arccos(c.min())))


def _flag_outliers(per_view: np.ndarray, factor: float) -> np.ndarray:
    med = np.median(per_view)
    mad = 1.4826 * np.median(np.abs(per_view - med))
    return per_view > max(factor * med, med + 4.0 * mad, _MIN_OUTLIER_RMS_PX)


# --------------------------------------------------------------------------------------------------
# stereo


def calibrate_stereo(
    object_points: Sequence[ArrayLike],
    image_points_left: Sequence[ArrayLike],
    image_points_right: Sequence[ArrayLike],
    image_size: tuple[int, int],
    *,
    camera_left: CameraModel | None = None,
    camera_right: CameraModel | None = None,
    fix_intrinsics: bool | None = None,
    n_dist: int = 5,
    max_iter: int = 100,
) -> StereoCalibration:
    """Stereo calibration: both cameras' intrinsics and the left-to-right transform.

    Each camera is first calibrated alone with :func:`calibrate_camera` (unless given), then
    ``cv2.stereoCalibrateExtended`` refines everything jointly (or only the relative pose when
    ``fix_intrinsics``), minimising the reprojection error in both images.

    Parameters
    ----------
    object_points : list of array_like, each shape (N_i, 3)
        Pattern points of each view (mm), z = 0, seen by both cameras.
    image_points_left, image_points_right : list of array_like, each shape (N_i, 2)
        Detected pixels in the left and right image (px), same order as ``object_points``.
    image_size : tuple of int
        ``(width, height)`` px of both cameras.
    camera_left, camera_right : CameraModel, optional
        Known intrinsics (radtan, no image rotation). Both or neither.
    fix_intrinsics : bool, optional
        Keep the intrinsics fixed and estimate only ``T_right_left``; default: True when cameras are
        given, False otherwise.
    n_dist : {0, 4, 5, 8}
        Distortion coefficients per camera when the cameras are calibrated here.
    max_iter : int
        Iteration limit.

    Returns
    -------
    StereoCalibration

    Raises
    ------
    InputError
        Mismatched views, only one camera given, a camera model OpenCV cannot use.
    """
    obj, img_l = _check_views(object_points, image_points_left, ("object_points", "image_points_left"))
    _, img_r = _check_views(object_points, image_points_right, ("object_points", "image_points_right"))
    size = check_image_size(image_size)
    _check_in_image(img_l, size, "image_points_left")
    _check_in_image(img_r, size, "image_points_right")
    if (camera_left is None) != (camera_right is None):
        raise InputError("pass both camera_left and camera_right, or neither (then both are calibrated here)")
    if camera_left is None:
        camera_left = calibrate_camera(obj, img_l, size, n_dist=n_dist).camera
        camera_right = calibrate_camera(obj, img_r, size, n_dist=n_dist).camera
        fix = False if fix_intrinsics is None else bool(fix_intrinsics)
    else:
        camera_right = cast(CameraModel, camera_right)  # given together with camera_left (checked above)
        for name, cam in (("camera_left", camera_left), ("camera_right", camera_right)):
            _check_opencv_camera(cam, name)
        fix = True if fix_intrinsics is None else bool(fix_intrinsics)
    flags = cv2.CALIB_FIX_INTRINSIC if fix else cv2.CALIB_USE_INTRINSIC_GUESS
    if not fix and camera_left.dist.size == 8:
        flags |= cv2.CALIB_RATIONAL_MODEL
    if not fix:  # the joint refinement keeps each camera's model: n_dist <= 4 has no k3, 0 no distortion
        flags |= _mono_flags(min(camera_left.dist.size, camera_right.dist.size), False, False, False)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, check_count(max_iter, "max_iter"), 1e-12)
    ocv_obj, ocv_l = _as_cv(obj, img_l)
    _, ocv_r = _as_cv(obj, img_r)
    # OpenCV's stubs type the in/out R and T as required arrays; None is accepted
    out = cv2.stereoCalibrateExtended(  # type: ignore[call-overload]
        ocv_obj,
        ocv_l,
        ocv_r,
        camera_left.K.copy(),
        _cv_dist(camera_left),
        camera_right.K.copy(),
        _cv_dist(camera_right),
        size,
        None,
        None,
        flags=flags,
        criteria=criteria,
    )
    rms, K1, d1, K2, d2, R, t, E, F, rvecs, tvecs, per_view = out
    cam_l = CameraModel(np.asarray(K1, float), np.asarray(d1, float).ravel()[: camera_left.dist.size], size)
    cam_r = CameraModel(np.asarray(K2, float), np.asarray(d2, float).ravel()[: camera_right.dist.size], size)
    T_right_left = se3.from_R_t(_orthonormalise(np.asarray(R, float)), np.asarray(t, float).ravel())
    return StereoCalibration(
        camera_left=cam_l,
        camera_right=cam_r,
        T_right_left=T_right_left,
        rms_px=float(rms),
        per_view_rms_px=np.asarray(per_view, float).reshape(len(obj), 2),
        T_left_grid=np.stack([se3.from_rvec_tvec(r, tt) for r, tt in zip(rvecs, tvecs, strict=True)]),
        essential=np.asarray(E, float),
        fundamental=np.asarray(F, float),
        baseline_mm=float(np.linalg.norm(T_right_left[:3, 3])),
    )


def _check_opencv_camera(camera: object, name: str) -> None:
    if not isinstance(camera, CameraModel):
        raise InputError(f"{name} must be an endolab.camera.CameraModel; got {type(camera).__name__}")
    if camera.model != "radtan" or camera.rotation is not None or camera.skew != 0.0:
        raise InputError(
            f"{name} must be a radtan camera without skew or image rotation for OpenCV's "
            f"stereoCalibrate; got {camera!r}"
        )


def _cv_dist(camera: CameraModel) -> np.ndarray:
    d = np.zeros(max(5, camera.dist.size))
    d[: camera.dist.size] = camera.dist
    return d


def _orthonormalise(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


# --------------------------------------------------------------------------------------------------
# triangulation


def triangulate(
    uv_left: ArrayLike,
    uv_right: ArrayLike,
    camera_left: CameraModel,
    camera_right: CameraModel,
    T_right_left: ArrayLike,
    *,
    refine: bool = True,
    max_iter: int = 10,
) -> np.ndarray:
    """Triangulate matched pixels of a calibrated stereo pair into the left camera frame.

    1. Undistort both sets of pixels to normalised rays with :func:`endolab.camera.undistort_points`
       (every endolab model, image rotation included).
    2. Linear triangulation (DLT; Hartley & Zisserman 2004, section 12.2) with ``P_left = [I | 0]`` and
       ``P_right = [R | t]`` from ``T_right_left``.
    3. If ``refine``: Gauss-Newton on the 4 pixel residuals per point through
       :func:`endolab.camera.project_points` (the ML point under isotropic pixel noise), vectorised
       over points, at most ``max_iter`` iterations.

    Parameters
    ----------
    uv_left, uv_right : array_like, shape (N, 2)
        Matched pixels (px) in the left and right image.
    camera_left, camera_right : CameraModel
    T_right_left : array_like, shape (4, 4)
        Maps left-camera coordinates to right-camera coordinates (mm).
    refine : bool
        Run the pixel-space refinement.
    max_iter : int
        Gauss-Newton iterations.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        ``p_left``: the points in the left camera frame (mm).

    Raises
    ------
    InputError
        Shapes, NaN, mismatched lengths, a zero baseline.
    DegenerateInputError
        Parallel rays (a point at infinity) or a point behind a camera.
    """
    uvl = as_float_array(uv_left, "uv_left", (None, 2), min_rows=1)
    uvr = as_float_array(uv_right, "uv_right", (None, 2))
    check_same_length(uv_left=uvl, uv_right=uvr)
    for name, cam in (("camera_left", camera_left), ("camera_right", camera_right)):
        if not isinstance(cam, CameraModel):
            raise InputError(f"{name} must be an endolab.camera.CameraModel; got {type(cam).__name__}")
    T = se3.check_T(T_right_left, "T_right_left")
    if T.ndim != 2:
        raise InputError(f"T_right_left must be one (4, 4) transform; got shape {T.shape}")
    if np.linalg.norm(T[:3, 3]) <= 1e-9:
        raise InputError(
            "T_right_left has zero translation (no baseline): triangulation needs two distinct camera centres"
        )
    xl, xr = undistort_points(uvl, camera_left), undistort_points(uvr, camera_right)
    p = _triangulate_dlt(xl, xr, T)
    _check_in_front(p, T)
    if refine:
        p = _refine_points(p, uvl, uvr, camera_left, camera_right, T, max_iter)
    return p


def _triangulate_dlt(xl: np.ndarray, xr: np.ndarray, T: np.ndarray) -> np.ndarray:
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = T[:3, :]
    A = np.stack(
        [
            xl[:, :1] * P1[2] - P1[0],
            xl[:, 1:2] * P1[2] - P1[1],
            xr[:, :1] * P2[2] - P2[0],
            xr[:, 1:2] * P2[2] - P2[1],
        ],
        axis=1,
    )  # (N, 4, 4)
    _, s, vt = np.linalg.svd(A)
    X = vt[:, -1, :]
    if np.any(np.abs(X[:, 3]) <= 1e-12 * np.linalg.norm(X, axis=1)):
        raise DegenerateInputError(
            "some rays are parallel (points at infinity or matching errors); check the "
            "left/right correspondences"
        )
    return X[:, :3] / X[:, 3:4]


def _check_in_front(p_left: np.ndarray, T: np.ndarray) -> None:
    z_r = p_left @ T[2, :3] + T[2, 3]
    bad = (p_left[:, 2] <= 0) | (z_r <= 0)
    if bad.any():
        raise DegenerateInputError(
            f"{int(bad.sum())} triangulated point(s) lie behind a camera: the left/right matches or "
            "T_right_left (it must map left to right coordinates) are wrong"
        )


def _project_pair(p: np.ndarray, cam_l: CameraModel, cam_r: CameraModel, T: np.ndarray) -> np.ndarray:
    pr = p @ T[:3, :3].T + T[:3, 3]
    return np.hstack(
        [
            project_points(p, cam_l, behind="nan", outside="nan"),
            project_points(pr, cam_r, behind="nan", outside="nan"),
        ]
    )


def _refine_points(
    p: np.ndarray,
    uvl: np.ndarray,
    uvr: np.ndarray,
    cam_l: CameraModel,
    cam_r: CameraModel,
    T: np.ndarray,
    max_iter: int,
) -> np.ndarray:
    obs = np.hstack([uvl, uvr])
    for _ in range(int(max_iter)):
        f0 = _project_pair(p, cam_l, cam_r, T)
        r = f0 - obs
        h = 1e-6 * np.maximum(1.0, np.abs(p[:, 2]))[:, None]
        J = np.empty((len(p), 4, 3))
        for k in range(3):
            dp = np.zeros_like(p)
            dp[:, k] = h[:, 0]
            J[:, :, k] = (_project_pair(p + dp, cam_l, cam_r, T) - f0) / h
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(r))):
            raise ConvergenceError(
                "triangulation refinement left a camera's validity region; pass refine=False "
                "or check the correspondences"
            )
        step = np.linalg.solve(np.einsum("nki,nkj->nij", J, J), np.einsum("nki,nk->ni", J, r)[..., None])[
            ..., 0
        ]
        p = p - step
        if np.max(np.abs(step)) < 1e-10 * max(1.0, float(np.abs(p).max())):
            break
    return p
