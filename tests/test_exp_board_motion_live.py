"""Paper 001's live source: the capture logic (fast, a scripted tracker and a simulated camera), the
hands-free trigger and the camera's newest frame (acquire), and the whole live run through the NDI
emulator as the tracker and a rendered FFV1 video file as the camera (slow), checked against the truth.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from endolab import se3
from endolab.acquire import (
    CaptureVideoSource,
    SimulatedVideoSource,
    StillDetector,
    TrackerSource,
    poll_until_still,
)
from endolab.camera import project_points
from endolab.errors import InputError
from endolab.experiments import board_motion as bm
from endolab.experiments.board_motion.calibration import corner_observations, tracker_pose_noise, x_bound
from endolab.io.session import Session
from endolab.io.tracking import TrackerFrame
from endolab.io.video import VideoFileWriter
from endolab.sim.trackers import GENERIC_4_MARKER_TOOL, GENERIC_SCOPE_TOOL

SMALL = bm.Params(n_intrinsic_views=3, n_trials=1, n_poses=3, n_eval_poses=1, layouts=("layout 1",))


def _frame(seq: int, t_s: float, poses: dict) -> TrackerFrame:
    """A poll of the tools ``poses`` (name -> T_tracker_tool (4, 4) mm, or None: not tracked)."""
    names = tuple(poses)
    ok = np.array([poses[n] is not None for n in names])
    q, t = np.full((len(names), 4), np.nan), np.full((len(names), 3), np.nan)
    for i, n in enumerate(names):
        if ok[i]:
            q[i], t[i] = se3.to_quat_wxyz(poses[n])
    t_ns = int(round(t_s * 1e9))
    return TrackerFrame(
        seq=seq,
        t_tx_ns=t_ns - 1000,
        t_rx_ns=t_ns,
        dev="ndi0",
        tools=names,
        handles=tuple(range(1, len(names) + 1)),
        state=tuple("OK" if k else "MISSING" for k in ok),
        q_wxyz=q,
        t_mm=t,
        error=np.where(ok, 0.1, np.nan),
        port_status=np.full(len(names), 0x31),
        frame=np.full(len(names), seq),
        system_status=0,
        reply="BX",
        dup=np.zeros(len(names), bool),
    )


def _at(x_mm: float, angle_deg: float = 0.0) -> np.ndarray:
    return se3.from_R_t(se3.exp_so3([0.0, 0.0, np.radians(angle_deg)]), [x_mm, 0.0, -1400.0])


class ScriptedTracker(TrackerSource):
    """A tracker without a device: poll k returns ``script(k)`` (name -> pose or None) at 60 Hz."""

    def __init__(self, script):
        self.script, self.k = script, 0

    def start(self) -> None:
        self.k = 0

    def poll(self) -> TrackerFrame:
        frame = _frame(self.k, self.k / 60.0, self.script(self.k))
        self.k += 1
        return frame


def _still_script(k: int) -> dict:
    """Moving (k < 30), still at 0 mm (30..89), moving again (90..119), still at 50 mm (>= 120)."""
    x = 2.0 * k if k < 30 else 60.0 if k < 90 else 60.0 - 10.0 / 3.0 * (k - 90) if k < 105 else 10.0
    x = 50.0 if k >= 120 else x
    return {"scope": _at(x), "gridmarker": _at(0.0)}


# ---- acquire: the hands-free trigger and the camera's newest frame --------------------------------------


def test_the_still_detector_fires_once_per_resting_pose_after_a_whole_window():
    det = StillDetector(["scope", "gridmarker"], window_s=0.5, max_mm=0.5, rearm_mm=10.0)
    tracker = ScriptedTracker(_still_script)
    frame = poll_until_still(tracker, det)
    assert frame.seq == 60  # still at 60 mm from poll 30 (0.5 s): the first poll whose window is whole
    det.mark(frame)
    frame = poll_until_still(tracker, det)  # not at 10 mm (held 0.25 s only): at 50 mm, 0.5 s after 120
    assert frame.seq == 150 and np.allclose(frame.pose("scope")[:3, 3], [50.0, 0.0, -1400.0])
    # a tool not tracked empties the window; a still pose at the marked place is never due
    det.mark(frame)
    det.update(_frame(0, 10.0, {"scope": None, "gridmarker": _at(0.0)}))
    assert not det.still and not det.moved
    resting = ScriptedTracker(lambda k: {"scope": _at(50.0), "gridmarker": _at(0.0)})
    with pytest.raises(InputError, match=r"no still, tracked pose .* within 0.05 s"):
        poll_until_still(resting, det, timeout_s=0.05)


def test_the_still_detector_counts_a_turn_and_refuses_unusable_thresholds():
    det = StillDetector(["scope"], window_s=0.1, rearm_deg=5.0)
    for k in range(8):
        det.update(_frame(k, k / 60.0, {"scope": _at(0.0)}))
    det.mark()
    for k in range(8, 20):
        det.update(_frame(k, k / 60.0, {"scope": _at(0.0, angle_deg=6.0)}))
    assert det.due
    with pytest.raises(InputError, match="window_s"):
        StillDetector(["scope"], window_s=0.0)
    with pytest.raises(InputError, match="tools"):
        StillDetector([])


class _BufferedCapture:
    """A device capture whose first ``n_buffered`` grabs return at once (frames queued while nobody
    read), later ones after a frame period."""

    is_file, nominal_fps = False, 50.0

    def __init__(self, n_buffered: int):
        self.n_buffered, self.grabs = n_buffered, 0

    def grab(self) -> int:
        self.grabs += 1
        if self.grabs > self.n_buffered:
            time.sleep(0.02)  # waits for the camera's next frame (period 20 ms)
        return time.monotonic_ns()

    def retrieve(self):
        return np.full((4, 4, 3), self.grabs, np.uint8), time.monotonic_ns(), None


def test_read_latest_drops_the_frames_a_device_buffered_and_reads_a_file_in_order(tmp_path):
    src = CaptureVideoSource(0)
    src.capture = _BufferedCapture(3)
    frame = src.read_latest()
    assert src.capture.grabs == 4 and frame.image[0, 0, 0] == 4 and frame.index == 3
    path = tmp_path / "v.avi"
    with VideoFileWriter(path, 30.0, (8, 8)) as w:
        for k in range(3):
            w.write(np.full((8, 8), 40 * k, np.uint8))
    with CaptureVideoSource(str(path)) as f:
        assert [int(f.read_latest().image[0, 0, 0]) for _ in range(3)] == [0, 40, 80]


def test_a_video_file_that_fails_while_written_leaves_no_file(tmp_path):
    path = tmp_path / "v.avi"
    with pytest.raises(InputError, match="frame must be"), VideoFileWriter(path, 30.0, (8, 8)) as w:
        w.write(np.zeros((8, 8), np.uint8))
        w.write(np.zeros((4, 4), np.uint8))
    assert list(tmp_path.iterdir()) == []


# ---- the capture logic: a scripted tracker, a simulated camera ------------------------------------------


def _views(n: int, seed: int = 5) -> list[np.ndarray]:
    V = bm.relative_views(SMALL, np.random.default_rng(seed), n)
    return [bm.render_view(SMALL, T, np.random.default_rng([seed, i])) for i, T in enumerate(V)]


def _camera(images) -> SimulatedVideoSource:
    it = iter(images)
    return SimulatedVideoSource(lambda t: np.repeat(next(it)[:, :, None], 3, axis=2), realtime=False)


def _poses(k: int) -> dict:
    """Poll k: the scope's marker at a new place each poll (names as a user's tracker reports them)."""
    return {"Scope-17": _at(float(k)), "Board-3": _at(-100.0)}


NAMES = {"scope": "Scope-17", "gridmarker": "Board-3"}


def test_a_live_acquisition_steps_through_the_protocol_and_retakes_what_it_cannot_use(tmp_path):
    views = _views(12)
    images = [*views[:3], np.full_like(views[0], 128), *views[3:]]  # the 4th image shows no board

    def script(k):  # poll 2 (the board's first evaluation capture): its marker is not tracked
        return {**_poses(k), "Board-3": None} if k == 2 else _poses(k)

    acq = bm.LiveAcquisition(SMALL, ScriptedTracker(script), _camera(images), layout="layout 1", out=tmp_path,
                             tool_names=NAMES, session_id="s")  # fmt: skip
    with acq:
        kinds, results = [], []
        while not acq.done:
            kinds.append((acq.step.kind, acq.step.trial, acq.step.i))
            results.append(acq.capture())
        assert acq.counts["layout 1, moving the board, trial 0"] == (3, 3) and acq.step is None
        path = acq.finish()
    plan = [("camera", None, i) for i in range(3)] + [("endoscope", -1, 0), ("board", -1, 0)]
    plan += [("endoscope", 0, i) for i in range(3)] + [("board", 0, i) for i in range(3)]
    assert [k for k, r in zip(kinds, results, strict=True) if r.accepted] == plan
    refused = [r for r in results if not r.accepted]
    assert [(r.step.kind, r.step.trial, r.step.i) for r in refused] == [
        ("endoscope", -1, 0),
        ("board", -1, 0),
    ]
    assert "board was not found" in refused[0].reason and refused[0].n_corners == 0
    assert refused[1].reason == "not tracked: Board-3 (MISSING)"
    assert str(results[0]) == "taken: camera calibration, 1 of 3 (20 corners)"

    rs = bm.load_session(path)
    assert rs.live == {"layout": "layout 1", "tool_names": NAMES} and rs.params.layouts == ("layout 1",)
    assert rs.params.scope_mount_deg == bm.SIMULATED_MOUNT_DEG and rs.manifest["simulated"] is False
    assert np.isfinite(rs.intrinsic_uv).all() and rs.intrinsic_uv.shape == (3, 20, 2)
    assert rs.retakes == {("layout 1", "endoscope", -1): {"not_tracked": 0, "not_detected": 1},
                          ("layout 1", "board", -1): {"not_tracked": 1, "not_detected": 0}}  # fmt: skip
    proto = rs.protocol(bm.true_camera(), trials=[0], layouts=("layout 1",))
    assert proto.source == "live" and proto.segments == {}
    board = proto.acquisitions[("layout 1", "board", 0)]
    # polls 0-3 are the evaluation sets' (two refused); the board's trial captures are polls 7-9
    np.testing.assert_allclose(board.T_tracker_scope[:, 0, 3], [7.0, 8.0, 9.0], atol=1e-9)
    assert np.isnan(board.T_cam_grid_true).all() and len(board) == 3
    assert proto.losses[("layout 1", "board", bm.EVAL_TRIAL)]["abandoned_not_tracked"] == 1
    assert bm.corner_error_table(proto).empty


def test_a_live_acquisition_refuses_what_it_cannot_record(tmp_path):
    def live(tracker=None, params=SMALL, **kw):
        args = {"layout": "layout 1", "out": tmp_path, "tool_names": NAMES, **kw}
        return bm.LiveAcquisition(params, tracker or ScriptedTracker(_poses), _camera(_views(2)), **args)

    with pytest.raises(InputError, match=r"tool_names must map .*'scope', 'gridmarker'"):
        live(tool_names={"scope": "Scope-17"})
    with pytest.raises(InputError, match="layout must be one of"):
        live(layout="layout 9")
    with pytest.raises(InputError, match="out: name the folder"):
        live(out=None)
    with pytest.raises(InputError, match=r"still options \['window'\]"):
        live(still={"window": 1.0})
    with live(session_id="a") as acq:
        with pytest.raises(InputError, match="not complete: 11 captures to take"):
            acq.finish()
        acq.capture()
    assert Session(tmp_path / "a").manifest["ended"] == "stopped by user"
    other = ScriptedTracker(lambda k: {"scope": _at(0.0), "Board-3": _at(0.0)})
    with (
        pytest.raises(InputError, match=r"reports no tool \['Scope-17'\]"),
        live(other, session_id="b") as acq,
    ):
        acq.capture_when_still(timeout_s=1.0)
    with pytest.raises(InputError, match=r"camera gives 720 x 576 images; params.image_size is \(640, 480\)"):
        with live(params=bm.Params(n_intrinsic_views=3, image_size=(640, 480)), session_id="c") as acq:
            acq.capture()
    assert Session(tmp_path / "c").manifest["ended"].startswith("error: InputError: the camera gives")


def test_acquire_live_takes_each_capture_when_the_trigger_returns(tmp_path):
    prompts, said = [], []
    path = bm.acquire_live(
        SMALL, tracker=ScriptedTracker(_poses), camera=_camera(_views(11)), out=tmp_path, tool_names=NAMES,
        trigger=prompts.append, feedback=said.append,
    )  # fmt: skip
    assert len(prompts) == len(said) == 11 and all(r.accepted for r in said)
    assert str(prompts[3]).startswith(
        "[4/11] layout 1, moving the endoscope, evaluation set, capture 1 of 1:"
    )
    assert sorted(bm.load_session(path).captures) == sorted(
        ("layout 1", m, k) for m in bm.MOTIONS for k in (-1, 0)
    )


def test_run_live_says_what_it_needs_and_what_stays_unsupported(tmp_path):
    with pytest.raises(InputError, match=r"source='live' needs live=\{\.\.\.\}"):
        bm.run(SMALL, "live")
    with pytest.raises(InputError, match=r"live has unknown keys \['url'\]"):
        bm.run(SMALL, "live", live={"url": "socket://127.0.0.1:9"})
    with pytest.raises(InputError, match="several layouts in one live run are not supported"):
        bm.run(bm.Params(), "live", live={"tracker": "socket://127.0.0.1:9", "camera": 0, "out": tmp_path})
    with pytest.raises(InputError, match="several layouts in one live run are not supported"):
        bm.acquire_live(SMALL, tracker="x", camera=0, out=tmp_path, layout=("layout 1", "layout 2"))
    with pytest.raises(InputError, match="camera: give the endoscope's camera"):
        bm.acquire_live(SMALL, tracker="socket://127.0.0.1:9", camera=None, out=tmp_path)
    with pytest.raises(InputError, match="tracker must be a tracker URL"):
        bm.acquire_live(SMALL, tracker=None, camera=0, out=tmp_path)
    with pytest.raises(InputError, match=r"camera_options \['exposure'\] are unknown"):
        bm.acquire_live(
            SMALL, tracker="socket://127.0.0.1:9", camera=0, camera_options={"exposure": 1}, out=tmp_path
        )
    with pytest.raises(InputError, match="live= is for source='live'"):
        bm.run(SMALL, "recorded", live={})
    with pytest.raises(
        InputError, match=r"source must be one of \['recorded', 'live', 'simulate'\]; got 'replay'"
    ):
        bm.run(SMALL, "replay")


# ---- the whole live run: the NDI emulator and a rendered video, through the live code path --------------


def _check_within_bound(res, rs, params, solvers) -> None:
    """Each calibration of ``solvers`` within 3 times its Cramer-Rao bound (the data sheet's tracker noise,
    the corner noise the camera calibration implies) of the simulated truth. Tsai is at its singular
    point in the emulator's marker frame, Rx(180 deg), and Li's camera-left system mixes units: endolab's
    closed forms and ML are the ones a bound speaks for."""
    lay, cal = bm.build_layout(bm.dataset_params(params.seed), "layout 1"), rs.calibrate()
    sigma = bm.pixel_sigma_from(cal)
    proto = rs.protocol(cal.camera, trials=[0])
    for method in bm.METHODS:
        acq = proto.acquisitions[("layout 1", bm.MOTION_OF[method], 0)]
        bound = x_bound(
            method, acq.T_tracker_scope, acq.T_tracker_gridmarker, lay,
            corner_observations(params, acq.uv, cal.camera, sigma),
            scope_noise=tracker_pose_noise(GENERIC_SCOPE_TOOL, acq.T_tracker_scope),
            gridmarker_noise=tracker_pose_noise(GENERIC_4_MARKER_TOOL, acq.T_tracker_gridmarker),
        )  # fmt: skip
        for solver in solvers:
            X = res.solutions[("layout 1", 0, solver, method)][0]
            assert float(se3.trans_err_mm(X, lay.T_scope_cam)) < 3 * bound.X_trans_rmse_mm, (solver, method)
            assert float(se3.rot_err_deg(X, lay.T_scope_cam)) < 3 * bound.X_rot_rmse_deg, (solver, method)


@pytest.mark.slow
def test_paper_001_live_through_the_emulator_and_a_rendered_video_recovers_the_truth(tmp_path):
    """The emulator plays the recorded session's scene of layout 1; the camera is an FFV1 file of the
    simulator's views of it, read by CaptureVideoSource. The live run's polls are the script's (the
    direct measurement of the same scene, to the BX reply's float32), its corners the truth's projection,
    and each calibration lies within 3 times its Cramer-Rao bound under the data sheet's noise."""
    params = bm.Params(seed=2017, n_trials=1, n_intrinsic_views=12, n_eval_poses=20, layouts=("layout 1",))
    live = bm.emulated_live(params, tmp_path)
    operator = live["trigger"]
    res = bm.run(params, "live", live=live)
    assert res.source == "live" and res.params.layouts == ("layout 1",) and res.session
    assert res.trials.X_trans_err_mm.isna().all() and (res.trials.error == "").all()  # no truth in a session

    scripted = bm.dataset_params(2017)
    scene, segs = bm.layout_protocol(scripted, "layout 1", bm.make_tracker(scripted), [0])
    rs = bm.load_session(res.session)
    P = params.board.points_grid
    for (motion, trial), planned in operator.frames.items():
        seg, c = segs[(motion, trial)], rs.captures[("layout 1", motion, trial)]
        idx = [list(seg.tracker_frame).index(k) for k in planned]
        np.testing.assert_array_equal(c.device_frame, planned)  # each poll at its planned frame
        A, B = bm.measure_direct(scene, seg)
        assert np.abs(c.T_tracker_scope - A[idx]).max() < 2e-4  # mm: the BX reply's float32
        assert np.abs(c.T_tracker_gridmarker - B[idx]).max() < 2e-4
        true = [project_points(se3.transform_points(V, P), bm.true_camera()) for V in
                bm.segment_truth(scene, seg).T_cam_grid[idx]]  # fmt: skip
        e = c.uv - np.array(true)
        assert np.nanmax(np.abs(e)) < 0.5 and np.isfinite(e).mean() > 0.95  # px: each image is its pose's

    _check_within_bound(res, rs, params, ("endolab", "ml"))


