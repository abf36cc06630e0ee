"""NDI Combined API driver: Aurora and Polaris Spectra/Vicra over serial, Polaris Vega over TCP.

Usage::

    with NdiTracker("/dev/ttyUSB0", tools=[ToolSpec("scope"), ToolSpec("ref")]) as trk:
        trk.connect()          # probe / BREAK, INIT, APIREV, COMM (serial), VER
        trk.setup_tools()      # PHSR/PHF, PHRQ+PVWR (.rom), PINIT, PENA
        trk.start()            # TSTART
        frame = trk.poll()     # BX (TX fallback) -> TrackerFrame

``url`` is anything :func:`serial.serial_for_url` opens: a device path, a pty, or
``socket://host:8765`` for a Vega (no BREAK, no COMM on TCP: recovery is reconnect + re-bring-up).

Failure policy (spec sections A.11, A.15): every reply's CRC is checked. A CRC error, framing error
or timeout during tracking is counted, the link is resynchronised (drain, then ``ECHO`` with a nonce
until the echo comes back) and the poll is retried; after ``max_retries`` failures, or when the
port fails, the driver reconnects (reopen, bring-up, tool setup, ``TSTART``) with backoff, all of it
within ``Timeouts.reconnect_s``; the reconnected poll has its retries again, and a second
exhaustion raises. ``ERROR04`` (the device received a damaged command) resends the command once, a
second one raises. An unrequested ``RESET`` triggers the same bring-up. Device errors raise
:class:`~endolab.errors.DeviceError` with the code and its documented meaning; warnings are logged
as events and counted. A pose is never returned from a reply that failed a check.

Single master (spec A.4, A.15): one tracker object owns a device. A serial port is opened with an
exclusive lock; a second Master :class:`NdiTracker` to the same TCP device in one process is
refused. ``ERROR39`` -- another host is the Vega's Master -- raises
:class:`~endolab.io.ndi.protocol.MonitorConnectionError` at once: no retry, no reconnect.

Monitor (``role="monitor"``, Vega over TCP only; spec A.4 [VEGA p.7, p.146, p.179]): a read-only
connection beside the host that tracks. A Vega connection is a Monitor until it sends a
configuring command, so a monitor never sends one -- not ``INIT``, ``PHRQ``/``PVWR``/``PINIT``/
``PENA``/``PHF``, ``TSTART`` or ``TSTOP`` -- only queries (``APIREV``, ``VER``, ``GET``,
``GETINFO``, ``ECHO``, ``PHSR``, ``PHINF``) and ``TX``/``BX``; anything else raises
:class:`~endolab.errors.InputError` before it is sent. :meth:`setup_tools` reads the enabled
handles (``PHSR:04``) and names them by the part number of their tool (``PHINF`` option 0004
against the part number in each :class:`ToolSpec` ``.rom``, bytes 592-611, spec A.7), else
``portXX``; :meth:`start` checks that the Master is tracking; :meth:`close` does not stop it. When
the Master stops tracking, :meth:`poll` raises a :class:`~endolab.errors.DeviceError` (code ``0C``)
instead of reconnecting.

USB replug (spec B.8 ``usb_replug``): a serial port is identified when opened (its USB VID:PID,
serial number and location, from ``port_finder`` = ``serial.tools.list_ports.comports``);
:meth:`reconnect` looks that identity up again and opens the node that carries it now, which may
be a new one (:mod:`~endolab.io.ndi.ports`). A port without a USB identity is reopened by its URL.

Dropped frames (:class:`~endolab.io.ndi.link.LinkStats`): a frame is dropped when its frame
number (per tool) never arrives. Gaps are counted within a tracking run and across a recovery
(reconnect, re-enumeration) as long as the device's frame counter went on counting; if it was
restarted the gap cannot be counted and ``uncounted_gaps`` says so.

Timeouts (spec A.5, A.16 item 4): at bring-up the driver reads ``GET:Info.Timeout.*`` and waits
``device value x Timeouts.device_factor + Timeouts.margin_s`` for each listed command; a device
without the keys (or without ``GET``) gets the documented defaults of :class:`Timeouts`
(``DeviceInfo.timeouts_source`` says which applied).

Time (spec C.7): every new frame number feeds :attr:`NdiTracker.clock`, an online robust fit of
host receive time against frame number (:mod:`~endolab.io.ndi.timesync`); :meth:`NdiTracker.frame_time_ns`
dates frames by it, and :meth:`NdiTracker.clock_fit` reports period, drift (ppm) and jitter.

Code: :class:`NdiTracker` here owns the port, the commands and the recovery (open, close, command,
resync, reconnect); its bases hold the rest of the protocol: :class:`~endolab.io.ndi.bringup.BringUpMixin`
(:meth:`~NdiTracker.connect`), :class:`~endolab.io.ndi.tool_setup.ToolSetupMixin`
(:meth:`~NdiTracker.setup_tools`) and :class:`~endolab.io.ndi.polling.PollingMixin`
(:meth:`~NdiTracker.start`, :meth:`~NdiTracker.poll`, :meth:`~NdiTracker.stop`, frame accounting).
"""

