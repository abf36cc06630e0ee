"""The offset between a sender's clock and the host's monotonic clock, from message timestamps.

Every message carries the sender's timestamp ``t_sender`` (PlusServer: UTC of the acquisition) and is
received at host time ``t_rx`` (``time.monotonic_ns``). ``d = t_rx - t_sender`` is the clock offset plus
the message's delay (the sender's processing, the transport, the receiver); delays are positive and the
least delayed messages come closest to the offset, so the estimate is the minimum of ``d`` over a sliding
window (default 10 s, short enough to follow a drift of tens of ppm between two computers). The spread
of ``d`` above that minimum (median, 95th percentile) says how much the delays vary.

``t_sender + offset`` is then the sender's time on the host clock. It is late by the minimum delay (a
constant for one link, which cancels between streams of one sender, e.g. PLUS's tracker and video).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from ...errors import InputError

__all__ = ["ClockOffset", "ClockOffsetEstimator"]


@dataclass(frozen=True)
class ClockOffset:
    """The current offset estimate.

    Attributes
    ----------
    offset_ns : int
        ``min(t_rx - t_sender)`` over the window (ns): add it to a sender time to get host monotonic time.
    spread_median_ns, spread_p95_ns : int
        Median and 95th percentile of ``d - offset`` over the window (ns).
    n : int
        Messages in the window.
    window_s : float
    sender_minus_host_s : float
        The sender's clock minus the host's UTC clock (s), to within the minimum delay (the sender may be
        up to that much further ahead).
    """

    offset_ns: int
    spread_median_ns: int
    spread_p95_ns: int
    n: int
    window_s: float
    sender_minus_host_s: float

    def to_json(self) -> dict:
        """JSON-able dict (the ``frame_fit`` of a session's clock record), with ``"kind": "igtl_offset"``."""
        return {"kind": "igtl_offset", **asdict(self)}


class ClockOffsetEstimator:
    """Sliding-window minimum of ``t_rx - t_sender``; :meth:`add` from the receiving thread, read anywhere.

    Parameters
    ----------
    window_s : float
        Length of the window (s, host time).
    """

    def __init__(self, window_s: float = 10.0):
        if not window_s > 0:
            raise InputError(f"window_s must be > 0 (s); got {window_s!r}")
        self.window_ns = int(window_s * 1e9)
        self._all: deque = deque()  # (t_rx_ns, d_ns), in arrival order
        self._min: deque = deque()  # increasing d_ns: the candidates for the window's minimum
        self._lock = threading.Lock()

    def add(self, t_rx_ns: int, t_sender_ns: int) -> None:
        """One received message: host receive time and sender timestamp (ns)."""
        d = t_rx_ns - t_sender_ns
        with self._lock:
            self._all.append((t_rx_ns, d))
            while self._min and self._min[-1][1] >= d:
                self._min.pop()
            self._min.append((t_rx_ns, d))
            cut = t_rx_ns - self.window_ns
            while self._all[0][0] < cut:
                self._all.popleft()
            while self._min[0][0] < cut:
                self._min.popleft()

    @property
    def offset_ns(self) -> int | None:
        """The current ``min(t_rx - t_sender)`` (ns), or None before the first message."""
        with self._lock:
            return self._min[0][1] if self._min else None

    def estimate(self) -> ClockOffset | None:
        """The offset with its spread, or None before the first message."""
        with self._lock:
            if not self._min:
                return None
            offset = self._min[0][1]
            d = np.fromiter((v for _, v in self._all), np.int64, len(self._all)) - offset
        utc_minus_mono = time.time_ns() - time.monotonic_ns()
        return ClockOffset(
            offset_ns=int(offset),
            spread_median_ns=int(np.median(d)),
            spread_p95_ns=int(np.percentile(d, 95)),
            n=len(d),
            window_s=self.window_ns * 1e-9,
            sender_minus_host_s=-(offset + utc_minus_mono) * 1e-9,
        )
