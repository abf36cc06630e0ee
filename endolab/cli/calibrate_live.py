"""``endolab calibrate PROCEDURE`` from a recorded session (``--session DIR``) or a live source.

Each procedure of :mod:`.calibrate` gains, beside its folder and file options:

* ``--session DIR`` (with ``--cam NAME``, ``--tool NAME``, ``--dev``; hand-eye's tracked board
  set-ups ``--board-tool NAME`` too): the views are picked from a session by
  :func:`endolab.acquire.session_views.select_views` (detected, still, distinct, at most
  ``--max-views``), the procedure computed by :mod:`endolab.acquire.calibrate_session`;
* the live form: the tracker and camera options of ``endolab record`` (the same definitions,
  :func:`.acquisition.add_tracker_options`, :func:`.acquisition.add_video_options`), which record a
  session -- kept in ``--keep-session DIR``, by default a new folder beside ``--out`` named after it --
  for ``--duration S``, until ``--views N`` usable views were counted
  (:class:`endolab.acquire.live_views.LiveViewCounter`), or until Ctrl-C, and then calibrate from it
  exactly as ``--session`` does.

Everything a run needs (the pattern, ``--camera``, ``--stereo``, ``--out``) is checked before anything
is recorded; a calibration that fails after the recording says where the recording was kept.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import EndolabError, InputError
from .acquisition import (
    add_tracker_options,
    add_video_options,
    live_source_given,
    positive_float,
    positive_int,
)

__all__ = ["add_view_options", "uses_views", "run_from_views", "require_files"]


@dataclass(frozen=True)
class _Procedure:
    tracked: bool = False  # the tool's poses are paired with the frames (needs a tracker live)
    stereo: bool = False  # two images per view
    video: bool = True  # needs a camera
    max_views: int | None = 30  # --max-views default (None: not an option)
    own: tuple = ()  # options the sub-command defines itself


_PROCEDURES = {
    "camera": _Procedure(),
    "hand-eye": _Procedure(tracked=True, own=("--tool", "--board-tool")),
    "stereo": _Procedure(stereo=True, own=("--split",)),
    "single-image": _Procedure(max_views=None),
    "invariant-point": _Procedure(tracked=True, stereo=True, max_views=60, own=("--tool",)),
    "pivot": _Procedure(tracked=True, video=False, max_views=None, own=("--tool", "--session", "--dev")),
}

_EXAMPLES = {
    "camera": """
  from a recorded session, or live (a session is recorded, kept, then calibrated):
  endolab calibrate camera --session sessions/2025-06-03T14-05-22Z_7f3a --chessboard 9x6 --square-mm 25 \\
      --out camera.json
  endolab calibrate camera --video 0 --width 1280 --height 720 --chessboard 9x6 --square-mm 25 \\
      --views 20 --out camera.json     (stops at 20 usable views; the session is kept beside camera.json)
""",
    "hand-eye": """
  from a recorded session (scope poses and video), or live:
  endolab calibrate hand-eye --session sessions/he-1 --tool scope --camera camera.json \\
      --chessboard 9x6 --square-mm 25 --out handeye.json --report handeye.html
  endolab calibrate hand-eye --url /dev/ttyUSB0 --tool scope=scope.rom --video 0 --camera camera.json \\
      --charuco 5x7 --square-mm 40 --marker-mm 20 --dictionary DICT_6X6_250 --views 15 \\
      --keep-session sessions/he-2 --out handeye.json
  endolab calibrate hand-eye --emulate spectra --scenario scene.json --video rendered.mkv --video-paced \\
      --camera camera.json --chessboard 9x6 --square-mm 25 --duration 12 --out he.json   (no hardware)
  # a tracked board (paper 001): the scope clamped, the board moved; or the scope moved, the board still
  endolab calibrate hand-eye --setup moving-board --session sessions/mb-1 --tool scope --board-tool board \\
      --camera camera.json --charuco 5x7 --square-mm 40 --marker-mm 20 --dictionary DICT_6X6_250 --out he.json
  endolab calibrate hand-eye --setup tracked-board --url /dev/ttyUSB0 --tool scope=scope.rom \\
      --board-tool board=board.rom --video 0 --camera camera.json --chessboard 9x6 --square-mm 25 \\
      --views 15 --out he.json
