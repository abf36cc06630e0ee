"""AX = XB hand-eye: exact recovery, agreement with OpenCV, ML at the Cramér-Rao bound, robustness,
and the documented input errors."""

import dataclasses

import cv2
import numpy as np
import pytest
from test_handeye_sim import (
    CAMERA,
    CAMERA_NOISE,
    GRID,
    TRACKER_NOISE,
    noisy_corners,
    redraw,
    static_scene,
)

from endolab import se3
from endolab.camera import project_points
from endolab.errors import DegenerateInputError, InputError
from endolab.solvers import handeye_model as hm
from endolab.solvers import handeye_pipeline as hp
from endolab.solvers.bounds import hand_eye_bound
from endolab.solvers.handeye import (
    HAND_EYE_METHODS,
    CornerObservations,
    PoseNoise,
    motion_diversity,
    solve_hand_eye,
)


def _err(T, T_true):
    return float(se3.rot_err_deg(T, T_true)), float(se3.trans_err_mm(T, T_true))


def _rmse(x):
    return float(np.sqrt(np.mean(np.square(x))))


# --------------------------------------------------------------------------------------------------
# exact recovery


@pytest.mark.parametrize("method", HAND_EYE_METHODS)
def test_every_method_is_exact_without_noise(method):
    s = static_scene(np.random.default_rng(10), 12, noise=False)
    res = solve_hand_eye(s.A, s.C, method=method)
    rot, trans = _err(res.T_scope_cam, s.X)
    assert rot < 1e-9 and trans < 1e-9
    assert _err(res.T_tracker_grid, s.Y)[1] < 1e-8
    assert not res.refined and res.diagnostics.ml is None and res.diagnostics.covariance is None


@pytest.mark.parametrize("inputs", ["poses", "corners", "corners-only"])
def test_ml_is_exact_without_noise(inputs):
    s = static_scene(np.random.default_rng(11), 10, noise=False)
    kw = {"camera_noise": CAMERA_NOISE} if inputs == "poses" else {"corners": s.corners}
    res = solve_hand_eye(s.A, None if inputs == "corners-only" else s.C, tracker_noise=TRACKER_NOISE, **kw)
    assert res.refined and res.diagnostics.ml.converged
    rot, trans = _err(res.T_scope_cam, s.X)
    assert rot < 1e-9 and trans < 1e-9
    assert _err(res.T_tracker_grid, s.Y)[1] < 1e-8


@pytest.mark.parametrize("pairs", ["all", "consecutive"])
@pytest.mark.parametrize("method", ["tsai", "park", "daniilidis"])
def test_pair_selection_is_exact_and_reported(method, pairs):
    s = static_scene(np.random.default_rng(12), 8, noise=False)
    res = solve_hand_eye(s.A, s.C, method=method, pairs=pairs)
    assert max(_err(res.T_scope_cam, s.X)) < 1e-9
    d = res.diagnostics
    assert d.pair_selection == pairs and d.n_pairs == (28 if pairs == "all" else 7) and d.n_pairs_dropped == 0
    cut = d.pair_rotation_deg_median
    dropped = solve_hand_eye(s.A, s.C, method=method, pairs=pairs, min_pair_rotation_deg=cut).diagnostics
    assert dropped.n_pairs + dropped.n_pairs_dropped == d.n_pairs and dropped.n_pairs_dropped > 0


# --------------------------------------------------------------------------------------------------
# OpenCV: the same method gives the same answer on the same noisy data


@pytest.mark.parametrize("method", ["park", "daniilidis"])
def test_agrees_with_opencv_on_noisy_data(method):
    # relative rotations below 120 deg: beyond that OpenCV's Tsai quaternion signs change branch
    s = static_scene(np.random.default_rng(13), 15, max_roll_deg=30.0)
    ours = solve_hand_eye(s.A_meas, s.C_meas, method=method)
    assert ours.diagnostics.max_rotation_deg < 115
    flag = {
        "tsai": cv2.CALIB_HAND_EYE_TSAI,
        "park": cv2.CALIB_HAND_EYE_PARK,
        "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
    }[method]
    A, C = s.A_meas, s.C_meas
    R, t = cv2.calibrateHandEye(
        [a[:3, :3] for a in A],
        [a[:3, 3:4] for a in A],
        [c[:3, :3] for c in C],
        [c[:3, 3:4] for c in C],
        method=flag,
    )
    theirs = se3.from_R_t(R, t.ravel())
    noise_rot, noise_trans = _err(ours.T_scope_cam, s.X)
    assert noise_rot > 1e-3 and noise_trans > 1e-2  # the data are noisy ...
    rot, trans = _err(ours.T_scope_cam, theirs)
    assert rot < 1e-8 and trans < 1e-7  # ... and the two implementations agree far below the noise


