"""Paper 000's steps 2-4 and the calibration they produce: fCalib (single-image calibration plus the
plate-sensor hand-eye), the :class:`ObliqueCalibration` result that corrects new poses, the stateful
:class:`ObliqueScopeCalibration` that drives steps 1-4 from any source with feedback at each step, and
one whole calibration trial (:func:`run_trial`, :class:`Trial`) on a source's observations.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ... import se3
from ..._validate import as_float_array, check_rng
from ...camera import CameraModel, project_points
from ...errors import DetectionError, InputError
from ...sim.endoscopes import ObliqueScope
from ...solvers.pnp import solve_pnp
from ...solvers.rotation_centre import CircleFit, ScrewAxis, fit_screw_axis
from ...solvers.sic import SingleImageCalibration, calibrate_single_image
from .equations import (
    corrected_camera,
    estimate_rotation_centre,
    guidance,
    o_img_exact,
    o_img_midpoint,
    pose_stack,
    rotation_angle_circle,
    rotation_angle_screw,
    wrap_rad,
)
from .params import ESTIMATORS, Params
from .simulation import T_plate_grid_default, build_scene, build_world, make_scope, plan_trial
from .sources import ListSource, Observation, SimulatedSource


@dataclass(frozen=True, eq=False)
class FCalib:
    """One fCalib calibration (paper 000 steps 2 and 4; Liu et al. 2016 [17]).

    Attributes
    ----------
    camera : CameraModel
        SIC intrinsics and radial distortion (no image rotation).
    T_ems1_cam : numpy.ndarray, shape (4, 4)
        Hand-eye: ``T_ems1_tracker T_tracker_plate T_plate_grid T_grid_cam`` (mm).
    T_cam_grid : numpy.ndarray, shape (4, 4)
        Pattern pose from SIC (mm).
    T_tracker_ems1, T_tracker_ems2 : numpy.ndarray, shape (4, 4)
        The sensors' poses at the image: the calibration's "Pose".
    rms_px : float
        SIC RMS re-projection error (px); decides the Initial Calibration.
    c_px : numpy.ndarray, shape (2,)
        Principal point (px): ``C`` of Eq. 2.
    n_corners : int
    sic : SingleImageCalibration or None
        The SIC result with its diagnostics (None when built from given intrinsics).
    """

    camera: CameraModel
    T_ems1_cam: np.ndarray
    T_cam_grid: np.ndarray
    T_tracker_ems1: np.ndarray
    T_tracker_ems2: np.ndarray
    rms_px: float
    c_px: np.ndarray
    n_corners: int
    sic: SingleImageCalibration | None = None

    @property
    def T_ems1_ems2(self) -> np.ndarray:
        """Relative sensor pose at this calibration (mm), (4, 4)."""
        return se3.inv(self.T_tracker_ems1) @ self.T_tracker_ems2

    @property
    def p_ems1_head(self) -> np.ndarray:
        """EMS2's origin in EMS1 at this calibration (Eq. 1), (3,) mm."""
        return self.T_ems1_ems2[:3, 3].copy()


def hand_eye_single(T_cam_grid, T_tracker_ems1, T_tracker_plate, T_plate_grid) -> np.ndarray:
    """fCalib's hand-eye from one image: ``T_ems1_cam = T_ems1_tracker T_tracker_plate T_plate_grid
    T_grid_cam`` (mm), (4, 4)."""
    return se3.inv(T_tracker_ems1) @ T_tracker_plate @ T_plate_grid @ se3.inv(T_cam_grid)