Session views: the moving body still (< --still-mm, --still-deg over +-0.1 s) at the frame's time -- the
scope (moving-scope, tracked-board) or the board relative to the scope (moving-board) -- each of its poses
distinct from the others, every tool tracked, the pattern found; the poses are interpolated at the
frame's time.
""",
    "stereo": """
  from a recorded session (cameras left and right, or one combined camera with --split), or live:
  endolab calibrate stereo --session sessions/st-1 --chessboard 9x6 --square-mm 25 --out stereo.yml
  endolab calibrate stereo --session sessions/tower --cam tower --split side-by-side --chessboard 9x6 \\
      --square-mm 25 --out stereo.json
  endolab calibrate stereo --video 0 --split side-by-side --chessboard 9x6 --square-mm 25 --views 20 \\
      --out stereo.json
""",
    "single-image": """
  from a recorded session (the frame with the most corners), or live:
  endolab calibrate single-image --session sessions/plate --charuco 40x40 --square-mm 3.2 \\
      --marker-mm 2.4 --dictionary DICT_4X4_1000 --out scope.json
  endolab calibrate single-image --video 0 --duration 5 --chessboard 9x6 --square-mm 25 --out c.json
""",
    "invariant-point": """
  from a recorded session (the dot detected and triangulated in each still view), or live:
  endolab calibrate invariant-point --session sessions/dot-1 --stereo stereo.json --tool scope \\
      --out handeye.json
  endolab calibrate invariant-point --url socket://10.0.0.2:8765 --tool scope=scope.rom --video 0 \\
      --split side-by-side --stereo stereo.json --views 40 --out handeye.json
""",
    "pivot": """
  live (a session is recorded, kept, then calibrated; end it with Ctrl-C or --duration):
  endolab calibrate pivot --url /dev/ttyUSB0 --tool pointer=pointer.rom --duration 30 --out tip.json
  endolab calibrate pivot --emulate aurora --scenario pivot.json --duration 10 --out tip.json
""",
}


def add_view_options(p, procedure: str) -> None:
    """Add the ``--session`` and live options of ``procedure`` to its parser ``p`` (and its examples)."""
    spec = _PROCEDURES[procedure]
    ses = p.add_argument_group(
        "from a recorded session", "the views are picked from a session written by 'endolab record'"
    )
    if "--session" not in spec.own:
        ses.add_argument("--session", metavar="DIR", help="a session recorded by 'endolab record'")
    if spec.video:
        ses.add_argument(
            "--cam",
            metavar="NAME",
            help="session: the camera (LEFT,RIGHT for stereo; default: the only one, or left,right)",
        )
        if "--split" not in spec.own:
            ses.add_argument(
                "--split",
                choices=("side-by-side", "top-bottom"),
                help="one camera's frames hold a stereo pair (session: --cam's; live: --video's)",
            )
    if "--dev" not in spec.own:
        ses.add_argument("--dev", default="ndi0", help="session: the tracker (ndi0)")
    if "--tool" not in spec.own:
        ses.add_argument("--tool", metavar="NAME[=ROM]", help="live --url: a tool to track (with its .rom)")
    if spec.max_views is not None:
        ses.add_argument(
            "--max-views",
            type=positive_int,
            default=spec.max_views,
            help=f"most views used, spread over the session ({spec.max_views})",
        )
    if spec.tracked and spec.video:
        ses.add_argument(
            "--still-mm", type=positive_float, default=1.0, help="largest motion of a still view (1)"
        )
        ses.add_argument("--still-deg", type=positive_float, default=0.5, help="... and rotation (0.5)")
    if procedure == "invariant-point":
        ses.add_argument("--stereo", metavar="FILE", help="the stereo calibration (from 'calibrate stereo')")
    live = p.add_argument_group(
        "live",
        "record a session from a tracker and a camera (the options of 'endolab record'), then "
        "calibrate from it; --tool NAME=ROM loads a passive tool onto --url's tracker",
    )
    add_tracker_options(live, tool=False)
    if spec.video:
        add_video_options(live, layout=None)
    live.add_argument(
        "--keep-session",
        metavar="DIR",
        help="where to keep the recording (default: beside --out, named after it)",
    )
    live.add_argument("--duration", type=positive_float, help="seconds to record (default: until Ctrl-C)")
    if spec.video:
        live.add_argument("--views", type=positive_int, help="stop once N usable views were recorded")
    if procedure == "hand-eye":
        live.add_argument(
            "--guide",
            action="store_true",
            help="guided: a view is taken whenever the scope is held still with the whole pattern in view, "
            "then a live line says which move lowers the predicted tip error most; stops at --tolerance-mm",
        )
        live.add_argument(
            "--tolerance-mm",
            type=positive_float,
            default=0.5,
            help="--guide: stop when the predicted RMS tip error is at most this (0.5 mm)",
        )
        live.add_argument(
            "--hold-s",
            type=positive_float,
            default=0.5,
            help="--guide: how long the scope is held still, the pattern in view, before a view is taken "
            "(0.5 s; at least 0.3)",
        )
    p.epilog = (p.epilog or "") + _EXAMPLES[procedure]


def _is_live(args) -> bool:
    return live_source_given(args)


def uses_views(args) -> bool:
    """True when the run reads a session or records one (not the folder and file form)."""
    return bool(getattr(args, "session", None) or _is_live(args))


def require_files(args, *names: str, live: str = "--video SRC, with --url or --emulate") -> None:
    """The folder form: every option of ``names`` is given, else one line naming the three forms."""
    missing = [n for n in names if getattr(args, n.lstrip("-").replace("-", "_")) is None]
    if missing:
        raise InputError(
            f"give {' and '.join(names)}, or a recorded session (--session DIR), or a live source ({live})"
        )


def _tool_name(args, option: str = "tool") -> str | None:
    spec = getattr(args, option, None)
    return spec.partition("=")[0] if spec else None


def _board_moves(args) -> bool:
    """hand-eye's moving-board set-up: the views are judged by the board relative to the scope."""
    return getattr(args, "setup", None) == "moving-board"


