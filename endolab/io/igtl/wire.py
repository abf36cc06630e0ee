"""OpenIGTLink framing around pyigtl's message classes: header v1/v2, extended header, metadata, CRC-64.

A message is a 58-byte header (``>H 12s 20s Q Q Q``: header version, type, device name, timestamp, body
size, CRC-64 of the body) and a body. Header version 2 (OpenIGTLink 3) opens the body with a 12-byte
extended header (``>H H I I``: its own size, the metadata header size, the metadata size, a message ID)
and closes it with the metadata: an index (count, then per entry key size, IANA encoding, value size)
and the keys and values. The timestamp is 32 bits of seconds and 32 bits of fraction (``frac / 2^32``);
senders such as PlusServer put UTC there.

The message contents are encoded and decoded by pyigtl's classes (``TransformMessage``, ``ImageMessage``,
``StringMessage``); this module adds the framing with endolab's CRC (:mod:`.crc64`; pyigtl's own
``pack()`` takes crcmod's, whose pure-Python fallback is 24 ms per 640x480 frame here) and three
classes pyigtl lacks or gets wrong: ``STATUS``, ``GET_STATUS``, and the specification's ``POSITION``
(28 bytes: x, y, z in mm, then the quaternion ``ox, oy, oz, w``; pyigtl's ``PositionMessage`` is a
152-byte record of its own that PlusServer and Slicer do not speak).

How PlusServer flags a tool (``vtkPlusIgtlMessageCommon::PackTransformMessage``): header-v2 metadata
``TransformStatus`` (``OK``, ``MISSING``, ``OUT_OF_VIEW``, ``OUT_OF_VOLUME``, ``REQ_TIMEOUT``, ``INVALID``,
... -- ``igsioCommon::ConvertToolStatusToString``; older PLUS wrote ``TOOL_MISSING``) and ``TransformValid``
(``1``/``0``); the matrix of a tool that is not OK is the identity. POSITION messages carry
``TransformStatus`` too. A header-v1 client gets no metadata at all (PlusServer answers a client in the
highest header version the client has sent, v1 until then), so :func:`transform_state` reads an exact
identity without a status as a missing tool.
"""

from __future__ import annotations

import socket
import struct
from dataclasses import dataclass

import numpy as np
import pyigtl
from pyigtl.messages import MessageBase

from ...errors import DataError, InputError
from .crc64 import crc64

__all__ = [
    "DEFAULT_PORT",
    "HEADER_SIZE",
    "Header",
    "StatusMessage",
    "GetStatusMessage",
    "SpecPositionMessage",
    "STATUS_OK",
    "STATUS_EXITING",
    "parse_header",
    "pack",
    "decode",
    "plus_status",
    "transform_state",
    "timestamp_ns",
    "close_socket",
    "check_device_name",
]

#: The OpenIGTLink port (IANA-registered, PlusServer's and Slicer's default).
DEFAULT_PORT = 18944
_HEADER = struct.Struct(">H12s20sIIQQ")
HEADER_SIZE = _HEADER.size  # 58
_EXT = struct.Struct(">HHII")
_META_ENTRY = struct.Struct(">HHI")
_IANA_ASCII = 3
#: STATUS codes of the specification used here: 1 OK, 19 exiting / shut down in progress.
STATUS_OK, STATUS_EXITING = 1, 19
_EYE = np.eye(4)
#: A body larger than this is taken for a corrupt stream rather than allocated (1 GiB).
MAX_BODY_BYTES = 1 << 30


class StatusMessage(MessageBase):
    """``STATUS``: code (uint16), subcode (int64), error name (char[20]), status string (null-terminated)."""

    def __init__(
        self,
        code: int = STATUS_OK,
        subcode: int = 0,
        error_name: str = "",
        status_string: str = "",
        timestamp=None,
        device_name=None,
    ):
        MessageBase.__init__(self, timestamp=timestamp, device_name=device_name)
        self._message_type = "STATUS"
        self.code, self.subcode, self.error_name, self.status_string = (
            code,
            subcode,
            error_name,
            status_string,
        )
        self._valid_message = True

    def _pack_content(self):
        name = self.error_name.encode("ascii", "replace")[:20]
        return struct.pack(">Hq20s", self.code, self.subcode, name) + self.status_string.encode() + b"\0"

    def _unpack_content(self, content):
        self.code, self.subcode, name = struct.unpack_from(">Hq20s", content)
        self.error_name = name.rstrip(b"\0").decode("ascii", "replace")
        self.status_string = bytes(content[30:]).split(b"\0", 1)[0].decode("utf-8", "replace")


