"""The format-neutral content of a calibration file: :class:`CalibrationRecord`.

A record holds what the formats of the field hold, in endolab's conventions: an optional camera
(pinhole matrix ``K`` in px, its distortion model ``camera_model`` -- OpenCV's ``radtan`` unless said
otherwise -- and that model's coefficients, image size), for a stereo pair
the right camera's ``K_right`` and ``dist_right`` beside the left camera's (which is the camera, with
``T_right_left`` among the transforms), named transforms
``T_dst_src`` (4x4, mm; each maps points in frame ``src`` to frame ``dst``), named points and vectors
(``points``: e.g. an oblique scope's rotation centre in mm, its axis, the image's rotation centre in px;
the unit is the name's suffix), and a provenance dict (endolab and package versions, the solvers and
their residuals, a bound, the data's checksum). Every format reader returns one and every writer takes
one; endolab's own JSON keeps all of it, the others keep what they can hold (:func:`not_kept` lists
what a format leaves out).
"""

from __future__ import annotations

import datetime as _dt
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ...errors import InputError

__all__ = [
    "CAMERA_MODELS",
    "POINT_UNITS",
    "CalibrationRecord",
    "describe_camera_model",
    "split_name",
    "transform_name",
    "from_results",
]

_NAME = re.compile(r"^T_([A-Za-z0-9]+)_([A-Za-z0-9]+)$")

#: The unit suffixes a point's name ends in, and what each means.
POINT_UNITS = {
    "mm": "millimetres (a position or an offset)",
    "px": "pixels (a position in the image, OpenCV's pixel-centre convention)",
    "rad": "radians",
    "unit": "a dimensionless unit vector (a direction; its norm is 1)",
}
_POINT_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*_(" + "|".join(POINT_UNITS) + r")$")

#: Camera models a record can hold (:data:`endolab.camera.MODELS`) and their coefficient counts; the
#: radtan counts are OpenCV's (12 and 14 are kept in files, though endolab's CameraModel refuses them).
CAMERA_MODELS = {
    "radtan": (0, 4, 5, 8, 12, 14),
    "kannala_brandt": (4,),
    "division1": (1,),
    "division2": (2,),
}
_MODEL_WORDS = {
    "radtan": "radial-tangential (OpenCV)",
    "kannala_brandt": "Kannala-Brandt (fisheye)",
    "division1": "division-model",
    "division2": "division-model",
}


def describe_camera_model(model: str) -> str:
    """``"a division-model camera (division1)"`` and the like, for messages."""
    return f"a {_MODEL_WORDS.get(model, model)} camera ({model})"


def split_name(name: str) -> tuple[str, str]:
    """``"T_dst_src"`` -> ``("dst", "src")``; frame names are letters and digits only.

    Raises
    ------
    InputError
        If ``name`` is not of that form (the message says what to write instead).
    """
    m = _NAME.match(name) if isinstance(name, str) else None
    if m is None:
        raise InputError(
            f"transform name {name!r} is not of the form T_dst_src (two frame names of letters and "
            "digits, e.g. T_scope_cam: camera to scope marker); rename it"
        )
    return m.group(1), m.group(2)


def transform_name(dst: str, src: str) -> str:
    """The name ``T_dst_src`` of the transform that maps frame ``src`` to frame ``dst`` (checked)."""
    name = f"T_{dst}_{src}"
    split_name(name)
    return name


