"""Real cameras through ``acquire``: capture options, stereo split / two devices, the alignment report.

The camera is a video file written by ``endolab.io.video.VideoFileWriter`` (lossless FFV1) and read
through ``CaptureVideoSource`` -- the code path of a real device; the tracker is the emulator.
"""

from __future__ import annotations

import numpy as np
import pytest

from endolab.acquire import (
    CaptureVideoSource,
    EmulatedTrackerSource,
    SplitVideoSource,
    StereoVideoSource,
    measure_alignment,
    nearest_offsets,
    record_session,
    split_frame,
)
from endolab.cli import main
from endolab.errors import DeviceError, InputError
from endolab.io.session import Session
from endolab.io.video import Capture, VideoFileWriter

W, H = 64, 48


def _stereo_frame(k: int, layout: str = "side-by-side") -> np.ndarray:
    """Frame ``k``: left view filled with ``10 + k``, right with ``200 - k`` (plus a column ramp)."""
    shape = (H, W // 2, 3) if layout == "side-by-side" else (H // 2, W, 3)
    ramp = np.arange(shape[1], dtype=np.uint8)[None, :, None]
    left = np.full(shape, 10 + k, np.uint8) + ramp
    right = np.full(shape, 200 - k, np.uint8) - ramp
    return np.concatenate([left, right], axis=1 if layout == "side-by-side" else 0)


def _video(path, n: int = 8, layout: str = "side-by-side"):
    with VideoFileWriter(path, 30.0, (W, H)) as w:
        for k in range(n):
            w.write(_stereo_frame(k, layout))
    return path


@pytest.mark.parametrize(
    "option, value",
    [
        ("width", 0),
        ("height", 1.5),
        ("fps", -1.0),
        ("fps", float("inf")),
        ("fourcc", "MJ"),
        ("backend", "vfw9"),
    ],
)
def test_a_capture_option_that_is_not_usable_is_refused_by_name(option, value):
    with pytest.raises(InputError, match=option):
        CaptureVideoSource(0, **{option: value})


def test_a_camera_that_cannot_be_opened_says_what_to_check(tmp_path):
    src = CaptureVideoSource(str(tmp_path / "missing.avi"))
    with pytest.raises(
        DeviceError, match=r"cannot open camera .*missing\.avi: no such file; check the index"
    ):
        src.start()


def test_describe_reports_what_the_device_granted_beside_the_request(tmp_path):
    path = _video(tmp_path / "v.avi", 2)
    cap = Capture(str(path), backend="ffmpeg", width=32, height=H, fourcc="MJPG")
    try:
        d = cap.describe()
    finally:
        cap.close()
    assert (d["width"], d["height"], d["fourcc"].upper(), d["backend"]) == (W, H, "FFV1", "FFMPEG")
    assert d["requested"] == {"width": 32, "height": H, "fourcc": "MJPG"}
    assert d["not_granted"] == ["width", "fourcc"]  # a file keeps its size and codec


@pytest.mark.parametrize("layout", ["side-by-side", "top-bottom"])
def test_split_stereo_views_are_the_two_halves_with_the_frames_timestamps(tmp_path, layout):
    path = _video(tmp_path / "v.avi", 3, layout)
    with SplitVideoSource(CaptureVideoSource(str(path), cam="tower"), layout) as src:
        pairs = [src.read_views() for _ in range(3)]
        assert src.cams == ("left", "right")
    for k, (left, right) in enumerate(pairs):
        want_l, want_r = split_frame(_stereo_frame(k, layout), layout)
        assert (left.cam, right.cam, left.index, right.index) == ("left", "right", k, k)
        assert (left.t_grab_ns, left.t_retrieve_ns) == (right.t_grab_ns, right.t_retrieve_ns)
        np.testing.assert_array_equal(left.image, want_l)  # FFV1 is lossless
        np.testing.assert_array_equal(right.image, want_r)


def test_split_refuses_an_odd_width_and_an_unknown_layout():
    with pytest.raises(InputError, match="even width"):
        split_frame(np.zeros((4, 5, 3), np.uint8), "side-by-side")
    with pytest.raises(InputError, match="layout"):
        SplitVideoSource(CaptureVideoSource(0), "left-right")


def test_two_devices_are_grabbed_back_to_back_each_with_its_own_timestamp(tmp_path):
    a, b = _video(tmp_path / "a.avi", 2), _video(tmp_path / "b.avi", 2)
    with pytest.raises(InputError, match="two different camera names"):
        StereoVideoSource(CaptureVideoSource(str(a)), CaptureVideoSource(str(b)))
    src = StereoVideoSource(CaptureVideoSource(str(a), cam="left"), CaptureVideoSource(str(b), cam="right"))
    with src:
        left, right = src.read_views()
    assert (left.cam, right.cam) == ("left", "right")
    assert left.t_grab_ns < right.t_grab_ns <= left.t_retrieve_ns  # both grabbed before either decodes
    np.testing.assert_array_equal(left.image, right.image)


def test_a_paced_file_delivers_its_frames_at_its_frame_rate_from_the_first_grab(tmp_path):
    with VideoFileWriter(tmp_path / "v.avi", 50.0, (W, H)) as w:
        for k in range(6):
            w.write(_stereo_frame(k))
    with CaptureVideoSource(str(tmp_path / "v.avi"), paced=True) as src:
        t = np.array([src.read().t_grab_ns for _ in range(6)]) * 1e-9
        assert src.describe()["paced"] is True
    assert np.all(np.diff(t) > 0.015) and t[-1] - t[0] == pytest.approx(0.1, abs=0.03)  # 50 Hz


def test_two_paced_files_are_one_synchronised_pair_however_slowly_they_decode(tmp_path, monkeypatch):
    """A file's grab demuxes and decodes: however long it takes, frame n of both files is stamped when
    it is due on the left's schedule, so the session pairs them (``max_pair_s``) as a synchronised
    pair's."""
    import time

    paths = []
    for name in ("a.avi", "b.avi"):
        with VideoFileWriter(tmp_path / name, 50.0, (W, H)) as w:
            for k in range(5):
                w.write(_stereo_frame(k))
        paths.append(str(tmp_path / name))
    grab = Capture.grab

    def slow_grab(self):
        time.sleep(0.03)  # longer than the 20 ms period
        return grab(self)

    monkeypatch.setattr(Capture, "grab", slow_grab)
    src = StereoVideoSource(
        CaptureVideoSource(paths[0], cam="left", paced=True),
        CaptureVideoSource(paths[1], cam="right", paced=True),
    )
    with src:
        pairs = [src.read_views() for _ in range(5)]
    t_left = np.array([a.t_grab_ns for a, _ in pairs])
    np.testing.assert_array_equal(t_left, [b.t_grab_ns for _, b in pairs])
    np.testing.assert_allclose(np.diff(t_left) * 1e-9, 0.02, atol=1e-6)  # the file's 50 Hz
    with pytest.raises(InputError, match="follow_pace paces one paced video file"):
        CaptureVideoSource(paths[0]).follow_pace(CaptureVideoSource(paths[1], paced=True))


def test_a_camera_alone_records_until_its_file_ends(tmp_path):
    path = _video(tmp_path / "v.avi", 5)
    summary = record_session(tmp_path / "s", None, CaptureVideoSource(str(path)), duration_s=30.0)
    s = Session(summary.path)
    assert (summary.stopped_by, summary.n_polls, summary.n_video_frames) == ("end_of_source", 0, 5)
    assert s.cameras == ["cam0"] and s.trackers == [] and s.ending == "finished"
    with pytest.raises(InputError, match="nothing to record"):
        record_session(tmp_path / "s", None, None, duration_s=1.0)


def test_nearest_offsets_are_signed_distances_to_the_nearest_reference():
    d = nearest_offsets([0.0, 1.0, 2.0], [-0.5, 0.4, 0.6, 1.0, 3.0])
    np.testing.assert_allclose(d, [-0.5, 0.4, -0.4, 0.0, 1.0])


def test_a_split_stereo_recording_reports_its_alignment(tmp_path):
    path = _video(tmp_path / "v.avi", 12)
    video = SplitVideoSource(CaptureVideoSource(str(path)), "side-by-side")
    summary = record_session(tmp_path / "s", EmulatedTrackerSource("aurora"), video, duration_s=1.0)
    s = Session(summary.path)
    assert s.cameras == ["left", "right"] and summary.n_video_frames == 12
    assert s.manifest["devices"]["left"]["stereo"] == "side-by-side"
    report = measure_alignment(s)
    assert [t.name for t in report.streams] == ["ndi0", "left", "right"]
    pair = report.offsets[("left", "right")]
    assert (pair["n"], pair["max_abs_ms"]) == (12, 0.0)  # one frame split: the same timestamps
    trk = report.offsets[("ndi0", "left")]
    assert trk["n"] == 12 and np.isfinite(trk["max_abs_ms"])
    assert any(line.startswith("right - nearest left") for line in report.lines())


def test_record_cli_takes_the_camera_options_and_prints_the_alignment(tmp_path, capsys):
    path = _video(tmp_path / "v.avi", 6)
    argv = ["record", "--out", str(tmp_path / "s"), "--emulate", "aurora", "--video", str(path)]
    argv += ["--stereo", "side-by-side", "--width", "64", "--fourcc", "MJPG", "--backend", "ffmpeg"]
    assert main([*argv, "--duration", "1", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "timing right - nearest left: median +0.00 ms" in out and "timing ndi0" in out


def test_record_cli_says_in_one_line_when_the_camera_cannot_be_opened(tmp_path, capsys):
    missing = str(tmp_path / "none.avi")
    argv = ["record", "--out", str(tmp_path), "--emulate", "aurora", "--video", missing, "--polls", "5"]
    assert main(argv) == 4
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"cannot open camera {missing}: no such file" in err
    assert "or pass --backend" in err
    with pytest.raises(SystemExit, match="2"):  # argparse refuses it before anything opens
        main([*argv, "--fourcc", "MJPEG"])


def _paper_002_video(path):
    """The paper-002 stereo views rendered by the simulator, side by side (1280 x 480), one per view:
    each view's dot window pasted at its origin onto the plate's white."""
    from endolab.experiments.progressive.params import Params
    from endolab.experiments.progressive.simulation import (
        build_scene,
        capture_frames,
        images_and_truth,
        tracker_rate,
    )

    params = Params()
    scene = build_scene(params)
    (rl, rr, ol, orr, _, _), _ = images_and_truth(params, scene, capture_frames(params, tracker_rate(scene)))
    s = params.roi_px
    with VideoFileWriter(path, 30.0, (1280, 480)) as w:
        for i in range(len(rl)):
            frame = np.full((480, 1280), 255, np.uint8)
            frame[ol[i][1] : ol[i][1] + s, ol[i][0] : ol[i][0] + s] = rl[i]
            frame[orr[i][1] : orr[i][1] + s, 640 + orr[i][0] : 640 + orr[i][0] + s] = rr[i]
            w.write(frame)
    return params, (rl, rr, ol, orr)


@pytest.mark.slow
def test_paper_002_live_takes_a_stereo_camera_with_the_emulator_as_tracker(tmp_path):
    from endolab.experiments.progressive import sources
    from endolab.experiments.progressive.calibration import measure_dots

    params, (rl, rr, ol, orr) = _paper_002_video(tmp_path / "stereo.avi")
    camera = SplitVideoSource(CaptureVideoSource(str(tmp_path / "stereo.avi")), "side-by-side")
    acq = sources.acquire(params, "live", camera=camera)
    ref = sources.acquire(params, "live")  # the emulator with the rendered windows
    assert acq.source == "live" and acq.rois_left.shape == rl.shape
    assert np.abs(acq.roi_origin_left - ol).max() <= 4  # the window found around the rendered dot
    assert np.abs(acq.roi_origin_right - orr).max() <= 4
    np.testing.assert_array_equal(acq.T_tracker_scope, ref.T_tracker_scope)
    np.testing.assert_array_equal(acq.T_tracker_pointer_probe, ref.T_tracker_pointer_probe)
    live, emulated = measure_dots(acq, params), measure_dots(ref, params)
    np.testing.assert_allclose(live.uv_left_px, emulated.uv_left_px, atol=0.02)  # px, full image
    np.testing.assert_allclose(live.uv_right_px, emulated.uv_right_px, atol=0.02)
    np.testing.assert_allclose(live.p_left_mm, emulated.p_left_mm, atol=0.01)  # mm


def test_paper_002_refuses_a_real_tracker_without_a_camera_or_a_rig(tmp_path):
    from endolab.experiments.progressive import sources
    from endolab.experiments.progressive.params import Params

    with pytest.raises(InputError, match="needs the stereo camera too"):
        sources.acquire(Params(), "live", tracker_url="socket://127.0.0.1:9")
    camera = SplitVideoSource(CaptureVideoSource(0), "side-by-side")
    with pytest.raises(InputError, match="needs its stereo calibration"):
        sources.acquire(Params(), "live", tracker_url="socket://127.0.0.1:9", camera=camera)


# ---- paper 000: one camera, the recording plan's stills -------------------------------------------------


def _paper_000_video(path, params):
    """The stills the emulator path shows (rendered by the simulator, JPEG round-tripped as the
    simulated camera's), one FFV1 frame each; returns the emulator path's observations."""
    from endolab.experiments import oblique as ob

    obs = list(ob.EmulatorSource(params).observations())
    stills = [o.image for o in obs if o.kind == "still"]
    h, w = stills[0].shape
    with VideoFileWriter(path, 12.0, (w, h)) as vw:
        for image in stills:
            vw.write(image)
    return obs


@pytest.mark.slow
def test_paper_000_live_takes_a_camera_with_the_emulator_as_tracker(tmp_path):
    from endolab.experiments import oblique as ob

    params = ob.Params(supersample=1)
    obs = _paper_000_video(tmp_path / "scope.avi", params)
    res = ob.run(params, "live", camera=CaptureVideoSource(str(tmp_path / "scope.avi"), backend="ffmpeg"))
    live = res.trial.observations
    assert [(o.kind, o.label) for o in live] == [(o.kind, o.label) for o in obs]
    for a, b in zip(live, obs, strict=True):
        np.testing.assert_array_equal(a.T_tracker_ems1, b.T_tracker_ems1)
        if b.image is not None:
            np.testing.assert_array_equal(a.image, b.image)  # FFV1 is lossless
    ref = ob.run_trial(params, ob.RECORDED_TRIAL, exp3=True, source=ob.ListSource(obs)).calibration
    cal, scope = res.trial.calibration, res.trial.scope
    np.testing.assert_allclose(cal.o_ems1, ref.o_ems1)
    np.testing.assert_allclose(cal.o_img("eq2"), ref.o_img("eq2"))
    assert np.linalg.norm(cal.o_ems1 - scope.p_scope_rotcentre) < 1.0  # mm, against the simulated truth
    assert np.linalg.norm(cal.o_img("eq2") - scope.rotation_centre_px) < 6.0  # px
    assert len(res.exp3) > 0 and res.exp3["paper_px"].notna().any()


class _PacedTracker:
    """A tracker without a virtual clock (as a real device): constant poses, each poll timed."""

    def __init__(self):
        self.polls = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    def poll(self):
        import time

        self.polls.append(time.monotonic())
        return type("Frame", (), {"pose": staticmethod(lambda name: np.eye(4))})()

    poll_latest = poll


def test_paper_000_camera_source_paces_a_real_trackers_sweep_and_waits_for_each_trigger(tmp_path):
    from endolab.experiments.oblique import CameraSource

    path = _video(tmp_path / "v.avi", 2)
    polls = [(10.0, "sweep", "sweep"), (10.05, "sweep", "sweep"), (11.0, "pose", "pose1")]
    polls += [(12.0, "still", "pose2")]
    triggered, tracker = [], _PacedTracker()
    src = CameraSource(tracker, CaptureVideoSource(str(path)), polls, trigger=lambda *a: triggered.append(a))
    obs = list(src.observations())
    assert triggered == [
        ("pose1 (pose 1 of 1): set the scope, then go on",),
        ("pose2 (still 1 of 1): set the scope, then go on",),
    ]
    assert 0.04 <= tracker.polls[1] - tracker.polls[0] < 0.5  # the plan's sweep interval, in real time
    assert obs[2].image is None and obs[3].image.shape == (H, W)  # gray, one frame per still
    assert obs[3].truth is None and obs[0].t_s < obs[1].t_s


def test_paper_000_live_refuses_a_real_tracker_without_a_camera(tmp_path):
    from endolab.experiments import oblique as ob

    with pytest.raises(InputError, match="needs the scope's camera too"):
        ob.run(ob.Params(), "live", tracker_url="socket://127.0.0.1:9")
    with pytest.raises(InputError, match="for source='live'"):
        ob.run(ob.Params(), "simulate", camera=CaptureVideoSource(0))
    with pytest.raises(InputError, match=r"\['plate'\] missing"):
        ob.CameraSource(None, None, [], tool_names={"ems1": "a", "ems2": "b"})
