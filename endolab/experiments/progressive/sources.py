"""Where paper 002's observations come from (:func:`acquire`): ``"recorded"`` (a session folder, read
through :class:`endolab.io.session.Session`), ``"simulate"`` (the simulator directly) or ``"live"`` (the
NDI emulator process polled through :class:`endolab.acquire.EmulatedTrackerSource` as the frames are
taken); and the recorder of the shipped session ``data/progressive_002`` (:func:`dataset_params`,
:func:`record_dataset`, reached through ``endolab record-dataset 002``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...io.datasets import dataset_folder
from ...sim.ndi_device.world import CHUNK as EMULATOR_BLOCK_FRAMES
from ...sim.scene import SimScene
from ...sim.streams import TrackerStream
from .calibration import Acquisition, StereoRig, board_corners, calibrate_rig
from .params import EXPERIMENT, ErrorSources, Params
from .simulation import board_views, build_scene, capture_frames, corner_noise, images_and_truth, tracker_rate

EMULATOR_SCENE = "endolab.experiments.progressive.simulation:emulator_scene"
"""The emulator's scene plug-in (scenario key ``"scene"``): :func:`~.simulation.emulator_scene`."""


def _rig_from_board(params: Params):
    board, left, right = board_views(params)
    views = board_corners(board, left, right)
    return calibrate_rig(board, views), views, (left[0], right[0])


def rig_with_corner_noise(params: Params, errors: ErrorSources | None) -> StereoRig:
    """The stereo calibration from the rendered checkerboard views, their detected corners with
    :func:`~.simulation.corner_noise` (``errors.corner_sigma_px``) before calibrating."""
    board, left, right = board_views(params)
    return calibrate_rig(board, corner_noise(board_corners(board, left, right), params, errors))


def simulate_acquisition(
    params: Params, *, rig: StereoRig | None = None, errors: ErrorSources | None = None
) -> Acquisition:
    """Run the simulator directly: tracker samples from :class:`~endolab.sim.streams.TrackerStream`.

    Parameters
    ----------
    params : Params
    rig : StereoRig, optional
        Reuse a calibration (default: calibrate from rendered checkerboard views, with ``errors``' corner
        noise).
    errors : ErrorSources, optional
        The error sources the idealised simulation leaves out (:class:`~.params.ErrorSources`): where the
        probe lands on the dot, the corners' noise, the images' delay after their poses, the dot's defocus
        and highlight. None (or :meth:`ErrorSources.none`): today's simulation, bit for bit.

    Returns
    -------
    Acquisition
    """
    errors = None if errors is None or errors.is_none else errors
    scene = build_scene(params, errors)
    stream = TrackerStream(scene, block_frames=EMULATOR_BLOCK_FRAMES)  # the emulator's noise blocks
    frames = capture_frames(params, tracker_rate(scene))

    def pose(n, tool):
        return stream.frame(int(n)).tools[tool].T_tracker_tool

    T_scope = np.array([pose(n, "scope") for n in frames["view"]])
    T_piv = np.array([pose(n, "pointer") for n in frames["pivot"]])
    T_probe = np.array([pose(n, "pointer") for n in frames["probe"]])
    images, truth = images_and_truth(params, scene, frames, errors)
    if rig is None:
        rig = _rig_from_board(params)[0] if errors is None else rig_with_corner_noise(params, errors)
    return Acquisition("simulate", rig, T_scope, T_piv, T_probe, *images, truth=truth)


# ---- the NDI emulator -----------------------------------------------------------------------------


def _emulator_source(params: Params):
    from ...acquire import EmulatedTrackerSource

    scenario = {
        "scene": EMULATOR_SCENE,
        "seed": params.seed,
        "clock": {"mode": "virtual", "scale": 1000.0},
    }
    return EmulatedTrackerSource("spectra", scenario=scenario, seed=params.seed)


def _check_emulator_params(params: Params) -> None:
    scene_fields = {f.name for f in dataclasses.fields(Params)} - {
        "seed",
        "blur_sigma_px",
        "noise_sigma_dn",
        "smoothing_sigma_px",
        "roi_px",
        "outlier_iteration",
        "outlier_rot_deg",
        "outlier_trans_mm",
        "tolerance_mm",
        "tolerance_px",
        "n_board_views",
        "board_inner",
        "board_square_mm",
    }
    default = Params(seed=params.seed)
    changed = [n for n in sorted(scene_fields) if getattr(params, n) != getattr(default, n)]
    if changed:
        raise InputError(
            f"the emulator builds its scene from the seed only (emulator_scene); {changed} differ from the "
            "defaults: use source='simulate' for other scene parameters"
        )


