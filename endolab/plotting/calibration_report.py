"""The figure of a calibration report: residuals per view, coverage of the pose space, the numbers.

:func:`draw_report` takes an :class:`endolab.acquire.calibrate.CalibrationReport` (computed there) and
returns a matplotlib figure of three panels: the residual of each view or pose (outliers in red), the
coverage (the detected corners in the image, the directions the pivoting tool swept, or a rotation's
samples about its fitted circle), and the
summary text (estimate, RMS, Cramér-Rao bound, outliers). :func:`report_png` renders it to PNG bytes
for :func:`endolab.io.calibration_report.write_report`.
"""

from __future__ import annotations

import io

import numpy as np

from .style import OKABE_ITO

__all__ = ["draw_report", "report_png"]

_OK, _BAD = OKABE_ITO["blue"], OKABE_ITO["vermillion"]


def _residual_panel(ax, report) -> None:
    r = np.asarray(report.residuals, float)
    out = np.asarray(report.outliers, bool)
    x = np.arange(len(r))
    colours = np.where(out, _BAD, _OK)
    if len(r) <= 60:
        ax.bar(x, r, color=colours)
        ax.set_xticks(x, [str(v) for v in report.view_labels], rotation=60, ha="right", fontsize=7)
    else:
        ax.scatter(x[~out], r[~out], s=4, color=_OK, label=report.view_kind)
        ax.scatter(x[out], r[out], s=10, color=_BAD, label="outlier")
        ax.set_xlabel(report.view_kind)
    if len(r):
        ax.axhline(float(np.median(r)), color="0.4", lw=0.8, ls="--", label="median")
    ax.set_ylabel(report.residual_label)
    ax.set_title(f"residuals ({int(out.sum())} outlier{'s' if out.sum() != 1 else ''} in red)")


def _circle_coverage(ax, report, out: np.ndarray) -> None:
    from matplotlib.patches import Circle

    pts = np.asarray(report.coverage_points, float).reshape(-1, 2)
    ax.scatter(pts[~out, 0], pts[~out, 1], s=6, color=_OK, label="sample")
    ax.scatter(pts[out, 0], pts[out, 1], s=14, color=_BAD, label="flagged")
    if report.coverage_circle is not None:
        (cx, cy), r = report.coverage_circle
        ax.add_patch(Circle((cx, cy), r, fill=False, color="0.3", lw=1, label="fitted circle"))
        ax.plot([cx], [cy], "+", color="0.2", ms=12, mew=1.5, label="centre")
        ax.set_xlim(cx - 1.25 * r, cx + 1.25 * r)
        ax.set_ylim(cy - 1.25 * r, cy + 1.25 * r)
    ax.legend(loc="lower right", fontsize=7)
    ax.set_xlabel("mm")
    ax.set_ylabel("mm")


def _coverage_panel(ax, report) -> None:
    from matplotlib.patches import Rectangle

    out = np.asarray(report.outliers if report.coverage_outliers is None else report.coverage_outliers, bool)
    if report.coverage_kind == "circle":
        _circle_coverage(ax, report, out)
    elif report.coverage_kind == "image":
        w, h = report.image_size
        for pts, o in zip(report.coverage_points, out, strict=True):
            pts = np.asarray(pts)
            ax.plot(pts[:, 0], pts[:, 1], ".", ms=2, color=_BAD if o else None)
        ax.add_patch(Rectangle((-0.5, -0.5), w, h, fill=False, color="0.3", lw=1))
        ax.set_xlim(-0.5 - 0.02 * w, w * 1.02)
        ax.set_ylim(h * 1.02, -0.5 - 0.02 * h)
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    else:
        pts = np.asarray(report.coverage_points, float).reshape(-1, 2)
        ax.scatter(pts[~out, 0], pts[~out, 1], s=4, color=_OK)
        ax.scatter(pts[out, 0], pts[out, 1], s=10, color=_BAD)
        ax.set_xlabel("deg")
        ax.set_ylabel("deg")
    ax.set_aspect("equal", adjustable="box" if report.coverage_kind in ("image", "circle") else "datalim")
    ax.set_title(report.coverage_label)


def draw_report(report):
    """The report's figure (matplotlib ``Figure``, 15 x 4.8 in): residuals, coverage, summary."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15, 4.8), layout="constrained")
    ax_r, ax_c, ax_t = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.2, 1.0, 1.2]})
    _residual_panel(ax_r, report)
    _coverage_panel(ax_c, report)
    ax_t.axis("off")
    text = "\n".join(f"{k}: {v}" for k, v in report.summary)
    ax_t.text(0.0, 1.0, text, va="top", ha="left", fontsize=7.5, wrap=True, transform=ax_t.transAxes)
    fig.suptitle(report.title)
    return fig


def report_png(report, dpi: int = 110) -> bytes:
    """The report's figure as PNG bytes."""
    fig = draw_report(report)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()
