"""PLUS sequence files (``.seq.mha``, ``.igs.mha``, ``.mhd``, ``.seq.nrrd``, ``.nhdr`` ...): reading.

A PLUS sequence file [PLUS ``FileSequenceFile`` page; IGSIO ``vtkIGSIOMetaImageSequenceIO``,
``vtkIGSIONrrdSequenceIO``] is a MetaIO or NRRD image whose last axis lists frames, plus per-frame
fields ``Seq_Frame<index>_<Field>`` in its header (:mod:`.header`; pixels: :mod:`.pixels`). The
fields read here:

* ``<From>To<To>Transform`` (any name ending in ``Transform`` whose stem has exactly one ``To``
  followed by a capital, PLUS's ``igsioTransformName`` rule): the 16 numbers of a 4x4 matrix, row
  major, mapping *From* coordinates to *To* coordinates -- so PLUS's ``ProbeToReferenceTransform``
  is endolab's ``T_reference_probe`` (translated here, and only here). Names that do not parse
  (IGSIO's test file has a ``CustomTransform``) are kept as plain fields.
* ``<From>To<To>TransformStatus``: ``OK``, ``MISSING``, ``OUT_OF_VIEW``, ``OUT_OF_VOLUME``,
  ``SWITCH1_IS_ON`` .. ``SWITCH3_IS_ON``, ``REQ_TIMEOUT``, ``INVALID``, ``PATH_NOT_FOUND``,
  ``UNKNOWN`` (:data:`PLUS_STATUSES`, case-insensitive, as ``igsioCommon::ConvertStringToToolStatus``).
  Only ``OK`` is a valid pose (PLUS's ``ConvertToolStatusToTrackedFrameFieldStatus``). A transform
  without a status field is read as ``OK`` (3D Slicer reads every matrix; PLUS would refuse the
  transform); any other status text is refused.
* ``Timestamp`` (filtered) and ``UnfilteredTimestamp`` (s), ``FrameNumber``, ``ImageStatus`` (NRRD:
  ``Status``, IGSIO's key; ``ImageStatus`` is accepted too). Without any ``Timestamp``, 3D Slicer's
  ``axis <k> index values`` of the frame axis are the timestamps.
* Global: ``UltrasoundImageOrientation`` / ``ultrasound image orientation`` and
  ``UltrasoundImageType`` / ``ultrasound image type`` (frames are flipped to ``MF`` as PLUS does).
  The axis order comes from ``Kinds``/``kinds``: PLUS has no ``DimensionOrder`` field.

A file written by PLUS with image writing off has 1 x 1 blank frames and no ``ImageStatus``: such a
file is read as having no images. Every damaged part -- a header line, a matrix that is not 16
numbers, a status PLUS does not define, a frame count that disagrees with the sizes, pixels cut
short -- is refused with a :class:`~endolab.errors.DataError` naming the file, line and field.
"""

from __future__ import annotations

from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from ...errors import DataError, InputError
from .header import Header, read_header
from .pixels import layout, read_pixels, to_mf

__all__ = ["PLUS_STATUSES", "PlusSequence", "read_plus_sequence", "split_transform_name", "SUFFIXES"]

#: PLUS tool statuses (``igsioCommon::ConvertToolStatusToString``); only ``OK`` is a valid pose.
PLUS_STATUSES = (
    "OK",
    "MISSING",
    "OUT_OF_VIEW",
    "OUT_OF_VOLUME",
    "SWITCH1_IS_ON",
    "SWITCH2_IS_ON",
    "SWITCH3_IS_ON",
    "REQ_TIMEOUT",
    "INVALID",
    "PATH_NOT_FOUND",
    "UNKNOWN",
)
_LIMIT, _LIMIT_S = 2**53, 2**33  # frame numbers; times (s, so that their ns fit an int64)
#: File name endings read as PLUS sequence files (lower case).
SUFFIXES = (".mha", ".mhd", ".nrrd", ".nhdr")


def split_transform_name(name: str) -> tuple[str, str] | None:
    """``("Probe", "Reference")`` for ``"ProbeToReference"``; None unless exactly one ``To`` is followed
    by a capital (or a non-letter), PLUS's ``igsioTransformName::SetTransformName`` rule."""
    cuts = [i for i in range(1, len(name) - 2) if name[i : i + 2] == "To" and not name[i + 2].islower()]
    return (name[: cuts[0]], name[cuts[0] + 2 :]) if len(cuts) == 1 else None


