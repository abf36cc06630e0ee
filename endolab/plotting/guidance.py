"""Figures of a guided acquisition: predicted against achieved error, and the poses taken so far in 3-D.

- :func:`plot_error_history` -- the predicted and the achieved tip error against the poses taken, with the
  stopping tolerance.
- :func:`plot_poses_3d` -- the camera poses taken so far (centres, viewing axes, in order) and the pattern,
  in the tracker frame (matplotlib 3-D).

Everything here draws what it is given (tables and arrays computed by
:mod:`endolab.experiments.guided_acquisition`).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from .._validate import as_float_array, check_positive
from ..errors import InputError
from .style import OKABE_ITO

__all__ = ["plot_error_history", "plot_poses_3d"]


def _column(table, name: str) -> np.ndarray:
    try:
        values = table[name]
    except (KeyError, IndexError, TypeError) as exc:
        raise InputError(f"the steps table has no column {name!r}; pass steps_table(...)") from exc
    return np.asarray(values, dtype=float)


def plot_error_history(
    steps, *, tolerance_mm: float, ax=None, label: str | None = None, title: str | None = None
):
    """Predicted and achieved tip error (mm, log axis) against the number of poses, with the tolerance.

    Parameters
    ----------
    steps : pandas.DataFrame or mapping of columns
        ``n_poses``, ``predicted_tip_mm`` and ``achieved_tip_mm`` (NaN where not solved or not known:
        without a finite one the achieved line is left out), e.g.
        :func:`endolab.experiments.guided_acquisition.steps_table`.
    tolerance_mm : float
        The stopping tolerance, drawn as a horizontal line.
    ax : matplotlib.axes.Axes, optional
        Draw into this axes (call again with another ``label`` to overlay a second session).
    label : str, optional
        Prefix of the legend entries, e.g. ``"guided"``.
    title : str, optional

    Returns
    -------
    matplotlib.axes.Axes
    """
    tol = check_positive(tolerance_mm, "tolerance_mm")
    n = _column(steps, "n_poses")
    pred, ach = _column(steps, "predicted_tip_mm"), _column(steps, "achieved_tip_mm")
    if not (len(n) == len(pred) == len(ach)) or len(n) == 0:
        raise InputError("the steps table must have one or more rows of equal length")
    if ax is None:
        _, ax = plt.subplots(figsize=(6.0, 4.0))
    prefix = f"{label}: " if label else ""
    line = ax.plot(
        n,
        np.where(np.isfinite(pred), pred, np.nan),
        "-o",
        ms=4,
        label=f"{prefix}predicted (CRLB at the estimate)",
    )[0]
    ok = np.isfinite(ach)
    if ok.any():  # a live session without a truth has none
        ax.plot(
            n[ok],
            ach[ok],
            "--s",
            ms=4,
            color=line.get_color(),
            alpha=0.7,
            label=f"{prefix}achieved (against the truth)",
        )
    if not any(t.get_label() == "tolerance" for t in ax.get_lines()):
        ax.axhline(tol, color=OKABE_ITO["vermillion"], lw=1.2, ls=":", label="tolerance")
    ax.set_yscale("log")
    ax.set_xlabel("poses taken")
    ax.set_ylabel("tip error (mm, RMS)")
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return ax


def plot_poses_3d(
    T_tracker_cam,
    pattern_points_tracker,
    *,
    view_mm: float = 100.0,
    ax=None,
    title: str | None = None,
):
    """The camera poses taken so far and the pattern, in the tracker frame (mm).

    Each pose is its camera centre (numbered in the order taken, the last one highlighted) and a segment
    of its viewing axis ``view_mm`` long; the pattern's points are drawn as dots.

    Parameters
    ----------
    T_tracker_cam : array_like, shape (N, 4, 4)
        Camera poses in the tracker frame (e.g. ``T_tracker_scope @ T_scope_cam``).
    pattern_points_tracker : array_like, shape (M, 3)
        The pattern's points in the tracker frame (mm).
    view_mm : float
        Length of the drawn viewing axes (mm).
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D, optional
    title : str, optional

    Returns
    -------
    mpl_toolkits.mplot3d.axes3d.Axes3D
    """
    T = as_float_array(T_tracker_cam, "T_tracker_cam", (None, 4, 4))
    P = as_float_array(pattern_points_tracker, "pattern_points_tracker", (None, 3))
    if len(T) == 0:
        raise InputError("T_tracker_cam must hold at least one pose")
    L = check_positive(view_mm, "view_mm")
    if ax is None:
        fig = plt.figure(figsize=(6.0, 5.0))
        ax = fig.add_subplot(projection="3d")
    c, z = T[:, :3, 3], T[:, :3, 2]
    ax.scatter(P[:, 0], P[:, 1], P[:, 2], s=4, color=OKABE_ITO["black"], label="pattern")
    for i, (ci, zi) in enumerate(zip(c, z, strict=True)):
        last = i == len(T) - 1
        colour = OKABE_ITO["vermillion"] if last else OKABE_ITO["blue"]
        e = ci + L * zi
        ax.plot([ci[0], e[0]], [ci[1], e[1]], [ci[2], e[2]], color=colour, lw=1.5 if last else 0.8)
        ax.text(ci[0], ci[1], ci[2], str(i + 1), fontsize=7, color=colour)
    ax.plot(c[:, 0], c[:, 1], c[:, 2], "o", ms=3, color=OKABE_ITO["blue"], label=f"camera centres ({len(T)})")
    pts = np.vstack([P, c])
    mid, half = pts.mean(0), 0.55 * np.ptp(pts, axis=0).max()
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.legend(fontsize=8, loc="upper left")
    if title:
        ax.set_title(title)
    return ax
