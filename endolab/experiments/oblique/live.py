"""Paper 000 from a real camera: the recording plan's polls taken from a tracker, each still read from an
:class:`endolab.acquire.VideoSource` (a :class:`~endolab.acquire.CaptureVideoSource` of a device index,
file or URL).

The tracker is the NDI emulator by default (polled on its virtual clock at the plan's scene times, the
simulated truth attached), or a real one at ``tracker_url``: then step 1's sweep polls are paced in real
time at the plan's rate and every later poll (Pose 1, the guidance polls, Pose 2, Experiment 3's stills)
is taken when ``trigger(prompt)`` returns (``input``, or a foot pedal's wait); ``prompt`` names the
capture (``"pose1 (still 1 of 18): set the scope, then go on"``). The observations feed
:class:`~.calibration.ObliqueScopeCalibration` exactly as the emulator's and the recorded session's do.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from ...errors import InputError
from .params import Params
from .sources import SENSORS, TOOLS, EmulatorSource, Observation, recording_plan

__all__ = ["CameraSource", "camera_source"]


def _gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        return img
    return cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)


class CameraSource:
    """The plan's polls from ``tracker``, each still's image from ``camera``.

    Parameters
    ----------
    tracker : endolab.acquire.TrackerSource
        Reports the tools of ``tool_names``; started and stopped here. One with ``poll_at`` (the
        emulator) is polled at each planned scene time; any other paces the sweep in real time and
        waits for ``trigger`` before each later poll.
    camera : endolab.acquire.VideoSource
        One frame is read per still, in order; started and stopped here.
    polls : list of (t_s, kind, label)
        The plan (:attr:`~.simulation.TrialPlan.polls`).
    tool_names : dict, optional
        ``{"ems1": name, "ems2": name, "plate": name}`` as the tracker reports them (default
        :data:`~.sources.TOOLS`).
    trigger : callable, optional
        ``trigger(prompt)`` before each poll after the sweep, for a tracker without ``poll_at``
        (``input`` works); ``prompt`` names the capture and its count.
    truths : list of dict, optional
        Ground truth per poll (a simulated scene), attached to the observations.
    """

    def __init__(self, tracker, camera, polls, *, tool_names=None, trigger=None, truths=None):
        self.tracker, self.camera, self.polls = tracker, camera, list(polls)
        self.tool_names = dict(TOOLS if tool_names is None else tool_names)
        missing = [s for s in SENSORS if s not in self.tool_names]
        if missing:
            raise InputError(f"tool_names must name the tracker's tool of every sensor; {missing} missing")
        if truths is not None and len(truths) != len(self.polls):
            raise InputError(f"truths has {len(truths)} entries for {len(self.polls)} polls")
        self.trigger, self.truths = trigger, truths

    def _frame(self, i: int, t0: float):
        t_s, kind, label = self.polls[i]
        poll_at = getattr(self.tracker, "poll_at", None)
        if poll_at is not None:
            return poll_at(t_s, margin_s=1e-7)  # just after the planned instant, as EmulatorSource
        if kind == "sweep":
            time.sleep(max(0.0, t0 + (t_s - self.polls[0][0]) - time.monotonic()))
        elif self.trigger is not None:
            same = [j for j, p in enumerate(self.polls) if p[1] == kind]
            n = same.index(i) + 1
            self.trigger(f"{label} ({kind} {n} of {len(same)}): set the scope, then go on")
        return self.tracker.poll_latest()  # a push stream (OpenIGTLink) queues: the pose now

    def observations(self):
        """One :class:`~.sources.Observation` per planned poll, in order (a generator)."""
        with self.tracker, self.camera:
            t0, paced = time.monotonic(), getattr(self.tracker, "poll_at", None) is None
            for i, (t_s, kind, label) in enumerate(self.polls):
                frame = self._frame(i, t0)
                img = _gray(self.camera.read_latest().image) if kind == "still" else None
                yield Observation(
                    kind,
                    label,
                    time.monotonic() - t0 if paced else t_s,
                    *(frame.pose(self.tool_names[s]) for s in SENSORS),
                    img,
                    None if self.truths is None else self.truths[i],
                )


def camera_source(
    params: Params,
    camera,
    *,
    tracker=None,
    tracker_url: str | None = None,
    tools=None,
    tool_names=None,
    trigger=None,
) -> CameraSource:
    """``"live"`` with a real camera: the recording plan of ``params`` (:func:`~.sources.recording_plan`).

    Parameters
    ----------
    params : Params
    camera : endolab.acquire.VideoSource
        The scope's camera (one view).
    tracker : endolab.acquire.TrackerSource, optional
        A ready tracker source.
    tracker_url : str, optional
        A real tracker (serial path or ``socket://host:8765``), through
        :class:`~endolab.acquire.LiveTrackerSource` with ``tools``.
    tools : sequence of ToolSpec, optional
        The real tracker's tools (Aurora sensors: wired, found in handle order).
    tool_names : dict, optional
        Sensor -> tool name as the tracker reports them (default :data:`~.sources.TOOLS`).
    trigger : callable, optional
        ``trigger(prompt)`` before each poll after the sweep (real trackers only; ``input`` works).

    Neither ``tracker`` nor ``tracker_url``: the NDI emulator (Aurora, the recording scene of
    ``params``, virtual clock) with the scene's ground truth attached to each observation.

    Returns
    -------
    CameraSource
    """
    from ...acquire import EmulatedTrackerSource, LiveTrackerSource

    if camera is None:
        raise InputError("camera_source needs the scope's camera: pass camera=CaptureVideoSource(...)")
    if tracker is None and tracker_url is None:
        emu = EmulatorSource(params, render=False)
        truths = [ob.truth for ob in emu.sim.observations()]
        tracker = EmulatedTrackerSource("aurora", scenario=emu.scenario())
        return CameraSource(tracker, camera, emu.plan.polls, tool_names=tool_names, truths=truths)
    if tracker is None:
        tracker = LiveTrackerSource(tracker_url, list(tools or ()))
    plan = recording_plan(params)
    return CameraSource(tracker, camera, plan.polls, tool_names=tool_names, trigger=trigger)
