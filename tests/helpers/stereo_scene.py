"""A stereo laparoscope and two scenes rendered for both of its cameras, with the truth kept beside: a
chessboard held at stations in front of it (``calibrate stereo``) and paper 002's fixed dot seen by the
tracked scope held at stations around it (``calibrate invariant-point``). Both run on the hold timeline
of :mod:`.scope_scene` (``HOLD_S``, ``MOVE_S``, ``MARGIN_S``, ``FPS``; the same blank margins).

* **Rig** (truth): the left camera ``K_LEFT``, ``DIST_LEFT``, the right ``K_RIGHT``, ``DIST_RIGHT``
  (640 x 480 each), ``T_RIGHT_LEFT`` (left camera mm to right camera mm: a 5 mm baseline, the right
  camera turned by about 2 deg); :func:`rig_record` is the rig as a stereo calibration file's record.
* **Board** (:func:`board`, :data:`BOARD_ANGLES`, :func:`T_left_grid`): a 9 x 6 chessboard of 4 mm
  squares (paper 002's board size, ``Params.board_square_mm``) 70 mm in front of the left camera,
  tilted and shifted so that its corners cover the image; untracked, held ``HOLD_S`` at each station,
  blank between (nothing tells an untracked moving board from a still one).
* **Dot** (:func:`dot`, :func:`dot_stations`): a 1.5 mm dot fixed at ``DOT_W`` (``T_tracker_grid``, the
  dot's centre the grid origin); the scope (``T_scope_cam`` = ``DOT_X``, the left camera 150 mm ahead of
  the marker, looking away from the tracker) held at stations about 70 mm from the dot, turned about
  it by up to 20 deg with the dot at different places in the image (the first station's scope pose is
  the identity 1.4 m in front of the Spectra: the marker faces the tracker at every station). The
  video shows the dot from the moving scope in the middle of each move (refused as moving).
* **Video** (:func:`write_pair_video`): both cameras' images side by side in one file, or one file per
  camera; lossless FFV1, 2 grey levels of sensor noise (:func:`.scope_scene.scene_frames`).
* **Bound** (:func:`stereo_crlb`): the Cramér-Rao covariance of a stereo calibration of the board
  stations for a given corner noise, from the Jacobian of both images' corners at the truth.
"""

from __future__ import annotations

import numpy as np

from endolab import se3

from . import scope_scene as sc

SIZE = (640, 480)
K_LEFT = np.array([[800.0, 0.0, 321.0], [0.0, 800.0, 238.0], [0.0, 0.0, 1.0]])
K_RIGHT = np.array([[790.0, 0.0, 316.0], [0.0, 791.0, 243.0], [0.0, 0.0, 1.0]])
DIST_LEFT = np.array([-0.1, 0.02, 0.0, 0.0, 0.0])
DIST_RIGHT = np.array([-0.05, 0.01, 0.0, 0.0, 0.0])
#: T_right_left: the right camera 5 mm to the left camera's +x, turned by about 2 deg.
T_RIGHT_LEFT = se3.from_R_t(se3.exp_so3(np.radians([0.5, 2.0, 0.3])), [-5.0, 0.2, 0.3])
BOARD_DISTANCE_MM = 70.0
#: The board's tilt (rotation vector, deg) and the shift of its centre (mm) at each station.
BOARD_ANGLES = [
    ((0, 0, 0), (0, 0)),
    ((25, 0, 5), (-4, 3)),
    ((-25, 5, -5), (4, -3)),
    ((0, 25, 10), (4, 3)),
    ((5, -25, 0), (-4, -3)),
    ((20, 20, 30), (-3, 1)),
    ((-20, -20, -20), (3, -3)),
    ((20, -20, 45), (0, 3)),
]
DOT_DIAMETER_MM = 1.5
#: T_scope_cam of the dot scene: the left camera 150 mm ahead of the marker, looking away from the tracker.
DOT_X = se3.from_R_t(
    se3.exp_so3(np.radians([180.0, 0.0, 0.0])) @ se3.exp_so3(np.radians([2.0, -3.0, 1.0])),
    [3.0, -2.0, -150.0],
)
#: The dot's tilt (rotation vector, deg) and its place (mm, in the left camera at 70 mm) per station.
DOT_TILTS = [(0, 0, 0), (20, 0, 10), (-20, 5, -10), (0, 20, 30), (5, -20, -30), (15, 15, 0), (-15, -15, 20)]
DOT_OFFSETS = [(0, 0), (8, 3), (-6, 7), (5, -8), (-9, -4), (3, 9), (-4, -9)]


def cameras():
    """The rig's left and right ``CameraModel``."""
    from endolab.camera import CameraModel

    return CameraModel(K_LEFT, DIST_LEFT, SIZE), CameraModel(K_RIGHT, DIST_RIGHT, SIZE)


