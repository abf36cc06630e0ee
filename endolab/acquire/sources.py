"""Tracker sources behind one interface: live (an NDI device), emulated (the emulator process), replayed.

Every source yields :class:`~endolab.io.tracking.TrackerFrame` objects from :meth:`TrackerSource.poll`
(or by iteration), so an experiment cannot tell them apart. A replayed source reproduces the
recorded frames exactly -- including their host timestamps, device frame numbers and statuses --
as fast as possible (``mode="asfast"``) or paced as recorded (``mode="realtime"``, ``speed`` factor).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from pathlib import Path

from ..errors import DeviceError, InputError
from ..io.emulator_process import EmulatorProcess
from ..io.ndi import NdiTracker, ToolSpec
from ..io.session import Session
from ..io.tracking import EndOfStream, TrackerFrame
from ..sim.ndi_device import PROFILES
from ._stream import Stream

__all__ = [
    "TrackerSource",
    "LiveTrackerSource",
    "EmulatedTrackerSource",
    "ReplayTrackerSource",
    "recorded_frames",
]


class TrackerSource(Stream, ABC):
    """A source of tracker frames; use as a context manager (``start`` / ``stop``)."""

    dev: str = "ndi0"
    err_kind: str = ""

    @abstractmethod
    def start(self) -> None:
        """Connect and start tracking."""

    @abstractmethod
    def poll(self) -> TrackerFrame:
        """The next frame; :class:`~endolab.io.tracking.EndOfStream` when a finite source ends."""

    def poll_latest(self) -> TrackerFrame:
        """The pose now, for a capture on demand; default :meth:`poll` (a polled device answers with its
        current frame). A push stream (OpenIGTLink) drops the frames queued since the last call."""
        return self.poll()

    def stop(self) -> None:
        """Stop and release the device (idempotent)."""
        return None

    def drain_events(self) -> list[dict]:
        """Events (errors, recoveries, warnings) since the last call."""
        return []

    def describe(self) -> dict:
        """JSON-able description for a session manifest."""
        return {"kind": "tracker", "source": type(self).__name__}

    def _next(self):
        return self.poll()


class LiveTrackerSource(TrackerSource):
    """An NDI device through :class:`~endolab.io.ndi.NdiTracker`.

    Parameters
    ----------
    url : str
        Serial path or ``socket://host:8765``.
    tools : sequence of ToolSpec
    dev : str
    **driver_options
        Passed to :class:`~endolab.io.ndi.NdiTracker` (``baud``, ``reply``, ``timeouts`` ...).
    """

    def __init__(self, url: str, tools=(), *, dev: str = "ndi0", **driver_options):
        self.url, self.tools, self.dev, self.options = url, list(tools), dev, driver_options
        self.tracker: NdiTracker | None = None

    def start(self) -> None:
        """Connect, set the tools up and start tracking.

        Raises
        ------
        InputError
            The device tracks no tool (passive tools need their ``.rom`` files), or an option is bad.
        DeviceError
            The device cannot be reached or reports an error.
        """
        self.tracker = NdiTracker(self.url, tools=self.tools, dev=self.dev, **self.options)
        try:
            info = self.tracker.connect()
            if not self.tracker.setup_tools():
                raise InputError(self._no_tools(info))
            self.tracker.start()
        except BaseException:
            self.tracker.close()
            self.tracker = None
            raise
        self.err_kind = "indicator" if info.family == "aurora" else "rms_mm"

    def _no_tools(self, info) -> str:
        """Why a device that enabled no port handle has nothing to track, and what to give it (one line)."""
        where = f"{self.dev} at {self.url}"
        if self.tracker.monitor:
            return f"no tools enabled: the Master connection of {where} has enabled none: nothing to read"
        if info.family == "aurora":
            return (
                f"no tools enabled: no sensor is plugged into the system control unit of {where}; plug the "
                "tools in (wired tools need no .rom; --tool NAME names them in port order)"
            )
        given = [t.name for t in self.tools]
        return (
            "no tools enabled: pass --tool NAME=ROM for each tool to track (optical tools, passive or "
            f"wireless, need their tool definition file; ToolSpec(name, rom=...)): {where} enabled no port "
            "handle" + (f" for {given}" if given else "")
        )

    def poll(self) -> TrackerFrame:
        if self.tracker is None:
            raise InputError("the source is not started; use it in a 'with' block or call start()")
        return self.tracker.poll()

    def stop(self) -> None:
        if self.tracker is not None:
            self.tracker.close()
            self.tracker = None

    def drain_events(self) -> list[dict]:
        return self.tracker.drain_events() if self.tracker else []

    def set_transcript(self, path) -> None:
        """Log every wire byte to ``path`` (JSON lines, :class:`~endolab.io.ndi.link.Transcript`).

        Call it before :meth:`start`: the log begins with the bring-up.
        """
        if self.tracker is not None:
            raise InputError("set the wire transcript before the source is started")
        self.options["transcript"] = path

    def clock_fit(self):
        """The driver's current frame-clock fit (spec C.7), or None (not started, too few frames)."""
        return self.tracker.clock_fit() if self.tracker else None

    def describe(self) -> dict:
        d = {"kind": "tracker", "source": "live", "transport": self.url}
        if self.tracker is not None:
            info = self.tracker.info
            d.update(
                apirev=info.apirev,
                freeze_tag=info.freeze_tag,
                ver5=info.ver5,
                baud=info.baud,
                family=info.family,
                err_kind=self.err_kind,
                frame_rate_hz=info.frame_rate_hz,
                timeouts_source=info.timeouts_source,
                tools={name: {"port_handle": f"{ph:02X}"} for ph, name in self.tracker.handles.items()},
            )
        return d