@dataclass(frozen=True)
class PlusSequence:
    """A PLUS sequence file as read.

    Attributes
    ----------
    path : pathlib.Path
    kind : {"metaimage", "nrrd"}
    header : dict of str -> str
        Global header fields.
    frame_fields : tuple of dict
        Every field of each frame, as text.
    transforms : dict of str -> numpy.ndarray, shape (N, 4, 4)
        By PLUS name (``"ProbeToReference"``): the matrix as written (``T_reference_probe``, mm),
        whatever its status; NaN where the frame has no such field.
    status : dict of str -> numpy.ndarray of str, shape (N,)
        The transform's status (upper case, one of :data:`PLUS_STATUSES`); ``""`` where the frame
        has no such transform.
    t_s, unfiltered_t_s : numpy.ndarray, shape (N,)
        ``Timestamp`` and ``UnfilteredTimestamp`` (s); NaN where absent.
    frame_numbers : numpy.ndarray of int64, shape (N,)
        ``FrameNumber`` (-1 where absent).
    images : numpy.ndarray, shape (N, H, W, C) uint8, or None
        Frames flipped to ``MF``, channels as stored (C = 1 grey, 3 RGB); None without images.
        Uncompressed files are memory-mapped.
    image_ok : numpy.ndarray of bool, shape (N,)
        ``ImageStatus`` is OK (or absent); False for every frame of a file without images.
    orientation, image_type : str
        ``UltrasoundImageOrientation`` and ``UltrasoundImageType`` as written (``""`` if absent).
    """

    path: Path
    kind: str
    header: dict
    frame_fields: tuple
    transforms: dict
    status: dict
    t_s: np.ndarray
    unfiltered_t_s: np.ndarray
    frame_numbers: np.ndarray
    images: np.ndarray | None
    image_ok: np.ndarray
    orientation: str
    image_type: str

    def __len__(self) -> int:
        return len(self.frame_fields)

    def pose(self, name: str) -> np.ndarray:
        """The transform ``name`` (N, 4, 4) where its status is OK, NaN elsewhere."""
        T = self.transforms[self.resolve(name)].copy()
        T[self.status[self.resolve(name)] != "OK"] = np.nan
        return T

    def resolve(self, tool: str) -> str:
        """The transform a name means: a full name (``"ProbeToReference"``, any case) or its *From*
        part alone (``"Probe"``, ``"probe"``) where that is unique.

        Raises
        ------
        InputError
            No transform matches, or several do (the message lists them).
        """
        names = list(self.transforms)
        exact = [n for n in names if n.lower() == tool.lower()]
        by_from = [n for n in names if split_transform_name(n)[0].lower() == tool.lower()]
        found = exact or by_from
        if len(found) == 1:
            return found[0]
        have = ", ".join(names) or "none"
        if found:
            raise InputError(
                f"{self.path}: {tool!r} names {len(found)} transforms ({', '.join(found)}); give the full "
                "name, e.g. --tool " + found[0]
            )
        raise InputError(f"{self.path} has no transform {tool!r} (it has: {have}); check --tool")

    def timestamps_ns(self, field: str = "Timestamp") -> np.ndarray:
        """``field`` of every frame as integer nanoseconds, parsed exactly from its decimal text.

        Raises
        ------
        DataError
            A frame has no such field.
        """
        out = np.empty(len(self), np.int64)
        for i, f in enumerate(self.frame_fields):
            if field not in f:
                raise DataError(f"{self.path}: frame {i} has no {field} field; PLUS writes one per frame")
            try:
                out[i] = int((Decimal(f[field]) * 1_000_000_000).to_integral_value())
            except (InvalidOperation, OverflowError):
                raise DataError(
                    f"{self.path}: frame {i}: {field} = {f[field][:40]!r} is not a time in seconds"
                ) from None
        return out

    def bgr(self, i: int) -> np.ndarray:
        """Frame ``i`` as a BGR image (H, W, 3) uint8 (grey repeated into the three channels)."""
        if self.images is None:
            raise InputError(f"{self.path} has no images")
        img = np.asarray(self.images[i])
        return np.repeat(img, 3, axis=2) if img.shape[2] == 1 else np.ascontiguousarray(img[..., ::-1])


# ---- reading ------------------------------------------------------------------------------------


def _number(header: Header, i: int, name: str, text: str, kind=float):
    try:
        value = kind(text)
        Decimal(text)
    except (ValueError, InvalidOperation):
        raise DataError(f"{header.where(name, i)} = {text[:40]!r} is not a number") from None
    limit = _LIMIT if kind is int else _LIMIT_S
    if not abs(value) < limit:  # also NaN
        raise DataError(f"{header.where(name, i)} = {text[:40]!r} is not a finite number below {limit:.3g}")
    return value


def _classify(field: str) -> tuple[str, str] | None:
    """``(transform name, "matrix" | "status")`` for a transform's fields, None for other fields."""
    low = field.lower()
    for suffix, what in (("transformstatus", "status"), ("transform", "matrix")):
        if low.endswith(suffix) and len(field) > len(suffix):
            stem = field[: -len(suffix)]
            return (stem, what) if split_transform_name(stem) else None
    return None


