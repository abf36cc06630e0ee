"""Noise models of tracked poses (``endolab.solvers.noise_models``, ``endolab.sim.tracker_noise``)
against the simulator's trackers.

* every form of ``PoseNoise`` gives per-pose covariances; a function of the pose is evaluated at the
  poses, and misuse is refused with messages that say what to pass;
* the rigid-fit propagation is the covariance of the simulator's own refitted tool: isotropic sphere
  noise (``from_marker_noise``) and the depth-dependent jitter (``tracker_pose_noise``), both measured
  by Monte Carlo through ``OpticalTracker.measure``;
* the 95 % conversion is the chi distribution's (scipy), the data-sheet presets use the specs' figures;
* the systematic field's kernel is the covariance of the simulator's random Fourier features over
  worlds; the pose-level field model against simulated devices (slow).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from endolab import se3
from endolab.errors import InputError
from endolab.sim import trackers as sim_trackers
from endolab.sim.tracker_noise import datasheet_pose_noise, systematic_field, tracker_pose_noise
from endolab.sim.trackers import (
    AURORA_PLANAR_CUBE,
    AURORA_TABLETOP,
    GENERIC_SCOPE_TOOL,
    POLARIS_SPECTRA,
    POLARIS_VEGA,
    OpticalTracker,
)
from endolab.solvers.noise_models import CHI3_95, PoseNoise, SystematicField, sigma_from_ci95

TOOL = GENERIC_SCOPE_TOOL
POSE = se3.from_R_t(se3.exp_so3([0.2, -0.1, 0.3]), [80.0, -40.0, -1700.0])


def _pose_errors(tracker: OpticalTracker, T: np.ndarray, m: int) -> np.ndarray:
    """``(w, rho)`` (m, 6) of ``m`` measurements of the tool at ``T``."""
    meas = tracker.measure(TOOL, np.repeat(T[None], m, axis=0)).T_tracker_tool
    return np.c_[se3.log_so3(T[:3, :3].T @ meas[:, :3, :3]), meas[:, :3, 3] - T[:3, 3]]


def _whitened(emp: np.ndarray, model: np.ndarray) -> np.ndarray:
    L = np.linalg.cholesky(model)
    return np.linalg.solve(L, np.linalg.solve(L, emp).T)


def test_every_form_gives_per_pose_covariances():
    T = np.stack([POSE, POSE @ se3.from_R_t(se3.exp_so3([0.0, 0.4, 0.0]), [0.0, 50.0, 0.0])])
    iso = PoseNoise(0.002, 0.1)
    assert iso.is_isotropic and iso.covariances(n=2).shape == (2, 6, 6)
    S = np.diag([1e-6] * 3 + [0.01] * 3)
    per_pose = PoseNoise(covariance=np.stack([S, 2 * S]))
    np.testing.assert_array_equal(per_pose.covariances(T)[1], 2 * S)
    fn = PoseNoise(covariance=lambda Ti: S * (1.0 + abs(Ti[2, 3]) / 1000.0))
    assert fn.is_function and not fn.is_isotropic
    np.testing.assert_allclose(fn.covariances(T)[0], S * 2.7)
    W = fn.sqrt_information(2, T)
    np.testing.assert_allclose(np.swapaxes(W, 1, 2) @ W, np.linalg.inv(fn.covariances(T)), rtol=1e-10)
    stacked = PoseNoise(covariance=lambda Ts: np.broadcast_to(S, (len(Ts), 6, 6)), stacked=True)
    np.testing.assert_array_equal(stacked.covariances(T), np.broadcast_to(S, (2, 6, 6)))


def test_misuse_is_refused_with_what_to_pass():
    fn = PoseNoise(covariance=lambda Ti: np.eye(6))
    with pytest.raises(InputError, match="pass the poses"):
        fn.covariances(n=3)
    with pytest.raises(InputError, match="symmetric positive definite"):
        PoseNoise(covariance=lambda Ti: -np.eye(6)).covariances(POSE[None])
    with pytest.raises(InputError, match=r"shape"):
        PoseNoise(covariance=lambda Ti: np.eye(3)).covariances(POSE[None])
    with pytest.raises(InputError, match="stacked=True"):
        PoseNoise(covariance=np.eye(6), stacked=True)
    with pytest.raises(InputError, match="holds 2 covariances for 3 poses"):
        PoseNoise(covariance=np.stack([np.eye(6)] * 2)).covariances(n=3)
    with pytest.raises(InputError, match="95 %"):
        datasheet_pose_noise(AURORA_TABLETOP, statistic="ci95")
    with pytest.raises(InputError, match="ToolGeometry"):
        tracker_pose_noise(POLARIS_SPECTRA)


def test_marker_noise_is_the_simulated_refit_of_isotropic_spheres():
    sigma = 0.15
    iso = dataclasses.replace(
        POLARIS_SPECTRA,
        accuracy_rms_mm=0.0,
        jitter_rms_mm=sigma * np.sqrt(3.0),  # per axis sigma along and across the ray
        depth_to_lateral_ratio=1.0,
        lateral_growth_exponent=0.0,
        depth_growth_exponent=0.0,
    )
    xi = _pose_errors(OpticalTracker(iso, rng=np.random.default_rng(1)), POSE, 3000)
    model = PoseNoise.from_marker_noise(TOOL.p_tool_markers, sigma).covariances(POSE[None])[0]
    assert np.abs(_whitened(np.cov(xi.T), model) - np.eye(6)).max() < 0.12  # sampling sd ~0.026


def test_jitter_model_is_the_simulated_trackers_covariance():
    tracker = OpticalTracker(
        dataclasses.replace(POLARIS_SPECTRA, accuracy_rms_mm=0.0), rng=np.random.default_rng(3)
    )
    xi = _pose_errors(tracker, POSE, 3000)
    model = tracker_pose_noise(POLARIS_SPECTRA, TOOL, systematic=False).covariances(POSE[None])[0]
    assert np.abs(_whitened(np.cov(xi.T), model) - np.eye(6)).max() < 0.12
    assert model[5, 5] > 4 * model[3, 3]  # 1.7 m down the viewing axis: depth dominates


def test_ci95_conversion_is_the_chi_distributions():
    assert CHI3_95 == pytest.approx(stats.chi.ppf(0.95, 3), rel=1e-12)
    e = np.random.default_rng(4).normal(0.0, 0.2, (200_000, 3))
    assert sigma_from_ci95(np.quantile(np.linalg.norm(e, axis=1), 0.95)) == pytest.approx(0.2, rel=0.01)


def test_datasheet_presets_use_the_specs_figures():
    rms = datasheet_pose_noise(POLARIS_VEGA, TOOL).covariances(POSE[None])[0]
    ci = datasheet_pose_noise(POLARIS_VEGA, TOOL, statistic="ci95").covariances(POSE[None])[0]
    ref = PoseNoise.from_marker_noise(TOOL.p_tool_markers, 1.0).covariances(POSE[None])[0]
    tight = dict(rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(rms, ref * POLARIS_VEGA.accuracy_rms_mm**2 / 3, **tight)
    np.testing.assert_allclose(ci, ref * (POLARIS_VEGA.accuracy_ci95_mm / CHI3_95) ** 2, **tight)
    em = datasheet_pose_noise(AURORA_PLANAR_CUBE)
    assert em.trans_sigma_mm == pytest.approx(AURORA_PLANAR_CUBE.accuracy_pos_rms_mm / np.sqrt(3))
    assert em.rot_sigma_rad == pytest.approx(np.radians(AURORA_PLANAR_CUBE.accuracy_rot_rms_deg) / np.sqrt(3))


def test_field_kernel_is_the_covariance_of_the_simulators_fourier_features():
    ell = 300.0
    p = np.array([[0.0, 0.0, -1500.0], [120.0, 0.0, -1500.0], [0.0, 250.0, -1300.0]])
    f = np.array([sim_trackers._SmoothField(np.random.default_rng([9, k]), ell)(p) for k in range(4000)])
    for j in (1, 2):
        emp = np.einsum("wa,wb->ab", f[:, 0], f[:, j]) / len(f)
        k = np.exp(-0.5 * np.sum((p[0] - p[j]) ** 2) / ell**2)
        assert np.abs(emp - k * np.eye(3)).max() < 0.08  # sampling sd ~0.016 per entry
    field = SystematicField.at_origin(1.0, ell)
    T = se3.from_R_t(np.broadcast_to(np.eye(3), (3, 3, 3)), p)
    C = field.covariance(T).reshape(3, 6, 3, 6)
    np.testing.assert_allclose(C[0, 3:, 1, 3:], np.exp(-0.5 * 120.0**2 / ell**2) * np.eye(3), atol=1e-12)
    np.testing.assert_allclose(field.marginal(T), C[np.arange(3), :, np.arange(3), :], atol=1e-12)
    assert not np.any(field.covariance(T, between_poses_only=True).reshape(3, 6, 3, 6)[1, :, 1])


@pytest.mark.slow
def test_systematic_field_model_against_simulated_devices():
    """Over 150 devices the pose errors' covariance between two poses 150 mm apart matches the model.

    The simulator scales each device's field to the exact volumetric RMS, which makes the field's
    second moments differ from a Gaussian process's by ~5-10 % (measured); the tolerance allows it.
    """
    T = np.stack([POSE, se3.from_R_t(POSE[:3, :3], POSE[:3, 3] + [150.0, 0.0, 0.0])])
    xi = []
    for k in range(150):
        s = OpticalTracker(POLARIS_SPECTRA, rng=np.random.default_rng([11, k])).measure(TOOL, T)
        e = np.c_[
            se3.log_so3(np.swapaxes(T[:, :3, :3], 1, 2) @ s.T_tracker_tool[:, :3, :3]),
            s.T_tracker_tool[:, :3, 3] - T[:, :3, 3],
        ]
        xi.append(e.ravel())
    emp = np.cov(np.array(xi).T, bias=True)
    model = systematic_field(POLARIS_SPECTRA, TOOL).covariance(T)
    jitter = tracker_pose_noise(POLARIS_SPECTRA, TOOL, systematic=False).covariances(T)
    model[:6, :6] += jitter[0]
    model[6:, 6:] += jitter[1]
    for a, b in ((slice(3, 6), slice(9, 12)), (slice(3, 6), slice(3, 6))):  # cross and own translation
        assert np.trace(emp[a, b]) == pytest.approx(np.trace(model[a, b]), rel=0.3)