def _criteria(args):
    from ..acquire.view_rules import ViewCriteria

    kw = {}
    if getattr(args, "max_views", None) is not None:
        kw["max_views"] = args.max_views
    if getattr(args, "still_mm", None) is not None:
        kw.update(still_mm=args.still_mm, still_deg=args.still_deg)
    return ViewCriteria(**kw)


def _prepare(args, procedure: str) -> dict:
    """What the computation needs besides the session, checked before anything is recorded."""
    from ..io.calibration_files import read_calibration
    from .calibrate import _check_outputs, _pattern

    out = {}
    if procedure != "pivot" and procedure != "invariant-point":
        if args.chessboard is None and args.charuco is None:
            raise InputError("give the pattern: --chessboard COLSxROWS or --charuco SXxSY")
        out["pattern"] = _pattern(args)
    if procedure == "hand-eye":
        if args.board_poses is not None:
            raise InputError(
                "--board-poses reads a pose file; from a session or live, the board marker is a tracked "
                "tool: name it with --board-tool NAME (NAME=ROM with --url)"
            )
        from ..acquire.calibrate_session import check_session_setup

        out["method"] = check_session_setup(args.setup, args.method, _tool_name(args, "board_tool"))
        if getattr(args, "guide", False) and args.setup != "moving-scope":
            raise InputError(
                "--guide guides the moving-scope set-up (the scope moved, the pattern untracked); drop "
                f"--guide for --setup {args.setup}"
            )
        if args.camera is None:
            raise InputError("hand-eye from video needs the camera's calibration: --camera FILE")
        out["camera"] = read_calibration(args.camera).camera()
    if procedure == "invariant-point":
        if args.stereo is None:
            raise InputError("invariant-point from video needs the stereo calibration: --stereo FILE")
        out["stereo"] = read_calibration(args.stereo)
        if "T_right_left" not in out["stereo"].transforms:
            raise InputError(f"--stereo {args.stereo} is not a stereo calibration (it has no T_right_left)")
        out["stereo"].camera_right()  # refused here, before any recording, if it holds no right camera
    _check_outputs(args)
    return out


def _detector(procedure: str, inputs: dict):
    from ..acquire.calibrate_session import StereoDotDetector, StereoPatternDetector
    from ..acquire.view_rules import PatternDetector

    if procedure == "invariant-point":
        st = inputs["stereo"]
        return StereoDotDetector(st.camera(), st.camera_right(), st.transforms["T_right_left"])
    if procedure == "stereo":
        return StereoPatternDetector(inputs["pattern"])
    return PatternDetector(inputs["pattern"], absolute=procedure == "hand-eye")


