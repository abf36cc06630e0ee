"""A PlusServer stand-in: replays poses and video over OpenIGTLink as PlusServer sends them.

For tests and for trying a Slicer or endolab set-up without PLUS: :class:`PlusPeer` listens (127.0.0.1,
port 0 = any free port), waits for a client and then streams, on the schedule of a tracker at ``rate_hz``
and a camera at ``fps``:

* one ``TRANSFORM`` (or ``POSITION``) per tool and tracker frame, named as PLUS names them
  (``ProbeToReference``), all of a frame back to back with the frame's timestamp, with PLUS's header-v2
  metadata ``TransformStatus`` / ``TransformValid``; a lost tool is sent with status ``MISSING`` and the
  identity (PlusServer with ``SendValidTransformsOnly="FALSE"``) or not at all (``send_valid_only``,
  PlusServer's default);
* one ``IMAGE`` per camera frame (``Image_Reference``), 8-bit grey or RGB;
* timestamps in UTC (as PlusServer converts them), shifted by ``clock_offset_s`` to play a sender whose
  clock is off; a header-v2 ``message_id`` counter per device, from 1, so that a drop is a gap;
* replies to ``GET_STATUS`` with ``STATUS`` OK, answers in the client's header version (v1 until the
  client has sent v2, like PlusServer; ``header_version=2`` forces v2), and ends with ``STATUS`` 19
  ("exiting") before it closes, ``duration_s`` after streaming began.

It stops by itself: after the stream, or when no client has come within ``wait_for_client_s``. Each sent
message is logged with the host ``time.monotonic_ns()`` just before its ``sendall`` (:attr:`PlusPeer.log`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping

import numpy as np
import pyigtl

from ... import se3
from ..._validate import check_positive
from ...errors import InputError
from .server import IgtlServer
from .wire import STATUS_EXITING, SpecPositionMessage

__all__ = ["PlusPeer", "sample_and_hold"]


def _pose_function(source) -> Callable[[float], np.ndarray]:
    if hasattr(source, "at"):
        return source.at
    if callable(source):
        return source
    raise InputError(
        f"a pose source must be a Trajectory (with .at) or a function t_s -> (4, 4); got {source!r}"
    )


def sample_and_hold(t_s, T) -> Callable[[float], np.ndarray]:
    """A pose function ``t -> T[i]`` with ``t_s[i] <= t < t_s[i+1]`` (NaN poses stay lost), e.g. to replay
    a recorded session's ``Session.track(tool)``.

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Increasing sample times (s).
    T : array_like, shape (N, 4, 4)
    """
    t = np.asarray(t_s, float)
    T = np.asarray(T, float)
    if t.ndim != 1 or T.shape != (len(t), 4, 4) or len(t) == 0:
        raise InputError(f"need t_s (N,) and T (N, 4, 4) with N >= 1; got {t.shape} and {T.shape}")
    return lambda x: T[max(int(np.searchsorted(t, x, side="right")) - 1, 0)]


class PlusPeer:
    """Replay poses and frames as PlusServer would (module docstring).

    Parameters
    ----------
    poses : mapping of str to Trajectory or callable
        PLUS device name (``"ProbeToReference"``) to ``T_reference_tool(t_s)`` (4, 4) in mm; a pose with
        NaN is a lost tool.
    rate_hz : float
        Tracker frames per second (PlusServer sends 20-60 Hz; a benchmark may ask for more).
    image : callable, optional
        ``t_s -> (H, W)`` or ``(H, W, 3)`` uint8 (RGB), any size; None sends no video.
    fps : float
    duration_s : float
        Length of the stream (s), from the first client's connection.
    lost : mapping of str to list of (t0_s, t1_s), optional
        Intervals in which a tool is lost whatever its pose.
    send_valid_only : bool
        Leave lost tools out (True, PlusServer's default) instead of sending them as MISSING.
    kind : {"TRANSFORM", "POSITION"}
    clock_offset_s : float
        Added to every timestamp (the sender's clock minus the host's).
    image_device : str
    port, host, header_version
        As :class:`~endolab.io.igtl.server.IgtlServer` (port 0: any free port).
    wait_for_client_s : float
    start_delay_s : float
        After the client connects, streaming starts when it has sent its first message (endolab's
        header-v2 query, so the stream is v2 from the first message on) or after this long (a client
        that never sends, such as pyigtl's).
    """

    def __init__(
        self,
        poses: Mapping,
        *,
        rate_hz: float = 60.0,
        image=None,
        fps: float = 30.0,
        duration_s: float = 5.0,
        lost: Mapping | None = None,
        send_valid_only: bool = False,
        kind: str = "TRANSFORM",
        clock_offset_s: float = 0.0,
        image_device: str = "Image_Reference",
        port: int = 0,
        host: str = "127.0.0.1",
        header_version="client",
        wait_for_client_s: float = 10.0,
        start_delay_s: float = 0.5,
    ):
        if kind not in ("TRANSFORM", "POSITION"):
            raise InputError(f"kind must be 'TRANSFORM' or 'POSITION'; got {kind!r}")
        self.poses = {name: _pose_function(src) for name, src in poses.items()}
        self.rate_hz, self.fps = check_positive(rate_hz, "rate_hz"), check_positive(fps, "fps")
        self.duration_s = check_positive(duration_s, "duration_s")
        self.image, self.image_device, self.kind = image, image_device, kind
        self.lost = {k: [tuple(map(float, iv)) for iv in v] for k, v in (lost or {}).items()}
        self.send_valid_only, self.clock_offset_s = bool(send_valid_only), float(clock_offset_s)
        self.wait_for_client_s, self.start_delay_s = float(wait_for_client_s), float(start_delay_s)
        self.server = IgtlServer(port, host=host, header_version=header_version)
        self.devices = [*self.poses, *([image_device] if image is not None else [])]
        self._ids = dict.fromkeys(self.devices, 0)
        self._log: list[tuple[int, int, int]] = []
        self.t0_utc_s: float | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.error: BaseException | None = None

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def address(self) -> str:
        return f"{self.server.host}:{self.port}"

    def start(self) -> PlusPeer:
        """Listen and start the sender thread (it waits for a client)."""
        self.server.start()
        self._thread = threading.Thread(target=self._run, name="plus-peer", daemon=True)
        self._thread.start()
        return self

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the stream to end; True when it has."""
        if self._thread is not None:
            self._thread.join(timeout_s)
        return self._thread is None or not self._thread.is_alive()

    def stop(self) -> None:
        """End the stream now and close the server (idempotent)."""
        self._stop.set()
        self.join(10.0)
        self.server.stop()

    def __enter__(self) -> PlusPeer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def log(self) -> np.ndarray:
        """One row per sent message: device index (in :attr:`devices`), message ID, ``monotonic_ns``
        before its ``sendall``; int64 (M, 3)."""
        return np.array(self._log, np.int64).reshape(-1, 3)

    def lost_at(self, name: str, t_s: float) -> bool:
        """Is tool ``name`` lost at scene time ``t_s`` by the ``lost`` intervals?"""
        return any(a <= t_s < b for a, b in self.lost.get(name, ()))

    # ---- the stream ----------------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            if self.server.wait_for_client(self.wait_for_client_s):
                self.server.wait_for_message(self.start_delay_s)
                if not self._stop.is_set():
                    self._stream()
                self.server.send_status(STATUS_EXITING, name="Exiting", text="end of the replay")
        except BaseException as exc:  # noqa: BLE001 -- kept for the caller (tests check it)
            self.error = exc
        finally:
            self.server.stop()

    def _schedule(self):
        n_trk = int(np.ceil(self.duration_s * self.rate_hz - 1e-9))
        events = [(k / self.rate_hz, 0, k) for k in range(n_trk)]
        if self.image is not None:
            n_img = int(np.ceil(self.duration_s * self.fps - 1e-9))
            events += [(m / self.fps, 1, m) for m in range(n_img)]
        return sorted(events)

    def _stream(self) -> None:
        t0 = time.monotonic()
        self.t0_utc_s = time.time()
        for t_s, what, _ in self._schedule():
            delay = t0 + t_s - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return
            if self._stop.is_set() or not self.server.n_clients:
                return
            stamp = self.t0_utc_s + t_s + self.clock_offset_s
            if what == 0:
                for name, pose in self.poses.items():
                    self._send_pose(name, pose(t_s), t_s, stamp)
            else:
                self._send_image(self.image(t_s), stamp)

    def _next_id(self, device: str) -> int:
        self._ids[device] += 1
        return self._ids[device]

    def _send_pose(self, name: str, T, t_s: float, stamp: float) -> None:
        T = np.asarray(T, float)
        ok = bool(np.isfinite(T).all()) and not self.lost_at(name, t_s)
        if not ok and self.send_valid_only:
            return
        status = "OK" if ok else "MISSING"
        mid = self._next_id(name)
        if self.kind == "TRANSFORM":
            t = self.server.send_transform(name, T, status=status, timestamp_s=stamp, message_id=mid)
        else:
            t = self._send_position(name, T if ok else np.eye(4), status, stamp, mid)
        self._record(name, mid, t)

    def _send_position(self, name: str, T, status: str, stamp: float, mid: int):
        q = se3.quat_from_R(T[:3, :3])
        msg = SpecPositionMessage(T[:3, 3], [q[1], q[2], q[3], q[0]], timestamp=stamp, device_name=name)
        return self.server.send_message(msg, metadata={"TransformStatus": status}, message_id=mid)

    def _send_image(self, image, stamp: float) -> None:
        a = np.asarray(image)
        mid = self._next_id(self.image_device)
        msg = pyigtl.ImageMessage(
            np.ascontiguousarray(a[None]), timestamp=stamp, device_name=self.image_device
        )
        self._record(self.image_device, mid, self.server.send_message(msg, message_id=mid))

    def _record(self, device: str, mid: int, t_send) -> None:
        if t_send is not None:
            self._log.append((self.devices.index(device), mid, t_send))
