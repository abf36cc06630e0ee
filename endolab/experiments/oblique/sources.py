"""Where the observations of a calibration come from, behind one ``observations()`` interface.

* ``"simulate"``: direct simulation of a plan (:class:`SimulatedSource`);
* ``"live"``: the recording plan played through the NDI emulator process and the real driver
  (:class:`EmulatorSource`, an :class:`endolab.acquire.EmulatedTrackerSource` polled at the plan's
  scene times), or a real tracker and camera (:class:`LiveSource`, for calibrating your own scope);
* ``"recorded"``: a recorded session (:class:`SessionSource`), its tracker frames replayed through
  :class:`endolab.acquire.ReplayTrackerSource` and its stills read through the session's video API.

The shipped session ``data/oblique_000`` is recorded by :func:`record_dataset` with the parameters of
:func:`dataset_params` (``endolab record-dataset 000 --out data/oblique_000``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ...acquire import EmulatedTrackerSource, ReplayTrackerSource
from ...errors import InputError
from ...io.datasets import dataset_folder
from ...io.session import Recorder, Session, session_size_bytes
from ...sim.ndi_device.world import CHUNK
from ...sim.scene import SimScene
from ...sim.streams import TrackerStream
from .params import Params
from .simulation import (
    T_plate_grid_default,
    TrialPlan,
    build_scene,
    build_world,
    plan_trial,
    plate_texture,
    render_view,
)

TOOLS = {"ems1": "scope", "ems2": "head", "plate": "gridmarker"}
"""Sensor -> tool name in the scene, the emulator and the recorded session."""

SENSORS = ("ems1", "ems2", "plate")
"""The sensors of an :class:`Observation`, in the order of its pose fields."""


@dataclass(frozen=True, eq=False)
class Observation:
    """One tracker poll (and, for a still, the image taken at it) from any source.

    Attributes
    ----------
    kind : {"sweep", "pose", "still"}
    label : str
        ``"sweep"``, ``"pose1"``, ``"adjust"``, ``"pose2"``, ``"exp3"`` ...
    t_s : float
        Scene / device time (s).
    T_tracker_ems1, T_tracker_ems2, T_tracker_plate : numpy.ndarray, shape (4, 4)
        Measured poses (mm); NaN where the sensor was not OK.
    image : numpy.ndarray (H, W) uint8 or None
    truth : dict or None
        Simulated ground truth (``theta_head_rad``, ``T_tracker_*``, ``T_cam_grid``), if known.
    jpeg : bytes or None
        The compressed frame ``image`` was decoded from (simulated sources).
    """

    kind: str
    label: str
    t_s: float
    T_tracker_ems1: np.ndarray
    T_tracker_ems2: np.ndarray
    T_tracker_plate: np.ndarray
    image: np.ndarray | None = None
    truth: dict | None = None
    jpeg: bytes | None = None


class ListSource:
    """Observations already taken, behind the sources' ``observations()`` interface.

    Parameters
    ----------
    observations : list of Observation
    """

    def __init__(self, observations):
        self.obs = observations

    def observations(self):
        """The observations in their order (an iterator)."""
        return iter(self.obs)


class SimulatedSource:
    """Direct simulation of a plan: tracker samples from :class:`~endolab.sim.streams.TrackerStream`
    (the same noise blocks the emulator uses) and stills from :func:`render_view`.

    Parameters
    ----------
    params : Params
    plan : TrialPlan
    scene : SimScene
    render : bool
        False: stills carry no image (poses and truth only).
    """

    def __init__(self, params: Params, plan: TrialPlan, scene: SimScene, *, render: bool = True):
        self.params, self.plan, self.scene, self.render = params, plan, scene, render
        self.stream = TrackerStream(scene, block_frames=CHUNK)  # the emulator's blocks: the same noise
        self._texture = plate_texture(params) if render else None

    def observations(self, labels=None, *, with_truth: bool = True):
        """Every planned poll (or those labelled one of ``labels``) as an :class:`Observation`, in time
        order (a generator); ``with_truth=False``: tracking only (no truth, no image: quicker)."""
        rate = self.stream.rate_hz
        for t, kind, label in self.plan.polls:
            if labels is not None and label not in labels:
                continue
            k = int(round(t * rate))
            fr = self.stream.frame(k)
            if not with_truth:
                yield Observation(kind, label, fr.t_s, *(fr.tools[TOOLS[s]].T_tracker_tool for s in SENSORS))
                continue
            # step 1's polls carry the head angle only (as a recorded session's do): nothing uses more
            truth = self.truth_at(fr.t_s) if kind != "sweep" else {"theta_head_rad": self._theta(fr.t_s)}
            img = jpg = None
            if kind == "still" and self.render:
                raw = render_view(
                    self.plan.scope,
                    truth["theta_head_rad"],
                    truth["T_cam_grid"],
                    self._texture,
                    params=self.params,
                    rng=np.random.default_rng([self.params.seed, 17, k]),
                )
                jpg = _jpeg_bytes(raw, self.params.jpeg_quality)
                img = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_GRAYSCALE)
            yield Observation(
                kind,
                label,
                fr.t_s,
                # the simulated sensor's pose is all NaN unless its status is OK
                *(fr.tools[TOOLS[s]].T_tracker_tool for s in SENSORS),
                img,
                truth,
                jpg,
            )

    def _theta(self, t_s: float) -> float:
        return float(self.scene.head_angle_at(t_s))

    def truth_at(self, t_s: float) -> dict:
        """Ground truth at a scene time: head angle (rad), sensor poses, ``T_cam_grid`` (mm)."""
        sc = self.scene
        out = {"theta_head_rad": self._theta(t_s), "T_cam_grid": sc.true_T("cam", "grid", t_s)}
        for s, tool in TOOLS.items():
            out[f"T_tracker_{s}"] = sc.true_T("tracker", tool, t_s)
        return out


def _jpeg_bytes(image: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise InputError("the image could not be JPEG-encoded")
    return buf.tobytes()


def recording_scene(seed: int, params: dict | None = None) -> SimScene:
    """The scene of the recorded session (emulator scenario key ``"scene"``): freehand trial 3 of
    Experiment 1 followed by Experiment 3.

    Parameters
    ----------
    seed : int
        The world's seed (it replaces ``params["seed"]``).
    params : dict, optional
        :meth:`Params.to_dict` of the parameters to simulate (the emulator's scenario key
        ``"scene_args": {"params": ...}``); None: the default :class:`Params`.

    Returns
    -------
    SimScene
    """
    p = (Params() if params is None else Params.from_dict(params)).replace(seed=int(seed))
    tracker = build_world(p)
    return build_scene(recording_plan(p, tracker), tracker, seed=p.seed)


def recording_plan(params: Params, tracker=None) -> TrialPlan:
    """The plan of the recorded session: trial index 2 (a Pose-1 angle that leaves Experiment 3's
    -40..175 deg reachable) with Experiment 3 appended."""
    return plan_trial(params, RECORDED_TRIAL, exp3=True, tracker=tracker)


RECORDED_TRIAL = 2


class EmulatorSource:
    """The recording plan played through the NDI emulator (Aurora profile, virtual clock) and the real
    driver; stills are rendered from the simulator's truth (there is no emulated camera).

    Any :class:`Params` can be emulated: the scenario passes them to the emulator process
    (``"scene_args": {"params": params.to_dict()}``), which rebuilds the same scene with
    :func:`recording_scene`; the tracker samples are then those of the direct simulation, to the BX
    reply's float32 quantisation.

    Parameters
    ----------
    params : Params
    recorder : endolab.io.session.Recorder, optional
        Every poll, driver event, labelled-poll event and still is written to it.
    render : bool
        False: stills carry no image (tracking only, e.g. to compare with the direct simulation).
    """

    def __init__(self, params: Params, *, recorder=None, render: bool = True):
        if not isinstance(params, Params):
            raise InputError(f"params must be an oblique.Params; got {type(params).__name__}")
        self.params, self.recorder = params, recorder
        tracker = build_world(params)
        self.plan = recording_plan(params, tracker)
        self.sim = SimulatedSource(
            params, self.plan, build_scene(self.plan, tracker, seed=params.seed), render=render
        )

    def scenario(self) -> dict:
        """The emulator scenario: Aurora, this seed and these parameters, the recording scene, a fast
        virtual clock."""
        return {
            "device": "aurora",
            "seed": self.params.seed,
            "scene": "endolab.experiments.oblique.sources:recording_scene",
            "scene_args": {"params": self.params.to_dict()},
            "clock": {"mode": "virtual", "scale": 1000.0},
        }

    def observations(self):
        """Poll the emulator at every planned time (advancing its virtual clock) -> Observations."""
        with EmulatedTrackerSource("aurora", scenario=self.scenario()) as src:
            if self.recorder is not None:
                self.recorder.add_tracker(src.dev, **src.describe())
            sim = self.sim.observations()
            for (t, kind, label), ob_sim in zip(self.plan.polls, sim, strict=True):
                frame = src.poll_at(t, margin_s=1e-7)  # just after the planned instant
                obs = Observation(
                    kind,
                    label,
                    t,
                    *(frame.pose(TOOLS[s]) for s in SENSORS),
                    ob_sim.image,
                    ob_sim.truth,
                    ob_sim.jpeg,
                )
                self._record(src, frame, obs)
                yield obs

    def _record(self, src, frame, obs: Observation) -> None:
        rec = self.recorder
        if rec is None:
            return
        rec.write_frame(frame, err_kind=src.err_kind)
        rec.write_events(src.drain_events())
        still = None
        if obs.jpeg is not None:  # the simulated camera's compressed frame, stored as it is
            h, w = obs.image.shape
            still = rec.write_video_frame(
                "cam0", jpeg=obs.jpeg, t_grab_ns=frame.t_rx_ns, w=w, h=h, label=obs.label
            )
        detail = {
            "seq": frame.seq,
            "kind": obs.kind,
            "label": obs.label,
            "t_scene_s": obs.t_s,
            "still": still,
            "truth": _truth_json(obs.truth, full=obs.kind != "sweep"),
        }
        rec.write_events(
            [{"t_ns": frame.t_rx_ns, "dev": frame.dev, "type": "oblique_poll", "detail": detail}]
        )


def _truth_json(truth: dict | None, *, full: bool) -> dict | None:
    if truth is None:
        return None
    out = {"theta_head_rad": truth["theta_head_rad"]}
    if full:
        out.update({k: np.asarray(v).tolist() for k, v in truth.items() if k.startswith("T_")})
    return out


class SessionSource:
    """A recorded session (``data/oblique_000``) replayed as Observations, with its stored truth.

    The tracker frames come through :class:`endolab.acquire.ReplayTrackerSource` (exactly as
    recorded), the stills through the session's video index (the ``cam0`` MJPEG stream).

    Parameters
    ----------
    path : str or Path
        Session folder written by :func:`record_dataset`.
    """

    def __init__(self, path):
        self.session = Session(Path(path))
        self.path = Path(path)
        if self.session.manifest.get("experiment") != "paper000_oblique":
            raise InputError(
                f"{path} is not a paper-000 session (experiment={self.session.manifest.get('experiment')!r})"
            )

    def observations(self):
        """Labelled polls in recorded order (a generator)."""
        with ReplayTrackerSource(self.session) as tracker:
            frames = {f.seq: f for f in tracker}
        video = {v.i: v for v in self.session.video_index("cam0")}
        for e in self.session.events():
            if e.get("type") != "oblique_poll":
                continue
            d = e["detail"]
            f = frames[d["seq"]]
            Ts = [f.pose(TOOLS[s]) for s in SENSORS]
            img = None
            if d["still"] is not None:
                buf = np.frombuffer(self.session.read_jpeg("cam0", video[d["still"]]), np.uint8)
                img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
            yield Observation(
                d["kind"], d["label"], float(d["t_scene_s"]), *Ts, img, _truth_arrays(d["truth"])
            )

    @property
    def params(self) -> Params:
        """The :class:`Params` the session was recorded with (from its manifest). A session recorded
        before ``exp3_view`` existed (``data/oblique_000``) used the ``"redraw"`` view."""
        values = dict(self.session.manifest.get("oblique", {}).get("params", {}))
        values.setdefault("exp3_view", "redraw")
        return Params.from_dict(values)


class RecordedCalibrationSource:
    """A recorded session's calibration, then Experiment 3 simulated in the session's world.

    Every recorded poll up to Pose 2 (step 1, Pose 1, the guidance polls, Pose 2: the calibration)
    exactly as recorded, then Experiment 3's images simulated with ``params``' Experiment 3 plan
    (:func:`recording_plan`; the calibration part of that plan is the session's, the Experiment 3
    part differs when ``params`` asks for another view, site or roll than the session was recorded
    with). ``params`` must be the session's (:attr:`SessionSource.params`) but for the Experiment 3
    fields and ``supersample``; the world, the scene's noise and the render seeds are the session's,
    so a direct simulation of the same plan gives the same calibration to float32.

    Parameters
    ----------
    session : SessionSource
    params : Params
    """

    def __init__(self, session: SessionSource, params: Params):
        if not isinstance(session, SessionSource) or not isinstance(params, Params):
            raise InputError("RecordedCalibrationSource takes a SessionSource and an oblique.Params")
        self.session, self.params = session, params

    def observations(self):
        """The recorded calibration's observations, then the simulated Experiment 3 ones (a generator)."""
        for ob in self.session.observations():
            if ob.label != "exp3":
                yield ob
        tracker = build_world(self.params)
        plan = recording_plan(self.params, tracker)
        sim = SimulatedSource(self.params, plan, build_scene(plan, tracker, seed=self.params.seed))
        yield from sim.observations(labels=("exp3",))


