"""Error maps and the lever-arm sweep of endolab.sim.error_maps: fields where the volume is, the
isotropic Monte Carlo against Fitzpatrick's formula, metal distortion peaking at the objects."""

import numpy as np
import pytest

from endolab.errors import InputError
from endolab.sim import trackers as tr
from endolab.sim.error_maps import em_distortion_map, lever_arm_sweep, optical_error_map, volume_outline_mm


def test_optical_map_splits_errors_and_jitter_grows_with_depth():
    trk = tr.OpticalTracker(tr.POLARIS_SPECTRA, rng=np.random.default_rng(0))
    m = optical_error_map(trk, plane="xz", n=31)
    total = m.fields["systematic_mm"][m.inside]
    parts = np.hypot(m.fields["systematic_depth_mm"], m.fields["systematic_lateral_mm"])[m.inside]
    np.testing.assert_allclose(parts, total, rtol=1e-9)
    jit = m.fields["jitter_depth_sd_mm"][:, m.a_mm.size // 2]  # on the axis, near to far
    ok = np.isfinite(jit)
    assert np.all(np.diff(jit[ok]) > 0) and np.all(np.isnan(m.fields["systematic_mm"][~m.inside]))
    with pytest.raises(InputError, match="plane"):
        optical_error_map(trk, plane="yz")


def test_isotropic_monte_carlo_reproduces_fitzpatrick_and_anisotropy_exceeds_it():
    trk = tr.OpticalTracker(tr.POLARIS_SPECTRA, rng=np.random.default_rng(1))
    T = np.eye(4)
    T[:3, 3] = trk.spec.volume.centre_mm()
    s = lever_arm_sweep(
        trk, tr.GENERIC_SCOPE_TOOL, T, [0.0, 150.0, 300.0], rng=np.random.default_rng(2), n_samples=3000
    )
    # Monte-Carlo error of an RMS from 3000 samples of a 3-D error: about 1.5 %
    np.testing.assert_allclose(s.mc_isotropic_rms_mm, s.fitzpatrick_rms_mm, rtol=0.06)
    assert np.all(np.diff(s.mc_jitter_rms_mm) > 0) and s.mc_jitter_rms_mm[-1] > 1.2 * s.fitzpatrick_rms_mm[-1]
    assert np.all(s.mc_total_rms_mm > s.mc_jitter_rms_mm)


def test_em_distortion_peaks_at_the_metal():
    metal = [
        tr.MetalObject("grasper", [-50.0, 0.0, -270.0]),
        tr.MetalObject("ultrasound_probe", [60.0, 40.0, -270.0]),
    ]
    em = tr.EMTracker(tr.AURORA_TABLETOP, metal, rng=np.random.default_rng(0))
    m = em_distortion_map(em, depth_mm=250.0, a_range_mm=(-150, 150), b_range_mm=(-150, 150), n=61)
    d = m.fields["distortion_mm"]
    j, i = np.unravel_index(np.nanargmax(d), d.shape)
    peak = np.array([m.a_mm[i], m.b_mm[j]])
    assert min(np.linalg.norm(peak - xy) for _, xy in m.objects) < 15.0
    assert np.nanmax(d) > 10 * np.nanmedian(d)
    pts = volume_outline_mm(em.spec.volume)
    assert pts.shape[1] == 3 and em.spec.volume.contains(pts * 0.999 + [0, 0, -0.5]).mean() > 0.5


def test_pooled_pose_noise_is_the_covariance_of_the_worlds_pose_errors():
    from endolab import se3
    from endolab.sim.error_maps import pooled_pose_noise

    worlds = [tr.OpticalTracker(tr.POLARIS_SPECTRA, rng=np.random.default_rng(k)) for k in range(3)]
    T = np.repeat(np.eye(4)[None], 40, axis=0)
    T[:, :3, 3] = worlds[0].spec.volume.centre_mm() + np.linspace(-100, 100, 40)[:, None]
    noise = pooled_pose_noise(worlds, tr.GENERIC_SCOPE_TOOL, T)
    # the same errors measured again by hand: the covariance of (log(R_true^T R), t - t_true)
    again = [tr.OpticalTracker(tr.POLARIS_SPECTRA, rng=np.random.default_rng(k)) for k in range(3)]
    e = []
    for world in again:
        s = world.measure(tr.GENERIC_SCOPE_TOOL, T)
        w = se3.log_so3(np.swapaxes(T[:, :3, :3], 1, 2) @ s.T_tracker_tool[:, :3, :3])
        e.append(np.column_stack([w, s.T_tracker_tool[:, :3, 3] - T[:, :3, 3]]))
    e = np.concatenate(e)
    np.testing.assert_allclose(noise.covariance, e.T @ e / len(e), rtol=1e-6, atol=1e-7)
    assert 0.05 < np.sqrt(np.trace(noise.covariance[3:, 3:])) < 2.0  # mm: the data sheet's scale
    far = T.copy()
    far[:, :3, 3] = [0.0, 0.0, 50000.0]  # 50 m away: outside every volume, all MISSING
    with pytest.raises(InputError, match="no tracker world measured"):
        pooled_pose_noise(worlds, tr.GENERIC_SCOPE_TOOL, far)
