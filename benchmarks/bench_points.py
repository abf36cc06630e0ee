"""Point problems: rotation centre (paper 000), progressive invariant point (paper 002), pivot.

Rows:

* Wu et al.'s RANSAC as paper 000 uses it, 180 points x 2000 loops: CPU time (target <= 15 ms; the
  paper reports < 0.5 s in C++) and its centre RMSE against the Cramer-Rao bound, split into the
  in-plane and the axial component, beside the geometric fit and RANSAC + geometric fit;
* a progressive invariant-point update (paper 002) with 100 frames in the buffer: CPU time per frame
  with the default Cauchy loss and with the linear loss (target <= 3 ms);
* invariant-point ML RMSE over the bound (target <= 1.1x, 200 trials), beside the paper's unweighted
  least squares;
* pivot calibration RMSE over the bound for the algebraic, sphere and weighted (ML) methods.

Times are ``time.process_time`` medians (one thread; other processes on the machine do not count).
``run(n_trials)`` takes fewer trials for a quick look.
"""

from __future__ import annotations

import time

import numpy as np

from endolab import se3
from endolab.sim.synthetic.points import circle_scene, invariant_point_scene, pivot_poses
from endolab.solvers.bounds_points import crlb_circle_centre, crlb_invariant_point, crlb_pivot
from endolab.solvers.invariant_point import ProgressiveInvariantPoint, solve_invariant_point
from endolab.solvers.pivot import solve_pivot
from endolab.solvers.rotation_centre import fit_rotation_circle


def _cpu_ms(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return 1e3 * float(np.median(ts))


def _circle_rows(n_trials: int, rng) -> list[dict]:
    s0 = circle_scene(rng)
    b = crlb_circle_centre(s0.centre, s0.normal, s0.radius_mm, s0.angles_rad, sigma_mm=s0.sigma_mm)
    rows = []
    for method in ("wu", "geometric", "ransac"):
        sq = []
        for _ in range(n_trials):
            s = circle_scene(rng)
            d = fit_rotation_circle(s.points, method, rng=rng).centre - s.centre
            sq.append((d @ d, (d @ s.normal) ** 2))
        tot, ax = np.sqrt(np.mean(sq, axis=0))
        inp = np.sqrt(max(tot**2 - ax**2, 0.0))
        ms = _cpu_ms(lambda m=method: fit_rotation_circle(s0.points, m, rng=rng), 20)
        rows.append(
            {
                "what": f"circle centre, {method}",
                "n": "180 pts, 2000 loops, sigma 0.5 mm",
                "cpu_ms": ms,
                "rmse_mm": float(tot),
                "ratio_to_bound": float(tot / b.rmse["centre_mm"]),
                "axial_ratio": float(ax / b.rmse["centre_axial_mm"]),
                "in_plane_ratio": float(inp / b.rmse["centre_in_plane_mm"]),
                "target": "<= 15 ms (wu)" if method == "wu" else "ratio ~1",
            }
        )
    return rows


def _progressive_rows(rng) -> list[dict]:
    s = invariant_point_scene(rng, 130)
    rows = []
    for loss in ("cauchy", "linear"):  # the default robust loss, and plain least squares
        prog = ProgressiveInvariantPoint(loss=loss)
        for T, p in zip(s.T_tracker_scope[:100], s.p_cam_point[:100], strict=True):
            prog.add(T, p)
        ts = []
        for T, p in zip(s.T_tracker_scope[100:], s.p_cam_point[100:], strict=True):
            t0 = time.process_time()
            prog.add(T, p)
            ts.append(time.process_time() - t0)
        rows.append(
            {
                "what": f"progressive invariant-point update, {loss} loss",
                "n": "100-130 frames in buffer",
                "cpu_ms": 1e3 * float(np.median(ts)),
                "target": "<= 3 ms per frame",
            }
        )
    return rows


def _invariant_rows(n_trials: int, rng) -> list[dict]:
    err = {"ML (cov_cam_point)": [], "paper 002 LS (unweighted)": []}
    bound = []
    for _ in range(n_trials):
        s = invariant_point_scene(rng, 30)
        b = crlb_invariant_point(
            s.T_tracker_scope, s.T_scope_cam, s.p_tracker_point, cov_cam_point=s.cov_cam_point
        )
        bound.append(
            [b.rmse["rot_deg"] ** 2, b.rmse["t_scope_cam_mm"] ** 2, b.rmse["p_tracker_point_mm"] ** 2]
        )
        for name, kw in (
            ("ML (cov_cam_point)", {"cov_cam_point": s.cov_cam_point}),
            ("paper 002 LS (unweighted)", {}),
        ):
            r = solve_invariant_point(s.T_tracker_scope, s.p_cam_point, **kw)
            w = se3.log_so3(r.T_scope_cam[:3, :3] @ s.T_scope_cam[:3, :3].T)
            err[name].append(
                [
                    np.degrees(np.linalg.norm(w)) ** 2,
                    np.sum((r.T_scope_cam[:3, 3] - s.T_scope_cam[:3, 3]) ** 2),
                    np.sum((r.p_tracker_point - s.p_tracker_point) ** 2),
                ]
            )
    bnd = np.sqrt(np.mean(bound, axis=0))
    rows = []
    for name, e in err.items():
        rm = np.sqrt(np.mean(e, axis=0))
        rows.append(
            {
                "what": f"invariant point, {name}",
                "n": f"30 frames, {n_trials} trials",
                "rmse_rot_deg": float(rm[0]),
                "rmse_t_mm": float(rm[1]),
                "rmse_point_mm": float(rm[2]),
                "ratio_to_bound": float(np.max(rm / bnd)),
                "rot_ratio": float(rm[0] / bnd[0]),
                "t_ratio": float(rm[1] / bnd[1]),
                "point_ratio": float(rm[2] / bnd[2]),
                "target": "<= 1.1 (ML)",
            }
        )
    return rows


def _pivot_rows(n_trials: int, rng) -> list[dict]:
    _, T_true = pivot_poses(rng, 60)
    b = crlb_pivot(T_true, [1.0, -2.0, 200.0], sigma_trans_mm=0.1, sigma_rot_rad=0.002)
    err = {m: [] for m in ("algebraic", "sphere", "weighted")}
    for _ in range(n_trials):
        w = rng.normal(0, 0.002, (60, 3))
        Tm = se3.from_R_t(se3.exp_so3(w) @ T_true[:, :3, :3], T_true[:, :3, 3] + rng.normal(0, 0.1, (60, 3)))
        for m in err:
            r = solve_pivot(Tm, m, sigma_trans_mm=0.1, sigma_rot_rad=0.002)
            err[m].append(np.sum((r.p_tool_tip - [1.0, -2.0, 200.0]) ** 2))
    return [
        {
            "what": f"pivot tip, {m}",
            "n": f"60 poses, {n_trials} trials",
            "rmse_mm": float(np.sqrt(np.mean(e))),
            "ratio_to_bound": float(np.sqrt(np.mean(e)) / b.rmse["p_tool_tip_mm"]),
            "cpu_ms": _cpu_ms(lambda m=m: solve_pivot(T_true, m), 10),
            "target": "ratio ~1 (weighted)",
        }
        for m, e in err.items()
    ]


def run(n_trials: int = 200, seed: int = 0) -> list[dict]:
    """All rows; ``n_trials`` Monte-Carlo trials per accuracy row (200 by default; fewer for a quick look)."""
    rng = np.random.default_rng(seed)
    return (
        _circle_rows(n_trials, rng)
        + _progressive_rows(rng)
        + _invariant_rows(n_trials, rng)
        + _pivot_rows(n_trials, rng)
    )
