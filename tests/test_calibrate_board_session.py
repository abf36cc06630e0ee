"""``endolab calibrate hand-eye --setup tracked-board|moving-board --session DIR``: paper 001's tracked-board
set-ups from sessions recorded through real parts, checked against the simulated truth.

The sessions are ``tests/helpers/scope_scene.py``'s scene with the board's marker as a second tool of the
NDI emulator (Spectra, the real driver), the scope camera's video rendered by the simulator for the same
scene (FFV1, read by ``CaptureVideoSource``), written by the session ``Recorder`` on the emulator's
virtual clock (each 11 s scene records in about three seconds):

* tracked-board: the scope moved through the stations, the tracked board still;
* moving-board: the scope clamped, the board moved through the same stations relative to the camera.
  Between stations the board moves and the scope does not: the frames of the moves are refused as
  moving only because the views are judged by the board relative to the scope.

The live run (slow: the scene in real time) records the moving-board scene from the emulator process
(scenario clock from TSTART) and the video file read as a camera (``--video-paced``), as
``tests/test_calibrate_live.py`` does for the moving scope.

Tolerances are the report's Cramér-Rao bound at the CLI's default noise (tracker 0.25 mm, the Spectra's
specified accuracy, and 0.005 rad; camera poses 0.5 mm and 0.005 rad).
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from endolab import se3
from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.io.calibration_files import CalibrationRecord, read_calibration, write_calibration
from tests.helpers import scope_scene as sc
from tests.helpers.cli import one_error_line

CHESS = ["--chessboard", "9x6", "--square-mm", "25"]
TOOLS = ["--tool", "scope", "--board-tool", sc.BOARD_TOOL]


@pytest.fixture(scope="module")
def camera(tmp_path_factory):
    path = tmp_path_factory.mktemp("cam") / "camera.json"
    write_calibration(CalibrationRecord(K=sc.K_TRUE, dist=sc.DIST_TRUE, image_size=sc.SIZE), path)
    return path


def _session(tmp_path_factory, setup):
    """The scene's session (its video beside it, scope.mkv)."""
    d = tmp_path_factory.mktemp(setup)
    video = sc.write_video(d / "scope.mkv", setup=setup)
    return sc.record_on_scene_clock(d, video, session_id=setup, setup=setup)


@pytest.fixture(scope="module")
def moving_board(tmp_path_factory):
    return _session(tmp_path_factory, "moving-board")


@pytest.fixture(scope="module")
def tracked_board(tmp_path_factory):
    return _session(tmp_path_factory, "tracked-board")


def _calibrate(session, camera, setup, out, *extra):
    argv = ["calibrate", "hand-eye", "--setup", setup, "--session", str(session), "--camera", str(camera)]
    return main([*argv, *TOOLS, *CHESS, *extra, "--out", str(out), "--quiet"])


def _within(T, T_true, b, name, k):
    """``T`` is within ``k`` times the bound of ``name`` of the truth (rotation and translation)."""
    rot, trans = float(se3.rot_err_deg(T, T_true)), float(se3.trans_err_mm(T, T_true))
    assert rot < k * b[f"rmse_{name}_rot_deg"], (name, rot, b)
    assert trans < k * b[f"rmse_{name}_trans_mm"], (name, trans, b)


def test_moving_board_from_a_session_recovers_the_simulated_truth(moving_board, camera, tmp_path, capsys):
    out = tmp_path / "he.json"
    assert _calibrate(moving_board, camera, "moving-board", out) == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert "set-up: moving-board (AX = BYC)" in text and "views picked: 8 of" in text
    assert "scope and board pose at the frame times" in text and "still scope: moved at most" in text
    rec = read_calibration(out)
    b = rec.provenance["bound"]
    _within(rec.transforms["T_scope_cam"], sc.X_TRUE, b, "T_scope_cam", 1)
    _within(rec.transforms["T_gridmarker_grid"], sc.G_TRUE, b, "T_gridmarker_grid", 1)
    prov = rec.provenance
    assert prov["session_tool"] == "scope" and prov["session_board_tool"] == sc.BOARD_TOOL
    assert prov["session_moving_body"] == "board (relative to the scope)"
    assert prov["session_rejected"]["moving"] > 0  # the board's moves (the scope never moved)


