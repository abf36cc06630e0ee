"""``endolab calibrate camera|pivot`` end to end on the repository's real data, checked against
independent computations (OpenCV's own corners and calibration; a least-squares pivot written here),
and the bad inputs: each one line on stderr, the documented exit status, and no output left behind."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from endolab import se3
from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.io.calibration_files import read_calibration
from endolab.io.datasets import data_dir
from tests.helpers.cli import one_error_line as _one_error_line

RIGHT = data_dir() / "opencv_right_640x480"
PIVOT = data_dir() / "mphy0026_pivot"


# ---- camera ----------------------------------------------------------------------------------------


def _opencv_reference(folder, cols=9, rows=6, square=25.0):
    """OpenCV's own pipeline: findChessboardCorners + cornerSubPix, then calibrateCamera.

    cornerSubPix's half-window is 5 px: the tutorials' 11 px reaches across the neighbouring corners
    of these small, foreshortened squares (up to 0.5 px mean shift on right02.jpg; RMS 0.46 px and
    fx 542.4 px against 0.21 px and 537.5 px with 5 px).
    """
    obj = np.zeros((cols * rows, 3), np.float32)
    obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    objs, imgs, size = [], [], None
    for p in sorted(folder.glob("right[0-9]*.jpg")):
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCorners(g, (cols, rows))
        if not ok:
            continue
        c = cv2.cornerSubPix(
            g, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
        )
        objs.append(obj)
        imgs.append(c)
        size = g.shape[::-1]
    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None)
    return rms, K, dist.ravel(), len(objs)


def test_camera_from_chessboard_photos_matches_opencv(tmp_path, capsys):
    out, report = tmp_path / "camera.yml", tmp_path / "report.html"
    argv = ["calibrate", "camera", "--images", str(RIGHT), "--chessboard", "9x6", "--square-mm", "25"]
    assert main([*argv, "--out", str(out), "--report", str(report)]) == 0
    cap = capsys.readouterr()
    assert "detecting 14/14" in cap.err  # the progress line
    assert "pattern not found in: right.jpg" in cap.out
    rms_cv, K_cv, dist_cv, n_cv = _opencv_reference(RIGHT)
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat().ravel()
    size = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
    fs.release()
    assert size == (640, 480) and n_cv == 13
    # two corner detectors on the same photographs (measured: fx 537.24 against 537.45 px)
    np.testing.assert_allclose(np.diag(K)[:2], np.diag(K_cv)[:2], rtol=2e-3)
    np.testing.assert_allclose(K[:2, 2], K_cv[:2, 2], atol=1.0)
    np.testing.assert_allclose(dist[:2], dist_cv[:2], atol=0.02)
    rec = read_calibration(out)
    np.testing.assert_array_equal(rec.K, K)
    prov = json.loads(fs_string(out))
    assert (
        prov["procedure"] == "camera" and len(prov["views"]) == 13 and "right.jpg" in prov["views_rejected"]
    )
    assert prov["bound"]["sd_fx"] > 0
    page = report.read_text()
    assert '<img src="report.png"' in page and "right14.jpg" in page and "Cramer-Rao" in page
    assert (tmp_path / "report.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def fs_string(path) -> str:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    text = fs.getNode("endolab_provenance").string()
    fs.release()
    return text


def _charuco_views(folder, K):
    from endolab.camera import CameraModel
    from endolab.patterns import CharucoBoard
    from endolab.sim.render import render_pattern

    board = CharucoBoard(5, 7, 40.0, 20.0, "DICT_6X6_250")
    cam = CameraModel(K, np.array([-0.1, 0.02, 0.0, 0.0, 0.0]), (640, 480))
    centre = np.array([120.0, 160.0, 0.0])
    angles = [(30, 0, 5), (-30, 5, -5), (0, 30, 10), (5, -30, 0), (25, 25, 30), (-25, -25, -20)]
    angles += [(25, -25, 60), (-25, 25, -45)]
    for i, a in enumerate(angles):
        R = se3.exp_so3(np.radians(a))
        T = se3.from_R_t(R, -R @ centre + np.array([0.0, 0.0, 650.0]))
        cv2.imwrite(str(folder / f"view{i}.png"), render_pattern(board, cam, T))


def test_camera_from_charuco_views_recovers_the_rendering_camera(tmp_path, capsys):
    K_true = np.array([[600.0, 0.0, 321.0], [0.0, 600.0, 238.0], [0.0, 0.0, 1.0]])
    _charuco_views(tmp_path, K_true)
    out = tmp_path / "c.json"
    argv = ["calibrate", "camera", "--images", str(tmp_path), "--charuco", "5x7", "--square-mm", "40"]
    argv += ["--marker-mm", "20", "--dictionary", "DICT_6X6_250", "--out", str(out), "--quiet"]
    assert main(argv) == 0, capsys.readouterr().err
    assert capsys.readouterr().err == ""  # --quiet: no progress line
    rec = read_calibration(out)
    np.testing.assert_allclose(np.diag(rec.K)[:2], np.diag(K_true)[:2], rtol=5e-3)
    np.testing.assert_allclose(rec.K[:2, 2], K_true[:2, 2], atol=2.0)
    assert rec.provenance["procedure"] == "camera" and rec.provenance["solvers"][0]["rms_px"] < 0.5


def test_camera_bad_inputs_are_one_line_with_their_status_and_leave_nothing(tmp_path, capsys):
    out = tmp_path / "c.json"
    base = ["calibrate", "camera", "--square-mm", "25", "--out", str(out), "--quiet"]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([*base, "--images", str(empty), "--chessboard", "9x6"]) == EXIT["input"]
    _one_error_line(capsys, "endolab calibrate camera: error:", "holds no images")
    assert main([*base, "--images", str(RIGHT), "--chessboard", "5x4"]) == EXIT["computation"]
    _one_error_line(capsys, "was not found in any of the 14 images", "--chessboard")
    two = tmp_path / "two"
    two.mkdir()
    for name in ("right01.jpg", "right02.jpg"):
        shutil.copy(RIGHT / name, two / name)
    assert main([*base, "--images", str(two), "--chessboard", "9x6"]) == EXIT["input"]
    _one_error_line(capsys, "found in 2 of the 2 images", "at least 3 views")
    assert main([*base, "--images", str(RIGHT), "--chessboard", "9by6"]) == EXIT["input"]
    _one_error_line(capsys, "--chessboard must be COLSxROWS")
    assert not out.exists() and not list(tmp_path.glob(".*tmp"))
    argv = [
        "calibrate",
        "camera",
        "--images",
        str(RIGHT),
        "--chessboard",
        "9x6",
        "--square-mm",
        "25",
        "--quiet",
    ]
    assert main([*argv, "--out", str(tmp_path / "c.foo")]) == EXIT["input"]
    _one_error_line(capsys, "cannot tell the calibration format")
    assert main([*argv, "--out", str(tmp_path / "no" / "c.json")]) == EXIT["input"]
    _one_error_line(capsys, "does not exist")
    assert main([*argv, "--out", str(out), "--report", str(tmp_path / "r.pdf")]) == EXIT["input"]
    _one_error_line(capsys, "a report is .html")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "two"]


def test_help_shows_an_example_per_procedure(capsys):
    for proc in ("camera", "pivot", "hand-eye", "stereo"):
        with pytest.raises(SystemExit):
            main(["calibrate", proc, "--help"])
        assert f"endolab calibrate {proc} --" in capsys.readouterr().out


# ---- pivot -----------------------------------------------------------------------------------------


def _pivot_poses() -> np.ndarray:
    files = sorted(PIVOT.glob("*.txt"), key=lambda p: int(p.stem))
    return np.stack([np.loadtxt(p) for p in files])


def _lstsq_pivot(T: np.ndarray) -> np.ndarray:
    """Independent algebraic pivot: [R_i, -I] (p_tip, p_pivot) = -t_i, solved by numpy."""
    A = np.concatenate([T[:, :3, :3], -np.broadcast_to(np.eye(3), (len(T), 3, 3))], axis=2).reshape(-1, 6)
    return np.linalg.lstsq(A, -T[:, :3, 3].reshape(-1), rcond=None)[0]


def test_pivot_from_a_folder_of_pose_files_matches_least_squares(tmp_path, capsys):
    out, report = tmp_path / "tip.json", tmp_path / "tip.png"
    assert (
        main(["calibrate", "pivot", "--poses", str(PIVOT), "--out", str(out), "--report", str(report)]) == 0
    )
    assert "Cramer-Rao bound" in capsys.readouterr().out
    x = _lstsq_pivot(_pivot_poses())
    rec = read_calibration(out)
    np.testing.assert_allclose(rec.transforms["T_tool_tip"][:3, 3], x[:3], atol=1e-6)
    np.testing.assert_allclose(rec.transforms["T_tracker_pivot"][:3, 3], x[3:], atol=1e-6)
    b = rec.provenance["bound"]
    assert 0 < b["rmse_p_tool_tip_mm"] < 1.0 and rec.provenance["n_poses_read"] == 1151
    assert report.read_bytes()[:4] == b"\x89PNG"


def _frames(T_pointer: np.ndarray, with_other: bool):
    from tests.helpers.frames import tracker_frames

    return tracker_frames({"pointer": T_pointer, "ref": T_pointer} if with_other else {"pointer": T_pointer})


def test_pivot_from_an_ndi_csv_and_a_recorded_session(tmp_path, capsys):
    from endolab.io.seqfile import write_ndi_csv
    from endolab.io.session import Recorder

    T = _pivot_poses()[::5]
    x = _lstsq_pivot(T)
    csv_path = write_ndi_csv(tmp_path / "poses.csv", _frames(T, with_other=True))
    out = tmp_path / "tip.json"
    assert (
        main(["calibrate", "pivot", "--poses", str(csv_path), "--out", str(out), "--quiet"]) == EXIT["input"]
    )
    _one_error_line(capsys, "holds 2 tools (pointer, ref); pick one with --tool NAME")
    argv = ["calibrate", "pivot", "--poses", str(csv_path), "--tool", "pointer", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    np.testing.assert_allclose(read_calibration(out).transforms["T_tool_tip"][:3, 3], x[:3], atol=1e-4)
    with Recorder(tmp_path, session_id="s") as rec:
        rec.add_tracker("ndi0", source="test")
        for f in _frames(T, with_other=False):
            rec.write_frame(f)
    out2 = tmp_path / "tip.yml"
    assert main(["calibrate", "pivot", "--session", str(tmp_path / "s"), "--out", str(out2), "--quiet"]) == 0
    capsys.readouterr()
    np.testing.assert_allclose(
        read_calibration(out2, "opencv").transforms["T_tool_tip"][:3, 3], x[:3], atol=1e-4
    )


def test_pivot_bad_inputs_are_one_line_with_their_status_and_leave_nothing(tmp_path, capsys):
    from endolab.io.seqfile import write_ndi_csv

    out = tmp_path / "tip.json"
    T = np.stack([se3.from_R_t(se3.exp_so3([0.0, 0.0, a]), [1.0, 2.0, 3.0]) for a in np.linspace(0, 1, 30)])
    degenerate = write_ndi_csv(tmp_path / "z.csv", _frames(T, with_other=False))
    base = ["calibrate", "pivot", "--out", str(out), "--quiet"]
    assert main([*base, "--poses", str(degenerate)]) == EXIT["input"]
    _one_error_line(capsys, "endolab calibrate pivot: error:", "rotated about one axis only")
    few = write_ndi_csv(tmp_path / "few.csv", _frames(_pivot_poses()[:3], with_other=False))
    assert main([*base, "--poses", str(few)]) == EXIT["input"]
    _one_error_line(capsys, "3 tracked poses", "at least 4")
    assert main([*base, "--poses", str(few), "--tool", "stylus"]) == EXIT["input"]
    _one_error_line(capsys, "no tool 'stylus'")
    bad = tmp_path / "bad.csv"
    bad.write_text("#Tools,x\n1,pointer,zz\n")
    assert main([*base, "--poses", str(bad)]) == EXIT["data"]
    _one_error_line(capsys, "bad.csv")
    assert main([*base, "--poses", str(tmp_path / "poses.json")]) == EXIT["input"]
    _one_error_line(capsys, "does not exist")
    assert main([*base, "--session", str(tmp_path)]) == EXIT["input"]
    _one_error_line(capsys, "--session", "is not a recorded session")
    assert not out.exists() and not list(tmp_path.glob(".*tmp"))


# ---- hand-eye --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "method, opencv", [(None, cv2.CALIB_HAND_EYE_PARK), ("tsai", cv2.CALIB_HAND_EYE_TSAI)]
)
def test_hand_eye_from_pose_files_matches_opencv(tmp_path, capsys, method, opencv):
    """The default (Park & Martin) and Tsai against OpenCV's same method on NifTK's real views."""
    from endolab.io.datasets import load_niftk_handeye

    d = data_dir() / "mphy0026_niftk_handeye" / "2018.03.14_15-04-12-628"
    out = tmp_path / "he.json"
    argv = ["calibrate", "hand-eye", "--scope-poses", str(d / "calib.tracking.*.4x4")]
    argv += ["--camera-poses", str(d / "calib.left.camera.*.4x4"), "--out", str(out), "--quiet"]
    argv += [] if method is None else ["--method", method]
    assert main(argv) == 0, capsys.readouterr().err
    assert "Cramer-Rao bound" in capsys.readouterr().out
    data = load_niftk_handeye(0)
    A, C = data.T_tracker_scope, data.T_cam_grid
    R, t = cv2.calibrateHandEye(A[:, :3, :3], A[:, :3, 3], C[:, :3, :3], C[:, :3, 3], method=opencv)
    X = read_calibration(out).transforms["T_scope_cam"]
    assert se3.rot_err_deg(X, se3.from_R_t(R, t.ravel(), check=False)) < 0.05
    np.testing.assert_allclose(X[:3, 3], t.ravel(), atol=0.5)
    # NifTK's own Tsai result, saved with the data, is 8.5 mm away on these four views
    assert np.linalg.norm(X[:3, 3] - data.saved["T_scope_cam/tsai"][:3, 3]) < 10.0


def test_hand_eye_bad_inputs(tmp_path, capsys):
    d = data_dir() / "mphy0026_niftk_handeye" / "2018.03.14_15-04-12-628"
    out = tmp_path / "he.json"
    argv = ["calibrate", "hand-eye", "--scope-poses", str(d / "calib.tracking.[012].4x4")]
    argv += ["--camera-poses", str(d / "calib.left.camera.*.4x4"), "--out", str(out), "--quiet"]
    assert main(argv) == EXIT["input"]
    _one_error_line(capsys, "3 scope poses but 4 camera poses")
    assert not out.exists()
