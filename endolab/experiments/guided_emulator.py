"""The guided hand-eye session through the NDI emulator and a rendered video.

The session of :mod:`endolab.experiments.guided_acquisition` (same scene, estimator, noise model,
guidance, stopping rule and users), with the measurements taken the way a lab takes them:

* **Tracker**: the NDI emulator (Polaris Spectra profile, the model of
  :data:`~endolab.sim.trackers.POLARIS_SPECTRA` with a systematic field drawn from the session's seed;
  virtual clock) in its own process, read through the real driver
  (:class:`endolab.acquire.EmulatedTrackerSource`). The scope's marker
  (:data:`~endolab.sim.trackers.GENERIC_SCOPE_TOOL`) is the emulator's one tool. The session is
  interactive: before each pose is polled, the user's true pose (the guided move as executed, or a
  random draw) is sent to the emulator with its ``set_pose`` control, then the virtual clock is advanced
  ``HOLD_S`` and the tracker polled (:meth:`~endolab.acquire.EmulatedTrackerSource.poll_at`). The
  pose used is the driver's (the BX reply, float32), NaN when the marker is not seen.
* **Camera**: a video source (:class:`endolab.acquire.SimulatedVideoSource`) whose frames are the
  simulator's rendering (:func:`endolab.sim.render.render_pattern`, 2 grey levels of sensor noise) of
  the chessboard through the true camera at the true pose. Each frame is detected
  (``BOARD.detect``), a view is kept only if every corner is found, and the pattern's pose
  ``T_cam_grid`` is the PnP of the detected corners (:func:`endolab.solvers.pnp.solve_pnp`).
* **Estimator**: the hand-eye is solved from the driver's poses, the PnP poses and the detected
  corners (ML on the corners), never from simulated-direct quantities; the achieved tip error is
  checked against the truth the notebook knows (``T_scope_cam`` of the simulated scope).

Differences from the direct simulation, stated plainly: the emulator holds each pose still, so there is
no hand tremor and no camera/tracker skew; the corners are detected in rendered images (their error is
the detector's, not 0.2 px Gaussian); the tracker's systematic field is the emulator's device for the
seed, not the direct simulation's. A plain chessboard's labels are ambiguous under a half turn; the
labelling of each view is the one whose camera motions best match the tracker's motions in rotation
angle (the angle of ``A`` equals the angle of ``B`` in ``AX = XB``), which uses measured quantities
only.
"""

from __future__ import annotations

import numpy as np

from .. import se3
from ..acquire import EmulatedTrackerSource, SimulatedVideoSource
from ..acquire.half_turn import choose_half_turn, half_turn_permutation
from ..errors import EndolabError
from ..sim.render import render_pattern
from ..solvers.handeye import CornerObservations, solve_hand_eye
from ..solvers.pnp import solve_pnp
from .design import BOARD, CORNER_SIGMA_PX, SCOPE
from .guided_acquisition import (
    HOLD_S,
    MAX_POSES,
    TOLERANCE_MM,
    _check_session_args,
    _steps,
    _truth,
)

__all__ = ["TOOL_NAME", "emulator_scenario", "emulated_session_steps"]

TOOL_NAME = "scope"
NOISE_SIGMA_DN = 2.0


def emulator_scenario(seed: int) -> dict:
    """The emulator's scenario: the Spectra profile, this seed, one passive scope tool, a virtual clock.

    The tool starts at the middle of the volume; the session moves it with the ``set_pose`` control.
    """
    return {
        "device": "spectra",
        "seed": int(seed),
        "tools": [
            {
                "name": TOOL_NAME,
                "kind": "passive",
                "geometry": "generic_scope_marker",
                "trajectory": {"type": "static", "pose": {"t_mm": [0.0, 0.0, -1500.0], "q": [1, 0, 0, 0]}},
            }
        ],
        "clock": {"mode": "virtual", "scale": 1000.0},
    }