def _opencv_tsai(A, C):
    R, t = cv2.calibrateHandEye(
        [a[:3, :3] for a in A],
        [a[:3, 3:4] for a in A],
        [c[:3, :3] for c in C],
        [c[:3, 3:4] for c in C],
        method=cv2.CALIB_HAND_EYE_TSAI,
    )
    return se3.from_R_t(R, t.ravel())


_OPENCV_SKIPS_PAIRS = tuple(int(v) for v in cv2.__version__.split(".")[:2]) >= (4, 10)


def test_tsai_agrees_with_opencv():
    # exactly on consistent data; on noisy data OpenCV >= 4.10 (PR opencv/opencv#24897) drops the
    # pairs outside 17-116 deg before Tsai's Eq. 12, endolab those beyond 175 deg, so only closely
    s = static_scene(np.random.default_rng(13), 15, max_roll_deg=30.0)
    for A, C, tol in ((s.A, s.C, 1e-9), (s.A_meas, s.C_meas, None)):
        ours = solve_hand_eye(A, C, method="tsai").T_scope_cam
        diff = _err(ours, _opencv_tsai(A, C))
        if tol is not None:
            assert max(diff) < tol
        else:
            noise = _err(ours, s.X)
            assert diff[0] < 0.1 * noise[0] and diff[1] < 0.2 * noise[1]


@pytest.mark.skipif(not _OPENCV_SKIPS_PAIRS, reason="OpenCV < 4.10 uses every pair in its Tsai")
def test_tsai_with_opencvs_pair_window_is_opencvs_tsai():
    # OpenCV skips pairs whose |2 sin(theta/2)| of either motion is outside [0.3, 1.7]
    s = static_scene(np.random.default_rng(15), 25)  # free roll: many pairs beyond 116 deg
    lo, hi = np.degrees(2 * np.arcsin(0.15)), np.degrees(2 * np.arcsin(0.85))
    res = solve_hand_eye(
        s.A_meas, s.C_meas, method="tsai", min_pair_rotation_deg=lo, max_pair_rotation_deg=hi
    )
    d = res.diagnostics
    assert d.n_pairs_dropped > 0.2 * (d.n_pairs + d.n_pairs_dropped)
    noise = _err(res.T_scope_cam, s.X)
    diff = _err(res.T_scope_cam, _opencv_tsai(s.A_meas, s.C_meas))
    assert noise[0] > 1e-3 and diff[0] < 1e-8 and diff[1] < 1e-7


def _pair_angles_deg(T, i, j, left):
    P = se3.inv(T[j]) @ T[i] if left else T[j] @ se3.inv(T[i])
    return np.degrees(se3.rotation_angle_rad(P[:, :3, :3]))


def test_tsai_skips_half_turn_pairs():
    # free roll at N = 100: over a hundred pairs rotate by more than 175 deg, where the signs of the
    # tracker's and the camera's quaternions are decided by the noise (Tsai's singular point)
    rng = np.random.default_rng(41)
    err = {"kronecker": [], "tsai": [], "tsai, every pair": []}
    for _ in range(6):
        s = static_scene(rng, 100)
        d = solve_hand_eye(s.A_meas, s.C_meas, method="tsai").diagnostics
        i, j = np.triu_indices(100, 1)
        big = (_pair_angles_deg(s.A_meas, i, j, True) > 175) | (_pair_angles_deg(s.C_meas, i, j, False) > 175)
        assert d.n_pairs_above_max == d.n_pairs_dropped == big.sum() > 50
        assert d.n_pairs + d.n_pairs_dropped == len(i)
        for name, kw in (
            ("kronecker", {}),
            ("tsai", {"method": "tsai"}),
            ("tsai, every pair", {"method": "tsai", "max_pair_rotation_deg": 180.0}),
        ):
            err[name].append(_err(solve_hand_eye(s.A_meas, s.C_meas, **kw).T_scope_cam, s.X)[0])
    rms = {k: _rmse(v) for k, v in err.items()}
    assert rms["tsai"] < 1.2 * rms["kronecker"] and rms["tsai, every pair"] > 1.3 * rms["tsai"]