def _truth_arrays(truth: dict | None) -> dict | None:
    if truth is None:
        return None
    return {k: (np.asarray(v, float) if k.startswith("T_") else v) for k, v in truth.items()}


class LiveSource:
    """A real tracker plus a camera, for calibrating your own scope (the live path with real hardware).

    Parameters
    ----------
    tracker : endolab.acquire.TrackerSource
        Started by this source (e.g. :class:`endolab.acquire.LiveTrackerSource`); tool names in
        ``tools``.
    video : endolab.acquire.VideoSource
        The scope's camera.
    tools : dict
        ``{"ems1": name, "ems2": name, "plate": name}`` as the tracker reports them.
    triggers : iterable of (label, callable)
        After step 1, for each label (``"pose1"``, ``"adjust"``..., ``"pose2"``) the callable is called
        and the observation is taken when it returns (e.g. a foot pedal, or ``input``). Consumed
        lazily, one pair per observation, so it may decide the next label from the feedback so far
        (:class:`~.procedure.LivePrompts`: Pose 1 until it is accepted, then Pose 2).
    sweep_s, rate_hz : float
        Step 1's recording (paper: 15 s at 12 Hz).
    """

    def __init__(
        self, tracker, video, tools: dict, triggers, *, sweep_s: float = 15.0, rate_hz: float = 12.0
    ):
        self.tracker, self.video, self.tools = tracker, video, dict(tools)
        missing = [s for s in SENSORS if s not in self.tools]
        if missing:
            raise InputError(f"tools must name the tracker's tool of every sensor; {missing} missing")
        self.triggers, self.sweep_s, self.rate_hz = triggers, float(sweep_s), float(rate_hz)

    def _poses(self, frame) -> list[np.ndarray]:
        return [frame.pose(self.tools[s]) for s in SENSORS]

    def observations(self):
        """Step-1 samples at ``rate_hz`` for ``sweep_s``, then one observation per trigger."""
        with self.tracker, self.video:
            t0 = time.monotonic()
            for k in range(int(round(self.sweep_s * self.rate_hz))):
                time.sleep(max(0.0, t0 + k / self.rate_hz - time.monotonic()))
                poses = self._poses(self.tracker.poll_latest())  # a push stream queues: the pose now
                yield Observation("sweep", "sweep", time.monotonic() - t0, *poses)
            for label, trigger in self.triggers:
                trigger()
                img = self.video.read_latest().image
                gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
                kind = "pose" if label == "adjust" else "still"
                yield Observation(
                    kind,
                    label,
                    time.monotonic() - t0,
                    *self._poses(self.tracker.poll_latest()),
                    gray if kind == "still" else None,
                )


