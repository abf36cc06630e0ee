"""PLUS sequence files (``.seq.mha``, ``.igs.mha``, ``.mhd``, ``.seq.nrrd``, ``.nhdr`` ...): read, write.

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

import os
import zlib
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from ...errors import DataError, InputError
from .header import Header, read_header
from .pixels import layout, read_pixels, to_mf

__all__ = [
    "PLUS_STATUSES",
    "PlusSequence",
    "read_plus_sequence",
    "write_plus_sequence",
    "split_transform_name",
    "SUFFIXES",
]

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
            out[i] = int((Decimal(f[field]) * 1_000_000_000).to_integral_value())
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
    if kind is float and not np.isfinite(value):
        raise DataError(f"{header.where(name, i)} = {text[:40]!r} is not a finite number")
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


# ---- writing ------------------------------------------------------------------------------------


def _num(v: float) -> str:
    r = repr(float(v))
    return r[:-2] if r.endswith(".0") else r


def _seconds(t_ns: int) -> str:
    """Exact decimal seconds of an integer nanosecond time."""
    sign, t = ("-", -t_ns) if t_ns < 0 else ("", t_ns)
    return f"{sign}{t // 1_000_000_000}.{t % 1_000_000_000:09d}"


def _frame_lines(i, t_text, transforms, status, frame_numbers, fields, image_ok, sep) -> list[str]:
    p = f"Seq_Frame{i:04d}_"
    out = []
    for name, T in transforms.items():
        s = status[name][i]
        if s == "":
            continue
        M = np.asarray(T[i], float)
        M = M if np.isfinite(M).all() else np.eye(4)
        out.append(f"{p}{name}Transform{sep}{' '.join(_num(v) for v in M.reshape(-1))}")
        out.append(f"{p}{name}TransformStatus{sep}{s}")
    for name, values in fields.items():
        if values[i] != "":
            out.append(f"{p}{name}{sep}{values[i]}")
    out.append(f"{p}Timestamp{sep}{t_text}")
    out.append(f"{p}UnfilteredTimestamp{sep}{t_text}")
    if frame_numbers is not None and frame_numbers[i] >= 0:
        out.append(f"{p}FrameNumber{sep}{int(frame_numbers[i])}")
    if image_ok is not None:
        key = "ImageStatus" if sep == " = " else "Status"
        out.append(f"{p}{key}{sep}{'OK' if image_ok[i] else 'INVALID'}")
    return out


def _check_status(transforms: dict, status: dict | None, n: int) -> dict:
    out = {}
    for name, T in transforms.items():
        if split_transform_name(name) is None:
            raise InputError(f"transform name {name!r} is not <From>To<To> (e.g. 'ProbeToReference')")
        if np.shape(T) != (n, 4, 4):
            raise InputError(
                f"transforms[{name!r}] must have shape ({n}, 4, 4) to match the times; got {np.shape(T)}"
            )
        ok = np.isfinite(np.asarray(T, float)).all(axis=(1, 2))
        s = np.asarray((status or {}).get(name, np.where(ok, "OK", "INVALID")), dtype=str)
        if s.shape != (n,) or not set(s.tolist()) <= {*PLUS_STATUSES, ""}:
            raise InputError(f"status[{name!r}] must be ({n},) PLUS statuses or '' (no field); got {s[:4]}")
        if np.any((s == "OK") & ~ok):
            raise InputError(f"status[{name!r}] is OK where transforms[{name!r}] is not finite")
        out[name] = s
    return out


def _pixel_chunks(images, image_ok, n: int):
    """Each frame's bytes as stored (RGB for a BGR input, grey as is); zeros for a frame not OK."""
    first = np.asarray(images[0])
    if first.dtype != np.uint8 or first.ndim not in (2, 3) or (first.ndim == 3 and first.shape[2] != 3):
        raise InputError(
            f"images must be (N, H, W, 3) BGR or (N, H, W) grey uint8; got {first.dtype} {first.shape}"
        )
    blank = np.zeros_like(first)
    for i in range(n):
        img = np.asarray(images[i]) if image_ok[i] else blank
        if img.shape != first.shape or img.dtype != np.uint8:
            raise InputError(
                f"images[{i}] is {img.dtype} {img.shape}; every frame must be {first.shape} uint8"
            )
        yield np.ascontiguousarray(img[..., ::-1] if img.ndim == 3 else img).tobytes()


def _header_lines(
    nrrd: bool, w: int, h: int, c: int, n: int, compress: bool, data_name: str | None
) -> list[str]:
    img_type = "RGB_COLOR" if c == 3 else "BRIGHTNESS"
    if nrrd:
        vec = c > 1
        return [
            "NRRD0004",
            "# Complete NRRD file format specification at:",
            "# http://teem.sourceforge.net/nrrd/format.html",
            "type: uint8",
            f"dimension: {3 + vec}",
            f"sizes: {f'{c} ' if vec else ''}{w} {h} {n}",
            f"kinds: {'vector ' if vec else ''}domain domain list",
            "endian: little",
            f"encoding: {'gzip' if compress else 'raw'}",
            "space dimension: 2",
            f"space directions: {'none ' if vec else ''}(1,0) (0,1) none",
            "space origin: (0,0)",
            *([f"data file: {data_name}"] if data_name else []),
            "ultrasound image orientation:=MF",
            f"ultrasound image type:={img_type}",
        ]
    return [
        "ObjectType = Image",
        "NDims = 3",
        "AnatomicalOrientation = RAI",
        "BinaryData = True",
        "BinaryDataByteOrderMSB = False",
        "CenterOfRotation = 0 0 0",
        f"CompressedData = {compress}",
        f"DimSize = {w} {h} {n}",
        f"ElementNumberOfChannels = {c}",
        "ElementSpacing = 1 1 1",
        "ElementType = MET_UCHAR",
        "Kinds = domain domain list",
        "Offset = 0 0 0",
        "TransformMatrix = 1 0 0 0 1 0 0 0 1",
        "UltrasoundImageOrientation = MF",
        f"UltrasoundImageType = {img_type}",
    ]