@pytest.mark.parametrize("dominant", ["tracker", "camera"])
def test_kronecker_translation_point_follows_the_rotation_error(dominant):
    # one sensor's rotation error only: the fitted point moves towards the marker (no lever for the
    # tracker's error) or onto the grid origin (none for the camera's), beating both fixed points
    loud, quiet = PoseNoise(np.radians(0.2), 1e-4), PoseNoise(1e-7, 1e-4)
    kw = {"tracker_noise": loud, "camera_noise": quiet}
    if dominant == "camera":
        kw = {"tracker_noise": quiet, "camera_noise": loud}
    rng = np.random.default_rng(40)
    err, lam = {"fitted": [], "camera centre": [], "grid origin": []}, []
    for _ in range(8):
        s = static_scene(rng, 20, **kw)
        sol = hp.ayc_rotation_first(s.A_meas, s.C_meas)
        lam.append(sol.translation_point)
        origin = hp.ayc_rotation_first(s.A_meas, s.C_meas, fit_point=False)
        assert origin.translation_point == 1.0 and np.allclose(origin.X[:3, :3], sol.X[:3, :3], atol=0)
        centre = _camera_centre_translation(s.A_meas, s.C_meas, sol.X[:3, :3], sol.Y[:3, :3])
        for name, t in (
            ("fitted", sol.X[:3, 3]),
            ("grid origin", origin.X[:3, 3]),
            ("camera centre", centre),
        ):
            err[name].append(np.linalg.norm(t - s.X[:3, 3]))
    rms = {k: _rmse(v) for k, v in err.items()}
    if dominant == "tracker":
        assert max(lam) < 0 and rms["fitted"] < 0.8 * min(rms["camera centre"], rms["grid origin"])
    else:
        assert np.allclose(lam, 1.0, atol=0.05) and rms["fitted"] < 1.02 * rms["grid origin"]
        assert rms["fitted"] < 0.8 * rms["camera centre"]


def _camera_centre_translation(A, C, RX, RY):
    """Least squares ``R_Ai t_X - t_Y = -t_Ai + R_Y p_i`` at the camera centres ``p_i = -R_Ci^T t_Ci``."""
    n = len(A)
    M = np.zeros((n, 3, 6))
    M[:, :, :3], M[:, :, 3:] = A[:, :3, :3], -np.eye(3)
    p = -np.einsum("nji,nj->ni", C[:, :3, :3], C[:, :3, 3])
    return np.linalg.lstsq(M.reshape(-1, 6), (-A[:, :3, 3] + p @ RY.T).ravel(), rcond=None)[0][:3]


def test_kronecker_translation_does_not_depend_on_the_unit():
    s = static_scene(np.random.default_rng(42), 15)
    A_m, C_m = s.A_meas.copy(), s.C_meas.copy()  # the same poses in metres
    A_m[:, :3, 3] *= 1e-3
    C_m[:, :3, 3] *= 1e-3
    mm, m = hp.ayc_rotation_first(s.A_meas, s.C_meas), hp.ayc_rotation_first(A_m, C_m)
    assert abs(mm.translation_point - m.translation_point) < 1e-9
    assert np.allclose(m.X[:3, 3] * 1e3, mm.X[:3, 3], atol=1e-9) and np.allclose(m.X[:3, :3], mm.X[:3, :3])


def test_opencv_wrappers_translate_frames_once():
    s = static_scene(np.random.default_rng(14), 10, max_roll_deg=30.0)
    a = solve_hand_eye(s.A_meas, s.C_meas, method="opencv-park").T_scope_cam
    b = solve_hand_eye(s.A_meas, s.C_meas, method="park").T_scope_cam
    assert max(_err(a, b)) < 1e-8


# --------------------------------------------------------------------------------------------------
# noise: error bands that shrink with N, ML at the Cramér-Rao bound


