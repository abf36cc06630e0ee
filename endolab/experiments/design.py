"""Design study: how to acquire a hand-eye calibration of an optically tracked endoscope.

The question a user asks before calibrating: *how many poses, turned how far, at what distance from
the tracker, and what if some poses are glitched -- to reach a given error at the tip?* The papers do
not answer it; this study does, by Monte-Carlo on the simulator, with the Cramér-Rao bound beside
every point (``notebooks/40_design_study.ipynb``).

Set-up (every number here is an ASSUMPTION of this study unless a source is given)
----------------------------------------------------------------------------------
* **Tracker**: :data:`~endolab.sim.trackers.POLARIS_SPECTRA` through
  :class:`~endolab.sim.trackers.OpticalTracker` (every sphere measured with its depth-dependent
  systematic field and jitter, the rigid body refitted). Each trial is a new device: a new systematic
  field drawn from the trial's seed. **Outliers** are the simulator's tracker glitches (one sphere of
  a frame displaced by 2 mm, a merged or partly occluded reflection; ``glitch_rate`` = the grid's
  ``outlier_rate``, the probability that a pose is glitched).
* **Endoscope**: :data:`~endolab.sim.endoscopes.FORWARD_0` (0 deg scope, 720 x 576 camera with
  barrel distortion, camera 300 mm in front of its marker, 40 mm off the shaft) carrying
  :data:`~endolab.sim.trackers.GENERIC_SCOPE_TOOL`.
* **Geometry**: the scope marker's nominal position is on the tracker's axis at ``distance_mm``, the
  shaft pointing back towards the tracker, tilted 30 deg from the line of sight (so that the marker
  faces the bar); a static 8 x 6 chessboard of 5 mm squares faces the camera 100 mm in front of it.
* **Poses**: ``n_poses`` views, each turning the camera about the board's centre by a tilt of up to
  ``spread_deg`` (axis in the board plane, uniform over the disc of tilts) and a roll about the line
  of sight of up to ``spread_deg``, at 80-120 mm from the board. Poses whose marker is not tracked or
  whose corners leave the image are redrawn.
* **Camera**: corners projected through the true camera (not rendered, for speed; as paper 001's
  module does) with 0.2 px Gaussian noise per axis (sub-pixel chessboard detection; the same
  assumption as :mod:`endolab.experiments.board_motion`). The intrinsics are taken as known.
* **Solvers** (:func:`~endolab.solvers.handeye.solve_hand_eye`): the ``kronecker`` closed form
  (``closed``), maximum likelihood on the corners and tracker poses (``ml``) and its robust variant
  (``robust``, RANSAC then ML on the inliers).
* **Tracker noise model** (for ``ml``, ``robust`` and the bound): the covariance of the marker pose
  error at this trial's true poses, pooled over 8 reference devices (other systematic fields, with
  jitter) of the same model -- what a lab would measure by characterising its tracker. The bound
  (:func:`~endolab.solvers.bounds.hand_eye_bound`, ``crlb_*``) treats it as independent from pose to
  pose. Within one device the systematic error is smooth, hence shared by nearby poses: a shared
  error partly cancels (a common shift moves ``T_tracker_grid`` only) and partly does not average out
  over poses, so the ML error can land below that bound with few poses and far above it with many.
* **Bounds with the shared error** (``sandwich_*``, ``crlb_*_correlated``): the simulator's systematic
  field as a Gaussian process (:func:`endolab.sim.tracker_noise.systematic_field`, the kernel of its
  random Fourier features, correlation length ``correlation_length_mm`` of the spec) beside the
  simulator's per-pose noise (:func:`endolab.sim.tracker_noise.tracker_pose_noise`: jitter plus each
  pose's share of the field). ``sandwich_*`` is the first-order covariance of the ML solver that
  weights the poses as independent by the pooled covariance, which is what ``ml`` does: the reference
  its error is compared with (``hand_eye_bound(..., correlated=..., weighting=pooled)``; the weights
  matter, since the shared part is what they leave out). ``crlb_*_correlated`` is the Cramér-Rao bound
  of the correlated model, the floor of any unbiased solver, one that modelled the correlation
  included (``estimator="correlated"``).
* **Tip error**: the error of the camera centre (the endoscope's distal tip) in the marker frame,
  ``|t_est - t_true|`` of ``T_scope_cam`` (mm); the bound on its RMS is the CRLB's
  ``X_trans_rmse_mm``.

:func:`design_study` builds the grid (poses x spread at the nominal distance without outliers, and
one-at-a-time sweeps of the distance and the outlier rate); :func:`design_summary` reduces the rows
to RMS errors per grid point; :func:`design_panels` cuts that into the four sweeps; and
:func:`recommendation` says, from those numbers, what to do.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pandas as pd

from .. import se3
from ..camera import project_points
from ..errors import EndolabError, InputError
from ..patterns import Chessboard
from ..sim.endoscopes import FORWARD_0
from ..sim.error_maps import pooled_pose_noise
from ..sim.tracker_noise import systematic_field, tracker_pose_noise
from ..sim.trackers import GENERIC_SCOPE_TOOL, POLARIS_SPECTRA, OpticalTracker
from ..solvers.bounds import hand_eye_bound
from ..solvers.handeye import CornerObservations, motion_diversity, solve_hand_eye
from ..studies import Study, grid_union, one_at_a_time, product_grid

__all__ = [
    "NOMINAL",
    "SOLVERS",
    "handeye_design_trial",
    "design_study",
    "design_summary",
    "design_panels",
    "recommendation",
    "bound_comparison",
]

TRACKER = POLARIS_SPECTRA
SCOPE = FORWARD_0
TOOL = GENERIC_SCOPE_TOOL
BOARD = Chessboard(8, 6, 5.0)
CORNER_SIGMA_PX = 0.2
VIEW_DISTANCE_MM = (80.0, 120.0)
SHAFT_TILT_DEG = 30.0
N_REFERENCE_WORLDS = 8
SOLVERS = ("closed", "ml", "robust")
NOMINAL = {"n_poses": 15, "spread_deg": 30.0, "distance_mm": 1500.0, "outlier_rate": 0.0}
"""The nominal acquisition around which distance and outlier rate are swept."""


# ---- scene ---------------------------------------------------------------------------------------


@lru_cache(maxsize=16)
def _tracker_grid(distance_mm: float) -> np.ndarray:
    """``T_tracker_grid``: the board, facing the nominal camera 100 mm in front of it."""
    a = math.radians(SHAFT_TILT_DEG)
    z = np.array([math.sin(a), 0.0, math.cos(a)])  # scope z: from the marker back towards the bar
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    T_tracker_scope0 = se3.from_R_t(np.column_stack([x, np.cross(z, x), z]), [0.0, 0.0, -distance_mm])
    T_tracker_cam0 = T_tracker_scope0 @ SCOPE.T_scope_cam
    centre = BOARD.points_grid.mean(0)
    wd = float(np.mean(VIEW_DISTANCE_MM))
    T_cam_grid0 = se3.from_R_t(np.eye(3), np.array([0.0, 0.0, wd]) - centre)
    T = T_tracker_cam0 @ T_cam_grid0
    T.setflags(write=False)  # cached: shared by every trial of this process
    return T


def _views(rng: np.random.Generator, n: int, spread_deg: float) -> np.ndarray:
    """``T_grid_cam`` (n, 4, 4): the camera turned about the board centre by tilt and roll <= spread."""
    s = math.radians(spread_deg)
    phi, tilt = rng.uniform(0.0, 2 * math.pi, n), s * np.sqrt(rng.random(n))
    roll, d = rng.uniform(-s, s, n), rng.uniform(*VIEW_DISTANCE_MM, n)
    zero = np.zeros(n)
    Q = se3.exp_so3(np.c_[tilt * np.cos(phi), tilt * np.sin(phi), zero]) @ se3.exp_so3(
        np.c_[zero, zero, roll]
    )
    c = BOARD.points_grid.mean(0)
    return se3.from_R_t(Q, c - d[:, None] * Q[:, :, 2])


def _in_image(T_grid_cam: np.ndarray) -> np.ndarray:
    w, h = SCOPE.camera.image_size
    ok = np.zeros(len(T_grid_cam), bool)
    for i, T in enumerate(se3.inv(T_grid_cam)):
        uv = project_points(
            se3.transform_points(T, BOARD.points_grid), SCOPE.camera, behind="nan", outside="nan"
        )
        ok[i] = bool(
            np.isfinite(uv).all() and uv.min() > 5 and uv[:, 0].max() < w - 5 and uv[:, 1].max() < h - 5
        )
    return ok


def _acquire(rng, tracker: OpticalTracker, n: int, spread_deg: float, distance_mm: float):
    """Tracked, fully visible poses: ``(A measured, A true, T_cam_grid true, glitched flags)``."""
    T_tracker_grid = _tracker_grid(float(distance_mm))
    X = SCOPE.T_scope_cam
    got = {"A": [], "A0": [], "C0": [], "bad": []}
    for _ in range(20):
        V = _views(rng, 2 * (n - len(got["A"])) + 4, spread_deg)
        V = V[_in_image(V)]
        A0 = T_tracker_grid @ V @ se3.inv(X)
        s = tracker.measure(TOOL, A0)
        for i in np.flatnonzero(s.ok)[: n - len(got["A"])]:
            got["A"].append(s.T_tracker_tool[i])
            got["A0"].append(A0[i])
            got["C0"].append(se3.inv(V[i]))
            got["bad"].append(bool(s.is_outlier[i]))
        if len(got["A"]) >= n:
            return tuple(np.array(got[k]) for k in ("A", "A0", "C0", "bad"))
    raise InputError(
        f"only {len(got['A'])} of {n} poses were tracked and in view at distance_mm={distance_mm}; "
        "choose a distance inside the tracker's volume"
    )


# ---- noise model -----------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def _reference_worlds() -> tuple:
    return tuple(
        OpticalTracker(TRACKER, rng=np.random.default_rng([0xE4D0, k])) for k in range(N_REFERENCE_WORLDS)
    )


# ---- the trial -------------------------------------------------------------------------------------


def _solve(kind: str, A, corners, noise, rng):
    if kind == "closed":
        return solve_hand_eye(A, corners=corners, method="kronecker", refine=False)
    return solve_hand_eye(A, corners=corners, tracker_noise=noise, robust=kind == "robust", rng=rng)


def handeye_design_trial(params: dict, seed) -> dict:
    """One simulated hand-eye calibration; tip and rotation errors of each solver and the CRLB.

    Parameters (grid)
    -----------------
    n_poses : int
    spread_deg : float
        Largest tilt and roll of a view from the nominal view, deg (< 90).
    distance_mm : float
        Nominal distance of the scope marker from the tracker, mm.
    outlier_rate : float
        Probability that a pose is glitched (one sphere displaced), in [0, 1].

    Returns
    -------
    dict
        ``tip_err_mm_<s>``, ``rot_err_deg_<s>``, ``failed_<s>`` for ``s`` in :data:`SOLVERS`
        (errors NaN when the solver raised); ``flagged_robust`` (poses the robust solver excluded);
        ``crlb_tip_mm``, ``crlb_rot_deg`` (independent poses); ``sandwich_tip_mm``,
        ``sandwich_rot_deg`` and ``crlb_tip_mm_correlated``, ``crlb_rot_deg_correlated`` (the shared
        systematic field, module docstring); ``n_glitched`` (true outlier poses); ``max_rotation_deg``
        and ``axis_spread_deg`` of the poses (:func:`~endolab.solvers.handeye.motion_diversity`);
        ``marker_distance_mm`` (mean distance of the marker from the tracker).
    """
    rng = np.random.default_rng(seed)
    n, spread = int(params["n_poses"]), float(params["spread_deg"])
    tracker = OpticalTracker(
        TRACKER, rng=np.random.default_rng(rng.integers(2**63)), glitch_rate=float(params["outlier_rate"])
    )
    A, A0, C0, bad = _acquire(rng, tracker, n, spread, float(params["distance_mm"]))
    uv_true = [project_points(se3.transform_points(C, BOARD.points_grid), SCOPE.camera) for C in C0]
    uv = [u + rng.normal(0.0, CORNER_SIGMA_PX, u.shape) for u in uv_true]
    corners = CornerObservations(BOARD.points_grid, uv, SCOPE.camera, CORNER_SIGMA_PX)
    # this trial's jitter on each reference world; the bound's noise pooled over them
    worlds = [base.with_noise_rng(np.random.default_rng(rng.integers(2**63))) for base in _reference_worlds()]
    noise = pooled_pose_noise(worlds, TOOL, A0)
    X = SCOPE.T_scope_cam
    row = {}
    for kind in SOLVERS:
        try:
            r = _solve(kind, A, corners, noise, rng)
            row[f"tip_err_mm_{kind}"] = float(se3.trans_err_mm(r.T_scope_cam, X))
            row[f"rot_err_deg_{kind}"] = float(se3.rot_err_deg(r.T_scope_cam, X))
            row[f"failed_{kind}"] = False
            if kind == "robust":
                row["flagged_robust"] = int(r.diagnostics.outlier_flags.sum())
        except EndolabError:  # a failed solve is a result of this design, not a broken trial
            row.update(
                {f"tip_err_mm_{kind}": math.nan, f"rot_err_deg_{kind}": math.nan, f"failed_{kind}": True}
            )
    Y = _tracker_grid(float(params["distance_mm"]))
    b = hand_eye_bound(A0, X, Y, tracker_noise=noise, corners=corners)
    row.update(_correlated_bounds(A0, X, Y, corners, noise))
    rot, spread_axes = motion_diversity(A0)
    row.update(
        crlb_tip_mm=float(b.X_trans_rmse_mm),
        crlb_rot_deg=float(b.X_rot_rmse_deg),
        n_glitched=int(bad.sum()),
        max_rotation_deg=float(rot),
        axis_spread_deg=float(spread_axes),
        marker_distance_mm=float(np.linalg.norm(A0[:, :3, 3], axis=1).mean()),
    )
    return row


def _correlated_bounds(A0, X, Y, corners, pooled) -> dict:
    """``sandwich_*`` (of the solver weighted by ``pooled``) and ``crlb_*_correlated`` of the module
    docstring, at the true poses."""
    model = tracker_pose_noise(TRACKER, TOOL)
    field = systematic_field(TRACKER, TOOL)
    s = hand_eye_bound(A0, X, Y, tracker_noise=model, corners=corners, correlated=field, weighting=pooled)
    c = hand_eye_bound(
        A0, X, Y, tracker_noise=model, corners=corners, correlated=field, estimator="correlated"
    )
    return {
        "sandwich_tip_mm": float(s.X_trans_rmse_mm),
        "sandwich_rot_deg": float(s.X_rot_rmse_deg),
        "crlb_tip_mm_correlated": float(c.X_trans_rmse_mm),
        "crlb_rot_deg_correlated": float(c.X_rot_rmse_deg),
    }


# ---- the study -------------------------------------------------------------------------------------


def design_study(fast: bool = False, *, trials: int | None = None, seed: int = 40) -> Study:
    """The design grid: poses x spread (nominal distance, no outliers) and sweeps of distance and outliers.

    Parameters
    ----------
    fast : bool
        A small grid and few trials (the FAST notebook and the tests).
    trials : int, optional
        Trials per grid point (default 4 in FAST mode, 40 otherwise).
    seed : int
        Master seed.
    """
    if fast:
        poses, spreads = [6, 15], [15.0, 40.0]
        distances, outliers = [1000.0, 2200.0], [0.2]
    else:
        poses, spreads = [5, 8, 10, 15, 20, 30, 50], [10.0, 20.0, 30.0, 45.0, 60.0]
        distances, outliers = [1000.0, 1300.0, 1800.0, 2200.0], [0.05, 0.1, 0.2]
    base = dict(NOMINAL)
    grid = grid_union(
        product_grid({**base, "n_poses": poses, "spread_deg": spreads}),
        one_at_a_time(base, distance_mm=distances, outlier_rate=outliers),
    )
    return Study(
        "handeye-design",
        handeye_design_trial,
        grid,
        trials=trials or (4 if fast else 40),
        seed=seed,
        description="hand-eye of a tracked endoscope: tip error vs poses, spread, distance, outliers",
    )


# ---- analysis --------------------------------------------------------------------------------------

_KEYS = list(NOMINAL)
_BOUNDS = (
    "crlb_tip_mm",
    "crlb_rot_deg",
    "sandwich_tip_mm",
    "sandwich_rot_deg",
    "crlb_tip_mm_correlated",
    "crlb_rot_deg_correlated",
)


def _rms(v: pd.Series) -> float:
    v = v.to_numpy(float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v**2))) if len(v) else math.nan


def design_summary(results: pd.DataFrame) -> pd.DataFrame:
    """RMS tip and rotation errors per grid point and solver, with the bound (RMS over the trials).

    Parameters
    ----------
    results : pandas.DataFrame
        Rows of :func:`handeye_design_trial` (``endolab.studies.load_results(study)``).

    Returns
    -------
    pandas.DataFrame
        One row per grid point: ``n_trials``, ``n_errors`` (trials that raised), and for each solver
        ``tip_rmse_mm_<s>``, ``rot_rmse_deg_<s>``, ``fail_rate_<s>``; ``crlb_tip_mm``,
        ``crlb_rot_deg`` and, where the results have them, ``sandwich_tip_mm``, ``sandwich_rot_deg``,
        ``crlb_tip_mm_correlated``, ``crlb_rot_deg_correlated`` (RMS of the per-trial bounds); mean
        ``axis_spread_deg``, ``max_rotation_deg``.
    """
    missing = [k for k in _KEYS if k not in results.columns]
    if missing:
        raise InputError(
            f"results lack the design parameters {missing}; pass load_results(design_study(...))"
        )
    ok = results[results.status == "ok"]
    rows = []
    for key, g in results.groupby(_KEYS, sort=True):
        o = ok.loc[ok.index.intersection(g.index)]
        row = dict(zip(_KEYS, key, strict=True), n_trials=len(g), n_errors=int((g.status != "ok").sum()))
        for s in SOLVERS:
            row[f"tip_rmse_mm_{s}"] = _rms(o[f"tip_err_mm_{s}"]) if len(o) else math.nan
            row[f"rot_rmse_deg_{s}"] = _rms(o[f"rot_err_deg_{s}"]) if len(o) else math.nan
            row[f"fail_rate_{s}"] = float(o[f"failed_{s}"].astype(bool).mean()) if len(o) else math.nan
        for c in _BOUNDS:
            if c in results.columns:  # stores written before the correlated bounds lack them
                row[c] = _rms(o[c]) if len(o) else math.nan
        for c in ("axis_spread_deg", "max_rotation_deg"):
            row[c] = float(o[c].mean()) if len(o) else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def design_panels(summary: pd.DataFrame, nominal: dict | None = None) -> dict[str, pd.DataFrame]:
    """The summary cut into the four sweeps the notebook plots.

    Returns
    -------
    dict
        ``"poses"``: poses x spread at the nominal distance without outliers; ``"spread"``: spread at
        the nominal number of poses; ``"distance"`` and ``"outliers"``: the one-at-a-time sweeps
        (each sorted by its swept parameter).
    """
    nom = dict(NOMINAL if nominal is None else nominal)

    def fixed(df, free):
        m = np.ones(len(df), bool)
        for k in _KEYS:
            if k not in free:
                m &= np.isclose(df[k].to_numpy(float), float(nom[k]))
        return df[m].sort_values(list(free)).reset_index(drop=True)

    return {
        "poses": fixed(summary, ("spread_deg", "n_poses")),
        "spread": fixed(summary, ("spread_deg",)),
        "distance": fixed(summary, ("distance_mm",)),
        "outliers": fixed(summary, ("outlier_rate",)),
    }


def _cheapest(poses: pd.DataFrame, target_mm: float, solver: str):
    col = f"tip_rmse_mm_{solver}"
    ok = poses[poses[col] <= target_mm]
    if len(ok):
        return ok.sort_values(["n_poses", "spread_deg"]).iloc[0], True
    return poses.sort_values(col).iloc[0], False


def recommendation(summary: pd.DataFrame, target_tip_mm: float, *, solver: str = "ml") -> str:
    """What to do, in words, computed from the design study's summary.

    The cheapest acquisition (fewest poses, then the smallest spread) whose RMS tip error with
    ``solver`` is at most ``target_tip_mm`` at the nominal distance without outliers; then what the
    distance and outlier sweeps change.

    Parameters
    ----------
    summary : pandas.DataFrame
        :func:`design_summary`.
    target_tip_mm : float
        The tip error (RMS, mm) the user needs.
    solver : {"closed", "ml", "robust"}
    """
    if solver not in SOLVERS:
        raise InputError(f"solver must be one of {SOLVERS}; got {solver!r}")
    if not (isinstance(target_tip_mm, (int, float)) and target_tip_mm > 0):
        raise InputError(f"target_tip_mm must be a positive number (mm); got {target_tip_mm!r}")
    p = design_panels(summary)
    if p["poses"].empty:
        raise InputError("summary has no poses x spread points at the nominal distance; run design_study()")
    best, met = _cheapest(p["poses"], target_tip_mm, solver)
    col = f"tip_rmse_mm_{solver}"
    d_m = NOMINAL["distance_mm"] / 1000
    if met:
        out = (
            f"{int(best.n_poses)} poses spread over {best.spread_deg:.0f} deg reach {best[col]:.2f} mm RMS "
            f"at the tip ({_NAMES[solver]} solver, bound {best.crlb_tip_mm:.2f} mm) with the marker "
            f"{d_m:.1f} m from the tracker, within the {target_tip_mm:g} mm target."
        )
    else:
        out = (
            f"No tested acquisition reaches {target_tip_mm:g} mm at the tip; the best, {int(best.n_poses)} "
            f"poses over {best.spread_deg:.0f} deg, gives {best[col]:.2f} mm RMS (bound "
            f"{best.crlb_tip_mm:.2f} mm) at {d_m:.1f} m: reaching the target needs more poses, more "
            "rotation or a nearer tracker than this study tested."
        )
    return " ".join([out, *_distance_words(p["distance"], col), *_outlier_words(p["outliers"], solver)])


_NAMES = {"closed": "closed-form", "ml": "ML", "robust": "robust ML"}


def bound_comparison(results: pd.DataFrame, *, solver: str = "ml") -> pd.DataFrame:
    """Each grid point's RMS tip error of ``solver``, with its sampling interval, beside the references.

    The interval is the normal approximation to the mean of the squared errors (``mean +- 1.96 sd /
    sqrt(n)``, its square root), rough for 40 trials with a skewed error distribution but enough to
    tell sampling from a bound that is not one.

    Parameters
    ----------
    results : pandas.DataFrame
        Rows of :func:`handeye_design_trial` with the correlated bounds (this endolab version).
    solver : {"closed", "ml", "robust"}

    Returns
    -------
    pandas.DataFrame
        The grid keys; ``n``, the trials used; ``tip_rmse_mm`` with ``tip_rmse_lo_mm`` and
        ``tip_rmse_hi_mm`` (95 %); the RMS references ``crlb_tip_mm`` (independent poses),
        ``sandwich_tip_mm`` (the shared systematic field: the solver's own covariance) and
        ``crlb_tip_mm_correlated`` (its floor); ``ratio_independent`` and ``ratio_sandwich`` (error /
        reference); ``below_independent``, ``below_sandwich``, ``below_floor``: the whole interval
        lies below that reference.
    """
    if solver not in SOLVERS:
        raise InputError(f"solver must be one of {SOLVERS}; got {solver!r}")
    need = [*_KEYS, f"tip_err_mm_{solver}", "sandwich_tip_mm", "crlb_tip_mm_correlated"]
    if any(c not in results.columns for c in need):
        raise InputError(
            "results lack the correlated bounds; run design_study() with this endolab version "
            "(endolab.studies.load_results)"
        )
    ok = results[results.status == "ok"] if "status" in results.columns else results
    rows = []
    for key, g in ok.groupby(_KEYS, sort=True):
        e2 = g[f"tip_err_mm_{solver}"].to_numpy(float) ** 2
        e2 = e2[np.isfinite(e2)]
        half = 1.959964 * e2.std(ddof=1) / math.sqrt(len(e2)) if len(e2) > 1 else math.nan
        row = dict(zip(_KEYS, key, strict=True), n=len(e2), tip_rmse_mm=math.sqrt(e2.mean()))
        row["tip_rmse_lo_mm"] = math.sqrt(max(e2.mean() - half, 0.0))
        row["tip_rmse_hi_mm"] = math.sqrt(e2.mean() + half)
        for c in ("crlb_tip_mm", "sandwich_tip_mm", "crlb_tip_mm_correlated"):
            row[c] = _rms(g[c])
        rows.append(row)
    out = pd.DataFrame(rows)
    out["ratio_independent"] = out.tip_rmse_mm / out.crlb_tip_mm
    out["ratio_sandwich"] = out.tip_rmse_mm / out.sandwich_tip_mm
    out["below_independent"] = out.tip_rmse_hi_mm < out.crlb_tip_mm
    out["below_sandwich"] = out.tip_rmse_hi_mm < out.sandwich_tip_mm
    out["below_floor"] = out.tip_rmse_hi_mm < out.crlb_tip_mm_correlated
    return out


def _distance_words(dist: pd.DataFrame, col: str) -> list[str]:
    if len(dist) < 2:
        return []
    near, far = dist.iloc[0], dist.iloc[-1]
    trend = "grows" if far[col] >= near[col] else "changes"
    return [
        f"At the nominal {int(near.n_poses)} poses over {near.spread_deg:.0f} deg the tip error {trend} from "
        f"{near[col]:.2f} mm at {near.distance_mm / 1000:.1f} m to {far[col]:.2f} mm at "
        f"{far.distance_mm / 1000:.1f} m from the tracker (bound {near.crlb_tip_mm:.2f} to "
        f"{far.crlb_tip_mm:.2f} mm)."
    ]


def _outlier_words(out: pd.DataFrame, solver: str) -> list[str]:
    worst = out[out.outlier_rate > 0]
    if worst.empty:
        return []
    w = worst.iloc[-1]
    plain_solver = "ml" if solver == "robust" else solver
    plain, rob = w[f"tip_rmse_mm_{plain_solver}"], w["tip_rmse_mm_robust"]
    verdict = "use robust=True" if rob < 0.8 * plain else "robust=True changes little here"
    return [
        f"With {100 * w.outlier_rate:.0f} % glitched poses the {_NAMES[plain_solver]} solver's tip error is "
        f"{plain:.2f} mm and the robust solver's {rob:.2f} mm: {verdict}."
    ]
