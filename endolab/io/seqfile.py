"""Interchange formats: PLUS sequence metafiles (``.seq.mha``) and NDI-style CSV (spec C.9, C.10).

PLUS ``.seq.mha`` [PLUS ``vtkPlusMetaImageSequenceIO``]: a MetaIO header of ``name = value`` lines
ending at ``ElementDataFile = LOCAL``, per-frame fields ``Seq_Frame<NNNN>_<Field>``, then the pixels
of all frames (RGB, frame-major; zlib-compressed if ``CompressedData = True``). A transform field
``<From>To<To>Transform`` holds the 16 numbers of the 4x4 matrix in row-major order that maps
*From* coordinates to *To* coordinates -- so ``ScopeToTrackerTransform`` is endolab's
``T_tracker_scope``. Its status field is ``OK`` or ``INVALID``; invalid transforms are written as
identity (PLUS's convention) and read back as NaN. Tracking-only files have ``DimSize = 0 0 N``.
Tool names are capitalised on export (``scope`` -> ``ScopeToTrackerTransform``) and lower-cased
back on import.

NDI-style CSV [NDI CAPI sample ``example.csv``]: one row per poll,
``#Tools,ToolInfo,Frame#,PortHandle,Face#,TransformStatus,Q0,Qx,Qy,Qz,Tx,Ty,Tz,Error,Markers`` with
the tool group repeated per tool, ``TransformStatus`` in ``Enabled``/``Missing``/``Disabled``,
empty fields without a transform, and an extra ``t_rx_ns`` column at the end. Numbers are written
with ``repr`` precision, so a round trip is exact.
"""

from __future__ import annotations

import csv
import os
import re
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError, InputError
from .tracking import TrackerFrame

__all__ = ["SeqMha", "write_seq_mha", "read_seq_mha", "write_ndi_csv", "read_ndi_csv"]


@dataclass(frozen=True)
class SeqMha:
    """Contents of a ``.seq.mha`` file.

    Attributes
    ----------
    t_s : numpy.ndarray, shape (N,)
        ``Timestamp`` of each frame (s).
    transforms : dict of str -> numpy.ndarray, shape (N, 4, 4)
        ``T_tracker_<tool>`` by tool name (mm); NaN where the status is not OK.
    frame_numbers : numpy.ndarray of int64, shape (N,)
        ``FrameNumber`` fields (-1 where absent).
    images : numpy.ndarray, shape (N, H, W, 3) uint8, or None
        Video frames in OpenCV's BGR order; None for tracking-only files.
    header : dict
        The global header fields.
    """

    t_s: np.ndarray
    transforms: dict
    frame_numbers: np.ndarray
    images: np.ndarray | None
    header: dict


def _plus_name(tool: str) -> str:
    return tool[:1].upper() + tool[1:] + "ToTrackerTransform"


def write_seq_mha(
    path, t_s, transforms: dict, *, frame_numbers=None, images=None, compress: bool = False
) -> Path:
    """Write a PLUS sequence metafile (atomically: temp file, then rename).

    Parameters
    ----------
    path : str or Path
        Output file, conventionally ``*.seq.mha``.
    t_s : array_like, shape (N,)
        Frame timestamps (s).
    transforms : dict of str -> array_like, shape (N, 4, 4)
        ``T_tracker_<tool>`` (mm) per tool; rows with NaN are written as identity with status INVALID.
    frame_numbers : array_like of int, shape (N,), optional
    images : array_like, shape (N, H, W, 3) uint8, optional
        BGR frames (converted to RGB in the file).
    compress : bool
        zlib-compress the pixel block.
    """
    t = np.asarray(t_s, float).reshape(-1)
    n = len(t)
    for name, T in transforms.items():
        if np.shape(T) != (n, 4, 4):
            raise InputError(
                f"transforms[{name!r}] must have shape ({n}, 4, 4) to match t_s; got {np.shape(T)}"
            )
    pixels, (h, w) = b"", (0, 0)
    if images is not None:
        img = np.asarray(images)
        if img.dtype != np.uint8 or img.ndim != 4 or img.shape[0] != n or img.shape[3] != 3:
            raise InputError(f"images must be uint8 with shape ({n}, H, W, 3); got {img.dtype} {img.shape}")
        h, w = img.shape[1:3]
        pixels = np.ascontiguousarray(img[..., ::-1]).tobytes()
    if compress and pixels:
        pixels = zlib.compress(pixels)
    lines = [
        "ObjectType = Image",
        "NDims = 3",
        "AnatomicalOrientation = RAI",
        "BinaryData = True",
        "BinaryDataByteOrderMSB = False",
        "CenterOfRotation = 0 0 0",
        f"CompressedData = {'True' if compress and pixels else 'False'}",
    ]
    if compress and pixels:
        lines.append(f"CompressedDataSize = {len(pixels)}")
    lines += [
        f"DimSize = {w} {h} {n}",
        "ElementNumberOfChannels = 3",
        "ElementSpacing = 1 1 1",
        "ElementType = MET_UCHAR",
        "Kinds = domain domain list",
        "Offset = 0 0 0",
        "TransformMatrix = 1 0 0 0 1 0 0 0 1",
        "UltrasoundImageOrientation = MF",
        "UltrasoundImageType = RGB_COLOR",
    ]
    for i in range(n):
        for name, T in transforms.items():
            M = np.asarray(T[i], float)
            ok = bool(np.all(np.isfinite(M)))
            vals = " ".join(f"{v:.16g}" for v in (M if ok else np.eye(4)).reshape(-1))
            lines.append(f"Seq_Frame{i:04d}_{_plus_name(name)} = {vals}")
            lines.append(f"Seq_Frame{i:04d}_{_plus_name(name)}Status = {'OK' if ok else 'INVALID'}")
        lines.append(f"Seq_Frame{i:04d}_Timestamp = {float(t[i])!r}")
        if frame_numbers is not None:
            lines.append(f"Seq_Frame{i:04d}_FrameNumber = {int(frame_numbers[i])}")
        lines.append(f"Seq_Frame{i:04d}_ImageStatus = OK")
    lines.append("ElementDataFile = LOCAL")
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(("\n".join(lines) + "\n").encode() + pixels)
    os.replace(tmp, path)
    return path


