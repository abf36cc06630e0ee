"""Clocks of the emulated device: real (monotonic) or virtual (advanced by the test or per poll).

A :class:`RealClock` counts from its construction, or (``start="tstart"``) from the device's first
``TSTART``: a scripted scene (keyframes) then begins when tracking does, however long the host's
bring-up took, so a camera started right after the tracker sees the same scene time.

A :class:`VirtualClock` does not flow by itself: time moves by :meth:`VirtualClock.advance` (control
API), by one frame per tracking poll when ``step_on_poll`` is set, and by a reply's scheduled delay
when the reply goes out. ``scale`` is virtual seconds per real second for those delays, so a 12 s
reset delay takes 0.12 s of real time at ``scale=100`` -- timing faults test in seconds.
"""

from __future__ import annotations

import math
import time

from ...errors import InputError

__all__ = ["RealClock", "VirtualClock", "MAX_TIME_S", "CLOCK_STARTS"]

#: When a real clock's time 0 is: the device's power-up, or its first ``TSTART``.
CLOCK_STARTS = ("power-up", "tstart")

#: Latest virtual time (s, about 30 000 years): frame indices stay exact integers far below it.
MAX_TIME_S = 1e12


class RealClock:
    """Device time = host monotonic time since construction, or since the first ``TSTART`` (s).

    Parameters
    ----------
    start : {"power-up", "tstart"}
        ``"tstart"``: the clock restarts at 0 when tracking first starts (:meth:`tracking_started`).
    """

    virtual = False
    step_on_poll = False
    scale = 1.0

    def __init__(self, start: str = "power-up"):
        if start not in CLOCK_STARTS:
            raise InputError(f"clock start must be one of {CLOCK_STARTS}; got {start!r}")
        self._t0 = time.monotonic()
        self._restart_on_tstart = start == "tstart"

    def now(self) -> float:
        return time.monotonic() - self._t0

    @property
    def t0_monotonic_s(self) -> float:
        """Host ``time.monotonic()`` at device time 0 (s)."""
        return self._t0

    def restart(self) -> None:
        """Device time 0 is now (e.g. after precomputing a run's samples)."""
        self._t0 = time.monotonic()

    def tracking_started(self) -> bool:
        """Called at each ``TSTART``; restarts the clock at the first one if so configured.

        Returns
        -------
        bool
            True if the clock was restarted (device time is 0 now).
        """
        if not self._restart_on_tstart:
            return False
        self._restart_on_tstart = False
        self.restart()
        return True

    def advance(self, dt_s: float) -> None:
        raise RuntimeError("a real clock cannot be advanced; start the emulator with a virtual clock")

    def real_delay(self, dt_s: float) -> float:
        return dt_s

    def advance_to(self, t_s: float) -> None:
        """No-op on a real clock (time flows on its own)."""


class VirtualClock:
    """A clock that moves only when told to.

    Parameters
    ----------
    scale : float
        Virtual seconds per real second for scheduled reply delays (> 0).
    step_on_poll : bool
        Advance by one device frame on every TX/BX poll (each poll then sees a new frame).
    start_s : float
        Initial virtual time (s).
    """

    virtual = True

    def __init__(self, scale: float = 1.0, *, step_on_poll: bool = False, start_s: float = 0.0):
        if not 0 < scale < math.inf:
            raise InputError(f"scale must be a finite number > 0; got {scale!r}")
        self.scale, self.step_on_poll, self._t = float(scale), bool(step_on_poll), float(start_s)

    def now(self) -> float:
        return self._t

    def advance(self, dt_s: float) -> None:
        if not 0 <= dt_s <= MAX_TIME_S - self._t:
            raise InputError(
                f"dt_s must be a number of seconds >= 0 (a clock cannot go backwards) that keeps the "
                f"clock within {MAX_TIME_S:g} s; got {dt_s!r}"
            )
        self._t += dt_s

    def advance_to(self, t_s: float) -> None:
        self._t = max(self._t, t_s)

    def tracking_started(self) -> bool:
        """A virtual clock moves only when told to: ``TSTART`` changes nothing (returns False)."""
        return False

    def real_delay(self, dt_s: float) -> float:
        return dt_s / self.scale
