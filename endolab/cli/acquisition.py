"""``endolab devices | record | replay | verify | emulate``: trackers, sessions and the NDI emulator."""

from __future__ import annotations

import argparse
import sys

from ..errors import InputError
from ..io.video import BACKENDS
from .acquisition_plus import (
    add_plus_tracker_options,
    add_plus_video_options,
    check_file_limits,
    plus_tracker,
    plus_video,
    replays_a_file,
)

__all__ = [
    "add_acquisition_commands",
    "add_tracker_options",
    "add_camera_options",
    "add_video_options",
    "capture_options",
    "tool_specs",
    "tracker_source",
    "capture_source",
    "live_source_given",
    "start_camera",
    "record_from_args",
    "stop_on_signals",
    "progress_line",
    "positive_float",
    "positive_int",
]


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0 (seconds, a rate, a factor)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0; got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a number > 0; got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An argparse type: a whole number >= 1 (a count)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1; got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1; got {text!r}")
    return value


def _fourcc(text: str) -> str:
    """An argparse type: a pixel format of four ASCII characters (``MJPG``, ``YUYV``)."""
    if len(text) != 4 or not text.isascii() or not text.isprintable():
        raise argparse.ArgumentTypeError(f"must be four characters such as MJPG or YUYV; got {text!r}")
    return text


def _devices(args) -> int:
    from ..io.ndi import probe
    from ..io.ndi.ports import system_comports

    ports = system_comports()
    urls = [] if args.no_probe else [p.device for p in ports]
    urls += args.probe or []
    for p in ports:
        sys.stdout.write(f"{p.device:<20} {p.description} {p.hwid}\n")
    if not ports:
        sys.stdout.write("no serial ports found\n")
    for url in urls:
        r = probe(url, timeout_s=args.timeout)
        verdict = f"NDI {r.apirev} {r.freeze_tag or ''}".strip() if r.found else "no NDI device"
        sys.stdout.write(f"probe {url}: {verdict}\n")
    return 0


def progress_line(p: dict) -> None:
    """The recording's progress on one stderr line (``record_session``'s ``progress``)."""
    states = " ".join(f"{k}={v}" for k, v in p["states"].items())
    st = p.get("stats", {})
    extra = (
        f" crc={st.get('crc_errors', 0)} timeouts={st.get('timeouts', 0)}"
        f" reconnects={st.get('reconnects', 0)}"
    )
    sys.stderr.write(
        f"\r{p['elapsed_s']:7.1f} s  polls {p['polls']:>7}  {p['rate_hz']:6.1f} Hz  "
        f"video {p['video_frames']:>6}  {states}{extra if st else ''}   "
    )
    sys.stderr.flush()


def add_tracker_options(p, *, tool: bool = True) -> None:
    """The tracker options of ``endolab record`` (and of ``calibrate``'s live form): ``--url``, ``--tool``
    (unless ``tool`` is False: the parser has its own), ``--baud``, ``--emulate``, ``--scenario``, and
    the PLUS sources ``--igtl``, ``--igtl-name``, ``--igtl-timeout``, ``--plus-file``
    (:mod:`.acquisition_plus`)."""
    p.add_argument("--url", help="tracker: serial port or socket://host:8765")
    if tool:
        p.add_argument(
            "--tool", action="append", metavar="NAME[=ROM]", help="tool to track (repeat); .rom for PVWR"
        )
    p.add_argument("--baud", type=int, default=115200, help="tracker: serial baud rate (115200)")
    p.add_argument(
        "--emulate", metavar="DEVICE", help="record from the emulator (aurora, spectra, vicra, vega)"
    )
    p.add_argument("--scenario", help="emulator scenario file")
    add_plus_tracker_options(p, positive_float)


