"""The emulator's own codec: CRC16, command parsing, reply rendering, ``.rom`` files.

Written from the spec (sections A.3, A.8, A.9, A.7) independently of the driver's codec: the CRC is
the spec's bit-serial reference routine, numbers are rendered with ``%+06d`` / ``%+07d`` fixed-width
formats, binary replies with :mod:`struct`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

__all__ = [
    "crc16_ref",
    "ascii_reply",
    "parse_command",
    "Command",
    "EmuRecord",
    "render_tx",
    "render_bx",
    "make_rom",
    "parse_rom",
    "RomInfo",
    "ROM_SIZE",
]

ROM_SIZE = 752


def crc16_ref(data: bytes, crc: int = 0) -> int:
    """CRC-16/ARC, bit by bit, exactly as the spec's reference routine (section A.3)."""
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def ascii_reply(text: str) -> bytes:
    """``text`` + CRC16 as 4 upper-case hex digits + ``<CR>``.

    ``text`` is ASCII except in an ``ECHO`` of bytes that are not (one character per byte, Latin-1,
    as :func:`parse_command` read them): the device sends back the bytes it received.
    """
    raw = text.encode("latin-1")
    return raw + ("%04X" % crc16_ref(raw)).encode() + b"\r"


@dataclass(frozen=True)
class Command:
    """A received command line: upper-case name, parameter string, format (1 with CRC, 2 without,
    0 for a line that is neither: its name is followed by a character other than ``:`` or a space)."""

    name: str
    params: str
    fmt: int
    crc_ok: bool


def parse_command(line: bytes) -> Command:
    """Parse one command line (without its ``<CR>``), per spec B.5 step 1.

    The name is the leading ASCII letters and digits; the parameters keep every byte (one character
    per byte, Latin-1), so a byte that is not ASCII reaches the command's own checks.
    """
    text = line.decode("latin-1")
    i = 0
    while i < len(text) and text[i].isascii() and text[i].isalnum():
        i += 1
    name = text[:i].upper()
    rest = text[i:]
    if rest.startswith(":"):
        body, crc = line[:-4], text[-4:]
        ok = (
            len(rest) >= 5
            and all(c in "0123456789abcdefABCDEF" for c in crc)
            and int(crc, 16) == crc16_ref(body)
        )
        return Command(name, rest[1:-4] if len(rest) >= 5 else "", 1, ok)
    if rest and not rest.startswith(" "):  # the name runs into a character that is not ':' or ' '
        return Command(name, rest, 0, False)
    return Command(name, rest[1:], 2, True)


@dataclass(frozen=True)
class EmuRecord:
    """What the device reports for one handle: ``kind`` is ``valid``, ``missing`` or ``disabled``."""

    handle: int
    kind: str
    q_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)
    t_mm: tuple = (0.0, 0.0, 0.0)
    error: float = 0.0
    port_status: int = 0x31
    frame: int = 0


def _signed(value: float, scale: float, digits: int) -> str:
    n = int(round(value * scale))
    lim = 10**digits - 1
    n = max(-lim, min(lim, n))
    return ("%+0" + str(digits + 1) + "d") % n


def render_tx(records, sys_status: int, *, n_strays: int = 0, with_strays: bool = False) -> str:
    """The text of a ``TX`` reply (options 0001 [+0800] [+1000]); CRC and ``<CR>`` not included."""
    parts = ["%02X" % len(records)]
    for r in records:
        parts.append("%02X" % r.handle)
        if r.kind == "disabled":
            parts.append("DISABLED")
        elif r.kind == "missing":
            parts.append("MISSING%08X%08X" % (r.port_status, r.frame))
        else:
            parts.append("".join(_signed(v, 1e4, 5) for v in r.q_wxyz))
            parts.append("".join(_signed(v, 1e2, 6) for v in r.t_mm))
            parts.append(_signed(r.error, 1e4, 5) + "%08X%08X" % (r.port_status, r.frame))
        parts.append("\n")
    if with_strays:
        parts.append("%02X" % n_strays + "0" * math.ceil(n_strays / 4) + "+000000+000000+000000" * n_strays)
    parts.append("%04X" % sys_status)
    return "".join(parts)


def render_bx(records, sys_status: int, *, with_strays: bool = False) -> bytes:
    """A complete ``BX`` reply: header, header CRC, body, body CRC (options 0001 [+0800] [+1000])."""
    body = bytearray([len(records)])
    for r in records:
        if r.kind == "disabled":
            body += bytes([r.handle, 0x04])
        elif r.kind == "missing":
            body += bytes([r.handle, 0x02]) + struct.pack("<II", r.port_status, r.frame)
        else:
            body += bytes([r.handle, 0x01])
            body += struct.pack("<4f3ffII", *r.q_wxyz, *r.t_mm, r.error, r.port_status, r.frame)
    if with_strays:
        body += b"\x00"
    body += struct.pack("<H", sys_status)
    head = b"\xc4\xa5" + struct.pack("<H", len(body))
    return head + struct.pack("<H", crc16_ref(head)) + bytes(body) + struct.pack("<H", crc16_ref(bytes(body)))


# --------------------------------------------------------------------------------------------------
# .rom files (layout from the spec, section A.7)


@dataclass(frozen=True)
class RomInfo:
    """What the emulator reads from a tool definition file."""

    part_number: str
    manufacturer: str
    p_tool_markers: np.ndarray  # (K, 3) mm
    checksum_ok: bool


def make_rom(
    p_tool_markers,
    *,
    part_number: str = "ENDOLAB-0001",
    manufacturer: str = "ENDOLAB",
    normal=(0.0, 0.0, 1.0),
    max_angle_deg: int = 90,
    min_markers: int = 3,
) -> bytes:
    """A 752-byte ``.rom`` for a passive tool with marker positions (K, 3) (mm), K in 3..20."""
    P = np.asarray(p_tool_markers, float).reshape(-1, 3)
    if not 3 <= len(P) <= 20:
        raise ValueError(f"p_tool_markers must hold 3..20 markers; got {len(P)}")
    rom = bytearray(ROM_SIZE)
    rom[0:3] = b"NDI"
    rom[24] = max_angle_deg
    rom[28] = len(P)
    rom[32] = min_markers
    struct.pack_into("<f", rom, 36, 0.5)
    for i, (p, n) in enumerate(zip(P, np.tile(normal, (len(P), 1)), strict=True)):
        struct.pack_into("<3f", rom, 72 + 12 * i, *p)
        struct.pack_into("<3f", rom, 312 + 12 * i, *n)
    rom[580:592] = manufacturer.encode()[:12].ljust(12, b" ")
    rom[592:612] = part_number.encode()[:20].ljust(20, b" ")
    rom[655] = 41
    struct.pack_into("<H", rom, 4, sum(rom[6:]) & 0xFFFF)
    return bytes(rom)


def parse_rom(rom: bytes) -> RomInfo:
    """Read a ``.rom`` (any length >= 752; PVWR pads to 64-byte chunks)."""
    rom = bytes(rom)
    if len(rom) < ROM_SIZE or rom[:3] != b"NDI":
        return RomInfo("", "", np.zeros((0, 3)), False)
    ok = struct.unpack_from("<H", rom, 4)[0] == sum(rom[6:ROM_SIZE]) & 0xFFFF
    k = min(rom[28], 20)
    P = np.array(struct.unpack_from(f"<{3 * k}f", rom, 72), float).reshape(k, 3)
    return RomInfo(
        rom[592:612].decode(errors="replace").strip(" \0"),
        rom[580:592].decode(errors="replace").strip(" \0"),
        P,
        ok,
    )
