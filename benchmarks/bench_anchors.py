"""endolab's solvers beside independent reference implementations (``benchmarks/anchors.py``).

``python -m benchmarks anchors``; ``run(short=True)`` or ``ENDOLAB_FAST=1``: a smoke run (3 trials, N = 20).

Problems, with known truth, N = 20 and 100 poses, clean and with outlier poses (``ceil(7.5 % N)``: 2 of
20, 8 of 100, each a tracker glitch: a rotation of 3-10 deg about a random axis and a 3-15 mm shift):

* hand-eye with a static pattern (AX = XB and AX = YB, ``T_scope_cam``): the geometry of
  ``bench_handeye`` (scope marker 200-300 mm behind the camera, the pattern 60-120 mm in front of it,
  up to 35 deg tilt), with the tracker frame moved so that the pattern is 1.0-2.0 m from the bar;
* pivot calibration (``p_tool_tip`` 200 mm from the 4-sphere tool, pivot 1.0-2.0 m from the bar,
  +-25 deg about two axes, ``endolab.sim.synthetic.points.pivot_poses``);
* invariant point (paper 002, ``endolab.sim.synthetic.points.invariant_point_scene``; the dot 1.0-2.0 m
  from the bar).

Noise (drawn from the stated Gaussians, so that the Cramér-Rao bound is that of the data):

* tracker: the simulator's optical jitter model, :meth:`endolab.sim.trackers.OpticalTracker.jitter_sigma_mm`
  of the Polaris Spectra preset at every sphere of the tool (lateral ~ r, along the viewing ray ~ r^2,
  3 x the lateral at the volume's mid depth), propagated through the unweighted rigid fit of the
  spheres (first order, ``(H^-1 G^T S G H^-1)`` with ``H = G^T G``): a full 6 x 6 pose covariance per
  pose, anisotropic and depth-dependent;
* camera pose (hand-eye): the inverse Fisher information of the 48 corners of the 8 x 6 pattern at
  0.3 px through the pinhole part of ``bench_handeye``'s camera (depth much less certain than the lateral
  position);
* camera point (invariant point): 0.1 mm laterally and 0.5 mm in depth at 70 mm, growing as depth and
  depth squared (stereo triangulation).

Per method: rotation / translation error of the estimate (median, 90th percentile), the failure rate
(error above ``FAIL_FACTOR`` = 5 times that trial's bound, in rotation or translation, or an
exception) with its Wilson 95 % interval, the CPU time per solve (one clean problem per N: a warm-up
round, then the methods called round-robin, median), and the Cramér-Rao bound of endolab's bounds
given the same covariances (RMS over the trials; for the point problems ``crlb_pivot`` and
``crlb_invariant_point`` with ``tracker_noise=PoseNoise(covariance=...)``, the full per-pose
covariance) and the ratio RMSE / bound. endolab's point solvers run twice: with the isotropic
sigmas of the pose covariance (the shortcut) and with the full covariance (``tracker_noise``).
The bound of an outlier trial is that of its poses without the glitches.

Gate (``GATE``: ``python -m benchmarks anchors`` exits with status 1 when a row's ``met`` is False):
``problem == "gate"`` rows judge, per hand-eye cell, on the same trials,

* ``kronecker translation``: endolab's default closed form's translation error, RMSE and median,
  at most ``1 + TRANSLATION_MARGIN`` (5 %) times the best AX = XB anchor's (the smallest of the numpy
  Kronecker, OpenCV's Tsai, Park and Daniilidis, each statistic separately);
* ``kronecker time`` (clean cells): its CPU time per solve, the minimum over the interleaved rounds
  (the cost on a shared machine), at most the numpy Kronecker anchor's;
* ``tsai failures``: OpenCV's Tsai failure rate not below the Wilson 95 % interval of endolab's Tsai
  (one-sided: endolab's Tsai failing significantly more often fails the gate; failing less often, as
  199 of 200 against OpenCV's 200 of 200 with outlier poses, does not).

With fewer than ``GATE_MIN_TRIALS`` trials (the short run) or timing rounds the rows report the
numbers with ``met`` None: not judged.
"""

from __future__ import annotations

import math
import os
import time

import cv2
import numpy as np

