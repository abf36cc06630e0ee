"""PLUS toolkit device-set configuration XML: ``<CoordinateDefinitions><Transform From= To= Matrix=/>``.

PLUS names a transform ``FrameAToFrameB``: it maps a point's coordinates in ``From="FrameA"`` to its
coordinates in ``To="FrameB"`` by multiplication from the left, translation in the unit of the To
frame (PLUS documentation, ``docs/CoordinateSystemDefinitions.md`` of PlusToolkit/PlusLib, "Coordinate
systems naming convention" and "Transformation matrix definition"). So::

    <Transform From="A" To="B" Matrix="16 numbers, row by row"/>   is   T_B_A

and that is the one place endolab translates PLUS's names. ``Error`` and ``Date`` attributes are kept in
the record's provenance (``plus``: name -> attributes) and written back. A matrix need not be rigid: a
PLUS image calibration (``Image`` -> ``Probe``) scales px to mm.

The writer makes a minimal ``<PlusConfiguration version="2.1">`` holding only the
``CoordinateDefinitions``; paste its ``Transform`` elements into a device set's configuration. The
reader takes any PLUS configuration file and reads its ``CoordinateDefinitions``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from ...errors import DataError, InputError
from ._common import format_number, parse_matrix
from .record import CalibrationRecord, split_name, transform_name

__all__ = ["ROOT", "dumps", "loads", "is_plus"]

ROOT = "PlusConfiguration"
_KEPT = ("Error", "Date")


def is_plus(text: str) -> bool:
    """True when the XML ``text``'s root element is ``PlusConfiguration`` (a cheap look, no parse)."""
    head = text[:4096]
    return f"<{ROOT}" in head and "<opencv_storage" not in head


def dumps(record: CalibrationRecord) -> str:
    """The XML text of a PLUS configuration holding ``record``'s transforms."""
    if not record.transforms:
        raise InputError(
            "this calibration holds no transform, and a PLUS configuration holds only transforms"
        )
    kept = record.provenance.get("plus", {})
    kept = kept if isinstance(kept, dict) else {}
    root = ET.Element(ROOT, version="2.1")
    root.append(ET.Comment(' written by endolab: T_dst_src is <Transform From="src" To="dst"> '))
    coords = ET.SubElement(root, "CoordinateDefinitions")
    for name, T in sorted(record.transforms.items()):
        dst, src = split_name(name)
        rows = "\n".join("        " + " ".join(format_number(v) for v in row) for row in T)
        attrs = {"From": src, "To": dst, "Matrix": f"\n{rows}"}
        extra = kept.get(name, {}) if isinstance(kept.get(name), dict) else {}
        attrs.update({k: str(extra[k]) for k in _KEPT if k in extra})
        ET.SubElement(coords, "Transform", attrs)
    ET.indent(root, space="  ")
    text = ET.tostring(root, encoding="unicode")
    return text.replace("&#10;", "\n") + "\n"


def loads(text: str, path: Path) -> CalibrationRecord:
    """The ``CoordinateDefinitions`` of the PLUS configuration ``text`` read from ``path``."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise DataError(f"{path} is not well-formed XML ({exc}); is it truncated?") from None
    if root.tag != ROOT:
        raise DataError(
            f"{path}'s root element is <{root.tag}>, not <{ROOT}>: no PLUS configuration; check --from"
        )
    elements = root.findall("CoordinateDefinitions/Transform")
    if not elements:
        raise DataError(
            f"{path} has no <CoordinateDefinitions><Transform .../>; there is no calibration in it"
        )
    transforms, kept = {}, {}
    for el in elements:
        src, dst, matrix = el.get("From"), el.get("To"), el.get("Matrix")
        if not src or not dst or matrix is None:
            raise DataError(
                f"{path}: a <Transform> lacks From, To or Matrix (line {getattr(el, 'sourceline', '?')})"
            )
        try:
            name = transform_name(dst, src)
        except InputError as exc:
            raise DataError(f"{path}: <Transform From={src!r} To={dst!r}>: {exc}") from None
        if name in transforms:
            raise DataError(f"{path} defines {src}To{dst} twice; keep one")
        transforms[name] = parse_matrix(matrix, (4, 4), path, f"the Matrix of {src}To{dst}")
        extra = {k: el.get(k) for k in _KEPT if el.get(k) is not None}
        if extra:
            kept[name] = extra
    try:
        return CalibrationRecord(transforms=transforms, provenance={"plus": kept} if kept else {})
    except InputError as exc:
        raise DataError(f"{path}: {exc}") from None
