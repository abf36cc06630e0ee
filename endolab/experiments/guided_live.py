"""The live guided loop with a simulated user, through the NDI emulator and a rendered video.

:func:`endolab.acquire.guided_hand_eye.calibrate_hand_eye_guided` is the loop a user runs with a real
tracker and camera: the scope is moved by hand and views are taken when it is held still. Here the
hand is simulated on the scene of :mod:`endolab.experiments.guided_acquisition`:

* **The user** holds the scope still; after each accepted view (the loop's status callback) moves it
  smoothly (geodesic interpolation over ``move_s``, default 0.4 s) to the next pose and holds it. The
  guided user performs the instruction's move (the fixed first tilts, then the guidance's best move,
  else the next best) with the experiment's execution error (5 deg, 10 mm RMS), retried while the
  pose would lose the pattern or the marker (:data:`~endolab.experiments.guided_acquisition.WORKSPACE`
  at the truth: the user sees the screen and the tracker's light); the random user goes to a random
  admissible pose. The first pose is the experiment's first pose for the seed. If no view is taken
  within ``PATIENCE_S`` of holding (the pattern not fully found, or the marker not seen, though the
  pose is admissible at the truth: the detector can miss a corner a few pixels from the image's edge),
  the user tries the move again, from the last view's pose with a new execution error.
* **The tracker** is the NDI emulator (Polaris Spectra, the seed's device, virtual clock) read through
  the real driver; the scene clock is the video's (frame ``k`` at ``k / fps``): before each frame the
  emulator's clock is advanced to it and the tool set to the user's pose at that instant
  (``set_pose``), so the loop's pose and frame times are both scene time.
* **The camera** is a :class:`~endolab.acquire.SimulatedVideoSource` whose frames are
  :func:`~endolab.sim.render.render_pattern` of the chessboard through the true camera at the user's
  true pose (2 grey levels of sensor noise, drawn once per pose: a held pose gives the same frame; one
  texture resolution for every view, fine enough down to 50 mm; a grey frame when the camera faces
  away from the board mid-move).

Everything is deterministic for a seed (the emulator's samples depend on the frame index, the user's
and the camera's generators on the seed). :func:`live_session` runs one session, :func:`live_steps_table`
and :func:`live_summary` set it against the truth, :func:`live_comparison` runs both users over seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from .. import se3
from ..acquire import EmulatedTrackerSource, SimulatedVideoSource
from ..acquire.guided_hand_eye import GuidedHandEyeRun, calibrate_hand_eye_guided
from ..errors import InputError
from ..sim.render import render_pattern
from .design import BOARD, SCOPE
from .guided_acquisition import (
    EXECUTION_RETRIES,
    EXECUTION_ROT_DEG,
    EXECUTION_TRANS_MM,
    MAX_POSES,
    STRATEGIES,
    TOLERANCE_MM,
    WORKSPACE,
    _random_poses,
    _truth,
)
from .guided_emulator import NOISE_SIGMA_DN, TOOL_NAME, emulator_scenario

__all__ = [
    "FPS",
    "MOVE_S",
    "PATIENCE_S",
    "Hand",
    "Camera",
    "SimulatedUser",
    "next_pose",
    "first_pose",
    "LiveSession",
    "live_session",
    "achieved_tip_mm",
    "live_steps_table",
    "live_summary",
    "live_comparison",
]

FPS = 15.0
"""Frame rate of the simulated camera (frames per scene second)."""
MOVE_S = 0.4
"""How long the simulated user takes to move between views (s)."""
PATIENCE_S = 2.0
"""How long the simulated user holds a pose that gives no view before trying the move again (s)."""
PX_PER_MM = round(1.5 * float(SCOPE.camera.K[0, 0]) / 50.0, 1)  # render_pattern's 1.5 texels/px at 50 mm


class Hand:
    """The user's true scope pose ``T_tracker_scope`` over scene time: held, or moving to a target."""

    def __init__(self, A0, move_s: float = MOVE_S):
        self.A, self.path, self.move_s = np.asarray(A0, float), None, float(move_s)
        self.moves: list[tuple[float, float]] = []
        self.log: dict[float, np.ndarray] = {}  # the true pose at every time it was asked for

    def pose_at(self, t: float) -> np.ndarray:
        """The true pose at scene time ``t`` (s), non-decreasing from call to call."""
        if self.path is not None:
            t0, A_from, A_to = self.path
            if t >= t0 + self.move_s:
                self.A, self.path = A_to, None
            else:
                u = min(max((t - t0) / self.move_s, 0.0), 1.0)
                self.log[t] = se3.interpolate_poses([0.0, 1.0], np.stack([A_from, A_to]), [u])[0]
                return self.log[t]
        self.log[t] = self.A
        return self.A

    def move_to(self, t0: float, A_to) -> None:
        """Start moving at scene time ``t0`` to the true pose ``A_to`` (4, 4)."""
        self.path = (float(t0), self.A.copy(), np.asarray(A_to, float))
        self.moves.append((float(t0), float(t0) + self.move_s))

    def still_since(self, t: float) -> float:
        """When the scope last stopped moving before ``t`` (-inf if it never moved)."""
        ends = [e for s, e in self.moves if s <= t]
        return max(ends) if ends else -math.inf


