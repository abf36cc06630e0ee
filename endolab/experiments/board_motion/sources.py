"""Where paper 001's observations come from: the shipped recorded session (``"recorded"``), written by
:func:`record_dataset` (the protocol through the NDI emulator process, the driver and the Recorder) and
read back by :func:`load_session` (:class:`RecordedSession`); the recording's parameters
(:func:`dataset_params`) and the scenes the emulator plays (:func:`recording_scene`). The
``"simulate"`` source is :func:`~.simulation.simulate_protocol`. The ``"live"`` source
(:mod:`.live`) records one layout from a tracker and a camera into a session of the same format, which
:func:`load_session` reads back by the same code (:attr:`RecordedSession.live`: no script and no truth
beside it).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..._validate import changed_fields
from ...camera import CameraModel
from ...errors import InputError
from ...io.datasets import dataset_folder
from ...io.session import Recorder, Session, session_size_bytes
from ...sim.scene import SimScene
from .calibration import calibrate_views
from .params import EVAL_TRIAL, LAYOUTS, MOTIONS, RECORDED_TRIALS, Params, make_tracker
from .simulation import (
    CaptureTruth,
    Protocol,
    corner_views,
    intrinsic_views,
    layout_protocol,
    measured_acquisition,
    progress_bar,
    render_view,
    segment_truth,
    usable_views,
)

# --------------------------------------------------------------------------------------------------
# the recording's parameters and the scenes the NDI emulator plays


def dataset_params(seed: int | None = None) -> Params:
    """The parameters of the recorded session: the defaults, rendered corners, ``RECORDED_TRIALS``
    trials, any seed (default the defaults', 2017)."""
    seed = Params().seed if seed is None else seed
    return Params(seed=int(seed), n_trials=RECORDED_TRIALS, corners="rendered")


def recording_scene(seed: int, layout: str) -> SimScene:
    """The scene of the recorded session's ``layout`` (the NDI emulator's scenario ``"scene"``)."""
    params = dataset_params(seed)
    return layout_protocol(params, layout, make_tracker(params), range(RECORDED_TRIALS))[0]


def emulator_scene_layout_1(seed: int) -> SimScene:
    """:func:`recording_scene` of layout 1 (an emulator scene factory takes the seed only)."""
    return recording_scene(seed, "layout 1")


def emulator_scene_layout_2(seed: int) -> SimScene:
    """:func:`recording_scene` of layout 2."""
    return recording_scene(seed, "layout 2")


def emulator_scene_layout_3(seed: int) -> SimScene:
    """:func:`recording_scene` of layout 3."""
    return recording_scene(seed, "layout 3")


EMULATOR_SCENES = {
    "layout 1": "endolab.experiments.board_motion.sources:emulator_scene_layout_1",
    "layout 2": "endolab.experiments.board_motion.sources:emulator_scene_layout_2",
    "layout 3": "endolab.experiments.board_motion.sources:emulator_scene_layout_3",
}
"""The emulator scenario's ``"scene"`` of each layout (plug-in strings: the process rebuilds the scene)."""

# --------------------------------------------------------------------------------------------------
# recording: the protocol through the NDI emulator process, the driver and the Recorder


class _VirtualHostClock:
    """The recording's host clock on the emulator's virtual timeline (the driver's ``clock_ns`` hook).

    The emulated session runs about 1000 times faster than real time, so wall-clock stamps would time
    the computer, not the protocol. Stamped on the virtual clock (from a real ``monotonic_ns`` base)
    they are what a real-time recording of the script would show, less the serial latency: every poll
    has ``t_tx_ns == t_rx_ns``.
    """

    def __init__(self, base_ns: int):
        self.base_ns, self.t_s = int(base_ns), 0.0

    def at(self, t_s: float) -> int:
        return self.base_ns + int(round(float(t_s) * 1e9))

    def __call__(self) -> int:
        return self.at(self.t_s)


@dataclass
class _Tally:
    """What a recording counts as it goes."""

    polls: int = 0
    lost: int = 0
    t_render_s: float = 0.0


def _check_recording_params(params: Params) -> None:
    expected = dataset_params(params.seed)
    changed = changed_fields(params, expected)
    if changed:
        raise InputError(
            f"the emulator rebuilds the recorded scene from the seed only (recording_scene); {changed} "
            f"differ from the recording's parameters (the defaults with n_trials={RECORDED_TRIALS}, "
            "corners='rendered'): "
            "use simulate_protocol for other parameters"
        )


def _uv_json(uv: np.ndarray):
    """A view's corners for JSON: None if the view is unusable, else [u, v] rounded to 1e-4 px or None."""
    if not usable_views(uv[None])[0]:
        return None
    return [None if not np.isfinite(p).all() else np.round(p, 4).tolist() for p in uv]


def _recording_metadata(params: Params) -> dict:
    return {
        "experiment": "paper001_board_motion",
        "simulated": True,
        "board_motion": {
            "params": json.loads(json.dumps(asdict(params))),
            "recorded_trials": RECORDED_TRIALS,
            "layouts": {name: f"ndi{li}" for li, name in enumerate(LAYOUTS)},
            "note": "SIMULATED: NDI emulator (Polaris Spectra profile, virtual clock) + endolab renderer; "
            "host timestamps on the emulator's virtual clock",
        },
    }


def record_dataset(params: Params, path, *, progress: bool = False) -> dict:
    """Record the paper-001 protocol through the NDI emulator (``endolab record-dataset 001 --out
    data/board_motion_001``).

    For each layout an emulator process (Polaris Spectra profile, virtual clock) plays
    :func:`recording_scene` and the real driver polls it at every capture's tracker frame; the
    Recorder stores each poll as received (device ``ndi0``, ``ndi1``, ``ndi2`` for layouts 1-3), a
    ``board_motion_segment`` event when an acquisition starts and a ``board_motion_capture`` event per
    image (its poll's ``seq``, the tracker frame, the exposure and press times, the detected corners
    rounded to 1e-4 px, null for a corner not found, or for the whole view when fewer than 12 were),
    all stamped on the emulator's virtual clock (:class:`_VirtualHostClock`). The 30 camera-calibration
    views' corners go to ``intrinsic_views.json``; one calibration image and one capture are kept as
    PNG stills. Labelled simulated in the manifest. Images are rendered from the simulator's truth
    (there is no emulated camera) and detected at once; only the corners are stored.

    Parameters
    ----------
    params : Params
        The recording's parameters, :func:`dataset_params` (only the seed may differ from its).
    path : str or Path
        Session folder to create (must not exist).
    progress : bool
        tqdm bars over the acquisitions.

    Returns
    -------
    dict
        ``path``, ``polls``, ``views_not_detected``, ``bytes`` (the session's size),
        ``render_detect_s_per_view`` (measured, s) and ``views``.
    """
    _check_recording_params(params)
    path = Path(path)
    tracker = make_tracker(params)
    tally = _Tally()
    with Recorder(path.parent, session_id=path.name, metadata=_recording_metadata(params)) as rec:
        V, uv0 = intrinsic_views(params, mode="rendered")
        rec.write_json("intrinsic_views.json", {"uv": [_uv_json(u) for u in uv0]})
        rec.write_still(
            "intrinsics", render_view(params, V[0], np.random.default_rng([params.seed, 7, 0])), 0
        )
        base = time.monotonic_ns()
        for li, name in enumerate(LAYOUTS):
            base = _record_layout(rec, params, tracker, li, name, base, tally, progress)
    return {
        "path": str(path),
        "polls": tally.polls,
        "views_not_detected": tally.lost,
        "bytes": session_size_bytes(path),
        "render_detect_s_per_view": tally.t_render_s / max(tally.polls, 1),
        "views": tally.polls + params.n_intrinsic_views,
    }


def _record_layout(
    rec, params: Params, tracker, li: int, name: str, base: int, tally: _Tally, progress
) -> int:
    """Record one layout through its own emulator process (device ``ndi<li>``); the next layout's clock
    base (ns) is returned."""
    from ...acquire import EmulatedTrackerSource

    scene, segs = layout_protocol(params, name, tracker, range(RECORDED_TRIALS))
    dev, clock = f"ndi{li}", _VirtualHostClock(base)
    scenario = {
        "scene": EMULATOR_SCENES[name],
        "seed": params.seed,
        "clock": {"mode": "virtual", "scale": 1000.0},
    }
    with EmulatedTrackerSource(
        "spectra", scenario=scenario, seed=params.seed, dev=dev, clock_ns=clock
    ) as src:
        rec.add_tracker(dev, **src.describe(), layout=name)
        rate = float(src.emulator.frame_rate_hz)
        ordered = sorted(segs.items(), key=lambda kv: kv[1].t_start_s)
        bar = progress_bar(progress, f"recording {name}")
        for (motion, trial), seg in ordered if bar is None else bar(ordered):
            truth = segment_truth(scene, seg)
            t0 = time.perf_counter()
            uv = corner_views(params, truth.T_cam_grid, seg.capture_seeds(), "rendered")
            tally.t_render_s += time.perf_counter() - t0
            tally.lost += int((~usable_views(uv)).sum())
            _record_segment(rec, src, clock, dev, rate, name, motion, trial, seg, uv, tally)
            if li == 0 and motion == "board" and trial == EVAL_TRIAL:
                img = render_view(
                    params, truth.T_cam_grid[0], np.random.default_rng(list(seg.capture_seeds()[0]))
                )
                rec.write_still("capture", img, 0)
    return clock.at(max(s.t_end_s for s in segs.values()) + 60.0)


def _record_segment(
    rec, src, clock, dev: str, rate: float, name, motion, trial, seg, uv, tally: _Tally
) -> None:
    """One acquisition: its start event, then a poll at each capture's tracker frame and its event."""
    detail = {
        "layout": name,
        "motion": motion,
        "trial": trial,
        "t_scene_s": seg.t_start_s,
        "n_images": seg.n_captures,
        "n_attempts": seg.n_attempts,
    }
    rec.write_events(
        [{"t_ns": clock.at(seg.t_start_s), "dev": dev, "type": "board_motion_segment", "detail": detail}]
    )
    for i, k in enumerate(seg.tracker_frame):
        target = (int(k) + 0.5) / rate
        clock.t_s = target
        frame = src.poll_at(target)
        rec.write_frame(frame, err_kind=src.err_kind)
        tally.polls += 1
        cap = {
            "seq": frame.seq,
            "motion": motion,
            "trial": trial,
            "i": i,
            "frame": int(k),
            "t_scene_s": float(seg.t_exposure_s[i]),
            "t_press_ns": clock.at(seg.t_press_s[i]),
            "uv": _uv_json(uv[i]),
        }
        rec.write_events(
            [
                {
                    "t_ns": clock.at(seg.t_exposure_s[i]),
                    "dev": dev,
                    "type": "board_motion_capture",
                    "detail": cap,
                }
            ]
        )
    rec.write_events(src.drain_events())


# --------------------------------------------------------------------------------------------------
# the recorded session, read back


def _uv_array(rows, k: int) -> np.ndarray:
    """(N, k, 2) px from the JSON rows of :func:`_uv_json` (None -> NaN)."""
    out = np.full((len(rows), k, 2), np.nan)
    for i, r in enumerate(rows):
        if r is not None:
            for j, p in enumerate(r):
                if p is not None:
                    out[i, j] = p
    return out


@dataclass(frozen=True, eq=False)
class RecordedCaptures:
    """The recorded captures of one acquisition (layout, motion, trial).

    Attributes
    ----------
    T_tracker_scope, T_tracker_gridmarker : numpy.ndarray, shape (N, 4, 4)
        As polled, mm (NaN unless the tool was OK): the fields of :class:`~.simulation.Acquisition`.
    uv : numpy.ndarray, shape (N, 20, 2)
        The detected corners, px (NaN: not found).
    t_s : numpy.ndarray, shape (N,)
        Exposure since the acquisition's start, from the host timestamps, s.
    frame : numpy.ndarray of int, shape (N,)
        The planned tracker frames.
    device_frame : numpy.ndarray of int, shape (N,)
        The frame numbers the device reported for the scope marker.
    """

    T_tracker_scope: np.ndarray
    T_tracker_gridmarker: np.ndarray
    uv: np.ndarray
    t_s: np.ndarray
    frame: np.ndarray
    device_frame: np.ndarray


@dataclass(frozen=True, eq=False)
class RecordedSession:
    """A session folder written by :func:`record_dataset`, read back.

    A live session (:func:`~.live.acquire_live`) has the same structure for its one layout: its
    captures are the tracker's polls and the camera's frames as taken, with no script and no truth.

    Attributes
    ----------
    path : Path
    params : Params
        The recording's parameters (from the manifest).
    manifest : dict
    intrinsic_uv : numpy.ndarray, shape (V, 20, 2)
        Corners of the camera-calibration views (px; NaN rows: not detected).
    captures : dict
        ``(layout, motion, trial) -> RecordedCaptures``.
    retakes : dict
        A live session's captures refused and taken again: ``(layout, motion, trial) ->
        {"not_tracked": n, "not_detected": n}`` (empty for a scripted recording).
    """

    path: Path
    params: Params
    manifest: dict
    intrinsic_uv: np.ndarray
    captures: dict
    retakes: dict = field(default_factory=dict)

    @property
    def trials(self) -> list[int]:
        return sorted({k[2] for k in self.captures if k[2] >= 0})

    @property
    def live(self) -> dict | None:
        """A live session's ``{"layout": ..., "tool_names": ...}`` (manifest), None for a scripted one."""
        return self.manifest["board_motion"].get("live")

    def calibrate(self):
        """Zhang's camera calibration from the recorded calibration views (a CameraCalibration)."""
        return calibrate_views(self.params, self.intrinsic_uv)

    def protocol(self, camera: CameraModel, *, trials=None, layouts=None) -> Protocol:
        """The recorded acquisitions (PnP with ``camera``), with the truth of the script beside them.

        The truth is not in the session: the script is rebuilt from the recording's parameters (the
        same plan the emulator played) and checked against the recorded frame numbers. A live session
        (:attr:`live`) has neither: its protocol (``source="live"``) has no segments and NaN truth.
        """
        params = self.params
        trials = self.trials if trials is None else [k for k in trials if k in self.trials]
        layouts = params.layouts if layouts is None else layouts
        if self.live is not None:
            return self._live_protocol(camera, trials, layouts)
        tracker = make_tracker(params)
        acqs, segs, times, losses = {}, {}, {}, {}
        for name in layouts:
            scene, plan = layout_protocol(params, name, tracker, trials)
            for (motion, trial), seg in plan.items():
                key = (name, motion, trial)
                c = self.captures.get(key)
                if c is None or not np.array_equal(c.frame, seg.tracker_frame):
                    raise InputError(
                        f"{self.path}: the recorded {key} does not match the script of its parameters "
                        "(frames differ); the session was recorded by another version of endolab"
                    )
                acq, lost = measured_acquisition(
                    params,
                    motion,
                    c.T_tracker_scope,
                    c.T_tracker_gridmarker,
                    c.uv,
                    camera,
                    segment_truth(scene, seg),
                    c.t_s,
                )
                acqs[key], segs[key], times[key] = acq, seg, c.t_s
                losses[key] = {"abandoned_not_tracked": seg.n_attempts - seg.n_captures, **lost}
        return Protocol("recorded", params, acqs, segs, times, losses)

    def _live_protocol(self, camera: CameraModel, trials, layouts) -> Protocol:
        """The acquisitions of a live session, as taken (PnP with ``camera``; no truth, no script)."""
        params = self.params
        want = [(name, m, k) for name in layouts for k in (EVAL_TRIAL, *trials) for m in MOTIONS]
        missing = [k for k in want if k not in self.captures]
        if missing:
            raise InputError(
                f"{self.path}: the live session has no acquisition {missing[0]} ({len(missing)} missing): it "
                "was stopped before its protocol was complete, or was taken for another layout; record the "
                "rest, or analyse the layouts and trials it has"
            )
        acqs, times, losses = {}, {}, {}
        for key in want:
            c = self.captures[key]
            nan = np.full((len(c.uv), 4, 4), np.nan)
            acq, lost = measured_acquisition(
                params,
                key[1],
                c.T_tracker_scope,
                c.T_tracker_gridmarker,
                c.uv,
                camera,
                CaptureTruth(nan, nan, nan),
                c.t_s,
            )
            retaken = self.retakes.get(key, {})
            acqs[key], times[key] = acq, c.t_s
            losses[key] = {
                "abandoned_not_tracked": retaken.get("not_tracked", 0),
                "retaken_not_detected": retaken.get("not_detected", 0),
                **lost,
            }
        return Protocol("live", params, acqs, {}, times, losses)

    def still(self, name: str = "capture") -> np.ndarray:
        """A stored PNG still (``"capture"``: the first evaluation image of layout 1, moving the board;
        ``"intrinsics"``: the first calibration view), uint8."""
        return Session(self.path).read_still(name)


def example_capture(session=None) -> tuple[np.ndarray, np.ndarray]:
    """The recorded session's stored capture (layout 1, moving the board, first evaluation view).

    Returns
    -------
    image : numpy.ndarray, shape (576, 720), uint8
    uv : numpy.ndarray, shape (20, 2)
        Its recorded corners (px; NaN where not found).
    """
    rs = session if isinstance(session, RecordedSession) else load_session(session)
    return rs.still("capture"), rs.captures[("layout 1", "board", EVAL_TRIAL)].uv[0]


def _layout_captures(s: Session, name: str, dev: str, k: int, tools: dict | None = None):
    """``(layout, motion, trial) -> RecordedCaptures`` of one layout's device, from its events (the
    tracker frames replayed by :func:`endolab.acquire.recorded_frames`, by ``seq``), and the retakes
    ``(layout, motion, trial) -> {"not_tracked": n, "not_detected": n}``. ``tools``: the protocol's
    tools ``scope`` and ``gridmarker`` -> their names in the session (default: those names)."""
    from ...acquire import recorded_frames

    scope, board = (tools or {}).get("scope", "scope"), (tools or {}).get("gridmarker", "gridmarker")
    frames = recorded_frames(s, dev)
    start, rows, retakes = {}, {}, {}
    for e in s.events(dev):
        d = e.get("detail", {})
        if e.get("type") == "board_motion_segment":
            start[(d["motion"], d["trial"])] = e["t_ns"]
        elif e.get("type") == "board_motion_capture":
            rows.setdefault((d["motion"], d["trial"]), []).append((e["t_ns"], d))
        elif e.get("type") == "board_motion_retake" and d.get("motion") != "camera":
            count = retakes.setdefault((name, d["motion"], d["trial"]), {"not_tracked": 0, "not_detected": 0})
            count["not_tracked" if d["not_tracked"] else "not_detected"] += 1
    captures = {}
    for (motion, trial), caps in rows.items():
        f = [frames[d["seq"]] for _, d in caps]
        captures[(name, motion, trial)] = RecordedCaptures(
            np.array([fr.pose(scope) for fr in f]),
            np.array([fr.pose(board) for fr in f]),
            _uv_array([d["uv"] for _, d in caps], k),
            np.array([(t - start[(motion, trial)]) * 1e-9 for t, _ in caps]),
            np.array([d["frame"] for _, d in caps], dtype=np.int64),
            np.array([int(fr.frame[fr.index(scope)]) for fr in f], dtype=np.int64),
        )
    return captures, retakes


def default_session_path() -> Path:
    """``data/board_motion_001`` of endolab's data folder (:func:`endolab.io.datasets.data_dir`)."""
    return dataset_folder("board_motion_001")


def load_session(path=None) -> RecordedSession:
    """Read a session folder written by :func:`record_dataset` (default :func:`default_session_path`)."""
    path = default_session_path() if path is None else Path(path)
    s = Session(path)
    if s.manifest.get("experiment") != "paper001_board_motion":
        raise InputError(f"{path} is not a paper-001 session (experiment={s.manifest.get('experiment')!r})")
    meta = s.manifest["board_motion"]
    params = Params(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in meta["params"].items()})
    k = params.board_cols * params.board_rows
    intrinsic = _uv_array(s.read_json("intrinsic_views.json")["uv"], k)
    tools = (meta.get("live") or {}).get("tool_names")
    captures, retakes = {}, {}
    for name, dev in meta["layouts"].items():
        c, r = _layout_captures(s, name, dev, k, tools)
        captures.update(c)
        retakes.update(r)
    return RecordedSession(path, params, s.manifest, intrinsic, captures, retakes)