from __future__ import annotations

import collections
import os
import secrets
import socket
import time
import weakref
from dataclasses import dataclass

import serial

from ...errors import DeviceError, InputError
from .bringup import BX_QUIRK_FREEZE_TAGS, COMM_BAUD_CODES, BringUpMixin, DeviceInfo
from .link import PORT_ERRORS, Link, LinkStats, Transcript
from .polling import PollingMixin
from .ports import AmbiguousPortError, PortIdentity, identify_port, locate_port, system_comports
from .protocol import (
    OPT_OUT_OF_VOLUME,
    OPT_TRANSFORMS,
    WARNING_MEANINGS,
    LinkLost,
    MonitorConnectionError,
    NdiLinkError,
    UnexpectedReset,
    encode_command,
)
from .timesync import FrameClock
from .tool_setup import ToolSetupMixin, ToolSpec, rom_part_number

__all__ = [
    "NdiTracker",
    "ToolSpec",
    "Timeouts",
    "DeviceInfo",
    "COMM_BAUD_CODES",
    "BX_QUIRK_FREEZE_TAGS",
    "probe",
    "ProbeResult",
    "MONITOR_COMMANDS",
    "rom_part_number",
]

_LONG_COMMANDS = ("INIT", "PINIT", "PENA", "TSTART", "TSTOP", "RESET")
#: What a Monitor connection sends: queries and tracking replies, nothing that configures (A.4).
MONITOR_COMMANDS = frozenset(("APIREV", "VER", "GET", "GETINFO", "ECHO", "PHSR", "PHINF", "TX", "BX"))
# TCP devices owned by a tracker of this process (single master, spec A.15)
_NETWORK_OWNERS: weakref.WeakValueDictionary = weakref.WeakValueDictionary()


@dataclass(frozen=True)
class Timeouts:
    """Deadlines (s) of the driver. Defaults from spec A.5; :meth:`scaled` for virtual-clock tests.

    Attributes
    ----------
    command_s : ordinary command.   long_s : INIT, PINIT, PENA, TSTART, TSTOP.
    reset_s : wait for ``RESET`` after a BREAK.   probe_s : fast INIT probe at connect.
    settle_s : pause after ``COMM`` before switching the host's baud rate.
    poll_s : one TX/BX poll.   reconnect_s : total budget of one reconnect.
    device_factor : host seconds per device second of an ``Info.Timeout.*`` value (1 on hardware).
    margin_s : added to a device-reported timeout (transmission and host scheduling).
    """

    command_s: float = 1.0
    long_s: float = 6.0
    reset_s: float = 13.0
    probe_s: float = 0.2
    settle_s: float = 0.1
    poll_s: float = 0.5
    reconnect_s: float = 20.0
    device_factor: float = 1.0
    margin_s: float = 0.5

    def scaled(self, factor: float) -> Timeouts:
        """All deadlines multiplied by ``factor`` (e.g. 0.05 against an emulator whose clock runs 20x)."""
        return Timeouts(**{k: v * factor for k, v in self.__dict__.items()})


