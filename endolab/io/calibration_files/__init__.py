"""Calibration files in the formats the field uses, read and written through one record.

Every reader returns a :class:`CalibrationRecord` and every writer takes one; endolab's own JSON keeps
all of it (camera, transforms, provenance) and the other formats are exported from it. Units are mm
and px; transforms are named ``T_dst_src`` (maps points in ``src`` to ``dst``). The conventions of each
format, and which matrix each file holds, are in its module and in ``docs/calibration_files.md``.

==============  ======================================  ================================================
format          files                                   module
==============  ======================================  ================================================
``endolab``     ``.json`` with ``"format":              :mod:`.endolab_json`
                "endolab-calibration"``
``opencv``      FileStorage ``.yml``/``.yaml``/         :mod:`.opencv_fs`
                ``.xml``/``.json`` (``camera_matrix``)
``sksurgery``   a folder of ``calib.*.txt``, or one     :mod:`.sksurgery`
                4x4 ``.txt``
``itk``         ``.tfm``, ``.txt``, ``.h5`` (Slicer)    :mod:`.itk`
``plus``        PLUS configuration ``.xml``             :mod:`.plus`
==============  ======================================  ================================================

Every file is written atomically (a temporary file in the same folder, then ``os.replace``) and its
contents are made in memory first, so a failed write leaves no empty or half-written file.

Public API
----------
CalibrationRecord, from_results(*results, data_sha256=None, bound=None, extra=None)
read_calibration(path, fmt=None, *, transform=None) -> CalibrationRecord
write_calibration(record, path, fmt=None, *, transform=None) -> list[Path]
not_kept(record, path, fmt=None) -> list[str]   (what a format leaves out of the record, in words)
detect_format(path, *, writing=False) -> str;  FORMATS
"""

from __future__ import annotations

import json
from pathlib import Path

from ...errors import DataError, InputError
from ..provenance import write_text
from . import endolab_json, itk, opencv_fs, plus, sksurgery
from ._common import read_text
from .record import CalibrationRecord, describe_camera_model, from_results, split_name

__all__ = [
    "CalibrationRecord",
    "from_results",
    "FORMATS",
    "FORMAT_MODELS",
    "detect_format",
    "read_calibration",
    "write_calibration",
    "not_kept",
]

#: The formats, by the name ``--from`` / ``--to`` take.
FORMATS = ("endolab", "opencv", "sksurgery", "itk", "plus")
_SUFFIXES = {
    "endolab": (".json",),
    "opencv": opencv_fs.EXTENSIONS,
    "sksurgery": ("", ".txt"),
    "itk": itk.EXTENSIONS,
    "plus": (".xml",),
}


def _sniff(path: Path, suffix: str) -> str:
    """The format of an existing file whose suffix is shared by several formats, from its contents."""
    text = read_text(path, "a calibration file")
    if suffix == ".txt":
        return "itk" if itk.is_itk_text(text) else "sksurgery"
    if suffix == ".xml":
        if plus.is_plus(text):
            return "plus"
        if "<opencv_storage" in text[:4096]:
            return "opencv"
        raise DataError(
            f"{path} is neither a PLUS configuration nor an OpenCV FileStorage XML file; check --from"
        )
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(
            f"{path} is not valid JSON ({exc.msg} at line {exc.lineno}); is it truncated?"
        ) from None
    if endolab_json.is_endolab(doc):
        return "endolab"
    if opencv_fs.is_opencv_json(doc):
        return "opencv"
    raise DataError(
        f'{path} is JSON but neither an endolab calibration ("format": "endolab-calibration") nor an '
        "OpenCV FileStorage file (a camera_matrix with type_id opencv-matrix); check the file"
    )


