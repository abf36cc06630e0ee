"""Paper 002's procedure on observations: the stereo calibration (:class:`StereoRig`), the dot measured
in every stereo pair (:func:`measure_dots`), the probed ground truth (:func:`ground_truth_point`), and
the progressive hand-eye calibration, the paper's and endolab's (:func:`progressive_runs`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ... import se3
from ...camera import CameraModel, project_points
from ...errors import ConvergenceError, DegenerateInputError, DetectionError, InputError
from ...patterns import Chessboard, detect_dot, dot_centre_from_normal, stereo_normal
from ...solvers.camera_calib import calibrate_stereo, triangulate
from ...solvers.invariant_point import solve_invariant_point
from ...solvers.pivot import solve_pivot
from .equations import closed_form_start, eq3_residuals, forward_error_mm
from .params import JUMP_FACTOR, Params

# ---- the rig and its calibration ------------------------------------------------------------------


def _camera_json(c: CameraModel) -> dict:
    return {"K": c.K.tolist(), "dist": c.dist.tolist(), "image_size": list(c.image_size), "model": c.model}


def _camera_from_json(c: dict) -> CameraModel:
    return CameraModel(np.array(c["K"]), np.array(c["dist"]), tuple(c["image_size"]), c["model"])


@dataclass(frozen=True)
class StereoRig:
    """A calibrated stereo pair: intrinsics and ``T_right_left`` (left mm to right mm).

    Paper 2.2 saves the calibration "to a file for the usage at any time": a recorded session keeps
    :meth:`to_json` as its ``stereo_calibration.json`` (``Recorder.write_json``), read back with
    ``StereoRig.from_json(session.read_json("stereo_calibration.json"))``.
    """

    camera_left: CameraModel
    camera_right: CameraModel
    T_right_left: np.ndarray
    rms_px: float = float("nan")

    def to_json(self) -> dict:
        """JSON-able dict (K, dist, image size, model of each camera; the transform; the RMS)."""
        return {
            "camera_left": _camera_json(self.camera_left),
            "camera_right": _camera_json(self.camera_right),
            "T_right_left": np.asarray(self.T_right_left).tolist(),
            "rms_px": self.rms_px,
        }

    @classmethod
    def from_json(cls, d: dict) -> StereoRig:
        """Inverse of :meth:`to_json`."""
        return cls(
            _camera_from_json(d["camera_left"]),
            _camera_from_json(d["camera_right"]),
            np.array(d["T_right_left"]),
            float(d.get("rms_px", float("nan"))),
        )


def board_corners(board: Chessboard, left, right) -> list[dict]:
    """Detect the board in every stereo view; the corners both images share, per view."""
    views = []
    for il, ir in zip(left, right, strict=True):
        try:
            dl, dr = board.detect(il), board.detect(ir)
        except DetectionError:
            continue
        if not (dl.absolute_ids and dr.absolute_ids):
            continue
        ids = np.intersect1d(dl.ids, dr.ids)
        uv_l, uv_r = (d.image_points[np.searchsorted(d.ids, ids)] for d in (dl, dr))
        views.append({"ids": ids.tolist(), "uv_left": uv_l.tolist(), "uv_right": uv_r.tolist()})
    return views


def calibrate_rig(board: Chessboard, views: list[dict], image_size=(640, 480)) -> StereoRig:
    """OpenCV stereo calibration (paper 2.2) from detected corners; see :func:`board_corners`."""
    if len(views) < 3:
        raise InputError(
            f"stereo calibration needs >= 3 views with the board in both images; got {len(views)}"
        )
    obj = [board.points_grid[np.asarray(v["ids"])] for v in views]
    res = calibrate_stereo(
        obj,
        [np.asarray(v["uv_left"]) for v in views],
        [np.asarray(v["uv_right"]) for v in views],
        tuple(image_size),
    )
    return StereoRig(res.camera_left, res.camera_right, res.T_right_left, float(res.rms_px))


# ---- the observations of a session ----------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Acquisition:
    """Everything one calibration session measures, with the simulation's ground truth beside it.

    Attributes
    ----------
    source : str
        ``"simulate"``, ``"recorded"`` or ``"live"``.
    rig : StereoRig
        The stereo calibration (from the checkerboard).
    T_tracker_scope : numpy.ndarray, shape (70, 4, 4)
        Measured marker poses of the views (mm).
    T_tracker_pointer_pivot, T_tracker_pointer_probe : numpy.ndarray, shape (P, 4, 4), (M, 4, 4)
        Measured pointer poses while pivoting and while resting on the dot.
    rois_left, rois_right : numpy.ndarray, shape (70, h, w) uint8
        Image windows around the dot; ``roi_origin_left/right`` (70, 2) their top-left pixels.
    base_left, base_right : numpy.ndarray, shape (480, 640) uint8 or None
        Full images of the base pair (for display).
    truth : dict
        ``T_scope_left``, ``p_tracker_dot``, ``p_pointer_tip``, ``T_tracker_scope_true`` (70, 4, 4),
        ``T_left_grid_true`` (70, 4, 4).
    """

    source: str
    rig: StereoRig
    T_tracker_scope: np.ndarray
    T_tracker_pointer_pivot: np.ndarray
    T_tracker_pointer_probe: np.ndarray
    rois_left: np.ndarray
    rois_right: np.ndarray
    roi_origin_left: np.ndarray
    roi_origin_right: np.ndarray
    base_left: np.ndarray | None
    base_right: np.ndarray | None
    truth: dict = field(default_factory=dict)


def split_frames(params: Params):
    """``(test, calibration)`` frame indices: the base/test frames first, then one per iteration."""
    k = params.n_test_frames
    return np.arange(k), np.arange(k, k + params.n_iterations)


def webcam_calibration_rms() -> tuple[float, float]:
    """The checkerboard calibration RMS (px) a real 640 x 480 webcam reaches: SciKit-Surgery bard-data's
    views (``data/bard_webcam_640x480``, the camera of :data:`~endolab.sim.endoscopes.STEREO_002`'s
    model) by :func:`~endolab.solvers.camera_calib.calibrate_camera`, without the views it flags and with
    them; the sources of :data:`~.params.WEBCAM_CALIBRATION_RMS_PX` and
    :data:`~.params.WEBCAM_CALIBRATION_RMS_ALL_PX`."""
    from ...io.datasets import load_bard_webcam
    from ...solvers.camera_calib import calibrate_camera

    bard = load_bard_webcam()
    size = (640, 480)
    every = calibrate_camera(bard.object_points, bard.image_points, size)
    good = np.flatnonzero(~every.outlier_views)
    kept = calibrate_camera([bard.object_points[i] for i in good], [bard.image_points[i] for i in good], size)
    return float(kept.rms_px), float(every.rms_px)


# ---- measurements: dots, triangulation, ground truth ----------------------------------------------


@dataclass(frozen=True)
class DotMeasurements:
    """Per-view dot measurements (all 70 views).

    Attributes
    ----------
    uv_left_px, uv_right_px : numpy.ndarray, shape (70, 2)
        Corrected (projected circle centre) dot pixels.
    uv_left_centroid_px, uv_right_centroid_px : numpy.ndarray, shape (70, 2)
        Blob centroids (the paper's measurement).
    p_left_mm : numpy.ndarray, shape (70, 3)
        Triangulated dot in the left camera (mm).
    cov_left_mm2 : numpy.ndarray, shape (70, 3, 3)
        Its covariance from ``sigma_px`` through the triangulation's Jacobian.
    sigma_px : float
        Pixel noise estimated from the triangulation's reprojection residuals (px).
    """

    uv_left_px: np.ndarray
    uv_right_px: np.ndarray
    uv_left_centroid_px: np.ndarray
    uv_right_centroid_px: np.ndarray
    p_left_mm: np.ndarray
    cov_left_mm2: np.ndarray
    sigma_px: float


def _detect_pair(acq: Acquisition, i: int, params: Params, correct: bool):
    rig = acq.rig
    kw = dict(smoothing_sigma_px=params.smoothing_sigma_px, blur_sigma_px=params.blur_sigma_px)
    ol = detect_dot(acq.rois_left[i], rig.camera_left, roi_origin_px=acq.roi_origin_left[i], **kw)
    orr = detect_dot(acq.rois_right[i], rig.camera_right, roi_origin_px=acq.roi_origin_right[i], **kw)
    if not correct:
        return ol, orr, ol.uv_px, orr.uv_px
    n = stereo_normal(ol.conic, orr.conic, rig.T_right_left[:3, :3])
    return (
        ol,
        orr,
        dot_centre_from_normal(ol.conic, n, rig.camera_left),
        dot_centre_from_normal(orr.conic, rig.T_right_left[:3, :3] @ n, rig.camera_right),
    )


def _pair_jacobian(p: np.ndarray, rig: StereoRig) -> np.ndarray:
    """d(u_l, v_l, u_r, v_r)/dp (N, 4, 3) by central differences (mm -> px)."""

    def f(q):
        return np.hstack(
            [
                project_points(q, rig.camera_left),
                project_points(se3.transform_points(rig.T_right_left, q), rig.camera_right),
            ]
        )

    h = 1e-3
    return np.stack([(f(p + h * e) - f(p - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)


def measure_dots(acq: Acquisition, params: Params, *, correct: bool = True) -> DotMeasurements:
    """Detect the dot in every stereo window (optionally corrected to the projected circle centre),
    triangulate it into the left camera, and propagate the pixel noise to a covariance."""
    obs = [_detect_pair(acq, i, params, correct) for i in range(len(acq.rois_left))]
    uvl, uvr = np.array([o[2] for o in obs]), np.array([o[3] for o in obs])
    rig = acq.rig
    p = triangulate(uvl, uvr, rig.camera_left, rig.camera_right, rig.T_right_left)
    J = _pair_jacobian(p, rig)
    pred = np.hstack(
        [
            project_points(p, rig.camera_left),
            project_points(se3.transform_points(rig.T_right_left, p), rig.camera_right),
        ]
    )
    res = np.hstack([uvl, uvr]) - pred
    sigma = float(np.sqrt(np.sum(res**2) / len(p)))  # 4 measurements, 3 unknowns per point: 1 dof each
    cov = sigma**2 * np.linalg.inv(np.swapaxes(J, 1, 2) @ J)
    return DotMeasurements(
        uvl, uvr, np.array([o[0].uv_px for o in obs]), np.array([o[1].uv_px for o in obs]), p, cov, sigma
    )


@dataclass(frozen=True)
class GroundTruthPoint:
    """The probed dot (paper 3): pivot calibration of the pointer, then the tip on the dot.

    Attributes
    ----------
    p_tracker_dot_mm : numpy.ndarray, shape (3,)
        ``X_tracker_base`` (mm), the mean tip position over the probing samples.
    p_pointer_tip_mm : numpy.ndarray, shape (3,)
        Pivot-calibrated tip in the pointer frame (mm).
    pivot_rms_mm : float
        Pivot calibration RMS residual (mm).
    probe_sd_mm : float
        RMS scatter of the tip over the probing samples (mm).
    """

    p_tracker_dot_mm: np.ndarray
    p_pointer_tip_mm: np.ndarray
    pivot_rms_mm: float
    probe_sd_mm: float


def ground_truth_point(acq: Acquisition) -> GroundTruthPoint:
    """Pivot-calibrate the pointer (:func:`~endolab.solvers.pivot.solve_pivot`) and probe the dot."""

    def ok(T):
        return T[np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)]

    piv = solve_pivot(ok(acq.T_tracker_pointer_pivot), "algebraic")
    probe = ok(acq.T_tracker_pointer_probe)
    tips = np.einsum("nij,j->ni", probe[:, :3, :3], piv.p_tool_tip) + probe[:, :3, 3]
    q = tips.mean(0)
    return GroundTruthPoint(
        q, piv.p_tool_tip, piv.rms_mm, float(np.sqrt(np.mean(np.sum((tips - q) ** 2, 1))))
    )


# ---- progressive calibration ----------------------------------------------------------------------


def lm_solve(T: np.ndarray, p: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Eq. 3 by MINPACK Levenberg-Marquardt from ``x0``: the new ``x = (r, t, q)`` (9,)."""
    return least_squares(eq3_residuals, x0, args=(T, p), method="lm", xtol=1e-12, ftol=1e-12, max_nfev=2000).x


@dataclass(frozen=True)
class Estimate:
    """One iteration's estimate: ``T_scope_left`` (4, 4), ``q`` (3,) mm, inlier mask (bool (N,) or None)."""

    T_scope_left: np.ndarray
    p_tracker_point: np.ndarray
    inliers: np.ndarray | None = None


@dataclass(frozen=True)
class Failed:
    """An iteration whose solve raised (NaN errors; the next iteration starts from the last estimate)."""

    error: str
    message: str


def _paper_progressive(T: np.ndarray, p: np.ndarray, first: int, start: str) -> list:
    out, x = [], None
    for n in range(1, len(T) + 1):
        if n < first:
            out.append(None)
            continue
        if x is None:
            if start == "identity":
                x = np.zeros(9)
            else:
                x = closed_form_start(T[:n], p[:n])
        x = lm_solve(T[:n], p[:n], x)
        out.append(Estimate(se3.from_R_t(se3.exp_so3(x[:3]), x[3:6]), x[6:].copy()))
    return out


_MAX_LM_ITER = 2000


def endolab_progressive(
    T: np.ndarray, p: np.ndarray, *, min_frames: int = 5, loss: str = "cauchy"
) -> list[Estimate | Failed | None]:
    """endolab's robust progressive scheme: :func:`solve_invariant_point` on the growing buffer, closed-form
    start at the first solve, warm starts after (what :class:`ProgressiveInvariantPoint` does; called
    directly for its ``max_iter``: with 5 frames and the injected outlier LM needs about 250 iterations,
    more than the class's fixed 100).

    Parameters
    ----------
    T : numpy.ndarray, shape (N, 4, 4)
        ``T_tracker_scope`` of the calibration frames, in order (mm).
    p : numpy.ndarray, shape (N, 3)
        The dot in the left camera (mm).
    min_frames : int
        The first buffer size solved.
    loss : str
        :func:`solve_invariant_point`'s loss.

    Returns
    -------
    list
        One entry per buffer size 1..N: None (too few frames), :class:`Estimate` or :class:`Failed`.
    """
    out, last = [], None
    for n in range(1, len(T) + 1):
        if n < min_frames:
            out.append(None)
            continue
        warm = (
            {} if last is None else dict(T_scope_cam0=last.T_scope_cam, p_tracker_point0=last.p_tracker_point)
        )
        try:
            last = solve_invariant_point(T[:n], p[:n], loss=loss, max_iter=_MAX_LM_ITER, **warm)
        except (DegenerateInputError, ConvergenceError) as exc:  # reported per iteration, never hidden
            out.append(Failed(type(exc).__name__, str(exc)))
            continue
        out.append(Estimate(last.T_scope_cam, last.p_tracker_point, last.inliers))
    return out


def paper_recovery_progressive(
    T: np.ndarray,
    p: np.ndarray,
    forward_error,
    *,
    drop: bool = True,
    first: int = 3,
    jump_factor: float = JUMP_FACTOR,
) -> list[Estimate | None]:
    """The paper's progressive scheme with its recovery from an outlier (paper section 4).

    Section 4: "the procedure can be reinitialized with a reasonable value from a previous iteration
    without outlier data, and the error would fall into an acceptable range during the next few
    iterations"; the 5th iteration's 41.95 mm is "Obviously ... an outlier input", and the minima come
    at the 8th. Implemented as: each iteration adds the new frame to the buffer and solves Eq. 3 by LM from
    the last accepted estimate (the paper's warm start; the first solve, at 3 frames, from ``X = I, q =
    0``); the operator's monitored error is the forward error (paper 3, evaluated at every iteration).
    When adding a frame raises it above ``jump_factor`` times the last accepted iteration's, that
    iteration is reported as it is (the operator sees the jump), and

    * ``drop=True`` (reading B, ``"paper_recovery"``): the frame is dropped from the buffer and the next
      iteration starts again from the last accepted estimate -- the state of "a previous iteration
      without outlier data". The text supports this reading: a start value alone cannot make the error
      fall within a few iterations while the wrong frame stays in a least-squares buffer (plain least
      squares has one minimum here, and the wrong frame's pull only dilutes as 1/N), and "without outlier
      data" describes the buffer, not only the start.
    * ``drop=False`` (reading A, ``"paper_restart"``): only the start value is reset; the frame stays.

    Parameters
    ----------
    T : numpy.ndarray, shape (N, 4, 4)
        ``T_tracker_scope`` of the calibration frames, in order (mm).
    p : numpy.ndarray, shape (N, 3)
        The dot in the left camera (mm).
    forward_error : callable
        ``forward_error(T_scope_left (4, 4)) -> float``: the monitored forward error (mm).
    drop : bool
        Reading B (True) or A (False).
    first : int
        The first buffer size solved (3: nine residuals for nine unknowns).
    jump_factor : float
        :data:`~.params.JUMP_FACTOR`.

    Returns
    -------
    list
        One entry per acquired frame: None (too few frames) or :class:`Estimate`; with ``drop``, its
        ``inliers`` (bool, one per frame acquired so far) marks the dropped frames False.
    """
    out, keep, x_good, e_good = [], [], None, None
    for n in range(len(T)):
        buf = [*keep, n]
        if len(buf) < first:
            keep.append(n)
            out.append(None)
            continue
        x = lm_solve(T[buf], p[buf], np.zeros(9) if x_good is None else x_good)
        X = se3.from_R_t(se3.exp_so3(x[:3]), x[3:6])
        e = forward_error(X)
        jump = e_good is not None and e > jump_factor * e_good
        if not (jump and drop):
            keep.append(n)
        if not jump:
            x_good, e_good = x, e
        mask = np.isin(np.arange(n + 1), keep) if drop else None
        if jump and drop:
            mask[n] = False
        out.append(Estimate(X, x[6:].copy(), mask))
    return out


def inject_outlier(T_tracker_scope: np.ndarray, params: Params) -> np.ndarray:
    """The calibration poses with calibration frame ``outlier_iteration`` replaced by a wrong pose."""
    rng = np.random.default_rng([params.seed, 4])
    axis, direction = rng.normal(size=3), rng.normal(size=3)
    wrong = se3.from_R_t(
        se3.exp_so3(axis / np.linalg.norm(axis) * math.radians(params.outlier_rot_deg)),
        direction / np.linalg.norm(direction) * params.outlier_trans_mm,
    )
    T = np.array(T_tracker_scope, copy=True)
    i = params.outlier_iteration - 1
    T[i] = T[i] @ wrong
    return T


def progressive_runs(
    acq: Acquisition,
    dots: DotMeasurements,
    params: Params,
    gt: GroundTruthPoint | None = None,
    *,
    variants=None,
) -> dict[str, list]:
    """Every variant of :data:`VARIANTS`, with the injected outlier and without (``<name>_clean``).

    The paper's recovery schemes monitor the forward error against ``gt`` (default
    :func:`ground_truth_point` of ``acq``); their runs follow the others'. ``variants`` (names such as
    ``"paper_clean"``) runs only those, in the same order."""
    test, cal = split_frames(params)
    T_clean, p = acq.T_tracker_scope[cal], dots.p_left_mm[cal]
    T_bad = inject_outlier(T_clean, params)
    T_test, p_test = acq.T_tracker_scope[test], dots.p_left_mm[test]
    q = (ground_truth_point(acq) if gt is None else gt).p_tracker_dot_mm

    def monitor(X):
        return forward_error_mm(T_test, X, p_test, q)

    schemes = (
        {
            "paper": lambda T: _paper_progressive(T, p, 3, "identity"),
            "closed_form_start": lambda T: _paper_progressive(T, p, 5, "linear"),
            "endolab_robust": lambda T: endolab_progressive(T, p),
        },
        {
            "paper_restart": lambda T: paper_recovery_progressive(T, p, monitor, drop=False),
            "paper_recovery": lambda T: paper_recovery_progressive(T, p, monitor, drop=True),
        },
    )
    runs = {}
    for block in schemes:
        for tag, T in (("", T_bad), ("_clean", T_clean)):
            for name, scheme in block.items():
                if variants is None or name + tag in variants:
                    runs[name + tag] = scheme(T)
    return runs


def subset_views(acq: Acquisition, keep: np.ndarray, params: Params) -> tuple[Acquisition, Params]:
    """The acquisition without the views ``~keep`` (bool (70,)), and the parameters of its frames (the
    test frames and calibration iterations that remain): the operator discards a frame whose dot was not
    found and carries on."""
    keep = np.asarray(keep, bool)
    test, cal = split_frames(params)
    n_test, n_cal = int(keep[test].sum()), int(keep[cal].sum())
    views = (
        "T_tracker_scope",
        "rois_left",
        "rois_right",
        "roi_origin_left",
        "roi_origin_right",
    )
    truth = {
        k: (v[keep] if k in ("T_tracker_scope_true", "T_left_grid_true") else v) for k, v in acq.truth.items()
    }
    sub = dataclasses.replace(acq, **{k: getattr(acq, k)[keep] for k in views}, truth=truth)
    return sub, dataclasses.replace(params, n_frames=n_test + n_cal, n_iterations=n_cal, n_test_frames=n_test)


def dots_found(acq: Acquisition, params: Params) -> np.ndarray:
    """Whether the dot is detected in both images of each view (bool (70,))."""
    ok = []
    for i in range(len(acq.rois_left)):
        try:
            _detect_pair(acq, i, params, True)
        except DetectionError:
            ok.append(False)
        else:
            ok.append(True)
    return np.array(ok)
