"""An OpenIGTLink client that keeps every message: one reader thread, ``recv_into`` a buffer, parse all.

pyigtl's own client keeps only the latest message of each device and its users poll it every 10 ms, which
loses messages at tracking rates (4 tools at 250 Hz); here a reader thread receives into a 4 MiB buffer
(a body larger than half of it straight into a buffer of its own), cuts out every complete message and
hands each on through an unbounded queue, so none is dropped unless the consumer asks for it.

What the reader does with a message:

* ``TRANSFORM`` / ``POSITION``: checks the CRC, decodes it with pyigtl's classes (:mod:`.wire`), and
  queues a :class:`TransformSample` (pose, PLUS status, sender time, receive time, message ID) for the
  subscriber of :meth:`IgtlClient.transforms`;
* ``IMAGE``: queues the raw body for the subscriber of that device (:meth:`IgtlClient.images`), whose
  thread checks the CRC and decodes it (:meth:`IgtlClient.open_image`): the numpy CRC of a 1280x720 RGB
  body is 4 ms and releases the GIL, so transforms behind an image are not held up; images of a device
  nobody subscribed to are skipped;
* ``STATUS``: keeps the last one; a non-OK code is an event; code 19 (exiting) before the connection
  closes makes it a clean end of stream;
* every timestamped TRANSFORM, POSITION and IMAGE feeds the clock-offset estimate (:mod:`.clock`);
  header-v2 message IDs are checked per device for gaps (a gap is a message the sender numbered but
  this client never saw).

On connecting, the client sends a header-v2 ``GET_STATUS``: PlusServer answers each client in the
highest header version that client has sent (v1 until then, without the metadata that carries a tool's
status), and answers the query itself with ``STATUS`` OK.
"""

from __future__ import annotations

import queue
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ... import se3
from ...errors import DataError, DeviceError, InputError
from .clock import ClockOffsetEstimator
from .crc64 import crc64
from .wire import (
    DEFAULT_PORT,
    HEADER_SIZE,
    STATUS_EXITING,
    STATUS_OK,
    GetStatusMessage,
    Header,
    close_socket,
    decode,
    pack,
    parse_header,
    plus_status,
    transform_state,
)

__all__ = ["IgtlClient", "TransformSample", "RawImage", "END", "parse_host_port", "quaternions"]

#: Put in every subscriber's queue when the reader stops (then see ``error`` and ``ended``).
END = object()
_BUFFER_BYTES = 4 << 20
_DATA = ("TRANSFORM", "POSITION", "IMAGE")  # the messages whose timestamps feed the clock offset


@dataclass(frozen=True)
class TransformSample:
    """One TRANSFORM or POSITION message.

    Attributes
    ----------
    device, kind : str
        Device name (e.g. ``"ProbeToReference"``) and message type.
    t_sender_ns, t_rx_ns : int
        Sender timestamp (ns, the sender's clock, 0 if none) and host receive time (``time.monotonic_ns``).
    message_id : int
        Header-v2 message ID (0 for v1 or a sender that sets none).
    status : str or None
        PlusServer's ``TransformStatus`` (``"OK"``, ``"MISSING"``, ...), None without metadata.
    state : str
        endolab tool state (:func:`~endolab.io.igtl.wire.transform_state`).
    R : numpy.ndarray, shape (3, 3), or None
        The rotation of a TRANSFORM as received (float32 values; the quaternion is computed by the
        consumer, :meth:`quaternion`, where it costs the reader nothing).
    q_wxyz : numpy.ndarray, shape (4,), or None
        The quaternion of a POSITION, scalar first.
    t_mm : numpy.ndarray, shape (3,)
        Translation (mm).
    """

    device: str
    kind: str
    t_sender_ns: int
    t_rx_ns: int
    message_id: int
    status: str | None
    state: str
    R: np.ndarray | None
    q_wxyz: np.ndarray | None
    t_mm: np.ndarray

    @property
    def has_pose(self) -> bool:
        """True when the state carries a pose (OK, or OOV: out of volume)."""
        return self.state in ("OK", "OOV")


