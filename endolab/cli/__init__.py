"""The ``endolab`` command line: ``endolab --help`` lists what it can do.

The face of the package (with :mod:`endolab.reproduce`): it parses arguments and calls the layers
below. One module per group of commands: :mod:`.acquisition` (``devices``, ``record``, ``replay``, ``verify``,
``emulate``), :mod:`.datasets` (``record-dataset``), :mod:`.convert` (``convert``),
:mod:`.calibrate` and :mod:`.calibrate_live` (``calibrate camera|pivot|hand-eye|stereo|...``),
:mod:`.study` (``study run|status|report|list``).
A failure is one line on stderr with an exit status per kind of failure (:mod:`.failures`);
``endolab --debug COMMAND`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import platform
import sys

__all__ = ["main", "endolab_version"]


def endolab_version() -> str:
    """endolab's version: the installed distribution's, else the package's ``__version__``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("endolab")
    except PackageNotFoundError:  # a source tree on sys.path that was never installed
        import endolab  # the package itself (its __version__), not a layer

        return endolab.__version__


def _info(_args) -> int:
    from importlib.metadata import PackageNotFoundError, version

    rows = [("python", platform.python_version()), ("platform", platform.platform())]
    for pkg in ("endolab", "numpy", "scipy", "opencv-python-headless", "matplotlib", "pyvista", "pyserial"):
        try:
            rows.append((pkg, version(pkg)))
        except PackageNotFoundError:
            rows.append((pkg, "not installed"))
    width = max(len(k) for k, _ in rows)
    sys.stdout.write("".join(f"{k:<{width}}  {v}\n" for k, v in rows))
    return 0


def _reproduce(args) -> int:
    from ..reproduce import main as reproduce_main

    return reproduce_main([*map(str, args.notebooks), *(["--fast"] if args.fast else [])])


def build_parser() -> argparse.ArgumentParser:
    """The argument parser, with one sub-command per task."""
    parser = argparse.ArgumentParser(
        prog="endolab",
        description="endolab: calibrate tracked surgical endoscopes; reproduce the papers' experiments.",
        epilog="Run 'endolab COMMAND --help' for a command's options. Exit status: 0 done, 1 nothing to "
        "report, 2 usage, 3 bad input, 4 device failure, 5 damaged data, 6 no convergence or detection, "
        "70 a bug (rerun with --debug and report the traceback), 130 interrupted.",
    )
    parser.add_argument("--version", action="version", version=f"endolab {endolab_version()}")
    parser.add_argument(
        "--debug", action="store_true", help="show the Python traceback of a failure instead of one line"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("info", help="versions of endolab and its dependencies").set_defaults(func=_info)
    rep = sub.add_parser("reproduce", help="execute notebooks headless, writing figures/")
    rep.add_argument("notebooks", nargs="+", help="notebooks to execute, in order")
    rep.add_argument("--fast", action="store_true", help="reduced mode, as the tests use")
    rep.set_defaults(func=_reproduce)
    from .acquisition import add_acquisition_commands  # imported here: `python -m endolab.cli.emulate`
    from .calibrate import add_calibrate_commands  # (the emulator process) needs none of them
    from .convert import add_convert_command
    from .datasets import add_dataset_commands
    from .study import add_study_commands

    add_acquisition_commands(sub)
    add_dataset_commands(sub)
    add_convert_command(sub)
    add_calibrate_commands(sub)
    add_study_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``endolab`` script; returns the exit status (:data:`.failures.EXIT`)."""
    from .failures import run_reporting

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    name = " ".join(
        [
            "endolab",
            args.command,
            *filter(None, [getattr(args, "study_action", None), getattr(args, "calibrate_action", None)]),
        ]
    )
    return run_reporting(name, lambda: args.func(args), debug=args.debug)


if __name__ == "__main__":
    raise SystemExit(main())
