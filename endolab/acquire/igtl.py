"""OpenIGTLink sources: a PlusServer's (or Slicer's) tracked tools and video behind acquire's interfaces.

:class:`IgtlTrackerSource` is a :class:`~endolab.acquire.sources.TrackerSource` and :class:`IgtlVideoSource`
a :class:`~endolab.acquire.video.VideoSource`; :func:`igtl_sources` gives both on one connection (PlusServer
sends everything on one), so ``record_session(root, *igtl_sources("127.0.0.1:18944"))`` records a PLUS
stream as it records an NDI tracker and a camera. The messages come from :class:`~endolab.io.igtl.IgtlClient`,
whose reader thread keeps every one.

Tracker frames. PlusServer sends one TRANSFORM (or POSITION) per tool and tracked frame, all with the
frame's timestamp, back to back. A :class:`~endolab.io.tracking.TrackerFrame` is one such group: it is
complete when every mapped tool has come, and closed early when a message with another timestamp arrives
or nothing arrives for ``group_timeout_s`` (50 ms; PlusServer leaves out tools that are not OK by
default); a tool
absent from its group is ``"MISSING"``. ``names`` maps PLUS device names to endolab tool names
(``{"ProbeToReference": "scope"}``): ``T_tracker_tool`` is PLUS's ``ToolToReference``, so endolab's
``tracker`` frame is PLUS's reference frame. The fields of an OpenIGTLink frame:

* ``t_rx_ns``: host ``time.monotonic_ns()`` when the group's last message was received (1 ns after the
  previous frame's when both came in one read, so that it is strictly increasing);
* ``t_tx_ns``: the sender's timestamp on the host clock, ``t_sender + offset`` with the clock offset
  estimated by the client (:mod:`endolab.io.igtl.clock`; a push stream has no request to time), so
  ``t_tx_ns <= t_rx_ns``; :meth:`IgtlTrackerSource.clock_fit` reports the offset and its spread, and
  ``record_session`` writes it to ``sync/clock.jsonl`` every second;
* ``frame``: the header-v2 message ID of each tool's message (PlusServer sends 0: then -1), whose gaps
  are drops; ``state``: from PLUS's ``TransformStatus`` (:func:`endolab.io.igtl.wire.transform_state`);
* ``reply``: the message type; ``handles`` 0, ``error`` NaN, ``port_status`` -1, ``system_status`` 0.

Video frames. An IMAGE of the device (``Image_Reference`` by default: PLUS names an image
``<Image>_<Reference>``) becomes a :class:`~endolab.acquire.video.VideoFrame`: 8-bit grey (1 component)
or RGB (3) of any size, rows in memory order, turned into BGR (H, W, 3) uint8; ``t_grab_ns`` is the
sender's timestamp on the host clock, ``t_retrieve_ns`` the receive time.
"""

from __future__ import annotations

import queue
import time

import cv2
import numpy as np

from ..errors import DataError, DeviceError, InputError
from ..io.igtl.client import END, IgtlClient, parse_host_port, quaternions
from ..io.tracking import EndOfStream, TrackerFrame
from .sources import TrackerSource
from .video import VideoFrame, VideoSource

__all__ = ["IgtlTrackerSource", "IgtlVideoSource", "igtl_sources", "PLUS_NAMES", "PLUS_IMAGE"]

#: The default PLUS-to-endolab tool names.
PLUS_NAMES = {"ProbeToReference": "scope"}
#: The default image device (PLUS: ``<Image frame>_<Reference frame>``).
PLUS_IMAGE = "Image_Reference"


