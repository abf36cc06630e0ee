"""Paper 001 end to end: calibrating a tracked endoscope by moving the board (AX = BYC) or the endoscope.

Kim, Hong et al., "Effective calibration of an endoscope to an optical tracking system for medical
augmented reality" (Cogent Engineering 2017, ``shared/papers/001_...``). A tracked calibration board
(5 x 4 corners, 15 mm) is seen by a tracked 0-deg endoscope (720 x 576 px) under an NDI Polaris Spectra.
Either the endoscope is moved over a static board (AX = XB, AX = YB) or the board is moved under a
static endoscope (AX = BYC, paper Eq. 2-9). 30 trials of 30 poses in each of three layouts (Fig. 5);
each result is scored on 50 held-out poses by the re-projection chain of Eq. 10 and the mean error of
Eq. 11 (Fig. 6a), and the methods are compared by a one-sided t-test at 5 %.

What this module simulates and computes (every choice the paper leaves open is stated here)
--------------------------------------------------------------------------------------------
* **Tracker**: :data:`~endolab.sim.trackers.POLARIS_SPECTRA` (paper 2.4) with its distance-dependent
  model (:class:`~endolab.sim.trackers.OpticalTracker`: a fixed, smooth systematic field whose size
  grows linearly across and quadratically along the viewing ray, plus jitter; every sphere measured,
  the tool refitted). One tracker "world" (one systematic field) per run, shared by all layouts and
  trials: it is one device. No parameter of it was chosen for this experiment.
* **Layouts** (Fig. 5; the paper gives no distances, so these are **assumptions**, :data:`LAYOUTS`):
  the board centre at ``board_depth_mm`` in front of the tracker, the endoscope looking at it from
  ``working_distance_mm`` along a line tilted ``scope_tilt_deg`` from the tracker's axis, its shaft
  pointing towards the tracker (``toward``: the head marker is nearer than the board) or away from it
  (``away``: the head marker is farther). Layout 1: board at 1400 mm, scope toward (both near: scope
  marker at 1054 mm). Layout 2 (endoscope far): board at 1400 mm, scope away (marker at 1746 mm).
  Layout 3 (board far): board at 1850 mm, scope toward (marker at 1504 mm). (At first the board of
  layouts 1 and 2 stood at 1300 mm; that put layout 1's scope marker on the Spectra volume's 950 mm
  front face, and 90 % of the moving-endoscope poses left the volume: the paper reports no such loss
  in layout 1.) With a rigid 300 mm scope the marker and the board cannot be more than about 400 mm
  apart in depth. Each marker is mounted facing the tracker in the nominal pose (paper 2.4: "the
  location and direction of the markers ... were carefully selected"). The tracker model has a volume
  and a marker-facing limit but no occluders, so the line-of-sight losses the paper reports for layout 3
  do not arise.
* **Markers**: the scope marker :data:`~endolab.sim.trackers.GENERIC_SCOPE_TOOL` 300 mm behind the
  camera, 40 mm off the shaft (:data:`~endolab.sim.endoscopes.FORWARD_0`); the board marker
  :data:`~endolab.sim.trackers.GENERIC_4_MARKER_TOOL` in the board's plane ``board_marker_offset_mm``
  (100 mm, **assumption**; the paper asks only that it be "sufficiently close") from the pattern centre.
* **Views**: the same generator of relative views (:func:`~endolab.sim.motions.views_of_board`,
  80-120 mm, view angle <= 35 deg, roll <= 45 deg; **assumptions**; the printed squares, not only the
  20 inner corners, inside the image, as a chessboard detector needs) for both motions: moving the
  endoscope (ME) puts the camera at ``T_grid_cam = inv(T_cam_grid_i)`` around the static board; moving
  the board (MB) puts the board at ``T_cam_grid_i`` in front of the static camera. The relative motions
  ``D`` have the same distribution; what differs is **where the markers travel** (Fig. 4: the scope
  marker swings on a 380 mm lever when the endoscope turns, the board marker only 100 mm from the
  board) and **who trembles**.
* **The protocol as a motion script** (:func:`plan_segment`): one acquisition (a trial's 30 poses, or
  the 50 evaluation poses) is a continuous-time ground-truth motion of the hand-held body through a
  :class:`~endolab.sim.scene.SimScene`: it starts at its nominal pose, and for every candidate view
  moves there in ``reaction_s + max(angle / hand_rate_deg_s, grip travel / hand_speed_mm_s)``
  (screw motion), holds still for ``dwell_s``, and the image is taken; if a marker is not tracked there
  (a sphere out of the volume, the marker facing away) the operator notices
  within ``check_s`` and moves on to the next candidate (views whose board would leave the image are
  never visited: the operator watches the video). All five timing constants are **assumptions**, equal
  for both bodies: the script models no ergonomics (weight, cable, which hand), only geometry.
* **Hand tremor**: the hand-held body (the endoscope in ME, the board in MB; the other rests on the
  table or a holder, **assumption**) carries :func:`~endolab.sim.motions.physiological_tremor`
  (0.1 mm, 8-12 Hz, about a grip 50 mm in front of the scope marker, or the board marker). Tremor seen
  identically by camera and tracker cancels; it matters through their unsynchronised sampling: the
  captured video frame is exposed at a uniformly random phase of the camera's 30 fps clock before the
  button press, and paired with the tracker frame (Spectra 60 Hz) nearest its exposure, so the two
  sample the trembling body up to half a tracker period apart. This is our model of the paper's
  "hand tremor"; the paper quantifies none.
* **Tracker samples** come from :class:`~endolab.sim.streams.TrackerStream` at those frames (the noise
  of the emulator's 64-frame blocks), so that a session recorded through the NDI emulator process
  (:func:`record_dataset`) and the direct simulation give the same numbers.
* **Images** (``Params.corners``): ``"projected"`` (default): the true camera (with distortion)
  projects the 20 corners, plus isotropic Gaussian noise ``corner_noise_px`` per axis (0.2 px,
  **assumption**: typical sub-pixel chessboard detection). ``"rendered"``: each view is rendered by
  :func:`endolab.sim.render.render_pattern` (paper 001 preset: 720 x 576, point light at the tip,
  vignetting, ``render_conditions`` "clean": blur 0.8 px, noise 2 DN, JPEG q90; no circular field stop,
  an **assumption**: with the preset's 270 px stop the 90 x 75 mm board would have to be twice as far)
  and detected by :meth:`endolab.patterns.Chessboard.detect` (OpenCV's ``findChessboardCornersSB`` seed,
  then endolab's verified growth); a view with fewer than 12 corners found, or not labelled absolutely,
  is lost (a real operator would retake it; the script does not), and the corners a usable view misses
  are left out of PnP, the ML and Eq. 11.
* **Camera calibration** (paper 2.4, 3): Zhang (:func:`~endolab.solvers.camera_calib.calibrate_camera`,
  5 distortion terms) on 30 such views; its RMS is reported beside the paper's 0.26 px (a consequence
  of the corner model, not fitted). ``C_i`` is then PnP of each view with the calibrated camera
  (OpenCV's iterative PnP).
* **Mounting** (``Params.scope_mount_deg``, :func:`mount_relabelling`): the simulated scope's marker
  frame has ``R_scope_cam = Rx(180 deg)`` exactly (:data:`~endolab.sim.endoscopes.FORWARD_0`: the
  marker's z looks back along the shaft), which is Tsai-Lenz's singular point (its ``R_X`` is
  parametrised by ``tan(theta / 2) n``). The mounting is the rotation angle of ``X`` about the marker's
  x axis (perpendicular to the shaft and to the marker's offset from it); the same spheres, their frame
  turned: every tracked scope pose becomes ``T_tracker_scope P`` and ``X`` becomes ``inv(P) X``, which is
  exactly what the tracker reports for a marker whose tool definition puts its axes there. The world
  (the spheres facing the tracker, every random draw) does not change, so the recorded session
  ``data/board_motion_001`` (made with Rx(180 deg)) is analysed at any mounting by relabelling its poses,
  and only a solver whose answer depends on the frame (Tsai-Lenz) changes with it. The default
  172.8 deg is the rotation angle of the calibrated hand-eye of the Viking laparoscope endolab ships
  (172.77 deg, :func:`real_mounting_table`), the scope :data:`~endolab.sim.endoscopes.FORWARD_0`'s camera
  and lever arm come from (NifTK's laparoscope: 122-128 deg); it was taken from the data, not from any
  result. The mounting sweep (:func:`score_mountings`, :func:`mounting_table`) solves the same trials at
  0-180 deg.
* **Solvers** (``Params.solvers``, :data:`SOLVER_SETS`): ``"paper"``, the paper's solvers as it writes
  them: AX = XB by Tsai & Lenz 1989 (``solve_hand_eye(method="tsai")``; the paper cites Tsai and does
  not name its AX = XB solver) at the run's mounting, with the solver's default pair selection (all
  pairs ``i < j``, those whose motion rotates by more than ``max_pair_rotation_deg`` = 175 deg
  skipped): the protocol's endoscope motions rotate by at most about 70 deg between two poses (52-68
  deg in three simulated trials of each layout), so no pair is skipped and this is the published
  all-pairs method; AX = YB by the paper's Eq. 2-7 (``axyb_method
  "paper001"``, :func:`paper_axyb`): Sect. 2.1 defines A by the tracker and B by the camera calibration,
  Sect. 2.3 solves D X = Y C (D from the tracker) by Eq. 2-7 as "the previous methods to solve the
  AX = YB equation", so the tracker pose is on the left (``solve_axbyc`` with ``B = I``, ``Y =
  T_tracker_grid``); AX = BYC by the literal Eq. 7-9 (``solve_axbyc(method="paper001")``); all closed
  form, no refinement, as in the paper. ``"rxpi-li"``, endolab's earlier "paper" set, kept labelled as
  what it is: Tsai at the simulator's own Rx(180 deg) and AX = YB by Li, Wang & Wu 2010's system set up
  as OpenCV does (``solve_robot_world(method="li")``: the camera pose on the left, so its translation
  rows carry the metre-long tracker-to-marker vector), Eq. 7-9 for AX = BYC. The paper's text supports
  the tracker-on-the-left reading; Li's own (and OpenCV's) set-up is the other. ``"endolab"``: the
  unit-independent closed forms (``kronecker`` for AX = XB and AX = YB, ``rotation-first`` for AX =
  BYC). ``"ml"``: those closed forms refined by maximum likelihood on the raw measurements (both
  tracked poses and the corners of every view; :mod:`endolab.solvers.handeye`) with the noise a user
  would assume: each marker's pose covariance from a rigid fit of its spheres under white, isotropic
  sphere error of the data sheet's RMS (:func:`tracker_pose_noise`), and the corner noise implied by
  the camera calibration's RMS (:func:`pixel_sigma_from`). The tracker's real error is mostly
  systematic (correlated between poses), which this model does not know.
* **Eq. 10 scoring** needs ``X`` and the board-marker-to-board ``Y = T_gridmarker_grid``: AX = BYC
  gives it; for AX = XB it is derived from X over the calibration poses,
  ``Y = mean_i inv(B_i) A_i X inv(C_i)`` (chordal mean); for AX = YB its ``T_tracker_grid`` is turned
  into ``Y = inv(mean_i B_i) T_tracker_grid`` through the (static) board marker's mean pose. Then
  ``p = K [I 0] X^-1 A^-1 B Y P`` for the 50 evaluation poses, **with the calibrated distortion**
  (Eq. 10 shows only K; the simulated scope has barrel distortion, k1 = -0.35, so dropping it would
  measure the lens, not the calibration; ``eq10_distortion=False`` drops it).
* **Evaluation poses**: one set of 50 held-out poses per layout and motion (the paper: "the results
  were evaluated by using 50 different poses that were not used for the calibration process"), shared
  by the 30 trials, acquired like the calibration poses; each method is scored on the set of its
  **own motion** (ME methods on ME poses, AX = BYC on MB poses). The tracker's error at the evaluation
  poses therefore enters the score, as in the paper. The table also gives every method scored on both
  evaluation sets, and the error of X against the simulated truth.
* **t-test**: one-sided, H1 "AX = BYC has the smaller mean error", at 5 %, **unpaired** Welch
  (ME and MB are separate acquisitions; the paper used OriginPro and does not say which form).
* **Acquisition times** (Fig. 6b): the paper's 93 s vs 141 s came from four volunteers. Ours are read
  from the recorded session's host timestamps (the recorder's clock follows the emulator's virtual
  clock), so they are the motion script's: they follow from the five timing assumptions and from the
  geometry (how far the hand travels, how many candidate poses lose the line of sight); they say
  nothing about people.
* **Sources**: ``"simulate"`` runs all of this directly; ``"recorded"`` reads ``data/board_motion_001``
  (:func:`record_dataset`: the tracker through the NDI emulator process, the real driver and the
  crash-safe Recorder; rendered and detected corners; the first :data:`RECORDED_TRIALS` trials and the
  evaluation sets of every layout), which the direct simulation reproduces to the BX reply's float32
  quantisation (``tests/test_exp_board_motion.py``). ``"live"`` records one layout from a real tracker
  and camera (:mod:`.live`: :class:`LiveAcquisition` step by step, :func:`acquire_live` all of it; a
  capture is one tracker poll of ``scope`` and ``gridmarker`` and one camera frame, taken on a trigger
  or when the tools are still) into a session of the same format, read back by the recorded path; no
  truth beside it. :func:`emulated_live` runs it through the NDI emulator and a rendered video file.
* **Real data**: the Viking (tracked pattern: all three formulations) and NifTK (no pattern marker:
  AX = XB and AX = YB) sets, with pose-consistency residuals ``X^-1 A^-1 B Y`` (or ``X^-1 A^-1 Y``)
  against the measured ``T_cam_grid`` (mm, deg), in-sample and leave-one-out. These sets carry no image
  points of held-out views, so Eq. 11 cannot be computed on them.

Run ``endolab record-dataset 001 --out data/board_motion_001`` to regenerate the recorded session
(about 3 min; :func:`dataset_params`, :func:`record_dataset`).

Layout
------
:mod:`.params` (``Params``, ``PUBLISHED``, ``LAYOUTS``, the layouts, the tracker, the relative views),
:mod:`.simulation` (the motion script, the scenes, the corners, projected or rendered and detected, and
the script measured: ``Acquisition``, ``Protocol``, ``simulate_protocol``), :mod:`.sources` (the
recorded session, written and read; the emulator's scenes), :mod:`.live` (one layout from a tracker and
a camera, recorded) and :mod:`.live_emulated` (the same through the emulator and a rendered video),
:mod:`.equations` (Eq. 10 and 11),
:mod:`.calibration` (the camera calibration, the three formulations with each solver set, the trials
scored, the mounting relabelled and swept), :mod:`.tables` (the summary and the t-tests, times, corners,
the mechanism, the real data, the solver sets, the real scopes' mountings, the mounting sweep reduced),
:mod:`.findings` (the paper's claims judged on those tables, the generated reading of the t-tests, the
fidelity items), :mod:`.study` (the Monte-Carlo studies: Fig. 6a, the
pose-count and distance sweeps with their Cramer-Rao bounds, their converters, and the sweeps' tables as
their studies run in this process), :mod:`.run` (``run``, ``Results``). Each imports only those before it;
everything public is importable from ``endolab.experiments.board_motion``.
"""