def fcalib(
    object_points,
    image_points,
    image_size,
    *,
    T_tracker_ems1,
    T_tracker_ems2,
    T_tracker_plate,
    T_plate_grid,
    sic_options=None,
) -> FCalib:
    """Steps 2 / 4: single-image calibration plus the plate-sensor hand-eye.

    Parameters
    ----------
    object_points : array_like, shape (N, 3)
        Detected corners in the ``grid`` frame (mm).
    image_points : array_like, shape (N, 2)
        Their pixels.
    image_size : (int, int)
    T_tracker_ems1, T_tracker_ems2, T_tracker_plate : array_like, shape (4, 4)
        Sensor poses at the image (mm).
    T_plate_grid : array_like, shape (4, 4)
        The plate's sensor-to-pattern transform (known from manufacture).
    sic_options : dict, optional
        Passed to :func:`endolab.solvers.sic.calibrate_single_image` (``on_reject`` defaults to
        ``"raise"``: a rejected SIC raises :class:`~endolab.solvers.sic.SICRejectedError` naming the gate).

    Returns
    -------
    FCalib
    """
    sic = calibrate_single_image(object_points, image_points, image_size, **(sic_options or {}))
    X = hand_eye_single(sic.T_cam_grid, T_tracker_ems1, T_tracker_plate, T_plate_grid)
    return FCalib(
        sic.camera,
        X,
        sic.T_cam_grid,
        np.asarray(T_tracker_ems1, float),
        np.asarray(T_tracker_ems2, float),
        float(sic.rms_px),
        np.asarray(sic.c_px, float),
        int(np.count_nonzero(sic.inliers)),
        sic,
    )


# ==================================================================================================
# the calibration result
# ==================================================================================================


