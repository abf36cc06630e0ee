"""Maps and sweeps of the tracker error models, for figures (``notebooks/01_simulator.ipynb``).

These functions evaluate :mod:`endolab.sim.trackers` over grids and lever arms and return plain
arrays; :mod:`endolab.plotting.sim` draws them. Frames and units as in the tracker module: the
``tracker`` frame with the volume along ``-z`` ("depth" = ``-z``), mm, deg.

* :func:`optical_error_map`: a slice through an optical tracker's volume, with the systematic error
  (the volumetric accuracy, fixed in space) and the jitter standard deviations, each split into the
  component along the ray from the camera bar ("depth") and across it ("lateral").
* :func:`lever_arm_sweep`: the error at a target on a tool (an endoscope tip) against its distance
  from the marker centroid, Monte Carlo through the tracker model (spheres measured, pose refitted)
  beside Fitzpatrick, West and Maurer's (1998) formula :func:`~endolab.sim.trackers.fitzpatrick_tre_rms_mm`.
* :func:`em_distortion_map`: an EM tracker's metal distortion (and undisturbed error) over a plane.
* :func:`pooled_pose_noise`: a tool's pose-error covariance over several tracker worlds, the noise
  model of the Cramer-Rao bounds (:mod:`endolab.solvers.bounds`) that paper 001's sweeps and the
  design study draw beside their errors.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .. import se3
from .._validate import as_float_array, check_positive, check_rng
from ..errors import InputError
from ..solvers import PoseNoise
from .trackers import EMTracker, OpticalTracker, ToolGeometry, fitzpatrick_tre_rms_mm

__all__ = [
    "ErrorMap",
    "LeverArmSweep",
    "optical_error_map",
    "lever_arm_sweep",
    "em_distortion_map",
    "volume_outline_mm",
    "pooled_pose_noise",
]


@dataclass(frozen=True, eq=False)
class ErrorMap:
    """Error fields on a rectangular grid of a plane in the tracker frame.

    Attributes
    ----------
    a_mm, b_mm : numpy.ndarray, shape (Na,), (Nb,)
        Grid coordinates along the plane's two axes (mm).
    a_label, b_label : str
        What the axes are, e.g. ``"x (mm)"``, ``"depth -z (mm)"``.
    fields : dict of str to numpy.ndarray, shape (Nb, Na)
        Named error magnitudes (units in the names: ``_mm``, ``_deg``); NaN outside the volume.
    inside : numpy.ndarray of bool, shape (Nb, Na)
        Grid points inside the measurement volume.
    p_tracker_mm : numpy.ndarray, shape (Nb, Na, 3)
        The grid points in the tracker frame.
    title : str
    objects : tuple of (str, numpy.ndarray)
        Labelled points to mark (e.g. metal objects), as ``(label, (a, b))`` in plane coordinates.
    """

    a_mm: np.ndarray
    b_mm: np.ndarray
    a_label: str
    b_label: str
    fields: dict
    inside: np.ndarray
    p_tracker_mm: np.ndarray
    title: str = ""
    objects: tuple = field(default=())


def _grid(a_range, b_range, n: int):
    a = np.linspace(*as_float_array(a_range, "a_range_mm", (2,)), int(n))
    b = np.linspace(*as_float_array(b_range, "b_range_mm", (2,)), int(n))
    return a, b, np.meshgrid(a, b)


def _split(e: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|component along the ray from the origin|, |component across it| of errors e (M, 3) at p (M, 3)."""
    rhat = p / np.linalg.norm(p, axis=1, keepdims=True)
    along = np.sum(e * rhat, axis=1)
    across = np.linalg.norm(e - along[:, None] * rhat, axis=1)
    return np.abs(along), across


