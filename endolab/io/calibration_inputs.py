"""What ``endolab calibrate`` reads: a folder of images, and a tool's poses from a file or a folder.

Images: every file in the folder (not its sub-folders) whose suffix is in :data:`IMAGE_SUFFIXES`, in
natural name order (``img2`` before ``img10``). Poses of one tool, mm, ``T_tracker_tool``:

* a folder of text files, each a 4x4 matrix (whitespace separated; a NifTK/SciKit-Surgery
  ``*.txt``/``*.4x4`` file, as ``data/mphy0026_pivot`` ships), in natural name order; or those of
  its files a glob pattern names (``folder/calib.tracking.*.4x4``);
* an NDI-style CSV (:func:`endolab.io.seqfile.read_ndi_csv`);
* a PLUS sequence file (``.seq.mha``, ``.igs.mha``, ``.mhd``, ``.seq.nrrd``, ``.nhdr``:
  :func:`endolab.io.seqfile.read_plus_sequence`): any ``<X>To<Y>Transform``, named in full
  (``ProbeToReference``) or by its ``X`` alone where unique (``Probe``, any case); the poses are then
  ``T_<y>_<x>`` (PLUS's ``ProbeToReference`` is ``T_reference_probe``: ``frame`` is ``Reference``),
  NaN where the status is not OK, one per frame that has the transform.

Points (a point per frame, e.g. the invariant dot triangulated in the camera, mm): a ``.csv`` or
``.txt`` of three numbers a row (comma or whitespace separated; a header line of names and empty
cells, read as NaN, are allowed) or a ``.npy`` array of shape (N, 3) (:func:`read_points`,
:func:`write_points`).

Poses that are not valid (a missing tool, an invalid transform) come back as NaN, so a caller can see
how many were dropped; every failure is an :class:`~endolab.errors.InputError` or
:class:`~endolab.errors.DataError` whose message names the file and says what to change.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import se3
from ..errors import DataError, InputError

__all__ = [
    "IMAGE_SUFFIXES",
    "POSE_SUFFIXES",
    "image_files",
    "read_image",
    "files_sha256",
    "ToolPoses",
    "read_tool_poses",
    "POINT_SUFFIXES",
    "read_points",
    "write_points",
]

#: Suffixes (lower case) of the files an image folder is read from.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
#: Suffixes of the files a folder of 4x4 pose matrices is read from.
POSE_SUFFIXES = (".txt", ".4x4")


def _natural_key(path: Path) -> list:
    return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", path.name)]


def image_files(folder) -> list[Path]:
    """The image files of ``folder`` (:data:`IMAGE_SUFFIXES`), in natural name order.

    Raises
    ------
    InputError
        ``folder`` is not a folder, or holds no image file (the message lists the suffixes read).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; pass --images DIR, a folder of calibration images")
    files = sorted(
        (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES), key=_natural_key
    )
    if not files:
        raise InputError(
            f"{folder} holds no images ({', '.join(IMAGE_SUFFIXES)}); pass the folder the calibration "
            "photographs are in"
        )
    return files


def files_sha256(paths) -> str:
    """sha256 over the sorted ``name:sha256`` lines of the files ``paths`` (the data a calibration used)."""
    import hashlib

    h = hashlib.sha256()
    for p in sorted(Path(p) for p in paths):
        h.update(f"{p.name}:{hashlib.sha256(p.read_bytes()).hexdigest()}\n".encode())
    return h.hexdigest()


