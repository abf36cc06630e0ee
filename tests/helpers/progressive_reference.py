"""Fixed progressive invariant-point sequences (paper 002) and the estimates recorded on them.

``tests/data/progressive_reference.npy`` holds what :class:`ProgressiveInvariantPoint` returned on the
sequences of :func:`sequences` at commit eb7827f, before its solver was made faster (same iterations,
same answers: ``tests/test_progressive_reference.py`` checks them to 1e-9). Rewrite the file only
when the algorithm is meant to change::

    PYTHONPATH=. python -m tests.helpers.progressive_reference --write

One row per solved step: :data:`COLUMNS` (configuration, frames in the buffer, LM iterations of the
final stage, outliers flagged, ``T_scope_cam[:3, :4]`` row by row (mm), ``p_tracker_point`` (mm),
``sd_p_tracker_point_mm``), then the inlier mask of the buffer (1 / 0, NaN beyond the buffer).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from endolab.sim.synthetic.points import COV_CAM_POINT, invariant_point_scene
from endolab.solvers.invariant_point import ProgressiveInvariantPoint

PATH = Path(__file__).resolve().parent.parent / "data" / "progressive_reference.npy"
N_FRAMES = 40
COLUMNS = ("config", "n_frames", "n_iter", "n_outliers", *(f"X{i}{j}" for i in range(3) for j in range(4)))
COLUMNS += ("q_x", "q_y", "q_z", "sd_p_tracker_point_mm")


def _depth_covariances(p_cam: np.ndarray) -> np.ndarray:
    """Per-frame camera-point covariances (N, 3, 3) mm^2: lateral ~ depth, depth ~ depth^2 (stereo)."""
    u = p_cam[:, 2] / 70.0
    C = np.zeros((len(p_cam), 3, 3))
    C[:, 0, 0] = C[:, 1, 1] = (0.1 * u) ** 2
    C[:, 2, 2] = (0.5 * u**2) ** 2
    return C


def sequences() -> list[tuple[dict, np.ndarray, np.ndarray, np.ndarray | None]]:
    """``(constructor options, T_tracker_scope (N, 4, 4), p_cam_point (N, 3), per-frame cov or None)``.

    0. the default (Cauchy loss, unknown noise), two 40 mm tracker glitches (frames 4 and 21);
    1. Huber loss with per-frame camera-point covariances and tracker noise, one glitch (frame 12);
    2. the linear loss, unknown noise, no glitch.
    """
    s0 = invariant_point_scene(np.random.default_rng(20240), N_FRAMES, outliers=(4, 21))
    s1 = invariant_point_scene(np.random.default_rng(20241), N_FRAMES, outliers=(12,))
    s2 = invariant_point_scene(np.random.default_rng(20242), N_FRAMES, cov=COV_CAM_POINT)
    opts1 = dict(loss="huber", sigma_tracker_trans_mm=0.1, sigma_tracker_rot_rad=0.001)
    return [
        ({}, s0.T_tracker_scope, s0.p_cam_point, None),
        (opts1, s1.T_tracker_scope, s1.p_cam_point, _depth_covariances(s1.p_cam_point_true)),
        ({"loss": "linear"}, s2.T_tracker_scope, s2.p_cam_point, None),
    ]


def record() -> np.ndarray:
    """Run every sequence frame by frame; the table described in the module docstring."""
    rows = []
    for k, (opts, T, p, C) in enumerate(sequences()):
        prog = ProgressiveInvariantPoint(**opts)
        for i in range(len(T)):
            step = prog.add(T[i], p[i], None if C is None else C[i])
            if not step.solved:
                continue
            r = step.result
            mask = np.full(N_FRAMES, np.nan)
            mask[: step.n_frames] = r.inliers
            head = [k, step.n_frames, r.n_iter, step.n_outliers]
            rows.append(
                np.r_[
                    head, r.T_scope_cam[:3, :4].ravel(), r.p_tracker_point, step.sd_p_tracker_point_mm, mask
                ]
            )
    return np.array(rows)


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--write"]:
        sys.exit(
            "the file records the estimates before the solver was made faster; rewrite it only with --write"
        )
    PATH.parent.mkdir(exist_ok=True)
    np.save(PATH, record())
