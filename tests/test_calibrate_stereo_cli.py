"""``endolab calibrate stereo`` on rendered pairs of ChArUco views with a known stereo rig (two cameras of
different intrinsics and distortion, a chosen T_right_left), as two folders and as side-by-side frames,
and the bad inputs.

data/progressive_002 holds one checkerboard pair only (a stereo calibration needs at least 3), and no
other folder of data/ has stereo images, so the pairs are rendered by endolab.sim.render."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from endolab import se3
from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.io.calibration_files import read_calibration
from tests.helpers.cli import one_error_line as _one_error_line

K_L = np.array([[600.0, 0.0, 321.0], [0.0, 600.0, 238.0], [0.0, 0.0, 1.0]])
K_R = np.array([[590.0, 0.0, 316.0], [0.0, 591.0, 243.0], [0.0, 0.0, 1.0]])
D_L, D_R = np.array([-0.1, 0.02, 0.0, 0.0, 0.0]), np.array([-0.05, 0.01, 0.0, 0.0, 0.0])
T_RL = se3.from_R_t(se3.exp_so3(np.radians([0.5, -3.0, 0.8])), [-50.0, 1.0, 2.0])  # left cam -> right cam
ANGLES = [(30, 0, 5), (-30, 5, -5), (0, 30, 10), (5, -30, 0), (25, 25, 30), (-25, -25, -20)]
ANGLES += [(25, -25, 60), (-25, 25, -45)]
CHARUCO = ["--charuco", "5x7", "--square-mm", "40", "--marker-mm", "20", "--dictionary", "DICT_6X6_250"]
# the rig has no k3; with it free, 8 views fit k3 = -2.7 in the right camera
FIT = [*CHARUCO, "--n-dist", "4"]


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    """``left/``, ``right/`` (view0.png ...) and ``sbs/`` (the same pairs side by side)."""
    from endolab.camera import CameraModel
    from endolab.patterns import CharucoBoard
    from endolab.sim.render import render_pattern

    root = tmp_path_factory.mktemp("stereo")
    board = CharucoBoard(5, 7, 40.0, 20.0, "DICT_6X6_250")
    cl, cr = CameraModel(K_L, D_L, (640, 480)), CameraModel(K_R, D_R, (640, 480))
    for d in ("left", "right", "sbs"):
        (root / d).mkdir()
    centre = np.array([120.0, 160.0, 0.0])
    for i, a in enumerate(ANGLES):
        R = se3.exp_so3(np.radians(a))
        C = se3.from_R_t(R, -R @ centre + np.array([25.0, 0.0, 650.0]))  # T_left_grid
        left, right = render_pattern(board, cl, C), render_pattern(board, cr, T_RL @ C)
        cv2.imwrite(str(root / "left" / f"view{i}.png"), left)
        cv2.imwrite(str(root / "right" / f"view{i}.png"), right)
        cv2.imwrite(str(root / "sbs" / f"frame{i}.png"), np.hstack([left, right]))
    return root


def _check(rec):
    np.testing.assert_allclose(np.diag(rec.K)[:2], np.diag(K_L)[:2], rtol=5e-3)
    np.testing.assert_allclose(np.diag(rec.K_right)[:2], np.diag(K_R)[:2], rtol=5e-3)
    np.testing.assert_allclose(rec.K_right[:2, 2], K_R[:2, 2], atol=2.0)
    T = rec.transforms["T_right_left"]
    assert se3.rot_err_deg(T, T_RL) < 0.1
    # measured: (-50.12, 1.02, 2.83) mm against (-50, 1, 2): z, along the optical axis, is the least
    # determined, coupled to the principal points (recovered cy 1.1 and 2.1 px off from 8 views)
    np.testing.assert_allclose(T[:3, 3], T_RL[:3, 3], atol=1.0)
    assert abs(np.linalg.norm(T[:3, 3]) - np.linalg.norm(T_RL[:3, 3])) < 0.3


def test_stereo_from_two_folders_recovers_the_rig(pairs, tmp_path, capsys):
    out, report = tmp_path / "stereo.yml", tmp_path / "stereo.html"
    argv = ["calibrate", "stereo", "--left", str(pairs / "left"), "--right", str(pairs / "right"), *FIT]
    assert main([*argv, "--out", str(out), "--report", str(report)]) == 0, capsys.readouterr().err
    cap = capsys.readouterr()
    assert "detecting 8/8" in cap.err and "baseline" in cap.out
    rec = read_calibration(out)
    _check(rec)
    print(
        "MEASURED",
        rec.K[:2, 2],
        rec.K_right[:2, 2],
        np.diag(rec.K_right)[:2],
        se3.rot_err_deg(rec.transforms["T_right_left"], T_RL),
        rec.transforms["T_right_left"][:3, 3],
        rec.dist_right,
    )
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)  # the keys of OpenCV's stereo sample
    np.testing.assert_array_equal(fs.getNode("M2").mat(), rec.K_right)
    np.testing.assert_allclose(fs.getNode("T").mat().ravel(), rec.transforms["T_right_left"][:3, 3])
    fs.release()
    assert rec.provenance["procedure"] == "stereo" and rec.provenance["views"][0] == "view0.png|view0.png"
    page = report.read_text()
    assert "right RMS (px)" in page and "view5.png" in page


def test_stereo_from_side_by_side_frames(pairs, tmp_path, capsys):
    out = tmp_path / "stereo.json"
    argv = ["calibrate", "stereo", "--left", str(pairs / "sbs"), "--split", "side-by-side", *FIT]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    _check(read_calibration(out))


def test_stereo_bad_inputs(pairs, tmp_path, capsys):
    out = tmp_path / "s.json"
    base = ["calibrate", "stereo", *CHARUCO, "--out", str(out), "--quiet"]
    assert main([*base, "--left", str(pairs / "left")]) == EXIT["input"]
    _one_error_line(capsys, "--right DIR", "--split")
    few = tmp_path / "few"
    few.mkdir()
    (few / "view0.png").write_bytes((pairs / "right" / "view0.png").read_bytes())
    assert main([*base, "--left", str(pairs / "left"), "--right", str(few)]) == EXIT["input"]
    _one_error_line(capsys, "8 images in", "but 1 in", "sorted name")
    argv = [*base, "--left", str(pairs / "sbs"), "--split", "top-bottom"]
    assert main(argv) == EXIT["computation"]
    _one_error_line(capsys, "found in both images of none of the 8 pairs")
    assert not out.exists() and not list(tmp_path.glob(".*tmp"))
