"""Guided acquisition for hand-eye calibration: which move of the scope reduces the predicted error most.

After each accepted pose the user is told what to do next, and when to stop. The criterion is the
Fisher information of the current design in the hand-eye measurement model the ML solver and the
bounds share (:mod:`endolab.solvers.handeye_model`, :func:`endolab.solvers.bounds.hand_eye_bound`):

* **Information.** Every pose ``i`` contributes ``S_i = V_i - W_i^T U_i^-1 W_i`` to the reduced
  information of ``theta = (x, y)`` (the perturbations of ``X = T_scope_cam`` and
  ``Y = T_tracker_grid``, 12 parameters): its true tracker pose is a nuisance with its own block and
  is eliminated by the Schur complement, so the contributions **add** over poses
  (:func:`pose_information`; their sum is :func:`~endolab.solvers.bounds.hand_eye_bound`'s
  ``information``). The camera term is the pattern's corners through the camera model with
  ``pixel_sigma_px`` Gaussian noise, the tracker term ``tracker_noise``.
* **Predicted error.** The RMS error of a tip point ``p_cam_tip`` (mm, camera frame; default the
  camera centre, the distal tip of a forward scope) in the marker frame: with
  ``C = (F_now + S_candidate)^-1`` and ``p_scope = R_X p_cam + t_X``, the first-order error is
  ``J (w_X, rho_X)`` with ``J = [-R_X [p_cam]x, I]``, so the predicted RMS is
  ``sqrt(trace(J C_XX J^T))`` (:func:`predicted_tip_error_mm`). Evaluated at the current estimate and
  the measured poses, it is the estimate's predicted error (the CRLB formula at the estimate); a
  design that does not determine every parameter (e.g. rotations about one axis only) predicts
  ``inf``.
* **Candidate moves** (:func:`candidate_moves`), in the current **camera** frame ``cam`` (x image
  right, y image down, z the viewing axis): tilts about the camera's x and y axes and rolls about
  its z axis by +-15, 30, 45 deg, each about the point on the viewing axis at the pattern's depth
  (so the pattern stays centred while the scope turns), and translations by +-50, 100 mm along x, y
  and z (``+z`` = "closer"). A move is ``T_cam_camnew``; the new tracker pose is
  ``T_tracker_scope @ X @ T_cam_camnew @ inv(X)`` with the current estimate ``X``.
* **Feasibility** (:class:`Workspace`): a candidate is kept only if, at the current estimate, the
  pattern's centre lies in front of the camera at a distance within ``distance_mm``, every pattern
  point projects inside the image with ``margin_px`` to spare, the viewing axis makes at most
  ``max_view_angle_deg`` with the pattern's normal, the marker origin is inside the tracker's volume
  (``marker_in_volume``, e.g. :meth:`endolab.sim.tracker_specs.MeasurementVolume.contains`) and
  within ``marker_distance_mm`` of the tracker, and the marker's face normal is within
  ``max_marker_angle_deg`` of the direction to the tracker.
* **Stopping.** The tolerance is reached when the predicted tip error *now* is ``<= tolerance_mm``.

:func:`hand_eye_guidance` puts these together and returns a :class:`Guidance`: the predicted error now,
the best feasible move, its predicted error, the instruction in words and whether to stop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import ArrayLike

from .. import se3
from .._validate import as_float_array, check_positive
from ..camera import CameraModel, project_points
from ..errors import DegenerateInputError, InputError
from .bounds import covariance_from_information
from .handeye_model import (
    CornerCamera,
    CornerObservations,
    HandEyeProblem,
    PoseNoise,
    chain_jacobians,
    check_poses,
)

__all__ = [
    "ROTATIONS_DEG",
    "TRANSLATIONS_MM",
    "Move",
    "Workspace",
    "Guidance",
    "candidate_moves",
    "pose_information",
    "predicted_tip_error_mm",
    "hand_eye_guidance",
]

ROTATIONS_DEG = (15.0, 30.0, 45.0)
"""Default rotation magnitudes of the candidate moves (deg), each tried with both signs."""
TRANSLATIONS_MM = (50.0, 100.0)
"""Default translation magnitudes of the candidate moves (mm), each tried with both signs."""

_AXES = "xyz"
_TRANS_WORDS = {
    ("x", 1): "to the image's right (camera +x)",
    ("x", -1): "to the image's left (camera -x)",
    ("y", 1): "towards the image's bottom (camera +y)",
    ("y", -1): "towards the image's top (camera -y)",
    ("z", 1): "closer to the pattern (along the viewing axis)",
    ("z", -1): "farther from the pattern (along the viewing axis)",
}


@dataclass(frozen=True, eq=False)
class Move:
    """One candidate move of the scope, in the current camera frame.

    Attributes
    ----------
    kind : {"rotate", "translate"}
    axis : {"x", "y", "z"}
        Camera axis (x image right, y image down, z the viewing axis).
    amount : float
        Signed angle (deg, right-handed about ``axis``) or displacement (mm, along ``axis``).
    T_cam_camnew : numpy.ndarray, shape (4, 4)
        The new camera pose in the current camera frame (mm).
    instruction : str
        The move in words, e.g. ``"tilt about the camera's x axis by about 30 deg"``.
    """

    kind: str
    axis: str
    amount: float
    T_cam_camnew: np.ndarray
    instruction: str


_KEEP = " (keep the pattern centred)"


def _instruction(kind: str, axis: str, amount: float) -> str:
    a, pos = abs(amount), amount > 0
    if kind == "translate":
        return f"move about {a:.0f} mm {_TRANS_WORDS[(axis, 1 if pos else -1)]}"
    if axis == "x":  # about x through the pivot: the camera centre swings towards +y for a positive angle
        where = "the image's bottom" if pos else "the image's top"
        return f"tilt about the camera's x axis by about {a:.0f}°, swinging the tip towards {where}{_KEEP}"
    if axis == "y":  # about y: the camera centre swings towards -x for a positive angle
        where = "the image's left" if pos else "the image's right"
        return f"tilt about the camera's y axis by about {a:.0f}°, swinging the tip towards {where}{_KEEP}"
    turn = "anticlockwise" if pos else "clockwise"
    return f"roll the scope about its viewing axis by about {a:.0f}° (the picture turns {turn})"


def candidate_moves(
    pivot_depth_mm: float,
    *,
    rotations_deg: ArrayLike = ROTATIONS_DEG,
    translations_mm: ArrayLike = TRANSLATIONS_MM,
    rolls_deg: ArrayLike | None = None,
) -> list[Move]:
    """The candidate moves: rotations about the camera axes through the pivot and translations along them.

    Parameters
    ----------
    pivot_depth_mm : float
        Depth (camera z, mm, > 0) of the point the rotations turn about: the pattern's centre, so that
        it stays centred.
    rotations_deg : array_like of float
        Rotation magnitudes (deg, > 0); each is tried with both signs about x, y and z.
    translations_mm : array_like of float
        Translation magnitudes (mm, > 0); each is tried with both signs along x, y and z.
    rolls_deg : array_like of float, optional
        Magnitudes of the rolls about the viewing axis (deg, > 0; default ``rotations_deg``): rolling a
        scope about its shaft keeps the pattern in view, so larger rolls than tilts are practical.

    Returns
    -------
    list of Move
        ``4 len(rotations_deg) + 2 len(rolls_deg) + 6 len(translations_mm)`` moves.
    """
    d = check_positive(pivot_depth_mm, "pivot_depth_mm")
    rots = as_float_array(rotations_deg, "rotations_deg", (None,))
    trans = as_float_array(translations_mm, "translations_mm", (None,))
    rolls = rots if rolls_deg is None else as_float_array(rolls_deg, "rolls_deg", (None,))
    if np.any(rots <= 0) or np.any(trans <= 0) or np.any(rolls <= 0):
        raise InputError(
            "rotations_deg, rolls_deg and translations_mm must be positive magnitudes (the signs are tried)"
        )
    if len(rots) + len(trans) + len(rolls) == 0:
        raise InputError("give at least one rotation or translation magnitude")
    pivot = np.array([0.0, 0.0, d])
    out = []
    for k, axis in enumerate(_AXES):
        e = np.eye(3)[k]
        for a in rolls if axis == "z" else rots:
            for s in (1.0, -1.0):
                R = se3.exp_so3(math.radians(s * a) * e)
                T = se3.from_R_t(R, pivot - R @ pivot)
                out.append(Move("rotate", axis, s * float(a), T, _instruction("rotate", axis, s * a)))
        for m in trans:
            for s in (1.0, -1.0):
                T = se3.from_R_t(np.eye(3), s * float(m) * e)
                out.append(Move("translate", axis, s * float(m), T, _instruction("translate", axis, s * m)))
    return out


@dataclass(frozen=True, eq=False)
class Workspace:
    """Where a pose is admissible: the pattern in view, the marker tracked.

    Parameters
    ----------
    camera : CameraModel
        The endoscope camera's intrinsics.
    p_grid : array_like, shape (M, 3)
        The pattern's points in the ``grid`` frame (mm); their mean is the pattern's centre and the
        pattern's normal is the grid's z axis.
    distance_mm : (float, float)
        Admissible distance of the pattern's centre from the camera centre (mm).
    max_view_angle_deg : float
        Largest angle between the viewing axis and the pattern's normal (deg).
    margin_px : float
        Every pattern point must project at least this far inside the image (px).
    marker_in_volume : callable, optional
        ``f(p_tracker (K, 3)) -> bool (K,)``: whether points (tracker frame, mm) are inside the
        tracker's measurement volume; None to skip the check.
    marker_distance_mm : (float, float), optional
        Admissible distance of the marker origin from the tracker origin (mm).
    marker_normal_scope : array_like, shape (3,), optional
        The marker face's normal in the ``scope`` frame; with ``max_marker_angle_deg`` the marker must
        face the tracker (the angle between the normal and the direction to the tracker origin).
    max_marker_angle_deg : float
    """

    camera: CameraModel
    p_grid: np.ndarray
    distance_mm: tuple = (50.0, 200.0)
    max_view_angle_deg: float = 60.0
    margin_px: float = 5.0
    marker_in_volume: Callable | None = None
    marker_distance_mm: tuple | None = None
    marker_normal_scope: np.ndarray | None = None
    max_marker_angle_deg: float = 90.0

    def __post_init__(self) -> None:
        if not isinstance(self.camera, CameraModel):
            raise InputError(
                f"camera must be an endolab.camera.CameraModel; got {type(self.camera).__name__}"
            )
        P = as_float_array(self.p_grid, "p_grid", (None, 3), min_rows=1)
        object.__setattr__(self, "p_grid", P)
        lo, hi = as_float_array(self.distance_mm, "distance_mm", (2,))
        if not 0 < lo < hi:
            raise InputError(f"distance_mm must be (near, far) with 0 < near < far (mm); got {(lo, hi)}")
        check_positive(self.max_view_angle_deg, "max_view_angle_deg")
        check_positive(self.margin_px, "margin_px", allow_zero=True)
        check_positive(self.max_marker_angle_deg, "max_marker_angle_deg")
        if self.marker_in_volume is not None and not callable(self.marker_in_volume):
            raise InputError("marker_in_volume must be a callable p_tracker (K, 3) -> bool (K,), or None")
        if self.marker_distance_mm is not None:
            a, b = as_float_array(self.marker_distance_mm, "marker_distance_mm", (2,))
            if not 0 <= a < b:
                raise InputError(f"marker_distance_mm must be (near, far) with 0 <= near < far; got {(a, b)}")
        if self.marker_normal_scope is not None:
            n = as_float_array(self.marker_normal_scope, "marker_normal_scope", (3,))
            object.__setattr__(self, "marker_normal_scope", n / np.linalg.norm(n))

    def admissible(
        self, T_tracker_scope: ArrayLike, T_scope_cam: ArrayLike, T_tracker_grid: ArrayLike
    ) -> np.ndarray:
        """Which poses satisfy every check (see the class docstring).

        Parameters
        ----------
        T_tracker_scope : array_like, shape (K, 4, 4)
            Scope-marker poses (mm).
        T_scope_cam, T_tracker_grid : array_like, shape (4, 4)
            The hand-eye transform and the pattern's pose (true, or the current estimate), mm.

        Returns
        -------
        numpy.ndarray of bool, shape (K,)
        """
        A = as_float_array(T_tracker_scope, "T_tracker_scope", (None, 4, 4))
        X, Y = se3.check_T(T_scope_cam, "T_scope_cam"), se3.check_T(T_tracker_grid, "T_tracker_grid")
        C = se3.inv(X, check=False) @ se3.inv(A, check=False) @ Y  # T_cam_grid (K, 4, 4)
        centre = self.p_grid.mean(0)
        c_cam = np.einsum("kij,j->ki", C[:, :3, :3], centre) + C[:, :3, 3]
        dist = np.linalg.norm(c_cam, axis=1)
        ok = (c_cam[:, 2] > 0) & (dist >= self.distance_mm[0]) & (dist <= self.distance_mm[1])
        cos_view = -C[:, 2, 2]  # the grid's z (pattern normal, facing away from the camera) vs camera z
        ok &= np.abs(cos_view) >= math.cos(math.radians(self.max_view_angle_deg))
        w, h = self.camera.image_size
        m = self.margin_px
        for k in np.flatnonzero(ok):
            uv = project_points(
                se3.transform_points(C[k], self.p_grid), self.camera, behind="nan", outside="nan"
            )
            ok[k] = bool(
                np.isfinite(uv).all()
                and uv.min() >= m
                and uv[:, 0].max() <= w - m
                and uv[:, 1].max() <= h - m
            )
        return ok & self._marker_ok(A)

    def _marker_ok(self, A: np.ndarray) -> np.ndarray:
        p = A[:, :3, 3]
        ok = np.ones(len(A), bool)
        if self.marker_in_volume is not None:
            ok &= np.asarray(self.marker_in_volume(p), bool)
        r = np.linalg.norm(p, axis=1)
        if self.marker_distance_mm is not None:
            ok &= (r >= self.marker_distance_mm[0]) & (r <= self.marker_distance_mm[1])
        if self.marker_normal_scope is not None:
            n = A[:, :3, :3] @ self.marker_normal_scope
            cos_a = np.einsum("ki,ki->k", n, -p) / np.maximum(r, 1e-9)
            ok &= cos_a >= math.cos(math.radians(self.max_marker_angle_deg))
        return ok


def pose_information(
    T_tracker_scope: ArrayLike,
    T_scope_cam: ArrayLike,
    T_tracker_grid: ArrayLike,
    *,
    tracker_noise: PoseNoise,
    p_grid: ArrayLike,
    camera: CameraModel,
    pixel_sigma_px: float,
) -> np.ndarray:
    """Each pose's contribution to the reduced Fisher information of ``(X, Y)`` (its nuisance eliminated).

    ``S_i = V_i - W_i^T U_i^-1 W_i`` of the hand-eye measurement model
    (:mod:`endolab.solvers.handeye_model`) at the given poses and parameters, with every pattern
    point observed (exact projections: the information depends on the geometry only). The sum over
    poses is :func:`~endolab.solvers.bounds.hand_eye_bound`'s ``information``.

    Parameters
    ----------
    T_tracker_scope : array_like, shape (N, 4, 4)
        Scope-marker poses (mm), N >= 1.
    T_scope_cam, T_tracker_grid : array_like, shape (4, 4)
        ``X`` and ``Y`` (true or estimated), mm.
    tracker_noise : PoseNoise
        Noise of the tracked poses (one 6 x 6 covariance shared by all poses).
    p_grid : array_like, shape (M, 3)
        Pattern points (mm), M >= 4.
    camera : CameraModel
    pixel_sigma_px : float
        Standard deviation of a corner coordinate (px, > 0).

    Returns
    -------
    numpy.ndarray, shape (N, 12, 12)
        In the perturbation coordinates ``(w_X rad, rho_X mm, w_Y rad, rho_Y mm)``.
    """
    A = check_poses(T_tracker_scope, "T_tracker_scope", n_min=1)
    X, Y = se3.check_T(T_scope_cam, "T_scope_cam"), se3.check_T(T_tracker_grid, "T_tracker_grid")
    _check_noise(tracker_noise, pixel_sigma_px)
    P = as_float_array(p_grid, "p_grid", (None, 3))
    C = se3.inv(X, check=False) @ se3.inv(A, check=False) @ Y
    p_cam = np.einsum("nij,mj->nmi", C[:, :3, :3], P) + C[:, None, :3, 3]
    uv = [project_points(p, camera, behind="nan", outside="nan") for p in p_cam]
    if not all(np.isfinite(u).all() for u in uv):
        raise InputError(
            "a pattern point falls behind the camera or outside its model at some pose; "
            "pass poses that see the whole pattern"
        )
    cam = CornerCamera(CornerObservations(P, uv, camera, pixel_sigma_px))
    prob = HandEyeProblem(A, tracker_noise.sqrt_information(len(A), A), None, None, cam)
    loc = np.zeros((len(A), 6))
    _, H, _ = cam.normal(C)
    Dg, Dl = chain_jacobians(prob, X, Y, loc, C)
    U = prob.info_l + np.swapaxes(Dl, 1, 2) @ H @ Dl
    W = np.swapaxes(Dl, 1, 2) @ H @ Dg
    V = np.swapaxes(Dg, 1, 2) @ H @ Dg
    S = V - np.swapaxes(W, 1, 2) @ np.linalg.solve(U, W)
    return 0.5 * (S + np.swapaxes(S, 1, 2))


def predicted_tip_error_mm(
    information: ArrayLike, T_scope_cam: ArrayLike, p_cam_tip: ArrayLike = (0, 0, 0)
) -> float:
    """Predicted RMS error (mm) of a tip point in the marker frame from a reduced information of ``(X, Y)``.

    Parameters
    ----------
    information : array_like, shape (12, 12)
        Reduced Fisher information of ``(w_X, rho_X, w_Y, rho_Y)`` (e.g. a sum of
        :func:`pose_information`).
    T_scope_cam : array_like, shape (4, 4)
        ``X`` at which the error is linearised (mm).
    p_cam_tip : array_like, shape (3,)
        The tip in the camera frame (mm); default the camera centre.

    Returns
    -------
    float
        ``sqrt(trace(J C_XX J^T))`` with ``J = [-R_X [p]x, I]``; ``inf`` if the information is
        singular (the design does not determine every parameter).
    """
    F = as_float_array(information, "information", (12, 12))
    X = se3.check_T(T_scope_cam, "T_scope_cam")
    p = as_float_array(p_cam_tip, "p_cam_tip", (3,))
    try:
        C = covariance_from_information(F)
    except DegenerateInputError:
        return math.inf
    J = np.hstack([-X[:3, :3] @ se3.hat(p), np.eye(3)])
    return float(math.sqrt(max(np.trace(J @ C[:6, :6] @ J.T), 0.0)))


@dataclass(frozen=True, eq=False)
class Guidance:
    """What to do next, and whether to stop.

    Attributes
    ----------
    predicted_tip_mm : float
        Predicted RMS tip error (mm) of the current design at the current estimate (inf if singular).
    reached : bool
        ``predicted_tip_mm <= tolerance_mm``: stop acquiring.
    best : Move or None
        The feasible move with the smallest predicted error after it (None if none is feasible).
    predicted_after_mm : float
        Predicted RMS tip error (mm) after ``best`` (inf if none is feasible).
    instruction : str
        ``best.instruction``, or what to do when stopping or when no move is feasible.
    moves : list of Move
        Every candidate.
    after_mm : numpy.ndarray, shape (K,)
        Predicted error after each candidate (mm; inf where infeasible or singular).
    feasible : numpy.ndarray of bool, shape (K,)
    tolerance_mm : float
    """

    predicted_tip_mm: float
    reached: bool
    best: Move | None
    predicted_after_mm: float
    instruction: str
    moves: list
    after_mm: np.ndarray
    feasible: np.ndarray
    tolerance_mm: float


def hand_eye_guidance(
    T_tracker_scope: ArrayLike,
    T_scope_cam: ArrayLike,
    T_tracker_grid: ArrayLike,
    *,
    tracker_noise: PoseNoise,
    workspace: Workspace,
    pixel_sigma_px: float,
    tolerance_mm: float,
    p_cam_tip: ArrayLike = (0.0, 0.0, 0.0),
    rotations_deg: ArrayLike = ROTATIONS_DEG,
    translations_mm: ArrayLike = TRANSLATIONS_MM,
    rolls_deg: ArrayLike | None = None,
) -> Guidance:
    """The next move of a hand-eye acquisition (AX = XB, static pattern, moving scope) and the stop rule.

    See the module docstring for the criterion, the candidates and the feasibility checks. The moves
    start from the **last** pose of ``T_tracker_scope``.

    Parameters
    ----------
    T_tracker_scope : array_like, shape (N, 4, 4)
        The measured scope-marker poses so far (mm), N >= 3.
    T_scope_cam, T_tracker_grid : array_like, shape (4, 4)
        The current estimate of ``X`` and ``Y`` (mm), e.g. from
        :func:`~endolab.solvers.handeye.solve_hand_eye`.
    tracker_noise : PoseNoise
        The tracker's pose noise model.
    workspace : Workspace
        The camera, the pattern and the admissible region.
    pixel_sigma_px : float
        Corner noise (px, > 0).
    tolerance_mm : float
        The predicted RMS tip error at which to stop (mm, > 0).
    p_cam_tip : array_like, shape (3,)
        The tip in the camera frame (mm).
    rotations_deg, translations_mm, rolls_deg : array_like of float
        Candidate magnitudes (:func:`candidate_moves`).

    Returns
    -------
    Guidance

    Raises
    ------
    InputError
        Fewer than 3 poses, a non-positive tolerance or pixel noise, or a noise model that is not a
        :class:`~endolab.solvers.handeye_model.PoseNoise` (which itself refuses zero noise).
    """
    A = check_poses(T_tracker_scope, "T_tracker_scope", n_min=1)
    if len(A) < 3:
        raise InputError(
            f"T_tracker_scope has {len(A)} poses; take at least 3 poses (rotated about two different axes) "
            "before asking for guidance"
        )
    if not isinstance(workspace, Workspace):
        raise InputError(f"workspace must be a Workspace; got {type(workspace).__name__}")
    tol = _check_tolerance(tolerance_mm)
    _check_noise(tracker_noise, pixel_sigma_px)
    X, Y = se3.check_T(T_scope_cam, "T_scope_cam"), se3.check_T(T_tracker_grid, "T_tracker_grid")
    info = partial(
        pose_information,
        tracker_noise=tracker_noise,
        p_grid=workspace.p_grid,
        camera=workspace.camera,
        pixel_sigma_px=pixel_sigma_px,
    )
    F_now = info(A, X, Y).sum(0)
    now = predicted_tip_error_mm(F_now, X, p_cam_tip)
    C_last = se3.inv(X, check=False) @ se3.inv(A[-1], check=False) @ Y
    depth = float(se3.transform_points(C_last, workspace.p_grid.mean(0)[None])[0, 2])
    moves = candidate_moves(
        max(depth, 1.0), rotations_deg=rotations_deg, translations_mm=translations_mm, rolls_deg=rolls_deg
    )
    A_new = A[-1] @ X @ np.array([m.T_cam_camnew for m in moves]) @ se3.inv(X, check=False)
    feasible = workspace.admissible(A_new, X, Y)
    after = np.full(len(moves), math.inf)
    if feasible.any():
        S = info(A_new[feasible], X, Y)
        after[feasible] = [predicted_tip_error_mm(F_now + s, X, p_cam_tip) for s in S]
    reached = now <= tol
    best = None
    if feasible.any():
        i = _best(moves, after, feasible, F_now, S)
        best = moves[i]
    if reached:
        text = f"stop: the predicted tip error {now:.3g} mm is within the {tol:g} mm tolerance"
    elif best is None:
        text = "no candidate move keeps the pattern in view and the marker tracked; re-centre the pattern"
    else:
        text = best.instruction
    best_after = float(after[moves.index(best)]) if best is not None else math.inf
    return Guidance(now, reached, best, best_after, text, moves, after, feasible, tol)


def _best(moves: list, after: np.ndarray, feasible: np.ndarray, F_now: np.ndarray, S: np.ndarray) -> int:
    """Index of the best feasible move: the smallest predicted error (ties: the smaller move); if every
    candidate leaves the design singular, the one whose information's weakest direction is strongest."""
    if np.isfinite(after).any():
        return int(np.lexsort((np.abs([m.amount for m in moves]), after))[0])
    idx = np.flatnonzero(feasible)
    d = np.sqrt(np.maximum(np.abs(np.diag(F_now + S.mean(0))), 1e-300))
    weakest = [np.linalg.eigvalsh((F_now + s) / np.outer(d, d))[0] for s in S]
    return int(idx[int(np.argmax(weakest))])


def _check_tolerance(tolerance_mm: float) -> float:
    try:
        t = float(tolerance_mm)
    except (TypeError, ValueError):
        raise InputError(f"tolerance_mm must be a number of mm; got {tolerance_mm!r}") from None
    if not (math.isfinite(t) and t > 0):
        raise InputError(f"tolerance_mm must be a positive tip error in mm (e.g. 0.25); got {tolerance_mm!r}")
    return t


def _check_noise(tracker_noise: object, pixel_sigma_px: float) -> None:
    if not isinstance(tracker_noise, PoseNoise):
        raise InputError(
            "tracker_noise must be a PoseNoise(rot_sigma_rad, trans_sigma_mm) with both > 0 (or a positive "
            f"definite covariance); got {type(tracker_noise).__name__}"
        )
    try:
        s = float(pixel_sigma_px)
    except (TypeError, ValueError):
        raise InputError(f"pixel_sigma_px must be a number of px; got {pixel_sigma_px!r}") from None
    if not (math.isfinite(s) and s > 0):
        raise InputError(
            "pixel_sigma_px must be > 0 (a zero-noise camera makes the information infinite); "
            f"got {pixel_sigma_px!r}"
        )
