"""``endolab calibrate oblique``: paper 000's oblique-viewing scope calibration, from a recorded session,
the NDI emulator (with the experiment's rendered camera) or a live tracker and camera.

The computation is :func:`endolab.experiments.oblique.procedure.calibrate_oblique`; each step's feedback
is one line on stderr as it comes (unless ``--quiet``); the file and report are written as by the other
``calibrate`` procedures (:mod:`.calibrate`). A live run waits for Enter (on stdin) before step 1 and
at each image: Pose 1 until it is accepted, then Pose 2 until it is within 180 +/- 5 deg of Pose 1.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import InputError
from .acquisition import add_camera_options, capture_options, positive_float, tool_specs
from .acquisition_plus import add_plus_tracker_options, add_plus_video_options, plus_tracker, plus_video
from .calibrate import _check_outputs, _outputs, _pattern, _pattern_options, _write, sic_model_option

__all__ = ["add_oblique"]

_EXAMPLES = """examples:
  endolab calibrate oblique --session data/oblique_000 --out scope.json --report scope.html
  endolab calibrate oblique --session data/oblique_000 --model poly2 --out scope.yml
  endolab calibrate oblique --emulate --seed 3 --out emulated.json
  endolab calibrate oblique --url /dev/ttyUSB0 --tool scope --tool head --tool plate \\
      --scope-tool scope --head-tool head --plate-tool plate --video 0 --width 1280 --height 720 \\
      --charuco 40x40 --square-mm 3.2 --marker-mm 2.4 --plate-grid T_plate_grid.txt --out scope.json
  endolab convert scope.json T_ems1_cam.tfm --transform T_ems1_cam     (one transform, for 3D Slicer)