def test_errors_shrink_with_the_number_of_poses():
    rng = np.random.default_rng(15)
    out = {}
    for n in (8, 32):
        ml_r, cf_t, bnd = [], [], []
        for _ in range(10):
            s = static_scene(rng, n)
            res = solve_hand_eye(s.A_meas, s.C_meas, tracker_noise=TRACKER_NOISE, camera_noise=CAMERA_NOISE)
            ml_r.append(_err(res.T_scope_cam, s.X)[0])
            cf_t.append(_err(solve_hand_eye(s.A_meas, s.C_meas).T_scope_cam, s.X)[1])
            bnd.append(
                hand_eye_bound(
                    s.A, s.X, s.Y, tracker_noise=TRACKER_NOISE, camera_noise=CAMERA_NOISE
                ).X_rot_rmse_deg
            )
        out[n] = (_rmse(ml_r), _rmse(cf_t), _rmse(bnd))
        assert 0.5 < out[n][0] / out[n][2] < 1.6  # ML within a 10-trial band around the bound
    assert out[32][0] < 0.7 * out[8][0] and out[32][1] < 0.7 * out[8][1]  # expected ratio ~0.5
    assert out[32][2] < 0.7 * out[8][2]


@pytest.mark.parametrize("inputs", ["poses", "corners"])
def test_ml_rmse_matches_the_bound_within_monte_carlo_error(inputs):
    rng = np.random.default_rng(16)
    s0 = static_scene(rng, 15)
    kw0 = {"camera_noise": CAMERA_NOISE} if inputs == "poses" else {"corners": s0.corners}
    bound = hand_eye_bound(s0.A, s0.X, s0.Y, tracker_noise=TRACKER_NOISE, **kw0)
    e2_rot, e2_trans = [], []
    for _ in range(40):
        s = redraw(rng, s0)
        kw = {"camera_noise": CAMERA_NOISE} if inputs == "poses" else {"corners": s.corners}
        r, t = _err(solve_hand_eye(s.A_meas, s.C_meas, tracker_noise=TRACKER_NOISE, **kw).T_scope_cam, s.X)
        e2_rot.append(r**2)
        e2_trans.append(t**2)
    for e2, b in ((np.array(e2_rot), bound.X_rot_rmse_deg), (np.array(e2_trans), bound.X_trans_rmse_mm)):
        ratio = np.sqrt(e2.mean()) / b
        se = e2.std(ddof=1) / np.sqrt(len(e2)) / (2 * e2.mean())  # standard error of the RMSE, relative
        assert abs(ratio - 1.0) < 3 * se + 0.05, (ratio, se)


def test_predicted_covariance_matches_the_bound_at_the_estimate():
    s = static_scene(np.random.default_rng(17), 20)
    res = solve_hand_eye(s.A_meas, s.C_meas, tracker_noise=TRACKER_NOISE, corners=s.corners)
    at_estimate = hand_eye_bound(
        s.A_meas, res.T_scope_cam, res.T_tracker_grid, tracker_noise=TRACKER_NOISE, corners=s.corners
    )
    # the ML linearises at its estimate of the true tracker poses, the bound at the measured ones
    std_ml, std_b = np.sqrt(np.diag(res.diagnostics.covariance)), np.sqrt(np.diag(at_estimate.covariance))
    np.testing.assert_allclose(std_ml, std_b, rtol=0.02)
    corr = res.diagnostics.covariance / np.outer(std_ml, std_ml) - at_estimate.covariance / np.outer(
        std_b, std_b
    )
    assert np.abs(corr).max() < 0.02
    at_truth = hand_eye_bound(s.A, s.X, s.Y, tracker_noise=TRACKER_NOISE, corners=s.corners)
    assert res.diagnostics.rot_std_deg == pytest.approx(at_truth.X_rot_rmse_deg, rel=0.05)
    assert res.diagnostics.trans_std_mm == pytest.approx(at_truth.X_trans_rmse_mm, rel=0.05)
    ml = res.diagnostics.ml
    assert abs(ml.cost - ml.dof) < 5 * np.sqrt(2 * ml.dof)  # the noise model fits: chi2 ~ dof
    assert ml.reproj_rms_px == pytest.approx(0.3 * np.sqrt(2), rel=0.15)


def test_closed_form_also_reports_a_predicted_covariance_and_chi2():
    s = static_scene(np.random.default_rng(18), 12)
    res = solve_hand_eye(
        s.A_meas, s.C_meas, tracker_noise=TRACKER_NOISE, camera_noise=CAMERA_NOISE, refine=False
    )
    assert not res.refined and res.diagnostics.covariance.shape == (12, 12)
    assert res.diagnostics.chi2.shape == (12,) and not res.diagnostics.outlier_flags.any()


