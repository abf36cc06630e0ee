"""Paper 000's equations as functions on arrays: Eq. 1 (a head point in EMS1), step 1's rotation centre,
the head angle (circle plane and Eq. 6, or the screw axis), Eq. 2-5 (``O_IMG`` and the corrected
camera) and step 3's guidance.

Frames: ``ems1`` is the telescope's sensor (the simulator's ``scope``), ``ems2`` the camera head's
(``head``), ``tracker`` the EM field generator. Millimetres, radians (degrees only in messages),
pixels with y pointing down.
"""

from __future__ import annotations

import math

import numpy as np

from ... import se3
from ..._validate import as_float_array
from ...camera import CameraModel, ImageRotation
from ...errors import DegenerateInputError, InputError
from ...solvers.rotation_centre import CircleFit, fit_rotation_circle

_DEG = math.pi / 180.0


def points_in_ems1(T_tracker_ems1, T_tracker_ems2, p_ems2=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Eq. 1: a point fixed on the camera head expressed in the telescope sensor's frame.

    ``p_ems1 = T_ems1_tracker @ T_tracker_ems2 @ p_ems2``.

    Parameters
    ----------
    T_tracker_ems1, T_tracker_ems2 : array_like, shape (N, 4, 4)
        Telescope (EMS1) and camera-head (EMS2) sensor poses (mm).
    p_ems2 : array_like, shape (3,)
        The point in EMS2's frame (mm); the sensor origin by default.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        ``p_ems1`` (mm).
    """
    A = pose_stack(T_tracker_ems1, "T_tracker_ems1")
    B = pose_stack(T_tracker_ems2, "T_tracker_ems2")
    if len(A) != len(B):
        raise InputError(f"T_tracker_ems1 has {len(A)} poses, T_tracker_ems2 {len(B)}; pass matching samples")
    p = as_float_array(p_ems2, "p_ems2", (3,))
    T = se3.inv(A) @ B
    return np.einsum("nij,j->ni", T[:, :3, :3], p) + T[:, :3, 3]


def pose_stack(T, name: str) -> np.ndarray:
    """Checked rigid poses as a stack: (4, 4) or (N, 4, 4) -> (N, 4, 4); ``name`` names the argument."""
    T = se3.check_T(T, name)
    return T[None] if T.ndim == 2 else T


def estimate_rotation_centre(
    p_ems1, *, rng, n_loops: int = 2000, method: str = "wu", min_points: int = 30, min_arc_deg: float = 90.0
) -> CircleFit:
    """Step 1: the rotation centre ``O_EMS1`` from the EMS2 positions of Eq. 1 (Wu's RANSAC).

    Parameters
    ----------
    p_ems1 : array_like, shape (N, 3)
        EMS2 positions in EMS1 (mm), from :func:`points_in_ems1`.
    rng : numpy.random.Generator
    n_loops : int
        RANSAC loops (paper: 2000).
    method : {"wu", "geometric", "ransac"}
        See :func:`endolab.solvers.rotation_centre.fit_rotation_circle`.
    min_points : int
        Fewest samples accepted (paper: 180; 30 keeps the centre within a fraction of a mm).
    min_arc_deg : float
        Shortest arc accepted (deg).

    Returns
    -------
    CircleFit

    Raises
    ------
    InputError
        Too few samples; the message says how many the paper records.
    DegenerateInputError
        An arc shorter than ``min_arc_deg`` or points that do not turn.
    """
    P = as_float_array(p_ems1, "p_ems1", (None, 3))
    P = P[np.isfinite(P).all(1)]
    if len(P) < min_points:
        raise InputError(
            f"step 1 needs at least {min_points} EMS2 samples while the head turns; got {len(P)}. "
            "Record for longer (paper 000: 12 Hz for 15 s, 180 samples)"
        )
    return fit_rotation_circle(P, method, rng=rng, n_loops=int(n_loops), min_arc_deg=min_arc_deg)


def eq6_sign(o_ems1, p_ems1_initial, p_ems1) -> np.ndarray:
    """Eq. 6, corrected: ``sgn([(O_EMS1 - p_initial) x (O_EMS1 - p_EMS1)]_z)`` (the paper prints
    ``p_EMS2`` in the second term, which is a point in another frame; it must be ``p_EMS1``).

    Parameters
    ----------
    o_ems1 : array_like, shape (3,)
    p_ems1_initial : array_like, shape (3,)
        EMS2 origin in EMS1 at the Initial Pose (mm).
    p_ems1 : array_like, shape (N, 3) or (3,)
        EMS2 origin in EMS1 now (mm).

    Returns
    -------
    numpy.ndarray, shape (N,)
        +1 (counter-clockwise about EMS1's +z), -1, or 0.
    """
    o = as_float_array(o_ems1, "o_ems1", (3,))
    a = o - as_float_array(p_ems1_initial, "p_ems1_initial", (3,))
    b = o - np.atleast_2d(as_float_array(p_ems1, "p_ems1"))
    return np.sign(np.cross(a, b)[:, 2])


def rotation_angle_circle(circle: CircleFit, p_ems1_initial, p_ems1, *, signed_about=None) -> np.ndarray:
    """Head angle from the Initial Pose by the paper's method: magnitude about ``O_EMS1`` in the circle's
    plane, sign by Eq. 6 (or about a given axis direction).

    Parameters
    ----------
    circle : CircleFit
        Step 1's fit (``centre`` = ``O_EMS1``, ``normal`` = plane normal).
    p_ems1_initial : array_like, shape (3,)
    p_ems1 : array_like, shape (N, 3) or (3,)
    signed_about : array_like, shape (3,), optional
        A unit axis in EMS1 (towards the tip): sign right-handed about it instead of Eq. 6 (which
        assumes the axis is EMS1's +z).

    Returns
    -------
    numpy.ndarray, shape (N,)
        Signed angles (rad) in (-pi, pi].
    """
    return rotation_angle_plane(
        circle.centre, circle.normal, p_ems1_initial, p_ems1, signed_about=signed_about
    )


def rotation_angle_plane(o_ems1, normal_ems1, p_ems1_initial, p_ems1, *, signed_about=None) -> np.ndarray:
    """:func:`rotation_angle_circle` from the circle's centre and plane normal alone (as a calibration
    file keeps them).

    Parameters
    ----------
    o_ems1 : array_like, shape (3,)
        ``O_EMS1`` (mm).
    normal_ems1 : array_like, shape (3,)
        Normal of step 1's circle plane (any length, either sign: only the plane counts).
    p_ems1_initial, p_ems1, signed_about
        As in :func:`rotation_angle_circle`.

    Returns
    -------
    numpy.ndarray, shape (N,)
        Signed angles (rad) in (-pi, pi].
    """
    o = as_float_array(o_ems1, "o_ems1", (3,))
    n = as_float_array(normal_ems1, "normal_ems1", (3,))
    n = n / np.linalg.norm(n)
    a = as_float_array(p_ems1_initial, "p_ems1_initial", (3,)) - o
    b = np.atleast_2d(as_float_array(p_ems1, "p_ems1")) - o
    a, b = a - (a @ n) * n, b - (b @ n)[:, None] * n
    cosang = (b @ a) / (np.linalg.norm(a) * np.linalg.norm(b, axis=1))
    mag = np.arccos(np.clip(cosang, -1.0, 1.0))
    if signed_about is None:
        sign = eq6_sign(o, o + a, o + b)
    else:
        u = as_float_array(signed_about, "signed_about", (3,))
        sign = np.sign(np.cross(a, b) @ u)
    return np.where(sign < 0, -mag, mag)


def rotation_angle_screw(axis_ems1, R_ems1_ems2_initial, R_ems1_ems2) -> np.ndarray:
    """Head angle from the Initial Pose from full relative rotations, about an axis towards the tip.

    ``theta = atan2(u . vee(A - A^T) / 2, (tr A - 1) / 2)``, ``A = R_now R_initial^T`` (both in EMS1).

    Parameters
    ----------
    axis_ems1 : array_like, shape (3,)
        Unit rotation axis in EMS1, oriented towards the tip.
    R_ems1_ems2_initial : array_like, shape (3, 3)
    R_ems1_ems2 : array_like, shape (N, 3, 3)

    Returns
    -------
    numpy.ndarray, shape (N,)
        Signed angles (rad), right-handed about ``axis_ems1``, in (-pi, pi].
    """
    u = as_float_array(axis_ems1, "axis_ems1", (3,))
    R0 = as_float_array(R_ems1_ems2_initial, "R_ems1_ems2_initial", (3, 3))
    R = np.asarray(R_ems1_ems2, float).reshape(-1, 3, 3)
    A = R @ R0.T
    s = 0.5 * (
        (A[:, 2, 1] - A[:, 1, 2]) * u[0] + (A[:, 0, 2] - A[:, 2, 0]) * u[1] + (A[:, 1, 0] - A[:, 0, 1]) * u[2]
    )
    c = 0.5 * (np.trace(A, axis1=1, axis2=2) - 1.0)
    return np.arctan2(s, c)


def head_to_image_angle(theta_head_rad):
    """The image rotation (``ImageRotation.theta_rad``) produced by a head rotation ``theta``.

    Fixed by the physical simulator (:mod:`endolab.sim.endoscopes`; checked in the tests): a
    right-handed head rotation by ``+theta`` about the axis towards the tip gives the paper's
    ``R^-_theta`` (Eq. 5), i.e. ``ImageRotation(-theta)``.

    Parameters
    ----------
    theta_head_rad : float or numpy.ndarray

    Returns
    -------
    float or numpy.ndarray
        ``-theta_head_rad``.
    """
    return -np.asarray(theta_head_rad, float) if np.ndim(theta_head_rad) else -float(theta_head_rad)


def image_rotation(theta_rad: float, o_img_px, direction: str) -> np.ndarray:
    """Eq. 5: ``R^+_theta,O`` ("counterclockwise") or ``R^-_theta,O`` ("clockwise"), 3 x 3, px -> px.

    Multiply on the left of ``K`` (Eq. 3-4): ``u = R_theta,O K (x_d, y_d, 1)``.

    Parameters
    ----------
    theta_rad : float
        Rotation magnitude (rad).
    o_img_px : array_like, shape (2,)
        Rotation centre ``O_IMG`` (px).
    direction : {"counterclockwise", "clockwise"}
        The paper's ``+`` and ``-`` (literal in pixel coordinates with y down).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
    """
    if direction == "counterclockwise":
        return ImageRotation.counterclockwise(float(theta_rad), o_img_px).matrix()
    if direction == "clockwise":
        return ImageRotation.clockwise(float(theta_rad), o_img_px).matrix()
    raise InputError(f"direction must be 'counterclockwise' (R+) or 'clockwise' (R-); got {direction!r}")


def _as_rotation(M: np.ndarray) -> ImageRotation | None:
    """The ImageRotation of a rigid 2-D homogeneous matrix (None for the identity)."""
    phi = math.atan2(M[1, 0], M[0, 0])
    if abs(phi) < 1e-12:
        if np.abs(M[:2, 2]).max() > 1e-9:
            raise InputError("the composed image motion is a pure translation, not a rotation")
        return None
    c = np.linalg.solve(np.eye(2) - M[:2, :2], M[:2, 2])
    return ImageRotation(phi, (float(c[0]), float(c[1])))


def corrected_camera(camera: CameraModel, theta_head_rad: float, o_img_px) -> CameraModel:
    """The Initial Calibration's camera after a head rotation: ``R_theta,O K`` (Eq. 3-5).

    The image rotation is :func:`head_to_image_angle` of the head angle (the paper's ``R^-`` for a
    positive angle), composed with any rotation the camera already has.

    Parameters
    ----------
    camera : CameraModel
        Initial Calibration (intrinsics and distortion; distortion does not change with rotation).
    theta_head_rad : float
        Signed head angle from the Initial Pose (rad).
    o_img_px : array_like, shape (2,)

    Returns
    -------
    CameraModel
    """
    R = ImageRotation(head_to_image_angle(float(theta_head_rad)), o_img_px).matrix()
    if camera.rotation is not None:
        R = R @ camera.rotation.matrix()
    return camera.with_rotation(_as_rotation(R))


def o_img_midpoint(c_pose1_px, c_pose2_px) -> np.ndarray:
    """Eq. 2: ``O_IMG = (C(0) + C(180)) / 2`` (px), (2,)."""
    a = as_float_array(c_pose1_px, "c_pose1_px", (2,))
    return 0.5 * (a + as_float_array(c_pose2_px, "c_pose2_px", (2,)))


def o_img_exact(c_pose1_px, c_pose2_px, theta12_head_rad: float) -> np.ndarray:
    """The exact ``O_IMG`` from two principal points and the signed head angle between them.

    ``C2 = R(phi) (C1 - O) + O`` with ``phi`` = :func:`head_to_image_angle` ``(theta12)``, so
    ``O = (I - R)^-1 (C2 - R C1)``. With the sign known there is one solution (the paper's Discussion
    finds two because it uses ``|theta|``, see :func:`o_img_exact_candidates`); at 180 deg it is Eq. 2.

    Parameters
    ----------
    c_pose1_px, c_pose2_px : array_like, shape (2,)
    theta12_head_rad : float
        Signed head angle from Pose 1 to Pose 2 (rad); ``|theta12|`` must exceed 30 deg.

    Returns
    -------
    numpy.ndarray, shape (2,)
    """
    phi = float(head_to_image_angle(float(theta12_head_rad)))
    if abs(math.sin(phi / 2)) < math.sin(15 * _DEG):
        raise DegenerateInputError(
            f"the two poses are only {abs(math.degrees(phi)):.1f} deg apart: the rotation centre is "
            "ill-conditioned; rotate the head about 180 deg between the two calibrations"
        )
    c1 = as_float_array(c_pose1_px, "c_pose1_px", (2,))
    c2 = as_float_array(c_pose2_px, "c_pose2_px", (2,))
    R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    return np.linalg.solve(np.eye(2) - R, c2 - R @ c1)


def o_img_exact_candidates(c_pose1_px, c_pose2_px, theta12_abs_rad: float) -> np.ndarray:
    """Both solutions the paper's Discussion mentions, for an unsigned angle: shape (2, 2), px."""
    a = abs(float(theta12_abs_rad))
    return np.stack([o_img_exact(c_pose1_px, c_pose2_px, a), o_img_exact(c_pose1_px, c_pose2_px, -a)])


def guidance(theta_from_pose1_rad: float, *, target_deg: float = 180.0, tolerance_deg: float = 5.0) -> tuple:
    """Step 3: how to turn the head from the current angle to ``target +/- tolerance`` from Pose 1.

    Positive head angles are right-handed about the axis towards the tip, i.e. clockwise seen from
    behind the camera head looking towards the tip.

    Parameters
    ----------
    theta_from_pose1_rad : float
        Signed head angle from Pose 1 (rad).
    target_deg, tolerance_deg : float

    Returns
    -------
    (ok, remaining_deg, message) : (bool, float, str)
        ``remaining_deg`` signed (deg), wrapped to (-180, 180].
    """
    th = math.degrees(float(theta_from_pose1_rad))
    if abs(target_deg - 180.0) < 1e-9:
        remaining = _wrap_deg(180.0 - th)
    else:  # a non-180 target (Experiment 2): keep the direction already taken
        remaining = math.copysign(target_deg, th if th != 0 else 1.0) - th
    now = abs(_wrap_deg(th))
    if abs(remaining) <= tolerance_deg:
        return (
            True,
            remaining,
            f"{now:.1f} deg from Pose 1: within {target_deg:g} +/- {tolerance_deg:g} deg, take the image",
        )
    sense = "clockwise" if remaining > 0 else "counter-clockwise"
    return (
        False,
        remaining,
        (
            f"{now:.1f} deg from Pose 1: rotate the camera head {abs(remaining):.1f} deg more, {sense} "
            "(seen from behind the camera head, looking towards the tip)"
        ),
    )


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0 if (a + 180.0) % 360.0 != 0 else 180.0


def wrap_rad(a):
    """Angles wrapped into [-pi, pi] (rad), elementwise (the angle of exp(i a))."""
    return np.angle(np.exp(1j * np.asarray(a, float)))
