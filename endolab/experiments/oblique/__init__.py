"""Paper 000: fast calibration of an EM-tracked oblique-viewing endoscope (Liu, Rice & Shekhar 2017).

X. Liu, C. E. Rice, R. Shekhar, "Fast calibration of electromagnetically tracked oblique-viewing rigid
endoscopes", IJCARS 12 (2017) 1685-1695 (``../shared/papers/000_*.txt``). Equation numbers below are
the paper's.

The method, as a procedure you can run on your own scope
---------------------------------------------------------
Two EM sensors: EMS1 on the telescope (frame ``ems1``, the simulator's ``scope``), EMS2 on the camera
head (``ems2``, the simulator's ``head``); the calibration plate carries a third sensor (``plate``,
the simulator's ``gridmarker``) at a known ``T_plate_grid``.

1. **Rotation centre** (step 1). Record EMS1 and EMS2 at 12 Hz for 15 s while turning the head; map the
   EMS2 origin into EMS1 (Eq. 1, ``p_ems1 = T_ems1_tracker T_tracker_ems2 p_ems2``) and fit the circle
   centre ``O_EMS1`` with Wu's RANSAC (2000 loops) -- :func:`estimate_rotation_centre`.
2. **First fCalib** (step 2): single-image calibration (SIC) of one plate image gives the intrinsics
   and ``T_cam_grid``; the hand-eye is then ``T_ems1_cam = T_ems1_tracker T_tracker_plate T_plate_grid
   T_grid_cam`` (one image, no motion needed) -- :func:`fcalib`. Record Pose 1 (both sensors).
3. **Guidance** (step 3): turn the head to 180 +/- 5 deg from Pose 1; :func:`guidance` says e.g.
   "rotate the camera head 12.0 deg more, clockwise (seen from behind the head)".
4. **Second fCalib** (step 4): Pose 2; ``O_IMG = (C(0) + C(180)) / 2`` (Eq. 2, :func:`o_img_midpoint`);
   the calibration with the smaller SIC RMS becomes the Initial Calibration and its pose the Initial Pose.

Then, for every new pose: the angle ``theta`` from the Initial Pose (:func:`rotation_angle_circle`:
magnitude from the initial and current EMS2 positions about ``O_EMS1`` in the circle's plane, sign by
Eq. 6, whose second term must read ``p_EMS1``, not ``p_EMS2`` as printed), the corrected camera matrix
``R_theta,O K`` (Eq. 3-5, :func:`image_rotation`, :func:`corrected_camera`; projected with endolab's own
camera model because ``R K`` is not a pinhole matrix), and corrected projections
(:meth:`ObliqueCalibration.project`).

Which rotation the head produces is not assumed: the physical simulator (:mod:`endolab.sim.oblique_scope`)
gives **a right-handed head rotation by +theta about the axis pointing to the tip -> the image rotates by
the paper's R^-_theta** (``ImageRotation(-theta, O_IMG)``, y down); :func:`head_to_image_angle` encodes
that and ``tests/test_exp_oblique.py`` checks it against the simulator's exact projection.

Beyond the paper (each an option of :class:`ObliqueCalibration`; :data:`ESTIMATORS`)
-----------------------------------------------------------------------------------
* ``o_img="exact"``: the exact ``O_IMG`` from the two principal points and the *signed* angle between
  the poses (:func:`o_img_exact`). The paper stops at two solutions because it uses ``|theta|``; the
  sign (Eq. 6, or the screw axis) picks one. At exactly 180 deg it equals Eq. 2.
* ``angle="screw"``: the head angle from the full relative rotation ``R_ems1_ems2`` about the screw axis
  of step 1 (:func:`endolab.solvers.rotation_centre.fit_screw_axis`), signed about the axis oriented
  towards the tip (found from the hand-eye's camera position), so it needs neither ``O_EMS1`` nor the
  assumption that the axis is EMS1's z.
* baselines: ``o_img="image_centre"`` (the paper's Fig. 7 reference) and ``o_img="principal_point"``
  (Wu et al. 2010).

Experiment 3, read two ways
---------------------------
The scope is held still for the whole of Experiment 3 (the paper's LEGO stand) and only the head turns.
The held pose is explicit (:attr:`Params.exp3_view` ``"held"``, :func:`exp3_hold_pose`): the telescope
keeps its Pose-2 pose relative to the plate, moved with it into the trainer when the calibration was made
on the bench (:attr:`Params.exp3_calibration_site`) and rolled about its shaft by
:attr:`Params.exp3_roll_deg`; the earlier plan's random re-draw of the view is kept as ``"redraw"`` (the
plan ``data/oblique_000`` was recorded with). The prediction of the corners is a parameter too
(:attr:`Params.exp3_protocol`, :mod:`.readings`): ``"paper"`` -- the plate's pose from a reference image
in the trainer, every other image through ``O_IMG``, its theta and the Initial Calibration (Eq. 3-5), EM
error through theta only; the paper's text supports this reading (section "Experiment 3": corners
"based on O_IMG, theta, and the Initial Calibration", theta from "tracking data of the two sensors",
the plate "used only for the corner point detection purpose"; the Discussion blames ``O_IMG`` and the
rotation angle) -- and ``"em_chain"``, a scenario beyond the paper: AR through EMS1, the field
generator and the plate sensor with the Initial Calibration's hand-eye.

Experiments (functions returning tables; the notebook ``notebooks/10_oblique_endoscope.ipynb`` runs them)
---------------------------------------------------------------------------------------------------
:func:`run` (``params``, ``source``) does the whole experiment and returns :class:`Results`: the
calibration trial of the source (:func:`run_trial`, :class:`Trial`), :func:`experiment1` (Table 1),
:func:`fig6_table` (Fig. 6), :func:`experiment2` (Table 2), :func:`experiment3` (Fig. 7 by both
readings, with an error budget), :func:`experiment4` (Fig. 8/9 overlays), :func:`timings` and
:func:`comparison_table`; :func:`fidelity_items` and :func:`closing_note` compare it all with the paper.
Beyond the paper (:mod:`.sweeps`), on the trial: the sweeps of what Fig. 7 and Table 1 depend on
(:func:`exp3_sweep`, :func:`em_orientation_sweep`, :func:`metal_distance_sweep`,
:func:`em_decomposition`, :func:`em_parameter_sweep`, :func:`table1_sd_sweep` with the scope's own metal,
:func:`head_distorter` and :func:`light_post_distorter`), the EM-chain scenarios
(:func:`em_chain_scenarios`), the reference image's angle (:func:`reference_angle_table`), the earlier
protocol (:func:`redraw_readings`) and the lever-arm sensitivity to EM errors (:func:`em_sensitivity`);
the Monte-Carlo study of Fig. 7 over freehand calibrations is :mod:`.study`. Figures are drawn from these
tables by :mod:`endolab.plotting.oblique` (plotting never computes; this package never imports
plotting). Simulated images are exact for a tilted axis: the angle-0 image is rendered through the
scope's ``CameraModel`` and warped by the scope's exact homography ``H(theta)`` (:func:`render_view`),
because :func:`endolab.sim.render.render_pattern` accepts only a ``CameraModel`` and Eq. 3-5 is only an
approximation for a decentred ``O_IMG``.

Sources
-------
``run(params, "recorded")`` reads the recorded session (:class:`SessionSource`: its tracker frames
through :class:`endolab.acquire.ReplayTrackerSource`); when ``params`` asks for another Experiment 3
plan than the session was recorded with, its Experiment 3 is simulated in the session's world after its
recorded calibration (:class:`RecordedCalibrationSource`); ``"live"`` plays the same plan through the NDI
emulator process and the real driver (:class:`EmulatorSource`, any :class:`Params`); ``"simulate"``
simulates it directly (:class:`SimulatedSource`). To calibrate a real scope, :class:`LiveSource` takes
a real tracker (e.g. :class:`endolab.acquire.LiveTrackerSource`) and camera and a trigger per image,
and :class:`ObliqueScopeCalibration` consumes its observations with feedback at each step;
``run(params, "live", camera=..., tracker_url=..., tools=...)`` takes the recording plan's stills from a
camera (:func:`camera_source`; the tracker defaults to the emulator, with the simulated truth).

Calibrate your own scope
------------------------
``endolab calibrate oblique`` (:func:`calibrate_oblique`, :mod:`.procedure`) runs steps 1-4 from a
recorded session, the emulator or a live tracker and camera (:class:`LiveSource` with
:class:`LivePrompts`) and writes a calibration file (:func:`oblique_record`) and a report
(:mod:`.calibration_report`); :func:`read_oblique_calibration` reads the file back as an
:class:`ObliqueCalibrationFile` whose ``camera_at(T_tracker_ems1, T_tracker_ems2)`` is the
rotation-corrected camera of a new pose; :func:`publish_oblique` (:mod:`.publish`) sends it, with each
frame overlaid, to 3D Slicer over OpenIGTLink.

Recorded session: ``endolab record-dataset 000 --out data/oblique_000`` runs the NDI emulator (Aurora
profile, a virtual clock) on :func:`recording_scene`, records every poll through
:class:`endolab.io.session.Recorder` and adds the rendered stills (:func:`record_dataset` with
:func:`dataset_params`).

Layout
------
:mod:`.params` (``Params``, ``PUBLISHED``, ``ESTIMATORS``), :mod:`.simulation` (world, plans, scenes,
images), :mod:`.sources` (observations: simulated, emulated, recorded, live; the dataset recorder),
:mod:`.equations` (Eq. 1-6, guidance), :mod:`.calibration` (fCalib, the result, the stateful driver,
one trial), :mod:`.readings` (Experiment 3's two readings and their budgets), :mod:`.tables` (the
paper's tables and Fig. 6), :mod:`.findings` (the fidelity items, the closing note), :mod:`.sweeps`
(the analyses beyond the paper),
:mod:`.study` (the Monte-Carlo study), :mod:`.run` (:func:`run`), :mod:`.procedure`,
:mod:`.oblique_file` and :mod:`.calibration_report` (``endolab calibrate oblique``, its file and report),
:mod:`.publish` (to Slicer).
Everything public is importable from ``endolab.experiments.oblique``.

No parameter here was chosen to reproduce a published number; every value is from the paper (with its
place) or marked ASSUMPTION.
"""

