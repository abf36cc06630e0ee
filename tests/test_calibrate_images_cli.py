"""``endolab calibrate hand-eye --images``: the pattern posed by PnP in rendered views of a ChArUco board
whose ground truth (the camera, T_scope_cam, T_tracker_grid) is known, and the bad inputs.

No folder of data/ has a tracked scope's images (the NifTK and Viking sets carry poses and detected
points only), so the views are rendered by endolab.sim.render with the truth chosen here."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from endolab import se3
from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.io.calibration_files import CalibrationRecord, read_calibration, write_calibration
from tests.helpers.cli import one_error_line as _one_error_line

K_TRUE = np.array([[600.0, 0.0, 321.0], [0.0, 600.0, 238.0], [0.0, 0.0, 1.0]])
DIST_TRUE = np.array([-0.1, 0.02, 0.0, 0.0, 0.0])
X_TRUE = se3.from_R_t(se3.exp_so3(np.radians([3.0, -2.0, 1.5])), [4.0, -12.0, 180.0])  # T_scope_cam
W_TRUE = se3.from_R_t(se3.exp_so3(np.radians([170.0, 10.0, -30.0])), [100.0, 50.0, -900.0])  # T_tracker_grid
ANGLES = [(30, 0, 5), (-30, 5, -5), (0, 30, 10), (5, -30, 0), (25, 25, 30), (-25, -25, -20)]
ANGLES += [(25, -25, 60), (-25, 25, -45)]
CHARUCO = ["--charuco", "5x7", "--square-mm", "40", "--marker-mm", "20", "--dictionary", "DICT_6X6_250"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The rendered scene, once per module (rendering is most of the time); tests copy what they change."""
    return _scene(tmp_path_factory.mktemp("scene"))


def _scene(tmp_path, blank: bool = True):
    """Rendered views in ``views/``, the scope's poses (4x4 text files) in ``scope/``, the camera file."""
    from endolab.camera import CameraModel
    from endolab.patterns import CharucoBoard
    from endolab.sim.render import render_pattern

    board = CharucoBoard(5, 7, 40.0, 20.0, "DICT_6X6_250")
    cam = CameraModel(K_TRUE, DIST_TRUE, (640, 480))
    views, scope = tmp_path / "views", tmp_path / "scope"
    views.mkdir()
    scope.mkdir()
    centre = np.array([120.0, 160.0, 0.0])
    for i, a in enumerate(ANGLES):
        R = se3.exp_so3(np.radians(a))
        C = se3.from_R_t(R, -R @ centre + np.array([0.0, 0.0, 650.0]))  # T_cam_grid
        cv2.imwrite(str(views / f"view{i}.png"), render_pattern(board, cam, C))
        np.savetxt(scope / f"{i}.txt", W_TRUE @ se3.inv(C) @ se3.inv(X_TRUE))  # T_tracker_scope
    if blank:  # a view without the board: posed by nobody, paired with a scope pose all the same
        cv2.imwrite(str(views / "view8.png"), np.full((480, 640), 128, np.uint8))
        np.savetxt(scope / "8.txt", W_TRUE @ se3.inv(X_TRUE))
    camera = tmp_path / "camera.json"
    write_calibration(CalibrationRecord(K=K_TRUE, dist=DIST_TRUE, image_size=(640, 480)), camera)
    return views, scope, camera


def test_hand_eye_from_rendered_images_recovers_the_truth(scene, tmp_path, capsys):
    views, scope, camera = scene
    out, report = tmp_path / "he.json", tmp_path / "he.html"
    argv = ["calibrate", "hand-eye", "--scope-poses", str(scope), "--images", str(views)]
    argv += ["--camera", str(camera), *CHARUCO, "--out", str(out), "--report", str(report)]
    assert main(argv) == 0, capsys.readouterr().err
    cap = capsys.readouterr()
    assert "posing 9/9" in cap.err and "no pose from: view8.png" in cap.out
    rec = read_calibration(out)
    X, W = rec.transforms["T_scope_cam"], rec.transforms["T_tracker_grid"]
    # noise-free poses: what is left is PnP on rendered corners (measured: 0.012 deg, 0.14 mm;
    # the bound for 0.25 mm / 0.005 rad tracker noise is 0.35 deg, 3.0 mm)
    assert se3.rot_err_deg(X, X_TRUE) < 0.05
    np.testing.assert_allclose(X[:3, 3], X_TRUE[:3, 3], atol=0.5)
    np.testing.assert_allclose(W[:3, 3], W_TRUE[:3, 3], atol=0.5)
    prov = rec.provenance
    assert (
        prov["camera_source"] == "images" and prov["n_views"] == 8 and "view8.png" in prov["views_rejected"]
    )
    assert all(r < 0.3 for r in prov["pnp_rms_px"][:8]) and prov["pnp_rms_px"][8] is None
    page = report.read_text()
    assert "view7.png" in page and "PnP RMS (px)" in page and "Cramer-Rao" in page


def test_hand_eye_from_images_bad_inputs(scene, tmp_path, capsys):
    views, _, camera = scene
    scope = shutil.copytree(scene[1], tmp_path / "scope")
    out = tmp_path / "he.json"
    base = ["calibrate", "hand-eye", "--images", str(views), "--out", str(out), "--quiet"]
    (scope / "8.txt").unlink()
    assert main([*base, "--scope-poses", str(scope), "--camera", str(camera), *CHARUCO]) == EXIT["input"]
    _one_error_line(capsys, "9 images in", "but 8 scope poses", "paired by order")
    assert main([*base, "--scope-poses", str(scope), *CHARUCO]) == EXIT["input"]
    _one_error_line(capsys, "--camera FILE")
    assert main([*base, "--scope-poses", str(scope), "--camera", str(camera)]) == EXIT["input"]
    _one_error_line(capsys, "--chessboard COLSxROWS or --charuco")
    argv = [*base, "--scope-poses", str(scope), "--camera", str(camera), "--chessboard", "9x6"]
    np.savetxt(scope / "8.txt", np.eye(4))
    assert main([*argv, "--square-mm", "25"]) == EXIT["computation"]
    _one_error_line(capsys, "gave a pose in none of the 9 images")
    small = tmp_path / "small.json"
    write_calibration(CalibrationRecord(K=K_TRUE, dist=DIST_TRUE, image_size=(320, 240)), small)
    assert main([*base, "--scope-poses", str(scope), "--camera", str(small), *CHARUCO]) == EXIT["input"]
    _one_error_line(capsys, "640x480 px but the camera calibration is for 320x240")
    assert not out.exists() and not list(tmp_path.glob(".*tmp"))
