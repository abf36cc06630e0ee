"""The reference implementations of ``benchmarks/anchors.py`` and the anchors benchmark.

* every anchor recovers the truth of a noise-free problem to 1e-9 (rad, mm): OpenCV's hand-eye and
  robot-world solvers through the stated frame mapping, the numpy Kronecker null space, and the
  scipy maximum-likelihood solvers of hand-eye, pivot and invariant point;
* the hand-eye ML's analytic tracker Jacobian is the derivative of its residual;
* on noisy data the scipy ML and endolab's ML agree to a small fraction of the Cramér-Rao bound
  (they minimise first-order equivalent likelihoods, written independently);
* the benchmark's tracker noise model (jitter propagated through the rigid fit) is the covariance of
  the simulator's own tracker measuring the tool;
* the short benchmark runs in under 10 s and fills every row; the Wilson interval.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from benchmarks import anchors as an
from benchmarks import bench_anchors as bench
from benchmarks.bench_handeye import _truth
from endolab import se3
from endolab.sim.synthetic.points import invariant_point_scene, pivot_poses
from endolab.sim.trackers import GENERIC_SCOPE_TOOL, POLARIS_SPECTRA, OpticalTracker
from endolab.solvers.bounds import hand_eye_bound
from endolab.solvers.handeye import PoseNoise, solve_hand_eye
from tests.helpers.tolerances import TOL

EXACT = 1e-9  # rad and mm
SA = np.diag([np.radians(0.05) ** 2] * 3 + [0.1**2] * 3)
SC = np.diag([np.radians(0.1) ** 2] * 3 + [0.05**2, 0.05**2, 0.2**2])


def _err(T_est, T_true):
    return np.radians(se3.rot_err_deg(T_est, T_true)), se3.trans_err_mm(T_est, T_true)


@pytest.fixture(params=[0, 1, 2])
def exact(request):
    """A noise-free static-pattern problem (N = 12): truth and the poses."""
    return _truth(np.random.default_rng(request.param), 12, False)


@pytest.mark.parametrize("method", ["TSAI", "PARK", "DANIILIDIS"])
def test_opencv_hand_eye_recovers_the_truth(exact, method):
    r = an.opencv_hand_eye(exact["A"], exact["C"], method)
    assert max(_err(r.T_scope_cam, exact["X"])) < EXACT


@pytest.mark.parametrize("method", ["SHAH", "LI"])
def test_opencv_robot_world_recovers_both_transforms(exact, method):
    r = an.opencv_robot_world(exact["A"], exact["C"], method)
    assert max(_err(r.T_scope_cam, exact["X"])) < EXACT
    rot, trans = _err(r.T_tracker_grid, exact["Y"])
    # the pattern is 1.2 m away: Li's one linear system (rotation and mm rows together) leaves its
    # position at ~1e-11 relative
    assert rot < EXACT and trans < EXACT * np.linalg.norm(exact["Y"][:3, 3])


@pytest.mark.parametrize("pairs", ["all", "consecutive"])
def test_kronecker_null_space_recovers_the_truth(exact, pairs):
    assert max(_err(an.kronecker_hand_eye(exact["A"], exact["C"], pairs).T_scope_cam, exact["X"])) < EXACT


def test_ml_hand_eye_recovers_the_truth(exact):
    r = an.ml_hand_eye(exact["A"], exact["C"], tracker_cov=SA, camera_cov=SC)
    assert max(_err(r.T_scope_cam, exact["X"])) < EXACT and max(_err(r.T_tracker_grid, exact["Y"])) < EXACT


def test_ml_point_anchors_recover_the_truth(rng):
    _, T = pivot_poses(rng, 15, sigma_trans_mm=0.0, sigma_rot_rad=0.0)
    piv = an.ml_pivot(T, tracker_cov=SA)
    assert np.abs(piv.p_tool_tip - [1.0, -2.0, 200.0]).max() < EXACT
    assert np.abs(piv.p_tracker_pivot - [10.0, 20.0, -1500.0]).max() < EXACT
    s = invariant_point_scene(rng, 15, cov=np.eye(3) * 1e-30)
    ip = an.ml_invariant_point(
        s.T_tracker_scope, s.p_cam_point_true, cov_cam_point=s.cov_cam_point, tracker_cov=SA
    )
    assert max(_err(ip.T_scope_cam, s.T_scope_cam)) < EXACT
    assert np.abs(ip.p_tracker_point - s.p_tracker_point).max() < EXACT


def test_hand_eye_tracker_jacobian_is_the_derivative_of_the_residual(exact):
    X, Y, A, C = exact["X"], exact["Y"], exact["A"], exact["C"]
    r0, G = an._he_residuals(X, Y, A, C)
    h, num = 1e-6, np.zeros_like(G)
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        plus = se3.from_R_t(A[:, :3, :3] @ se3.exp_so3(d[:3]), A[:, :3, 3] + d[3:])
        minus = se3.from_R_t(A[:, :3, :3] @ se3.exp_so3(-d[:3]), A[:, :3, 3] - d[3:])
        num[:, :, k] = (an._he_residuals(X, Y, plus, C)[0] - an._he_residuals(X, Y, minus, C)[0]) / (2 * h)
    assert np.abs(r0).max() < TOL.trans_mm  # exact data: zero residual
    assert np.abs(num - G).max() < 1e-6 * max(1.0, np.abs(G).max())


def test_scipy_ml_agrees_with_endolab_ml_to_a_fraction_of_the_bound():
    rng = np.random.default_rng(7)
    tr = _truth(rng, 30, False)
    A = bench._draw(rng, tr["A"], np.broadcast_to(SA, (30, 6, 6)))
    C = bench._draw(rng, tr["C"], np.broadcast_to(SC, (30, 6, 6)))
    noise = dict(tracker_noise=PoseNoise(covariance=SA), camera_noise=PoseNoise(covariance=SC))
    ours = solve_hand_eye(A, C, **noise).T_scope_cam
    ref = an.ml_hand_eye(A, C, tracker_cov=SA, camera_cov=SC).T_scope_cam
    b = hand_eye_bound(tr["A"], tr["X"], tr["Y"], **noise)
    assert se3.rot_err_deg(ours, ref) < 0.05 * b.X_rot_rmse_deg
    assert se3.trans_err_mm(ours, ref) < 0.05 * b.X_trans_rmse_mm


def test_tracker_noise_model_is_the_simulated_trackers_covariance():
    jitter_only = dataclasses.replace(POLARIS_SPECTRA, accuracy_rms_mm=0.0)
    tracker = OpticalTracker(jitter_only, rng=np.random.default_rng(3))
    T = se3.from_R_t(se3.exp_so3([0.2, -0.1, 0.3]), [80.0, -40.0, -1700.0])
    meas = tracker.measure(GENERIC_SCOPE_TOOL, np.repeat(T[None], 4000, axis=0)).T_tracker_tool
    xi = np.c_[se3.log_so3(T[:3, :3].T @ meas[:, :3, :3]), meas[:, :3, 3] - T[:3, 3]]  # (w, rho)
    S = bench.marker_fit_covariance(T[None], GENERIC_SCOPE_TOOL.p_tool_markers)[0]
    L = np.linalg.cholesky(S)
    white = np.linalg.solve(L, np.linalg.solve(L, np.cov(xi.T)).T)  # L^-1 S_emp L^-T ~ I
    assert np.abs(white - np.eye(6)).max() < 0.12  # 4000 samples: sampling error ~ 0.03 per entry
    assert S[5, 5] > 4 * S[3, 3]  # the tool is 1.7 m down the viewing axis: depth noise dominates


def test_short_benchmark_fills_every_row_quickly():
    t0 = time.perf_counter()
    out = bench.run(short=True)
    assert time.perf_counter() - t0 < 10.0
    rows = [r for r in out if r["problem"] != "gate"]
    n_methods = sum(len(make()) for _, make in bench.PROBLEMS.values())
    assert len(rows) == n_methods * 2  # N = 20, clean and with 2 outliers
    gates = [r for r in out if r["problem"] == "gate"]  # 3 trials, 1 timing round: reported, not judged
    assert len(gates) == 5 and all(g["met"] is None and g["note"].startswith("not judged") for g in gates)
    for r in rows:
        assert r["N"] == 20 and r["trials"] == 3 and 0.0 <= r["fail_rate"] <= 1.0 and r["crlb_trans_mm"] > 0
        assert np.isfinite(r["ms"]) == (r["outliers"] == 0)
    assert {r["outliers"] for r in rows} == {0, 2}


def test_wilson_interval_reproduces_newcombes_table():
    # Newcombe 1998, Stat. Med. 17:857, Table I, method 3 (score interval without continuity correction)
    for (k, n), (lo, hi) in {
        (81, 263): (0.2553, 0.3662),
        (15, 148): (0.0624, 0.1605),
        (0, 20): (0.0, 0.1611),
        (1, 29): (0.0061, 0.1718),
    }.items():
        assert bench.wilson_interval(k, n) == pytest.approx((lo, hi), abs=6e-5)


def _gate_errors(rng, trials, kron_scale, tsai_fail):
    """Per-trial (rot deg, trans mm) errors of the gate's methods: the anchors at unit spread, endolab's
    Kronecker scaled, endolab's Tsai failing (100 x the bound) in ``tsai_fail`` trials."""
    base = np.abs(rng.normal(0.0, 1.0, (trials, 2)))
    errs = {name: list(map(tuple, base * (1.0 + 0.2 * k))) for k, name in enumerate(bench.HAND_EYE_ANCHORS)}
    errs[bench.KRONECKER] = list(map(tuple, base * kron_scale))
    errs["cv2 TSAI"] = list(map(tuple, base))
    tsai = base.copy()
    tsai[:tsai_fail] = 100.0
    errs["endolab tsai"] = list(map(tuple, tsai))
    return errs


