"""Figures of the teaching notebook ``03_calibration_concepts``, and a headless-safe slider.

Everything here draws tables and arrays computed by :mod:`endolab.experiments.teaching`; nothing is
computed (DESIGN.md section 2).

- :func:`frame_chain_scene` -- the frames of hand-eye calibration in 3-D, for a few poses.
- :func:`plot_accuracy_vs_poses` -- RMS error against the number of poses, beside the bound.
- :func:`plot_spread` -- the rotation axes of one spread setting, and error against spread.
- :func:`plot_outlier_chi2` -- per-pose chi-square with and without the robust option.
- :func:`plot_camera_calibration` -- single-image against multi-image camera calibration.
- :func:`slider` -- ``ipywidgets.interact`` over precomputed choices; draws the default state once
  when not live (CI, FAST mode, no ipywidgets, no kernel).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch
from matplotlib.ticker import FormatStrFormatter, LogLocator, MaxNLocator, NullLocator

from .style import CYCLE as _CYCLE

__all__ = [
    "frame_chain_scene",
    "plot_accuracy_vs_poses",
    "plot_spread",
    "plot_outlier_chi2",
    "plot_camera_calibration",
    "slider",
]

_ML = "ML (corners)"


# ==================================================================================================
# 3-D frames


def frame_chain_scene(truth, *, poses=(0, 1, 2), window_size=(900, 600)):
    """The frame chain ``T_tracker_scope[i] @ T_scope_cam @ T_cam_grid[i] == T_tracker_grid`` in 3-D.

    Draws the static board (``grid``), and for each pose in ``poses`` the scope marker frame, the
    endoscope shaft to its camera, the camera frame, and a line from the camera to the board origin;
    lines towards the tracker (1.3 m away, off the picture) show ``T_tracker_scope``.

    Parameters
    ----------
    truth : endolab.experiments.teaching.HandEyeTruth
        Poses to draw (tracker frame = world).
    poses : sequence of int
        Which poses.
    window_size : (int, int)

    Returns
    -------
    endolab.plotting.scene.Scene
    """
    from .scene import Scene

    scene = Scene(window_size=window_size).add_board(
        truth.T_tracker_grid, size_mm=(45.0, 35.0), corner_grid_mm=(-5.0, -5.0), label="grid (static board)"
    )
    scene.add_frame(truth.T_tracker_grid, size_mm=15.0)
    for k, i in enumerate(poses):
        T_scope = truth.T_tracker_scope[i]
        T_cam = T_scope @ truth.T_scope_cam
        scene.add_frame(T_scope, f"scope {i}", size_mm=40.0)
        scene.add_endoscope(
            T_cam,
            length_mm=float(np.linalg.norm(truth.T_scope_cam[:3, 3])),
            diameter_mm=5.0,
            view_depth_mm=25.0,
        )
        scene.add_frame(T_cam, "cam" if k == 0 else None, size_mm=20.0)
        scene.add_lines(T_cam[None, :3, 3], truth.T_tracker_grid[None, :3, 3], width_px=1.5)
        towards = T_scope[:3, 3] * 0.85  # the tracker is at the origin
        scene.add_lines(T_scope[None, :3, 3], towards[None], color="#7f7f7f", width_px=1.0)
        if k == 0:  # name the transforms once, at the middle of what they span
            mid_shaft = 0.5 * (T_scope[:3, 3] + T_cam[:3, 3])
            mid_view = 0.5 * (T_cam[:3, 3] + truth.T_tracker_grid[:3, 3])
            scene.add_points(
                np.stack([T_scope[:3, 3] + 0.1 * (T_scope[:3, 3] - mid_shaft), mid_shaft, mid_view]),
                size_px=4.0,
                labels=("T_tracker_scope (to the tracker)", "T_scope_cam", "T_cam_grid"),
            )
    top = truth.T_tracker_scope[list(poses), :3, 3].mean(0)
    centre = 0.5 * (top + truth.T_tracker_grid[:3, 3])
    side = np.cross(top - truth.T_tracker_grid[:3, 3], [0.0, 0.0, 1.0]) + [1e-9, 0.0, 0.0]
    eye = centre + 5.0 * np.linalg.norm(top - centre) * (side / np.linalg.norm(side) + [0.0, 0.0, 0.15])
    return scene.look_at(eye, centre, view_up=[0.0, 0.0, 1.0])


# ==================================================================================================
# accuracy


def _estimators(table) -> list[str]:
    names = list(dict.fromkeys(table["estimator"]))
    return [n for n in names if n != _ML] + ([_ML] if _ML in names else [])


def plot_accuracy_vs_poses(table, *, title="accuracy against the number of poses"):
    """RMS rotation and translation error of ``T_scope_cam`` against N, with the Cramér-Rao bound.

    Parameters
    ----------
    table : pandas.DataFrame
        From :func:`endolab.experiments.teaching.accuracy_vs_poses`.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    first = table[table["estimator"] == table["estimator"].iloc[0]]
    for ax, col, bound, unit in zip(
        axes, ("rot_rmse_deg", "trans_rmse_mm"), ("crlb_rot_deg", "crlb_trans_mm"), ("deg", "mm"), strict=True
    ):
        for k, name in enumerate(_estimators(table)):
            rows = table[table["estimator"] == name]
            ml = name == _ML
            ax.plot(
                rows["n_poses"],
                rows[col],
                marker="o",
                ms=4,
                lw=2.0 if ml else 1.0,
                color=_CYCLE[k % len(_CYCLE)],
                label=name,
            )
        ax.plot(first["n_poses"], first[bound], "k--", lw=1.2, label="Cramér-Rao bound")
        _log_axes(ax, first["n_poses"])
        ax.set_xlabel("number of poses N")
        ax.set_ylabel(f"RMS error of T_scope_cam ({unit})")
    axes[0].set_title("rotation")
    axes[1].set_title("translation")
    axes[1].legend(fontsize="small")
    fig.suptitle(title)
    return fig


