"""Figures of the simulator: tracker error maps, lever-arm growth, EM distortion, oblique-scope views.

Draws only what it is given (DESIGN section 2): the maps and sweeps come from
:mod:`endolab.sim.error_maps`, the images from :mod:`endolab.sim.render`.
"""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np

from .._validate import as_float_array
from ..errors import InputError
from .images import plot_image
from .style import OKABE_ITO

__all__ = [
    "plot_error_map",
    "plot_error_maps",
    "plot_lever_arm",
    "plot_head_angle_images",
    "plot_sampling_precision",
]


def _axes(ax, size=(6.0, 4.5)):
    if ax is None:
        _, ax = plt.subplots(figsize=size, layout="constrained")
    return ax


def plot_error_map(
    error_map,
    field: str,
    *,
    ax=None,
    title: str | None = None,
    cmap: str = "viridis",
    vmax: float | None = None,
    log: bool = False,
):
    """One field of an :class:`~endolab.sim.error_maps.ErrorMap` as an image with a colour bar.

    Parameters
    ----------
    error_map : ErrorMap
    field : str
        A key of ``error_map.fields`` (its unit is in its name).
    ax : matplotlib.axes.Axes, optional
    title : str, optional
    cmap : str
    vmax : float, optional
        Upper end of the colour scale.
    log : bool
        Logarithmic colour scale.

    Returns
    -------
    matplotlib.axes.Axes
    """
    from matplotlib.colors import LogNorm

    if field not in error_map.fields:
        raise InputError(f"field must be one of {sorted(error_map.fields)}; got {field!r}")
    ax = _axes(ax)
    a, b = error_map.a_mm, error_map.b_mm
    data = error_map.fields[field]
    norm = LogNorm(vmin=max(np.nanmin(data), 1e-3), vmax=vmax or np.nanmax(data)) if log else None
    down = error_map.b_label.startswith("depth")  # depth grows downwards, away from the device
    extent = (a[0], a[-1], b[-1], b[0]) if down else (a[0], a[-1], b[0], b[-1])
    im = ax.imshow(
        data,
        origin="upper" if down else "lower",
        extent=extent,
        cmap=cmap,
        vmax=None if log else vmax,
        norm=norm,
        aspect="equal",
        interpolation="nearest",
    )
    ax.figure.colorbar(im, ax=ax, label=field.replace("_", " "), shrink=0.85)
    for label, (x, y) in error_map.objects:
        ax.plot(x, y, "x", color=OKABE_ITO["vermillion"], ms=8, mew=2)
        ax.annotate(label, (x, y), xytext=(5, 5), textcoords="offset points", color="white", fontsize=8)
    ax.set_xlabel(error_map.a_label)
    ax.set_ylabel(error_map.b_label)
    ax.grid(False)
    ax.set_title(title or f"{error_map.title}\n{field}")
    return ax


