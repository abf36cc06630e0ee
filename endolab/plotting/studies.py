"""Figures of Monte-Carlo studies: the hand-eye design study of ``notebooks/40_design_study.ipynb``.

- :func:`plot_sweep` -- RMS errors of several solvers against one swept parameter, the Cramér-Rao
  bound for independent poses dashed beside them and, where the table has it, the ML solver's
  covariance under the shared systematic field (``sandwich_tip_mm``) dotted.
- :func:`plot_poses_spread` -- error against the number of poses, one line per rotation spread.
- :func:`plot_design_study` -- the four panels: poses, spread, distance, outlier rate.

Everything here draws tables computed by :mod:`endolab.experiments.design` (``design_summary``,
``design_panels``); nothing is computed.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import matplotlib.ticker as mticker
import numpy as np

from ..errors import InputError
from .style import CYCLE as _CYCLE

__all__ = ["plot_sweep", "plot_poses_spread", "plot_design_study"]

_LABELS = {
    "n_poses": "number of poses",
    "spread_deg": "rotation spread (deg)",
    "distance_mm": "marker distance from the tracker (mm)",
    "outlier_rate": "glitched poses (fraction)",
}
_SOLVER_LABELS = {"closed": "closed form (Kronecker)", "ml": "maximum likelihood", "robust": "robust ML"}
# robust ML equals ML on clean data: a different marker and dash keep both visible
_SOLVER_STYLE = {"closed": ("o", "-"), "ml": ("o", "-"), "robust": ("s", "-.")}


def _plain_ticks(axis) -> None:
    """Plain numbers (0.2, 0.5, 1) on a log axis instead of powers of ten."""
    axis.set_major_formatter(mticker.FormatStrFormatter("%g"))
    axis.set_minor_formatter(mticker.FormatStrFormatter("%g"))


def _need(table, cols) -> None:
    missing = [c for c in cols if c not in table.columns]
    if missing:
        raise InputError(f"table lacks the columns {missing}; pass a table from endolab.experiments.design")


def plot_sweep(
    table, x: str, *, solvers=("closed", "ml", "robust"), error="tip", target=None, ax=None, title=None
):
    """RMS error of each solver against ``x``, with the CRLB dashed.

    Parameters
    ----------
    table : pandas.DataFrame
        One row per value of ``x``: ``tip_rmse_mm_<solver>`` (or ``rot_rmse_deg_<solver>``) and
        ``crlb_tip_mm`` (or ``crlb_rot_deg``); optionally ``sandwich_tip_mm`` (``sandwich_rot_deg``).
    x : str
        The swept column.
    solvers : sequence of str
    error : {"tip", "rot"}
        Tip position error (mm) or rotation error (deg).
    target : float, optional
        A horizontal line at the user's target.
    ax : matplotlib.axes.Axes, optional
    title : str, optional

    Returns
    -------
    matplotlib.axes.Axes
    """
    col, bound, unit = (
        ("tip_rmse_mm", "crlb_tip_mm", "mm") if error == "tip" else ("rot_rmse_deg", "crlb_rot_deg", "deg")
    )
    _need(table, [x, bound, *(f"{col}_{s}" for s in solvers)])
    ax = ax or plt.subplots()[1]
    xs = np.asarray(table[x], float)
    for k, s in enumerate(solvers):
        marker, ls = _SOLVER_STYLE.get(s, ("o", "-"))
        ax.plot(
            xs,
            table[f"{col}_{s}"],
            marker=marker,
            ls=ls,
            mfc="none" if marker == "s" else None,
            color=_CYCLE[k % len(_CYCLE)],
            label=_SOLVER_LABELS.get(s, s),
        )
    ax.plot(xs, table[bound], ls="--", color="0.3", label="Cramér-Rao bound")
    shared = bound.replace("crlb", "sandwich")
    if shared in table.columns:
        ax.plot(xs, table[shared], ls=":", color="0.3", label="ML with the shared systematic error")
    if target is not None:
        ax.axhline(target, color=_CYCLE[3], ls=":", lw=1, label=f"target {target:g} {unit}")
    ax.set_yscale("log")
    _plain_ticks(ax.yaxis)
    ax.set_xlabel(_LABELS.get(x, x))
    ax.set_ylabel(f"RMS {'tip' if error == 'tip' else 'rotation'} error ({unit})")
    if title:
        ax.set_title(title)
    ax.legend(fontsize="small")
    return ax


def plot_poses_spread(table, *, solver="ml", target=None, ax=None, title=None):
    """RMS tip error of ``solver`` against the number of poses, one line per rotation spread.

    The bound of each spread (independent poses) is dashed in the same colour, the ML solver's
    covariance with the shared systematic error (``sandwich_tip_mm``, where given) dotted.
    """
    col = f"tip_rmse_mm_{solver}"
    _need(table, ["n_poses", "spread_deg", col, "crlb_tip_mm"])
    ax = ax or plt.subplots()[1]
    for k, (spread, g) in enumerate(table.groupby("spread_deg", sort=True)):
        c = _CYCLE[k % len(_CYCLE)]
        g = g.sort_values("n_poses")
        ax.plot(g.n_poses, g[col], marker="o", color=c, label=f"spread {spread:g} deg")
        ax.plot(g.n_poses, g.crlb_tip_mm, ls="--", color=c, lw=1)
        if "sandwich_tip_mm" in g.columns:
            ax.plot(g.n_poses, g.sandwich_tip_mm, ls=":", color=c, lw=1.2)
    if target is not None:
        ax.axhline(target, color="0.2", ls=":", lw=1, label=f"target {target:g} mm")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(sorted(set(np.asarray(table.n_poses, int).tolist())))
    ax.xaxis.set_major_formatter(mticker.FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(mticker.NullFormatter())
    _plain_ticks(ax.yaxis)
    ax.set_xlabel(_LABELS["n_poses"])
    ax.set_ylabel("RMS tip error (mm)")
    ax.set_title(title or f"{_SOLVER_LABELS.get(solver, solver)} (dashed: bound; dotted: shared error)")
    ax.legend(fontsize="small")
    return ax


def plot_design_study(panels: dict, *, target=None, solver="ml", solvers=("closed", "ml", "robust")):
    """The design study in four panels (from :func:`endolab.experiments.design.design_panels`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    missing = [k for k in ("poses", "spread", "distance", "outliers") if k not in panels]
    if missing:
        raise InputError(f"panels lacks {missing}; pass endolab.experiments.design.design_panels(summary)")
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    plot_poses_spread(
        panels["poses"], solver=solver, target=target, ax=axes[0, 0], title="(a) poses and spread"
    )
    sweeps = (
        ("spread", "spread_deg", axes[0, 1], "(b) rotation spread"),
        ("distance", "distance_mm", axes[1, 0], "(c) distance from the tracker"),
        ("outliers", "outlier_rate", axes[1, 1], "(d) glitched poses"),
    )
    for panel, column, ax, title in sweeps:
        plot_sweep(panels[panel], column, solvers=solvers, target=target, ax=ax, title=title)
    return fig
