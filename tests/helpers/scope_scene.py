"""A tracked scope held still at a few stations in front of a still chessboard: the NDI emulator's scenario
and the scope camera's video, rendered by the simulator for the same scene, with the truth kept beside.
With a tracked board (``setup``, paper 001's set-ups), the board's marker is a second tool.

* **Truth**: the camera (``K_TRUE``, ``DIST_TRUE``, 640 x 480), ``T_scope_cam`` (``X_TRUE``), the board's
  pose ``T_tracker_grid`` (``W_TRUE``, chosen so that the first station's scope pose is the identity at
  1.5 m in front of the Spectra, its markers facing the tracker).
* **Stations**: the camera 420 mm from the board, tilted by ``ANGLES``; the scope ``T_tracker_scope =
  W X^-1 C^-1``-style (``A = W inv(C) inv(X)``) held for ``HOLD_S`` and moved to the next in ``MOVE_S``
  (the emulator's keyframes: linear position, slerp rotation).
* **Video** (:func:`write_video`, lossless FFV1): while the scope holds, the board rendered through the
  true camera (2 grey levels of sensor noise), except for ``MARGIN_S`` at both ends of a hold (blank:
  a camera/tracker start offset smaller than that cannot pair a view with another station's pose);
  in the middle of each move two frames of the board seen from the moving scope (they must be refused
  as moving, not detected as views); blank elsewhere.

The emulator's tool is the scope's marker (``generic_scope_marker``); its measured poses carry the
Spectra's systematic field and jitter (``noise`` on), which bound how close the hand-eye can come.

**Set-ups** (``setup`` of :func:`keyframes`, :func:`scenario`, :func:`write_video`,
:func:`record_on_scene_clock`):

* ``"moving-scope"`` (the default, the scene above): one tool, the scope;
* ``"tracked-board"``: the same scene and video, with the board's marker (``"board"``,
  ``generic_4_marker``) tracked too, still at ``W_TRUE @ inv(G_TRUE)``;
* ``"moving-board"``: the scope clamped at ``A_CLAMPED`` (1.1 m in front of the Spectra) and the board
  moved through the same stations *relative to the camera* (``T_cam_grid(ANGLES[k])``: the board marker
  at ``A_CLAMPED X C_k inv(G_TRUE)``), held and moved on the same timeline. The video is the board's
  grid through the true camera at the interpolated relative pose.

``G_TRUE`` is ``T_gridmarker_grid``: the marker 90 mm beside the pattern, facing the tracker as the
printed side does.
"""

from __future__ import annotations

import numpy as np

from endolab import se3

K_TRUE = np.array([[600.0, 0.0, 321.0], [0.0, 600.0, 238.0], [0.0, 0.0, 1.0]])
DIST_TRUE = np.array([-0.1, 0.02, 0.0, 0.0, 0.0])
SIZE = (640, 480)
#: T_scope_cam: the camera 180 mm ahead of the marker, looking away from the tracker.
X_TRUE = se3.from_R_t(
    se3.exp_so3(np.radians([180.0, 0.0, 0.0])) @ se3.exp_so3(np.radians([3.0, -2.0, 1.5])),
    [4.0, -12.0, -180.0],
)
ANGLES = [
    (0, 0, 0),
    (25, 0, 5),
    (-25, 5, -5),
    (0, 25, 10),
    (5, -25, 0),
    (20, 20, 30),
    (-20, -20, -20),
    (20, -20, 45),
]
SETUPS = ("moving-scope", "tracked-board", "moving-board")
BOARD_TOOL = "board"
#: T_gridmarker_grid: the grid's axes turned by 180 deg about x (the marker's face normal is the grid's
#: -z, towards the camera and the tracker), the marker 90 mm left of the pattern's first corner.
G_TRUE = se3.inv(
    se3.from_R_t(
        se3.exp_so3(np.radians([180.0, 0.0, 0.0])) @ se3.exp_so3(np.radians([2.0, 1.0, -3.0])),
        [-90.0, 40.0, -5.0],
    )
)
#: moving-board: the clamped scope's T_tracker_scope (its markers facing the Spectra, 1.1 m away).
A_CLAMPED = se3.from_R_t(np.eye(3), [10.0, -20.0, -1100.0])
HOLD_S, MOVE_S, MARGIN_S = 1.0, 0.5, 0.2
FPS = 10.0
DISTANCE_MM = 420.0


def board():
    from endolab.patterns import Chessboard

    return Chessboard(9, 6, 25.0)  # 9 + 6 odd: a whole view has absolute ids


def camera():
    from endolab.camera import CameraModel

    return CameraModel(K_TRUE, DIST_TRUE, SIZE)


