"""Paper 000 live in 3D Slicer: the rotation-corrected camera and the overlaid image over OpenIGTLink.

For each sample of the two sensors' poses and the camera's frame, :func:`publish_oblique` computes the
head angle from the Initial Pose and the corrected camera ``R_theta,O K`` (Eq. 3-6, through
:meth:`~.oblique_file.ObliqueCalibrationFile.camera_at`), and publishes (any
:class:`endolab.io.igtl.Publisher`: ``IgtlServer`` for Slicer's client connector, ``IgtlSender`` for its
server connector):

* ``T_tracker_cam`` (TRANSFORM): the camera's pose with the head's roll,
  ``T_tracker_ems1 T_ems1_cam Rz(-phi)``, where ``phi`` is the image rotation of the corrected camera
  (``ImageRotation.theta_rad``: the image of the scene turned by ``+phi`` about the optical axis is the
  camera turned by ``-phi``). It is exact when ``O_IMG`` is the principal point; otherwise the image
  is also shifted by ``(I - R_phi)(O_IMG - c)`` px, which no rigid camera pose holds (the overlay does);
* ``endoscope`` (IMAGE): the frame with the overlay: the points given (e.g. the plate's corners in the
  tracker frame) projected through the corrected camera, ``O_IMG``, the image's rotated "up" and the
  angle in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from ... import se3
from ...camera import CameraModel, project_points

__all__ = ["ObliqueSample", "ObliqueFrame", "camera_pose", "overlay", "publish_oblique"]

_GREEN, _YELLOW, _CYAN = (0, 220, 0), (0, 220, 255), (255, 200, 0)


@dataclass(frozen=True)
class ObliqueSample:
    """One sample of the stream: both sensors' poses (mm) and the camera's frame (BGR or grey uint8).

    An :class:`~.sources.Observation` (a session replayed, the live sources) has the same attributes.
    """

    T_tracker_ems1: np.ndarray
    T_tracker_ems2: np.ndarray
    image: np.ndarray | None


@dataclass(frozen=True)
class ObliqueFrame:
    """What was published for one sample.

    Attributes
    ----------
    theta_head_rad : float
        The head angle from the Initial Pose (rad).
    camera : CameraModel
        The corrected camera (with its image rotation).
    T_tracker_cam : numpy.ndarray, shape (4, 4)
        The published camera pose (mm).
    uv_px : numpy.ndarray, shape (N, 2), or None
        The points projected through ``camera`` (NaN: behind it or outside its model).
    image : numpy.ndarray, shape (H, W, 3), or None
        The published overlay (BGR).
    """

    theta_head_rad: float
    camera: CameraModel
    T_tracker_cam: np.ndarray
    uv_px: np.ndarray | None
    image: np.ndarray | None


def camera_pose(cal, T_tracker_ems1, camera: CameraModel) -> np.ndarray:
    """``T_tracker_cam`` (4, 4), mm: ``T_tracker_ems1 T_ems1_cam Rz(-phi)`` for the corrected ``camera``'s
    image rotation ``phi`` (module docstring); ``cal`` is an
    :class:`~.oblique_file.ObliqueCalibrationFile`."""
    phi = camera.rotation.theta_rad if camera.rotation is not None else 0.0
    T_cam_camrot = se3.from_R_t(se3.exp_so3([0.0, 0.0, -phi]), np.zeros(3))
    return se3.check_T(T_tracker_ems1, "T_tracker_ems1") @ cal.T_ems1_cam @ T_cam_camrot


def overlay(image, camera: CameraModel, theta_head_rad: float, uv_px=None) -> np.ndarray:
    """The frame with the overlay (module docstring): BGR (H, W, 3) uint8, a new array.

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W) or (H, W, 3), uint8
    camera : CameraModel
        The corrected camera: its rotation's centre (``O_IMG``) and angle are drawn.
    theta_head_rad : float
        Written on the image (deg).
    uv_px : array_like, shape (N, 2), optional
        Points to mark (px); NaN rows are skipped.
    """
    a = np.asarray(image)
    out = cv2.cvtColor(a, cv2.COLOR_GRAY2BGR) if a.ndim == 2 else a.copy()
    scale = max(1, round(out.shape[1] / 640))
    for u, v in [] if uv_px is None else np.asarray(uv_px, float):
        if math.isfinite(u) and math.isfinite(v):
            cv2.circle(out, (round(u), round(v)), 4 * scale, _GREEN, scale, cv2.LINE_AA)
    if camera.rotation is not None:
        ox, oy = camera.rotation.centre_px
        phi, r = camera.rotation.theta_rad, 60 * scale
        tip = (round(ox + r * math.sin(phi)), round(oy - r * math.cos(phi)))  # "up" (-y) turned by phi
        cv2.drawMarker(out, (round(ox), round(oy)), _YELLOW, cv2.MARKER_CROSS, 12 * scale, scale)
        cv2.arrowedLine(out, (round(ox), round(oy)), tip, _YELLOW, scale, cv2.LINE_AA)
    text = f"head {math.degrees(theta_head_rad):+.1f} deg"
    cv2.putText(out, text, (10 * scale, 30 * scale), cv2.FONT_HERSHEY_SIMPLEX, 0.7 * scale, _CYAN, scale)
    return out


def publish_oblique(
    cal,
    publisher,
    samples: Iterable,
    *,
    points: Callable | None = None,
    angle: str = "circle",
    o_img: str = "eq2",
    transform_name: str = "T_tracker_cam",
    image_name: str = "endoscope",
):
    """Publish the rotation-corrected camera and the overlaid image of each sample (a generator).

    Parameters
    ----------
    cal : ObliqueCalibrationFile
        :func:`~.oblique_file.read_oblique_calibration` of ``endolab calibrate oblique``'s file.
    publisher : endolab.io.igtl.Publisher
        Started (``IgtlServer(port).start()`` or ``IgtlSender("host:18944").start()``).
    samples : iterable
        Objects with ``T_tracker_ems1``, ``T_tracker_ems2`` (4, 4) mm and ``image`` (None: only the
        transform is sent): :class:`ObliqueSample`, or a session's :class:`~.sources.Observation`.
    points : callable, optional
        ``points(sample) -> p_tracker_mm`` (N, 3): what the overlay marks (e.g. the plate's corners,
        ``T_tracker_plate T_plate_grid p_grid``).
    angle, o_img : str
        As :meth:`~.oblique_file.ObliqueCalibrationFile.camera_at`.
    transform_name, image_name : str
        The OpenIGTLink device names (at most 20 bytes).

    Yields
    ------
    ObliqueFrame
        One per sample, after it was sent.
    """
    for s in samples:
        theta = cal.angle_rad(s.T_tracker_ems1, s.T_tracker_ems2, angle)
        camera = cal.camera_at_angle(theta, o_img)
        T = camera_pose(cal, s.T_tracker_ems1, camera)
        uv = None
        if points is not None:
            p_cam = se3.transform_points(cal.T_cam_ems1 @ se3.inv(s.T_tracker_ems1), points(s))
            uv = project_points(p_cam, camera, behind="nan", outside="nan")
        publisher.send_transform(transform_name, T)
        img = None
        if s.image is not None:
            img = overlay(s.image, camera, theta, uv)
            publisher.send_image(image_name, img)
        yield ObliqueFrame(theta, camera, T, uv, img)