@dataclass(frozen=True, eq=False)
class ObliqueCalibration:
    """A completed oblique-scope calibration (steps 1-4) and everything needed to correct new poses.

    Attributes
    ----------
    circle : CircleFit
        Step 1, Wu's RANSAC: ``circle.centre`` is ``O_EMS1`` (mm, EMS1).
    screw : ScrewAxis
        The screw axis of the same step-1 samples from full relative poses (beyond the paper).
    calibrations : (FCalib, FCalib)
        Pose 1 and Pose 2.
    initial_index : int
        0 or 1: the one with the smaller SIC RMS (Initial Calibration / Initial Pose).
    image_size : (int, int)
    axis_tip_ems1 : numpy.ndarray, shape (3,)
        The rotation axis in EMS1, oriented towards the tip (from the hand-eye's camera position).
    timings_s : dict
    """

    circle: CircleFit
    screw: ScrewAxis
    calibrations: tuple
    initial_index: int
    image_size: tuple
    axis_tip_ems1: np.ndarray
    timings_s: dict = field(default_factory=dict)
    p_sweep_mm: np.ndarray | None = None

    @property
    def o_ems1(self) -> np.ndarray:
        """``O_EMS1`` (mm), (3,)."""
        return self.circle.centre

    @property
    def initial(self) -> FCalib:
        """The Initial Calibration."""
        return self.calibrations[self.initial_index]

    def angle(self, T_ems1_ems2, method: str = "circle") -> np.ndarray:
        """Signed head angle(s) (rad) of relative poses from the Initial Pose.

        Parameters
        ----------
        T_ems1_ems2 : array_like, shape (N, 4, 4) or (4, 4)
        method : {"circle", "circle_axis", "screw"}
            ``"circle"``: the paper (circle plane, Eq. 6); ``"circle_axis"``: circle magnitude signed
            about :attr:`axis_tip_ems1`; ``"screw"``: full rotations about the screw axis.

        Returns
        -------
        numpy.ndarray, shape (N,)
        """
        T = pose_stack(T_ems1_ems2, "T_ems1_ems2")
        T0 = self.initial.T_ems1_ems2
        if method == "circle":
            return rotation_angle_circle(self.circle, T0[:3, 3], T[:, :3, 3])
        if method == "circle_axis":
            return rotation_angle_circle(self.circle, T0[:3, 3], T[:, :3, 3], signed_about=self.axis_tip_ems1)
        if method == "screw":
            return rotation_angle_screw(self.axis_tip_ems1, T0[:3, :3], T[:, :3, :3])
        raise InputError(f"method must be 'circle', 'circle_axis' or 'screw'; got {method!r}")

    @property
    def theta12_rad(self) -> dict:
        """Signed head angle from Pose 1 to Pose 2 by each angle method (rad)."""
        a, b = (c.T_ems1_ems2 for c in self.calibrations)
        return {m: float(wrap_rad(self.angle(b, m)[0] - self.angle(a, m)[0])) for m in ("circle", "screw")}

    def o_img(self, which: str = "eq2", angle: str = "circle") -> np.ndarray:
        """``O_IMG`` (px): ``"eq2"`` (Eq. 2), ``"exact"`` (signed two-point solution), ``"image_centre"``,
        ``"principal_point"`` (the Initial Calibration's, Wu et al.)."""
        c1, c2 = (c.c_px for c in self.calibrations)
        if which == "eq2":
            return o_img_midpoint(c1, c2)
        if which == "exact":
            return o_img_exact(c1, c2, wrap_rad(self.theta12_rad[angle]))
        if which == "image_centre":
            w, h = self.image_size
            return np.array([(w - 1) / 2.0, (h - 1) / 2.0])
        if which == "principal_point":
            return self.initial.c_px.copy()
        raise InputError(f"which must be 'eq2', 'exact', 'image_centre' or 'principal_point'; got {which!r}")

    def estimator(self, name: str) -> tuple[np.ndarray, str]:
        """``(O_IMG, angle method)`` of an estimator of :data:`ESTIMATORS`."""
        if name not in ESTIMATORS:
            raise InputError(f"estimator must be one of {sorted(ESTIMATORS)}; got {name!r}")
        which, method = ESTIMATORS[name]
        return self.o_img(which, "screw" if method == "screw" else "circle"), method

    def camera_at(self, theta_head_rad: float, estimator: str = "paper") -> CameraModel:
        """The corrected camera ``R_theta,O K`` (Eq. 3-5) for a head angle from the Initial Pose."""
        o, _ = self.estimator(estimator)
        return corrected_camera(self.initial.camera, theta_head_rad, o)

    def project(
        self,
        p_grid,
        T_tracker_ems1,
        T_tracker_ems2,
        T_tracker_plate,
        T_plate_grid,
        *,
        estimator: str = "paper",
        correct: bool = True,
    ) -> tuple[np.ndarray, float]:
        """Rotation-corrected projection of pattern points through the EM chain (the ``"em_chain"``
        reading of Experiment 3, a scenario beyond the paper).

        ``p_cam = T_cam_ems1 T_ems1_tracker T_tracker_plate T_plate_grid p_grid`` with the Initial
        Calibration's hand-eye, then ``u = R_theta,O K distort(p_cam)``.

        Parameters
        ----------
        p_grid : array_like, shape (N, 3)
        T_tracker_ems1, T_tracker_ems2, T_tracker_plate : array_like, shape (4, 4)
            Current sensor poses (mm).
        T_plate_grid : array_like, shape (4, 4)
        estimator : str
            A key of :data:`ESTIMATORS`.
        correct : bool
            False: the Initial Calibration without rotation correction (Fig. 9b).

        Returns
        -------
        (pixels, theta_rad) : (numpy.ndarray (N, 2), float)
        """
        o, method = self.estimator(estimator)
        theta = float(self.angle(se3.inv(T_tracker_ems1) @ T_tracker_ems2, method)[0])
        cam = corrected_camera(self.initial.camera, theta, o) if correct else self.initial.camera
        T_cam_grid = (
            se3.inv(self.initial.T_ems1_cam) @ se3.inv(T_tracker_ems1) @ T_tracker_plate @ T_plate_grid
        )
        p = se3.transform_points(T_cam_grid, as_float_array(p_grid, "p_grid", (None, 3)))
        return project_points(p, cam, behind="nan", outside="nan"), theta

    def plate_pose_from_image(
        self, object_points, image_points, T_tracker_ems1, T_tracker_ems2, *, estimator: str = "paper"
    ) -> np.ndarray:
        """The plate's pose in the camera from one image after a head rotation (Experiment 3's
        reference image, the ``"paper"`` reading): PnP with the Initial Calibration's intrinsics turned
        to the image's measured angle, ``R_theta,O K`` (Eq. 3-5).

        The camera's extrinsics do not change with the head's rotation (the paper: "the extrinsic
        parameters and distortion coefficient are not supposed to change with rotation"), so with the
        scope and the plate held still this pose holds for every image of the experiment.

        Parameters
        ----------
        object_points : array_like, shape (N, 3)
            Detected corners in the ``grid`` frame (mm).
        image_points : array_like, shape (N, 2)
            Their pixels.
        T_tracker_ems1, T_tracker_ems2 : array_like, shape (4, 4)
            The two sensors at the image (mm): its head angle from the Initial Pose.
        estimator : str
            A key of :data:`ESTIMATORS` (``O_IMG`` and the angle method).

        Returns
        -------
        numpy.ndarray, shape (4, 4)
            ``T_cam_grid`` (mm).
        """
        o, method = self.estimator(estimator)
        theta = float(self.angle(se3.inv(T_tracker_ems1) @ T_tracker_ems2, method)[0])
        cam = corrected_camera(self.initial.camera, theta, o)
        return solve_pnp(object_points, image_points, cam).T_cam_grid

    def project_from_pose(
        self, p_grid, T_tracker_ems1, T_tracker_ems2, T_cam_grid, *, estimator: str = "paper", correct=True
    ) -> tuple[np.ndarray, float]:
        """Rotation-corrected projection of pattern points at a known plate pose (the ``"paper"``
        reading of Experiment 3: corners "based on O_IMG, theta, and the Initial Calibration").

        ``u = R_theta,O K distort(T_cam_grid p_grid)``, ``theta`` from the two sensors (Eq. 6 / circle
        plane); no plate sensor: EM error enters through ``theta`` only.

        Parameters
        ----------
        p_grid : array_like, shape (N, 3)
        T_tracker_ems1, T_tracker_ems2 : array_like, shape (4, 4)
            Current sensor poses (mm).
        T_cam_grid : array_like, shape (4, 4)
            The plate's pose in the camera (:meth:`plate_pose_from_image`).
        estimator : str
            A key of :data:`ESTIMATORS`.
        correct : bool
            False: the Initial Calibration without rotation correction.

        Returns
        -------
        (pixels, theta_rad) : (numpy.ndarray (N, 2), float)
        """
        o, method = self.estimator(estimator)
        theta = float(self.angle(se3.inv(T_tracker_ems1) @ T_tracker_ems2, method)[0])
        cam = corrected_camera(self.initial.camera, theta, o) if correct else self.initial.camera
        p = se3.transform_points(
            se3.check_T(T_cam_grid, "T_cam_grid"), as_float_array(p_grid, "p_grid", (None, 3))
        )
        return project_points(p, cam, behind="nan", outside="nan"), theta

    def summary(self) -> dict:
        """Plain numbers of the calibration (mm, px, deg)."""
        th = self.theta12_rad
        return {
            "O_EMS1_mm": self.o_ems1.round(3).tolist(),
            "distance_mean_mm": self.circle.radius_mm,
            "distance_sd_mm": self.circle.distance_sd_mm,
            "arc_deg": self.circle.arc_deg,
            "C1_px": self.calibrations[0].c_px.round(3).tolist(),
            "C2_px": self.calibrations[1].c_px.round(3).tolist(),
            "O_IMG_eq2_px": self.o_img("eq2").round(3).tolist(),
            "O_IMG_exact_px": self.o_img("exact", "screw").round(3).tolist(),
            "theta12_deg": math.degrees(th["circle"]),
            "theta12_screw_deg": math.degrees(th["screw"]),
            "sic_rms_px": [c.rms_px for c in self.calibrations],
            "initial": self.initial_index + 1,
        }


