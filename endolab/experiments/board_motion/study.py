"""Paper 001's Monte-Carlo studies: trial functions over the experiment's calls, study factories,
converters from a study's stored rows back to the experiment's tables, and the direct tables
(:func:`poses_table`, :func:`distance_table`): their studies run in this process.

Seeding: as every experiment's study (:mod:`endolab.studies.trials`).

:func:`board_motion_trial` -- one Fig. 6a trial of one layout: both motions' acquisitions scripted
from the trial's seed (:func:`~.simulation.seeded_trial_protocol`) and scored by
:func:`~.calibration.score_trials` for every solver set and method on the layout's shared evaluation
sets; :func:`board_motion_trials` gives back :func:`~.calibration.run_trials`' long table.
:func:`board_poses_trial` -- one trial of the pose-count sweep (:func:`poses_trial`: one
acquisition of the largest count, nested subsets, every solver, the Cramer-Rao bound);
:func:`board_poses_table` reduces the rows (RMS over trials). :func:`board_distance_trial` -- one trial
at one depth (:func:`distance_trial`); :func:`board_distance_table` reduces the rows. Each
(depth, trial) has its own tracker world.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pandas as pd

from ... import se3
from ..._validate import changed_fields
from ...camera import CameraModel
from ...errors import ConvergenceError, DegenerateInputError, InputError
from ...sim.error_maps import pooled_pose_noise
from ...studies import Study, run_in_process
from ...studies.trials import (
    SEP,
    default_trials,
    experiment_seed,
    first_finite,
    master_seed,
    nan_rms,
    ok_rows,
    plain_result,
    rms,
    split_columns,
    stored_value,
)
from .calibration import (
    calibrate_intrinsics,
    corner_observations,
    mounted,
    pixel_sigma_from,
    score_trials,
    solve_method,
    solver_mount_deg,
    x_bound,
)
from .equations import eq10_project, eq11_error_px
from .params import (
    EVAL_TRIAL,
    LAYOUTS,
    METHODS,
    MOTION_OF,
    MOTIONS,
    SOLVERS,
    Layout,
    Params,
    build_layout,
    layout_from,
    make_tracker,
    mount_relabelling,
    mounted_T_scope_cam,
)
from .simulation import (
    Protocol,
    layout_protocol,
    measure_plans,
    seeded_trial_protocol,
    simulate_acquisition,
    simulate_protocol,
    tracker_worlds,
    trial_tracker,
)

POSE_SWEEP_SOLVERS = ("paper", "endolab", "ml")
"""The solver sets of the pose-count sweep (the earlier ``"rxpi-li"`` set is left out: its errors are
the Fig. 6a study's)."""

__all__ = [
    "board_motion_trial",
    "board_poses_trial",
    "board_distance_trial",
    "board_motion_trials",
    "board_poses_table",
    "board_distance_table",
    "board_motion_study",
    "board_motion_poses_study",
    "board_distance_study",
    "poses_table",
    "distance_table",
]


# --------------------------------------------------------------------------------------------------
# beyond the paper: one trial of the sweeps against the number of poses and the distance from the
# tracker, each beside its Cramer-Rao bound (the studies of :mod:`.study` run them)


def check_pose_counts(n_poses) -> list[int]:
    """The pose counts of a sweep, sorted and unique; each must be an integer >= 3."""
    ns = sorted({int(n) for n in n_poses})
    if not ns or ns[0] < 3:
        raise InputError(f"n_poses must be integers >= 3; got {list(n_poses)}")
    return ns


def _scored(X, Y, ev, X_true, P, camera: CameraModel, distortion: bool) -> dict:
    """Eq. 11 on the evaluation acquisition ``ev`` and X's errors against the truth ``X_true``."""
    uv = eq10_project(X, Y, ev.T_tracker_scope, ev.T_tracker_gridmarker, P, camera, distortion=distortion)
    return {
        "eq11_px": eq11_error_px(ev.uv, uv),
        "X_rot_err_deg": float(se3.rot_err_deg(X, X_true)),
        "X_trans_err_mm": float(se3.trans_err_mm(X, X_true)),
    }


def poses_trial(
    params: Params,
    n_poses,
    *,
    seed: int,
    camera: CameraModel,
    pixel_sigma_px: float | None = None,
    layout: str = "layout 1",
    n_worlds: int = 8,
) -> tuple[list[dict], list[dict]]:
    """One trial of the sweep against the number of calibration poses, every solver set, with the CRLB.

    The trial's tracker world (:func:`~.simulation.trial_tracker`) and its acquisitions
    (:func:`~.simulation.seeded_trial_protocol`, one of ``max(n_poses)`` poses per motion, of which
    the first N are used: nested sets) come from ``seed``; they are scored on the layout's evaluation
    sets (:func:`~.simulation.layout_protocol`, measured by the same tracker). The CRLB uses the
    trial's true poses, the tracker noise pooled over ``n_worlds`` worlds (:func:`tracker_worlds`,
    :func:`~endolab.sim.error_maps.pooled_pose_noise`) and the corner noise ``pixel_sigma_px``
    (default ``params.corner_noise_px``) through ``camera``; an efficient estimator's RMS error over
    worlds would reach it.

    Returns
    -------
    errors : list of dict
        Per (n_poses, solver, method): ``eq11_px``, ``X_rot_err_deg``, ``X_trans_err_mm`` (NaN if the
        solve failed).
    bounds : list of dict
        Per (n_poses, method): ``crlb_X_rot_rmse_deg``, ``crlb_X_trans_rmse_mm``.
    """
    ns = check_pose_counts(n_poses)
    sigma = params.corner_noise_px if pixel_sigma_px is None else float(pixel_sigma_px)
    p = dataclasses.replace(params, n_poses=ns[-1], layouts=(layout,))
    lay = build_layout(p, layout)
    P = p.board.points_grid
    worlds = tracker_worlds(params, n_worlds)
    tracker = trial_tracker(seed)
    plans = [
        (layout, *layout_protocol(p, layout, tracker, [])),
        (layout, *seeded_trial_protocol(p, layout, tracker, 0, seed)),
    ]
    proto = measure_plans(p, plans, camera=camera)
    acq = {m: proto.acquisitions[(layout, m, 0)] for m in MOTIONS}
    ev = {m: proto.acquisitions[(layout, m, EVAL_TRIAL)] for m in MOTIONS}
    mounts = {sv: mount_relabelling(solver_mount_deg(p, sv)) for sv in params.solvers}
    rows = []
    for n in ns:
        for solver, method in ((sv, m) for sv in params.solvers for m in METHODS):
            own = MOTION_OF[method]
            T_mount = mounts[solver]
            sub = mounted(acq[own].subset(slice(0, n)), T_mount)
            row = {"n_poses": n, "trial": 0, "solver": solver, "method": method}
            try:
                X, Y = solve_method(method, sub, p, solver, camera=camera, pixel_sigma_px=sigma)
            except (DegenerateInputError, ConvergenceError):
                rows.append({**row, "eq11_px": np.nan, "X_rot_err_deg": np.nan, "X_trans_err_mm": np.nan})
                continue
            X_true = mounted_T_scope_cam(lay, T_mount)
            ev_own = mounted(ev[own], T_mount)
            rows.append({**row, **_scored(X, Y, ev_own, X_true, P, camera, p.eq10_distortion)})
    return rows, _poses_bounds(p, ns, acq, lay, worlds, camera, sigma)


def _poses_bounds(p: Params, ns, acq: dict, lay: Layout, worlds, camera: CameraModel, sigma: float):
    """The CRLB of X on the first N poses of the trial's acquisitions, per (N, method)."""
    nA = {m: pooled_pose_noise(worlds, lay.scope_tool, acq[m].T_tracker_scope_true) for m in MOTIONS}
    nB = pooled_pose_noise(worlds, lay.board_tool, acq["board"].T_tracker_gridmarker_true)
    bounds = []
    for n in ns:
        for method in METHODS:
            sub = acq[MOTION_OF[method]].subset(slice(0, n))
            corners = corner_observations(p, sub.uv, camera, max(sigma, 1e-3))
            b = x_bound(
                method,
                sub.T_tracker_scope_true,
                sub.T_tracker_gridmarker_true,
                lay,
                corners,
                scope_noise=nA[MOTION_OF[method]],
                gridmarker_noise=nB,
            )
            bounds.append(
                {
                    "n_poses": n,
                    "method": method,
                    "crlb_X_rot_rmse_deg": b.X_rot_rmse_deg,
                    "crlb_X_trans_rmse_mm": b.X_trans_rmse_mm,
                }
            )
    return bounds


def distance_trial(
    params: Params, depth_mm: float, *, seed: int, camera: CameraModel, n_worlds: int = 8
) -> list[dict]:
    """One trial of the sweep against the board's distance from the tracker, ME vs MB, with the CRLB.

    Layout 1's geometry (scope toward the tracker) moved to ``depth_mm``; endolab's unit-independent
    solvers (so that the comparison is about the data, not the solver), in the simulator's own marker
    frame (they do not depend on the frame, :func:`~.calibration.score_mountings`); the trial's tracker world
    (:func:`~.simulation.trial_tracker`) and its acquisitions (``[seed, depth]``) come from ``seed``.
    The CRLB uses the trial's true poses, the corner noise through the calibrated camera, and the
    tracker noise pooled per marker over ``n_worlds`` worlds (:func:`tracker_worlds`).

    Returns
    -------
    list of dict
        Per method: ``board_depth_mm``, ``scope_marker_depth_mm``, ``trial`` (0), ``method``, ``motion``,
        ``eq11_px``, ``X_rot_err_deg``, ``X_trans_err_mm``, ``crlb_X_rot_rmse_deg``,
        ``crlb_X_trans_rmse_mm``.
    """
    P = params.board.points_grid
    worlds = tracker_worlds(params, n_worlds)
    tracker = trial_tracker(seed)
    depth = depth_mm
    lay = layout_from(params, "sweep", (float(depth), "toward", f"board at {depth:.0f} mm"))
    rng = np.random.default_rng([seed, int(depth)])
    acq = {}
    for motion in ("endoscope", "board"):
        full = simulate_acquisition(
            params, lay, tracker, camera, motion, params.n_poses + params.n_eval_poses, rng
        )
        acq[motion] = (full.subset(slice(0, params.n_poses)), full.subset(slice(params.n_poses, None)))
    # the scope marker's pooled noise, shared by AX = XB and AX = YB
    nA_me = pooled_pose_noise(worlds, lay.scope_tool, acq["endoscope"][0].T_tracker_scope_true)
    rows = []
    for method in METHODS:
        own = MOTION_OF[method]
        cal, ev = acq[own]
        X, Y = solve_method(method, cal, params, "endolab")
        row = {
            "board_depth_mm": float(depth),
            "scope_marker_depth_mm": lay.scope_marker_depth_mm,
            "trial": 0,
            "method": method,
            "motion": own,
            **_scored(X, Y, ev, lay.T_scope_cam, P, camera, params.eq10_distortion),
        }
        corners = corner_observations(params, cal.uv, camera, max(params.corner_noise_px, 1e-3))
        if method == "AX=BYC":
            nA = pooled_pose_noise(worlds, lay.scope_tool, cal.T_tracker_scope_true)
            nB = pooled_pose_noise(worlds, lay.board_tool, cal.T_tracker_gridmarker_true)
        else:
            nA, nB = nA_me, None
        A_true, B_true = cal.T_tracker_scope_true, cal.T_tracker_gridmarker_true
        b = x_bound(method, A_true, B_true, lay, corners, scope_noise=nA, gridmarker_noise=nB)
        row["crlb_X_rot_rmse_deg"] = b.X_rot_rmse_deg
        row["crlb_X_trans_rmse_mm"] = b.X_trans_rmse_mm
        rows.append(row)
    return rows


@lru_cache(maxsize=8)
def _board_camera(params: Params):
    """The calibrated camera and its corner noise, as ``run_trials`` computes them from ``params``."""
    cal = calibrate_intrinsics(params)
    return cal.camera, pixel_sigma_from(cal)


@lru_cache(maxsize=8)
def _board_tracker(params: Params):
    return make_tracker(params)  # the device's systematic field, from params.tracker_seed


@lru_cache(maxsize=16)
def _board_evaluation(params: Params, layout: str) -> Protocol:
    """A layout's evaluation sets (shared by every trial: they depend on ``params`` and the device)."""
    camera = _board_camera(_setup_params(params))[0]
    return simulate_protocol(
        params, camera=camera, tracker=_board_tracker(params), trials=[], layouts=[layout]
    )


def _setup_params(params: Params) -> Params:
    return Params(seed=params.seed, tracker_seed=params.tracker_seed)


def _token(method: str) -> str:
    return method.replace("=", "")  # "AX=BYC" -> "AXBYC" (column names)


_METHOD_OF = {_token(m): m for m in METHODS}
_SCORE_KEYS = ("layout", "trial", "solver", "method")


def board_motion_trial(params: dict, seed) -> dict:
    """One paper 001 trial in one layout: both acquisitions, every solver set and method scored.

    Parameters (grid)
    -----------------
    layout : str
        A key of :data:`~endolab.experiments.board_motion.LAYOUTS`.
    n_poses : int, optional
        Calibration poses per acquisition (default 30, the paper's).
    scope_mount_deg : float, optional
        The marker frame's mounting (default ``Params().scope_mount_deg``;
        :func:`~.params.mount_relabelling`).

    The trial's acquisitions are :func:`~.simulation.seeded_trial_protocol` of its own seed
    (``experiment_seed(seed)``) in that layout, with ``Params(seed=<study seed>)``; the camera, the
    device and the 50 evaluation poses of each motion come from the study's seed (as ``run_trials``
    sets them up from ``Params.seed``).

    Returns
    -------
    dict
        ``experiment_seed`` and, for every solver set ``s`` and method ``m`` (``AXXB``, ``AXYB``,
        ``AXBYC``), every column ``q`` of ``score_trials``' row as ``q__s__m`` (``eq11_px__s__m``,
        ``X_trans_err_mm__s__m``, ``error__s__m`` -- empty unless the solve raised -- ...).
    """
    s, master = experiment_seed(seed), master_seed(seed)
    layout = params["layout"]
    mount = float(params.get("scope_mount_deg", Params().scope_mount_deg))
    p = Params(
        seed=master,
        n_poses=int(params.get("n_poses", 30)),
        n_trials=1,
        layouts=(layout,),
        scope_mount_deg=mount,
    )
    camera, sigma_px = _board_camera(_setup_params(p))
    tracker = _board_tracker(p)
    ev = _board_evaluation(p, layout)
    tr = measure_plans(p, [(layout, *seeded_trial_protocol(p, layout, tracker, 0, s))], camera=camera)
    proto = Protocol(
        "simulate",
        p,
        {**ev.acquisitions, **tr.acquisitions},
        {**ev.segments, **tr.segments},
        {**ev.times_s, **tr.times_s},
        {**ev.losses, **tr.losses},
    )
    rows = score_trials(p, proto, camera, pixel_sigma_px=sigma_px)
    out = {"experiment_seed": s}
    for r in rows.to_dict("records"):
        key = f"{r['solver']}{SEP}{_token(r['method'])}"
        out.update({f"{q}{SEP}{key}": plain_result(v) for q, v in r.items() if q not in _SCORE_KEYS})
    return out


def board_motion_trials(results: pd.DataFrame) -> pd.DataFrame:
    """The rows of a :func:`board_motion_study` as ``run_trials``' long table (Fig. 6a's data).

    One row per (layout, trial, solver, method), in ``run_trials``' order (layouts in grid order, then
    trials, solver sets, methods), with ``score_trials``' columns (``eq11_px``, ``X_rot_err_deg``,
    ``X_trans_err_mm``, ``error``, ...): what ``summary_table``, ``ttest_table``, ``findings_table``
    and the Fig. 6a plots take. ``trial`` is the study's trial index; trials that raised are left out.
    """
    df = ok_rows(results, "board_motion_trials")
    groups = split_columns(df.columns, 2)
    known = [(sv, _token(m)) for sv in SOLVERS for m in METHODS if (sv, _token(m)) in groups]
    if not known:
        raise InputError(
            "board_motion_trials: these rows have no 'q__solver__method' columns of board_motion_trial"
        )
    rows = []
    for rec in df.to_dict("records"):
        for sv, tok in known:
            cols = groups[(sv, tok)]
            if all(stored_value(rec[c]) is np.nan for c in cols.values()):
                continue  # this solver set was not run in this trial
            row = {
                "layout": rec["layout"],
                "trial": int(rec["trial_index"]),
                "solver": sv,
                "method": _METHOD_OF[tok],
            }
            row.update({q: stored_value(rec[c]) for q, c in cols.items()})
            rows.append(row)
    out = pd.DataFrame(rows)
    for c in ("n_poses_used", "eq11_invalid_points"):
        if c in out and out[c].notna().all():
            out[c] = out[c].astype(np.int64)
    if "error" in out:
        out["error"] = out["error"].fillna("").astype(str)
    return out


def _pose_counts(value) -> list[int]:
    if isinstance(value, str):
        try:
            return sorted({int(v) for v in value.split(",") if v.strip()})
        except ValueError:
            pass
    elif isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return [int(value)]
    raise InputError(f"pose_counts must be comma-separated integers such as '6,10,15'; got {value!r}")


def board_poses_trial(params: dict, seed) -> dict:
    """One trial of paper 001's pose-count sweep: :func:`poses_trial` from the trial's seed.

    Parameters (grid): ``pose_counts`` (str, e.g. ``"6,10,15,20,30,45"``: nested subsets of one
    acquisition of the largest count), ``layout`` (default ``"layout 1"``), ``n_worlds`` (tracker
    worlds pooled for the bound's noise model, default 8), ``solvers`` (optional, comma-separated
    solver sets; default :data:`POSE_SWEEP_SOLVERS`), ``scope_mount_deg`` (default
    ``Params().scope_mount_deg``). The trial draws a fresh tracker world and
    its acquisitions from its own seed; the evaluation sets and the camera come from the study's seed.

    Returns ``experiment_seed``; per count ``n``, solver ``s`` and method ``m``: ``eq11_px__n<n>__s__m``,
    ``X_rot_err_deg__n<n>__s__m``, ``X_trans_err_mm__n<n>__s__m`` (NaN if the solve failed); per count
    and method the bound on this trial's poses: ``crlb_X_rot_rmse_deg__n<n>__m``,
    ``crlb_X_trans_rmse_mm__n<n>__m``.
    """
    s, master = experiment_seed(seed), master_seed(seed)
    mount = float(params.get("scope_mount_deg", Params().scope_mount_deg))
    solvers = tuple(params["solvers"].split(",")) if "solvers" in params else POSE_SWEEP_SOLVERS
    base = Params(seed=master, solvers=solvers, scope_mount_deg=mount)
    camera, sigma_px = _board_camera(_setup_params(base))
    errors, bounds = poses_trial(
        base,
        _pose_counts(params["pose_counts"]),
        seed=s,
        camera=camera,
        pixel_sigma_px=sigma_px,
        layout=params.get("layout", "layout 1"),
        n_worlds=int(params.get("n_worlds", 8)),
    )
    bound = {(b["n_poses"], b["method"]): b for b in bounds}
    out = {"experiment_seed": s}
    for r in errors:
        key = f"n{int(r['n_poses'])}{SEP}{r['solver']}{SEP}{_token(r['method'])}"
        out[f"eq11_px{SEP}{key}"] = float(r["eq11_px"])
        out[f"X_rot_err_deg{SEP}{key}"] = float(r["X_rot_err_deg"])
        out[f"X_trans_err_mm{SEP}{key}"] = float(r["X_trans_err_mm"])
        b = bound[(r["n_poses"], r["method"])]
        bkey = f"n{int(r['n_poses'])}{SEP}{_token(r['method'])}"
        out[f"crlb_X_rot_rmse_deg{SEP}{bkey}"] = float(b["crlb_X_rot_rmse_deg"])
        out[f"crlb_X_trans_rmse_mm{SEP}{bkey}"] = float(b["crlb_X_trans_rmse_mm"])
    return out


def board_poses_table(results: pd.DataFrame) -> pd.DataFrame:
    """The rows of a :func:`board_motion_poses_study` as the pose-count table (:func:`poses_table`).

    Per (layout, n_poses, solver, method): ``X_rot_rmse_deg``, ``X_trans_rmse_mm`` (RMS over trials),
    ``eq11_mean_px``, ``eq11_std_px``, ``n_trials`` (solves that succeeded) and the bound of the first
    trial's poses, what ``plot_error_vs_poses`` and ``findings_table`` take. One grid point (layout)
    per call's worth of rows; several layouts are stacked in grid order.
    """
    df = ok_rows(results, "board_poses_table")
    errs, bounds = split_columns(df.columns, 3), split_columns(df.columns, 2)
    order = [(m, sv) for sv in SOLVERS for m in METHODS]
    ns = sorted({int(k[0][1:]) for k in errs if k[0].startswith("n")})
    if not ns:
        raise InputError("board_poses_table: these rows have no columns of board_poses_trial")
    out = []
    for layout, d in df.groupby("layout", sort=False):
        rows, brows = [], []
        for rec in d.to_dict("records"):
            for n in ns:
                for method, sv in order:
                    cols = errs.get((f"n{n}", sv, _token(method)))
                    if cols is None:
                        continue
                    rows.append(
                        {
                            "n_poses": n,
                            "trial": int(rec["trial_index"]),
                            "solver": sv,
                            "method": method,
                            **{q: stored_value(rec[c]) for q, c in cols.items()},
                        }
                    )
                for method in METHODS:
                    cols = bounds.get((f"n{n}", _token(method)))
                    if cols is not None:
                        brows.append(
                            {
                                "n_poses": n,
                                "method": method,
                                **{q: stored_value(rec[c]) for q, c in cols.items()},
                            }
                        )
        t = pd.DataFrame(rows)
        t = t.sort_values(["trial"], kind="stable")  # trial by trial, then n, solver, method
        t["layout"] = layout
        g = t.groupby(["layout", "n_poses", "solver", "method"], sort=False)
        summary = g.agg(
            X_rot_rmse_deg=("X_rot_err_deg", nan_rms),
            X_trans_rmse_mm=("X_trans_err_mm", nan_rms),
            eq11_mean_px=("eq11_px", "mean"),
            eq11_std_px=("eq11_px", "std"),
            n_trials=("eq11_px", "count"),
        ).reset_index()
        b = (
            pd.DataFrame(brows)
            .groupby(["n_poses", "method"], sort=False)
            .agg(
                crlb_X_rot_rmse_deg=("crlb_X_rot_rmse_deg", first_finite),
                crlb_X_trans_rmse_mm=("crlb_X_trans_rmse_mm", first_finite),
            )
            .reset_index()
        )
        out.append(summary.merge(b, on=["n_poses", "method"], how="left"))
    return pd.concat(out, ignore_index=True)


def board_distance_trial(params: dict, seed) -> dict:
    """One trial of paper 001's distance sweep: :func:`distance_trial` at one depth, its seed.

    Parameters (grid): ``board_depth_mm`` (float), ``n_worlds`` (int, tracker worlds pooled for the
    bound's noise model, default 8). The trial's tracker world and acquisitions come from its seed.
    Returns ``experiment_seed``, ``scope_marker_depth_mm`` and per method ``m``: ``eq11_px__m``,
    ``X_rot_err_deg__m``, ``X_trans_err_mm__m`` and the bounds on this trial's poses
    ``crlb_X_rot_rmse_deg__m``, ``crlb_X_trans_rmse_mm__m``.
    """
    s, master = experiment_seed(seed), master_seed(seed)
    base = Params(seed=master)
    rows = distance_trial(
        base,
        float(params["board_depth_mm"]),
        seed=s,
        camera=_board_camera(_setup_params(base))[0],
        n_worlds=int(params.get("n_worlds", 8)),
    )
    row = {"experiment_seed": s, "scope_marker_depth_mm": float(rows[0]["scope_marker_depth_mm"])}
    for r in rows:
        m = _token(r["method"])
        row[f"eq11_px{SEP}{m}"] = float(r["eq11_px"])
        row[f"X_rot_err_deg{SEP}{m}"] = float(r["X_rot_err_deg"])
        row[f"X_trans_err_mm{SEP}{m}"] = float(r["X_trans_err_mm"])
        row[f"crlb_X_rot_rmse_deg{SEP}{m}"] = float(r["crlb_X_rot_rmse_deg"])
        row[f"crlb_X_trans_rmse_mm{SEP}{m}"] = float(r["crlb_X_trans_rmse_mm"])
    return row


def board_distance_table(results: pd.DataFrame) -> pd.DataFrame:
    """The rows of a :func:`board_distance_study` as the distance table (:func:`distance_table`).

    Per (board_depth_mm, method), depths in grid order: ``scope_marker_depth_mm``, ``eq11_mean_px``,
    ``X_rot_rmse_deg``, ``X_trans_rmse_mm`` (RMS over trials), the bound of the first trial's poses
    and ``n_trials``: what ``plot_error_vs_distance`` and ``findings_table`` take.
    """
    df = ok_rows(results, "board_distance_table")
    cols = split_columns(df.columns, 1)
    methods = [m for m in METHODS if (_token(m),) in cols]
    if not methods:
        raise InputError("board_distance_table: these rows have no columns of board_distance_trial")
    rows = []
    for rec in df.to_dict("records"):
        for m in methods:
            rows.append(
                {
                    "board_depth_mm": float(rec["board_depth_mm"]),
                    "scope_marker_depth_mm": float(rec["scope_marker_depth_mm"]),
                    "trial": int(rec["trial_index"]),
                    "method": m,
                    **{q: stored_value(rec[c]) for q, c in cols[(_token(m),)].items()},
                }
            )
    t = pd.DataFrame(rows)
    g = t.groupby(["board_depth_mm", "method"], sort=False)
    out = g.agg(
        scope_marker_depth_mm=("scope_marker_depth_mm", "first"),
        eq11_mean_px=("eq11_px", "mean"),
        X_rot_rmse_deg=("X_rot_err_deg", rms),
        X_trans_rmse_mm=("X_trans_err_mm", rms),
        crlb_X_rot_rmse_deg=("crlb_X_rot_rmse_deg", first_finite),
        crlb_X_trans_rmse_mm=("crlb_X_trans_rmse_mm", first_finite),
        n_trials=("trial", "count"),
    )
    return out.reset_index()


def board_motion_study(
    fast: bool = False,
    *,
    seed: int = 2017,
    trials: int | None = None,
    n_poses: int = 30,
    scope_mount_deg: float | None = None,
) -> Study:
    """Paper 001, Fig. 6a: 3 layouts x ``trials`` trials (default 4 in FAST mode, the paper's 30) of
    ``n_poses`` poses, each scored for every solver set and method (columns of the trial), at the
    marker mounting ``scope_mount_deg`` (default ``Params().scope_mount_deg``)."""
    mount = Params().scope_mount_deg if scope_mount_deg is None else float(scope_mount_deg)
    Params(scope_mount_deg=mount)  # checks it
    return Study(
        "paper001-board-motion",
        board_motion_trial,
        {"layout": list(LAYOUTS), "n_poses": int(n_poses), "scope_mount_deg": mount},
        trials=default_trials(trials, 4 if fast else 30),
        seed=seed,
        description="paper 001 Fig. 6a: Eq. 11 error per layout and method (moving the board vs the scope)",
    )


def board_motion_poses_study(
    fast: bool = False,
    *,
    seed: int = 2017,
    trials: int | None = None,
    pose_counts=None,
    layout: str = "layout 1",
    n_worlds: int = 8,
    solvers=None,
    scope_mount_deg: float | None = None,
) -> Study:
    """Paper 001: the errors and the Cramér-Rao bound against the number of poses (nested subsets of
    one acquisition per trial), one layout; ``trials`` default 2 in FAST mode, 8 otherwise;
    ``solvers`` (a sequence of :data:`~.params.SOLVERS`) default :data:`POSE_SWEEP_SOLVERS`; the
    marker mounting ``scope_mount_deg`` default ``Params().scope_mount_deg``."""
    counts = pose_counts or ((6, 15, 30) if fast else (6, 10, 15, 20, 30, 45))
    mount = Params().scope_mount_deg if scope_mount_deg is None else float(scope_mount_deg)
    grid = {
        "layout": layout,
        "pose_counts": ",".join(str(int(n)) for n in sorted(set(counts))),
        "n_worlds": n_worlds,
        "scope_mount_deg": Params(scope_mount_deg=mount).scope_mount_deg,
    }
    if solvers is not None and tuple(solvers) != POSE_SWEEP_SOLVERS:  # the default keeps the study id
        bad = [sv for sv in solvers if sv not in SOLVERS]
        if bad or not solvers:
            raise InputError(f"solvers must be some of {SOLVERS}; got {list(solvers)}")
        grid["solvers"] = ",".join(solvers)
    return Study(
        "paper001-poses",
        board_poses_trial,
        grid,
        trials=default_trials(trials, 2 if fast else 8),
        seed=seed,
        description="paper 001: error of each formulation and its bound against the number of poses",
    )


def board_distance_study(
    fast: bool = False, *, seed: int = 2017, trials: int | None = None, depths_mm=None, n_worlds: int = 8
) -> Study:
    """Paper 001 beyond the paper: error and its bound against the board's distance from the tracker
    (layout 1 moved back); ``trials`` per depth default 2 in FAST mode, 8 otherwise. Below 1400 mm the
    scope marker leaves the Spectra volume."""
    depths = depths_mm or ((1400.0, 1850.0, 2300.0) if fast else (1400.0, 1700.0, 2000.0, 2300.0))
    return Study(
        "paper001-distance",
        board_distance_trial,
        {"board_depth_mm": [float(d) for d in depths], "n_worlds": n_worlds},
        trials=default_trials(trials, 2 if fast else 8),
        seed=seed,
        description="paper 001: ME vs MB error and the CRLB against the board's distance from the tracker",
    )


# --------------------------------------------------------------------------------------------------
# the direct tables: the studies run in this process


def _check_study_params(params: Params, honoured: set, what: str) -> None:
    """Refuse ``params`` whose fields other than ``honoured`` differ from the defaults: the study's
    trials build their ``Params`` from the seed (and those fields) only."""
    changed = changed_fields(params, Params(), ignore=honoured)
    if changed:
        raise InputError(
            f"{what} runs its study, whose trials use the default Params but for {sorted(honoured)}; "
            f"{changed} differ from the defaults"
        )


def poses_table(
    params: Params | None = None,
    n_poses=(6, 10, 15, 20, 30, 45),
    *,
    n_trials: int = 5,
    layout: str = "layout 1",
    n_worlds: int = 8,
    progress=False,
) -> pd.DataFrame:
    """Error against the number of calibration poses, every solver set, with the CRLB of X beside it:
    :func:`board_motion_poses_study` run in this process (:func:`~endolab.studies.run_in_process`),
    reduced by :func:`board_poses_table`.

    Parameters
    ----------
    params : Params, optional
        Its ``seed`` seeds the study, its ``solvers`` are the solver sets swept (default
        :data:`POSE_SWEEP_SOLVERS`) at its ``scope_mount_deg`` (the other fields must be the defaults:
        the trials are :func:`poses_trial` of ``Params(seed=...)``).
    n_poses : sequence of int
        Pose counts (each >= 3): nested subsets of one acquisition of the largest count per trial.
    n_trials : int
        Trials (each with its own tracker world and acquisitions).
    layout : str
    n_worlds : int
        Tracker worlds pooled for the bound's noise model.
    progress : bool or callable
        As for :func:`~endolab.studies.run_study`.

    Returns
    -------
    pandas.DataFrame
        Per (layout, n_poses, solver, method): ``X_rot_rmse_deg``, ``X_trans_rmse_mm``, ``eq11_mean_px``,
        ``eq11_std_px``, ``n_trials`` (solves that succeeded), ``crlb_X_rot_rmse_deg``,
        ``crlb_X_trans_rmse_mm``.
    """
    params = Params(solvers=POSE_SWEEP_SOLVERS) if params is None else params
    honoured = {"seed", "solvers", "n_trials", "n_poses", "layouts", "scope_mount_deg"}
    _check_study_params(params, honoured, "poses_table")
    study = board_motion_poses_study(
        seed=params.seed,
        trials=n_trials,
        pose_counts=check_pose_counts(n_poses),
        layout=layout,
        n_worlds=n_worlds,
        solvers=params.solvers,
        scope_mount_deg=params.scope_mount_deg,
    )
    return board_poses_table(run_in_process(study, progress=progress))


def distance_table(
    params: Params | None = None,
    depths_mm=(1400.0, 1700.0, 2000.0, 2300.0),
    *,
    n_trials: int = 5,
    n_worlds: int = 8,
    progress=False,
) -> pd.DataFrame:
    """Error against the board's distance from the tracker, ME vs MB, with the CRLB of X beside it:
    :func:`board_distance_study` run in this process (:func:`~endolab.studies.run_in_process`),
    reduced by :func:`board_distance_table`.

    Layout 1's geometry moved to each depth, endolab's unit-independent solvers; every (depth, trial)
    has its own tracker world and acquisitions (:func:`distance_trial`). ``params``' seed
    seeds the study (its other fields must be the defaults).

    Returns
    -------
    pandas.DataFrame
        Per (board_depth_mm, method): ``scope_marker_depth_mm``, ``eq11_mean_px``, ``X_rot_rmse_deg``,
        ``X_trans_rmse_mm``, ``crlb_X_rot_rmse_deg``, ``crlb_X_trans_rmse_mm``, ``n_trials``.
    """
    params = Params() if params is None else params
    _check_study_params(params, {"seed", "solvers", "n_trials", "layouts"}, "distance_table")
    study = board_distance_study(
        seed=params.seed, trials=n_trials, depths_mm=tuple(depths_mm), n_worlds=n_worlds
    )
    return board_distance_table(run_in_process(study, progress=progress))
