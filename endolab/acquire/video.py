"""Video sources behind one interface: OpenCV capture (index, file, URL), a simulated camera, a replay.

Each :meth:`VideoSource.read` returns a :class:`VideoFrame`: a BGR image (H, W, 3) uint8 with the
host's monotonic timestamps (ns) of its capture.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.session import Session
from ..io.tracking import EndOfStream
from ..io.video import Capture, backend_code, check_capture_options
from ._stream import Stream

__all__ = [
    "VideoFrame",
    "VideoSource",
    "CaptureVideoSource",
    "SimulatedVideoSource",
    "ReplayVideoSource",
    "test_pattern",
]


@dataclass(frozen=True)
class VideoFrame:
    """One video frame: camera name, index, BGR image (H, W, 3) uint8, host grab/retrieve times (ns)."""

    cam: str
    index: int
    image: np.ndarray
    t_grab_ns: int
    t_retrieve_ns: int


class VideoSource(Stream, ABC):
    """A source of video frames; use as a context manager."""

    cam: str = "cam0"

    def start(self) -> None:
        """Open the source."""
        return None

    @abstractmethod
    def read(self) -> VideoFrame:
        """The next frame; :class:`~endolab.io.tracking.EndOfStream` when a finite source ends."""

    def read_latest(self) -> VideoFrame:
        """The frame the camera shows now, for a capture on demand; default :meth:`read`.

        A device that buffers frames while nobody reads (V4L2, most USB grabbers) would otherwise hand
        out a frame from before the capture was asked for: :class:`CaptureVideoSource` drops them.
        """
        return self.read()

    def stop(self) -> None:
        """Release the source (idempotent)."""
        return None

    def describe(self) -> dict:
        return {"kind": "video", "source": type(self).__name__}

    @property
    def cams(self) -> tuple[str, ...]:
        """The camera names :meth:`read_views` returns frames of, in order (one: ``(cam,)``)."""
        return (self.cam,)

    def read_views(self) -> tuple[VideoFrame, ...]:
        """One frame per camera of :attr:`cams` (a stereo source: left and right); default ``(read(),)``."""
        return (self.read(),)

    def describe_cam(self, cam: str) -> dict:
        """The manifest entry of camera ``cam`` (one of :attr:`cams`); default :meth:`describe`."""
        return self.describe()

    def _next(self):
        return self.read()


class CaptureVideoSource(VideoSource):
    """``cv2.VideoCapture`` of a device index, file or URL: a real camera (or a file read as one).

    Parameters
    ----------
    source : int or str
        Device index, file path or URL.
    cam : str
        Camera name in the session.
    backend : str or int, optional
        ``"v4l2"``, ``"ffmpeg"``, ``"any"`` ... (:data:`~endolab.io.video.BACKENDS`) or ``cv2.CAP_*``.
    width, height : int, optional
        Requested frame size (px).
    fps : float, optional
        Requested frame rate (Hz).
    fourcc : str, optional
        Requested pixel format (``"MJPG"``, ``"YUYV"`` ...).
    paced : bool
        A video file only: deliver its frames at the file's nominal frame rate, counted from the first
        :meth:`grab` (as a camera would), instead of as fast as they decode. For a file that stands in
        for a camera beside a live tracker. Frame ``n``'s ``t_grab_ns`` is when it is due (the
        stand-in camera's capture time), not when the file's demuxer and decoder -- which a file's
        grab runs -- let it go; :meth:`follow_pace` puts a second file on the same schedule.

    The options are checked here (an :class:`~endolab.errors.InputError` names the bad one) before
    anything is opened; :meth:`describe` reports what the device granted once started.
    """

    def __init__(
        self,
        source,
        *,
        cam: str = "cam0",
        backend=None,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        fourcc: str | None = None,
        paced: bool = False,
    ):
        check_capture_options(width, height, fps, fourcc)
        backend_code(backend)
        self.source, self.cam, self.paced = source, cam, bool(paced)
        self.options = {"backend": backend, "width": width, "height": height, "fps": fps, "fourcc": fourcc}
        self.capture: Capture | None = None
        self._n = 0
        self._t_grab: int | None = None
        self._period_ns: float | None = None
        self._t0_ns: int | None = None
        self._leader: CaptureVideoSource | None = None

    def start(self) -> None:
        """Open the device or file.

        Raises
        ------
        DeviceError
            It cannot be opened.
        InputError
            ``paced`` for a source that is not a file, or a file without a frame rate.
        """
        if self.capture is None:
            capture = Capture(self.source, **self.options)
            if self.paced:
                fps = capture.describe()["nominal_fps"]
                if not capture.is_file or not fps > 0:
                    capture.close()
                    why = "is not a video file" if not capture.is_file else "has no frame rate"
                    raise InputError(
                        f"cannot pace video source {self.source}: it {why}; pacing is for a video file "
                        "standing in for a camera (a camera delivers frames at its own rate)"
                    )
                self._period_ns, self._t0_ns = 1e9 / fps, None
            self.capture, self._n = capture, 0

    def _started(self) -> Capture:
        if self.capture is None:
            raise InputError("the video source is not started; use it in a 'with' block or call start()")
        return self.capture

    def grab(self) -> int:
        """Grab the next frame without decoding it; returns its ``t_grab_ns`` (host monotonic ns; paced:
        when the frame is due)."""
        capture = self._started()
        if self._period_ns is None:
            self._t_grab = capture.grab()
            return self._t_grab
        # paced: frame n is due n periods after the first grab (the leader's, with follow_pace)
        if self._t0_ns is None:
            lead = self._leader._t0_ns if self._leader is not None else None
            self._t0_ns = time.monotonic_ns() if lead is None else lead
        due = self._t0_ns + int(round(self._n * self._period_ns))
        delay = due - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay * 1e-9)
        capture.grab()
        self._t_grab = due
        return due

    def follow_pace(self, leader: CaptureVideoSource) -> None:
        """Pace this file on ``leader``'s schedule: frame ``n`` of both is due -- and stamped -- at the
        same time, counted from ``leader``'s first grab (two files standing in for the two cameras of a
        synchronised stereo pair, grabbed one after the other). Both must be ``paced``.
        """
        if not (self.paced and isinstance(leader, CaptureVideoSource) and leader.paced):
            raise InputError("follow_pace paces one paced video file on another paced one")
        self._leader = leader

    def retrieve(self) -> VideoFrame:
        """Decode the frame :meth:`grab` took."""
        if self._t_grab is None:
            raise InputError("retrieve() needs a grab() first")
        image, t_ret, _ = self._started().retrieve()
        t_grab, self._t_grab = self._t_grab, None
        self._n += 1
        return VideoFrame(self.cam, self._n - 1, image, t_grab, t_ret)

    def read(self) -> VideoFrame:
        self.grab()
        return self.retrieve()

    #: Most buffered frames :meth:`read_latest` drops before it takes one (V4L2 keeps 4 by default).
    MAX_STALE_FRAMES = 8

    def read_latest(self) -> VideoFrame:
        """The newest frame of a device or stream; a file's next frame (a file has no "now").

        Frames are grabbed until a grab has to wait for the camera -- at least half a frame period
        (``nominal_fps``, 30 Hz if the device reports none) -- or :attr:`MAX_STALE_FRAMES` were
        dropped; that frame is decoded. The dropped frames count in :attr:`VideoFrame.index`.
        """
        cap = self._started()
        if cap.is_file:
            return self.read()
        fps = cap.nominal_fps or 30.0
        for k in range(self.MAX_STALE_FRAMES + 1):
            t0 = time.monotonic_ns()
            if k:
                self._n += 1  # the frame grabbed before this one is dropped
            if (self.grab() - t0) * 1e-9 >= 0.5 / fps:
                break
        return self.retrieve()

    def stop(self) -> None:
        if self.capture is not None:
            self.capture.close()
            self.capture = None

    def describe(self) -> dict:
        d = {"kind": "video", "source": "capture", **(self.capture.describe() if self.capture else {})}
        return {**d, "paced": True} if self.paced else d


def test_pattern(t_s: float, width: int = 320, height: int = 240) -> np.ndarray:
    """A moving checkerboard (H, W, 3) uint8 at time ``t_s`` (s): the default simulated camera image."""
    y, x = np.mgrid[0:height, 0:width]
    shift = int(40 * t_s) % 64
    board = (((x + shift) // 32 + y // 32) % 2).astype(np.uint8) * 200 + 30
    return np.stack([board, np.roll(board, 8, axis=1), (x * 255 // max(width - 1, 1)).astype(np.uint8)], -1)


class SimulatedVideoSource(VideoSource):
    """A simulated camera: ``render(t_s) -> image (H, W, 3) uint8`` called at ``fps``.

    Parameters
    ----------
    render : callable, optional
        The camera hook, e.g. a wrapper of the simulator's renderer; default :func:`test_pattern`.
    fps : float
        Frame rate (Hz).
    n_frames : int, optional
        Stop after this many frames (None: endless).
    realtime : bool
        Pace frames at ``fps`` (True) or deliver them as fast as they render (False).
    """

    def __init__(
        self,
        render=None,
        *,
        fps: float = 30.0,
        n_frames: int | None = None,
        realtime: bool = True,
        cam: str = "cam0",
    ):
        if not fps > 0:
            raise InputError(f"fps must be > 0; got {fps!r}")
        self.render, self.fps, self.n_frames, self.realtime, self.cam = (
            render or test_pattern,
            float(fps),
            n_frames,
            realtime,
            cam,
        )
        self._n = 0
        self._t0 = time.monotonic()

    def start(self) -> None:
        self._n, self._t0 = 0, time.monotonic()

    def read(self) -> VideoFrame:
        if self.n_frames is not None and self._n >= self.n_frames:
            raise EndOfStream(f"simulated camera stopped after {self.n_frames} frames")
        t_s = self._n / self.fps
        if self.realtime:
            delay = self._t0 + t_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        image = np.asarray(self.render(t_s))
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise InputError(f"render must return a (H, W, 3) uint8 image; got {image.dtype} {image.shape}")
        t = time.monotonic_ns()
        self._n += 1
        return VideoFrame(self.cam, self._n - 1, image, t, t)

    def describe(self) -> dict:
        return {"kind": "video", "source": "simulated", "nominal_fps": self.fps}


class ReplayVideoSource(VideoSource):
    """The verified frames of one camera of a recorded session, with their recorded timestamps."""

    def __init__(self, session, cam: str = "cam0", *, mode: str = "asfast", speed: float = 1.0):
        self.session = session if isinstance(session, Session) else Session(Path(session))
        self.cam, self.mode, self.speed = cam, mode, float(speed)
        self._entries, self._i = [], 0

    def start(self) -> None:
        self._entries = self.session.video_index(self.cam)
        self._i, self._t0 = 0, time.monotonic()

    def __len__(self) -> int:
        return len(self._entries)

    def read(self) -> VideoFrame:
        if self._i >= len(self._entries):
            raise EndOfStream(f"replay of {self.cam} ended after {len(self._entries)} frames")
        e = self._entries[self._i]
        if self.mode == "realtime":
            delay = (
                self._t0 + (e.t_grab_ns - self._entries[0].t_grab_ns) * 1e-9 / self.speed - time.monotonic()
            )
            if delay > 0:
                time.sleep(delay)
        self._i += 1
        return VideoFrame(self.cam, e.i, self.session.read_image(self.cam, e), e.t_grab_ns, e.t_retrieve_ns)
