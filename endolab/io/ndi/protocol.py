"""The driver's codec for NDI's Combined API: commands out, replies in (spec sections A.2-A.11).

Pure functions on bytes and strings (no I/O), so they can be tested on recorded byte strings.

* :func:`encode_command` -- format-1 commands, ``CMD:params<CRC16><CR>``, upper case.
* :func:`check_ascii_reply` -- verify an ASCII reply's CRC, decode ``ERRORxx`` into a
  :class:`~endolab.errors.DeviceError` carrying the code and its documented meaning, and
  ``WARNINGxx`` into :class:`Reply.warning`.
* :func:`decode_tx` -- the ``TX`` grammar of section A.8 (options 0001, 0800, 1000).
* :func:`bx_length`, :func:`decode_bx_body`, :func:`parse_bx` -- the ``BX`` layout of section A.9.

Units and conventions: quaternions are scalar first ``(q0, qx, qy, qz)``, positions in mm, both in
the tracker (position sensor / field generator) frame, so a pose is ``T_tracker_tool``. Values are
returned exactly as received (TX fixed point decoded, BX float32 widened); normalisation is left to
the consumer (:func:`endolab.se3.from_quat_wxyz`).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from ...errors import DeviceError, InputError
from .crc import crc16

__all__ = [
    "ERROR_MEANINGS",
    "ERROR_ACTIONS",
    "WARNING_MEANINGS",
    "OPT_TRANSFORMS",
    "OPT_OUT_OF_VOLUME",
    "OPT_STRAYS",
    "SUPPORTED_REPLY_OPTIONS",
    "NdiLinkError",
    "ReplyCRCError",
    "FramingError",
    "ReplyTimeout",
    "LinkLost",
    "UnexpectedReset",
    "MonitorConnectionError",
    "Reply",
    "HandleRecord",
    "TrackingReply",
    "encode_command",
    "check_ascii_reply",
    "device_error",
    "decode_tx",
    "bx_length",
    "decode_bx_body",
    "parse_bx",
    "parse_hex",
    "port_status_flags",
    "BX_START",
]

#: Reply option bits of ``TX``/``BX`` that this driver requests and decodes.
OPT_TRANSFORMS = 0x0001
OPT_OUT_OF_VOLUME = 0x0800
OPT_STRAYS = 0x1000
SUPPORTED_REPLY_OPTIONS = OPT_TRANSFORMS | OPT_OUT_OF_VOLUME | OPT_STRAYS

#: Start sequence 0xA5C4 of a binary reply, as transmitted (little-endian).
BX_START = b"\xc4\xa5"

_HEX_DIGITS = "0123456789abcdefABCDEF"  # ``not field.strip(_HEX_DIGITS)``: every character is one of them

# Device error codes [AUR p.91-93; VEGA p.176-178] -> documented meaning.
ERROR_MEANINGS: dict[str, str] = {
    "01": "invalid command",
    "02": "command too long",
    "03": "command too short",
    "04": "invalid CRC calculated for command",
    "05": "time-out on command execution",
    "06": "unable to set up new communication parameters",
    "07": "incorrect number of parameters",
    "08": "invalid port handle selected",
    "09": "invalid mode or priority selected",
    "0A": "invalid LED selected",
    "0B": "invalid LED state selected",
    "0C": "command is invalid while in the current operating mode",
    "0D": "no tool is assigned to the selected port handle",
    "0E": "selected port handle not initialised",
    "0F": "selected port handle not enabled",
    "10": "system not initialised",
    "11": "unable to stop tracking",
    "12": "unable to start tracking",
    "13": "unable to initialise the port handle (tool SROM unreadable or unprogrammed)",
    "14": "invalid field generator / position sensor characterisation parameters",
    "15": "unable to initialise the system",
    "16": "unable to start diagnostic mode",
    "17": "unable to stop diagnostic mode",
    "19": "unable to read the firmware revision",
    "1A": "internal system error",
    "1E": "unable to read SROM device data",
    "1F": "unable to write SROM device data",
    "22": "enabled tools are not supported by the selected volume",
    "23": "command parameter out of range",
    "24": "unable to select the volume",
    "25": "unable to determine the supported features",
    "28": "too many tools enabled",
    "29": "main processor firmware corrupt",
    "2A": "no memory available for dynamic allocation",
    "2B": "requested port handle has not been allocated",
    "2C": "requested port handle has become unoccupied",
    "2D": "all port handles have been allocated",
    "2E": "incompatible firmware versions",
    "2F": "invalid port description",
    "30": "requested port already assigned a port handle",
    "31": "invalid input or output state",
    "32": "invalid operation for the device on this port handle",
    "33": "feature not available",
    "34": "user parameter does not exist",
    "35": "invalid value type",
    "36": "user parameter value out of range",
    "37": "user parameter array index out of range",
    "38": "user parameter size incorrect",
    "39": "permission denied (a Monitor connection cannot configure the device)",
    "3B": "file not found",
    "3C": "error writing to file",
    "3D": "error removing file",
    "40": "tool definition file error (CRC failed or file format invalid)",
    "41": "tool characteristics not supported",
    "42": "device not present",
    "C5": "8 data bits are required for binary replies",
    "F1": "too much environmental infrared",
    "F4": "unable to erase flash SROM",
    "F5": "unable to write flash SROM",
    "F6": "unable to read flash SROM",
}

# What the user (or the driver) should do about an error, where the spec's table says (A.11).
ERROR_ACTIONS: dict[str, str] = {
    "04": "line noise: the command is resent once",
    "05": "the device timed out: retry, then reset it with a serial BREAK",
    "06": "choose a baud rate from the device's capability table",
    "08": "re-enumerate the port handles (PHSR)",
    "09": "use priority S, D or B; B only for button boxes",
    "0C": "stop tracking (TSTOP) or re-initialise (INIT) first",
    "0D": "check that the tool is plugged in and its .rom file was written (PVWR)",
    "0E": "initialise the handle (PINIT) first",
    "0F": "enable the handle (PENA) first",
    "10": "send INIT after a reset",
    "13": "write the tool's .rom file with PVWR before PINIT",
    "2D": "free stale handles (PHF) first",
    "2E": "update the firmware of the system's components",
    "39": (
        "another host holds the device's Master connection (e.g. NDI Track, PLUS or a second endolab "
        "process); close that connection, then connect again"
    ),
    "40": "check the .rom file (it must start with 'NDI' and pass its checksum)",
    "C5": "set 8 data bits with COMM (second character 0)",
}

WARNING_MEANINGS: dict[str, str] = {
    "01": "non-fatal tool error (e.g. a burnt-out marker)",
    "02": "tool geometry is not unique with respect to another enabled tool",
    "03": "tool geometry is not unique among the enabled tools",
    "04": "tool geometry violates the unique-geometry rules",
    "05": "default marker wavelength chosen",
    "06": "a Monitor connection issued INIT while tracking or with tools loaded",
}


# --------------------------------------------------------------------------------------------------
# host-side link errors (the device did not report these: the bytes were wrong or absent)


class NdiLinkError(DeviceError):
    """The link to an NDI device produced no usable reply (base class of the host-side errors)."""


class ReplyCRCError(NdiLinkError):
    """A reply failed its CRC16 check (line noise, dropped bytes or a corrupted length)."""


class FramingError(NdiLinkError):
    """A reply passed its CRC but does not follow the grammar of the command's reply."""


