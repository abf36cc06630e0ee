"""``endolab calibrate PROCEDURE`` live: record a session from a tracker and a camera, then calibrate from it.

The tracker is the NDI emulator (a separate process, read by the real driver), the camera a video file
rendered by the simulator for the scene the emulator plays (``tests/helpers/scope_scene.py``), read as a
camera (``--video-paced``: at its frame rate). The emulator's clock starts at TSTART (scenario ``clock``
``{"mode": "real", "start": "tstart"}``) so that its scene and the video start together, give or take
the camera's first grab; the video is blank for 0.2 s at both ends of each hold, more than that offset.
The full runs take the scene's real time (11 s) and are marked slow; the refusals are fast.

Stereo and invariant-point run on a stereo laparoscope's two cameras (``tests/helpers/stereo_scene.py``):
a chessboard held at stations in front of it, recorded from two video files as two devices or from one
file of side-by-side frames, and paper 002's dot seen by the tracked scope while the emulator plays the
scope's stations (one side-by-side file). The stereo calibration has no bound of its own
(``cv2.stereoCalibrate`` gives no covariance): the corners' noise is estimated from the fit's RMS
reprojection error and propagated to each parameter by the Cramér-Rao bound of the stations
(:func:`~tests.helpers.stereo_scene.stereo_crlb`), and each estimate must be within 4 SD of the truth.
"""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from endolab import se3
from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.io.calibration_files import CalibrationRecord, read_calibration, write_calibration
from tests.helpers import scope_scene as sc
from tests.helpers import stereo_scene as st
from tests.helpers.cli import one_error_line

CHESS = ["--chessboard", "9x6", "--square-mm", "25"]


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """The rendered video, the emulator's scenario file (real clock from TSTART), the true camera."""
    d = tmp_path_factory.mktemp("live")
    video = sc.write_video(d / "scope.mkv")
    scenario = d / "scene.json"
    scenario.write_text(json.dumps(sc.scenario(clock={"mode": "real", "start": "tstart"})))
    camera = d / "camera.json"
    write_calibration(CalibrationRecord(K=sc.K_TRUE, dist=sc.DIST_TRUE, image_size=sc.SIZE), camera)
    return video, scenario, camera


