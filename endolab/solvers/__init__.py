"""Calibration solvers on arrays (numpy / scipy / cv2; no files, devices or plots).

Each problem has a function ``solve_...`` / ``calibrate_...`` / ``fit_...`` returning a frozen result
with the estimate named by its frames and its diagnostics; a stateful class wraps a function where
data arrive one frame at a time (:class:`ProgressiveInvariantPoint`).

========================  ===================================================================================
module                    problem
========================  ===================================================================================
:mod:`.pnp`               pose of a pattern in one image, any camera model (``T_cam_grid``), OpenCV fast path
:mod:`.camera_calib`      Zhang (multi-view), stereo, triangulation
:mod:`.sic`               single-image calibration (division / Kannala-Brandt, BIC model choice)
:mod:`.handeye`           AX = XB (``T_scope_cam``): Tsai, Park, Daniilidis, Kronecker, OpenCV; ML; robust
:mod:`.robot_world`       AX = YB (``T_scope_cam``, ``T_tracker_grid``): Li, Shah, Kronecker
:mod:`.axbyc`             AX = BYC, paper 001 (``T_scope_cam``, ``T_gridmarker_grid``)
:mod:`.noise_models`      tracked-pose noise: PoseNoise (covariance or function of the pose), SystematicField
:mod:`.handeye_model`     the hand-eye family's measurement model (noise, corners, linearisation, Schur)
:mod:`.handeye_pipeline`  the hand-eye family's closed form -> robust -> ML -> diagnostics pipeline
:mod:`.pivot`             pivot calibration (``p_tool_tip``, ``p_tracker_pivot``)
:mod:`.invariant_point`   invariant point, paper 002 (``T_scope_cam``, ``p_tracker_point``), progressive
:mod:`.rotation_centre`   rotation centre: Wu's RANSAC (paper 000), geometric circle, screw axis
:mod:`.bounds`            Cramer-Rao machinery and hand-eye bounds; :mod:`.bounds_points` point problems
:mod:`.guidance`          next move of a hand-eye acquisition from the Fisher information; stop rule
========================  ===================================================================================
"""

from .axbyc import AXBYC_METHODS, solve_axbyc
from .camera_calib import calibrate_camera, calibrate_stereo, triangulate
from .handeye import HAND_EYE_METHODS, CornerObservations, PoseNoise, motion_diversity, solve_hand_eye
from .invariant_point import InvariantPointBase, ProgressiveInvariantPoint, solve_invariant_point
from .noise_models import SystematicField
from .pivot import PIVOT_METHODS, solve_pivot
from .pnp import solve_pnp
from .robot_world import ROBOT_WORLD_METHODS, solve_robot_world
from .rotation_centre import CIRCLE_METHODS, fit_rotation_circle, fit_screw_axis
from .sic import SICGates, calibrate_single_image

__all__ = [
    "solve_pnp",
    "calibrate_camera",
    "calibrate_stereo",
    "triangulate",
    "calibrate_single_image",
    "SICGates",
    "solve_hand_eye",
    "PoseNoise",
    "SystematicField",
    "CornerObservations",
    "motion_diversity",
    "HAND_EYE_METHODS",
    "solve_robot_world",
    "ROBOT_WORLD_METHODS",
    "solve_axbyc",
    "AXBYC_METHODS",
    "solve_pivot",
    "PIVOT_METHODS",
    "solve_invariant_point",
    "ProgressiveInvariantPoint",
    "InvariantPointBase",
    "fit_rotation_circle",
    "fit_screw_axis",
    "CIRCLE_METHODS",
]