def plot_spread(sweep, axis_spread_deg: float, *, title=None):
    """One spread setting: its rotation axes (left) and error against spread (right).

    Parameters
    ----------
    sweep : endolab.experiments.teaching.SpreadSweep
    axis_spread_deg : float
        The setting to show (a key of ``sweep.axes_grid``).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    s = float(axis_spread_deg)
    fig, (ax0, ax1) = plt.subplots(
        1, 2, figsize=(10, 4.2), constrained_layout=True, gridspec_kw={"width_ratios": (1, 1.5)}
    )
    _draw_axes(ax0, sweep.axes_grid[s], sweep.angles_deg[s])
    table = sweep.table
    for k, name in enumerate(_estimators(table)):
        rows = table[table["estimator"] == name]
        ax1.plot(
            rows["axis_spread_deg"],
            rows["rot_rmse_deg"],
            marker="o",
            ms=4,
            color=_CYCLE[k],
            lw=2.0 if name == _ML else 1.0,
            label=name,
        )
    rows = table[table["estimator"] == _ML]
    ax1.plot(
        rows["axis_spread_deg"],
        rows.get("crlb_rot_deg", np.nan * rows["axis_spread_deg"]),
        "k--",
        lw=1.2,
        label="Cramér-Rao bound",
    )
    refused = rows[~np.isfinite(rows["rot_rmse_deg"].astype(float))]
    for x in refused["axis_spread_deg"]:
        ax1.axvspan(x - 1.0, x + 1.0, color="0.85")
    if len(refused):
        ax1.plot([], [], "s", color="0.85", label="refused: DegenerateInputError")
    ax1.axvline(s, color="0.3", ls=":", lw=1.5)
    _log_axes(ax1)
    ax1.set_xlabel("axis spread setting (deg)")
    ax1.set_ylabel("RMS rotation error of T_scope_cam (deg)")
    ax1.legend(fontsize="small")
    chosen = rows[rows["axis_spread_deg"] == s]
    measured = float(chosen["measured_spread_deg"].iloc[0]) if len(chosen) else np.nan
    fig.suptitle(title or f"axis spread setting {s:g} deg (measured spread {measured:.1f} deg)")
    return fig


def _log_axes(ax, x_ticks=None) -> None:
    """Log y (and, with ``x_ticks``, log x at those ticks) with plain-number labels at 1-2-5 steps."""
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FormatStrFormatter("%.3g"))
    ax.yaxis.set_minor_locator(NullLocator())
    if x_ticks is not None:
        ax.set_xscale("log")
        ax.set_xticks(list(x_ticks), [str(v) for v in x_ticks])
        ax.xaxis.set_minor_locator(NullLocator())


def _draw_axes(ax, axes_grid: np.ndarray, angles_deg: np.ndarray) -> None:
    """Rotation vectors (axis x turn) of the poses in the board plane, deg."""
    v = axes_grid[:, :2] * np.asarray(angles_deg)[:, None]
    ax.quiver(
        np.zeros(len(v)),
        np.zeros(len(v)),
        v[:, 0],
        v[:, 1],
        angles="xy",
        scale_units="xy",
        scale=1,
        color=_CYCLE[0],
        width=0.008,
    )
    lim = max(float(np.abs(v).max()) * 1.15, 1.0)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.8", lw=0.8)
    ax.axvline(0, color="0.8", lw=0.8)
    ax.set_xlabel("turn about board x (deg)")
    ax.set_ylabel("turn about board y (deg)")
    ax.set_title("rotation of each pose (axis x angle)")


# ==================================================================================================
# outliers and camera calibration


def plot_outlier_chi2(study, *, title="per-pose consistency with and without the robust option"):
    """Per-pose chi-square at the ML and robust-ML estimates, the flagging threshold, the true outliers.

    Parameters
    ----------
    study : endolab.experiments.teaching.OutlierStudy
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    names = list(study.chi2)
    fig, axes = plt.subplots(
        1, len(names), figsize=(5 * len(names), 3.8), sharey=True, constrained_layout=True
    )
    axes = np.atleast_1d(axes)
    idx = np.arange(len(study.outliers))
    for k, (ax, name) in enumerate(zip(axes, names, strict=True)):
        c = np.asarray(study.chi2[name], float)
        ax.bar(idx, c, color=np.where(study.outliers, "#D55E00", _CYCLE[k % len(_CYCLE)]))
        ax.step(
            np.r_[idx - 0.5, idx[-1] + 0.5],
            np.r_[study.threshold, study.threshold[-1]],
            where="post",
            color="k",
            ls="--",
            lw=1,
            label="flag threshold (chi-square 99.9 %)",
        )
        ax.set_yscale("log")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("pose")
        ax.set_title(name)
    axes[0].set_ylabel("chi-square of the pose")
    handles = [*axes[0].get_legend_handles_labels()[0], Patch(color="#D55E00", label="glitched pose (truth)")]
    axes[0].legend(handles=handles, fontsize="small")
    fig.suptitle(title)
    return fig


