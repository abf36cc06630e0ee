"""Paper 000 to 3D Slicer: ``publish_oblique`` on the recorded session ``data/oblique_000`` replayed,
received by pyigtl's client (Slicer's client connector) from endolab's server (127.0.0.1, port 0).

The calibration is ``endolab calibrate oblique``'s computation on the session, written and read back as
its file. Truth: the session's simulated head angles (``truth["theta_head_rad"]``, relative to the
Initial Pose's), and the camera model itself -- the published pose, projected through the Initial
Calibration's camera, must land where the corrected camera ``R_theta,O K`` projects, but for the
constant shift ``(I - R_phi)(O_IMG - c)`` that no rigid pose holds.
"""

from __future__ import annotations

import math

import numpy as np
import pyigtl
import pytest

from endolab import se3
from endolab.camera import project_points
from endolab.experiments import oblique as ob
from endolab.experiments.oblique.procedure import calibrate_oblique, source_settings
from endolab.io.calibration_files import write_calibration
from endolab.io.igtl import IgtlServer


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    """The calibration file of the session, its observations and settings."""
    source = ob.SessionSource(ob.default_session_path())
    settings = source_settings(source)
    run = calibrate_oblique(source, rng=np.random.default_rng(0), **settings)
    path = write_calibration(run.record, tmp_path_factory.mktemp("oblique") / "scope.json")[0]
    return ob.read_oblique_calibration(path), list(source.observations()), settings


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def test_publish_oblique_sends_the_corrected_camera_and_its_overlay(replay, tol):
    cal, obs, settings = replay
    initial = next(o for o in obs if o.label == f"pose{cal.record.provenance['initial_pose']}")
    stills = [o for o in obs if o.label == "exp3"][::5]  # four head angles
    P = settings["pattern"].points_grid[::40]  # some of the plate's corners

    def corners(o):  # the plate's corners in the tracker frame, through its sensor
        return se3.transform_points(o.T_tracker_plate @ settings["T_plate_grid"], P)

    received = []
    with IgtlServer(0) as server:
        client = pyigtl.OpenIGTLinkClient("127.0.0.1", server.port)
        try:
            assert server.wait_for_client(5)
            for f in ob.publish_oblique(cal, server, stills, points=corners):
                T = client.wait_for_message("T_tracker_cam", timeout=5)
                img = client.wait_for_message("endoscope", timeout=5)
                received.append((f, T, img))
        finally:
            client.stop()
    assert len(received) == len(stills) == 4
    for o, (f, T, img) in zip(stills, received, strict=True):
        true_deg = _wrap_deg(math.degrees(o.truth["theta_head_rad"] - initial.truth["theta_head_rad"]))
        assert abs(_wrap_deg(math.degrees(f.theta_head_rad)) - true_deg) < 2.0  # EM noise on both poses
        M = np.asarray(T.matrix, float)
        assert se3.trans_err_mm(M, f.T_tracker_cam) < tol.bx_trans_mm
        assert se3.rot_err_deg(M, f.T_tracker_cam) < tol.bx_rot_deg
        assert np.array_equal(img.image[0], f.image[..., ::-1])  # the overlay, as RGB
        # the published pose through the unrotated camera = the corrected camera, shifted by a constant
        p_cam = se3.transform_points(se3.inv(f.T_tracker_cam), corners(o))
        u_pose = project_points(p_cam, cal.camera)
        rot = f.camera.rotation
        c, s = math.cos(rot.theta_rad), math.sin(rot.theta_rad)
        d = np.asarray(rot.centre_px) - cal.camera.K[:2, 2]
        shift = d - np.array([[c, -s], [s, c]]) @ d
        np.testing.assert_allclose(f.uv_px - u_pose, np.broadcast_to(shift, u_pose.shape), atol=1e-6)
        # the overlay marks the frame and leaves the rest of it as it was
        grey = np.repeat(o.image[..., None], 3, axis=2)
        changed = (f.image != grey).any(axis=2)
        assert 0.0 < changed.mean() < 0.05