def test_tracked_board_from_a_session_recovers_the_simulated_truth(tracked_board, camera, tmp_path, capsys):
    out = tmp_path / "he.json"
    assert _calibrate(tracked_board, camera, "tracked-board", out) == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert "set-up: tracked-board (AX = YB)" in text and "views picked: 8 of" in text
    assert "still board: moved at most" in text
    rec = read_calibration(out)
    _, W_true, _ = sc.truth()
    b = rec.provenance["bound"]
    _within(rec.transforms["T_scope_cam"], sc.X_TRUE, b, "T_scope_cam", 1)
    _within(rec.transforms["T_tracker_grid"], W_true, b, "T_tracker_grid", 1)
    # T_gridmarker_grid = inv(mean board pose) T_tracker_grid: T_tracker_grid's error and the still
    # marker's (a tracker sample's, far below the bound)
    _within(rec.transforms["T_gridmarker_grid"], sc.G_TRUE, b, "T_tracker_grid", 1.5)
    assert rec.provenance["session_moving_body"] == "scope"


def test_moving_board_views_pair_each_frame_with_both_tools_at_its_station(moving_board):
    from endolab.acquire.session_views import select_views
    from endolab.acquire.view_rules import PatternDetector

    detect = PatternDetector(sc.board(), absolute=True)
    opts = {"cams": ("cam0",), "tracked": True, "tool": "scope", "board_tool": sc.BOARD_TOOL}
    views = select_views(moving_board, detect, board_moves=True, **opts)
    _, _, board = sc.keyframes("moving-board")
    stations = set()
    for A, B in zip(views.T_tracker_tool, views.T_tracker_board, strict=True):
        assert se3.trans_err_mm(A, sc.A_CLAMPED) < 1.0 and se3.rot_err_deg(A, sc.A_CLAMPED) < 0.2
        err = [float(se3.trans_err_mm(B, s)) for s in board[::2]]
        k = int(np.argmin(err))
        assert err[k] < 1.0 and se3.rot_err_deg(B, board[2 * k]) < 0.3
        stations.add(k)
    assert len(stations) == len(sc.ANGLES)
    # judged by the clamped scope instead, every view after the first is "too close" to it
    by_scope = select_views(moving_board, detect, **opts)
    assert len(by_scope.labels) == 1 and by_scope.rejected["too close to a view kept"] > 0


def test_a_session_calibrated_as_the_other_board_setup_is_refused_in_one_line(
    moving_board, tracked_board, camera, tmp_path, capsys
):
    out = tmp_path / "he.json"
    # the scope was clamped: judged by the scope, one distinct view
    assert _calibrate(moving_board, camera, "tracked-board", out) == EXIT["input"]
    one_error_line(capsys, "1 usable views", "hold the scope at more poses", "--setup moving-board")
    # the scope moved: the views (judged by the board relative to it) are found, the still scope is not
    assert _calibrate(tracked_board, camera, "moving-board", out) == EXIT["input"]
    one_error_line(capsys, "holds the scope still", "the scope marker moved by up to", "--setup moving-scope")
    assert not out.exists()


