"""Paper 002's set-up as parameters (:class:`Params`), its published numbers (:data:`PUBLISHED`), the
progressive schemes compared (:data:`VARIANTS`) and the named constants of the simulated session.

Every parameter carries the paper's value and where it is stated, or is marked ASSUMPTION.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import InputError


@dataclass(frozen=True)
class Params:
    """Every parameter of the experiment, with its source (paper 002 section, or ASSUMPTION)."""

    seed: int = 2019  # ASSUMPTION: any fixed seed (the paper's year)
    n_frames: int = 70  # paper 4: "A total of 70 frames"
    n_iterations: int = 60  # paper Figs. 5-6: 60 iterations
    cone_angle_deg: float = 60.0  # paper 2.2 / Fig. 2: "the rotation angle is about 60 deg" (full aperture)
    distance_mm: tuple = (80.0, 120.0)  # ASSUMPTION: camera-to-dot distance, not given
    aim_radius_mm: float = 10.0  # ASSUMPTION: the apex is "roughly located at the dot" (paper 2.2)
    max_roll_deg: float = 30.0  # ASSUMPTION: roll of the scope about its axis between views
    dot_diameter_mm: float = 1.0  # paper 2.1: "the diameter of the dot was set as 1 mm"
    baseline_mm: float = 60.0  # paper 2.1: "baseline is 6 cm" (STEREO_002)
    dwell_s: float = 0.5  # ASSUMPTION: the scope is held still for each frame
    move_s: float = 0.5  # ASSUMPTION: transit between views
    tremor: bool = True  # hand-held scope: physiological tremor (endolab.sim.motions defaults)
    blur_sigma_px: float = 0.7  # ASSUMPTION: optics PSF of a small CMOS camera
    noise_sigma_dn: float = 2.0  # ASSUMPTION: sensor noise (grey levels)
    smoothing_sigma_px: float = 1.0  # paper 2.2 "smoothed"; ASSUMPTION: the kernel's width
    roi_px: int = 64  # stored/processed window around the dot (px); see sources.record_dataset
    board_inner: tuple = (9, 6)  # ASSUMPTION: checkerboard of 9 x 6 inner corners (OpenCV's sample)
    board_square_mm: float = 4.0  # ASSUMPTION: square size fitting both 640 x 480 views at 110-150 mm
    n_board_views: int = 12  # ASSUMPTION: views for the stereo calibration
    pointer_length_mm: float = 150.0  # ASSUMPTION: marker-to-tip length of the probe
    n_pivot_poses: int = 120  # ASSUMPTION: pivot-calibration samples (8 s at 15 Hz)
    n_probe_samples: int = 30  # ASSUMPTION: samples averaged while the probe rests on the dot (2 s)
    outlier_iteration: int = 5  # paper 4: the outlier at the 5th iteration
    outlier_rot_deg: float = 5.0  # ASSUMPTION: size of the wrong marker pose (the paper gives none)
    outlier_trans_mm: float = 10.0  # ASSUMPTION: idem
    tolerance_mm: float = 2.0  # ASSUMPTION: operator's forward-error tolerance (the paper sets none)
    tolerance_px: float = 2.0  # ASSUMPTION: operator's backward-error tolerance
    n_test_frames: int = 10  # ASSUMPTION: the 70 - 60 frames not plotted are the base/test frames

    def __post_init__(self):
        if self.n_iterations + self.n_test_frames != self.n_frames:
            raise InputError(
                f"n_frames ({self.n_frames}) must equal n_iterations ({self.n_iterations}) + n_test_frames "
                f"({self.n_test_frames})"
            )
        if not 3 <= self.outlier_iteration <= self.n_iterations:
            raise InputError(f"outlier_iteration must be in [3, n_iterations]; got {self.outlier_iteration}")


PUBLISHED = {
    "min_forward_error_mm": 1.32,  # paper 4 / abstract
    "min_backward_error_px": 0.86,  # paper 4 / abstract
    "min_error_iteration": 8,  # paper 4: "at the 8th iteration" (both minima)
    "outlier_iteration": 5,  # paper 4
    "outlier_forward_error_mm": 41.95,  # paper 4
    "outlier_backward_error_px": 39.77,  # paper 4
    "n_frames": 70,  # paper 4
    "n_iterations_plotted": 60,  # Figs. 5-6
}
"""Paper 002's reported numbers (section 4 and the abstract)."""

