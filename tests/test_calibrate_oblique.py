"""``endolab calibrate oblique``: paper 000's oblique-scope calibration end to end through the command line,
checked against the simulated truth of the shipped session ``data/oblique_000`` (its scope is
``make_scope(session.params)``; every still carries the true head angle and plate pose); the file read
back with ``read_oblique_calibration`` and its corrected camera against the simulator's exact projection;
the named points of a calibration record; each format that can hold the result; the clean errors; the
live flow (prompts, Pose 2 retaken) on a camera file; and the emulator (slow).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math

import cv2
import numpy as np
import pytest

from endolab import se3
from endolab.camera import project_points
from endolab.cli import main
from endolab.errors import DetectionError, InputError
from endolab.experiments import oblique as ob
from endolab.experiments.oblique.equations import wrap_rad
from endolab.io.calibration_files import CalibrationRecord, not_kept, read_calibration, write_calibration
from endolab.io.session import session_checksum
from tests.helpers.cli import one_error_line

SESSION = ob.default_session_path()
DEG = math.pi / 180


def _cli(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def session():
    """The session's observations (with truth), its parameters and its simulated scope."""
    src = ob.SessionSource(SESSION)
    return list(src.observations()), src.params, ob.make_scope(src.params)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """The command on the shipped session, to endolab JSON with the report: (folder, stdout, stderr)."""
    d = tmp_path_factory.mktemp("oblique")
    argv = ["calibrate", "oblique", "--session", str(SESSION), "--out", str(d / "scope.json")]
    status, out, err = _cli([*argv, "--report", str(d / "scope.html")])
    assert status == 0, err
    return d, out, err


