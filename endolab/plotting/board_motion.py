"""Figures of paper 001 (moving the board, AX = BYC, against moving the endoscope).

Everything here draws tables computed by :mod:`endolab.experiments.board_motion`; nothing is computed
(DESIGN.md section 2).

- :func:`plot_fig6a` -- Fig. 6(a): Eq. 11 errors of the three methods in the three layouts, per trial.
- :func:`plot_acquisition_times` -- Fig. 6(b) style: time to acquire a trial's poses, and per pose.
- :func:`plot_error_vs_poses` -- the error of ``T_scope_cam`` against the number of poses, with the bound.
- :func:`plot_error_vs_distance` -- the same against the board's distance from the tracker.
- :func:`plot_solvers` -- the paper's solvers, the earlier set, endolab's closed forms and ML, per method.
- :func:`plot_mounting_sweep` -- each closed form's X rotation error and Eq. 11 against the marker's
  mounting angle (Tsai-Lenz's singular point at 180 deg).
- :func:`plot_corner_comparison` -- the same trials scored with rendered and with projected corners.
- :func:`plot_movement` -- Fig. 4's mechanism: how far each marker travels, the error envelope there.
- :func:`plot_capture` -- one recorded image with its detected corners.
- :func:`findings_markdown` -- the findings table as Markdown (for the notebook's last cell).
- :func:`reading_markdown` -- the generated reading of the t-tests as Markdown bullets.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ..errors import InputError
from .images import plot_image
from .style import CYCLE as _CYCLE

__all__ = [
    "plot_fig6a",
    "plot_acquisition_times",
    "plot_error_vs_poses",
    "plot_error_vs_distance",
    "plot_solvers",
    "plot_mounting_sweep",
    "plot_corner_comparison",
    "plot_movement",
    "plot_capture",
    "findings_markdown",
    "reading_markdown",
]

_METHODS = ("AX=XB", "AX=YB", "AX=BYC")
_SOLVER_LABEL = {
    "paper": "paper's solvers (Tsai-Lenz; Eq. 2-7, tracker pose left; Eq. 7-9)",
    "rxpi-li": "earlier set (Tsai at X = Rx(180°); Li, camera pose left; Eq. 7-9)",
    "endolab": "endolab closed forms",
    "ml": "maximum likelihood",
}
_SOLVER_SHORT = {"paper": "paper's solvers", "rxpi-li": "earlier set", "endolab": "endolab", "ml": "ML"}
_FORM_LABEL = {
    ("AX=XB", "tsai"): "AX=XB Tsai-Lenz",
    ("AX=XB", "opencv-tsai"): "AX=XB OpenCV's Tsai",
    ("AX=XB", "kronecker"): "AX=XB / AX=YB Kronecker (endolab)",
    ("AX=YB", "paper001"): "AX=YB Eq. 2-7, tracker pose left (paper)",
    ("AX=YB", "li"): "AX=YB Li, camera pose left (OpenCV)",
    ("AX=BYC", "paper001"): "AX=BYC Eq. 7-9 (paper)",
    ("AX=BYC", "rotation-first"): "AX=BYC rotation-first (endolab)",
}


def _need(table, columns, name: str) -> None:
    missing = [c for c in columns if c not in table]
    if missing:
        raise InputError(
            f"{name} lacks columns {missing}; pass the table endolab.experiments.board_motion made"
        )


def plot_fig6a(
    trials, *, solver: str = "paper", column: str = "eq11_px", log: bool | None = None, title=None
):
    """Fig. 6(a): one box per method and layout, every trial as a dot.

    Parameters
    ----------
    trials : pandas.DataFrame
        :func:`~endolab.experiments.board_motion.score_trials` rows (``layout``, ``method``, ``solver``,
        ``column``).
    solver : str
        Which solver set to draw.
    column : str
        ``"eq11_px"`` (Eq. 11, px) or an X error column.
    log : bool, optional
        Log axis; default when the values span more than a factor of 30.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _need(trials, ("layout", "method", "solver", column), "trials")
    d = trials[trials.solver == solver]
    if d.empty:
        raise InputError(f"trials has no rows of solver {solver!r}; it has {sorted(set(trials.solver))}")
    layouts = list(dict.fromkeys(d.layout))
    fig, ax = plt.subplots(figsize=(8.5, 4.2), constrained_layout=True)
    rng = np.random.default_rng(0)  # horizontal jitter of the dots only
    for k, method in enumerate(_METHODS):
        vals = [d[(d.layout == name) & (d.method == method)][column].dropna().to_numpy() for name in layouts]
        pos = np.arange(len(layouts)) * 4 + k
        ax.boxplot(
            vals,
            positions=pos,
            widths=0.7,
            showfliers=False,
            patch_artist=True,
            boxprops={"facecolor": "none", "edgecolor": _CYCLE[k]},
            medianprops={"color": _CYCLE[k]},
            whiskerprops={"color": _CYCLE[k]},
            capprops={"color": _CYCLE[k]},
        )
        for p, v in zip(pos, vals, strict=True):
            ax.plot(
                p + rng.uniform(-0.2, 0.2, len(v)),
                v,
                "o",
                ms=3,
                color=_CYCLE[k],
                alpha=0.7,
                label=method if p == pos[0] else None,
            )
    ax.set_xticks(np.arange(len(layouts)) * 4 + 1)
    ax.set_xticklabels(layouts)
    v = d[column].dropna()
    if log is None:
        log = len(v) > 0 and v.min() > 0 and v.max() / v.min() > 30
    if log:
        ax.set_yscale("log")
    ax.set_ylabel("Eq. 11 re-projection error (px)" if column == "eq11_px" else column)
    ax.legend(fontsize="small", ncol=3)
    n = int(d.groupby(["layout", "method"]).size().max())
    ax.set_title(title or f"Fig. 6(a): {n} trials per method and layout, {_SOLVER_LABEL.get(solver, solver)}")
    return fig


