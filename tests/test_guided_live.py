"""The live guided hand-eye loop (endolab.acquire.guided_hand_eye) with a simulated user who follows it.

The user (endolab.experiments.guided_live: Hand, Camera, next_pose) holds the scope still and, after
each accepted view, moves it smoothly to the guided pose with the guided experiment's execution error,
or to a random admissible pose (the random user). The camera renders the chessboard through the true
camera at the user's true pose. The truth (``T_scope_cam``, the true pose at every frame, when the
scope moved) is the guided experiment's scene, kept beside the session.

* fast: the session fed directly (``add_pose`` / ``add_frame``) with the true poses plus the tracker
  noise model's Gaussian noise at 60 Hz, and 15 frames per second (about 2 s);
* slow: the same users through the real parts, ``endolab.experiments.guided_live.live_session``: the
  NDI emulator (Spectra, virtual clock, the driver's BX replies) as the tracker, a
  SimulatedVideoSource as the camera, ``calibrate_hand_eye_guided`` reading both (3-8 s per session).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from endolab import se3
from endolab.acquire.calibrate import CalibrationRun
from endolab.acquire.guided_hand_eye import (
    TRACKER_SIGMA,
    GuidedHandEye,
    calibrate_hand_eye_guided,
    status_line,
)
from endolab.acquire.half_turn import choose_half_turn, half_turn_permutation
from endolab.acquire.view_gate import ACCEPTED, HOLDING, MOVING, ViewRule
from endolab.errors import InputError
from endolab.experiments import guided_acquisition as ga
from endolab.experiments import guided_live as gl
from endolab.patterns import CharucoBoard, Chessboard

X, Y = ga._truth()  # T_scope_cam, T_tracker_grid of the scene
FPS, RATE_HZ = gl.FPS, 60.0


def _check_views_were_still(statuses, hand, rule):
    """Every accepted frame came after the scope had been still for the hold time."""
    accepted = [s for s in statuses if s.accepted]
    assert accepted
    for s in accepted:
        assert s.state == ACCEPTED
        assert s.t_s - hand.still_since(s.t_s) >= rule.hold_s - 1e-9
    moving_frames = [s for s in statuses if any(a <= s.t_s <= b for a, b in hand.moves)]
    assert moving_frames and not any(s.accepted for s in moving_frames)
    states = {s.state for s in statuses}
    assert {MOVING, HOLDING, ACCEPTED} <= states


def _check_calibration(run, statuses, tolerance_mm):
    last = run.history[-1]
    assert isinstance(run, CalibrationRun) and run.reached and last.stop and last.reached
    assert last.predicted_tip_mm <= tolerance_mm
    assert statuses[-1].stop and statuses[-1].view is last
    # the file's estimate is the session's last one, and its bound is the predicted tip error
    np.testing.assert_allclose(run.result.T_scope_cam, last.T_scope_cam, atol=1e-6)
    assert run.bound["rmse_T_scope_cam_trans_mm"] == pytest.approx(last.predicted_tip_mm, rel=1e-6)
    # against the simulated truth: within 3 times the predicted RMS error (the noise-derived bound)
    err = float(se3.trans_err_mm(run.result.T_scope_cam, X))
    assert err <= 3.0 * last.predicted_tip_mm
    assert float(se3.rot_err_deg(run.result.T_scope_cam, X)) <= 3.0 * run.bound["rmse_T_scope_cam_rot_deg"]
    assert "PnP RMS (px)" in run.report.columns and len(run.report.rows) == len(run.views)
    assert dict(run.report.summary)["guidance"].endswith("tolerance reached")
    return err


def _feed(session, hand, camera, strategy, seed, n_frames=3000):
    """The fast drive: poses at 60 Hz (truth + the noise model's noise) and frames at 15 Hz."""
    noise = np.random.default_rng([seed, 8])
    user = gl.SimulatedUser(strategy, hand, np.random.default_rng([seed, 4]))
    statuses, k_pose = [], 0
    for k in range(n_frames):
        t = k / FPS
        while k_pose / RATE_HZ <= t:
            tp = k_pose / RATE_HZ
            A = hand.pose_at(tp)
            w, rho = noise.normal(0.0, TRACKER_SIGMA[1], 3), noise.normal(0.0, TRACKER_SIGMA[0], 3)
            session.add_pose(tp, se3.from_R_t(A[:3, :3] @ se3.exp_so3(w), A[:3, 3] + rho))
            k_pose += 1
        s = session.add_frame(t, camera.image_at(hand.pose_at(t)), k)
        statuses.append(s)
        user(s)
        if s.stop:
            return statuses
    raise AssertionError(f"no stop after {n_frames} frames")


def test_the_session_takes_still_views_follows_its_first_tilts_and_stops_at_the_tolerance(tmp_path):
    from endolab.io.calibration_files import read_calibration, write_calibration

    tol = 0.3  # mm: a few views, so the test stays fast
    hand, camera = gl.Hand(gl.first_pose(0)), gl.Camera(0)
    session = GuidedHandEye("scope", ga.BOARD, ga.SCOPE.camera, tolerance_mm=tol)
    statuses = _feed(session, hand, camera, "guided", 0)
    _check_views_were_still(statuses, hand, session.gate.rule)
    run = session.result()
    _check_calibration(run, statuses, tol)
    first = [s.view for s in statuses if s.accepted][:2]
    assert [(v.move.kind, v.move.axis, abs(v.move.amount)) for v in first] == [
        ("rotate", "x", 30.0),
        ("rotate", "y", 30.0),
    ]
    assert all(math.isnan(v.predicted_tip_mm) for v in first)
    # each view's pose is the tracker's sample paired with the frame: the true pose plus noise
    for v in run.views:
        A_true = hand.log[v.t_s]
        assert float(se3.trans_err_mm(v.T_tracker_scope, A_true)) < 1.0
    # the file is the one ``endolab calibrate hand-eye`` writes
    write_calibration(run.record, tmp_path / "he.json")
    back = read_calibration(tmp_path / "he.json")
    np.testing.assert_allclose(back.transforms["T_scope_cam"], run.result.T_scope_cam, atol=1e-9)
    assert back.provenance["procedure"] == "hand-eye" and back.provenance["guidance"]["reached"] is True
    line = status_line(statuses[-1])
    assert "\n" not in line and "predicted" in line and line.startswith(f"{len(run.views)} views")
    assert len(status_line(statuses[-1], width=40)) == 40
    holding = next(s for s in statuses if s.state == HOLDING)
    assert "hold still" in status_line(holding)


def test_choose_half_turn_picks_the_labelling_the_tracker_agrees_with():
    perm = half_turn_permutation(ga.BOARD)
    P = ga.BOARD.points_grid
    np.testing.assert_allclose(P[perm] + P, 2 * P.mean(0) + 0 * P, atol=1e-9)  # about the centre
    assert half_turn_permutation(Chessboard(9, 6, 5.0)) is None
    assert half_turn_permutation(CharucoBoard(5, 7, 40.0, 20.0, "DICT_6X6_250")) is None
    assert half_turn_permutation(Chessboard(7, 7, 5.0)) is not None  # a quarter turn changes its colours
    with pytest.raises(InputError, match="quarter turn"):
        half_turn_permutation(Chessboard(6, 6, 5.0))
    A = ga._random_poses(np.random.default_rng(3), 4)
    C = se3.inv(X) @ se3.inv(A) @ Y
    c = P.mean(0)
    flip = se3.from_R_t(se3.exp_so3([0.0, 0.0, math.pi]), 2 * c * [1, 1, 0])  # the board's half turn
    for k in (1, 2, 3):
        cands = [C[k], C[k] @ flip]
        assert choose_half_turn(A[:k], C[:k], A[k], cands) == 0
        assert choose_half_turn(A[:k], C[:k], A[k], cands[::-1]) == 1


def test_the_session_refuses_bad_arguments_and_too_few_views():
    cam, board = ga.SCOPE.camera, ga.BOARD
    with pytest.raises(InputError, match="tolerance_mm"):
        GuidedHandEye("scope", board, cam, tolerance_mm=0.0)
    with pytest.raises(InputError, match="max_views"):
        GuidedHandEye("scope", board, cam, tolerance_mm=0.1, max_views=2)
    with pytest.raises(InputError, match="tool"):
        GuidedHandEye("", board, cam, tolerance_mm=0.1)
    with pytest.raises(InputError, match="CameraModel"):
        GuidedHandEye("scope", board, "camera.json", tolerance_mm=0.1)
    with pytest.raises(InputError, match="method"):
        GuidedHandEye("scope", board, cam, tolerance_mm=0.1, method="magic")
    with pytest.raises(InputError, match="pixel_sigma_px"):
        GuidedHandEye("scope", board, cam, tolerance_mm=0.1, pixel_sigma_px=0.0)
    with pytest.raises(InputError, match="on_status"):
        calibrate_hand_eye_guided(None, "scope", None, board, cam, 0.1, on_status="print")
    with pytest.raises(InputError, match="at least 3"):
        GuidedHandEye("scope", board, cam, tolerance_mm=0.1).result()


def test_the_default_tracker_noise_is_the_experiments_pooled_model():
    sd = np.sqrt(np.diag(ga.noise_model().covariance))
    rms_rot, rms_trans = np.sqrt(np.mean(sd[:3] ** 2)), np.sqrt(np.mean(sd[3:] ** 2))
    assert TRACKER_SIGMA[0] == pytest.approx(rms_trans, rel=0.25)
    assert TRACKER_SIGMA[1] == pytest.approx(rms_rot, rel=0.25)


# ---- through the NDI emulator and a simulated video source --------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["guided", "random"])
def test_through_the_emulator_views_are_still_and_the_calibration_meets_its_bound(strategy):
    s = gl.live_session(strategy, 0)
    run, statuses, hand = s.run, s.statuses, s.hand
    _check_views_were_still(statuses, hand, ViewRule())
    _check_calibration(run, statuses, ga.TOLERANCE_MM)
    assert len(run.views) < ga.MAX_POSES
    for v in run.views:  # the driver's poses of the poses sent: the Spectra model's error, not another pose
        assert float(se3.trans_err_mm(v.T_tracker_scope, hand.log[v.t_s])) < 2.0
    assert run.record.provenance["guidance"]["reached"] is True
    assert len(statuses) == statuses[-1].frame_index + 1  # every frame had a status


@pytest.mark.slow
def test_on_the_hosts_clock_a_real_time_emulator_and_a_paced_camera_calibrate_too():
    """The default time base (host grab and poll times) with the emulator on a real clock; ~9 s."""
    import dataclasses

    from endolab.acquire import EmulatedTrackerSource, SimulatedVideoSource
    from endolab.experiments import guided_emulator as ge

    scenario = {**ge.emulator_scenario(0), "clock": {"mode": "real"}}
    hand, camera = gl.Hand(gl.first_pose(0)), gl.Camera(0)
    user = gl.SimulatedUser("guided", hand, np.random.default_rng([0, 4]))
    statuses, tol = [], 0.3
    with EmulatedTrackerSource("spectra", scenario=scenario) as tracker:
        sent = []

        def render(t_s):  # the user's clock is the paced video's (frame index / fps)
            A = hand.pose_at(t_s)
            if not sent or not np.array_equal(A, sent[-1]):
                tracker.emulator.control("set_pose", tool=ge.TOOL_NAME, T=A.tolist())
                sent.append(np.array(A))
            return camera.image_at(A)

        def on_status(s):
            statuses.append(s)
            user(dataclasses.replace(s, t_s=s.frame_index / FPS))

        with SimulatedVideoSource(render, fps=FPS, realtime=True) as video:
            run = calibrate_hand_eye_guided(
                tracker, ge.TOOL_NAME, video, ga.BOARD, ga.SCOPE.camera, tol, 20, on_status
            )
    assert run.reached and statuses[-1].stop and len(run.views) < 20
    assert {MOVING, HOLDING, ACCEPTED} <= {s.state for s in statuses}
    assert float(se3.trans_err_mm(run.result.T_scope_cam, X)) <= 3.0 * run.history[-1].predicted_tip_mm