def _progress_bar(progress: bool, total: int, desc: str):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, leave=False)


def _poll_captures(src, frames: dict, rate_hz: float, rec=None, progress: bool = False):
    """Poll every capture in time order; returns ``{kind: [(TrackerFrame, n), ...]}``.

    Each capture at tracker frame ``n`` is polled at scene time ``(n + 0.5) / rate_hz`` (mid-frame) on
    the emulator's virtual clock (:meth:`~endolab.acquire.EmulatedTrackerSource.poll_at`).
    """
    order = sorted((int(n), kind, i) for kind, ns in frames.items() for i, n in enumerate(ns))
    out = {k: [None] * len(v) for k, v in frames.items()}
    bar = _progress_bar(progress, len(order), "polling the emulator")
    try:
        for n, kind, i in order:
            f = src.poll_at((n + 0.5) / rate_hz)
            if rec is not None:
                rec.write_frame(f, err_kind=getattr(src, "err_kind", ""))
            out[kind][i] = (f, n)
            if bar is not None:
                bar.update()
    finally:
        if bar is not None:
            bar.close()
    return out


def live_acquisition(params: Params, *, rig: StereoRig | None = None, progress: bool = False) -> Acquisition:
    """Poll the NDI emulator process at each capture (as a live device) and render the images meanwhile.

    Parameters
    ----------
    params : Params
        Scene parameters must be the defaults (the emulator rebuilds the scene from the seed).
    rig : StereoRig, optional
        Reuse a calibration (default: calibrate from rendered checkerboard views).
    progress : bool
        A tqdm bar over the polls.

    Returns
    -------
    Acquisition
    """
    _check_emulator_params(params)
    scene = build_scene(params)
    rate = tracker_rate(scene)
    frames = capture_frames(params, rate)
    with _emulator_source(params) as src:
        polled = _poll_captures(src, frames, rate, progress=progress)

    def poses(kind, tool):
        return np.array([f.pose(tool) for f, _ in polled[kind]])

    images, truth = images_and_truth(params, scene, frames)
    rig = _rig_from_board(params)[0] if rig is None else rig
    return Acquisition(
        "live",
        rig,
        poses("view", "scope"),
        poses("pivot", "pointer"),
        poses("probe", "pointer"),
        *images,
        truth=truth,
    )


# ---- the recorded session -------------------------------------------------------------------------


def dataset_params(seed: int | None = None) -> Params:
    """The parameters of the shipped session ``data/progressive_002``: the defaults, with ``seed``
    (None: the shipped seed, 2019)."""
    return Params() if seed is None else Params(seed=int(seed))


def _write_session(rec, params: Params, scene: SimScene, frames: dict, polled: dict) -> None:
    """The stills and side documents of a session (everything but the tracker polls)."""
    (rl, rr, ol, orr, bl, br), truth = images_and_truth(params, scene, frames)
    rig, views, (board_l, board_r) = _rig_from_board(params)
    for i in range(len(rl)):
        rec.write_still("left", rl[i], i)
        rec.write_still("right", rr[i], i)
    for cam, img in (
        ("baseleft", bl),
        ("baseright", br),
        ("boardleft", board_l),
        ("boardright", board_r),
    ):
        rec.write_still(cam, img, 0)
    captures = {k: [{"seq": f.seq, "scene_frame": n} for f, n in v] for k, v in polled.items()}
    captures["roi_origin_left"], captures["roi_origin_right"] = ol.tolist(), orr.tolist()
    rec.write_json("captures.json", captures)
    rec.write_json("stereo_calibration.json", rig.to_json())
    rec.write_json(
        "board_corners.json", {"board": list(params.board_inner) + [params.board_square_mm], "views": views}
    )
    rec.write_json("ground_truth.json", {k: np.asarray(v).tolist() for k, v in truth.items()})