class Camera:
    """The chessboard rendered through the true camera at a true pose (grey when it is not in front)."""

    def __init__(self, seed: int):
        self.rng, self.last, self.image = np.random.default_rng([seed, 7]), None, None

    def image_at(self, A) -> np.ndarray:
        """The (H, W, 3) uint8 frame at true scope pose ``A``; the last one again if ``A`` is unchanged."""
        if self.last is None or not np.array_equal(A, self.last):
            X, Y = _truth()
            C = se3.inv(X) @ se3.inv(A) @ Y
            try:
                g = render_pattern(
                    BOARD, SCOPE.camera, C, px_per_mm=PX_PER_MM, noise_sigma_dn=NOISE_SIGMA_DN, rng=self.rng
                )
            except InputError:  # mid-move, the camera turned away from the board
                g = np.full(SCOPE.camera.image_size[::-1], 128, np.uint8)
            self.last, self.image = np.array(A), np.repeat(np.asarray(g)[:, :, None], 3, axis=2)
        return self.image


def guided_next(A_now, view, rng) -> np.ndarray:
    """The guided user's next true pose: the instruction's move (else the next best), executed with error."""
    X, Y = _truth()
    g = view.guidance
    if g is None:  # the first views: the fixed tilts
        moves = [view.move]
    else:
        order = np.lexsort((np.abs([m.amount for m in g.moves]), g.after_mm))
        moves = [g.moves[i] for i in order if g.feasible[i]]
    for m in moves:
        for _ in range(EXECUTION_RETRIES):
            w = rng.normal(0.0, math.radians(EXECUTION_ROT_DEG) / math.sqrt(3), 3)
            rho = rng.normal(0.0, EXECUTION_TRANS_MM / math.sqrt(3), 3)
            A = A_now @ X @ m.T_cam_camnew @ se3.from_R_t(se3.exp_so3(w), rho) @ se3.inv(X)
            if WORKSPACE.admissible(A[None], X, Y)[0]:
                return A
    return _random_poses(rng, 1)[0]


def next_pose(strategy: str, A_now, view, rng) -> np.ndarray:
    """The next true pose of the guided or the random user."""
    return guided_next(A_now, view, rng) if strategy == "guided" else _random_poses(rng, 1)[0]


def first_pose(seed: int) -> np.ndarray:
    """The experiment's first true pose for ``seed``."""
    return _random_poses(np.random.default_rng([seed, 3]), 1)[0]