class EmulatedTrackerSource(LiveTrackerSource):
    """The NDI emulator in a separate process, read through the real driver.

    Parameters
    ----------
    device : {"aurora", "spectra", "vicra", "vega"}
    transport : str
        ``"pty"`` (default; ``"tcp:0"`` for the Vega) or ``"tcp:PORT"``.
    scenario : dict or path, optional
        Emulator scenario (tools, trajectories, faults, clock).
    seed : int, optional
    **driver_options
    """

    def __init__(
        self,
        device: str = "aurora",
        transport: str | None = None,
        *,
        scenario=None,
        seed: int | None = None,
        dev: str = "ndi0",
        **driver_options,
    ):
        if not isinstance(device, str) or device not in PROFILES:
            raise InputError(f"device must be one of {sorted(PROFILES)}; got {device!r}")
        transport = transport or ("tcp:0" if device == "vega" else "pty")
        super().__init__("", (), dev=dev, **driver_options)
        self.device, self.transport, self.scenario, self.seed = device, transport, scenario, seed
        self.emulator: EmulatorProcess | None = None

    def start(self) -> None:
        self.emulator = EmulatorProcess(self.device, self.transport, scenario=self.scenario, seed=self.seed)
        self.url = self.emulator.url
        if self.emulator.device_path is not None:  # a pty: found again by its USB identity after a replug
            self.options.setdefault("port_finder", self.emulator.comports)
        self.tools = [ToolSpec(n, rom=self.emulator.roms.get(n)) for n in self.emulator.tools]
        try:
            super().start()
        except BaseException:
            self.emulator.close()
            raise

    def _no_tools(self, info) -> str:
        return (
            f"no tools enabled: the {self.device} emulator's scenario has no tool to track: give it one in "
            "its 'tools' (or leave 'tools' and 'n_tools' out for the default two)"
        )

    def poll(self) -> TrackerFrame:
        try:
            return super().poll()
        except DeviceError as exc:
            gone = self.emulator.exit_error() if self.emulator is not None else None
            if gone is not None:  # the device failed because its process did: say why it ended
                raise gone from exc
            raise

    def stop(self) -> None:
        super().stop()
        if self.emulator is not None:
            self.emulator.close()
            self.emulator = None

    def poll_at(self, t_s: float, *, margin_s: float = 0.0) -> TrackerFrame:
        """Advance the emulator's virtual clock to scene time ``t_s`` (plus ``margin_s``) and poll once.

        For scripted protocols on a virtual clock (the papers' recorded datasets): the emulated device
        samples its scene at ``t_s`` however fast the computer runs. ``margin_s`` lands the poll just
        after an instant (the clock is advanced by ``t_s - now + margin_s``).

        Parameters
        ----------
        t_s : float
            Scene time to poll at (s), not earlier than the emulator's present.
        margin_s : float

        Returns
        -------
        TrackerFrame

        Raises
        ------
        InputError
            The source is not started, or ``t_s`` is in the emulator's past.
        """
        self.advance_to(t_s, margin_s=margin_s)
        return self.poll()

    def advance_to(self, t_s: float, *, margin_s: float = 0.0) -> None:
        """Advance the emulator's virtual clock to scene time ``t_s`` (plus ``margin_s``), without polling.

        What a scripted operator does between captures on a virtual clock: the scene moves on to the
        instant, and whatever polls next (a live acquisition's own :meth:`poll`) reads the device there.

        Raises
        ------
        InputError
            The source is not started, or ``t_s`` is in the emulator's past.
        """
        if self.emulator is None:
            raise InputError("the source is not started; use it in a 'with' block or call start()")
        now = float(self.emulator.control("get_state")["t_s"])
        if t_s < now:
            raise InputError(f"cannot go to {t_s:.3f} s: the emulator is at {now:.3f} s already")
        self.emulator.control("advance", dt_s=t_s - now + margin_s)

    def describe(self) -> dict:
        return {**super().describe(), "source": "emulated", "profile": self.device}