class _RenderedCamera:
    """The video source's render hook: the chessboard seen from the pose last set (3-channel uint8)."""

    def __init__(self, seed: int) -> None:
        self.T_cam_grid = np.eye(4)
        self.rng = np.random.default_rng([seed, 7])

    def __call__(self, t_s: float) -> np.ndarray:
        g = render_pattern(BOARD, SCOPE.camera, self.T_cam_grid, noise_sigma_dn=NOISE_SIGMA_DN, rng=self.rng)
        return np.repeat(np.asarray(g)[:, :, None], 3, axis=2)


class _EmulatedSession:
    """The session's measurements through the emulator (tracker) and the video source (camera)."""

    def __init__(self, seed: int, tracker: EmulatedTrackerSource, video: SimulatedVideoSource, camera):
        self.tracker, self.video, self.camera = tracker, video, camera
        self.A_meas: list[np.ndarray] = []
        self.A_true: list[np.ndarray] = []
        self.uv: list[np.ndarray] = []
        self.C: list[np.ndarray] = []
        self.n_polls = 0
        self.perm = half_turn_permutation(BOARD)

    def measure(self, A0: np.ndarray) -> bool:
        """Put the scope at true pose ``A0``, poll the tracker, grab and detect a frame; False if lost."""
        X, Y = _truth()
        self.tracker.emulator.control("set_pose", tool=TOOL_NAME, T=np.asarray(A0).tolist())
        self.n_polls += 1
        A = self.tracker.poll_at(HOLD_S * self.n_polls).pose(TOOL_NAME)
        self.camera.T_cam_grid = se3.inv(X) @ se3.inv(A0) @ Y
        image = self.video.read().image
        if not np.isfinite(A).all():
            return False
        try:
            det = BOARD.detect(image[:, :, 0])
        except EndolabError:
            return False
        if det.coverage < 1.0:
            return False
        uv = np.empty((len(BOARD.points_grid), 2))
        uv[det.ids] = det.image_points
        uv, C = self._label(A, uv)
        self.A_meas.append(A)
        self.A_true.append(np.asarray(A0, float))
        self.uv.append(uv)
        self.C.append(C)
        return True

    def _label(self, A: np.ndarray, uv: np.ndarray):
        """The labelling (as detected or half-turned) whose motions agree with the tracker's."""
        cands = [(u, solve_pnp(BOARD.points_grid, u, SCOPE.camera).T_cam_grid) for u in (uv, uv[self.perm])]
        if not self.A_meas:
            return cands[0]
        k = choose_half_turn(self.A_meas, self.C, A, [C for _, C in cands])
        return cands[k]

    def solve(self, noise):
        corners = CornerObservations(BOARD.points_grid, self.uv, SCOPE.camera, CORNER_SIGMA_PX)
        return solve_hand_eye(np.array(self.A_meas), np.array(self.C), corners=corners, tracker_noise=noise)


def emulated_session_steps(
    strategy: str,
    seed: int,
    *,
    tolerance_mm: float = TOLERANCE_MM,
    max_poses: int = MAX_POSES,
    resolve_every: int = 1,
):
    """The guided (or random) session through the emulator and the rendered video, step by step.

    Parameters and records as :func:`endolab.experiments.guided_acquisition.session_steps`; in the
    records, ``T_tracker_scope`` are the driver's poses, ``corners_px`` the detected corners of the last
    view (in the labelling chosen), ``T_tracker_scope_true`` the poses sent to the emulator. Each record
    also has ``source`` (``"emulator"``) and ``n_polls`` (tracker polls so far, including lost views).
    The emulator process runs while the generator is consumed and stops when it ends or is closed.
    """
    _check_session_args(strategy, tolerance_mm, max_poses, resolve_every)
    return _emulated(strategy, int(seed), float(tolerance_mm), int(max_poses), int(resolve_every))


def _emulated(strategy: str, seed: int, tolerance_mm: float, max_poses: int, resolve_every: int):
    camera = _RenderedCamera(seed)
    video = SimulatedVideoSource(camera, realtime=False, cam="cam0")
    with EmulatedTrackerSource("spectra", scenario=emulator_scenario(seed)) as tracker, video:
        sess = _EmulatedSession(seed, tracker, video, camera)
        for rec in _steps(strategy, seed, tolerance_mm, max_poses, resolve_every, sess):
            yield {**rec, "source": "emulator", "n_polls": sess.n_polls}
