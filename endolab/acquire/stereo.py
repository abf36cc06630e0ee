"""Stereo video behind the one :class:`~endolab.acquire.VideoSource` interface.

* :class:`SplitVideoSource`: one device that sends both views in one frame (side by side or top and
  bottom, as most stereo laparoscope towers and HDMI grabbers do), split in software. The two views
  of a frame share its grab and retrieve timestamps exactly.
* :class:`StereoVideoSource`: two devices (two :class:`~endolab.acquire.CaptureVideoSource`), grabbed
  one after the other and then decoded, each view with its own grab timestamp; how far apart they
  are is measured by :func:`endolab.acquire.measure_alignment` on the recorded session.

Both return ``(left, right)`` from :meth:`~endolab.acquire.VideoSource.read_views`, and
:func:`~endolab.acquire.record_session` records each view as its own camera.
"""

from __future__ import annotations

from ..errors import InputError
from ..io.tracking import EndOfStream
from .video import VideoFrame, VideoSource

__all__ = ["SplitVideoSource", "StereoVideoSource", "LAYOUTS", "split_frame"]

#: How a stereo frame holds its two views.
LAYOUTS = ("side-by-side", "top-bottom")


def split_frame(image, layout: str):
    """The two views of one stereo frame.

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W, 3) uint8
    layout : {"side-by-side", "top-bottom"}
        Side by side: left view in columns ``[0, W/2)``, right in ``[W/2, W)``; top-bottom: left view
        in rows ``[0, H/2)``, right in ``[H/2, H)``.

    Returns
    -------
    left, right : numpy.ndarray, shape (H, W/2, 3) or (H/2, W, 3)
        Contiguous copies.

    Raises
    ------
    InputError
        Unknown layout, or an odd width (height) that cannot be split in two equal views.
    """
    if layout not in LAYOUTS:
        raise InputError(f"layout must be one of {LAYOUTS}; got {layout!r}")
    axis = 1 if layout == "side-by-side" else 0
    n = image.shape[axis]
    if n % 2:
        what = "width" if axis else "height"
        raise InputError(
            f"a {layout} stereo frame needs an even {what}; got {image.shape[1]}x{image.shape[0]}"
        )
    h = n // 2
    if axis:
        return image[:, :h].copy(), image[:, h:].copy()
    return image[:h].copy(), image[h:].copy()


def _check_cams(cams) -> tuple[str, str]:
    cams = tuple(cams)
    if len(cams) != 2 or len(set(cams)) != 2 or not all(isinstance(c, str) and c for c in cams):
        raise InputError(f"cams must be two different camera names (left, right); got {cams!r}")
    return cams


class SplitVideoSource(VideoSource):
    """Split each frame of one video source into a left and a right view.

    Parameters
    ----------
    inner : VideoSource
        The device (e.g. :class:`~endolab.acquire.CaptureVideoSource` of the stereo tower's grabber).
    layout : {"side-by-side", "top-bottom"}
    cams : (str, str)
        Names of the left and right views in the session.

    :meth:`read` returns the whole frame as the device sent it (camera ``inner.cam``);
    :meth:`read_views` the two views, with the frame's index and timestamps.
    """

    def __init__(self, inner: VideoSource, layout: str = "side-by-side", *, cams=("left", "right")):
        if layout not in LAYOUTS:
            raise InputError(f"layout must be one of {LAYOUTS}; got {layout!r}")
        if not isinstance(inner, VideoSource):
            raise InputError(f"inner must be a VideoSource; got {type(inner).__name__}")
        self.inner, self.layout, self._cams = inner, layout, _check_cams(cams)
        self.cam = inner.cam

    @property
    def cams(self) -> tuple[str, ...]:
        return self._cams

    def start(self) -> None:
        self.inner.start()

    def stop(self) -> None:
        self.inner.stop()

    def read(self) -> VideoFrame:
        return self.inner.read()

    def read_views(self) -> tuple[VideoFrame, VideoFrame]:
        f = self.inner.read()
        left, right = split_frame(f.image, self.layout)
        return (
            VideoFrame(self._cams[0], f.index, left, f.t_grab_ns, f.t_retrieve_ns),
            VideoFrame(self._cams[1], f.index, right, f.t_grab_ns, f.t_retrieve_ns),
        )

    def describe(self) -> dict:
        return {**self.inner.describe(), "stereo": self.layout, "views": list(self._cams)}

    def describe_cam(self, cam: str) -> dict:
        return {**self.describe(), "view": "left" if cam == self._cams[0] else "right"}


class StereoVideoSource(VideoSource):
    """Two video sources as a stereo pair: both grabbed, then both decoded, at each read.

    Parameters
    ----------
    left, right : VideoSource
        Two devices; sources with ``grab()`` / ``retrieve()`` (:class:`~endolab.acquire.CaptureVideoSource`)
        are grabbed back to back before either is decoded, others are read in turn. Their ``cam``
        names are the session's camera names and must differ. Two paced video files are paced on one
        schedule, the left's (:meth:`~endolab.acquire.CaptureVideoSource.follow_pace`): frame ``n`` of
        both has one ``t_grab_ns``, as a synchronised pair's would.

    :meth:`read` returns the left view only; :meth:`read_views` both, each with its own timestamps.
    """

    def __init__(self, left: VideoSource, right: VideoSource):
        for side, src in (("left", left), ("right", right)):
            if not isinstance(src, VideoSource):
                raise InputError(f"{side} must be a VideoSource; got {type(src).__name__}")
        _check_cams((left.cam, right.cam))
        self.left, self.right = left, right
        self.cam = left.cam
        if all(getattr(s, "paced", False) for s in (left, right)):  # two files standing in for a pair
            right.follow_pace(left)

    @property
    def cams(self) -> tuple[str, ...]:
        return (self.left.cam, self.right.cam)

    def start(self) -> None:
        self.left.start()
        try:
            self.right.start()
        except BaseException:
            self.left.stop()
            raise

    def stop(self) -> None:
        try:
            self.left.stop()
        finally:
            self.right.stop()

    def read(self) -> VideoFrame:
        return self.read_views()[0]

    def read_views(self) -> tuple[VideoFrame, VideoFrame]:
        a, b = self.left, self.right
        if all(hasattr(s, "grab") and hasattr(s, "retrieve") for s in (a, b)):
            a.grab()
            try:
                b.grab()
            except EndOfStream:
                raise EndOfStream(f"the right camera {b.cam!r} ended before the left one") from None
            return a.retrieve(), b.retrieve()
        return a.read(), b.read()

    def describe(self) -> dict:
        return {"kind": "video", "source": "stereo", "views": list(self.cams)}

    def describe_cam(self, cam: str) -> dict:
        side = self.left if cam == self.left.cam else self.right
        return {**side.describe(), "stereo": "two devices", "views": list(self.cams)}
