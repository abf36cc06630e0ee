"""A pointer pivoting about its tip: the poses, and a PLUS file of them (the truth: ``TIP``, ``PIVOT``)."""

from __future__ import annotations

import numpy as np

from endolab import se3

TIP = np.array([5.0, -3.0, 150.0])  # T_tool_tip's translation (mm)
PIVOT = np.array([20.0, 10.0, -300.0])  # the pivot point in the tracker frame (mm)


def pivot_pose(t_s: float) -> np.ndarray:
    """``T_tracker_pointer`` at ``t_s`` (s): turning about its tip, held at PIVOT (``T @ TIP = PIVOT``)."""
    R = se3.exp_so3([0.5 * np.sin(2.0 * t_s), 0.5 * np.cos(1.3 * t_s), 0.3 * np.sin(t_s)])
    return se3.from_R_t(R, PIVOT - R @ TIP)


def write_pivot_file(path, n: int = 80):
    """A PLUS file of ``n`` poses over 4 s, ``StylusToReference``; returns its path."""
    from endolab.io.seqfile import write_plus_sequence

    t = np.linspace(0.0, 4.0, n)
    T = np.stack([pivot_pose(s) for s in t])
    return write_plus_sequence(path, t_s=t + 1000.0, transforms={"StylusToReference": T})
