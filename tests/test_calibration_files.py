"""Calibration files: each format round-trips through its real reader, and bad input is refused by name.

Readers outside endolab: ``cv2.FileStorage`` (OpenCV YAML/XML/JSON), SimpleITK (ITK ``.tfm``, ``.txt``,
``.h5``), ``numpy.loadtxt`` and ``endolab.io.datasets``' loaders (SciKit-Surgery text files). PLUS has
no reader on the registries: its files are checked against the example in PLUS's documentation
(``tests/data/plus_coordinate_definitions.xml``) and its stated convention.
"""

import json
import os
import shutil

import cv2
import numpy as np
import pytest

from endolab import se3
from endolab.cli import main
from endolab.errors import DataError, InputError
from endolab.io import datasets
from endolab.io.calibration_files import (
    CalibrationRecord,
    detect_format,
    from_results,
    not_kept,
    read_calibration,
    write_calibration,
)
from endolab.solvers.pivot import solve_pivot

DATA = datasets.data_dir()
TUTORIAL = DATA / "opencv_charuco_tutorial" / "tutorial_camera_charuco.yml"
PLUS_EXAMPLE = os.path.join(os.path.dirname(__file__), "data", "plus_coordinate_definitions.xml")

# 90 deg about z, then (10, 20, 30) mm: p_dst = (-y + 10, x + 20, z + 30)
T_KNOWN = np.array([[0.0, -1, 0, 10], [1, 0, 0, 20], [0, 0, 1, 30], [0, 0, 0, 1]])
K = np.array([[500.0, 0.5, 320.25], [0, 505.0, 240.75], [0, 0, 1]])
DIST = np.array([0.1, -0.2, 0.001, 0.002, 0.05])


def _record(**kw):
    base = dict(
        K=K,
        dist=DIST,
        image_size=(640, 480),
        transforms={"T_scope_cam": T_KNOWN, "T_tracker_grid": se3.random_T(np.random.default_rng(3))},
        provenance={"solvers": [{"result": "CameraCalibration", "rms_px": 0.25}], "data_sha256": "ab" * 32},
    )
    return CalibrationRecord(**{**base, **kw})


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# ---- OpenCV FileStorage --------------------------------------------------------------------------


def test_reads_opencv_tutorial_file_as_published():
    rec = read_calibration(TUTORIAL)
    assert detect_format(TUTORIAL) == "opencv"
    assert rec.image_size == (640, 480)
    expected_K = [[452.51072219637672, 0, 317.70297317353277], [0, 456.76707935146891, 277.75155919135995]]
    np.testing.assert_allclose(rec.K[:2], expected_K, rtol=1e-15)
    expected_dist = [
        0.12136925618707872,
        -1.0854664722560681,
        1.1786843796668460e-04,
        -4.6240686046485508e-04,
    ]
    np.testing.assert_allclose(rec.dist[:4], expected_dist, rtol=1e-15)
    assert rec.dist[4] == pytest.approx(2.9542589406810080)
    assert rec.provenance["opencv"]["avg_reprojection_error"] == pytest.approx(0.18234905535936044)


@pytest.mark.parametrize("suffix", [".yml", ".xml", ".json"])
def test_opencv_files_read_back_with_cv2_filestorage(tmp_path, suffix):
    path = tmp_path / f"calibration{suffix}"
    write_calibration(_record(), path, "opencv")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), K)
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat(), DIST.reshape(1, 5))
    assert (fs.getNode("image_width").real(), fs.getNode("image_height").real()) == (640, 480)
    np.testing.assert_array_equal(fs.getNode("T_scope_cam").mat(), T_KNOWN)
    assert fs.getNode("avg_reprojection_error").real() == 0.25
    assert json.loads(fs.getNode("endolab_provenance").string())["data_sha256"] == "ab" * 32
    fs.release()
    back = read_calibration(path)
    np.testing.assert_array_equal(back.K, K)
    np.testing.assert_array_equal(back.transforms["T_scope_cam"], T_KNOWN)
    assert _leftovers(tmp_path) == []