from .calibration import FCalib as FCalib
from .calibration import Feedback as Feedback
from .calibration import ObliqueCalibration as ObliqueCalibration
from .calibration import ObliqueScopeCalibration as ObliqueScopeCalibration
from .calibration import Trial as Trial
from .calibration import calibrate_from as calibrate_from
from .calibration import fcalib as fcalib
from .calibration import hand_eye_single as hand_eye_single
from .calibration import run_trial as run_trial
from .equations import corrected_camera as corrected_camera
from .equations import eq6_sign as eq6_sign
from .equations import estimate_rotation_centre as estimate_rotation_centre
from .equations import guidance as guidance
from .equations import head_to_image_angle as head_to_image_angle
from .equations import image_rotation as image_rotation
from .equations import o_img_exact as o_img_exact
from .equations import o_img_exact_candidates as o_img_exact_candidates
from .equations import o_img_midpoint as o_img_midpoint
from .equations import points_in_ems1 as points_in_ems1
from .equations import rotation_angle_circle as rotation_angle_circle
from .equations import rotation_angle_plane as rotation_angle_plane
from .equations import rotation_angle_screw as rotation_angle_screw
from .findings import closing_note as closing_note
from .findings import fidelity_items as fidelity_items
from .live import CameraSource as CameraSource
from .live import camera_source as camera_source
from .oblique_file import POINTS as POINTS
from .oblique_file import ObliqueCalibrationFile as ObliqueCalibrationFile
from .oblique_file import oblique_record as oblique_record
from .oblique_file import read_oblique_calibration as read_oblique_calibration
from .params import ESTIMATORS as ESTIMATORS
from .params import EXP3_PROTOCOLS as EXP3_PROTOCOLS
from .params import PUBLISHED as PUBLISHED
from .params import Params as Params
from .procedure import LivePrompts as LivePrompts
from .procedure import calibrate_oblique as calibrate_oblique
from .publish import ObliqueFrame as ObliqueFrame
from .publish import ObliqueSample as ObliqueSample
from .publish import publish_oblique as publish_oblique
from .readings import BUDGET_COLUMNS as BUDGET_COLUMNS
from .readings import error_budget_summary as error_budget_summary
from .readings import experiment3 as experiment3
from .readings import reference_observation as reference_observation
from .readings import reference_plate_pose as reference_plate_pose
from .readings import trial_detect as trial_detect
from .run import Results as Results
from .run import run as run
from .simulation import TUBE_GRID_MM as TUBE_GRID_MM
from .simulation import TUBE_WIDTH_MM as TUBE_WIDTH_MM
from .simulation import T_plate_grid_default as T_plate_grid_default
from .simulation import TrialPlan as TrialPlan
from .simulation import build_scene as build_scene
from .simulation import build_world as build_world
from .simulation import exp3_hold_pose as exp3_hold_pose
from .simulation import head_distorter as head_distorter
from .simulation import light_post_distorter as light_post_distorter
from .simulation import make_scope as make_scope
from .simulation import metal_objects as metal_objects
from .simulation import plan_trial as plan_trial
from .simulation import plate_texture as plate_texture
from .simulation import render_view as render_view
from .sources import RECORDED_TRIAL as RECORDED_TRIAL
from .sources import TOOLS as TOOLS
from .sources import EmulatorSource as EmulatorSource
from .sources import ListSource as ListSource
from .sources import LiveSource as LiveSource
from .sources import Observation as Observation
from .sources import RecordedCalibrationSource as RecordedCalibrationSource
from .sources import SessionSource as SessionSource
from .sources import SimulatedSource as SimulatedSource
from .sources import dataset_params as dataset_params
from .sources import default_session_path as default_session_path
from .sources import record_dataset as record_dataset
from .sources import recording_plan as recording_plan
from .sources import recording_scene as recording_scene
from .sweeps import TRACKING_ONLY as TRACKING_ONLY
from .sweeps import em_chain_scenarios as em_chain_scenarios
from .sweeps import em_decomposition as em_decomposition
from .sweeps import em_orientation_sweep as em_orientation_sweep
from .sweeps import em_parameter_sweep as em_parameter_sweep
from .sweeps import em_sensitivity as em_sensitivity
from .sweeps import exp3_sweep as exp3_sweep
from .sweeps import metal_distance_sweep as metal_distance_sweep
from .sweeps import redraw_readings as redraw_readings
from .sweeps import reference_angle_table as reference_angle_table
from .sweeps import retrack as retrack
from .sweeps import step1_circles as step1_circles
from .sweeps import table1_sd_sweep as table1_sd_sweep
from .tables import comparison_table as comparison_table
from .tables import experiment1 as experiment1
from .tables import experiment2 as experiment2
from .tables import experiment4 as experiment4
from .tables import explorer_frames as explorer_frames
from .tables import fig6_table as fig6_table
from .tables import overlay_frame as overlay_frame
from .tables import timings as timings
