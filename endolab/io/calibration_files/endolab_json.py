"""endolab's own calibration JSON: everything a :class:`CalibrationRecord` holds, with its provenance.

Layout (version 1, or 2 for a camera model other than radtan)::

    {"format": "endolab-calibration", "version": 1,
     "camera": {"model": "radtan", "K": [[...3x3, px]], "dist": [...OpenCV order],
                "image_size": [w, h]} | null,
     "camera_right": {"K": [[...]], "dist": [...]}   (a stereo pair only: the right camera; "camera"
                                                      is the left, T_right_left among the transforms)
     "transforms": {"T_dst_src": [[...4x4, mm]], ...},
     "points": {"p_ems1_rotcentre_mm": [x, y, z], ...}   (only when the record has named points)
     "provenance": {"endolab": ..., "packages": {...}, "solvers": [...], "bound": ..., "data_sha256": ...}}

``camera.model`` is the camera's distortion model (:data:`.record.CAMERA_MODELS`: ``radtan``,
``kannala_brandt``, ``division1``, ``division2``) and ``dist`` that model's coefficients. A camera
without ``model`` is radtan (every file written before the key existed). A radtan camera is written as
version 1 (readable by every endolab); any other model as version 2, so that an endolab that predates
the key refuses the file ("upgrade endolab") instead of reading, say, Kannala-Brandt coefficients as
OpenCV's ``k1, k2, p1, p2``. Both versions are read.

``points`` holds the record's named points and vectors (:attr:`.record.CalibrationRecord.points`;
each name ends in its unit: ``_mm``, ``_px``, ``_rad``, ``_unit``). The key is written only when there
are points, and does not change the version: it adds to a file without changing the meaning of its
other keys (an endolab that predates it reads the camera and transforms and leaves the points out).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from ...errors import DataError, InputError
from ..provenance import jsonable
from .record import CalibrationRecord

__all__ = ["FORMAT_TAG", "VERSION", "dumps", "loads", "is_endolab"]

FORMAT_TAG = "endolab-calibration"
_ROW = re.compile(r"\[\s+([-+0-9.eE,\s]+?)\s+\]")  # a list of numbers: one line, e.g. a matrix row
VERSION = 1
#: The version of a file whose camera is not radtan; readers take :data:`READABLE`.
VERSION_MODELS = 2
READABLE = (VERSION, VERSION_MODELS)


def is_endolab(data: object) -> bool:
    """True for a parsed JSON object that says it is endolab's calibration format."""
    return isinstance(data, dict) and data.get("format") == FORMAT_TAG


def dumps(record: CalibrationRecord) -> str:
    """The JSON text of ``record`` (indented, ending in a newline)."""
    camera = None
    if record.K is not None:
        camera = {
            "model": record.camera_model,
            "K": record.K,
            "dist": [] if record.dist is None else record.dist,
            "image_size": None if record.image_size is None else list(record.image_size),
        }
    version = VERSION if record.camera_model == "radtan" else VERSION_MODELS
    doc = {"format": FORMAT_TAG, "version": version, "camera": camera}
    if record.K_right is not None:
        doc["camera_right"] = {
            "K": record.K_right,
            "dist": [] if record.dist_right is None else record.dist_right,
        }
    doc["transforms"] = dict(record.transforms)
    if record.points:
        doc["points"] = dict(record.points)
    doc["provenance"] = dict(record.provenance)
    text = json.dumps(jsonable(doc, "calibration"), indent=2, allow_nan=False)
    return _ROW.sub(lambda m: "[" + " ".join(m.group(1).split()) + "]", text) + "\n"


def loads(text: str, path: Path) -> CalibrationRecord:
    """Parse endolab calibration JSON read from ``path`` (named in every error)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(
            f"{path} is not valid JSON ({exc.msg} at line {exc.lineno}); is it truncated?"
        ) from None
    if not is_endolab(doc):
        raise DataError(f'{path} is not an endolab calibration (no "format": "{FORMAT_TAG}"); check --from')
    if doc.get("version") not in READABLE:
        raise DataError(
            f"{path} is endolab calibration version {doc.get('version')!r}; this endolab reads versions "
            f"{' and '.join(map(str, READABLE))}: convert it with the endolab that wrote it, or upgrade "
            "endolab"
        )
    missing = sorted({"camera", "transforms", "provenance"} - doc.keys())
    if missing:
        raise DataError(f"{path} lacks the key(s) {missing} of an endolab calibration; is it damaged?")
    camera = doc["camera"] or {}
    right = doc.get("camera_right") or {}
    try:
        return CalibrationRecord(
            camera_model=camera.get("model", "radtan"),
            K=camera.get("K"),
            dist=camera.get("dist"),
            K_right=right.get("K"),
            dist_right=right.get("dist"),
            image_size=None if camera.get("image_size") is None else tuple(camera["image_size"]),
            transforms=doc["transforms"],
            points=doc.get("points") or {},
            provenance=doc["provenance"],
        )
    except (InputError, AttributeError, TypeError) as exc:
        raise DataError(f"{path}: {exc}") from None