def optical_error_map(
    tracker: OpticalTracker,
    *,
    plane: str = "xz",
    offset_mm: float = 0.0,
    n: int = 81,
    a_range_mm=None,
    b_range_mm=None,
) -> ErrorMap:
    """Systematic error and jitter of an optical tracker over a slice of its volume.

    Parameters
    ----------
    tracker : OpticalTracker
        Its world (systematic field) is the one evaluated.
    plane : {"xz", "xy"}
        ``"xz"``: a vertical slice ``y = offset_mm`` (x across, depth down); ``"xy"``: a cross-section
        at depth ``offset_mm`` (default: the volume's mid depth).
    offset_mm : float
    n : int
        Grid points per axis.
    a_range_mm, b_range_mm : (float, float), optional
        Extent of the grid (default: the volume's bounding box in that plane).

    Returns
    -------
    ErrorMap
        Fields ``systematic_mm`` (3-D), ``systematic_depth_mm``, ``systematic_lateral_mm``,
        ``jitter_depth_sd_mm`` (along the ray), ``jitter_lateral_sd_mm`` (per lateral axis).
    """
    if not isinstance(tracker, OpticalTracker):
        raise InputError(f"tracker must be an OpticalTracker; got {type(tracker).__name__}")
    vol = tracker.spec.volume
    d0, d1 = vol.depth_range_mm
    hx, hy = max(vol.half_x_mm), max(vol.half_y_mm)
    if plane == "xz":
        a, b, (A, B) = _grid(a_range_mm or (-hx, hx), b_range_mm or (d0, d1), n)
        p = np.stack([A, np.full_like(A, float(offset_mm)), -B], axis=-1)
        labels = ("x (mm)", "depth -z (mm)")
    elif plane == "xy":
        depth = float(offset_mm) if offset_mm else vol.mid_depth_mm
        a, b, (A, B) = _grid(a_range_mm or (-hx, hx), b_range_mm or (-hy, hy), n)
        p = np.stack([A, B, np.full_like(A, -depth)], axis=-1)
        labels = ("x (mm)", "y (mm)")
    else:
        raise InputError(f"plane must be 'xz' or 'xy'; got {plane!r}")
    flat = p.reshape(-1, 3)
    inside = vol.contains(flat)
    e = tracker.systematic_error_mm(flat)
    e_dep, e_lat = _split(e, flat)
    jit = tracker.jitter_sigma_mm(flat)
    values = {
        "systematic_mm": np.linalg.norm(e, axis=1),
        "systematic_depth_mm": e_dep,
        "systematic_lateral_mm": e_lat,
        "jitter_depth_sd_mm": jit[:, 1],
        "jitter_lateral_sd_mm": jit[:, 0],
    }
    fields = {k: np.where(inside, v, np.nan).reshape(A.shape) for k, v in values.items()}
    return ErrorMap(a, b, *labels, fields, inside.reshape(A.shape), p, f"{tracker.spec.name}: {plane} slice")


@dataclass(frozen=True, eq=False)
class LeverArmSweep:
    """Target error against lever arm, Monte Carlo and Fitzpatrick's formula.

    Attributes
    ----------
    lever_mm : numpy.ndarray, shape (L,)
        Distance of the target from the markers' centroid along the sweep direction (mm).
    mc_jitter_rms_mm : numpy.ndarray, shape (L,)
        Monte-Carlo RMS target error with the jitter only (the systematic field switched off).
    mc_total_rms_mm : numpy.ndarray, shape (L,)
        The same with the full model (systematic field + jitter), error against the truth.
    mc_isotropic_rms_mm : numpy.ndarray, shape (L,)
        Monte Carlo with isotropic, uniform jitter of 3-D RMS ``fle_rms_mm``: Fitzpatrick's assumptions,
        so it must agree with the formula (a check of both).
    fitzpatrick_rms_mm : numpy.ndarray, shape (L,)
        Fitzpatrick et al. 1998, Eq. 46, with the FLE = 3-D jitter RMS at the tool.
    fle_rms_mm : float
        That FLE (mm).
    n_samples : int
    """

    lever_mm: np.ndarray
    mc_jitter_rms_mm: np.ndarray
    mc_total_rms_mm: np.ndarray
    mc_isotropic_rms_mm: np.ndarray
    fitzpatrick_rms_mm: np.ndarray
    fle_rms_mm: float
    n_samples: int