def _axis_towards_tip(screw: ScrewAxis, circle: CircleFit, X: np.ndarray) -> np.ndarray:
    """The screw axis direction in EMS1, oriented from ``O_EMS1`` towards the camera (the tip)."""
    u = screw.direction / np.linalg.norm(screw.direction)
    return u if (X[:3, 3] - circle.centre) @ u > 0 else -u


def calibrate_from(
    p_sweep_T_ems1_ems2,
    cal1: FCalib,
    cal2: FCalib,
    *,
    rng,
    image_size,
    n_loops: int = 2000,
    min_points: int = 30,
    min_arc_deg: float = 90.0,
) -> ObliqueCalibration:
    """Steps 1 and 4 as a function: the calibration from the step-1 relative poses and two fCalibs.

    Parameters
    ----------
    p_sweep_T_ems1_ems2 : array_like, shape (N, 4, 4)
        ``T_ems1_ems2`` during the head sweep (Eq. 1 with the full pose).
    cal1, cal2 : FCalib
        Pose 1 and Pose 2.
    rng : numpy.random.Generator
        For Wu's RANSAC.
    image_size : (int, int)
    n_loops, min_points, min_arc_deg
        As in :func:`estimate_rotation_centre`.

    Returns
    -------
    ObliqueCalibration
    """
    T = pose_stack(p_sweep_T_ems1_ems2, "p_sweep_T_ems1_ems2")
    T = T[np.isfinite(T).all(axis=(1, 2))]
    t0 = time.perf_counter()
    circle = estimate_rotation_centre(
        T[:, :3, 3], rng=rng, n_loops=n_loops, min_points=min_points, min_arc_deg=min_arc_deg
    )
    t1 = time.perf_counter()
    screw = fit_screw_axis(T, min_arc_deg=min_arc_deg)
    t2 = time.perf_counter()
    init = 0 if cal1.rms_px <= cal2.rms_px else 1
    axis = _axis_towards_tip(screw, circle, (cal1, cal2)[init].T_ems1_cam)
    return ObliqueCalibration(
        circle,
        screw,
        (cal1, cal2),
        init,
        tuple(image_size),
        axis,
        {"ransac_s": t1 - t0, "screw_s": t2 - t1},
        T[:, :3, 3].copy(),
    )