class ReplyTimeout(NdiLinkError):
    """No complete reply arrived before the deadline."""


class LinkLost(NdiLinkError):
    """The serial port or socket failed (device unplugged, connection closed)."""


class UnexpectedReset(NdiLinkError):
    """The device announced a reset (``RESET``) it was not asked for: its state is lost."""


class MonitorConnectionError(DeviceError):
    """``ERROR39``: this connection is a Vega *Monitor*; another host is Master (spec A.4, A.11).

    Retrying or reconnecting cannot help while the other host stays connected, so the driver raises
    this at once and never opens a second connection of its own.
    """


# --------------------------------------------------------------------------------------------------
# records


@dataclass(frozen=True)
class Reply:
    """A checked ASCII reply: its text without CRC and ``<CR>``, and a warning code if one came."""

    text: str
    warning: str | None = None


@dataclass(frozen=True, slots=True)
class HandleRecord:
    """One port handle's record in a ``TX`` or ``BX`` reply.

    Attributes
    ----------
    handle : int
        Port handle (1-255).
    state : str
        ``"OK"``, ``"OOV"`` (transform reported under option 0800 with port-status bit 6 or 7 set),
        ``"MISSING"``, ``"DISABLED"`` or ``"UNOCCUPIED"``.
    q_wxyz : tuple of 4 float or None
        Rotation of ``T_tracker_tool`` as received, scalar first; None without a transform.
    t_mm : tuple of 3 float or None
        Tool origin in the tracker frame (mm); None without a transform.
    error : float
        Polaris: marker-fit RMS (mm); Aurora: unitless indicator; NaN without a transform.
    port_status : int or None
        32-bit port status (section A.10); None for DISABLED/UNOCCUPIED records.
    frame : int or None
        The device's frame number of this tool's data (per tool); None for DISABLED/UNOCCUPIED.
    """

    handle: int
    state: str
    q_wxyz: tuple | None
    t_mm: tuple | None
    error: float
    port_status: int | None
    frame: int | None


