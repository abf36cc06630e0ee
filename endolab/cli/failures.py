"""How the command line reports a failure: one line on stderr and an exit status per kind of failure.

A user error or a device fault never shows a traceback: the user sees what happened and what to do,
in one line, and the exit status says which kind of failure it was, so scripts can tell them apart.
``endolab --debug COMMAND ...`` shows the traceback instead.

==========  ======================================================================================
status      meaning
==========  ======================================================================================
0           done
1           the command ran but found nothing to report (e.g. ``study report`` before any trial)
2           usage: unknown command or option, or a missing argument (argparse's own status)
3           input: an argument's value, or a file it names, is not usable (``InputError``, a missing
            or unwritable file)
4           device: a tracker or camera failed or stopped answering (``DeviceError``)
5           data: a session, study store or other file is damaged or of the wrong kind (``DataError``)
6           computation: a solver did not converge or a pattern was not found (``ConvergenceError``,
            ``DetectionError``)
70          a bug in endolab (any other exception): please report it with the ``--debug`` traceback
130         interrupted (Ctrl-C)
==========  ======================================================================================
"""

from __future__ import annotations

import errno
import os
import sys
from collections.abc import Callable

from ..errors import ConvergenceError, DataError, DetectionError, DeviceError, EndolabError, InputError

__all__ = ["EXIT", "exit_status", "run_reporting"]

#: Exit status of each kind of failure (see the module docstring).
EXIT = {
    "ok": 0,
    "nothing": 1,
    "usage": 2,
    "input": 3,
    "device": 4,
    "data": 5,
    "computation": 6,
    "bug": 70,
    "interrupted": 130,
}


def exit_status(exc: BaseException) -> int:
    """The exit status of a failure ``exc`` (see :data:`EXIT`)."""
    if isinstance(exc, KeyboardInterrupt):
        return EXIT["interrupted"]
    if isinstance(exc, DataError):
        return EXIT["data"]
    if isinstance(exc, InputError):
        return EXIT["input"]
    if isinstance(exc, DeviceError):
        return EXIT["device"]
    if isinstance(exc, (ConvergenceError, DetectionError)):
        return EXIT["computation"]
    if isinstance(exc, EndolabError):
        return EXIT["input"]
    if isinstance(exc, OSError):
        return EXIT["input"] if exc.errno in _FILE_ERRNOS else EXIT["device"]
    return EXIT["bug"]


_FILE_ERRNOS = {
    errno.ENOENT,
    errno.EACCES,
    errno.EPERM,
    errno.EEXIST,
    errno.EISDIR,
    errno.ENOTDIR,
    errno.ENOSPC,
    errno.EROFS,
    errno.ENAMETOOLONG,
}


def _message(exc: BaseException) -> str:
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    if isinstance(exc, EndolabError):
        return str(exc)
    if isinstance(exc, OSError):
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        return f"{exc.strerror or exc}{where}"
    return (
        f"internal error {type(exc).__name__}: {exc}. This is a bug in endolab; run the command again "
        "with --debug and report the traceback"
    )


def run_reporting(command: str, func: Callable[[], int], *, debug: bool = False) -> int:
    """Run ``func`` (a command's body); on a failure write one line and return its exit status.

    Parameters
    ----------
    command : str
        The command's name, to start the line (``"endolab record"``).
    func : callable
        Returns the command's exit status.
    debug : bool
        Re-raise instead (the traceback is shown; ``--debug``).
    """
    try:
        return int(func())
    except SystemExit:
        raise
    except BrokenPipeError:  # the reader of our output went away (``endolab replay ... | head``)
        _silence_stdout()
        return EXIT["ok"]
    except BaseException as exc:  # noqa: BLE001 -- every failure becomes one line and a status
        if debug and not isinstance(exc, KeyboardInterrupt):
            raise
        sys.stderr.write(f"{command}: error: {_message(exc)}\n")
        return exit_status(exc)


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no file descriptor behind stdout (a captured stream)
        pass
