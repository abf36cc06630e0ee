"""The corners of a view: projected with noise, or rendered and detected; the camera calibration
from them (:func:`calibrate_intrinsics`) and the corner noise it implies (:func:`pixel_sigma_from`).
"""

from __future__ import annotations

import math

import numpy as np

from ... import se3
from ...camera import CameraModel, project_points
from ...errors import DegenerateInputError, DetectionError, InputError
from ...sim.render import render_pattern
from ...solvers import CornerObservations, calibrate_camera
from .params import CORNER_MODES, Params, _board, _true_camera, relative_views

# --------------------------------------------------------------------------------------------------
# corners: projected with noise, or rendered and detected


def _render_view(params: Params, T_cam_grid: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The 720 x 576 image (uint8) of the board at ``T_cam_grid`` through the true camera."""
    return render_pattern(
        _board(params),
        _true_camera(),
        T_cam_grid,
        preset="paper001",
        conditions=params.render_conditions,
        fov_circle=None,
        rng=rng,
    )


_MIN_CORNERS = 12  # fewest corners of a usable view (the detector's own default minimum)


def _detect(params: Params, image: np.ndarray) -> np.ndarray | None:
    """The corners (K, 2) px in ``points_grid`` order, NaN where one was not found; None if fewer than 12
    were found or they could not be labelled absolutely.

    OpenCV's ``findChessboardCornersSB`` seeds the detector first (on this small board endolab's faster
    saddle seed often grows to only 16-19 of the 20 corners), the saddle seed second; the detection
    with more corners is kept.
    """
    board = _board(params)
    best = None
    for seed in ("sb", "saddle"):
        try:
            det = board.detect(image, seed=seed)
        except DetectionError:
            continue
        if det.absolute_ids and (best is None or det.n_corners > best.n_corners):
            best = det
        if best is not None and best.n_corners == board.n_points:
            break
    if best is None or best.n_corners < _MIN_CORNERS:
        return None
    uv = np.full((board.n_points, 2), np.nan)
    uv[best.ids] = best.image_points
    return uv


def _usable(uv: np.ndarray) -> np.ndarray:
    """Views (N,) with at least 12 corners found, of corners (N, K, 2) (NaN: not found)."""
    return np.isfinite(uv).all(-1).sum(-1) >= _MIN_CORNERS


def _corner_observations(params: Params, uv: np.ndarray, camera: CameraModel, sigma_px: float):
    """:class:`~endolab.solvers.CornerObservations` of the corners found in each view."""
    P = _board(params).points_grid
    found = np.isfinite(uv).all(-1)
    return CornerObservations(
        [P[f] for f in found], [u[f] for u, f in zip(uv, found, strict=True)], camera, float(sigma_px)
    )


def corner_views(params: Params, T_cam_grid_true, seeds, mode: str | None = None, *, progress=None):
    """Corners of views (``params.corners`` unless ``mode`` is given), with the truth they came from.

    Parameters
    ----------
    params : Params
    T_cam_grid_true : array_like, shape (N, 4, 4)
        True board poses in the camera at each exposure, mm.
    seeds : sequence of N sequences of int
        One seed per view for its noise (``numpy.random.default_rng(seed)``).
    mode : {"projected", "rendered"}, optional
    progress : tqdm-like callable, optional
        Wraps the loop over views (``tqdm.auto.tqdm``).

    Returns
    -------
    numpy.ndarray, shape (N, 20, 2)
        px; NaN for corners a rendered view's detection did not find (all 20 when it found fewer than
        12, or could not label them).
    """
    mode = params.corners if mode is None else mode
    if mode not in CORNER_MODES:
        raise InputError(f"mode must be one of {CORNER_MODES}; got {mode!r}")
    V = np.asarray(T_cam_grid_true, float)
    P = _board(params).points_grid
    out = np.full((len(V), len(P), 2), np.nan)
    it = range(len(V)) if progress is None else progress(range(len(V)))
    for i in it:
        rng = np.random.default_rng(list(seeds[i]))
        if mode == "projected":
            uv = project_points(se3.transform_points(V[i], P), _true_camera())
            out[i] = uv + rng.normal(0.0, params.corner_noise_px, uv.shape)
        else:
            uv = _detect(params, _render_view(params, V[i], rng))
            if uv is not None:
                out[i] = uv
    return out


def intrinsic_views(params: Params, rng: np.random.Generator | None = None, *, mode: str | None = None):
    """The ``n_intrinsic_views`` views of the camera calibration: true poses and their corners.

    Returns
    -------
    T_cam_grid : numpy.ndarray, shape (V, 4, 4)
        True poses, mm.
    uv : numpy.ndarray, shape (V, 20, 2)
        Corners (px), NaN where a rendered view's corner was not found.
    """
    rng = np.random.default_rng([params.seed, 7]) if rng is None else rng
    V = relative_views(params, rng, params.n_intrinsic_views)
    seeds = [(params.seed, 7, i) for i in range(len(V))]
    return V, corner_views(params, V, seeds, mode)


def _calibrate_from(params: Params, uv: np.ndarray):
    ok = _usable(uv)
    if ok.sum() < 3:
        raise DegenerateInputError(
            f"only {int(ok.sum())} of {len(uv)} calibration views were detected; need >= 3"
        )
    P = _board(params).points_grid
    found = np.isfinite(uv[ok]).all(-1)
    return calibrate_camera(
        [P[f] for f in found], [u[f] for u, f in zip(uv[ok], found, strict=True)], tuple(params.image_size)
    )


def calibrate_intrinsics(params: Params, rng: np.random.Generator | None = None):
    """Zhang on ``n_intrinsic_views`` views (paper 2.4), corners per ``params.corners``.

    Returns
    -------
    CameraCalibration
    """
    return _calibrate_from(params, intrinsic_views(params, rng)[1])


def pixel_sigma_from(calibration) -> float:
    """Per-coordinate corner noise (px) implied by a Zhang calibration's RMS, as a user would estimate it.

    ``rms_px`` is the RMS image distance over all points; per coordinate that is ``rms / sqrt(2)``,
    corrected for the degrees of freedom the calibration fitted (9 intrinsics and 6 per view).
    """
    n_obs = 2 * int(calibration.n_points)
    n_par = 4 + len(calibration.camera.dist) + 6 * len(calibration.T_cam_grid)
    if n_obs <= n_par:
        raise DegenerateInputError(f"the calibration has {n_obs} coordinates for {n_par} parameters")
    return float(calibration.rms_px / math.sqrt(2.0) * math.sqrt(n_obs / (n_obs - n_par)))