_FRAME_FIELD = re.compile(r"Seq_Frame(\d+)_(.+)")


def _read_header(data: bytes, path) -> tuple[dict, dict, int]:
    header: dict = {}
    frames: dict = {}
    pos = 0
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            raise DataError(f"{path}: no 'ElementDataFile' line; not a MetaIO sequence file (or cut short)")
        line = data[pos:end].decode("latin-1").strip()
        pos = end + 1
        if "=" not in line:
            continue
        key, value = (s.strip() for s in line.split("=", 1))
        m = _FRAME_FIELD.fullmatch(key)
        if m:
            frames.setdefault(int(m.group(1)), {})[m.group(2)] = value
        else:
            header[key] = value
        if key == "ElementDataFile":
            return header, frames, pos


def _ints(header: dict, key: str, default: str, n: int, path) -> list[int]:
    text = header.get(key, default)
    parts = text.split()
    if len(parts) != n or not all(p.isascii() and p.isdigit() for p in parts):
        raise DataError(f"{path}: {key} = {text[:40]!r} is not {n} non-negative integer(s)")
    return [int(p) for p in parts]


def _number(f: dict, key: str, default: str, kind, i: int, path):
    text = f.get(key, default)
    try:
        return kind(text)
    except ValueError:
        raise DataError(f"{path}: Seq_Frame{i:04d}_{key} = {text[:40]!r} is not a number") from None


def _matrix(text: str, name: str, i: int, path) -> np.ndarray:
    try:
        values = np.array(text.split(), float)
    except ValueError:
        values = np.zeros(0)
    if values.shape != (16,):
        raise DataError(f"{path}: Seq_Frame{i:04d}_{name}ToTrackerTransform is not 16 numbers")
    return values.reshape(4, 4)


def _pixels(data: bytes, header: dict, dims: tuple, path) -> np.ndarray:
    w, h, n = dims
    ch = _ints(header, "ElementNumberOfChannels", "1", 1, path)[0]
    if ch not in (1, 3):
        raise DataError(f"{path}: ElementNumberOfChannels = {ch}; only 1 (grey) and 3 (RGB) are supported")
    if header.get("ElementType", "MET_UCHAR") != "MET_UCHAR":
        raise InputError(f"{path}: only ElementType = MET_UCHAR pixels are supported")
    raw = data
    if header.get("CompressedData", "False") == "True":
        size = _ints(header, "CompressedDataSize", str(len(raw)), 1, path)[0]
        try:
            raw = zlib.decompress(raw[:size])
        except zlib.error as exc:
            raise DataError(f"{path}: the compressed pixels do not decompress ({exc})") from None
    if len(raw) != w * h * n * ch:
        raise DataError(
            f"{path}: {len(raw)} bytes of pixels, DimSize {w} x {h} x {n} x {ch} channels needs "
            f"{w * h * n * ch} (cut short or damaged)"
        )
    return np.frombuffer(raw, np.uint8).reshape(n, h, w, ch)


