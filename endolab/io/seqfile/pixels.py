"""The pixel block of a PLUS sequence file: its layout, its compression, its orientation.

Layout [IGSIO ``ReadImageHeader``]: the sizes (MetaIO ``DimSize``, NRRD ``sizes``) are listed
fastest axis first and each axis has a kind (MetaIO ``Kinds``, NRRD ``kinds``): ``domain``/``space``
are image axes (x, y, and a z that must be 1 for video), ``list``/``time`` the frame axis,
``vector``/``RGB-color``/``3-color`` the channel axis (MetaIO also gives the channels as
``ElementNumberOfChannels``, interleaved fastest). A MetaIO header without ``Kinds`` is read as
``domain domain list`` for ``NDims = 3`` (PLUS's rule) and as one ``W x H`` image for ``NDims = 2``.
PLUS writes ``list`` last (frames slowest); 3D Slicer's older volume sequences put the frames first
(``kinds: list domain domain domain``): both are read, by transposing to (frame, row, column, channel).

Compression: MetaIO ``CompressedData = True`` is one zlib stream of ``CompressedDataSize`` bytes; NRRD
``encoding: gzip`` (or ``gz``) a gzip stream. Both must inflate to exactly the size the header gives.

Orientation [IGSIO ``igsioVideoFrame::GetFlipAxes``]: ``UltrasoundImageOrientation`` (NRRD:
``ultrasound image orientation``) says where the file's x axis points (``M``arked / ``U``nmarked side)
and y axis (``F``ar / ``N``ear); PLUS flips B-mode and RGB frames to ``MF`` in memory, and so does this
reader (``UF``: flip x; ``MN``: flip y; ``UN``: both; a third letter, the z direction of a volume, does
not change a 2-D frame). ``MF`` and a missing field need no flip; ``??`` (unknown, as 3D Slicer writes
when it does not know) is read as stored. Transposed (RF) orientations ``FM``/``FU``/``NM``/``NU`` and
RF image types are refused: they are not video.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass

import numpy as np

from ...errors import DataError, InputError
from .header import Header

__all__ = ["Layout", "layout", "read_pixels", "to_mf"]

_SPATIAL = {"domain", "space"}
_FRAMES = {"list", "time"}
_CHANNELS = {"vector", "3-color", "rgb-color", "3-vector", "4-color", "rgba-color", "scalar"}
_UCHAR = {"uchar", "unsigned char", "uint8", "uint8_t"}
_VIDEO_TYPES = {"", "BRIGHTNESS", "RGB_COLOR"}
#: (flip rows, flip columns) that bring a frame stored in each orientation to MF.
_FLIPS = {"MF": (False, False), "UF": (False, True), "MN": (True, False), "UN": (True, True)}


@dataclass(frozen=True)
class Layout:
    """Where the pixels are: ``n`` frames of ``h`` x ``w`` x ``depth`` pixels of ``channels`` bytes.

    ``order`` lists the file's axes (fastest first) as roles ``"x"``, ``"y"``, ``"z"``, ``"frame"``,
    ``"channel"`` or ``"stub"`` (a size-1 axis of no role).
    """

    n: int
    w: int
    h: int
    depth: int
    channels: int
    sizes: tuple
    order: tuple
    compressed: bool

    @property
    def frame_bytes(self) -> int:
        return self.w * self.h * self.depth * self.channels


def _ints(header: Header, name: str, text: str) -> list[int]:
    parts = text.split()
    if not parts or not all(p.isascii() and p.isdigit() for p in parts):
        raise DataError(f"{header.where(name)} = {text[:40]!r} is not a list of non-negative integers")
    return [int(p) for p in parts]


def _int(header: Header, name: str, default: str) -> int:
    values = _ints(header, name, header.fields.get(name, default))
    if len(values) != 1:
        raise DataError(f"{header.where(name)} is {len(values)} numbers, not one")
    return values[0]


def _roles(header: Header, name: str, kinds: list[str], sizes: list[int]) -> tuple:
    roles, spatial = [], iter(("x", "y", "z"))
    for kind, size in zip(kinds, sizes, strict=True):
        k = kind.lower()
        if k in _SPATIAL:
            role = next(spatial, None)
            if role is None:
                raise InputError(f"{header.where(name)}: more than 3 image axes; endolab reads 2-D frames")
        elif k in _FRAMES:
            role = "frame"
        elif k in _CHANNELS:
            role = "channel"
        elif k in ("stub", "none", "???") and size == 1:
            role = "stub"
        else:
            raise InputError(f"{header.where(name)}: axis kind {kind!r} (size {size}) is not supported")
        if role in roles and role in ("frame", "channel"):
            raise DataError(f"{header.where(name)}: two {role} axes")
        roles.append(role)
    if "y" not in roles:
        raise InputError(
            f"{header.where(name)} = {' '.join(kinds)}: fewer than 2 image axes; not video frames"
        )
    return tuple(roles)


def _metaio_axes(header: Header) -> tuple[list[int], tuple, int]:
    f = header.fields
    ndims = _int(header, "NDims", "3")
    if not 2 <= ndims <= 4:
        raise DataError(f"{header.where('NDims')} = {ndims}; PLUS sequence files have 2 to 4 (PLUS's range)")
    sizes = _ints(header, "DimSize", f["DimSize"]) if "DimSize" in f else [0, 0, len(header.frames)]
    if "Kinds" in f:
        kinds = f["Kinds"].split()
    else:
        kinds = ["domain"] * ndims if ndims == 2 else ["domain"] * (ndims - 1) + ["list"]
    if len(kinds) != len(sizes) or (len(sizes) != ndims and "vector" not in [k.lower() for k in kinds]):
        raise DataError(
            f"{header.where('DimSize')}: {len(sizes)} sizes for NDims = {ndims} and {len(kinds)} kinds "
            f"({' '.join(kinds)})"
        )
    roles = _roles(header, "Kinds", kinds, sizes)
    channels = _int(header, "ElementNumberOfChannels", "1")
    if "channel" in roles and sizes[roles.index("channel")] != channels and "ElementNumberOfChannels" in f:
        raise DataError(
            f"{header.where('ElementNumberOfChannels')} = {channels} but the vector axis has "
            f"{sizes[roles.index('channel')]}"
        )
    if "channel" not in roles:  # MetaIO channels are interleaved: the fastest axis
        sizes, roles = [channels, *sizes], ("channel", *roles)
    return sizes, roles, ndims


def layout(header: Header) -> Layout:
    """The pixel layout the header describes (sizes, axis kinds, channels, compression).

    Raises
    ------
    DataError
        Sizes, kinds and dimension disagree, or a field is not a number (naming the field).
    InputError
        A valid file of a kind endolab does not read: pixels that are not 8-bit, more than 3 image
        axes, 3-D volume frames, a compression other than zlib/gzip, RF data.
    """
    f = header.fields
    if header.kind == "metaimage":
        sizes, roles, _ = _metaio_axes(header)
        compressed = f.get("CompressedData", "False").lower() == "true"
        type_name, type_ok = "ElementType", f.get("ElementType", "MET_UCHAR").upper() == "MET_UCHAR"
        if f.get("BinaryData", "True").lower() != "true":
            raise InputError(
                f"{header.where('BinaryData')}: only binary pixel data is supported (as in PLUS)"
            )
        if _int(header, "HeaderSize", "0") != 0:
            raise InputError(f"{header.where('HeaderSize')}: a header size other than 0 is not supported")
    else:
        for name in ("sizes", "kinds"):
            if name not in f:
                raise DataError(
                    f"{header.path}: no '{name}:' field; PLUS cannot tell frames from pixels either"
                )
        sizes = _ints(header, "sizes", f["sizes"])
        kinds = f["kinds"].split()
        dim = _int(header, "dimension", str(len(sizes)))
        if not len(sizes) == len(kinds) == dim:
            raise DataError(
                f"{header.where('sizes')}: dimension {dim}, {len(sizes)} sizes, {len(kinds)} kinds"
            )
        roles = _roles(header, "kinds", kinds, sizes)
        encoding = f.get("encoding", "")
        if encoding not in ("raw", "gzip", "gz"):
            raise InputError(
                f"{header.where('encoding')} = {encoding!r}: only raw and gzip NRRD data are supported"
            )
        compressed = encoding != "raw"
        type_name, type_ok = "type", f.get("type", "uchar").lower() in _UCHAR
        for skip in ("line skip", "byte skip"):
            if _int(header, skip, "0") != 0:
                raise InputError(f"{header.where(skip)}: skipping into the data file is not supported")
    size = dict(zip(roles, sizes, strict=True))
    out = Layout(
        n=size.get("frame", 1),
        w=size["x"],
        h=size["y"],
        depth=size.get("z", 1),
        channels=size.get("channel", 1),
        sizes=tuple(sizes),
        order=roles,
        compressed=compressed,
    )
    # PLUS with image writing off declares no pixel type (MET_OTHER / none) but writes 1 x 1 blank bytes
    blank = out.w == out.h == 1 and f.get(type_name, "").upper() in ("MET_OTHER", "MET_NONE", "NONE")
    if out.frame_bytes and not (type_ok or blank):
        raise InputError(
            f"{header.where(type_name)} = {f.get(type_name)!r}: only 8-bit unsigned pixels are read"
        )
    if out.frame_bytes and out.depth != 1:
        raise InputError(f"{header.path}: frames of {out.depth} slices are volumes, not 2-D video frames")
    if out.frame_bytes and out.channels not in (1, 3):
        raise InputError(
            f"{header.path}: {out.channels} channels a pixel; only grey (1) and RGB (3) are read"
        )
    return out


def _inflate(data: bytes, expected: int, what: str) -> bytes:
    """Inflate a zlib or gzip stream (gzip members may follow each other) to exactly ``expected`` bytes."""
    if expected > 1100 * len(data) + 1100:  # deflate expands at most ~1032:1
        raise DataError(
            f"{what}: {len(data)} compressed bytes cannot inflate to the {expected} the header's sizes need; "
            "cut short or damaged"
        )
    out, rest, got = [], data, 0
    try:
        while rest:
            d = zlib.decompressobj(zlib.MAX_WBITS | 32)  # zlib or gzip, told by the stream's header
            chunk = d.decompress(rest, expected - got + 1)
            got += len(chunk)
            out.append(chunk)
            if got > expected or not d.eof:
                break
            rest = d.unused_data
    except zlib.error as exc:
        raise DataError(
            f"{what}: the compressed pixels do not inflate ({exc}); the file is damaged"
        ) from None
    if got != expected or not d.eof:
        more = "more" if got > expected else "fewer"
        raise DataError(
            f"{what}: the compressed pixels inflate to {more} bytes than the header's sizes need "
            f"({expected}); "
            "cut short or damaged"
        )
    return b"".join(out)


def read_pixels(header: Header, lay: Layout) -> np.ndarray | None:
    """The frames as stored: (N, H, W, C) uint8 (C = 1 or 3), or None without pixels.

    Uncompressed pixels are memory-mapped (read-only), not read whole.

    Raises
    ------
    DataError
        The data file is missing, or holds more or fewer bytes than the header's sizes need.
    """
    if not lay.frame_bytes or not lay.n:
        return None
    path, offset = (
        (header.data_file, 0) if header.data_file is not None else (header.path, header.data_offset)
    )
    try:
        exists = path.is_file()
    except (OSError, ValueError):  # a name the file system cannot hold
        exists = False
    if not exists:
        raise DataError(f"{header.path}: its data file {path.name} does not exist beside it")
    expected = lay.n * lay.frame_bytes
    have = os.path.getsize(path) - offset
    what = f"{path}" if path == header.path else f"{header.path} (data file {path.name})"
    if lay.compressed:
        with open(path, "rb") as fh:
            fh.seek(offset)
            data = fh.read()
        size = header.fields.get("CompressedDataSize") if header.kind == "metaimage" else None
        if size is not None and _int(header, "CompressedDataSize", size) != len(data):
            raise DataError(
                f"{header.where('CompressedDataSize')} = {size.strip()} but {len(data)} bytes follow the "
                "header "
                "(cut short or damaged)"
            )
        flat = np.frombuffer(_inflate(data, expected, what), np.uint8)
    elif have != expected:
        raise DataError(
            f"{what}: {have} bytes of pixels; the header's sizes ({' x '.join(map(str, lay.sizes))}) need "
            f"{expected} (cut short or damaged)"
        )
    else:
        flat = np.memmap(path, np.uint8, "r", offset, (expected,))
    arr = flat.reshape(lay.sizes[::-1])  # C order: the file's slowest axis first
    order = lay.order[::-1]
    rank = {r: k for k, r in enumerate(("stub", "frame", "z", "y", "x", "channel"))}
    arr = np.transpose(arr, sorted(range(len(order)), key=lambda i: rank[order[i]]))
    return arr.reshape(lay.n, lay.h, lay.w, lay.channels)


def to_mf(images: np.ndarray, header: Header, orientation: str, image_type: str) -> np.ndarray:
    """Flip frames (N, H, W, C) stored in ``orientation`` to PLUS's in-memory ``MF`` (a view).

    Raises
    ------
    InputError
        RF data, a transposed (RF) orientation, or an orientation PLUS does not define.
    """
    name = "UltrasoundImageOrientation" if header.kind == "metaimage" else "ultrasound image orientation"
    kind = image_type.upper()
    if kind.startswith("BRIGHTNESS") and kind[10:] in _VIDEO_TYPES:
        kind = kind[10:]  # 3D Slicer's .seq.mha writer prefixes the type with BRIGHTNESS
    if kind not in _VIDEO_TYPES:
        raise InputError(f"{header.path}: image type {image_type!r} is not video (BRIGHTNESS or RGB_COLOR)")
    code = orientation.upper().removeprefix("US_IMG_ORIENT_")
    if code in ("", "??", "XX"):
        return images
    if len(code) == 3 and code[2] in "AD":
        code = code[:2]  # the z direction of a volume: no flip of a single slice
    if code not in _FLIPS:
        raise InputError(
            f"{header.where(name)} = {orientation!r}: not a B-mode/video orientation (MF, MN, UF, UN); "
            "transposed RF orientations are not read"
        )
    flip_rows, flip_cols = _FLIPS[code]
    return images[:, :: -1 if flip_rows else 1, :: -1 if flip_cols else 1]