def _write(path: Path, head: bytes, chunks) -> None:
    """``head`` then ``chunks`` into ``path``, through a temporary name (removed if anything fails)."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(head)
            for chunk in chunks:
                fh.write(chunk)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_plus_sequence(
    path,
    *,
    t_s=None,
    t_ns=None,
    transforms: dict | None = None,
    status: dict | None = None,
    images=None,
    image_ok=None,
    frame_numbers=None,
    fields: dict | None = None,
    compress: bool = True,
) -> Path:
    """Write a PLUS sequence file, atomically (temporary names, then rename; the data file first).

    The kind follows the suffix: ``.mha`` (MetaIO, pixels attached), ``.mhd`` (+ ``<stem>.raw`` or
    ``.zraw``), ``.nrrd`` (NRRD, attached), ``.nhdr`` (+ ``<stem>.raw`` or ``.raw.gz``) -- the names
    PLUS gives them. Fields are those PLUS writes (``...Transform``, ``...TransformStatus``,
    ``Timestamp``, ``UnfilteredTimestamp`` (the same time: endolab keeps one host time a sample),
    ``FrameNumber``, ``ImageStatus`` / NRRD ``Status``); numbers are written in Python's shortest
    exact form, so a read gives back the same float64 values, and ``t_ns`` as exact decimal seconds.

    Parameters
    ----------
    path : str or pathlib.Path
    t_s : array_like, shape (N,), optional
        Frame times (s); or give ``t_ns``.
    t_ns : array_like of int, shape (N,), optional
        Frame times (integer ns), written exactly.
    transforms : dict of str -> array_like, shape (N, 4, 4)
        By PLUS name (``"ScopeToTracker"``: ``T_tracker_scope``, mm); a non-finite matrix is written
        as identity (PLUS's and 3D Slicer's habit) and must not have status OK.
    status : dict of str -> array_like of str, shape (N,), optional
        PLUS status per transform and frame (:data:`PLUS_STATUSES`); ``""`` leaves the transform
        out of that frame. Default: OK where finite, INVALID elsewhere.
    images : array_like, shape (N, H, W, 3) BGR or (N, H, W) grey uint8, optional
        Or any sequence of such frames (read one at a time). BGR is stored as RGB (``RGB_COLOR``).
    image_ok : array_like of bool, shape (N,), optional
        Frames without an image (``ImageStatus = INVALID``, blank pixels); default all OK.
    frame_numbers : array_like of int, shape (N,), optional
        ``FrameNumber`` (-1: none).
    fields : dict of str -> sequence of str, optional
        Further per-frame fields (``""``: none in that frame).
    compress : bool
        zlib (MetaIO) or gzip (NRRD) the pixels.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise InputError(f"{path}: a PLUS sequence file ends in {', '.join(SUFFIXES)}")
    if (t_s is None) == (t_ns is None):
        raise InputError("give the frame times as t_s (seconds) or t_ns (integer nanoseconds), one of them")
    texts = (
        [_seconds(int(v)) for v in np.asarray(t_ns).reshape(-1)]
        if t_ns is not None
        else [_num(v) for v in np.asarray(t_s, float).reshape(-1)]
    )
    n = len(texts)
    transforms = dict(transforms or {})
    status = _check_status(transforms, status, n)
    fields = {k: list(v) for k, v in (fields or {}).items()}
    for k, v in fields.items():
        if len(v) != n or any("\n" in str(x) for x in v):
            raise InputError(f"fields[{k!r}] must be {n} one-line texts; got {len(v)}")
    nrrd = suffix in (".nrrd", ".nhdr")
    ok = None
    if images is not None:
        if len(images) != n:
            raise InputError(f"images has {len(images)} frames for {n} times")
        ok = np.ones(n, bool) if image_ok is None else np.asarray(image_ok, bool).reshape(-1)
        first = np.asarray(images[0])
        h, w, c = first.shape[0], first.shape[1], first.shape[2] if first.ndim == 3 else 1
    else:
        h = w = 0
        c = 1
    compress = bool(compress and images is not None)
    detached = suffix in (".mhd", ".nhdr")
    data_name = (
        (path.stem + (".raw.gz" if nrrd and compress else ".zraw" if compress else ".raw"))
        if detached
        else None
    )
    pixels = _pixel_chunks(images, ok, n) if images is not None else iter(())
    if compress:  # compressed pixels are small: held, so the header can give their size
        co = zlib.compressobj(wbits=31 if nrrd else 15)  # gzip for NRRD, zlib for MetaIO
        pixels = [b"".join(co.compress(chunk) for chunk in pixels) + co.flush()]
    lines = _header_lines(nrrd, w, h, c, n, compress, data_name)
    if not nrrd and compress:
        lines.insert(7, f"CompressedDataSize = {len(pixels[0])}")
    sep = ":=" if nrrd else " = "
    for i in range(n):
        lines += _frame_lines(i, texts[i], transforms, status, frame_numbers, fields, ok, sep)
    if not nrrd:
        lines.append(f"ElementDataFile = {data_name or 'LOCAL'}")
    head = ("\n".join(lines) + "\n" + ("\n" if nrrd else "")).encode("latin-1")
    if detached:
        _write(path.with_name(data_name), b"", pixels)
        pixels = []
    _write(path, head, pixels)
    return path