def add_camera_options(p, fps_help: str = "camera frame rate to request (Hz)") -> None:
    """``--fps --width --height --fourcc --backend``: what to ask of a camera (``--video SRC``), and
    ``--video-paced`` for a file standing in for one."""
    p.add_argument("--fps", type=positive_float, help=fps_help)
    p.add_argument("--width", type=positive_int, help="camera frame width to request (px)")
    p.add_argument("--height", type=positive_int, help="camera frame height to request (px)")
    p.add_argument("--fourcc", type=_fourcc, help="camera pixel format to request, e.g. MJPG or YUYV")
    p.add_argument(
        "--backend",
        choices=sorted(BACKENDS),
        help="OpenCV capture backend (default: OpenCV's choice); the manifest records what was granted",
    )
    p.add_argument(
        "--video-paced",
        action="store_true",
        help="--video is a file standing in for a camera: deliver its frames at its frame rate",
    )


def add_video_options(p, *, layout: str | None = "--stereo", fps_help: str | None = None) -> None:
    """The camera options of ``endolab record`` (and of ``calibrate``'s live form): ``--video``,
    ``--video-right``, ``--igtl-image``, the one-device stereo split (option ``layout``; None: the parser
    has its own) and :func:`add_camera_options`."""
    p.add_argument("--video", metavar="SRC", help="camera: device index, file or URL")
    add_plus_video_options(p)
    p.add_argument(
        "--video-right", metavar="SRC", help="stereo from two devices: the right camera (--video is the left)"
    )
    if layout is not None:
        p.add_argument(
            layout,
            choices=("side-by-side", "top-bottom"),
            help="stereo from one device: split each --video frame into views 'left' and 'right'",
        )
    add_camera_options(p, *([fps_help] if fps_help else []))


def tool_specs(specs) -> list:
    """``--tool NAME[=ROM]`` options as ToolSpecs; a missing or foreign .rom is refused before anything
    connects."""
    from ..io.ndi import ToolSpec

    return [ToolSpec.parse(spec) for spec in specs or []]


def capture_options(args) -> dict:
    """The ``CaptureVideoSource`` keywords of the camera options (:func:`add_camera_options`)."""
    return {
        "backend": args.backend,
        "width": args.width,
        "height": args.height,
        "fps": args.fps,
        "fourcc": args.fourcc,
        "paced": args.video_paced,
    }


def _trackers_given(args) -> list[str]:
    options = ("url", "emulate", "igtl", "plus_file")
    return [f"--{k.replace('_', '-')}" for k in options if getattr(args, k, None)]


def live_source_given(args) -> bool:
    """True when a tracker or a camera to record from is given (calibrate's live form)."""
    return bool(_trackers_given(args) or getattr(args, "video", None) or getattr(args, "igtl_image", None))


def tracker_source(args, tools=(), *, names_select: bool = False):
    """The tracker of ``--url``, ``--emulate``, ``--igtl`` or ``--plus-file``, or None if none is given.

    Parameters
    ----------
    args : argparse.Namespace
        With the options of :func:`add_tracker_options`.
    tools : sequence of str
        ``NAME[=ROM]`` specs to load onto a tracker given by ``--url``.
    names_select : bool
        With ``--emulate``, a spec without ``=ROM`` only selects one of the emulator's tools (calibrate's
        ``--tool NAME``) instead of being refused.
    """
    from ..acquire import EmulatedTrackerSource, LiveTrackerSource

    tools = [t for t in tools or () if t]
    given = _trackers_given(args)
    if len(given) > 1:
        got = " and ".join(given)
        raise InputError(f"give one tracker: --url, --emulate, --igtl or --plus-file; got {got}")
    if args.igtl or args.plus_file or getattr(args, "igtl_name", None):
        return plus_tracker(args, tools, names_select=names_select)
    if args.emulate:
        if any("=" in t for t in tools) or (tools and not names_select):
            raise InputError(
                "--tool loads tool definitions onto a tracker given by --url; the emulator's tools come "
                "from its device profile and --scenario: drop --tool or use --url"
            )
        return EmulatedTrackerSource(args.emulate, scenario=args.scenario)
    if not args.url:
        return None
    return LiveTrackerSource(args.url, tool_specs(tools), baud=args.baud)