def plot_acquisition_times(times, pose_times=None, *, published=None, title=None):
    """Fig. 6(b) style: time to acquire one trial's poses, moving the endoscope (ME) or the board (MB).

    Parameters
    ----------
    times : pandas.DataFrame
        :func:`~endolab.experiments.board_motion.acquisition_time_table`.
    pose_times : pandas.DataFrame, optional
        :func:`~endolab.experiments.board_motion.pose_time_table`: adds a panel of the time per pose.
    published : (float, float), optional
        The paper's mean times (MB, ME) in s, drawn as reference lines (people, not our script).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _need(times, ("layout", "motion", "time_s"), "times")
    ncol = 1 if pose_times is None else 2
    fig, axes = plt.subplots(1, ncol, figsize=(5.2 * ncol, 3.8), constrained_layout=True, squeeze=False)
    ax = axes[0, 0]
    layouts = list(dict.fromkeys(times.layout))
    for k, (motion, label) in enumerate((("endoscope", "ME"), ("board", "MB"))):
        for i, name in enumerate(layouts):
            v = times[(times.layout == name) & (times.motion == motion)]["time_s"].to_numpy()
            x = i * 3 + k
            ax.bar(
                x,
                v.mean() if len(v) else np.nan,
                width=0.8,
                color=_CYCLE[k + 1],
                alpha=0.5,
                label=label if i == 0 else None,
            )
            ax.plot(np.full(len(v), x), v, "o", ms=3, color=_CYCLE[k + 1])
    if published is not None:
        for val, lab, c in (
            (published[0], "paper MB (people)", _CYCLE[2]),
            (published[1], "paper ME (people)", _CYCLE[1]),
        ):
            ax.axhline(val, color=c, ls="--", lw=1, label=lab)
    ax.set_xticks(np.arange(len(layouts)) * 3 + 0.5)
    ax.set_xticklabels(layouts)
    ax.set_ylabel("time to acquire a trial's poses (s)")
    top = max([times["time_s"].max()] + ([] if published is None else list(published)))
    ax.set_ylim(0, 1.35 * top)
    ax.legend(fontsize="small", ncol=2, loc="upper left")
    ax.set_title("per trial")
    if pose_times is not None:
        _need(pose_times, ("motion", "dt_s"), "pose_times")
        ax2 = axes[0, 1]
        data = [pose_times[pose_times.motion == m]["dt_s"].to_numpy() for m in ("endoscope", "board")]
        ax2.hist(data, bins=30, color=[_CYCLE[1], _CYCLE[2]], label=["ME", "MB"], alpha=0.7)
        ax2.set_xlabel("time per pose (s)")
        ax2.set_ylabel("poses")
        ax2.legend(fontsize="small")
        ax2.set_title("per pose (host timestamps)")
    fig.suptitle(title or "Fig. 6(b) style: acquisition times of the simulated motion script")
    return fig


def _bound_axes(ax, x, rows, col, bound, color, label, ls="-"):
    ax.plot(x, rows[col], marker="o", ms=4, color=color, ls=ls, label=label)
    if bound is not None and bound in rows:
        ax.plot(x, rows[bound], color=color, ls=":", lw=1.2)


def plot_error_vs_poses(poses, *, solvers=None, title=None):
    """RMS error of ``T_scope_cam`` against the number of poses, every method and solver set, with the CRLB.

    Parameters
    ----------
    poses : pandas.DataFrame
        :func:`~endolab.experiments.board_motion.poses_table`.
    solvers : sequence of str, optional
        Which solver sets (default: all in the table).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Dotted lines: the Cramér-Rao bound of each method.
    """
    _need(poses, ("n_poses", "solver", "method", "X_rot_rmse_deg", "X_trans_rmse_mm"), "poses")
    solvers = list(dict.fromkeys(poses.solver)) if solvers is None else list(solvers)
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.0), constrained_layout=True)
    styles = ("--", "-", "-.")
    for ax, col, bound, unit in zip(
        axes,
        ("X_rot_rmse_deg", "X_trans_rmse_mm"),
        ("crlb_X_rot_rmse_deg", "crlb_X_trans_rmse_mm"),
        ("deg", "mm"),
        strict=True,
    ):
        for k, method in enumerate(_METHODS):
            if method == "AX=YB":
                continue  # same model and bound as AX=XB; its closed form is drawn in plot_solvers
            for j, solver in enumerate(solvers):
                rows = poses[(poses.method == method) & (poses.solver == solver)].sort_values("n_poses")
                _bound_axes(
                    ax,
                    rows.n_poses,
                    rows,
                    col,
                    bound if j == 0 else None,
                    _CYCLE[k],
                    f"{method}, {_SOLVER_SHORT.get(solver, solver)}",
                    styles[j % 3],
                )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ns = sorted(set(poses.n_poses))
        ax.set_xticks(ns)
        ax.set_xticklabels([str(n) for n in ns])
        ax.minorticks_off()
        ax.set_xlabel("number of calibration poses N")
        ax.set_ylabel(f"RMS error of T_scope_cam ({unit})")
    axes[0].set_title("rotation (dotted: Cramér-Rao bound)")
    axes[1].set_title("translation")
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize="small", ncol=3, loc="outside lower center")
    fig.suptitle(title or "error against the number of poses (AX=YB's bound and ML equal AX=XB's)")
    return fig


def plot_error_vs_distance(distance, *, title=None):
    """Error of ``T_scope_cam`` and Eq. 11 against the board's distance from the tracker, with the CRLB.

    Parameters
    ----------
    distance : pandas.DataFrame
        :func:`~endolab.experiments.board_motion.distance_table`.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _need(distance, ("board_depth_mm", "method", "X_trans_rmse_mm", "eq11_mean_px"), "distance")
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.0), constrained_layout=True)
    for k, method in enumerate(_METHODS):
        rows = distance[distance.method == method].sort_values("board_depth_mm")
        _bound_axes(
            axes[0], rows.board_depth_mm, rows, "X_trans_rmse_mm", "crlb_X_trans_rmse_mm", _CYCLE[k], method
        )
        axes[1].plot(rows.board_depth_mm, rows.eq11_mean_px, marker="o", ms=4, color=_CYCLE[k], label=method)
    axes[0].set_ylabel("X translation error, RMS (mm)")
    axes[0].set_title("X against the truth (dotted: Cramér-Rao bound)")
    axes[1].set_ylabel("Eq. 11, mean (px)")
    axes[1].set_title("Eq. 11 on held-out poses")
    for ax in axes:
        ax.set_xlabel("board depth from the tracker (mm)")
    axes[1].legend(fontsize="small")
    fig.suptitle(title or "error against the distance from the tracker (layout 1's geometry moved back)")
    return fig


