"""When a live view may be taken: the scope seen, still for a hold time, the pattern in view, a new pose.

A user calibrating by hand moves the scope between views, so a live acquisition has no discrete steps:
each video frame is given a **state** from the scope's tracked pose at the frame time and the pattern's
detection, and a view is taken automatically when the state reaches :data:`ACCEPTED`. The checks, in
order (the first that fails names the state):

=====================  =========================================================================
state                  when
=====================  =========================================================================
``"scope not seen"``   no tracked pose of the scope within :attr:`ViewRule.max_gap_s` of the frame
``"moving"``           the scope's speed over the last :attr:`ViewRule.motion_window_s` is above
                       :attr:`ViewRule.max_speed_mm_s` (marker origin) or
                       :attr:`ViewRule.max_speed_deg_s` (rotation), or too few poses to tell
``"too close to a      the pose is within both :attr:`ViewRule.min_rotation_deg` and
view already taken"``  :attr:`ViewRule.min_translation_mm` of a view already taken
``"no pattern"``       the pattern is not found, or not fully (:attr:`ViewRule.min_coverage`)
``"hold still"``       every check passed, on every frame since less than :attr:`ViewRule.hold_s`
``"accepted"``         every check passed on every frame for :attr:`ViewRule.hold_s`
=====================  =========================================================================

**Speed.** The least-squares velocity of the marker's position (mm/s) and of its rotation vector
relative to the newest pose (deg/s) over the poses of the window: the tracker's jitter averages out
(a slope, not a difference of two samples), a slow drift does not (unlike a spread threshold). Every
tracker poll enters the window (:meth:`ViewGate.add_pose`); a lost pose empties it.

:class:`ViewGate` holds the state between frames and is pure computation on poses and booleans (the
session in :mod:`endolab.acquire.guided_hand_eye` feeds it), so it is tested on synthetic poses.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .. import se3
from .._validate import check_positive
from ..errors import InputError

__all__ = [
    "SCOPE_NOT_SEEN",
    "MOVING",
    "TOO_CLOSE",
    "NO_PATTERN",
    "HOLDING",
    "ACCEPTED",
    "STATES",
    "ViewRule",
    "ViewGate",
    "pose_speed",
    "views_too_close",
]

SCOPE_NOT_SEEN = "scope not seen"
MOVING = "moving"
TOO_CLOSE = "too close to a view already taken"
NO_PATTERN = "no pattern"
HOLDING = "hold still"
ACCEPTED = "accepted"
STATES = (SCOPE_NOT_SEEN, MOVING, TOO_CLOSE, NO_PATTERN, HOLDING, ACCEPTED)
"""Every frame state, in the order the checks are made."""


@dataclass(frozen=True)
class ViewRule:
    """The thresholds of :class:`ViewGate` (seconds, mm, degrees).

    Attributes
    ----------
    motion_window_s : float
        The speed is measured over the poses of the last this many seconds.
    max_speed_mm_s : float
        Largest speed of the marker's origin that counts as still (mm/s). The default, 2 mm/s, is
        about 3 times the velocity noise of a 0.1 mm RMS tracker over a 0.3 s window of 9 poses.
    max_speed_deg_s : float
        Largest angular speed that counts as still (deg/s).
    hold_s : float
        How long every check must pass before the view is taken (s); at least ``motion_window_s``,
        so that a whole window of still poses is seen.
    min_rotation_deg, min_translation_mm : float
        A new view must differ from every view taken by at least one of these (the marker's rotation,
        deg; its origin's displacement, mm).
    max_gap_s : float
        Largest time between a frame and the tracker pose it is paired with (s).
    min_coverage : float
        Fraction of the pattern's points a detection must hold (1: the whole pattern).
    """

    motion_window_s: float = 0.3
    max_speed_mm_s: float = 2.0
    max_speed_deg_s: float = 1.0
    hold_s: float = 0.5
    min_rotation_deg: float = 5.0
    min_translation_mm: float = 10.0
    max_gap_s: float = 0.05
    min_coverage: float = 1.0

    def __post_init__(self) -> None:
        for name in ("motion_window_s", "max_speed_mm_s", "max_speed_deg_s", "hold_s", "max_gap_s"):
            check_positive(getattr(self, name), name)
        for name in ("min_rotation_deg", "min_translation_mm"):
            check_positive(getattr(self, name), name, allow_zero=True)
        if self.hold_s < self.motion_window_s:
            raise InputError(
                f"hold_s ({self.hold_s:g} s) must be at least motion_window_s ({self.motion_window_s:g} s), "
                "so that a whole window of still poses is seen before a view is taken"
            )
        if not 0 < self.min_coverage <= 1:
            raise InputError(f"min_coverage must be in (0, 1]; got {self.min_coverage!r}")


class ViewGate:
    """The frame-state machine of a live acquisition (see the module docstring).

    Feed every tracker pose with :meth:`add_pose`; per frame, call :meth:`pose_state` with the frame's
    paired pose, then (if it returned None) :meth:`hold_state` with whether the pattern was fully
    detected; call :meth:`take` when the view is used.

    Parameters
    ----------
    rule : ViewRule
    """

    def __init__(self, rule: ViewRule | None = None) -> None:
        if rule is not None and not isinstance(rule, ViewRule):
            raise InputError(f"rule must be a ViewRule; got {type(rule).__name__}")
        self.rule = rule or ViewRule()
        self._t: deque[float] = deque()
        self._T: deque[np.ndarray] = deque()
        self._held_since: float | None = None
        self.held_s = 0.0
        """How long every check has passed, at the last frame (s; 0 when not holding)."""
        self.taken: list[np.ndarray] = []
        self.speed_mm_s = math.nan
        self.speed_deg_s = math.nan
        self.closest_view = -1

    def add_pose(self, t_s: float, T_tracker_scope: np.ndarray | None) -> None:
        """One tracker sample of the scope (s, (4, 4) mm); None or NaN (not tracked) empties the window."""
        if T_tracker_scope is None or not np.isfinite(T_tracker_scope).all():
            self._t.clear()
            self._T.clear()
            self._release()
            return
        if self._t and t_s <= self._t[-1]:
            return  # the same sample again (polled faster than the device's frame rate) or out of order
        self._t.append(float(t_s))
        self._T.append(np.asarray(T_tracker_scope, float))

    def pose_state(self, t_s: float, T_tracker_scope: np.ndarray | None) -> str | None:
        """The frame's state from the pose alone: :data:`SCOPE_NOT_SEEN`, :data:`MOVING`, :data:`TOO_CLOSE`.

        Parameters
        ----------
        t_s : float
            The frame's time (s).
        T_tracker_scope : numpy.ndarray, shape (4, 4), or None
            The scope's pose paired with the frame (None: none within ``max_gap_s``).

        Returns
        -------
        str or None
            None when the pose passes every check (then call :meth:`hold_state`).
        """
        self.speed_mm_s = self.speed_deg_s = math.nan
        self.closest_view = -1
        if T_tracker_scope is None or not np.isfinite(T_tracker_scope).all():
            self._release()
            return SCOPE_NOT_SEEN
        while self._t and self._t[0] < t_s - self.rule.motion_window_s:
            self._t.popleft()
            self._T.popleft()
        self.speed_mm_s, self.speed_deg_s = self._speeds()
        if not (
            self.speed_mm_s <= self.rule.max_speed_mm_s and self.speed_deg_s <= self.rule.max_speed_deg_s
        ):
            self._release()
            return MOVING
        if self._too_close(np.asarray(T_tracker_scope, float)):
            self._release()
            return TOO_CLOSE
        return None

    def hold_state(self, t_s: float, pattern_ok: bool) -> str:
        """The state of a frame whose pose passed: :data:`NO_PATTERN`, :data:`HOLDING` or :data:`ACCEPTED`."""
        if not pattern_ok:
            self._release()
            return NO_PATTERN
        if self._held_since is None:
            self._held_since = float(t_s)
        self.held_s = max(float(t_s) - self._held_since, 0.0)
        return ACCEPTED if self.held_s >= self.rule.hold_s - 1e-9 else HOLDING

    def take(self, T_tracker_scope: np.ndarray) -> None:
        """Record a view taken at pose ``T_tracker_scope`` (4, 4); the next needs a new hold."""
        self.taken.append(np.asarray(T_tracker_scope, float))
        self._release()

    def _release(self) -> None:
        self._held_since = None
        self.held_s = 0.0

    def _speeds(self) -> tuple[float, float]:
        """Least-squares velocity of the window's poses: (mm/s, deg/s); NaN with fewer than 3 poses."""
        if len(self._t) < 3:
            return math.nan, math.nan
        return pose_speed(np.array(self._t), np.array(self._T))

    def _too_close(self, T: np.ndarray) -> bool:
        close = views_too_close(self.taken, T, self.rule.min_rotation_deg, self.rule.min_translation_mm)
        if close.any():
            trans = np.linalg.norm(np.array(self.taken)[:, :3, 3] - T[:3, 3], axis=1)
            self.closest_view = int(np.flatnonzero(close)[np.argmin(trans[close])])
        return bool(close.any())


def pose_speed(t_s, T) -> tuple[float, float]:
    """Least-squares velocity of poses: the speed of the origin (mm/s) and of the rotation (deg/s).

    The slopes of the origin and of the rotation vector relative to the newest pose, fitted over all the
    poses: the tracker's jitter averages out (a slope, not a difference of two samples).

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Sample times (s).
    T : array_like, shape (N, 4, 4)
        ``T_tracker_tool`` (mm), all tracked.

    Returns
    -------
    (float, float)
        NaN with fewer than 3 poses or no spread in time.
    """
    t, T = np.asarray(t_s, float), np.asarray(T, float)
    if len(t) < 3:
        return math.nan, math.nan
    dt = t - t.mean()
    den = float(dt @ dt)
    if den <= 0:
        return math.nan, math.nan
    p = T[:, :3, 3]
    w = se3.log_so3(np.swapaxes(T[-1, :3, :3], -1, -2) @ T[:, :3, :3])  # rotation relative to the newest
    v = dt @ (p - p.mean(0)) / den
    om = dt @ (w - w.mean(0)) / den
    return float(np.linalg.norm(v)), float(np.degrees(np.linalg.norm(om)))


def views_too_close(taken, T, min_rotation_deg: float, min_translation_mm: float) -> np.ndarray:
    """Which views taken are within both ``min_rotation_deg`` and ``min_translation_mm`` of pose ``T``.

    Parameters
    ----------
    taken : sequence of numpy.ndarray (4, 4)
        The poses of the views taken (mm).
    T : numpy.ndarray, shape (4, 4)
    min_rotation_deg, min_translation_mm : float

    Returns
    -------
    numpy.ndarray of bool, shape (len(taken),)
    """
    if not len(taken):
        return np.zeros(0, bool)
    V = np.asarray(taken, float)
    T = np.asarray(T, float)
    rot = np.degrees(se3.rotation_angle_rad(np.swapaxes(V[:, :3, :3], -1, -2) @ T[:3, :3]))
    trans = np.linalg.norm(V[:, :3, 3] - T[:3, 3], axis=1)
    return (rot < min_rotation_deg) & (trans < min_translation_mm)
