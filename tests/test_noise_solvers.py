"""The point solvers and bounds with a full tracker pose covariance (``tracker_noise=PoseNoise``).

* ``solve_pivot`` and ``solve_invariant_point`` with the full per-pose covariance give the estimates of
  the independent scipy maximum-likelihood anchors (``benchmarks/anchors.py``) to 1e-6 relative, on the
  anisotropic, depth-dependent noise of the anchors benchmark;
* Monte Carlo with that covariance: the empirical covariance of the estimates is the bound's
  (``crlb_pivot``, ``crlb_invariant_point`` with ``tracker_noise``) within sampling error, and the
  isotropic model's bound is not;
* the isotropic shortcuts are unchanged: ``PoseNoise(rot_sigma_rad, trans_sigma_mm)`` gives the bound of
  the sigma arguments, the defaults of ``method="weighted"`` are the documented sigmas, and a function of
  the pose equals the same covariances given per pose;
* ``ProgressiveInvariantPoint(tracker_noise=...)`` gives the batch solver's estimate on the same frames;
* contradictory options are refused.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import anchors as an
from benchmarks import bench_anchors as bench
from endolab import se3
from endolab.errors import InputError
from endolab.sim.synthetic.points import invariant_point_scene, pivot_poses
from endolab.sim.tracker_noise import tracker_pose_noise
from endolab.sim.trackers import GENERIC_4_MARKER_TOOL, POLARIS_SPECTRA
from endolab.solvers import PoseNoise, ProgressiveInvariantPoint, solve_invariant_point, solve_pivot
from endolab.solvers.bounds_points import crlb_invariant_point, crlb_pivot

TIP = np.array([1.0, -2.0, 200.0])
JITTER = tracker_pose_noise(POLARIS_SPECTRA, GENERIC_4_MARKER_TOOL, systematic=False)


def _draw(rng: np.random.Generator, T: np.ndarray, S: np.ndarray) -> np.ndarray:
    xi = (np.linalg.cholesky(S) @ rng.standard_normal((len(T), 6, 1)))[..., 0]
    return se3.from_R_t(T[:, :3, :3] @ se3.exp_so3(xi[:, :3]), T[:, :3, 3] + xi[:, 3:])


def _whitened_gap(est: np.ndarray, cov: np.ndarray) -> float:
    """Largest entry of ``L^-1 C_emp L^-T - I`` (``cov = L L^T``): 0 for a perfect match."""
    L = np.linalg.cholesky(cov)
    W = np.linalg.solve(L, (est - est.mean(0)).T)
    return float(np.abs(W @ W.T / len(est) - np.eye(len(cov))).max())


@pytest.mark.parametrize("n", [20, 100])
def test_pivot_ml_is_the_scipy_anchor(n):
    rng = np.random.default_rng(n)
    for _ in range(2):
        case = bench._pivot_case(rng, n, 0)
        ours = solve_pivot(case["T"], tracker_noise=PoseNoise(covariance=case["S"]))
        ref = an.ml_pivot(case["T"], tracker_cov=case["S"])
        assert ours.method == "weighted"
        assert np.linalg.norm(ours.p_tool_tip - ref.p_tool_tip) < 1e-6 * np.linalg.norm(ref.p_tool_tip)
        assert np.linalg.norm(ours.p_tracker_pivot - ref.p_tracker_pivot) < 1e-6 * np.linalg.norm(
            ref.p_tracker_pivot
        )


@pytest.mark.parametrize("n", [20, 100])
def test_invariant_point_ml_is_the_scipy_anchor(n):
    rng = np.random.default_rng(n + 1)
    for _ in range(2):
        c = bench._invariant_case(rng, n, 0)
        ours = solve_invariant_point(
            c["T"], c["p"], cov_cam_point=c["Cp"], tracker_noise=PoseNoise(covariance=c["SA"])
        )
        ref = an.ml_invariant_point(c["T"], c["p"], cov_cam_point=c["Cp"], tracker_cov=c["SA"])
        scale = np.linalg.norm(ref.T_scope_cam[:3, 3])
        assert se3.trans_err_mm(ours.T_scope_cam, ref.T_scope_cam) < 1e-6 * scale
        assert se3.rot_err_deg(ours.T_scope_cam, ref.T_scope_cam) < 1e-6
        assert np.linalg.norm(ours.p_tracker_point - ref.p_tracker_point) < 1e-6 * np.linalg.norm(
            ref.p_tracker_point
        )


def test_pivot_monte_carlo_matches_the_full_covariance_bound():
    rng = np.random.default_rng(5)
    _, T = pivot_poses(rng, 30, p_tool_tip=TIP, p_tracker_pivot=[10.0, 20.0, -1800.0])
    S = JITTER.covariances(T)
    est = np.array(
        [
            np.r_[r.p_tool_tip, r.p_tracker_pivot]
            for r in (solve_pivot(_draw(rng, T, S), tracker_noise=JITTER) for _ in range(500))
        ]
    )
    bound = crlb_pivot(T, TIP, tracker_noise=JITTER)
    assert _whitened_gap(est, bound.covariance) < 0.3  # 500 trials: sampling sd 0.045-0.063 per entry
    s = bench._iso_sigmas(S)  # the isotropic model with the same RMS sigmas is another covariance
    iso = crlb_pivot(T, TIP, sigma_trans_mm=s["trans"], sigma_rot_rad=s["rot"])
    assert _whitened_gap(est, iso.covariance) > 0.5


def test_invariant_point_monte_carlo_matches_the_full_covariance_bound():
    rng = np.random.default_rng(6)
    s = invariant_point_scene(rng, 30, cov=np.eye(3) * 1e-30)
    T, X, q = s.T_tracker_scope, s.T_scope_cam, s.p_tracker_point
    S = np.diag(
        [np.radians(0.08) ** 2, np.radians(0.02) ** 2, np.radians(0.05) ** 2, 0.05**2, 0.05**2, 0.3**2]
    )
    noise = PoseNoise(covariance=S)
    Cp = np.diag([0.05**2, 0.05**2, 0.3**2])
    est = []
    for _ in range(300):
        p = s.p_cam_point_true + rng.multivariate_normal(np.zeros(3), Cp, len(T))
        r = solve_invariant_point(
            _draw(rng, T, np.broadcast_to(S, (len(T), 6, 6))), p, cov_cam_point=Cp, tracker_noise=noise
        )
        est.append(
            np.r_[se3.log_so3(r.T_scope_cam[:3, :3] @ X[:3, :3].T), r.T_scope_cam[:3, 3], r.p_tracker_point]
        )
    bound = crlb_invariant_point(T, X, q, cov_cam_point=Cp, tracker_noise=noise)
    assert _whitened_gap(np.array(est), bound.covariance) < 0.35  # 300 trials: sd 0.06-0.08


def test_isotropic_shortcuts_are_unchanged():
    rng = np.random.default_rng(7)
    _, T = pivot_poses(rng, 25, sigma_trans_mm=0.2, sigma_rot_rad=0.003)
    a = crlb_pivot(T, TIP, sigma_trans_mm=0.2, sigma_rot_rad=0.003)
    b = crlb_pivot(T, TIP, tracker_noise=PoseNoise(rot_sigma_rad=0.003, trans_sigma_mm=0.2))
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-12, atol=1e-15)
    default = solve_pivot(T, "weighted")
    explicit = solve_pivot(T, "weighted", sigma_trans_mm=0.25, sigma_rot_rad=0.005)
    assert np.array_equal(default.p_tool_tip, explicit.p_tool_tip)
    assert solve_pivot(T).method == "algebraic"
    S = JITTER.covariances(T)
    fn, fixed = solve_pivot(T, tracker_noise=JITTER), solve_pivot(T, tracker_noise=PoseNoise(covariance=S))
    assert np.array_equal(fn.p_tool_tip, fixed.p_tool_tip)


def test_progressive_with_tracker_noise_is_the_batch_solver():
    rng = np.random.default_rng(8)
    s = invariant_point_scene(rng, 14)
    noise = PoseNoise(covariance=np.diag([1e-6] * 3 + [0.01, 0.01, 0.04]))
    prog = ProgressiveInvariantPoint(
        loss="linear", cov_cam_point=s.cov_cam_point, tracker_noise=noise, min_frames=6
    )
    for T, p in zip(s.T_tracker_scope, s.p_cam_point, strict=True):
        prog.add(T, p)
    T, p = prog.frames()
    last = prog.history[-2].result
    batch = solve_invariant_point(
        T,
        p,
        cov_cam_point=s.cov_cam_point,
        tracker_noise=noise,
        T_scope_cam0=last.T_scope_cam,
        p_tracker_point0=last.p_tracker_point,
    )
    assert se3.trans_err_mm(prog.result.T_scope_cam, batch.T_scope_cam) < 1e-9
    assert np.abs(prog.result.p_tracker_point - batch.p_tracker_point).max() < 1e-9


def test_contradictory_options_are_refused():
    _, T = pivot_poses(np.random.default_rng(9), 10)
    noise = PoseNoise(0.003, 0.2)
    with pytest.raises(InputError, match="not both"):
        solve_pivot(T, tracker_noise=noise, sigma_trans_mm=0.2)
    with pytest.raises(InputError, match="method='weighted' only"):
        solve_pivot(T, "ransac", tracker_noise=noise, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="tracker_noise must be a PoseNoise"):
        solve_pivot(T, tracker_noise=np.eye(6))
    with pytest.raises(InputError, match="needs tracker_noise"):
        crlb_pivot(T, TIP)
    s = invariant_point_scene(np.random.default_rng(9), 10)
    with pytest.raises(InputError, match="not both"):
        solve_invariant_point(
            s.T_tracker_scope, s.p_cam_point, tracker_noise=noise, sigma_tracker_rot_rad=0.01
        )
    with pytest.raises(InputError, match="one at a time"):
        ProgressiveInvariantPoint(tracker_noise=PoseNoise(covariance=np.stack([np.eye(6)] * 3)))
