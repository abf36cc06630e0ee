"""The rules that make a video frame a usable calibration view: detected, still, distinct (spread).

:class:`ViewPicker` applies them one frame at a time, in time order, to a recorded session's frames
(:func:`endolab.acquire.session_views.select_views`) or to a live recording's as they come (``endolab
calibrate ... --views N`` stops when N are usable). The rules, for one frame:

1. (tracked procedures: hand-eye, invariant-point) the tool has a pose at the frame's time and is
   *still* about it: :func:`pose_motion` over ``+-still_window_s`` under ``still_mm`` and
   ``still_deg`` (a moving scope blurs the image and turns any camera/tracker latency into a pose
   error). A recorded session has the samples after the frame too, so the window is centred on it;
   the live view gate (:mod:`endolab.acquire.view_gate`) measures the same least-squares speed over the
   samples before the frame;
2. (tracked) it is *distinct*: its pose differs from every view kept by at least ``min_change_deg``
   or ``min_change_mm`` (a scope held at one pose gives one view, not thirty);
3. the detector finds what the procedure needs (a pattern, a dot in both images) -- run at most once
   per ``scan_interval_s`` of session time, so a long recording costs a bounded number of detections;
4. (untracked: camera, stereo, single-image) it is distinct by image: some detected point moved by at
   least ``min_change_px`` (the largest move over the points both views share) from every view kept.

More than ``max_views`` kept views are thinned to ``max_views`` spread evenly over time
(:meth:`ViewPicker.spread`).

**A tracked board** (hand-eye's ``tracked-board`` and ``moving-board`` set-ups, paper 001): a frame
needs both tools' poses at its time, and rules 1-2 judge the body that moves (:func:`frame_poses`):
the tool (the scope moved, the board still), or the board relative to the tool, ``T_tool_board``
(the board moved in front of a clamped scope: the pattern's motion in the camera, whatever the
tracker sees of each). The still body's own stillness is checked on the views by the calibration.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .. import se3
from ..errors import DetectionError, InputError
from .view_gate import pose_speed, views_too_close

__all__ = [
    "REASONS",
    "ViewCriteria",
    "ViewPicker",
    "PatternDetector",
    "pose_motion",
    "FramePoses",
    "frame_poses",
]

#: The reasons a frame is not used, in the order the rules test them.
REASONS = ("no tracked pose", "moving", "too close to a view kept", "between scans", "not detected")


@dataclass(frozen=True)
class ViewCriteria:
    """What makes a frame of a session a usable view (see the module docstring).

    Attributes
    ----------
    max_views : int
        Most views used; more are thinned evenly over the session.
    still_window_s : float
        Half-width of the stillness window about a frame (s).
    still_mm, still_deg : float
        Largest motion of the tracked tool over the window (mm, deg) of a still frame.
    min_change_mm, min_change_deg : float
        Tracked: a view is distinct when its pose differs from each kept view by at least one of them.
    min_change_px : float
        Untracked: a view is distinct when one of its detected points moved by at least this (px) from
        where each kept view has it (a board tilted by 30 deg about its centre moves its corners by 20 px
        in a 640 x 480 image at 0.4 m; a still board's move by its corners' noise, 0.1 px).
    scan_interval_s : float
        Least session time between two detector runs (s).
    max_gap_s : float
        Largest gap (s) between the two tracker samples a frame's pose is interpolated between.
    max_pair_s : float
        Two cameras: largest time (s) between the left frame and the right frame of a pair.
    """

    max_views: int = 30
    still_window_s: float = 0.1
    still_mm: float = 1.0
    still_deg: float = 0.5
    min_change_mm: float = 10.0
    min_change_deg: float = 5.0
    min_change_px: float = 10.0
    scan_interval_s: float = 0.2
    max_gap_s: float = 0.1
    max_pair_s: float = 0.02

    def __post_init__(self):
        if not (isinstance(self.max_views, int) and self.max_views >= 1):
            raise InputError(f"--max-views must be a whole number >= 1; got {self.max_views!r}")
        for name in ("still_window_s", "still_mm", "still_deg", "max_gap_s", "max_pair_s"):
            if not float(getattr(self, name)) > 0:
                raise InputError(f"{name} must be > 0; got {getattr(self, name)!r}")
        for name in ("min_change_mm", "min_change_deg", "min_change_px", "scan_interval_s"):
            if not float(getattr(self, name)) >= 0:
                raise InputError(f"{name} must be >= 0; got {getattr(self, name)!r}")


@dataclass(frozen=True)
class PatternDetector:
    """Detect a chessboard or ChArUco board in a view's first image.

    Parameters
    ----------
    pattern : Chessboard or CharucoBoard
    absolute : bool
        Refuse a detection whose ids are relative (a symmetric or partial plain chessboard): poses need
        the physical points.
    """

    pattern: object
    absolute: bool = False

    @property
    def what(self) -> str:
        """The pattern, as the messages name it."""
        from .calibrate import describe_pattern

        return describe_pattern(self.pattern)

    hint = (
        "check --chessboard (inner corners: a board of 10x7 squares is 9x6) or --charuco (squares) and "
        "--dictionary, and that the board is in view"
    )

    def __call__(self, images):
        det = self.pattern.detect(images[0])
        if self.absolute and not det.absolute_ids:
            raise DetectionError("the pattern's placement is ambiguous (symmetric or partial board)")
        return det


def pose_motion(t_s, T, t_query_s, *, window_s: float, max_gap_s: float):
    """How far a tracked tool moves over ``+-window_s`` about each query time.

    The motion is the least-squares velocity of the samples in ``[t - w, t + w]``
    (:func:`~endolab.acquire.view_gate.pose_speed`, the live view gate's) times the window's length
    ``2 w``: for a tool moving at constant speed, its displacement from ``t - w`` to ``t + w``, with the
    samples' jitter averaged rather than added.

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Increasing sample times (s).
    T : array_like, shape (N, 4, 4)
        ``T_tracker_tool`` (mm); NaN rows are samples without a pose.
    t_query_s : array_like, shape (M,)
        Times (s) on the same clock.
    window_s : float
        Half-width of the window (s).
    max_gap_s : float
        A window with two consecutive samples further apart, or whose ends are further than this from
        its first or last sample, is not covered.

    Returns
    -------
    trans_mm, rot_deg : numpy.ndarray, shape (M,)
        The motion; ``inf`` where the window is not covered by OK samples.
    """
    t = np.asarray(t_s, float)
    T = np.asarray(T, float)
    tq = np.atleast_1d(np.asarray(t_query_s, float))
    ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1) if len(T) else np.zeros(0, bool)
    trans, rot = np.full(len(tq), np.inf), np.full(len(tq), np.inf)
    for k, q in enumerate(tq):
        lo, hi = np.searchsorted(t, q - window_s, "left"), np.searchsorted(t, q + window_s, "right")
        ts = t[lo:hi]
        if len(ts) < 3 or not ok[lo:hi].all() or ts[0] > q - window_s + max_gap_s:
            continue
        if ts[-1] < q + window_s - max_gap_s or np.any(np.diff(ts) > max_gap_s):
            continue
        v_mm_s, w_deg_s = pose_speed(ts, T[lo:hi])
        trans[k], rot[k] = 2.0 * window_s * v_mm_s, 2.0 * window_s * w_deg_s
    return trans, rot


@dataclass(frozen=True)
class FramePoses:
    """The tracked poses of frames, and the motion of the body rules 1-2 judge (:func:`frame_poses`).

    Attributes
    ----------
    T : numpy.ndarray, shape (M, K, 4, 4)
        Each track's ``T_tracker_tool`` at each frame's time (mm; the tool, then the board), NaN where
        not bridgeable.
    T_judged : numpy.ndarray, shape (M, 4, 4)
        The pose rule 2 compares: the tool's ``T_tracker_tool``, or with ``board_moves`` the board's in
        the tool, ``T_tool_board = inv(T_tracker_tool) @ T_tracker_board`` (mm); NaN unless every track
        has a pose at the frame.
    motion_mm, motion_deg : numpy.ndarray, shape (M,)
        :func:`pose_motion` of the judged body about each frame (``inf`` where it has no pose).
    offset_s : numpy.ndarray, shape (M,)
        The largest, over the tracks, distance from the frame to the nearest OK sample (s).
    """

    T: np.ndarray
    T_judged: np.ndarray
    motion_mm: np.ndarray
    motion_deg: np.ndarray
    offset_s: np.ndarray


def frame_poses(tracks, t_frame_s, criteria: ViewCriteria, *, board_moves: bool = False) -> FramePoses:
    """The tools' poses at frame times and the motion of the body that moves, for rules 1-2.

    Each track is interpolated at the frames by :func:`~endolab.acquire.align.align_poses_to_frames`.
    The judged body is the first track's tool; with ``board_moves``, the board (second track) relative
    to the tool: its track is ``inv(T_tracker_tool) @ T_tracker_board`` at the board's samples (the
    tool interpolated at them; the same polls on one tracker), and its motion :func:`pose_motion`'s.

    Parameters
    ----------
    tracks : sequence of (t_s, T)
        Per tool, increasing sample times (s, shape (N,)) and ``T_tracker_tool`` (N, 4, 4) (mm, NaN
        rows without a pose): the tool, then (optionally) the board.
    t_frame_s : array_like, shape (M,)
        Frame times (s), on the samples' clock.
    criteria : ViewCriteria
        ``max_gap_s`` and ``still_window_s``.
    board_moves : bool
        Judge the board relative to the tool (needs two tracks).

    Returns
    -------
    FramePoses

    Raises
    ------
    InputError
        ``board_moves`` without two tracks.
    """
    from .align import align_poses_to_frames

    c = criteria
    if not 1 <= len(tracks) <= 2 or (board_moves and len(tracks) != 2):
        raise InputError(f"tracks must be the tool's (and the board's) samples; got {len(tracks)} tracks")
    tq = np.atleast_1d(np.asarray(t_frame_s, float))
    aligned = [align_poses_to_frames(t, T, tq, max_gap_s=c.max_gap_s) for t, T in tracks]
    T = np.stack([a.T for a in aligned], axis=1)
    ok = np.logical_and.reduce([a.valid for a in aligned])
    judged = np.full((len(tq), 4, 4), np.nan)
    if board_moves:
        t_b, T_b = np.asarray(tracks[1][0], float), np.asarray(tracks[1][1], float)
        tool_at_b = align_poses_to_frames(*tracks[0], t_b, max_gap_s=c.max_gap_s).T
        track = (t_b, _relative(tool_at_b, T_b))
        judged[ok] = _relative(T[ok, 0], T[ok, 1])
    else:
        track = tracks[0]
        judged[ok] = T[ok, 0]
    mm, deg = np.full(len(tq), np.inf), np.full(len(tq), np.inf)
    if ok.any():
        mm[ok], deg[ok] = pose_motion(*track, tq[ok], window_s=c.still_window_s, max_gap_s=c.max_gap_s)
    offset = np.max([a.nearest_dt_s for a in aligned], axis=0)
    return FramePoses(T, judged, mm, deg, offset)


def _relative(T_tracker_a, T_tracker_b) -> np.ndarray:
    """``T_a_b = inv(T_tracker_a) @ T_tracker_b`` per row (N, 4, 4), NaN where either is NaN."""
    A, B = np.asarray(T_tracker_a, float), np.asarray(T_tracker_b, float)
    out = np.full(A.shape, np.nan)
    ok = np.isfinite(A).all(axis=(1, 2)) & np.isfinite(B).all(axis=(1, 2))
    if ok.any():
        out[ok] = se3.inv(A[ok]) @ B[ok]
    return out


@dataclass
class _Kept:
    t_s: float
    label: str
    obs: object
    T: np.ndarray | None
    offset_s: float
    poses: np.ndarray | None = None


@dataclass
class ViewPicker:
    """The rules of the module docstring, applied to one frame at a time (a session's or a live one's).

    Parameters
    ----------
    detect : callable(images) -> observation
        Raises :class:`~endolab.errors.DetectionError` when the frame does not show what is needed.
    criteria : ViewCriteria
    tracked : bool
        Frames come with the tool's pose and motion (rules 1-2); otherwise distinct by image (rule 4).
    """

    detect: object
    criteria: ViewCriteria
    tracked: bool
    kept: list = field(default_factory=list)
    counts: Counter = field(default_factory=Counter)
    image_size: tuple | None = None
    n_detected: int = 0
    last_failure: str = ""
    _next_scan_s: float = -np.inf

    def offer(
        self, t_s: float, label: str, images, T=None, motion=(np.inf, np.inf), offset_s=np.nan, poses=None
    ) -> str:
        """Consider one frame; returns ``"kept"`` or the reason it was not (:data:`REASONS`).

        Parameters
        ----------
        t_s : float
            The frame's time (s); frames are offered in time order.
        label : str
        images : callable() -> tuple of numpy.ndarray
            The frame's image(s), read only if the detector runs.
        T : numpy.ndarray, shape (4, 4), optional
            Tracked: the judged body's pose at ``t_s`` (the tool's; :attr:`FramePoses.T_judged`), NaN
            or None: none.
        motion : (float, float)
            Tracked: the judged body's :func:`pose_motion` at ``t_s`` (mm, deg).
        offset_s : float
            Tracked: distance to the nearest tracker sample (s), for the report.
        poses : numpy.ndarray, shape (K, 4, 4), optional
            Tracked: the tools' poses kept with the view (default: ``T``).
        """
        c = self.criteria
        if self.tracked:
            if T is None or not np.all(np.isfinite(T)):
                return self._reject("no tracked pose")
            if not (motion[0] < c.still_mm and motion[1] < c.still_deg):
                return self._reject("moving")
            if not self._pose_distinct(T):
                return self._reject("too close to a view kept")
        if t_s < self._next_scan_s - 1e-6:  # (frame times carry rounding of their ns clock)
            return self._reject("between scans")
        self._next_scan_s = t_s + c.scan_interval_s
        imgs = images()
        self._check_size(imgs, label)
        try:
            obs = self.detect(imgs)
        except DetectionError as exc:
            self.last_failure = str(exc)
            return self._reject("not detected")
        self.n_detected += 1
        if not self.tracked and not self._image_distinct(obs):
            return self._reject("too close to a view kept")
        T = None if T is None else np.asarray(T)
        kept = _Kept(float(t_s), label, obs, T, float(offset_s), T if poses is None else np.asarray(poses))
        self.kept.append(kept)
        return "kept"

    def _reject(self, why: str) -> str:
        self.counts[why] += 1
        return why

    def _check_size(self, imgs, label: str) -> None:
        size = (int(imgs[0].shape[1]), int(imgs[0].shape[0]))
        if self.image_size is None:
            self.image_size = size
        elif size != self.image_size:
            raise InputError(
                f"frame {label} is {size[0]}x{size[1]} px but earlier frames are "
                f"{self.image_size[0]}x{self.image_size[1]}: calibrate one camera at one resolution"
            )

    def _pose_distinct(self, T: np.ndarray) -> bool:
        c = self.criteria
        return not views_too_close([k.T for k in self.kept], T, c.min_change_deg, c.min_change_mm).any()

    def _image_distinct(self, obs) -> bool:
        ids, uv = np.asarray(obs.ids), np.asarray(obs.image_points, float)
        for k in self.kept:
            common, a, b = np.intersect1d(np.asarray(k.obs.ids), ids, return_indices=True)
            if len(common) < 4:
                continue
            d = np.asarray(k.obs.image_points, float)[a] - uv[b]
            if np.sqrt(np.max(np.sum(d**2, axis=1))) < self.criteria.min_change_px:
                return False
        return True

    def spread(self) -> list:
        """The kept views, thinned evenly over time to at most ``max_views``."""
        n, m = len(self.kept), self.criteria.max_views
        if n <= m:
            return list(self.kept)
        idx = np.unique(np.round(np.linspace(0, n - 1, m)).astype(int))
        return [self.kept[i] for i in idx]