def test_gate_fails_a_worse_translation_a_slower_solve_and_a_tsai_failure_rate():
    rng, trials = np.random.default_rng(0), 200
    bounds = np.ones((trials, 2))
    cell = {"N": 20, "outliers": 0, "trials": trials}

    def met(kron_scale, tsai_fail, ms):
        times = {bench.KRONECKER: (ms, ms), "numpy kronecker": (1.0, 1.0)}
        rows = bench._gate_rows(cell, _gate_errors(rng, trials, kron_scale, tsai_fail), bounds, times, 15)
        return {r["method"]: r["met"] for r in rows}

    checks = ("kronecker translation", "kronecker time", "tsai failures")
    assert bench.GATE and met(1.0, 0, 0.9) == dict.fromkeys(checks, True)
    assert met(1.0 + 2 * bench.TRANSLATION_MARGIN, 0, 0.9)["kronecker translation"] is False
    assert met(1.0, 0, 1.1)["kronecker time"] is False
    assert met(1.0, 20, 0.9)["tsai failures"] is False  # 10 % against OpenCV's 0: below [6.6, 15] %
    better = _gate_errors(rng, trials, 1.0, 0)
    better["cv2 TSAI"][:20] = [(100.0, 100.0)] * 20  # OpenCV's Tsai fails in 10 %, endolab's never
    rows = bench._gate_rows(cell, better, bounds, None, 15)
    assert [r["met"] for r in rows if r["method"] == "tsai failures"] == [True]
    few = bench._gate_rows({**cell, "trials": 3}, _gate_errors(rng, 3, 2.0, 3), bounds[:3], None, 1)
    assert all(r["met"] is None for r in few)