class _Link:
    """One client shared by the sources of one connection; connected by the first to start, closed by the
    last to stop. Subscriptions are made before connecting, so no message of a subscribed kind is missed."""

    def __init__(self, host_port: str, client_options: dict):
        self.host, self.port = parse_host_port(host_port)
        self.options = client_options
        self.images: set[str] = set()
        self.client: IgtlClient | None = None
        self.users = 0

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def acquire(self) -> IgtlClient:
        if self.client is None:
            client = IgtlClient(self.host, self.port, **self.options)
            client.transforms()
            for device in self.images:
                client.images(device)
            client.start()
            self.client = client
        for device in self.images:  # a source added to a running link (it sees images from now on)
            self.client.images(device)
        self.users += 1
        return self.client

    def release(self) -> None:
        self.users = max(self.users - 1, 0)
        if self.users == 0 and self.client is not None:
            self.client.close()
            self.client = None

    def end_of_stream(self, what: str):
        """The exception for a stream that stopped: EndOfStream after the sender's STATUS 'exiting'."""
        c = self.client
        if c is not None and c.error is not None:
            return DeviceError(f"OpenIGTLink link to {self.address} failed: {c.error}")
        if c is not None and c.ended:
            return EndOfStream(f"{self.address} ended its stream (STATUS exiting) after the last {what}")
        return DeviceError(f"the OpenIGTLink link to {self.address} is closed")

    def host_time_ns(self, t_sender_ns: int, fallback_ns: int) -> int:
        offset = self.client.clock.offset_ns if self.client is not None else None
        return t_sender_ns + offset if t_sender_ns and offset is not None else fallback_ns


class _OnLink:
    """Start and stop of a source on a shared :class:`_Link`; ``_subscribed(client)`` takes its queue."""

    link: _Link
    client: IgtlClient | None = None

    def start(self) -> None:
        """Connect (or join the shared connection) and take this source's queue.

        Raises
        ------
        DeviceError
            Nothing listens at the address.
        """
        if self.client is None:
            self.client = self.link.acquire()
            self._subscribed(self.client)

    def stop(self) -> None:
        """Leave the connection (the last source to leave closes it)."""
        if self.client is not None:
            self.client = None
            self.link.release()

    def _subscribed(self, client: IgtlClient) -> None:  # pragma: no cover - each source overrides it
        raise NotImplementedError


def _check_names(names) -> dict:
    if not isinstance(names, dict) or not names:
        raise InputError(f"names must map PLUS device names to tool names, e.g. {PLUS_NAMES}; got {names!r}")
    for k, v in names.items():
        if not (isinstance(k, str) and k and isinstance(v, str) and v):
            raise InputError(f"names must map non-empty strings to non-empty strings; got {k!r}: {v!r}")
    if len(set(names.values())) != len(names):
        raise InputError(f"names must give each PLUS device its own tool name; got {names}")
    return dict(names)