def plot_error_maps(
    error_map, fields, *, titles=None, vmax=None, log: bool = False, ncols: int | None = None
):
    """Several fields of one map side by side (shared colour scale if ``vmax`` is given).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fields = list(fields)
    ncols = ncols or len(fields)
    nrows = math.ceil(len(fields) / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(4.6 * ncols, 3.9 * nrows), layout="constrained", squeeze=False
    )
    for i, (f, ax) in enumerate(zip(fields, axes.ravel(), strict=False)):
        plot_error_map(error_map, f, ax=ax, title=None if titles is None else titles[i], vmax=vmax, log=log)
    for ax in axes.ravel()[len(fields) :]:
        ax.set_visible(False)
    return fig


def plot_lever_arm(sweep, *, ax=None, title: str | None = None):
    """Target error against lever arm: Monte Carlo (three models) and Fitzpatrick's formula.

    Parameters
    ----------
    sweep : LeverArmSweep

    Returns
    -------
    matplotlib.axes.Axes
    """
    ax = _axes(ax)
    x = sweep.lever_mm
    ax.plot(x, sweep.fitzpatrick_rms_mm, "-", color=OKABE_ITO["black"], label="Fitzpatrick 1998, Eq. 46")
    ax.plot(
        x,
        sweep.mc_isotropic_rms_mm,
        "o",
        mfc="none",
        color=OKABE_ITO["black"],
        label="MC, isotropic jitter (the formula's assumption)",
    )
    ax.plot(
        x,
        sweep.mc_jitter_rms_mm,
        "s-",
        color=OKABE_ITO["blue"],
        label="MC, tracker jitter (depth 3x lateral)",
    )
    ax.plot(
        x, sweep.mc_total_rms_mm, "^-", color=OKABE_ITO["vermillion"], label="MC, jitter + systematic field"
    )
    ax.set_xlabel("lever arm: target distance from the marker centroid (mm)")
    ax.set_ylabel("RMS target error (mm)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title(
        title or f"tip error vs lever arm (FLE {sweep.fle_rms_mm:.3f} mm RMS, {sweep.n_samples} samples)"
    )
    return ax


def plot_head_angle_images(
    images, theta_deg, centre_px, *, principal_points_px=None, ncols: int = 2, title: str | None = None
):
    """Oblique-scope images at several head angles with the rotation centre ``O_IMG`` marked.

    Parameters
    ----------
    images : sequence of numpy.ndarray, shape (H, W)
    theta_deg : sequence of float
        Head angle of each image (deg).
    centre_px : array_like, shape (2,)
        ``O_IMG`` (px), the fixed point of the image rotation.
    principal_points_px : array_like, shape (N, 2), optional
        Where the optical axis is imaged in each image (it circles about ``O_IMG`` if the axis is tilted).
    ncols : int
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    images = list(images)
    theta = list(theta_deg)
    if len(images) != len(theta) or not images:
        raise InputError(f"need one theta_deg per image; got {len(images)} images, {len(theta)} angles")
    o = as_float_array(centre_px, "centre_px", (2,))
    pp = (
        None
        if principal_points_px is None
        else as_float_array(principal_points_px, "principal_points_px", (len(images), 2))
    )
    nrows = math.ceil(len(images) / ncols)
    h, w = images[0].shape[:2]
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(5.2 * ncols, 5.2 * nrows * h / w + 0.4), layout="constrained", squeeze=False
    )
    for i, ax in enumerate(axes.ravel()):
        if i >= len(images):
            ax.set_visible(False)
            continue
        plot_image(images[i], ax=ax, title=f"head angle {theta[i]:g} deg")
        ax.plot(*o, "+", color=OKABE_ITO["orange"], ms=14, mew=2, label="rotation centre O_IMG")
        if pp is not None:
            ax.plot(*pp[i], "x", color=OKABE_ITO["sky_blue"], ms=9, mew=2, label="principal point C(theta)")
        if i == 0:
            ax.legend(loc="lower right", fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def plot_sampling_precision(images, precision, *, box, title: str | None = None):
    """The same detail of one view rendered in each sampling mode, and each mode's corner error.

    Parameters
    ----------
    images : dict
        Sampling mode (``supersample`` value) -> image (H, W) of the same view
        (:func:`endolab.sim.fidelity.corner_errors`'s ``image``).
    precision : pandas.DataFrame
        :func:`endolab.sim.fidelity.sampling_precision`'s table (``supersample``, ``rms_px``, ``p99_px``,
        ``bias_px``).
    box : tuple of int
        ``(u0, v0, width, height)`` px of the detail to show.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not images:
        raise InputError("images must map at least one sampling mode to an image")
    u0, v0, bw, bh = (int(v) for v in box)
    h, w = np.asarray(next(iter(images.values()))).shape[:2]
    if bw <= 0 or bh <= 0 or u0 < 0 or v0 < 0 or u0 + bw > w or v0 + bh > h:
        raise InputError(
            f"box must be (u0, v0, width, height) with positive size inside the {w} x {h} image; got {box}"
        )
    n = len(images)
    fig, axes = plt.subplots(1, n + 1, figsize=(2.6 * n + 4.0, 3.2), layout="constrained", squeeze=False)
    for ax, (mode, img) in zip(axes[0], images.items(), strict=False):
        ax.imshow(
            np.asarray(img)[v0 : v0 + bh, u0 : u0 + bw],
            cmap="gray",
            vmin=0,
            vmax=255,
            extent=(u0 - 0.5, u0 + bw - 0.5, v0 + bh - 0.5, v0 - 0.5),
            interpolation="nearest",
        )
        ax.set_title(f"supersample={mode!s}", fontsize=9)
        ax.set_xlabel("u [px]")
        ax.grid(False)
    axes[0][0].set_ylabel("v [px]")
    ax = axes[0][n]
    labels = [str(v) for v in precision["supersample"]]
    x = np.arange(len(labels))
    ax.bar(x - 0.2, precision["rms_px"], 0.4, label="rms", color=OKABE_ITO["blue"])
    ax.bar(x + 0.2, precision["p99_px"], 0.4, label="99th percentile", color=OKABE_ITO["orange"])
    ax.plot(x, precision["bias_px"], "k_", ms=14, mew=2, label="bias (largest axis)")
    ax.set_xticks(x, labels)
    ax.set_xlabel("supersample")
    ax.set_ylabel("corner error [px]")
    ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return fig