def rig_record():
    """The true rig as the record of a ``calibrate stereo`` file (``--stereo FILE``)."""
    from endolab.io.calibration_files import CalibrationRecord

    return CalibrationRecord(
        K=K_LEFT,
        dist=DIST_LEFT,
        image_size=SIZE,
        K_right=K_RIGHT,
        dist_right=DIST_RIGHT,
        transforms={"T_right_left": T_RIGHT_LEFT},
    )


def board():
    from endolab.patterns import Chessboard

    return Chessboard(9, 6, 4.0)  # 9 + 6 odd: a whole view has absolute ids


def T_left_grid() -> np.ndarray:
    """The board's pose in the left camera at each station of :data:`BOARD_ANGLES` (S, 4, 4), every
    corner at least 20 px inside both images."""
    from endolab.camera import project_points

    p = board().points_grid
    centre = (p.max(axis=0) + p.min(axis=0)) / 2
    out = []
    for angles, (x, y) in BOARD_ANGLES:
        R = se3.exp_so3(np.radians(angles))
        out.append(se3.from_R_t(R, -R @ centre + np.array([x, y, BOARD_DISTANCE_MM])))
    for C in out:
        for cam, T in zip(cameras(), (C, T_RIGHT_LEFT @ C), strict=True):
            uv = project_points(se3.transform_points(T, p), cam)
            assert uv.min() > 20 and np.all(uv.max(axis=0) < np.array(SIZE) - 20), uv.min(axis=0)
    return np.stack(out)


def dot():
    from endolab.patterns import SingleDot

    return SingleDot(DOT_DIAMETER_MM)


def dot_truth():
    """``(X, W, A)``: ``T_scope_cam``, the dot's ``T_tracker_grid`` and the stations' ``T_tracker_scope``
    (S, 4, 4)."""
    C = [
        se3.from_R_t(se3.exp_so3(np.radians(tilt)), [float(x), float(y), 70.0])
        for tilt, (x, y) in zip(DOT_TILTS, DOT_OFFSETS, strict=True)
    ]
    W = se3.from_R_t(np.eye(3), [0.0, 0.0, -1400.0]) @ DOT_X @ C[0]
    return DOT_X, W, np.stack([W @ se3.inv(c) @ se3.inv(DOT_X) for c in C])


def dot_stations() -> np.ndarray:
    """The scope's poses ``T_tracker_scope`` (S, 4, 4) at the dot scene's stations."""
    return dot_truth()[2]


def dot_pair(T_tracker_scope) -> tuple[np.ndarray, np.ndarray]:
    """The dot seen by both cameras (uint8, white background) with the scope at ``T_tracker_scope``."""
    from endolab.sim.render import render_pattern

    X, W, _ = dot_truth()
    C = se3.inv(X) @ se3.inv(T_tracker_scope) @ W
    left, right = cameras()
    return (
        render_pattern(dot(), left, C, background=255),
        render_pattern(dot(), right, T_RIGHT_LEFT @ C, background=255),
    )


def dot_scenario(*, clock) -> dict:
    """The emulator's scenario of the dot scene: the Spectra, the scope marker on the stations."""
    t, scope = sc.hold_keyframes(dot_stations())
    return {
        "device": "spectra",
        "seed": 3,
        "tools": [sc.tool_entry("scope", "generic_scope_marker", t, scope)],
        "clock": clock,
    }


def write_pair_video(paths, scene: str, *, seed: int = 0) -> None:
    """The rig's video of ``scene`` (``"board"`` or ``"dot"``): one path, both images side by side
    (left | right, 1280 x 480); two paths, the left and the right camera's (640 x 480 each)."""
    from endolab.io.video import VideoFileWriter
    from endolab.sim.render import render_pattern

    left, right = cameras()
    if scene == "board":
        C, b = T_left_grid(), board()

        def render(t):
            k = int(t // (sc.HOLD_S + sc.MOVE_S))
            return render_pattern(b, left, C[k]), render_pattern(b, right, T_RIGHT_LEFT @ C[k])

        n, moving = len(C), False
    elif scene == "dot":
        t_key, scope = sc.hold_keyframes(dot_stations())

        def render(t):
            return dot_pair(se3.interpolate_poses(t_key, scope, [t])[0])

        n, moving = len(DOT_TILTS), True
    else:
        raise ValueError(f"scene must be 'board' or 'dot'; got {scene!r}")
    shapes = [(SIZE[1], SIZE[0])] * 2
    frames = sc.scene_frames(render, n, shapes, moving=moving, seed=seed)
    if len(paths) == 1:
        with VideoFileWriter(paths[0], sc.FPS, (2 * SIZE[0], SIZE[1])) as w:
            for a, b_ in frames:
                w.write(np.hstack([a, b_]))
        return
    with VideoFileWriter(paths[0], sc.FPS, SIZE) as wl, VideoFileWriter(paths[1], sc.FPS, SIZE) as wr:
        for a, b_ in frames:
            wl.write(a)
            wr.write(b_)


def duration_s(scene: str) -> float:
    """The scene's length (s): from the first hold's start to the last hold's end."""
    return sc.duration_s(len(BOARD_ANGLES) if scene == "board" else len(DOT_TILTS))


# ---- the Cramér-Rao bound of a stereo calibration ---------------------------------------------------


def _stereo_corners(theta: np.ndarray, n_dist: int, n_views: int) -> np.ndarray:
    """Both images' corners (2 V M * 2,) px of the parameters ``theta`` (:func:`stereo_crlb`'s order)."""
    from endolab.camera import CameraModel, project_points

    p = board().points_grid
    k = 4 + n_dist

    def cam(v):
        K = np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])
        return CameraModel(K, np.r_[v[4:k], np.zeros(5 - n_dist)], SIZE)

    cl, cr = cam(theta[:k]), cam(theta[k : 2 * k])
    T_rl = se3.from_R_t(
        se3.exp_so3(theta[2 * k : 2 * k + 3]) @ T_RIGHT_LEFT[:3, :3], theta[2 * k + 3 : 2 * k + 6]
    )
    out = []
    for i in range(n_views):
        v = theta[2 * k + 6 + 6 * i : 2 * k + 12 + 6 * i]
        C = se3.from_R_t(se3.exp_so3(v[:3]), v[3:])
        out.append(project_points(se3.transform_points(C, p), cl))
        out.append(project_points(se3.transform_points(T_rl @ C, p), cr))
    return np.concatenate(out).ravel()


