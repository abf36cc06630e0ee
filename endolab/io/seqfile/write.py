"""Writing PLUS sequence files the way PLUS writes them [IGSIO ``vtkIGSIOMetaImageSequenceIO`` and
``vtkIGSIONrrdSequenceIO``: ``WriteInitialImageHeader``, ``AppendImagesToHeader``, ``FinalizeHeader``].

MetaIO: ``ObjectType``/``NDims`` first, ``DimSize = W H N``, ``ElementNumberOfChannels``,
``Kinds = domain domain list``, the frame fields (``Name = Value``), ``ElementDataFile`` last. NRRD:
``sizes: [3] W H N``, ``kinds: [vector] domain domain list``, ``space directions: [none] (1,0) (0,1)
none``, frame fields as ``key:=value``, ``Status`` for the image status (IGSIO's key), and the empty
line that ends the header. RGB is stored as R, G, B (``RGB_COLOR``), grey as ``BRIGHTNESS``, both in
``MF`` orientation.
"""

from __future__ import annotations

import os
import zlib
from pathlib import Path

import numpy as np

from ...errors import InputError
from .plus import PLUS_STATUSES, SUFFIXES, split_transform_name

__all__ = ["write_plus_sequence"]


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
