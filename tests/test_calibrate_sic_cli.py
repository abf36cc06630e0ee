"""``endolab calibrate single-image``: paper 000's single-image calibration from one rendered plate image.

The image is paper 000's plate (a ChArUco board, ``Params().pattern``) seen by its simulated 30 deg
scope (``make_scope``; the truth is the scope's radtan camera), rendered by the experiment's own
``render_view``. The command's camera must match the truth within the bias of fitting a radial model to
a lens with tangential terms, and equal what paper 000's code (``calibrate_single_image`` on the
pattern's detections) returns for the same image.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from endolab import se3
from endolab.cli import main
from endolab.experiments.oblique import simulation as sim
from endolab.experiments.oblique.params import Params
from endolab.io.calibration_files import read_calibration
from endolab.sim.motions import look_at
from endolab.solvers.sic import calibrate_single_image


def _args(params: Params) -> list[str]:
    pat = params.pattern
    return [
        "--charuco",
        f"{pat.squares_x}x{pat.squares_y}",
        "--square-mm",
        repr(pat.square_mm),
        "--marker-mm",
        repr(pat.marker_mm),
        "--dictionary",
        pat.dictionary,
    ]


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    """A 30 deg tilted view of paper 000's plate at 80 mm, written as PNG; (path, image, params, truth)."""
    params = Params()
    scope = sim.make_scope(params)
    L = params.squares * params.square_mm
    tilt, az, d = math.radians(30.0), 0.7, 80.0
    target = np.array([L / 2, L / 2, 0.0])
    eye = target + d * np.array(
        [math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), -math.cos(tilt)]
    )
    T_cam_grid = se3.inv(look_at(eye, target, (0.0, 1.0, 0.0)))
    img = sim.render_view(
        scope, 0.0, T_cam_grid, sim.plate_texture(params), params=params, rng=np.random.default_rng(0)
    )
    path = tmp_path_factory.mktemp("sic") / "plate.png"
    assert cv2.imwrite(str(path), img)
    return path, img, params, scope.camera, T_cam_grid


def test_single_image_matches_the_truth_and_paper_000s_code(plate, tmp_path, capsys):
    path, img, params, truth, T_true = plate
    out, rep = tmp_path / "scope.json", tmp_path / "scope.html"
    assert main(["calibrate", "single-image", "--image", str(path), *_args(params), "--out", str(out),
                 "--report", str(rep), "--quiet"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "radial model" in text and "Cramer-Rao SD" in text and f"wrote {out}" in text
    rec = read_calibration(out)
    cam = rec.camera()
    # the truth: radtan with tangential terms, which no SIC model has; measured bias 2.0 % in f, 11 px
    # in the principal point on this view
    assert abs(cam.fx / truth.fx - 1) < 0.03 and cam.fx == cam.fy
    assert np.hypot(cam.cx - truth.cx, cam.cy - truth.cy) < 15.0
    # paper 000's own code on the same image
    det = params.pattern.detect(cv2.imread(str(path), cv2.IMREAD_UNCHANGED))
    ref = calibrate_single_image(det.object_points, det.image_points, (img.shape[1], img.shape[0]))
    assert cam.model == ref.camera.model and rec.camera_model == ref.camera.model != "radtan"
    np.testing.assert_allclose(cam.K, ref.camera.K, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.dist, ref.camera.dist, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.transforms["T_cam_grid"], ref.T_cam_grid, atol=1e-9)
    ang = np.degrees(np.linalg.norm(se3.log_so3(rec.transforms["T_cam_grid"][:3, :3] @ T_true[:3, :3].T)))
    assert ang < 2.0
    prov = rec.provenance
    assert prov["procedure"] == "single-image" and prov["solvers"][0]["result"] == "SingleImageCalibration"
    assert prov["bound"]["sd_f"] == pytest.approx(ref.sd_f_px, abs=1e-9)
    page = rep.read_text()
    assert "corner" in page and "outlier" in page.lower() and rep.with_suffix(".png").is_file()


def test_models_choose_what_is_fitted(plate, tmp_path):
    path, _, params, _, _ = plate
    out = tmp_path / "div1.json"
    assert main(["calibrate", "single-image", "--image", str(path), *_args(params), "--model", "div1",
                 "--out", str(out), "--quiet"]) == 0  # fmt: skip
    doc = json.loads(out.read_text())
    assert doc["version"] == 2 and doc["camera"]["model"] == "division1" and len(doc["camera"]["dist"]) == 1
    assert doc["provenance"]["models_tried"] == ["div1"]


def test_bad_input(plate, tmp_path, capsys):
    path, img, params, _, _ = plate
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full_like(img, 128))
    run = ["calibrate", "single-image", *_args(params), "--quiet"]
    assert main([*run, "--image", str(blank), "--out", str(tmp_path / "a.json")]) == 6
    assert main([*run, "--image", str(tmp_path / "missing.png"), "--out", str(tmp_path / "b.json")]) == 3
    assert "missing.png does not exist" in capsys.readouterr().err
    yml = tmp_path / "div.yml"
    assert main([*run, "--image", str(path), "--model", "div1", "--out", str(yml)]) == 3
    err = capsys.readouterr().err
    assert "division-model camera (division1)" in err and "OpenCV FileStorage cannot store" in err
    assert len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blank.png"]