class SimulatedUser:
    """The user's reaction to the loop's status: move on after a view, try again when none comes.

    Parameters
    ----------
    strategy : {"guided", "random"}
    hand : Hand
    rng : numpy.random.Generator
        The user's execution errors and random poses.
    """

    def __init__(self, strategy: str, hand: Hand, rng: np.random.Generator):
        self.strategy, self.hand, self.rng = strategy, hand, rng
        self.last_A, self.last_view = None, None

    def __call__(self, status) -> None:
        """React to one frame's :class:`~endolab.acquire.guided_hand_eye.FrameStatus`."""
        hand, t = self.hand, status.t_s
        if status.stop:
            return
        if status.accepted:
            self.last_A, self.last_view = hand.A.copy(), status.view
        elif self.last_view is None or hand.path is not None or t - hand.still_since(t) <= PATIENCE_S:
            return
        hand.move_to(t + 1.0 / FPS, next_pose(self.strategy, self.last_A, self.last_view, self.rng))


class _Scene:
    """The emulator's tool and the rendered camera on the video's clock."""

    def __init__(self, tracker, hand: Hand, camera: Camera):
        self.tracker, self.hand, self.camera = tracker, hand, camera
        self.t_s, self.sent = 0.0, None

    def render(self, t_s: float) -> np.ndarray:
        """The video source's hook: the emulator's clock and tool to ``t_s``, then the frame."""
        self.tracker.emulator.control("advance", dt_s=max(t_s - self.t_s, 0.0))
        self.t_s = t_s
        A = self.hand.pose_at(t_s)
        if self.sent is None or not np.array_equal(A, self.sent):
            self.tracker.emulator.control("set_pose", tool=TOOL_NAME, T=A.tolist())
            self.sent = np.array(A)
        return self.camera.image_at(A)


@dataclass(frozen=True, eq=False)
class LiveSession:
    """One simulated live session.

    Attributes
    ----------
    run : GuidedHandEyeRun
    statuses : list of FrameStatus
        Every frame's status.
    hand : Hand
        The truth: ``hand.log`` (the true pose at each frame time), ``hand.moves`` (when it moved).
    """

    run: GuidedHandEyeRun
    statuses: list
    hand: Hand


def live_session(
    strategy: str,
    seed: int,
    *,
    tolerance_mm: float = TOLERANCE_MM,
    max_views: int = MAX_POSES,
    move_s: float = MOVE_S,
    on_status=None,
) -> LiveSession:
    """The live loop with a simulated guided or random user, through the emulator and a rendered video.

    Parameters
    ----------
    strategy : {"guided", "random"}
    seed : int
        The emulator's device, the first pose, the user's execution errors and the sensor noise.
    tolerance_mm, max_views
        The loop's stop (:func:`~endolab.acquire.guided_hand_eye.calibrate_hand_eye_guided`).
    move_s : float
        How long each move takes (s).
    on_status : callable(FrameStatus), optional
        Also called on every frame, before the simulated user reacts (e.g. a
        :class:`~endolab.plotting.guided_live.LiveGuidanceView`); it gets the frame's image.

    Returns
    -------
    LiveSession
        Its ``statuses`` without their images (a session renders hundreds of frames).
    """
    if strategy not in STRATEGIES:
        raise InputError(f"strategy must be one of {STRATEGIES}; got {strategy!r}")
    if on_status is not None and not callable(on_status):
        raise InputError(f"on_status must be a callable taking a FrameStatus, or None; got {on_status!r}")
    hand, camera, user = Hand(first_pose(seed), move_s), Camera(seed), np.random.default_rng([seed, 4])
    statuses: list = []
    with EmulatedTrackerSource("spectra", scenario=emulator_scenario(seed)) as tracker:
        scene = _Scene(tracker, hand, camera)
        react = SimulatedUser(strategy, hand, user)

        def each_frame(s) -> None:
            statuses.append(replace(s, image=None))
            if on_status is not None:
                on_status(s)
            react(s)

        with SimulatedVideoSource(scene.render, fps=FPS, realtime=False, n_frames=100 * max_views) as video:
            run = calibrate_hand_eye_guided(
                tracker,
                TOOL_NAME,
                video,
                BOARD,
                SCOPE.camera,
                tolerance_mm,
                max_views,
                each_frame,
                frame_time_s=lambda f: f.index / FPS,  # scene time: the emulator was advanced to it
                pose_time_s=lambda f: scene.t_s,
            )
    return LiveSession(run, statuses, hand)


