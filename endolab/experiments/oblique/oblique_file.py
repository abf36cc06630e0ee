"""Paper 000's calibration as a file, and its use: the rotation-corrected camera of a new pose.

:func:`oblique_record` turns an :class:`~.calibration.ObliqueCalibration` into a
:class:`~endolab.io.calibration_files.CalibrationRecord` (what ``endolab calibrate oblique`` writes);
:func:`read_oblique_calibration` reads it back as an :class:`ObliqueCalibrationFile`, whose
:meth:`~ObliqueCalibrationFile.camera_at` gives the camera for the two sensors' current poses: the head
angle from the Initial Pose (circle plane and Eq. 6, or the screw axis) and ``R_theta,O K`` (Eq. 3-5).

What the record holds (frames: ``ems1`` the telescope's sensor, ``ems2`` the camera head's, ``cam`` the
camera as the Initial Calibration's single-image calibration sees it; mm, px)
--------------------------------------------------------------------------------------------------------
camera
    The Initial Calibration's camera (SIC: square pixels, its radial model, no image rotation) and the
    image size. Only endolab's ``.json`` holds a division or Kannala-Brandt model.
transforms
    ``T_ems1_cam`` (the Initial Calibration's hand-eye), ``T_ems1_cam1`` and ``T_ems1_cam2`` (Pose 1's and
    Pose 2's: the camera as each single image saw it, about 180 deg apart about the optical axis, since
    the image turned with the head), ``T_ems1_ems2`` (the sensors' relative pose at the Initial Pose:
    the reference of every head angle) and ``T_cam_grid`` (the plate in the camera at the Initial
    Calibration's image).
points (endolab's ``.json`` only)
    :data:`POINTS`: ``O_EMS1``, the circle plane's normal, the rotation axis, ``O_IMG`` (Eq. 2 and
    exact) and both principal points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ... import se3
from ...camera import CameraModel
from ...errors import InputError
from .equations import corrected_camera, rotation_angle_plane, rotation_angle_screw

__all__ = ["POINTS", "ObliqueCalibrationFile", "oblique_record", "read_oblique_calibration"]

POINTS = {
    "p_ems1_rotcentre_mm": "O_EMS1: the centre of step 1's circle, in EMS1 (mm)",
    "u_ems1_circlenormal_unit": "the normal of step 1's circle plane, in EMS1 (the paper's angle)",
    "u_ems1_axis_unit": "the rotation axis in EMS1, oriented towards the tip (screw-axis fit)",
    "p_img_rotcentre_px": "O_IMG by Eq. 2, (C1 + C2) / 2 (px)",
    "p_img_rotcentreexact_px": "O_IMG from C1, C2 and the signed angle between the poses (px)",
    "p_img_principal1_px": "C1: Pose 1's principal point (px)",
    "p_img_principal2_px": "C2: Pose 2's principal point (px)",
}
"""The named points of an oblique calibration file and what each is."""

_TRANSFORMS = ("T_ems1_cam", "T_ems1_ems2")
ANGLES = ("circle", "circle_axis", "screw")
O_IMG = ("eq2", "exact")


def oblique_record(cal, *, data_sha256: str | None = None, bound=None, extra=None):
    """The calibration record of an :class:`~.calibration.ObliqueCalibration` (module docstring).

    Parameters
    ----------
    cal : ObliqueCalibration
    data_sha256 : str, optional
        Checksum of the data the calibration used.
    bound : mapping, optional
        Predicted precision (:func:`endolab.io.calibration_files.from_results`).
    extra : mapping, optional
        More provenance.

    Returns
    -------
    CalibrationRecord
        Solvers in the provenance: the other pose's SIC, the Initial Calibration's SIC (whose camera the
        record holds), step 1's circle (Wu's RANSAC) and the screw axis.
    """
    from ...io.calibration_files import from_results

    c1, c2 = cal.calibrations
    other = cal.calibrations[1 - cal.initial_index]
    transforms = {
        "T_ems1_cam": cal.initial.T_ems1_cam,
        "T_ems1_cam1": c1.T_ems1_cam,
        "T_ems1_cam2": c2.T_ems1_cam,
        "T_ems1_ems2": cal.initial.T_ems1_ems2,
    }
    n = cal.circle.normal / np.linalg.norm(cal.circle.normal)
    points = {
        "p_ems1_rotcentre_mm": cal.o_ems1,
        "u_ems1_circlenormal_unit": n,
        "u_ems1_axis_unit": cal.axis_tip_ems1 / np.linalg.norm(cal.axis_tip_ems1),
        "p_img_rotcentre_px": cal.o_img("eq2"),
        "p_img_rotcentreexact_px": cal.o_img("exact", "screw"),
        "p_img_principal1_px": c1.c_px,
        "p_img_principal2_px": c2.c_px,
    }
    prov = {
        "procedure": "oblique",
        "initial_pose": cal.initial_index + 1,
        "theta12_deg": {k: math.degrees(v) for k, v in cal.theta12_rad.items()},
        "sic_rms_px": [c1.rms_px, c2.rms_px],
        "solvers_order": "the other pose's SIC, the Initial Calibration's SIC, step 1's circle, screw axis",
        **dict(extra or {}),
    }
    return from_results(
        other.sic,
        cal.initial.sic,
        cal.circle,
        cal.screw,
        data_sha256=data_sha256,
        bound=bound,
        extra=prov,
        transforms=transforms,
        points=points,
    )


@dataclass(frozen=True, eq=False)
class ObliqueCalibrationFile:
    """An oblique-scope calibration as written by ``endolab calibrate oblique``, ready to use.

    Attributes
    ----------
    camera : CameraModel
        The Initial Calibration's camera (no image rotation).
    T_ems1_cam : numpy.ndarray, shape (4, 4)
        Its hand-eye (mm).
    T_ems1_ems2_initial : numpy.ndarray, shape (4, 4)
        The sensors' relative pose at the Initial Pose (mm): head angle 0.
    o_ems1_mm, normal_ems1, axis_tip_ems1 : numpy.ndarray, shape (3,)
        ``O_EMS1`` (mm), the circle plane's unit normal, the unit axis towards the tip (all in EMS1).
    o_img_px, o_img_exact_px : numpy.ndarray, shape (2,)
        ``O_IMG`` by Eq. 2 and the exact one (px).
    record : CalibrationRecord
        Everything the file holds (provenance included).

    Examples
    --------
    >>> cal = read_oblique_calibration("scope.json")  # doctest: +SKIP
    >>> cam = cal.camera_at(T_tracker_ems1, T_tracker_ems2)  # the camera for the head's current angle
    >>> uv = endolab.camera.project_points(p_cam, cam)  # doctest: +SKIP
    """

    camera: CameraModel
    T_ems1_cam: np.ndarray
    T_ems1_ems2_initial: np.ndarray
    o_ems1_mm: np.ndarray
    normal_ems1: np.ndarray
    axis_tip_ems1: np.ndarray
    o_img_px: np.ndarray
    o_img_exact_px: np.ndarray
    record: object

    @classmethod
    def from_record(cls, record, path="the calibration") -> ObliqueCalibrationFile:
        """Take an oblique calibration out of a record.

        Raises
        ------
        InputError
            The record lacks the camera, a transform or a point of an oblique calibration (another
            procedure's file, or one converted through a format that keeps no points).
        """
        missing = [k for k in _TRANSFORMS if k not in record.transforms]
        missing += [k for k in POINTS if k not in record.points]
        if record.K is None or record.image_size is None:
            missing.insert(0, "the camera")
        if missing:
            raise InputError(
                f"{path} is not an oblique-scope calibration (it lacks {', '.join(missing)}); make one "
                "with 'endolab calibrate oblique' and keep its .json (only endolab's format holds the points)"
            )
        p = record.points
        return cls(
            record.camera(),
            np.array(record.transforms["T_ems1_cam"]),
            np.array(record.transforms["T_ems1_ems2"]),
            np.array(p["p_ems1_rotcentre_mm"]),
            np.array(p["u_ems1_circlenormal_unit"]),
            np.array(p["u_ems1_axis_unit"]),
            np.array(p["p_img_rotcentre_px"]),
            np.array(p["p_img_rotcentreexact_px"]),
            record,
        )

    @property
    def T_cam_ems1(self) -> np.ndarray:
        """``T_cam_ems1`` (mm), (4, 4): a point in EMS1 into the Initial Calibration's camera."""
        return se3.inv(self.T_ems1_cam)

    def angle_rad(self, T_tracker_ems1, T_tracker_ems2, method: str = "circle") -> float:
        """The signed head angle (rad) from the Initial Pose, from the two sensors' poses now.

        Parameters
        ----------
        T_tracker_ems1, T_tracker_ems2 : array_like, shape (4, 4)
            The telescope's and the camera head's sensor poses (mm).
        method : {"circle", "circle_axis", "screw"}
            ``"circle"``: the paper (EMS2's position about ``O_EMS1`` in the circle's plane, sign by
            Eq. 6, which assumes the axis near EMS1's z); ``"circle_axis"``: the same magnitude signed
            about the rotation axis; ``"screw"``: the relative rotation about the axis (beyond the paper).
        """
        A = se3.check_T(T_tracker_ems1, "T_tracker_ems1")
        B = se3.check_T(T_tracker_ems2, "T_tracker_ems2")
        if A.ndim != 2 or B.ndim != 2:
            raise InputError("T_tracker_ems1 and T_tracker_ems2 must be one pose each, (4, 4)")
        T = se3.inv(A) @ B
        T0 = self.T_ems1_ems2_initial
        if method in ("circle", "circle_axis"):
            about = self.axis_tip_ems1 if method == "circle_axis" else None
            th = rotation_angle_plane(
                self.o_ems1_mm, self.normal_ems1, T0[:3, 3], T[:3, 3], signed_about=about
            )
        elif method == "screw":
            th = rotation_angle_screw(self.axis_tip_ems1, T0[:3, :3], T[None, :3, :3])
        else:
            raise InputError(f"method must be one of {', '.join(ANGLES)}; got {method!r}")
        return float(th[0])

    def camera_at_angle(self, theta_head_rad: float, o_img: str = "eq2") -> CameraModel:
        """``R_theta,O K`` (Eq. 3-5) for a head angle (rad) from the Initial Pose; ``o_img`` ``"eq2"``
        (the paper) or ``"exact"``."""
        if o_img not in O_IMG:
            raise InputError(f"o_img must be one of {', '.join(O_IMG)}; got {o_img!r}")
        o = self.o_img_px if o_img == "eq2" else self.o_img_exact_px
        return corrected_camera(self.camera, float(theta_head_rad), o)

    def camera_at(
        self, T_tracker_ems1, T_tracker_ems2, *, angle: str = "circle", o_img: str = "eq2"
    ) -> CameraModel:
        """The rotation-corrected camera for the two sensors' poses now (paper 000, Eq. 3-6).

        Parameters
        ----------
        T_tracker_ems1, T_tracker_ems2 : array_like, shape (4, 4)
            Sensor poses (mm) at the image to project into.
        angle : {"circle", "circle_axis", "screw"}
            How the head angle is measured (:meth:`angle_rad`).
        o_img : {"eq2", "exact"}

        Returns
        -------
        CameraModel
            The Initial Calibration's camera with the image rotation ``R_theta,O_IMG``; project points
            given in the camera frame ``T_cam_ems1 T_ems1_tracker p_tracker`` with
            :func:`endolab.camera.project_points`.
        """
        return self.camera_at_angle(self.angle_rad(T_tracker_ems1, T_tracker_ems2, angle), o_img)


def read_oblique_calibration(path) -> ObliqueCalibrationFile:
    """Read a calibration file written by ``endolab calibrate oblique`` (endolab's ``.json``).

    Raises
    ------
    InputError
        A missing file, or a calibration of another kind (:meth:`ObliqueCalibrationFile.from_record`).
    DataError
        A damaged file, or one that is no calibration.
    """
    from ...io.calibration_files import read_calibration

    return ObliqueCalibrationFile.from_record(read_calibration(path), path)