def _check_T(T, name: str) -> np.ndarray:
    """A finite (4, 4) homogeneous matrix with bottom row (0, 0, 0, 1), as a read-only float64 copy.

    Rigidity is not required: PLUS's image calibrations (``Image`` -> ``Probe``) scale px to mm.
    """
    try:
        A = np.array(T, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"transform {name} is not a 4x4 array of numbers ({exc})") from None
    if A.shape != (4, 4) or not np.all(np.isfinite(A)):
        raise InputError(f"transform {name} must be a finite 4x4 matrix; got shape {A.shape}")
    if not np.allclose(A[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise InputError(f"transform {name} must have the bottom row 0 0 0 1; got {A[3].tolist()}")
    if abs(np.linalg.det(A[:3, :3])) < 1e-12:
        raise InputError(f"transform {name} is singular (its 3x3 block has determinant 0)")
    A[3] = (0.0, 0.0, 0.0, 1.0)
    A.setflags(write=False)
    return A


def _check_point(value, name: str) -> np.ndarray:
    """A named point or vector: a finite 1-D float64 array of 1 to 4 values, read-only; a ``_unit``
    vector must have norm 1."""
    if not isinstance(name, str) or _POINT_NAME.match(name) is None:
        raise InputError(
            f"point name {name!r} must be letters, digits and underscores ending in its unit, one of "
            f"{', '.join('_' + u for u in POINT_UNITS)} (e.g. p_ems1_rotcentre_mm); rename it"
        )
    try:
        v = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"point {name} is not an array of numbers ({exc})") from None
    if v.ndim != 1 or not 1 <= v.size <= 4 or not np.all(np.isfinite(v)):
        raise InputError(f"point {name} must hold 1 to 4 finite numbers in one row; got shape {v.shape}")
    if name.endswith("_unit") and abs(float(np.linalg.norm(v)) - 1.0) > 1e-6:
        raise InputError(f"point {name} is a unit vector (_unit) but its norm is {np.linalg.norm(v):.6g}")
    v.setflags(write=False)
    return v


def _check_camera(
    K, dist, k_name: str, d_name: str, model: str = "radtan"
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``K`` (3, 3) and ``dist`` (N,) of ``model`` checked, as read-only float64 copies (or None)."""
    if K is not None:
        K = np.array(K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"{k_name} must be a finite 3x3 camera matrix with fx, fy > 0; got {K.tolist()}")
        K.setflags(write=False)
    if dist is not None:
        if K is None:
            raise InputError(f"{d_name} was given without {k_name}; a distortion needs its camera matrix")
        dist = np.array(dist, dtype=np.float64).ravel()
        sizes = CAMERA_MODELS[model]
        if dist.size not in sizes or not np.all(np.isfinite(dist)):
            allowed = (
                ", ".join(str(n) for n in sizes[:-1]) + (" or " if len(sizes) > 1 else "") + str(sizes[-1])
            )
            raise InputError(
                f"{d_name} of a {model} camera must hold {allowed} finite numbers; got {dist.size}"
            )
        dist.setflags(write=False)
    return K, dist


@dataclass(frozen=True, eq=False)
class CalibrationRecord:
    """What a calibration file holds, in endolab's units and frame names.

    Parameters
    ----------
    K : array_like, shape (3, 3), or None
        Camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` (px), OpenCV's convention.
    dist : array_like, shape (N,), or None
        Distortion coefficients of ``camera_model``: for ``radtan`` OpenCV's order ``(k1, k2, p1,
        p2[, k3[, k4, k5, k6]])``; for the others :mod:`endolab.camera`'s (``kannala_brandt`` ``(k1,
        k2, k3, k4)`` as ``cv2.fisheye``, ``division1`` ``(kappa,)``, ``division2`` ``(k1, k2)``). A
        (1, N) array is flattened. Requires ``K``.
    image_size : tuple of int, or None
        ``(width, height)`` in px.
    transforms : mapping of str to array_like (4, 4)
        ``{"T_dst_src": T}`` in mm; ``T @ [p_src, 1] = [p_dst, 1]``.
    K_right, dist_right : array_like, or None
        A stereo pair's right camera (same conventions and image size as ``K``, ``dist``, which are the
        left camera's); ``K_right`` requires ``K``. The pair's relative pose is the transform
        ``T_right_left`` (left-camera mm to right-camera mm, OpenCV's ``R, T``).
    provenance : mapping
        JSON-safe metadata; :func:`from_results` fills ``endolab``, ``packages``, ``created_utc``,
        ``solvers`` (each with its method and residual RMS), ``bound`` and ``data_sha256``.
    camera_model : str
        The camera's distortion model, one of :data:`CAMERA_MODELS` (:data:`endolab.camera.MODELS`);
        ``"radtan"`` by default. endolab's JSON holds every model, OpenCV FileStorage radtan and
        kannala_brandt (``cv2.fisheye``), a SciKit-Surgery folder radtan only; a stereo pair must be
        radtan.
    points : mapping of str to array_like (1 to 4 values)
        Named points and vectors, ``{"p_ems1_rotcentre_mm": (x, y, z)}``: the name ends in its unit, one
        of :data:`POINT_UNITS` (``_mm``, ``_px``, ``_rad``, ``_unit`` for a unit direction), and by
        endolab's habit starts with its kind and frame (``p_<frame>_...`` a position in ``frame``,
        ``u_<frame>_...`` a direction). Only endolab's JSON holds them; the other formats leave them
        out (:func:`not_kept` says so).
    """

    K: np.ndarray | None = None
    dist: np.ndarray | None = None
    image_size: tuple[int, int] | None = None
    transforms: Mapping[str, np.ndarray] = field(default_factory=dict)
    provenance: Mapping = field(default_factory=dict)
    K_right: np.ndarray | None = None
    dist_right: np.ndarray | None = None
    camera_model: str = "radtan"
    points: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        size = None
        if not isinstance(self.camera_model, str) or self.camera_model not in CAMERA_MODELS:
            raise InputError(
                f"camera_model must be one of {', '.join(CAMERA_MODELS)}; got {self.camera_model!r}"
            )
        if self.camera_model != "radtan" and self.K_right is not None:
            what = describe_camera_model(self.camera_model)
            raise InputError(f"a stereo calibration must be radtan; this one holds {what}")
        K, dist = _check_camera(self.K, self.dist, "K", "dist", self.camera_model)
        K_right, dist_right = _check_camera(self.K_right, self.dist_right, "K_right", "dist_right")
        if K_right is not None and K is None:
            raise InputError("K_right was given without K; a stereo pair's left camera is the record's K")
        if self.image_size is not None:
            size = tuple(int(v) for v in self.image_size)
            if len(size) != 2 or min(size) <= 0 or size != tuple(self.image_size):
                raise InputError(
                    f"image_size must be (width, height) in px, two positive integers; got "
                    f"{self.image_size!r}"
                )
        if not isinstance(self.transforms, Mapping):
            raise InputError(
                f"transforms must be a dict of T_dst_src -> 4x4; got {type(self.transforms).__name__}"
            )
        transforms = {}
        for name, T in self.transforms.items():
            split_name(name)
            transforms[name] = _check_T(T, name)
        if not isinstance(self.points, Mapping):
            raise InputError(f"points must be a dict of name -> values; got {type(self.points).__name__}")
        points = {name: _check_point(v, name) for name, v in self.points.items()}
        if not isinstance(self.provenance, Mapping):
            raise InputError(f"provenance must be a dict; got {type(self.provenance).__name__}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "K_right", K_right)
        object.__setattr__(self, "dist_right", dist_right)
        object.__setattr__(self, "image_size", size)
        object.__setattr__(self, "transforms", MappingProxyType(transforms))
        object.__setattr__(self, "points", MappingProxyType(points))
        object.__setattr__(self, "provenance", MappingProxyType(dict(self.provenance)))

    def camera(self):
        """The camera as an :class:`endolab.camera.CameraModel` of ``camera_model`` (needs K, image size)."""
        from ...camera import CameraModel

        if self.K is None or self.image_size is None:
            raise InputError("this calibration has no camera matrix and image size, so no CameraModel")
        d = np.zeros(0) if self.dist is None else self.dist
        return CameraModel(self.K, d, self.image_size, self.camera_model)

    def camera_right(self):
        """A stereo pair's right camera as a :class:`endolab.camera.CameraModel` (radtan)."""
        from ...camera import CameraModel

        if self.K_right is None or self.image_size is None:
            raise InputError("this calibration holds no right camera (it is not a stereo calibration)")
        d = np.zeros(0) if self.dist_right is None else self.dist_right
        return CameraModel(self.K_right, d, self.image_size)

    def transform(self, name: str | None = None) -> tuple[str, np.ndarray]:
        """The one transform ``name`` (or the only one), as ``(name, T)``, for one-transform formats.

        Raises
        ------
        InputError
            If there is none, or several and ``name`` is None (the message lists them), or ``name``
            is not among them.
        """
        names = sorted(self.transforms)
        if name is None:
            if len(names) == 1:
                return names[0], self.transforms[names[0]]
            what = "no transform" if not names else f"{len(names)} transforms ({', '.join(names)})"
            raise InputError(f"this calibration holds {what}; pick one with --transform NAME")
        if name not in self.transforms:
            have = ", ".join(names) or "none"
            raise InputError(f"no transform {name!r} in this calibration (it has: {have})")
        return name, self.transforms[name]


def _result_parts(result) -> tuple[dict, dict, dict]:
    """``(camera fields, transforms, solver entry)`` of one solver result."""
    from ...se3 import from_R_t
    from ...solvers.axbyc import AXBYCResult
    from ...solvers.camera_calib import CameraCalibration, StereoCalibration
    from ...solvers.handeye import HandEyeResult
    from ...solvers.invariant_point import InvariantPointResult
    from ...solvers.pivot import PivotResult
    from ...solvers.robot_world import RobotWorldResult
    from ...solvers.rotation_centre import CircleFit, ScrewAxis
    from ...solvers.sic import SingleImageCalibration

    kind = type(result).__name__
    if isinstance(result, (CircleFit, ScrewAxis)):  # diagnostics only: a fit knows no frame names
        return {}, {}, _axis_entry(result)
    if isinstance(result, SingleImageCalibration):
        cam = result.camera
        camera = {"K": cam.K, "dist": cam.dist, "image_size": cam.image_size, "camera_model": cam.model}
        entry = {
            "result": kind,
            "model": result.model,
            "rms_px": result.rms_px,
            "n_points": int(result.inliers.size),
            "n_inliers": int(result.inliers.sum()),
            "accepted": bool(result.accepted),
        }
        return camera, {"T_cam_grid": result.T_cam_grid}, entry
    if isinstance(result, CameraCalibration):
        cam = result.camera
        if cam.model != "radtan" or cam.rotation is not None:
            raise InputError(f"only radtan cameras without image rotation can be saved; got {cam.model}")
        camera = {"K": cam.K, "dist": cam.dist, "image_size": cam.image_size, "camera_model": "radtan"}
        return camera, {}, {"result": kind, "rms_px": result.rms_px, "n_points": result.n_points}
    if isinstance(result, StereoCalibration):
        cl, cr = result.camera_left, result.camera_right
        for cam in (cl, cr):
            if cam.model != "radtan" or cam.rotation is not None:
                raise InputError(f"only radtan cameras without image rotation can be saved; got {cam.model}")
        camera = {
            "K": cl.K,
            "dist": cl.dist,
            "image_size": cl.image_size,
            "K_right": cr.K,
            "dist_right": cr.dist,
            "camera_model": "radtan",
        }
        entry = {
            "result": kind,
            "rms_px": result.rms_px,
            "baseline_mm": result.baseline_mm,
            "n_views": int(len(result.per_view_rms_px)),
        }
        return camera, {"T_right_left": result.T_right_left}, entry
    if isinstance(result, (HandEyeResult, RobotWorldResult, AXBYCResult)):
        y_name = "T_gridmarker_grid" if isinstance(result, AXBYCResult) else "T_tracker_grid"
        T = {"T_scope_cam": result.T_scope_cam, y_name: getattr(result, y_name)}
        d = result.diagnostics
        entry = {
            "result": kind,
            "method": result.method,
            "refined": result.refined,
            "rms_rotation_deg": float(np.sqrt(np.mean(np.square(d.rot_residual_deg)))),
            "rms_translation_mm": float(np.sqrt(np.mean(np.square(d.trans_residual_mm)))),
            "sd_rotation_deg": d.rot_std_deg,
            "sd_translation_mm": d.trans_std_mm,
            "n_poses": d.n_poses,
        }
        return {}, T, entry
    if isinstance(result, PivotResult):
        eye = np.eye(3)
        T = {
            "T_tool_tip": from_R_t(eye, result.p_tool_tip),
            "T_tracker_pivot": from_R_t(eye, result.p_tracker_pivot),
        }
        return (
            {},
            T,
            {"result": kind, "method": result.method, "rms_mm": result.rms_mm, "n_poses": result.n_poses},
        )
    if isinstance(result, InvariantPointResult):
        T = {
            "T_scope_cam": result.T_scope_cam,
            "T_tracker_point": from_R_t(np.eye(3), result.p_tracker_point),
        }
        entry = {"result": kind, "loss": result.loss, "rms_mm": result.rms_mm, "n_frames": result.n_frames}
        return {}, T, entry
    raise InputError(
        f"cannot make a calibration record from a {kind}; pass a CameraCalibration, StereoCalibration, "
        "SingleImageCalibration, HandEyeResult, RobotWorldResult, AXBYCResult, PivotResult, "
        "InvariantPointResult, CircleFit or ScrewAxis"
    )


def _axis_entry(result) -> dict:
    """The provenance entry of a rotation-centre circle fit or a screw-axis fit."""
    entry = {"result": type(result).__name__, "rms_mm": result.rms_mm, "arc_deg": result.arc_deg}
    if hasattr(result, "inliers"):  # CircleFit
        entry |= {
            "method": result.method,
            "radius_mm": result.radius_mm,
            "distance_sd_mm": result.distance_sd_mm,
            "n_points": int(result.inliers.size),
            "n_inliers": int(result.inliers.sum()),
        }
    else:
        entry["n_poses"] = int(len(result.angles_rad))
    return entry


def from_results(
    *results,
    data_sha256: str | None = None,
    bound: Mapping | None = None,
    extra: Mapping | None = None,
    transforms: Mapping | None = None,
    points: Mapping | None = None,
) -> CalibrationRecord:
    """One record from one or more solver results, with their provenance.

    Parameters
    ----------
    *results : CameraCalibration, StereoCalibration, SingleImageCalibration, HandEyeResult, ...
        A camera calibration gives ``K``, ``dist``, ``image_size``; a single-image calibration those
        with its ``camera_model`` (division, Kannala-Brandt or radtan) and ``T_cam_grid`` (the
        pattern's pose in the image); a stereo calibration the left
        camera as those, the right as ``K_right``, ``dist_right``, and ``T_right_left``; a hand-eye
        or robot-world (AX = YB) result ``T_scope_cam`` and ``T_tracker_grid``; an AX = BYC result
        ``T_scope_cam`` and ``T_gridmarker_grid``; a pivot ``T_tool_tip`` and ``T_tracker_pivot``
        (translations: the tip in the tool frame and the pivot in the tracker frame, as PLUS stores
        ``StylusTipToStylus``); an invariant point ``T_scope_cam`` and ``T_tracker_point``; a
        rotation-centre ``CircleFit`` or a ``ScrewAxis`` its diagnostics in the provenance only (their
        frames are the caller's to name, with ``transforms`` and ``points``). A later result's camera,
        and transform of the same name, replace an earlier one's.
    data_sha256 : str, optional
        Checksum of the data the results came from (e.g. ``endolab.io.session.session_checksum``).
    bound : mapping, optional
        A precision bound to keep beside the estimate, e.g. ``{"name": "CRB", "sd_mm": 0.4}``.
    extra : mapping, optional
        More JSON-safe provenance keys.
    transforms : mapping, optional
        More ``T_dst_src`` transforms (mm), added after the results' (and replacing theirs of the same
        name).
    points : mapping, optional
        Named points and vectors (:attr:`CalibrationRecord.points`).

    Returns
    -------
    CalibrationRecord
    """
    from ..provenance import jsonable, package_versions

    if not results:
        raise InputError("from_results needs at least one solver result")
    camera: dict = {}
    named: dict = {}
    solvers = []
    for result in results:
        cam, T, entry = _result_parts(result)
        camera.update(cam)
        named.update(T)
        solvers.append(entry)
    named.update(transforms or {})
    packages = package_versions()
    provenance = {
        "endolab": packages["endolab"],
        "packages": packages,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "solvers": solvers,
        "bound": None if bound is None else dict(bound),
        "data_sha256": data_sha256,
        **dict(extra or {}),
    }
    return CalibrationRecord(
        transforms=named, points=dict(points or {}), provenance=jsonable(provenance, "provenance"), **camera
    )