def achieved_tip_mm(view) -> float:
    """The achieved tip error of a view's estimate: ``|t_est - t_true|`` of ``T_scope_cam`` (mm).

    Parameters
    ----------
    view : ViewStatus
        The loop's status after a view (:class:`~endolab.acquire.guided_status.ViewStatus`).

    Returns
    -------
    float
        Against the scene's true ``T_scope_cam`` (the camera centre is the tip); NaN before the first
        estimate. The ``achieved_tip_mm`` of :class:`~endolab.plotting.guided_live.LiveGuidanceView`.
    """
    if view.T_scope_cam is None:
        return math.nan
    return float(se3.trans_err_mm(view.T_scope_cam, _truth()[0]))


def live_steps_table(session: LiveSession) -> pd.DataFrame:
    """A session view by view, against the truth: what the user read after each view, and how far off it was.

    Parameters
    ----------
    session : LiveSession

    Returns
    -------
    pandas.DataFrame
        One row per view: ``n_poses`` (views so far), ``t_s`` (the view's scene time, s),
        ``predicted_tip_mm``, ``achieved_tip_mm`` (``|t_est - t_true|`` of that view's estimate of
        ``T_scope_cam``, mm; NaN before the first estimate), ``residual_rms_mm`` (the consistency
        residual, the proxy without the truth) and ``instruction``; the columns
        :func:`~endolab.plotting.guidance.plot_error_history` draws.
    """
    rows = []
    for v, h in zip(session.run.views, session.run.history, strict=True):
        rows.append(
            {
                "n_poses": h.n_views,
                "t_s": v.t_s,
                "predicted_tip_mm": h.predicted_tip_mm,
                "achieved_tip_mm": achieved_tip_mm(h),
                "residual_rms_mm": h.residual_rms_mm,
                "instruction": h.instruction,
            }
        )
    return pd.DataFrame(rows)


def live_summary(session: LiveSession) -> dict:
    """A session's result against the truth.

    Parameters
    ----------
    session : LiveSession

    Returns
    -------
    dict
        ``n_views``, ``n_frames``, ``scene_s`` (the session's length in scene time, s), ``reached``,
        ``predicted_tip_mm`` at the stop and ``achieved_tip_mm`` (``|t_est - t_true|`` of the result's
        ``T_scope_cam``, mm), ``predicted_rot_deg`` (the bound's RMS rotation error) and
        ``achieved_rot_deg``.
    """
    X, _ = _truth()
    run = session.run
    return {
        "n_views": len(run.views),
        "n_frames": len(session.statuses),
        "scene_s": session.statuses[-1].t_s,
        "reached": run.reached,
        "predicted_tip_mm": run.history[-1].predicted_tip_mm,
        "achieved_tip_mm": float(se3.trans_err_mm(run.result.T_scope_cam, X)),
        "predicted_rot_deg": float(run.bound["rmse_T_scope_cam_rot_deg"]),
        "achieved_rot_deg": float(se3.rot_err_deg(run.result.T_scope_cam, X)),
    }


def live_comparison(seeds, *, tolerance_mm: float = TOLERANCE_MM) -> pd.DataFrame:
    """Both simulated users of :func:`live_session` on every seed.

    Returns
    -------
    pandas.DataFrame
        One row per (seed, strategy): ``seed``, ``strategy`` and :func:`live_summary`.
    """
    rows = []
    for seed in seeds:
        for strategy in STRATEGIES:
            s = live_session(strategy, int(seed), tolerance_mm=tolerance_mm)
            rows.append({"seed": int(seed), "strategy": strategy, **live_summary(s)})
    return pd.DataFrame(rows)