def _transforms(header: Header, n: int) -> tuple[dict, dict]:
    mats: dict[str, np.ndarray] = {}
    stats: dict[str, np.ndarray] = {}
    has: dict[str, np.ndarray] = {}
    for i in range(n):
        for field, value in header.frames.get(i, {}).items():
            c = _classify(field)
            if c is None:
                continue
            name, what = c
            if name not in mats:
                mats[name], stats[name] = np.full((n, 4, 4), np.nan), np.full(n, "", dtype="<U14")
                has[name] = np.zeros(n, bool)
            if what == "status":
                if value.upper() not in PLUS_STATUSES:
                    raise DataError(
                        f"{header.where(field, i)} = {value[:30]!r} is not a PLUS tool status "
                        f"({', '.join(PLUS_STATUSES)})"
                    )
                stats[name][i] = value.upper()
                continue
            try:
                m = np.array(value.split(), float)
            except ValueError:
                m = np.zeros(0)
            if m.shape != (16,):
                raise DataError(f"{header.where(field, i)} is not 16 numbers (a 4x4 matrix, row major)")
            mats[name][i], has[name][i] = m.reshape(4, 4), True
    for name, s in stats.items():
        s[has[name] & (s == "")] = "OK"  # a transform without a status field
        bad = np.flatnonzero((s == "OK") & ~np.isfinite(mats[name]).all(axis=(1, 2)))
        if len(bad):
            i = int(bad[0])
            raise DataError(
                f"{header.where(name + 'TransformStatus', i)}: OK, but frame {i} has no finite matrix"
            )
    return mats, stats


def _frame_count(header: Header, n: int) -> int:
    extra = sorted(set(header.frames) - set(range(n)))
    if extra:
        first = next(iter(header.frames[extra[0]]))
        raise DataError(
            f"{header.where(first, extra[0])}: frame {extra[0]}, but the header's sizes have {n} frames"
        )
    missing = sorted(set(range(n)) - set(header.frames))
    if missing and header.frames:
        raise DataError(f"{header.path}: frame {missing[0]} of {n} has no fields (the header is damaged)")
    return n


def _slicer_times(header: Header, lay, n: int) -> list[str] | None:
    if "frame" not in lay.order or header.kind != "nrrd":
        return None
    k = lay.order.index("frame")
    values = header.fields.get(f"axis {k} index values", "").split()
    return values if len(values) == n else None


def _image_status(header: Header, n: int) -> tuple[np.ndarray, bool]:
    keys = ("ImageStatus", "Status") if header.kind == "nrrd" else ("ImageStatus",)
    ok, seen = np.ones(n, bool), False
    for i in range(n):
        for key in keys:
            if key in header.frames.get(i, {}):
                ok[i], seen = header.frames[i][key].upper() == "OK", True
    return ok, seen


def _global(header: Header, *names: str) -> str:
    return next((header.fields[n] for n in names if n in header.fields), "")


def read_plus_sequence(path, *, images: bool = True) -> PlusSequence:
    """Read a PLUS sequence file: MetaIO (``.mha``, ``.mhd`` + data file) or NRRD (``.nrrd``, ``.nhdr``).

    Parameters
    ----------
    path : str or pathlib.Path
        The file (the header, for a detached data file); its kind is told by its first bytes.
    images : bool
        Read (and check) the pixels; False reads the header alone (``images`` is then None), for
        poses out of a large recording.

    Returns
    -------
    PlusSequence

    Raises
    ------
    DataError
        The file is damaged: a header line, field, matrix, status or frame count is not what it
        must be (naming the line and field), or the pixels are cut short or do not inflate.
    InputError
        A valid file of a kind endolab does not read (pixels not 8-bit, 3-D frames, RF data, a list
        of data files, bzip2), or a missing file.
    """
    header = read_header(path)
    lay = layout(header)
    n = _frame_count(header, lay.n)
    frames = tuple(header.frames.get(i, {}) for i in range(n))
    mats, stats = _transforms(header, n)
    t = [f.get("Timestamp") for f in frames]
    if all(x is None for x in t) and (slicer := _slicer_times(header, lay, n)):
        frames = tuple({**f, "Timestamp": v} for f, v in zip(frames, slicer, strict=True))
    times = {
        k: np.array([_number(header, i, k, f[k]) if k in f else np.nan for i, f in enumerate(frames)])
        for k in ("Timestamp", "UnfilteredTimestamp")
    }
    fn = [
        _number(header, i, "FrameNumber", f["FrameNumber"], int) if "FrameNumber" in f else -1
        for i, f in enumerate(frames)
    ]
    image_ok, seen = _image_status(header, n)
    orientation = _global(header, "UltrasoundImageOrientation", "ultrasound image orientation")
    image_type = _global(header, "UltrasoundImageType", "ultrasound image type")
    # PLUS with image writing off writes blank 1 x 1 frames and no ImageStatus: no images
    has_images = lay.frame_bytes > 0 and lay.n > 0 and not (lay.w == lay.h == 1 and not seen)
    pixels = None
    if has_images and images:
        pixels = to_mf(read_pixels(header, lay), header, orientation, image_type)
    if not has_images:
        image_ok = np.zeros(n, bool)
    return PlusSequence(
        header.path,
        header.kind,
        dict(header.fields),
        frames,
        mats,
        stats,
        times["Timestamp"],
        times["UnfilteredTimestamp"],
        np.array(fn, np.int64),
        pixels,
        image_ok,
        orientation,
        image_type,
    )