def T_cam_grid(angles_deg) -> np.ndarray:
    """The board seen tilted by ``angles_deg`` (rotation vector, deg) at ``DISTANCE_MM``, centred."""
    p = board().points_grid
    centre = (p.max(axis=0) + p.min(axis=0)) / 2
    R = se3.exp_so3(np.radians(angles_deg))
    return se3.from_R_t(R, -R @ centre + np.array([0.0, 0.0, DISTANCE_MM]))


def truth():
    """``(X, W, A)``: T_scope_cam, T_tracker_grid, and the stations' T_tracker_scope (S, 4, 4)."""
    C = np.stack([T_cam_grid(a) for a in ANGLES])
    A0 = se3.from_R_t(np.eye(3), [0.0, 0.0, -1500.0])
    W = A0 @ X_TRUE @ C[0]
    A = np.stack([W @ se3.inv(c) @ se3.inv(X_TRUE) for c in C])
    return X_TRUE, W, A


def keyframes(setup: str = "moving-scope"):
    """Keyframe times (s) and the scope's and the board marker's true poses ``T_tracker_scope``,
    ``T_tracker_gridmarker`` (K, 4, 4): hold each station ``HOLD_S``, move ``MOVE_S`` to the next."""
    if setup not in SETUPS:
        raise ValueError(f"setup must be one of {SETUPS}; got {setup!r}")
    X, W, A = truth()
    if setup == "moving-board":
        C = np.stack([T_cam_grid(a) for a in ANGLES])
        board = A_CLAMPED @ X @ C @ se3.inv(G_TRUE)
        scope = np.repeat(A_CLAMPED[None], len(ANGLES), axis=0)
    else:
        scope, board = A, np.repeat((W @ se3.inv(G_TRUE))[None], len(ANGLES), axis=0)
    t, scope = hold_keyframes(scope)
    return t, scope, np.repeat(board, 2, axis=0)


def hold_keyframes(stations):
    """Keyframe times (s) and poses (2 S, 4, 4) holding each of the ``S`` poses ``stations`` for
    ``HOLD_S``, then moving ``MOVE_S`` to the next (the timeline of every scene of this module)."""
    stations = np.asarray(stations, float)
    t = np.array([[k * (HOLD_S + MOVE_S), k * (HOLD_S + MOVE_S) + HOLD_S] for k in range(len(stations))])
    return t.ravel(), np.repeat(stations, 2, axis=0)


def timeline():
    """Keyframe times (s) and the scope's poses of the moving-scope scene."""
    t, scope, _ = keyframes()
    return t, scope


def duration_s(n_stations: int = len(ANGLES)) -> float:
    """From the first hold's start to the last hold's end (s)."""
    return n_stations * (HOLD_S + MOVE_S) - MOVE_S


def scope_pose(t_s: float, setup: str = "moving-scope") -> np.ndarray:
    """The scope's true pose at scene time ``t_s`` (the emulator's keyframe interpolation)."""
    t, scope, _ = keyframes(setup)
    return se3.interpolate_poses(t, scope, [min(max(t_s, t[0]), t[-1])])[0]


def board_pose(t_s: float, setup: str = "moving-scope") -> np.ndarray:
    """The board marker's true pose ``T_tracker_gridmarker`` at scene time ``t_s``."""
    t, _, board = keyframes(setup)
    return se3.interpolate_poses(t, board, [min(max(t_s, t[0]), t[-1])])[0]


def camera_grid_at(t_s: float, setup: str = "moving-scope") -> np.ndarray:
    """``T_cam_grid`` at scene time ``t_s``: ``inv(X) inv(T_tracker_scope) T_tracker_gridmarker G``."""
    return se3.inv(X_TRUE) @ se3.inv(scope_pose(t_s, setup)) @ board_pose(t_s, setup) @ G_TRUE


def tool_entry(name: str, geometry: str, t, T) -> dict:
    """An emulator scenario's passive tool ``name`` on the keyframes ``t`` (s), ``T`` (K, 4, 4)."""
    poses = []
    for M in T:
        q, p = se3.to_quat_wxyz(M)
        poses.append({"t_mm": [float(v) for v in p], "q": [float(v) for v in q]})
    return {
        "name": name,
        "kind": "passive",
        "geometry": geometry,
        "trajectory": {"type": "keyframes", "t_s": [float(v) for v in t], "poses": poses},
    }


def scenario(*, clock, setup: str = "moving-scope") -> dict:
    """The emulator's scenario: the Spectra, the scope marker (and the board's) on the keyframes."""
    t, scope, board = keyframes(setup)
    tools = [tool_entry("scope", "generic_scope_marker", t, scope)]
    if setup != "moving-scope":
        tools.append(tool_entry(BOARD_TOOL, "generic_4_marker", t, board))
    return {"device": "spectra", "seed": 3, "tools": tools, "clock": clock}


