"""Edge cases of the solvers and camera functions that used to escape as raw errors or pass silently
(the reliability campaign's D12): each now gives an endolab error naming the argument."""

import numpy as np
import pytest

from endolab import se3
from endolab.camera import CameraModel, project_points
from endolab.errors import DegenerateInputError, InputError
from endolab.solvers import PoseNoise, calibrate_camera, solve_hand_eye, solve_pnp

GRID = np.array([[i * 10.0, j * 10.0, 0.0] for j in range(6) for i in range(9)])
CAMERA = CameraModel(K=[[800, 0, 320], [0, 800, 240], [0, 0, 1]], dist=[0, 0, 0, 0, 0], image_size=(640, 480))


def _views(n=4):
    rng = np.random.default_rng(0)
    uv = []
    for k in range(n):
        T = se3.from_R_t(se3.exp_so3(rng.normal(0, 0.3, 3)), [-40.0, -25.0, 300.0 + 20 * k])
        uv.append(project_points(se3.transform_points(T, GRID), CAMERA))
    return [GRID] * n, uv


def test_calibrate_camera_refuses_a_view_of_identical_corners():
    obj, uv = _views()
    uv[1] = np.full((54, 2), 100.0)
    with pytest.raises(DegenerateInputError, match=r"view 1: the points of image_points\[1\] are collinear"):
        calibrate_camera(obj, uv, (640, 480))


def test_calibrate_camera_refuses_no_iterations_and_points_outside_the_image():
    obj, uv = _views()
    with pytest.raises(InputError, match="max_iter must be a whole number >= 1; got 0"):
        calibrate_camera(obj, uv, (640, 480), max_iter=0)
    far = [u.copy() for u in uv]
    far[2] = far[2] * 1000.0
    with pytest.raises(InputError, match=r"image_points\[2\]: .* outside the 640 x 480 px image"):
        calibrate_camera(obj, far, (640, 480))
    assert calibrate_camera(obj, uv, (640, 480)).rms_px < 1e-6  # the clean views still calibrate


def test_project_points_refuses_an_overflow_when_asked_to_raise():
    with pytest.raises(InputError, match="too far off the optical axis"):
        project_points(np.array([[1e300, 1e300, 1.0]]), CAMERA)
    assert np.isnan(project_points(np.array([[1e300, 1e300, 1.0]]), CAMERA, outside="nan")).all()


def test_solve_pnp_names_coincident_image_points():
    with pytest.raises(DegenerateInputError, match="image_points are collinear or coincident"):
        solve_pnp(GRID, np.full((54, 2), 200.0), CAMERA)


def _motions(n=6):
    rng = np.random.default_rng(1)
    X = se3.from_R_t(se3.exp_so3([0.1, 0.2, 0.3]), [5.0, -3.0, 20.0])
    A = np.stack([se3.from_R_t(se3.exp_so3(rng.normal(0, 0.5, 3)), rng.normal(0, 50, 3)) for _ in range(n)])
    T_tracker_grid = se3.from_R_t(np.eye(3), [0.0, 0.0, 500.0])
    C = np.stack([se3.inv(X) @ se3.inv(a) @ T_tracker_grid for a in A])
    return A, C


def test_hand_eye_options_refuse_nan():
    A, C = _motions()
    noise = PoseNoise(rot_sigma_rad=1e-3, trans_sigma_mm=0.1)
    with pytest.raises(InputError, match="max_iterations must be a whole number >= 1; got nan"):
        solve_hand_eye(A, C, tracker_noise=noise, camera_noise=noise, max_iterations=float("nan"))
    for name in ("min_axis_spread_deg", "min_rotation_deg"):
        with pytest.raises(InputError, match=f"{name} must be a finite number >= 0; got nan"):
            solve_hand_eye(A, C, **{name: float("nan")})
    pure_translation = np.stack([se3.from_R_t(np.eye(3), [10.0 * k, 0.0, 0.0]) for k in range(6)])
    with pytest.raises(DegenerateInputError, match="translations only"):
        solve_hand_eye(pure_translation, C)  # the check still runs: it was switched off by NaN before
