"""Kannala-Brandt (fisheye) cameras in OpenCV FileStorage: written as OpenCV's calibration sample writes
them (``fisheye_model: 1``, ``camera_matrix`` K, ``distortion_coefficients`` D = k1..k4), read back by
``cv2.FileStorage``, projected by ``cv2.fisheye.projectPoints`` exactly as endolab projects them, and the
other markings of the field read (``distortion_model``, ``distortion_type``), disagreements refused."""

import math

import cv2
import numpy as np
import pytest

from endolab.camera import CameraModel, project_points
from endolab.cli import main
from endolab.errors import DataError
from endolab.io.calibration_files import CalibrationRecord, read_calibration, write_calibration
from tests.helpers.tolerances import TOL

SIZE = (1280, 720)


def _kb_camera(rng, skew=0.0) -> CameraModel:
    fx = rng.uniform(300.0, 900.0)
    K = np.array(
        [
            [fx, skew, rng.uniform(600, 680)],
            [0, fx * rng.uniform(0.97, 1.03), rng.uniform(330, 390)],
            [0, 0, 1],
        ]
    )
    dist = rng.uniform(-1, 1, 4) * [0.1, 0.02, 0.005, 0.005]  # monotone up to 55 deg, as the camera tests
    return CameraModel(K, dist, SIZE, "kannala_brandt")


def _record(cam: CameraModel) -> CalibrationRecord:
    return CalibrationRecord(K=cam.K, dist=cam.dist, image_size=cam.image_size, camera_model=cam.model)


def _points(rng, n=200, max_deg=55.0) -> np.ndarray:
    """Points in front of the camera up to ``max_deg`` off the axis (mm)."""
    r = math.tan(math.radians(max_deg)) * np.sqrt(rng.uniform(0, 1, n))
    phi, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(20, 300, n)
    return np.column_stack((r * np.cos(phi) * z, r * np.sin(phi) * z, z))


@pytest.mark.parametrize("suffix", [".yml", ".xml", ".json"])
def test_a_fisheye_camera_round_trips_through_cv2_filestorage(tmp_path, suffix):
    cam = _kb_camera(np.random.default_rng(1))
    path = tmp_path / f"fisheye{suffix}"
    write_calibration(_record(cam), path, "opencv")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert int(fs.getNode("fisheye_model").real()) == 1
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), cam.K)
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat().ravel(), cam.dist)
    fs.release()
    back = read_calibration(path)
    assert back.camera_model == "kannala_brandt" and back.image_size == SIZE
    np.testing.assert_array_equal(back.dist, cam.dist)
    # a radtan camera is written without the key, as before
    radtan = tmp_path / f"radtan{suffix}"
    write_calibration(
        CalibrationRecord(K=cam.K, dist=[0.1, -0.05, 0.0, 0.0, 0.01], image_size=SIZE), radtan, "opencv"
    )
    fs = cv2.FileStorage(str(radtan), cv2.FILE_STORAGE_READ)
    assert fs.getNode("fisheye_model").empty()
    fs.release()


