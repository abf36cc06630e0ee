"""endolab's own calibration JSON: everything a :class:`CalibrationRecord` holds, with its provenance.

Layout (version 1)::

    {"format": "endolab-calibration", "version": 1,
     "camera": {"K": [[...3x3, px]], "dist": [...OpenCV order], "image_size": [w, h]} | null,
     "camera_right": {"K": [[...]], "dist": [...]}   (a stereo pair only: the right camera; "camera"
                                                      is the left, T_right_left among the transforms)
     "transforms": {"T_dst_src": [[...4x4, mm]], ...},
     "provenance": {"endolab": ..., "packages": {...}, "solvers": [...], "bound": ..., "data_sha256": ...}}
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


def is_endolab(data: object) -> bool:
    """True for a parsed JSON object that says it is endolab's calibration format."""
    return isinstance(data, dict) and data.get("format") == FORMAT_TAG


def dumps(record: CalibrationRecord) -> str:
    """The JSON text of ``record`` (indented, ending in a newline)."""
    camera = None
    if record.K is not None:
        camera = {
            "K": record.K,
            "dist": [] if record.dist is None else record.dist,
            "image_size": None if record.image_size is None else list(record.image_size),
        }
    doc = {"format": FORMAT_TAG, "version": VERSION, "camera": camera}
    if record.K_right is not None:
        doc["camera_right"] = {
            "K": record.K_right,
            "dist": [] if record.dist_right is None else record.dist_right,
        }
    doc |= {"transforms": dict(record.transforms), "provenance": dict(record.provenance)}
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
    if doc.get("version") != VERSION:
        raise DataError(
            f"{path} is endolab calibration version {doc.get('version')!r}; this endolab reads version "
            f"{VERSION}: convert it with the endolab that wrote it, or upgrade endolab"
        )
    missing = sorted({"camera", "transforms", "provenance"} - doc.keys())
    if missing:
        raise DataError(f"{path} lacks the key(s) {missing} of an endolab calibration; is it damaged?")
    camera = doc["camera"] or {}
    right = doc.get("camera_right") or {}
    try:
        return CalibrationRecord(
            K=camera.get("K"),
            dist=camera.get("dist"),
            K_right=right.get("K"),
            dist_right=right.get("dist"),
            image_size=None if camera.get("image_size") is None else tuple(camera["image_size"]),
            transforms=doc["transforms"],
            provenance=doc["provenance"],
        )
    except (InputError, AttributeError, TypeError) as exc:
        raise DataError(f"{path}: {exc}") from None
