"""``endolab calibrate PROCEDURE --session DIR``: sessions recorded through real parts, checked against the
simulated truth.

* hand-eye and camera: the NDI emulator (Spectra, the scope marker held at stations; the real driver)
  and the scope camera's video (rendered by the simulator for the same scene, FFV1, read by
  ``CaptureVideoSource``), written by the session ``Recorder`` (``tests/helpers/scope_scene.py``; the
  records are dated on the emulator's virtual clock, so the 11 s scene records in about two seconds);
* stereo: a tower's combined side-by-side frames of both cameras, split when read (``--split``);
* single-image: the hand-eye session's best frame;
* invariant-point: paper 002's dot rendered in both images at each of the scope's stations, the tracker
  records written by the Recorder (the dot's detector and the triangulation are the real ones).

Tolerances come from the noise: the hand-eye's Cramér-Rao bound for the Spectra's specified accuracy
(0.25 mm, and 0.25 mm over the marker's 58 mm RMS radius = 0.004 rad: the CLI's defaults) and OpenCV's
predicted SD of the intrinsics.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from endolab import se3
from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.io.calibration_files import CalibrationRecord, read_calibration, write_calibration
from tests.helpers import scope_scene as sc
from tests.helpers.cli import one_error_line

CHESS = ["--chessboard", "9x6", "--square-mm", "25"]


@pytest.fixture(scope="module")
def scope_session(tmp_path_factory):
    """The hand-eye scene's session (emulator + rendered video) and the true camera's file."""
    d = tmp_path_factory.mktemp("scope")
    video = sc.write_video(d / "scope.mkv")
    camera = d / "camera.json"
    write_calibration(CalibrationRecord(K=sc.K_TRUE, dist=sc.DIST_TRUE, image_size=sc.SIZE), camera)
    return sc.record_on_scene_clock(d, video), camera


def test_hand_eye_from_a_session_recovers_the_simulated_truth(scope_session, tmp_path, capsys):
    session, camera = scope_session
    out = tmp_path / "he.json"
    argv = ["calibrate", "hand-eye", "--session", str(session), "--camera", str(camera), *CHESS]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "views picked: 8 of" in text and "moving" in text and "timing: cam0 - nearest ndi0" in text
    rec = read_calibration(out)
    X, W = rec.transforms["T_scope_cam"], rec.transforms["T_tracker_grid"]
    X_true, W_true, A_true = sc.truth()
    b = rec.provenance["bound"]
    assert se3.rot_err_deg(X, X_true) < b["rmse_T_scope_cam_rot_deg"]
    assert se3.trans_err_mm(X, X_true) < b["rmse_T_scope_cam_trans_mm"]
    assert se3.trans_err_mm(W, W_true) < 2 * b["rmse_T_scope_cam_trans_mm"]
    prov = rec.provenance
    assert (
        prov["session"] == str(session)
        and prov["session_tool"] == "scope"
        and len(prov["session_views"]) == 8
    )
    assert max(prov["session_pose_offset_ms"]) <= 1000 / 120 + 1e-3  # interpolated between 60 Hz samples
    assert prov["data_sha256"] and prov["session_rejected"]["moving"] > 0


def test_each_session_view_is_paired_with_its_own_stations_pose(scope_session):
    from endolab.acquire.session_views import select_views
    from endolab.acquire.view_rules import PatternDetector

    session, _ = scope_session
    views = select_views(session, PatternDetector(sc.board(), absolute=True), cams=("cam0",), tracked=True)
    _, _, A_true = sc.truth()
    for T in views.T_tracker_tool:  # the driver's pose at the frame's time, at one station each
        err = [float(se3.trans_err_mm(T, a)) for a in A_true]
        assert min(err) < 1.0 and se3.rot_err_deg(T, A_true[int(np.argmin(err))]) < 0.2
    assert len({int(np.argmin([se3.trans_err_mm(T, a) for a in A_true])) for T in views.T_tracker_tool}) == 8


def test_camera_from_a_session_recovers_the_simulated_intrinsics(scope_session, tmp_path, capsys):
    session, _ = scope_session
    out = tmp_path / "camera.json"
    assert main(["calibrate", "camera", "--session", str(session), *CHESS, "--out", str(out), "--quiet"]) == 0
    assert "views picked:" in capsys.readouterr().out
    rec = read_calibration(out)
    sd = rec.provenance["bound"]
    for (i, j), name in (((0, 0), "fx"), ((1, 1), "fy"), ((0, 2), "cx"), ((1, 2), "cy")):
        assert abs(rec.K[i, j] - sc.K_TRUE[i, j]) < 4 * sd[f"sd_{name}"] + 0.05, name


def test_single_image_from_a_session_takes_the_frame_with_most_corners(tmp_path, capsys):
    import cv2

    from endolab.io.session import Recorder, Session
    from tests.test_calibrate_sic_cli import _args, plate

    path, img, params, truth, _ = plate.__wrapped__(_Factory(tmp_path))
    img = img if img.ndim == 3 else np.repeat(img[..., None], 3, axis=2)
    half = img.copy()
    half[:, : img.shape[1] // 2] = 90  # the plate half hidden: fewer corners
    with Recorder(tmp_path, session_id="plate") as rec:
        rec.add_camera("cam0", kind="video", source="test")
        for i, frame in enumerate([np.full_like(img, 90), half, img]):
            rec.write_video_frame("cam0", frame, t_grab_ns=10**12 + i * 10**9)
    out = tmp_path / "sic.json"
    argv = ["calibrate", "single-image", "--session", str(tmp_path / "plate"), *_args(params)]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    assert "fewer corners than the best 1" in capsys.readouterr().out
    rec = read_calibration(out)
    assert rec.provenance["image"] == "cam0#2"
    s = Session(tmp_path / "plate")  # the same frame as a file: the same calibration
    cv2.imwrite(str(tmp_path / "frame.png"), s.read_image("cam0", s.video_index("cam0")[2]))
    file_out = tmp_path / "file.json"
    argv = ["calibrate", "single-image", "--image", str(tmp_path / "frame.png"), *_args(params)]
    assert main([*argv, "--out", str(file_out), "--quiet"]) == 0
    np.testing.assert_allclose(rec.K, read_calibration(file_out).K)
    assert abs(rec.K[0, 0] / truth.fx - 1) < 0.03  # as the --image test: the radial fit's bias


class _Factory:
    """A stand-in for pytest's tmp_path_factory (the plate fixture's one call)."""

    def __init__(self, path):
        self.path = path

    def mktemp(self, name):
        (self.path / name).mkdir()
        return self.path / name


def test_session_errors_are_one_line_and_leave_no_file(scope_session, tmp_path, capsys):
    session, camera = scope_session
    out = tmp_path / "he.json"
    base = ["calibrate", "hand-eye", "--camera", str(camera), *CHESS, "--out", str(out)]
    assert main([*base, "--session", str(tmp_path / "none")]) == EXIT["input"]
    one_error_line(capsys, "--session", "is not a recorded session (it does not exist)")
    assert main([*base, "--session", str(session), "--cam", "left"]) == EXIT["input"]
    one_error_line(capsys, "no camera 'left' (it has: cam0); check --cam")
    assert main([*base, "--session", str(session), "--tool", "ref"]) == EXIT["input"]
    one_error_line(capsys, "no tool 'ref' (it has: scope); check --tool")
    wrong = ["--chessboard", "7x5", "--square-mm", "25"]
    argv = ["calibrate", "hand-eye", "--camera", str(camera), *wrong, "--out", str(out), "--quiet"]
    assert main([*argv, "--session", str(session)]) == EXIT["computation"]
    one_error_line(capsys, "chessboard of 7x5 inner corners", "was not found in any of", "check --chessboard")
    strict = [*base, "--session", str(session), "--still-mm", "0.001", "--quiet"]
    assert main(strict) == EXIT["input"]
    one_error_line(capsys, "usable views", "needs at least 3: hold the scope still", "--still-mm")
    assert main([*base, "--session", str(session), "--url", "socket://127.0.0.1:9"]) == EXIT["input"]
    one_error_line(capsys, "--session reads a recorded session", "one form or the other")
    assert not out.exists() and not list(tmp_path.glob(".*tmp*"))


# ---- stereo: one side-by-side camera, recorded without a tracker ------------------------------------

T_RIGHT_LEFT = se3.from_R_t(se3.exp_so3(np.radians([0.5, -1.0, 0.2])), [-60.0, 0.5, 1.0])


def test_stereo_from_a_combined_camera_session_recovers_the_baseline(tmp_path, capsys):
    from endolab.io.session import Recorder
    from endolab.sim.render import render_pattern

    cam, b = sc.camera(), sc.board()
    with Recorder(tmp_path, session_id="tower") as rec:  # a tower's grabber: both views in one frame
        rec.add_camera("tower", kind="video", source="test")
        i = 0
        for a in [(0, 0, 0), (30, 0, 0), (-30, 0, 0), (0, 30, 0), (0, -30, 0), (20, 20, 40)]:
            C = sc.T_cam_grid(a)
            pair = np.hstack([render_pattern(b, cam, C), render_pattern(b, cam, T_RIGHT_LEFT @ C)])
            for _ in range(4):  # a view lasts 0.4 s at 10 Hz: one frame is used, the others refused
                rec.write_video_frame("tower", np.repeat(pair[..., None], 3, 2), t_grab_ns=10**12 + i * 10**8)
                i += 1
    out = tmp_path / "stereo.json"
    argv = [
        "calibrate",
        "stereo",
        "--session",
        str(tmp_path / "tower"),
        "--cam",
        "tower",
        "--split",
        "side-by-side",
    ]
    assert main([*argv, *CHESS, "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    assert "views picked: 6 of 24 frames" in capsys.readouterr().out
    rec = read_calibration(out)
    T = rec.transforms["T_right_left"]
    assert se3.trans_err_mm(T, T_RIGHT_LEFT) < 0.5 and se3.rot_err_deg(T, T_RIGHT_LEFT) < 0.1
    assert rec.provenance["session_split"] == "side-by-side"


# ---- invariant point: paper 002's dot in a stereo scope -------------------------------------------------


def test_invariant_point_from_a_stereo_session_recovers_the_hand_eye(tmp_path, capsys):
    from endolab.io.session import Recorder
    from tests.helpers import stereo_scene as st
    from tests.test_session_views import _frame

    stations = st.dot_stations()
    base, rate = 10**12, 60.0
    with Recorder(tmp_path, session_id="dot") as rec:
        rec.add_tracker("ndi0", kind="tracker", source="test")
        rec.add_camera("left", kind="video", source="test")
        rec.add_camera("right", kind="video", source="test")
        for j in range(int(len(stations) * rate)):  # each station held 1 s
            rec.write_frame(_frame(j, base + int(j / rate * 1e9), stations[j // int(rate)]))
        for k, A in enumerate(stations):
            t_ns = base + int((k + 0.5) * 1e9)
            for name, img in zip(("left", "right"), st.dot_pair(A), strict=True):
                rec.write_video_frame(name, np.repeat(img[:, :, None], 3, axis=2), t_grab_ns=t_ns)
    stereo = tmp_path / "stereo.json"
    write_calibration(st.rig_record(), stereo)
    out = tmp_path / "ip.json"
    argv = ["calibrate", "invariant-point", "--session", str(tmp_path / "dot"), "--stereo", str(stereo)]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    rec = read_calibration(out)
    X = rec.transforms["T_scope_cam"]
    b = rec.provenance["bound"]  # from the residuals: the dot's detection and triangulation noise
    assert se3.rot_err_deg(X, st.DOT_X) < max(4 * b["rmse_rot_deg"], 0.05)
    assert se3.trans_err_mm(X, st.DOT_X) < max(4 * b["rmse_t_scope_cam_mm"], 0.2)
    assert len(rec.provenance["session_views"]) == len(stations)
    assert (
        main(
            [
                *argv[:-2],
                "--stereo",
                str(tmp_path / "stereo.json").replace("stereo.json", "ip.json"),
                "--out",
                str(tmp_path / "x.json"),
            ]
        )
        == EXIT["input"]
    )
    one_error_line(capsys, "is not a stereo calibration (it has no T_right_left)")
    json.loads(out.read_text())