def capture_source(args, layout: str | None, tracker=None):
    """The camera of ``--video``: one device, split in software by ``layout``, or two (``--video-right``);
    or the images of ``--igtl-image`` (on ``tracker``'s connection) or of ``--plus-file``; None without
    any of them."""
    from ..acquire import CaptureVideoSource, SplitVideoSource, StereoVideoSource

    plus = plus_video(args, layout, tracker)
    if plus is not None or getattr(args, "plus_file", None):
        return plus
    if args.video is None:
        if args.video_right is not None:
            raise InputError("--video-right is the right camera of a pair: give the left one with --video")
        return None
    opts = capture_options(args)
    if args.video_right is not None:
        if layout:
            raise InputError(
                "--video-right is a second device: do not also split one device's frames (--stereo, --split)"
            )
        return StereoVideoSource(
            CaptureVideoSource(args.video, cam="left", **opts),
            CaptureVideoSource(args.video_right, cam="right", **opts),
        )
    if layout:
        return SplitVideoSource(CaptureVideoSource(args.video, **opts), layout)
    return CaptureVideoSource(args.video, **opts)


def start_camera(video, args) -> None:
    """Open the camera before the tracker's slower bring-up: a wrong ``--video`` fails at once, named."""
    from ..errors import DeviceError

    try:
        video.start()
    except DeviceError as exc:
        which = "--video/--video-right" if args.video_right is not None else "--video"
        which = "--igtl" if getattr(args, "igtl_image", None) else which
        raise DeviceError(f"{which}: {exc}") from None


def record_from_args(
    args, root, tracker, video, *, note=lambda summary: "", progress: bool = True, **options
):
    """Open the camera first (a wrong ``--video`` fails at once), record for ``--duration`` (progress on
    stderr unless ``--quiet`` or ``progress`` is False: a caller with its own live line), and print the
    session's line; returns the ``RecordingSummary``.

    ``options`` go to :func:`endolab.acquire.record_session`; ``note(summary)`` ends the line. A PLUS
    file's sources (``--plus-file``) are recorded whole instead
    (:func:`endolab.acquire.plus_files.record_plus_sources`). With a publisher (``calibrate --publish``)
    each tracked tool's pose is published as it is recorded (:func:`.publish.live_poses`).
    """
    from ..acquire import record_session
    from ..acquire.plus_files import record_plus_sources
    from .publish import live_poses

    if replays_a_file(tracker, video):
        check_file_limits(args)
        summary = record_plus_sources(root, tracker, video, session_id=options.get("session_id"))
    else:
        if video is not None:
            start_camera(video, args)
        line = None if (args.quiet or not progress) else progress_line
        options["on_poll"] = live_poses(args, options.get("on_poll"))
        summary = record_session(root, tracker, video, duration_s=args.duration, progress=line, **options)
        if not args.quiet:  # end the live line (the progress or the caller's)
            sys.stderr.write("\n")
    sys.stdout.write(
        f"session {summary.path}: {summary.n_polls} polls, {summary.n_video_frames} video frames, "
        f"{summary.duration_s:.1f} s, stopped by {summary.stopped_by}{note(summary)}\n"
    )
    return summary


def _interrupt(*_):
    raise KeyboardInterrupt


def stop_on_signals() -> None:
    """Ctrl-C (even when started with SIGINT ignored) and SIGTERM end a recording cleanly."""
    import signal

    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)


def _record(args) -> int:
    from ..acquire import SimulatedVideoSource

    stop_on_signals()

    tracker = tracker_source(args, args.tool)
    video = capture_source(args, args.stereo, tracker)
    if tracker is None and not (args.plus_file and video is not None):
        raise InputError(
            "record needs --url URL (a serial port or socket://host:8765), --emulate DEVICE, "
            "--igtl HOST:PORT or --plus-file FILE"
        )
    if video is None and args.simulate_video:
        video = SimulatedVideoSource(fps=args.fps or 30.0)
    stop = None if (args.duration or args.polls) else __import__("threading").Event()
    summary = record_from_args(args, args.out, tracker, video, n_polls=args.polls, stop=stop, wire=args.wire)
    if args.wire:
        sys.stdout.write(f"wire transcript {summary.path / 'tracker' / 'ndi0.wire.jsonl'}\n")
    if video is not None and summary.n_video_frames:
        _alignment(summary.path, tracker.dev if tracker is not None else "ndi0")
    return 0


