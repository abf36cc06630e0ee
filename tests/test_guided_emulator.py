"""The guided session through the NDI emulator (driver poses) and a rendered video (detected corners, PnP).

One guided session (about 3 s: the emulator process, then one render, detection and PnP per pose).
"""

import numpy as np
import pytest

from endolab import se3
from endolab.acquire.half_turn import half_turn_permutation
from endolab.camera import project_points
from endolab.errors import InputError
from endolab.experiments import guided_acquisition as ga
from endolab.experiments import guided_emulator as ge

X = ga.SCOPE.T_scope_cam
Y = ga._tracker_grid(ga.DISTANCE_MM)


@pytest.fixture(scope="module")
def steps():
    return list(ge.emulated_session_steps("guided", 0))


def test_the_emulated_guided_session_stops_at_the_tolerance_and_the_truth_agrees(steps):
    last = steps[-1]
    assert all(r["source"] == "emulator" for r in steps)
    assert last["stop"] and last["reached"] and last["n_poses"] < ga.MAX_POSES
    assert last["predicted_tip_mm"] <= ga.TOLERANCE_MM
    assert last["estimate_error_mm"] < 3 * ga.TOLERANCE_MM  # the achieved tip error, against the truth
    assert last["n_polls"] >= last["n_poses"]
    assert [r["n_poses"] for r in steps] == list(range(ga.N_INITIAL, last["n_poses"] + 1))
    assert ga.steps_table(steps).shape[0] == len(steps)


def test_the_poses_are_the_drivers_measurements_of_the_poses_sent_to_the_emulator(steps):
    last = steps[-1]
    A, A0 = last["T_tracker_scope"], last["T_tracker_scope_true"]
    assert A.shape == A0.shape and not np.array_equal(A, A0)  # measured, not the truth
    d = np.linalg.norm(A[:, :3, 3] - A0[:, :3, 3], axis=1)
    assert d.max() < 2.0  # mm: the Spectra model's error at the marker, not a different pose
    assert np.all(se3.rot_err_deg(A, A0) < 1.0)


def test_the_detected_corners_and_their_labelling_follow_the_true_camera(steps):
    last = steps[-1]
    A0 = last["T_tracker_scope_true"]
    C_true = se3.inv(X) @ se3.inv(A0) @ Y
    uv = last["corners_px"]  # the last view, in the labelling chosen from the tracker's motions
    truth = project_points(se3.transform_points(C_true[-1], ga.BOARD.points_grid), ga.SCOPE.camera)
    flipped = truth[half_turn_permutation(ga.BOARD)]
    err = min(np.abs(uv - truth).max(), np.abs(uv - flipped).max())
    assert err < 1.0  # px: the detector on the rendered frame
    # the hand-eye's grid frame is the first view's labelling: the estimate's points are the board's
    P = last["pattern_points_tracker"]
    P_true = se3.transform_points(Y, ga.BOARD.points_grid)
    assert np.abs(np.sort(P, axis=0) - np.sort(P_true, axis=0)).max() < 2.0


def test_the_emulated_session_checks_its_arguments():
    with pytest.raises(InputError, match="strategy"):
        ge.emulated_session_steps("lazy", 0)
    with pytest.raises(InputError, match="tolerance_mm"):
        ge.emulated_session_steps("guided", 0, tolerance_mm=0.0)


def test_the_scenario_is_the_spectra_with_one_scope_tool_on_a_virtual_clock():
    sc = ge.emulator_scenario(5)
    assert (sc["device"], sc["seed"], sc["clock"]["mode"]) == ("spectra", 5, "virtual")
    assert [t["name"] for t in sc["tools"]] == [ge.TOOL_NAME]