def default_session_path() -> Path:
    """``data/oblique_000`` of endolab's data folder (:func:`endolab.io.datasets.data_dir`; the notebook's
    default recorded session)."""
    return dataset_folder("oblique_000")


def dataset_params(seed: int | None = None) -> Params:
    """The parameters of the shipped session ``data/oblique_000``: the default :class:`Params` but for
    Experiment 3's view, ``"redraw"`` (the session was recorded with that plan, and a re-recording must
    reproduce it; :func:`~.run.run` simulates the default ``"held"`` Experiment 3 after its recorded
    calibration), with the world's ``seed`` if given (``endolab record-dataset 000 --seed N``)."""
    p = Params(exp3_view="redraw")
    return p if seed is None else p.replace(seed=int(seed))


def record_dataset(params: Params, path, *, progress: bool = False) -> dict:
    """Record the calibration session through the emulator: ``endolab record-dataset 000 --out
    data/oblique_000``.

    Stored: every tracker poll of the plan (tools ``scope`` = EMS1, ``head`` = EMS2, ``gridmarker`` =
    plate sensor) exactly as the driver received it; one ``oblique_poll`` event per poll (label, scene
    time, the still's video-frame index and the simulated truth); the two fCalib images and
    the Experiment 3 images as JPEG frames of the ``cam0`` MJPEG stream (quality ``params.jpeg_quality``;
    the simulated camera's images are JPEG round-tripped at that quality too); the parameters in the
    manifest. Labelled as simulated.

    Parameters
    ----------
    params : Params
        :func:`dataset_params` for the shipped session.
    path : str or Path
        The session folder to create.
    progress : bool
        A tqdm bar over the planned polls (on stderr).

    Returns
    -------
    dict
        ``path`` (the folder), ``polls`` (the number recorded) and ``bytes`` (its size).
    """
    path = Path(path)
    meta = {
        "experiment": "paper000_oblique",
        "simulated": True,
        "oblique": {
            "params": params.to_dict(),
            "recorded_trial": RECORDED_TRIAL,
            "tools": TOOLS,
            "T_plate_grid": T_plate_grid_default(params).tolist(),
            "note": "SIMULATED: NDI emulator (Aurora profile, virtual clock) + endolab renderer",
        },
    }
    with Recorder(path.parent, session_id=path.name, metadata=meta) as rec:
        rec.add_camera("cam0", width=params.image_size[0], height=params.image_size[1], source="simulated")
        source = EmulatorSource(params, recorder=rec)
        polls = source.observations()
        if progress:
            from tqdm.auto import tqdm

            polls = tqdm(polls, total=len(source.plan.polls), desc="recording paper 000", leave=False)
        n = sum(1 for _ in polls)
    size = session_size_bytes(path)
    return {"path": str(path), "polls": n, "bytes": size}
