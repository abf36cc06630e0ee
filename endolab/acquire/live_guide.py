"""A guided hand-eye session on a live recording: the guidance follows the recording as it is made.

:class:`LiveGuide` receives the recording's tracker polls and video frames (the ``on_poll`` and
``on_video`` taps of :func:`endolab.acquire.record_session`) and feeds them to a
:class:`~endolab.acquire.guided_hand_eye.GuidedHandEye` on its own thread, so that neither the poll
loop nor the camera waits for the detector or the solver. A frame is judged once the tracker has a
sample at or after its time (its pose is then known, as :meth:`GuidedHandEye.run` polls until it is),
or ``max_wait_s`` after it arrived; when the judging falls behind, the oldest frames waiting are
dropped (a view is held for much longer than a frame). Each judged frame's
:class:`~endolab.acquire.guided_status.FrameStatus` goes to ``on_status`` (a live terminal line, a
notebook display); when the predicted error reaches the tolerance (or the view cap) ``stop`` is set
and the recording ends. :meth:`result` calibrates from the views taken, exactly as
:func:`~endolab.acquire.guided_hand_eye.calibrate_hand_eye_guided` does.

The recording itself is kept whole, so the session can be calibrated again with other settings.
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np

from ..errors import InputError
from .guided_hand_eye import GuidedHandEye
from .guided_status import GuidedHandEyeRun

__all__ = ["LiveGuide"]

_WAITING = 4  # frames waiting to be judged, at most (the newest are kept)


class LiveGuide:
    """Guide a live recording's hand-eye views; set ``stop`` at the tolerance.

    Parameters
    ----------
    session : GuidedHandEye
        The guided session (tool, pattern, camera, tolerance, view cap, time bases).
    stop : threading.Event
        Set when the session is over (tolerance or view cap reached) or failed.
    cam : str, optional
        The camera whose frames are judged (default: the first camera of each video tap).
    on_status : callable(FrameStatus), optional
        Called on the guide's thread with every judged frame's status.
    max_wait_s : float
        Longest wait (s, host time) for a tracker sample at or after a frame's time.
    """

    def __init__(self, session: GuidedHandEye, stop, *, cam=None, on_status=None, max_wait_s: float = 0.2):
        if not isinstance(session, GuidedHandEye):
            raise InputError(f"session must be a GuidedHandEye; got {type(session).__name__}")
        if on_status is not None and not callable(on_status):
            raise InputError(f"on_status must be a callable taking a FrameStatus, or None; got {on_status!r}")
        self.session, self.stop, self.cam, self.on_status = session, stop, cam, on_status
        self.max_wait_s = float(max_wait_s)
        self._poses: collections.deque = collections.deque()
        self._frames: collections.deque = collections.deque(maxlen=_WAITING)
        self._latest_pose_s = -float("inf")
        self._cond = threading.Condition()
        self._done = False
        self.error: BaseException | None = None
        self.last_status = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # ---- the recording's taps (on the recorder's threads) -----------------------------------------

    def on_poll(self, frame) -> None:
        """The tracker tap: keep the scope's sample (NaN when it is not tracked)."""
        tool = self.session.tool
        if tool in frame.tools and frame.dup[frame.index(tool)]:
            return  # a repeated reply: no new measurement
        t = float(self.session.pose_time_s(frame))
        T = frame.pose(tool) if tool in frame.tools else None
        with self._cond:
            self._poses.append((t, T))
            self._latest_pose_s = max(self._latest_pose_s, t)
            self._cond.notify()

    def on_video(self, views) -> None:
        """The camera tap: the frame waits to be judged (the oldest dropped if too many wait)."""
        frame = next((f for f in views if self.cam is None or f.cam == self.cam), None)
        if frame is None:
            return
        with self._cond:
            self._frames.append((float(self.session.frame_time_s(frame)), frame, time.monotonic()))
            self._cond.notify()

    def close(self) -> None:
        """End the guide's thread (after the recording stopped)."""
        with self._cond:
            self._done = True
            self._cond.notify()
        self._thread.join(10.0)

    # ---- the guide's thread ------------------------------------------------------------------------

    def _ready(self) -> bool:
        if not self._frames:
            return False
        t, _, arrived = self._frames[0]
        return self._latest_pose_s >= t or time.monotonic() - arrived >= self.max_wait_s

    def _poses_until(self, t_s: float) -> list:
        """The waiting samples up to the first at or after ``t_s`` (the rest wait for the next frame)."""
        out = []
        while self._poses:
            out.append(self._poses.popleft())
            if out[-1][0] >= t_s:
                break
        return out

    def _run(self) -> None:
        try:
            while True:
                with self._cond:
                    while not self._done and not self._ready():
                        self._cond.wait(0.05)
                    if self._done:
                        return
                    t, frame, _ = self._frames.popleft()
                    poses = self._poses_until(t)
                for t_p, T in poses:
                    self.session.add_pose(t_p, np.full((4, 4), np.nan) if T is None else T)
                status = self.session.add_frame(t, frame.image, frame.index)
                self.last_status = status
                if self.on_status is not None:
                    self.on_status(status)
                if status.stop:
                    self.stop.set()
                    return
        except BaseException as exc:  # noqa: BLE001 -- reported by the caller after the recording
            self.error = exc
            self.stop.set()

    # ---- the result --------------------------------------------------------------------------------

    @property
    def n_views(self) -> int:
        """Views taken so far."""
        return len(self.session.views)

    def result(self) -> GuidedHandEyeRun:
        """The calibration of the views taken (:meth:`GuidedHandEye.result`).

        Raises
        ------
        InputError
            Fewer than 3 views were taken.
        """
        if self.error is not None:
            raise self.error
        return self.session.result()
