"""Invariant-point hand-eye calibration (paper 002): exact recovery, ML at the Cramer-Rao bound, errors
shrinking with N, robust recovery from an outlier frame, the progressive calibrator equal to the batch
solver, forward/backward errors and the stopping rule, and the input contracts."""

from __future__ import annotations

import numpy as np
import pytest

from endolab import se3
from endolab.camera import CameraModel, project_points
from endolab.errors import ConvergenceError, DegenerateInputError, InputError
from endolab.sim.synthetic.points import COV_CAM_POINT, invariant_point_scene
from endolab.solvers.bounds_points import crlb_invariant_point
from endolab.solvers.invariant_point import (
    InvariantPointBase,
    ProgressiveInvariantPoint,
    solve_invariant_point,
)
from tests.helpers.tolerances import TOL

CAMERA = CameraModel(
    np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]), [], (640, 480)
)  # paper 002: 640x480


def _errors(r, s):
    w = se3.log_so3(r.T_scope_cam[:3, :3] @ s.T_scope_cam[:3, :3].T)
    return (
        w @ w,
        np.sum((r.T_scope_cam[:3, 3] - s.T_scope_cam[:3, 3]) ** 2),
        np.sum((r.p_tracker_point - s.p_tracker_point) ** 2),
    )


@pytest.mark.parametrize("init", ["linear", "identity"])
def test_exact_recovery_without_noise(init, rng):
    s = invariant_point_scene(rng, 20, cov=np.eye(3) * 1e-30)
    r = solve_invariant_point(s.T_tracker_scope, s.p_cam_point_true, init=init)
    assert se3.rot_err_deg(r.T_scope_cam, s.T_scope_cam) < TOL.rot_deg
    assert se3.trans_err_mm(r.T_scope_cam, s.T_scope_cam) < TOL.trans_mm
    assert np.abs(r.p_tracker_point - s.p_tracker_point).max() < TOL.trans_mm and r.rms_mm < TOL.trans_mm


def test_ml_estimate_reaches_the_bound_and_beats_plain_least_squares():
    rng = np.random.default_rng(1)
    err = {"ml": [], "ls": []}
    bound = []
    for _ in range(120):
        s = invariant_point_scene(rng, 30)
        b = crlb_invariant_point(
            s.T_tracker_scope, s.T_scope_cam, s.p_tracker_point, cov_cam_point=s.cov_cam_point
        )
        bound.append(
            [b.rmse["rot_deg"] ** 2, b.rmse["t_scope_cam_mm"] ** 2, b.rmse["p_tracker_point_mm"] ** 2]
        )
        err["ml"].append(
            _errors(solve_invariant_point(s.T_tracker_scope, s.p_cam_point, cov_cam_point=s.cov_cam_point), s)
        )
        err["ls"].append(_errors(solve_invariant_point(s.T_tracker_scope, s.p_cam_point), s))
    bnd = np.sqrt(np.mean(bound, axis=0))
    ml, ls = (np.sqrt(np.mean(err[k], axis=0)) * [np.degrees(1), 1, 1] for k in ("ml", "ls"))
    np.testing.assert_allclose(ml / bnd, 1.0, atol=0.15)  # Monte-Carlo error of 120 trials: about 4 %
    assert np.all(ls > 1.5 * ml)  # the paper's unweighted residual ignores the depth uncertainty


def test_error_shrinks_with_frames():
    rng = np.random.default_rng(2)
    med = {
        n: np.median(
            [
                np.sqrt(_errors(solve_invariant_point(s.T_tracker_scope, s.p_cam_point), s)[1])
                for s in (invariant_point_scene(rng, n) for _ in range(15))
            ]
        )
        for n in (10, 160)
    }
    assert med[160] < 0.4 * med[10]


def test_robust_loss_recovers_from_an_outlier_frame():
    """Paper 002, iteration 5: a wrong marker localisation gave a 41.95 mm forward error."""
    rng = np.random.default_rng(3)
    s = invariant_point_scene(rng, 40, outliers=(4,))
    plain = solve_invariant_point(s.T_tracker_scope, s.p_cam_point)
    for loss in ("cauchy", "huber"):
        r = solve_invariant_point(s.T_tracker_scope, s.p_cam_point, loss=loss)
        assert not r.inliers[4] and r.inliers.sum() >= 38
        assert se3.trans_err_mm(r.T_scope_cam, s.T_scope_cam) < 0.3 * se3.trans_err_mm(
            plain.T_scope_cam, s.T_scope_cam
        )
        clean = solve_invariant_point(s.T_tracker_scope[r.inliers], s.p_cam_point[r.inliers])
        assert se3.trans_err_mm(r.T_scope_cam, clean.T_scope_cam) < 1e-6  # final fit = LS on the inliers


def _base(s_rng):
    """A base frame (paper 002, section 3): the dot seen from one more pose, and its probed position."""
    b = invariant_point_scene(s_rng, 1, cov=np.eye(3) * 1e-30)
    T_cam_tracker = se3.inv(b.T_tracker_scope[0] @ b.T_scope_cam)
    uv = project_points(se3.transform_points(T_cam_tracker, b.p_tracker_point)[None], CAMERA)
    return InvariantPointBase(b.T_tracker_scope, b.p_cam_point_true, b.p_tracker_point, uv)