def _alignment(session, dev: str = "ndi0") -> None:
    """Print the timestamp alignment of a session's cameras and tracker (``measure_alignment``)."""
    from ..acquire import measure_alignment

    for line in measure_alignment(session, dev=dev).lines():
        sys.stdout.write(f"timing {line}\n")


def _wire_summary(session_path, dev: str) -> None:
    from ..io.ndi.link import summarize_transcript

    path = session_path / "tracker" / f"{dev}.wire.jsonl"
    if not path.exists():
        sys.stdout.write(f"no wire transcript for {dev} in this session (record it with --wire)\n")
        return
    w = summarize_transcript(path)
    span = (w["t_last_ns"] - w["t_first_ns"]) * 1e-9 if w["records"] else 0.0

    def top(d, n=8):
        items = list(d.items())
        text = ", ".join(f"{k} {v}" for k, v in items[:n])
        return text + (f", ... ({len(items) - n} more)" if len(items) > n else "")

    sys.stdout.write(
        f"wire {path.relative_to(session_path)}: {w['bytes_h2d']} bytes host->device, "
        f"{w['bytes_d2h']} bytes device->host over {span:.1f} s\n"
        f"  commands  {top(w['commands']) or '-'}\n"
        f"  replies   {top(w['replies']) or '-'}\n"
    )
    if w["bad_crc"] or w["unframed_bytes"]:
        sys.stdout.write(
            f"  damaged   {w['bad_crc']} replies failed their CRC, {w['unframed_bytes']} bytes unframed\n"
        )


def _replay(args) -> int:
    import numpy as np

    from ..acquire import ReplayTrackerSource, export_session_seq_mha
    from ..io.seqfile import write_ndi_csv
    from ..io.session import Session

    session = Session(args.session, damaged="readable" if args.readable else "refuse")
    sys.stdout.write(f"session {session.path}: {session.ending}\n")  # how it ended comes first
    src = ReplayTrackerSource(
        session, args.dev, mode="realtime" if args.realtime else "asfast", speed=args.speed
    )
    frames = []
    try:
        with src:
            for i, f in enumerate(src):
                frames.append(f)
                if not args.quiet and i % 100 == 0:
                    sys.stderr.write(f"\rframe {i + 1}/{len(src)}   ")
    except KeyboardInterrupt:
        sys.stderr.write("\ninterrupted\n")
    sys.stderr.write("\n")
    tools = list(dict.fromkeys(n for f in frames for n in f.tools))
    for tool in tools:
        states = [f.state[f.index(tool)] for f in frames if tool in f.tools]
        ok = np.mean([s == "OK" for s in states]) if states else 0.0
        sys.stdout.write(f"{tool:<12} {len(states):>7} samples  {100 * ok:5.1f} % OK\n")
    for problem in session.problems:  # only with --readable: damage refuses the session otherwise
        sys.stdout.write(f"damaged: {problem}\n")
    if args.wire:
        _wire_summary(src.session.path, args.dev)
    if args.alignment:
        _alignment(src.session)
    if args.export_mha:
        export_session_seq_mha(src.session, args.export_mha, dev=args.dev, cam=args.cam)
        sys.stdout.write(f"wrote {args.export_mha}\n")
    if args.export_csv:
        write_ndi_csv(args.export_csv, frames)
        sys.stdout.write(f"wrote {args.export_csv}\n")
    return 0


def _verify(args) -> int:
    from ..io.session import Session
    from .failures import EXIT

    session = Session(args.session, damaged="readable")
    sys.stdout.write(f"session {session.path}: {session.ending}\n")
    problems = session.verify()
    for note in session.notes:
        sys.stdout.write(f"note: {note}\n")
    for problem in problems:
        sys.stdout.write(f"damaged: {problem}\n")
    if problems:
        sys.stdout.write(f"{len(problems)} problems: the session is damaged\n")
        return EXIT["data"]
    checked = (
        "checked against the manifest's sizes, sha256 hashes and counts"
        if session.finalised
        else ("not closed, so without sizes or hashes to check against")
    )
    sys.stdout.write(f"whole: every line and video frame reads; files {checked}\n")
    return 0


