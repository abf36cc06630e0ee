"""``endolab calibrate PROCEDURE``: calibrate from recorded data, write a calibration file and a report.

Procedures: ``camera`` (Zhang, from a folder of chessboard or ChArUco images), ``stereo`` (both
cameras and ``T_right_left`` from pairs of images), ``pivot`` (a tracked tool's tip, from a recorded
session or a pose file), ``hand-eye`` (AX = XB moving the scope; with a tracked board AX = YB, or paper
001's AX = BYC moving the board; from pose files, or a folder of images posed by PnP with a camera
calibration), ``invariant-point`` (paper 002's hand-eye from a fixed dot triangulated in the camera),
``single-image`` (paper 000's single-image calibration from one image of a tilted pattern) and
``oblique`` (paper 000's oblique-scope calibration: the head's rotation centre, two single-image
calibrations, ``O_IMG``; :mod:`.calibrate_oblique`, its computation in
:mod:`endolab.experiments.oblique.procedure`). The computation is :mod:`endolab.acquire.calibrate` and its
``calibrate_*`` siblings; the file is written through :mod:`endolab.io.calibration_files` (the format
from ``--out``'s suffix or ``--format``), atomically, and only after the calibration succeeded; the
outputs are checked before any work, so a bad ``--out`` fails at once. Each procedure also runs from
a recorded session (``--session DIR``) or live (``endolab record``'s tracker and camera options: a
session is recorded, kept, then calibrated from): :mod:`.calibrate_live`. The report
(``--report x.html``: the page and ``x.png``; or ``--report x.png``) shows residuals per view, the
coverage of the pose space, the Cramér-Rao bound of the achieved design and the flagged outliers.
"""

from __future__ import annotations

import argparse
import re
import sys
import textwrap

from ..errors import InputError
from .acquisition import positive_float
from .calibrate_live import add_view_options, require_files, run_from_views, uses_views
from .publish import add_publish_options, publish_record, publishing

__all__ = ["add_calibrate_commands"]

_CAMERA_EXAMPLES = """examples:
  endolab calibrate camera --images photos/ --chessboard 9x6 --square-mm 25 --out camera.json
  endolab calibrate camera --images photos/ --charuco 5x7 --square-mm 40 --marker-mm 20 \\
      --dictionary DICT_6X6_250 --out camera.yml --report camera.html
--chessboard counts inner corners (a board of 10 x 7 squares is 9x6); --charuco counts squares.
The calibration file's format follows the suffix (.json endolab, .yml OpenCV, a folder SciKit-Surgery;
see 'endolab convert --help'). Images of one camera and one resolution only.
"""

_PIVOT_EXAMPLES = """examples:
  endolab calibrate pivot --session sessions/pivot-2024-05-01 --tool pointer --out pointer.json
  endolab calibrate pivot --poses pointer.csv --method weighted --out tip.json --report tip.html
  endolab calibrate pivot --poses data/mphy0026_pivot --out tip.json     (a folder of 4x4 files)
--poses reads an NDI-style .csv, a PLUS .seq.mha or a folder of 4x4 matrix text files. The file holds
T_tool_tip (the tip in the tool frame, as PLUS's StylusTipToStylus) and T_tracker_pivot. The
Cramer-Rao bound uses the tracker noise of --sigma-trans-mm and --sigma-rot-rad.
"""