from ...io.session import session_checksum as session_checksum
from .calibration import calibrate_intrinsics as calibrate_intrinsics
from .calibration import calibrate_views as calibrate_views
from .calibration import corner_observations as corner_observations
from .calibration import mounted as mounted
from .calibration import mounted_tool as mounted_tool
from .calibration import paper_axyb as paper_axyb
from .calibration import pixel_sigma_from as pixel_sigma_from
from .calibration import run_trials as run_trials
from .calibration import score_mountings as score_mountings
from .calibration import score_trials as score_trials
from .calibration import solve_formulation as solve_formulation
from .calibration import solve_method as solve_method
from .calibration import solver_methods as solver_methods
from .calibration import solver_mount_deg as solver_mount_deg
from .calibration import tracker_pose_noise as tracker_pose_noise
from .equations import eq10_pose_chain as eq10_pose_chain
from .equations import eq10_project as eq10_project
from .equations import eq11_error_px as eq11_error_px
from .findings import CLAIMS as CLAIMS
from .findings import Claim as Claim
from .findings import comparison_table as comparison_table
from .findings import fidelity_items as fidelity_items
from .findings import findings_table as findings_table
from .findings import reading_table as reading_table
from .live import PROTOCOL_TOOLS as PROTOCOL_TOOLS
from .live import CaptureResult as CaptureResult
from .live import LiveAcquisition as LiveAcquisition
from .live import LiveStep as LiveStep
from .live import acquire_live as acquire_live
from .live import live_plan as live_plan
from .live_emulated import ScriptedOperator as ScriptedOperator
from .live_emulated import emulated_live as emulated_live
from .params import CORNER_MODES as CORNER_MODES
from .params import EVAL_TRIAL as EVAL_TRIAL
from .params import LAYOUTS as LAYOUTS
from .params import METHODS as METHODS
from .params import MOTION_OF as MOTION_OF
from .params import MOTIONS as MOTIONS
from .params import MOUNT_OF_SOLVERS as MOUNT_OF_SOLVERS
from .params import MOUNT_SWEEP_FORMS as MOUNT_SWEEP_FORMS
from .params import PUBLISHED as PUBLISHED
from .params import RECORDED_TRIALS as RECORDED_TRIALS
from .params import SIMULATED_MOUNT_DEG as SIMULATED_MOUNT_DEG
from .params import SOLVER_SETS as SOLVER_SETS
from .params import SOLVERS as SOLVERS
from .params import UNIT_INDEPENDENT_SOLVERS as UNIT_INDEPENDENT_SOLVERS
from .params import Layout as Layout
from .params import Params as Params
from .params import build_layout as build_layout
from .params import layout_from as layout_from
from .params import make_tracker as make_tracker
from .params import mount_relabelling as mount_relabelling
from .params import mounted_T_scope_cam as mounted_T_scope_cam
from .params import relative_views as relative_views
from .params import true_camera as true_camera
from .run import SOURCES as SOURCES
from .run import Results as Results
from .run import params_dict as params_dict
from .run import run as run
from .simulation import Acquisition as Acquisition
from .simulation import CaptureTruth as CaptureTruth
from .simulation import Protocol as Protocol
from .simulation import Segment as Segment
from .simulation import corner_views as corner_views
from .simulation import detect_corners as detect_corners
from .simulation import intrinsic_views as intrinsic_views
from .simulation import layout_protocol as layout_protocol
from .simulation import measure_direct as measure_direct
from .simulation import measure_plans as measure_plans
from .simulation import measured_acquisition as measured_acquisition
from .simulation import plan_segment as plan_segment
from .simulation import protocol_scene as protocol_scene
from .simulation import render_view as render_view
from .simulation import seeded_trial_protocol as seeded_trial_protocol
from .simulation import segment_truth as segment_truth
from .simulation import simulate_acquisition as simulate_acquisition
from .simulation import simulate_protocol as simulate_protocol
from .simulation import trial_tracker as trial_tracker
from .simulation import usable_views as usable_views
from .sources import EMULATOR_SCENES as EMULATOR_SCENES
from .sources import RecordedCaptures as RecordedCaptures
from .sources import RecordedSession as RecordedSession
from .sources import dataset_params as dataset_params
from .sources import default_session_path as default_session_path
from .sources import emulator_scene_layout_1 as emulator_scene_layout_1
from .sources import emulator_scene_layout_2 as emulator_scene_layout_2
from .sources import emulator_scene_layout_3 as emulator_scene_layout_3
from .sources import example_capture as example_capture
from .sources import load_session as load_session
from .sources import record_dataset as record_dataset
from .sources import recording_scene as recording_scene
from .study import POSE_SWEEP_SOLVERS as POSE_SWEEP_SOLVERS
from .study import board_distance_study as board_distance_study
from .study import board_distance_table as board_distance_table
from .study import board_distance_trial as board_distance_trial
from .study import board_motion_poses_study as board_motion_poses_study
from .study import board_motion_study as board_motion_study
from .study import board_motion_trial as board_motion_trial
from .study import board_motion_trials as board_motion_trials
from .study import board_poses_table as board_poses_table
from .study import board_poses_trial as board_poses_trial
from .study import distance_table as distance_table
from .study import distance_trial as distance_trial
from .study import poses_table as poses_table
from .study import poses_trial as poses_trial
from .tables import acquisition_time_table as acquisition_time_table
from .tables import corner_comparison_table as corner_comparison_table
from .tables import corner_error_table as corner_error_table
from .tables import corner_timing as corner_timing
from .tables import layout_table as layout_table
from .tables import mounting_marks as mounting_marks
from .tables import mounting_table as mounting_table
from .tables import movement_table as movement_table
from .tables import one_sided_ttest as one_sided_ttest
from .tables import pose_time_table as pose_time_table
from .tables import real_data_table as real_data_table
from .tables import real_mounting_table as real_mounting_table
from .tables import solver_sets_table as solver_sets_table
from .tables import summary_table as summary_table
from .tables import ttest_table as ttest_table
