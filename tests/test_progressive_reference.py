"""ProgressiveInvariantPoint (paper 002) returns today the estimates recorded before its solver was
made faster: on the fixed sequences of :mod:`tests.helpers.progressive_reference` (the default Cauchy
loss with two glitches, Huber with per-frame covariances and tracker noise, the linear loss) every
step has the same LM iteration count, the same inliers and the same ``T_scope_cam``,
``p_tracker_point`` and predicted uncertainty to 1e-9 (mm, and unitless rotation entries)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers import progressive_reference as ref

RECORDED = np.load(ref.PATH)
NOW = ref.record()
N_HEAD = len(ref.COLUMNS)
AGREE = 1e-9  # mm, and the unitless rotation entries: a faster solver, not a different one


def test_every_step_is_recorded():
    assert NOW.shape == RECORDED.shape
    assert np.array_equal(NOW[:, :2], RECORDED[:, :2])  # configuration, frames in the buffer


@pytest.mark.parametrize("config", [0, 1, 2])
def test_same_iterations_inliers_and_estimates(config):
    now, rec = NOW[NOW[:, 0] == config], RECORDED[RECORDED[:, 0] == config]
    assert np.array_equal(now[:, 2], rec[:, 2]), "LM iterations of the final stage"
    assert np.array_equal(now[:, 3], rec[:, 3]), "outliers flagged"
    assert np.array_equal(now[:, N_HEAD:], rec[:, N_HEAD:], equal_nan=True), "inlier masks"
    rot = [ref.COLUMNS.index(f"X{i}{j}") for i in range(3) for j in range(3)]
    mm = [ref.COLUMNS.index(c) for c in ("X03", "X13", "X23", "q_x", "q_y", "q_z", "sd_p_tracker_point_mm")]
    assert np.abs(now[:, rot] - rec[:, rot]).max() < AGREE
    assert np.abs(now[:, mm] - rec[:, mm]).max() < AGREE
    if config < 2:
        assert rec[-1, 3] == (2 if config == 0 else 1)  # the glitches are caught in the recording too