@pytest.mark.parametrize("skew", [0.0, 1.5])
def test_cv2_fisheye_projects_the_exported_K_D_as_endolab_does(tmp_path, skew):
    rng = np.random.default_rng(2)
    cam = _kb_camera(rng, skew)
    path = tmp_path / "fisheye.yml"
    write_calibration(_record(cam), path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    K, D = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    p = _points(rng)
    # cv2.fisheye reads fx, fy, cx, cy from K and the skew as alpha = K[0, 1] / fx
    uv_cv = cv2.fisheye.projectPoints(
        p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D, alpha=K[0, 1] / K[0, 0]
    )
    uv_cv = uv_cv[0].reshape(-1, 2)
    np.testing.assert_allclose(
        project_points(p, read_calibration(path).camera()), uv_cv, rtol=0, atol=TOL.reproj_px
    )
    np.testing.assert_allclose(project_points(p, cam), uv_cv, rtol=0, atol=TOL.reproj_px)


def test_convert_writes_a_fisheye_camera_to_opencv(tmp_path, capsys):
    src, dst = tmp_path / "kb.json", tmp_path / "kb.yml"
    write_calibration(_record(_kb_camera(np.random.default_rng(3))), src)
    assert main(["convert", str(src), str(dst)]) == 0, capsys.readouterr().err
    back = read_calibration(dst)
    assert back.camera_model == "kannala_brandt"
    np.testing.assert_array_equal(back.K, read_calibration(src).K)


def _cv2_file(path, **keys):
    """A FileStorage file written by cv2 itself, with ``keys`` (matrices as opencv-matrix)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in keys.items():
        fs.write(k, v)
    fs.release()
    return path


K_OTHER = np.array([[420.0, 0.0, 640.5], [0.0, 421.0, 360.5], [0.0, 0.0, 1.0]])
D_KB = np.array([[0.05], [-0.01], [0.002], [-0.0004]])  # 4 x 1, as OpenCV's sample keeps cv2.fisheye's D


def test_a_file_as_opencvs_calibration_sample_writes_it_is_fisheye(tmp_path):
    # saveCameraParams' keys, in its order, with s.useFisheye true
    path = _cv2_file(
        tmp_path / "out_camera_data.yml",
        calibration_time="Mon Jan  1 00:00:00 2024",
        nr_of_frames=25,
        image_width=1280,
        image_height=720,
        board_width=9,
        board_height=6,
        square_size=25.0,
        flags=14,
        fisheye_model=1,
        camera_matrix=K_OTHER,
        distortion_coefficients=D_KB,
        avg_reprojection_error=0.31,
    )
    rec = read_calibration(path)
    assert rec.camera_model == "kannala_brandt" and rec.camera().model == "kannala_brandt"
    np.testing.assert_array_equal(rec.dist, D_KB.ravel())
    assert rec.provenance["opencv"]["flags"] == 14 and "fisheye_model" not in rec.provenance["opencv"]


@pytest.mark.parametrize(
    "keys, model",
    [
        ({"distortion_model": "fisheye"}, "kannala_brandt"),
        ({"distortion_model": "equidistant"}, "kannala_brandt"),
        ({"distortion_type": "equidistant"}, "kannala_brandt"),
        ({"fisheye_model": 1, "distortion_model": "Fisheye"}, "kannala_brandt"),
        ({"fisheye_model": 0}, "radtan"),
        ({"distortion_model": "plumb_bob"}, "radtan"),
        ({"distortion_type": "radialtangential"}, "radtan"),
    ],
)
def test_the_other_markings_are_read(tmp_path, keys, model):
    dist = D_KB if model == "kannala_brandt" else np.array([[0.1, -0.05, 0.001, 0.0, 0.01]])
    path = _cv2_file(tmp_path / "cam.yml", camera_matrix=K_OTHER, distortion_coefficients=dist, **keys)
    assert read_calibration(path).camera_model == model


@pytest.mark.parametrize(
    "keys, needle",
    [
        ({"distortion_model": "mei"}, "distortion_model 'mei' is no camera model endolab reads"),
        ({"fisheye_model": 1, "distortion_model": "plumb_bob"}, "markings disagree"),
        ({"fisheye_model": "yes"}, "fisheye_model must be 0 or 1"),
        ({"distortion_type": 0}, "distortion_type 0 is no camera model"),
    ],
)
def test_unknown_or_disagreeing_markings_are_refused(tmp_path, keys, needle):
    path = _cv2_file(tmp_path / "cam.yml", camera_matrix=K_OTHER, distortion_coefficients=D_KB, **keys)
    with pytest.raises(DataError, match=needle):
        read_calibration(path)


def test_a_fisheye_file_with_radtan_coefficients_is_refused(tmp_path):
    path = _cv2_file(
        tmp_path / "cam.yml", camera_matrix=K_OTHER, distortion_coefficients=np.zeros((1, 5)), fisheye_model=1
    )
    with pytest.raises(DataError, match="kannala_brandt camera must hold 4 finite numbers; got 5"):
        read_calibration(path)