class IgtlTrackerSource(_OnLink, TrackerSource):
    """Tracked tools from an OpenIGTLink server, one frame per tracked frame of the sender (module docs).

    Parameters
    ----------
    host_port : str
        ``"host:port"`` of PlusServer's OpenIGTLink server (port 18944 when omitted).
    names : dict of str to str
        PLUS device name to endolab tool name (:data:`PLUS_NAMES` by default); other devices are ignored
        (an ``ignored_device`` event names each).
    dev : str
        Tracker name in the session.
    group_timeout_s : float
        A group waits this long for its missing tools before it is closed (s); it is closed sooner by
        the next tracked frame's first message, so this only bounds the wait at a pause of the stream.
    timeout_s : float
        :meth:`poll` raises :class:`~endolab.errors.DeviceError` when no message comes for this long (s).
    names_option : str
        How the caller spells ``names`` in the message of that error (``"--igtl-name"`` on the command
        line).
    **client_options
        Passed to :class:`~endolab.io.igtl.IgtlClient` (``check_crc``, ``clock_window_s`` ...).
    """

    def __init__(
        self,
        host_port: str,
        names: dict | None = None,
        *,
        dev: str = "igtl0",
        group_timeout_s: float = 0.05,
        timeout_s: float = 5.0,
        names_option: str = "names=",
        _link: _Link | None = None,
        **client_options,
    ):
        self.names = _check_names(PLUS_NAMES if names is None else names)
        self.names_option = names_option
        self.dev, self.group_timeout_s, self.timeout_s = dev, float(group_timeout_s), float(timeout_s)
        self.link = _link or _Link(host_port, client_options)
        self.client: IgtlClient | None = None
        self._q = None
        self._reset()

    def _reset(self) -> None:
        self._group: dict = {}
        self._group_ts = 0
        self._deadline = 0.0
        self._pending = None
        self._seq = 0
        self._last_t_rx = 0
        self._states: dict = {}
        self._ignored: set = set()
        self._events: list[dict] = []
        self._last_mapped = time.monotonic()

    def _subscribed(self, client: IgtlClient) -> None:
        self._q = client.transforms()
        self._reset()

    def poll(self) -> TrackerFrame:
        """The next tracked frame (blocks until its group is complete or closed).

        Raises
        ------
        DeviceError
            No message for ``timeout_s``, or the link failed.
        EndOfStream
            The sender ended its stream (STATUS 19, "exiting").
        """
        if self.client is None:
            raise InputError("the source is not started; use it in a 'with' block or call start()")
        while True:
            if self._pending is not None:
                s, self._pending = self._pending, None
            else:
                now = time.monotonic()
                wait = self._deadline - now if self._group else self._last_mapped + self.timeout_s - now
                try:
                    if wait <= 0 and not self._group:
                        raise queue.Empty  # only unmapped devices came for timeout_s
                    s = self._q.get(timeout=max(wait, 0.0))
                except queue.Empty:
                    if self._group:
                        return self._emit()
                    raise DeviceError(self._silence()) from None
                if s is END:
                    self._q.put(END)  # seen again by the next poll
                    if self._group:
                        return self._emit()
                    raise self.link.end_of_stream("tracker frame")
            frame = self._add(s)
            if frame is not None:
                return frame

    def _silence(self) -> str:
        sent = self.client.devices("TRANSFORM") + self.client.devices("POSITION")
        what = f"no TRANSFORM or POSITION of {sorted(self.names)} from {self.link.address}"
        return f"{what} for {self.timeout_s:g} s; " + (
            f"it sends {sent}: map those in {self.names_option}" if sent else "it sends no transform at all"
        )

    def poll_latest(self) -> TrackerFrame:
        """The newest tracked frame, for a capture on demand: a push stream queues every frame, so the
        frames queued since the last call are read and dropped; blocks for the next when none is queued.

        Raises
        ------
        DeviceError, EndOfStream
            As :meth:`poll` (EndOfStream only when no frame was queued).
        """
        frame = self.poll()
        while self._pending is not None or not self._q.empty():
            try:
                frame = self.poll()
            except EndOfStream:
                break
        return frame

    def video_source(self, device: str = PLUS_IMAGE, *, cam: str = "cam0", timeout_s: float = 5.0):
        """An :class:`IgtlVideoSource` of IMAGE ``device`` on this source's connection (one connection for
        both, as PlusServer sends them; made before :meth:`start` so that it misses no image)."""
        return IgtlVideoSource(self.link.address, device, cam=cam, timeout_s=timeout_s, _link=self.link)

    def _add(self, s) -> TrackerFrame | None:
        if s.device not in self.names:
            if s.device not in self._ignored:
                self._ignored.add(s.device)
                self._event("ignored_device", device=s.device, mapped=sorted(self.names))
            return None
        if self._group and (s.t_sender_ns != self._group_ts or s.device in self._group):
            self._pending = s
            return self._emit()
        self._group_ts = s.t_sender_ns
        self._group[s.device] = s
        self._last_mapped = time.monotonic()
        self._deadline = self._last_mapped + self.group_timeout_s
        return self._emit() if len(self._group) == len(self.names) else None

    def _emit(self) -> TrackerFrame:
        group, self._group = self._group, {}
        k = len(self.names)
        t, frame = np.full((k, 3), np.nan), np.full(k, -1, np.int64)
        present = [(i, group[d]) for i, d in enumerate(self.names) if d in group]
        q = np.full((k, 4), np.nan)
        q[[i for i, _ in present]] = quaternions([s for _, s in present])
        for i, s in present:
            frame[i] = s.message_id or -1
            if s.has_pose:
                t[i] = s.t_mm
        state = [group[d].state if d in group else "MISSING" for d in self.names]
        for device in self.names:
            self._note_state(device, group.get(device))
        first = next(iter(group.values()))
        # the frames cut from one recv share its time: each is kept 1 ns after the one before, so that a
        # session's time series stay strictly increasing (the alignment of poses to frames needs it)
        t_rx = max(max(s.t_rx_ns for s in group.values()), self._last_t_rx + 1)
        self._last_t_rx = t_rx
        out = TrackerFrame(
            seq=self._seq,
            t_tx_ns=self.link.host_time_ns(self._group_ts, t_rx),
            t_rx_ns=t_rx,
            dev=self.dev,
            tools=tuple(self.names.values()),
            handles=(0,) * k,
            state=tuple(state),
            q_wxyz=q,
            t_mm=t,
            error=np.full(k, np.nan),
            port_status=np.full(k, -1, np.int64),
            frame=frame,
            system_status=0,
            reply=first.kind,
            dup=np.zeros(k, bool),
        )
        self._seq += 1
        return out

    def _note_state(self, device: str, s) -> None:
        """An event when a tool's state changes (the first frame counts from "OK")."""
        state = s.state if s is not None else "MISSING"
        if self._states.get(device, "OK") != state:
            status = s.status if s is not None else "not sent"
            self._event("tool_state", device=device, tool=self.names[device], state=state, plus_status=status)
        self._states[device] = state

    def _event(self, kind: str, **detail) -> None:
        self._events.append({"t_ns": time.monotonic_ns(), "dev": self.dev, "type": kind, "detail": detail})

    def drain_events(self) -> list[dict]:
        """This source's events (tool state changes, ignored devices) and the link's (gaps, CRC errors,
        non-OK STATUS messages) since the last call."""
        out, self._events = self._events, []
        if self.client is not None:
            out += [{**e, "dev": self.dev} for e in self.client.drain_events()]
        return out

    def clock_fit(self):
        """The sender-to-host clock offset (:class:`~endolab.io.igtl.clock.ClockOffset`), or None."""
        return self.client.clock.estimate() if self.client is not None else None

    def describe(self) -> dict:
        d = {
            "kind": "tracker",
            "source": "openigtlink",
            "transport": self.link.address,
            "names": self.names,
            "err_kind": "",
        }
        fit = self.clock_fit()
        if fit is not None:
            d["clock_offset"] = fit.to_json()
        return d


