"""OpenCV FileStorage calibration files (YAML, XML, JSON), as OpenCV's calibration sample writes them.

The keys are those of OpenCV's ``camera_calibration`` sample and its tutorials
(``tutorial_camera_charuco.yml``): ``image_width``, ``image_height`` (px), ``camera_matrix`` (3x3,
px), ``distortion_coefficients`` (1xN, OpenCV order), ``avg_reprojection_error`` (px),
``calibration_time``. endolab adds each transform as a 4x4 ``opencv-matrix`` under its own name
(``T_scope_cam``, mm) and the provenance as one JSON string, ``endolab_provenance``; a reader that
does not know them ignores them. A stereo pair (a record with ``K_right``) is written as well with the
keys of OpenCV's ``stereo_calib`` sample: ``M1``, ``D1`` (left), ``M2``, ``D2`` (right), ``R``, ``T``
(``T_right_left``: left camera to right camera, mm); the reader takes the right camera from ``M2``,
``D2``. The text is made and parsed by ``cv2.FileStorage`` itself (in
memory), so OpenCV reads what endolab writes. OpenCV 5 writes ``%YAML 1.2``; OpenCV 4 writes and reads
``%YAML:1.0``.

Fisheye (Kannala-Brandt) cameras
--------------------------------
A ``kannala_brandt`` camera is ``cv2.fisheye``'s model: ``camera_matrix`` is its ``K`` and
``distortion_coefficients`` its ``D = (k1, k2, k3, k4)``, marked by ``fisheye_model: 1``, the key
OpenCV's own calibration sample writes (``samples/cpp/tutorial_code/calib3d/camera_calibration/
camera_calibration.cpp``, ``saveCameraParams``: ``fs << "fisheye_model" << s.useFisheye``; its copies
are the most common fisheye files of this layout). A skew is kept in ``camera_matrix[0, 1]``, as
``cv2.fisheye.calibrate`` returns it (``alpha fx``); ``cv2.fisheye.projectPoints`` takes it as
``alpha = K[0, 1] / K[0, 0]``. A radtan camera is written without the key (``fisheye_model: 0`` and
no key both read as radtan). The reader also knows the other markings found in the field's
FileStorage files: ``distortion_model`` (ROS's words written into FileStorage: ``fisheye`` or
``equidistant`` for Kannala-Brandt, ``plumb_bob``, ``rational_polynomial`` or ``radtan`` for radtan)
and ``distortion_type`` (OKVIS's ``equidistant``, ``radialtangential``); an unknown model word, or
markings that disagree, are refused rather than read as radtan.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from ...errors import DataError, InputError
from .record import CalibrationRecord

__all__ = ["EXTENSIONS", "MODEL_WORDS", "dumps", "loads", "is_opencv_json"]

EXTENSIONS = (".yml", ".yaml", ".xml", ".json")
_MODEL_KEYS = ("fisheye_model", "distortion_model", "distortion_type")
_KNOWN = {
    "image_width",
    "image_height",
    "camera_matrix",
    "distortion_coefficients",
    "endolab_provenance",
    *_MODEL_KEYS,
}
#: The words of ``distortion_model`` / ``distortion_type`` (lower case) and the model each names.
MODEL_WORDS = {
    "fisheye": "kannala_brandt",
    "equidistant": "kannala_brandt",
    "kannala_brandt": "kannala_brandt",
    "kannala-brandt": "kannala_brandt",
    "plumb_bob": "radtan",
    "rational_polynomial": "radtan",
    "radtan": "radtan",
    "radialtangential": "radtan",
    "radial-tangential": "radtan",
}
_STEREO = {"M1", "D1", "M2", "D2", "R", "T"}


def is_opencv_json(data: object) -> bool:
    """True for a parsed JSON object with at least one ``{"type_id": "opencv-matrix"}`` value."""
    return isinstance(data, dict) and any(
        isinstance(v, dict) and v.get("type_id") == "opencv-matrix" for v in data.values()
    )


def dumps(record: CalibrationRecord, suffix: str) -> str:
    """FileStorage text of ``record``; ``suffix`` (``.yml``, ``.yaml``, ``.xml``, ``.json``) sets syntax."""
    if suffix not in EXTENSIONS:
        raise InputError(f"an OpenCV FileStorage file ends in one of {EXTENSIONS}; got {suffix!r}")
    fs = cv2.FileStorage(
        ".yml" if suffix == ".yaml" else suffix, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
    )
    other = record.provenance.get("opencv")
    other = dict(other) if isinstance(other, dict) else {}
    created = record.provenance.get("created_utc")
    if isinstance(created, str):
        other.setdefault("calibration_time", created)
    if record.image_size is not None:
        fs.write("image_width", int(record.image_size[0]))
        fs.write("image_height", int(record.image_size[1]))
    if record.K is not None:
        fs.write("camera_matrix", np.array(record.K))
        dist = np.zeros(0) if record.dist is None else record.dist
        if dist.size:
            fs.write("distortion_coefficients", np.array(dist).reshape(1, -1))
        if record.camera_model == "kannala_brandt":
            fs.write("fisheye_model", 1)  # OpenCV's calibration sample: cv2.fisheye's K and D
    rms = [s.get("rms_px") for s in record.provenance.get("solvers", []) if isinstance(s, dict)]
    rms = [r for r in rms if isinstance(r, (int, float))]
    if rms:
        other.setdefault("avg_reprojection_error", float(rms[0]))
    for key, value in other.items():
        if isinstance(value, (str, int, float)) and not isinstance(value, bool) and key not in _KNOWN:
            fs.write(key, value)
    for name, T in sorted(record.transforms.items()):
        fs.write(name, np.array(T))
    _write_stereo(fs, record)
    if record.provenance:
        fs.write("endolab_provenance", json.dumps(dict(record.provenance), allow_nan=False))
    return fs.releaseAndGetString()


def _write_stereo(fs, record: CalibrationRecord) -> None:
    """``M1 D1 M2 D2 R T`` of OpenCV's stereo sample, for a record with a right camera."""
    if record.K_right is None or record.K is None:
        return
    T = record.transforms.get("T_right_left")
    for key, value in (
        ("M1", record.K),
        ("D1", np.zeros(0) if record.dist is None else record.dist),
        ("M2", record.K_right),
        ("D2", np.zeros(0) if record.dist_right is None else record.dist_right),
    ):
        fs.write(key, np.array(value).reshape(1, -1) if key[0] == "D" else np.array(value))
    if T is not None:
        fs.write("R", np.array(T[:3, :3]))
        fs.write("T", np.array(T[:3, 3]).reshape(3, 1))


