"""Count a live recording's usable views as they come, to stop it once there are enough.

:class:`LiveViewCounter` receives the recording's tracker polls and video frames (the ``on_poll`` and
``on_video`` taps of :func:`endolab.acquire.record_session`) and judges each frame with the rules the
recorded session will be read with (:class:`~endolab.acquire.view_rules.ViewPicker`, the poses and
motion of :func:`~endolab.acquire.view_rules.frame_poses`; with a tracked board, both tools'), on its own
thread, so that neither the poll loop nor the camera waits for a detector. A frame is judged once the
tracker has samples ``still_window_s + max_gap_s`` past it (its stillness window is complete), oldest
first; when the detector falls behind, the oldest frames waiting are dropped (a view lasts much longer
than a frame, and the recorded session is judged again in full).
When ``target`` frames were kept it sets ``stop``. The session is then read again from disk by
:func:`~endolab.acquire.session_views.select_views`, which decides the views the calibration uses.
"""

from __future__ import annotations

import collections
import threading

import numpy as np

from .view_rules import ViewCriteria, ViewPicker, frame_poses

__all__ = ["LiveViewCounter"]

_TRACK_S = 3.0  # seconds of tracker samples kept for the stillness test
_WAITING = 16  # frames waiting to be judged, at most


class LiveViewCounter:
    """Count usable views of a live recording; set ``stop`` when ``target`` are in.

    Parameters
    ----------
    detect : callable(images) -> observation
        The procedure's detector (raises :class:`~endolab.errors.DetectionError`).
    criteria : ViewCriteria
    target : int
        Views wanted (``--views N``).
    stop : threading.Event
        Set when ``target`` views were counted.
    cams : tuple of str
        The cameras whose frames make a view (one, or the left and right), as recorded.
    split : str, optional
        One camera's frames hold both images (``side-by-side``, ``top-bottom``).
    tracked : bool
        Judge frames by the tool's pose too.
    tool : str, optional
        The tracked tool; default: the first tool the tracker reports (other than ``board_tool``).
    board_tool : str, optional
        Tracked: a tracked board's tool, whose pose a view needs too.
    board_moves : bool
        With ``board_tool``: judge the board relative to the tool, not the tool (the board moved).
    """

    def __init__(
        self,
        detect,
        criteria: ViewCriteria,
        *,
        target: int,
        stop,
        cams,
        split=None,
        tracked=False,
        tool=None,
        board_tool=None,
        board_moves=False,
    ):
        self.picker = ViewPicker(detect, criteria, tracked)
        self.target, self.stop, self.cams, self.split = int(target), stop, tuple(cams), split
        self.tracked, self.tool, self.board_tool, self.board_moves = tracked, tool, board_tool, board_moves
        # per tool (the tool, then the board), its samples (t_s, T_tracker_tool)
        self._samples = [collections.deque() for _ in range(1 if board_tool is None else 2)]
        self._pending = collections.deque(maxlen=_WAITING)
        self._cond = threading.Condition()
        self._done = False
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def n_views(self) -> int:
        """Views counted so far."""
        return len(self.picker.kept)

    def on_poll(self, frame) -> None:
        """The recording's tracker tap: keep the tool's (and the board's) sample."""
        if not self.tracked:
            return
        if self.tool is None:
            others = [n for n in frame.tools if n != self.board_tool]
            self.tool = others[0] if others else None
        t = frame.t_rx_ns * 1e-9
        with self._cond:
            for name, samples in zip((self.tool, self.board_tool), self._samples, strict=False):
                if name not in frame.tools or frame.dup[frame.index(name)]:
                    continue
                samples.append((t, frame.pose(name)))
                while samples and samples[0][0] < t - _TRACK_S:
                    samples.popleft()
            self._cond.notify()

    def on_video(self, views) -> None:
        """The recording's camera tap: the frame waits to be judged (the oldest dropped if too many wait)."""
        by_cam = {f.cam: f for f in views}
        if not all(c in by_cam for c in self.cams):
            return
        frames = [by_cam[c] for c in self.cams]
        with self._cond:
            self._pending.append(frames)
            self._cond.notify()

    def close(self) -> None:
        """End the counting thread."""
        with self._cond:
            self._done = True
            self._cond.notify()
        self._thread.join(5.0)

    def _ready(self) -> bool:
        if not self._pending:
            return False
        if not self.tracked:
            return True
        c = self.picker.criteria
        t = self._pending[0][0].t_grab_ns * 1e-9
        return all(s and s[-1][0] >= t + c.still_window_s + c.max_gap_s for s in self._samples)

    def _run(self) -> None:
        try:
            while True:
                with self._cond:
                    while not self._done and not self._ready():
                        self._cond.wait(0.1)
                    if self._done:
                        return
                    frames = self._pending.popleft()
                    samples = [list(s) for s in self._samples]
                self._judge(frames, samples)
                if self.n_views >= self.target:
                    self.stop.set()
                    return
        except BaseException as exc:  # noqa: BLE001 -- reported by the caller after the recording
            self.error = exc
            self.stop.set()

    def _judge(self, frames, samples) -> None:
        from .stereo import split_frame

        t = frames[0].t_grab_ns * 1e-9
        label = "|".join(f"{f.cam}#{f.index}" for f in frames)

        def images():
            if self.split:
                return split_frame(frames[0].image, self.split)
            return tuple(f.image for f in frames)

        if not self.tracked:
            self.picker.offer(t, label, images)
            return
        tracks = [(np.array([s[0] for s in tool]), np.stack([s[1] for s in tool])) for tool in samples]
        fp = frame_poses(tracks, [t], self.picker.criteria, board_moves=self.board_moves)
        motion = (float(fp.motion_mm[0]), float(fp.motion_deg[0]))
        self.picker.offer(t, label, images, fp.T_judged[0], motion, fp.offset_s[0], poses=fp.T[0])