_HANDEYE_EXAMPLES = """examples:
  # moving-scope (AX = XB, the default): the scope moves, the pattern stays still
  endolab calibrate hand-eye --scope-poses 'views/calib.tracking.*.4x4' \\
      --camera-poses 'views/calib.left.camera.*.4x4' --out handeye.json --report handeye.html
  endolab calibrate hand-eye --scope-poses scope.csv --tool scope --images views/ --camera camera.json \\
      --charuco 5x7 --square-mm 40 --marker-mm 20 --dictionary DICT_6X6_250 --out he.json
  # tracked-board (AX = YB): the scope moves, the tracked board stays still
  endolab calibrate hand-eye --setup tracked-board --scope-poses poses.csv --tool scope \\
      --board-poses poses.csv --board-tool board --camera-poses T_cam_grid/ --out he.json
  # moving-board (AX = BYC, paper 001): the scope is clamped, the tracked board moves
  endolab calibrate hand-eye --setup moving-board --scope-poses poses.csv --tool scope \\
      --board-poses poses.csv --board-tool board --images views/ --camera camera.json \\
      --charuco 5x7 --square-mm 40 --marker-mm 20 --dictionary DICT_6X6_250 --out he.json --report he.html
  endolab convert he.json T_scope_cam.tfm --transform T_scope_cam   # one transform, for 3D Slicer
Poses, paired by order: --scope-poses T_tracker_scope and --board-poses T_tracker_gridmarker (the board's
marker) per view (NDI .csv, .seq.mha, a folder of 4x4 files or a glob of them; one .csv may hold both
tools), and --camera-poses T_cam_grid (the pattern in the camera) per view, or --images: one image per
view (natural name order), the pattern detected and posed by PnP with --camera's calibration (a
chessboard must show all its corners). T_dst_src maps points in src to dst.
  moving-scope   T_tracker_scope[i] T_scope_cam T_cam_grid[i] = T_tracker_grid (the pattern still);
                 writes T_scope_cam (camera to scope marker) and T_tracker_grid
  tracked-board  T_tracker_scope[i] T_scope_cam = T_tracker_grid T_grid_cam[i] (the board still); writes
                 T_scope_cam, T_tracker_grid and T_gridmarker_grid (the pattern in the board marker,
                 through the board's mean pose)
  moving-board   T_tracker_scope[i] T_scope_cam = T_tracker_gridmarker[i] T_gridmarker_grid T_grid_cam[i]
                 (paper 001's X, Y, C; the scope still); writes T_scope_cam and T_gridmarker_grid
--method, by set-up (the default first):
{methods}
The still body may move by --still-tol-mm / --still-tol-deg (default: 6 sqrt(3) times the tracker noise
--sigma-trans-mm / --sigma-rot-rad, 2.6 mm and 3.0 deg for the defaults).
"""

_STEREO_EXAMPLES = """examples:
  endolab calibrate stereo --left left/ --right right/ --chessboard 9x6 --square-mm 25 --out stereo.yml
  endolab calibrate stereo --left frames/ --split side-by-side --charuco 5x7 --square-mm 40 \\
      --marker-mm 20 --dictionary DICT_6X6_250 --out stereo.json --report stereo.html
Pairs: --left and --right folders matched by sorted (natural) name, or one folder of frames holding
both images (--split side-by-side: left half = left camera; top-bottom: top = left). The file holds the
left camera as the camera, the right camera (endolab JSON "camera_right"; OpenCV M2/D2, with M1/D1/R/T
as OpenCV's stereo sample) and T_right_left (left camera mm to right camera mm).
"""

_INVARIANT_EXAMPLES = """examples:
  endolab calibrate invariant-point --scope-poses scope.csv --tool scope --points dot_left.csv \\
      --out handeye.json --report handeye.html
  endolab calibrate invariant-point --scope-poses scope.seq.mha --points dot.npy --loss cauchy --out he.json
Paper 002's hand-eye: a fixed dot triangulated in the (left) camera while the scope moves around it.
--scope-poses: T_tracker_scope per frame (NDI .csv, .seq.mha, a folder of 4x4 files or a glob of them);
--points: the dot in the camera per frame (mm; .csv/.txt of x,y,z rows, or an (N, 3) .npy), paired by
order; NaN or empty cells mark a frame without the dot. Writes T_scope_cam (camera to scope marker) and
T_tracker_point (the dot in the tracker frame, as a translation). The Cramer-Rao bound uses the point
noise of --sigma-point-mm (default: estimated from the residuals). For Slicer: endolab convert he.json
T_scope_cam.tfm --transform T_scope_cam (an ITK file holds one transform).
"""


