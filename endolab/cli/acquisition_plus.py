"""The PLUS options of ``endolab record`` and ``calibrate``'s live form: ``--igtl HOST:PORT`` (PlusServer's
or 3D Slicer's OpenIGTLink stream), ``--plus-file FILE`` (a PLUS recording), ``--igtl-name PLUSNAME=TOOL``
(either's tool names), ``--igtl-image DEVICE`` (the camera from the stream's IMAGE messages).

:mod:`.acquisition`'s ``tracker_source`` and ``capture_source`` call these, so every command that takes
the tracker and camera options takes these too.
"""

from __future__ import annotations

import argparse

from ..errors import InputError

__all__ = [
    "add_plus_tracker_options",
    "add_plus_video_options",
    "plus_names",
    "plus_tracker",
    "plus_video",
    "replays_a_file",
    "check_file_limits",
]


def _plus_name(text: str) -> tuple[str, str]:
    """An argparse type: ``PLUSNAME=TOOL``."""
    plus, sep, tool = text.partition("=")
    if not (sep and plus.strip() and tool.strip()):
        raise argparse.ArgumentTypeError(f"must be PLUSNAME=TOOL, e.g. ProbeToReference=scope; got {text!r}")
    return plus.strip(), tool.strip()


def add_plus_tracker_options(p, seconds, *, sources: bool = True) -> None:
    """``--igtl``, ``--igtl-name`` (alias ``--plus-name``), ``--igtl-timeout`` and ``--plus-file``;
    ``seconds`` is the argparse type of a duration; ``sources=False``: not ``--igtl`` and ``--plus-file``
    (the parser has its own)."""
    if sources:
        p.add_argument(
            "--igtl",
            metavar="HOST:PORT",
            help="tracker from an OpenIGTLink server: PlusServer, 3D Slicer (port 18944 if omitted)",
        )
    p.add_argument(
        "--igtl-name",
        "--plus-name",
        dest="igtl_name",
        action="append",
        type=_plus_name,
        metavar="PLUSNAME=TOOL",
        help="--igtl/--plus-file: a PLUS transform as an endolab tool (repeat), e.g. "
        "ProbeToReference=scope (--igtl's default; --plus-file's: each transform under its PLUS name)",
    )
    p.add_argument(
        "--igtl-timeout",
        type=seconds,
        default=5.0,
        metavar="S",
        help="--igtl: fail when no named transform (or image) came for S seconds (5)",
    )
    if sources:
        p.add_argument(
            "--plus-file",
            metavar="FILE",
            help="tracker and camera from a PLUS recording (.seq.mha, .seq.nrrd, .mhd, .nhdr): every frame",
        )


def add_plus_video_options(p) -> None:
    """``--igtl-image DEVICE``."""
    p.add_argument(
        "--igtl-image",
        metavar="DEVICE",
        help="--igtl: the camera is the server's IMAGE stream of DEVICE (PlusServer: Image_Reference)",
    )


def plus_names(args) -> dict | None:
    """``--igtl-name`` as ``{PLUS name: tool}``, or None when not given."""
    pairs = getattr(args, "igtl_name", None)
    if not pairs:
        return None
    names = dict(pairs)
    if len(names) != len(pairs):
        raise InputError(f"--igtl-name names a PLUS transform twice: {[p for p, _ in pairs]}")
    return names


def _check_tools(args, tools, names_select: bool, names) -> None:
    """``--tool`` with a PLUS source: only ``NAME`` to pick one of its tools (calibrate), never a .rom."""
    if not tools:
        return
    if any("=" in t for t in tools) or not names_select:
        raise InputError(
            "--tool loads tool definitions onto a tracker given by --url; the tools of --igtl and "
            "--plus-file are their PLUS transforms: name them with --igtl-name PLUSNAME=TOOL"
        )
    if names is not None and args.igtl and any(t not in names.values() for t in tools):
        raise InputError(f"--tool {tools[0]} is not a tool of --igtl-name {sorted(names.values())}")


def plus_tracker(args, tools=(), *, names_select: bool = False):
    """The tracker of ``--igtl`` or ``--plus-file``; None when neither is given (or the file holds no
    transform).

    Raises
    ------
    InputError
        ``--tool NAME=ROM`` (PLUS sources take no tool definitions), a bad ``--igtl`` address.
    """
    names = plus_names(args)
    if not (args.igtl or args.plus_file):
        if names is not None:
            raise InputError("--igtl-name maps the transforms of --igtl or --plus-file: give one of them")
        return None
    _check_tools(args, tools, names_select, names)
    dev = getattr(args, "dev", None)  # calibrate's --dev names the tracker it reads back
    if args.plus_file:
        from ..acquire.plus_files import plus_file_sources

        return plus_file_sources(args.plus_file, names, dev=dev or "ndi0", video=False)[0]
    from ..acquire.igtl import IgtlTrackerSource

    return IgtlTrackerSource(
        args.igtl, names, dev=dev or "igtl0", timeout_s=args.igtl_timeout, names_option="--igtl-name"
    )


def plus_video(args, layout: str | None, tracker):
    """The camera of ``--igtl-image`` (on ``tracker``'s connection when it is ``--igtl``'s) or of
    ``--plus-file`` (its images; split by ``layout``); None when neither gives one."""
    image = getattr(args, "igtl_image", None)
    if image is not None and not args.igtl:
        raise InputError("--igtl-image names an IMAGE device of an OpenIGTLink server: give --igtl HOST:PORT")
    if image is None and not args.plus_file:
        return None
    if args.video is not None or args.video_right is not None:
        what = "--igtl-image" if image else "--plus-file"
        raise InputError(f"{what} is the camera: drop --video/--video-right (or {what})")
    if args.plus_file:
        from ..acquire.plus_files import plus_file_sources

        video = plus_file_sources(args.plus_file, video=True)[1]
    else:
        from ..acquire.igtl import IgtlTrackerSource, IgtlVideoSource

        if isinstance(tracker, IgtlTrackerSource):
            video = tracker.video_source(image, timeout_s=args.igtl_timeout)
        else:
            video = IgtlVideoSource(args.igtl, image, timeout_s=args.igtl_timeout)
    if video is not None and layout:
        from ..acquire import SplitVideoSource

        video = SplitVideoSource(video, layout)
    return video


def replays_a_file(tracker, video) -> bool:
    """True when the sources are a PLUS file's (recorded whole, not as live streams)."""
    from ..acquire import PlusFileTrackerSource, PlusFileVideoSource, SplitVideoSource

    inner = video.inner if isinstance(video, SplitVideoSource) else video
    return isinstance(tracker, PlusFileTrackerSource) or isinstance(inner, PlusFileVideoSource)


def check_file_limits(args) -> None:
    """``--plus-file`` is read whole: refuse the options that limit a live recording."""
    given = [f"--{k}" for k in ("duration", "polls", "views") if getattr(args, k, None) is not None]
    given += [f"--{k}" for k in ("wire", "guide") if getattr(args, k, False)]
    if given:
        raise InputError(f"--plus-file records every frame of the file: drop {', '.join(given)}")