def test_full_covariance_noise_model_equals_isotropic_one():
    s = static_scene(np.random.default_rng(19), 10)
    full = PoseNoise(covariance=TRACKER_NOISE.covariance)
    a = solve_hand_eye(s.A_meas, s.C_meas, tracker_noise=TRACKER_NOISE, camera_noise=CAMERA_NOISE)
    b = solve_hand_eye(s.A_meas, s.C_meas, tracker_noise=full, camera_noise=CAMERA_NOISE)
    assert max(_err(a.T_scope_cam, b.T_scope_cam)) < 1e-9


def test_corners_of_partial_views_are_accepted():
    rng = np.random.default_rng(20)
    s = static_scene(rng, 10, noise=False)
    P = [GRID[: 20 + 2 * i] for i in range(10)]  # each view sees a different part of the pattern
    U = [project_points(se3.transform_points(C, p), CAMERA) for C, p in zip(s.C, P, strict=True)]
    obs = CornerObservations(P, U, CAMERA, 0.3)
    assert list(obs.counts) == [20 + 2 * i for i in range(10)]
    res = solve_hand_eye(s.A, None, tracker_noise=TRACKER_NOISE, corners=obs)
    assert max(_err(res.T_scope_cam, s.X)) < 1e-9


# --------------------------------------------------------------------------------------------------
# robust option


def _with_outliers(rng, s, fraction):
    n = len(s.A)
    bad = np.sort(rng.choice(n, int(round(fraction * n)), replace=False))
    A = s.A_meas.copy()
    glitch = se3.from_R_t(
        se3.exp_so3(rng.normal(0, 1, (len(bad), 3)) * np.radians(4.0)), rng.normal(0, 6.0, (len(bad), 3))
    )
    A[bad] = A[bad] @ glitch  # tracker glitches: degrees and millimetres, not noise
    return A, bad


@pytest.mark.parametrize("inputs", ["poses", "corners"])
def test_robust_option_flags_the_outlier_poses(inputs):
    rng = np.random.default_rng(21)
    s = static_scene(rng, 30)
    A, bad = _with_outliers(rng, s, 0.1)
    kw = {"camera_noise": CAMERA_NOISE} if inputs == "poses" else {"corners": s.corners}
    plain = solve_hand_eye(A, s.C_meas, tracker_noise=TRACKER_NOISE, **kw)
    robust = solve_hand_eye(A, s.C_meas, tracker_noise=TRACKER_NOISE, robust=True, rng=rng, **kw)
    bound = hand_eye_bound(s.A, s.X, s.Y, tracker_noise=TRACKER_NOISE, **kw)
    assert list(np.flatnonzero(robust.diagnostics.outlier_flags)) == list(bad)
    assert list(np.flatnonzero(plain.diagnostics.outlier_flags)) != []  # flagged, though not removed
    assert robust.diagnostics.robust and robust.diagnostics.ransac_hypotheses >= 1
    rot, trans = _err(robust.T_scope_cam, s.X)
    assert rot < 4 * bound.X_rot_rmse_deg and trans < 4 * bound.X_trans_rmse_mm
    assert _err(plain.T_scope_cam, s.X)[1] > 2 * trans


def test_robust_option_keeps_every_pose_of_clean_data():
    rng = np.random.default_rng(22)
    s = static_scene(rng, 20, noise=False)
    res = solve_hand_eye(
        s.A, s.C, tracker_noise=TRACKER_NOISE, camera_noise=CAMERA_NOISE, robust=True, rng=rng
    )
    assert not res.diagnostics.outlier_flags.any() and max(_err(res.T_scope_cam, s.X)) < 1e-9


# --------------------------------------------------------------------------------------------------
# diagnostics and internals


def test_motion_diversity_measures_the_axis_spread():
    def poses(axes_angles):
        return se3.from_R_t(
            np.stack([se3.exp_so3(np.multiply(a, ang)) for a, ang in axes_angles]),
            np.zeros((len(axes_angles), 3)),
        )

    two_axes = poses([([1, 0, 0], 0.0), ([1, 0, 0], 0.5), ([0, 1, 0], 0.5)])
    max_deg, spread = motion_diversity(two_axes)
    assert max_deg == pytest.approx(
        np.degrees(se3.rotation_angle_rad(two_axes[1, :3, :3].T @ two_axes[2, :3, :3]))
    )
    assert 45 < spread < 90
    one_axis = poses([([0, 0, 1], a) for a in (0.0, 0.3, 0.7, 1.1)])
    assert motion_diversity(one_axis)[1] == pytest.approx(0.0, abs=1e-6)


