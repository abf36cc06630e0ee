"""Paper 001's set-up: :class:`Params` (every value with its source, or ASSUMPTION), the published
numbers, and the nominal scene of each layout of Fig. 5 (:class:`Layout`, :func:`build_layout`), the
simulated tracker (:func:`make_tracker`) and the generator of relative views (:func:`relative_views`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ... import se3
from ...camera import CameraModel
from ...errors import InputError
from ...patterns import Chessboard
from ...sim.endoscopes import FORWARD_0
from ...sim.motions import views_of_board
from ...sim.trackers import (
    GENERIC_4_MARKER_TOOL,
    GENERIC_SCOPE_TOOL,
    POLARIS_SPECTRA,
    OpticalTracker,
    ToolGeometry,
)

# --------------------------------------------------------------------------------------------------
# parameters and the paper's numbers


@dataclass(frozen=True)
class Params:
    """Every parameter of the experiment, with its source (paper 001 section, or ASSUMPTION)."""

    seed: int = 2017  # ASSUMPTION: any fixed seed (the paper's year)
    n_trials: int = 30  # paper 2.4: "camera-to-OTS calibration was performed 30 times"
    n_poses: int = 30  # paper 2.4: "the board was moved to 30 locations"
    n_eval_poses: int = 50  # paper 2.4: "50 poses that had not been used"
    board_cols: int = 5  # paper 2.4: "5 x 4 pattern array of corner points"
    board_rows: int = 4
    board_spacing_mm: float = 15.0  # paper 2.4: "the distance between the corner points was 15 mm"
    image_size: tuple = (720, 576)  # paper 2.4 (FORWARD_0's camera)
    n_intrinsic_views: int = 30  # paper 2.4: "Thirty pattern images were used for the camera calibration"
    corner_noise_px: float = 0.2  # ASSUMPTION: per-axis sub-pixel corner noise (not fitted to 0.26 px)
    working_distance_mm: tuple = (80.0, 120.0)  # ASSUMPTION: camera-to-board distance (board fits the image)
    max_view_angle_deg: float = 35.0  # ASSUMPTION: board tilt from facing the camera
    max_roll_deg: float = 45.0  # ASSUMPTION: roll about the line of sight
    scope_tilt_deg: float = 30.0  # ASSUMPTION: scope axis against the tracker's axis (line of sight)
    board_marker_offset_mm: float = 100.0  # ASSUMPTION: board-marker origin from the pattern centre
    grip_from_marker_mm: float = 50.0  # ASSUMPTION: where the hand holds the scope (tremor pivot)
    tremor: bool = True  # paper 1, 4: hand tremor of the hand-held body
    tracker_seed: int = 1  # ASSUMPTION: the device's systematic field ("world")
    layouts: tuple = ("layout 1", "layout 2", "layout 3")  # paper Fig. 5
    scope_mount_deg: float = 172.8  # marker frame to camera, about the marker's x (docstring, "Mounting")
    axxb_method: str = "tsai"  # ASSUMPTION: the paper cites Tsai & Lenz; solver not named
    axyb_method: str = "paper001"  # paper 2.1, 2.3: Eq. 2-7 with the tracker pose on the left (D = A)
    axbyc_method: str = "paper001"  # paper Eq. 7-9 literally
    eq10_distortion: bool = True  # ASSUMPTION: Eq. 10 shows only K; we apply the calibrated distortion
    alpha: float = 0.05  # paper 3: one-sided significance level 5 %
    solvers: tuple = ("paper", "rxpi-li", "endolab", "ml")  # SOLVER_SETS
    corners: str = "projected"  # "projected" or "rendered" (module docstring, "Images")
    render_conditions: str = "clean"  # ASSUMPTION: endolab.sim.render CONDITIONS (blur 0.8, 2 DN, q90)
    camera_fps: float = 30.0  # paper 2.4: "30 frames per second"
    dwell_s: float = 1.0  # ASSUMPTION: the hand holds still this long before the image is taken
    reaction_s: float = 0.5  # ASSUMPTION: start-up of every move
    hand_speed_mm_s: float = 100.0  # ASSUMPTION: grip speed, the same for the endoscope and the board
    hand_rate_deg_s: float = 45.0  # ASSUMPTION: turning rate, the same for both
    check_s: float = 1.0  # ASSUMPTION: noticing that a marker is not tracked, before moving on

    def __post_init__(self):
        if self.n_poses < 3 or self.n_eval_poses < 1 or self.n_trials < 1:
            raise InputError(
                f"need n_poses >= 3, n_eval_poses >= 1, n_trials >= 1; got {self.n_poses}, "
                f"{self.n_eval_poses}, {self.n_trials}"
            )
        unknown = [name for name in self.layouts if name not in LAYOUTS]
        if unknown:
            raise InputError(f"unknown layouts {unknown}; choose from {list(LAYOUTS)}")
        if self.corners not in CORNER_MODES:
            raise InputError(f"corners must be one of {CORNER_MODES}; got {self.corners!r}")
        bad = [s for s in self.solvers if s not in SOLVERS]
        if bad:
            raise InputError(f"unknown solvers {bad}; choose from {SOLVERS}")
        for name in ("camera_fps", "dwell_s", "hand_speed_mm_s", "hand_rate_deg_s", "check_s"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} must be > 0; got {getattr(self, name)!r}")
        if self.dwell_s <= 1.0 / self.camera_fps:
            raise InputError(
                f"dwell_s must exceed one video frame (1/camera_fps = {1 / self.camera_fps:.3f} s); "
                f"got {self.dwell_s}"
            )
        if self.reaction_s < 0:
            raise InputError(f"reaction_s must be >= 0; got {self.reaction_s!r}")
        if not 0.0 <= self.scope_mount_deg <= 180.0:
            raise InputError(f"scope_mount_deg must lie in [0, 180] deg; got {self.scope_mount_deg!r}")

    @functools.cached_property
    def board(self) -> Chessboard:
        """The calibration board: ``board_cols x board_rows`` inner corners ``board_spacing_mm`` apart."""
        return Chessboard(self.board_cols, self.board_rows, self.board_spacing_mm)


PUBLISHED = {
    "camera_calibration_rms_px": 0.26,  # paper 3
    "n_trials": 30,  # paper 2.4
    "n_poses": 30,  # paper 2.4
    "n_eval_poses": 50,  # paper 2.4
    "alpha_one_sided": 0.05,  # paper 3
    "axbyc_better_in_all_layouts": True,  # paper 3: "more accurate ... in all layouts (p < 0.05)"
    "axbyc_no_peaks": True,  # paper 3: "consistency and did not exhibit peak values"
    "largest_gain_layout": "layout 1",  # paper 4: "most effective in the case of layout 1"
    "acquisition_time_board_s": 93.0,  # paper 3 (four volunteers, 30 poses, 5 repetitions)
    "acquisition_time_endoscope_s": 141.0,  # paper 3
}
"""Paper 001's reported numbers and conclusions (sections 3-5). Fig. 6(a)'s per-trial errors are only
plotted, not tabulated, in the text available to us."""

LAYOUTS = {
    # name: (board centre depth from the tracker (mm), scope shaft direction, description) -- ASSUMPTIONS
    "layout 1": (1400.0, "toward", "both near the tracker"),
    "layout 2": (1400.0, "away", "endoscope far from the tracker"),
    "layout 3": (1850.0, "toward", "board far from the tracker"),
}
"""The three layouts of Fig. 5 as we place them (the paper gives no distances)."""

METHODS = ("AX=XB", "AX=YB", "AX=BYC")
SOLVERS = ("paper", "rxpi-li", "endolab", "ml")
"""The solver sets (:data:`SOLVER_SETS` says what each is)."""

SOLVER_SETS = {
    "paper": "the paper's solvers as it writes them: AX=XB by Tsai-Lenz at the run's mounting "
    "(Params.axxb_method), AX=YB by Eq. 2-7 with the tracker pose on the left (Params.axyb_method "
    "'paper001': D = A, C from the camera), AX=BYC by Eq. 7-9 (Params.axbyc_method); closed form",
    "rxpi-li": "endolab's earlier 'paper' set: AX=XB by Tsai-Lenz at the simulator's own mounting "
    "X = Rx(180 deg), Tsai's singular point; AX=YB by Li et al.'s Kronecker system set up as OpenCV "
    "does (the camera pose on the left); AX=BYC by Eq. 7-9; closed form",
    "endolab": "endolab's unit-independent closed forms at the run's mounting: kronecker (AX=XB, "
    "AX=YB), rotation-first (AX=BYC)",
    "ml": "endolab's closed forms refined by maximum likelihood on the raw poses and corners",
}
"""What each solver set of :data:`SOLVERS` solves with, and at which mounting (the tables' ``solver``)."""

UNIT_INDEPENDENT_SOLVERS = ("endolab", "ml")
"""The solver sets whose answer does not depend on the unit of length (no mixed rotation and
millimetre rows): the ones the mechanism of Fig. 4 is judged with."""

MOUNT_SWEEP_FORMS = (
    ("AX=XB", "tsai"),
    ("AX=XB", "opencv-tsai"),
    ("AX=XB", "kronecker"),
    ("AX=YB", "paper001"),
    ("AX=YB", "li"),
    ("AX=BYC", "paper001"),
    ("AX=BYC", "rotation-first"),
)
"""The closed forms of the mounting sweep, ``(formulation, closed form)``: Tsai-Lenz (endolab's and
OpenCV's), the unit-independent forms (AX = YB's ``kronecker`` is AX = XB's), and the Kronecker systems
of the paper (Eq. 2-7 and 7-9) and of Li et al. in OpenCV's set-up."""

SIMULATED_MOUNT_DEG = 180.0
"""The simulated scope's own mounting: ``R_scope_cam = Rx(pi)`` (:data:`~endolab.sim.endoscopes.FORWARD_0`,
the marker's z looking back along the shaft), the frame every simulated and recorded tracker pose is in."""

MOUNT_OF_SOLVERS = {"rxpi-li": SIMULATED_MOUNT_DEG}
"""Solver sets scored at a fixed mounting; the others at ``Params.scope_mount_deg``."""
MOTIONS = ("endoscope", "board")
MOTION_OF = {"AX=XB": "endoscope", "AX=YB": "endoscope", "AX=BYC": "board"}
CORNER_MODES = ("projected", "rendered")

RECORDED_TRIALS = 8
"""Trials per layout and motion in the shipped session ``data/board_motion_001`` (with the 50
evaluation poses of each): the session stays near 3 MB; more trials come from direct simulation."""

EVAL_TRIAL = -1
"""The trial index of the evaluation set (the 50 held-out poses of a layout and motion)."""


# --------------------------------------------------------------------------------------------------
# scene


@dataclass(frozen=True, eq=False)
class Layout:
    """Nominal poses (tracker frame, mm) and tools of one layout."""

    name: str
    T_tracker_cam0: np.ndarray
    T_tracker_grid0: np.ndarray
    T_cam_grid0: np.ndarray
    T_scope_cam: np.ndarray
    T_gridmarker_grid: np.ndarray
    scope_tool: ToolGeometry
    board_tool: ToolGeometry
    p_scope_grip: np.ndarray
    description: str = ""

    @property
    def scope_marker_depth_mm(self) -> float:
        return float(-(self.T_tracker_cam0 @ se3.inv(self.T_scope_cam))[2, 3])

    @property
    def board_depth_mm(self) -> float:
        return float(-(self.T_tracker_grid0 @ se3.inv(self.T_gridmarker_grid))[2, 3])

    @property
    def T_tracker_scope0(self) -> np.ndarray:
        """Nominal scope-marker pose (the endoscope at rest), mm."""
        return self.T_tracker_cam0 @ se3.inv(self.T_scope_cam)

    @property
    def T_tracker_gridmarker0(self) -> np.ndarray:
        """Nominal board-marker pose (the board at rest), mm."""
        return self.T_tracker_grid0 @ se3.inv(self.T_gridmarker_grid)


def _view_points(params: Params) -> np.ndarray:
    """(K + 4, 3) mm: the inner corners and the outer corners of the printed squares (grid frame)."""
    b = params.board
    w = (params.board_cols + 1) * params.board_spacing_mm
    h = (params.board_rows + 1) * params.board_spacing_mm
    outline = np.array([[0.0, 0.0, 0.0], [w, 0.0, 0.0], [0.0, h, 0.0], [w, h, 0.0]])
    return np.vstack([b.points_grid, outline])


def layout_index(name: str) -> int:
    """Position of a layout in :data:`LAYOUTS` (seeds use it, so a subset of layouts keeps its draws)."""
    return list(LAYOUTS).index(name) if name in LAYOUTS else len(LAYOUTS)


def _facing(tool: ToolGeometry, T_tracker_tool: np.ndarray) -> ToolGeometry:
    """The same spheres, with the face normal turned towards the tracker at the nominal pose."""
    p = T_tracker_tool[:3, 3]
    n = T_tracker_tool[:3, :3].T @ (-p / np.linalg.norm(p))
    return ToolGeometry(tool.name, tool.p_tool_markers, n, tool.note + " (mounted facing the tracker)")


def build_layout(params: Params, name: str) -> Layout:
    """Nominal scene of one layout of Fig. 5 (see :data:`LAYOUTS` and the module docstring)."""
    if name not in LAYOUTS:
        raise InputError(f"unknown layout {name!r}; choose from {list(LAYOUTS)}")
    return layout_from(params, name, LAYOUTS[name])


def layout_from(params: Params, name: str, spec: tuple) -> Layout:
    """The nominal scene of a layout given as ``(board depth (mm), "toward" or "away", description)``
    (the form of :data:`LAYOUTS`' values; the distance sweep moves layout 1's geometry this way)."""
    depth, direction, desc = spec
    board = params.board
    centre = board.points_grid.mean(0)
    wd = float(np.mean(params.working_distance_mm))
    a = math.radians(params.scope_tilt_deg)
    # u: from the board towards the camera; the tracker is at the origin, the volume along -z
    u = np.array([math.sin(a), 0.0, math.cos(a) if direction == "toward" else -math.cos(a)])
    p_board = np.array([0.0, 0.0, -depth])
    z_cam = -u
    x_cam = np.cross([0.0, 1.0, 0.0], z_cam)
    x_cam /= np.linalg.norm(x_cam)
    R = np.column_stack([x_cam, np.cross(z_cam, x_cam), z_cam])
    T_tracker_cam0 = se3.from_R_t(R, p_board + wd * u)
    T_cam_grid0 = se3.from_R_t(np.eye(3), np.array([0.0, 0.0, wd]) - centre)
    T_tracker_grid0 = T_tracker_cam0 @ T_cam_grid0
    X = FORWARD_0.T_scope_cam
    T_grid_gridmarker = se3.from_R_t(np.eye(3), centre + [params.board_marker_offset_mm, 0.0, 0.0])
    Y = se3.inv(T_grid_gridmarker)
    scope_tool = _facing(GENERIC_SCOPE_TOOL, T_tracker_cam0 @ se3.inv(X))
    board_tool = _facing(GENERIC_4_MARKER_TOOL, T_tracker_grid0 @ T_grid_gridmarker)
    # grip: on the shaft, grip_from_marker_mm in front of the marker (scope frame: camera along -z)
    p_cam_scope = X[:3, 3]
    grip = p_cam_scope * (params.grip_from_marker_mm / np.linalg.norm(p_cam_scope))
    return Layout(
        name, T_tracker_cam0, T_tracker_grid0, T_cam_grid0, X, Y, scope_tool, board_tool, grip, desc
    )


def mount_relabelling(mount_deg: float) -> np.ndarray:
    """``T_scope_mounted`` (4, 4): the marker frame of a mounting in the simulated marker frame.

    The simulated marker frame (``scope``) has ``R_scope_cam = Rx(180 deg)``
    (:data:`SIMULATED_MOUNT_DEG`); the mounting ``mount_deg`` is the same spheres with their frame
    turned about the marker's x axis (perpendicular to the shaft and to the marker's offset from it) so
    that ``R_mounted_cam = Rx(mount_deg)``: ``T_mounted_cam = inv(P) T_scope_cam`` and every tracked
    pose ``T_tracker_mounted = T_tracker_scope P`` (the rigid fit of the spheres is exactly that). The
    identity for the simulated mounting itself.
    """
    angle = float(mount_deg)
    if not 0.0 <= angle <= 180.0:
        raise InputError(f"mount_deg must lie in [0, 180] deg; got {mount_deg!r}")
    if angle == SIMULATED_MOUNT_DEG:
        return np.eye(4)
    return se3.from_R_t(
        se3.exp_so3(np.array([math.radians(SIMULATED_MOUNT_DEG - angle), 0.0, 0.0])), np.zeros(3)
    )


def mounted_T_scope_cam(layout: Layout, P: np.ndarray) -> np.ndarray:
    """The true ``X`` in the marker frame of the relabelling ``P`` (:func:`mount_relabelling`), mm."""
    return layout.T_scope_cam if np.array_equal(P, np.eye(4)) else se3.inv(P) @ layout.T_scope_cam


def make_tracker(params: Params) -> OpticalTracker:
    """The simulated Polaris Spectra (one systematic field for the whole run)."""
    return OpticalTracker(POLARIS_SPECTRA, rng=np.random.default_rng([params.tracker_seed, 1]))


def true_camera() -> CameraModel:
    """The simulated scope's true camera (:data:`~endolab.sim.endoscopes.FORWARD_0`, with distortion)."""
    return FORWARD_0.camera


def relative_views(params: Params, rng: np.random.Generator, n: int) -> np.ndarray:
    """``T_cam_grid`` (n, 4, 4) of board views seen whole (the same generator for both motions).

    Whole: the 20 inner corners and the outer corners of the printed squares at least 5 px inside the
    720 x 576 image (a chessboard detector needs every square).
    """
    return views_of_board(
        rng,
        true_camera(),
        _view_points(params),
        n,
        distance_mm=params.working_distance_mm,
        max_view_angle_deg=params.max_view_angle_deg,
        max_roll_deg=params.max_roll_deg,
        margin_px=5.0,
    )