def test_the_session_calibrates_to_its_truth(calibrated, session):
    d, out, err = calibrated
    obs, params, scope = session
    lines = err.strip().splitlines()  # one line of feedback per step, as it came
    assert lines[0].startswith("step 1: O_EMS1") and "Calibration complete" in lines[-1]
    assert any("rotate the camera head" in ln for ln in lines)  # step 3's guidance
    assert "Cramer-Rao bound, O_EMS1" in out and "not bounded" in out and f"wrote {d / 'scope.json'}" in out
    rec = read_calibration(d / "scope.json")
    assert {"T_ems1_cam", "T_ems1_cam1", "T_ems1_cam2", "T_ems1_ems2", "T_cam_grid"} <= set(rec.transforms)
    assert set(ob.POINTS) == set(rec.points) and rec.image_size == tuple(params.image_size)
    # against the simulated scope; measured: O_EMS1 0.49 mm (the EM field's distortion), axis 0.19 deg,
    # O_IMG 2.7 px and f 1.4 % (a radial model fitted to a lens with tangential terms)
    assert np.linalg.norm(rec.points["p_ems1_rotcentre_mm"] - scope.p_scope_rotcentre) < 1.5
    assert math.degrees(math.acos(rec.points["u_ems1_axis_unit"] @ scope.axis_scope)) < 1.0
    assert np.linalg.norm(rec.points["p_img_rotcentre_px"] - scope.rotation_centre_px) < 5.0
    cam = rec.camera()
    assert rec.camera_model == cam.model != "radtan" and abs(cam.fx / scope.camera.fx - 1) < 0.03
    # the hand-eye: the camera's centre and optical axis in EMS1 (measured 2.1 mm, through the EM chain)
    X, Y = rec.transforms["T_ems1_cam"], scope.T_scope_cam
    assert np.linalg.norm(X[:3, 3] - Y[:3, 3]) < 5.0 and math.degrees(math.acos(X[:3, 2] @ Y[:3, 2])) < 1.0
    # Pose 2's camera is Pose 1's turned about the optical axis by the head's turn (the image turned)
    R12 = rec.transforms["T_ems1_cam1"][:3, :3].T @ rec.transforms["T_ems1_cam2"][:3, :3]
    assert abs(abs(math.degrees(math.atan2(R12[1, 0], R12[0, 0]))) - 178) < 3 and abs(R12[2, 2] - 1) < 1e-3
    prov = rec.provenance
    assert prov["procedure"] == "oblique" and prov["data_sha256"] == session_checksum(SESSION)
    assert [s["result"] for s in prov["solvers"]][2:] == ["CircleFit", "ScrewAxis"]
    assert prov["solvers"][2]["method"] == "wu" and prov["solvers"][2]["n_points"] == 180
    assert 0 < prov["bound"]["o_ems1_crlb_mm"] < 1 and len(prov["bound"]["o_img_sd_px"]) == 2
    page = (d / "scope.html").read_text()
    assert '<img src="scope.png"' in page and "sample 0" in page and "Pose 2" in page
    assert (d / "scope.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_files_corrected_camera_matches_the_simulators_projection(calibrated, session):
    """The corrected camera of each still (its head angle from the two recorded sensors) against the
    exact projection of the simulated scope. The calibrated camera frame is tied to the true one once,
    at the Initial Calibration's image (its SIC pose and the true plate pose), so what is measured is
    the intrinsics, O_IMG and the head angle: measured 1.8-6.6 px mean over -40..175 deg (growing with
    the angle as O_IMG's 2.7 px error does, by 2 sin(theta / 2)), against 36-810 px uncorrected."""
    d, _, _ = calibrated
    obs, params, scope = session
    cal = ob.read_oblique_calibration(d / "scope.json")
    init = [o for o in obs if o.label == ("pose1", "pose2")[cal.record.provenance["initial_pose"] - 1]][0]
    T_camcal_cam = cal.record.transforms["T_cam_grid"] @ se3.inv(init.truth["T_cam_grid"])
    pts, (w, h) = params.pattern.points_grid, params.image_size
    stills = [o for o in obs if o.kind == "still"]
    assert len(stills) == 18
    for o in stills:
        th_true = float(wrap_rad(o.truth["theta_head_rad"] - init.truth["theta_head_rad"]))
        assert abs(wrap_rad(cal.angle_rad(o.T_tracker_ems1, o.T_tracker_ems2) - th_true)) < 1.0 * DEG
        T_true = scope.T_scope_cam @ o.truth["T_cam_grid"]
        uv_true = scope.project(se3.transform_points(T_true, pts), o.truth["theta_head_rad"], outside="nan")
        p_cal = se3.transform_points(T_camcal_cam @ o.truth["T_cam_grid"], pts)
        uv = project_points(p_cal, cal.camera_at(o.T_tracker_ems1, o.T_tracker_ems2), outside="nan")
        uv0 = project_points(p_cal, cal.camera, outside="nan")
        inside = (uv_true >= 0).all(1) & (uv_true[:, 0] < w) & (uv_true[:, 1] < h) & np.isfinite(uv).all(1)
        err = np.linalg.norm(uv - uv_true, axis=1)[inside].mean()
        assert err < 10.0, (o.label, math.degrees(th_true), err)
        if abs(th_true) > 20 * DEG:
            assert err < 0.05 * np.linalg.norm(uv0 - uv_true, axis=1)[inside].mean()
    # the paper's estimator through the library's own result gives the same camera
    a = cal.camera_at_angle(1.0)
    assert np.allclose(a.rotation.centre_px, cal.o_img_px) and a.rotation.theta_rad == pytest.approx(-1.0)


def test_poly2_goes_to_opencv_and_one_transform_to_itk(tmp_path, capsys):
    import SimpleITK as sitk

    yml, tfm = tmp_path / "scope.yml", tmp_path / "T_ems1_cam.tfm"
    argv = ["calibrate", "oblique", "--session", str(SESSION), "--model", "poly2", "--out", str(yml)]
    assert main([*argv, "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "note:" in err and "leaves out the named points p_ems1_rotcentre_mm" in err
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_READ)
    K, T = fs.getNode("camera_matrix").mat(), fs.getNode("T_ems1_cam").mat()
    assert fs.getNode("image_width").real() == 1280 and fs.getNode("distortion_coefficients").mat().size == 4
    fs.release()
    assert K[0, 0] == K[1, 1] and abs(K[0, 0] / 1168.06 - 1) < 0.03  # the truth's f (make_scope's camera)
    assert main(["convert", str(yml), str(tfm), "--transform", "T_ems1_cam"]) == 0
    p = np.array([10.0, -20.0, 250.0])  # a point in EMS1 (RAS) -> the ITK file maps ems1's LPS to cam's LPS
    F = np.diag([-1.0, -1.0, 1.0])
    q = sitk.ReadTransform(str(tfm)).TransformPoint(tuple(F @ p))
    np.testing.assert_allclose(F @ np.array(q), se3.transform_points(se3.inv(T), p[None])[0], atol=1e-6)


def test_a_kannala_brandt_camera_is_refused_by_opencv_and_left_out_of_itk(calibrated, tmp_path, capsys):
    d, _, _ = calibrated
    out = tmp_path / "scope.yml"
    assert main(["calibrate", "oblique", "--session", str(SESSION), "--out", str(out)]) == 3
    one_error_line(capsys, "holds only a radtan camera", "--model poly2")  # refused before any work
    assert list(tmp_path.iterdir()) == []
    # an ITK file holds one transform and no camera: it is written, and the camera is said to be left out
    assert main(["convert", str(d / "scope.json"), str(tmp_path / "T.tfm"), "--transform", "T_ems1_cam"]) == 0
    assert "the camera is left out" in capsys.readouterr().err


def test_named_points_round_trip_in_endolab_json_only(tmp_path):
    pts = {
        "p_ems1_rotcentre_mm": [-32.7, -38.4, -8.3],
        "u_ems1_axis_unit": [0.0, 0.6, 0.8],
        "t_head_rad": [1],
    }
    rec = CalibrationRecord(transforms={"T_a_b": np.eye(4)}, points=pts)
    path = write_calibration(rec, tmp_path / "c.json")[0]
    assert json.loads(path.read_text())["points"]["u_ems1_axis_unit"] == [0.0, 0.6, 0.8]
    back = read_calibration(path)
    assert set(back.points) == set(pts) and not back.points["t_head_rad"].flags.writeable
    for k, v in pts.items():
        np.testing.assert_array_equal(back.points[k], v)
    assert not_kept(back, tmp_path / "c.json") == [] and "only endolab's .json" in not_kept(back, "c.yml")[0]
    write_calibration(back, tmp_path / "c.yml")
    assert read_calibration(tmp_path / "c.yml").points == {}
    assert "points" not in json.loads(
        write_calibration(CalibrationRecord(), tmp_path / "e.json")[0].read_text()
    )
    for bad, match in [
        ({"O_EMS1": [1, 2, 3]}, "ending in its unit"),
        ({"p_mm": [[1, 2], [3, 4]]}, "1 to 4 finite numbers"),
        ({"p_px": [np.nan, 1]}, "1 to 4 finite numbers"),
        ({"u_unit": [1, 1, 0]}, "norm is 1.41"),
    ]:
        with pytest.raises(InputError, match=match):
            CalibrationRecord(points=bad)


def test_reading_another_calibration_as_oblique_says_what_it_lacks(calibrated, tmp_path):
    write_calibration(CalibrationRecord(transforms={"T_scope_cam": np.eye(4)}), tmp_path / "he.json")
    with pytest.raises(
        InputError, match=r"not an oblique-scope calibration \(it lacks the camera, T_ems1_cam"
    ):
        ob.read_oblique_calibration(tmp_path / "he.json")
    d, _, _ = calibrated
    no_points = dataclasses.replace(read_calibration(d / "scope.json"), points={})  # as a .yml keeps it
    write_calibration(no_points, tmp_path / "s.json")
    with pytest.raises(
        InputError, match=r"lacks p_ems1_rotcentre_mm, .*\(only endolab's format holds the points\)"
    ):
        ob.read_oblique_calibration(tmp_path / "s.json")


def test_help_lists_the_procedure_and_shows_examples(capsys):
    with pytest.raises(SystemExit) as done:
        main(["calibrate", "--help"])
    help_text = capsys.readouterr().out
    assert done.value.code == 0 and "oblique (paper 000's oblique-scope calibration" in help_text
    with pytest.raises(SystemExit):
        main(["calibrate", "oblique", "--help"])
    text = capsys.readouterr().out
    assert "--session data/oblique_000" in text and "read_oblique_calibration(path).camera_at" in text


def test_wrong_sessions_and_options_are_one_line_each(tmp_path, capsys):
    run = ["calibrate", "oblique", "--out", str(tmp_path / "x.json")]
    assert main([*run, "--session", str(SESSION.parent / "board_motion_001")]) == 3
    one_error_line(capsys, "is not a paper-000 session")
    assert main([*run, "--session", str(tmp_path)]) == 3
    one_error_line(capsys, "not an endolab session")
    assert main([*run, "--session", str(SESSION), "--video", "0", "--square-mm", "3"]) == 3
    one_error_line(capsys, "--video, --square-mm are for a live tracker (--url)")
    assert main([*run, "--url", "socket://127.0.0.1:9"]) == 3
    one_error_line(capsys, "needs the scope's camera: --video SRC")
    assert list(tmp_path.iterdir()) == []


def test_a_live_tracker_that_does_not_answer_is_a_device_error(tmp_path, capsys, monkeypatch):
    grid = write_calibration(CalibrationRecord(transforms={"T_plate_grid": np.eye(4)}), tmp_path / "pg.json")[
        0
    ]
    monkeypatch.setattr("sys.stdin", io.StringIO("\n"))
    argv = ["calibrate", "oblique", "--url", "socket://127.0.0.1:9", "--video", "0", "--charuco", "40x40"]
    argv += [
        "--square-mm",
        "3.2",
        "--marker-mm",
        "2.4",
        "--plate-grid",
        str(grid),
        "--out",
        str(tmp_path / "x.json"),
    ]
    assert main(argv) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        err[0].startswith("step 1: hold the telescope still") and len(err) == 2 and "Traceback" not in err[1]
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pg.json"]


# ---- the reasons a calibration does not complete, from the session's own observations ---------------


def _calibrate(obs, params):
    settings = ob.procedure.source_settings(ob.SessionSource(SESSION))
    return ob.calibrate_oblique(ob.ListSource(obs), rng=np.random.default_rng(0), **settings)


def _nan(o, sensor):
    return dataclasses.replace(o, **{f"T_tracker_{sensor}": np.full((4, 4), np.nan)})


def test_each_reason_of_failure_is_named(session):
    obs, params, _ = session
    sweep = [o for o in obs if o.kind == "sweep"]
    rest = [o for o in obs if o.kind != "sweep"]
    with pytest.raises(InputError, match="at least 30 EMS2 samples while the head turns; got 20"):
        _calibrate(sweep[:20] + rest, params)
    arc = sweep[:30]  # the first 2.5 s of the sweep
    with pytest.raises(InputError, match=r"arc of only \d+ deg"):
        _calibrate(arc + rest, params)
    with pytest.raises(
        InputError, match=r"the head sensor \(EMS2\) \(tool 'head'\) was not tracked in any of the 180"
    ):
        _calibrate([_nan(o, "ems2") for o in sweep] + rest, params)
    p1 = [_nan(o, "plate") if o.label == "pose1" else o for o in rest]
    with pytest.raises(InputError, match=r"not tracked at this image.*plate sensor \(tool 'gridmarker'\)"):
        _calibrate(sweep + p1, params)
    blank = [
        dataclasses.replace(o, image=np.full_like(o.image, 128)) if o.label == "pose1" else o for o in rest
    ]
    with pytest.raises(DetectionError, match="pose1: calibration image not accepted"):
        _calibrate(sweep + blank, params)
    with pytest.raises(InputError, match="ended before Pose 2"):
        _calibrate(sweep + [o for o in rest if o.label == "pose1"], params)


# ---- live: prompts, Pose 2 taken again until it is within tolerance ---------------------------------


class _Frames:
    """A tracker without a virtual clock whose next poll is the frame the prompt set (a real device's
    poses stand still while the user waits)."""

    def __init__(self, sweep):
        self.queue, self.now = list(sweep), None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    def poll(self):
        if self.queue:
            self.now = self.queue.pop(0)
        o = self.now
        poses = {ob.TOOLS[s]: getattr(o, f"T_tracker_{s}") for s in ob.sources.SENSORS}
        return type("Frame", (), {"pose": staticmethod(poses.__getitem__)})()

    poll_latest = poll  # a polled device: its next answer is the pose now


def test_live_prompts_take_pose_2_again_until_it_is_within_tolerance(session, tmp_path):
    from endolab.acquire import CaptureVideoSource
    from endolab.io.video import VideoFileWriter

    obs, params, _ = session
    sweep = [o for o in obs if o.kind == "sweep"]
    by = {o.label: o for o in obs if o.kind != "sweep"}  # the last of each label
    adjust = [o for o in obs if o.label == "adjust"][0]  # 170 deg from Pose 1: refused
    video = tmp_path / "scope.avi"
    with VideoFileWriter(video, 10.0, params.image_size) as w:  # lossless: the session's pixels
        for o in (by["pose1"], by["pose2"], by["pose2"]):
            w.write(cv2.cvtColor(o.image, cv2.COLOR_GRAY2BGR))
    tracker, prompts = _Frames(sweep), []
    plan = iter([by["pose1"], adjust, by["pose2"]])

    def ask(prompt):
        prompts.append(prompt)
        tracker.queue = [next(plan)]

    live = ob.LivePrompts(ask)
    src = ob.LiveSource(tracker, CaptureVideoSource(str(video)), ob.TOOLS, live, sweep_s=0.18, rate_hz=1000.0)
    said = []
    settings = ob.procedure.source_settings(ob.SessionSource(SESSION))
    settings.update(image_size=None, source_name="live test")
    run = ob.calibrate_oblique(
        src,
        rng=np.random.default_rng(0),
        on_feedback=lambda fb: (said.append(fb), live.feedback(fb)),
        **settings,
    )
    assert [p.split(": ")[-1] for p in prompts] == ["Pose 1", "Pose 2", "Pose 2"]
    assert prompts[0].startswith("stop turning the head")
    assert [f.step for f in said] == ["rotation_centre", "pose1", "pose2", "complete"]
    assert not said[2].ok and "rotate the camera head 9.6 deg more" in said[2].message
    assert run.record.image_size == (1280, 720) and run.record.provenance["n_sweep_polls"] == 180


@pytest.mark.slow
def test_the_emulator_calibrates_to_its_truth(tmp_path):
    """The NDI emulator process, the real driver and the experiment's rendered camera (seed 3): measured
    O_EMS1 0.43 mm and O_IMG 3.2 px from the simulated scope's."""
    out = tmp_path / "emu.json"
    status, _, err = _cli(["calibrate", "oblique", "--emulate", "--seed", "3", "--out", str(out)])
    assert status == 0, err
    assert "Calibration complete" in err
    cal = ob.read_oblique_calibration(out)
    scope = ob.make_scope(ob.dataset_params(3))
    assert np.linalg.norm(cal.o_ems1_mm - scope.p_scope_rotcentre) < 1.5
    assert np.linalg.norm(cal.o_img_px - scope.rotation_centre_px) < 5.0
    assert cal.record.provenance["source"].startswith("NDI emulator") and cal.record.provenance["data_sha256"]