def plot_camera_calibration(table, *, title="one image (SIC) against many (Zhang)"):
    """Median focal-length and principal-point errors against the number of views.

    Parameters
    ----------
    table : pandas.DataFrame
        From :func:`endolab.experiments.teaching.camera_calibration_study`.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    zhang = table[table["method"] == "Zhang"]
    sic = table[table["method"] != "Zhang"]
    for ax, col, label in zip(
        axes,
        ("focal_err_pct_median", "pp_err_px_median"),
        ("focal length error (%)", "principal point error (px)"),
        strict=True,
    ):
        ax.plot(zhang["views"], zhang[col], marker="o", color=_CYCLE[0], label="Zhang (multi-image), median")
        ax.plot(
            sic["views"],
            sic[col],
            marker="*",
            ms=14,
            ls="none",
            color=_CYCLE[1],
            label="SIC (one image), median",
        )
        if col == "pp_err_px_median":
            ax.plot(
                zhang["views"],
                zhang["pp_err_px_p90"],
                ls=":",
                color=_CYCLE[0],
                label="Zhang, 90th percentile",
            )
            ax.plot(
                sic["views"],
                sic["pp_err_px_p90"],
                marker="x",
                ls="none",
                color=_CYCLE[1],
                label="SIC, 90th percentile",
            )
        ax.set_xscale("log")
        ax.set_xticks(list(table["views"]), [str(v) for v in table["views"]])
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xlabel("views used")
        ax.set_ylabel(label)
    axes[1].legend(fontsize="small")
    fig.suptitle(title)
    return fig


# ==================================================================================================
# sliders


def slider(draw, *args, live: bool = True, defaults=None, **choices):
    """Call ``draw(*args, **{name: value})`` under ``ipywidgets.interact``, one slider per choice.

    Each choice is a sequence of the values the slider steps through (results computed beforehand,
    so moving a slider only redraws). When ``live`` is False, or ipywidgets is missing, or no
    Jupyter kernel is running (a script, the test suite), the default state is drawn once instead.

    Parameters
    ----------
    draw : callable
        A plotting function returning a matplotlib Figure.
    *args
        Passed to ``draw`` before the slider values.
    live : bool
        Show sliders (in a kernel, with ipywidgets installed).
    defaults : dict, optional
        Starting value per choice (default: the first value of each).
    **choices : sequence
        Slider name -> the values it offers.

    Returns
    -------
    matplotlib.figure.Figure
        The figure of the default state (for :func:`~endolab.plotting.save_figure`); when the
        sliders are shown it is closed, so that only the widget's figure appears.
    """
    start = {k: (defaults or {}).get(k, list(v)[0]) for k, v in choices.items()}
    fig = draw(*args, **start)
    widgets = _ipywidgets() if live else None
    if widgets is None:
        return fig
    plt.close(fig)  # the widget draws its own; this copy is kept for save_figure, not shown

    def redraw(**values):
        draw(*args, **values)
        plt.show()

    sliders = {
        k: widgets.SelectionSlider(options=list(v), value=start[k], description=k, continuous_update=False)
        for k, v in choices.items()
    }
    widgets.interact(redraw, **sliders)
    return fig


def _ipywidgets():
    """The ipywidgets module inside a running Jupyter kernel, else None."""
    try:
        import ipywidgets
        from IPython import get_ipython
    except ImportError:
        return None
    shell = get_ipython()
    return ipywidgets if shell is not None and hasattr(shell, "kernel") else None
