"""Small checks and samplers shared by several solvers (private; no public API here).

Each helper had two or more identical copies in the solver modules; they live here once so that a
fix (a clearer message, a faster sampler) reaches every solver. Arrays are not validated: callers
check their inputs at the public boundary first.
"""

from __future__ import annotations

from typing import Iterable, TypeVar

import numpy as np

from ..errors import DegenerateInputError, InputError

__all__ = [
    "check_choice",
    "check_count",
    "check_threshold",
    "check_image_size",
    "check_not_collinear",
    "sample_triples",
]

_Choice = TypeVar("_Choice")


def check_choice(value: _Choice, choices: tuple, name: str) -> _Choice:
    """Return ``value`` if it is one of ``choices``; raise otherwise.

    Parameters
    ----------
    value : object
        The option given by the caller (e.g. ``method``).
    choices : tuple
        The accepted values, listed in the message.
    name : str
        The argument's name, for the message.

    Returns
    -------
    object
        ``value`` unchanged.

    Raises
    ------
    InputError
        ``value`` is not in ``choices``.
    """
    if value not in choices:
        raise InputError(f"{name} must be one of {choices}; got {value!r}")
    return value


def check_count(value: object, name: str, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum`` (an iteration limit, a count); bools, NaN and fractions refused.

    Raises
    ------
    InputError
        ``value`` is not a whole number of at least ``minimum``.
    """
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if isinstance(value, (float, np.floating)) and np.isfinite(value) and float(value).is_integer():
        ok = True
    if not ok or int(value) < minimum:  # type: ignore[call-overload]
        raise InputError(f"{name} must be a whole number >= {minimum}; got {value!r}")
    return int(value)  # type: ignore[call-overload]


def check_threshold(value: object, name: str) -> float:
    """``value`` as a finite float >= 0 (a degeneracy threshold: NaN would switch its check off).

    Raises
    ------
    InputError
        ``value`` is not a finite number >= 0.
    """
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a finite number >= 0; got {value!r}") from None
    if not np.isfinite(v) or v < 0:
        raise InputError(f"{name} must be a finite number >= 0; got {value!r}")
    return v


def check_image_size(image_size: Iterable[float]) -> tuple[int, int]:
    """``(width, height)`` in px as two positive ints.

    Parameters
    ----------
    image_size : sequence of two numbers
        Image width and height, px.

    Returns
    -------
    tuple of int
        ``(width, height)``, px.

    Raises
    ------
    InputError
        Not two numbers, or not positive.
    """
    try:
        w, h = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise InputError(f"image_size must be (width, height) in px; got {image_size!r}") from None
    if w <= 0 or h <= 0:
        raise InputError(f"image_size must be positive (width, height) in px; got {image_size!r}")
    return w, h


def check_not_collinear(P: np.ndarray, message: str) -> None:
    """Raise unless the points span at least a plane (second singular value not negligible).

    Parameters
    ----------
    P : numpy.ndarray, shape (N, 3)
        Points, mm (any frame).
    message : str
        What the :class:`DegenerateInputError` says: the problem and how to fix it.

    Raises
    ------
    DegenerateInputError
        The points are collinear or coincident.
    """
    s = np.linalg.svd(P - P.mean(0), compute_uv=False)
    if s[1] <= 1e-9 * max(s[0], 1e-12):
        raise DegenerateInputError(message)


def sample_triples(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    """``k`` random triples of distinct indices in ``[0, n)`` (vectorised; duplicates redrawn).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness (``rng.integers`` is drawn from, in this order, so results are
        reproducible for a seeded generator).
    n : int
        Number of items, >= 3.
    k : int
        Number of triples.

    Returns
    -------
    numpy.ndarray of int, shape (k, 3)
    """
    idx = rng.integers(0, n, (k, 3))
    bad = _has_repeat(idx)
    while bad.any():
        idx[bad] = rng.integers(0, n, (int(bad.sum()), 3))
        bad = _has_repeat(idx)
    return idx


def _has_repeat(idx: np.ndarray) -> np.ndarray:
    return (idx[:, 0] == idx[:, 1]) | (idx[:, 0] == idx[:, 2]) | (idx[:, 1] == idx[:, 2])
