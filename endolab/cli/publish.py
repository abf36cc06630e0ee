"""``endolab calibrate ... --publish HOST:PORT | --publish-port PORT``: send the result to 3D Slicer.

After the calibration file is written, each transform of its record (``T_scope_cam``, ``T_tracker_grid``,
``T_tool_tip`` ...) is sent as an OpenIGTLink TRANSFORM named as the transform; during a live recording
each tracked tool's pose is streamed as ``T_tracker_<tool>`` (at most 30 Hz), so that Slicer shows the
tools move and, once ``T_scope_cam`` arrives, the camera under ``T_tracker_scope``.

* ``--publish HOST:PORT``: endolab connects to Slicer's OpenIGTLinkIF *server* connector (Slicer's
  default: port 18944) and pushes (:class:`endolab.io.igtl.IgtlSender`);
* ``--publish-port PORT``: endolab listens on 127.0.0.1:PORT and Slicer connects with a *client*
  connector (:class:`endolab.io.igtl.IgtlServer`); the result waits up to ``--publish-wait`` seconds
  for a client.

The connection is made before any work, so a Slicer that is not listening fails the command at once.
"""

from __future__ import annotations

import functools
import sys
import time

from ..errors import DeviceError, InputError

__all__ = ["add_publish_options", "publishing", "publish_record", "live_poses"]

_LIVE_HZ = 30.0


def add_publish_options(p, seconds) -> None:
    """``--publish``, ``--publish-port``, ``--publish-wait`` (``seconds``: a duration's argparse type)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--publish",
        metavar="HOST:PORT",
        help="send the result's transforms over OpenIGTLink to a server: 3D Slicer's OpenIGTLinkIF server "
        "connector (port 18944); live: also each tool's pose as T_tracker_<tool>",
    )
    g.add_argument(
        "--publish-port",
        type=int,
        metavar="PORT",
        help="the same, listening on 127.0.0.1:PORT for OpenIGTLink clients (Slicer's client connector)",
    )
    p.add_argument(
        "--publish-wait",
        type=seconds,
        default=30.0,
        metavar="S",
        help="--publish-port: wait this long for a client before giving up on publishing (30 s)",
    )


def _open(args):
    """The publisher of the options, started; None without them."""
    if getattr(args, "publish", None):
        from ..io.igtl import IgtlSender

        return IgtlSender(args.publish).start()
    port = getattr(args, "publish_port", None)
    if port is None:
        return None
    if not 0 < port < 65536:
        raise InputError(f"--publish-port must be 1-65535; got {port}")
    from ..io.igtl import IgtlServer

    server = IgtlServer(port).start()
    if not args.quiet:
        sys.stderr.write(
            f"publishing on 127.0.0.1:{server.port}: connect 3D Slicer's OpenIGTLinkIF to it (a client "
            "connector)\n"
        )
    return server


def publishing(func):
    """Wrap a ``calibrate`` procedure: open the publisher first (``args.publisher``), close it at the end."""

    @functools.wraps(func)
    def run(args) -> int:
        args.publisher = _open(args)
        try:
            return func(args)
        finally:
            if args.publisher is not None:
                args.publisher.stop()

    return run


def _where(args) -> str:
    return args.publish or f"the client of 127.0.0.1:{args.publish_port}"


def publish_record(args, record) -> None:
    """Send every transform of ``record`` to the publisher of ``args`` (none: nothing) and say so."""
    pub = getattr(args, "publisher", None)
    if pub is None:
        return
    if not record.transforms:
        sys.stdout.write("published nothing: the calibration holds no transform\n")
        return
    if getattr(args, "publish_port", None) is not None and not pub.n_clients:
        if not args.quiet:
            sys.stderr.write(f"waiting up to {args.publish_wait:g} s for an OpenIGTLink client ...\n")
        if not pub.wait_for_client(args.publish_wait):
            raise DeviceError(
                f"{args.out} is written, but nothing was published: no OpenIGTLink client connected to "
                f"127.0.0.1:{pub.port} within {args.publish_wait:g} s (connect Slicer's OpenIGTLinkIF as a "
                "client, or push to its server with --publish HOST:PORT)"
            )
    try:
        names = pub.send_transforms(record.transforms)
    except DeviceError as exc:
        raise DeviceError(f"{args.out} is written, but publishing failed: {exc}") from None
    sys.stdout.write(f"published {', '.join(names)} over OpenIGTLink to {_where(args)}\n")


def live_poses(args, inner=None):
    """An ``on_poll`` tap that also streams each tracked tool's pose as ``T_tracker_<tool>`` (at most
    30 Hz; tools not tracked are left out); ``inner`` is called first. Without a publisher: ``inner``.
    A failed send ends the stream (one note on stderr), not the recording."""
    pub = getattr(args, "publisher", None)
    if pub is None:
        return inner
    state = {"next": 0.0, "on": True}

    def tap(frame) -> None:
        if inner is not None:
            inner(frame)
        now = time.monotonic()
        if not state["on"] or now < state["next"]:
            return
        state["next"] = now + 1.0 / _LIVE_HZ
        try:
            for tool, st in zip(frame.tools, frame.state, strict=True):
                name = f"T_tracker_{tool}"
                if st == "OK" and len(name.encode()) <= 20:
                    pub.send_transform(name, frame.pose(tool))
        except (DeviceError, InputError) as exc:
            state["on"] = False
            sys.stderr.write(f"note: stopped streaming the tools' poses: {exc}\n")

    return tap
