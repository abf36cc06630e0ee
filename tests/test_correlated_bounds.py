"""Bounds under a systematic tracker error shared by nearby poses (``correlated=SystematicField``).

Monte Carlo with the correlated Gaussian model itself: the pose errors of all poses are drawn jointly
from ``blockdiag(white) + field covariance`` and the ML solvers, which weight each pose by its own
(marginal) covariance, are run on them. The empirical covariance of their estimates matches the
sandwich covariance (``estimator="independent"``) within sampling error and not the bound that treats
the poses as independent; the CRLB of the correlated model (``estimator="correlated"``) lies below the
sandwich; a solver given other weights than the true ones is matched by ``weighting=``; a model whose
per-pose noise leaves out the field's own share is refused.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.bench_handeye import _truth
from endolab import se3
from endolab.errors import DegenerateInputError, InputError
from endolab.sim.synthetic.points import invariant_point_scene, pivot_poses
from endolab.solvers import PoseNoise, solve_hand_eye, solve_invariant_point, solve_pivot
from endolab.solvers.bounds import hand_eye_bound
from endolab.solvers.bounds_points import crlb_invariant_point, crlb_pivot
from endolab.solvers.noise_models import SystematicField

TIP = np.array([1.0, -2.0, 200.0])
WHITE = PoseNoise(covariance=np.diag([np.radians(0.03) ** 2] * 3 + [0.05**2, 0.05**2, 0.15**2]))


def _joint_sampler(T: np.ndarray, field: SystematicField):
    """A function ``rng -> T (+) xi``, ``xi`` drawn jointly: white per pose plus the field's covariance."""
    n = len(T)
    cov = field.covariance(T)
    for i, S in enumerate(WHITE.covariances(T)):
        cov[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] += S
    L = np.linalg.cholesky(cov)

    def draw(rng: np.random.Generator) -> np.ndarray:
        xi = (L @ rng.standard_normal(6 * n)).reshape(n, 6)
        return se3.from_R_t(T[:, :3, :3] @ se3.exp_so3(xi[:, :3]), T[:, :3, 3] + xi[:, 3:])

    return draw


def _whitened_gap(est: np.ndarray, cov: np.ndarray) -> float:
    """Largest entry of ``L^-1 C_emp L^-T - I`` (``cov = L L^T``)."""
    L = np.linalg.cholesky(cov)
    W = np.linalg.solve(L, (est - est.mean(0)).T)
    return float(np.abs(W @ W.T / len(est) - np.eye(len(cov))).max())


def _lower(a: np.ndarray, b: np.ndarray) -> bool:
    """``a <= b`` in the positive semi-definite order (to rounding)."""
    return bool(np.linalg.eigvalsh(b - a)[0] > -1e-9 * np.abs(b).max())


def test_pivot_sandwich_matches_monte_carlo_under_a_shared_field():
    rng = np.random.default_rng(1)
    _, T = pivot_poses(rng, 25, p_tool_tip=TIP, p_tracker_pivot=[10.0, 20.0, -1500.0])
    field = SystematicField.at_origin(0.3, 250.0, rot_amplitude_rad=np.radians(0.02))
    marginal, draw = field.with_white(WHITE), _joint_sampler(T, field)
    est = []
    for _ in range(400):
        r = solve_pivot(draw(rng), tracker_noise=marginal)
        est.append(np.r_[r.p_tool_tip, r.p_tracker_pivot])
    est = np.array(est)
    sandwich = crlb_pivot(T, TIP, tracker_noise=marginal, correlated=field)
    white = crlb_pivot(T, TIP, tracker_noise=marginal)
    floor = crlb_pivot(T, TIP, tracker_noise=marginal, correlated=field, estimator="correlated")
    assert sandwich.kind == "sandwich" and white.kind == "crlb" and floor.kind == "crlb-correlated"
    assert _whitened_gap(est, sandwich.covariance) < 0.3  # 400 trials: sampling sd 0.05-0.07
    assert _whitened_gap(est, white.covariance) > 1.0  # the shared shift moves the pivot, not the tip
    assert _lower(floor.covariance, sandwich.covariance)


def test_invariant_point_sandwich_matches_monte_carlo_under_a_shared_field():
    rng = np.random.default_rng(2)
    s = invariant_point_scene(rng, 25, cov=np.eye(3) * 1e-30)
    T, X, q = s.T_tracker_scope, s.T_scope_cam, s.p_tracker_point
    field = SystematicField.at_origin(0.25, 200.0, rot_amplitude_rad=np.radians(0.03))
    marginal, draw = field.with_white(WHITE), _joint_sampler(T, field)
    Cp = np.diag([0.03**2, 0.03**2, 0.15**2])
    est = []
    for _ in range(300):
        p = s.p_cam_point_true + rng.multivariate_normal(np.zeros(3), Cp, len(T))
        r = solve_invariant_point(draw(rng), p, cov_cam_point=Cp, tracker_noise=marginal)
        est.append(
            np.r_[se3.log_so3(r.T_scope_cam[:3, :3] @ X[:3, :3].T), r.T_scope_cam[:3, 3], r.p_tracker_point]
        )
    est = np.array(est)
    kw = dict(cov_cam_point=Cp, tracker_noise=marginal)
    sandwich = crlb_invariant_point(T, X, q, **kw, correlated=field)
    assert _whitened_gap(est, sandwich.covariance) < 0.35  # 300 trials: sd 0.06-0.08
    assert _whitened_gap(est, crlb_invariant_point(T, X, q, **kw).covariance) > 0.7
    assert _lower(
        crlb_invariant_point(T, X, q, **kw, correlated=field, estimator="correlated").covariance,
        sandwich.covariance,
    )