Paper 000's steps: (1) turn the camera head through its range while both EM sensors are tracked: the
rotation centre O_EMS1 by Wu's RANSAC; (2) one image of the plate: single-image calibration and the
hand-eye T_ems1_cam through the plate sensor (Pose 1); (3) turn the head about 180 deg (the feedback says
which way); (4) a second image (Pose 2): O_IMG = (C1 + C2) / 2. The file holds the Initial Calibration's
camera (its own radial model: only endolab's .json holds division or Kannala-Brandt; --model poly2 is the
way to an OpenCV .yml), T_ems1_cam, T_ems1_cam1, T_ems1_cam2, T_ems1_ems2 (the Initial Pose), T_cam_grid,
and in .json the points O_EMS1 (mm), the axis and O_IMG (px). Use it with
endolab.experiments.oblique.read_oblique_calibration(path).camera_at(T_tracker_ems1, T_tracker_ems2).
Live: --tool NAME[=ROM] loads the tracker's tools (Aurora sensors: no ROM, named in handle order);
--scope-tool/--head-tool/--plate-tool say which is EMS1, EMS2 and the plate sensor; --plate-grid is a
file holding T_plate_grid (the plate sensor to its pattern, mm: a 4x4 .txt, .tfm or endolab .json).
"""

_LIVE_ONLY = (
    *("tool", "video", "width", "height", "fps", "fourcc", "backend", "igtl_name", "igtl_image"),
    *("chessboard", "charuco", "square_mm", "marker_mm", "plate_grid"),
)


def _ask(prompt: str) -> None:
    sys.stderr.write(f"{prompt} [Enter] ")
    sys.stderr.flush()
    if not sys.stdin.readline():
        raise InputError(
            "stdin closed: a live calibration waits for Enter at each step; run it in a terminal"
        )
    if not sys.stdin.isatty():  # a terminal echoes the Enter; a pipe or a pedal does not
        sys.stderr.write("\n")


def _plate_grid(path):
    from ..io.calibration_files import read_calibration

    rec = read_calibration(path, transform="T_plate_grid")
    if "T_plate_grid" not in rec.transforms:
        have = ", ".join(sorted(rec.transforms)) or "none"
        raise InputError(
            f"{path} holds no T_plate_grid (it has: {have}); give the plate sensor's pattern pose"
        )
    return rec.transforms["T_plate_grid"]


def _recorded(args):
    """Source and settings of ``--session`` or ``--emulate``."""
    from ..experiments.oblique import EmulatorSource, SessionSource, dataset_params
    from ..experiments.oblique.procedure import source_settings

    given = [f"--{k.replace('_', '-')}" for k in _LIVE_ONLY if getattr(args, k, None)]
    if given:
        raise InputError(
            f"{', '.join(given)} {'is' if len(given) == 1 else 'are'} for a live tracker (--url) or stream "
            "(--igtl); a recorded session and the emulator know their plate, tools and camera: drop them"
        )
    if args.session is not None:
        from ..io.session import session_checksum

        source = SessionSource(args.session)
        return source, {**source_settings(source), "data_sha256": session_checksum(args.session)}
    source = EmulatorSource(dataset_params(args.seed))
    return source, source_settings(source)


def _live_sources(args):
    """The tracker and camera of ``--url`` and ``--video``, or of ``--igtl`` (and ``--igtl-image``)."""
    from ..acquire import CaptureVideoSource, LiveTrackerSource

    if args.igtl is None:
        tracker = LiveTrackerSource(args.url, tool_specs(args.tool), baud=args.baud)
    else:
        tracker = plus_tracker(args, args.tool)
    video = plus_video(args, None, tracker)
    if video is None and args.video is not None:
        video = CaptureVideoSource(args.video, **capture_options(args))
    return tracker, video


def _live(args, show):
    """Source, settings and feedback hook of ``--url`` or ``--igtl``."""
    from ..experiments.oblique import LiveSource
    from ..experiments.oblique.procedure import LivePrompts

    if args.video is None and args.igtl_image is None:
        raise InputError(
            "a live calibration needs the scope's camera: --video SRC (device index, file or URL), or "
            "--igtl-image DEVICE with --igtl"
        )
    if args.chessboard is None and args.charuco is None:
        raise InputError(
            "a live calibration needs the plate's pattern: --charuco SXxSY or --chessboard COLSxROWS"
        )
    if args.plate_grid is None:
        raise InputError("a live calibration needs the plate sensor's pattern pose: --plate-grid FILE")
    pattern, T = _pattern(args), _plate_grid(args.plate_grid)
    tools = {"ems1": args.scope_tool, "ems2": args.head_tool, "plate": args.plate_tool}
    tracker, video = _live_sources(args)
    prompts = LivePrompts(_ask)
    source = LiveSource(tracker, video, tools, prompts, sweep_s=args.sweep_s, rate_hz=args.rate_hz)
    where = args.url or f"OpenIGTLink {args.igtl}"
    settings = {"pattern": pattern, "T_plate_grid": T, "tool_names": tools, "source_name": f"live {where}"}
    _ask(
        f"step 1: hold the telescope still and turn the camera head slowly through its whole range, for "
        f"{args.sweep_s:g} s from when the tracker starts; press Enter and start turning"
    )
    return source, settings, lambda fb: (show(fb), prompts.feedback(fb))


def _check_models(args) -> None:
    from ..io.calibration_files import detect_format

    fmt = args.format or detect_format(args.out, writing=True)
    other = sorted(set(args.model) - {"div1", "poly2"})
    if fmt != "endolab" and other:
        raise InputError(
            f"{args.out} ({fmt}) holds only a radtan camera, but --model allows {', '.join(other)} (only "
            "endolab's .json holds them): give --model poly2 (kept when it beats div1 by BIC), or write "
            ".json and convert it"
        )


def _oblique(args) -> int:
    import numpy as np

    from ..experiments.oblique.procedure import calibrate_oblique

    def show(fb) -> None:
        if not args.quiet:
            sys.stderr.write(f"{fb.message}\n")
            sys.stderr.flush()

    _check_outputs(args)
    _check_models(args)
    if args.url is not None or args.igtl is not None:
        source, settings, hook = _live(args, show)
    else:
        (source, settings), hook = _recorded(args), show
    run = calibrate_oblique(
        source,
        rng=np.random.default_rng(args.seed),
        models=args.model,
        on_feedback=hook,
        extra={"seed": args.seed},
        **{**settings, "tolerance_deg": args.tolerance_deg},
    )
    _write(args, run)
    return 0


def add_oblique(sub) -> None:
    """Add ``calibrate oblique`` to the procedure parsers ``sub``."""
    from ..experiments.oblique import TOOLS

    ob = sub.add_parser(
        "oblique",
        help="paper 000's oblique-scope calibration (rotation centre, two single-image calibrations, O_IMG)",
        description="Calibrate an EM-tracked oblique-viewing scope whose camera head turns on the telescope "
        "(Liu, Rice & Shekhar 2017): EMS1 on the telescope, EMS2 on the camera head, a plate with its own "
        "sensor. Writes the camera of the Initial Calibration and what corrects it for the head's angle.",
        epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = ob.add_mutually_exclusive_group(required=True)
    src.add_argument("--session", metavar="DIR", help="a recorded paper-000 session (e.g. data/oblique_000)")
    src.add_argument("--emulate", action="store_true", help="the NDI emulator and the rendered camera")
    src.add_argument("--url", metavar="URL", help="a live tracker: serial port or socket://host:8765")
    src.add_argument(
        "--igtl", metavar="HOST:PORT", help="a live tracker over OpenIGTLink: PlusServer, Slicer"
    )
    ob.add_argument("--seed", type=int, default=0, help="RANSAC's seed; --emulate: also the world's (0)")
    ob.add_argument("--tool", action="append", metavar="NAME[=ROM]", help="live: a tool to track (repeat)")
    ob.add_argument("--scope-tool", default=TOOLS["ems1"], metavar="NAME", help="live: EMS1's tool name")
    ob.add_argument("--head-tool", default=TOOLS["ems2"], metavar="NAME", help="live: EMS2's tool name")
    ob.add_argument(
        "--plate-tool", default=TOOLS["plate"], metavar="NAME", help="live: the plate's tool name"
    )
    ob.add_argument("--baud", type=int, default=115200, help="live: serial baud rate (115200)")
    ob.add_argument("--video", metavar="SRC", help="live: the scope's camera (device index, file or URL)")
    add_plus_tracker_options(ob, positive_float, sources=False)
    add_plus_video_options(ob)
    ob.set_defaults(plus_file=None, video_right=None)
    add_camera_options(ob)
    _pattern_options(ob, required=False)
    ob.add_argument("--plate-grid", metavar="FILE", help="live: T_plate_grid (plate sensor to pattern, mm)")
    ob.add_argument("--sweep-s", type=positive_float, default=15.0, help="live: step 1's duration (15 s)")
    ob.add_argument("--rate-hz", type=positive_float, default=12.0, help="live: step 1's poll rate (12 Hz)")
    ob.add_argument(
        "--tolerance-deg", type=positive_float, default=5.0, help="Pose 2 within 180 +/- this (5 deg)"
    )
    sic_model_option(ob)
    _outputs(ob)
    ob.set_defaults(func=_oblique)
