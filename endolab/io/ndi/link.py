"""Byte stream to NDI replies: the only place the driver reads and writes a port.

:class:`Link` wraps any pyserial port object (``serial.serial_for_url`` of a device path, a pty, or
``socket://host:8765`` for a Vega). TCP is a byte stream, so replies may arrive fragmented or
coalesced; the link keeps its own buffer and never assumes one read is one reply.

With a ``transcript`` the link appends every byte it writes and reads to a JSON-lines file in the
emulator's transcript schema (spec B.10): ``{"t_ns": <monotonic>, "vt": null, "dir": "h2d"|"d2h",
"b64": "..."}``, so a session on hardware can be replayed or diffed against the emulator's log.
"""

from __future__ import annotations

import base64
import io
import itertools
import json
import select
import time
from dataclasses import dataclass

import serial

from ...errors import DeviceError
from .crc import crc16
from .protocol import (
    BX_START,
    FramingError,
    LinkLost,
    ReplyCRCError,
    ReplyTimeout,
    bx_length,
    check_ascii_reply,
)

__all__ = ["Link", "LinkStats", "Transcript", "read_transcript", "summarize_transcript", "PORT_ERRORS"]

try:  # pyserial lets termios errors of a vanished POSIX port escape (tcdrain, tcsetattr)
    from termios import error as _TermiosError
except ImportError:  # Windows
    _TermiosError = OSError

#: What a failing port raises: mapped to :class:`~endolab.io.ndi.protocol.LinkLost`.
PORT_ERRORS = (serial.SerialException, OSError, _TermiosError)

# Longest reply the link accepts before declaring the stream out of sync (a TX reply of many tools
# and strays is a few kB; a BX header can announce up to 65 535 bytes).
_MAX_ASCII = 16384
_POLL_S = 0.02  # longest single wait for bytes; deadlines are enforced by the link
_CHUNK = 65536  # bytes asked for per read: a whole reply (or several) per system call


@dataclass
class LinkStats:
    """Counters of what the link saw and survived (they only grow).

    ``dropped_frames``: device frames (per tool) whose frame number no reply carried, including
    those missed while the driver recovered (reconnect, re-enumeration), which are also counted in
    ``recovery_gap_frames``. ``uncounted_gaps``: recoveries after which the frame counter did not
    continue (the device restarted it), so the frames missed could not be counted. ``replugs``:
    reconnects that found the device under a new device node.
    """

    bytes_in: int = 0
    bytes_out: int = 0
    crc_errors: int = 0
    framing_errors: int = 0
    timeouts: int = 0
    garbage_bytes: int = 0
    resyncs: int = 0
    reconnects: int = 0
    breaks: int = 0
    dropped_frames: int = 0
    duplicate_frames: int = 0
    warnings: int = 0
    replugs: int = 0
    recovery_gap_frames: int = 0
    uncounted_gaps: int = 0


class Transcript:
    """An append-only JSON-lines log of wire bytes (module docstring); line-buffered, one line per chunk."""

    def __init__(self, path):
        self.path = path
        self._fh = open(path, "a", buffering=1)

    def log(self, direction: str, data: bytes) -> None:
        if data:
            rec = {
                "t_ns": time.monotonic_ns(),
                "vt": None,
                "dir": direction,
                "b64": base64.b64encode(data).decode(),
            }
            self._fh.write(json.dumps(rec) + "\n")

    def close(self) -> None:
        self._fh.close()


def _fileno(port) -> int | None:
    """The port's file descriptor if it has one that select() can wait on (POSIX serial, socket://)."""
    try:
        fd = port.fileno()
    except (AttributeError, io.UnsupportedOperation, OSError, ValueError, serial.SerialException):
        return None
    return fd if isinstance(fd, int) and fd >= 0 else None


def read_transcript(path) -> list[dict]:
    """The records of a wire transcript, oldest first, each with its bytes decoded (key ``data``).

    A torn last line (the writer was killed) is dropped, as session readers do; so is any other line
    that is not a record (:func:`summarize_transcript` counts those as damaged).
    """
    return _transcript_records(path)[0]