def _compute(args, procedure: str, session, inputs: dict, select):
    from ..acquire import calibrate_session as cs

    sigma = (args.sigma_trans_mm, args.sigma_rot_rad) if hasattr(args, "sigma_trans_mm") else None
    if procedure == "camera":
        fix = {"fix_aspect_ratio": args.fix_aspect_ratio, "fix_principal_point": args.fix_principal_point}
        return cs.calibrate_camera_session(session, inputs["pattern"], select, n_dist=args.n_dist, **fix)
    if procedure == "hand-eye":
        cam_sigma = (args.camera_sigma_trans_mm, args.camera_sigma_rot_rad)
        return cs.calibrate_hand_eye_session(
            session,
            inputs["pattern"],
            inputs["camera"],
            inputs["method"],
            select,
            setup=args.setup,
            tracker_sigma=sigma,
            camera_sigma=cam_sigma,
            still_tol=(args.still_tol_mm, args.still_tol_deg),
        )
    if procedure == "stereo":
        return cs.calibrate_stereo_session(session, inputs["pattern"], select, n_dist=args.n_dist)
    if procedure == "single-image":
        return cs.calibrate_single_image_session(session, inputs["pattern"], select, models=args.model)
    if procedure == "invariant-point":
        return cs.calibrate_invariant_point_session(
            session,
            inputs["stereo"],
            select,
            loss=args.loss,
            sigma_point_mm=args.sigma_point_mm,
            tracker_sigma=sigma,
        )
    return _pivot(args, session)


def _pivot(args, session):
    import numpy as np

    from ..acquire.calibrate import calibrate_pivot_poses, load_tool_poses

    poses = load_tool_poses(session=session, tool=_tool_name(args), dev=args.dev)
    return calibrate_pivot_poses(
        poses,
        args.method,
        rng=np.random.default_rng(args.seed),
        sigma_trans_mm=args.sigma_trans_mm,
        sigma_rot_rad=args.sigma_rot_rad,
    )


def run_from_views(args, procedure: str) -> int:
    """Calibrate ``procedure`` from ``--session`` or from a live recording; write the file and report."""
    from ..acquire.calibrate_session import ViewSelection
    from .calibrate import _progress, _write

    live = _is_live(args)
    if live and getattr(args, "session", None):
        raise InputError(
            "--session reads a recorded session; --url, --emulate and --video record a new one: give one "
            "form or the other"
        )
    inputs = _prepare(args, procedure)
    if getattr(args, "guide", False):
        if not live:
            raise InputError("--guide guides a live recording: give --url or --emulate, and --video")
        return _guided(args, inputs)
    if live:
        session, cam = _record(args, procedure, inputs)
        split = None  # a live stereo camera is recorded as its two views, left and right
    else:
        session, cam, split = args.session, getattr(args, "cam", None), getattr(args, "split", None)
    select = ViewSelection(
        cam=cam,
        split=split,
        tool=_tool_name(args),
        dev=args.dev,
        criteria=_criteria(args),
        progress=_progress(args, "scanning"),
        board_tool=_tool_name(args, "board_tool"),
    )
    try:
        run = _compute(args, procedure, session, inputs, select)
    except EndolabError as exc:
        if not live:
            raise
        raise type(exc)(
            f"{exc} (the recording is kept: calibrate it again with --session {session})"
        ) from None
    _write(args, run)
    return 0


def _session_folder(args) -> Path:
    if args.keep_session:
        folder = Path(args.keep_session)
    else:
        out = Path(args.out)
        stamp = time.strftime("%Y-%m-%dT%H-%M-%SZ", time.gmtime())
        folder = out.with_name(f"{out.stem.split('.')[0]}-session-{stamp}")
    if folder.exists():
        raise InputError(f"--keep-session {folder} exists: give a new folder for the recording")
    return folder


