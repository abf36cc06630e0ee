"""Paper 001's live source without hardware: the NDI emulator as the tracker and a video file of the
simulator's views as the camera (:func:`emulated_live`), through exactly the code a real device uses.

The emulator process (Polaris Spectra profile, virtual clock) plays the recorded session's scene of one
layout (:func:`~.sources.recording_scene`: the motion script of :func:`~.simulation.layout_protocol`
with :func:`~.sources.dataset_params` of the seed). The video file (lossless FFV1) holds, in the live
protocol's order (:func:`~.live.live_plan`), the simulator's rendering (:func:`~.simulation.render_view`)
of each view the live run will take: camera-calibration views drawn as the recorded session's, then the
first planned captures of each acquisition of the script, each rendered at its capture's true pose.
The operator is :class:`ScriptedOperator`, the live run's ``trigger``: before each capture it advances
the emulator's virtual clock to the script's instant of that capture, and the live code then polls the
tracker and reads the camera as it would a real one (:class:`~.live.LiveAcquisition`). The simulated
truth stays with the caller (:func:`~.params.build_layout`'s ``T_scope_cam``): the session has none.

A view whose rendering the detector does not find is left out of the file and of the operator's plan
(a real operator takes another). The operator has no retake: a capture the live run refuses (a tool not
tracked where the script expected it) ends the run with an error, since the file's later frames would no
longer match.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import InputError
from ...io.video import VideoFileWriter
from .live import live_layout, live_params, live_plan
from .params import EVAL_TRIAL, RECORDED_TRIALS, Params, make_tracker, relative_views
from .simulation import detect_corners, layout_protocol, render_view, segment_truth
from .sources import EMULATOR_SCENES, dataset_params

__all__ = ["ScriptedOperator", "emulated_live"]

_SCENE_FIELDS = ("board_cols", "board_rows", "board_spacing_mm", "image_size")


class ScriptedOperator:
    """The live run's ``trigger`` on the emulator: the clock advanced to each planned capture.

    Parameters
    ----------
    tracker : endolab.acquire.EmulatedTrackerSource
        The emulator playing the script (started by the live run).
    frames : dict
        ``(motion, trial) -> [tracker frame of each capture the live run takes, in order]``.
    """

    def __init__(self, tracker, frames: dict):
        self.tracker, self.frames = tracker, {k: list(v) for k, v in frames.items()}
        self.called: dict = {}

    def __call__(self, step) -> None:
        if step.kind == "camera":
            return
        key = (step.kind, step.trial)
        if self.called.get(key, -1) >= step.i:
            raise InputError(
                f"capture {step.i + 1} of {step.acquisition} was refused, and the scripted operator has no "
                "retake (the rendered video would no longer match)"
            )
        self.called[key] = step.i
        k = self.frames[key][step.i]
        self.tracker.advance_to((k + 0.5) / float(self.tracker.emulator.frame_rate_hz))


def _check(params: Params, scripted: Params) -> None:
    changed = [f for f in _SCENE_FIELDS if getattr(params, f) != getattr(scripted, f)]
    if changed:
        raise InputError(
            f"the emulated live run renders the recorded session's scene; params.{changed} differ from it: "
            f"use {', '.join(f'{f}={getattr(scripted, f)!r}' for f in changed)}"
        )
    for name, most in (("n_trials", RECORDED_TRIALS), ("n_poses", scripted.n_poses)):
        if getattr(params, name) > most:
            raise InputError(
                f"the emulated scene has {most} of {name}; got params.{name}={getattr(params, name)}"
            )
    if params.n_eval_poses > scripted.n_eval_poses:
        raise InputError(
            f"the emulated scene has {scripted.n_eval_poses} evaluation poses; got {params.n_eval_poses}"
        )


def _camera_views(scripted: Params, n: int, writer) -> None:
    """Write ``n`` detected camera-calibration views (drawn as the recorded session's) to ``writer``."""
    V = relative_views(scripted, np.random.default_rng([scripted.seed, 7]), 2 * n + 4)
    kept = 0
    for i, T in enumerate(V):
        img = render_view(scripted, T, np.random.default_rng([scripted.seed, 7, i]))
        if detect_corners(scripted, img) is not None:
            writer.write(img)
            kept += 1
            if kept == n:
                return
    raise InputError(f"only {kept} of {len(V)} rendered calibration views were detected; need {n}")


def _scripted_views(scripted: Params, layout: str, plan, writer) -> dict:
    """Write each acquisition's first detected planned captures; ``(motion, trial) -> tracker frames``."""
    scene, segs = layout_protocol(scripted, layout, make_tracker(scripted), range(RECORDED_TRIALS))
    frames = {}
    for kind, trial, n in plan:
        seg = segs[(kind, trial)]
        truth, seeds = segment_truth(scene, seg), seg.capture_seeds()
        frames[(kind, trial)] = []
        for j in range(seg.n_captures):
            img = render_view(scripted, truth.T_cam_grid[j], np.random.default_rng(list(seeds[j])))
            if detect_corners(scripted, img) is None:
                continue
            writer.write(img)
            frames[(kind, trial)].append(int(seg.tracker_frame[j]))
            if len(frames[(kind, trial)]) == n:
                break
        if len(frames[(kind, trial)]) < n:
            which = "evaluation set" if trial == EVAL_TRIAL else f"trial {trial}"
            raise InputError(f"{layout}, {kind} {which}: the script has fewer than {n} detected views")
    return frames


def emulated_live(params: Params, folder, *, layout: str | None = None) -> dict:
    """The ``live`` settings of a run through the NDI emulator and a rendered video file.

    Parameters
    ----------
    params : Params
        The live run's counts (at most the recorded session's: ``n_trials`` <= 8, ``n_poses`` <= 30,
        ``n_eval_poses`` <= 50) and ``seed`` (the scene's); its board and image size must be the
        recorded session's.
    folder : str or Path
        The folder of the video file (``scope.avi``, created) and of the live session.
    layout : str, optional
        Default: ``params.layouts`` if it names one.

    Returns
    -------
    dict
        For ``run(params, "live", live=...)``: ``tracker`` (an
        :class:`~endolab.acquire.EmulatedTrackerSource`, not started), ``camera`` (the video file),
        ``camera_options`` (the FFmpeg backend), ``layout``, ``trigger`` (a :class:`ScriptedOperator`)
        and ``out`` (``folder``).
    """
    from ...acquire import EmulatedTrackerSource

    layout = live_layout(params, layout)
    scripted = dataset_params(params.seed)
    _check(params, scripted)
    folder = Path(folder)
    path = folder / "scope.avi"
    with VideoFileWriter(path, params.camera_fps, params.image_size) as writer:
        _camera_views(scripted, params.n_intrinsic_views, writer)
        frames = _scripted_views(scripted, layout, live_plan(live_params(params, layout))[1:], writer)
    scenario = {
        "scene": EMULATOR_SCENES[layout],
        "seed": params.seed,
        "clock": {"mode": "virtual", "scale": 1000.0},
    }
    tracker = EmulatedTrackerSource("spectra", scenario=scenario, seed=params.seed)
    return {
        "tracker": tracker,
        "camera": str(path),
        "camera_options": {"backend": "ffmpeg"},
        "layout": layout,
        "trigger": ScriptedOperator(tracker, frames),
        "out": str(folder),
    }
