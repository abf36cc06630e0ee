"""Tracking with an NDI device, the part of :class:`~endolab.io.ndi.driver.NdiTracker` between
:meth:`~endolab.io.ndi.driver.NdiTracker.start` and :meth:`~endolab.io.ndi.driver.NdiTracker.stop`:
``BX``/``TX`` polls with the retry and fall-back policy, the frames they carry, dropped and duplicate
frames counted per tool (across a recovery too), the frame clock, and the system status bits that ask
for a re-enumeration or an alert read (module docstring of :mod:`endolab.io.ndi.driver`, "Failure
policy", "Dropped frames" and "Time").

:class:`PollingMixin` is one of :class:`~endolab.io.ndi.driver.NdiTracker`'s bases; it works on the
tracker's state (``link``, ``stats``, ``clock``, ``command``, ``reconnect``, ``_resync``, ``_event``).
"""

from __future__ import annotations

import numpy as np

from ...errors import DeviceError, InputError
from ..tracking import TrackerFrame
from .protocol import (
    FramingError,
    LinkLost,
    ReplyCRCError,
    ReplyTimeout,
    TrackingReply,
    UnexpectedReset,
    decode_bx_body,
    decode_tx,
    encode_command,
)
from .timesync import FrameClockFit

__all__ = ["PollingMixin"]

_BX_FALLBACK_CODES = ("01", "33", "C5")