VARIANTS = {
    "paper": "paper: LM from X = I, q = 0 at iteration 3, warm starts, plain least squares",
    "closed_form_start": "paper's LM, started at iteration 5 from endolab's closed form",
    "endolab_robust": "endolab ProgressiveInvariantPoint: closed form, warm starts, Cauchy loss + flagging",
    "paper_restart": "paper 4, reading A: a jump in the forward error restarts LM from the last good "
    "estimate; the frame stays in the buffer",
    "paper_recovery": "paper 4, reading B (the text's): a jump in the forward error drops the frame and "
    "restarts LM from the last good estimate",
}
"""The progressive schemes compared (each is also run on the data without the injected outlier).

The paper's scheme is ``"paper"`` read literally (plain least squares on every frame), and its recovery
from an outlier (section 4: "the procedure can be reinitialized with a reasonable value from a previous
iteration without outlier data") read two ways: ``"paper_restart"`` (only the start value is reset) and
``"paper_recovery"`` (the frame is dropped as well); see :func:`~.calibration.paper_recovery_progressive`."""

DIVOT_MM = np.array([60.0, 30.0, 0.0])
"""ASSUMPTION: a pivot divot on the table next to the dot (world mm)."""

T_PIVOT_S, T_PROBE_S, T_SCOPE_S = (0.0, 8.0), (8.5, 10.5), 12.0
"""The session's timeline (s): the pointer pivots, then rests on the dot; the scope's views start."""

EXPERIMENT = "progressive_002"
"""The ``experiment`` label of the recorded session's manifest."""


# ---- the error sources the idealised simulation leaves out (issue 15, item 4) -----------------------

WEBCAM_CALIBRATION_RMS_PX = 0.301
"""Reprojection RMS (px) of a real 640 x 480 webcam's checkerboard calibration: SciKit-Surgery bard-data
(``data/bard_webcam_640x480``; :data:`~endolab.sim.endoscopes.STEREO_002`'s cameras are modelled on this
webcam), :func:`~endolab.solvers.camera_calib.calibrate_camera` on the 10 views it does not flag (views 10
and 11 reproject at about 3.5 px; with them the RMS is 1.41 px, :data:`WEBCAM_CALIBRATION_RMS_ALL_PX`).
``tests/test_exp_progressive.py`` recomputes both from the data."""

WEBCAM_CALIBRATION_RMS_ALL_PX = 1.411
"""The same webcam's calibration RMS (px) on all 12 views, the two flagged ones included."""

TRACKER_FRAME_S = 1.0 / 60.0
"""One Polaris Spectra frame (s): 60 Hz (:data:`~endolab.sim.trackers.POLARIS_SPECTRA`, paper 2.1's
tracker)."""

LANDING_DISTRIBUTIONS = ("uniform", "gaussian")
"""How the probe's tip lands around the dot's centre (:class:`ErrorSources`)."""