@pytest.fixture(scope="module")
def hand_eye_mc():
    """A static-pattern hand-eye problem (N = 12) and 200 ML estimates (of each weighting) under a shared
    field."""
    rng = np.random.default_rng(3)
    tr = _truth(rng, 12, False)
    field = SystematicField.at_origin(0.5, 300.0, rot_amplitude_rad=np.radians(0.02))
    cam = PoseNoise(covariance=np.diag([np.radians(0.05) ** 2] * 3 + [0.03**2, 0.03**2, 0.1**2]))
    C_cov = np.broadcast_to(cam.covariance, (12, 6, 6))
    # a solver given other weights than the true covariances: the tracker's rotation trusted 30 times less
    weights = PoseNoise(np.radians(0.2), 0.3)
    est, draw = {"marginal": [], "other": []}, _joint_sampler(tr["A"], field)
    for _ in range(200):
        A = draw(rng)
        xi = (np.linalg.cholesky(C_cov) @ rng.standard_normal((12, 6, 1)))[..., 0]
        C = se3.from_R_t(tr["C"][:, :3, :3] @ se3.exp_so3(xi[:, :3]), tr["C"][:, :3, 3] + xi[:, 3:])
        for key, noise in (("marginal", field.with_white(WHITE)), ("other", weights)):
            X = solve_hand_eye(A, C, tracker_noise=noise, camera_noise=cam).T_scope_cam
            est[key].append(np.r_[se3.log_so3(tr["X"][:3, :3].T @ X[:3, :3]), X[:3, 3] - tr["X"][:3, 3]])
    return tr, field, cam, weights, {k: np.array(v) for k, v in est.items()}


def test_hand_eye_sandwich_matches_monte_carlo_under_a_shared_field(hand_eye_mc):
    tr, field, cam, _, est = hand_eye_mc
    kw = dict(tracker_noise=field.with_white(WHITE), camera_noise=cam)
    sandwich = hand_eye_bound(tr["A"], tr["X"], tr["Y"], **kw, correlated=field)
    white = hand_eye_bound(tr["A"], tr["X"], tr["Y"], **kw)
    floor = hand_eye_bound(tr["A"], tr["X"], tr["Y"], **kw, correlated=field, estimator="correlated")
    assert sandwich.kind == "sandwich" and floor.kind == "crlb-correlated"
    assert _whitened_gap(est["marginal"], sandwich.covariance[:6, :6]) < 0.4  # 200 trials: sd 0.07-0.1
    assert _whitened_gap(est["marginal"], white.covariance[:6, :6]) > 0.6
    assert _lower(floor.covariance, sandwich.covariance)


def test_weighting_gives_the_sandwich_of_the_solver_as_run(hand_eye_mc):
    tr, field, cam, weights, est = hand_eye_mc
    kw = dict(tracker_noise=field.with_white(WHITE), camera_noise=cam, correlated=field)
    as_run = hand_eye_bound(tr["A"], tr["X"], tr["Y"], **kw, weighting=weights)
    assert _whitened_gap(est["other"], as_run.covariance[:6, :6]) < 0.4
    default = hand_eye_bound(tr["A"], tr["X"], tr["Y"], **kw)  # weighted as tracker_noise: another solver
    assert _whitened_gap(est["other"], default.covariance[:6, :6]) > 0.7
    np.testing.assert_allclose(  # the default weighting is tracker_noise
        hand_eye_bound(tr["A"], tr["X"], tr["Y"], **kw, weighting=kw["tracker_noise"]).covariance,
        hand_eye_bound(tr["A"], tr["X"], tr["Y"], **kw).covariance,
        rtol=1e-9,
        atol=1e-15,
    )


def test_a_per_pose_noise_without_the_fields_share_is_refused():
    _, T = pivot_poses(np.random.default_rng(4), 15, p_tool_tip=TIP)
    field = SystematicField.at_origin(1.0, 300.0)  # far larger than WHITE's own noise
    with pytest.raises(DegenerateInputError, match="with_white"):
        crlb_pivot(T, TIP, tracker_noise=WHITE, correlated=field, estimator="correlated")
    with pytest.raises(InputError, match="SystematicField"):
        crlb_pivot(T, TIP, tracker_noise=WHITE, correlated=np.eye(6))
    with pytest.raises(InputError, match="estimator"):
        crlb_pivot(T, TIP, tracker_noise=WHITE, correlated=field, estimator="gls")
    with pytest.raises(InputError, match="need tracker_noise"):
        crlb_pivot(T, TIP, sigma_trans_mm=0.2, sigma_rot_rad=0.003, correlated=field)