def stereo_crlb(sigma_px: float, *, n_dist: int = 5) -> dict:
    """The Cramér-Rao standard deviations of a stereo calibration from the board stations.

    The measurements are every corner of every station in both images with independent Gaussian noise
    of ``sigma_px`` per axis; the parameters are both cameras' ``fx, fy, cx, cy`` and ``n_dist``
    distortion coefficients, ``T_right_left`` (a rotation vector left-multiplying the truth's, its
    translation) and each station's ``T_left_grid`` (nuisances), as ``cv2.stereoCalibrate`` estimates
    them. The Jacobian is taken at the truth by central differences.

    Returns
    -------
    dict
        ``sd_{fx,fy,cx,cy}_{left,right}`` (px), ``sd_dist_{left,right}`` (``n_dist``,) in OpenCV's order
        and, for ``T_right_left``, ``rms_rot_deg`` (the RMS angle of the rotation error) and
        ``rms_trans_mm`` (the RMS length of the translation error).
    """
    from endolab.solvers.bounds import crlb

    C = T_left_grid()
    k = 4 + n_dist
    cams = [
        np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], D[:n_dist]]
        for K, D in ((K_LEFT, DIST_LEFT), (K_RIGHT, DIST_RIGHT))
    ]
    theta = np.concatenate(
        [*cams, np.zeros(3), T_RIGHT_LEFT[:3, 3], *[np.r_[se3.log_so3(c[:3, :3]), c[:3, 3]] for c in C]]
    )
    steps = np.full(theta.size, 1e-6)
    steps[: 2 * k] = [*([1e-3] * 4), *([1e-6] * n_dist)] * 2
    J = np.empty((4 * len(C) * len(board().points_grid), theta.size))
    for j, h in enumerate(steps):
        d = np.zeros_like(theta)
        d[j] = h
        J[:, j] = (
            _stereo_corners(theta + d, n_dist, len(C)) - _stereo_corners(theta - d, n_dist, len(C))
        ) / (2 * h)
    cov = crlb(J / sigma_px)
    sd = np.sqrt(np.diag(cov))
    out = {}
    for side, o in (("left", 0), ("right", k)):
        for i, name in enumerate(("fx", "fy", "cx", "cy")):
            out[f"sd_{name}_{side}"] = float(sd[o + i])
        out[f"sd_dist_{side}"] = sd[o + 4 : o + k]
    r = slice(2 * k, 2 * k + 3)
    t = slice(2 * k + 3, 2 * k + 6)
    out["rms_rot_deg"] = float(np.degrees(np.sqrt(np.trace(cov[r, r]))))
    out["rms_trans_mm"] = float(np.sqrt(np.trace(cov[t, t])))
    return out


def corner_sigma_px(rms_px: float, *, n_dist: int = 5) -> float:
    """The corners' noise per axis (px) estimated from a stereo calibration of the board stations whose
    RMS reprojection error (``cv2.stereoCalibrate``'s, over both images' points) is ``rms_px``: the
    RMS over the 2-D residuals is ``sqrt(2)`` times the per-axis one, and the fit took ``P`` of the
    ``M`` measurements' degrees of freedom (``sigma^2 = M / (M - P) * rms^2 / 2``)."""
    m = 4 * len(BOARD_ANGLES) * len(board().points_grid)
    p = 2 * (4 + n_dist) + 6 + 6 * len(BOARD_ANGLES)
    return float(rms_px / np.sqrt(2.0) * np.sqrt(m / (m - p)))