class GetStatusMessage(MessageBase):
    """``GET_STATUS``: a query without a body; PlusServer answers it with ``STATUS`` OK."""

    def __init__(self, timestamp=None, device_name=None):
        MessageBase.__init__(self, timestamp=timestamp, device_name=device_name)
        self._message_type = "GET_STATUS"
        self._valid_message = True


class SpecPositionMessage(MessageBase):
    """``POSITION`` as specified: position (mm) and quaternion ``(ox, oy, oz, w)``, 28 bytes (12 without
    the quaternion, 24 with its vector part only, ``w`` then being ``sqrt(1 - |v|^2)``)."""

    def __init__(
        self,
        position_mm=(0.0, 0.0, 0.0),
        quaternion_xyzw=(0.0, 0.0, 0.0, 1.0),
        timestamp=None,
        device_name=None,
    ):
        MessageBase.__init__(self, timestamp=timestamp, device_name=device_name)
        self._message_type = "POSITION"
        self.position_mm = np.asarray(position_mm, float)
        self.quaternion_xyzw = np.asarray(quaternion_xyzw, float)
        self._valid_message = True

    def _pack_content(self):
        return struct.pack(">7f", *self.position_mm, *self.quaternion_xyzw)

    def _unpack_content(self, content):
        n = len(content)
        if n not in (12, 24, 28):
            raise ValueError(f"a POSITION body has 12, 24 or 28 bytes; got {n}")
        v = struct.unpack(f">{n // 4}f", bytes(content))
        self.position_mm = np.array(v[:3], float)
        if n == 12:
            self.quaternion_xyzw = np.array([0.0, 0.0, 0.0, 1.0])
        else:
            q = list(v[3:7]) if n == 28 else [*v[3:6], float(np.sqrt(max(0.0, 1.0 - np.dot(v[3:6], v[3:6]))))]
            self.quaternion_xyzw = np.array(q, float)


_CLASSES = {
    "TRANSFORM": pyigtl.TransformMessage,
    "IMAGE": pyigtl.ImageMessage,
    "STRING": pyigtl.StringMessage,
    "POSITION": SpecPositionMessage,
    "STATUS": StatusMessage,
    "GET_STATUS": GetStatusMessage,
}


@dataclass(frozen=True)
class Header:
    """A parsed message header: version, type, device name, sender timestamp (ns), body size, CRC."""

    version: int
    type: str
    device: str
    t_sender_ns: int
    body_size: int
    crc: int


def _text(raw: bytes) -> str:
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace").rstrip(" \t\r\n")


def timestamp_ns(sec: int, frac: int) -> int:
    """The header timestamp ``sec + frac / 2^32`` in integer nanoseconds (0: the sender set none)."""
    return sec * 1_000_000_000 + ((frac * 1_000_000_000 + (1 << 31)) >> 32)


def parse_header(buf, offset: int = 0) -> Header:
    """Parse the 58-byte header at ``buf[offset:]``.

    Raises
    ------
    DataError
        The header version is not 1 or 2, or the body size is absurd (a stream out of step).
    """
    version, mtype, name, sec, frac, size, crc = _HEADER.unpack_from(buf, offset)
    if version not in (1, 2) or size > MAX_BODY_BYTES:
        raise DataError(
            f"not an OpenIGTLink header (version {version}, body {size} bytes, type {mtype[:12]!r}): the "
            "stream is out of step or the peer does not speak OpenIGTLink"
        )
    return Header(version, _text(mtype), _text(name), timestamp_ns(sec, frac), size, crc)


def _metadata_bytes(metadata: dict) -> tuple[bytes, bytes]:
    index, values = [struct.pack(">H", len(metadata))], []
    for key, value in metadata.items():
        k, v = str(key).encode("utf-8"), str(value).encode("utf-8")
        index.append(_META_ENTRY.pack(len(k), _IANA_ASCII if v.isascii() else 106, len(v)))
        values.append(k + v)
    return b"".join(index), b"".join(values)


def _name_bytes(text: str, size: int, what: str) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) > size:
        raise InputError(
            f"an OpenIGTLink {what} has at most {size} bytes; {text!r} has {len(raw)}: shorten it"
        )
    return raw