from endolab import se3
from endolab.errors import EndolabError
from endolab.sim.synthetic.points import invariant_point_scene, pivot_poses
from endolab.sim.trackers import GENERIC_4_MARKER_TOOL, GENERIC_SCOPE_TOOL, POLARIS_SPECTRA, OpticalTracker
from endolab.solvers.bounds import hand_eye_bound
from endolab.solvers.bounds_points import crlb_invariant_point, crlb_pivot
from endolab.solvers.handeye import PoseNoise, solve_hand_eye
from endolab.solvers.invariant_point import solve_invariant_point
from endolab.solvers.pivot import solve_pivot
from endolab.solvers.robot_world import solve_robot_world

from . import anchors as an
from ._timing import interleaved_ms, opencv_single_thread
from .bench_handeye import GRID, SIGMA_PX, K, _truth

GATE = True  # benchmarks/__main__.py: a gate row whose met is False fails the run
GATE_MIN_TRIALS = 50
TRANSLATION_MARGIN = 0.05
KRONECKER = "endolab kronecker"
HAND_EYE_ANCHORS = ("numpy kronecker", "cv2 TSAI", "cv2 PARK", "cv2 DANIILIDIS")
SIZES = (20, 100)
FAIL_FACTOR = 5.0
OUTLIER_FRACTION = 0.075
TIP = np.array([1.0, -2.0, 200.0])
_TRACKER: list[OpticalTracker] = []


# ==================================================================================================
# noise models


def _tracker() -> OpticalTracker:
    if not _TRACKER:  # the jitter model only; the systematic field drawn here is not used
        _TRACKER.append(OpticalTracker(POLARIS_SPECTRA, rng=np.random.default_rng(2024)))
    return _TRACKER[0]


def marker_fit_covariance(T_tracker_tool: np.ndarray, p_tool_markers: np.ndarray) -> np.ndarray:
    """Covariance (N, 6, 6) of ``(w rad, rho mm)`` (``R exp(w)``, ``t + rho``) of a rigid fit to the spheres.

    Each sphere ``m_k = R P_k + t`` is measured with the optical tracker's jitter, ``S_k = s_lat^2
    (I - u u^T) + s_ray^2 u u^T`` (``u`` along the ray from the bar); a pose error moves it by
    ``G_k (w, rho)``, ``G_k = [-R [P_k]_x, I]``, and the unweighted least-squares fit has covariance
    ``H^-1 (sum_k G_k^T S_k G_k) H^-1``, ``H = sum_k G_k^T G_k``.
    """
    R, t = T_tracker_tool[:, :3, :3], T_tracker_tool[:, :3, 3]
    n, k = len(R), len(p_tool_markers)
    m = np.einsum("nij,kj->nki", R, p_tool_markers) + t[:, None]
    sig = _tracker().jitter_sigma_mm(m.reshape(-1, 3)).reshape(n, k, 2)
    u = m / np.linalg.norm(m, axis=2, keepdims=True)
    uu = u[..., :, None] * u[..., None, :]
    S = sig[..., 0, None, None] ** 2 * (np.eye(3) - uu) + sig[..., 1, None, None] ** 2 * uu
    G = np.concatenate(
        [-R[:, None] @ se3.hat(p_tool_markers)[None], np.broadcast_to(np.eye(3), (n, k, 3, 3))], 3
    )
    Hinv = np.linalg.inv(np.einsum("nkai,nkaj->nij", G, G))
    return Hinv @ np.einsum("nkai,nkab,nkbj->nij", G, S, G) @ Hinv


def pnp_covariance(T_cam_grid: np.ndarray) -> np.ndarray:
    """Covariance (N, 6, 6) of a camera pose from the pattern's corners at ``SIGMA_PX`` (pinhole ``K``)."""
    R, t = T_cam_grid[:, :3, :3], T_cam_grid[:, :3, 3]
    X = np.einsum("nij,kj->nki", R, GRID) + t[:, None]  # (N, 48, 3) camera frame, mm
    z = X[..., 2]
    D = np.zeros(X.shape[:2] + (2, 3))  # d(u, v) / d X
    D[..., 0, 0], D[..., 1, 1] = K[0, 0] / z, K[1, 1] / z
    D[..., 0, 2], D[..., 1, 2] = -K[0, 0] * X[..., 0] / z**2, -K[1, 1] * X[..., 1] / z**2
    G = np.concatenate(
        [-R[:, None] @ se3.hat(GRID)[None], np.broadcast_to(np.eye(3), X.shape[:2] + (3, 3))], 3
    )
    J = D @ G
    return np.linalg.inv(np.einsum("nkai,nkaj->nij", J, J) / SIGMA_PX**2)