@dataclass(frozen=True, slots=True)
class TrackingReply:
    """A decoded ``TX`` or ``BX`` reply: handle records in reply order, system status, stray count."""

    kind: str
    handles: tuple
    system_status: int
    n_strays: int = 0


def port_status_flags(port_status: int) -> list[str]:
    """Names of the set bits of a port status word that matter for tracking (section A.10)."""
    names = {
        0: "occupied",
        4: "initialised",
        5: "enabled",
        6: "out_of_volume",
        7: "partially_out_of_volume",
        8: "broken_sensor_or_algorithm_limit",
        9: "ir_interference",
        12: "processing_exception",
    }
    return [n for b, n in names.items() if port_status >> b & 1]


# --------------------------------------------------------------------------------------------------
# commands and ASCII replies


def encode_command(name: str, params: str = "") -> bytes:
    """A format-1 command: ``NAME:params`` + CRC16 (4 upper-case hex) + ``<CR>``.

    >>> encode_command("INIT")
    b'INIT:E3A5\\r'
    """
    if not name.isalnum():
        raise InputError(f"name must be an NDI command name of letters and digits; got {name!r}")
    body = f"{name.upper()}:{params}".encode("ascii")
    return body + b"%04X\r" % crc16(body)


def device_error(code: str, command: str) -> DeviceError:
    """The :class:`DeviceError` for ``ERROR<code>`` in reply to ``command``."""
    code = code.upper()
    meaning = ERROR_MEANINGS.get(code, "undocumented error code")
    action = ERROR_ACTIONS.get(code)
    msg = f"NDI device answered {command or 'a command'} with ERROR{code}: {meaning}"
    cls = MonitorConnectionError if code == "39" else DeviceError
    return cls(msg + (f"; {action}" if action else ""), code=code, meaning=meaning)


def check_ascii_reply(raw: bytes, command: str = "") -> Reply:
    """Verify and decode one ASCII reply ``<text><CRC16><CR>``.

    The CRC must be four hex digits (either case; no sign, space or underscore, which ``int`` would
    let through) equal to the CRC16 of the text.

    Parameters
    ----------
    raw : bytes
        The complete reply including the CRC and the final ``<CR>``.
    command : str
        The command it answers (quoted in error messages).

    Returns
    -------
    Reply

    Raises
    ------
    FramingError
        The reply is shorter than a CRC and ``<CR>``, or does not end in ``<CR>``.
    ReplyCRCError
        The CRC does not match (compared case-insensitively) or is not four hex digits.
    DeviceError
        The device answered ``ERRORxx``; ``code`` and ``meaning`` are set.
    UnexpectedReset
        The reply is ``RESET`` but ``command`` was not a reset.
    """
    if len(raw) < 5 or raw[-1:] != b"\r":
        raise FramingError(f"reply to {command or 'a command'} is too short or lacks <CR>: {raw[:40]!r}")
    text_b, crc_b = raw[:-5], raw[-5:-1]
    ok = not crc_b.strip(_HEX_DIGITS.encode()) and int(crc_b, 16) == crc16(text_b)
    if not ok:
        raise ReplyCRCError(f"reply to {command or 'a command'} failed its CRC16 check: {raw[:40]!r}")
    text = text_b.decode("ascii", errors="replace")
    if text.startswith("ERROR") and len(text) == 7:
        raise device_error(text[5:7], command)
    if text == "RESET" and not command.upper().startswith(("RESET", "BREAK")):
        raise UnexpectedReset(f"NDI device reset itself while answering {command or 'a command'}")
    if text.startswith("WARNING") and len(text) == 9:
        return Reply(text, warning=text[7:9].upper())
    return Reply(text)


# --------------------------------------------------------------------------------------------------
# TX


def _check_options(options: int, kind: str) -> None:
    if not options & OPT_TRANSFORMS or options & ~SUPPORTED_REPLY_OPTIONS:
        raise InputError(
            f"{kind} reply options must include 0001 and may add 0800 and 1000; got {options:04X} "
            "(options 0002, 0004, 0008 are not decoded by this driver)"
        )


