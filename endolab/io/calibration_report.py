"""Write a calibration report: a PNG figure and a small HTML page that shows it beside its tables.

``write_report("report.html", png, ...)`` writes ``report.png`` and ``report.html`` (which embeds
``report.png`` by relative link, so the two can be moved together); ``write_report("report.png", ...)``
writes the PNG only. Both are written atomically (:func:`endolab.io.provenance.write_bytes`).
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from .provenance import write_bytes, write_text

__all__ = ["REPORT_SUFFIXES", "check_output_path", "check_report_path", "write_report", "report_html"]

#: Suffixes a report path may have.
REPORT_SUFFIXES = (".html", ".htm", ".png")


def _check_folder(path: Path, what: str) -> None:
    import os

    folder = path.parent
    if not folder.is_dir():
        raise InputError(f"{path}: folder {folder} does not exist; create it or write the {what} elsewhere")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{path}: folder {folder} is not writable; write the {what} elsewhere")


def check_output_path(path, fmt: str | None = None) -> Path:
    """``path`` for a calibration file, checked before any work is done: a format, a writable folder.

    Raises
    ------
    InputError
        A suffix that names no format (or several, without ``fmt``), an unknown ``fmt``, or a folder
        that does not exist or is not writable.
    """
    from .calibration_files import FORMATS, detect_format

    path = Path(path)
    if fmt is None:
        detect_format(path, writing=True)
    elif fmt not in FORMATS:
        raise InputError(f"unknown calibration format {fmt!r}; use one of {', '.join(FORMATS)}")
    _check_folder(path, "calibration")
    return path


def check_report_path(path) -> Path:
    """``path`` as a Path if a report can be written there (suffix known, folder exists and is writable)."""
    path = Path(path)
    if path.suffix.lower() not in REPORT_SUFFIXES:
        raise InputError(
            f"{path}: a report is .html (with a .png beside it) or .png; got {path.suffix or 'no suffix'!r}"
        )
    _check_folder(path, "report")
    return path


def report_html(title: str, png_name: str, summary: Sequence, columns: Sequence[str], rows: Sequence) -> str:
    """The HTML page: ``title``, the figure ``png_name``, a summary table and a per-view table.

    Parameters
    ----------
    title : str
    png_name : str
        File name of the figure, relative to the page.
    summary : sequence of (str, str)
        Label and value rows.
    columns : sequence of str
        Header of the per-view table.
    rows : sequence of sequence
        Its rows (cells are shown with ``str``).
    """
    esc = html.escape
    summ = "\n".join(f"<tr><th>{esc(str(k))}</th><td>{esc(str(v))}</td></tr>" for k, v in summary)
    head = "".join(f"<th>{esc(str(c))}</th>" for c in columns)
    body = "\n".join(
        "<tr"
        + (' class="outlier"' if "outlier" in [str(c) for c in r] else "")
        + ">"
        + "".join(f"<td>{esc(str(c))}</td>" for c in r)
        + "</tr>"
        for r in rows
    )
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{esc(title)}</title>\n<style>\n"
        "body { font-family: sans-serif; max-width: 70em; margin: 1em auto; }\n"
        "table { border-collapse: collapse; margin: 1em 0; }\n"
        "th, td { border: 1px solid #bbb; padding: 0.2em 0.6em; text-align: left; }\n"
        "tr.outlier td { background: #fde0dc; }\nimg { max-width: 100%; }\n</style>\n</head>\n<body>\n"
        f'<h1>{esc(title)}</h1>\n<img src="{esc(png_name)}" alt="{esc(title)}: residuals and coverage">\n'
        f"<h2>Summary</h2>\n<table>\n{summ}\n</table>\n"
        f"<h2>Per view</h2>\n<table>\n<tr>{head}</tr>\n{body}\n</table>\n</body>\n</html>\n"
    )


def write_report(
    path, png: bytes, *, title: str, summary: Sequence, columns: Sequence[str], rows: Sequence
) -> list[Path]:
    """Write the report at ``path`` (``.html`` and its ``.png``, or a ``.png`` alone); returns the files.

    Raises
    ------
    InputError
        Unknown suffix, or a folder that does not exist or is not writable.
    """
    path = check_report_path(path)
    if path.suffix.lower() == ".png":
        return [write_bytes(path, png)]
    png_path = path.with_suffix(".png")
    written = [write_bytes(png_path, png)]
    written.append(write_text(path, report_html(title, png_path.name, summary, columns, rows)))
    return written