def _open(text: str, path: Path):
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as exc:
        cause = exc.__cause__ if isinstance(exc, SystemError) and exc.__cause__ else exc
        last = (str(cause).strip().splitlines() or ["unreadable"])[-1]
        raise DataError(
            f"{path} is not a readable OpenCV FileStorage file ({last}); is it truncated?"
        ) from None
    if not fs.isOpened():
        raise DataError(f"{path} is not an OpenCV FileStorage file (YAML, XML or JSON); check --from")
    return fs


def _matrix(fs, key: str, path: Path) -> np.ndarray:
    node = fs.getNode(key)
    mat = node.mat() if node.isMap() else None
    if mat is None:
        raise DataError(f"{path}: {key} is not an opencv-matrix (rows, cols, dt, data); is it damaged?")
    return np.asarray(mat, dtype=np.float64)


def _scalar(node):
    """A string or number node's value (``calibration_time``, ``flags``, ``info``), else None."""
    if node.isString():
        return node.string()
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    return None


def _camera_model(fs, keys: list, path: Path) -> str:
    """The camera model the file's markings name (:data:`MODEL_WORDS`, ``fisheye_model``); radtan if none."""
    named = {}
    for key in _MODEL_KEYS:
        if key not in keys:
            continue
        node = fs.getNode(key)
        if key == "fisheye_model":
            if not (node.isInt() or node.isReal()):
                raise DataError(f"{path}: fisheye_model must be 0 or 1 (OpenCV's calibration sample)")
            named[key] = "kannala_brandt" if node.real() != 0 else "radtan"
            continue
        word = node.string().strip().lower() if node.isString() else None
        if word not in MODEL_WORDS:
            raise DataError(
                f"{path}: {key} {word or _scalar(node)!r} is no camera model endolab reads (it reads "
                f"{', '.join(sorted(MODEL_WORDS))}); convert the camera to radtan or Kannala-Brandt first"
            )
        named[key] = MODEL_WORDS[word]
    if len(set(named.values())) > 1:
        said = ", ".join(f"{k} says {v}" for k, v in named.items())
        raise DataError(f"{path}: its camera model markings disagree ({said}); keep the one that is right")
    return next(iter(named.values()), "radtan")


def loads(text: str, path: Path) -> CalibrationRecord:
    """Parse FileStorage text from ``path``; it must hold a ``camera_matrix`` or ``T_dst_src`` matrices."""
    fs = _open(text, path)
    try:
        keys = list(fs.root().keys())
        transforms = {k: _matrix(fs, k, path) for k in keys if k.startswith("T_") and k not in _KNOWN}
        if "camera_matrix" not in keys and not transforms:
            raise DataError(
                f"{path} has no camera_matrix and no T_dst_src transform, so it is no calibration; "
                "check that it is the calibration file"
            )
        K = _matrix(fs, "camera_matrix", path) if "camera_matrix" in keys else None
        dist = _matrix(fs, "distortion_coefficients", path) if "distortion_coefficients" in keys else None
        model = _camera_model(fs, keys, path)
        size = None
        if "image_width" in keys and "image_height" in keys:
            size = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
        provenance = {}
        K_right = _matrix(fs, "M2", path) if "M2" in keys else None
        dist_right = _matrix(fs, "D2", path) if "M2" in keys and "D2" in keys else None
        other = {k: _scalar(fs.getNode(k)) for k in keys if k not in _KNOWN | _STEREO and k not in transforms}
        other = {k: v for k, v in other.items() if v is not None}
        if "endolab_provenance" in keys:
            try:
                provenance = json.loads(fs.getNode("endolab_provenance").string())
            except json.JSONDecodeError:
                raise DataError(f"{path}: endolab_provenance is not valid JSON; is it damaged?") from None
    finally:
        fs.release()
    if other and "opencv" not in provenance:
        provenance["opencv"] = other
    try:
        return CalibrationRecord(
            K=K,
            dist=dist,
            image_size=size,
            transforms=transforms,
            provenance=provenance,
            K_right=K_right,
            dist_right=dist_right,
            camera_model=model,
        )
    except InputError as exc:
        raise DataError(f"{path}: {exc}") from None
