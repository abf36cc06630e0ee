"""Save figures, tables and 3-D scenes into ``figures/`` with a provenance sidecar.

These are the only functions that put results into ``figures/`` (DESIGN.md section 8). Each call
writes the requested formats as ``<name>.<format>`` in :func:`endolab.io.provenance.figures_dir`, each
with its own sidecar ``<name>.<format>.json``: the :func:`~endolab.io.provenance.provenance` record
(mode, parameters, grid, seed, git commit, package versions), the file it describes (``file``, its
``bytes`` and ``sha256``) and the files the call wrote (``files``). A figure and a table saved under
one name therefore keep their own sidecars. The plotting layer only renders to bytes;
:mod:`endolab.io.provenance` writes them, atomically.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import re
from collections.abc import Callable, Mapping, Sequence
from numbers import Integral, Real
from pathlib import Path

import numpy as np

from .._validate import check_positive
from ..errors import InputError
from ..io import provenance as _prov

__all__ = ["save_figure", "save_table", "save_scene", "table_to_csv", "table_to_markdown", "check_name"]

_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")


# ---- names ----------------------------------------------------------------------------------------


def check_name(name) -> str:
    """Check an output name: a bare file stem of letters, digits, ``_`` and ``-``.

    The extension comes from ``formats`` and the directory from ``figures_dir()``, so the name may not
    contain path separators, spaces, dots or an extension.

    Parameters
    ----------
    name : str
        Proposed stem, e.g. ``"fig3_rot_err"``.

    Returns
    -------
    str
        ``name`` unchanged.

    Raises
    ------
    InputError
        If ``name`` is not a valid stem; the message suggests a valid one.
    """
    if not isinstance(name, str):
        raise InputError(f"name must be a str such as 'fig3_rot_err'; got {type(name).__name__}")
    if _NAME_RE.fullmatch(name):
        return name
    problems = [
        label
        for label, bad in (
            ("path separators", "/" in name or "\\" in name),
            ("spaces", any(c.isspace() for c in name)),
            ("dots (the extension comes from formats)", "." in name),
        )
        if bad
    ] or ["characters other than letters, digits, '_' and '-'"]
    suggestion = re.sub(r"[^A-Za-z0-9_-]+", "_", Path(name.replace("\\", "/")).stem if "." in name else name)
    suggestion = suggestion.strip("_-") or "figure"
    raise InputError(
        f"name {name!r} contains {', '.join(problems)}; use a bare file stem of letters, digits, '_' "
        f"and '-', e.g. {suggestion!r} (figures go to figures_dir(), the extension comes from formats)"
    )


def _check_formats(formats, allowed: Sequence[str], what: str) -> tuple[str, ...]:
    if isinstance(formats, str):
        formats = (formats,)
    try:
        fmts = tuple(str(f).lower().lstrip(".") for f in formats)
    except TypeError:
        raise InputError(f"formats must be a sequence of {what} formats, e.g. {tuple(allowed[:2])}") from None
    if not fmts:
        raise InputError(f"formats is empty; pass at least one of {sorted(allowed)}")
    if "json" in fmts:
        raise InputError("formats may not include 'json': JSON files are the provenance sidecars")
    bad = [f for f in fmts if f not in allowed]
    if bad:
        raise InputError(f"formats {bad} are not supported for a {what}; choose from {sorted(allowed)}")
    return tuple(dict.fromkeys(fmts))


def _write_outputs(name: str, blobs: dict[str, bytes], parameters, seed, grid=None) -> list[Path]:
    """Write ``<name>.<fmt>`` per blob, each with its sidecar ``<name>.<fmt>.json``; the outputs first."""
    record = _prov.provenance(parameters, seed, grid)  # validate parameters before writing anything
    out = _prov.figures_dir()
    paths = [_prov.write_bytes(out / f"{name}.{fmt}", data) for fmt, data in blobs.items()]
    files = [p.name for p in paths]
    sidecars = []
    for path, data in zip(paths, blobs.values(), strict=True):
        own = {"file": path.name, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
        sidecars.append(_prov.write_sidecar(path, {**record, **own, "files": files}))
    return paths + sidecars


# ---- figures --------------------------------------------------------------------------------------


def save_figure(
    fig, name: str, *, parameters=None, seed=None, formats=("png", "pdf"), dpi=None, grid=None
) -> list[Path]:
    """Save a matplotlib figure as ``figures/<name>.<fmt>`` per format, each with ``<name>.<fmt>.json``.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure, drawn already (plotting functions only draw what they are given).
    name : str
        File stem: letters, digits, ``_`` and ``-`` only (see :func:`check_name`).
    parameters : dict or dataclass, optional
        Parameters that produced the figure, recorded in the sidecar.
    seed : int, optional
        Random seed that produced the data, recorded in the sidecar.
    formats : sequence of str
        Any formats ``fig.savefig`` supports (``"png"``, ``"pdf"``, ``"svg"`` ...).
    dpi : float, optional
        Raster resolution; default: ``rcParams["savefig.dpi"]`` (150 under :func:`endolab.plotting.style`).
    grid : dict, optional
        The values swept (parameter -> list), recorded in the sidecars when not in ``parameters``.

    Returns
    -------
    list of pathlib.Path
        Every file written, in ``formats`` order, then their sidecars in the same order.
    """
    if not (hasattr(fig, "savefig") and hasattr(fig, "canvas")):
        raise InputError(f"fig must be a matplotlib Figure (plt.subplots()[0]); got {type(fig).__name__}")
    name = check_name(name)
    fmts = _check_formats(formats, tuple(fig.canvas.get_supported_filetypes()), "matplotlib figure")
    kwargs = {} if dpi is None else {"dpi": check_positive(dpi, "dpi")}
    blobs = {}
    for fmt in fmts:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, **kwargs)
        blobs[fmt] = buf.getvalue()
    return _write_outputs(name, blobs, parameters, seed, grid)


# ---- tables ---------------------------------------------------------------------------------------


def _columns_and_rows(table) -> tuple[list[str], list[list]]:
    """Normalise a list of dicts, a dict of columns or a pandas DataFrame to ``(columns, rows)``."""
    if _is_dataframe(table):
        return _from_dataframe(table)
    if isinstance(table, Mapping):
        return _from_columns(table)
    if isinstance(table, Sequence) and not isinstance(table, (str, bytes)):
        return _from_records(table)
    raise InputError(
        "table must be a list of dicts (one per row), a dict of equal-length columns or a pandas "
        f"DataFrame; got {type(table).__name__}"
    )


def _is_dataframe(table) -> bool:
    is_pandas = type(table).__module__.split(".")[0] == "pandas"
    return is_pandas and hasattr(table, "columns") and hasattr(table, "index")


def _from_dataframe(df) -> tuple[list[str], list[list]]:
    index = df.index
    is_range = type(index).__name__ == "RangeIndex"
    if not (is_range and index.name is None and index.start == 0 and index.step == 1):
        df = df.reset_index()
    columns = [str(c) for c in df.columns]
    # pandas marks missing values as NaN, None, pd.NA or NaT depending on dtype: all become empty cells.
    cells = df.astype(object).where(df.notna(), None)
    rows = [list(r) for r in cells.itertuples(index=False, name=None)]
    return _check_cells(columns, rows)


def _from_columns(table: Mapping) -> tuple[list[str], list[list]]:
    columns = [str(c) for c in table]
    cols = []
    for key, col in table.items():
        arr = np.asarray(col, dtype=object) if not isinstance(col, np.ndarray) else col
        if arr.ndim != 1:
            raise InputError(f"table[{key!r}] must be a 1-D column (list, 1-D array); got shape {arr.shape}")
        cols.append(list(arr))
    lengths = {c: len(v) for c, v in zip(columns, cols, strict=True)}
    if len(set(lengths.values())) > 1:
        raise InputError(f"table columns must all have the same length; got {lengths}")
    return _check_cells(columns, [list(r) for r in zip(*cols, strict=True)])


def _from_records(table: Sequence) -> tuple[list[str], list[list]]:
    records = []
    for i, row in enumerate(table):
        if not isinstance(row, Mapping):
            raise InputError(f"table[{i}] must be a dict of column name -> value; got {type(row).__name__}")
        records.append({str(k): v for k, v in row.items()})
    names = list(dict.fromkeys(k for rec in records for k in rec))
    return _check_cells(names, [[rec.get(c) for c in names] for rec in records])


def _check_cells(columns: list[str], rows: list[list]) -> tuple[list[str], list[list]]:
    if not columns:
        raise InputError("table has no columns; pass at least one column")
    clean = [[_cell(v, c, i) for v, c in zip(row, columns, strict=True)] for i, row in enumerate(rows)]
    return columns, clean


def _cell(value, column: str, row: int):
    if value is None or isinstance(value, (str, bool)):
        return value
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, (bool, str)):
        return value
    if isinstance(value, Integral):
        return int(value)
    if isinstance(value, Real):
        return float(value)
    raise InputError(
        f"table cell in column {column!r}, row {row} is a {type(value).__name__}; cells must be numbers, "
        "strings, bools or None (format other values as strings first)"
    )


def _float_formatter(float_format) -> Callable[[float], str]:
    if callable(float_format):
        return float_format
    if isinstance(float_format, str):
        try:
            format(1.5, float_format)
        except ValueError as exc:
            raise InputError(
                f"float_format {float_format!r} is not a valid format spec ({exc}); use e.g. '.3f' or '.4g'"
            ) from None
        return lambda x: format(x, float_format)
    raise InputError(f"float_format must be a format spec such as '.3f' or a callable; got {float_format!r}")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def table_to_csv(table) -> str:
    """Render a table as CSV text (RFC 4180, ``\\n`` line ends).

    Floats are written with full precision (``repr``), so the CSV reads back to the same numbers;
    ``None`` becomes an empty cell, NaN ``nan``.
    """
    columns, rows = _columns_and_rows(table)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if v is None else repr(v) if isinstance(v, float) else v for v in row])
    return buf.getvalue()


def table_to_markdown(table, *, float_format=".4g") -> str:
    """Render a table as a GitHub-flavoured Markdown table with aligned columns.

    Parameters
    ----------
    table : list of dict, dict of columns, or pandas.DataFrame
        The table.
    float_format : str or callable
        Format spec for floats (``format(x, float_format)``), e.g. ``".3f"``, or a function
        ``float -> str``. Integers are printed in full, ``None`` as an empty cell.

    Returns
    -------
    str
        Header, separator and one line per row; numeric columns are right-aligned (``---:``), others
        left-aligned; ``|`` inside text is escaped.
    """
    columns, rows = _columns_and_rows(table)
    fmt = _float_formatter(float_format)
    cells = [[_md_cell(v, fmt) for v in row] for row in rows]
    numeric = [
        all(_is_number(r[j]) or r[j] is None for r in rows) and any(_is_number(r[j]) for r in rows)
        for j in range(len(columns))
    ]
    header = [c.replace("|", "\\|") for c in columns]
    widths = [max([len(header[j]), 3] + [len(r[j]) for r in cells]) for j in range(len(columns))]
    rule = [
        ("-" * (w - 1) + ":") if n else (":" + "-" * (w - 1)) for w, n in zip(widths, numeric, strict=True)
    ]
    lines = [_md_line(header, widths, numeric), "| " + " | ".join(rule) + " |"]
    lines += [_md_line(r, widths, numeric) for r in cells]
    return "\n".join(lines) + "\n"


def _md_cell(value, fmt: Callable[[float], str]) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return str(value) if not math.isfinite(value) else fmt(value)
    return str(value).replace("|", "\\|").replace("\n", " ")


def _md_line(cells: list[str], widths: list[int], numeric: list[bool]) -> str:
    padded = (c.rjust(w) if n else c.ljust(w) for c, w, n in zip(cells, widths, numeric, strict=True))
    return "| " + " | ".join(padded) + " |"


def save_table(
    table, name: str, *, parameters=None, seed=None, formats=("csv", "md"), float_format=".4g", grid=None
) -> list[Path]:
    """Save a table as ``figures/<name>.csv`` and/or ``.md``, each with its sidecar (``<name>.csv.json``).

    Parameters
    ----------
    table : list of dict, dict of columns, or pandas.DataFrame
        Rows as dicts (missing keys become empty cells), or equal-length columns, or a DataFrame (a
        non-default index is written as the first column; missing values become empty cells).
        pandas is not required. Column names
        should carry units, e.g. ``rot_err_deg``.
    name : str
        File stem (see :func:`check_name`).
    parameters, seed
        Recorded in the sidecar (see :func:`endolab.io.provenance.provenance`).
    formats : sequence of {"csv", "md"}
        CSV keeps full float precision; Markdown uses ``float_format``.
    float_format : str or callable
        Float format of the Markdown table (see :func:`table_to_markdown`).
    grid : dict, optional
        The values swept (parameter -> list), recorded in the sidecars when not in ``parameters``.

    Returns
    -------
    list of pathlib.Path
        Every file written, in ``formats`` order, then their sidecars in the same order.
    """
    name = check_name(name)
    fmts = _check_formats(formats, ("csv", "md"), "table")
    _float_formatter(float_format)
    render = {"csv": table_to_csv, "md": lambda t: table_to_markdown(t, float_format=float_format)}
    blobs = {fmt: render[fmt](table).encode("utf-8") for fmt in fmts}
    return _write_outputs(name, blobs, parameters, seed, grid)


# ---- 3-D scenes -----------------------------------------------------------------------------------


def save_scene(scene, name: str, *, window_size=None, parameters=None, seed=None, grid=None) -> list[Path]:
    """Render a :class:`~endolab.plotting.scene.Scene` off-screen to ``figures/<name>.png`` (+ ``.png.json``).

    Parameters
    ----------
    scene : endolab.plotting.scene.Scene
        The scene (anything with a ``png_bytes(window_size=...)`` method).
    name : str
        File stem (see :func:`check_name`).
    window_size : (int, int), optional
        Image ``(width, height)`` in pixels; default: the scene's own.
    parameters, seed, grid
        Recorded in the sidecar.

    Returns
    -------
    list of pathlib.Path
        ``[<name>.png, <name>.png.json]``.
    """
    if not hasattr(scene, "png_bytes"):
        raise InputError(f"scene must be an endolab.plotting.Scene; got {type(scene).__name__}")
    name = check_name(name)
    return _write_outputs(name, {"png": scene.png_bytes(window_size=window_size)}, parameters, seed, grid)
