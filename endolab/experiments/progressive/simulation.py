"""Paper 002's simulated world and protocol: the theatre (:func:`build_scene`: tracker, stereo scope,
pointer, dot), the session's timeline (pivot, probe, 70 views; :func:`capture_frames`), and the rendered
views (checkerboard pairs for the stereo calibration, dot windows, the base pair).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ... import se3
from ...camera import CameraModel, project_points, undistort_points
from ...patterns import Chessboard, SingleDot
from ...sim.endoscopes import STEREO_002
from ...sim.motions import Trajectory, cone_motion, hold_and_move, physiological_tremor, tracker_facing
from ...sim.render import Lighting, render_pattern
from ...sim.scene import SimScene
from ...sim.trackers import GENERIC_3_MARKER_TOOL, POLARIS_SPECTRA
from .params import DIVOT_MM, T_PIVOT_S, T_PROBE_S, T_SCOPE_S, ErrorSources, Params

# ---- the checkerboard views of the stereo calibration ---------------------------------------------


def _rot_x(a: float) -> np.ndarray:
    return se3.exp_so3(np.array([a, 0.0, 0.0]))


def _T_left_rig(params: Params) -> np.ndarray:
    """The rig frame: midway between the cameras, axes of the left camera."""
    return se3.from_R_t(np.eye(3), [0.5 * params.baseline_mm, 0.0, 0.0])


def _board_poses(params: Params, rng: np.random.Generator, board: Chessboard) -> np.ndarray:
    """``T_left_grid`` of board views seen whole by both cameras (110-150 mm, tilt <= 30 deg)."""
    scope, T_lr = STEREO_002, STEREO_002.T_left_right
    centre = board.points_grid.mean(0)
    out = []
    while len(out) < params.n_board_views:
        axis = np.r_[rng.normal(size=2), 0.0]
        R = se3.exp_so3(axis / np.linalg.norm(axis) * math.radians(rng.uniform(0, 30))) @ se3.exp_so3(
            np.array([0.0, 0.0, math.radians(rng.uniform(-20, 20))])
        )
        c = np.array([rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(110, 150)])
        T = _T_left_rig(params) @ se3.from_R_t(R, c - R @ centre)
        ok = True
        for cam, Tc in ((scope.left, T), (scope.right, se3.inv(T_lr) @ T)):
            uv = project_points(se3.transform_points(Tc, board.points_grid), cam, outside="nan")
            w, h = cam.image_size
            ok &= bool(
                np.all(np.isfinite(uv))
                and uv.min() > 20
                and uv[:, 0].max() < w - 20
                and uv[:, 1].max() < h - 20
            )
        if ok:
            out.append(T)
    return np.array(out)


def _render(pattern, camera, T_cam_grid, params: Params, rng) -> np.ndarray:
    return render_pattern(
        pattern,
        camera,
        T_cam_grid,
        background=255,
        blur_sigma_px=params.blur_sigma_px,
        noise_sigma_dn=params.noise_sigma_dn,
        rng=rng,
    )


def board_views(params: Params):
    """Rendered stereo views of the checkerboard: ``(board, images_left, images_right)``."""
    board = Chessboard(*params.board_inner, params.board_square_mm)
    rng = np.random.default_rng([params.seed, 1])
    T = _board_poses(params, rng, board)
    T_rl = se3.inv(STEREO_002.T_left_right)
    left = [_render(board, STEREO_002.left, Ti, params, rng) for Ti in T]
    right = [_render(board, STEREO_002.right, T_rl @ Ti, params, rng) for Ti in T]
    return board, left, right


# ---- the scene ------------------------------------------------------------------------------------


def _dot_pose() -> np.ndarray:
    """``T_world_grid``: the dot at the origin, its grid z into the table (world -z)."""
    return se3.from_R_t(_rot_x(math.pi), np.zeros(3))


def _scope_keys(params: Params, rng: np.random.Generator) -> np.ndarray:
    """``T_world_scope`` of the 70 views: cone of the rig frame, shifted sideways, then to the marker."""
    cone = cone_motion(
        rng,
        params.n_frames,
        p_parent_apex=np.zeros(3),
        axis_parent=(0.0, 0.0, 1.0),
        cone_angle_rad=math.radians(params.cone_angle_deg),
        distance_mm=params.distance_mm,
        max_roll_rad=math.radians(params.max_roll_deg),
        up_parent=(0.0, 1.0, 0.0),
    )
    r = params.aim_radius_mm * np.sqrt(rng.uniform(0, 1, params.n_frames))
    a = rng.uniform(0, 2 * math.pi, params.n_frames)
    shift = se3.from_R_t(
        np.broadcast_to(np.eye(3), (params.n_frames, 3, 3)),
        np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(params.n_frames)]),
    )
    T_rig_scope = se3.inv(_T_left_rig(params)) @ se3.inv(STEREO_002.T_scope_left)
    return cone.T @ shift @ T_rig_scope


def _T_tip_pointer(params: Params) -> np.ndarray:
    # tip frame z points from the marker to the tip (down); the pointer's marker face (+z) points up
    return se3.from_R_t(_rot_x(math.pi), [0.0, 0.0, -params.pointer_length_mm])


def _pointer_trajectory(params: Params, rng: np.random.Generator, landing_world_mm: np.ndarray) -> Trajectory:
    n_keys = 20
    pivot = cone_motion(
        rng,
        n_keys,
        p_parent_apex=DIVOT_MM,
        cone_angle_rad=math.radians(60.0),
        distance_mm=(0.0, 0.0),
        max_roll_rad=math.radians(20.0),
        dt_s=(T_PIVOT_S[1] - T_PIVOT_S[0]) / (n_keys - 1),
    )
    T_tip_pointer = _T_tip_pointer(params)
    probe = se3.from_R_t(pivot.T[0, :3, :3], landing_world_mm) @ T_tip_pointer  # tip on the dot (+ landing)
    lifted = probe.copy()
    lifted[:3, 3] += [0.0, -150.0, 150.0]
    T = np.concatenate([pivot.T @ T_tip_pointer, [probe, probe, lifted]])
    t = np.r_[pivot.t_s, T_PROBE_S[0], T_PROBE_S[1], T_PROBE_S[1] + 1.0]
    return Trajectory(t, T)


def _scope_trajectory(params: Params, rng: np.random.Generator) -> Trajectory:
    traj = hold_and_move(
        _scope_keys(params, rng), dwell_s=params.dwell_s, move_s=params.move_s, t_start_s=T_SCOPE_S
    )
    if params.tremor:
        traj = traj.with_tremor(physiological_tremor(rng))
    return traj


def landing_offset(params: Params, errors: ErrorSources | None) -> np.ndarray:
    """Where the pointer's tip lands relative to the dot's centre (world mm, in the table's plane z = 0),
    drawn once per session from its own stream ``[seed, 5]`` (:attr:`ErrorSources.landing_mm`); zeros
    without error sources."""
    if errors is None or errors.landing_mm == 0:
        return np.zeros(3)
    rng = np.random.default_rng([params.seed, 5])
    if errors.landing_distribution == "uniform":  # uniform over the disc: radius ~ sqrt(U)
        r, a = errors.landing_mm * math.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * math.pi)
        return np.array([r * math.cos(a), r * math.sin(a), 0.0])
    return np.r_[errors.landing_mm * rng.standard_normal(2), 0.0]


def build_scene(params: Params, errors: ErrorSources | None = None) -> SimScene:
    """The simulated theatre (package docstring): tracker, stereo scope, pointer, dot; all from ``seed``.

    ``errors`` (optional) moves where the pointer's tip lands on the dot (:func:`landing_offset`); every
    other draw is the same as without it."""
    rng = np.random.default_rng(params.seed)
    T_world_tracker = tracker_facing((0.0, 0.0, 150.0), (0.0, -1.0, 1.5), POLARIS_SPECTRA.volume.mid_depth_mm)
    scene = SimScene(POLARIS_SPECTRA, T_world_tracker=T_world_tracker, rng=rng)
    motion_rng = scene.rng("motion")
    scene.add_endoscope(STEREO_002, _scope_trajectory(params, motion_rng))
    scene.add_pointer(
        _pointer_trajectory(params, motion_rng, landing_offset(params, errors)),
        p_pointer_tip=se3.inv(_T_tip_pointer(params))[:3, 3],
        markers=GENERIC_3_MARKER_TOOL,
    )
    scene.add_board(_dot_pose(), pattern=SingleDot(params.dot_diameter_mm), track=False)
    return scene


def emulator_scene(seed: int) -> SimScene:
    """The scene of ``Params(seed=seed)`` for the NDI emulator (scenario key ``"scene"``)."""
    return build_scene(Params(seed=int(seed)))


def tracker_rate(scene: SimScene) -> float:
    """The scene's tracker update rate (Hz)."""
    return float(scene.tracker.spec.update_rate_hz)


def capture_frames(params: Params, rate_hz: float) -> dict[str, np.ndarray]:
    """Tracker frame numbers of every capture: pivot, probe and the 70 scope views (mid-dwell)."""
    pivot_t = np.linspace(T_PIVOT_S[0], T_PIVOT_S[1], params.n_pivot_poses)
    probe_t = np.linspace(T_PROBE_S[0] + 0.2, T_PROBE_S[1] - 0.2, params.n_probe_samples)
    view_t = T_SCOPE_S + np.arange(params.n_frames) * (params.dwell_s + params.move_s) + 0.5 * params.dwell_s
    return {
        k: np.round(v * rate_hz).astype(int)
        for k, v in (("pivot", pivot_t), ("probe", probe_t), ("view", view_t))
    }


# ---- the rendered views of the dot ----------------------------------------------------------------


def _crop_camera(camera: CameraModel, origin, size: int) -> CameraModel:
    K = camera.K.copy()
    K[0, 2] -= origin[0]
    K[1, 2] -= origin[1]
    return CameraModel(K, camera.dist, (size, size), camera.model)


def _roi_origin(camera: CameraModel, p_cam: np.ndarray, size: int) -> np.ndarray:
    uv = project_points(p_cam[None], camera)[0]
    o = 2 * np.round((uv - size / 2) / 2).astype(int)  # even: the renderer's ray lattice stays aligned
    w, h = camera.image_size
    return np.clip(o, 0, [w - size, h - size])


def sync_delays(params: Params, errors: ErrorSources | None, n: int) -> np.ndarray:
    """How much later (s) each of ``n`` images is taken than the marker pose it is paired with:
    ``sync_offset_s`` plus a uniform draw in ``[0, sync_jitter_s)`` from the stream ``[seed, 7]``
    (:class:`~.params.ErrorSources`); zeros without error sources."""
    if errors is None or (errors.sync_offset_s == 0 and errors.sync_jitter_s == 0):
        return np.zeros(n)
    rng = np.random.default_rng([params.seed, 7])
    return errors.sync_offset_s + errors.sync_jitter_s * rng.uniform(0.0, 1.0, n)


def corner_noise(views: list[dict], params: Params, errors: ErrorSources | None) -> list[dict]:
    """The checkerboard corners of :func:`~.calibration.board_corners` with Gaussian noise of
    ``corner_sigma_px`` per axis (stream ``[seed, 6]``): a real detection's error; unchanged without it."""
    if errors is None or errors.corner_sigma_px == 0:
        return views
    rng = np.random.default_rng([params.seed, 6])
    out = []
    for v in views:
        noisy = {
            k: (np.asarray(v[k]) + errors.corner_sigma_px * rng.standard_normal((len(v["ids"]), 2)))
            for k in ("uv_left", "uv_right")
        }
        out.append({"ids": list(v["ids"]), **{k: a.tolist() for k, a in noisy.items()}})
    return out


def _light_in(name: str, params: Params) -> np.ndarray:
    """The highlight's point light (ASSUMPTION: at the rig's centre, between the cameras) in camera
    ``name``'s frame (mm)."""
    p_left = _T_left_rig(params)[:3, 3]
    if name == "left":
        return p_left
    return se3.transform_points(se3.inv(STEREO_002.T_left_right), p_left[None])[0]


def specular_highlight(
    camera: CameraModel, T_cam_grid: np.ndarray, p_light_cam, exponent: float
) -> np.ndarray:
    """Blinn-Phong highlight ``max(n . h, 0)^exponent`` (h, w) of the grid plane ``z = 0`` at every pixel
    centre of ``camera``: ``h`` halves the directions from the plane's point to the light and to the
    camera, ``n`` the plane's normal towards the camera (0 where the ray misses the plane).

    Parameters
    ----------
    camera : CameraModel
        The (cropped) camera of the image.
    T_cam_grid : numpy.ndarray, shape (4, 4)
        The plane's pose (mm).
    p_light_cam : array_like, shape (3,)
        The point light in the camera frame (mm).
    exponent : float
    """
    w, h = camera.image_size
    yy, xx = np.mgrid[0:h, 0:w]
    x = undistort_points(np.column_stack([xx.ravel(), yy.ravel()]).astype(float), camera)
    d = np.column_stack([x, np.ones(len(x))])
    n, p0 = T_cam_grid[:3, 2], T_cam_grid[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (n @ p0) / (d @ n)
    hit = np.isfinite(s) & (s > 0)
    X = d * np.where(hit, s, 1.0)[:, None]
    to_cam = -X / np.linalg.norm(X, axis=1, keepdims=True)
    to_light = np.asarray(p_light_cam, float) - X
    to_light /= np.linalg.norm(to_light, axis=1, keepdims=True)
    half = to_cam + to_light
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    n_cam = n * np.sign(n @ -p0)  # the normal on the camera's side
    spec = np.clip(half @ n_cam, 0.0, 1.0) ** float(exponent)
    return np.where(hit, spec, 0.0).reshape(h, w)


def _render_dot(dot, camera, T_cam_grid, params: Params, rng, errors: ErrorSources | None, light):
    """One image of the dot; with ``errors`` an unknown defocus on top of the optics blur, and a highlight
    added to the sharp, noise-free image before blur and noise (then the noise is ``rng``'s normal draws)."""
    if errors is None:
        return _render(dot, camera, T_cam_grid, params, rng)
    blur = math.hypot(params.blur_sigma_px, errors.defocus_sigma_px)
    if errors.specular_dn == 0:
        opts = dict(blur_sigma_px=blur, noise_sigma_dn=params.noise_sigma_dn, rng=rng)
        return render_pattern(dot, camera, T_cam_grid, background=255, **opts)
    white = np.float32(Lighting().white_dn / 255.0)  # the renderer's exposure: white paper below saturation
    img = render_pattern(dot, camera, T_cam_grid, background=255).astype(np.float32) * white
    img += np.float32(errors.specular_dn) * specular_highlight(
        camera, T_cam_grid, light, errors.specular_exponent
    ).astype(np.float32)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    img += np.float32(params.noise_sigma_dn) * rng.standard_normal(img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _render_views(params: Params, scene: SimScene, t_img: np.ndarray, errors: ErrorSources | None):
    """Windows of the dot in both cameras at the image times (per-view seeded noise)."""
    dot = SingleDot(params.dot_diameter_mm)
    out = {"left": ([], []), "right": ([], [])}
    for i, t in enumerate(t_img):
        for k, name in enumerate(("left", "right")):
            cam = getattr(STEREO_002, name)
            T_cam_grid = scene.true_T(name, "grid", t)
            o = _roi_origin(cam, T_cam_grid[:3, 3], params.roi_px)
            rng = np.random.default_rng([params.seed, 2, i, k])
            crop = _crop_camera(cam, o, params.roi_px)
            out[name][0].append(
                _render_dot(dot, crop, T_cam_grid, params, rng, errors, _light_in(name, params))
            )
            out[name][1].append(o)
    return [np.array(v) for name in ("left", "right") for v in out[name]]


def _base_images(params: Params, scene: SimScene, t: float):
    dot = SingleDot(params.dot_diameter_mm)
    return [
        _render(
            dot,
            getattr(STEREO_002, n),
            scene.true_T(n, "grid", t),
            params,
            np.random.default_rng([params.seed, 3, k]),
        )
        for k, n in enumerate(("left", "right"))
    ]


def _truth(params: Params, scene: SimScene, t_view: np.ndarray, t_img: np.ndarray) -> dict:
    return {
        "T_scope_left": STEREO_002.T_scope_left.copy(),
        "p_tracker_dot": se3.inv(scene.true_T("world", "tracker", 0.0))[:3, 3].copy(),
        "p_pointer_tip": se3.inv(_T_tip_pointer(params))[:3, 3],
        "T_tracker_scope_true": scene.true_T("tracker", "scope", t_view),
        "T_left_grid_true": scene.true_T("left", "grid", t_img),
    }


def images_and_truth(params: Params, scene: SimScene, frames: dict, errors: ErrorSources | None = None):
    """The rendered views at the capture frames and the simulation's ground truth.

    Parameters
    ----------
    params : Params
    scene : SimScene
        :func:`build_scene` of ``params``.
    frames : dict
        :func:`capture_frames` at the scene's tracker rate.
    errors : ErrorSources, optional
        Each image taken :func:`sync_delays` after its marker pose, with the dot's defocus and highlight
        (:class:`~.params.ErrorSources`); None: today's images.

    Returns
    -------
    images : tuple
        ``(rois_left, rois_right, roi_origin_left, roi_origin_right, base_left, base_right)``: the
        ``roi_px`` windows of the dot (70, h, w) uint8 with their top-left pixels (70, 2), and the full
        images of the base pair (480, 640) uint8.
    truth : dict
        ``T_scope_left``, ``p_tracker_dot``, ``p_pointer_tip``, ``T_tracker_scope_true`` (70, 4, 4) at the
        poses' times, ``T_left_grid_true`` (70, 4, 4) at the images' times (mm).
    """
    rate = tracker_rate(scene)
    t_view = frames["view"] / rate
    delay = sync_delays(params, errors, len(t_view))
    t_img = t_view + delay if np.any(delay) else t_view
    rl, ol, rr, orr = _render_views(params, scene, t_img, errors)
    bl, br = _base_images(params, scene, t_img[0])
    return (rl, rr, ol, orr, bl, br), _truth(params, scene, t_view, t_img)