def quaternions(samples) -> np.ndarray:
    """Scalar-first quaternions (K, 4) of samples, NaN where a sample has no pose (one vectorised
    :func:`~endolab.se3.quat_from_R` for all TRANSFORM rotations)."""
    q = np.full((len(samples), 4), np.nan)
    rot = [i for i, s in enumerate(samples) if s.has_pose and s.R is not None]
    if rot:
        q[rot] = se3.quat_from_R(np.stack([samples[i].R for i in rot]))
    for i, s in enumerate(samples):
        if s.has_pose and s.q_wxyz is not None:
            q[i] = s.q_wxyz
    return q


@dataclass(frozen=True)
class RawImage:
    """An IMAGE message as received: header, body bytes, host receive time, message ID."""

    header: Header
    body: bytes | bytearray
    t_rx_ns: int
    message_id: int


@dataclass
class _Stream:
    n: int = 0
    last_id: int | None = None
    gaps: int = 0


@dataclass
class _Stats:
    streams: dict = field(default_factory=dict)  # (type, device) -> _Stream
    bytes: int = 0
    crc_errors: int = 0
    damaged: int = 0
    skipped: int = 0


def parse_host_port(host_port: str) -> tuple[str, int]:
    """``"host:port"`` (or ``"host"``, port 18944) to ``(host, port)``.

    Raises
    ------
    InputError
        Not of that form, or the port is not 1-65535.
    """
    if not isinstance(host_port, str) or not host_port.strip():
        raise InputError(
            f"give the OpenIGTLink server as HOST:PORT (e.g. 127.0.0.1:18944); got {host_port!r}"
        )
    host, sep, port = host_port.strip().rpartition(":")
    if not sep:
        host, port = port, str(DEFAULT_PORT)
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"give the OpenIGTLink server as HOST:PORT with a port 1-65535; got {host_port!r}")
    return host.strip("[]"), int(port)


def _sample(h: Header, msg, message_id: int, t_rx: int) -> TransformSample:
    status = plus_status(msg.metadata)
    if h.type == "TRANSFORM":
        T = np.array(msg.matrix, float)
        state = transform_state(status, T)
        return TransformSample(
            h.device, h.type, h.t_sender_ns, t_rx, message_id, status, state, T[:3, :3], None, T[:3, 3]
        )
    x, y, z, w = msg.quaternion_xyzw
    state = transform_state(status, None)
    q = np.array([w, x, y, z])
    return TransformSample(
        h.device, h.type, h.t_sender_ns, t_rx, message_id, status, state, None, q, msg.position_mm
    )