def detect_format(path, *, writing: bool = False) -> str:
    """The format of ``path``, from its suffix and, where the suffix is shared, its contents.

    A folder (or, when writing, a path without a suffix) is ``sksurgery``; ``.tfm``/``.h5`` ``itk``;
    ``.yml``/``.yaml`` ``opencv``. Read: ``.txt`` is ``itk`` when it starts ``#Insight Transform
    File``, else ``sksurgery``; ``.xml`` ``plus`` or ``opencv`` by its root element; ``.json``
    ``endolab`` or ``opencv`` by its keys. Written: ``.json`` is ``endolab``; ``.txt`` and ``.xml``
    need the format named.

    Raises
    ------
    InputError
        For an unknown suffix, or a shared one when writing (the message says to pass ``--to``).
    DataError
        When the contents of an existing file fit no format.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if path.is_dir() or (writing and not suffix and not path.exists()):
        return "sksurgery"
    if suffix in (".tfm", ".h5", ".hdf5"):
        return "itk"
    if suffix in (".yml", ".yaml"):
        return "opencv"
    if suffix in (".txt", ".xml", ".json"):
        if writing:
            if suffix == ".json":
                return "endolab"
            options = "itk or sksurgery" if suffix == ".txt" else "opencv or plus"
            raise InputError(f"{path}: a {suffix} file can be {options}; say which with --to")
        if not path.exists():
            raise InputError(f"{path} does not exist")
        return _sniff(path, suffix)
    raise InputError(
        f"{path}: cannot tell the calibration format from {suffix or 'no suffix'!r}; use .json, .yml, .xml, "
        f".tfm, .h5, .txt or a folder, or name the format with --from/--to ({', '.join(FORMATS)})"
    )


def _check_format(fmt: str, path: Path, writing: bool) -> str:
    if fmt not in FORMATS:
        raise InputError(f"unknown calibration format {fmt!r}; use one of {', '.join(FORMATS)}")
    suffix = path.suffix.lower()
    if fmt == "sksurgery" and (path.is_dir() or suffix in ("", ".txt")):
        return fmt
    if suffix not in _SUFFIXES[fmt]:
        raise InputError(
            f"{path}: a {fmt} file ends in {' or '.join(s for s in _SUFFIXES[fmt] if s) or 'a folder'}, "
            f"not {suffix or 'no suffix'!r}; rename it or pick another format"
        )
    if not writing and not path.exists():
        raise InputError(f"{path} does not exist")
    return fmt


def _single_name(path: Path, transform: str | None, fmt: str) -> str:
    """The name of the one transform a file holds: ``transform``, or the file's stem when it is T_dst_src."""
    if transform is not None:
        split_name(transform)
        return transform
    try:
        split_name(path.stem)
    except InputError:
        raise InputError(
            f"{path} ({fmt}) holds one transform without frame names; name it with --transform T_dst_src "
            "(or name the file T_dst_src" + path.suffix + ")"
        ) from None
    return path.stem


def read_calibration(path, fmt: str | None = None, *, transform: str | None = None) -> CalibrationRecord:
    """Read the calibration at ``path``.

    Parameters
    ----------
    path : str or pathlib.Path
        A file, or a SciKit-Surgery folder.
    fmt : str, optional
        One of :data:`FORMATS`; default: :func:`detect_format`.
    transform : str, optional
        For files that hold one transform and no frame names (ITK, a single 4x4 ``.txt``): its
        ``T_dst_src`` name. Default: the file's stem, if that is such a name.

    Returns
    -------
    CalibrationRecord

    Raises
    ------
    InputError
        Unknown format, wrong suffix, missing file, or an unnamed single transform.
    DataError
        The file is damaged, truncated, of another format or version (the message names the file).
    """
    path = Path(path)
    fmt = detect_format(path) if fmt is None else _check_format(fmt, path, writing=False)
    if fmt == "endolab":
        return endolab_json.loads(read_text(path, "an endolab calibration"), path)
    if fmt == "opencv":
        return opencv_fs.loads(read_text(path, "an OpenCV FileStorage file"), path)
    if fmt == "plus":
        return plus.loads(read_text(path, "a PLUS configuration"), path)
    if fmt == "sksurgery" and path.is_dir():
        return sksurgery.read_folder(path)
    name = _single_name(path, transform, fmt)
    if fmt == "sksurgery":
        T = sksurgery.read_matrix(path, (4, 4), "a 4x4 transform")
    elif path.suffix.lower() in (".h5", ".hdf5"):
        T = itk.read_h5(path)
    else:
        T = itk.read_text_file(path)
    try:
        return CalibrationRecord(transforms={name: T})
    except InputError as exc:
        raise DataError(f"{path}: {exc}") from None


_FORMAT_NAMES = {
    "opencv": "OpenCV FileStorage",
    "sksurgery": "a SciKit-Surgery folder",
    "itk": "an ITK transform file",
    "plus": "a PLUS configuration",
}


#: The camera models each format holds when it holds a camera (endolab's JSON: every one of
#: ``CAMERA_MODELS``); ITK files, PLUS configurations and a single 4x4 ``.txt`` hold no camera.
FORMAT_MODELS = {
    "opencv": ("radtan", "kannala_brandt"),
    "sksurgery": ("radtan",),
}