def _check_network_url(url: str) -> None:
    """``socket://HOST:PORT`` (or ``tcp://``) with a port number 1-65535, else :class:`InputError`."""
    address = url.split("://", 1)[1].split("?", 1)[0].rstrip("/")  # pyserial allows ?logging=...
    host, sep, port = address.rpartition(":")
    if not (sep and host and port.isascii() and port.isdigit() and 0 < int(port) < 65536):
        raise InputError(
            f"url must be socket://HOST:PORT with a port number 1-65535 (a Vega listens on 8765); got {url!r}"
        )


def _no_delay(port) -> None:
    """TCP_NODELAY on a ``socket://`` port: a command is one small segment that must not wait for an ACK."""
    sock = getattr(port, "_socket", None)  # pyserial's socket handler keeps it there
    if sock is not None:
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass


class NdiTracker(BringUpMixin, ToolSetupMixin, PollingMixin):
    """A connection to one NDI tracker.

    Parameters
    ----------
    url : str
        Serial device path, pty path, or ``socket://host:port`` (Vega: port 8765).
    tools : sequence of ToolSpec
        Tools to set up by :meth:`setup_tools`.
    baud : int
        Serial rate after ``COMM`` (one of :data:`COMM_BAUD_CODES`); ignored on TCP.
    rtscts : bool
        Hardware handshake (NDI recommends it at high rates).
    reply : {"auto", "BX", "TX"}
        Tracking reply; ``"auto"`` uses BX except on firmware listed in :data:`BX_QUIRK_FREEZE_TAGS`.
        BX falls back to TX if the device rejects it.
    report_out_of_volume : bool
        Request option 0800: transforms of tools (partly) out of volume are reported with state
        ``"OOV"`` (their ``T_tracker_tool`` stays NaN; raw values are kept).
    timeouts : Timeouts
    max_retries : int
        Resynchronised retries of one poll before a reconnect.
    dev : str
        Device name in frames and events.
    opener : callable
        ``serial.serial_for_url``-compatible factory (tests inject fakes).
    clock_ns : callable
        Host clock of ``t_tx_ns``/``t_rx_ns`` (default ``time.monotonic_ns``; tests inject simulated time).
    transcript : str or Path, optional
        Append every wire byte to this JSON-lines file (:class:`~endolab.io.ndi.link.Transcript`).
    role : {"master", "monitor"}
        ``"monitor"``: a read-only Vega connection beside another host that tracks (module
        docstring); TCP only -- over serial the host is always Master [VEGA p.7].
    port_finder : callable, optional
        Lists the serial ports (``serial.tools.list_ports.comports()``-style records) to re-find a
        USB device after a replug; default the system's.
        :meth:`endolab.io.emulator_process.EmulatorProcess.comports` lists the emulator's.
    """

    def __init__(
        self,
        url: str,
        *,
        tools=(),
        baud: int = 115200,
        rtscts: bool = False,
        reply: str = "auto",
        report_out_of_volume: bool = False,
        timeouts: Timeouts = Timeouts(),
        max_retries: int = 2,
        dev: str = "ndi0",
        opener=serial.serial_for_url,
        clock_ns=time.monotonic_ns,
        transcript=None,
        role: str = "master",
        port_finder=None,
    ):
        if role not in ("master", "monitor"):
            raise InputError(f"role must be 'master' or 'monitor'; got {role!r}")
        if role == "monitor" and not url.startswith(("socket://", "tcp://")):
            raise InputError(
                f"role='monitor' needs a TCP device (socket://host:8765); over serial {url!r} the host "
                "is always the Master [VEGA p.7]"
            )
        if url.startswith(("socket://", "tcp://")):
            _check_network_url(url)
        if baud not in COMM_BAUD_CODES:
            raise InputError(
                f"baud must be one of {sorted(COMM_BAUD_CODES)}; got {baud!r} (14400 and 19200 are never "
                "offered: NDI's USB converters alias 19200 to 1.2 Mbaud)"
            )
        if reply not in ("auto", "BX", "TX"):
            raise InputError(f"reply must be 'auto', 'BX' or 'TX'; got {reply!r}")
        self.url, self.baud, self.rtscts, self.reply_pref = url, baud, rtscts, reply
        self.tools = tuple(tools)
        names = [t.name for t in self.tools]
        if len(set(names)) != len(names):
            raise InputError(f"tool names must be unique; got {names}")
        self.options = OPT_TRANSFORMS | (OPT_OUT_OF_VOLUME if report_out_of_volume else 0)
        self.timeouts, self.max_retries, self.dev, self._opener = timeouts, int(max_retries), dev, opener
        self.network = url.startswith(("socket://", "tcp://"))
        self.stats = LinkStats()
        self.info = DeviceInfo(network=self.network)
        self.events: collections.deque = collections.deque(maxlen=100_000)
        self.handles: dict[int, str] = {}
        self.tracking = False
        self._link: Link | None = None
        self._use_bx = reply != "TX"
        self._seq = 0
        self._last_frame: dict[int, int] = {}
        self._frame_step = 1
        self._reenumerate_pending = False
        self._alerts_pending = False
        self._clock_ns = clock_ns
        self._transcript_path = transcript
        self._transcript: Transcript | None = None
        self.clock = FrameClock()
        self.role = role
        self.info.role = role
        self.port_url = url  # what open() opens: ``url``, or where the device reappeared after a replug
        self.port_identity: PortIdentity | None = None
        self._finder = port_finder or system_comports
        self._held_frames: dict[str, tuple[int, int]] = {}  # tool -> (frame, host ns) across a recovery
        self._last_rx_ns: int | None = None  # host time of the last reply that carried frames
        self._budget_end: float | None = None  # time.monotonic() at which a reconnect must give up

    @property
    def monitor(self) -> bool:
        """True for a read-only Monitor connection (``role="monitor"``)."""
        return self.role == "monitor"

    # ---- context / lifecycle ------------------------------------------------------------------------

    def __enter__(self) -> NdiTracker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        """Open the port at 9600 8N1 (the device's power-up setting), as the device's only owner."""
        url = self.port_url.replace("tcp://", "socket://", 1)
        self._claim(url)
        if not self.network and self.port_identity is None:
            self.port_identity = identify_port(self.port_url, self._finder)
            if self.port_identity is not None:
                self.info.usb = self.port_identity.as_dict()
                self._event("port_identity", **self.port_identity.as_dict())
        extra = {} if self.network else {"exclusive": True}  # flock: one process per serial port
        try:
            port = self._opener(
                url,
                baudrate=9600,
                bytesize=8,
                parity="N",
                stopbits=1,
                rtscts=False,
                xonxoff=False,
                timeout=0.02,
                **extra,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            check = (
                "check the address and port (a Vega listens on 8765), that the device is switched on and "
                "reachable, or that the emulator is running"
                if self.network
                else "check the path, permissions (dialout), that no other program holds the port, or that "
                "the emulator/device is running"
            )
            raise LinkLost(f"cannot open {self.port_url!r} ({exc}); {check}") from exc
        _no_delay(port)
        if self._transcript_path is not None and self._transcript is None:
            self._transcript = Transcript(self._transcript_path)
        self._link = Link(port, self.stats, self._transcript)

    def _claim(self, url: str) -> None:
        if not self.network or self.monitor:  # Monitors only read: any number may sit beside the Master
            return
        owner = _NETWORK_OWNERS.get(url)
        if owner is not None and owner is not self:
            raise InputError(
                f"{url} is already connected by tracker {owner.dev!r} of this process; a second "
                "connection would be a Vega Monitor (its configuring commands answer ERROR39): "
                "share that NdiTracker or close() it first"
            )
        _NETWORK_OWNERS[url] = self

    def close(self) -> None:
        """Stop tracking if possible and close the port (never raises)."""
        if self._link is None:
            return
        try:
            if self.tracking and not self.monitor:  # a Monitor leaves the Master's tracking alone
                self.command("TSTOP", retries=0)
        except (DeviceError, OSError):
            pass
        self.tracking = False
        try:
            self._link.port.close()
        except PORT_ERRORS:
            pass
        self._link = None
        url = self.url.replace("tcp://", "socket://", 1)
        if _NETWORK_OWNERS.get(url) is self:
            del _NETWORK_OWNERS[url]
        if self._transcript is not None:
            self._transcript.close()
            self._transcript = None

    @property
    def link(self) -> Link:
        if self._link is None:
            raise DeviceError(f"{self.dev}: not connected; call connect() first")
        return self._link

    def drain_events(self) -> list[dict]:
        """Events since the last call (state changes, errors, warnings, recoveries), oldest first."""
        out = list(self.events)
        self.events.clear()
        return out

    def _event(self, kind: str, **detail) -> None:
        self.events.append({"t_ns": time.monotonic_ns(), "dev": self.dev, "type": kind, "detail": detail})

    # ---- commands -----------------------------------------------------------------------------------

    def command_timeout_s(self, name: str) -> float:
        """Host deadline (s) of command ``name``: from the device's ``Info.Timeout.*`` or the defaults."""
        device_s = self.info.command_timeouts_s.get(name.upper())
        if device_s is not None:
            return device_s * self.timeouts.device_factor + self.timeouts.margin_s
        return self.timeouts.long_s if name.upper() in _LONG_COMMANDS else self.timeouts.command_s

    def deadline(self, seconds: float) -> float:
        """``time.monotonic() + seconds``, cut to the end of the running reconnect's budget.

        Every wait of the driver ends at such a deadline, so a reconnect (whose attempts wait for
        probes, a BREAK's ``RESET`` and commands) never outlasts ``Timeouts.reconnect_s``.
        """
        end = time.monotonic() + seconds
        return end if self._budget_end is None else min(end, self._budget_end)

    def wait_s(self, seconds: float) -> float:
        """``seconds``, or less if the running reconnect's budget ends sooner (:meth:`deadline`)."""
        if self._budget_end is None:
            return seconds
        return max(min(seconds, self._budget_end - time.monotonic()), 0.0)

    def command(
        self, name: str, params: str = "", *, timeout: float | None = None, retries: int | None = None
    ):
        """Send one ASCII command and return its checked :class:`~endolab.io.ndi.protocol.Reply`.

        ``ERROR04`` (the device saw a bad command CRC) and link errors are retried ``retries`` times
        (default ``max_retries``) after a resync; other device errors raise at once.
        """
        if self.monitor and name.upper() not in MONITOR_COMMANDS:
            raise InputError(
                f"{self.dev}: a Monitor connection never sends {name.upper()} (it would configure the "
                f"device or take the Master role); it sends only {sorted(MONITOR_COMMANDS)}"
            )
        retries = self.max_retries if retries is None else retries
        deadline_s = self.command_timeout_s(name) if timeout is None else timeout
        last: Exception | None = None
        for attempt in range(retries + 1):
            try:
                self.link.write(encode_command(name, params))
                reply = self.link.read_ascii(self.deadline(deadline_s), f"{name}:{params}")
            except DeviceError as exc:
                if isinstance(exc, (LinkLost, UnexpectedReset)) or (
                    exc.code not in ("04",) and not isinstance(exc, NdiLinkError)
                ):
                    raise
                last = exc
                self._event("retry", command=name, error=str(exc), attempt=attempt)
                if attempt < retries:
                    self._resync()
                continue
            if reply.warning:
                self.stats.warnings += 1
                self._event(
                    "warning",
                    command=name,
                    code=reply.warning,
                    meaning=WARNING_MEANINGS.get(reply.warning, "undocumented warning"),
                )
            return reply
        raise last

    def _resync(self) -> None:
        """Drain the line, then ``ECHO`` a nonce and discard every byte until its checked echo."""
        self.stats.resyncs += 1
        self.link.drain(max_s=self.wait_s(1.0))
        nonce = secrets.token_hex(4).upper()
        self.link.write(encode_command("ECHO", nonce))
        skipped = self.link.read_echo(nonce, self.deadline(self.timeouts.command_s))
        self._event("resync", nonce=nonce, skipped_bytes=skipped)

    # ---- recovery -----------------------------------------------------------------------------------

    def reconnect(self, *, resume_tracking: bool = True) -> None:
        """Close, reopen with backoff, bring up, set the tools up again and (by default) resume tracking.

        The whole of it, every attempt's waits included, ends within ``Timeouts.reconnect_s``
        (:meth:`deadline`); then :class:`~endolab.errors.DeviceError` says why the last attempt failed.
        """
        self.stats.reconnects += 1
        self._event("reconnect")
        self._budget_end = time.monotonic() + self.timeouts.reconnect_s
        try:
            self._reconnect_attempts(resume_tracking)
        finally:
            self._budget_end = None

    def _reconnect_attempts(self, was_tracking: bool) -> None:
        end = self._budget_end
        delay = 0.01
        while True:
            if self._link is not None:
                try:
                    self._link.port.close()
                except PORT_ERRORS:
                    pass
                self._link = None
            self.tracking = False
            self._hold_frames()
            self.clock.reset()
            try:
                self._relocate()
                self.connect()
                self.setup_tools()
                if was_tracking:
                    self.start()
                self._event("reconnected")
                return
            except DeviceError as exc:
                if isinstance(exc, (MonitorConnectionError, AmbiguousPortError)):
                    raise  # another host is Master / the device cannot be told apart: retrying cannot help
                if self.monitor and exc.code in ("0C", "10"):
                    raise  # the Master is not tracking: a Monitor cannot change that
                if time.monotonic() + delay > end:
                    raise DeviceError(
                        f"{self.dev}: reconnect to {self.url} failed for "
                        f"{self.timeouts.reconnect_s:.3g} s: {exc}"
                    ) from exc
                time.sleep(delay)
                delay = min(delay * 2, 1.0)

    def _relocate(self) -> None:
        """Before reopening a USB serial device: find the node that carries its identity now (replug)."""
        if self.port_identity is None:
            return
        path = locate_port(self.port_identity, self._finder)
        if os.path.realpath(path) == os.path.realpath(self.url) and os.path.exists(self.url):
            path = self.url  # the name the user gave still leads to the device (e.g. a by-id link)
        if path != self.port_url:
            self.stats.replugs += 1
            self._event("replug", old=self.port_url, new=path, identity=self.port_identity.describe())
            self.port_url = path


@dataclass(frozen=True)
class ProbeResult:
    """Outcome of :func:`probe`: whether an NDI device answered at ``url`` and what it said."""

    url: str
    found: bool
    apirev: str | None = None
    freeze_tag: str | None = None
    error: str | None = None


def probe(url: str, *, timeout_s: float = 0.3, opener=serial.serial_for_url) -> ProbeResult:
    """Is there an NDI device at ``url``? ``INIT`` at 9600 baud (no BREAK, no COMM), then identify it."""
    trk = NdiTracker(
        url,
        timeouts=Timeouts(command_s=timeout_s, long_s=max(timeout_s, 1.0), probe_s=timeout_s),
        max_retries=0,
        opener=opener,
    )
    try:
        trk.open()
        trk.command("INIT", timeout=max(timeout_s, 1.0) if trk.network else timeout_s, retries=0)
        trk._identify()
        return ProbeResult(url, True, trk.info.apirev, trk.info.freeze_tag)
    except DeviceError as exc:
        return ProbeResult(url, False, error=str(exc))
    finally:
        trk.close()