def test_a_cv2_written_file_is_read(tmp_path):
    path = tmp_path / "calib.xml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1920)
    fs.write("image_height", 1080)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", DIST.reshape(1, -1))
    fs.release()
    rec = read_calibration(path)
    assert rec.image_size == (1920, 1080)
    np.testing.assert_array_equal(rec.dist, DIST)
    assert rec.camera().fx == 500.0


# ---- ITK / 3D Slicer ---------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".tfm", ".txt", ".h5"])
def test_itk_files_read_with_simpleitk_map_dst_lps_to_src_lps(tmp_path, suffix):
    sitk = pytest.importorskip("SimpleITK")
    path = tmp_path / f"T_scope_cam{suffix}"
    write_calibration(_record(), path, "itk", transform="T_scope_cam")
    tr = sitk.ReadTransform(str(path))
    # by hand: LPS (1, 2, 3) is RAS (-1, -2, 3) in scope; minus t: (-11, -22, -27); rotate -90 deg about z:
    # (-22, 11, -27) in cam (RAS); in LPS (22, -11, -27): Slicer's from-parent, as the file must hold
    np.testing.assert_allclose(tr.TransformPoint((1.0, 2.0, 3.0)), (22.0, -11.0, -27.0), atol=1e-12)
    back = read_calibration(path)  # named by the file's stem
    np.testing.assert_allclose(back.transforms["T_scope_cam"], T_KNOWN, atol=1e-12)


@pytest.mark.parametrize("suffix", [".tfm", ".h5"])
def test_a_simpleitk_written_transform_with_a_centre_is_read(tmp_path, suffix):
    sitk = pytest.importorskip("SimpleITK")
    R = se3.exp_so3([0.3, -0.2, 0.5])
    tr = sitk.AffineTransform(R.ravel().tolist(), (5.0, -7.0, 2.0), (40.0, 10.0, -3.0))
    path = tmp_path / f"T_a_b{suffix}"
    sitk.WriteTransform(tr, str(path))
    T = read_calibration(path).transforms["T_a_b"]
    F = np.diag([-1.0, -1.0, 1.0])
    for p in np.random.default_rng(0).normal(size=(5, 3)) * 50:
        expected = F @ se3.transform_points(se3.inv(T), F @ p)  # dst (a) LPS -> src (b) LPS
        np.testing.assert_allclose(tr.TransformPoint(p.tolist()), expected, atol=1e-9)


def test_itk_needs_the_transform_named_when_there_are_several(tmp_path):
    with pytest.raises(InputError, match="--transform"):
        write_calibration(_record(), tmp_path / "x.tfm")
    assert list(tmp_path.iterdir()) == []
    write_calibration(_record(), tmp_path / "x.tfm", transform="T_scope_cam")
    with pytest.raises(InputError, match="--transform T_dst_src"):
        read_calibration(tmp_path / "x.tfm")
    rec = read_calibration(tmp_path / "x.tfm", transform="T_scope_cam")
    np.testing.assert_allclose(rec.transforms["T_scope_cam"], T_KNOWN, atol=1e-12)


# ---- PLUS ------------------------------------------------------------------------------------------


def test_plus_documented_example_reads_as_t_to_from():
    rec = read_calibration(PLUS_EXAMPLE)
    assert detect_format(PLUS_EXAMPLE) == "plus"
    assert sorted(rec.transforms) == [
        "T_Probe_Image",
        "T_Reference_Phantom",
        "T_Stylus_StylusTip",
        "T_TransducerOriginPixel_Image",
    ]
    # StylusTipToStylus: the tip's origin lies at (203.772, -12.283, 1.17469) mm in the stylus frame
    tip = se3.transform_points(rec.transforms["T_Stylus_StylusTip"], np.zeros(3))
    np.testing.assert_allclose(tip, [203.772, -12.283, 1.17469])
    np.testing.assert_allclose(
        rec.transforms["T_Reference_Phantom"][1], [0.0246163, -0.9996, 0.0139127, 36.0012]
    )
    np.testing.assert_allclose(
        rec.transforms["T_Probe_Image"][:3, :3], [[0, 0.08, 0], [-0.08, 0, 0], [0, 0, 0.08]]
    )
    assert rec.provenance["plus"]["T_Reference_Phantom"] == {"Error": "0.404711", "Date": "012712_152104"}


