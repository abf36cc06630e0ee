"""``endolab record`` and ``endolab calibrate`` from PLUS sources: ``--igtl HOST:PORT`` against the
PlusServer stand-in (``PlusPeer``, 127.0.0.1, a free port, stopping by itself) and ``--plus-file``.

The truth is the sender's: the peer's poses sampled at each tracked frame's time ``(message ID - 1) /
rate`` (float32 on the wire), a pivot motion whose tip and pivot point are known, the pixels it sent.
"""

from __future__ import annotations

import numpy as np
import pytest

from endolab import se3
from endolab.acquire import video as acquire_video
from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.io.calibration_files import read_calibration
from endolab.io.igtl import PlusPeer
from endolab.io.seqfile import write_plus_sequence
from endolab.io.session import Session
from endolab.sim.motions import Trajectory
from tests.helpers.cli import one_error_line
from tests.helpers.pivot_motion import PIVOT, TIP, pivot_pose, write_pivot_file


def _session(root) -> Session:
    (path,) = [p for p in root.iterdir() if p.is_dir()]
    return Session(path)


def _run(peer, argv, capsys) -> str:
    """``endolab ARGV --quiet`` while ``peer`` streams (stopped afterwards); its stdout."""
    try:
        assert main([*argv, "--quiet"]) == 0, capsys.readouterr().err
    finally:
        peer.stop()
    return capsys.readouterr().out


def test_record_igtl_writes_the_mapped_tools_and_the_image_stream(tmp_path, rng, tol, capsys):
    rate = 50.0
    poses = {
        "ProbeToReference": Trajectory([0.0, 3.0], se3.random_T(rng, 2, max_trans_mm=300)),
        "StylusToReference": Trajectory.static(se3.random_T(rng, max_trans_mm=300)),
    }
    frames = [acquire_video.test_pattern(k / 20.0, 64, 48) for k in range(60)]
    peer = PlusPeer(poses, rate_hz=rate, image=lambda t: frames[int(round(t * 20))], fps=20.0, duration_s=3.0)
    argv = [
        "record",
        "--out",
        str(tmp_path),
        "--igtl",
        peer.start().address,
        "--igtl-image",
        "Image_Reference",
    ]
    argv += ["--igtl-name", "ProbeToReference=scope", "--igtl-name", "StylusToReference=stylus"]
    _run(peer, [*argv, "--duration", "1"], capsys)
    s = _session(tmp_path)
    assert s.trackers == ["igtl0"] and s.cameras == ["cam0"]
    assert s.manifest["devices"]["igtl0"]["names"] == {
        "ProbeToReference": "scope",
        "StylusToReference": "stylus",
    }
    for plus, tool in (("ProbeToReference", "scope"), ("StylusToReference", "stylus")):
        _, T, state, frame = s.track(tool, "igtl0")
        assert len(frame) >= 30 and (state == "OK").all() and (np.diff(frame) == 1).all()
        for k in range(0, len(frame), 7):
            truth = poses[plus].at((frame[k] - 1) / rate)
            assert se3.trans_err_mm(T[k], truth) < tol.bx_trans_mm
            assert se3.rot_err_deg(T[k], truth) < tol.bx_rot_deg
    index = s.video_index("cam0")
    assert len(index) >= 10
    got = s.read_image("cam0", index[0]).astype(float)
    assert np.abs(got - frames[index[0].i][..., ::-1]).mean() < 10  # BGR, JPEG's loss only


def test_calibrate_pivot_over_igtl_recovers_the_tip(tmp_path, capsys):
    peer = PlusPeer({"StylusToReference": pivot_pose}, rate_hz=50.0, duration_s=4.0).start()
    out = tmp_path / "tip.json"
    argv = ["calibrate", "pivot", "--igtl", peer.address, "--igtl-name", "StylusToReference=pointer"]
    assert "stopped by limit (kept)" in _run(peer, [*argv, "--duration", "1.5", "--out", str(out)], capsys)
    rec = read_calibration(out)
    assert np.linalg.norm(rec.transforms["T_tool_tip"][:3, 3] - TIP) < 0.01  # float32 poses, no noise
    assert np.linalg.norm(rec.transforms["T_tracker_pivot"][:3, 3] - PIVOT) < 0.01


