"""A plain chessboard's half-turn ambiguity, resolved by the tracker's motions (AX = XB).

A chessboard whose ``inner_cols + inner_rows`` is even looks the same turned by half a turn about its
centre, so a detector labels its corners by their place in the image (OpenCV's rule), and a view
seen upside down gets the half-turned labels. In ``AX = XB`` the scope's motion ``inv(A_j) A_i`` and
the camera's ``C_i inv(C_j)`` are conjugate, so their rotation angles are equal; a wrong labelling adds
the pattern's half turn to ``C_i`` and breaks the equality. :func:`choose_half_turn` picks the
labelling that keeps it, from measured quantities only.
"""

from __future__ import annotations

import numpy as np

from .. import se3
from ..errors import InputError

__all__ = ["half_turn_permutation", "choose_half_turn"]


def half_turn_permutation(pattern) -> np.ndarray | None:
    """The relabelling of ``pattern``'s points under a half turn about its centre, if it looks the same.

    Returns
    -------
    numpy.ndarray of int, shape (M,), or None
        ``perm[k]`` is the point that point ``k`` lands on; None when the half-turned pattern looks
        different (a ChArUco board, a chessboard with ``inner_cols + inner_rows`` odd).

    Raises
    ------
    InputError
        A square chessboard with an even number of inner corners a side: it also looks the same turned
        by a quarter turn, which the two labellings compared (as detected, half-turned) do not cover.
    """
    from ..patterns import Chessboard

    if not isinstance(pattern, Chessboard) or (pattern.inner_cols + pattern.inner_rows) % 2:
        return None
    if pattern.inner_cols == pattern.inner_rows and pattern.inner_cols % 2 == 0:
        raise InputError(
            f"a {pattern.inner_cols}x{pattern.inner_rows} chessboard looks the same turned by a quarter "
            "turn, so its corners cannot be labelled: use one with different numbers of inner corners "
            "(e.g. 8x6) or a ChArUco board"
        )
    P = pattern.points_grid
    Q = 2.0 * P.mean(0) - P
    return np.argmin(np.sum((Q[:, None, :] - P[None, :, :]) ** 2, axis=2), axis=1)


def _angle(T: np.ndarray) -> np.ndarray:
    return se3.rotation_angle_rad(T[..., :3, :3])


def choose_half_turn(T_tracker_scope_prev, T_cam_grid_prev, T_tracker_scope, T_cam_grid_candidates) -> int:
    """Which labelling of a view agrees with the earlier views: the tracker's and the camera's motions.

    In ``AX = XB`` the motions ``A = inv(A_j) A_i`` of the scope and ``B = C_i inv(C_j)`` of the camera
    are conjugate, so their rotation angles are equal; a wrong (half-turned) labelling adds a half turn
    of the pattern to ``C_i``.

    Parameters
    ----------
    T_tracker_scope_prev : array_like, shape (N, 4, 4)
        The earlier views' scope poses (mm), N >= 1.
    T_cam_grid_prev : array_like, shape (N, 4, 4)
        Their pattern poses (mm), in one labelling.
    T_tracker_scope : array_like, shape (4, 4)
        This view's scope pose.
    T_cam_grid_candidates : sequence of array_like, shape (4, 4)
        This view's pattern pose for each candidate labelling.

    Returns
    -------
    int
        The index of the candidate whose rotation angles match best (least squares).
    """
    A_prev, C_prev = np.asarray(T_tracker_scope_prev, float), np.asarray(T_cam_grid_prev, float)
    a = _angle(se3.inv(A_prev, check=False) @ np.asarray(T_tracker_scope, float))
    cost = [
        float(np.sum((a - _angle(np.asarray(C, float) @ se3.inv(C_prev, check=False))) ** 2))
        for C in T_cam_grid_candidates
    ]
    return int(np.argmin(cost))
