"""The tracker error models of :mod:`endolab.sim.trackers` and NDI's data-sheet figures as the noise
models of the solvers and bounds (:class:`~endolab.solvers.noise_models.PoseNoise`,
:class:`~endolab.solvers.noise_models.SystematicField`).

* :func:`datasheet_pose_noise`: independent noise from a device's accuracy figure, its RMS or its
  95 % figure (``accuracy_rms_mm`` / ``accuracy_ci95_mm`` of :mod:`endolab.sim.tracker_specs`, with
  their sources). Optical: each sphere isotropic, per-axis ``sigma = rms / sqrt(3)`` or
  ``ci95 / 2.795`` (the 95 % point of the chi distribution with 3 degrees of freedom), through the
  tool's rigid fit; EM: the sensor's position and orientation figures the same way. The figure is the
  volumetric accuracy, a systematic error, taken as white: the classical use of a data sheet.
* :func:`tracker_pose_noise`: the simulator's model of one device model: the jitter (lateral
  ``~ r``, along the viewing ray ``~ r^2``, ``depth_to_lateral_ratio`` times the lateral at the
  reference distance) and, with ``systematic=True``, each pose's share of the systematic field (its
  variance over devices), through the rigid fit: a function of the pose, largest along the viewing
  axis and growing with the distance from the bar.
* :func:`systematic_field`: the simulator's systematic field as a Gaussian process with its kernel
  (the random Fourier features of :class:`~endolab.sim.trackers.OpticalTracker` have the covariance
  ``exp(-|p - p'|^2 / (2 l^2))`` over devices exactly), scaled as the simulator scales it: per device
  the field's RMS over the volume is ``accuracy_rms_mm``; here its expected scale,
  ``accuracy_rms_mm / sqrt(mean over the volume of 2 g_lat^2 + ratio^2 g_dep^2)`` (``2^16`` uniform
  points, seeded). Metal distortion of an EM field (a deterministic function of the objects) is not
  part of it.

``tracker_pose_noise(spec, tool)`` (systematic included) is the per-pose covariance that
:func:`endolab.sim.error_maps.pooled_pose_noise` estimates by measuring over devices, and
``correlated=systematic_field(spec, tool)`` adds what pooling leaves out: that nearby poses of one
device share the systematic part.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..errors import InputError
from ..solvers.noise_models import (
    PoseNoise,
    SystematicField,
    rigid_fit_covariance,
    sigma_from_ci95,
    sigma_from_rms,
)
from .tracker_specs import EMTrackerSpec, OpticalTrackerSpec, ToolGeometry
from .trackers import EMTracker, OpticalTracker

__all__ = ["datasheet_pose_noise", "tracker_pose_noise", "systematic_field"]

_N_VOLUME_POINTS = 1 << 16  # as the simulator's own scaling of its fields


def _spec(tracker) -> OpticalTrackerSpec | EMTrackerSpec:
    if isinstance(tracker, (OpticalTracker, EMTracker)):
        return tracker.spec
    if isinstance(tracker, (OpticalTrackerSpec, EMTrackerSpec)):
        return tracker
    raise InputError(
        f"tracker must be an OpticalTrackerSpec / EMTrackerSpec (e.g. POLARIS_VEGA) or a simulated tracker; "
        f"got {type(tracker).__name__}"
    )


def _markers(spec, tool) -> np.ndarray:
    if not isinstance(spec, OpticalTrackerSpec):
        return np.zeros((0, 3))
    if not isinstance(tool, ToolGeometry):
        raise InputError(
            f"an optical tracker's pose noise needs the tool (a ToolGeometry, e.g. GENERIC_SCOPE_TOOL); got "
            f"{type(tool).__name__}"
        )
    return tool.p_tool_markers


# --------------------------------------------------------------------------------------------------
# data sheet


def datasheet_pose_noise(tracker, tool: ToolGeometry | None = None, *, statistic: str = "rms") -> PoseNoise:
    """Independent pose noise from a device's data-sheet accuracy (module docstring).

    Parameters
    ----------
    tracker : OpticalTrackerSpec, EMTrackerSpec, OpticalTracker or EMTracker
        The device model (:mod:`endolab.sim.tracker_specs` presets carry the figures and sources).
    tool : ToolGeometry, optional
        The marker tool (optical trackers; not used for EM sensors).
    statistic : {"rms", "ci95"}
        Which figure: the 3-D RMS, or the 3-D error that 95 % of the measurements stay below.

    Returns
    -------
    PoseNoise
        Optical: a function of the pose (the rigid fit's ``rho`` is in the tracker frame); EM:
        isotropic.

    Raises
    ------
    InputError
        Unknown statistic, no tool for an optical tracker, or no 95 % figure for this device.
    """
    spec = _spec(tracker)
    if statistic not in ("rms", "ci95"):
        raise InputError(f"statistic must be 'rms' or 'ci95'; got {statistic!r}")
    sigma = sigma_from_rms if statistic == "rms" else sigma_from_ci95
    if isinstance(spec, EMTrackerSpec):
        pos, rot = (
            (spec.accuracy_pos_rms_mm, spec.accuracy_rot_rms_deg)
            if statistic == "rms"
            else (spec.accuracy_pos_ci95_mm, spec.accuracy_rot_ci95_deg)
        )
        if pos is None or rot is None:
            raise InputError(f"{spec.name} has no 95 % figures; use statistic='rms'")
        return PoseNoise(
            rot_sigma_rad=sigma(np.radians(rot)),
            trans_sigma_mm=sigma(pos),
            note=f"{spec.name}: {pos:g} mm, {rot:g} deg ({statistic}, data sheet)",
        )
    P = _markers(spec, tool)
    figure = spec.accuracy_rms_mm if statistic == "rms" else spec.accuracy_ci95_mm
    if figure is None:
        raise InputError(f"{spec.name} has no 95 % figure; use statistic='rms'")
    note = f"{spec.name}: {figure:g} mm ({statistic}, data sheet) per sphere of {tool.name}"
    return PoseNoise.from_marker_noise(P, sigma(figure), note=note)


# --------------------------------------------------------------------------------------------------
# the simulator's model


def _optical_scales(spec: OpticalTrackerSpec, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit rays (M, 3) from the bar and the growth factors ``g_lat``, ``ratio * g_dep`` (M,) at ``p``."""
    r = np.linalg.norm(p, axis=-1)
    u = r / spec.reference_distance_mm
    rhat = p / np.maximum(r, 1e-9)[:, None]
    g_lat = u**spec.lateral_growth_exponent
    return rhat, g_lat, spec.depth_to_lateral_ratio * u**spec.depth_growth_exponent


def _ray_matrix(rhat: np.ndarray, lateral: np.ndarray, along: np.ndarray) -> np.ndarray:
    """``lateral (I - u u^T) + along u u^T`` (M, 3, 3)."""
    uu = rhat[:, :, None] * rhat[:, None, :]
    return lateral[:, None, None] * (np.eye(3) - uu) + along[:, None, None] * uu


@lru_cache(maxsize=32)
def _systematic_scale(spec) -> float:
    """Expected scale of the simulator's field: its RMS over the volume is the data sheet's."""
    pts = spec.volume.sample_uniform(np.random.default_rng(0), _N_VOLUME_POINTS)
    if isinstance(spec, EMTrackerSpec):
        g = (np.linalg.norm(pts, axis=-1) / spec.reference_distance_mm) ** spec.growth_exponent
        return 1.0 / float(np.sqrt(np.mean(3.0 * g**2)))
    _, g_lat, g_dep = _optical_scales(spec, pts)
    return spec.accuracy_rms_mm / float(np.sqrt(np.mean(2.0 * g_lat**2 + g_dep**2)))


def _jitter_noise(spec, P: np.ndarray) -> PoseNoise:
    if isinstance(spec, EMTrackerSpec):

        def em(T: np.ndarray) -> np.ndarray:
            g = (np.linalg.norm(T[:, :3, 3], axis=-1) / spec.reference_distance_mm) ** spec.growth_exponent
            s_p = g * spec.jitter_pos_rms_mm / np.sqrt(3.0)
            s_r = g * np.radians(spec.jitter_rot_rms_deg) / np.sqrt(3.0)
            d = np.concatenate([np.repeat(s_r[:, None] ** 2, 3, 1), np.repeat(s_p[:, None] ** 2, 3, 1)], 1)
            return d[:, :, None] * np.eye(6) + 1e-18 * np.eye(6)

        return PoseNoise(covariance=em, stacked=True, note=f"{spec.name}: jitter")
    s0 = spec.jitter_rms_mm / np.sqrt(2.0 + spec.depth_to_lateral_ratio**2)

    def optical(T: np.ndarray) -> np.ndarray:
        p = (np.einsum("nij,kj->nki", T[:, :3, :3], P) + T[:, None, :3, 3]).reshape(-1, 3)
        rhat, g_lat, g_dep = _optical_scales(spec, p)
        S = _ray_matrix(rhat, (s0 * g_lat) ** 2, (s0 * g_dep) ** 2).reshape(len(T), len(P), 3, 3)
        return rigid_fit_covariance(T, P, S) + 1e-18 * np.eye(6)

    return PoseNoise(covariance=optical, stacked=True, note=f"{spec.name}: jitter")


def systematic_field(tracker, tool: ToolGeometry | None = None) -> SystematicField:
    """The simulator's systematic field of a device model as a Gaussian process (module docstring).

    Parameters
    ----------
    tracker : OpticalTrackerSpec, EMTrackerSpec, OpticalTracker or EMTracker
        The device model (a tracker's own world is not used: the model is over devices).
    tool : ToolGeometry, optional
        The marker tool (optical trackers).

    Returns
    -------
    SystematicField
        Correlation length ``correlation_length_mm`` of the spec.
    """
    spec = _spec(tracker)
    P = _markers(spec, tool)
    s = _systematic_scale(spec)
    ell = spec.correlation_length_mm
    if isinstance(spec, OpticalTrackerSpec):

        def amplitude(p: np.ndarray) -> np.ndarray:
            rhat, g_lat, g_dep = _optical_scales(spec, p)
            return _ray_matrix(rhat, s * g_lat, s * g_dep)

        note = f"{spec.name}: systematic field, l = {ell:g} mm"
        return SystematicField.on_markers(P, amplitude, ell, note=note)

    a_p, a_r = s * spec.accuracy_pos_rms_mm, s * np.radians(spec.accuracy_rot_rms_deg)

    def loading(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = (np.linalg.norm(T[:, :3, 3], axis=-1) / spec.reference_distance_mm) ** spec.growth_exponent
        L = np.zeros((len(T), 1, 6, 6))
        L[:, 0, :3, :3] = (a_r * g)[:, None, None] * np.swapaxes(T[:, :3, :3], 1, 2)  # w = R^T w_tracker
        L[:, 0, 3:, 3:] = (a_p * g)[:, None, None] * np.eye(3)
        return T[:, None, :3, 3], L

    return SystematicField(ell, loading, f"{spec.name}: systematic field, l = {ell:g} mm")


def tracker_pose_noise(tracker, tool: ToolGeometry | None = None, *, systematic: bool = True) -> PoseNoise:
    """The simulator's pose noise of a device model, a function of the pose (module docstring).

    Parameters
    ----------
    tracker : OpticalTrackerSpec, EMTrackerSpec, OpticalTracker or EMTracker
    tool : ToolGeometry, optional
        The marker tool (optical trackers).
    systematic : bool
        Add each pose's share of the systematic field (its variance over devices): the total
        per-pose noise, what a bound's ``tracker_noise`` is beside ``correlated=systematic_field(...)``.
        False: the jitter alone (the noise of one device whose field is known).

    Returns
    -------
    PoseNoise
    """
    spec = _spec(tracker)
    white = _jitter_noise(spec, _markers(spec, tool))
    return systematic_field(spec, tool).with_white(white) if systematic else white