@pytest.mark.slow  # the scene in real time: 11 s
def test_hand_eye_live_through_the_emulator_and_a_camera_recovers_the_truth(rig, tmp_path, capsys):
    video, scenario, camera = rig
    out = tmp_path / "out" / "he.json"
    out.parent.mkdir()
    argv = [
        "calibrate",
        "hand-eye",
        "--emulate",
        "spectra",
        "--scenario",
        str(scenario),
        "--video",
        str(video),
    ]
    argv += ["--video-paced", "--camera", str(camera), *CHESS, "--views", "8", "--duration", "30"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    kept = [p for p in out.parent.iterdir() if p.name.startswith("he-session-")]
    assert len(kept) == 1 and f"session {kept[0]}" in text and "8 usable views counted (kept)" in text
    assert (
        "stopped by stop" in text and "views picked: 8 of" in text and "timing: cam0 - nearest ndi0" in text
    )
    rec = read_calibration(out)
    X, W = rec.transforms["T_scope_cam"], rec.transforms["T_tracker_grid"]
    X_true, W_true, _ = sc.truth()
    b = rec.provenance["bound"]  # the Spectra's specified accuracy: the CLI's default tracker noise
    assert se3.rot_err_deg(X, X_true) < b["rmse_T_scope_cam_rot_deg"]
    assert se3.trans_err_mm(X, X_true) < b["rmse_T_scope_cam_trans_mm"]
    assert se3.trans_err_mm(W, W_true) < 2 * b["rmse_T_scope_cam_trans_mm"]
    assert rec.provenance["session"] == str(kept[0])
    # the kept session calibrates again, the same way, with --session
    again = tmp_path / "again.json"
    base = ["calibrate", "hand-eye", "--camera", str(camera), *CHESS, "--quiet"]
    assert main([*base, "--session", str(kept[0]), "--out", str(again)]) == 0
    np.testing.assert_allclose(read_calibration(again).transforms["T_scope_cam"], X)


@pytest.mark.slow  # a camera alone, in real time
def test_camera_live_from_a_video_alone_keeps_the_session_where_asked(rig, tmp_path, capsys):
    video, _, _ = rig
    out, keep = tmp_path / "camera.json", tmp_path / "sessions" / "cam-1"
    argv = ["calibrate", "camera", "--video", str(video), "--video-paced", *CHESS, "--views", "6"]
    assert main([*argv, "--keep-session", str(keep), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert f"session {keep}: 0 polls" in text and "6 usable views counted (kept)" in text
    rec = read_calibration(out)
    assert abs(rec.K[0, 0] - sc.K_TRUE[0, 0]) < 4 * rec.provenance["bound"]["sd_fx"] + 0.05


@pytest.mark.slow  # the emulator for 2 s in real time
def test_pivot_live_through_the_emulator(tmp_path, capsys):
    tip, pivot = np.array([5.0, -3.0, 150.0]), np.array([20.0, 10.0, -300.0])
    t = np.linspace(0.0, 4.0, 81)
    poses = []
    for s in t:  # turning about the tip: T p_tip = pivot
        R = se3.exp_so3([0.5 * np.sin(2.0 * s), 0.5 * np.cos(1.3 * s), 0.3 * np.sin(s)])
        q, p = se3.to_quat_wxyz(se3.from_R_t(R, pivot - R @ tip))
        poses.append({"t_mm": [float(v) for v in p], "q": [float(v) for v in q]})
    tool = {
        "name": "pointer",
        "port": 1,
        "trajectory": {"type": "keyframes", "t_s": t.tolist(), "poses": poses},
    }
    scenario = tmp_path / "pivot.json"
    scenario.write_text(
        json.dumps({"device": "aurora", "tools": [tool], "clock": {"mode": "real", "start": "tstart"}})
    )
    out = tmp_path / "tip.json"
    argv = ["calibrate", "pivot", "--emulate", "aurora", "--scenario", str(scenario), "--duration", "2"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    assert "stopped by limit (kept)" in capsys.readouterr().out
    T_tool_tip = read_calibration(out).transforms["T_tool_tip"]
    assert np.linalg.norm(T_tool_tip[:3, 3] - tip) < 2.0  # Aurora noise; keyframes 50 ms apart


def test_a_tracker_with_no_tool_enabled_says_to_pass_tool(rig, tmp_path, capsys):
    from endolab.io.emulator_process import EmulatorProcess

    video, _, camera = rig
    out = tmp_path / "he.json"
    argv = [
        "calibrate",
        "hand-eye",
        "--video",
        str(video),
        "--camera",
        str(camera),
        *CHESS,
        "--duration",
        "5",
    ]
    with EmulatorProcess("spectra", "pty") as emu:  # a Polaris with passive tools: nothing without .rom
        assert main([*argv, "--url", emu.url, "--out", str(out)]) == EXIT["input"]
    line = one_error_line(capsys, "no tools enabled: pass --tool NAME=ROM")
    assert line.startswith("endolab calibrate hand-eye: error: no tools enabled: pass --tool NAME=ROM")
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"n_tools": 0}))
    assert main([*argv, "--emulate", "spectra", "--scenario", str(empty), "--out", str(out)]) == EXIT["input"]
    one_error_line(capsys, "error: no tools enabled: the spectra emulator's scenario has no tool")
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["empty.json"]  # no session left


def test_live_refusals_come_before_anything_is_recorded(rig, tmp_path, capsys):
    video, scenario, camera = rig
    out = tmp_path / "he.json"
    live = ["--emulate", "spectra", "--scenario", str(scenario), "--video", str(video), "--duration", "5"]
    base = ["calibrate", "hand-eye", *live, "--out", str(out)]
    missing = str(tmp_path / "none.mkv")
    assert main(["calibrate", "camera", "--video", missing, *CHESS, "--out", str(out)]) == EXIT["device"]
    one_error_line(capsys, f"--video: cannot open camera {missing}: no such file")
    assert main([*base, *CHESS]) == EXIT["input"]
    one_error_line(capsys, "needs the camera's calibration: --camera FILE")
    assert main([*base, "--camera", str(camera)]) == EXIT["input"]
    one_error_line(capsys, "give the pattern: --chessboard COLSxROWS or --charuco SXxSY")
    (tmp_path / "taken").mkdir()
    assert (
        main([*base, "--camera", str(camera), *CHESS, "--keep-session", str(tmp_path / "taken")])
        == EXIT["input"]
    )
    one_error_line(capsys, "--keep-session", "exists: give a new folder")
    assert (
        main(
            [
                "calibrate",
                "hand-eye",
                "--video",
                str(video),
                "--camera",
                str(camera),
                *CHESS,
                "--out",
                str(out),
            ]
        )
        == 3
    )
    one_error_line(capsys, "live needs the tracker: --url URL", "or --emulate DEVICE")
    assert main(["calibrate", "stereo", "--video", str(video), *CHESS, "--out", str(out)]) == EXIT["input"]
    one_error_line(capsys, "needs both cameras: --video-right SRC, or --split LAYOUT")
    with pytest.raises(SystemExit, match="2"):  # pivot records no views: argparse refuses --views
        main(["calibrate", "pivot", "--emulate", "aurora", "--views", "3", "--out", str(out)])
    capsys.readouterr()
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


def test_the_live_counter_stops_the_recording_at_the_views_asked(tmp_path):
    from endolab.acquire.live_views import LiveViewCounter
    from endolab.acquire.video import VideoFrame
    from endolab.acquire.view_rules import ViewCriteria
    from tests.test_session_views import STATIONS, _Detect, _frame, _level, _pose

    stop = threading.Event()
    counter = LiveViewCounter(_Detect(), ViewCriteria(), target=3, stop=stop, cams=("cam0",), tracked=True)
    try:
        base = 10**12
        for j in range(int(len(STATIONS) * 1.5 * 60)):
            t = j / 60
            counter.on_poll(_frame(j, base + int(t * 1e9), _pose(t)))
            if j % 6 == 0:  # 10 Hz video
                image = np.full((24, 32, 3), _level(t), np.uint8)
                counter.on_video(
                    (VideoFrame("cam0", j // 6, image, base + int(t * 1e9), base + int(t * 1e9)),)
                )
            if stop.wait(0.002 if j % 6 == 0 else 0):
                break
    finally:
        counter.close()
    assert stop.is_set() and counter.n_views == 3 and counter.error is None
    assert [round(k.obs.level) for k in counter.picker.kept] == [100, 110, 120]
    assert t < 3 * 1.5 + 0.5  # stopped at the third station, not at the end


@pytest.mark.slow  # the scene in real time: 11 s
def test_guided_hand_eye_live_takes_still_views_and_says_the_next_move(rig, tmp_path, capsys):
    """--guide: views are taken while the scope is held, each followed by a line with the predicted tip
    error and the next move; the file holds the guided views' ML calibration, near the truth."""
    video, scenario, camera = rig
    out = tmp_path / "he.json"
    argv = ["calibrate", "hand-eye", "--emulate", "spectra", "--scenario", str(scenario), "--tool", "scope"]
    argv += ["--video", str(video), "--video-paced", "--camera", str(camera), *CHESS, "--guide"]
    argv += ["--tolerance-mm", "0.05", "--hold-s", "0.3", "--duration", str(sc.duration_s() + 1.0)]
    argv += ["--out", str(out)]  # the scene holds each station 0.6 s in view: --hold-s 0.3 leaves a margin
    assert main(argv) == 0, capsys.readouterr().err
    captured = capsys.readouterr()
    last = [ln.split("\r")[-1] for ln in captured.err.split("\n")]  # what stays on the terminal
    kept_lines = [ln for ln in last if "predicted" in ln and " taken" in ln]  # one per view from the 3rd
    n_views = read_calibration(out).provenance["n_views"]
    assert n_views >= len(sc.ANGLES) - 2, captured.err  # a view per held station, or nearly
    assert len(kept_lines) >= n_views - 2  # views 1, 2: fixed first moves; then a prediction each
    assert all("next: " in ln for ln in kept_lines), kept_lines
    assert f"{n_views} views taken (kept)" in captured.out
    rec = read_calibration(out)
    assert rec.provenance["guided"] is True and rec.provenance["session"].startswith(str(tmp_path))
    X_true, _, _ = sc.truth()
    b = rec.provenance["bound"]  # the bound of these views' corners and the tracker noise given
    X = rec.transforms["T_scope_cam"]
    assert se3.rot_err_deg(X, X_true) < 3 * b["rmse_T_scope_cam_rot_deg"]
    assert se3.trans_err_mm(X, X_true) < 3 * b["rmse_T_scope_cam_trans_mm"]


def test_guide_needs_a_live_source_and_the_scope_tool(rig, tmp_path, capsys):
    video, scenario, camera = rig
    out = tmp_path / "he.json"
    base = ["calibrate", "hand-eye", "--camera", str(camera), *CHESS, "--guide", "--out", str(out)]
    assert main([*base, "--session", str(tmp_path)]) == EXIT["input"]
    one_error_line(capsys, "--guide guides a live recording")
    live = ["--emulate", "spectra", "--scenario", str(scenario), "--video", str(video)]
    assert main([*base, *live]) == EXIT["input"]
    one_error_line(capsys, "--guide follows one tool", "--tool NAME")
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module", params=["two devices", "side-by-side"])
def board_pair_video(request, tmp_path_factory):
    """The stereo rig's video of the board: two files (left, right) or one of side-by-side frames, and
    the live camera options that read it."""
    d = tmp_path_factory.mktemp("stereo")
    if request.param == "two devices":
        paths = [d / "left.mkv", d / "right.mkv"]
        options = ["--video", str(paths[0]), "--video-right", str(paths[1])]
    else:
        paths = [d / "sbs.mkv"]
        options = ["--video", str(paths[0]), "--split", "side-by-side"]
    st.write_pair_video(paths, "board")
    return options


@pytest.mark.slow  # the board's stations in real time: 11 s
def test_stereo_live_from_a_stereo_camera_recovers_the_rig_within_its_bound(
    board_pair_video, tmp_path, capsys
):
    """The board held at the stations before the stereo camera, recorded live until a view per station
    was counted, then calibrated: both cameras and T_right_left within 4 SD of the truth (the module
    docstring), the .yml read back by cv2.FileStorage with the keys of OpenCV's stereo sample."""
    import cv2

    out = tmp_path / "stereo.yml"
    n = len(st.BOARD_ANGLES)
    pattern = ["--chessboard", "9x6", "--square-mm", "4"]
    argv = ["calibrate", "stereo", *board_pair_video, "--video-paced", *pattern, "--views", str(n)]
    argv += ["--duration", str(st.duration_s("board") + 5.0), "--out", str(out), "--quiet"]
    assert main(argv) == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert f"{n} usable views counted (kept)" in text and f"views picked: {n} of" in text
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)  # OpenCV's stereo sample's keys
    got = {k: fs.getNode(k).mat() for k in ("M1", "D1", "M2", "D2", "R", "T")}
    rms_px = fs.getNode("avg_reprojection_error").real()
    fs.release()
    assert got["D1"].shape == got["D2"].shape == (1, 5) and got["T"].shape == (3, 1)
    # each station once (the views are distinct by image): the bound of all the stations
    b = st.stereo_crlb(st.corner_sigma_px(rms_px))
    for side, M, K, D, D_true in (
        ("left", got["M1"], st.K_LEFT, got["D1"], st.DIST_LEFT),
        ("right", got["M2"], st.K_RIGHT, got["D2"], st.DIST_RIGHT),
    ):
        for name, (i, j) in (("fx", (0, 0)), ("fy", (1, 1)), ("cx", (0, 2)), ("cy", (1, 2))):
            assert abs(M[i, j] - K[i, j]) < 4 * b[f"sd_{name}_{side}"], (side, name, M[i, j] - K[i, j])
        np.testing.assert_array_less(np.abs(D.ravel() - D_true), 4 * b[f"sd_dist_{side}"])
    T = se3.from_R_t(got["R"], got["T"].ravel())
    assert se3.rot_err_deg(T, st.T_RIGHT_LEFT) < 4 * b["rms_rot_deg"]
    assert se3.trans_err_mm(T, st.T_RIGHT_LEFT) < 4 * b["rms_trans_mm"]
    rec = read_calibration(out)
    assert len(rec.provenance["session_views"]) == n and rec.provenance["session_cams"] == ["left", "right"]
    np.testing.assert_allclose(rec.transforms["T_right_left"], T)


def test_the_stereo_bound_is_the_spread_of_the_solver_on_noisy_corners():
    """The stereo test's tolerance, checked: cv2.stereoCalibrate on the stations' true corners with
    Gaussian noise spreads as :func:`~tests.helpers.stereo_scene.stereo_crlb` predicts (60 draws: the
    RMS errors within 30 % of the bound)."""
    from endolab.camera import project_points
    from endolab.solvers.camera_calib import calibrate_stereo

    (left, right), p, sigma = st.cameras(), st.board().points_grid, 0.1
    rng = np.random.default_rng(5)
    err = []
    for _ in range(60):
        uv = [
            project_points(se3.transform_points(T, p), cam) + rng.normal(0.0, sigma, (len(p), 2))
            for C in st.T_left_grid()
            for cam, T in ((left, C), (right, st.T_RIGHT_LEFT @ C))
        ]
        res = calibrate_stereo([p] * (len(uv) // 2), uv[0::2], uv[1::2], st.SIZE)
        T = res.T_right_left
        err.append(
            [
                res.camera_left.K[0, 0] - st.K_LEFT[0, 0],
                res.camera_right.K[0, 2] - st.K_RIGHT[0, 2],
                se3.rot_err_deg(T, st.T_RIGHT_LEFT),
                se3.trans_err_mm(T, st.T_RIGHT_LEFT),
            ]
        )
    rms = np.sqrt(np.mean(np.square(err), axis=0))
    b = st.stereo_crlb(sigma)
    bound = [b["sd_fx_left"], b["sd_cx_right"], b["rms_rot_deg"], b["rms_trans_mm"]]
    np.testing.assert_allclose(rms / bound, 1.0, atol=0.3)


@pytest.mark.slow  # the scope's stations in real time: 10 s
def test_invariant_point_live_with_a_side_by_side_stereo_scope_recovers_the_hand_eye(tmp_path, capsys):
    """Paper 002's dot, fixed, seen by the stereo scope while the emulator plays the scope's stations:
    the dot is detected and triangulated in each still view; the hand-eye is within 3 times the
    report's bound (the Cramér-Rao bound for the point noise seen in the residuals, which hold the
    Spectra's jitter over the 220 mm lever as well as the triangulation's). The dot's position in the
    tracker frame is not checked against that bound: it also carries the Spectra's systematic field
    error at the dot, which no residual shows."""
    video, scenario, stereo = tmp_path / "dot.mkv", tmp_path / "dot.json", tmp_path / "stereo.json"
    st.write_pair_video([video], "dot")
    scenario.write_text(json.dumps(st.dot_scenario(clock={"mode": "real", "start": "tstart"})))
    write_calibration(st.rig_record(), stereo)
    out = tmp_path / "ip.json"
    n = len(st.DOT_TILTS)
    live = ["--emulate", "spectra", "--scenario", str(scenario), "--tool", "scope", "--video", str(video)]
    argv = ["calibrate", "invariant-point", *live, "--split", "side-by-side", "--video-paced"]
    argv += ["--stereo", str(stereo), "--views", str(n), "--duration", str(st.duration_s("dot") + 5.0)]
    argv += ["--out", str(out), "--quiet"]
    assert main(argv) == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert f"{n} usable views counted (kept)" in text and "moving" in text
    rec = read_calibration(out)
    X_true, _, _ = st.dot_truth()
    X, b = rec.transforms["T_scope_cam"], rec.provenance["bound"]
    assert se3.rot_err_deg(X, X_true) < 3 * b["rmse_rot_deg"]
    assert se3.trans_err_mm(X, X_true) < 3 * b["rmse_t_scope_cam_mm"]
    # one view per station: each view's frame inside its own station's hold
    t_hold = [int(v.split("#")[1].split("|")[0]) / sc.FPS for v in rec.provenance["session_views"]]
    assert sorted(int(t // (sc.HOLD_S + sc.MOVE_S)) for t in t_hold) == list(range(n))
