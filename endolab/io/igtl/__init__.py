"""OpenIGTLink: a client that keeps every message, a server that publishes endolab's results, a PlusServer
stand-in for tests, and the protocol's framing and CRC-64 (``docs/openigtlink.md``).

Public API
----------
IgtlClient(host, port) -- reader thread; transforms() / images(device) queues; clock offset; stats
IgtlServer(port=18944, host="127.0.0.1") -- send_transform(name, T), send_image(name, image), send_transforms
IgtlSender("host:18944") -- the same, pushed to a server (3D Slicer's OpenIGTLinkIF server connector)
PlusPeer(poses, rate_hz=, image=, fps=) -- replays poses and frames as PlusServer sends them
crc64(data), crc64_path(n_bytes) -- the ECMA-182 CRC of OpenIGTLink (numpy for large bodies)
pack(msg, header_version=, message_id=, metadata=), parse_header, decode -- framing around pyigtl
"""

try:
    import pyigtl  # noqa: F401
except ImportError as exc:  # an optional extra
    raise ImportError("endolab's OpenIGTLink support needs pyigtl: pip install 'endolab[igtl]'") from exc

from .client import IgtlClient, RawImage, TransformSample, parse_host_port
from .clock import ClockOffset, ClockOffsetEstimator
from .crc64 import crc64, crc64_path
from .peer import PlusPeer, sample_and_hold
from .publish import IgtlSender, Publisher
from .server import IgtlServer
from .wire import DEFAULT_PORT, decode, pack, parse_header

__all__ = [
    "IgtlClient",
    "RawImage",
    "TransformSample",
    "parse_host_port",
    "ClockOffset",
    "ClockOffsetEstimator",
    "crc64",
    "crc64_path",
    "PlusPeer",
    "sample_and_hold",
    "IgtlServer",
    "IgtlSender",
    "Publisher",
    "DEFAULT_PORT",
    "decode",
    "pack",
    "parse_header",
]
