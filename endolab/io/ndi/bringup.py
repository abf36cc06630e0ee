"""Bring-up of an NDI device, the part of :class:`~endolab.io.ndi.driver.NdiTracker` that
:meth:`~endolab.io.ndi.driver.NdiTracker.connect` runs: the fast ``INIT`` probe or a BREAK, ``APIREV``,
``VER``, the device's ``Info.Timeout.*`` and frame rate, the BX/TX choice, and ``COMM`` to the
requested baud rate (module docstring of :mod:`endolab.io.ndi.driver`, "Timeouts" and "Time").

:class:`BringUpMixin` is one of :class:`~endolab.io.ndi.driver.NdiTracker`'s bases; it works on the
tracker's state (``link``, ``info``, ``timeouts``, ``clock``, ``command``, ``_resync``, ``_event``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from ...errors import DeviceError, InputError
from .link import PORT_ERRORS
from .protocol import (
    FramingError,
    LinkLost,
    MonitorConnectionError,
    ReplyCRCError,
    ReplyTimeout,
    UnexpectedReset,
)
from .timesync import FrameClock

__all__ = ["BringUpMixin", "DeviceInfo", "COMM_BAUD_CODES", "BX_QUIRK_FREEZE_TAGS"]

#: ``COMM`` baud characters [AUR p.29; VEGA p.74]. 14 400 and 19 200 are not offered: NDI USB links
#: alias 19 200 to 1.2 Mbaud and 14 400 was rejected in PLUS's tests (spec A.5).
COMM_BAUD_CODES = {9600: "0", 38400: "3", 57600: "4", 115200: "5", 921600: "6", 1228739: "7", 230400: "A"}

#: Firmware on which BX misbehaves in the field (scikit-surgery's TX list, spec A.15): TX is used.
BX_QUIRK_FREEZE_TAGS = (
    "AURORA Rev 007",
    "AURORA Rev 008",
    "Polaris Vega 008",
    "Polaris Spectra Rev 006",
    "Polaris Spectra Rev 007",
)

_MAX_DEVICE_TIMEOUT_S = 60.0  # a device value above this is taken as a typo and ignored


@dataclass
class DeviceInfo:
    """What the device said about itself at connect."""

    apirev: str | None = None
    family: str | None = None  # "aurora" | "polaris"
    ver0: str | None = None
    freeze_tag: str | None = None
    ver4: str | None = None
    ver5: str | None = None
    baud: int | None = None
    network: bool = False
    frame_rate_hz: float | None = None
    command_timeouts_s: dict = field(default_factory=dict)
    timeouts_source: str = "default"
    role: str = "master"
    usb: dict | None = None


class BringUpMixin:
    """Connect and bring-up of :class:`~endolab.io.ndi.driver.NdiTracker` (module docstring)."""

    def connect(self) -> DeviceInfo:
        """Open (if needed) and bring the device up: probe or BREAK, INIT, APIREV, COMM, VER."""
        if self._link is None:
            self.open()
        try:
            if self.monitor:
                pass  # INIT is a configuring command: the Master has initialised the device
            elif self.network:
                self.command("INIT", timeout=self.timeouts.long_s)
            else:
                self._serial_init()
        except (ReplyTimeout, ReplyCRCError, FramingError) as exc:
            raise type(exc)(self._unanswered(exc)) from exc
        self._identify()
        if not self.network and self.baud != self.link.port.baudrate:
            self._change_baud(self.baud)
        self.info.baud = None if self.network else self.link.port.baudrate
        self._event("connect", **{k: v for k, v in self.info.__dict__.items() if k != "ver0"})
        return self.info

    def _unanswered(self, exc: DeviceError) -> str:
        """What to check when INIT got no valid answer at connect."""
        how = "no answer" if isinstance(exc, ReplyTimeout) else f"no valid answer ({exc})"
        tried = "" if self.network else " at 9600 baud, after a BREAK"
        return (
            f"{self.dev}: the device at {self.port_url} gave {how} to INIT{tried}; check that it is switched "
            f"on and connected, that {self.port_url} is its port or address ('endolab devices' lists the "
            "serial ports and probes them), the cable, and that no other program is talking to it"
        )

    def _probe(self) -> bool:
        try:
            self.link.drain(quiet_s=0.005, max_s=self.wait_s(0.05))
            self.command("INIT", timeout=self.timeouts.probe_s, retries=0)
            return True
        except DeviceError:
            return False

    def _serial_init(self) -> None:
        for baud in dict.fromkeys((self.link.port.baudrate, 9600, self.baud)):
            self._set_baud(baud)
            if self._probe():
                return
        self._set_baud(9600)
        self.send_break()
        self.command("INIT")

    def _set_baud(self, baud: int, rtscts: bool = False) -> None:
        """Set the host port's rate; a port that vanished (termios EIO) is a :class:`LinkLost`."""
        try:
            self.link.port.baudrate = baud
            self.link.port.rtscts = rtscts
        except PORT_ERRORS as exc:
            raise LinkLost(f"cannot set {baud} baud on {self.url} ({exc}); the port disappeared") from exc

    def send_break(self) -> None:
        """Serial BREAK: hard reset of the device to 9600 8N1; waits for its ``RESET`` reply."""
        self.stats.breaks += 1
        self._event("break")
        self.tracking = False
        self._set_baud(9600)
        try:
            self.link.port.send_break(0.25)
        except PORT_ERRORS as exc:
            raise LinkLost(f"BREAK failed on {self.url} ({exc})") from exc
        deadline = self.deadline(self.timeouts.reset_s)
        try:
            while True:
                reply = self.link.read_ascii(deadline, "BREAK")
                if reply.text == "RESET":
                    return
        except (ReplyTimeout, ReplyCRCError, FramingError):
            # a pty or socket cannot carry a BREAK: carry on at 9600 and let INIT decide
            self._event("break_unanswered")

    def _identify(self) -> None:
        info = self.info
        self._read_timeouts()
        info.apirev = self._try("APIREV")
        if info.apirev:
            info.family = {"D": "aurora", "G": "polaris"}.get(info.apirev[:1].upper())
        info.ver0 = self._try("VER", "0")
        if info.ver0:
            for line in info.ver0.splitlines():
                if line.lower().startswith("freeze tag"):
                    info.freeze_tag = line.split(":", 1)[1].strip()
        info.ver4, info.ver5 = self._try("VER", "4"), self._try("VER", "5")
        self._frame_step = 8 if info.family == "aurora" else 1
        self._set_frame_rate()
        if self.reply_pref == "auto":
            tag = (info.freeze_tag or "").lower()
            quirk = bool(tag) and any(q.lower() in tag for q in BX_QUIRK_FREEZE_TAGS)
            self._use_bx = not quirk
            if quirk:
                self._event("reply_mode", mode="TX", reason=f"BX quirk firmware {info.freeze_tag!r}")

    def _read_timeouts(self) -> None:
        """``GET:Info.Timeout.*`` -> per-command timeouts; the documented defaults if unsupported."""
        try:
            text = self.command("GET", "Info.Timeout.*", timeout=self.timeouts.command_s).text
        except DeviceError as exc:
            if isinstance(exc, (LinkLost, UnexpectedReset, MonitorConnectionError)):
                raise
            self.info.command_timeouts_s, self.info.timeouts_source = {}, "default"
            self._event("timeouts_default", error=str(exc))
            return
        found = {}
        for line in text.splitlines():
            key, _, value = line.partition("=")
            name = key.strip().rpartition(".")[2].upper()
            try:
                v = float(value)
            except ValueError:
                continue
            if key.strip().startswith("Info.Timeout.") and 0 < v <= _MAX_DEVICE_TIMEOUT_S:
                found[name] = v
        self.info.command_timeouts_s = found
        self.info.timeouts_source = "device" if found else "default"
        self._event("timeouts", source=self.info.timeouts_source, timeouts_s=found)

    def _set_frame_rate(self) -> None:
        """Nominal frame rate (spec A.12) for the clock model: the device's key, else the family's."""
        rate = None
        text = self._try("GET", "Param.Tracking.Frame Frequency") if self.info.family == "polaris" else None
        if text:
            try:
                rate = float(text.strip().partition("=")[2])
            except ValueError:
                rate = None
        if rate is None:
            tag = (self.info.freeze_tag or "").lower()
            rate = 40.0 if self.info.family == "aurora" else 20.0 if "vicra" in tag else 60.0
        self.info.frame_rate_hz = rate
        self.clock = FrameClock(1e9 / rate / self._frame_step)

    def _try(self, name: str, params: str = "") -> str | None:
        try:
            return self.command(name, params).text
        except DeviceError as exc:
            if isinstance(exc, (LinkLost, UnexpectedReset)):
                raise
            self._event("identify_failed", command=f"{name}:{params}", error=str(exc))
            return None

    def _comm_params(self, baud: int) -> str:
        code = COMM_BAUD_CODES[baud]
        if code == "A" and self.info.family == "polaris":
            raise InputError("baud 230400 is an Aurora rate; a Polaris/Vega needs 115200, 921600 or 1228739")
        if code == "7" and self.info.family == "aurora":
            raise InputError("baud 1228739 is a Polaris/Vega rate; an Aurora needs 115200, 230400 or 921600")
        return f"{code}000{1 if self.rtscts else 0}"

    def _change_baud(self, baud: int) -> None:
        params = self._comm_params(baud)
        for attempt in range(2):
            self.command("COMM", params)
            time.sleep(self.wait_s(self.timeouts.settle_s))
            self._set_baud(baud, rtscts=self.rtscts)
            try:
                self._resync()
                self._event("comm", baud=baud, rtscts=self.rtscts)
                return
            except DeviceError as exc:
                if isinstance(exc, LinkLost):
                    raise
                self._event("comm_failed", baud=baud, attempt=attempt, error=str(exc))
                self._set_baud(9600)
                if not self._probe():
                    self.send_break()
                    self.command("INIT")
        raise DeviceError(
            f"{self.dev}: the device did not answer at {baud} baud after COMM {params}; "
            "try a lower baud, enable rtscts, or check the cable"
        )
