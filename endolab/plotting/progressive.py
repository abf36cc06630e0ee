"""Figures of paper 002 (progressive hand-eye calibration) and a live error monitor.

- :func:`plot_forward_errors` -- Fig. 5: forward error (mm) and its x/y/z parts per iteration.
- :func:`plot_backward_errors` -- Fig. 6: backward error (px) and its u/v parts per iteration.
- :func:`plot_variants` -- one error of several progressive schemes on a log axis.
- :func:`plot_crlb` -- the Cramer-Rao bound beside the achieved errors.
- :func:`plot_recovery` -- Figs. 5 and 6 of several schemes side by side: how each recovers from the outlier.
- :func:`plot_error_sources` -- the forward-error floor of each error-source setting against the paper's.
- :class:`LiveErrorPlot` -- error curves that grow as iterations arrive, with the tolerance lines, a stop at
  the tolerance and (in a live Jupyter kernel) a stop button.

Everything here draws what it is given (rows or tables computed by :mod:`endolab.experiments.progressive`).
"""

from __future__ import annotations

import threading

import matplotlib.pyplot as plt
import numpy as np

from .style import CYCLE as _CYCLE

__all__ = [
    "plot_forward_errors",
    "plot_backward_errors",
    "plot_variants",
    "plot_crlb",
    "plot_recovery",
    "plot_error_sources",
    "LiveErrorPlot",
]

_FWD = (("forward_error_mm", "total"), ("forward_x_mm", "x"), ("forward_y_mm", "y"), ("forward_z_mm", "z"))
_BWD = (("backward_error_px", "total"), ("backward_u_px", "u"), ("backward_v_px", "v"))


def _components(ax, rows, cols, ylabel, outlier_iteration, title):
    it = np.asarray(rows["iteration"])
    for k, (col, label) in enumerate(cols):
        y = np.asarray(rows[col], float)
        ax.plot(
            it,
            np.abs(y) if k else y,
            marker="o" if k == 0 else None,
            ms=3,
            lw=1.6 if k == 0 else 1.0,
            color=_CYCLE[k % len(_CYCLE)],
            label=label if k == 0 else f"|{label}|",
        )
    if outlier_iteration is not None:
        ax.axvline(outlier_iteration, color="0.5", ls=":", lw=1, label="injected outlier")
    ax.set_yscale("log")
    ax.set_xlabel("iteration (frames in the buffer)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize="small", ncol=2)


def plot_forward_errors(rows, *, outlier_iteration=None, title="forward error (Fig. 5)", ax=None):
    """Fig. 5: forward error and its x/y/z components against the iteration.

    Parameters
    ----------
    rows : pandas.DataFrame or mapping of columns
        ``iteration``, ``forward_error_mm``, ``forward_x_mm``, ``forward_y_mm``, ``forward_z_mm``.
    outlier_iteration : int, optional
        Marks the injected outlier.
    title : str
    ax : matplotlib.axes.Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6.4, 3.6))
    _components(ax, rows, _FWD, "forward error (mm)", outlier_iteration, title)
    return fig


def plot_backward_errors(rows, *, outlier_iteration=None, title="backward error (Fig. 6)", ax=None):
    """Fig. 6: backward error and its u/v components against the iteration (columns ``backward_*_px``)."""
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6.4, 3.6))
    _components(ax, rows, _BWD, "backward error (px)", outlier_iteration, title)
    return fig


def plot_variants(iterations, column: str, *, variants=None, outlier_iteration=None, ylabel=None, ax=None):
    """One error column of several variants against the iteration (log axis).

    Parameters
    ----------
    iterations : pandas.DataFrame
        Columns ``variant``, ``iteration`` and ``column``.
    column : str
    variants : sequence of str, optional
        Default: every variant in the table, in order.
    outlier_iteration : int, optional
    ylabel : str, optional
    ax : matplotlib.axes.Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6.4, 3.6))
    names = list(dict.fromkeys(iterations["variant"])) if variants is None else list(variants)
    for k, name in enumerate(names):
        g = iterations[iterations["variant"] == name]
        ax.plot(
            g["iteration"],
            g[column],
            color=_CYCLE[k % len(_CYCLE)],
            ls="--" if name.endswith("_clean") else "-",
            lw=1.3,
            label=name,
        )
    if outlier_iteration is not None:
        ax.axvline(outlier_iteration, color="0.5", ls=":", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel or column)
    ax.legend(fontsize="small")
    return fig