def _draw(rng: np.random.Generator, T: np.ndarray, S: np.ndarray) -> np.ndarray:
    xi = (np.linalg.cholesky(S) @ rng.standard_normal((len(T), 6, 1)))[..., 0]
    return se3.from_R_t(T[:, :3, :3] @ se3.exp_so3(xi[:, :3]), T[:, :3, 3] + xi[:, 3:])


def _glitch(rng: np.random.Generator, T: np.ndarray, k: int) -> np.ndarray:
    T = T.copy()
    for i in rng.choice(len(T), k, replace=False):
        axis, d = rng.normal(size=3), rng.normal(size=3)
        w = axis * np.radians(rng.uniform(3, 10)) / np.linalg.norm(axis)
        T[i] = T[i] @ se3.from_R_t(se3.exp_so3(w), d * rng.uniform(3, 15) / np.linalg.norm(d))
    return T


def _shift(depth_mm: float, ref_mm: float) -> np.ndarray:
    """The tracker frame moved along its viewing axis (-z): depth ``ref_mm`` becomes ``depth_mm``."""
    return se3.from_R_t(np.eye(3), [0.0, 0.0, ref_mm - depth_mm])


# ==================================================================================================
# problems: a case holds the measurements, the noise covariances, the truth and the trial's bound


def _hand_eye_case(rng, n, n_out):
    tr = _truth(rng, n, False)
    S = _shift(rng.uniform(1000, 2000), 1200.0)
    A, Y, X, C = S @ tr["A"], S @ tr["Y"], tr["X"], tr["C"]
    SA, SC = marker_fit_covariance(A, GENERIC_SCOPE_TOOL.p_tool_markers), pnp_covariance(C)
    b = hand_eye_bound(A, X, Y, tracker_noise=PoseNoise(covariance=SA), camera_noise=PoseNoise(covariance=SC))
    Am = _glitch(rng, _draw(rng, A, SA), n_out)
    return dict(A=Am, C=_draw(rng, C, SC), SA=SA, SC=SC, X=X, bound=(b.X_rot_rmse_deg, b.X_trans_rmse_mm))


def _pivot_case(rng, n, n_out):
    _, T = pivot_poses(rng, n, p_tool_tip=TIP, p_tracker_pivot=[10.0, 20.0, -rng.uniform(1000, 2000)])
    S = marker_fit_covariance(T, GENERIC_4_MARKER_TOOL.p_tool_markers)
    b = crlb_pivot(T, TIP, tracker_noise=PoseNoise(covariance=S))
    Tm = _glitch(rng, _draw(rng, T, S), n_out)
    return dict(T=Tm, S=S, bound=(np.nan, b.rmse["p_tool_tip_mm"]))


def _depth_covariances(p_cam: np.ndarray) -> np.ndarray:
    u = p_cam[:, 2] / 70.0
    return np.einsum("n,ij->nij", (0.1 * u) ** 2, np.diag([1.0, 1.0, 0.0])) + np.einsum(
        "n,ij->nij", (0.5 * u**2) ** 2, np.diag([0.0, 0.0, 1.0])
    )


def _invariant_case(rng, n, n_out):
    s = invariant_point_scene(rng, n, cov=np.eye(3) * 1e-30)
    Sh = _shift(rng.uniform(1000, 2000), -s.p_tracker_point[2])
    T, X, q = Sh @ s.T_tracker_scope, s.T_scope_cam, se3.transform_points(Sh, s.p_tracker_point)
    SA, Cp = (
        marker_fit_covariance(T, GENERIC_SCOPE_TOOL.p_tool_markers),
        _depth_covariances(s.p_cam_point_true),
    )
    b = crlb_invariant_point(T, X, q, cov_cam_point=Cp, tracker_noise=PoseNoise(covariance=SA))
    p = s.p_cam_point_true + (np.linalg.cholesky(Cp) @ rng.standard_normal((n, 3, 1)))[..., 0]
    Tm = _glitch(rng, _draw(rng, T, SA), n_out)
    return dict(T=Tm, p=p, SA=SA, Cp=Cp, X=X, bound=(b.rmse["rot_deg"], b.rmse["t_scope_cam_mm"]))


# ==================================================================================================
# methods: name -> (kind, callable(case, rng) -> estimate)