def read_seq_mha(path) -> SeqMha:
    """Read a PLUS ``.seq.mha`` (transforms ending in ``ToTrackerTransform``, timestamps, pixels).

    Raises
    ------
    DataError
        The file is not a MetaIO sequence, or is cut short or damaged: a header field that is not
        what it must be (naming it), a frame count or pixel block that does not match ``DimSize``.
    InputError
        A valid file of a kind not supported (``ElementDataFile`` not ``LOCAL``, pixels not
        ``MET_UCHAR``).
    """
    data = Path(path).read_bytes()
    header, frames, pos = _read_header(data, path)
    if header["ElementDataFile"] != "LOCAL":
        raise InputError(
            f"{path}: only ElementDataFile = LOCAL is supported (got {header['ElementDataFile']})"
        )
    w, h, n = _ints(header, "DimSize", "0 0 0", 3, path)
    order = sorted(frames)
    if "DimSize" in header and len(order) != n:
        raise DataError(f"{path}: DimSize says {n} frames, the header has fields of {len(order)}")
    keep = [i for i in order if frames[i].get("ImageStatus", "OK") == "OK"]
    names = sorted(
        {
            k[: -len("ToTrackerTransform")]
            for f in frames.values()
            for k in f
            if k.endswith("ToTrackerTransform")
        }
    )
    transforms = {}
    for name in names:
        T = np.full((len(keep), 4, 4), np.nan)
        for j, i in enumerate(keep):
            f = frames[i]
            if f.get(f"{name}ToTrackerTransformStatus", "OK") == "OK" and f"{name}ToTrackerTransform" in f:
                T[j] = _matrix(f[f"{name}ToTrackerTransform"], name, i, path)
        transforms[name[:1].lower() + name[1:]] = T
    t = np.array([_number(frames[i], "Timestamp", "nan", float, i, path) for i in keep])
    fn = np.array([_number(frames[i], "FrameNumber", "-1", int, i, path) for i in keep], np.int64)
    images = None
    if w and h and n:
        pix = _pixels(data[pos:], header, (w, h, n), path)
        pix = pix[[order.index(i) for i in keep]]
        images = pix[..., ::-1].copy() if pix.shape[3] == 3 else np.repeat(pix, 3, axis=3)
    return SeqMha(t, transforms, fn, images, header)


# --------------------------------------------------------------------------------------------------
# NDI-style CSV

_GROUP = [
    "ToolInfo",
    "Frame#",
    "PortHandle",
    "Face#",
    "TransformStatus",
    "Q0",
    "Qx",
    "Qy",
    "Qz",
    "Tx",
    "Ty",
    "Tz",
    "Error",
    "Markers",
]
_STATUS = {
    "OK": "Enabled",
    "OOV": "Enabled",
    "MISSING": "Missing",
    "DISABLED": "Disabled",
    "UNOCCUPIED": "Disabled",
}


def _cell(v: float) -> str:
    return "" if not np.isfinite(v) else repr(float(v))


def write_ndi_csv(path, frames) -> Path:
    """Write tracker frames as NDI-style CSV (one row per poll; see the module docstring)."""
    frames = list(frames)
    k = max((len(f) for f in frames), default=0)
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["#Tools", *(_GROUP * k), "t_rx_ns"])
        for f in frames:
            row = [len(f)]
            for i, tool in enumerate(f.tools):
                row += [
                    tool,
                    int(f.frame[i]) if f.frame[i] >= 0 else "",
                    f"Port:{f.handles[i]}",
                    0,
                    _STATUS[f.state[i]],
                    *map(_cell, f.q_wxyz[i]),
                    *map(_cell, f.t_mm[i]),
                    _cell(f.error[i]),
                    "",
                ]
            row += [""] * (len(_GROUP) * (k - len(f))) + [f.t_rx_ns]
            w.writerow(row)
    return path


def read_ndi_csv(path, *, dev: str = "ndi0") -> list[TrackerFrame]:
    """Read NDI-style CSV rows back into tracker frames (state ``OK``/``MISSING``/``DISABLED``)."""
    frames = []
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or not rows[0] or rows[0][0] != "#Tools":
        raise InputError(f"{path}: the first row must start with '#Tools' (NDI-style CSV)")
    has_t = rows[0][-1] == "t_rx_ns"
    for seq, row in enumerate(rows[1:]):
        n = int(row[0])
        groups = [row[1 + j * len(_GROUP) : 1 + (j + 1) * len(_GROUP)] for j in range(n)]
        t_rx = int(row[-1]) if has_t and row[-1] else 0
        state = tuple({"Enabled": "OK", "Missing": "MISSING", "Disabled": "DISABLED"}[g[4]] for g in groups)
        num = [[float(x) if x != "" else np.nan for x in g[5:13]] for g in groups]
        arr = np.array(num, float).reshape(n, 8)
        frames.append(
            TrackerFrame(
                seq=seq,
                t_tx_ns=t_rx,
                t_rx_ns=t_rx,
                dev=dev,
                tools=tuple(g[0] for g in groups),
                handles=tuple(int(g[2].split(":")[-1]) for g in groups),
                state=state,
                q_wxyz=arr[:, :4],
                t_mm=arr[:, 4:7],
                error=arr[:, 7],
                port_status=np.full(n, -1, np.int64),
                frame=np.array([int(g[1]) if g[1] else -1 for g in groups], np.int64),
                system_status=0,
                reply="CSV",
                dup=np.zeros(n, bool),
            )
        )
    return frames