def plot_crlb(crlb, *, ax=None):
    """The CRLB on the dot's position (mm) against the frames, beside the achieved errors (table columns
    ``n_frames``, ``crlb_q_mm`` and ``*_q_error_mm``)."""
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6.4, 3.6))
    ax.plot(crlb["n_frames"], crlb["crlb_q_mm"], color="k", lw=2, label="CRLB (RMS)")
    cols = [c for c in crlb.columns if c.endswith("_q_error_mm")]
    for k, c in enumerate(cols):
        ax.plot(
            crlb["n_frames"],
            crlb[c],
            color=_CYCLE[(k + 1) % len(_CYCLE)],
            lw=1,
            label=c.replace("_q_error_mm", ""),
        )
    ax.set_yscale("log")
    ax.set_xlabel("frames")
    ax.set_ylabel("error of the dot's position q (mm)")
    ax.legend(fontsize="small")
    return fig


def plot_recovery(iterations, schemes, *, titles=None, outlier_iteration=None, paper_minima=None):
    """Figs. 5 and 6 of several schemes side by side (forward errors above, backward below).

    Parameters
    ----------
    iterations : pandas.DataFrame
        Columns ``variant``, ``iteration`` and the ``forward_*_mm`` / ``backward_*_px`` columns.
    schemes : sequence of str
        The variants, one column of panels each.
    titles : sequence of str, optional
        Column titles (default the variant names).
    outlier_iteration : int, optional
        Marks the injected outlier.
    paper_minima : tuple, optional
        ``(iteration, forward_mm, backward_px)``: the paper's reported minima, drawn as stars.

    Returns
    -------
    matplotlib.figure.Figure
    """
    schemes = list(schemes)
    titles = schemes if titles is None else list(titles)
    fig, axes = plt.subplots(2, len(schemes), figsize=(4.2 * len(schemes), 6.4), sharex=True, squeeze=False)
    for j, (name, title) in enumerate(zip(schemes, titles, strict=True)):
        rows = iterations[iterations["variant"] == name]
        for i, (cols, unit) in enumerate(((_FWD, "forward error (mm)"), (_BWD, "backward error (px)"))):
            ax = axes[i, j]
            _components(ax, rows, cols, unit, outlier_iteration, title if i == 0 else "")
            ax.set_xlabel("iteration (frames acquired)" if i else "")
            if paper_minima is not None:
                ax.plot(paper_minima[0], paper_minima[1 + i], "*", ms=11, color="k", label="paper's minimum")
                ax.legend(fontsize="x-small", ncol=2)
    return fig