_SIC_EXAMPLES = """examples:
  endolab calibrate single-image --image plate.png --charuco 40x40 --square-mm 3.2 --marker-mm 2.4 \\
      --dictionary DICT_4X4_1000 --out scope.json --report scope.html
  endolab calibrate single-image --image board.png --chessboard 9x6 --square-mm 25 --model div1 --out c.json
Paper 000's single-image calibration: one image of a tilted plane pattern (20-50 deg from fronto-parallel,
filling the image) gives a square-pixel camera, its radial distortion and the pattern's pose. div1 (the
one-parameter division model) is always fitted; each other --model named (div2, kb: Kannala-Brandt,
poly2: OpenCV's k1, k2) is kept when it lowers BIC by more than 10. The file holds the camera in its own
model and T_cam_grid. Only endolab's .json holds a division camera; OpenCV's .yml holds radtan (poly2)
and Kannala-Brandt (cv2.fisheye's K and D, marked fisheye_model: 1). --model poly2 or kb alone (with div1,
which is always fitted) is the way to an OpenCV file, when that model wins.
"""


def _size(text: str, what: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text or "")
    if m is None:
        raise InputError(f"{what} must be COLSxROWS, e.g. 9x6; got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _pattern(args):
    from ..patterns import CharucoBoard, Chessboard

    if args.square_mm is None:
        raise InputError("give the square size of the pattern with --square-mm MM (as printed, measured)")
    if args.chessboard is not None:
        cols, rows = _size(args.chessboard, "--chessboard")
        return Chessboard(cols, rows, args.square_mm)
    cols, rows = _size(args.charuco, "--charuco")
    if args.marker_mm is None:
        raise InputError("a ChArUco board needs --marker-mm MM (the side of its markers)")
    return CharucoBoard(cols, rows, args.square_mm, args.marker_mm, args.dictionary)


def _progress(args, what: str):
    if args.quiet:
        return None

    def report(i: int, n: int, name: str) -> None:
        end = "\n" if i >= n else ""
        sys.stderr.write(f"\r{what} {i}/{n} {name}".ljust(60) + end)
        sys.stderr.flush()

    return report


def _check_outputs(args) -> None:
    from ..io.calibration_report import check_output_path, check_report_path

    check_output_path(args.out, args.format)
    if args.report is not None:
        check_report_path(args.report)


def _write(args, run) -> None:
    from ..io.calibration_files import not_kept, write_calibration
    from ..io.calibration_report import write_report
    from ..plotting.calibration_report import report_png

    written = write_calibration(run.record, args.out, args.format)
    sys.stderr.write("".join(f"note: {line}\n" for line in not_kept(run.record, args.out, args.format)))
    if args.report is not None:
        rep = run.report
        png = report_png(rep)
        written += write_report(
            args.report, png, title=rep.title, summary=rep.summary, columns=rep.columns, rows=rep.rows
        )
    lines = [f"{k}: {v}" for k, v in run.report.summary]
    sys.stdout.write("".join(f"{line}\n" for line in lines) + "".join(f"wrote {p}\n" for p in written))
    publish_record(args, run.record)  # --publish / --publish-port: to 3D Slicer, once the file is written


def _camera(args) -> int:
    from ..acquire.calibrate import calibrate_camera_folder

    if uses_views(args):
        return run_from_views(args, "camera")
    require_files(args, "--images", live="--video SRC")
    pattern = _pattern(args)
    _check_outputs(args)
    run = calibrate_camera_folder(
        args.images,
        pattern,
        n_dist=args.n_dist,
        fix_aspect_ratio=args.fix_aspect_ratio,
        fix_principal_point=args.fix_principal_point,
        progress=_progress(args, "detecting"),
    )
    _write(args, run)
    return 0


def _pivot(args) -> int:
    import numpy as np

    from ..acquire.calibrate import calibrate_pivot_poses, load_tool_poses

    if uses_views(args) and args.session is None:  # live: record a session, then calibrate from it
        return run_from_views(args, "pivot")
    if args.poses is None and args.session is None:
        require_files(args, "--poses", live="--url or --emulate")
    _check_outputs(args)
    poses = load_tool_poses(session=args.session, poses=args.poses, tool=args.tool, dev=args.dev)
    run = calibrate_pivot_poses(
        poses,
        args.method,
        rng=np.random.default_rng(args.seed),
        sigma_trans_mm=args.sigma_trans_mm,
        sigma_rot_rad=args.sigma_rot_rad,
    )
    _write(args, run)
    return 0


def _hand_eye(args) -> int:
    from ..acquire.calibrate import load_tool_poses
    from ..acquire.calibrate_handeye import calibrate_hand_eye_poses, check_setup
    from ..acquire.calibrate_images import calibrate_hand_eye_images
    from ..io.calibration_files import read_calibration

    if uses_views(args):
        return run_from_views(args, "hand-eye")
    require_files(args, "--scope-poses")
    if args.camera_poses is None and args.images is None:
        require_files(args, "--camera-poses")  # (or --images)
    check_setup(args.setup, args.method, args.board_poses is not None)  # before any file is read
    opts = {
        "setup": args.setup,
        "tracker_sigma": (args.sigma_trans_mm, args.sigma_rot_rad),
        "camera_sigma": (args.camera_sigma_trans_mm, args.camera_sigma_rot_rad),
        "still_tol": (args.still_tol_mm, args.still_tol_deg),
    }
    if args.images is None:
        _check_outputs(args)
        scope = load_tool_poses(poses=args.scope_poses, tool=args.tool)
        camera = load_tool_poses(poses=args.camera_poses)
        board = _board_poses(args)
        run = calibrate_hand_eye_poses(scope, camera, args.method, board=board, **opts)
    else:
        if args.camera is None:
            raise InputError(
                "--images needs the camera's calibration: --camera FILE (from 'calibrate camera')"
            )
        if args.chessboard is None and args.charuco is None:
            raise InputError("--images needs the pattern: --chessboard COLSxROWS or --charuco SXxSY")
        pattern = _pattern(args)
        _check_outputs(args)
        cam = read_calibration(args.camera).camera()
        scope = load_tool_poses(poses=args.scope_poses, tool=args.tool)
        board = _board_poses(args)
        run = calibrate_hand_eye_images(
            scope,
            args.images,
            pattern,
            cam,
            args.method,
            board=board,
            progress=_progress(args, "posing"),
            **opts,
        )
    _write(args, run)
    return 0


def _board_poses(args):
    from ..acquire.calibrate import load_tool_poses

    if args.board_poses is None:
        return None
    return load_tool_poses(poses=args.board_poses, tool=args.board_tool, tool_option="--board-tool")


def _stereo(args) -> int:
    from ..acquire.calibrate_stereo import calibrate_stereo_images

    if uses_views(args):
        return run_from_views(args, "stereo")
    require_files(args, "--left", live="--video SRC")
    pattern = _pattern(args)
    _check_outputs(args)
    run = calibrate_stereo_images(
        args.left,
        pattern,
        right=args.right,
        split=args.split,
        n_dist=args.n_dist,
        progress=_progress(args, "detecting"),
    )
    _write(args, run)
    return 0


def _invariant_point(args) -> int:
    from ..acquire.calibrate import load_tool_poses
    from ..acquire.calibrate_points import calibrate_invariant_point
    from ..io.calibration_inputs import files_sha256, read_points

    if uses_views(args):
        return run_from_views(args, "invariant-point")
    require_files(args, "--scope-poses", "--points")
    _check_outputs(args)
    scope = load_tool_poses(poses=args.scope_poses, tool=args.tool)
    points = read_points(args.points)
    run = calibrate_invariant_point(
        scope,
        points,
        loss=args.loss,
        sigma_point_mm=args.sigma_point_mm,
        tracker_sigma=(args.sigma_trans_mm, args.sigma_rot_rad),
        data_sha256=files_sha256([args.points]),
    )
    _write(args, run)
    return 0


def _single_image(args) -> int:
    from ..acquire.calibrate_sic import calibrate_single_image_file

    if uses_views(args):
        return run_from_views(args, "single-image")
    require_files(args, "--image", live="--video SRC")
    pattern = _pattern(args)
    _check_outputs(args)
    run = calibrate_single_image_file(args.image, pattern, models=args.model)
    _write(args, run)
    return 0


def sic_model_option(p) -> None:
    """``--model``: the single-image calibration's radial models (single-image, oblique)."""
    from ..acquire.calibrate_sic import SIC_MODELS

    p.add_argument(
        "--model",
        nargs="+",
        choices=tuple(SIC_MODELS),
        default=list(SIC_MODELS),
        help="radial models to fit (all); div1 is always fitted, the best by BIC is kept",
    )


def _add_single_image(sub) -> None:
    si = sub.add_parser(
        "single-image",
        help="paper 000's single-image calibration (camera, distortion, pose) from one pattern image",
        description="Calibrate a camera from one image of a tilted chessboard or ChArUco board: square "
        "pixels, principal point = distortion centre, a radial division, Kannala-Brandt or OpenCV model "
        "(single-image calibration, Fitzgibbon 2001 and Zhang 2000; paper 000's fCalib step).",
        epilog=_SIC_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    si.add_argument("--image", metavar="FILE", help="the image of the pattern")
    _pattern_options(si, required=True)
    sic_model_option(si)
    _outputs(si)
    add_view_options(si, "single-image")
    si.set_defaults(func=_single_image)


def _add_invariant_point(sub) -> None:
    from ..solvers.invariant_point import LOSSES

    ip = sub.add_parser(
        "invariant-point",
        help="hand-eye calibration from a fixed dot triangulated while the scope moves (paper 002)",
        description="Find T_scope_cam and the dot's position in the tracker frame from the tracked scope's "
        "poses and the dot's position in the camera per frame (Levenberg-Marquardt on paper 002's Eq. 3).",
        epilog=_INVARIANT_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ip.add_argument("--scope-poses", metavar="PATH", help="T_tracker_scope per frame")
    ip.add_argument("--tool", metavar="NAME", help="the scope's tool name in --scope-poses, if several")
    ip.add_argument("--points", metavar="FILE", help="the dot in the camera per frame (mm)")
    ip.add_argument("--loss", choices=LOSSES, default="linear", help="robust loss; not linear: drop outliers")
    ip.add_argument("--sigma-point-mm", type=float, help="point noise for the bound (default: residuals)")
    ip.add_argument("--sigma-trans-mm", type=float, default=0.0, help="tracker noise for the bound (0)")
    ip.add_argument("--sigma-rot-rad", type=float, default=0.0, help="tracker noise for the bound (0)")
    _outputs(ip)
    add_view_options(ip, "invariant-point")
    ip.set_defaults(func=_invariant_point)


def _pattern_options(p, required: bool) -> None:
    kind = p.add_mutually_exclusive_group(required=required)
    kind.add_argument("--chessboard", metavar="COLSxROWS", help="chessboard of COLS x ROWS inner corners")
    kind.add_argument("--charuco", metavar="SXxSY", help="ChArUco board of SX x SY squares")
    p.add_argument("--square-mm", type=float, metavar="MM", help="side of a square (mm)")
    p.add_argument("--marker-mm", type=float, metavar="MM", help="ChArUco: side of a marker (mm)")
    p.add_argument("--dictionary", default="DICT_4X4_1000", help="ChArUco: ArUco dictionary (DICT_4X4_1000)")


def _add_stereo(sub) -> None:
    from ..acquire.calibrate_stereo import SPLITS

    st = sub.add_parser(
        "stereo",
        help="stereo calibration (both cameras and T_right_left) from pairs of pattern images",
        description="Calibrate a stereo scope's two cameras and their relative pose from pairs of images "
        "of a chessboard or ChArUco board (OpenCV's stereoCalibrate after each camera alone).",
        epilog=_STEREO_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    st.add_argument("--left", metavar="DIR", help="left camera's images (or combined frames)")
    st.add_argument("--right", metavar="DIR", help="right camera's images, paired by sorted name")
    st.add_argument("--split", choices=SPLITS, help="--left holds combined frames split this way")
    _pattern_options(st, required=True)
    st.add_argument(
        "--n-dist", type=int, choices=(0, 4, 5, 8), default=5, help="distortion coefficients per camera (5)"
    )
    _outputs(st)
    add_view_options(st, "stereo")
    st.set_defaults(func=_stereo)


def _add_hand_eye(sub) -> None:
    from ..acquire.calibrate_handeye import DEFAULT_METHODS, HAND_EYE_SETUPS, SETUP_METHODS

    methods = "\n".join(
        textwrap.fill(
            ", ".join(dict.fromkeys((DEFAULT_METHODS[k], *v))),
            100,
            initial_indent=f"  {k:<15}",
            subsequent_indent=" " * 17,
            break_on_hyphens=False,
        )
        for k, v in SETUP_METHODS.items()
    )
    he = sub.add_parser(
        "hand-eye",
        help="hand-eye calibration (AX = XB, AX = YB, AX = BYC) from pose files or images",
        description="Find T_scope_cam, the camera in the scope marker's frame, from the tracked scope's "
        "poses and the pattern's pose in the camera at each view: moving the scope (AX = XB, Tsai & Lenz "
        "1989 and the others; AX = YB with a tracked board, Li et al. 2010) or moving a tracked board "
        "(AX = BYC, paper 001).",
        epilog=_HANDEYE_EXAMPLES.format(methods=methods),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    he.add_argument(
        "--setup", choices=HAND_EYE_SETUPS, default="moving-scope", help="what moved (moving-scope: AX = XB)"
    )
    he.add_argument("--scope-poses", metavar="PATH", help="T_tracker_scope per view")
    he.add_argument(
        "--tool",
        metavar="NAME[=ROM]",
        help="the scope's tool in --scope-poses or --session, if several (live --url: NAME=ROM)",
    )
    he.add_argument(
        "--board-poses", metavar="PATH", help="tracked-board, moving-board: T_tracker_gridmarker per view"
    )
    he.add_argument(
        "--board-tool",
        metavar="NAME[=ROM]",
        help="tracked-board, moving-board: the board marker's tool (in --board-poses: if several; from "
        "--session or live: always; live --url: NAME=ROM)",
    )
    views = he.add_mutually_exclusive_group()
    views.add_argument("--camera-poses", metavar="PATH", help="T_cam_grid per view, same order")
    views.add_argument("--images", metavar="DIR", help="or: the scope's image per view (sorted by name)")
    he.add_argument("--camera", metavar="FILE", help="--images: the camera's calibration file")
    kind = he.add_mutually_exclusive_group()
    kind.add_argument("--chessboard", metavar="COLSxROWS", help="--images: chessboard of inner corners")
    kind.add_argument("--charuco", metavar="SXxSY", help="--images: ChArUco board of SX x SY squares")
    he.add_argument("--square-mm", type=float, metavar="MM", help="--images: side of a square (mm)")
    he.add_argument("--marker-mm", type=float, metavar="MM", help="ChArUco: side of a marker (mm)")
    he.add_argument("--dictionary", default="DICT_4X4_1000", help="ChArUco: dictionary (DICT_4X4_1000)")
    methods = tuple(dict.fromkeys(m for v in SETUP_METHODS.values() for m in v))
    defaults = ", ".join(f"{m} ({k})" for k, m in DEFAULT_METHODS.items())
    he.add_argument("--method", choices=methods, help=f"closed form of the set-up (default {defaults})")
    he.add_argument("--sigma-trans-mm", type=float, default=0.25, help="tracker noise for the bound (0.25)")
    he.add_argument("--sigma-rot-rad", type=float, default=0.005, help="tracker noise for the bound (0.005)")
    he.add_argument("--camera-sigma-trans-mm", type=float, default=0.5, help="camera pose noise (0.5)")
    he.add_argument("--camera-sigma-rot-rad", type=float, default=0.005, help="camera pose noise (0.005)")
    he.add_argument("--still-tol-mm", type=float, metavar="MM", help="how far the still body may move")
    he.add_argument("--still-tol-deg", type=float, metavar="DEG", help="how far the still body may turn")
    _outputs(he)
    add_view_options(he, "hand-eye")
    he.set_defaults(func=_hand_eye)


def _outputs(p) -> None:
    from ..io.calibration_files import FORMATS

    p.add_argument(
        "--out", required=True, metavar="FILE", help="calibration file to write (replaced atomically)"
    )
    p.add_argument("--format", choices=FORMATS, help="format of --out (default: from its suffix)")
    p.add_argument("--report", metavar="FILE", help="report: x.html (with x.png beside it) or x.png")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    add_publish_options(p, positive_float)


def _add_camera(sub) -> None:
    cam = sub.add_parser(
        "camera",
        help="Zhang's camera calibration from a folder of chessboard or ChArUco images",
        description="Calibrate a camera's intrinsics and distortion (Zhang 2000, OpenCV's model) from a "
        "folder of images of a chessboard or ChArUco board.",
        epilog=_CAMERA_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cam.add_argument("--images", metavar="DIR", help="folder of the calibration images")
    kind = cam.add_mutually_exclusive_group(required=True)
    kind.add_argument("--chessboard", metavar="COLSxROWS", help="chessboard of COLS x ROWS inner corners")
    kind.add_argument("--charuco", metavar="SXxSY", help="ChArUco board of SX x SY squares")
    cam.add_argument("--square-mm", type=float, metavar="MM", help="side of a square (mm)")
    cam.add_argument("--marker-mm", type=float, metavar="MM", help="ChArUco: side of a marker (mm)")
    cam.add_argument(
        "--dictionary", default="DICT_4X4_1000", help="ChArUco: ArUco dictionary (DICT_4X4_1000)"
    )
    cam.add_argument(
        "--n-dist", type=int, choices=(0, 4, 5, 8), default=5, help="distortion coefficients (5)"
    )
    cam.add_argument("--fix-aspect-ratio", action="store_true", help="fx = fy")
    cam.add_argument("--fix-principal-point", action="store_true", help="principal point at the image centre")
    _outputs(cam)
    add_view_options(cam, "camera")
    cam.set_defaults(func=_camera)


def _add_pivot(sub) -> None:
    from ..solvers.pivot import PIVOT_METHODS

    piv = sub.add_parser(
        "pivot",
        help="pivot calibration of a tracked tool's tip, from a session or a pose file",
        description="Find a tracked tool's tip from its poses while it pivots about the tip (Yaniv 2015).",
        epilog=_PIVOT_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = piv.add_mutually_exclusive_group()
    src.add_argument("--session", metavar="DIR", help="a session recorded by 'endolab record'")
    src.add_argument("--poses", metavar="FILE", help="NDI-style .csv, PLUS .seq.mha or a folder of 4x4 files")
    piv.add_argument("--tool", metavar="NAME", help="the tool (needed when several were tracked)")
    piv.add_argument("--dev", default="ndi0", help="session: the tracker (ndi0)")
    piv.add_argument("--method", choices=PIVOT_METHODS, default="algebraic", help="solver (algebraic)")
    piv.add_argument("--seed", type=int, default=0, help="ransac: random seed (0)")
    piv.add_argument(
        "--sigma-trans-mm", type=float, default=0.25, help="tracker noise for the bound (0.25 mm)"
    )
    piv.add_argument(
        "--sigma-rot-rad", type=float, default=0.005, help="tracker noise for the bound (0.005 rad)"
    )
    _outputs(piv)
    add_view_options(piv, "pivot")
    piv.set_defaults(func=_pivot)


def add_calibrate_commands(sub) -> None:
    """Add ``calibrate camera|pivot|hand-eye|stereo|invariant-point|single-image|oblique`` to ``sub``."""
    from .calibrate_oblique import add_oblique

    cal = sub.add_parser(
        "calibrate",
        help="calibrate a camera or a tracked tool; write a calibration file and a report",
        description="Calibrate from a folder of images or pose files, a session recorded by 'endolab "
        "record', or live (an NDI tracker by --url or the emulator, and a camera by --video: the session "
        "is recorded, kept, and calibrated from). Each procedure writes a calibration file (format from "
        "the suffix) and, with --report, a PNG/HTML report: residuals per view, coverage, the Cramer-Rao "
        "bound of the achieved design, outliers.",
        epilog="Procedures: camera, pivot, hand-eye (moving the scope or a tracked board), stereo, "
        "invariant-point (paper 002's hand-eye from a fixed dot), single-image (paper 000's SIC), oblique "
        "(paper 000's oblique-scope calibration, from a recorded session, the emulator or a live tracker "
        "and camera). "
        "Run 'endolab calibrate PROCEDURE --help' for its options and examples.",
    )
    cal.set_defaults(func=lambda _args: (cal.print_help(sys.stderr), 2)[1])
    procs = cal.add_subparsers(dest="calibrate_action", metavar="PROCEDURE")
    _add_camera(procs)
    _add_pivot(procs)
    _add_hand_eye(procs)
    _add_stereo(procs)
    _add_invariant_point(procs)
    _add_single_image(procs)
    add_oblique(procs)
    for proc in procs.choices.values():  # --publish: the connection spans the whole command
        proc.set_defaults(func=publishing(proc.get_default("func")))