class PollingMixin:
    """Tracking and polling of :class:`~endolab.io.ndi.driver.NdiTracker` (module docstring)."""

    def start(self, options: str = "") -> None:
        """``TSTART`` (Aurora options ``40`` fast mode, ``80`` reset frame counter).

        A Monitor sends nothing that starts tracking; it checks with one tracking reply that the
        Master is tracking, and raises :class:`~endolab.errors.DeviceError` (code ``0C``) if not.
        """
        if self.monitor:
            if options:
                raise InputError("a Monitor cannot choose TSTART options: the Master starts tracking")
            try:
                self._poll_once()
            except DeviceError as exc:
                if exc.code in ("0C", "10"):
                    raise self._not_tracking(exc) from exc
                if not (self._use_bx and exc.code in _BX_FALLBACK_CODES):
                    raise
            self.tracking = True
            self._event("monitor_start")
            return
        self.command("TSTART", options)
        self.tracking = True
        self._event("tstart", options=options)

    def _not_tracking(self, exc: DeviceError) -> DeviceError:
        return DeviceError(
            f"{self.dev}: the device is not tracking (ERROR{exc.code}: {exc.meaning}); a Monitor "
            "only reads -- start tracking from the Master connection",
            code=exc.code,
            meaning=exc.meaning,
        )

    def stop(self) -> None:
        """``TSTOP``: back to setup mode (a Monitor only stops reading)."""
        if self.monitor:
            self.tracking = False
            return
        self.command("TSTOP")
        self.tracking = False
        self._event("tstop")

    def poll(self) -> TrackerFrame:
        """One ``BX`` (or ``TX``) poll, with the recovery policy of :mod:`endolab.io.ndi.driver`
        ("Failure policy").

        The budget of one poll: a damaged, missing or late reply is retried after a resync up to
        ``max_retries`` times; after that, or when the link fails or the device resets, the driver
        reconnects, once, and a successful reconnect gives the poll its ``max_retries`` again.
        ``ERROR04`` (the device received a damaged command) resends the command once (spec A.11).

        Returns
        -------
        TrackerFrame
            Tools in handle order as the device replied; ``dup`` marks repeated frames.

        Raises
        ------
        DeviceError
            A device error that is not a link failure, a second ``ERROR04``, or no valid reply after
            retries and a reconnect.
        """
        if not self.tracking:
            raise DeviceError(f"{self.dev}: not tracking; call start() before poll()")
        if self._reenumerate_pending:
            self._reenumerate()
        failures = 0
        reconnected = resent = False
        while True:
            kind = "BX" if self._use_bx else "TX"
            try:
                frame = self._frame(*self._poll_once())
                if self._alerts_pending:
                    self._read_alerts()
                return frame
            except (ReplyCRCError, FramingError, ReplyTimeout) as exc:
                failures += 1
                self._event(type(exc).__name__, error=str(exc), reply=kind)
                if failures <= self.max_retries:
                    try:
                        self._resync()
                        continue
                    except DeviceError:
                        pass
                why = "no valid reply after a reconnect; check the device and cable"
            except UnexpectedReset as exc:
                self._event("reset", error=str(exc))
                why = "the device reset itself again after a reconnect; check its power supply"
            except LinkLost as exc:
                self._event("disconnect", error=str(exc))
                why = f"the link failed again after a reconnect ({exc})"
            except DeviceError as exc:
                if exc.code == "04":
                    if resent:
                        raise self._rejected_twice(kind, exc) from exc
                    resent = True
                    self._event("retry", command=kind, error=str(exc), attempt=0)
                    continue
                action = self._handle_device_error(exc)
                if action is None:
                    raise
                if action == "retry":
                    continue
                why = (
                    f"the device left tracking mode again after a reconnect (ERROR{exc.code}: {exc.meaning})"
                )
            if reconnected:
                raise DeviceError(f"{self.dev}: {why}")
            self.reconnect()
            reconnected = True
            failures = 0

    def _rejected_twice(self, kind: str, exc: DeviceError) -> DeviceError:
        return DeviceError(
            f"{self.dev}: the device answered {kind} with ERROR04 twice in a row: it received the command "
            "damaged both times (line noise from the host to the device); check the cable and its "
            "connectors, the baud rate, and rtscts at high rates",
            code=exc.code,
            meaning=exc.meaning,
        )

    def _handle_device_error(self, exc: DeviceError) -> str | None:
        """What a device error during tracking asks for: ``"retry"`` (poll again), ``"reconnect"``,
        or None (raise it)."""
        if self._use_bx and exc.code in _BX_FALLBACK_CODES:
            self._use_bx = False
            self._event("reply_mode", mode="TX", reason=f"BX rejected: ERROR{exc.code}")
            return "retry"
        if exc.code in ("0C", "10") and self.monitor:  # the Master stopped: a Monitor cannot restart it
            self.tracking = False
            raise self._not_tracking(exc) from exc
        if exc.code in ("0C", "10"):  # the device left tracking mode: it was reset behind our back
            self._event("state_lost", code=exc.code)
            return "reconnect"
        return None

    def _poll_once(self) -> tuple[TrackingReply, int, int]:
        kind = "BX" if self._use_bx else "TX"
        opts = f"{self.options:04X}"
        deadline = self.deadline(self.timeouts.poll_s)
        if self.link.discard_pending():
            self._event("late_bytes_discarded")
        t_tx = self._clock_ns()
        self.link.write(encode_command(kind, opts))
        if kind == "BX":
            frame, ascii_reply = self.link.read_binary(deadline, "BX")
        else:
            text = self.link.read_ascii(deadline, "TX").text
        try:  # the reply passed its CRCs; a reply that does not decode is a framing error, counted
            if kind == "TX":
                reply = decode_tx(text, self.options)
            elif frame is None:
                raise FramingError(f"BX answered with ASCII {ascii_reply.text[:40]!r}")
            else:
                reply = decode_bx_body(memoryview(frame)[6:-2], self.options)
        except FramingError:
            self.stats.framing_errors += 1
            raise
        return reply, t_tx, self._clock_ns()

    def _frame(self, reply: TrackingReply, t_tx: int, t_rx: int) -> TrackerFrame:
        recs = reply.handles
        k = len(recs)
        q = np.full((k, 4), np.nan)
        t = np.full((k, 3), np.nan)
        err = np.full(k, np.nan)
        pstat = np.full(k, -1, np.int64)
        frame = np.full(k, -1, np.int64)
        dup = np.zeros(k, bool)
        for i, r in enumerate(recs):
            if r.q_wxyz is not None:
                q[i], t[i], err[i] = r.q_wxyz, r.t_mm, r.error
            if r.port_status is not None:
                pstat[i], frame[i] = r.port_status, r.frame
                dup[i] = self._account(r.handle, r.frame)
        self._system_status(reply.system_status)
        self._last_rx_ns = t_rx
        if self.clock.observe([r.frame for r in recs], t_rx) is not None and self.clock.restarts:
            self._note_clock_restart()
        names = tuple(self.handles.get(r.handle, f"port{r.handle:02X}") for r in recs)
        out = TrackerFrame(
            seq=self._seq,
            t_tx_ns=t_tx,
            t_rx_ns=t_rx,
            dev=self.dev,
            tools=names,
            handles=tuple(r.handle for r in recs),
            state=tuple(r.state for r in recs),
            q_wxyz=q,
            t_mm=t,
            error=err,
            port_status=pstat,
            frame=frame,
            system_status=reply.system_status,
            reply=reply.kind,
            dup=dup,
        )
        self._seq += 1
        return out

    def _account(self, handle: int, frame: int) -> bool:
        """Gap accounting per tool; True (a duplicate) when the frame number did not advance."""
        last = self._last_frame.get(handle)
        if last is None:
            self._last_frame[handle] = frame
            held = self._held_frames.pop(self.handles.get(handle, ""), None)
            if held is not None:
                self._count_recovery_gap(self.handles[handle], *held, frame)
            return False
        delta = (frame - last) % (1 << 32)
        if delta == 0 or delta >= 1 << 31:  # repeated, or older than the last (a late, stale reply)
            self.stats.duplicate_frames += 1
            return True
        self._last_frame[handle] = frame
        gap = delta // self._frame_step - 1
        if 0 < gap < 1 << 20:
            self.stats.dropped_frames += gap
        return False

    def _count_recovery_gap(self, name: str, last: int, t_last_ns: int, frame: int) -> None:
        """Frames a tool missed while the driver recovered: counted if the frame counter went on."""
        rate = self.info.frame_rate_hz or 0.0
        elapsed = max(self._clock_ns() - t_last_ns, 0) * 1e-9 * rate  # device frames since then
        delta = (frame - last) % (1 << 32) // self._frame_step
        if 0 < delta <= 1.25 * elapsed + 3:
            gap = delta - 1
            self.stats.dropped_frames += gap
            self.stats.recovery_gap_frames += gap
            self._event("recovery_gap", tool=name, frames=gap)
        elif delta:
            self.stats.uncounted_gaps += 1
            self._event(
                "frame_counter_discontinuity",
                tool=name,
                last=last,
                frame=frame,
                frames_elapsed_est=round(elapsed),
                meaning="the frame counter restarted during recovery: the frames missed are not counted",
            )

    def _note_clock_restart(self) -> None:
        if self.clock.restarts != getattr(self, "_clock_restarts_seen", 0):
            self._clock_restarts_seen = self.clock.restarts
            self._event("clock_restart", restarts=self.clock.restarts)

    def clock_fit(self) -> FrameClockFit | None:
        """The current frame clock fit (spec C.7), or None before enough new frames were seen."""
        return self.clock.fit()

    def frame_time_ns(self, frames, latency_s: float = 0.0):
        """Host times (ns, the ``t_rx_ns`` timebase) at which raw frame numbers were measured.

        ``a + b * frame - latency`` from the current fit (spec C.7); NaN before there is a fit.
        ``latency_s`` is the device's exposure-to-reply latency, if known.
        """
        return self.clock.host_time_ns(frames, latency_s * 1e9)

    def _system_status(self, status: int) -> None:
        if status & 0x40:
            self._event("plug", system_status=status)
            self._reenumerate_pending = True
        if status & 0x80:
            self._event("unplug", system_status=status)
        if status & 0x20:
            self._event("hardware_change", system_status=status, meaning="field generator disconnected")
        if status & 0x100:
            self._alerts_pending = True
        if status & 0x01:
            self._event("sys_status", system_status=status, meaning="communication synchronisation error")

    def _read_alerts(self) -> None:
        """System status bit 8: read (and so clear) the device's new alerts, as an event."""
        self._alerts_pending = False
        try:
            text = self.command("GET", "Info.Status.New Alerts").text
        except DeviceError as exc:
            text = f"unreadable: {exc}"
        self._event("alerts", reply=text.strip())

    def _reenumerate(self) -> None:
        self._reenumerate_pending = False
        if self.monitor:  # a Monitor re-reads the Master's handles; it never re-initialises them
            self._hold_frames()
            self._monitor_handles()
            return
        self.stop()
        self.setup_tools()
        self.start()