def test_per_pose_residuals_are_zero_for_consistent_data():
    s = static_scene(np.random.default_rng(23), 8, noise=False)
    d = solve_hand_eye(s.A, s.C).diagnostics
    assert d.rot_residual_deg.max() < 1e-9 and d.trans_residual_mm.max() < 1e-8
    assert d.n_poses == 8 and d.pair_selection == "absolute" and d.n_pairs == 28
    assert 0 < d.rotation_gap <= 1 and 1 <= d.translation_condition < 1e3 and d.axis_spread_deg > 10


def test_analytic_jacobians_match_finite_differences():
    rng = np.random.default_rng(24)
    for board in (False, True):
        from test_handeye_sim import board_scene

        s = board_scene(rng, 5) if board else static_scene(rng, 5)
        W = TRACKER_NOISE.sqrt_information(5)
        cam = hm.PoseCamera(s.C_meas, CAMERA_NOISE.sqrt_information(5))
        prob = hm.HandEyeProblem(s.A_meas, W, s.B_meas, W if board else None, cam)
        loc = rng.normal(0, 0.01, (5, prob.nl))
        X = hm.boxplus(s.X, rng.normal(0, 0.01, 6))
        C0 = prob.predict(X, s.Y, loc)
        Dg, Dl = hm.chain_jacobians(prob, X, s.Y, loc, C0)
        h = 1e-5  # central differences: truncation error O(h^2 |t|)
        for k in range(12):
            xi = np.zeros(6)
            xi[k % 6] = h
            if k < 6:
                Cp, Cm = (
                    prob.predict(hm.boxplus(X, xi), s.Y, loc),
                    prob.predict(hm.boxplus(X, -xi), s.Y, loc),
                )
            else:
                Cp, Cm = (
                    prob.predict(X, hm.boxplus(s.Y, xi), loc),
                    prob.predict(X, hm.boxplus(s.Y, -xi), loc),
                )
            num = (hm.boxminus(Cp, C0) - hm.boxminus(Cm, C0)) / (2 * h)
            np.testing.assert_allclose(num, Dg[:, :, k], atol=1e-6)
        for k in range(prob.nl):
            lp, lm = loc.copy(), loc.copy()
            lp[:, k] += h
            lm[:, k] -= h
            num = (hm.boxminus(prob.predict(X, s.Y, lp), C0) - hm.boxminus(prob.predict(X, s.Y, lm), C0)) / (
                2 * h
            )
            np.testing.assert_allclose(num, Dl[:, :, k], atol=1e-6)


def test_result_is_frozen():
    s = static_scene(np.random.default_rng(25), 6, noise=False)
    res = solve_hand_eye(s.A, s.C)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.T_scope_cam = np.eye(4)


# --------------------------------------------------------------------------------------------------
# contracts: every documented input error


@pytest.fixture(scope="module")
def clean():
    return static_scene(np.random.default_rng(26), 6, noise=False)


def test_too_few_poses(clean):
    with pytest.raises(InputError, match="at least 3 poses"):
        solve_hand_eye(clean.A[:2], clean.C[:2])


def test_pure_translations_are_rejected(clean):
    A = clean.A.copy()
    A[:, :3, :3] = A[0, :3, :3]
    C = se3.inv(clean.X) @ se3.inv(A) @ clean.Y  # consistent, but the scope only translates
    with pytest.raises(DegenerateInputError, match="translations only"):
        solve_hand_eye(A, C)


def test_rotations_about_one_axis_are_rejected():
    s = static_scene(np.random.default_rng(27), 8, roll_only=True)
    with pytest.raises(
        DegenerateInputError, match=r"axis spread \d+\.\d+ deg.*rotate the endoscope about a second axis"
    ):
        solve_hand_eye(s.A_meas, s.C_meas)


def test_nan_is_rejected(clean):
    A = clean.A.copy()
    A[2, 0, 3] = np.nan
    with pytest.raises(InputError, match="T_tracker_scope contains 1 NaN"):
        solve_hand_eye(A, clean.C)