@pytest.mark.slow
def test_paper_001_live_from_a_tracker_url_with_its_own_tool_names(tmp_path):
    """The branch of a real device: the tracker by URL (the emulator process on TCP), its tools' .rom files
    given by path under the user's names, mapped to the protocol's by tool_names."""
    from endolab.io.emulator_process import EmulatorProcess

    params = bm.Params(seed=2017, n_trials=1, n_intrinsic_views=12, n_eval_poses=10, n_poses=15)
    live = bm.emulated_live(params, tmp_path, layout="layout 1")
    frames = live["trigger"].frames
    scenario = {
        "scene": bm.EMULATOR_SCENES["layout 1"],
        "seed": 2017,
        "clock": {"mode": "virtual", "scale": 1e3},
    }
    emu = EmulatorProcess("spectra", "tcp:0", scenario=scenario, seed=2017)

    def operator(step):  # the script's instant of each capture, on the emulator's virtual clock
        if step.kind != "camera":
            now = float(emu.control("get_state")["t_s"])
            emu.control("advance", dt_s=(frames[(step.kind, step.trial)][step.i] + 0.5) / 60.0 - now)

    names = {"scope": "Scope-A", "gridmarker": "Board-B"}
    tools = {"Scope-A": emu.roms["scope"], "Board-B": emu.roms["gridmarker"]}
    try:
        live.update(tracker=emu.url, tools=tools, tool_names=names, trigger=operator)
        res = bm.run(params, "live", live=live)
    finally:
        emu.close()
    rs = bm.load_session(res.session)
    assert rs.manifest["devices"]["ndi0"]["source"] == "live" and rs.live["tool_names"] == names
    _check_within_bound(res, rs, params, ("endolab", "ml"))