def read_image(path) -> np.ndarray:
    """The image at ``path`` as stored (grey or BGR uint8); a file OpenCV cannot decode is a DataError."""
    import cv2

    path = Path(path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DataError(
            f"{path} is not a readable image (damaged, or not an image); remove it from the folder"
        )
    if img.dtype != np.uint8:  # 16-bit PNG/TIFF: scale to 8 bits, as the detectors need
        img = (img.astype(np.float64) * (255.0 / max(float(img.max()), 1.0))).round().astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    return img


@dataclass(frozen=True)
class ToolPoses:
    """One tool's poses as read from a file or folder.

    Attributes
    ----------
    T_tracker_tool : numpy.ndarray, shape (N, 4, 4)
        Poses (mm); NaN where the tool was not tracked.
    t_s : numpy.ndarray, shape (N,)
        Sample times (s) where the file has them, else ``0, 1, 2, ...``.
    tool : str
        The tool's name (the file's stem for a folder of matrices).
    tools : tuple of str
        Every tool the file holds.
    source : str
        What was read (``"folder"``, ``"ndi-csv"``, ``"seq-mha"``, ``"seq-nrrd"``).
    frame : str
        The frame the poses are in: ``"tracker"``, or a PLUS file's ``Y`` (``"Reference"``), so
        ``T_tracker_tool`` is then ``T_reference_tool``.
    """

    T_tracker_tool: np.ndarray
    t_s: np.ndarray
    tool: str
    tools: tuple
    source: str
    frame: str = "tracker"


def _pick_tool(tools: list[str], tool: str | None, path: Path, option: str) -> str:
    if not tools:
        raise DataError(f"{path} holds no tracked tool; record the tool's poses first")
    if tool is None:
        if len(tools) == 1:
            return tools[0]
        raise InputError(f"{path} holds {len(tools)} tools ({', '.join(tools)}); pick one with {option} NAME")
    if tool not in tools:
        raise InputError(f"{path} has no tool {tool!r} (it has: {', '.join(tools)}); check {option}")
    return tool


def _read_folder(folder: Path, glob: str | None = None) -> ToolPoses:
    found = folder.glob(glob) if glob else folder.iterdir()
    files = sorted((p for p in found if p.is_file() and p.suffix.lower() in POSE_SUFFIXES), key=_natural_key)
    if not files:
        raise InputError(
            f"{folder} holds no pose files ({', '.join(POSE_SUFFIXES)} files of a 4x4 matrix each); pass a "
            "folder of pose files, an NDI .csv or a .seq.mha"
        )
    T = np.empty((len(files), 4, 4))
    for i, p in enumerate(files):
        try:
            A = np.loadtxt(p, ndmin=2)
        except ValueError as exc:
            raise DataError(f"{p} is not a 4x4 matrix of numbers ({exc}); remove it or fix it") from None
        if A.shape != (4, 4):
            raise DataError(f"{p} holds a {A.shape[0]}x{A.shape[1] if A.ndim == 2 else 0} matrix, not 4x4")
        try:
            T[i] = se3.check_T(A, str(p), tol=1e-4)
        except InputError as exc:
            raise DataError(f"{p}: {exc}") from None
    stems = [p.stem for p in files]
    t = np.array([int(s) for s in stems], float) if all(s.isdigit() for s in stems) else None
    if t is not None and len(set(len(s) for s in stems)) == 1 and len(stems[0]) >= 16:
        t = (t - t[0]) * 1e-9  # nanosecond timestamps as names (NifTK, scikit-surgery)
    else:
        t = np.arange(len(files), dtype=float)
    return ToolPoses(T, t, folder.name, (folder.name,), "folder")


def _read_csv(path: Path, tool: str | None, option: str) -> ToolPoses:
    from .seqfile import read_ndi_csv

    try:
        frames = read_ndi_csv(path)
    except (ValueError, KeyError, IndexError) as exc:
        if isinstance(exc, InputError):
            raise DataError(str(exc)) from None
        raise DataError(f"{path} is not a well-formed NDI-style CSV ({type(exc).__name__}: {exc})") from None
    tools = list(dict.fromkeys(t for f in frames for t in f.tools))
    name = _pick_tool(tools, tool, path, option)
    rows = [f for f in frames if name in f.tools]
    T = np.stack([f.pose(name) for f in rows]) if rows else np.zeros((0, 4, 4))
    t = np.array([f.t_rx_ns for f in rows], float) * 1e-9
    return ToolPoses(T, t - (t[0] if len(t) else 0.0), name, tuple(tools), "ndi-csv")


def _read_plus(path: Path, tool: str | None, option: str) -> ToolPoses:
    from .seqfile import read_plus_sequence, split_transform_name

    seq = read_plus_sequence(path, images=False)
    names = list(seq.transforms)
    if tool is None:
        name = _pick_tool(names, None, path, option)
    else:
        if not names:
            _pick_tool(names, tool, path, option)
        name = seq.resolve(tool)
    x, y = split_transform_name(name)
    rows = seq.status[name] != ""
    return ToolPoses(
        seq.pose(name)[rows],  # PLUS's <X>To<Y>Transform maps X coordinates to Y: T_y_x
        seq.t_s[rows],
        x,
        tuple(names),
        "seq-nrrd" if seq.kind == "nrrd" else "seq-mha",
        y,
    )


def read_tool_poses(path, tool: str | None = None, *, tool_option: str = "--tool") -> ToolPoses:
    """One tool's poses from a folder of 4x4 matrices, an NDI-style ``.csv`` or a PLUS sequence file.

    Parameters
    ----------
    path : str or pathlib.Path
    tool : str, optional
        The tool, where the file holds several; default the only one. In a PLUS file, a transform
        name ``ProbeToReference`` or its unique ``Probe`` part.
    tool_option : str
        The command-line option that names ``tool``, for the messages (``--board-tool`` for a board).

    Raises
    ------
    InputError
        Missing path, unknown suffix, no such tool, or several tools and no ``tool``.
    DataError
        A damaged file or a matrix that is not a rigid 4x4 transform (the message names the file).
    """
    path = Path(path)
    if path.is_dir():
        return _read_folder(path)
    if any(c in path.name for c in "*?[") and path.parent.is_dir():
        return _read_folder(path.parent, path.name)
    if not path.exists():
        raise InputError(
            f"{path} does not exist; pass --poses FILE (.csv, .seq.mha, .seq.nrrd) or a folder of 4x4 files"
        )
    name = path.name.lower()
    if name.endswith(".csv"):
        return _read_csv(path, tool, tool_option)
    if name.endswith((".mha", ".mhd", ".nrrd", ".nhdr")):
        return _read_plus(path, tool, tool_option)
    raise InputError(
        f"{path}: cannot read poses from a {path.suffix or 'suffix-less'} file; use an NDI-style .csv, a "
        "PLUS sequence file (.seq.mha, .seq.nrrd), or a folder of 4x4 matrix files"
    )


#: Suffixes of the files :func:`read_points` reads.
POINT_SUFFIXES = (".csv", ".txt", ".npy")


def _point_rows(path: Path) -> np.ndarray:
    rows = []
    for k, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        cells = [c.strip() for c in re.split(r"[,;\s]+" if "," not in line else r",", line.strip())]
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            rows.append([float(c) if c else np.nan for c in cells])
        except ValueError:
            if rows or k > 1:
                raise DataError(f"{path} line {k} is not three numbers: {line.strip()[:60]!r}") from None
            continue  # a header line of column names
        if len(rows[-1]) != 3:
            raise DataError(
                f"{path} line {k} has {len(rows[-1])} values; a points file has 3 a row (x, y, z mm)"
            )
    return np.array(rows, float).reshape(-1, 3)


def read_points(path) -> np.ndarray:
    """A point per frame (mm), shape (N, 3), from a ``.csv``/``.txt`` or a ``.npy`` file; NaN where missing.

    Raises
    ------
    InputError
        Missing file or unknown suffix.
    DataError
        A row that is not three numbers, an array that is not (N, 3), or a file with no point.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path} does not exist; pass --points FILE (.csv, .txt or .npy of x, y, z mm)")
    suffix = path.suffix.lower()
    if suffix not in POINT_SUFFIXES:
        raise InputError(
            f"{path}: cannot read points from a {suffix or 'suffix-less'} file; use .csv, .txt or .npy"
        )
    if suffix == ".npy":
        try:
            P = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise DataError(f"{path} is not a readable .npy array ({exc})") from None
        if P.ndim != 2 or P.shape[1] != 3 or not np.issubdtype(P.dtype, np.number):
            raise DataError(f"{path} holds an array of shape {P.shape}; points are (N, 3) numbers (mm)")
        P = P.astype(float)
    else:
        P = _point_rows(path)
    if len(P) == 0:
        raise DataError(f"{path} holds no points; write one x, y, z row (mm) per frame")
    return P


def write_points(path, points) -> Path:
    """Write points (N, 3) mm as ``.csv`` (header ``x_mm,y_mm,z_mm``; NaN as an empty cell), ``.txt`` or
    ``.npy``, atomically (a temporary file, then rename); a ``.txt`` writes NaN as ``nan``."""
    import os

    path = Path(path)
    P = np.asarray(points, float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"points must be (N, 3); got shape {P.shape}")
    suffix = path.suffix.lower()
    if suffix not in POINT_SUFFIXES:
        raise InputError(f"{path}: points are written as .csv, .txt or .npy")
    tmp = path.with_name(f".{path.name}.tmp{suffix}")
    if suffix == ".npy":
        np.save(tmp, P)
    else:
        sep = "," if suffix == ".csv" else " "
        nan = "" if suffix == ".csv" else "nan"
        cells = [sep.join(nan if not np.isfinite(v) else repr(float(v)) for v in row) for row in P]
        head = ["x_mm,y_mm,z_mm"] if suffix == ".csv" else []
        tmp.write_text("\n".join(head + cells) + "\n")
    os.replace(tmp, path)
    return path