def _record(args, procedure: str, inputs: dict, guide=None) -> tuple:
    """Record the live source into a new session; returns its folder and the camera to calibrate (with
    ``guide``, a :class:`~endolab.acquire.guided_hand_eye.GuidedHandEye`: its folder and the
    :class:`~endolab.acquire.live_guide.LiveGuide` that guided it)."""
    from ..acquire.live_views import LiveViewCounter
    from .acquisition import capture_source, record_from_args, stop_on_signals, tracker_source

    spec = _PROCEDURES[procedure]
    specs = [getattr(args, name, None) for name in ("tool", "board_tool")]
    tracker = tracker_source(args, [t for t in specs if t], names_select=True)
    video = capture_source(args, args.split, tracker) if spec.video else None
    if spec.tracked and tracker is None:
        raise InputError(
            f"calibrate {procedure} live needs the tracker: --url URL (and --tool NAME=ROM for a passive "
            "tool), --igtl HOST:PORT, --plus-file FILE or --emulate DEVICE"
        )
    if spec.video and video is None:
        raise InputError(f"calibrate {procedure} live needs the camera: --video SRC (or --igtl-image DEVICE)")
    if spec.stereo and len(video.cams) != 2:
        raise InputError(
            f"calibrate {procedure} needs both cameras: --video-right SRC, or --split LAYOUT for one device"
        )
    cam = getattr(args, "cam", None) or (None if spec.stereo or video is None else video.cams[0])
    folder = _session_folder(args)
    stop = threading.Event()
    counter = None
    if guide is not None:
        from ..acquire.live_guide import LiveGuide

        counter = LiveGuide(guide, stop, cam=cam, on_status=_guide_line(args.quiet))
    elif getattr(args, "views", None):
        cams = video.cams if spec.stereo else (cam,)
        counter = LiveViewCounter(
            _detector(procedure, inputs),
            _criteria(args),
            target=args.views,
            stop=stop,
            cams=cams,
            tracked=spec.tracked,
            tool=_tool_name(args),
            board_tool=_tool_name(args, "board_tool"),
            board_moves=_board_moves(args),
        )
    stop_on_signals()
    taps = {"on_poll": counter.on_poll, "on_video": counter.on_video} if counter else {}
    try:
        summary = record_from_args(
            args,
            folder.parent,
            tracker,
            video,
            session_id=folder.name,
            stop=stop,
            note=lambda _: _note(counter, guide is not None),
            progress=guide is None,
            **taps,
        )
    finally:
        if counter is not None:
            counter.close()
    if counter is not None and counter.error is not None:
        raise counter.error
    return summary.path, (counter if guide is not None else cam)


def _note(counter, guided: bool) -> str:
    """The end of the recording's line: the views counted or taken, and that the session is kept."""
    if counter is None:
        return " (kept)"
    return f", {counter.n_views} {'views taken' if guided else 'usable views counted'} (kept)"


def _guided(args, inputs: dict) -> int:
    """``calibrate hand-eye --guide``: record with the live guide, then write the calibration of its views."""
    from dataclasses import replace

    from ..acquire.guided_hand_eye import GuidedHandEye
    from ..io.provenance import jsonable
    from .calibrate import _write

    tool = _tool_name(args)
    if tool is None:
        raise InputError("--guide follows one tool: name the scope with --tool NAME (NAME=ROM with --url)")
    max_views = args.views or args.max_views
    if max_views < 3:
        raise InputError(f"--guide needs at least 3 views; got --views {max_views}")
    from ..acquire.view_gate import ViewRule

    session = GuidedHandEye(
        tool,
        inputs["pattern"],
        inputs["camera"],
        tolerance_mm=args.tolerance_mm,
        max_views=max_views,
        tracker_sigma=(args.sigma_trans_mm, args.sigma_rot_rad),
        method=inputs["method"],
        rule=ViewRule(hold_s=args.hold_s),
    )
    folder, guide = _record(args, "hand-eye", inputs, guide=session)
    try:
        run = guide.result()
    except EndolabError as exc:
        raise type(exc)(
            f"{exc} (the recording is kept: calibrate it again with --session {folder})"
        ) from None
    prov = {**run.record.provenance, "session": str(folder), "guided": True}
    _write(args, replace(run, record=replace(run.record, provenance=jsonable(prov, "provenance"))))
    return 0


def _guide_line(quiet: bool):
    """The live terminal line of a guided session: rewritten per frame, one kept line per view."""
    import shutil
    import sys

    from ..acquire.guided_status import status_line

    def show(status) -> None:
        if quiet:
            return
        width = shutil.get_terminal_size((120, 24)).columns - 1
        if status.accepted:
            sys.stderr.write("\r" + " " * width + "\r" + status_line(status) + "\n")  # kept whole
        else:
            sys.stderr.write("\r" + status_line(status, width).ljust(width))
        sys.stderr.flush()

    return show
