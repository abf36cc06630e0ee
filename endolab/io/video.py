"""OpenCV video capture (index, file or URL) with host timestamps, and a video file writer: the only
``cv2.VideoCapture`` / ``cv2.VideoWriter`` users.

``grab()`` then ``retrieve()``, with ``t_grab_ns`` taken when ``grab()`` returns (the closest host
proxy of the end of exposure) and ``CAP_PROP_POS_MSEC`` kept when the backend provides it
(backend-dependent, spec C.6). The capture settings (width, height, fps, pixel format) are requests:
:meth:`Capture.describe` reports what the device granted (``cv2``'s ``get`` after ``set``).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np

from ..errors import DeviceError, InputError
from .tracking import EndOfStream

__all__ = ["Capture", "VideoFileWriter", "BACKENDS", "backend_code", "check_capture_options"]

#: Backend names accepted by :class:`Capture` (and ``endolab record --backend``) -> ``cv2.CAP_*`` name.
BACKENDS = {
    "any": "CAP_ANY",
    "v4l2": "CAP_V4L2",
    "ffmpeg": "CAP_FFMPEG",
    "gstreamer": "CAP_GSTREAMER",
    "dshow": "CAP_DSHOW",
    "msmf": "CAP_MSMF",
    "avfoundation": "CAP_AVFOUNDATION",
}


def backend_code(backend) -> int | None:
    """The ``cv2.CAP_*`` constant of ``backend`` (a name of :data:`BACKENDS`, an int, or None).

    Raises
    ------
    InputError
        ``backend`` is neither a known name nor an int.
    """
    if backend is None or (isinstance(backend, int) and not isinstance(backend, bool)):
        return backend
    import cv2

    name = BACKENDS.get(str(backend).lower())
    if name is None or not hasattr(cv2, name):
        raise InputError(f"backend must be one of {sorted(BACKENDS)} (or a cv2.CAP_* int); got {backend!r}")
    return int(getattr(cv2, name))


def check_capture_options(width=None, height=None, fps=None, fourcc=None) -> dict:
    """Validate requested capture settings; returns them as ``{name: value}`` (None dropped).

    Parameters
    ----------
    width, height : int, optional
        Frame size (px), >= 1.
    fps : float, optional
        Frame rate (Hz), finite and > 0.
    fourcc : str, optional
        Four ASCII characters, e.g. ``"MJPG"``, ``"YUYV"``.

    Raises
    ------
    InputError
        Naming the option that is not usable.
    """
    out = {}
    for name, value in (("width", width), ("height", height)):
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise InputError(f"{name} must be a whole number of pixels >= 1; got {value!r}")
        out[name] = int(value)
    if fps is not None:
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (0 < fps < math.inf):
            raise InputError(f"fps must be a finite number of frames per second > 0; got {fps!r}")
        out["fps"] = float(fps)
    if fourcc is not None:
        if (
            not isinstance(fourcc, str)
            or len(fourcc) != 4
            or not fourcc.isascii()
            or not fourcc.isprintable()
        ):
            raise InputError(f"fourcc must be four ASCII characters such as 'MJPG' or 'YUYV'; got {fourcc!r}")
        out["fourcc"] = fourcc
    return out


def _fourcc_text(code: float) -> str:
    c = int(code)
    text = "".join(chr((c >> (8 * i)) & 0xFF) for i in range(4))
    return text if c > 0 and text.isprintable() else ""


def _why_not_opened(source, backend) -> str:
    if isinstance(source, str) and "://" not in source and not Path(source).exists():
        return "no such file"
    where = "OpenCV's default backend" if backend is None else f"backend {backend}"
    return f"{where} could not open it"


class Capture:
    """An opened ``cv2.VideoCapture``.

    Parameters
    ----------
    source : int or str
        Device index (``0``, or ``"0"``), file path, or URL (``rtsp://``, ``http://``).
    backend : str or int, optional
        A name of :data:`BACKENDS` (``"v4l2"``, ``"ffmpeg"``, ``"any"`` ...) or a ``cv2.CAP_*``
        constant; default: OpenCV's choice.
    width, height : int, optional
        Requested frame size (px).
    fps : float, optional
        Requested frame rate (Hz).
    fourcc : str, optional
        Requested pixel format, e.g. ``"MJPG"`` for USB grabbers at 1080p30.

    The device may not honour a request; :meth:`describe` says what it granted.

    Raises
    ------
    InputError
        An option is not usable (named in the message).
    DeviceError
        The camera cannot be opened.
    """

    def __init__(
        self,
        source,
        *,
        backend=None,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        fourcc: str | None = None,
    ):
        import cv2

        self._cv2 = cv2
        self.requested = check_capture_options(width, height, fps, fourcc)
        code = backend_code(backend)
        if isinstance(source, str) and source.isdigit():
            source = int(source)
        if not isinstance(source, (int, str, os.PathLike)) or isinstance(source, bool):
            raise InputError(f"video source must be a device index, a file path or a URL; got {source!r}")
        source = os.fspath(source) if isinstance(source, os.PathLike) else source
        self.source, self.backend = source, backend
        self.cap = cv2.VideoCapture(source) if code is None else cv2.VideoCapture(source, code)
        if not self.cap.isOpened():
            self.cap.release()
            raise DeviceError(
                f"cannot open camera {source}: {_why_not_opened(source, backend)}; check the "
                "index/path/URL, that no other program holds it, or pass --backend"
            )
        if "fourcc" in self.requested:
            self.cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*self.requested["fourcc"]))
        for name, prop in (
            ("width", cv2.CAP_PROP_FRAME_WIDTH),
            ("height", cv2.CAP_PROP_FRAME_HEIGHT),
            ("fps", cv2.CAP_PROP_FPS),
        ):
            if name in self.requested:
                self.cap.set(prop, float(self.requested[name]))
        # a regular file: it ends, and has no "now" (a device path such as /dev/video0 is not one)
        self.is_file = isinstance(source, str) and "://" not in source and os.path.isfile(source)

    def grab(self) -> int:
        """Grab the next frame (not decoded yet); returns ``t_grab_ns`` (host monotonic ns).

        Two cameras grabbed one after the other, then retrieved, are as close in time as the host
        allows (the decoding of the first does not delay the second's grab).

        Raises
        ------
        EndOfStream
            A file has no more frames.
        DeviceError
            A camera or stream stopped delivering frames.
        """
        if not self.cap.grab():
            if self.is_file:
                raise EndOfStream(f"video file {self.source!r} has no more frames")
            raise DeviceError(f"video source {self.source!r} stopped delivering frames (unplugged?)")
        return time.monotonic_ns()

    def retrieve(self) -> tuple[np.ndarray, int, float | None]:
        """Decode the grabbed frame: ``(image BGR (H, W, 3) uint8, t_retrieve_ns, t_backend_ms or None)``."""
        ok, image = self.cap.retrieve()
        t_ret = time.monotonic_ns()
        if not ok or image is None:
            raise DeviceError(f"video source {self.source!r}: a grabbed frame could not be decoded")
        pos = self.cap.get(self._cv2.CAP_PROP_POS_MSEC)
        if image.ndim == 2:
            image = np.repeat(image[:, :, None], 3, axis=2)
        return image, t_ret, (float(pos) if pos and pos > 0 else None)

    def read(self) -> tuple[np.ndarray, int, int, float | None]:
        """Next frame: ``(image BGR (H, W, 3) uint8, t_grab_ns, t_retrieve_ns, t_backend_ms or None)``.

        Raises
        ------
        EndOfStream
            A file has no more frames.
        DeviceError
            A camera or stream stopped delivering frames.
        """
        t_grab = self.grab()
        image, t_ret, pos = self.retrieve()
        return image, t_grab, t_ret, pos

    @property
    def nominal_fps(self) -> float:
        """The frame rate the device reports (Hz); 0 if it reports none."""
        return float(self.cap.get(self._cv2.CAP_PROP_FPS) or 0.0)

    def describe(self) -> dict:
        """What the device granted (``get`` after ``set``), beside what was requested.

        Returns
        -------
        dict
            ``source``, ``backend`` (OpenCV's name), granted ``width``, ``height`` (px),
            ``nominal_fps`` (Hz, 0 if unknown), ``fourcc`` (``""`` if unknown), ``requested`` (the
            settings asked for) and ``not_granted`` (the names of those the device did not grant).
        """
        cv2 = self._cv2
        granted = {
            "width": int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            "height": int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            "fps": float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0),
            "fourcc": _fourcc_text(self.cap.get(cv2.CAP_PROP_FOURCC)),
        }
        not_granted = [
            k
            for k, v in self.requested.items()
            if (
                abs(granted[k] - v) > 0.01 * v
                if k == "fps"
                else (granted[k].upper() != v.upper() if k == "fourcc" else granted[k] != v)
            )
        ]
        return {
            "source": str(self.source),
            "backend": self.cap.getBackendName(),
            "width": granted["width"],
            "height": granted["height"],
            "nominal_fps": granted["fps"],
            "fourcc": granted["fourcc"],
            "requested": dict(self.requested),
            "not_granted": not_granted,
        }

    def close(self) -> None:
        self.cap.release()


class VideoFileWriter:
    """Write BGR frames to a video file (``cv2.VideoWriter``); a context manager.

    For test cameras: a file rendered by the simulator, read back through :class:`Capture` as a real
    camera is. ``"FFV1"`` (default) is lossless, so a rendered dot keeps its sub-pixel centre;
    ``"MJPG"`` is what most USB grabbers send. The frames go to a temporary file beside ``path``,
    renamed to ``path`` by :meth:`close`; leaving the ``with`` block by an exception deletes it.

    Parameters
    ----------
    path : str or Path
        ``.avi`` or ``.mkv`` (its folder is created if missing).
    fps : float
        Nominal frame rate (Hz) written in the file.
    size : tuple of int
        ``(width, height)`` (px) of every frame.
    fourcc : str
    """

    def __init__(self, path, fps: float, size, *, fourcc: str = "FFV1"):
        import cv2

        check_capture_options(width=int(size[0]), height=int(size[1]), fps=fps, fourcc=fourcc)
        self.path, self.size = Path(path), (int(size[0]), int(size[1]))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._part = self.path.with_name(f"{self.path.stem}.part{self.path.suffix}")
        self._w = cv2.VideoWriter(str(self._part), cv2.VideoWriter_fourcc(*fourcc), float(fps), self.size)
        if not self._w.isOpened():
            self._w.release()
            self._part.unlink(missing_ok=True)
            raise InputError(f"cannot write video {self.path} with fourcc {fourcc!r}: try 'MJPG' and .avi")
        self.n_frames = 0

    def write(self, image) -> None:
        """Append one frame, (H, W, 3) uint8 BGR or (H, W) uint8, of the writer's size."""
        img = np.asarray(image)
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        if img.dtype != np.uint8 or img.shape != (self.size[1], self.size[0], 3):
            raise InputError(
                f"frame must be ({self.size[1]}, {self.size[0]}, 3) uint8; got {img.dtype} {img.shape}"
            )
        self._w.write(np.ascontiguousarray(img))
        self.n_frames += 1

    def close(self) -> None:
        """Finish the file and rename it to ``path`` (idempotent)."""
        self._w.release()
        if self._part.exists():
            os.replace(self._part, self.path)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:  # a failed write leaves no half-written video
            self._w.release()
            self._part.unlink(missing_ok=True)
