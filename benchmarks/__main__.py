"""``make bench``: run every ``benchmarks/bench_*.py`` module's ``run()`` and print its rows.

Each module's ``run()`` returns a list of dicts (one row per measurement: what was timed, the median
time, the target, and the OpenCV reference where one applies). Results are also written to
``figures/bench_<module>.{csv,md}`` with a provenance sidecar. Benchmarks measure; they never fail
on a slow machine (speed is not asserted by tests), except a module that declares ``GATE = True``
(``bench_igtl``: a protocol client that drops messages is broken, not slow): a row of it whose ``met``
is False makes the run exit with status 1, after every table is printed and saved. ``--minutes M`` sets
the length of the benchmarks whose ``run`` takes ``minutes`` (the fault soak of ``bench_faults``, 10
minutes by default; the OpenIGTLink run, 1 minute by default).
"""

from __future__ import annotations

import os

# Speed targets are per core: pin BLAS to one thread before numpy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import importlib  # noqa: E402
import inspect  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402


def _print_table(title: str, rows: list[dict]) -> None:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    cells = [[_fmt(r.get(c, "")) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    sys.stdout.write(f"\n## {title}\n")
    sys.stdout.write("  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)) + "\n")
    for row in cells:
        sys.stdout.write("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) + "\n")


def _fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def main(argv: list[str]) -> int:
    """``python -m benchmarks [NAME ...] [--minutes M]``: the benchmarks whose module names contain a
    NAME (all without one); ``--minutes`` sets the length of those that take one (the fault soak)."""
    here = Path(__file__).parent
    names = [p.stem for p in sorted(here.glob("bench_*.py"))]
    minutes = None
    if "--minutes" in argv:
        i = argv.index("--minutes")
        minutes = float(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    if argv:
        names = [n for n in names if any(a in n for a in argv)]
    from endolab.plotting import save_table

    failed = []
    for name in names:
        mod = importlib.import_module(f"benchmarks.{name}")
        takes_minutes = "minutes" in inspect.signature(mod.run).parameters
        rows = mod.run(minutes=minutes) if minutes is not None and takes_minutes else mod.run()
        _print_table(name, rows)
        save_table(rows, name, parameters={"module": name})
        if getattr(mod, "GATE", False) and any(r.get("met") is False for r in rows):
            failed.append(name)
    if failed:
        sys.stdout.write(f"\ntargets missed: {', '.join(failed)}\n")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