def _holds_camera(path: Path, fmt: str) -> bool:
    """Whether ``fmt`` at ``path`` stores a camera (ITK files, PLUS configurations and a single 4x4
    ``.txt`` hold transforms only)."""
    return fmt in ("endolab", "opencv") or (fmt == "sksurgery" and path.suffix.lower() != ".txt")


def _check_camera_model(record: CalibrationRecord, path: Path, fmt: str) -> None:
    """Refuse a camera model a format would store as another model's."""
    if fmt == "endolab" or not _holds_camera(path, fmt) or record.K is None:
        return
    if record.camera_model in FORMAT_MODELS[fmt]:
        return
    kb = record.camera_model == "kannala_brandt"
    fisheye = " or .yml (OpenCV FileStorage as cv2.fisheye's K, D)" if kb else ""
    raise InputError(
        f"{path}: this calibration holds {describe_camera_model(record.camera_model)}, which "
        f"{_FORMAT_NAMES[fmt]} cannot store; write .json (endolab's format keeps every camera model)"
        f"{fisheye}, or calibrate with --model poly2 for OpenCV's radtan"
    )


def not_kept(record: CalibrationRecord, path, fmt: str | None = None) -> list[str]:
    """What writing ``record`` to ``path`` in ``fmt`` leaves out, as sentences for the user (empty when
    the format keeps it all); the writer itself leaves it out without a word (library code never prints).

    Only endolab's JSON holds named points (:attr:`CalibrationRecord.points`); the others hold no
    place for them.

    Raises
    ------
    InputError
        An unknown or ambiguous format (as :func:`write_calibration`).
    """
    path = Path(path)
    fmt = detect_format(path, writing=True) if fmt is None else _check_format(fmt, path, writing=True)
    if fmt == "endolab":
        return []
    out = []
    if record.K is not None and not _holds_camera(path, fmt):
        out.append(f"{path} ({fmt}) holds transforms only: the camera is left out (keep the .json beside it)")
    if record.points:
        names = ", ".join(sorted(record.points))
        out.append(
            f"{path} ({fmt}) leaves out the named points {names}: only endolab's .json holds them (keep "
            "the .json beside it)"
        )
    return out


def write_calibration(
    record: CalibrationRecord, path, fmt: str | None = None, *, transform: str | None = None
) -> list[Path]:
    """Write ``record`` to ``path`` in ``fmt`` (default: from the suffix); returns the files written.

    Formats that hold one transform (ITK, a single 4x4 ``.txt``) write ``record.transform(transform)``:
    the only one, or the one named. What a format cannot hold is left out (OpenCV, SciKit-Surgery and
    PLUS files keep no solver residuals except OpenCV's ``avg_reprojection_error`` and endolab's
    ``endolab_provenance`` string); endolab's JSON keeps everything.

    Only endolab's JSON holds every camera model (``record.camera_model``); OpenCV FileStorage holds
    radtan and Kannala-Brandt (``fisheye_model: 1``, :mod:`.opencv_fs`), a SciKit-Surgery folder radtan
    only (:data:`FORMAT_MODELS`). These refuse a model they cannot hold (before anything is written)
    rather than store its coefficients as another model's. ITK files, PLUS configurations and a single
    4x4 ``.txt`` hold transforms only and leave any camera out (:func:`not_kept` says so).

    Raises
    ------
    InputError
        Unknown or ambiguous format, wrong suffix, nothing the format can hold, several transforms
        for a one-transform format without ``transform``, or a camera model the format does not
        hold.
    """
    if not isinstance(record, CalibrationRecord):
        raise InputError(f"record must be a CalibrationRecord; got {type(record).__name__}")
    path = Path(path)
    fmt = detect_format(path, writing=True) if fmt is None else _check_format(fmt, path, writing=True)
    _check_camera_model(record, path, fmt)
    if fmt == "endolab":
        return [write_text(path, endolab_json.dumps(record))]
    if fmt == "opencv":
        return [write_text(path, opencv_fs.dumps(record, path.suffix.lower()))]
    if fmt == "plus":
        return [write_text(path, plus.dumps(record))]
    if fmt == "sksurgery" and path.suffix.lower() != ".txt":
        return sksurgery.write_folder(record, path)
    _, T = record.transform(transform)
    if fmt == "sksurgery":
        return [write_text(path, sksurgery.matrix_text(T))]
    if path.suffix.lower() in (".h5", ".hdf5"):
        return [itk.write_h5(path, T)]
    return [itk.write_text_file(path, T)]