def record_dataset(params: Params, path, *, progress: bool = False) -> dict:
    """Record a session folder: tracker poses through the NDI emulator process and the Recorder.

    Storage (chosen to stay well under 5 MB): the tracker polls as JSON lines (one poll per capture:
    pivot, probe, the 70 views); for each view a lossless PNG window of ``roi_px`` x ``roi_px`` px
    around the dot in both cameras (full 640 x 480 PNGs with sensor noise are about 120 kB each, 17 MB
    for 70 pairs, and JPEG would bias the sub-pixel centre), with its origin; full PNGs of the base pair
    and of one checkerboard pair for display; the checkerboard corners of every view and the stereo
    calibration as JSON (``board_corners.json``, ``stereo_calibration.json``); the capture list
    (``captures.json``: each capture's poll ``seq`` and tracker frame, the windows' origins); the
    simulation's ground truth (``ground_truth.json``). Labelled simulated in the manifest.

    Parameters
    ----------
    params : Params
        Scene parameters must be the defaults (the emulator rebuilds the scene from the seed); see
        :func:`dataset_params`.
    path : str or Path
        The session folder to create (must not exist).
    progress : bool
        A tqdm bar over the polls.

    Returns
    -------
    dict
        ``path`` (str), ``polls`` (tracker polls recorded), ``views`` (stereo pairs), ``bytes`` (the
        folder's size).
    """
    from ...io.session import Recorder, session_size_bytes

    _check_emulator_params(params)
    path = Path(path)
    scene = build_scene(params)
    rate = tracker_rate(scene)
    frames = capture_frames(params, rate)
    meta = {
        "experiment": EXPERIMENT,
        "simulated": True,
        "seed": params.seed,
        "params": json.loads(json.dumps(dataclasses.asdict(params))),
    }
    with Recorder(path.parent, session_id=path.name, metadata=meta) as rec, _emulator_source(params) as src:
        rec.add_tracker(src.dev, **src.describe())
        polled = _poll_captures(src, frames, rate, rec, progress)
        _write_session(rec, params, scene, frames, polled)
    n_polls = sum(len(v) for v in polled.values())
    return {
        "path": str(path),
        "polls": n_polls,
        "views": len(frames["view"]),
        "bytes": session_size_bytes(path),
    }


def default_session_path() -> Path:
    """``data/progressive_002`` of endolab's data folder (:func:`endolab.io.datasets.data_dir`)."""
    return dataset_folder("progressive_002")


def load_acquisition(path) -> Acquisition:
    """Read a session folder written by :func:`record_dataset` (through
    :class:`~endolab.io.session.Session`: side documents with ``read_json``, stills with ``read_stills``;
    the tracker frames replayed by :func:`endolab.acquire.recorded_frames`, by ``seq``).

    Raises
    ------
    InputError
        The folder is not a ``progressive_002`` session, or a document or still is missing or damaged.
    """
    from ...acquire import recorded_frames
    from ...io.session import Session

    s = Session(path)
    if s.manifest.get("experiment") != EXPERIMENT:
        raise InputError(
            f"{path} is not a progressive_002 session (experiment={s.manifest.get('experiment')!r})"
        )
    cap = s.read_json("captures.json")
    by_seq = recorded_frames(s)

    def poses(kind, tool):
        return np.array([by_seq[c["seq"]].pose(tool) for c in cap[kind]])

    truth = {k: np.asarray(v) for k, v in s.read_json("ground_truth.json").items()}
    rig = StereoRig.from_json(s.read_json("stereo_calibration.json"))
    return Acquisition(
        "recorded",
        rig,
        poses("view", "scope"),
        poses("pivot", "pointer"),
        poses("probe", "pointer"),
        np.array(s.read_stills("left")),
        np.array(s.read_stills("right")),
        np.array(cap["roi_origin_left"]),
        np.array(cap["roi_origin_right"]),
        s.read_still("baseleft"),
        s.read_still("baseright"),
        truth=truth,
    )


def camera_live_acquisition(
    params: Params,
    camera,
    *,
    tracker=None,
    tracker_url: str | None = None,
    tools=None,
    rig: StereoRig | None = None,
    trigger=None,
) -> Acquisition:
    """``"live"`` with a real stereo camera: :func:`~.live.camera_acquisition` with the tracker at
    ``tracker_url`` (tools ``scope`` and ``pointer``: ``tools``, :class:`~endolab.io.ndi.ToolSpec` with
    their ``.rom`` for optical trackers), a ready ``tracker`` source, or by default the NDI emulator
    (the paper's scene, polled on its virtual clock, with the scene's ground truth)."""
    from ...acquire import LiveTrackerSource
    from .live import camera_acquisition

    truth = None
    if tracker is None and tracker_url is None:
        _check_emulator_params(params)
        tracker = _emulator_source(params)
        scene = build_scene(params)
        rate = tracker_rate(scene)
        frames = capture_frames(params, rate)
        truth = images_and_truth(params, scene, frames)[1]
        rig = _rig_from_board(params)[0] if rig is None else rig
    else:
        if rig is None:
            raise InputError(
                "a real stereo camera needs its stereo calibration: pass rig=StereoRig(...) "
                "(e.g. StereoRig.from_json of a calibration file)"
            )
        if tracker is None:
            tracker = LiveTrackerSource(tracker_url, list(tools or ()))
        rate = 60.0  # a real tracker is polled when each capture is triggered: only their order counts
        frames = capture_frames(params, rate)
    return camera_acquisition(
        params, tracker, camera, rig=rig, frames=frames, rate_hz=rate, trigger=trigger, truth=truth
    )


