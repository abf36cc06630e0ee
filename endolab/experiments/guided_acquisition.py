"""Guided versus random hand-eye acquisition, simulated: does following the guidance need fewer poses?

Issue 18, item 2: after each accepted pose, :func:`endolab.solvers.guidance.hand_eye_guidance` says
which move of the scope reduces the predicted tip error most, and the session stops when the
predicted tip error reaches a tolerance. This module simulates two users on the same scene, the same
tracker and the same three first poses, and counts the poses each needs (``docs/guidance.md``).

Set-up (every number is an ASSUMPTION of this simulation unless a source is given)
---------------------------------------------------------------------------------
* **Scene** (shared with :mod:`endolab.experiments.design`): the NDI Polaris Spectra model
  (:data:`~endolab.sim.trackers.POLARIS_SPECTRA` through :class:`~endolab.sim.trackers.OpticalTracker`:
  every sphere with the depth-dependent systematic field and jitter, the pose refitted), a new device
  (systematic field) per seed; the 0 deg scope :data:`~endolab.sim.endoscopes.FORWARD_0` (camera
  300 mm in front of :data:`~endolab.sim.trackers.GENERIC_SCOPE_TOOL`) 1.5 m from the tracker; the
  static 8 x 6 chessboard of 5 mm squares; corners projected through the true camera with 0.2 px
  Gaussian noise.
* **Admissible poses** (:data:`WORKSPACE`): the pattern's centre 70-150 mm in front of the camera,
  every corner at least 5 px inside the image, the viewing axis within 50 deg of the pattern's normal,
  the marker inside the tracker's volume and facing it (the tracker's own facing limit).
* **Random user**: each pose drawn uniformly from the admissible range (tilt uniform over the disc of
  view angles <= 50 deg about the pattern's centre, roll uniform in +-180 deg, distance uniform in
  70-150 mm), redrawn until it is admissible and the tracker reports the marker.
* **Guided user**: performs the recommended move (:func:`~endolab.solvers.guidance.candidate_moves`:
  tilts of 15, 30, 45 deg; rolls about the viewing axis of 15, 30, 45, 90, 135, 180 deg, because a
  scope rolls freely about its shaft and the random user's roll is free too; translations of 20 and
  40 mm, not the module's 50 and 100 mm defaults, because the board is seen from 70-150 mm) with an
  execution error: a random rotation with ``EXECUTION_ROT_DEG`` (5 deg) RMS angle and a random
  displacement with ``EXECUTION_TRANS_MM`` (10 mm) RMS length, both in the camera frame. If the
  executed pose is not admissible or not tracked, the user tries again (up to ``EXECUTION_RETRIES``
  times), then falls back to the next-best move.
* **Both**: the first ``N_INITIAL`` poses are the same random draws; the hand holds each pose with
  physiological tremor (:func:`~endolab.sim.motions.physiological_tremor`), and the camera frame is
  taken up to half a tracker frame (1/120 s) before or after the tracker sample, so the two sensors
  see slightly different poses; the tracker measures with its systematic field, which the noise model
  below does not contain as a bias. None of these errors is in the estimator's model.
* **Estimator and bound**: :func:`~endolab.solvers.handeye.solve_hand_eye` (Kronecker closed form,
  then ML on the corners and tracker poses) with a tracker noise model pooled over 8 reference devices
  at 40 admissible poses (:func:`noise_model`, as :mod:`endolab.experiments.design` does, but fixed
  once as a lab would characterise its tracker); the predicted tip error is the CRLB formula at the
  current estimate and the measured poses (:func:`~endolab.solvers.guidance.predicted_tip_error_mm`),
  re-solved every ``resolve_every`` poses and always before the stop is accepted.
* **Stopping**: predicted RMS error of the camera centre (the distal tip) <= ``tolerance_mm``
  (default :data:`TOLERANCE_MM`, 0.125 mm: half the Spectra's volumetric RMS accuracy at one sphere,
  so that the calibration adds at most 12 % in quadrature to a single sphere's error), or
  ``max_poses`` (40) poses.
* **Achieved error**: ``|t_est - t_true|`` of ``T_scope_cam`` at the stop (mm).

:func:`run_session` runs one user; :func:`compare_strategies` both over seeds; :func:`comparison_summary`
reduces the rows to the median and 90th percentile per strategy.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pandas as pd

from .. import se3
from ..acquire.guided_hand_eye import (  # the scene's admissible region and candidate moves, defined once
    MARGIN_PX,
    MAX_VIEW_ANGLE_DEG,
    ROLLS_DEG,
    ROTATIONS_DEG,
    TRANSLATIONS_MM,
    VIEW_DISTANCE_MM,
)
from ..camera import project_points
from ..errors import EndolabError, InputError
from ..sim.error_maps import pooled_pose_noise
from ..sim.motions import physiological_tremor
from ..sim.render import render_pattern
from ..sim.trackers import OpticalTracker
from ..solvers.guidance import Workspace, hand_eye_guidance, pose_information, predicted_tip_error_mm
from ..solvers.handeye import CornerObservations, PoseNoise, solve_hand_eye
from .design import BOARD, CORNER_SIGMA_PX, SCOPE, TOOL, TRACKER, _reference_worlds, _tracker_grid

__all__ = [
    "TOLERANCE_MM",
    "MAX_POSES",
    "N_INITIAL",
    "STRATEGIES",
    "WORKSPACE",
    "noise_model",
    "session_steps",
    "run_session",
    "steps_table",
    "render_view",
    "compare_strategies",
    "comparison_summary",
]

TOLERANCE_MM = 0.5 * float(TRACKER.accuracy_rms_mm)
"""Default stopping tolerance on the predicted RMS tip error (mm): half the tracker's volumetric RMS
accuracy (0.125 mm for the Spectra's 0.25 mm), so that the calibration adds at most 12 % in quadrature
(``sqrt(1 + 0.5**2)``) to the error of a single tracked sphere."""
MAX_POSES = 40
N_INITIAL = 3
STRATEGIES = ("guided", "random")
DISTANCE_MM = 1500.0  # the nominal marker distance from the tracker (mm), as the design study's
EXECUTION_ROT_DEG = 5.0
EXECUTION_TRANS_MM = 10.0
EXECUTION_RETRIES = 5
SKEW_S = 1.0 / 120.0  # camera vs tracker sample time: up to half a 60 Hz tracker frame either way
HOLD_S = 3.0  # time between poses (s): the tremor is sampled at different phases
N_NOISE_POSES = 40

WORKSPACE = Workspace(
    SCOPE.camera,
    BOARD.points_grid,
    distance_mm=VIEW_DISTANCE_MM,
    max_view_angle_deg=MAX_VIEW_ANGLE_DEG,
    margin_px=MARGIN_PX,
    marker_in_volume=TRACKER.volume.contains,
    marker_normal_scope=TOOL.normal_tool,
    max_marker_angle_deg=TRACKER.max_marker_angle_deg,
)
"""The admissible poses of both simulated users (and the guidance's feasibility checks)."""


def _truth() -> tuple[np.ndarray, np.ndarray]:
    return SCOPE.T_scope_cam, _tracker_grid(DISTANCE_MM)


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` admissible true scope poses ``T_tracker_scope`` (n, 4, 4), uniform in the admissible range."""
    X, Y = _truth()
    out: list[np.ndarray] = []
    s = math.radians(MAX_VIEW_ANGLE_DEG)
    c = BOARD.points_grid.mean(0)
    for _ in range(200):
        m = 4 * (n - len(out)) + 4
        phi, tilt = rng.uniform(0.0, 2 * math.pi, m), s * np.sqrt(rng.random(m))
        roll, d = rng.uniform(-math.pi, math.pi, m), rng.uniform(*VIEW_DISTANCE_MM, m)
        zero = np.zeros(m)
        Q = se3.exp_so3(np.c_[tilt * np.cos(phi), tilt * np.sin(phi), zero]) @ se3.exp_so3(
            np.c_[zero, zero, roll]
        )
        A = Y @ se3.from_R_t(Q, c - d[:, None] * Q[:, :, 2]) @ se3.inv(X)
        out.extend(A[WORKSPACE.admissible(A, X, Y)][: n - len(out)])
        if len(out) >= n:
            return np.array(out)
    raise InputError("could not draw admissible poses; widen WORKSPACE's distance or view-angle range")


@lru_cache(maxsize=1)
def noise_model() -> PoseNoise:
    """The tracker noise model of the estimator and the bound: pooled over 8 reference devices.

    The pose-error covariance of :data:`~endolab.sim.trackers.GENERIC_SCOPE_TOOL` at 40 admissible poses
    (fixed seed), over the reference devices of :mod:`endolab.experiments.design` (other systematic
    fields than any session's device, with jitter): what a lab would measure by characterising its
    tracker, and white from pose to pose, which the session's device is not.
    """
    A = _random_poses(np.random.default_rng(0x6D1D), N_NOISE_POSES)
    return pooled_pose_noise(_reference_worlds(), TOOL, A)


class _Session:
    """One simulated user's measurements: tracker samples and noisy corners of held poses."""

    def __init__(self, seed: int) -> None:
        self.tracker = OpticalTracker(TRACKER, rng=np.random.default_rng([seed, 0]))
        self.rng = np.random.default_rng([seed, 1])  # measurement noise: the same stream for both users
        self.tremor = physiological_tremor(np.random.default_rng([seed, 2]))
        self.A_meas: list[np.ndarray] = []
        self.A_true: list[np.ndarray] = []
        self.uv: list[np.ndarray] = []

    def measure(self, A0: np.ndarray) -> bool:
        """Hold the true pose ``A0`` (4, 4) and record it; False if the marker or a corner is lost."""
        X, Y = _truth()
        t = HOLD_S * len(self.A_meas)
        skew = self.rng.uniform(-SKEW_S, SKEW_S)
        A_t, A_c = self.tremor.apply(np.array([t, t + skew]), np.stack([A0, A0]))
        s = self.tracker.measure(TOOL, A_t[None])
        if not bool(s.ok[0]):
            return False
        C = se3.inv(X) @ se3.inv(A_c) @ Y
        uv = project_points(
            se3.transform_points(C, BOARD.points_grid), SCOPE.camera, behind="nan", outside="nan"
        )
        w, h = SCOPE.camera.image_size
        if not (np.isfinite(uv).all() and uv.min() > 0 and uv[:, 0].max() < w and uv[:, 1].max() < h):
            return False
        self.A_meas.append(s.T_tracker_tool[0])
        self.A_true.append(A0)
        self.uv.append(uv + self.rng.normal(0.0, CORNER_SIGMA_PX, uv.shape))
        return True

    def solve(self, noise: PoseNoise):
        corners = CornerObservations(BOARD.points_grid, self.uv, SCOPE.camera, CORNER_SIGMA_PX)
        return solve_hand_eye(np.array(self.A_meas), corners=corners, tracker_noise=noise)


def _execute(sess: _Session, rng, g) -> None:
    """The guided user: the best moves in order, each with execution error, until one pose is recorded."""
    X, Y = _truth()
    order = np.lexsort((np.abs([m.amount for m in g.moves]), g.after_mm))
    A_last = sess.A_true[-1]
    for i in order[: max(int(g.feasible.sum()), 1)]:
        for _ in range(EXECUTION_RETRIES):
            w = rng.normal(0.0, math.radians(EXECUTION_ROT_DEG) / math.sqrt(3), 3)
            rho = rng.normal(0.0, EXECUTION_TRANS_MM / math.sqrt(3), 3)
            M = g.moves[i].T_cam_camnew @ se3.from_R_t(se3.exp_so3(w), rho)
            A0 = A_last @ X @ M @ se3.inv(X)  # the user moves the real camera: the true X applies
            if WORKSPACE.admissible(A0[None], X, Y)[0] and sess.measure(A0):
                return
    _random_user(sess, rng)  # nothing worked: the user takes some admissible pose


def _random_user(sess: _Session, rng) -> None:
    for _ in range(100):
        if sess.measure(_random_poses(rng, 1)[0]):
            return
    raise InputError("the tracker lost the marker at 100 admissible poses in a row; check WORKSPACE")


def _predicted(sess: _Session, noise: PoseNoise, X_hat, Y_hat) -> float:
    S = pose_information(
        np.array(sess.A_meas),
        X_hat,
        Y_hat,
        tracker_noise=noise,
        p_grid=BOARD.points_grid,
        camera=SCOPE.camera,
        pixel_sigma_px=CORNER_SIGMA_PX,
    )
    return predicted_tip_error_mm(S.sum(0), X_hat)


def session_steps(
    strategy: str,
    seed: int,
    *,
    tolerance_mm: float = TOLERANCE_MM,
    max_poses: int = MAX_POSES,
    resolve_every: int = 1,
):
    """One simulated acquisition, step by step: a record after every pose count from ``N_INITIAL``.

    The session of :func:`run_session` (which consumes this generator), exposed as it goes: after each
    accepted pose, the predicted tip error of the current estimate, its achieved error against the
    truth, what the user is told to do next and the poses taken so far.

    Parameters
    ----------
    strategy, seed, tolerance_mm, max_poses, resolve_every
        As :func:`run_session`.

    Yields
    ------
    dict
        ``n_poses``; ``predicted_tip_mm`` (the CRLB formula at the current estimate, mm);
        ``achieved_tip_mm`` (``|t_est - t_true|`` of ``T_scope_cam``, mm; NaN where the estimate was
        not re-solved at this pose) and ``estimate_error_mm`` (the same for the latest estimate, never
        NaN); ``reached`` (predicted <= tolerance on a fresh estimate); ``stop`` (the last record);
        ``instruction`` (what to do next, in words); ``predicted_after_mm`` (the guidance's predicted
        error after the recommended move; NaN for the random user and at the stop);
        ``T_tracker_scope`` (n_poses, 4, 4, the tracker's measurements), ``T_tracker_scope_true``
        (n_poses, 4, 4), ``corners_px`` (the last pose's noisy corners, (N, 2) px), ``T_scope_cam`` (the
        current estimate), ``T_tracker_cam`` (the measured poses through the estimate, (n_poses, 4, 4)),
        ``pattern_points_tracker`` (the pattern's points through the estimated ``T_tracker_grid``,
        (M, 3) mm) and ``tolerance_mm``.
    """
    _check_session_args(strategy, tolerance_mm, max_poses, resolve_every)
    return _steps(strategy, int(seed), float(tolerance_mm), int(max_poses), int(resolve_every))


def _steps(strategy: str, seed: int, tolerance_mm: float, max_poses: int, resolve_every: int, sess=None):
    """The session loop; ``sess`` measures the poses (default: the simulated :class:`_Session`)."""
    X, _ = _truth()
    noise = noise_model()
    sess = _Session(seed) if sess is None else sess
    init_rng = np.random.default_rng([seed, 3])  # the same first poses for both users
    while len(sess.A_meas) < N_INITIAL:
        _random_user(sess, init_rng)
    user_rng = np.random.default_rng([seed, 4 + STRATEGIES.index(strategy)])
    est = sess.solve(noise)
    X_hat, Y_hat, fresh = est.T_scope_cam, est.T_tracker_grid, True
    while True:
        pred = _predicted(sess, noise, X_hat, Y_hat)
        n = len(sess.A_meas)
        stop = (pred <= tolerance_mm and fresh) or n >= max_poses
        if pred <= tolerance_mm and not stop:  # confirm on a fresh estimate before stopping
            X_hat, Y_hat, fresh = _resolve(sess, noise, X_hat, Y_hat)
            continue
        g = None
        if not stop and strategy == "guided":
            g = hand_eye_guidance(
                np.array(sess.A_meas),
                X_hat,
                Y_hat,
                tracker_noise=noise,
                workspace=WORKSPACE,
                pixel_sigma_px=CORNER_SIGMA_PX,
                tolerance_mm=tolerance_mm,
                rotations_deg=ROTATIONS_DEG,
                translations_mm=TRANSLATIONS_MM,
                rolls_deg=ROLLS_DEG,
            )
        err = float(se3.trans_err_mm(X_hat, X))
        yield {
            "n_poses": n,
            "predicted_tip_mm": float(pred),
            "achieved_tip_mm": err if fresh else math.nan,
            "estimate_error_mm": err,
            "reached": bool(pred <= tolerance_mm and fresh),
            "stop": bool(stop),
            "instruction": _step_instruction(g, stop, pred, tolerance_mm, n),
            "predicted_after_mm": float(g.predicted_after_mm) if g is not None else math.nan,
            "T_tracker_scope": np.array(sess.A_meas),
            "T_tracker_scope_true": np.array(sess.A_true),
            "corners_px": sess.uv[-1].copy(),
            "T_scope_cam": X_hat.copy(),
            "T_tracker_cam": np.array(sess.A_meas) @ X_hat,
            "pattern_points_tracker": se3.transform_points(Y_hat, BOARD.points_grid),
            "tolerance_mm": float(tolerance_mm),
        }
        if stop:
            return
        if g is not None:
            _execute(sess, user_rng, g)
        else:
            _random_user(sess, user_rng)
        fresh = False
        if len(sess.A_meas) % resolve_every == 0:
            X_hat, Y_hat, fresh = _resolve(sess, noise, X_hat, Y_hat)


def _step_instruction(g, stop: bool, pred: float, tolerance_mm: float, n: int) -> str:
    if stop and pred <= tolerance_mm:
        return f"stop: the predicted tip error {pred:.3f} mm is within the tolerance {tolerance_mm:g} mm"
    if stop:
        return f"stop: {n} poses, the cap; the predicted tip error {pred:.3f} mm is above the tolerance"
    if g is None:
        return "take another pose anywhere in the admissible range"
    return str(g.instruction)


def _check_session_args(strategy, tolerance_mm, max_poses, resolve_every) -> None:
    if strategy not in STRATEGIES:
        raise InputError(f"strategy must be one of {STRATEGIES}; got {strategy!r}")
    if isinstance(max_poses, bool) or int(max_poses) != max_poses or max_poses <= N_INITIAL:
        raise InputError(f"max_poses must be an integer > {N_INITIAL}; got {max_poses!r}")
    if isinstance(resolve_every, bool) or int(resolve_every) != resolve_every or resolve_every < 1:
        raise InputError(f"resolve_every must be a positive integer; got {resolve_every!r}")
    if not (isinstance(tolerance_mm, (int, float)) and math.isfinite(tolerance_mm) and tolerance_mm > 0):
        raise InputError(f"tolerance_mm must be a positive tip error in mm; got {tolerance_mm!r}")


def run_session(
    strategy: str,
    seed: int,
    *,
    tolerance_mm: float = TOLERANCE_MM,
    max_poses: int = MAX_POSES,
    resolve_every: int = 1,
) -> dict:
    """One simulated acquisition until the predicted tip error reaches ``tolerance_mm`` or ``max_poses``.

    Parameters
    ----------
    strategy : {"guided", "random"}
    seed : int
        The tracker device, the first poses and the measurement noise (the same for both strategies).
    tolerance_mm : float
        Stopping tolerance on the predicted RMS tip error (mm, > 0).
    max_poses : int
        Cap on the number of poses (> ``N_INITIAL``).
    resolve_every : int
        Re-solve the hand-eye every this many poses (the guidance and the prediction use the latest
        estimate); a stop is only accepted on a fresh estimate.

    Returns
    -------
    dict
        ``strategy``, ``seed``, ``n_poses``, ``reached`` (the tolerance, before the cap),
        ``predicted_tip_mm`` and ``achieved_tip_mm`` (``|t_est - t_true|`` of ``T_scope_cam``) at the
        stop, ``predicted_history_mm`` and ``achieved_history_mm`` (lists, one entry per pose count from
        ``N_INITIAL``; achieved is NaN where no solve was made).
    """
    steps = list(
        session_steps(
            strategy, seed, tolerance_mm=tolerance_mm, max_poses=max_poses, resolve_every=resolve_every
        )
    )
    last = steps[-1]
    return {
        "strategy": strategy,
        "seed": int(seed),
        "n_poses": last["n_poses"],
        "reached": bool(last["predicted_tip_mm"] <= tolerance_mm),
        "predicted_tip_mm": last["predicted_tip_mm"],
        "achieved_tip_mm": last["estimate_error_mm"],
        "predicted_history_mm": [r["predicted_tip_mm"] for r in steps],
        "achieved_history_mm": [r["achieved_tip_mm"] for r in steps],
    }


def render_view(T_tracker_scope_true, *, noise_sigma_dn: float = 2.0, seed: int = 0) -> dict:
    """The simulated camera's image of the pattern at a true scope pose, and its detected corners.

    What the live view would show at that pose: the session's chessboard rendered through the true
    camera (:func:`endolab.sim.render.render_pattern`, with sensor noise), detected by the chessboard
    detector, beside the corners projected through the true camera (the truth).

    Parameters
    ----------
    T_tracker_scope_true : array_like, shape (4, 4)
        A true scope pose, e.g. a row of a :func:`session_steps` record's ``T_tracker_scope_true``.
    noise_sigma_dn : float
        Sensor noise of the render (grey levels).
    seed : int
        Seed of the sensor noise.

    Returns
    -------
    dict
        ``image`` (H, W) uint8, ``detection`` (:class:`endolab.patterns.Detection`), ``truth_px``
        (the true projection nearest each detected corner, (N, 2) px; by position, since a
        chessboard's labels are ambiguous under a half turn) and ``corner_rms_px`` (detected against
        true, px).
    """
    X, Y = _truth()
    A = np.asarray(T_tracker_scope_true, dtype=float)
    if A.shape != (4, 4) or not np.isfinite(A).all():
        raise InputError(f"T_tracker_scope_true must be one finite 4 x 4 pose; got shape {A.shape}")
    T_cam_grid = se3.inv(X) @ se3.inv(A) @ Y
    image = render_pattern(
        BOARD, SCOPE.camera, T_cam_grid, noise_sigma_dn=noise_sigma_dn, rng=np.random.default_rng(seed)
    )
    det = BOARD.detect(image)
    every = project_points(se3.transform_points(T_cam_grid, BOARD.points_grid), SCOPE.camera)
    # nearest true corner: a chessboard's labels are ambiguous under a half turn, its positions are not
    d2 = np.sum((det.image_points[:, None, :] - every[None, :, :]) ** 2, axis=2)
    truth = every[np.argmin(d2, axis=1)]
    rms = float(np.sqrt(np.mean(np.min(d2, axis=1))))
    return {"image": image, "detection": det, "truth_px": truth, "corner_rms_px": rms}


def steps_table(steps) -> pd.DataFrame:
    """The scalar columns of :func:`session_steps`' records, one row per pose count.

    Parameters
    ----------
    steps : sequence of dict
        Records of :func:`session_steps`.

    Returns
    -------
    pandas.DataFrame
        ``n_poses``, ``predicted_tip_mm``, ``achieved_tip_mm``, ``predicted_after_mm``, ``reached``,
        ``instruction``.
    """
    cols = ["n_poses", "predicted_tip_mm", "achieved_tip_mm", "predicted_after_mm", "reached", "instruction"]
    steps = list(steps)
    if not steps or any(not isinstance(r, dict) or not set(cols) <= set(r) for r in steps):
        raise InputError("steps must be a non-empty list of session_steps(...) records")
    return pd.DataFrame([{c: r[c] for c in cols} for r in steps])


def _resolve(sess: _Session, noise: PoseNoise, X_hat, Y_hat):
    try:
        r = sess.solve(noise)
    except EndolabError:  # keep the last estimate; the next pose may fix it
        return X_hat, Y_hat, False
    return r.T_scope_cam, r.T_tracker_grid, True


def compare_strategies(
    seeds, *, tolerance_mm: float = TOLERANCE_MM, max_poses: int = MAX_POSES, resolve_every: int = 1
) -> pd.DataFrame:
    """Both strategies on every seed: one row per (seed, strategy) of :func:`run_session`.

    Parameters
    ----------
    seeds : iterable of int
    tolerance_mm, max_poses, resolve_every
        As :func:`run_session`.

    Returns
    -------
    pandas.DataFrame
    """
    rows = [
        run_session(s, int(seed), tolerance_mm=tolerance_mm, max_poses=max_poses, resolve_every=resolve_every)
        for seed in seeds
        for s in STRATEGIES
    ]
    return pd.DataFrame(rows)


def comparison_summary(rows: pd.DataFrame) -> pd.DataFrame:
    """Median and 90th percentile of poses to tolerance and of the errors at the stop, per strategy.

    Parameters
    ----------
    rows : pandas.DataFrame
        :func:`compare_strategies`.

    Returns
    -------
    pandas.DataFrame
        One row per strategy: ``n_sessions``, ``reached`` (sessions that reached the tolerance before
        the cap), ``poses_median``, ``poses_p90``, ``achieved_tip_mm_median``, ``achieved_tip_mm_p90``,
        ``predicted_tip_mm_median``, ``fewer_poses`` (seeds on which this strategy needed strictly fewer
        poses than the other).
    """
    need = {"strategy", "seed", "n_poses", "reached", "achieved_tip_mm", "predicted_tip_mm"}
    if not need <= set(rows.columns):
        raise InputError(f"rows lack {sorted(need - set(rows.columns))}; pass compare_strategies(...)")
    wide = rows.pivot(index="seed", columns="strategy", values="n_poses")
    out = []
    for s, g in rows.groupby("strategy", sort=False):
        other = [c for c in wide.columns if c != s]
        fewer = int((wide[s] < wide[other[0]]).sum()) if other else 0
        out.append(
            {
                "strategy": s,
                "n_sessions": len(g),
                "reached": int(g.reached.sum()),
                "poses_median": float(np.median(g.n_poses)),
                "poses_p90": float(np.percentile(g.n_poses, 90)),
                "achieved_tip_mm_median": float(np.median(g.achieved_tip_mm)),
                "achieved_tip_mm_p90": float(np.percentile(g.achieved_tip_mm, 90)),
                "predicted_tip_mm_median": float(np.median(g.predicted_tip_mm)),
                "fewer_poses": fewer,
            }
        )
    return pd.DataFrame(out)