@dataclass(frozen=True)
class ErrorSources:
    """The error sources the idealised simulation leaves out, each with its source.

    The defaults are sourced values (or today's behaviour, zero, where no source exists: said so per
    field); :meth:`none` is today's idealised simulation (every source off), which is what the recorded
    session ``data/progressive_002`` holds. They act on simulated acquisitions only
    (:func:`~.sources.simulate_acquisition`); no default is chosen to reach a published number, and the
    combinations the notebook reports are never adopted.

    Attributes
    ----------
    landing_mm : float
        Where the pointer's tip lands on the dot when the operator probes it (paper 3): a lateral offset in
        the table's plane, drawn once per session. ``"uniform"``: uniform over a disc of this radius;
        ``"gaussian"``: isotropic, this standard deviation per axis (mm). Default 0.5 mm, the radius of the
        paper's 1 mm dot (paper 2.1): the operator sees the tip touch the dot, not where on it.
    landing_distribution : {"uniform", "gaussian"}
    corner_sigma_px : float
        Standard deviation per axis (px) of Gaussian noise added to every detected checkerboard corner
        before the stereo calibration (paper 2.2: OpenCV's checkerboard method on a hand-made rig; the
        renderer's corners give 0.035 px RMS). The calibration RMS is about ``sqrt(2)`` times it. Default
        :data:`WEBCAM_CALIBRATION_RMS_PX` / sqrt(2): the RMS a real calibration of the same 640 x 480
        webcam reaches.
    sync_offset_s : float
        Constant time (s) by which each image is later than the marker pose it is paired with. Default 0:
        no source for the paper's rig (the paper pairs them "at the same time", 2.2; PLUS's documentation of
        temporal calibration says device-to-host delays differ by "up to a few hundred milliseconds").
    sync_jitter_s : float
        Each image is also later by a uniform draw in ``[0, sync_jitter_s)``. Default one tracker frame
        (:data:`TRACKER_FRAME_S`): without hardware synchronisation the pose paired with an image is the
        tracker's latest frame. The scope moves meanwhile with the hand's tremor (held still) or its
        transit between views.
    defocus_sigma_px : float
        Extra Gaussian blur (px) of the dot's images that the detector does not know (a fixed-focus mini
        camera out of focus). Default 0: no source (today's).
    specular_dn : float
        Peak grey levels of a specular highlight (Blinn-Phong) on the glossy paper and dot, lit by a point
        light at the rig's centre between the cameras, added before blur and noise. Default 0: no source for
        the paper's lighting or paper (today's).
    specular_exponent : float
        The highlight's Blinn-Phong exponent. ASSUMPTION: 20, a broad lobe of glossy paper (no source).
    """

    landing_mm: float = 0.5
    landing_distribution: str = "uniform"
    corner_sigma_px: float = WEBCAM_CALIBRATION_RMS_PX / math.sqrt(2.0)
    sync_offset_s: float = 0.0
    sync_jitter_s: float = TRACKER_FRAME_S
    defocus_sigma_px: float = 0.0
    specular_dn: float = 0.0
    specular_exponent: float = 20.0

    def __post_init__(self):
        for name in (
            "landing_mm",
            "corner_sigma_px",
            "sync_offset_s",
            "sync_jitter_s",
            "defocus_sigma_px",
            "specular_dn",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InputError(f"{name} must be a finite number >= 0; got {v!r}")
        if self.landing_distribution not in LANDING_DISTRIBUTIONS:
            raise InputError(
                f"landing_distribution must be one of {LANDING_DISTRIBUTIONS}; "
                f"got {self.landing_distribution!r}"
            )
        e = self.specular_exponent
        if isinstance(e, bool) or not isinstance(e, (int, float)) or not math.isfinite(e) or e <= 0:
            raise InputError(f"specular_exponent must be a finite number > 0; got {e!r}")

    @classmethod
    def none(cls) -> ErrorSources:
        """Every source off: today's idealised simulation (the recorded session's)."""
        return cls(landing_mm=0.0, corner_sigma_px=0.0, sync_jitter_s=0.0)

    @property
    def is_none(self) -> bool:
        """True if no source is on (the simulation is today's, bit for bit)."""
        return not any(
            (
                self.landing_mm,
                self.corner_sigma_px,
                self.sync_offset_s,
                self.sync_jitter_s,
                self.defocus_sigma_px,
                self.specular_dn,
            )
        )


JUMP_FACTOR = 3.0
"""The paper's recovery (section 4, :func:`~.calibration.paper_recovery_progressive`) takes a frame for an
outlier when adding it raises the monitored forward error above this factor times the last accepted
iteration's. ASSUMPTION: the paper says only "Obviously, it is an outlier input"; the notebook shows the
largest rise of the outlier-free runs and the injected outlier's rise beside it."""
