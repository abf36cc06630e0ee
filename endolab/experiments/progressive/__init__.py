"""Paper 002 end to end: progressive invariant-point hand-eye calibration of a stereo laparoscope.

Shao, Luo et al., "Progressive hand-eye calibration for laparoscopic surgery navigation"
(``shared/papers/002_...``). A 1 mm dot on paper is imaged by a tracked stereo laparoscope moved within
a cone of about 60 deg whose apex is near the dot; each frame's triangulated dot and marker pose are
added to a buffer and Eq. 3 is re-solved by Levenberg-Marquardt, warm-started from the previous
iteration. Forward (mm) and backward (px) errors are reported per iteration (Figs. 5 and 6).

What this package simulates, records and computes
--------------------------------------------------
* **Scene** (:func:`build_scene`): the dot at the world origin on a table (world z up); an NDI Polaris
  Spectra (paper 2.1) above; the stereo rig :data:`~endolab.sim.endoscopes.STEREO_002` (two 640 x 480
  cameras, 60 mm baseline) with its marker; a 3-sphere pointer. Timeline: the pointer pivots in a
  divot (pivot calibration, :func:`~endolab.solvers.pivot.solve_pivot`), rests with its tip on the dot
  (probing: ``X_tracker_base``), is lifted away; then the scope visits 70 poses of a cone of 60 deg full
  aperture around the dot (:func:`~endolab.sim.motions.cone_motion`), holding each for a moment while
  a stereo pair and the marker pose are taken at the same tracker frame, with hand tremor.
* **Apex near the dot**: with the apex exactly at the dot, the dot's camera coordinates would all lie on
  one line (the rig's axis) and the rotation about it would be unobservable; each view is shifted
  sideways by up to ``aim_radius_mm`` so the apex is "roughly located at the dot" (paper 2.2).
* **Frames** (paper 4: 70 frames, Figs. 5-6: 60 iterations): frames 0-9 are the base/test frames
  (frame 0 is the **base pair**: its left image gives ``X_L_base``), frames 10-69 are the 60
  calibration frames, one per iteration. The paper does not say what the 10 frames not plotted were;
  this split is our reading.
* **Stereo calibration** (paper 2.2, OpenCV checkerboard): rendered views of a
  :class:`~endolab.patterns.Chessboard` through both cameras, detected,
  :func:`~endolab.solvers.camera_calib.calibrate_stereo`; kept in the session as JSON
  (:meth:`StereoRig.to_json` / :meth:`StereoRig.from_json`).
* **Dot**: :func:`endolab.patterns.detect_dot` (grayscale, smoothing, blob detection,
  sub-pixel moments, and the projected-circle-centre correction the paper does not make);
  :func:`~endolab.solvers.camera_calib.triangulate` into the left camera frame.
* **Progressive calibration**: nine parameters ``(r, t, q)``: the rotation of ``T_scope_left`` as a
  **rotation vector** ``r`` (axis times angle, rad; the paper says only "R ... with three
  components"), its translation ``t`` (mm) and the dot ``q = X_tracker_point`` (mm). Residual Eq. 3,
  ``T_tracker_scope[i] X p_left[i] - q`` (mm), solved by MINPACK LM (``scipy.optimize.least_squares``,
  ``method="lm"``). **First iterations**: 1 and 2 frames give 3 and 6 residuals for 9 unknowns, so no
  estimate exists (NaN errors); iteration 3 (9 residuals) is the first LM solve, from the paper's
  start ``X = I, q = 0``; every later iteration starts from the previous one. Variants
  (:data:`VARIANTS`): the paper's; the same LM started at iteration 5 from endolab's closed form
  (:func:`~endolab.solvers.invariant_point.solve_invariant_point`'s linear start); and endolab's
  robust :class:`~endolab.solvers.invariant_point.ProgressiveInvariantPoint` (closed-form start,
  warm starts, Cauchy loss with outlier flagging; it needs 5 frames).
* **Errors**: forward (Eq. 2): each test frame's triangulated dot mapped to the tracker and compared
  with the probed point; the total is the RMS over the 10 test frames of the distance, the x/y/z parts
  the RMS of each component (so ``total^2 = x^2 + y^2 + z^2``). Backward (Eq. 4, then the projection
  the paper leaves implicit): the estimated ``q`` mapped into the base frame's left camera and
  projected, minus the base image's dot (px, signed u/v).
* **Outlier** (paper 4: iteration 5, "a wrong localization of RPM's pose"): the marker pose of
  calibration frame 5 is replaced by a wrong one (rotated by ``outlier_rot_deg`` about a random axis
  through the marker and shifted by ``outlier_trans_mm``; our assumption, the paper gives no size),
  **injected at analysis time and labelled**; the recording stays clean.
* **Comparisons**: batch calibration on the same frames, the Cramer-Rao bound
  (:func:`~endolab.solvers.bounds_points.crlb_invariant_point`), and the iteration at which given
  tolerances are first met.
* **The paper's recovery** (paper 4: "reinitialized with a reasonable value from a previous iteration
  without outlier data"), :func:`paper_recovery_progressive`: the monitored forward error's jump above
  :data:`JUMP_FACTOR` (ASSUMPTION) times the last accepted iteration's marks the frame; reading B
  (``"paper_recovery"``, the one the text supports) drops it and restarts LM from the last good
  estimate, reading A (``"paper_restart"``) only restarts. :func:`recovery_table`, :func:`jump_rule_table`.
* **Error sources the idealised simulation leaves out** (:class:`ErrorSources`, simulated acquisitions
  only; :meth:`ErrorSources.none` is today's, bit for bit): where the probe's tip lands on the dot
  (default uniform on the 1 mm dot), Gaussian noise on the checkerboard corners (default: a real 640 x 480
  webcam's calibration RMS, :func:`webcam_calibration_rms`), each image later than its pose (default up
  to one 60 Hz tracker frame) while tremor or the transit moves the scope, and the dot's images with a
  defocus unknown to the detector and a Blinn-Phong highlight on glossy paper (defaults off: no source).
  The sweep (:data:`ERROR_SETTINGS`, :func:`error_source_study`, :func:`error_source_summary`) runs each
  alone and combined on simulated worlds and reports which would reach the paper's floor; none is adopted.
* **Fidelity** (:func:`fidelity_items`): the audit's rows, with the mechanisms computed in the same run.

Sources (:func:`acquire`): ``"recorded"`` (a session folder made by :func:`record_dataset`: tracker poses
through the NDI emulator process and the Recorder, images as lossless PNG windows, read back through
:class:`endolab.io.session.Session`), ``"simulate"`` (the simulator directly), ``"live"`` (the emulator
process polled through :class:`endolab.acquire.EmulatedTrackerSource` as frames are taken; with
``camera=`` a stereo :class:`endolab.acquire.VideoSource` -- one device split in software or two -- and
a real tracker at ``tracker_url`` or the emulator: :func:`camera_live_acquisition`).

Run ``endolab record-dataset 002 --out data/progressive_002`` to regenerate the shipped session.

Layout
------
:mod:`.params` (``Params``, ``PUBLISHED``, ``VARIANTS``, the session's constants), :mod:`.equations`
(Eq. 2-4 and the closed-form start), :mod:`.simulation` (scene, timeline, rendered views),
:mod:`.calibration` (stereo rig, dots, ground truth, the progressive schemes), :mod:`.sources`
(recorded, simulated, live; the dataset's recorder), :mod:`.tables`, :mod:`.run` (``run``,
``live_iterations``), :mod:`.study` (the Monte-Carlo repeats). Figures: :mod:`endolab.plotting.progressive`.
Everything public is importable from ``endolab.experiments.progressive``.
"""

