"""How faithfully rendered images give back their geometry: each sampling mode against the truth.

:func:`sampling_precision` renders a pattern without noise at given poses, once per sampling mode of
:func:`endolab.sim.render.render_pattern` (``supersample`` 3, 2, ``"trilinear"``, ``"mip"``), detects it
with :mod:`endolab.patterns`, and compares the corners with the true projections and the PnP pose with
the true pose. It is what ``python -m benchmarks render_precision`` reports beside the renderer's
speeds, and what ``notebooks/01_simulator.ipynb`` shows: the faster modes pay in corner scatter, not in
bias.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .. import metrics
from ..camera import CameraModel, project_grid
from ..errors import InputError
from ..solvers.pnp import solve_pnp
from . import render

SAMPLINGS = (3, 2, "trilinear", "mip")
"""The renderer's sampling modes, slowest (and most faithful) first."""

__all__ = ["SAMPLINGS", "corner_errors", "sampling_precision"]


def corner_errors(pattern, camera: CameraModel, T_cam_grid, *, supersample=3) -> dict:
    """Render ``pattern`` without noise, detect it, and compare with the truth.

    Parameters
    ----------
    pattern : endolab pattern
        Anything :func:`~endolab.sim.render.render_pattern` renders and that has ``detect``.
    camera : CameraModel
    T_cam_grid : array_like, shape (4, 4)
        True pose, ``p_cam = T_cam_grid @ p_grid`` (mm).
    supersample : int or str
        The sampling mode (:data:`SAMPLINGS`).

    Returns
    -------
    dict
        ``image`` (H, W) uint8, ``uv`` (N, 2) detected corners (px), ``error_px`` (N, 2) detected minus
        true projection, ``trans_err_mm`` and ``rot_err_deg`` of the PnP pose against ``T_cam_grid``.

    Raises
    ------
    DetectionError
        The pattern is not found in the render (a pose that does not show it).
    """
    image = render.render_pattern(pattern, camera, T_cam_grid, supersample=supersample)
    det = pattern.detect(image)
    pose = solve_pnp(det.object_points, det.image_points, camera)
    return {
        "image": image,
        "uv": det.image_points,
        "error_px": det.image_points - project_grid(det.object_points, T_cam_grid, camera),
        "trans_err_mm": float(metrics.trans_err_mm(pose.T_cam_grid, T_cam_grid)),
        "rot_err_deg": float(metrics.rot_err_deg(pose.T_cam_grid, T_cam_grid)),
    }


def sampling_precision(pattern, views, samplings=SAMPLINGS) -> pd.DataFrame:
    """Corner and pose errors of noise-free renders, one row per sampling mode.

    Parameters
    ----------
    pattern : endolab pattern
    views : sequence of (CameraModel, array_like (4, 4))
        Cameras and true poses ``T_cam_grid`` to render.
    samplings : sequence of int or str
        Sampling modes to compare (default :data:`SAMPLINGS`).

    Returns
    -------
    pandas.DataFrame
        Columns ``supersample``, ``views``, ``corners`` (found in all views), ``bias_px`` (largest
        per-axis mean error), ``rms_px`` and ``p99_px`` (of the corner error's length),
        ``pnp_max_mm`` and ``pnp_max_deg`` (worst PnP error).
    """
    views = list(views)
    if not views:
        raise InputError("views must hold at least one (camera, T_cam_grid) pair")
    rows = []
    for ss in samplings:
        runs = [corner_errors(pattern, cam, T, supersample=ss) for cam, T in views]
        e = np.concatenate([r["error_px"] for r in runs])
        length = np.hypot(e[:, 0], e[:, 1])
        rows.append(
            {
                "supersample": str(ss),
                "views": len(runs),
                "corners": len(e),
                "bias_px": float(np.abs(e.mean(axis=0)).max()),
                "rms_px": float(np.sqrt(np.mean(length**2))),
                "p99_px": float(np.percentile(length, 99)),
                "pnp_max_mm": max(r["trans_err_mm"] for r in runs),
                "pnp_max_deg": max(r["rot_err_deg"] for r in runs),
            }
        )
    return pd.DataFrame(rows)
