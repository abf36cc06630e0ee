"""Guided hand-eye acquisition (issue 18, item 2): the guidance engine and its simulated users.

Unit tests of :mod:`endolab.solvers.guidance` on the scene of
:mod:`endolab.experiments.guided_acquisition`, and the 20-seed comparison of a user who follows the
guidance with one who takes random admissible poses (slow: about 10 s on one core).
"""

import math
import re

import numpy as np
import pytest

from endolab import se3
from endolab.errors import InputError
from endolab.experiments import guided_acquisition as ga
from endolab.solvers.bounds import hand_eye_bound
from endolab.solvers.guidance import (
    Workspace,
    candidate_moves,
    hand_eye_guidance,
    pose_information,
    predicted_tip_error_mm,
)
from endolab.solvers.handeye import CornerObservations, PoseNoise

X = ga.SCOPE.T_scope_cam
Y = ga._tracker_grid(ga.DISTANCE_MM)
GRID = ga.BOARD.points_grid
NOISE = PoseNoise(math.radians(0.05), 0.1)
SIGMA = ga.CORNER_SIGMA_PX


def _view(tilt_x_deg=0.0, tilt_y_deg=0.0, roll_deg=0.0, d=100.0):
    """True ``T_tracker_scope`` of a camera ``d`` mm from the pattern's centre, tilted and rolled about it."""
    Q = se3.exp_so3(np.radians([tilt_x_deg, tilt_y_deg, 0.0])) @ se3.exp_so3(np.radians([0.0, 0.0, roll_deg]))
    c = GRID.mean(0)
    return Y @ se3.from_R_t(Q, c - d * Q[:, 2]) @ se3.inv(X)


def _guide(A, **kw):
    args = dict(tracker_noise=NOISE, workspace=ga.WORKSPACE, pixel_sigma_px=SIGMA, tolerance_mm=0.05)
    args.update(kw)
    return hand_eye_guidance(A, X, Y, **args)


DIVERSE = np.array([_view(), _view(20, 0, 30), _view(0, -20, -60), _view(-15, 15, 90)])


def test_pose_information_adds_up_to_the_hand_eye_bound():
    S = pose_information(
        DIVERSE, X, Y, tracker_noise=NOISE, p_grid=GRID, camera=ga.SCOPE.camera, pixel_sigma_px=SIGMA
    )
    corners = CornerObservations(GRID, [np.zeros((len(GRID), 2))] * len(DIVERSE), ga.SCOPE.camera, SIGMA)
    b = hand_eye_bound(DIVERSE, X, Y, tracker_noise=NOISE, corners=corners)
    assert S.shape == (4, 12, 12)
    np.testing.assert_allclose(S.sum(0), b.information, rtol=1e-9, atol=1e-9 * np.abs(b.information).max())
    assert predicted_tip_error_mm(S.sum(0), X) == pytest.approx(b.X_trans_rmse_mm, rel=1e-9)
    # a tip 10 mm in front of the camera is predicted from the same covariance, rotation part included
    assert predicted_tip_error_mm(S.sum(0), X, (0, 0, 10)) > 0


def test_recommended_move_does_not_increase_the_predicted_error():
    g = _guide(DIVERSE)
    assert np.isfinite(g.predicted_tip_mm) and not g.reached
    assert g.best is not None
    assert g.predicted_after_mm <= g.predicted_tip_mm
    assert g.predicted_after_mm == pytest.approx(np.min(g.after_mm))
    assert g.instruction == g.best.instruction


