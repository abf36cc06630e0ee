"""Loaders for the real public datasets in ``data/``, translated to endolab's ``T_dst_src`` once, here.

The data folder is found by :func:`data_dir` (``$ENDOLAB_DATA``, or the checkout's ``data/``); it is not
part of the installed package. Every loader also takes ``folder=``, the dataset's own folder, so that a
lab can point it at its copy.

Each folder keeps its ``SOURCE.md`` and licence; ``data/README.md`` lists them. The direction of every
transform in the source files, and how it was checked, is written beside its loader:

* ``mphy0026_pivot``: "marker->tracker" 4x4 files, i.e. ``T_tracker_pointer``;
* ``bard_webcam_640x480``: scikit-surgerycalibration's saved points and calibration, extrinsics
  pattern->camera, i.e. ``T_cam_grid``;
* ``mphy0026_niftk_handeye``: NifTK's ``calib.left.camera.N`` (pattern->camera, ``T_cam_grid``),
  ``calib.tracking.N`` (marker->tracker, ``T_tracker_scope``), ``calib.left.eyehand.*`` (camera->marker,
  ``T_scope_cam``) and ``calib.model2world`` (``T_tracker_grid``). Checked: with the Tsai result,
  ``T_tracker_scope[i] @ T_scope_cam @ T_cam_grid[i]``, averaged over the views, equals
  ``calib.model2world``. NifTK's Shahidi result is left out: its rotation block is not orthonormal
  (``|R^T R - I| = 0.049``), so it is no rigid transform;
* ``opencv_right_640x480``, ``opencv_charuco_tutorial``: real photographs of a chessboard and of a
  ChArUco board (OpenCV's samples, Apache-2.0), read as stored by :func:`load_pattern_photos`, which
  also serves the webcam set's images;
* ``sksc_viking_paper_18_36_09``: extrinsics pattern->left camera (``T_cam_grid``), device tracking
  (``T_tracker_scope``), pattern tracking (``T_tracker_gridmarker``), ``pattern2marker``
  (``T_gridmarker_grid``) and ``calib.left.handeye.txt``, which holds **marker->camera**
  (``T_cam_scope``, not camera->marker): only its inverse closes ``A X = B Y C`` (1.3 mm mean
  position residual over the 10 views, against 117 mm for the literal reading).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import se3
from ..errors import InputError

__all__ = [
    "DATA_ENV",
    "data_dir",
    "dataset_folder",
    "load_pivot_mphy0026",
    "BardCalibrationData",
    "load_bard_webcam",
    "PatternPhotos",
    "PATTERN_PHOTO_SETS",
    "load_pattern_photos",
    "TrackedCameraData",
    "load_niftk_handeye",
    "load_viking_handeye",
]


DATA_ENV = "ENDOLAB_DATA"
"""The environment variable that names endolab's data folder (the repository's ``data/``) anywhere."""


def data_dir() -> Path:
    """endolab's data folder: the shipped datasets and recorded sessions (the repository's ``data/``).

    Returns
    -------
    pathlib.Path
        ``$ENDOLAB_DATA`` if that variable is set and non-empty; otherwise the ``data/`` folder of the
        checkout endolab runs from (beside the ``endolab`` package and ``pyproject.toml``).

    Raises
    ------
    InputError
        ``$ENDOLAB_DATA`` names no folder, or endolab is installed (a wheel or ``pip install .``): the
        data is not in the package (about 20 MB of sessions and photographs).
    """
    env = os.environ.get(DATA_ENV, "").strip()
    if env:
        path = Path(env).expanduser()
        if not path.is_dir():
            raise InputError(f"{DATA_ENV}={env} is not a folder: set it to a copy of endolab's data/ folder")
        return path
    root = Path(__file__).resolve().parents[2]
    if (root / "pyproject.toml").is_file() and (root / "data").is_dir():
        return root / "data"
    raise InputError(
        "endolab's data folder was not found: run from a checkout of the repository, set "
        f"{DATA_ENV}=/path/to/endolab/data, or pass folder=... (session=... for a paper's recorded session)"
    )


def dataset_folder(name: str, folder: str | os.PathLike | None = None) -> Path:
    """The folder of dataset or session ``name``: ``folder`` if given, else ``data_dir() / name``.

    Raises
    ------
    InputError
        The folder does not exist (or :func:`data_dir` cannot find the data).
    """
    if folder is not None:
        path = Path(folder).expanduser()
        if not path.is_dir():
            raise InputError(f"folder={str(folder)!r} is not a folder: name the {name} dataset's folder")
        return path
    path = data_dir() / name
    if not path.is_dir():
        raise InputError(
            f"dataset folder {path} is missing: endolab's data folder has no {name}; set {DATA_ENV} to a "
            "complete copy of the repository's data/ or pass folder=..."
        )
    return path


def _load_T(path: Path, name: str, tol: float = 1e-5) -> np.ndarray:
    return se3.check_T(np.loadtxt(path), name, tol=tol)


def load_pivot_mphy0026(folder: str | os.PathLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """1151 poses of a pointer pivoting about a fixed point (NDI Polaris; UCL MPHY0026, CC-BY).

    Parameters
    ----------
    folder : str or Path, optional
        The dataset's folder (default ``data_dir() / "mphy0026_pivot"``): one ``<ns timestamp>.txt`` 4x4
        marker->tracker matrix per sample.

    Returns
    -------
    t_s : numpy.ndarray, shape (N,)
        Sample times (s) from the file names (nanosecond timestamps), starting at 0.
    T_tracker_pointer : numpy.ndarray, shape (N, 4, 4)
        Pointer marker poses (mm).
    """
    files = sorted(dataset_folder("mphy0026_pivot", folder).glob("*.txt"), key=lambda p: int(p.stem))
    t_ns = np.array([int(p.stem) for p in files], dtype=np.int64)
    T = np.stack([_load_T(p, f"T_tracker_pointer ({p.name})") for p in files])
    return (t_ns - t_ns[0]) * 1e-9, T


@dataclass(frozen=True)
class BardCalibrationData:
    """SciKit-Surgery bard-data webcam calibration set (BSD-3): 12 views of a 14x10-corner, 6 mm chessboard.

    Attributes
    ----------
    image_paths : list of Path
        The 12 PNG views (640x480).
    object_points, image_points : list of numpy.ndarray
        Per view, (N_i, 3) mm in the grid frame and (N_i, 2) px, as scikit-surgerycalibration detected them.
    ids : list of numpy.ndarray
        Per view, (N_i,) corner ids.
    K : numpy.ndarray, shape (3, 3)
    dist : numpy.ndarray, shape (5,)
        The saved calibration (OpenCV radtan order).
    T_cam_grid : numpy.ndarray, shape (12, 4, 4)
        The saved extrinsics.
    """

    image_paths: list
    object_points: list
    image_points: list
    ids: list
    K: np.ndarray
    dist: np.ndarray
    T_cam_grid: np.ndarray


def load_bard_webcam(folder: str | os.PathLike | None = None) -> BardCalibrationData:
    """Load ``data/bard_webcam_640x480`` (see its SOURCE.md), or the same files in ``folder``."""
    d = dataset_folder("bard_webcam_640x480", folder)
    views = range(12)
    return BardCalibrationData(
        image_paths=[d / f"calib.images.{i}.png" for i in views],
        object_points=[np.loadtxt(d / f"calib.object_points.{i}.txt").reshape(-1, 3) for i in views],
        image_points=[np.loadtxt(d / f"calib.image_points.{i}.txt").reshape(-1, 2) for i in views],
        ids=[np.loadtxt(d / f"calib.ids.{i}.txt").astype(np.int64).ravel() for i in views],
        K=np.loadtxt(d / "calib.intrinsics.txt"),
        dist=np.loadtxt(d / "calib.distortion.txt").ravel(),
        T_cam_grid=np.stack([_load_T(d / f"calib.extrinsics.{i}.txt", "T_cam_grid") for i in views]),
    )


PATTERN_PHOTO_SETS = ("opencv_right_640x480", "bard_webcam_640x480", "opencv_charuco_tutorial")
"""The folders of ``data/`` that hold real photographs of a calibration pattern."""


@dataclass(frozen=True)
class PatternPhotos:
    """Real photographs of one calibration pattern, as stored (see the folder's SOURCE.md).

    Attributes
    ----------
    name : str
        The ``data/`` folder.
    pattern : Chessboard or CharucoBoard
        The pattern they show.
    names : list of str
        File name of each view.
    images : list of numpy.ndarray
        The views as stored: grey (H, W) or BGR (H, W, 3), uint8.
    no_pattern : dict of str to numpy.ndarray
        Photographs without the pattern, by file name (the refusal cases).
    K : numpy.ndarray, shape (3, 3), or None
        The camera matrix published with the views, if any.
    dist : numpy.ndarray, or None
        Its distortion coefficients (OpenCV order).
    reference : dict of str to (numpy.ndarray, numpy.ndarray)
        By view name, the reference corners of ``reference_corners.json``: ids (M,) in the pattern's
        numbering and positions (M, 2) px, from OpenCV's detectors (how, in the file and in
        ``benchmarks/real_corpus.py``); good to 1-2 px, for ids and recall.
    """

    name: str
    pattern: object
    names: list
    images: list
    no_pattern: dict
    K: np.ndarray | None = None
    dist: np.ndarray | None = None
    reference: dict = field(default_factory=dict)


def load_pattern_photos(name: str, folder: str | os.PathLike | None = None) -> PatternPhotos:
    """The real photographs of ``name`` (one of :data:`PATTERN_PHOTO_SETS`), from ``data_dir() / name`` or
    from ``folder``, a copy of that set's folder.

    * ``"opencv_right_640x480"``: OpenCV's stereo sample, right camera: 13 views ``right01`` ..
      ``right14`` (no ``right10``) of a hand-held printed 9 x 6-corner chessboard whose outermost squares
      the paper's edge cuts narrow, and ``right.jpg`` (no board, 612 x 459 px). The square size is not
      given by the source: the pattern says 25 mm (the value most tutorials quote; scale only).
    * ``"bard_webcam_640x480"``: SciKit-Surgery's 12 webcam views of a 14 x 10-corner, 6 mm chessboard;
      ``K`` and ``dist`` are the calibration scikit-surgerycalibration saved with them.
    * ``"opencv_charuco_tutorial"``: OpenCV's ChArUco tutorial photographs, ``choriginal.jpg`` and
      ``chocclusion_original.jpg`` (partly occluded), of a 5 x 7-square board of 40 mm squares with 20 mm
      ``DICT_6X6_250`` markers; ``K`` and ``dist`` from the tutorial's ``tutorial_camera_charuco.yml``
      (calibrated from other images of the same camera).
    """
    import cv2

    from ..patterns import CharucoBoard, Chessboard

    if name not in PATTERN_PHOTO_SETS:
        raise InputError(f"name must be one of {PATTERN_PHOTO_SETS}; got {name!r}")
    d = dataset_folder(name, folder)
    K = dist = None
    if name == "opencv_right_640x480":
        pattern: object = Chessboard(9, 6, 25.0)
        files = sorted(d.glob("right[0-9]*.jpg"))
        extra = [d / "right.jpg"]
    elif name == "bard_webcam_640x480":
        pattern = Chessboard(14, 10, 6.0)
        files = [d / f"calib.images.{i}.png" for i in range(12)]
        extra = []
        K, dist = np.loadtxt(d / "calib.intrinsics.txt"), np.loadtxt(d / "calib.distortion.txt").ravel()
    else:
        pattern = CharucoBoard(5, 7, 40.0, 20.0, "DICT_6X6_250")
        files = [d / "choriginal.jpg", d / "chocclusion_original.jpg"]
        extra = []
        fs = cv2.FileStorage(str(d / "tutorial_camera_charuco.yml"), cv2.FILE_STORAGE_READ)
        K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat().ravel()
        fs.release()
    ref_path = d / "reference_corners.json"
    views = json.loads(ref_path.read_text())["views"] if ref_path.exists() else {}
    return PatternPhotos(
        name=name,
        pattern=pattern,
        names=[f.name for f in files],
        images=[_read_image(f) for f in files],
        no_pattern={f.name: _read_image(f) for f in extra},
        K=K,
        dist=dist,
        reference={
            v: (np.array(r["ids"], np.int64), np.array(r["uv"], np.float64).reshape(-1, 2))
            for v, r in views.items()
        },
    )


def _read_image(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path} is not a readable image")
    return img


@dataclass(frozen=True)
class TrackedCameraData:
    """A tracked laparoscope's calibration views, every transform named by its frames.

    Attributes
    ----------
    T_cam_grid : numpy.ndarray, shape (V, 4, 4)
        Pattern pose in the (left) camera per view (mm).
    T_tracker_scope : numpy.ndarray, shape (V, 4, 4)
        Laparoscope marker pose per view (mm).
    K : numpy.ndarray, shape (3, 3)
        Left camera intrinsics.
    saved : dict of str to numpy.ndarray
        The results published with the data, by endolab name (e.g. ``"T_scope_cam/tsai"``).
    T_tracker_gridmarker : numpy.ndarray, shape (V, 4, 4), or None
        Pattern marker pose per view, where the pattern was tracked.
    """

    T_cam_grid: np.ndarray
    T_tracker_scope: np.ndarray
    K: np.ndarray
    saved: dict
    T_tracker_gridmarker: np.ndarray | None = None


_NIFTK_SESSIONS = ("2018.03.14_15-04-12-628", "2018.03.14_15-05-00-756")


def load_niftk_handeye(session: int = 0, folder: str | os.PathLike | None = None) -> TrackedCameraData:
    """NifTK SmartLiver laparoscope hand-eye views (UCL MPHY0026, CC-BY); ``session`` is 0 or 1.

    ``folder`` is the dataset's folder, holding both sessions (default
    ``data_dir() / "mphy0026_niftk_handeye"``).
    """
    if session not in (0, 1):
        raise InputError(f"session must be 0 or 1 (two sessions ship); got {session!r}")
    d = dataset_folder("mphy0026_niftk_handeye", folder) / _NIFTK_SESSIONS[session]
    n = len(list(d.glob("calib.left.camera.*.4x4")))
    saved = {
        f"T_scope_cam/{m}": _load_T(d / f"calib.left.eyehand.{m}.txt", f"eyehand.{m}")
        for m in ("tsai", "malti", "allextrinsic", "current")
    }  # shahidi: not rigid, see the docstring
    # model2world is an average of chained transforms, not re-orthonormalised (|R^T R - I| ~ 1e-4)
    saved["T_tracker_grid"] = _load_T(d / "calib.model2world.txt", "model2world", tol=1e-3)
    return TrackedCameraData(
        T_cam_grid=np.stack([_load_T(d / f"calib.left.camera.{i}.4x4", "T_cam_grid") for i in range(n)]),
        T_tracker_scope=np.stack(
            [_load_T(d / f"calib.tracking.{i}.4x4", "T_tracker_scope") for i in range(n)]
        ),
        K=np.loadtxt(d / "calib.left.intrinsic.txt", max_rows=3),  # row 4 holds the distortion
        saved=saved,
    )


def load_viking_handeye(folder: str | os.PathLike | None = None) -> TrackedCameraData:
    """Viking stereo laparoscope (left channel) with a tracked pattern (scikit-surgerycalibration, BSD-3).

    ``folder``: the dataset's folder (default ``data_dir() / "sksc_viking_paper_18_36_09"``).
    """
    d = dataset_folder("sksc_viking_paper_18_36_09", folder)
    views = range(len(list(d.glob("calib.left.extrinsics.*.txt"))))
    T_cam_scope = _load_T(d / "calib.left.handeye.txt", "handeye")  # marker->camera: see module docstring
    return TrackedCameraData(
        T_cam_grid=np.stack([_load_T(d / f"calib.left.extrinsics.{i}.txt", "T_cam_grid") for i in views]),
        T_tracker_scope=np.stack(
            [_load_T(d / f"calib.device_tracking.{i}.txt", "T_tracker_scope") for i in views]
        ),
        K=np.loadtxt(d / "calib.left.intrinsics.txt"),
        saved={
            "T_scope_cam": se3.inv(T_cam_scope),
            "T_gridmarker_grid": _load_T(d / "calib.left.pattern2marker.txt", "pattern2marker"),
        },
        T_tracker_gridmarker=np.stack(
            [_load_T(d / f"calib.calib_obj_tracking.{i}.txt", "T_tracker_gridmarker") for i in views]
        ),
    )
