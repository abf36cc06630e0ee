"""Checks of the command line's failure scheme shared by the CLI tests."""

from __future__ import annotations


def one_error_line(capsys, *needles) -> str:
    """The one non-empty line a failed command wrote to stderr (no traceback), holding every needle."""
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]