def test_plus_round_trip_keeps_from_to_and_attributes(tmp_path):
    rec = read_calibration(PLUS_EXAMPLE)
    out = tmp_path / "out.xml"
    write_calibration(rec, out, "plus")
    text = out.read_text()
    assert 'From="StylusTip" To="Stylus"' in text and 'Error="0.404711"' in text
    back = read_calibration(out)
    for name, T in rec.transforms.items():
        np.testing.assert_array_equal(back.transforms[name], T)
    assert back.provenance["plus"] == rec.provenance["plus"]


# ---- SciKit-Surgery --------------------------------------------------------------------------------


def test_sksurgery_folder_reads_back_with_loadtxt(tmp_path):
    rec = _record()
    write_calibration(rec, tmp_path / "out")
    d = tmp_path / "out"
    np.testing.assert_array_equal(np.loadtxt(d / "calib.intrinsics.txt"), K)
    np.testing.assert_array_equal(np.loadtxt(d / "calib.distortion.txt"), DIST)
    # the hand-eye file holds marker -> camera, T_cam_scope
    np.testing.assert_allclose(np.loadtxt(d / "calib.handeye.txt"), se3.inv(T_KNOWN), atol=1e-15)
    np.testing.assert_array_equal(
        np.loadtxt(d / "calib.T_tracker_grid.txt"), rec.transforms["T_tracker_grid"]
    )
    back = read_calibration(d)
    np.testing.assert_allclose(back.transforms["T_scope_cam"], T_KNOWN, atol=1e-14)


def test_sksurgery_files_read_by_the_viking_loader(tmp_path):
    d = tmp_path / "viking"
    shutil.copytree(DATA / "sksc_viking_paper_18_36_09", d)
    original = datasets.load_viking_handeye()
    assert read_calibration(d).transforms["T_scope_cam"] == pytest.approx(original.saved["T_scope_cam"])
    T_gm = se3.random_T(np.random.default_rng(7))
    rec = CalibrationRecord(K=K, dist=DIST, transforms={"T_scope_cam": T_KNOWN, "T_gridmarker_grid": T_gm})
    from endolab.io.calibration_files import sksurgery

    sksurgery.write_folder(rec, d, prefix="calib.left")
    loaded = datasets.load_viking_handeye(folder=d)
    np.testing.assert_array_equal(loaded.K, K)
    np.testing.assert_allclose(loaded.saved["T_scope_cam"], T_KNOWN, atol=1e-12)
    np.testing.assert_array_equal(loaded.saved["T_gridmarker_grid"], T_gm)


def test_bard_folder_reads_as_its_loader_does():
    rec = read_calibration(DATA / "bard_webcam_640x480")
    bard = datasets.load_bard_webcam()
    np.testing.assert_array_equal(rec.K, bard.K)
    np.testing.assert_array_equal(rec.dist, bard.dist)


# ---- endolab JSON and provenance ---------------------------------------------------------------------


def test_endolab_json_keeps_provenance_of_a_solver_result(tmp_path):
    rng = np.random.default_rng(5)
    tip, pivot = np.array([1.0, 2.0, 150.0]), np.array([100.0, -50.0, 30.0])
    R = se3.exp_so3(rng.normal(scale=0.4, size=(30, 3)))
    T = np.stack([se3.from_R_t(r, pivot - r @ tip) for r in R])
    rec = from_results(solve_pivot(T), data_sha256="cd" * 32, bound={"name": "CRB", "sd_mm": 0.1})
    path = tmp_path / "pivot.json"
    write_calibration(rec, path)
    doc = json.loads(path.read_text())
    assert doc["format"] == "endolab-calibration" and doc["version"] == 1
    np.testing.assert_allclose(np.array(doc["transforms"]["T_tool_tip"])[:3, 3], tip, atol=1e-6)
    np.testing.assert_allclose(np.array(doc["transforms"]["T_tracker_pivot"])[:3, 3], pivot, atol=1e-6)
    prov = doc["provenance"]
    assert prov["data_sha256"] == "cd" * 32 and prov["bound"]["sd_mm"] == 0.1
    assert prov["solvers"][0]["result"] == "PivotResult" and prov["solvers"][0]["rms_mm"] < 1e-6
    assert prov["endolab"] and "numpy" in prov["packages"]
    back = read_calibration(path)
    assert dict(back.provenance) == prov
    np.testing.assert_array_equal(back.transforms["T_tool_tip"], rec.transforms["T_tool_tip"])