def _over_igtl(params, igtl, names, camera, tracker_url, tools, rig, trigger) -> Acquisition:
    """``"live"`` with the tracker over OpenIGTLink and a stereo ``camera``."""
    from ...acquire.igtl_live import igtl_live

    tracker, _ = igtl_live(igtl, names, camera=camera, other="tracker_url" if tracker_url else None)
    if camera is None:
        raise InputError(
            "a tracker over OpenIGTLink needs the stereo camera too: pass camera=SplitVideoSource(...) or "
            "StereoVideoSource(...) (endolab.acquire) and its rig"
        )
    if tools:
        raise InputError("tools= are a tracker URL's; an OpenIGTLink server's tools are its igtl_names")
    return camera_live_acquisition(params, camera, tracker=tracker, rig=rig, trigger=trigger)


def acquire(
    params: Params,
    source: str = "recorded",
    *,
    session=None,
    tracker_url: str | None = None,
    camera=None,
    tools=None,
    rig: StereoRig | None = None,
    trigger=None,
    progress: bool = False,
    igtl: str | None = None,
    igtl_names: dict | None = None,
) -> Acquisition:
    """The acquisition from ``source``.

    Parameters
    ----------
    params : Params
    source : {"recorded", "simulate", "live"}
        ``"recorded"``: the session folder ``session`` (default ``data/progressive_002``);
        ``"simulate"``: the simulator directly; ``"live"``: the NDI emulator process with rendered
        images, or -- with ``camera`` -- a stereo camera and the tracker at ``tracker_url`` (default:
        the emulator), :func:`camera_live_acquisition`.
    session : str or Path, optional
    tracker_url : str, optional
        A real tracker (serial path or ``socket://host:8765``); needs ``camera`` and ``rig``.
    camera : endolab.acquire.VideoSource, optional
        Stereo: :class:`~endolab.acquire.SplitVideoSource` or :class:`~endolab.acquire.StereoVideoSource`.
    tools : sequence of ToolSpec, optional
        The real tracker's tools ``scope`` and ``pointer``.
    rig : StereoRig, optional
        The camera's stereo calibration (required with ``tracker_url``).
    trigger : callable, optional
        ``trigger(kind, i)`` before each capture from a real tracker (a pedal, ``input``).
    progress : bool
        ``"live"`` with the emulator's images: a tqdm bar over the polls.
    igtl : str, optional
        ``"live"``, instead of ``tracker_url``: PlusServer's (or Slicer's) OpenIGTLink server
        ``"host:port"`` (:func:`endolab.acquire.igtl_live.igtl_live`); needs ``camera`` and ``rig``.
    igtl_names : dict, optional
        ``igtl``: PLUS name to tool name (``scope``, ``pointer``), e.g. ``{"ScopeToTracker": "scope",
        "PointerToTracker": "pointer"}``.

    Returns
    -------
    Acquisition
    """
    if source == "recorded":
        return load_acquisition(default_session_path() if session is None else session)
    if source == "simulate":
        return simulate_acquisition(params)
    if source == "live":
        if igtl is not None or igtl_names is not None:
            return _over_igtl(params, igtl, igtl_names, camera, tracker_url, tools, rig, trigger)
        if camera is not None:
            return camera_live_acquisition(
                params, camera, tracker_url=tracker_url, tools=tools, rig=rig, trigger=trigger
            )
        if tracker_url:
            raise InputError(
                "a real tracker needs the stereo camera too: pass camera=SplitVideoSource(...) or "
                "StereoVideoSource(...) (endolab.acquire) and its rig, or use tracker_url=None (the emulator)"
            )
        return live_acquisition(params, progress=progress)
    raise InputError(f"source must be 'recorded', 'simulate' or 'live'; got {source!r}")