def test_progressive_equals_batch_and_reports_errors():
    rng = np.random.default_rng(4)
    s = invariant_point_scene(rng, 40, outliers=(7,))
    prog = ProgressiveInvariantPoint(camera=CAMERA, base=_base(rng), tolerance_mm=0.5)
    steps = [prog.add(T, p) for T, p in zip(s.T_tracker_scope, s.p_cam_point, strict=True)]
    assert not steps[6].solved and np.isnan(steps[6].forward_error_mm) and steps[7].solved
    batch = solve_invariant_point(s.T_tracker_scope, s.p_cam_point, loss="cauchy")
    r = prog.result
    # both stop within the LM tolerance (1e-10 relative) of the same minimum
    assert se3.rot_err_deg(r.T_scope_cam, batch.T_scope_cam) < 1e-7
    assert se3.trans_err_mm(r.T_scope_cam, batch.T_scope_cam) < 1e-6
    assert np.abs(r.p_tracker_point - batch.p_tracker_point).max() < 1e-6
    assert np.array_equal(r.inliers, batch.inliers) and not r.inliers[7]
    fwd = np.array([st.forward_error_mm for st in steps[7:]])
    bwd = np.array([st.backward_error_px for st in steps[7:]])
    assert np.all(np.isfinite(fwd)) and np.all(np.isfinite(bwd))
    assert fwd[-5:].mean() < fwd[:5].mean() and bwd[-1] < 10
    assert prog.stopped and any(st.stop for st in steps)
    assert steps[-1].n_outliers == 1  # the glitch only


def test_progressive_stops_on_predicted_uncertainty_without_base():
    rng = np.random.default_rng(5)
    s = invariant_point_scene(rng, 60)
    prog = ProgressiveInvariantPoint(tolerance_mm=0.2, cov_cam_point=COV_CAM_POINT)
    for T, p in zip(s.T_tracker_scope, s.p_cam_point, strict=True):
        step = prog.add(T, p)
        if step.stop:
            break
    assert step.stop and step.sd_p_tracker_point_mm <= 0.2 and 8 <= step.n_frames < 60
    assert np.isnan(step.forward_error_mm)


def test_progressive_passes_max_iter_to_the_solver():
    s = invariant_point_scene(np.random.default_rng(6), 8)
    starved = ProgressiveInvariantPoint(max_iter=1)
    with pytest.raises(ConvergenceError, match="did not converge in 1 iterations"):
        for T, p in zip(s.T_tracker_scope, s.p_cam_point, strict=True):
            starved.add(T, p)
    roomy = ProgressiveInvariantPoint(max_iter=2000)
    steps = [roomy.add(T, p) for T, p in zip(s.T_tracker_scope, s.p_cam_point, strict=True)]
    assert steps[-1].solved


def test_contracts():
    s = invariant_point_scene(np.random.default_rng(6), 10)
    T, p = s.T_tracker_scope, s.p_cam_point
    with pytest.raises(InputError, match="at least 5 frames"):
        solve_invariant_point(T[:4], p[:4])
    with pytest.raises(InputError, match="same number"):
        solve_invariant_point(T, p[:-1])
    bad = p.copy()
    bad[1, 2] = np.nan
    with pytest.raises(InputError, match="NaN"):
        solve_invariant_point(T, bad)
    with pytest.raises(InputError, match="loss must be one of"):
        solve_invariant_point(T, p, loss="l1")
    with pytest.raises(InputError, match="both T_scope_cam0 and p_tracker_point0"):
        solve_invariant_point(T, p, T_scope_cam0=np.eye(4))
    with pytest.raises(InputError, match="positive definite"):
        solve_invariant_point(T, p, cov_cam_point=-np.eye(3))
    trans = T.copy()
    trans[:, :3, :3] = T[0, :3, :3]
    with pytest.raises(DegenerateInputError, match="hardly rotated"):
        solve_invariant_point(trans, p)
    line = np.c_[np.zeros((10, 2)), np.linspace(50, 90, 10)]
    with pytest.raises(DegenerateInputError, match="collinear"):
        solve_invariant_point(T, line)
    prog = ProgressiveInvariantPoint()
    with pytest.raises(InputError, match="no estimate yet"):
        prog.result  # noqa: B018
    with pytest.raises(InputError, match="tolerance_px needs camera"):
        ProgressiveInvariantPoint(tolerance_px=1.0)
    with pytest.raises(InputError, match="min_frames"):
        ProgressiveInvariantPoint(min_frames=3)
    with pytest.raises(InputError, match="one \\(4, 4\\) pose"):
        prog.add(T, p[0])
    with pytest.raises(InputError, match="loss must be one of"):
        ProgressiveInvariantPoint(loss="l1")  # the options are checked when built, not at the first solve
    with pytest.raises(InputError, match="sigma_tracker_rot_rad"):
        ProgressiveInvariantPoint(sigma_tracker_rot_rad=-1.0)
    with pytest.raises(InputError, match="positive definite"):
        prog.add(T[0], p[0], -np.eye(3))
    assert prog.n_frames == 0  # a refused frame is not buffered
