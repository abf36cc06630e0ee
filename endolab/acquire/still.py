"""Hands-free capture: whether tracked tools are held still at a new place, and a poll loop that waits
for it (:class:`StillDetector`, :func:`poll_until_still`).

An operator who moves a tool to a view and holds it there expects the capture to be taken then, not on
a key press. The detector reads the frames of any :class:`~endolab.acquire.TrackerSource`: the tools
are *still* when every named tool has been tracked (state ``"OK"``) in every frame of the last
``window_s`` seconds (host time of the replies) and no tool's origin has strayed more than ``max_mm``
from its latest position, nor its orientation more than ``max_deg``; the capture is *due* when they are
still and, since the last capture (:meth:`StillDetector.mark`), some tool has moved at least
``rearm_mm`` or turned at least ``rearm_deg`` -- so one resting pose gives one capture, not one per
poll. The thresholds are assumptions (defaults: hand-held tools under an optical tracker, whose
jitter is about 0.1 mm and whose held tools drift well under 1 mm in half a second).
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

from .. import se3
from ..errors import InputError

__all__ = ["StillDetector", "poll_until_still"]


class StillDetector:
    """Whether the tools ``tools`` are held still at a new place (the module docstring says when).

    Parameters
    ----------
    tools : sequence of str
        The tools to watch, as the tracker names them.
    window_s : float
        How long they must stay still (s).
    max_mm, max_deg : float
        Largest stray of a tool's origin (mm) and orientation (deg) from its latest pose in the window.
    rearm_mm, rearm_deg : float
        Least move (mm) or turn (deg) of some tool since the last :meth:`mark` before another capture.
    """

    def __init__(
        self,
        tools,
        *,
        window_s: float = 0.5,
        max_mm: float = 1.0,
        max_deg: float = 1.0,
        rearm_mm: float = 10.0,
        rearm_deg: float = 5.0,
    ):
        self.tools = tuple(tools)
        if not self.tools or not all(isinstance(t, str) for t in self.tools):
            raise InputError(f"tools must name at least one tool; got {tools!r}")
        for name, v in (("window_s", window_s), ("max_mm", max_mm), ("max_deg", max_deg)):
            if not (isinstance(v, (int, float)) and 0 < v < math.inf):
                raise InputError(f"{name} must be a finite number > 0; got {v!r}")
        for name, v in (("rearm_mm", rearm_mm), ("rearm_deg", rearm_deg)):
            if not (isinstance(v, (int, float)) and 0 <= v < math.inf):
                raise InputError(f"{name} must be a finite number >= 0; got {v!r}")
        self.window_s, self.max_mm, self.max_deg = float(window_s), float(max_mm), float(max_deg)
        self.rearm_mm, self.rearm_deg = float(rearm_mm), float(rearm_deg)
        self._window: deque = deque()
        self._mark: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the frames seen (the next capture needs a whole window of stillness again)."""
        self._window.clear()

    def update(self, frame) -> bool:
        """Add one :class:`~endolab.io.tracking.TrackerFrame`; True when a capture is due (:attr:`due`).

        A frame in which a watched tool is not tracked empties the window; a frame whose every tool
        repeats its previous device frame (``dup``) is skipped.
        """
        if len(frame) and np.all(frame.dup):
            return self.due
        T = np.array([frame.pose(t) for t in self.tools])
        if not np.isfinite(T).all():
            self.reset()
            return False
        t_s = frame.t_rx_ns * 1e-9
        self._window.append((t_s, T))
        while len(self._window) >= 2 and self._window[1][0] <= t_s - self.window_s:
            self._window.popleft()
        return self.due

    @property
    def still(self) -> bool:
        """Every watched tool tracked and within ``max_mm`` / ``max_deg`` of its latest pose for
        ``window_s``."""
        if not self._window or self._window[0][0] > self._window[-1][0] - self.window_s:
            return False
        T = np.array([T for _, T in self._window])
        last = T[-1]
        stray_mm = np.linalg.norm(T[..., :3, 3] - last[:, :3, 3], axis=-1).max()
        R = T[..., :3, :3].reshape(-1, 3, 3)  # (window x tools) rotations against each tool's latest
        stray_deg = se3.rot_err_deg(
            R, np.broadcast_to(last[:, :3, :3], T[..., :3, :3].shape).reshape(-1, 3, 3)
        ).max()
        return bool(stray_mm <= self.max_mm and stray_deg <= self.max_deg)

    @property
    def moved(self) -> bool:
        """Some tool moved ``rearm_mm`` or turned ``rearm_deg`` since :meth:`mark` (True before any)."""
        if self._mark is None:
            return True
        if not self._window:
            return False
        last = self._window[-1][1]
        d_mm = np.linalg.norm(last[:, :3, 3] - self._mark[:, :3, 3], axis=-1).max()
        d_deg = se3.rot_err_deg(last[:, :3, :3], self._mark[:, :3, :3]).max()
        return bool(d_mm >= self.rearm_mm or d_deg >= self.rearm_deg)

    @property
    def due(self) -> bool:
        """Still, and moved since the last capture."""
        return self.still and self.moved

    def mark(self, frame=None) -> None:
        """A capture was taken at ``frame`` (default: the latest frame seen): the next capture needs a
        move away from its poses first. A frame without every watched tool tracked marks nothing."""
        if frame is not None:
            T = np.array([frame.pose(t) for t in self.tools])
            if np.isfinite(T).all():
                self._mark = T
        elif self._window:
            self._mark = self._window[-1][1].copy()
        self.reset()


def poll_until_still(tracker, detector: StillDetector, *, timeout_s: float | None = None, on_frame=None):
    """Poll ``tracker`` until ``detector`` says a capture is due; returns that frame.

    Parameters
    ----------
    tracker : TrackerSource
        Started.
    detector : StillDetector
    timeout_s : float, optional
        Give up after this long (s, host clock); None: wait as long as it takes (Ctrl-C stops it).
    on_frame : callable, optional
        Called with every frame polled (e.g. a recorder's ``write_frame``).

    Returns
    -------
    TrackerFrame

    Raises
    ------
    InputError
        No still pose within ``timeout_s``.
    """
    t_end = None if timeout_s is None else time.monotonic() + float(timeout_s)
    while True:
        frame = tracker.poll()
        if on_frame is not None:
            on_frame(frame)
        if detector.update(frame):
            return frame
        if t_end is not None and time.monotonic() > t_end:
            raise InputError(
                f"no still, tracked pose of {list(detector.tools)} at a new place within {timeout_s:g} s: "
                f"hold the tools still in the tracker's view (within {detector.max_mm:g} mm for "
                f"{detector.window_s:g} s, at least {detector.rearm_mm:g} mm or {detector.rearm_deg:g} deg "
                "from the last capture), or raise timeout_s"
            )