def test_instructions_name_the_axis_and_the_magnitude():
    moves = candidate_moves(100.0, rotations_deg=(15, 30), translations_mm=(50,), rolls_deg=(90,))
    assert len(moves) == 4 * 2 + 2 * 1 + 6 * 1
    for m in moves:
        text = m.instruction
        assert re.search(rf"about {abs(m.amount):.0f} ?(°|mm)", text), text
        if m.kind == "rotate":
            assert {"x": "x axis", "y": "y axis", "z": "viewing axis"}[m.axis] in text
        else:
            assert (
                f"camera {'+' if m.amount > 0 else '-'}{m.axis}" in text
                or "closer" in text
                or "farther" in text
            )
    closer = [m for m in moves if m.kind == "translate" and m.axis == "z" and m.amount > 0][0]
    assert closer.instruction == "move about 50 mm closer to the pattern (along the viewing axis)"
    tilt = [m for m in moves if m.kind == "rotate" and m.axis == "x" and m.amount == 30][0]
    assert tilt.instruction.startswith("tilt about the camera's x axis by about 30°")
    # a tilt turns about the pattern's centre: the pivot stays where it was in the camera frame
    np.testing.assert_allclose(
        se3.transform_points(tilt.T_cam_camnew, [[0, 0, 100.0]])[0], [0, 0, 100.0], atol=1e-9
    )


def test_rotations_about_one_axis_ask_for_a_rotation_about_another_axis():
    rolls = np.array([_view(roll_deg=r) for r in (0.0, 40.0, 80.0, 120.0)])  # all about the viewing axis
    g = _guide(rolls)
    assert math.isinf(g.predicted_tip_mm)  # this design does not determine the tip
    assert g.best.kind == "rotate" and g.best.axis in ("x", "y")
    assert math.isfinite(g.predicted_after_mm)
    assert "tilt about the camera's" in g.instruction


def test_infeasible_candidates_are_excluded():
    g = _guide(DIVERSE, translations_mm=(100.0,))
    by_name = {m.instruction: (f, a) for m, f, a in zip(g.moves, g.feasible, g.after_mm, strict=True)}
    feasible, after = by_name["move about 100 mm closer to the pattern (along the viewing axis)"]
    assert not feasible and math.isinf(after)  # the pattern would be behind the camera
    assert g.best is not None and g.feasible[g.moves.index(g.best)]
    # the checks themselves: a camera looking away from the pattern, a marker outside the volume
    away = _view() @ X @ se3.from_R_t(se3.exp_so3([0.0, math.pi, 0.0]), [0, 0, 0]) @ se3.inv(X)
    far = _view().copy()
    far[:3, 3] = [0.0, 0.0, -5000.0]
    assert ga.WORKSPACE.admissible(np.array([_view(), away, far]), X, Y).tolist() == [True, False, False]


def test_stop_when_the_predicted_error_is_within_tolerance():
    g = _guide(DIVERSE, tolerance_mm=10.0)
    assert g.reached and g.instruction.startswith("stop")


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(A=DIVERSE[:2]), "at least 3 poses"),
        (dict(tolerance_mm=0.0), "tolerance_mm must be a positive"),
        (dict(tolerance_mm=-1.0), "tolerance_mm must be a positive"),
        (dict(pixel_sigma_px=0.0), "pixel_sigma_px must be > 0"),
        (dict(tracker_noise=None), "tracker_noise must be a PoseNoise"),
        (dict(workspace=None), "workspace must be a Workspace"),
    ],
)
def test_bad_input_says_what_to_change(change, match):
    A = change.pop("A", DIVERSE)
    with pytest.raises(InputError, match=match):
        _guide(A, **change)


def test_zero_noise_model_is_refused():
    with pytest.raises(InputError, match="rot_sigma_rad must be finite and > 0"):
        PoseNoise(0.0, 0.0)
    with pytest.raises(InputError, match="distance_mm"):
        Workspace(ga.SCOPE.camera, GRID, distance_mm=(100.0, 50.0))


def test_one_session_reports_predicted_and_achieved_error():
    r = ga.run_session("guided", 7, tolerance_mm=0.3)
    assert r["reached"] and r["n_poses"] >= ga.N_INITIAL
    assert r["predicted_tip_mm"] <= 0.3
    assert len(r["predicted_history_mm"]) == r["n_poses"] - ga.N_INITIAL + 1
    assert np.isfinite(r["achieved_tip_mm"]) and r["achieved_tip_mm"] < 1.0
    with pytest.raises(InputError, match="strategy"):
        ga.run_session("lazy", 0)
    with pytest.raises(InputError, match="tolerance_mm"):
        ga.run_session("random", 0, tolerance_mm=0)