def plot_solvers(trials, *, column: str = "X_trans_err_mm", title=None):
    """Per layout and method, the solver sets side by side (the paper's solvers as it writes them, the
    earlier set with Tsai at Rx(180 deg) and Li camera-left, endolab's closed forms, ML).

    Parameters
    ----------
    trials : pandas.DataFrame
        :func:`~endolab.experiments.board_motion.score_trials` rows.
    column : str
        ``"X_trans_err_mm"`` (default), ``"X_rot_err_deg"`` or ``"eq11_px"``.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _need(trials, ("layout", "method", "solver", column), "trials")
    layouts = list(dict.fromkeys(trials.layout))
    solvers = list(dict.fromkeys(trials.solver))
    fig, axes = plt.subplots(
        1,
        len(layouts),
        figsize=(4.0 * len(layouts), 3.8),
        constrained_layout=True,
        sharey=True,
        squeeze=False,
    )
    for ax, name in zip(axes[0], layouts, strict=True):
        d = trials[trials.layout == name]
        for j, solver in enumerate(solvers):
            vals = [d[(d.method == m) & (d.solver == solver)][column].dropna().to_numpy() for m in _METHODS]
            pos = np.arange(len(_METHODS)) * (len(solvers) + 1) + j
            ax.boxplot(
                vals,
                positions=pos,
                widths=0.7,
                showfliers=True,
                patch_artist=True,
                boxprops={"facecolor": "none", "edgecolor": _CYCLE[j]},
                medianprops={"color": _CYCLE[j]},
                whiskerprops={"color": _CYCLE[j]},
                capprops={"color": _CYCLE[j]},
                flierprops={"markeredgecolor": _CYCLE[j], "markersize": 3},
            )
            ax.plot([], [], color=_CYCLE[j], label=_SOLVER_LABEL.get(solver, solver))
        ax.set_xticks(np.arange(len(_METHODS)) * (len(solvers) + 1) + (len(solvers) - 1) / 2)
        ax.set_xticklabels(_METHODS)
        ax.set_yscale("log")
        ax.set_title(name)
    axes[0, 0].set_ylabel(column)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize="small", ncol=2, loc="outside lower center")
    fig.suptitle(title or "per method: the paper's solvers, the earlier set, endolab's closed forms and ML")
    return fig


def plot_mounting_sweep(mounting, *, marks=None, title=None):
    """Each closed form's mean X rotation error and Eq. 11 against the marker's mounting angle.

    Parameters
    ----------
    mounting : pandas.DataFrame
        :func:`~endolab.experiments.board_motion.board_mounting_table` (``layout``, ``scope_mount_deg``,
        ``method``, ``closed_form``, ``X_rot_err_mean_deg``, ``eq11_mean_px``).
    marks : dict, optional
        ``{label: angle_deg}`` drawn as vertical lines (this run's mounting, real scopes' angles).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Top row: X rotation error (deg), bottom row: Eq. 11 (px), one column per layout; log axes.
    """
    _need(
        mounting,
        ("layout", "scope_mount_deg", "method", "closed_form", "X_rot_err_mean_deg", "eq11_mean_px"),
        "mounting",
    )
    layouts = list(dict.fromkeys(mounting.layout))
    forms = list(dict.fromkeys(zip(mounting.method, mounting.closed_form, strict=True)))
    fig, axes = plt.subplots(
        2,
        len(layouts),
        figsize=(4.2 * len(layouts), 6.6),
        constrained_layout=True,
        sharex=True,
        squeeze=False,
    )
    styles = ("-", "--", ":", "-.")
    for c, name in enumerate(layouts):
        d = mounting[mounting.layout == name]
        for k, (method, form) in enumerate(forms):
            rows = d[(d.method == method) & (d.closed_form == form)].sort_values("scope_mount_deg")
            for r, col in enumerate(("X_rot_err_mean_deg", "eq11_mean_px")):
                axes[r, c].plot(
                    rows.scope_mount_deg,
                    rows[col],
                    marker="o",
                    ms=3,
                    color=_CYCLE[k % len(_CYCLE)],
                    ls=styles[k % len(styles)],
                    label=_FORM_LABEL.get((method, form), f"{method} {form}"),
                )
        for r in range(2):
            ax = axes[r, c]
            ax.set_yscale("log")
            for j, (label, angle) in enumerate((marks or {}).items()):
                ax.axvline(
                    angle,
                    color="0.4",
                    lw=0.8,
                    ls=styles[(j + 1) % len(styles)],
                    label=label if c == 0 else None,
                )
        axes[0, c].set_title(name)
        axes[1, c].set_xticks(np.arange(0, 181, 30))
        axes[1, c].set_xlabel("mounting angle (deg)")
    axes[0, 0].set_ylabel("X rotation error, mean (deg)")
    axes[1, 0].set_ylabel("Eq. 11, mean (px)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize="small", ncol=4, loc="outside lower center")
    fig.suptitle(
        title
        or "the same trials, the marker frame turned about its x axis (X's rotation angle): Tsai-Lenz is "
        "singular at 180°"
    )
    return fig


def plot_corner_comparison(rendered, projected, *, solver: str = "endolab", title=None):
    """Eq. 11 of the same trials with rendered (and detected) corners against projected ones.

    Parameters
    ----------
    rendered, projected : pandas.DataFrame
        :func:`~endolab.experiments.board_motion.score_trials` rows of the two corner models; rows are
        matched on (solver, layout, method, trial).
    solver : str
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    keys = ["solver", "layout", "method", "trial"]
    for t, n in ((rendered, "rendered"), (projected, "projected")):
        _need(t, keys + ["eq11_px"], n)
    m = rendered[keys + ["eq11_px"]].merge(projected[keys + ["eq11_px"]], on=keys, suffixes=("_r", "_p"))
    m = m[m.solver == solver]
    fig, ax = plt.subplots(figsize=(5.0, 4.6), constrained_layout=True)
    for k, method in enumerate(_METHODS):
        d = m[m.method == method]
        ax.plot(d.eq11_px_p, d.eq11_px_r, "o", ms=4, color=_CYCLE[k], label=method)
    lim = (
        [
            np.nanmin(m[["eq11_px_p", "eq11_px_r"]].to_numpy()) * 0.9,
            np.nanmax(m[["eq11_px_p", "eq11_px_r"]].to_numpy()) * 1.1,
        ]
        if len(m)
        else [0, 1]
    )
    ax.plot(lim, lim, "k:", lw=1)
    ax.set_xlabel("Eq. 11, projected corners + 0.2 px noise (px)")
    ax.set_ylabel("Eq. 11, rendered and detected corners (px)")
    ax.legend(fontsize="small")
    ax.set_title(title or f"same trials, two corner models ({_SOLVER_LABEL.get(solver, solver)})")
    return fig