def check_device_name(name: str) -> str:
    """``name`` if it fits the header's 20-byte device name field, else an :class:`InputError`."""
    if not isinstance(name, str):
        raise InputError(f"an OpenIGTLink device name is a string; got {name!r}")
    _name_bytes(name, 20, "device name")
    return name


def pack(
    msg: MessageBase,
    *,
    header_version: int = 1,
    message_id: int = 0,
    metadata: dict | None = None,
    timestamp_s: float | None = None,
) -> bytes:
    """Serialise a pyigtl message: header, (v2: extended header,) content, (v2: metadata), with its CRC.

    Parameters
    ----------
    msg : pyigtl.MessageBase
        The content (its ``device_name`` names the device; its ``timestamp`` is used unless
        ``timestamp_s`` is given).
    header_version : {1, 2}
    message_id : int
        The v2 extended header's message ID (uint32).
    metadata : dict of str to str, optional
        v2 metadata (ignored by v1, which has none).
    timestamp_s : float, optional
        Sender time (s; UTC for PlusServer compatibility); 0 means "none".

    Returns
    -------
    bytes
    """
    if header_version not in (1, 2):
        raise InputError(f"header_version must be 1 or 2; got {header_version!r}")
    content = msg._pack_content()  # pyigtl's content encoder; its pack() would add crcmod's CRC
    if header_version == 2:
        meta_index, meta_values = _metadata_bytes(metadata or {})
        ext = _EXT.pack(_EXT.size, len(meta_index), len(meta_values), int(message_id) & 0xFFFFFFFF)
        body = b"".join((ext, content, meta_index, meta_values))
    else:
        body = content
    t = float(msg.timestamp if timestamp_s is None else timestamp_s)
    sec = int(t)
    frac = min(int(round((t - sec) * 2**32)), 2**32 - 1)
    header = _HEADER.pack(
        header_version,
        _name_bytes(msg.message_type, 12, "message type"),
        _name_bytes(msg.device_name, 20, "device name"),
        sec,
        frac,
        len(body),
        crc64(body),
    )
    return header + body


def decode(header: Header, body) -> MessageBase | None:
    """The pyigtl message of a received body (None for a type endolab does not read).

    Raises
    ------
    DataError
        The body does not match its type (too short, an unknown metadata encoding, a sub-volume image).
    """
    cls = _CLASSES.get(header.type)
    if cls is None:
        return None
    msg = cls()
    fields = {
        "header_version": header.version,
        "message_type": header.type,
        "device_name": header.device,
        "timestamp": header.t_sender_ns * 1e-9,
        "body_size": header.body_size,
    }
    try:
        msg.unpack(fields, body)
    except (struct.error, ValueError, TypeError, IndexError, NotImplementedError, UnicodeDecodeError) as exc:
        raise DataError(
            f"{header.type} message of {header.device!r} ({header.body_size} bytes) is damaged or "
            f"not supported: {exc}"
        ) from exc
    return msg


def plus_status(metadata: dict) -> str | None:
    """PlusServer's status of a TRANSFORM / POSITION message (``"OK"``, ``"MISSING"``, ...), or None."""
    status = metadata.get("TransformStatus")
    if status:
        status = status.strip().upper()
        return status[5:] if status.startswith("TOOL_") else status
    valid = metadata.get("TransformValid")
    if valid is not None:
        return "OK" if valid.strip().lower() in ("1", "true", "\x01") else "INVALID"
    return None


def transform_state(status: str | None, T: np.ndarray | None) -> str:
    """The endolab tool state (:data:`~endolab.io.tracking.TOOL_STATES`) of a PLUS status.

    ``OK`` is ``"OK"``; ``OUT_OF_VOLUME`` is ``"OOV"``; every other status is ``"MISSING"`` (PlusServer
    sends the identity for them). Without a status (header v1, or a sender that adds none), an exact
    identity matrix is ``"MISSING"`` (how PlusServer encodes an invalid transform for v1) and anything
    else ``"OK"``.
    """
    if status is None:
        return "MISSING" if T is not None and np.array_equal(T, _EYE) else "OK"
    if status == "OK":
        return "OK"
    return "OOV" if status == "OUT_OF_VOLUME" else "MISSING"


def close_socket(sock) -> None:
    """Shut a connected socket down (waking a thread blocked in ``recv``) and close it; idempotent."""
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()