from .calibration import Acquisition as Acquisition
from .calibration import DotMeasurements as DotMeasurements
from .calibration import Estimate as Estimate
from .calibration import Failed as Failed
from .calibration import GroundTruthPoint as GroundTruthPoint
from .calibration import StereoRig as StereoRig
from .calibration import board_corners as board_corners
from .calibration import calibrate_rig as calibrate_rig
from .calibration import dots_found as dots_found
from .calibration import endolab_progressive as endolab_progressive
from .calibration import ground_truth_point as ground_truth_point
from .calibration import inject_outlier as inject_outlier
from .calibration import lm_solve as lm_solve
from .calibration import measure_dots as measure_dots
from .calibration import paper_recovery_progressive as paper_recovery_progressive
from .calibration import progressive_runs as progressive_runs
from .calibration import split_frames as split_frames
from .calibration import subset_views as subset_views
from .calibration import webcam_calibration_rms as webcam_calibration_rms
from .equations import closed_form_start as closed_form_start
from .equations import eq2_forward_residuals as eq2_forward_residuals
from .equations import eq3_residuals as eq3_residuals
from .equations import eq4_backward_residual as eq4_backward_residual
from .equations import forward_error_mm as forward_error_mm
from .findings import fidelity_items as fidelity_items
from .params import DIVOT_MM as DIVOT_MM
from .params import EXPERIMENT as EXPERIMENT
from .params import JUMP_FACTOR as JUMP_FACTOR
from .params import LANDING_DISTRIBUTIONS as LANDING_DISTRIBUTIONS
from .params import PUBLISHED as PUBLISHED
from .params import T_PIVOT_S as T_PIVOT_S
from .params import T_PROBE_S as T_PROBE_S
from .params import T_SCOPE_S as T_SCOPE_S
from .params import TRACKER_FRAME_S as TRACKER_FRAME_S
from .params import VARIANTS as VARIANTS
from .params import WEBCAM_CALIBRATION_RMS_ALL_PX as WEBCAM_CALIBRATION_RMS_ALL_PX
from .params import WEBCAM_CALIBRATION_RMS_PX as WEBCAM_CALIBRATION_RMS_PX
from .params import ErrorSources as ErrorSources
from .params import Params as Params
from .run import Results as Results
from .run import live_iterations as live_iterations
from .run import run as run
from .simulation import board_views as board_views
from .simulation import build_scene as build_scene
from .simulation import capture_frames as capture_frames
from .simulation import corner_noise as corner_noise
from .simulation import emulator_scene as emulator_scene
from .simulation import images_and_truth as images_and_truth
from .simulation import landing_offset as landing_offset
from .simulation import specular_highlight as specular_highlight
from .simulation import sync_delays as sync_delays
from .simulation import tracker_rate as tracker_rate
from .sources import EMULATOR_SCENE as EMULATOR_SCENE
from .sources import acquire as acquire
from .sources import camera_live_acquisition as camera_live_acquisition
from .sources import dataset_params as dataset_params
from .sources import default_session_path as default_session_path
from .sources import live_acquisition as live_acquisition
from .sources import load_acquisition as load_acquisition
from .sources import record_dataset as record_dataset
from .sources import rig_with_corner_noise as rig_with_corner_noise
from .sources import simulate_acquisition as simulate_acquisition
from .study import ERROR_SETTINGS as ERROR_SETTINGS
from .study import FAST_ERROR_ITERATIONS as FAST_ERROR_ITERATIONS
from .study import FAST_ERROR_SETTINGS as FAST_ERROR_SETTINGS
from .study import ErrorSetting as ErrorSetting
from .study import error_setting as error_setting
from .study import error_source_study as error_source_study
from .study import error_source_summary as error_source_summary
from .study import error_source_table as error_source_table
from .study import error_source_trial as error_source_trial
from .study import progressive_repeat_table as progressive_repeat_table
from .study import progressive_tolerance_study as progressive_tolerance_study
from .study import progressive_tolerance_table as progressive_tolerance_table
from .study import progressive_tolerance_trial as progressive_tolerance_trial
from .study import repeat_table as repeat_table
from .study import world_seed as world_seed
from .tables import ERROR_COLUMNS as ERROR_COLUMNS
from .tables import RECOVERY_SCHEMES as RECOVERY_SCHEMES
from .tables import agreement_band as agreement_band
from .tables import batch_table as batch_table
from .tables import comparison_table as comparison_table
from .tables import crlb_table as crlb_table
from .tables import error_source_defaults as error_source_defaults
from .tables import estimate_errors as estimate_errors
from .tables import floor_mechanism as floor_mechanism
from .tables import iteration_rows as iteration_rows
from .tables import jump_rule_table as jump_rule_table
from .tables import minimum_table as minimum_table
from .tables import outlier_table as outlier_table
from .tables import recovery_table as recovery_table
from .tables import summary as summary
from .tables import tolerance_table as tolerance_table
from .tables import tracker_sigmas as tracker_sigmas
