"""Paper 000's tables and the analyses beyond it, as functions returning tables: Experiment 1
(Table 1), Experiment 2 (Table 2), Experiment 3 (Fig. 7 with an error budget), Experiment 4 (Fig. 8/9
overlays), the computation times, the sweeps of the assumptions Fig. 7 depends on (EM error levels,
metal distance, the ``O_IMG`` decentre), the lever-arm sensitivity of the projections to EM errors, and
the comparison with the paper's numbers (the fidelity items are in :mod:`.findings`). Figures are
drawn by :mod:`endolab.plotting.oblique` from these tables.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ... import se3
from ...errors import DetectionError
from ...solvers.sic import calibrate_single_image
from .calibration import Trial, run_trial
from .equations import wrap_rad
from .params import PUBLISHED, Params
from .readings import (
    _pattern_of,
    _rms,
    predict,
    reference_observation,
    reference_plate_pose,
    trial_detect,
)
from .simulation import TUBE_GRID_MM, build_world
from .sources import RECORDED_TRIAL, Observation


def experiment1(params: Params, *, session=None):
    """Experiment 1 / Table 1: five freehand calibrations (steps 1-4).

    Parameters
    ----------
    params : Params
    session : SessionSource, optional
        Replaces the directly simulated trial :data:`RECORDED_TRIAL` by the recorded one.

    Returns
    -------
    (table, trials) : (pandas.DataFrame, list of Trial)
        One row per calibration: ``O_EMS1`` (mm), distance mean and sd (mm), the Pose 1 -> 2 angle (deg),
        principal points and ``O_IMG`` (px), SIC RMS (px) and the errors against the simulated truth.
    """
    import pandas as pd

    tracker = build_world(params)
    trials = []
    for i in range(params.n_freehand):
        src = session if (session is not None and i == RECORDED_TRIAL) else None
        trials.append(run_trial(params, i, tracker=tracker, source=src))
    return pd.DataFrame([_table1_row(t, i) for i, t in enumerate(trials)]), trials


def _table1_row(t: Trial, i: int) -> dict:
    r = t.calibration
    if r is None:
        return {"calibration": i + 1, "failed": t.feedback[-1].message if t.feedback else "no feedback"}
    o, oe = r.o_ems1, r.o_img("eq2")
    o_true = t.scope.rotation_centre_px
    return {
        "calibration": i + 1,
        "O_EMS1_x_mm": o[0],
        "O_EMS1_y_mm": o[1],
        "O_EMS1_z_mm": o[2],
        "distance_mean_mm": r.circle.radius_mm,
        "distance_sd_mm": r.circle.distance_sd_mm,
        "O_EMS1_err_mm": float(np.linalg.norm(o - t.scope.p_scope_rotcentre)),
        "theta12_deg": math.degrees(abs(r.theta12_rad["circle"])),
        "theta12_true_deg": math.degrees(abs(wrap_rad(t.theta_true("pose2") - t.theta_true("pose1")))),
        "C1_x_px": r.calibrations[0].c_px[0],
        "C1_y_px": r.calibrations[0].c_px[1],
        "C2_x_px": r.calibrations[1].c_px[0],
        "C2_y_px": r.calibrations[1].c_px[1],
        "O_IMG_x_px": oe[0],
        "O_IMG_y_px": oe[1],
        "O_IMG_err_px": float(np.linalg.norm(oe - o_true)),
        "O_IMG_exact_err_px": float(np.linalg.norm(r.o_img("exact", "screw") - o_true)),
        "sic_rms_1_px": r.calibrations[0].rms_px,
        "sic_rms_2_px": r.calibrations[1].rms_px,
        "initial": r.initial_index + 1,
    }


def experiment2(params: Params, exp1_trials: list):
    """Experiment 2 / Table 2: distance from ``O_IMG^ref`` (mean of Experiment 1's) to the ``O_IMG`` of
    each calibration, for Pose 2 at 175-185, about 170, 160 and 150 deg, and to the image centre.

    Returns
    -------
    (table, trials) : (pandas.DataFrame, list of Trial)
        Columns: case, theta12 (deg), distance from the reference with Eq. 2 and with the exact
        ``O_IMG`` (px), and the error of each against the simulated truth (px).
    """
    import pandas as pd

    ok = [t for t in exp1_trials if t.calibration is not None]
    ref = np.mean([t.calibration.o_img("eq2") for t in ok], axis=0)
    o_true = ok[0].scope.rotation_centre_px
    rows = [_table2_row(f"Exp. 1 calibration {i + 1}", t, ref, o_true) for i, t in enumerate(ok)]
    w, h = params.image_size
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    rows.append(
        {
            "case": "image centre",
            "dist_ref_eq2_px": float(np.linalg.norm(centre - ref)),
            "err_true_eq2_px": float(np.linalg.norm(centre - o_true)),
        }
    )
    tracker = build_world(params)
    trials = []
    for j, target in enumerate(params.exp2_targets_deg):
        t = run_trial(params, j, target_deg=target, tracker=tracker)
        trials.append(t)
        rows.append(_table2_row(f"theta ~ {target:g} deg", t, ref, o_true))
    return pd.DataFrame(rows), trials


def _table2_row(case: str, t: Trial, ref: np.ndarray, o_true: np.ndarray) -> dict:
    r = t.calibration
    if r is None:
        return {"case": case, "failed": t.feedback[-1].message if t.feedback else ""}
    oe, ox = r.o_img("eq2"), r.o_img("exact", "screw")
    return {
        "case": case,
        "theta12_deg": math.degrees(abs(r.theta12_rad["circle"])),
        "dist_ref_eq2_px": float(np.linalg.norm(oe - ref)),
        "dist_ref_exact_px": float(np.linalg.norm(ox - ref)),
        "err_true_eq2_px": float(np.linalg.norm(oe - o_true)),
        "err_true_exact_px": float(np.linalg.norm(ox - o_true)),
    }


def fig6_table(exp1_table, exp1_trials: list, params: Params):
    """Fig. 6: the rotation centre in the image ``O_IMG`` (Eq. 2) of each Experiment 1 calibration
    beside the two principal points it was computed from, the image centre and the simulated truth.

    Parameters
    ----------
    exp1_table : pandas.DataFrame
        :func:`experiment1`'s table (``C1_*``, ``C2_*``, ``O_IMG_*``).
    exp1_trials : list of Trial
        Its trials (for the simulated scope's true ``O_IMG``).
    params : Params
        ``image_size``: the image centre is ``((w - 1) / 2, (h - 1) / 2)`` px (pixel centres; the paper's
        "(640, 360)"), as Table 2's.

    Returns
    -------
    pandas.DataFrame
        One row per point: ``calibration`` (1-5; 0 for the image centre and the truth), ``point``
        (``"C(Pose 1)"``, ``"C(Pose 2)"``, ``"O_IMG"``, ``"image centre"``, ``"O_IMG (truth)"``),
        ``x_px``, ``y_px`` and ``to_O_IMG_px``: the distance to that calibration's ``O_IMG`` (for the
        image centre and the truth: to the mean ``O_IMG`` of the calibrations).
    """
    import pandas as pd

    ok = exp1_table.dropna(subset=["O_IMG_x_px"]) if "O_IMG_x_px" in exp1_table else exp1_table.iloc[:0]
    rows = []
    for rec in ok.to_dict("records"):
        o = np.array([rec["O_IMG_x_px"], rec["O_IMG_y_px"]])
        for point, key in (("C(Pose 1)", "C1"), ("C(Pose 2)", "C2"), ("O_IMG", "O_IMG")):
            xy = np.array([rec[f"{key}_x_px"], rec[f"{key}_y_px"]])
            rows.append(
                {
                    "calibration": int(rec["calibration"]),
                    "point": point,
                    "x_px": xy[0],
                    "y_px": xy[1],
                    "to_O_IMG_px": float(np.linalg.norm(xy - o)),
                }
            )
    w, h = params.image_size
    mean_o = np.array([ok["O_IMG_x_px"].mean(), ok["O_IMG_y_px"].mean()]) if len(ok) else np.full(2, np.nan)
    truth = [t.scope.rotation_centre_px for t in exp1_trials if t.calibration is not None][:1]
    for point, xy in (
        ("image centre", np.array([(w - 1) / 2, (h - 1) / 2])),
        *(("O_IMG (truth)", v) for v in truth),
    ):
        rows.append(
            {
                "calibration": 0,
                "point": point,
                "x_px": float(xy[0]),
                "y_px": float(xy[1]),
                "to_O_IMG_px": float(np.linalg.norm(xy - mean_o)),
            }
        )
    return pd.DataFrame(rows)


def experiment4(
    trial: Trial, *, angles_deg=(40.0, 110.0, 175.0), protocol: str = "paper", reference_deg: float = 0.0
) -> list[dict]:
    """Experiment 4 / Fig. 8-9: overlays at a few head angles, before and after correction.

    For each Experiment 3 image nearest the requested angles: detected corners, corrected and
    uncorrected corner projections, and the virtual tube (:data:`TUBE_GRID_MM`) corrected and not,
    plus the time to correct one frame. ``protocol`` and ``reference_deg``: the reading of
    Experiment 3 the projections follow (:func:`~.readings.experiment3`).

    Returns
    -------
    list of dict
        Keys ``image, theta_deg, detected_px, corrected_px, uncorrected_px, tube_corrected_px,
        tube_uncorrected_px, rms_corrected_px, rms_uncorrected_px, correct_s``.
    """
    r = trial.calibration
    exp3 = [o for o in trial.observations if o.label == "exp3"]
    th = np.array(
        [math.degrees(float(r.angle(se3.inv(o.T_tracker_ems1) @ o.T_tracker_ems2)[0])) for o in exp3]
    )
    pose = _plate_pose(trial, protocol, reference_deg, "paper")
    out = []
    for a in angles_deg:
        ob = exp3[int(np.argmin(np.abs(wrap_rad(np.radians(th - a)))))]
        out.append(overlay_frame(trial, ob, protocol=protocol, plate_pose=pose))
    return out


def _plate_pose(trial: Trial, protocol: str, reference_deg: float, estimator: str):
    if protocol != "paper":
        return None
    return reference_plate_pose(trial, reference_observation(trial, reference_deg), estimator)


def overlay_frame(
    trial: Trial, ob: Observation, estimator: str = "paper", *, protocol: str = "paper", plate_pose=None
) -> dict:
    """The overlay data of one image (see :func:`experiment4`); ``"paper"``: ``plate_pose`` defaults to
    the pose from the reference image at the Initial Pose (:func:`~.readings.reference_plate_pose`)."""
    det = trial_detect(trial, ob)
    if protocol == "paper" and plate_pose is None:
        plate_pose = _plate_pose(trial, protocol, 0.0, estimator)
    kw = {"protocol": protocol, "plate_pose": plate_pose}
    t0 = time.perf_counter()
    cor, th = predict(trial, ob, det.object_points, estimator=estimator, **kw)
    tube_c, _ = predict(trial, ob, TUBE_GRID_MM, estimator=estimator, **kw)
    dt = time.perf_counter() - t0
    unc, _ = predict(trial, ob, det.object_points, correct=False, **kw)
    tube_u, _ = predict(trial, ob, TUBE_GRID_MM, correct=False, **kw)
    return {
        "image": ob.image,
        "theta_deg": math.degrees(th),
        "detected_px": det.image_points,
        "corrected_px": cor,
        "uncorrected_px": unc,
        "tube_corrected_px": tube_c,
        "tube_uncorrected_px": tube_u,
        "rms_corrected_px": _rms(cor, det.image_points),
        "rms_uncorrected_px": _rms(unc, det.image_points),
        "correct_s": dt,
    }


def explorer_frames(trial: Trial, estimator: str = "paper", *, protocol: str = "paper") -> list[dict]:
    """The overlay data (:func:`overlay_frame`) of every Experiment 3 image, for the head-angle slider
    of :func:`endolab.plotting.oblique.head_angle_explorer`; images without a detection are left out."""
    pose = _plate_pose(trial, protocol, 0.0, estimator)
    out = []
    for ob in (o for o in trial.observations if o.label == "exp3"):
        try:
            out.append(overlay_frame(trial, ob, estimator, protocol=protocol, plate_pose=pose))
        except DetectionError:
            continue
    return out


def timings(trial: Trial, exp3_table=None) -> "object":
    """Computation times (measured here) and the simulated session's timeline.

    The human-bound times of the paper (2 min 8 s per calibration, 14 s per fCalib) cannot be
    reproduced by a simulation: the timeline below is the plan's (simulated user) and the recorded host
    timestamps run on the emulator's virtual clock.
    """
    import pandas as pd

    r = trial.calibration
    rows = [
        {"what": "RANSAC O_EMS1 (2000 loops)", "measured_s": r.timings_s["ransac_s"], "paper_s": "< 0.5"},
        {"what": "screw axis fit", "measured_s": r.timings_s["screw_s"], "paper_s": ""},
    ]
    im = trial.still("pose1")
    t0 = time.perf_counter()
    det = _pattern_of(trial).detect(im.image)
    t1 = time.perf_counter()
    calibrate_single_image(det.object_points, det.image_points, im.image.shape[::-1], on_reject="return")
    t2 = time.perf_counter()
    rows += [
        {"what": "corner detection (one image)", "measured_s": t1 - t0, "paper_s": ""},
        {"what": "SIC (one image)", "measured_s": t2 - t1, "paper_s": ""},
    ]
    if exp3_table is not None and len(exp3_table):
        rows.append(
            {
                "what": "rotation correction (one frame)",
                "measured_s": float(exp3_table["correct_s"].median()),
                "paper_s": "near real time",
            }
        )
    t_sw = [o.t_s for o in trial.observations if o.kind == "sweep"]
    rows += [
        {"what": "step 1 recording (simulated timeline)", "measured_s": t_sw[-1] - t_sw[0], "paper_s": "15"},
        {
            "what": "steps 1-4 (simulated timeline; not a human measurement)",
            "measured_s": trial.still("pose2").t_s - t_sw[0],
            "paper_s": "128 (range 110-145)",
        },
    ]
    return pd.DataFrame(rows)


def comparison_table(exp1_table, exp2_table, exp3_table) -> "object":
    """Our numbers beside the paper's (``PUBLISHED``)."""
    import pandas as pd

    t1 = exp1_table
    sic = np.r_[t1["sic_rms_1_px"], t1["sic_rms_2_px"]]
    p = exp3_table["paper_px"]
    near = exp2_table[exp2_table["case"].str.startswith("Exp. 1")]["dist_ref_eq2_px"]
    rows = [
        {
            "quantity": "SIC RMS (px)",
            "paper": "1.2 +/- 0.2",
            "ours": f"{sic.mean():.2f} +/- {sic.std(ddof=1):.2f}",
        },
        {"quantity": "Fig. 7 RMS range (px)", "paper": "2.4-8.5", "ours": f"{p.min():.1f}-{p.max():.1f}"},
        {"quantity": "Fig. 7 RMS mean (px)", "paper": "4.9", "ours": f"{p.mean():.1f}"},
        {
            "quantity": "Table 1 distance (mm)",
            "paper": "53.8-54.6 +/- 0.6-0.7",
            "ours": f"{t1['distance_mean_mm'].min():.1f}-{t1['distance_mean_mm'].max():.1f} +/- "
            f"{t1['distance_sd_mm'].min():.1f}-{t1['distance_sd_mm'].max():.1f}",
        },
        {
            "quantity": "Table 2, theta in [175, 185] (px)",
            "paper": "1.4-2.6",
            "ours": f"{near.min():.1f}-{near.max():.1f}",
        },
    ]
    for case, key in (
        ("image centre", "image_centre"),
        ("theta ~ 170 deg", "theta_170"),
        ("theta ~ 160 deg", "theta_160"),
        ("theta ~ 150 deg", "theta_150"),
    ):
        v = exp2_table.loc[exp2_table["case"] == case, "dist_ref_eq2_px"]
        rows.append(
            {
                "quantity": f"Table 2, {case} (px)",
                "paper": f"{PUBLISHED['table2_px'][key]}",
                "ours": f"{float(v.iloc[0]):.1f}" if len(v) else "n/a",
            }
        )
    return pd.DataFrame(rows)