def parse_hex(field: str, what: str) -> int:
    """The value of a reply's hex field: ASCII hex digits only, of either case.

    Python's ``int(field, 16)`` also takes a sign, surrounding spaces, underscores between digits and
    non-ASCII digits; none of them is NDI's, so each is refused here.

    Parameters
    ----------
    field : str
        The field's characters (its width is the caller's to check).
    what : str
        What the field is, for the message (``"PHSR reply: handle count"``).

    Raises
    ------
    FramingError
        ``field`` is empty or holds a character that is not a hex digit.
    """
    if not field or field.strip(_HEX_DIGITS):
        raise FramingError(f"{what}: expected hex digits, got {field!r}")
    return int(field, 16)


def _fixed(text: str, pos: int, width: int, scale: float) -> float:
    field = text[pos : pos + width]
    digits = field[1:]
    if len(field) != width or field[0] not in "+-" or not (digits.isascii() and digits.isdigit()):
        raise FramingError(f"TX reply: expected a signed {width - 1}-digit field at {pos}, got {field!r}")
    return int(field) / scale


def _hex(text: str, pos: int, width: int) -> int:
    field = text[pos : pos + width]
    if len(field) != width or field.strip(_HEX_DIGITS):
        raise FramingError(f"TX reply: expected {width} hex digits at {pos}, got {field!r}")
    return int(field, 16)


def _expect_lf(text: str, pos: int) -> int:
    if text[pos : pos + 1] != "\n":
        raise FramingError(f"TX reply: expected <LF> at {pos}, got {text[pos : pos + 8]!r}")
    return pos + 1


def _state(port_status: int) -> str:
    return "OOV" if port_status & 0xC0 else "OK"


def _tx_handle(text: str, pos: int, ph: int) -> tuple[HandleRecord, int]:
    if text.startswith("DISABLED", pos):
        return HandleRecord(ph, "DISABLED", None, None, math.nan, None, None), _expect_lf(text, pos + 8)
    if text.startswith("UNOCCUPIED", pos):
        end = text.find("\n", pos)
        if end < 0:
            raise FramingError("TX reply: UNOCCUPIED record without <LF>")
        return HandleRecord(ph, "UNOCCUPIED", None, None, math.nan, None, None), end + 1
    if text.startswith("MISSING", pos):
        pstat, frame = _hex(text, pos + 7, 8), _hex(text, pos + 15, 8)
        return HandleRecord(ph, "MISSING", None, None, math.nan, pstat, frame), _expect_lf(text, pos + 23)
    q = tuple(_fixed(text, pos + 6 * i, 6, 1e4) for i in range(4))
    t = tuple(_fixed(text, pos + 24 + 7 * i, 7, 1e2) for i in range(3))
    err = _fixed(text, pos + 45, 6, 1e4)
    pstat, frame = _hex(text, pos + 51, 8), _hex(text, pos + 59, 8)
    return HandleRecord(ph, _state(pstat), q, t, err, pstat, frame), _expect_lf(text, pos + 67)


def _tx_strays(text: str, pos: int) -> tuple[int, int]:
    """The stray-marker section of option 1000: its count and the position after it (fields checked)."""
    n = _hex(text, pos, 2)
    pos += 2
    n_oov = math.ceil(n / 4)
    if n_oov:
        _hex(text, pos, n_oov)
    pos += n_oov
    for i in range(3 * n):
        _fixed(text, pos + 7 * i, 7, 1e2)
    return n, pos + 21 * n


def decode_tx(text: str, options: int = OPT_TRANSFORMS) -> TrackingReply:
    """Decode the text of a ``TX`` reply (CRC already checked) strictly left to right.

    Parameters
    ----------
    text : str
        Reply without CRC and ``<CR>``, e.g. ``"0101DISABLED\\n0000"``.
    options : int
        The reply options of the ``TX`` command (0001, optionally | 0800 | 1000).

    Returns
    -------
    TrackingReply

    Raises
    ------
    FramingError
        Any field of the wrong width or kind, a missing ``<LF>``, or leftover characters.
    """
    _check_options(options, "TX")
    n = _hex(text, 0, 2)
    pos, records = 2, []
    for _ in range(n):
        ph = _hex(text, pos, 2)
        rec, pos = _tx_handle(text, pos + 2, ph)
        records.append(rec)
    n_strays = 0
    if options & OPT_STRAYS:
        n_strays, pos = _tx_strays(text, pos)
    sys_status = _hex(text, pos, 4)
    if pos + 4 != len(text):
        raise FramingError(
            f"TX reply has {len(text) - pos - 4} unexpected character(s) after the system status"
        )
    return TrackingReply("TX", tuple(records), sys_status, n_strays)