def plot_error_sources(summary, *, paper_mm, band_mm=None, ax=None):
    """The forward-error floor (the paper's scheme's minimum forward error without the outlier) of each
    error-source setting (mean over the simulated worlds, markers; their range, whiskers; the probe's own
    error, small dots) against the paper's value.

    Parameters
    ----------
    summary : pandas.DataFrame
        :func:`endolab.experiments.progressive.error_source_summary`: ``setting``, ``kind``,
        ``min_forward_mm``, ``min_forward_lo_mm``, ``min_forward_hi_mm``, ``probe_error_mm``,
        ``agrees_with_paper``.
    paper_mm : float
        The paper's minimum forward error (a vertical line).
    band_mm : (float, float), optional
        The values that agree with it (shaded).
    ax : matplotlib.axes.Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    n = len(summary)
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(7.5, 0.28 * n + 1.9))
    y = np.arange(n)[::-1]
    m = np.asarray(summary["min_forward_mm"], float)
    lo, hi = np.asarray(summary["min_forward_lo_mm"], float), np.asarray(summary["min_forward_hi_mm"], float)
    agree = np.asarray(summary["agrees_with_paper"], bool)
    combo = np.asarray(summary["kind"]) == "combination"
    kinds = (("alone", _CYCLE[0]), ("combined", _CYCLE[2]), ("agrees with the paper", _CYCLE[1]))
    colors = [kinds[2][1] if a else kinds[int(c)][1] for a, c in zip(agree, combo, strict=True)]
    if band_mm is not None:
        ax.axvspan(*band_mm, color="0.92", zorder=0)
    ax.hlines(y, lo, hi, colors=colors, lw=1.2, zorder=2)
    ax.scatter(m, y, s=36, c=colors, zorder=3)
    ax.plot(summary["probe_error_mm"], y, ".", ms=4, color="k", zorder=4)
    ax.axvline(paper_mm, color="k", ls="--", lw=1)
    ax.set_yticks(y, summary["setting"], fontsize="small")
    ax.set_xscale("log")
    ax.set_xlabel("forward-error floor: minimum over the iterations (mm)")
    handles = [Line2D([], [], marker="o", ls="", color=c, label=k) for k, c in kinds]
    handles += [
        Line2D([], [], marker=".", ls="", color="k", label="probe's own error"),
        Line2D([], [], ls="--", color="k", label=f"paper: {paper_mm:g} mm"),
    ]
    if band_mm is not None:
        handles.append(Patch(color="0.92", label="agreement band (fidelity rule)"))
    ax.legend(handles=handles, fontsize="x-small", loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    return fig


class LiveErrorPlot:
    """Forward and backward error curves that grow as iterations arrive (paper 002's operator view).

    Parameters
    ----------
    tolerance_mm, tolerance_px : float
        Drawn as horizontal lines; with ``stop_at_tolerance`` the run stops at the first iteration that
        meets both.
    n_iterations : int
        Width of the x axis.
    interactive : bool
        Show the figure in a live Jupyter kernel (ipywidgets output and a stop button). False (FAST mode,
        CI, scripts): rows are consumed and only the final state is drawn.

    Notes
    -----
    A running notebook cell does not process widget events, so the stop button works when the rows are
    consumed on a background thread (:meth:`run` with ``background=True``); in the foreground the
    figure still updates after every row and the tolerance stop applies.
    """

    def __init__(
        self, *, tolerance_mm: float, tolerance_px: float, n_iterations: int = 60, interactive: bool = False
    ):
        self.tolerance_mm, self.tolerance_px = float(tolerance_mm), float(tolerance_px)
        self.rows: list[dict] = []
        self.stop_event = threading.Event()
        self.stopped_by = None
        self.fig, (self.ax_f, self.ax_b) = plt.subplots(1, 2, figsize=(9, 3.2))
        self._lines = {}
        for ax, col, tol, unit in (
            (self.ax_f, "forward_error_mm", self.tolerance_mm, "mm"),
            (self.ax_b, "backward_error_px", self.tolerance_px, "px"),
        ):
            (self._lines[col],) = ax.plot([], [], marker="o", ms=3, color=_CYCLE[0])
            ax.axhline(tol, color=_CYCLE[1], ls="--", lw=1, label=f"tolerance {tol:g} {unit}")
            ax.set_xlim(0, n_iterations + 1)
            ax.set_yscale("log")
            ax.set_xlabel("iteration")
            ax.set_ylabel(f"{col.split('_')[0]} error ({unit})")
            ax.legend(fontsize="small")
        self.interactive = bool(interactive)
        self._out = self._button = None
        if self.interactive:
            self._show_widgets()

    def _show_widgets(self) -> None:
        import ipywidgets as widgets
        from IPython.display import display

        self._out = widgets.Output()
        self._button = widgets.Button(description="Stop calibration", button_style="warning")
        self._button.on_click(lambda _: self.stop_event.set())
        display(widgets.VBox([self._button, self._out]))

    def update(self, row: dict) -> None:
        """Add one iteration's row (``iteration``, ``forward_error_mm``, ``backward_error_px``) and redraw."""
        self.rows.append(dict(row))
        self._redraw()
        if self.interactive:
            self._out.clear_output(wait=True)
            self._out.append_display_data(self.fig)

    def _redraw(self) -> None:
        it = np.array([r["iteration"] for r in self.rows], float)
        for col, line in self._lines.items():
            y = np.array([r[col] for r in self.rows], float)
            line.set_data(it, y)
            ax = line.axes
            good = y[np.isfinite(y) & (y > 0)]
            if len(good):
                ax.set_ylim(
                    min(good.min(), 0.5 * min(self.tolerance_mm, self.tolerance_px)) * 0.7, good.max() * 1.5
                )
        title = f"{len(self.rows)} iterations" + (f", stopped: {self.stopped_by}" if self.stopped_by else "")
        self.fig.suptitle(title, fontsize="medium")

    def _consume(self, rows, stop_at_tolerance: bool) -> None:
        for row in rows:
            if self.stop_event.is_set():
                self.stopped_by = "operator"
                break
            self.rows.append(dict(row))
            if self.interactive:
                self._redraw()
                self._out.clear_output(wait=True)
                self._out.append_display_data(self.fig)
            if stop_at_tolerance and row.get("stop"):
                self.stopped_by = f"tolerance met at iteration {row['iteration']}"
                break
        self._redraw()

    def run(self, rows, *, stop_at_tolerance: bool = True, background: bool = False):
        """Consume ``rows`` (iterable of dicts, e.g. :func:`endolab.experiments.progressive.live_iterations`).

        Parameters
        ----------
        rows : iterable of dict
        stop_at_tolerance : bool
            Stop at the first row whose ``stop`` is true.
        background : bool
            Consume on a thread (the stop button then works); returns the thread.

        Returns
        -------
        matplotlib.figure.Figure or threading.Thread
        """
        if background:
            t = threading.Thread(target=self._consume, args=(rows, stop_at_tolerance), daemon=True)
            t.start()
            return t
        self._consume(rows, stop_at_tolerance)
        return self.fig
