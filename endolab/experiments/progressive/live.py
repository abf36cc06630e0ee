"""Paper 002 from a real stereo camera: the tracker polled at each capture, the stereo pair read from an
:class:`endolab.acquire.VideoSource` whose :meth:`~endolab.acquire.VideoSource.read_views` gives
``(left, right)`` (a :class:`~endolab.acquire.SplitVideoSource` of one side-by-side / top-bottom
device, or a :class:`~endolab.acquire.StereoVideoSource` of two).

Each view's ``roi_px`` window is cut around the dot found in the full image (the darkest spot of the
smoothed image: a dark dot on a bright plate, as in the paper), so the rest of the pipeline
(:func:`~.calibration.measure_dots`) is the one the recorded and simulated sources feed.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ...errors import InputError
from .calibration import Acquisition, StereoRig
from .params import Params

__all__ = ["dot_window", "camera_acquisition"]


def dot_window(gray: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``size`` x ``size`` window around the darkest spot of a full image.

    Parameters
    ----------
    gray : numpy.ndarray, shape (H, W) uint8
    size : int
        Window side (px), at most ``min(H, W)``.

    Returns
    -------
    window : numpy.ndarray, shape (size, size) uint8
    origin : numpy.ndarray, shape (2,) int
        Its top-left pixel ``(u, v)``, even (the simulator's ray lattice stays aligned).
    """
    h, w = gray.shape
    if size > min(h, w):
        raise InputError(f"roi_px ({size}) is larger than the camera's image ({w}x{h})")
    smooth = ndimage.uniform_filter(gray.astype(np.float32), size=max(3, size // 8))
    v, u = np.unravel_index(int(np.argmin(smooth)), smooth.shape)
    o = 2 * np.round((np.array([u, v]) - size / 2) / 2).astype(int)
    o = np.clip(o, 0, [w - size, h - size])
    return gray[o[1] : o[1] + size, o[0] : o[0] + size].copy(), o


def _gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        return img
    return np.round(img[..., :3] @ np.array([0.114, 0.587, 0.299])).astype(np.uint8)  # BGR -> luma


def _poll(tracker, kind: str, i: int, t_s: float, trigger):
    """One tracker frame for capture ``i`` of ``kind``: at scene time ``t_s`` on an emulator's virtual
    clock, else when ``trigger(kind, i)`` returns (a pedal, ``input``) -- a real device's pace."""
    poll_at = getattr(tracker, "poll_at", None)
    if poll_at is not None:
        return poll_at(t_s)
    if trigger is not None:
        trigger(kind, i)
    return tracker.poll_latest()


def camera_acquisition(
    params: Params,
    tracker,
    camera,
    *,
    rig: StereoRig,
    frames: dict,
    rate_hz: float,
    trigger=None,
    truth: dict | None = None,
) -> Acquisition:
    """Poll the tracker at every capture and read a stereo pair at every view.

    Parameters
    ----------
    params : Params
        ``roi_px``: the window cut around the dot.
    tracker : endolab.acquire.TrackerSource
        Reports tools ``scope`` and ``pointer``; started and stopped here.
    camera : endolab.acquire.VideoSource
        Two views per :meth:`~endolab.acquire.VideoSource.read_views` (left, right); one pair is read
        per scope view, in order. Started and stopped here.
    rig : StereoRig
        The stereo calibration of ``camera``.
    frames : dict
        Capture schedule (:func:`~.simulation.capture_frames`): tracker frame numbers of ``pivot``,
        ``probe`` and ``view``; captures are taken in time order.
    rate_hz : float
        Tracker frame rate (Hz) of ``frames``.
    trigger : callable, optional
        ``trigger(kind, i)`` before each capture of a tracker without a virtual clock.
    truth : dict, optional
        Ground truth when it is known (a simulated scene).

    Returns
    -------
    Acquisition
        ``source="live"``; the base pair is the first view's full images.
    """
    order = sorted((int(n), kind, i) for kind, ns in frames.items() for i, n in enumerate(ns))
    poses = {k: [None] * len(v) for k, v in frames.items()}
    views = [None] * len(frames["view"])
    with tracker, camera:
        if len(camera.cams) != 2:
            raise InputError(f"paper 002 needs a stereo camera (two views); this one has {camera.cams}")
        for n, kind, i in order:
            poses[kind][i] = _poll(tracker, kind, i, (n + 0.5) / rate_hz, trigger)
            if kind == "view":
                views[i] = tuple(_gray(f.image) for f in camera.read_views())
    rl, ol = zip(*(dot_window(v[0], params.roi_px) for v in views), strict=True)
    rr, orr = zip(*(dot_window(v[1], params.roi_px) for v in views), strict=True)

    def stack(kind, tool):
        return np.array([f.pose(tool) for f in poses[kind]])

    return Acquisition(
        "live",
        rig,
        stack("view", "scope"),
        stack("pivot", "pointer"),
        stack("probe", "pointer"),
        np.array(rl),
        np.array(rr),
        np.array(ol),
        np.array(orr),
        views[0][0],
        views[0][1],
        truth=dict(truth or {}),
    )