# ---- bad input -----------------------------------------------------------------------------------------


def test_a_png_named_yml_is_refused_by_name(tmp_path):
    path = tmp_path / "calibration.yml"
    shutil.copy(DATA / "bard_webcam_640x480" / "calib.images.0.png", path)
    with pytest.raises(DataError, match="calibration.yml"):
        read_calibration(path)


@pytest.mark.parametrize("suffix, fmt", [(".json", "endolab"), (".yml", "opencv"), (".xml", "plus")])
def test_truncated_files_are_refused_by_name(tmp_path, suffix, fmt):
    path = tmp_path / f"full{suffix}"
    write_calibration(_record(), path, fmt)
    text = path.read_text()
    cut = tmp_path / f"cut{suffix}"
    cut.write_text(text[: len(text) // 2])
    with pytest.raises(DataError, match=f"cut{suffix}"):
        read_calibration(cut, fmt)


def test_a_truncated_itk_file_is_refused(tmp_path):
    path = tmp_path / "T_a_b.tfm"
    write_calibration(CalibrationRecord(transforms={"T_a_b": T_KNOWN}), path)
    path.write_text(path.read_text().replace("FixedParameters: 0 0 0\n", "")[:-10])
    with pytest.raises(DataError, match=r"T_a_b.tfm.*12 parameters"):
        read_calibration(path)


def test_wrong_version_and_missing_keys(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"format": "endolab-calibration", "version": 3, "camera": None}))
    with pytest.raises(DataError, match="version 3.*upgrade endolab"):
        read_calibration(path)
    path.write_text(json.dumps({"format": "endolab-calibration", "version": 1, "camera": None}))
    with pytest.raises(DataError, match=r"c.json lacks.*provenance"):
        read_calibration(path)
    itk = tmp_path / "T_a_b.tfm"
    itk.write_text("#Insight Transform File V2.0\n#Transform 0\n")
    with pytest.raises(DataError, match="V1.0"):
        read_calibration(itk)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"camera_matrix": [[1, 0, 0]]}))
    with pytest.raises(DataError, match="neither an endolab calibration .* nor an OpenCV"):
        read_calibration(other)
    empty = tmp_path / "empty.yml"
    empty.write_text("%YAML:1.0\n---\nimage_width: 640\n")
    with pytest.raises(DataError, match="no camera_matrix"):
        read_calibration(empty)


