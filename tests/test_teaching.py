"""Teaching experiments and figures of notebook 03 (experiments.teaching, plotting.teaching)."""

import matplotlib.pyplot as plt
import numpy as np
import pytest

from endolab import se3
from endolab.errors import DegenerateInputError
from endolab.experiments import teaching
from endolab.plotting import teaching as tplot
from endolab.solvers import motion_diversity, solve_hand_eye
from tests.helpers.tolerances import TOL


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_simulated_poses_close_the_frame_chain_and_see_the_whole_board(rng):
    truth = teaching.simulate_hand_eye(rng, 12)
    chain = truth.T_tracker_scope @ truth.T_scope_cam @ truth.T_cam_grid
    assert np.abs(se3.trans_err_mm(chain, truth.T_tracker_grid)).max() < TOL.trans_mm
    uv = teaching._true_corners(truth)
    w, h = truth.camera.image_size
    assert uv.shape == (12, 48, 2)
    assert np.all((uv > 0) & (uv < [w, h]))
    assert motion_diversity(truth.T_tracker_scope)[1] > 45.0


def test_axis_spread_setting_controls_the_measured_spread():
    spreads = [
        motion_diversity(
            teaching.simulate_hand_eye(np.random.default_rng(1), 15, axis_spread_deg=s).T_tracker_scope
        )[1]
        for s in (0.0, 20.0, 180.0)
    ]
    # one axis: zero up to round-off; the spread is 2 atan(sqrt(lambda_2 / lambda_1)), so a lambda_2 of
    # a few eps * lambda_1 shows as about sqrt(eps) rad, 1e-6 deg
    assert spreads[0] < 1e-5
    assert spreads[0] < spreads[1] < spreads[2]


def test_first_poses_are_nested():
    truth = teaching.simulate_hand_eye(np.random.default_rng(2), 10)
    sub = teaching.first_poses(truth, 4)
    assert len(sub.T_tracker_scope) == len(sub.T_cam_grid) == len(sub.axes_grid) == 4
    np.testing.assert_array_equal(sub.T_tracker_scope, truth.T_tracker_scope[:4])


def test_measurement_noise_and_outliers_have_the_documented_size():
    rng = np.random.default_rng(3)
    truth = teaching.simulate_hand_eye(rng, 200)
    meas = teaching.measure_hand_eye(rng, truth, n_outliers=5, outlier_rot_deg=8.0)
    assert meas.outliers.sum() == 5
    rot = se3.rot_err_deg(meas.T_tracker_scope, truth.T_tracker_scope)
    np.testing.assert_allclose(rot[meas.outliers], 8.0, atol=0.5)
    clean = ~meas.outliers
    # |w| of three N(0, (0.1 deg)^2) components: RMS 0.1 sqrt(3) deg
    assert np.sqrt(np.mean(rot[clean] ** 2)) == pytest.approx(0.1 * np.sqrt(3), rel=0.15)
    pix = meas.corners.uv.reshape(200, 48, 2) - teaching._true_corners(truth)
    assert pix.std() == pytest.approx(teaching.PIXEL_SIGMA_PX, rel=0.05)


def test_single_axis_data_are_refused_with_advice():
    rng = np.random.default_rng(4)
    meas = teaching.measure_hand_eye(rng, teaching.simulate_hand_eye(rng, 10, axis_spread_deg=0.0))
    with pytest.raises(DegenerateInputError, match="rotate the endoscope about a second axis"):
        solve_hand_eye(meas.T_tracker_scope, corners=meas.corners, tracker_noise=teaching.TRACKER_NOISE)


def test_accuracy_vs_poses_ml_is_near_the_bound_and_beats_the_closed_form():
    table = teaching.accuracy_vs_poses(np.random.default_rng(5), (8, 16), trials=25, methods=("kronecker",))
    assert list(table["n_poses"]) == [8, 8, 16, 16]
    ml = table[table["estimator"] == "ML (corners)"]
    closed = table[table["estimator"] == "closed form kronecker"]
    assert np.all(ml["rot_ratio_to_crlb"].between(0.6, 1.5)) and np.all(
        ml["trans_ratio_to_crlb"].between(0.6, 1.5)
    )
    assert np.all(ml["rot_rmse_deg"].to_numpy() < closed["rot_rmse_deg"].to_numpy())
    assert ml["crlb_rot_deg"].iloc[1] < ml["crlb_rot_deg"].iloc[0]  # nested poses: more poses, lower bound


def test_rotation_spread_sweep_marks_refused_settings():
    sweep = teaching.rotation_spread_sweep(np.random.default_rng(6), (0.0, 90.0), n_poses=10, trials=3)
    zero = sweep.table[sweep.table["axis_spread_deg"] == 0.0]
    wide = sweep.table[sweep.table["axis_spread_deg"] == 90.0]
    assert zero["rot_rmse_deg"].isna().all() and zero["error"].str.contains("second axis").all()
    assert np.isfinite(wide["rot_rmse_deg"]).all()
    assert set(sweep.axes_grid) == {0.0, 90.0}
    np.testing.assert_allclose(sweep.angles_deg[0.0], sweep.angles_deg[90.0])  # one geometry, squeezed


def test_outlier_study_robust_option_finds_the_glitches():
    study = teaching.outlier_study(np.random.default_rng(7), n_poses=15, n_outliers=2)
    rows = study.table.set_index("estimator")
    assert rows.loc["ML robust", "flagged_poses"] == rows.loc["ML robust", "true_outliers"]
    assert rows.loc["ML robust", "rot_err_deg"] < rows.loc["ML (corners)", "rot_err_deg"]
    assert rows.loc["ML robust", "trans_err_mm"] < 2.0
    assert study.threshold.shape == study.outliers.shape == study.chi2["ML robust"].shape


def test_camera_calibration_study_recovers_the_camera():
    table = teaching.camera_calibration_study(np.random.default_rng(8), (5,), trials=2)
    assert list(table["method"]) == ["SIC (single image)", "Zhang"]
    assert np.all(table["focal_err_pct_median"] < 1.0)
    assert np.all(table["pp_err_px_median"] < 5.0)


def test_slider_draws_the_default_state_when_not_live():
    calls = []

    def draw(data, *, a, b):
        calls.append((data, a, b))
        return plt.figure()

    fig = tplot.slider(draw, "data", live=False, defaults={"b": 20}, a=(1, 2), b=(10, 20))
    assert calls == [("data", 1, 20)]
    assert hasattr(fig, "savefig")
    fig_live = tplot.slider(draw, "data", live=True, a=(3,), b=(4,))  # no kernel here: drawn once, headless
    assert calls[-1] == ("data", 3, 4) and hasattr(fig_live, "savefig")


def test_teaching_figures_draw_from_the_tables():
    rng = np.random.default_rng(9)
    acc = teaching.accuracy_vs_poses(rng, (5, 10), trials=2, methods=("kronecker",))
    sweep = teaching.rotation_spread_sweep(rng, (0.0, 45.0), n_poses=8, trials=2)
    study = teaching.outlier_study(rng, n_poses=10, n_outliers=1)
    cam = teaching.camera_calibration_study(rng, (3,), trials=1)
    for fig in (
        tplot.plot_accuracy_vs_poses(acc),
        tplot.plot_spread(sweep, 45.0),
        tplot.plot_outlier_chi2(study),
        tplot.plot_camera_calibration(cam),
    ):
        assert fig.axes
    scene = tplot.frame_chain_scene(teaching.simulate_hand_eye(rng, 3), poses=(0, 2))
    assert "items" in repr(scene)