def _tip_rms(tracker: OpticalTracker, tool: ToolGeometry, T: np.ndarray, targets: np.ndarray, n: int):
    s = tracker.measure(tool, np.broadcast_to(T, (n, 4, 4)))
    ok = s.ok
    if not ok.any():
        raise InputError(
            "the tool is not tracked at T_tracker_tool (outside the volume or not facing the bar)"
        )
    Tm = s.T_tracker_tool[ok]
    meas = np.einsum("nij,lj->nli", Tm[:, :3, :3], targets) + Tm[:, None, :3, 3]
    true = targets @ T[:3, :3].T + T[:3, 3]
    return np.sqrt(np.mean(np.sum((meas - true) ** 2, axis=-1), axis=0))


def lever_arm_sweep(
    tracker: OpticalTracker,
    tool: ToolGeometry,
    T_tracker_tool,
    lever_mm,
    *,
    rng,
    direction_tool=(0.0, 0.0, -1.0),
    n_samples: int = 2000,
) -> LeverArmSweep:
    """Target error at increasing lever arms from a tool's markers (an endoscope tip), MC vs formula.

    Parameters
    ----------
    tracker : OpticalTracker
        Its spec and world are used; the Monte Carlo draws its own noise from ``rng``.
    tool : ToolGeometry
    T_tracker_tool : array_like, shape (4, 4)
        A fixed pose inside the volume, facing the bar (mm).
    lever_mm : array_like, shape (L,)
        Target distances from the marker centroid (mm).
    rng : numpy.random.Generator
    direction_tool : array_like, shape (3,)
        Sweep direction in the tool frame (default ``-z``: along a shaft behind the marker face).
    n_samples : int
        Monte-Carlo frames per lever arm.

    Returns
    -------
    LeverArmSweep
    """
    rng = check_rng(rng)
    if not isinstance(tracker, OpticalTracker):
        raise InputError(f"tracker must be an OpticalTracker; got {type(tracker).__name__}")
    T = np.asarray(as_float_array(T_tracker_tool, "T_tracker_tool", (4, 4)))
    lever = np.atleast_1d(as_float_array(lever_mm, "lever_mm"))
    u = as_float_array(direction_tool, "direction_tool", (3,))
    u = u / np.linalg.norm(u)
    P = tool.p_tool_markers
    targets = P.mean(0) + lever[:, None] * u
    n = int(check_positive(n_samples, "n_samples"))
    spec0 = dataclasses.replace(tracker.spec, accuracy_rms_mm=0.0)
    jitter_only = OpticalTracker(spec0, rng=rng)
    total = tracker.with_noise_rng(rng)  # the same world (systematic field), its own noise stream
    centroid = T[:3, :3] @ P.mean(0) + T[:3, 3]
    sd_lat, sd_dep = tracker.jitter_sigma_mm(centroid[None])[0]
    fle = float(np.sqrt(2 * sd_lat**2 + sd_dep**2))
    iso = OpticalTracker(
        dataclasses.replace(
            spec0,
            jitter_rms_mm=fle,
            depth_to_lateral_ratio=1.0,
            lateral_growth_exponent=0.0,
            depth_growth_exponent=0.0,
        ),
        rng=rng,
    )
    return LeverArmSweep(
        lever,
        _tip_rms(jitter_only, tool, T, targets, n),
        _tip_rms(total, tool, T, targets, n),
        _tip_rms(iso, tool, T, targets, n),
        np.asarray(fitzpatrick_tre_rms_mm(P, targets, fle)),
        fle,
        n,
    )


