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

__all__ = ["AlignedPoses", "align_poses_to_frames", "export_session_seq_mha"]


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
