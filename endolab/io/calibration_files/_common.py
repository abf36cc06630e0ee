"""Helpers shared by the format modules: reading a file's text, and the messages that name it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import DataError

__all__ = ["read_text", "parse_matrix", "format_number"]


def read_text(path: Path, what: str) -> str:
    """The UTF-8 text of ``path``; a binary or undecodable file is a :class:`DataError` naming it."""
    data = Path(path).read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise DataError(f"{path} is not a text file, so not {what}; check the file and --from") from None


def parse_matrix(text: str, shape: tuple[int, int], path: Path, what: str) -> np.ndarray:
    """Whitespace-separated numbers as a finite ``shape`` array, or a :class:`DataError` naming ``path``."""
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError as exc:
        raise DataError(f"{path}: {what} holds a value that is not a number ({exc})") from None
    if values.size != shape[0] * shape[1] or not np.all(np.isfinite(values)):
        raise DataError(
            f"{path}: {what} must hold {shape[0]}x{shape[1]} = {shape[0] * shape[1]} finite numbers; "
            f"found {values.size} (is the file truncated?)"
        )
    return values.reshape(shape)


def format_number(x: float) -> str:
    """Shortest text that reads back as the same float64 (``repr``), without a trailing ``.0``."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text