def plot_movement(movement, *, title=None):
    """Fig. 4's mechanism: RMS travel of the moving marker, and the tracker's error envelope there.

    Parameters
    ----------
    movement : pandas.DataFrame
        :func:`~endolab.experiments.board_motion.movement_table`.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _need(movement, ("layout", "motion", "marker_rms_travel_mm", "tracker_error_envelope_rms_mm"), "movement")
    layouts = list(dict.fromkeys(movement.layout))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for ax, col, lab in zip(
        axes,
        ("marker_rms_travel_mm", "tracker_error_envelope_rms_mm"),
        ("RMS travel of the moving marker (mm)", "tracker error envelope there, RMS (mm)"),
        strict=True,
    ):
        for k, (motion, label) in enumerate(
            (("endoscope", "ME (scope marker)"), ("board", "MB (board marker)"))
        ):
            v = [
                float(movement[(movement.layout == n) & (movement.motion == motion)][col].iloc[0])
                for n in layouts
            ]
            ax.bar(np.arange(len(layouts)) * 3 + k, v, width=0.8, color=_CYCLE[k + 1], label=label)
        ax.set_xticks(np.arange(len(layouts)) * 3 + 0.5)
        ax.set_xticklabels(layouts)
        ax.set_ylabel(lab)
    axes[0].legend(fontsize="small")
    fig.suptitle(title or "Fig. 4: the same relative views, the endoscope or the board turned")
    return fig


def plot_capture(image, uv, *, title=None):
    """One 720 x 576 image with its 20 detected corners (in ``points_grid`` order, the first circled).

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W) uint8
    uv : array_like, shape (20, 2)
        Corners (px).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    uv = np.asarray(uv, float)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise InputError(f"uv must have shape (K, 2) px; got {uv.shape}")
    fig, ax = plt.subplots(figsize=(6.0, 4.8), constrained_layout=True)
    plot_image(image, ax=ax, title=title or "a recorded view: rendered, detected corners")
    ax.plot(uv[:, 0], uv[:, 1], "+", color=_CYCLE[1], ms=9, mew=1.5)
    ax.plot(uv[:1, 0], uv[:1, 1], "o", mfc="none", color=_CYCLE[2], ms=12)
    return fig


def findings_markdown(findings):
    """The findings table (:func:`~endolab.experiments.board_motion.findings_table`) as Markdown.

    Returns
    -------
    IPython.display.Markdown
        One bullet per row: the paper's claim, the verdict, our numbers in words.
    """
    _need(findings, ("paper", "solver", "verdict", "ours"), "findings")
    from IPython.display import Markdown  # display only; imported when used

    lines = []
    for _, r in findings.iterrows():
        who = f" ({_SOLVER_LABEL.get(r.solver, r.solver)})" if r.solver else ""
        verdict = f" -- **{r.verdict}**" if r.verdict else ""
        lines.append(f"* *Paper:* {r.paper}{who}{verdict}. *Ours:* {r.ours}.")
    return Markdown("\n".join(lines))


def reading_markdown(reading):
    """The reading of the t-tests (:func:`~endolab.experiments.board_motion.reading_table`) as Markdown.

    Returns
    -------
    IPython.display.Markdown
        One bullet per row: the topic in bold, then the generated sentence.
    """
    _need(reading, ("topic", "reading"), "reading")
    from IPython.display import Markdown  # display only; imported when used

    return Markdown("\n".join(f"* **{r.topic}.** {r.reading}." for r in reading.itertuples()))