@pytest.mark.slow
def test_guided_user_needs_fewer_poses_than_random_user_on_16_of_20_seeds():
    rows = ga.compare_strategies(range(20))
    assert rows.reached.all(), rows[~rows.reached]
    wide = rows.pivot(index="seed", columns="strategy", values="n_poses")
    fewer = int((wide.guided < wide.random).sum())
    summary = ga.comparison_summary(rows).set_index("strategy")
    assert fewer >= 16, (fewer, summary)
    assert summary.loc["guided", "fewer_poses"] == fewer
    # the stop is on the prediction; the achieved error at the stop is of the same order
    assert summary.loc["guided", "achieved_tip_mm_median"] < 3 * ga.TOLERANCE_MM
    assert summary.loc["random", "achieved_tip_mm_median"] < 3 * ga.TOLERANCE_MM


def test_session_steps_match_run_session_and_say_what_to_do():
    steps = list(ga.session_steps("guided", 7, tolerance_mm=0.3))
    r = ga.run_session("guided", 7, tolerance_mm=0.3)
    assert [s["predicted_tip_mm"] for s in steps] == r["predicted_history_mm"]
    assert steps[-1]["n_poses"] == r["n_poses"] and steps[-1]["estimate_error_mm"] == r["achieved_tip_mm"]
    assert steps[-1]["stop"] and not any(s["stop"] for s in steps[:-1])
    assert steps[-1]["instruction"].startswith("stop: the predicted tip error")
    assert all(re.search(r"about \d+ ?(°|deg|mm)", s["instruction"]) for s in steps[:-1])
    assert all(s["T_tracker_cam"].shape == (s["n_poses"], 4, 4) for s in steps)
    table = ga.steps_table(steps)
    assert list(table.n_poses) == list(range(ga.N_INITIAL, r["n_poses"] + 1))
    with pytest.raises(InputError, match="strategy"):
        ga.session_steps("lazy", 0)  # checked when called, not when first iterated
    with pytest.raises(InputError, match="session_steps"):
        ga.steps_table([])


def test_random_session_steps_ask_for_any_pose():
    steps = list(ga.session_steps("random", 1, tolerance_mm=0.5, max_poses=6))
    assert steps[0]["instruction"] == "take another pose anywhere in the admissible range"
    assert math.isnan(steps[0]["predicted_after_mm"])
    assert steps[-1]["stop"] and steps[-1]["n_poses"] <= 6


def test_rendered_view_detects_the_corners_near_the_truth():
    step = next(iter(ga.session_steps("guided", 3)))
    view = ga.render_view(step["T_tracker_scope_true"][-1])
    assert view["detection"].n_corners == len(ga.BOARD.points_grid)
    assert view["corner_rms_px"] < 0.5
    with pytest.raises(InputError, match="4 x 4"):
        ga.render_view(np.eye(3))


def test_guidance_figures_draw_the_history_and_the_poses():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from endolab.plotting.guidance import plot_error_history, plot_poses_3d

    steps = list(ga.session_steps("guided", 7, tolerance_mm=0.3))
    ax = plot_error_history(ga.steps_table(steps), tolerance_mm=0.3, label="guided")
    assert any(line.get_label() == "tolerance" for line in ax.get_lines())
    ax3 = plot_poses_3d(steps[-1]["T_tracker_cam"], steps[-1]["pattern_points_tracker"])
    assert ax3.name == "3d"
    with pytest.raises(InputError, match="n_poses"):
        plot_error_history({"predicted_tip_mm": [1.0]}, tolerance_mm=0.3)
    with pytest.raises(InputError):
        plot_poses_3d(np.zeros((0, 4, 4)), np.zeros((3, 3)))
    plt.close("all")