def _transcript_records(path) -> tuple[list[dict], int]:
    """``(records, damaged)``: the decodable records, and how many other lines there were (a torn
    last line, one without its newline, is not counted: the writer was stopped mid-line)."""
    out, damaged = [], 0
    with open(path, "rb") as fh:
        lines = fh.read().split(b"\n")
    torn = lines.pop()  # after the last newline: empty, or a line the writer did not finish
    for line in lines:
        rec = _record(line)
        if rec is None:
            damaged += bool(line.strip())
        else:
            out.append(rec)
    rec = _record(torn) if torn.strip() else None
    if rec is not None:
        out.append(rec)
    return out, damaged


def _record(line: bytes) -> dict | None:
    """One transcript line as a record with its bytes (``data``), or None if it is not one."""
    try:
        rec = json.loads(line)
        if not (isinstance(rec, dict) and isinstance(rec.get("t_ns"), int) and isinstance(rec["b64"], str)):
            return None
        rec["data"] = base64.b64decode(rec["b64"], validate=True)
    except (ValueError, KeyError, TypeError):
        return None
    return rec


def _command_ok(line: bytes) -> bool:
    """Whether a host-to-device line is a command: ASCII, a name, and (format 1) a matching CRC."""
    if not line.isascii() or not line[:1].isalnum():
        return False
    name = bytes(itertools.takewhile(lambda c: chr(c).isalnum(), line))
    rest = line[len(name) :]
    if not rest.startswith(b":"):
        return rest[:1] in (b"", b" ")  # format 2: no CRC
    crc = rest[-4:]
    return len(rest) >= 5 and not crc.strip(b"0123456789abcdefABCDEF") and int(crc, 16) == crc16(line[:-4])


def summarize_transcript(path) -> dict:
    """What a wire transcript holds: bytes each way, commands by name, replies by kind.

    Host-to-device bytes are split into ``<CR>``-terminated commands (named by their leading
    letters and digits); lines that are not commands (a byte that is not ASCII, no name, a format-1
    CRC that fails) are counted as ``bad_commands``. Device-to-host bytes are framed as the driver
    frames them (binary ``C4 A5`` replies by their length, ASCII ones up to ``<CR>``, CRCs checked);
    replies are counted as ``binary``, ``OKAY``, ``ERRORxx``, ``WARNINGxx``, ``RESET`` or ``data``,
    bytes that do not frame as ``unframed_bytes``, replies whose CRC fails as ``bad_crc``. Lines of
    the file that are not records are counted as ``damaged_records``. Damage of any kind is counted,
    never raised.
    """
    recs, damaged_records = _transcript_records(path)
    h2d = b"".join(r["data"] for r in recs if r.get("dir") == "h2d")
    d2h = b"".join(r["data"] for r in recs if r.get("dir") == "d2h")
    commands: dict[str, int] = {}
    bad_commands = 0
    for line in h2d.split(b"\r"):
        if not line:
            continue
        bad_commands += not _command_ok(line)
        name = bytes(itertools.takewhile(lambda c: c < 128 and chr(c).isalnum(), line)).decode().upper()
        if name:
            commands[name] = commands.get(name, 0) + 1
    replies: dict[str, int] = {}
    unframed = bad_crc = i = 0
    while i < len(d2h):
        if d2h[i : i + 2] == BX_START and len(d2h) - i >= 6:
            try:
                n = bx_length(d2h[i : i + 6]) + 8
            except (ReplyCRCError, FramingError):
                n = 0
            if n and len(d2h) - i >= n:
                ok = crc16(d2h[i + 6 : i + n - 2]) == int.from_bytes(d2h[i + n - 2 : i + n], "little")
                kind = "binary" if ok else None
                bad_crc += not ok
                i += n
                if kind:
                    replies[kind] = replies.get(kind, 0) + 1
                continue
        j = d2h.find(b"\r", i)
        if j < 0:
            unframed += len(d2h) - i
            break
        raw = d2h[i : j + 1]
        i = j + 1
        try:
            text = check_ascii_reply(raw, "RESET").text  # "RESET": a reset reply is data here
            kind = "OKAY" if text == "OKAY" else "RESET" if text == "RESET" else "data"
            if text.startswith("WARNING"):
                kind = text[:9]
        except ReplyCRCError:
            bad_crc += 1
            continue
        except FramingError:
            unframed += len(raw)
            continue
        except DeviceError as exc:  # ERRORxx
            kind = f"ERROR{exc.code}"
        replies[kind] = replies.get(kind, 0) + 1
    return {
        "records": len(recs),
        "bytes_h2d": len(h2d),
        "bytes_d2h": len(d2h),
        "commands": dict(sorted(commands.items(), key=lambda kv: -kv[1])),
        "replies": dict(sorted(replies.items(), key=lambda kv: -kv[1])),
        "bad_crc": bad_crc,
        "unframed_bytes": unframed,
        "bad_commands": bad_commands,
        "damaged_records": damaged_records,
        "t_first_ns": recs[0]["t_ns"] if recs else None,
        "t_last_ns": recs[-1]["t_ns"] if recs else None,
    }