# ==================================================================================================
# feedback and the stateful driver
# ==================================================================================================


@dataclass(frozen=True)
class Feedback:
    """What the calibration says after an input (never printed by the library: show it yourself).

    Attributes
    ----------
    step : str
        ``"rotation_centre"``, ``"pose1"``, ``"guide"``, ``"pose2"`` or ``"complete"``.
    ok : bool
        The input was accepted (for ``"guide"``: the head is within tolerance).
    message : str
        A sentence for the user.
    values : dict
        The numbers behind the message.
    """

    step: str
    ok: bool
    message: str
    values: dict = field(default_factory=dict)


class ObliqueScopeCalibration:
    """Drive paper 000's steps 1-4 from any source, with feedback at each step.

    Parameters
    ----------
    pattern : CharucoBoard
        The plate pattern (absolute corner ids on any partial view).
    T_plate_grid : array_like, shape (4, 4)
        The plate sensor-to-pattern transform (mm).
    image_size : (int, int)
    rng : numpy.random.Generator
        For Wu's RANSAC.
    n_loops, min_points, min_arc_deg : see :func:`estimate_rotation_centre`.
    target_deg, tolerance_deg : float
        Step 3's target (180 +/- 5 deg).
    sic_options : dict, optional
        For :func:`endolab.solvers.sic.calibrate_single_image`.

    Examples
    --------
    >>> cal = ObliqueScopeCalibration(params.pattern, T_plate_grid, (1280, 720), rng=rng)  # doctest: +SKIP
    >>> for fb in cal.run(SessionSource("data/oblique_000")):  # doctest: +SKIP
    ...     print(fb.message)
    """

    def __init__(
        self,
        pattern,
        T_plate_grid,
        image_size,
        *,
        rng,
        n_loops: int = 2000,
        min_points: int = 30,
        min_arc_deg: float = 90.0,
        target_deg: float = 180.0,
        tolerance_deg: float = 5.0,
        sic_options=None,
    ):
        self.pattern, self.image_size = pattern, tuple(image_size)
        self.T_plate_grid = se3.check_T(T_plate_grid, "T_plate_grid")
        self.rng = check_rng(rng)
        self.n_loops, self.min_points, self.min_arc_deg = int(n_loops), int(min_points), float(min_arc_deg)
        self.target_deg, self.tolerance_deg = float(target_deg), float(tolerance_deg)
        self.sic_options = dict(sic_options or {})
        self._sweep: list[np.ndarray] = []
        self.circle: CircleFit | None = None
        self.calibrations: list[FCalib] = []
        self.result: ObliqueCalibration | None = None
        self.log: list[Feedback] = []

    # ---- step 1 ------------------------------------------------------------------------------------
    def add_sweep_sample(self, T_tracker_ems1, T_tracker_ems2) -> None:
        """Add one step-1 sample (both sensors at one poll); samples with a missing sensor are skipped."""
        T = (
            se3.inv(np.asarray(T_tracker_ems1, float)) @ np.asarray(T_tracker_ems2, float)
            if np.isfinite(T_tracker_ems1).all() and np.isfinite(T_tracker_ems2).all()
            else None
        )
        if T is not None:
            self._sweep.append(T)

    def finish_sweep(self) -> Feedback:
        """Step 1: fit ``O_EMS1``; on bad input (too few samples, an arc under ``min_arc_deg``) the
        feedback says what to do and no centre is kept."""
        P = np.array([T[:3, 3] for T in self._sweep]).reshape(-1, 3)
        t0 = time.perf_counter()
        try:
            circle = estimate_rotation_centre(
                P,
                rng=self.rng,
                n_loops=self.n_loops,
                min_points=self.min_points,
                min_arc_deg=self.min_arc_deg,
            )
        except InputError as exc:  # DegenerateInputError is an InputError
            return self._say(
                Feedback("rotation_centre", False, f"step 1 not accepted: {exc}", {"n_samples": len(P)})
            )
        dt = time.perf_counter() - t0
        self.circle = circle
        o = circle.centre
        msg = (
            f"step 1: O_EMS1 = ({o[0]:.1f}, {o[1]:.1f}, {o[2]:.1f}) mm, EMS2 at {circle.radius_mm:.1f} +/- "
            f"{circle.distance_sd_mm:.1f} mm from it, {len(P)} samples over {circle.arc_deg:.0f} deg "
            f"(RANSAC {self.n_loops} loops, {dt:.2f} s). Now take the first plate image (step 2)."
        )
        return self._say(
            Feedback(
                "rotation_centre", True, msg, {"O_EMS1_mm": o.tolist(), "ransac_s": dt, "n_samples": len(P)}
            )
        )

    # ---- steps 2-4 ---------------------------------------------------------------------------------
    def angle_from_pose1(self, T_tracker_ems1, T_tracker_ems2) -> float:
        """Signed head angle (rad) from Pose 1 by the paper's method (circle plane, Eq. 6)."""
        if self.circle is None or not self.calibrations:
            raise InputError("the angle from Pose 1 needs step 1 and step 2 first")
        p = (se3.inv(np.asarray(T_tracker_ems1, float)) @ np.asarray(T_tracker_ems2, float))[:3, 3]
        return float(rotation_angle_circle(self.circle, self.calibrations[0].p_ems1_head, p)[0])

    def guide(self, T_tracker_ems1, T_tracker_ems2) -> Feedback:
        """Step 3: how far and which way to turn the head to reach the target from Pose 1."""
        th = self.angle_from_pose1(T_tracker_ems1, T_tracker_ems2)
        ok, rem, msg = guidance(th, target_deg=self.target_deg, tolerance_deg=self.tolerance_deg)
        return self._say(Feedback("guide", ok, msg, {"theta_deg": math.degrees(th), "remaining_deg": rem}))

    def add_image(self, image, T_tracker_ems1, T_tracker_ems2, T_tracker_plate) -> Feedback:
        """Steps 2 and 4: an fCalib image with the three sensor poses at it.

        The first accepted image is Pose 1; the second is accepted only within ``target +/-
        tolerance`` of Pose 1 (otherwise the feedback says how to turn the head) and completes the
        calibration (:attr:`result`).
        """
        step = "pose1" if not self.calibrations else "pose2"
        if self.circle is None:
            return self._say(Feedback(step, False, "record the head rotation first (step 1)"))
        poses = [np.asarray(T, float) for T in (T_tracker_ems1, T_tracker_ems2, T_tracker_plate)]
        if not all(np.isfinite(T).all() for T in poses):
            return self._say(Feedback(step, False, "a sensor was not tracked at this image; take it again"))
        if step == "pose2":
            fb = self.guide(poses[0], poses[1])
            if not fb.ok:
                return self._say(Feedback(step, False, "Pose 2 not accepted: " + fb.message, fb.values))
        try:
            cal = self._fcalib(image, poses)
        except (InputError, DetectionError) as exc:
            msg = f"{step}: calibration image not accepted: {exc}"
            return self._say(Feedback(step, False, msg, {"error": type(exc).__name__}))
        self.calibrations.append(cal)
        return self._say(self._after_image(step, cal))

    def _fcalib(self, image, poses) -> FCalib:
        det = image if hasattr(image, "object_points") else self.pattern.detect(image)
        return fcalib(
            det.object_points,
            det.image_points,
            self.image_size,
            T_tracker_ems1=poses[0],
            T_tracker_ems2=poses[1],
            T_tracker_plate=poses[2],
            T_plate_grid=self.T_plate_grid,
            sic_options=self.sic_options,
        )

    def _after_image(self, step: str, cal: FCalib) -> Feedback:
        vals = {"sic_rms_px": cal.rms_px, "c_px": cal.c_px.tolist(), "n_corners": cal.n_corners}
        if step == "pose1":
            return Feedback(
                step,
                True,
                f"Pose 1 recorded: SIC RMS {cal.rms_px:.2f} px over {cal.n_corners} "
                f"corners, principal point ({cal.c_px[0]:.1f}, {cal.c_px[1]:.1f}) px. Now rotate the "
                f"camera head {self.target_deg:g} deg (step 3).",
                vals,
            )
        self.result = calibrate_from(
            np.array(self._sweep),
            *self.calibrations,
            rng=self.rng,
            image_size=self.image_size,
            n_loops=self.n_loops,
            min_points=self.min_points,
            min_arc_deg=self.min_arc_deg,
        )
        r = self.result
        o, th = r.o_img("eq2"), math.degrees(abs(r.theta12_rad["circle"]))
        msg = (
            f"Pose 2 recorded ({th:.1f} deg from Pose 1): O_IMG = ({o[0]:.1f}, {o[1]:.1f}) px (Eq. 2); "
            f"Initial Calibration = Pose {r.initial_index + 1} (SIC RMS {r.initial.rms_px:.2f} px). "
            "Calibration complete."
        )
        return Feedback("complete", True, msg, {**vals, **r.summary()})

    def _say(self, fb: Feedback) -> Feedback:
        self.log.append(fb)
        return fb

    # ---- a whole run -------------------------------------------------------------------------------
    def run(self, source, *, on_feedback=None) -> list[Feedback]:
        """Consume a source's observations (sweep, pose1, adjust..., pose2; later ones are ignored here)
        and return the feedback of every step.

        A refused Pose 1 or Pose 2 is taken again from the source's next observation of that label (a
        live source asks for it again); the run ends when the calibration is complete or the source
        has no more observations.

        Parameters
        ----------
        source : object with ``observations()``
            Any source of :class:`~.sources.Observation` (recorded, emulated, live, a list).
        on_feedback : callable, optional
            Called with each :class:`Feedback` as soon as it is made (progress, step 3's guidance).
        """
        out = []

        def say(fb: Feedback) -> None:
            out.append(fb)
            if on_feedback is not None:
                on_feedback(fb)

        swept = False
        for ob in source.observations():
            if ob.kind == "sweep":
                self.add_sweep_sample(ob.T_tracker_ems1, ob.T_tracker_ems2)
                continue
            if not swept:
                say(self.finish_sweep())
                swept = True
            if ob.label == "pose1" and not self.calibrations:
                say(self.add_image(ob.image, ob.T_tracker_ems1, ob.T_tracker_ems2, ob.T_tracker_plate))
            elif ob.label == "adjust" and self.calibrations:
                say(self.guide(ob.T_tracker_ems1, ob.T_tracker_ems2))
            elif ob.label == "pose2" and self.calibrations and self.result is None:
                say(self.add_image(ob.image, ob.T_tracker_ems1, ob.T_tracker_ems2, ob.T_tracker_plate))
                if self.result is not None:
                    break
        return out