def _iso_sigmas(S: np.ndarray) -> dict:
    """Per-axis RMS sigmas of (N, 6, 6) pose covariances: the isotropic model of endolab's point solvers."""
    return dict(
        rot=float(np.sqrt(np.mean(np.trace(S[:, :3, :3], axis1=1, axis2=2)) / 3)),
        trans=float(np.sqrt(np.mean(np.trace(S[:, 3:, 3:], axis1=1, axis2=2)) / 3)),
    )


def _hand_eye_methods() -> dict:
    def noise(c):
        return dict(tracker_noise=PoseNoise(covariance=c["SA"]), camera_noise=PoseNoise(covariance=c["SC"]))

    m = {
        f"endolab {k}": ("endolab", lambda c, r, k=k: solve_hand_eye(c["A"], c["C"], method=k).T_scope_cam)
        for k in ("kronecker", "tsai", "park", "daniilidis")
    }
    m.update(
        {
            f"cv2 {k}": ("anchor", lambda c, r, k=k: an.opencv_hand_eye(c["A"], c["C"], k).T_scope_cam)
            for k in ("TSAI", "PARK", "DANIILIDIS")
        }
    )
    m["numpy kronecker"] = ("anchor", lambda c, r: an.kronecker_hand_eye(c["A"], c["C"]).T_scope_cam)
    m.update(
        {
            f"endolab AX=YB {k}": (
                "endolab",
                lambda c, r, k=k: solve_robot_world(c["A"], c["C"], method=k).T_scope_cam,
            )
            for k in ("shah", "li")
        }
    )
    m.update(
        {
            f"cv2 AX=YB {k}": (
                "anchor",
                lambda c, r, k=k: an.opencv_robot_world(c["A"], c["C"], k).T_scope_cam,
            )
            for k in ("SHAH", "LI")
        }
    )
    m["endolab ML"] = ("endolab", lambda c, r: solve_hand_eye(c["A"], c["C"], **noise(c)).T_scope_cam)
    m["endolab ML robust"] = (
        "endolab",
        lambda c, r: solve_hand_eye(c["A"], c["C"], **noise(c), robust=True, rng=r).T_scope_cam,
    )
    m["scipy ML"] = (
        "anchor",
        lambda c, r: an.ml_hand_eye(c["A"], c["C"], tracker_cov=c["SA"], camera_cov=c["SC"]).T_scope_cam,
    )
    return m


def _pivot_methods() -> dict:
    def weighted(c, r):
        s = _iso_sigmas(c["S"])
        return solve_pivot(c["T"], "weighted", sigma_trans_mm=s["trans"], sigma_rot_rad=s["rot"]).p_tool_tip

    m = {
        f"endolab {k}": ("endolab", lambda c, r, k=k: solve_pivot(c["T"], k).p_tool_tip)
        for k in ("algebraic", "sphere")
    }
    m["endolab weighted (isotropic sigmas)"] = ("endolab", weighted)
    m["endolab weighted (full covariance)"] = (
        "endolab",
        lambda c, r: solve_pivot(c["T"], tracker_noise=PoseNoise(covariance=c["S"])).p_tool_tip,
    )
    m["endolab ransac"] = ("endolab", lambda c, r: solve_pivot(c["T"], "ransac", rng=r).p_tool_tip)
    m["scipy ML"] = ("anchor", lambda c, r: an.ml_pivot(c["T"], tracker_cov=c["S"]).p_tool_tip)
    return m


def _invariant_methods() -> dict:
    def ml(loss):
        def f(c, r):
            s = _iso_sigmas(c["SA"])
            kw = dict(
                cov_cam_point=c["Cp"], sigma_tracker_trans_mm=s["trans"], sigma_tracker_rot_rad=s["rot"]
            )
            return solve_invariant_point(c["T"], c["p"], loss=loss, **kw).T_scope_cam

        return f

    return {
        "endolab LS (paper 002)": ("endolab", lambda c, r: solve_invariant_point(c["T"], c["p"]).T_scope_cam),
        "endolab ML (cov_cam_point, iso tracker)": ("endolab", ml("linear")),
        "endolab ML cauchy": ("endolab", ml("cauchy")),
        "endolab ML (full covariance)": (
            "endolab",
            lambda c, r: (
                solve_invariant_point(
                    c["T"], c["p"], cov_cam_point=c["Cp"], tracker_noise=PoseNoise(covariance=c["SA"])
                ).T_scope_cam
            ),
        ),
        "scipy ML": (
            "anchor",
            lambda c, r: (
                an.ml_invariant_point(c["T"], c["p"], cov_cam_point=c["Cp"], tracker_cov=c["SA"]).T_scope_cam
            ),
        ),
    }