class ReplayTrackerSource(TrackerSource):
    """Frames of a recorded session, exactly as recorded.

    Parameters
    ----------
    session : Session or str or Path
    dev : str
        Tracker device in the session.
    mode : {"asfast", "realtime"}
    speed : float
        Real-time playback speed factor (2: twice as fast).
    include_dup : bool
        Also replay polls whose every tool repeated its previous frame number.
    """

    def __init__(
        self,
        session,
        dev: str = "ndi0",
        *,
        mode: str = "asfast",
        speed: float = 1.0,
        include_dup: bool = True,
    ):
        if mode not in ("asfast", "realtime"):
            raise InputError(f"mode must be 'asfast' or 'realtime'; got {mode!r}")
        if not speed > 0:
            raise InputError(f"speed must be > 0; got {speed!r}")
        self.session = session if isinstance(session, Session) else Session(Path(session))
        self.dev, self.mode, self.speed, self.include_dup = dev, mode, float(speed), include_dup
        self.err_kind = self.session.manifest.get("devices", {}).get(dev, {}).get("err_kind", "")
        self._frames: list[TrackerFrame] = []
        self._i = 0

    def start(self) -> None:
        frames = self.session.tracker_frames(self.dev)
        self._frames = frames if self.include_dup else [f for f in frames if not f.dup.all()]
        if not self._frames:
            raise InputError(
                f"session {self.session.path} has no frames of tracker {self.dev!r}; "
                f"its trackers are {self.session.trackers}"
            )
        self._i = 0
        self._t0_host = time.monotonic()

    def __len__(self) -> int:
        return len(self._frames)

    def poll(self) -> TrackerFrame:
        if self._i >= len(self._frames):
            raise EndOfStream(f"replay of {self.session.path} ended after {len(self._frames)} frames")
        f = self._frames[self._i]
        if self.mode == "realtime":
            due = self._t0_host + (f.t_rx_ns - self._frames[0].t_rx_ns) * 1e-9 / self.speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        self._i += 1
        return f

    def describe(self) -> dict:
        return {
            "kind": "tracker",
            "source": "replay",
            "session": str(self.session.path),
            "replayed_dev": self.dev,
            "err_kind": self.err_kind,
        }


def recorded_frames(session, dev: str = "ndi0") -> dict[int, TrackerFrame]:
    """Every recorded frame of tracker ``dev``, by its poll sequence number, replayed as recorded.

    For experiments whose session events point at polls by ``seq`` (a labelled capture, an image's
    tracker pose): the frames come through :class:`ReplayTrackerSource`, exactly as a replay yields them.

    Parameters
    ----------
    session : Session or str or Path
    dev : str

    Returns
    -------
    dict of int to TrackerFrame

    Raises
    ------
    InputError
        The session has no frames of ``dev``.
    """
    with ReplayTrackerSource(session, dev) as src:
        return {f.seq: f for f in src}