def _to_bgr(image: np.ndarray, device: str) -> np.ndarray:
    """pyigtl's (k, j, i[, c]) IMAGE array to a BGR (H, W, 3) uint8 image."""
    a = image if image.ndim == 4 else image[..., None]
    if a.dtype != np.uint8 or a.shape[0] != 1 or a.shape[3] not in (1, 3):
        raise DeviceError(
            f"IMAGE {device!r} is {a.shape[3]}-component {a.dtype} with {a.shape[0]} slice(s); endolab reads "
            "single-slice 8-bit grey (1 component) or RGB (3 components): set the sender's video format so"
        )
    # cv2 converts in 0.1 ms and releases the GIL; numpy's a[..., ::-1] copy takes 4 ms for 1280x720
    return cv2.cvtColor(
        np.ascontiguousarray(a[0]), cv2.COLOR_GRAY2BGR if a.shape[3] == 1 else cv2.COLOR_RGB2BGR
    )


class IgtlVideoSource(_OnLink, VideoSource):
    """Video frames from the IMAGE messages of one device of an OpenIGTLink server (module docs).

    Parameters
    ----------
    host_port : str
    device : str
        The IMAGE device name (:data:`PLUS_IMAGE` by default).
    cam : str
        Camera name in the session.
    timeout_s : float
        :meth:`read` raises :class:`~endolab.errors.DeviceError` when no image comes for this long (s).
    **client_options
        Passed to :class:`~endolab.io.igtl.IgtlClient`.
    """

    def __init__(
        self,
        host_port: str,
        device: str = PLUS_IMAGE,
        *,
        cam: str = "cam0",
        timeout_s: float = 5.0,
        _link: _Link | None = None,
        **client_options,
    ):
        if not isinstance(device, str) or not device:
            raise InputError(f"device must name the IMAGE device (e.g. {PLUS_IMAGE!r}); got {device!r}")
        self.device, self.cam, self.timeout_s = device, cam, float(timeout_s)
        self.link = _link or _Link(host_port, client_options)
        self.link.images.add(device)
        self.client: IgtlClient | None = None
        self.last_message_id = 0
        self._n = 0

    def _subscribed(self, client: IgtlClient) -> None:
        self._q = client.images(self.device)
        self._n = 0

    def read(self) -> VideoFrame:
        """The next image (a damaged one is skipped and reported among the link's events).

        Raises
        ------
        DeviceError
            No image for ``timeout_s``, an image endolab cannot read, or the link failed.
        EndOfStream
            The sender ended its stream.
        """
        if self.client is None:
            raise InputError("the video source is not started; use it in a 'with' block or call start()")
        while True:
            try:
                raw = self._q.get(timeout=self.timeout_s)
            except queue.Empty:
                seen = self.client.devices("IMAGE")
                raise DeviceError(
                    f"no IMAGE {self.device!r} from {self.link.address} for {self.timeout_s:g} s"
                    + (f"; it sends images {seen}" if seen else "; it sends no image")
                ) from None
            if raw is END:
                self._q.put(END)
                raise self.link.end_of_stream("image")
            try:
                msg = self.client.open_image(raw)
            except DataError as exc:
                self.client.add_event("damaged", device=self.device, message="IMAGE", error=str(exc))
                continue
            image = _to_bgr(np.asarray(msg.image), self.device)
            self.last_message_id = raw.message_id
            t_grab = self.link.host_time_ns(raw.header.t_sender_ns, raw.t_rx_ns)
            self._n += 1
            return VideoFrame(self.cam, self._n - 1, image, t_grab, raw.t_rx_ns)

    def read_latest(self) -> VideoFrame:
        """The newest queued image (the older ones are dropped, counted in ``VideoFrame.index``); blocks
        for the next when none is queued."""
        if self.client is None:
            raise InputError("the video source is not started; use it in a 'with' block or call start()")
        while self._q.qsize() > 1:
            raw = self._q.get_nowait()
            if raw is END:
                self._q.put(END)
                break
            self._n += 1
        return self.read()

    def describe(self) -> dict:
        return {
            "kind": "video",
            "source": "openigtlink",
            "transport": self.link.address,
            "device": self.device,
        }