def test_calibrate_pivot_from_a_plus_file_recovers_the_tip(tmp_path, tol, capsys):
    path = write_pivot_file(tmp_path / "pivot.seq.nrrd")
    out = tmp_path / "tip.json"
    argv = ["calibrate", "pivot", "--plus-file", str(path), "--plus-name", "StylusToReference=pointer"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert ": 80 polls, 0 video frames" in text and "stopped by end_of_source (kept)" in text
    rec = read_calibration(out)
    assert np.linalg.norm(rec.transforms["T_tool_tip"][:3, 3] - TIP) < 1e3 * tol.trans_mm  # exact poses
    assert np.linalg.norm(rec.transforms["T_tracker_pivot"][:3, 3] - PIVOT) < 1e3 * tol.trans_mm
    with pytest.raises(SystemExit, match="2"):  # argparse: not PLUSNAME=TOOL
        main([*argv[:-1], "StylusToReference", "--out", str(out)])
    assert "must be PLUSNAME=TOOL, e.g. ProbeToReference=scope" in capsys.readouterr().err
    assert main([*argv, "--duration", "2", "--out", str(tmp_path / "again.json")]) == EXIT["input"]
    one_error_line(capsys, "--plus-file records every frame of the file: drop --duration")


def test_plus_sources_fail_in_one_line_naming_what_to_change(tmp_path, capsys):
    out = str(tmp_path / "tip.json")
    assert (
        main(["record", "--out", str(tmp_path), "--igtl", "127.0.0.1:9", "--duration", "1"]) == EXIT["device"]
    )
    one_error_line(capsys, "cannot connect to the OpenIGTLink server at 127.0.0.1:9")
    peer = PlusPeer({"StylusToReference": pivot_pose}, rate_hz=50.0, duration_s=3.0).start()
    argv = ["calibrate", "pivot", "--igtl", peer.address, "--igtl-timeout", "0.3", "--duration", "2"]
    try:
        assert main([*argv, "--out", out]) == EXIT["device"]  # the default map: ProbeToReference=scope
    finally:
        peer.stop()
    needles = ["no TRANSFORM or POSITION of ['ProbeToReference']", "it sends ['StylusToReference']"]
    one_error_line(capsys, *needles, "map those in --igtl-name")
    cases = [
        (["--igtl", "127.0.0.1:9", "--url", "socket://127.0.0.1:9"], "give one tracker: --url, --emulate"),
        (["--emulate", "aurora", "--igtl-name", "A=b"], "--igtl-name maps the transforms of --igtl"),
        (["--igtl", "127.0.0.1:9", "--tool", "scope=scope.rom"], "name them with --igtl-name"),
    ]
    for extra, needle in cases:
        assert main(["calibrate", "pivot", *extra, "--duration", "1", "--out", out]) == EXIT["input"]
        one_error_line(capsys, needle)
    rec = ["record", "--out", str(tmp_path), "--emulate", "aurora", "--duration", "1"]
    assert main([*rec, "--igtl-image", "Image_Reference"]) == EXIT["input"]
    one_error_line(capsys, "--igtl-image names an IMAGE device of an OpenIGTLink server: give --igtl")


def test_calibrate_oblique_takes_an_igtl_stream(tmp_path, capsys, monkeypatch):
    import io

    grid = tmp_path / "T_plate_grid.txt"
    np.savetxt(grid, np.eye(4))
    argv = ["calibrate", "oblique", "--igtl", "127.0.0.1:9", "--chessboard", "9x6", "--square-mm", "25"]
    argv += ["--plate-grid", str(grid), "--out", str(tmp_path / "scope.json")]
    assert main(argv) == EXIT["input"]
    one_error_line(capsys, "needs the scope's camera: --video SRC", "or --igtl-image DEVICE with --igtl")
    monkeypatch.setattr("sys.stdin", io.StringIO("\n"))  # step 1's Enter
    assert main([*argv, "--igtl-image", "Image_Reference", "--quiet"]) == EXIT["device"]
    assert "cannot connect to the OpenIGTLink server at 127.0.0.1:9" in capsys.readouterr().err


@pytest.mark.slow  # the scene at twice real speed: 6 s
def test_calibrate_hand_eye_over_igtl_with_its_image_stream_recovers_the_truth(tmp_path, capsys):
    """The peer plays ``tests/helpers/scope_scene.py`` at twice its speed: the scope's exact poses and the
    board rendered through the true camera (blank between the holds), as PlusServer's TRANSFORM and
    IMAGE streams; the hand-eye comes within the CLI's own Cramer-Rao bound of the truth."""
    from endolab.io.calibration_files import CalibrationRecord, write_calibration
    from endolab.sim.render import render_pattern
    from tests.helpers import scope_scene as sc

    speed, (X_true, W_true, _), cache = 2.0, sc.truth(), {}

    def image(t_s: float) -> np.ndarray:
        t = speed * t_s
        kind = sc.frame_kind(t)
        if kind == "blank":
            return np.full((sc.SIZE[1], sc.SIZE[0]), 128, np.uint8)
        key = int(t // (sc.HOLD_S + sc.MOVE_S)) if kind == "view" else round(t, 2)
        if key not in cache:
            C = se3.inv(X_true) @ se3.inv(sc.scope_pose(t)) @ W_true  # T_cam_grid
            cache[key] = np.clip(np.rint(render_pattern(sc.board(), sc.camera(), C)), 0, 255).astype(np.uint8)
        return cache[key]

    camera = tmp_path / "camera.json"
    write_calibration(CalibrationRecord(K=sc.K_TRUE, dist=sc.DIST_TRUE, image_size=sc.SIZE), camera)
    poses = {"ProbeToReference": lambda t: sc.scope_pose(speed * t)}
    duration = sc.duration_s() / speed + 0.5
    peer = PlusPeer(poses, rate_hz=60.0, image=image, fps=speed * sc.FPS, duration_s=duration).start()
    out = tmp_path / "he.json"
    argv = ["calibrate", "hand-eye", "--igtl", peer.address, "--igtl-image", "Image_Reference"]
    argv += ["--camera", str(camera), "--chessboard", "9x6", "--square-mm", "25", "--views", "8"]
    assert "8 usable views counted (kept)" in _run(
        peer, [*argv, "--duration", "20", "--out", str(out)], capsys
    )
    rec = read_calibration(out)
    b = rec.provenance["bound"]
    assert se3.rot_err_deg(rec.transforms["T_scope_cam"], X_true) < b["rmse_T_scope_cam_rot_deg"]
    assert se3.trans_err_mm(rec.transforms["T_scope_cam"], X_true) < b["rmse_T_scope_cam_trans_mm"]


def test_record_plus_file_keeps_every_frame_and_image(tmp_path, tol, capsys):
    t = np.linspace(0.0, 1.0, 12)
    T = np.stack([pivot_pose(s) for s in t])
    images = np.stack([acquire_video.test_pattern(s, 32, 24) for s in t])  # BGR, one per frame
    path = write_plus_sequence(tmp_path / "r.seq.mha", t_s=t + 50.0, transforms={"StylusToReference": T},
                               images=images)  # fmt: skip
    argv = [
        "record",
        "--out",
        str(tmp_path / "s"),
        "--plus-file",
        str(path),
        "--plus-name",
        "StylusToReference=pointer",
    ]
    assert main([*argv, "--quiet"]) == 0, capsys.readouterr().err
    assert "12 polls, 12 video frames" in capsys.readouterr().out
    s = _session(tmp_path / "s")
    _, T_got, state, _ = s.track("pointer", "ndi0")
    assert (state == "OK").all() and np.abs(T_got - T).max() < tol.trans_mm * 1e3
    got = s.read_image("cam0", s.video_index("cam0")[3]).astype(float)
    assert np.abs(got - images[3]).mean() < 10  # JPEG's loss only