def test_board_setup_refusals_come_before_anything_is_read(moving_board, camera, tmp_path, capsys):
    out = tmp_path / "he.json"
    base = ["calibrate", "hand-eye", "--session", str(moving_board), "--camera", str(camera), *CHESS]
    base += ["--out", str(out)]
    assert main([*base, "--setup", "moving-board", "--tool", "scope"]) == EXIT["input"]
    one_error_line(
        capsys, "--setup moving-board (AX = BYC)", "needs the board marker's poses: --board-tool NAME"
    )
    assert main([*base, *TOOLS]) == EXIT["input"]
    one_error_line(capsys, "--board-tool", "but --setup is moving-scope", "--setup tracked-board")
    assert main([*base, "--setup", "moving-board", "--board-poses", "b.csv", *TOOLS]) == EXIT["input"]
    one_error_line(capsys, "--board-poses reads a pose file", "--board-tool NAME")
    ghost = ["--setup", "moving-board", "--tool", "scope", "--board-tool", "ghost"]
    assert main([*base, *ghost]) == EXIT["input"]
    one_error_line(capsys, "no tool 'ghost' (it has: scope, board); check --board-tool")
    same = ["--setup", "moving-board", "--tool", "board", "--board-tool", "board"]
    assert main([*base, *same]) == EXIT["input"]
    one_error_line(capsys, "--tool and --board-tool both name 'board'")
    live = ["--emulate", "spectra", "--video", "scope.mkv", "--guide"]
    assert main([*base[:2], *base[4:], "--setup", "moving-board", *TOOLS, *live]) == EXIT["input"]
    one_error_line(capsys, "--guide guides the moving-scope set-up")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_live_counter_counts_the_views_the_session_picks(moving_board):
    """The moving-board session's polls and frames fed to the live counter's taps, in time order: it
    keeps the frames (and the poses) that the recorded session's selection keeps."""
    from endolab.acquire.live_views import LiveViewCounter
    from endolab.acquire.session_views import select_views
    from endolab.acquire.video import VideoFrame
    from endolab.acquire.view_rules import PatternDetector, ViewCriteria
    from endolab.io.session import Session

    detect, criteria = PatternDetector(sc.board(), absolute=True), ViewCriteria()
    s = Session(moving_board)
    polls = [(f.t_rx_ns, 0, f) for f in s.tracker_frames("ndi0")]
    frames = [(e.t_grab_ns, 1, e) for e in s.video_index("cam0")]
    stop = threading.Event()
    counter = LiveViewCounter(
        detect,
        criteria,
        target=100,
        stop=stop,
        cams=("cam0",),
        tracked=True,
        board_tool="board",
        board_moves=True,
    )

    def wait_judged(n):  # the counter keeps up (it would drop frames 16 behind)
        deadline = time.monotonic() + 20.0
        while counter.n_views + sum(counter.picker.counts.values()) < n:
            assert time.monotonic() < deadline and counter.error is None
            time.sleep(0.002)

    try:
        offered = 0
        for t_ns, kind, item in sorted(polls + frames, key=lambda x: (x[0], x[1])):
            if kind == 0:
                counter.on_poll(item)
                continue
            wait_judged(offered - 8)
            counter.on_video((VideoFrame("cam0", item.i, s.read_image("cam0", item), t_ns, t_ns),))
            offered += 1
        end_s = polls[-1][0] * 1e-9 - criteria.still_window_s - criteria.max_gap_s
        wait_judged(sum(1 for t_ns, _, _ in frames if t_ns * 1e-9 <= end_s))  # every frame with its window
    finally:
        counter.close()
    assert counter.error is None and counter.tool == "scope"
    views = select_views(
        s, detect, cams=("cam0",), tracked=True, tool="scope", board_tool="board", board_moves=True
    )
    kept = counter.picker.kept
    assert [k.label for k in kept] == list(views.labels) and len(kept) == len(sc.ANGLES)
    np.testing.assert_allclose([k.poses[1] for k in kept], views.T_tracker_board, atol=1e-9)


@pytest.mark.slow  # the scene in real time: 11 s
def test_moving_board_live_through_the_emulator_and_a_camera_recovers_the_truth(
    moving_board, camera, tmp_path, capsys
):
    video = moving_board.parent / "scope.mkv"
    scenario = tmp_path / "scene.json"
    clock = {"mode": "real", "start": "tstart"}
    scenario.write_text(json.dumps(sc.scenario(clock=clock, setup="moving-board")))
    out = tmp_path / "out" / "he.json"
    out.parent.mkdir()
    argv = ["calibrate", "hand-eye", "--setup", "moving-board", "--emulate", "spectra", "--scenario"]
    argv += [str(scenario), *TOOLS, "--video", str(video), "--video-paced", "--camera", str(camera), *CHESS]
    assert main([*argv, "--views", "8", "--duration", "30", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    kept = [p for p in out.parent.iterdir() if p.name.startswith("he-session-")]
    assert len(kept) == 1 and "8 usable views counted (kept)" in text and "stopped by stop" in text
    assert "views picked: 8 of" in text and "still scope: moved at most" in text
    rec = read_calibration(out)
    b = rec.provenance["bound"]
    _within(rec.transforms["T_scope_cam"], sc.X_TRUE, b, "T_scope_cam", 1)
    _within(rec.transforms["T_gridmarker_grid"], sc.G_TRUE, b, "T_gridmarker_grid", 1)
    assert rec.provenance["session"] == str(kept[0]) and rec.provenance["session_board_tool"] == "board"
    again = tmp_path / "again.json"  # the kept session calibrates again, the same way, with --session
    assert _calibrate(kept[0], camera, "moving-board", again) == 0
    np.testing.assert_allclose(
        read_calibration(again).transforms["T_scope_cam"], rec.transforms["T_scope_cam"]
    )