def _emulate(args) -> int:
    from ..io.emulator import run
    from .emulate import options_from

    return run(options_from(args))


def add_acquisition_commands(sub) -> None:
    """Add ``devices``, ``record``, ``replay``, ``verify`` and ``emulate`` to the sub-command parsers."""
    dev = sub.add_parser("devices", help="list serial ports and probe them for NDI trackers")
    dev.add_argument(
        "--probe", action="append", metavar="URL", help="also probe this URL (pty, socket://host:port)"
    )
    dev.add_argument("--no-probe", action="store_true", help="list ports without probing them")
    dev.add_argument("--timeout", type=positive_float, default=0.3, help="probe timeout per port (s)")
    dev.set_defaults(func=_devices)

    rec = sub.add_parser("record", help="record a tracker (and a camera) into a crash-safe session folder")
    rec.add_argument("--out", required=True, help="parent folder of the new session")
    add_tracker_options(rec)
    add_video_options(rec, fps_help="camera frame rate to request (Hz; simulated camera: 30 by default)")
    rec.add_argument("--simulate-video", action="store_true", help="record the simulated camera (at --fps)")
    rec.add_argument("--duration", type=positive_float, help="seconds to record (default: until Ctrl-C)")
    rec.add_argument("--polls", type=positive_int, help="tracker polls to record")
    rec.add_argument(
        "--wire",
        action="store_true",
        help="also keep the wire transcript tracker/<dev>.wire.jsonl: every byte sent to and received "
        "from the tracker, with its host time (JSON lines: t_ns, dir h2d|d2h, b64). For bug reports, "
        "and to check or replay a session byte for byte; 'endolab replay SESSION --wire' summarises it. "
        "It grows by about 0.4 kB per poll of 4 tools",
    )
    rec.add_argument("--quiet", action="store_true", help="no progress line")
    rec.set_defaults(func=_record)

    rep = sub.add_parser("replay", help="play a recorded session back; summarise or export it")
    rep.add_argument("session", help="session folder")
    rep.add_argument("--dev", default="ndi0")
    rep.add_argument("--realtime", action="store_true", help="pace frames as recorded")
    rep.add_argument("--speed", type=positive_float, default=1.0, help="real-time speed factor")
    rep.add_argument("--export-mha", help="write a PLUS .seq.mha")
    rep.add_argument("--cam", help="camera to resample tracking to in the .seq.mha")
    rep.add_argument("--export-csv", help="write NDI-style CSV")
    rep.add_argument(
        "--wire",
        action="store_true",
        help="summarise the session's wire transcript (recorded with 'record --wire'): bytes each way, "
        "commands by name, replies by kind (binary, OKAY, ERRORxx, WARNINGxx), damaged replies",
    )
    rep.add_argument(
        "--alignment",
        action="store_true",
        help="measure the timestamp alignment of the cameras and the tracker: each stream's rate and "
        "jitter, each camera's offset to the nearest tracker poll and to the first camera",
    )
    rep.add_argument(
        "--readable",
        action="store_true",
        help="replay what is intact of a damaged session (listing the damage) instead of refusing it",
    )
    rep.add_argument("--quiet", action="store_true")
    rep.set_defaults(func=_replay)

    ver = sub.add_parser(
        "verify",
        help="check a session: files against the manifest's sizes and sha256 hashes, every line and frame; "
        "one line per problem, exit status 5 if damaged",
    )
    ver.add_argument("session", help="session folder")
    ver.set_defaults(func=_verify)

    from .emulate import add_emulator_arguments

    emu = sub.add_parser("emulate", help="run the NDI device emulator (pty or TCP) until Ctrl-C")
    add_emulator_arguments(emu)
    emu.set_defaults(func=_emulate)
