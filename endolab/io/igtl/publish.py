"""Publishing endolab's results over OpenIGTLink, either way round: listening or pushing.

3D Slicer's OpenIGTLinkIF connects either way: a *client* connector to endolab's
:class:`~endolab.io.igtl.server.IgtlServer` (endolab listens), or a *server* connector (Slicer listens,
port 18944 by default) to which :class:`IgtlSender` connects and pushes. Both are a :class:`Publisher`:
``send_transform(name, T)`` sends a ``TRANSFORM`` named ``name`` (in Slicer a linear transform node whose
"to parent" matrix is endolab's ``T_parent_child``, mm), ``send_image(name, image)`` an ``IMAGE`` (8-bit
grey, or BGR sent as RGB), ``send_transforms({name: T})`` each transform of a calibration record.
"""

from __future__ import annotations

import time

import numpy as np
import pyigtl

from ... import se3
from ...errors import DeviceError, InputError
from .client import IgtlClient, parse_host_port
from .wire import check_device_name, pack

__all__ = ["Publisher", "IgtlSender"]


class Publisher:
    """What both publishers send; a subclass provides ``send_message(msg, metadata=, message_id=)``."""

    def send_message(self, msg, *, metadata: dict | None = None, message_id: int = 0):  # pragma: no cover
        raise NotImplementedError

    def send_transform(
        self, name: str, T, *, status: str = "OK", timestamp_s: float | None = None, message_id: int = 0
    ):
        """Send ``T`` (4, 4), e.g. ``T_tracker_cam`` (mm), as a TRANSFORM named ``name`` (at most 20 bytes).

        ``status`` other than ``"OK"`` sends the identity with PlusServer's invalid-transform metadata
        (``TransformStatus``, ``TransformValid``; header v2 only).
        """
        T = se3.check_T(T, name) if status == "OK" else np.eye(4)
        msg = pyigtl.TransformMessage(T, timestamp=_now(timestamp_s), device_name=name)
        meta = {"TransformStatus": status, "TransformValid": "1" if status == "OK" else "0"}
        return self.send_message(msg, metadata=meta, message_id=message_id)

    def send_image(
        self, name: str, image, *, bgr: bool = True, timestamp_s: float | None = None, message_id: int = 0
    ):
        """Send an 8-bit image (H, W) grey or (H, W, 3) colour as an IMAGE named ``name``.

        A colour image is BGR (OpenCV's order) unless ``bgr=False``; it is sent as RGB, the order of
        OpenIGTLink's 3-component images (PlusServer, Slicer). Pixel spacing 1 mm, identity position.
        """
        a = np.asarray(image)
        if a.dtype != np.uint8 or not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
            raise InputError(f"image must be (H, W) or (H, W, 3) uint8; got {a.dtype} {a.shape}")
        if a.ndim == 3 and bgr:
            a = a[..., ::-1]
        stamp = _now(timestamp_s)
        msg = pyigtl.ImageMessage(np.ascontiguousarray(a[None]), timestamp=stamp, device_name=name)
        return self.send_message(msg, message_id=message_id)

    def send_transforms(self, transforms: dict, *, timestamp_s: float | None = None) -> list[str]:
        """Send every transform of ``transforms`` (name -> (4, 4), e.g. a calibration record's), each as
        a TRANSFORM under its name; returns the names sent.

        Raises
        ------
        InputError
            A name longer than the 20 bytes of the header's device name (checked for all before any
            is sent), or a matrix that is not rigid.
        """
        for name in transforms:
            check_device_name(name)
        stamp = _now(timestamp_s)
        for name, T in transforms.items():
            self.send_transform(name, T, timestamp_s=stamp)
        return list(transforms)


class IgtlSender(Publisher):
    """A client that pushes messages to an OpenIGTLink server: 3D Slicer's OpenIGTLinkIF *server*
    connector (Slicer's default, port 18944), or any server that takes messages from its clients.

    Parameters
    ----------
    host_port : str
        ``"host:port"`` of the server (port 18944 when omitted).
    header_version : {1, 2}
        Version of the messages sent; v2 (Slicer 4.8 and later, PlusServer) carries PLUS's transform
        status metadata.
    connect_timeout_s : float

    What the server sends back (a STATUS, its own transforms) is read and kept by the underlying
    :class:`~endolab.io.igtl.client.IgtlClient`, so that it never blocks on a full socket.
    """

    def __init__(self, host_port: str, *, header_version: int = 2, connect_timeout_s: float = 5.0):
        if header_version not in (1, 2):
            raise InputError(f"header_version must be 1 or 2; got {header_version!r}")
        self.host, self.port = parse_host_port(host_port)
        self.header_version = header_version
        self.client = IgtlClient(self.host, self.port, connect_timeout_s=connect_timeout_s, handshake=False)
        self._started = False

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def start(self) -> IgtlSender:
        """Connect (idempotent).

        Raises
        ------
        DeviceError
            Nothing listens at the address.
        """
        if self._started:
            return self
        try:
            self.client.start()
        except DeviceError as exc:
            raise DeviceError(
                f"cannot connect to an OpenIGTLink server at {self.address} to publish to ({exc.__cause__}); "
                f"in 3D Slicer: OpenIGTLinkIF, add a connector of type server on port {self.port} and "
                "activate it"
            ) from None
        self._started = True
        return self

    def stop(self) -> None:
        """Close the connection (idempotent)."""
        self.client.close()
        self._started = False

    def __enter__(self) -> IgtlSender:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def send_message(self, msg, *, metadata: dict | None = None, message_id: int = 0) -> int:
        """Send a pyigtl message; returns host ``time.monotonic_ns()`` just before the send.

        Raises
        ------
        DeviceError
            The server closed the connection (or the send failed).
        """
        check_device_name(msg.device_name)
        if not self._started:
            raise InputError("the sender is not started; use it in a 'with' block or call start()")
        data = pack(msg, header_version=self.header_version, message_id=message_id, metadata=metadata)
        if self.client.error is not None:
            raise DeviceError(f"the OpenIGTLink server at {self.address} is gone: {self.client.error}")
        t = time.monotonic_ns()
        try:
            self.client.send(data)
        except OSError as exc:
            raise DeviceError(f"sending to the OpenIGTLink server at {self.address} failed: {exc}") from exc
        return t


def _now(timestamp_s: float | None) -> float:
    return time.time() if timestamp_s is None else float(timestamp_s)