PROBLEMS = {
    "hand-eye (static pattern)": (_hand_eye_case, _hand_eye_methods),
    "pivot": (_pivot_case, _pivot_methods),
    "invariant point": (_invariant_case, _invariant_methods),
}


# ==================================================================================================
# statistics


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (95 % for the default ``z``)."""
    p = k / n
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    centre = p + z * z / (2 * n)
    return max(0.0, (centre - half) / (1 + z * z / n)), min(1.0, (centre + half) / (1 + z * z / n))


def _errors(case: dict, est: np.ndarray) -> tuple[float, float]:
    if est.shape == (3,):  # a tip
        return np.nan, float(np.linalg.norm(est - TIP))
    return float(se3.rot_err_deg(est, case["X"])), float(se3.trans_err_mm(est, case["X"]))


def _solve(fn, case, rng) -> tuple[float, float]:
    """Errors of one solve; ``(inf, inf)`` for an exception or a non-finite estimate (a failure)."""
    try:
        est = np.asarray(fn(case, rng), float)
    except (EndolabError, np.linalg.LinAlgError, ValueError, cv2.error):
        return np.inf, np.inf
    return _errors(case, est) if np.all(np.isfinite(est)) else (np.inf, np.inf)


def _stat(x: np.ndarray, q: float) -> float:
    x = x[~np.isnan(x)]
    return float(np.quantile(x, q, method="inverted_cdf")) if len(x) else np.nan


def _rows(
    problem: str, n: int, n_out: int, methods: dict, errs: dict, bounds: np.ndarray, ms: dict
) -> list[dict]:
    rms_bound = np.sqrt(np.mean(bounds**2, axis=0))
    rows = []
    for name, (kind, _) in methods.items():
        e = np.array(errs[name])  # (trials, 2)
        fail = (e[:, 1] > FAIL_FACTOR * bounds[:, 1]) | (e[:, 0] > FAIL_FACTOR * bounds[:, 0])
        k = int(fail.sum())
        lo, hi = wilson_interval(k, len(e))
        rmse = np.sqrt(np.mean(e**2, axis=0))
        rows.append(
            {
                "problem": problem,
                "N": n,
                "outliers": n_out,
                "method": name,
                "kind": kind,
                "trials": len(e),
                "rot_med_deg": _stat(e[:, 0], 0.5),
                "rot_p90_deg": _stat(e[:, 0], 0.9),
                "trans_med_mm": _stat(e[:, 1], 0.5),
                "trans_p90_mm": _stat(e[:, 1], 0.9),
                "fail_rate": k / len(e),
                "fail_ci95": f"[{lo:.3f}, {hi:.3f}]",
                "ms": ms.get(name, np.nan),
                "crlb_rot_deg": float(rms_bound[0]),
                "crlb_trans_mm": float(rms_bound[1]),
                "rot_ratio": float(rmse[0] / rms_bound[0]),
                "trans_ratio": float(rmse[1] / rms_bound[1]),
            }
        )
    return rows


def _timing(make_case, methods: dict, n: int, repeats: int, seed: int) -> dict:
    """``{name: (median_ms, min_ms)}``: CPU time per solve of one clean problem, interleaved."""
    case = make_case(np.random.default_rng(seed), n, 0)
    rng = np.random.default_rng(seed)
    fns = {name: (lambda f=f: f(case, rng)) for name, (_, f) in methods.items()}
    return interleaved_ms(fns, repeats, clock=time.process_time)


def run(
    trials: int | None = None,
    *,
    sizes: tuple[int, ...] | None = None,
    timing_repeats: int | None = None,
    short: bool = False,
    seed: int = 0,
) -> list[dict]:
    """The table (one row per problem, N, outlier count and method).

    Parameters
    ----------
    trials : int, optional
        Monte-Carlo trials per problem, N and outlier count; default 200 (3 when short).
    sizes : tuple of int, optional
        The N; default :data:`SIZES` (20 only when short).
    timing_repeats : int, optional
        Rounds of the interleaved timing; default 15 (1 when short).
    short : bool
        A smoke run (also with ``ENDOLAB_FAST=1``): few trials, N = 20, one timing round.
    seed : int
        Seed of every draw.
    """
    short = short or os.environ.get("ENDOLAB_FAST") == "1"
    trials = int(trials or (3 if short else 200))
    sizes = tuple(sizes or ((20,) if short else SIZES))
    repeats = int(timing_repeats or (1 if short else 15))
    rng = np.random.default_rng(seed)
    rows = []
    with opencv_single_thread():  # times are per core
        for problem, (make_case, make_methods) in PROBLEMS.items():
            methods = make_methods()
            for n in sizes:
                rows += _problem_rows(problem, make_case, methods, n, trials, repeats, rng, seed)
    return rows


def _problem_rows(problem, make_case, methods, n, trials, repeats, rng, seed) -> list[dict]:
    times = _timing(make_case, methods, n, repeats, seed + n)
    ms = {name: v[0] for name, v in times.items()}
    rows, gates = [], []
    for n_out in (0, math.ceil(OUTLIER_FRACTION * n)):
        errs, bounds = {name: [] for name in methods}, []
        for _ in range(trials):
            case = make_case(rng, n, n_out)
            bounds.append(case["bound"])
            for name, (_, fn) in methods.items():
                errs[name].append(_solve(fn, case, rng))
        rows += _rows(problem, n, n_out, methods, errs, np.array(bounds), ms if n_out == 0 else {})
        if problem == "hand-eye (static pattern)":
            cell = {"N": n, "outliers": n_out, "trials": trials}
            gates += _gate_rows(cell, errs, np.array(bounds), times if n_out == 0 else None, repeats)
    return rows + gates


# ==================================================================================================
# gate


def _gate(cell: dict, check: str, value: float, target: float, met: bool, judged: bool, note: str) -> dict:
    return {
        "problem": "gate",
        **cell,
        "method": check,
        "kind": "gate",
        "value": value,
        "target": target,
        "met": bool(met) if judged else None,
        "note": note if judged else f"not judged: {note}",
    }


def _gate_rows(cell: dict, errs: dict, bounds: np.ndarray, times: dict | None, repeats: int) -> list[dict]:
    """The gate's rows of one hand-eye cell (module docstring, "Gate"); ``times`` None: no timing."""
    judged = cell["trials"] >= GATE_MIN_TRIALS
    few = "" if judged else f"{cell['trials']} trials < {GATE_MIN_TRIALS}; "
    t = {name: np.array(errs[name])[:, 1] for name in (KRONECKER, *HAND_EYE_ANCHORS)}  # mm, inf = failed
    stats = {name: (float(np.sqrt(np.mean(e**2))), float(np.median(e))) for name, e in t.items()}
    best = [min(stats[a][k] for a in HAND_EYE_ANCHORS) for k in (0, 1)]
    ratio = [stats[KRONECKER][k] / best[k] for k in (0, 1)]
    rows = [
        _gate(
            cell,
            "kronecker translation",
            max(ratio),
            1.0 + TRANSLATION_MARGIN,
            max(ratio) <= 1.0 + TRANSLATION_MARGIN,
            judged,
            few + f"RMSE {stats[KRONECKER][0]:.4g} vs best anchor {best[0]:.4g} mm, "
            f"median {stats[KRONECKER][1]:.4g} vs {best[1]:.4g} mm",
        )
    ]
    if times is not None:
        mine, ref = times[KRONECKER][1], times["numpy kronecker"][1]
        timed = repeats >= 5
        note = ("" if timed else f"{repeats} timing round(s) < 5; ") + f"{mine:.3g} vs {ref:.3g} ms (minimum)"
        rows.append(_gate(cell, "kronecker time", mine / ref, 1.0, mine <= ref, timed, note))
    fail = {
        name: int(np.sum((e[:, 1] > FAIL_FACTOR * bounds[:, 1]) | (e[:, 0] > FAIL_FACTOR * bounds[:, 0])))
        for name, e in ((k, np.array(errs[k])) for k in ("endolab tsai", "cv2 TSAI"))
    }
    n = cell["trials"]
    lo, hi = wilson_interval(fail["endolab tsai"], n)
    p_cv = fail["cv2 TSAI"] / n
    rows.append(
        _gate(
            cell,
            "tsai failures",
            fail["endolab tsai"] / n,
            p_cv,
            lo <= p_cv,
            judged,
            few
            + f"endolab {fail['endolab tsai']}/{n}, 95 % [{lo:.3f}, {hi:.3f}]; OpenCV {fail['cv2 TSAI']}/{n}",
        )
    )
    return rows
