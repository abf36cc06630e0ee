"""What the tracker error models of :mod:`endolab.sim.trackers` are built from: measurement volumes,
the device specifications with the data-sheet presets (Polaris Vicra, Spectra, Vega; Aurora), the
marker geometries of tools and the metal objects that distort an EM field.

Frames and units as in :mod:`endolab.sim.trackers`: ``tracker`` is the device frame as NDI reports it,
the measurement volume in front of it along **-z**; lengths in mm. Every default is listed with its
source, and whether it is a data-sheet value or an assumption, in ``docs/simulation_parameters.md``;
the same note sits beside each default below.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import as_float_array, check_positive, check_rng
from ..errors import DegenerateInputError, InputError

__all__ = [
    "MeasurementVolume",
    "OpticalTrackerSpec",
    "EMTrackerSpec",
    "ToolGeometry",
    "MetalObject",
    "METAL_KINDS",
    "POLARIS_VICRA",
    "POLARIS_SPECTRA",
    "POLARIS_SPECTRA_EXTENDED",
    "POLARIS_VEGA",
    "POLARIS_VEGA_EXTENDED",
    "AURORA_TABLETOP",
    "AURORA_PLANAR_CUBE",
    "GENERIC_4_MARKER_TOOL",
    "GENERIC_SCOPE_TOOL",
    "GENERIC_3_MARKER_TOOL",
]


# --------------------------------------------------------------------------------------------------
# measurement volume


@dataclass(frozen=True)
class MeasurementVolume:
    """A characterised measurement volume as a stack of cross-sections along the depth ``-z``.

    Between knots the half-extents are interpolated linearly; a point ``(x, y, z)`` is inside if its
    depth ``d = -z`` lies in ``[depth_mm[0], depth_mm[-1]]`` and ``(x, y)`` lies in the cross-section
    (a rectangle ``|x| <= hx, |y| <= hy`` or an ellipse ``(x/hx)^2 + (y/hy)^2 <= 1``).

    Parameters
    ----------
    name : str
    depth_mm : array_like, shape (M,)
        Strictly increasing depths (mm, distance in front of the device along -z), ``M >= 2``.
    half_x_mm, half_y_mm : array_like, shape (M,)
        Non-negative half-extents (mm) of the cross-section at each depth.
    cross_section : {"rectangle", "ellipse"}
    note : str
        Where the geometry comes from and how it was approximated.
    """

    name: str
    depth_mm: tuple
    half_x_mm: tuple
    half_y_mm: tuple
    cross_section: str = "rectangle"
    note: str = ""

    def __post_init__(self):
        d = as_float_array(self.depth_mm, "depth_mm", (None,), min_rows=2)
        hx = as_float_array(self.half_x_mm, "half_x_mm", (len(d),))
        hy = as_float_array(self.half_y_mm, "half_y_mm", (len(d),))
        if np.any(np.diff(d) <= 0) or d[0] < 0:
            raise InputError(f"depth_mm must be non-negative and strictly increasing; got {d.tolist()}")
        if np.any(hx < 0) or np.any(hy < 0) or hx.max() <= 0 or hy.max() <= 0:
            raise InputError("half_x_mm and half_y_mm must be non-negative with a positive maximum")
        if self.cross_section not in ("rectangle", "ellipse"):
            raise InputError(f"cross_section must be 'rectangle' or 'ellipse'; got {self.cross_section!r}")
        for name, arr in (("depth_mm", d), ("half_x_mm", hx), ("half_y_mm", hy)):
            object.__setattr__(self, name, tuple(float(v) for v in arr))

    @property
    def depth_range_mm(self) -> tuple[float, float]:
        """Nearest and farthest depth (mm)."""
        return self.depth_mm[0], self.depth_mm[-1]

    @property
    def mid_depth_mm(self) -> float:
        """Depth half-way between the near and far ends (mm)."""
        return 0.5 * (self.depth_mm[0] + self.depth_mm[-1])

    def half_extents_mm(self, depth_mm) -> tuple[np.ndarray, np.ndarray]:
        """Half-extents ``(hx, hy)`` (mm) of the cross-section at the given depths (0 outside)."""
        d = np.asarray(depth_mm, float)
        hx = np.interp(d, self.depth_mm, self.half_x_mm, left=0.0, right=0.0)
        hy = np.interp(d, self.depth_mm, self.half_y_mm, left=0.0, right=0.0)
        return hx, hy

    def contains(self, p_tracker) -> np.ndarray:
        """Whether points (…, 3) in the tracker frame (mm) lie inside the volume; bool array (…)."""
        p = np.asarray(p_tracker, float)
        d = -p[..., 2]
        hx, hy = self.half_extents_mm(d)
        in_depth = (d >= self.depth_mm[0]) & (d <= self.depth_mm[-1])
        x, y = np.abs(p[..., 0]), np.abs(p[..., 1])
        if self.cross_section == "rectangle":
            inside = (x <= hx) & (y <= hy)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                inside = (x / hx) ** 2 + (y / hy) ** 2 <= 1.0
        return in_depth & inside & np.isfinite(d)

    def sample_uniform(self, rng, n: int) -> np.ndarray:
        """``n`` points (n, 3) uniformly distributed in the volume (tracker frame, mm), by rejection."""
        rng = check_rng(rng)
        n = int(n)
        lo = np.array([-max(self.half_x_mm), -max(self.half_y_mm), -self.depth_mm[-1]])
        hi = np.array([max(self.half_x_mm), max(self.half_y_mm), -self.depth_mm[0]])
        out, have = [], 0
        while have < n:
            cand = rng.uniform(lo, hi, (max(2 * (n - have), 1024), 3))
            cand = cand[self.contains(cand)]
            out.append(cand)
            have += len(cand)
        return np.concatenate(out)[:n]

    def centre_mm(self) -> np.ndarray:
        """A point on the axis at mid depth, ``(0, 0, -mid_depth_mm)`` (mm)."""
        return np.array([0.0, 0.0, -self.mid_depth_mm])


def _vicra_volume() -> MeasurementVolume:
    # Knots read off the characterised-volume mesh MITK ships for the Vicra
    # (MITK/MITK Modules/IGT/Resources/NDIPolarisVicra.stl): near face 557 mm (392 x 492 mm), widest
    # near 989-1041 mm, rounded far end reaching 1336 mm. The far dome is replaced by bounding
    # rectangles at a few depths, which over-states its corners.
    return MeasurementVolume(
        "Polaris Vicra",
        depth_mm=(557.0, 769.0, 989.0, 1041.0, 1195.0, 1285.0, 1336.0),
        half_x_mm=(196.0, 251.1, 298.0, 309.5, 226.0, 138.3, 0.0),
        half_y_mm=(246.0, 378.5, 458.5, 480.0, 545.0, 347.2, 0.0),
        note="MITK NDIPolarisVicra.stl, far dome approximated by bounding rectangles",
    )


def _spectra_volume(far_mm: float, name: str) -> MeasurementVolume:
    # Depths from the characterised-volume reply (SFLIST 03) of a Polaris Spectra quoted in MITK
    # (mitkNDIPolarisTypeInformation.cpp): "5-240000-153200-095000+057200+039800+056946+024303+
    # 029773+999999+999999" (pyramid) and "5-300000-..." (extended pyramid): near 950 mm, a knot at
    # 1532 mm, far 2400 / 3000 mm. Lateral half-extents are OUR READING of that reply, not confirmed
    # against NDI's drawing (not available to us): 243 x 298 mm at 950 mm, 398 x 572 mm at 1532 mm,
    # kept constant from 1532 mm to the far face (the real far part is curved).
    return MeasurementVolume(
        name,
        depth_mm=(950.0, 1532.0, far_mm),
        half_x_mm=(243.03, 398.0, 398.0),
        half_y_mm=(297.73, 572.0, 572.0),
        note="depths: NDI SFLIST reply quoted in MITK; lateral extents: approximate reading, see module",
    )


def _tabletop_volume() -> MeasurementVolume:
    # MITK/MITK Modules/IGT/Resources/NDIAuroraTabletopFG_Dome.stl: an elliptic cylinder with
    # semi-axes 210 x 300 mm from 120 mm (MITK: "lower barrier of 12cm") to 518.9 mm above the FG,
    # capped by a dome reaching 600 mm; the dome is approximated by an ellipsoidal cap.
    u = np.array([0.0, 0.3, 0.55, 0.75, 0.9, 1.0])
    s = np.sqrt(1.0 - u**2)
    depth = np.concatenate([[120.0], 518.9 + 81.1 * u])
    return MeasurementVolume(
        "Aurora Tabletop FG dome",
        depth_mm=tuple(depth),
        half_x_mm=tuple(np.concatenate([[210.0], 210.0 * s])),
        half_y_mm=tuple(np.concatenate([[300.0], 300.0 * s])),
        cross_section="ellipse",
        note="MITK NDIAuroraTabletopFG_Dome.stl; dome approximated by an ellipsoidal cap",
    )


def _planar_cube_volume() -> MeasurementVolume:
    # The planar FG's 500 mm cube volume (the volume the often-quoted 0.48 mm / 0.30 deg refers to);
    # its 50 mm stand-off from the FG face is an assumption (not verified against the data sheet).
    return MeasurementVolume(
        "Aurora Planar FG cube",
        depth_mm=(50.0, 550.0),
        half_x_mm=(250.0, 250.0),
        half_y_mm=(250.0, 250.0),
        note="500 mm cube; 50 mm stand-off assumed",
    )


# --------------------------------------------------------------------------------------------------
# specifications


@dataclass(frozen=True)
class OpticalTrackerSpec:
    """Error model parameters of an optical (stereo camera bar) tracker.

    Parameters
    ----------
    name : str
    volume : MeasurementVolume
    accuracy_rms_mm : float
        3-D RMS of the systematic single-marker error over the volume (the data sheet's volumetric
        RMS accuracy, which NDI determines from averaged measurements, i.e. without jitter).
    jitter_rms_mm : float
        3-D RMS of the frame-to-frame noise of a static marker at ``reference_distance_mm``.
    update_rate_hz : float
        Frame rate.
    depth_to_lateral_ratio : float
        Ratio of the error standard deviation along the viewing ray to that of each lateral axis, at
        ``reference_distance_mm`` (>= 1 for a stereo bar; 1 gives isotropic errors).
    lateral_growth_exponent, depth_growth_exponent : float
        Lateral / depth error standard deviations scale as ``(r / r_ref) ** exponent`` with the
        distance ``r`` from the bar (triangulation: 1 and 2).
    reference_distance_mm : float or None
        ``r_ref`` (mm); None: the volume's mid depth. Filled in when the spec is created, so
        ``dataclasses.replace(spec, volume=...)`` keeps the old value unless it is passed again.
    correlation_length_mm : float or None
        Length scale (mm) of the smooth systematic field; None: a quarter of the volume's depth span
        (filled in likewise).
    max_marker_angle_deg : float
        Largest angle between a tool's face normal and the ray from a sphere to the bar at which the
        sphere is still used.
    source : str
        Where the numbers come from.
    accuracy_ci95_mm : float or None
        The data sheet's second accuracy figure: the 3-D single-marker error that 95 % of the
        measurements stay below ("95 % CI"), mm; None where no figure is known. Not used by the
        simulator (its field is scaled to the RMS); :func:`endolab.sim.tracker_noise.datasheet_pose_noise`
        turns either figure into a noise model.
    """

    name: str
    volume: MeasurementVolume
    accuracy_rms_mm: float
    jitter_rms_mm: float
    update_rate_hz: float
    depth_to_lateral_ratio: float = 3.0
    lateral_growth_exponent: float = 1.0
    depth_growth_exponent: float = 2.0
    reference_distance_mm: float | None = None
    correlation_length_mm: float | None = None
    max_marker_angle_deg: float = 90.0
    source: str = ""
    accuracy_ci95_mm: float | None = None

    def __post_init__(self):
        _check_nonneg(
            self, "accuracy_rms_mm", "jitter_rms_mm", "lateral_growth_exponent", "depth_growth_exponent"
        )
        _check_optional(self, "accuracy_ci95_mm")
        check_positive(self.update_rate_hz, "update_rate_hz")
        if not np.isfinite(self.depth_to_lateral_ratio) or self.depth_to_lateral_ratio <= 0:
            raise InputError(
                f"depth_to_lateral_ratio must be finite and > 0; got {self.depth_to_lateral_ratio!r}"
            )
        if not 0 < self.max_marker_angle_deg <= 180:
            raise InputError(f"max_marker_angle_deg must be in (0, 180]; got {self.max_marker_angle_deg!r}")
        _fill_volume_defaults(self)


@dataclass(frozen=True)
class EMTrackerSpec:
    """Error model parameters of an electromagnetic tracker with a 6-DOF sensor.

    Parameters
    ----------
    name : str
    volume : MeasurementVolume
    accuracy_pos_rms_mm, accuracy_rot_rms_deg : float
        RMS over the volume of the systematic position error (3-D, mm) and orientation error
        (rotation angle, deg) of an undisturbed field.
    jitter_pos_rms_mm, jitter_rot_rms_deg : float
        3-D RMS frame-to-frame position noise (mm) and RMS rotation-angle noise (deg) of a static
        sensor at ``reference_distance_mm``.
    update_rate_hz : float
    growth_exponent : float
        Jitter and systematic error scale as ``(r / r_ref) ** growth_exponent`` with the distance
        from the field generator; 0 (default) keeps them uniform.
    reference_distance_mm, correlation_length_mm : float or None
        As in :class:`OpticalTrackerSpec`.
    source : str
    accuracy_pos_ci95_mm, accuracy_rot_ci95_deg : float or None
        The data sheet's 95 % figures of the position (3-D, mm) and orientation (angle, deg) error;
        None where no figure is known (see :attr:`OpticalTrackerSpec.accuracy_ci95_mm`).
    """

    name: str
    volume: MeasurementVolume
    accuracy_pos_rms_mm: float
    accuracy_rot_rms_deg: float
    jitter_pos_rms_mm: float
    jitter_rot_rms_deg: float
    update_rate_hz: float = 40.0
    growth_exponent: float = 0.0
    reference_distance_mm: float | None = None
    correlation_length_mm: float | None = None
    source: str = ""
    accuracy_pos_ci95_mm: float | None = None
    accuracy_rot_ci95_deg: float | None = None

    def __post_init__(self):
        _check_optional(self, "accuracy_pos_ci95_mm", "accuracy_rot_ci95_deg")
        _check_nonneg(
            self,
            "accuracy_pos_rms_mm",
            "accuracy_rot_rms_deg",
            "jitter_pos_rms_mm",
            "jitter_rot_rms_deg",
            "growth_exponent",
        )
        check_positive(self.update_rate_hz, "update_rate_hz")
        _fill_volume_defaults(self)


def _check_nonneg(spec, *names: str) -> None:
    for name in names:
        value = getattr(spec, name)
        is_number = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
        if not is_number or not np.isfinite(value) or value < 0:
            raise InputError(f"{type(spec).__name__}.{name} must be a finite number >= 0; got {value!r}")


def _check_optional(spec, *names: str) -> None:
    for name in names:
        if getattr(spec, name) is not None:
            _check_nonneg(spec, name)


def _fill_volume_defaults(spec) -> None:
    if not isinstance(spec.volume, MeasurementVolume):
        raise InputError(f"volume must be a MeasurementVolume; got {type(spec.volume).__name__}")
    if spec.reference_distance_mm is None:
        object.__setattr__(spec, "reference_distance_mm", spec.volume.mid_depth_mm)
    if spec.correlation_length_mm is None:
        d0, d1 = spec.volume.depth_range_mm
        object.__setattr__(spec, "correlation_length_mm", 0.25 * (d1 - d0))
    check_positive(spec.reference_distance_mm, "reference_distance_mm")
    check_positive(spec.correlation_length_mm, "correlation_length_mm")


# Shared optical defaults, each argued in docs/simulation_parameters.md:
#  * jitter 0.09 mm: Butz et al. 2023 (Comput Assist Surg 28:2275522) measured IR-tracker jitter of
#    0.08-0.10 mm for a Spectra, a Vega and two Vicras; the middle of that range, for all presets.
#  * depth/lateral ratio 3 at mid depth: ASSUMPTION argued from triangulation (ideal pair: 2 r / b,
#    i.e. 3-6 for bar baselines of a few hundred mm at 0.6-2.4 m); the low end, so as not to
#    exaggerate the depth effect.
#  * max marker angle 90 deg: ASSUMPTION, the geometric limit (the face turns away from the bar);
#    real tool definition files set their own limit.
_OPTICAL_JITTER_MM = 0.09
_OPTICAL_DEPTH_RATIO = 3.0

POLARIS_VICRA = OpticalTrackerSpec(
    name="NDI Polaris Vicra",
    volume=_vicra_volume(),
    accuracy_rms_mm=0.25,  # Polaris Vicra User Guide rev. 2 (IL-1070100, 2005), App. A.1: 3-D RMS <= 0.25 mm
    # 0.35 mm 95 % CI: NDI's Vicra figure as commonly quoted beside the 0.25 mm (data sheet not retrieved)
    accuracy_ci95_mm=0.35,
    jitter_rms_mm=_OPTICAL_JITTER_MM,  # Butz et al. 2023, IR trackers 0.08-0.10 mm (not a data-sheet value)
    update_rate_hz=20.0,  # Vicra update rate 20 Hz (NDI; as stated in issue 3, not re-verified)
    depth_to_lateral_ratio=_OPTICAL_DEPTH_RATIO,  # assumption (triangulation argument)
    source="Vicra User Guide rev. 2 App. A (accuracy); MITK NDIPolarisVicra.stl (volume); Butz 2023 (jitter)",
)

POLARIS_SPECTRA = OpticalTrackerSpec(
    name="NDI Polaris Spectra (pyramid)",
    volume=_spectra_volume(2400.0, "Polaris Spectra pyramid"),
    accuracy_rms_mm=0.25,  # NDI Spectra 0.25 mm RMS, pyramid (as in issue 3; data sheet not retrieved)
    accuracy_ci95_mm=0.35,  # NDI Spectra pyramid 95 % CI as commonly quoted (data sheet not retrieved)
    jitter_rms_mm=_OPTICAL_JITTER_MM,  # Butz et al. 2023
    update_rate_hz=60.0,  # Spectra 60 Hz (NDI; MITK IlluminationActivationRate 20/30/60 Hz)
    depth_to_lateral_ratio=_OPTICAL_DEPTH_RATIO,
    source="issue 3 / NDI (accuracy, not retrieved); MITK SFLIST reply (volume depths); Butz 2023 (jitter)",
)

POLARIS_SPECTRA_EXTENDED = OpticalTrackerSpec(
    name="NDI Polaris Spectra (extended pyramid)",
    volume=_spectra_volume(3000.0, "Polaris Spectra extended pyramid"),
    accuracy_rms_mm=0.30,  # NDI Spectra extended pyramid ~0.30 mm RMS (issue 3; data sheet not retrieved)
    accuracy_ci95_mm=0.50,  # NDI Spectra extended pyramid 95 % CI as commonly quoted (not retrieved)
    jitter_rms_mm=_OPTICAL_JITTER_MM,
    update_rate_hz=60.0,
    depth_to_lateral_ratio=_OPTICAL_DEPTH_RATIO,
    source="issue 3 / NDI (accuracy, not retrieved); MITK SFLIST reply (volume depths); Butz 2023 (jitter)",
)

POLARIS_VEGA = OpticalTrackerSpec(
    name="NDI Polaris Vega (pyramid)",
    # ASSUMPTION: the Vega's pyramid taken equal to the Spectra's (the Vega User Guide IL-1070257 rev. 6
    # exists but its volume drawing was not readable to us).
    volume=_spectra_volume(2400.0, "Polaris Vega pyramid (Spectra geometry assumed)"),
    accuracy_rms_mm=0.12,  # Vega class 0.12 mm RMS (as in issue 3; data sheet not retrieved)
    accuracy_ci95_mm=0.20,  # Vega pyramid 95 % CI as commonly quoted (data sheet not retrieved)
    jitter_rms_mm=_OPTICAL_JITTER_MM,
    update_rate_hz=60.0,  # Vega ST 60 Hz (assumption for the class; XT models run faster)
    depth_to_lateral_ratio=_OPTICAL_DEPTH_RATIO,
    source="issue 3 (accuracy, not retrieved); Spectra volume assumed; Butz 2023 (jitter)",
)

POLARIS_VEGA_EXTENDED = OpticalTrackerSpec(
    name="NDI Polaris Vega (extended pyramid)",
    volume=_spectra_volume(3000.0, "Polaris Vega extended pyramid (Spectra geometry assumed)"),
    accuracy_rms_mm=0.15,  # ASSUMPTION: not found; 0.12 mm scaled by the Spectra's 0.30/0.25
    jitter_rms_mm=_OPTICAL_JITTER_MM,
    update_rate_hz=60.0,
    depth_to_lateral_ratio=_OPTICAL_DEPTH_RATIO,
    source="assumption (accuracy scaled from pyramid); Spectra volume assumed; Butz 2023 (jitter)",
)

AURORA_PLANAR_CUBE = EMTrackerSpec(
    name="NDI Aurora, planar FG, cube volume",
    volume=_planar_cube_volume(),
    accuracy_pos_rms_mm=0.48,  # 6-DOF, planar FG cube volume: the often-quoted NDI figure (issue 3)
    # 95 % CI beside the RMS, as commonly quoted for the planar FG cube (data sheet not retrieved)
    accuracy_pos_ci95_mm=0.88,
    accuracy_rot_ci95_deg=0.48,
    # idem. Cross-check, not the same metric: Hummel et al. 2005 (Med Phys 32:2371, abstract) found a
    # relative rotation error of 0.51 deg for a (first-generation, planar-FG) Aurora on a machined circle.
    accuracy_rot_rms_deg=0.30,
    jitter_pos_rms_mm=0.14,  # Hummel et al. 2005 (Med Phys 32:2371), Aurora positional jitter 0.14 mm
    jitter_rot_rms_deg=0.0875,  # ASSUMPTION: 0.14 mm x (0.30 deg / 0.48 mm), no measured value found
    update_rate_hz=40.0,  # Aurora 40 Hz
    source="NDI planar-FG cube figure as quoted in issue 3; Hummel 2005 (jitter); assumptions noted",
)

AURORA_TABLETOP = EMTrackerSpec(
    name="NDI Aurora, Tabletop FG",
    volume=_tabletop_volume(),
    # ASSUMPTION: the Tabletop FG data sheet could not be retrieved. Conservative values, larger than
    # the planar FG's cube-volume figure, because the tabletop volume reaches further from the coils
    # (to 600 mm) where EM accuracy is lower. Replace with the data-sheet values when available.
    accuracy_pos_rms_mm=0.80,
    # ASSUMPTION (as above). No tabletop orientation accuracy or precision was found in a searchable
    # source (NDI data sheet; Franz 2014; Maier-Hein 2012; Lugez 2015; Nijkamp 2016, whose full text
    # was not retrievable). Literature orders of magnitude: Hummel 2005, 0.51 deg relative rotation
    # error (planar Aurora); Harish 2016 (SPIE 9786), 0.31 deg in a clean field (FG not stated in the
    # abstract). Paper 000's Fig. 7 depends on it (~380 mm lever arm EMS1 -> plate): notebook 10 sweeps it.
    accuracy_rot_rms_deg=0.70,
    jitter_pos_rms_mm=0.30,  # Butz et al. 2023: Aurora jitter 0.30-0.33 mm (FG type not stated); conservative
    jitter_rot_rms_deg=0.2625,  # ASSUMPTION: 0.30 mm x (0.70 deg / 0.80 mm); no measured value found; swept
    update_rate_hz=40.0,  # Aurora 40 Hz
    source="volume: MITK NDIAuroraTabletopFG_Dome.stl; accuracy: assumption (data sheet not found); "
    "jitter: Butz 2023",
)


# --------------------------------------------------------------------------------------------------
# tools and distorters


@dataclass(frozen=True)
class ToolGeometry:
    """Marker spheres of a rigid tool in its own frame.

    Parameters
    ----------
    name : str
    p_tool_markers : array_like, shape (K, 3)
        Sphere centres in the tool frame (mm), ``K >= 3``, not collinear, no two closer than 1 mm.
    normal_tool : array_like, shape (3,)
        The tool face's normal in the tool frame (the direction the spheres are seen from).
    note : str
        Where the coordinates come from.
    """

    name: str
    p_tool_markers: np.ndarray
    normal_tool: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    note: str = ""

    def __post_init__(self):
        P = as_float_array(self.p_tool_markers, "p_tool_markers", (None, 3))
        if len(P) < 3:
            raise InputError(f"p_tool_markers needs at least 3 marker spheres for a 6-DOF tool; got {len(P)}")
        gaps = np.linalg.norm(P[:, None] - P[None], axis=-1) + np.eye(len(P)) * 1e9
        if gaps.min() < 1.0:
            raise InputError(f"p_tool_markers has spheres {gaps.min():.3g} mm apart; keep them >= 1 mm apart")
        s = np.linalg.svd(P - P.mean(0), compute_uv=False)
        if s[1] < 1e-6 * max(s[0], 1.0):
            raise DegenerateInputError(
                "p_tool_markers are collinear: the rotation about their line is undefined; "
                "add a sphere off that line"
            )
        n = as_float_array(self.normal_tool, "normal_tool", (3,))
        if np.linalg.norm(n) < 1e-9:
            raise InputError("normal_tool must be a non-zero 3-vector")
        object.__setattr__(self, "p_tool_markers", _readonly(P))
        object.__setattr__(self, "normal_tool", _readonly(n / np.linalg.norm(n)))

    @property
    def n_markers(self) -> int:
        return len(self.p_tool_markers)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


# Generic tools (OUR coordinates, not NDI's): planar, asymmetric layouts in the size range of NDI's
# passive four-sphere tools (50-90 mm between spheres), every pairwise distance distinct by >= 2 mm as
# NDI's unique-geometry rules ask. NDI's 8700339 coordinates are in a binary .rom we could not read.
GENERIC_4_MARKER_TOOL = ToolGeometry(
    "generic_4_marker",
    np.array([[0.0, 0.0, 0.0], [0.0, 88.0, 0.0], [30.0, 40.0, 0.0], [-45.0, 40.0, 0.0]]),
    note="generic passive 4-sphere tool (8700339-like size), coordinates defined by endolab",
)
GENERIC_SCOPE_TOOL = ToolGeometry(
    "generic_scope_marker",
    np.array([[0.0, 0.0, 0.0], [0.0, 120.0, 0.0], [50.0, 60.0, 0.0], [-60.0, 45.0, 0.0]]),
    note="generic larger 4-sphere marker for an endoscope head, coordinates defined by endolab",
)
GENERIC_3_MARKER_TOOL = ToolGeometry(
    "generic_3_marker",
    np.array([[0.0, 0.0, 0.0], [40.0, 0.0, 0.0], [12.0, 35.0, 0.0]]),
    note="generic small 3-sphere tool, coordinates defined by endolab",
)


# Distorter kinds: position error strength_mm and orientation error strength_deg at
# reference_distance_mm (mm) from the object. The distortion saturates inside min_distance_mm.
#  * steel_rod_416: Hummel et al. 2005 (Med Phys 32:2371): the most distorting object tested (SST 416
#    rod) gave a 4.2 mm maximum error with the rod 20 mm from the Aurora sensor.
#  * grasper, scissors: ASSUMPTION, stainless-steel instrument shafts taken equal to Hummel's SST 416 rod
#    (an upper bound: 300-series steels distort less).
#  * ultrasound_probe: ASSUMPTION, twice the rod (more conductive mass: transducer, shielding, cable).
#  * orientation: ASSUMPTION, strength_mm x (0.30 deg / 0.48 mm), the planar FG's accuracy ratio.
METAL_KINDS: dict[str, dict] = {
    "steel_rod_416": {
        "strength_mm": 4.2,
        "strength_deg": 2.625,
        "reference_distance_mm": 20.0,
        "min_distance_mm": 20.0,
    },
    "grasper": {
        "strength_mm": 4.2,
        "strength_deg": 2.625,
        "reference_distance_mm": 20.0,
        "min_distance_mm": 20.0,
    },
    "scissors": {
        "strength_mm": 4.2,
        "strength_deg": 2.625,
        "reference_distance_mm": 20.0,
        "min_distance_mm": 20.0,
    },
    "ultrasound_probe": {
        "strength_mm": 8.4,
        "strength_deg": 5.25,
        "reference_distance_mm": 20.0,
        "min_distance_mm": 20.0,
    },
}


@dataclass(frozen=True)
class MetalObject:
    """A metal object distorting an EM tracker's field near it.

    A conductive or ferromagnetic object in the generator's AC field carries eddy currents or
    magnetisation, i.e. to lowest order a secondary magnetic dipole ``m``. Its field at the sensor
    falls as ``1 / r**3`` with the dipole pattern ``3 (m . r_hat) r_hat - m``; the tracker solves for
    the pose as if the field were undisturbed, so to first order the pose error is proportional to that
    secondary field. The model therefore uses

        dp(p) = strength_mm * (r0 / max(r, r_min))**3 * (3 (m . r_hat) r_hat - m) / 2

    (magnitude ``strength_mm`` on the dipole axis at ``r = r0``), and the same law with a second
    direction ``m_rot`` for the orientation error (rotation vector, ``strength_deg``). The induced
    moment also depends on the primary field at the object (where it sits relative to the generator);
    that dependence is folded into ``strength``. See Hummel et al. 2005 for measured distance
    dependence, and Franz et al. 2014 (IEEE TMI) and Maier-Hein et al. 2012 (Med Phys) for assessment
    protocols of EM tracking in clinical settings.

    Parameters
    ----------
    kind : str
        A key of :data:`METAL_KINDS` (``"grasper"``, ``"scissors"``, ``"ultrasound_probe"``,
        ``"steel_rod_416"``) or ``"custom"`` (then give both strengths).
    position_mm : array_like, shape (3,)
        Position of the object (its effective dipole) in the tracker frame (mm).
    axis : array_like, shape (3,), optional
        Direction of the induced dipole; None: drawn from the tracker's world generator.
    strength_mm, strength_deg : float, optional
        Override the kind's position (mm) and orientation (deg) error at ``reference_distance_mm``.
    reference_distance_mm, min_distance_mm : float, optional
        Override ``r0`` and ``r_min`` (mm).
    """

    kind: str
    position_mm: np.ndarray
    axis: np.ndarray | None = None
    strength_mm: float | None = None
    strength_deg: float | None = None
    reference_distance_mm: float | None = None
    min_distance_mm: float | None = None

    def __post_init__(self):
        preset = METAL_KINDS.get(self.kind)
        if preset is None and self.kind != "custom":
            raise InputError(f"kind must be one of {sorted(METAL_KINDS)} or 'custom'; got {self.kind!r}")
        preset = preset or {"reference_distance_mm": 20.0, "min_distance_mm": 20.0}
        for name in ("strength_mm", "strength_deg", "reference_distance_mm", "min_distance_mm"):
            value = getattr(self, name)
            if value is None:
                if name not in preset:
                    raise InputError(f"MetalObject(kind='custom') needs {name}")
                value = preset[name]
            allow_zero = name.startswith("strength")
            object.__setattr__(self, name, check_positive(value, name, allow_zero=allow_zero))
        pos = as_float_array(self.position_mm, "position_mm", (3,))
        object.__setattr__(self, "position_mm", _readonly(pos))
        if self.axis is not None:
            a = as_float_array(self.axis, "axis", (3,))
            if np.linalg.norm(a) < 1e-9:
                raise InputError("axis must be a non-zero 3-vector (or None to draw it)")
            object.__setattr__(self, "axis", _readonly(a / np.linalg.norm(a)))