def test_unknown_and_ambiguous_formats_say_what_to_change(tmp_path):
    with pytest.raises(InputError, match="--from/--to"):
        write_calibration(_record(), tmp_path / "c.cal")
    with pytest.raises(InputError, match="itk or sksurgery; say which with --to"):
        write_calibration(_record(), tmp_path / "c.txt")
    with pytest.raises(InputError, match="a plus file ends in .xml"):
        write_calibration(_record(), tmp_path / "c.yml", "plus")
    with pytest.raises(InputError, match="T_dst_src"):
        CalibrationRecord(transforms={"scope_to_cam": np.eye(4)})
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "c.json"
    write_calibration(_record(), path)
    before = path.read_bytes()

    def fail(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        write_calibration(_record(K=None, dist=None), path)
    assert path.read_bytes() == before
    assert _leftovers(tmp_path) == []


# ---- endolab convert -------------------------------------------------------------------------------------


def test_convert_chain_reproduces_the_tutorial_camera(tmp_path, capsys):
    assert main(["convert", str(TUTORIAL), str(tmp_path / "c.json")]) == 0
    assert main(["convert", str(tmp_path / "c.json"), str(tmp_path / "c.xml"), "--to", "opencv"]) == 0
    assert main(["convert", str(tmp_path / "c.xml"), str(tmp_path / "sk")]) == 0
    fs = cv2.FileStorage(str(TUTORIAL), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(
        np.loadtxt(tmp_path / "sk" / "calib.intrinsics.txt"), fs.getNode("camera_matrix").mat()
    )
    fs.release()
    assert "wrote" in capsys.readouterr().out


def test_convert_errors_are_one_line_with_their_status(tmp_path, capsys):
    src = tmp_path / "c.json"
    write_calibration(_record(), src)
    assert main(["convert", str(src), str(tmp_path / "x.tfm")]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--transform NAME" in err
    assert main(["convert", str(src), str(tmp_path / "T_scope_cam.tfm"), "--transform", "T_scope_cam"]) == 0
    assert "the camera is left out" in capsys.readouterr().err  # a note, not an error
    (tmp_path / "bad.json").write_text('{"format": "endolab-calibration", "vers')
    assert main(["convert", str(tmp_path / "bad.json"), str(tmp_path / "y.yml")]) == 5
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.json" in err
    assert not (tmp_path / "y.yml").exists() and not (tmp_path / "x.tfm").exists()


def test_a_stereo_pair_round_trips_and_opencv_reads_the_stereo_sample_keys(tmp_path):
    from endolab.io.calibration_files import CalibrationRecord, read_calibration, write_calibration

    K1 = np.array([[600.0, 0.0, 320.0], [0.0, 601.0, 240.0], [0.0, 0.0, 1.0]])
    K2 = np.array([[590.0, 0.0, 318.0], [0.0, 592.0, 236.0], [0.0, 0.0, 1.0]])
    d1, d2 = np.array([-0.1, 0.02, 0.0, 0.0, 0.0]), np.array([-0.08, 0.01, 0.001, 0.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    T[:3, 3] = (-5.0, 0.1, 0.2)
    rec = CalibrationRecord(
        K=K1, dist=d1, image_size=(640, 480), K_right=K2, dist_right=d2, transforms={"T_right_left": T}
    )
    for name in ("s.json", "s.yml"):
        back = read_calibration(write_calibration(rec, tmp_path / name)[0])
        np.testing.assert_array_equal(back.K_right, K2)
        np.testing.assert_array_equal(back.dist_right, d2)
        np.testing.assert_allclose(back.transforms["T_right_left"], T, atol=1e-15)
        assert back.camera_right().image_size == (640, 480)
    fs = cv2.FileStorage(str(tmp_path / "s.yml"), cv2.FILE_STORAGE_READ)  # as stereo_calib.cpp reads it
    got = {k: fs.getNode(k).mat() for k in ("M1", "D1", "M2", "D2", "R", "T")}
    fs.release()
    np.testing.assert_array_equal(got["M1"], K1)
    np.testing.assert_array_equal(got["M2"], K2)
    np.testing.assert_array_equal(got["D2"].ravel(), d2)
    np.testing.assert_allclose(got["R"], T[:3, :3], atol=1e-15)
    np.testing.assert_allclose(got["T"].ravel(), T[:3, 3], atol=1e-15)
    with pytest.raises(InputError, match="K_right was given without K"):
        CalibrationRecord(K_right=K2)


# ---- camera models other than radtan -------------------------------------------------------------

_MODEL_DIST = {
    "division1": [-0.31],
    "division2": [-0.36, 0.03],
    "kannala_brandt": [0.02, -0.01, 0.003, -0.0005],
}


@pytest.mark.parametrize("model", sorted(_MODEL_DIST))
def test_endolab_json_keeps_the_camera_model(tmp_path, model):
    rec = _record(camera_model=model, dist=_MODEL_DIST[model])
    path = tmp_path / "cam.json"
    write_calibration(rec, path)
    doc = json.loads(path.read_text())
    assert doc["version"] == 2 and doc["camera"]["model"] == model
    back = read_calibration(path)
    assert back.camera_model == model
    np.testing.assert_array_equal(back.dist, rec.dist)
    np.testing.assert_array_equal(back.K, rec.K)
    cam = back.camera()
    assert cam.model == model and cam.image_size == (640, 480)


def test_a_version_1_file_without_a_model_is_radtan(tmp_path):
    path = tmp_path / "old.json"
    write_calibration(_record(), path)
    doc = json.loads(path.read_text())
    assert doc["version"] == 1 and doc["camera"]["model"] == "radtan"
    del doc["camera"]["model"]
    path.write_text(json.dumps(doc))
    back = read_calibration(path)
    assert back.camera_model == "radtan" and back.camera().model == "radtan"
    np.testing.assert_array_equal(back.dist, DIST)


def test_a_camera_model_with_the_wrong_coefficients_is_refused(tmp_path):
    with pytest.raises(InputError, match="division2 camera must hold 2 finite numbers; got 5"):
        _record(camera_model="division2")
    with pytest.raises(InputError, match="camera_model must be one of"):
        _record(camera_model="fisheye", dist=_MODEL_DIST["kannala_brandt"])
    with pytest.raises(InputError, match="stereo calibration must be radtan"):
        _record(camera_model="division1", dist=[-0.3], K_right=K, dist_right=DIST)
    path = tmp_path / "bad.json"
    write_calibration(_record(camera_model="division1", dist=[-0.3]), path)
    doc = json.loads(path.read_text())
    doc["camera"]["dist"] = [0.1, 0.2, 0.0, 0.0]
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match=r"bad\.json.*division1 camera must hold 1"):
        read_calibration(path)


_FORMATS = [
    ("cam.yml", None, "OpenCV FileStorage"),
    ("cam.xml", "opencv", "OpenCV FileStorage"),
    ("sks", None, "SciKit-Surgery"),
]


@pytest.mark.parametrize(
    "name, fmt, what, model",
    [
        (*f, m)
        for f in _FORMATS
        for m in sorted(_MODEL_DIST)
        if not (m == "kannala_brandt" and f[2] == "OpenCV FileStorage")  # cv2.fisheye's (test_opencv_fisheye)
    ],
)
def test_other_formats_refuse_a_camera_model_they_cannot_hold(tmp_path, name, fmt, what, model):
    rec = _record(camera_model=model, dist=_MODEL_DIST[model], transforms={"T_scope_cam": T_KNOWN})
    path = tmp_path / name
    with pytest.raises(InputError) as err:
        write_calibration(rec, path, fmt)
    msg = str(err.value)
    assert "\n" not in msg and f"({model})" in msg and what in msg and "write .json" in msg
    assert (".yml (OpenCV" in msg) == (model == "kannala_brandt")  # the fisheye camera's other way out
    assert not path.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "name, fmt", [("T_scope_cam.tfm", None), ("plus.xml", "plus"), ("T_scope_cam.txt", "sksurgery")]
)
@pytest.mark.parametrize("model", ["radtan", *sorted(_MODEL_DIST)])
def test_transform_only_formats_write_the_transform_and_leave_the_camera_out(tmp_path, name, fmt, model):
    dist = _MODEL_DIST.get(model, DIST)
    rec = _record(camera_model=model, dist=dist, transforms={"T_scope_cam": T_KNOWN})
    path = tmp_path / name
    write_calibration(rec, path, fmt)
    np.testing.assert_allclose(read_calibration(path, fmt).transforms["T_scope_cam"], T_KNOWN, atol=1e-9)
    notes = not_kept(rec, path, fmt)
    assert len(notes) == 1 and "the camera is left out" in notes[0]


def test_convert_refuses_a_division_camera_to_opencv(tmp_path, capsys):
    src, dst = tmp_path / "div.json", tmp_path / "div.yml"
    write_calibration(_record(camera_model="division1", dist=[-0.3]), src)
    assert main(["convert", str(src), str(dst)]) == 3
    err = capsys.readouterr().err
    assert "division-model camera (division1)" in err and "OpenCV FileStorage cannot store" in err
    assert not dst.exists()
