"""One exception hierarchy for the whole package.

Every error endolab raises on purpose derives from :class:`EndolabError`. Input errors also derive
from :class:`ValueError`, so ``except ValueError`` keeps working for callers that do not know
endolab; their messages name the argument and say what to change.

Hierarchy::

    EndolabError
    ├── InputError (ValueError)            bad shape, dtype, NaN, non-rigid matrix, wrong length
    │   ├── DegenerateInputError           well-formed but geometrically insufficient data
    │   └── DataError                      a file or recording is damaged or is not what it should be
    ├── ConvergenceError (RuntimeError)    an iterative solver did not converge
    ├── DetectionError (RuntimeError)      a pattern could not be found (or not trusted) in an image
    └── DeviceError (RuntimeError)         a tracker or camera reported an error or stopped answering
"""

from __future__ import annotations

__all__ = [
    "EndolabError",
    "InputError",
    "DegenerateInputError",
    "DataError",
    "ConvergenceError",
    "DetectionError",
    "DeviceError",
]


class EndolabError(Exception):
    """Base class of every error endolab raises deliberately."""


class InputError(EndolabError, ValueError):
    """An argument has the wrong shape, dtype, range or structure.

    The message names the argument and says what to change.
    """


class DegenerateInputError(InputError):
    """Input is well formed but does not determine the answer.

    Examples: all rotations about one axis for hand-eye calibration, a pattern seen edge-on, fewer
    distinct views than unknowns. The message says what data to add.
    """


class DataError(InputError):
    """A file, session or store is damaged, incomplete or of the wrong kind.

    Raised when reading data back: the message names the file and what is wrong with it (the line,
    the frame, the expected and found size or hash), so nothing damaged is read as good.
    """


class ConvergenceError(EndolabError, RuntimeError):
    """An iterative solver stopped without meeting its convergence criterion."""


class DetectionError(EndolabError, RuntimeError):
    """A calibration pattern was not found in an image, or its labelling failed a consistency check."""


class DeviceError(EndolabError, RuntimeError):
    """A device (tracker, camera) reported an error, or the link to it failed.

    Parameters
    ----------
    message : str
        Human-readable description.
    code : str or None
        Device error code (for NDI devices, the two hex digits after ``ERROR``).
    meaning : str or None
        The documented meaning of ``code``.
    """

    def __init__(self, message: str, *, code: str | None = None, meaning: str | None = None):
        super().__init__(message)
        self.code = code
        self.meaning = meaning