def frame_kind(t_s: float, n_stations: int = len(ANGLES)) -> str:
    """What the camera shows at scene time ``t_s``: ``"view"``, ``"moving"`` or ``"blank"``."""
    period = HOLD_S + MOVE_S
    k, phase = divmod(t_s, period)
    if MARGIN_S <= phase <= HOLD_S - MARGIN_S and k < n_stations:
        return "view"
    if HOLD_S + 0.15 <= phase <= HOLD_S + 0.35 and k < n_stations - 1:
        return "moving"
    return "blank"


def scene_frames(render, n_stations: int, shapes, *, moving: bool = True, seed: int = 0):
    """The frames of a scene on the hold timeline, one per ``1 / FPS`` from scene time 0.

    ``render(t_s)`` returns the noise-free images (float, one per camera) of the scene at ``t_s``; it is
    called once per hold (a held scene is still) and for each moving frame (``moving``: else those are
    blank too). Blank frames are grey (128), of ``shapes`` (one ``(H, W)`` per camera). Each image gets
    2 grey levels of sensor noise and is rounded to uint8. Yields a tuple of images (H, W) per frame.
    """
    rng = np.random.default_rng(seed)
    cache = {}
    blank = tuple(np.full(shape, 128.0) for shape in shapes)
    for i in range(int(np.ceil(duration_s(n_stations) * FPS)) + 1):
        t = i / FPS
        kind = frame_kind(t, n_stations)
        if kind == "moving" and not moving:
            kind = "blank"
        if kind == "blank":
            images = blank
        else:
            key = int(t // (HOLD_S + MOVE_S)) if kind == "view" else i
            if key not in cache:
                cache[key] = tuple(np.asarray(a, float) for a in render(t))
            images = cache[key]
        yield tuple(
            np.clip(np.rint(a + rng.normal(0.0, 2.0, a.shape)), 0, 255).astype(np.uint8) for a in images
        )


def write_video(path, *, seed: int = 0, setup: str = "moving-scope"):
    """The scope camera's video of the scene (FFV1), one frame per ``1 / FPS`` from scene time 0."""
    from endolab.io.video import VideoFileWriter
    from endolab.sim.render import render_pattern

    cam, b = camera(), board()
    with VideoFileWriter(path, FPS, SIZE) as w:
        for (img,) in scene_frames(
            lambda t: (render_pattern(b, cam, camera_grid_at(t, setup)),),
            len(ANGLES),
            [(SIZE[1], SIZE[0])],
            seed=seed,
        ):
            w.write(img)
    return path


def record_on_scene_clock(
    root, video_path, *, session_id: str = "session", rate_hz: float = 60.0, setup: str = "moving-scope"
):
    """Record the scene into a session through the real parts, on the emulator's virtual clock.

    The tracker is the emulator process read by the NDI driver (:class:`EmulatedTrackerSource`), polled
    once per device frame at scene time ``(j + 0.5) / rate_hz``; the camera is ``video_path`` read by
    :class:`CaptureVideoSource`; both written by the session :class:`Recorder`. So that the test runs in
    a few seconds instead of the scene's real time, every record's host time is the scene time (from
    a common origin): the session is what a recording of the scene in real time would be, without a
    camera/tracker latency.
    """
    import dataclasses
    import time

    from endolab.acquire import CaptureVideoSource, EmulatedTrackerSource
    from endolab.io.session import Recorder

    t0 = time.monotonic_ns()

    def ns(t):
        return t0 + int(round(t * 1e9))

    clock = {"mode": "virtual", "scale": 1000.0}
    with (
        EmulatedTrackerSource("spectra", scenario=scenario(clock=clock, setup=setup)) as trk,
        CaptureVideoSource(str(video_path)) as video,
        Recorder(root, session_id=session_id) as rec,
    ):
        rec.add_tracker(trk.dev, **trk.describe())
        rec.add_camera("cam0", **video.describe())
        i = 0
        n_video = int(np.ceil(duration_s() * FPS)) + 1
        for j in range(int((duration_s() + 0.3) * rate_hz)):
            t = (j + 0.5) / rate_hz
            while i < n_video and i / FPS <= t:
                f = video.read()
                rec.write_video_frame("cam0", f.image, t_grab_ns=ns(i / FPS), t_retrieve_ns=ns(i / FPS))
                i += 1
            frame = trk.poll_at(t)
            rec.write_frame(dataclasses.replace(frame, t_tx_ns=ns(t), t_rx_ns=ns(t)), err_kind=trk.err_kind)
        return rec.path