# ==================================================================================================
# one calibration trial
# ==================================================================================================


@dataclass(frozen=True, eq=False)
class Trial:
    """One calibration trial: its observations, the calibration (or None), feedback, plan and scope."""

    observations: list
    calibration: ObliqueCalibration | None
    feedback: list
    scope: ObliqueScope
    T_plate_grid: np.ndarray
    label: str = ""
    pattern: object = None

    def still(self, label: str) -> Observation:
        """The last observation labelled ``label`` (``"pose1"``, ``"pose2"``, ...)."""
        return [o for o in self.observations if o.label == label][-1]

    def theta_true(self, label: str) -> float:
        """The simulated head angle (rad) at the last observation labelled ``label``."""
        return float(self.still(label).truth["theta_head_rad"])


def run_trial(
    params: Params,
    index: int,
    *,
    target_deg: float | None = None,
    exp3: bool = False,
    tracker=None,
    source=None,
) -> Trial:
    """Simulate (or replay, with ``source``) one calibration trial and calibrate it.

    Parameters
    ----------
    params : Params
    index : int
        Trial number (0-based): sets the Pose-1 angle.
    target_deg : float, optional
        Pose-2 target (Experiment 2); the calibration then accepts Pose 2 within tolerance of it.
    exp3 : bool
        Append Experiment 3's images (the recording plan).
    tracker : EMTracker, optional
        The shared EM world (:func:`build_world`).
    source : SessionSource or EmulatorSource, optional
        Use its observations instead of direct simulation.
    """
    tracker = tracker or build_world(params)
    scope = make_scope(params)
    if source is None:
        plan = plan_trial(params, index, target_deg=target_deg, exp3=exp3, tracker=tracker)
        source = SimulatedSource(params, plan, build_scene(plan, tracker, seed=params.seed))
    obs = list(source.observations())
    cal = ObliqueScopeCalibration(
        params.pattern,
        T_plate_grid_default(params),
        params.image_size,
        rng=np.random.default_rng([params.seed, 19, index]),
        n_loops=params.ransac_loops,
        target_deg=target_deg or params.target_deg,
        tolerance_deg=params.tolerance_deg,
        sic_options={"on_reject": "return"},
    )
    fb = cal.run(ListSource(obs))
    return Trial(
        obs, cal.result, fb, scope, T_plate_grid_default(params), f"trial {index + 1}", params.pattern
    )
