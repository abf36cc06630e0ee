"""Execute notebooks headless, in order, as ``make reproduce`` does.

Each notebook runs in a fresh kernel with its working directory set to ``notebooks/``; figures and
tables go to ``figures/`` through :mod:`endolab.plotting` (with provenance sidecars). The executed
copies are written to ``build/notebooks/`` (not committed), so the committed notebooks stay clean.

Usage::

    python -m endolab.reproduce notebooks/00_tour.ipynb [more.ipynb ...] [--fast] [--timeout S]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from .errors import InputError

__all__ = ["execute_notebook", "write_fidelity_doc", "FIDELITY_TABLES", "main"]


def execute_notebook(path: Path, out_dir: Path, *, fast: bool = False, timeout_s: int = 3600) -> Path:
    """Run one notebook in a fresh kernel and write the executed copy into ``out_dir``.

    Parameters
    ----------
    path : Path
        The ``.ipynb`` to run.
    out_dir : Path
        Where the executed copy goes (created).
    fast : bool
        Set ``ENDOLAB_FAST=1`` for the kernel (the notebooks' reduced mode).
    timeout_s : int
        Per-cell timeout (s).

    Returns
    -------
    Path of the executed copy.
    """
    try:
        import nbformat
        from nbclient import NotebookClient
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        raise InputError(
            f"executing notebooks needs the 'notebooks' extra: pip install -e '.[notebooks]' ({exc})"
        ) from None
    path = Path(path)
    if not path.is_file() or path.suffix != ".ipynb":
        raise InputError(f"path must be an existing .ipynb file; got {str(path)!r}")
    nb = nbformat.read(path, as_version=4)
    os.environ["ENDOLAB_FAST"] = "1" if fast else "0"
    client = NotebookClient(
        nb, timeout=timeout_s, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / path.name
    nbformat.write(nb, out)
    return out


#: The paper notebooks' fidelity tables (``save_table`` names) and the section title of each.
FIDELITY_TABLES = {
    "paper000_fidelity": "Paper 000: Liu, Rice, Shekhar 2017, oblique-viewing EM-tracked endoscopes",
    "p001_fidelity": "Paper 001: endoscope-to-optical-tracker calibration, moving the board (AX=BYC)",
    "p002_fidelity": "Paper 002: progressive hand-eye calibration with an invariant dot",
}


def write_fidelity_doc(figures: Path | None = None, doc: Path | None = None) -> str:
    """Collect the notebooks' fidelity tables into ``docs/fidelity.md``; returns what it did, one line.

    Only a full-mode run writes it, and only when all three tables are in ``figures`` (a run of some of
    the notebooks leaves the committed document alone). ``doc`` defaults to the checkout's
    ``docs/fidelity.md``; an installed endolab (no checkout) writes ``fidelity.md`` beside the tables.
    """
    import pandas as pd

    from .experiments.fidelity import fidelity_markdown
    from .io.provenance import checkout_root, figures_dir, write_text

    figures = figures_dir() if figures is None else Path(figures)
    if doc is None:
        root = checkout_root()
        doc = figures / "fidelity.md" if root is None else root / "docs" / "fidelity.md"
    doc = Path(doc)
    paths = {name: figures / f"{name}.csv" for name in FIDELITY_TABLES}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        return f"{doc} not written: no fidelity table {', '.join(missing)} (run all three paper notebooks)"
    tables = {FIDELITY_TABLES[name]: pd.read_csv(p, keep_default_na=False) for name, p in paths.items()}
    write_text(doc, fidelity_markdown(tables))
    return f"wrote {doc}"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the process exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m endolab.reproduce",
        description="Execute endolab's notebooks headless, in order, writing figures/ and build/notebooks/.",
    )
    parser.add_argument("notebooks", nargs="+", type=Path, help="notebooks to execute, in order")
    parser.add_argument("--fast", action="store_true", help="reduced mode (ENDOLAB_FAST=1), as the tests use")
    parser.add_argument(
        "--timeout", type=int, default=3600, help="per-cell timeout in seconds (default 3600)"
    )
    parser.add_argument("--out", type=Path, default=Path("build/notebooks"), help="where executed copies go")
    args = parser.parse_args(argv)
    failed = []
    for i, nb in enumerate(args.notebooks, 1):
        t0 = time.perf_counter()
        sys.stderr.write(f"[{i}/{len(args.notebooks)}] {nb} ... ")
        sys.stderr.flush()
        try:
            execute_notebook(nb, args.out, fast=args.fast, timeout_s=args.timeout)
        except Exception as exc:  # report every notebook, then fail
            failed.append(nb)
            sys.stderr.write(f"FAILED after {time.perf_counter() - t0:.0f} s: {type(exc).__name__}: {exc}\n")
            continue
        sys.stderr.write(f"done in {time.perf_counter() - t0:.0f} s\n")
    if failed:
        sys.stderr.write(f"{len(failed)} notebook(s) failed: {', '.join(map(str, failed))}\n")
        return 1
    if not args.fast:
        sys.stderr.write(write_fidelity_doc() + "\n")
    from .io.provenance import figures_dir

    sys.stderr.write(f"figures and tables are in {figures_dir()}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