class IgtlClient:
    """A connection to an OpenIGTLink server (PlusServer, Slicer, :class:`~endolab.io.igtl.peer.PlusPeer`).

    Parameters
    ----------
    host : str
    port : int
    check_crc : bool
        Verify every body's CRC-64 (a damaged message is skipped and reported as an event).
    connect_timeout_s : float
    clock_window_s : float
        Window of the clock-offset estimate (:class:`~endolab.io.igtl.clock.ClockOffsetEstimator`).
    handshake : bool
        Send a header-v2 ``GET_STATUS`` on connecting (see the module docstring).
    max_queued_images : int
        Images a subscriber may fall behind by before the oldest are dropped (counted as events).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        check_crc: bool = True,
        connect_timeout_s: float = 5.0,
        clock_window_s: float = 10.0,
        handshake: bool = True,
        max_queued_images: int = 64,
    ):
        if not isinstance(port, int) or not 0 < port < 65536:
            raise InputError(f"port must be an integer 1-65535; got {port!r}")
        self.host, self.port, self.check_crc, self.handshake = host, port, bool(check_crc), handshake
        self.connect_timeout_s, self.max_queued_images = float(connect_timeout_s), int(max_queued_images)
        self.clock = ClockOffsetEstimator(clock_window_s)
        self.error: BaseException | None = None
        self.ended = False
        self.last_status = None
        self._stats = _Stats()
        self._events: list[dict] = []
        self._lock = threading.Lock()
        self._transforms: queue.SimpleQueue | None = None
        self._images: dict[str, queue.Queue] = {}
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def transforms(self) -> queue.SimpleQueue:
        """The queue of every :class:`TransformSample` from now on (one subscriber; subscribe before
        :meth:`start` to miss none)."""
        if self._transforms is None:
            self._transforms = queue.SimpleQueue()
        return self._transforms

    def images(self, device: str) -> queue.Queue:
        """The queue of the :class:`RawImage` messages of ``device`` from now on."""
        return self._images.setdefault(device, queue.Queue())

    def start(self) -> None:
        """Connect, send the handshake and start the reader (idempotent).

        Raises
        ------
        DeviceError
            Nothing accepts connections at the address.
        """
        if self._thread is not None:
            return
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
        except OSError as exc:
            raise DeviceError(
                f"cannot connect to the OpenIGTLink server at {self.address} ({exc}); is PlusServer "
                "running and listening there (its OpenIGTLink port, 18944 by default)?"
            ) from exc
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(0.25)
        self._sock = sock
        if self.handshake:
            self.send(pack(GetStatusMessage(timestamp=0.0, device_name=""), header_version=2))
        self._thread = threading.Thread(target=self._run, name=f"igtl-reader-{self.address}", daemon=True)
        self._thread.start()

    def send(self, data: bytes) -> None:
        """Send one packed message (:func:`~endolab.io.igtl.wire.pack`) to the server."""
        if self._sock is None:
            raise InputError("the client is not started; call start() first")
        with self._lock:
            self._sock.sendall(data)

    def close(self) -> None:
        """Stop the reader and close the connection (idempotent)."""
        self._stop.set()
        if self._sock is not None:
            close_socket(self._sock)
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        self._sock = None

    def __enter__(self) -> IgtlClient:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def drain_events(self) -> list[dict]:
        """Events since the last call: ``{"t_ns", "type", "detail"}`` (gaps, CRC errors, statuses ...)."""
        with self._lock:
            out, self._events = self._events, []
        return out

    def stats(self) -> dict:
        """Counts so far: per ``"TYPE device"`` messages and message-ID gaps, bytes, CRC errors, damaged
        and skipped messages."""
        s = self._stats
        return {
            "streams": {f"{t} {d}": {"n": v.n, "gaps": v.gaps} for (t, d), v in list(s.streams.items())},
            "bytes": s.bytes,
            "crc_errors": s.crc_errors,
            "damaged": s.damaged,
            "skipped": s.skipped,
        }

    def devices(self, kind: str | None = None) -> list[str]:
        """Device names received so far (of message type ``kind`` if given)."""
        return sorted({d for t, d in list(self._stats.streams) if kind is None or t == kind})

    def open_image(self, raw: RawImage):
        """Check the CRC of a queued image (if ``check_crc``) and decode it: a pyigtl ``ImageMessage``.

        Raises
        ------
        DataError
            The body fails its CRC or does not decode.
        """
        if self.check_crc and crc64(raw.body) != raw.header.crc:
            self._stats.crc_errors += 1
            raise DataError(f"IMAGE {raw.header.device!r} (message {raw.message_id}) fails its CRC-64")
        return decode(raw.header, raw.body)

    # ---- the reader thread ------------------------------------------------------------------------

    def add_event(self, kind: str, **detail) -> None:
        """Record an event (returned by :meth:`drain_events`)."""
        with self._lock:
            self._events.append({"t_ns": time.monotonic_ns(), "type": kind, "detail": detail})

    def _run(self) -> None:
        try:
            self._read_loop()
        except BaseException as exc:  # noqa: BLE001 -- handed to the consumers through self.error
            if not self._stop.is_set():
                self.error = exc
        finally:
            for q in [self._transforms, *self._images.values()]:
                if q is not None:
                    q.put(END)

    def _recv_into(self, view: memoryview) -> int:
        while True:
            try:
                return self._sock.recv_into(view)
            except socket.timeout:
                if self._stop.is_set():
                    return 0

    def _read_loop(self) -> None:
        buf = bytearray(_BUFFER_BYTES)
        mv, n = memoryview(buf), 0
        while not self._stop.is_set():
            r = self._recv_into(mv[n:])
            if r == 0:
                if n and not self._stop.is_set():
                    raise DeviceError(f"{self.address} closed the connection in the middle of a message")
                if not self.ended and not self._stop.is_set():
                    raise DeviceError(f"the OpenIGTLink server at {self.address} closed the connection")
                return
            self._stats.bytes += r
            n += r
            pos = self._cut(buf, mv, n, time.monotonic_ns())
            if pos < 0:  # a large body was received into its own buffer: nothing is left over
                n = 0
            elif pos:
                buf[: n - pos] = buf[pos:n]
                n -= pos

    def _cut(self, buf: bytearray, mv: memoryview, n: int, t_rx: int) -> int:
        """Handle every complete message in ``buf[:n]``; the offset of the first incomplete one (or -1)."""
        pos = 0
        while n - pos >= HEADER_SIZE:
            h = parse_header(buf, pos)
            end = pos + HEADER_SIZE + h.body_size
            if end <= n:
                self._handle(h, mv[pos + HEADER_SIZE : end], t_rx, owned=False)
                pos = end
            elif HEADER_SIZE + h.body_size > len(buf) // 2:
                body = bytearray(h.body_size)
                have = n - pos - HEADER_SIZE
                body[:have] = mv[pos + HEADER_SIZE : n]
                self._handle(h, body, self._recv_rest(memoryview(body), have), owned=True)
                return -1
            else:
                break
        return pos

    def _recv_rest(self, view: memoryview, have: int) -> int:
        while have < len(view):
            r = self._recv_into(view[have:])
            if r == 0:
                raise DeviceError(f"{self.address} closed the connection in the middle of a message")
            self._stats.bytes += r
            have += r
        return time.monotonic_ns()

    def _handle(self, h: Header, body, t_rx: int, *, owned: bool) -> None:
        message_id = struct.unpack_from(">I", body, 8)[0] if h.version == 2 and h.body_size >= 12 else 0
        self._count(h, message_id)
        if h.t_sender_ns and h.type in _DATA:  # a STATUS may be stamped by another clock, or not at all
            self.clock.add(t_rx, h.t_sender_ns)
        if h.type == "IMAGE":
            self._queue_image(h, body, t_rx, message_id, owned)
            return
        if self.check_crc and crc64(body) != h.crc:
            self._stats.crc_errors += 1
            self.add_event("crc_error", device=h.device, message=h.type, message_id=message_id)
            return
        try:
            msg = decode(h, bytes(body))
        except DataError as exc:
            self._stats.damaged += 1
            self.add_event("damaged", device=h.device, message=h.type, error=str(exc))
            return
        if h.type in ("TRANSFORM", "POSITION"):
            if self._transforms is not None:
                self._transforms.put(_sample(h, msg, message_id, t_rx))
        elif h.type == "STATUS":
            self.last_status = msg
            if msg.code == STATUS_EXITING:
                self.ended = True
            if msg.code != STATUS_OK:
                self.add_event(
                    "status", device=h.device, code=msg.code, name=msg.error_name, text=msg.status_string
                )
        else:
            self._stats.skipped += 1

    def _queue_image(self, h: Header, body, t_rx: int, message_id: int, owned: bool) -> None:
        q = self._images.get(h.device)
        if q is None:
            self._stats.skipped += 1
            return
        if q.qsize() >= self.max_queued_images:
            try:
                q.get_nowait()
                self.add_event("image_dropped", device=h.device, reason="the consumer fell behind")
            except queue.Empty:
                pass
        q.put(RawImage(h, body if owned else bytes(body), t_rx, message_id))

    def _count(self, h: Header, message_id: int) -> None:
        key = (h.type, h.device)
        s = self._stats.streams.get(key)
        if s is None:
            s = self._stats.streams[key] = _Stream()
        s.n += 1
        if message_id:
            if s.last_id is not None and message_id != s.last_id + 1:
                missed = message_id - s.last_id - 1
                if missed > 0:
                    s.gaps += missed
                self.add_event("gap", device=h.device, message=h.type, after=s.last_id, next=message_id)
            s.last_id = message_id
