"""Temporal alignment of tracker poses to video frames, and session exports that need it (spec C.7, C.9).

For each video frame the tool's pose is interpolated at the frame's time (linear position, slerp
rotation: :func:`endolab.se3.interpolate_poses`) between the two nearest tracker samples -- but only
when both are OK and no further apart than ``max_gap_s``; otherwise the pose is NaN (a dropout is
never bridged silently). The distance to the nearest sample is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import as_float_array, check_positive
from ..errors import InputError
from ..io.seqfile import write_seq_mha
from ..io.session import Session
from ..se3 import interpolate_poses

__all__ = [
    "AlignedPoses",
    "align_poses_to_frames",
    "export_session_seq_mha",
    "StreamTiming",
    "AlignmentReport",
    "nearest_offsets",
    "measure_alignment",
]


@dataclass(frozen=True)
class AlignedPoses:
    """Poses at frame times.

    Attributes
    ----------
    T : numpy.ndarray, shape (M, 4, 4)
        Interpolated ``T_tracker_tool`` (mm); NaN where not bridgeable.
    valid : numpy.ndarray of bool, shape (M,)
    nearest_dt_s : numpy.ndarray, shape (M,)
        Distance (s) from each frame time to the nearest OK sample (inf if none).
    """

    T: np.ndarray
    valid: np.ndarray
    nearest_dt_s: np.ndarray


def align_poses_to_frames(
    t_pose_s, T_pose, t_frame_s, *, max_gap_s: float, offset_s: float = 0.0
) -> AlignedPoses:
    """Interpolate tracker poses at video frame times.

    Parameters
    ----------
    t_pose_s : array_like, shape (N,)
        Increasing sample times (s) on the same clock as ``t_frame_s``.
    T_pose : array_like, shape (N, 4, 4)
        ``T_tracker_tool`` samples (mm); NaN rows are dropouts.
    t_frame_s : array_like, shape (M,)
        Frame times (s).
    max_gap_s : float
        Largest allowed distance (s) between the two samples bracketing a frame (e.g. two tracker
        frame periods).
    offset_s : float
        Temporal calibration: added to the frame times (``t_tracker = t_frame + offset_s``).

    Returns
    -------
    AlignedPoses
    """
    t = as_float_array(t_pose_s, "t_pose_s", (None,))
    T = np.asarray(T_pose, float)
    if T.shape != (len(t), 4, 4):
        raise InputError(f"T_pose must have shape ({len(t)}, 4, 4) to match t_pose_s; got {T.shape}")
    tq = as_float_array(t_frame_s, "t_frame_s", (None,)) + float(offset_s)
    check_positive(max_gap_s, "max_gap_s")
    ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    t_ok, T_ok = t[ok], T[ok]
    out = np.full((len(tq), 4, 4), np.nan)
    nearest = np.full(len(tq), np.inf)
    if len(t_ok) < 2:
        return AlignedPoses(out, np.zeros(len(tq), bool), nearest)
    if np.any(np.diff(t_ok) <= 0):
        raise InputError("t_pose_s must be strictly increasing over OK samples; drop duplicated polls first")
    j = np.clip(np.searchsorted(t_ok, tq, side="right") - 1, 0, len(t_ok) - 2)
    inside = (tq >= t_ok[0]) & (tq <= t_ok[-1])
    bracket_ok = np.ones(len(tq), bool)
    # the two OK samples must be neighbours in the raw stream too (no MISSING sample between them)
    raw_index = np.flatnonzero(ok)
    bracket_ok &= (raw_index[j + 1] - raw_index[j]) == 1
    gap_ok = (t_ok[j + 1] - t_ok[j]) <= max_gap_s
    valid = inside & bracket_ok & gap_ok
    if valid.any():
        out[valid] = interpolate_poses(t_ok, T_ok, tq[valid])
    nearest = np.minimum(np.abs(tq - t_ok[j]), np.abs(t_ok[j + 1] - tq))
    return AlignedPoses(out, valid, nearest)


def export_session_seq_mha(
    session,
    path,
    *,
    dev: str = "ndi0",
    cam: str | None = None,
    tools=None,
    max_gap_s: float = 0.1,
    compress: bool = True,
):
    """Export a session to a PLUS ``.seq.mha``: tracking resampled to the video frames of ``cam``,
    or (without ``cam``) tracking only at the tracker's poll times.

    Returns
    -------
    pathlib.Path
    """
    s = session if isinstance(session, Session) else Session(session)
    frames = [f for f in s.tracker_frames(dev) if not f.dup.all()]
    names = list(tools) if tools is not None else list(dict.fromkeys(n for f in frames for n in f.tools))
    t_trk = np.array([f.t_rx_ns for f in frames], float) * 1e-9
    tracks = {
        n: np.stack([f.pose(n) if n in f.tools else np.full((4, 4), np.nan) for f in frames]) for n in names
    }
    if cam is None:
        t0 = t_trk[0] if len(t_trk) else 0.0
        fn = np.array([int(f.frame.max()) for f in frames], np.int64)
        return write_seq_mha(path, t_trk - t0, tracks, frame_numbers=fn)
    if cam not in s.cameras:
        raise InputError(f"cam {cam!r} is not a camera of {s.path}; its cameras are {s.cameras or 'none'}")
    entries = s.video_index(cam)
    if not entries:
        raise InputError(f"camera {cam!r} of {s.path} has no readable video frame to export")
    t_img = np.array([e.t_grab_ns for e in entries], float) * 1e-9
    aligned = {n: align_poses_to_frames(t_trk, T, t_img, max_gap_s=max_gap_s).T for n, T in tracks.items()}
    images = np.stack([s.read_image(cam, e) for e in entries]) if entries else None
    t0 = t_img[0] if len(t_img) else 0.0
    return write_seq_mha(
        path,
        t_img - t0,
        aligned,
        frame_numbers=np.array([e.i for e in entries]),
        images=images,
        compress=compress,
    )


@dataclass(frozen=True)
class StreamTiming:
    """The timing of one recorded stream (a camera or the tracker), on the host's monotonic clock.

    Attributes
    ----------
    name : str
    n : int
        Samples (frames or polls).
    rate_hz : float
        1 / median interval (Hz); NaN with fewer than two samples.
    jitter_ms : float
        Standard deviation of the intervals (ms).
    max_interval_ms : float
        Longest interval (ms): a stall or a dropped frame shows here.
    """

    name: str
    n: int
    rate_hz: float
    jitter_ms: float
    max_interval_ms: float


@dataclass(frozen=True)
class AlignmentReport:
    """How well the streams of a session line up in time.

    Attributes
    ----------
    streams : list of StreamTiming
        The tracker first, then each camera.
    offsets : dict
        ``{(a, b): {"n", "median_ms", "median_abs_ms", "max_abs_ms"}}``: for each frame of stream
        ``b``, its time minus that of the nearest sample of ``a`` (ms). Pairs: each camera against the
        tracker, and each further camera against the first (a stereo pair: left, right).
    """

    streams: list
    offsets: dict

    def lines(self) -> list[str]:
        """The report as text, one line per stream and per pair."""
        out = [
            f"{s.name:<10} {s.n:>7} samples  {s.rate_hz:7.2f} Hz  jitter {s.jitter_ms:6.2f} ms  "
            f"longest gap {s.max_interval_ms:7.1f} ms"
            for s in self.streams
        ]
        for (a, b), o in self.offsets.items():
            out.append(
                f"{b} - nearest {a}: median {o['median_ms']:+.2f} ms, |median| {o['median_abs_ms']:.2f} ms, "
                f"max |offset| {o['max_abs_ms']:.2f} ms over {o['n']} frames"
            )
        return out


def _timing(name: str, t_s: np.ndarray) -> StreamTiming:
    d = np.diff(t_s) * 1e3
    if len(d) == 0:
        return StreamTiming(name, len(t_s), float("nan"), float("nan"), float("nan"))
    med = float(np.median(d))
    return StreamTiming(
        name, len(t_s), 1e3 / med if med > 0 else float("inf"), float(np.std(d)), float(d.max())
    )


def nearest_offsets(t_ref_s, t_s) -> np.ndarray:
    """For each time of ``t_s``, its distance to the nearest time of ``t_ref_s``.

    Parameters
    ----------
    t_ref_s : array_like, shape (N,)
        Increasing reference times (s), N >= 1.
    t_s : array_like, shape (M,)
        Times (s) on the same clock.

    Returns
    -------
    numpy.ndarray, shape (M,)
        ``t_s - t_ref_s[nearest]`` (s), signed.
    """
    ref = as_float_array(t_ref_s, "t_ref_s", (None,))
    t = as_float_array(t_s, "t_s", (None,))
    if len(ref) == 0:
        raise InputError("t_ref_s is empty: nothing to measure offsets against")
    j = np.clip(np.searchsorted(ref, t), 1, max(len(ref) - 1, 1))
    lo, hi = ref[j - 1], ref[np.minimum(j, len(ref) - 1)]
    return np.where(np.abs(t - lo) <= np.abs(t - hi), t - lo, t - hi)


def measure_alignment(session, *, dev: str = "ndi0", cams=None) -> AlignmentReport:
    """Measure the timestamp alignment of a recorded session's cameras and tracker.

    Times are the host's: a camera frame's ``t_grab_ns`` (when ``grab()`` returned), a tracker poll's
    ``t_rx_ns`` (when its reply arrived). Polls that only repeated their previous frame are left out.

    Parameters
    ----------
    session : Session or str or Path
    dev : str
        The tracker (its polls are the reference of each camera); a session without it is measured
        between its cameras only.
    cams : sequence of str, optional
        Cameras to measure (default: all of the session's).

    Returns
    -------
    AlignmentReport

    Raises
    ------
    InputError
        A camera named is not in the session, or there are fewer than two streams with samples.
    """
    s = session if isinstance(session, Session) else Session(session)
    cams = list(s.cameras if cams is None else cams)
    for cam in cams:
        if cam not in s.cameras:
            raise InputError(
                f"cam {cam!r} is not a camera of {s.path}; its cameras are {s.cameras or 'none'}"
            )
    times = {}
    if dev in s.trackers:
        frames = [f for f in s.tracker_frames(dev) if not (len(f) and f.dup.all())]
        times[dev] = np.array([f.t_rx_ns for f in frames], float) * 1e-9
    for cam in cams:
        times[cam] = np.array([e.t_grab_ns for e in s.video_index(cam)], float) * 1e-9
    times = {k: v for k, v in times.items() if len(v)}
    if len(times) < 2:
        raise InputError(
            f"{s.path} has fewer than two streams with samples ({sorted(times)}): nothing to align"
        )
    pairs = [(dev, c) for c in cams if dev in times and c in times]
    present = [c for c in cams if c in times]
    pairs += [(present[0], c) for c in present[1:]]
    offsets = {}
    for a, b in pairs:
        d = nearest_offsets(times[a], times[b]) * 1e3
        offsets[(a, b)] = {
            "n": len(d),
            "median_ms": float(np.median(d)),
            "median_abs_ms": float(np.median(np.abs(d))),
            "max_abs_ms": float(np.abs(d).max()),
        }
    return AlignmentReport([_timing(k, v) for k, v in times.items()], offsets)