def em_distortion_map(
    tracker: EMTracker, *, depth_mm: float, a_range_mm, b_range_mm, n: int = 101
) -> ErrorMap:
    """An EM tracker's metal distortion over the plane at ``depth_mm`` (``z = -depth_mm``).

    Parameters
    ----------
    tracker : EMTracker
        With its distorters.
    depth_mm : float
        Distance of the plane from the field generator (mm).
    a_range_mm, b_range_mm : (float, float)
        x and y extent (mm).
    n : int

    Returns
    -------
    ErrorMap
        Fields ``distortion_mm``, ``distortion_deg`` (metal only), ``undisturbed_mm`` (the systematic
        error without metal), ``total_mm``; objects: each distorter's kind at its (x, y).
    """
    if not isinstance(tracker, EMTracker):
        raise InputError(f"tracker must be an EMTracker; got {type(tracker).__name__}")
    a, b, (A, B) = _grid(a_range_mm, b_range_mm, n)
    p = np.stack([A, B, np.full_like(A, -float(depth_mm))], axis=-1)
    flat = p.reshape(-1, 3)
    inside = tracker.spec.volume.contains(flat)
    dp, dr = tracker.distortion(flat)
    sp, _ = tracker.systematic_error(flat)
    values = {
        "distortion_mm": np.linalg.norm(dp, axis=1),
        "distortion_deg": np.degrees(np.linalg.norm(dr, axis=1)),
        "undisturbed_mm": np.linalg.norm(sp, axis=1),
        "total_mm": np.linalg.norm(dp + sp, axis=1),
    }
    fields = {k: np.where(inside, v, np.nan).reshape(A.shape) for k, v in values.items()}
    objects = tuple((d.kind, np.asarray(d.position_mm[:2], float)) for d in tracker.distorters)
    return ErrorMap(
        a,
        b,
        "x (mm)",
        "y (mm)",
        fields,
        inside.reshape(A.shape),
        p,
        f"{tracker.spec.name}: metal distortion at depth {depth_mm:g} mm",
        objects,
    )


def volume_outline_mm(volume, *, n_around: int = 32) -> np.ndarray:
    """Points on a measurement volume's boundary (tracker frame, mm), for drawing its convex hull.

    Parameters
    ----------
    volume : MeasurementVolume
    n_around : int
        Points per cross-section for elliptical cross-sections (rectangles use their 4 corners).

    Returns
    -------
    numpy.ndarray, shape (K, 3)
    """
    if volume.cross_section == "rectangle":
        ring = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    else:
        phi = np.linspace(0.0, 2 * np.pi, int(n_around), endpoint=False)
        ring = np.column_stack([np.cos(phi), np.sin(phi)])
    pts = [
        np.column_stack([ring[:, 0] * hx, ring[:, 1] * hy, np.full(len(ring), -d)])
        for d, hx, hy in zip(volume.depth_mm, volume.half_x_mm, volume.half_y_mm, strict=True)
    ]
    return np.unique(np.concatenate(pts), axis=0)


def pooled_pose_noise(trackers, tool: ToolGeometry, T_tracker_tool) -> PoseNoise:
    """Covariance of a tool's pose error ``(w rad, rho mm)`` at its true poses, pooled over tracker worlds.

    The systematic field is a bias for one device; over devices ("worlds") it is a random error, and
    that is how a Cramer-Rao bound treats it: white, one pooled 6 x 6 covariance for these poses
    (``w = log(R_true^T R_measured)``, ``rho = t_measured - t_true``). Poses a world reports MISSING
    are left out.

    Parameters
    ----------
    trackers : iterable of OpticalTracker or EMTracker
        The worlds (e.g. one device model with different seeds).
    tool : ToolGeometry
    T_tracker_tool : array_like, shape (N, 4, 4)
        True poses of the tool (mm).

    Returns
    -------
    PoseNoise
        The covariance plus 1e-12 rad^2 / 1e-8 mm^2 on the diagonal (positive definite if every error
        vanishes).
    """
    T_true = as_float_array(T_tracker_tool, "T_tracker_tool", (None, 4, 4))
    errs = []
    for tracker in trackers:
        s = tracker.measure(tool, T_true)
        ok = s.ok
        w = se3.log_so3(np.swapaxes(T_true[ok, :3, :3], 1, 2) @ s.T_tracker_tool[ok, :3, :3])
        errs.append(np.column_stack([w, s.T_tracker_tool[ok, :3, 3] - T_true[ok, :3, 3]]))
    e = np.concatenate(errs) if errs else np.zeros((0, 6))
    if len(e) == 0:
        raise InputError(
            "no tracker world measured the tool at any of the poses; pass trackers and poses in view"
        )
    return PoseNoise(covariance=e.T @ e / len(e) + np.diag([1e-12] * 3 + [1e-8] * 3))