class Link:
    """A buffered reply reader over a pyserial port.

    Parameters
    ----------
    port : serial.SerialBase
        An open pyserial port (its ``timeout`` is set to a short poll interval).
    stats : LinkStats, optional
    transcript : Transcript, optional
        Where to log every byte in and out.
    """

    def __init__(self, port, stats: LinkStats | None = None, transcript: Transcript | None = None):
        self.port = port
        self.stats = stats if stats is not None else LinkStats()
        self.transcript = transcript
        self.buf = bytearray()
        self._fd = _fileno(port)
        # With a file descriptor the link waits in select() itself and reads whatever has arrived
        # in one call (the port is non-blocking): pyserial's socket:// ``in_waiting`` only says
        # "at least one byte", so sizing reads by it costs one system-call round per byte.
        port.timeout = 0 if self._fd is not None else _POLL_S

    def _got(self, chunk: bytes) -> None:
        self.stats.bytes_in += len(chunk)
        if self.transcript is not None:
            self.transcript.log("d2h", chunk)

    # ---- raw I/O ------------------------------------------------------------------------------------

    def write(self, data: bytes) -> None:
        """Write ``data`` completely; :class:`LinkLost` if the port fails."""
        try:
            self.port.write(data)
            self.port.flush()
        except PORT_ERRORS as exc:
            raise LinkLost(f"writing to the NDI device failed ({exc}); check the cable") from exc
        self.stats.bytes_out += len(data)
        if self.transcript is not None:
            self.transcript.log("h2d", data)

    def _fill(self, deadline: float) -> None:
        now = time.monotonic()
        if now > deadline:
            self.stats.timeouts += 1
            raise ReplyTimeout("no complete reply from the NDI device before the deadline")
        try:
            if self._fd is not None:
                ready = select.select([self._fd], [], [], min(_POLL_S, max(deadline - now, 0.0)))[0]
                chunk = self.port.read(_CHUNK) if ready else b""
            else:
                n = self.port.in_waiting
                if n:
                    chunk = self.port.read(n)
                else:  # wait for the first byte, then take what came with it: one wake-up per reply
                    chunk = self.port.read(1)
                    if chunk and self.port.in_waiting:
                        chunk += self.port.read(self.port.in_waiting)
        except (*PORT_ERRORS, TypeError, ValueError) as exc:
            raise LinkLost(f"reading from the NDI device failed ({exc}); check the cable") from exc
        self._got(chunk)
        self.buf += chunk

    def _available(self) -> bytes:
        """Every byte that has already arrived, without waiting."""
        if self._fd is None:
            n = self.port.in_waiting
            return self.port.read(n) if n else b""
        out = bytearray()
        while select.select([self._fd], [], [], 0)[0]:
            chunk = self.port.read(_CHUNK)
            if not chunk:
                break
            out += chunk
        return bytes(out)

    def discard_pending(self) -> int:
        """Drop bytes already received but not asked for (a late or duplicated reply); return the count."""
        try:
            late = self._available()
        except (*PORT_ERRORS, ValueError) as exc:
            raise LinkLost(f"reading from the NDI device failed ({exc})") from exc
        self._got(late)
        dropped = len(self.buf) + len(late)
        self.buf.clear()
        self.stats.garbage_bytes += dropped
        return dropped

    def drain(self, quiet_s: float = 0.02, max_s: float = 1.0) -> int:
        """Discard buffered and arriving bytes until the line is quiet for ``quiet_s``; return the count."""
        dropped = len(self.buf)
        self.buf.clear()
        end = time.monotonic() + max_s
        last = time.monotonic()
        while time.monotonic() < end and time.monotonic() - last < quiet_s:
            try:
                chunk = self._available()
            except (*PORT_ERRORS, ValueError) as exc:
                raise LinkLost(f"reading from the NDI device failed ({exc})") from exc
            if chunk:
                self._got(chunk)
                dropped += len(chunk)
                last = time.monotonic()
            else:
                time.sleep(quiet_s / 4)
        self.stats.garbage_bytes += dropped
        return dropped

    # ---- replies ------------------------------------------------------------------------------------

    def read_echo(self, nonce: str, deadline: float) -> int:
        """Discard everything up to the checked ``ECHO`` reply ``<nonce><CRC16><CR>``; return bytes skipped.

        The reply is searched for anywhere in the stream, so it is found even when it arrives in one
        read with a late reply before it (TCP coalescing) or glued to garbage without a ``<CR>``.
        """
        token = nonce.encode("ascii")
        skipped = 0
        while True:
            i = self.buf.find(token)
            if i >= 0 and len(self.buf) >= i + len(token) + 5:
                raw = bytes(self.buf[i : i + len(token) + 5])
                try:
                    ok = check_ascii_reply(raw, "ECHO").text == nonce
                except (ReplyCRCError, FramingError):
                    ok = False
                cut = i + len(raw) if ok else i + 1
                skipped += cut - (len(raw) if ok else 0)
                del self.buf[:cut]
                if ok:
                    self.stats.garbage_bytes += skipped
                    return skipped
                continue
            if i < 0 and len(self.buf) > len(token):
                n = len(self.buf) - len(token)
                skipped += n
                del self.buf[:n]
            self._fill(deadline)

    def read_ascii_raw(self, deadline: float) -> bytes:
        """The next ``<CR>``-terminated reply, raw (CRC not checked)."""
        while True:
            i = self.buf.find(b"\r")
            if i >= 0:
                raw = bytes(self.buf[: i + 1])
                del self.buf[: i + 1]
                return raw
            if len(self.buf) > _MAX_ASCII:
                self.stats.garbage_bytes += len(self.buf)
                self.buf.clear()
                self.stats.framing_errors += 1
                raise FramingError(f"no <CR> in {_MAX_ASCII} bytes: the link is out of sync")
            self._fill(deadline)

    def read_ascii(self, deadline: float, command: str = ""):
        """The next ASCII reply, CRC checked (:func:`~endolab.io.ndi.protocol.check_ascii_reply`)."""
        raw = self.read_ascii_raw(deadline)
        try:
            return check_ascii_reply(raw, command)
        except ReplyCRCError:
            self.stats.crc_errors += 1
            raise
        except FramingError:
            self.stats.framing_errors += 1
            raise

    def read_binary(self, deadline: float, command: str = "BX"):
        """The next binary reply as ``(header_and_body_bytes, None)``, or an ASCII reply as ``(None, Reply)``.

        Bytes before a start sequence (``C4 A5``) or an ASCII ``ERROR``/``RESET`` are counted as
        garbage and skipped. The header CRC is checked before its length is trusted; the body CRC is
        checked before the bytes are returned.
        """
        self._skip_to_start(deadline)
        if self.buf[:2] != BX_START:
            return None, self.read_ascii(deadline, command)
        while len(self.buf) < 6:
            self._fill(deadline)
        try:
            length = bx_length(self.buf)
        except ReplyCRCError:
            self.stats.crc_errors += 1
            del self.buf[:2]
            raise
        total = length + 8
        while len(self.buf) < total:
            self._fill(deadline)
        frame = bytes(self.buf[:total])
        del self.buf[:total]
        if crc16(memoryview(frame)[6 : 6 + length]) != int.from_bytes(frame[-2:], "little"):
            self.stats.crc_errors += 1
            raise ReplyCRCError(f"{command} reply body failed its CRC16 check")
        return frame, None

    def _skip_to_start(self, deadline: float) -> None:
        while True:
            while len(self.buf) < 2:
                self._fill(deadline)
            head = bytes(self.buf[:2])
            if head == BX_START or head in (b"ER", b"RE", b"WA"):
                return
            i = self.buf.find(BX_START, 1)
            j = min((k for k in (self.buf.find(b"ER", 1), self.buf.find(b"RESET", 1)) if k > 0), default=-1)
            cut = min((k for k in (i, j) if k > 0), default=len(self.buf) - 1)
            self.stats.garbage_bytes += cut
            del self.buf[:cut]