# --------------------------------------------------------------------------------------------------
# BX

_HDR = struct.Struct("<2sHH")
_VALID = struct.Struct("<8fII")
_MISS = struct.Struct("<II")
_U16 = struct.Struct("<H")


def bx_length(header: bytes) -> int:
    """Body length ``L`` from the 6 header bytes ``C4 A5 <L> <header CRC>``, after checking them.

    Raises
    ------
    FramingError
        Fewer than 6 bytes, or the start sequence is not ``C4 A5``.
    ReplyCRCError
        The header CRC fails (the length must then not be trusted).
    """
    if len(header) < _HDR.size:
        raise FramingError(f"BX reply of {len(header)} bytes is shorter than its 6-byte header")
    start, length, hcrc = _HDR.unpack_from(header)
    if start != BX_START:
        raise FramingError(f"BX reply does not start with C4 A5: {bytes(header[:6]).hex(' ')}")
    if crc16(header[:4]) != hcrc:
        raise ReplyCRCError(f"BX header CRC check failed: {bytes(header[:6]).hex(' ')}")
    return length


def decode_bx_body(body: bytes | memoryview, options: int = OPT_TRANSFORMS) -> TrackingReply:
    """Decode a ``BX`` body: the ``L`` bytes between header CRC and body CRC (CRC already checked).

    Per-handle lengths follow from the status byte (01 valid, 02 missing, 04 disabled) and the
    options; after the handles (and strays, option 1000) exactly 2 bytes must remain.

    Raises
    ------
    FramingError
        The body is empty or shorter than its records need, a status byte is unknown, or bytes are
        left over after the system status.
    """
    pos, records = 1, []
    try:
        n = body[0]
        for _ in range(n):
            ph, st = body[pos], body[pos + 1]
            pos += 2
            if st == 1:
                q0, qx, qy, qz, tx, ty, tz, err, pstat, frame = _VALID.unpack_from(body, pos)
                pos += 40
                records.append(
                    HandleRecord(
                        ph, "OOV" if pstat & 0xC0 else "OK", (q0, qx, qy, qz), (tx, ty, tz), err, pstat, frame
                    )
                )
            elif st == 2:
                pstat, frame = _MISS.unpack_from(body, pos)
                pos += 8
                records.append(HandleRecord(ph, "MISSING", None, None, math.nan, pstat, frame))
            elif st == 4:
                records.append(HandleRecord(ph, "DISABLED", None, None, math.nan, None, None))
            else:
                raise FramingError(f"BX reply: handle {ph:02X} has unknown status byte {st:02X}")
        n_strays = 0
        if options & OPT_STRAYS:
            n_strays = body[pos]
            pos += 1 + math.ceil(n_strays / 8) + 12 * n_strays
        (sys_status,) = _U16.unpack_from(body, pos)
    except (IndexError, struct.error):
        raise FramingError(f"BX reply body of {len(body)} bytes is shorter than its records need") from None
    if pos + 2 != len(body):
        raise FramingError(f"BX reply body has {len(body) - pos - 2} extra byte(s) after its system status")
    return TrackingReply("BX", tuple(records), sys_status, n_strays)


def parse_bx(frame: bytes, options: int = OPT_TRANSFORMS) -> TrackingReply:
    """Check and decode a complete ``BX`` reply (header, body and both CRCs).

    Parameters
    ----------
    frame : bytes
        ``L + 8`` bytes: ``C4 A5``, length, header CRC, body, body CRC.
    options : int
        The reply options of the ``BX`` command.

    Raises
    ------
    FramingError
        A reply of the wrong length or layout (also one shorter than its header).
    ReplyCRCError
        The header or the body fails its CRC.
    """
    _check_options(options, "BX")
    length = bx_length(frame)
    if len(frame) != length + 8:
        raise FramingError(f"BX reply has {len(frame)} bytes; its header announces {length + 8}")
    body = memoryview(frame)[6 : 6 + length]
    if crc16(body) != _U16.unpack_from(frame, 6 + length)[0]:
        raise ReplyCRCError("BX body CRC check failed")
    return decode_bx_body(body, options)