def igtl_sources(
    host_port: str,
    names: dict | None = None,
    *,
    image: str | None = PLUS_IMAGE,
    cam: str = "cam0",
    dev: str = "igtl0",
    **client_options,
):
    """The tracker and video sources of one OpenIGTLink connection (PlusServer's usual set-up).

    Parameters
    ----------
    host_port : str
        ``"host:port"`` (port 18944 when omitted).
    names : dict of str to str, optional
        PLUS device name to endolab tool name (:data:`PLUS_NAMES` by default).
    image : str or None
        IMAGE device name; None: no video source.
    cam, dev : str
        Camera and tracker names in the session.
    **client_options
        Passed to :class:`~endolab.io.igtl.IgtlClient` and, for ``group_timeout_s`` / ``timeout_s`` /
        ``names_option``, to the tracker source.

    Returns
    -------
    (IgtlTrackerSource, IgtlVideoSource or None)
    """
    trk_keys = ("group_timeout_s", "timeout_s", "names_option")
    trk_options = {k: client_options.pop(k) for k in trk_keys if k in client_options}
    link = _Link(host_port, client_options)
    tracker = IgtlTrackerSource(host_port, names, dev=dev, _link=link, **trk_options)
    video = None if image is None else IgtlVideoSource(host_port, image, cam=cam, _link=link)
    return tracker, video