def test_mismatched_lengths_are_rejected(clean):
    with pytest.raises(InputError, match="same number of entries"):
        solve_hand_eye(clean.A, clean.C[:5])


def test_non_rigid_matrices_are_rejected(clean):
    C = clean.C.copy()
    C[1, :3, :3] *= 1.01
    with pytest.raises(InputError, match=r"T_cam_grid\[\.\.\., :3, :3\] is not a rotation \(entry 1 of 6\)"):
        solve_hand_eye(clean.A, C)
    with pytest.raises(InputError, match="must be a stack"):
        solve_hand_eye(clean.A[0], clean.C[0])


def test_bad_options_are_rejected(clean):
    with pytest.raises(InputError, match="method must be one of"):
        solve_hand_eye(clean.A, clean.C, method="horaud")
    with pytest.raises(InputError, match="pairs must be one of"):
        solve_hand_eye(clean.A, clean.C, method="tsai", pairs="best")
    with pytest.raises(InputError, match="refine=True needs a noise model"):
        solve_hand_eye(clean.A, clean.C, refine=True)
    with pytest.raises(InputError, match="robust=True needs a noise model"):
        solve_hand_eye(clean.A, clean.C, robust=True, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="numpy.random.Generator"):
        solve_hand_eye(clean.A, clean.C, tracker_noise=TRACKER_NOISE, camera_noise=CAMERA_NOISE, robust=True)
    with pytest.raises(InputError, match="outlier_alpha"):
        solve_hand_eye(
            clean.A, clean.C, tracker_noise=TRACKER_NOISE, camera_noise=CAMERA_NOISE, outlier_alpha=0.7
        )
    with pytest.raises(InputError, match="pass T_cam_grid"):
        solve_hand_eye(clean.A, None)
    with pytest.raises(InputError, match="tracker_noise must be a PoseNoise"):
        solve_hand_eye(clean.A, clean.C, tracker_noise=0.1)
    with pytest.raises(InputError, match=r"only \d motion pair"):
        solve_hand_eye(
            clean.A[:3], clean.C[:3], method="park", min_pair_rotation_deg=179.0, max_pair_rotation_deg=180.0
        )
    with pytest.raises(InputError, match="must be below max_pair_rotation_deg"):
        solve_hand_eye(clean.A, clean.C, method="tsai", min_pair_rotation_deg=179.0)
    with pytest.raises(InputError, match="max_pair_rotation_deg must be a finite number"):
        solve_hand_eye(clean.A, clean.C, method="tsai", max_pair_rotation_deg=float("nan"))


def test_unconverged_refinement_raises():
    s = static_scene(np.random.default_rng(28), 10)
    from endolab.errors import ConvergenceError

    with pytest.raises(ConvergenceError, match="did not converge in 1 iterations"):
        solve_hand_eye(
            s.A_meas, s.C_meas, tracker_noise=TRACKER_NOISE, camera_noise=CAMERA_NOISE, max_iterations=1
        )


def test_noise_and_corner_contracts(clean):
    with pytest.raises(InputError, match="either rot_sigma_rad and trans_sigma_mm, or covariance"):
        PoseNoise()
    with pytest.raises(InputError, match="rot_sigma_rad must be finite and > 0"):
        PoseNoise(-1.0, 0.1)
    with pytest.raises(InputError, match="symmetric positive definite"):
        PoseNoise(covariance=-np.eye(6))
    uv = [project_points(se3.transform_points(C, GRID), CAMERA) for C in clean.C]
    with pytest.raises(InputError, match="CameraModel"):
        CornerObservations(GRID, uv, CAMERA.K, 0.3)
    with pytest.raises(InputError, match="view 0: object_points has 48 points but image_points has 10"):
        CornerObservations(GRID, [uv[0][:10]] + uv[1:], CAMERA, 0.3)
    with pytest.raises(InputError, match="at least 4"):
        CornerObservations(GRID[:3], [u[:3] for u in uv], CAMERA, 0.3)
    with pytest.raises(InputError, match="pixel_sigma_px"):
        CornerObservations(GRID, uv, CAMERA, 0.0)
    with pytest.raises(InputError, match="same number of entries"):
        solve_hand_eye(
            clean.A,
            clean.C,
            tracker_noise=TRACKER_NOISE,
            corners=noisy_corners(np.random.default_rng(0), clean.C[:5]),
        )
