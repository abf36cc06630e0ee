"""SciKit-Surgery / NifTK calibration text files: a folder of ``<prefix>.<what>.txt``, or one 4x4 ``.txt``.

scikit-surgerycalibration names its files ``<prefix>.intrinsics.txt`` (3x3, px),
``<prefix>.distortion.txt`` (1xN, OpenCV order), ``<prefix>.handeye.txt``,
``<prefix>.pattern2marker.txt`` and ``<prefix>.l2r.txt`` (4x4, mm), with the prefix ``calib`` (or
``calib.left`` / ``calib.right``; ``sksurgerycalibration/video/video_calibration_io.py``); each is a
``numpy.savetxt`` matrix. Their directions, translated to ``T_dst_src`` once here:

==========================  ======================  ===================================================
file                        record name             direction
==========================  ======================  ===================================================
``<p>.handeye.txt``         ``T_scope_cam``         the file holds marker -> camera, ``T_cam_scope``
                                                    (only its inverse closes ``A X = B Y C`` on the
                                                    Viking data; see :mod:`endolab.io.datasets`), so
                                                    the record holds its inverse
``<p>.pattern2marker.txt``  ``T_gridmarker_grid``   pattern -> pattern marker, as stored
``<p>.l2r.txt``             ``T_right_left``        left camera -> right camera (OpenCV's stereo R, T)
``<p>.T_dst_src.txt``       ``T_dst_src``           endolab's other transforms, as stored
==========================  ======================  ===================================================

The files of a folder are all made in memory first and then each is written atomically, so a
failure leaves no half-written file. A single ``.txt`` holding a 4x4 matrix (NifTK's ``.4x4``
and scikit-surgery's tracking files) is one transform: named by the file's stem when that is
``T_dst_src``, otherwise by the caller.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ... import se3
from ...errors import DataError, InputError
from ..provenance import write_text
from ._common import format_number, parse_matrix, read_text
from .record import CalibrationRecord, split_name

__all__ = ["DEFAULT_PREFIX", "folder_prefix", "read_folder", "write_folder", "read_matrix", "matrix_text"]

DEFAULT_PREFIX = "calib"
_FIXED = {"pattern2marker": "T_gridmarker_grid", "l2r": "T_right_left"}


def matrix_text(A: np.ndarray) -> str:
    """Rows of numbers separated by spaces, as ``numpy.savetxt`` writes them (full float64 precision)."""
    return "".join(" ".join(format_number(v) for v in row) + "\n" for row in np.atleast_2d(A))


def folder_prefix(folder: Path) -> str:
    """The prefix of the folder's ``*.intrinsics.txt`` if there is exactly one, else ``calib``."""
    found = sorted(p.name[: -len(".intrinsics.txt")] for p in Path(folder).glob("*.intrinsics.txt"))
    return found[0] if len(found) == 1 else DEFAULT_PREFIX


def read_matrix(path: Path, shape: tuple[int, int], what: str) -> np.ndarray:
    """A ``numpy.savetxt`` matrix file as a ``shape`` array (``#`` comments allowed)."""
    lines = [ln.split("#", 1)[0] for ln in read_text(path, what).splitlines()]
    return parse_matrix(" ".join(lines), shape, path, what)


def read_folder(folder: Path, prefix: str | None = None) -> CalibrationRecord:
    """Read the calibration files of ``folder`` (see the module docstring); it must hold at least one."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; a SciKit-Surgery calibration is a folder of .txt files")
    p = folder_prefix(folder) if prefix is None else prefix
    K = dist = None
    if (folder / f"{p}.intrinsics.txt").exists():
        K = read_matrix(folder / f"{p}.intrinsics.txt", (3, 3), "the intrinsics")
    if (folder / f"{p}.distortion.txt").exists():
        text = read_text(folder / f"{p}.distortion.txt", "the distortion")
        n = len(text.split())
        dist = parse_matrix(text, (1, n), folder / f"{p}.distortion.txt", "the distortion").ravel()
    T = {}
    if (folder / f"{p}.handeye.txt").exists():
        T["T_scope_cam"] = _inverse(read_matrix(folder / f"{p}.handeye.txt", (4, 4), "the hand-eye"))
    for what, name in _FIXED.items():
        if (folder / f"{p}.{what}.txt").exists():
            T[name] = read_matrix(folder / f"{p}.{what}.txt", (4, 4), what)
    for path in sorted(folder.glob(f"{p}.T_*.txt")):
        name = path.name[len(p) + 1 : -len(".txt")]
        split_name(name)
        T[name] = read_matrix(path, (4, 4), name)
    if K is None and not T:
        raise DataError(
            f"{folder} holds no {p}.intrinsics.txt, {p}.handeye.txt or other {p}.*.txt calibration file; "
            "check the folder, or give the files' prefix"
        )
    try:
        return CalibrationRecord(K=K, dist=dist, transforms=T)
    except InputError as exc:
        raise DataError(f"{folder}: {exc}") from None


def _folder_files(record: CalibrationRecord, p: str) -> dict[str, str]:
    files = {}
    if record.K is not None:
        files[f"{p}.intrinsics.txt"] = matrix_text(record.K)
        dist = np.zeros(5) if record.dist is None or record.dist.size == 0 else record.dist
        files[f"{p}.distortion.txt"] = matrix_text(dist.reshape(1, -1))
    rest = dict(record.transforms)
    if "T_scope_cam" in rest:
        files[f"{p}.handeye.txt"] = matrix_text(_inverse(rest.pop("T_scope_cam")))
        rest.pop("T_cam_scope", None)  # the same transform, inverted; the file holds one of them
    elif "T_cam_scope" in rest:
        files[f"{p}.handeye.txt"] = matrix_text(rest.pop("T_cam_scope"))
    for what, name in _FIXED.items():
        if name in rest:
            files[f"{p}.{what}.txt"] = matrix_text(rest.pop(name))
    files.update({f"{p}.{name}.txt": matrix_text(T) for name, T in rest.items()})
    return files


def _inverse(T: np.ndarray) -> np.ndarray:
    R = T[:3, :3]
    rigid = np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0
    return se3.inv(T, check=False) if rigid else np.linalg.inv(T)


def write_folder(record: CalibrationRecord, folder: Path, prefix: str = DEFAULT_PREFIX) -> list[Path]:
    """Write ``record`` into ``folder`` (created if missing) as ``<prefix>.*.txt``; returns the files."""
    files = _folder_files(record, prefix)
    if not files:
        raise InputError("this calibration holds no camera and no transform; there is nothing to write")
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{folder} is a file; a SciKit-Surgery calibration is written into a folder")
    folder.mkdir(parents=True, exist_ok=True)
    return [write_text(folder / name, text) for name, text in files.items()]
