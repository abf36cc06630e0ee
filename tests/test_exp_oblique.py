"""Paper 000 (oblique scope): each step against simulated truth, Eq. 5, the recorded session, the study's
converter, bad input.

No test asserts a published number. Tolerances are stated with their reason.
"""

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from endolab import se3
from endolab.camera import ImageRotation, project_points
from endolab.errors import DegenerateInputError, InputError
from endolab.experiments import oblique as ob
from endolab.experiments.catalogue import get_study
from endolab.experiments.oblique.equations import wrap_rad
from endolab.experiments.oblique.sources import _jpeg_bytes
from endolab.experiments.oblique.study import (
    OBLIQUE_ANGLE_SETS,
    oblique_angle_study,
    oblique_angle_table,
    oblique_angle_trial,
)
from endolab.sim.endoscopes import oblique_scope
from endolab.sim.ndi_device.world import CHUNK

pytestmark = pytest.mark.slow  # experiment level: paper 000 end to end (stage 2 of make test)

DEG = math.pi / 180


def _ideal():
    return oblique_scope(30.0)


def _points_in_view(scope, rng, n=60):
    """Points 70-90 mm in front of the camera, inside the image, in EMS1 coordinates."""
    cam = scope.camera
    w, h = cam.image_size
    uv = np.column_stack([rng.uniform(300, w - 300, n), rng.uniform(150, h - 150, n)])
    from endolab.camera import unproject

    rays = unproject(uv, cam)
    p_cam = rays * rng.uniform(70, 90, (n, 1)) / rays[:, 2:]
    return se3.transform_points(scope.T_scope_cam, p_cam)


# ---- Eq. 3-5 and the physical sign -------------------------------------------------------------------


def test_eq5_both_directions_match_the_papers_matrices():
    th, (ox, oy) = 0.7, (600.0, 410.0)
    c, s = math.cos(th), math.sin(th)
    r_plus = np.array([[c, -s, (1 - c) * ox + s * oy], [s, c, -s * ox + (1 - c) * oy], [0, 0, 1]])
    r_minus = np.array([[c, s, (1 - c) * ox - s * oy], [-s, c, s * ox + (1 - c) * oy], [0, 0, 1]])  # Eq. 5
    np.testing.assert_allclose(ob.image_rotation(th, (ox, oy), "counterclockwise"), r_plus, atol=1e-12)
    np.testing.assert_allclose(ob.image_rotation(th, (ox, oy), "clockwise"), r_minus, atol=1e-12)
    np.testing.assert_allclose(r_plus @ r_minus, np.eye(3), atol=1e-12)
    # O_IMG is the fixed point of both
    np.testing.assert_allclose(r_minus @ [ox, oy, 1.0], [ox, oy, 1.0], atol=1e-9)
    with pytest.raises(InputError, match="counterclockwise"):
        ob.image_rotation(th, (ox, oy), "left")


def test_positive_head_rotation_gives_R_minus_in_the_physical_simulation(rng):
    scope = _ideal()
    p = _points_in_view(scope, rng)
    u0 = scope.project(p, 0.0)
    for th in (25 * DEG, 100 * DEG, -60 * DEG):
        exact = scope.project(p, th)
        minus = ImageRotation.clockwise(th, scope.rotation_centre_px).apply(u0)  # the paper's R^-
        plus = ImageRotation.counterclockwise(th, scope.rotation_centre_px).apply(u0)
        assert np.abs(exact - minus).max() < 1e-6  # exact for the ideal axis
        assert np.abs(exact - plus).max() > 10.0  # the other direction is visibly wrong
        np.testing.assert_allclose(ob.head_to_image_angle(th), -th)


def test_corrected_camera_reproduces_the_exact_projection_for_an_ideal_scope():
    scope, rng = _ideal(), np.random.default_rng(1)
    p_cam = se3.transform_points(se3.inv(scope.T_scope_cam), _points_in_view(scope, rng))
    th_init = -50 * DEG
    initial = scope.camera_at(th_init).camera  # the camera at the Initial Pose
    for th in (-40 * DEG, 90 * DEG, 175 * DEG):
        cam = ob.corrected_camera(initial, th, scope.rotation_centre_px)
        exact = scope.project(se3.transform_points(scope.T_scope_cam, p_cam), th_init + th)
        assert np.abs(project_points(p_cam, cam) - exact).max() < 1e-6


# ---- O_IMG --------------------------------------------------------------------------------------------


def test_o_img_exact_and_midpoint_against_a_decentred_scope():
    d = np.array([15.0, 0.0])
    from endolab.sim.endoscopes import axis_tilt_for_decentre

    tilt, az = axis_tilt_for_decentre(d, _ideal().camera)
    scope = oblique_scope(30.0, axis_tilt_rad=tilt, axis_tilt_azimuth_rad=az)
    o = scope.rotation_centre_px
    c = scope.principal_point_at([-30 * DEG, 150 * DEG, 120 * DEG])
    # at 180 deg apart both are the midpoint; the principal point circles O only to first order in the
    # tilt (0.74 deg), so allow 0.2 px
    assert np.linalg.norm(ob.o_img_midpoint(c[0], c[1]) - o) < 0.2
    assert np.linalg.norm(ob.o_img_exact(c[0], c[1], 180 * DEG) - o) < 0.2
    # 150 deg apart: Eq. 2 is off by r cos(75 deg) = 3.9 px, the signed exact solution is not
    mid = ob.o_img_midpoint(c[0], c[2])
    ex = ob.o_img_exact(c[0], c[2], 150 * DEG)
    assert np.linalg.norm(mid - o) > 3.0
    assert np.linalg.norm(ex - o) < 0.2
    cands = ob.o_img_exact_candidates(c[0], c[2], 150 * DEG)
    assert (
        min(np.linalg.norm(cands - o, axis=1)) < 0.2 and max(np.linalg.norm(cands - o, axis=1)) > 5
    )  # 2 r cos 75 deg
    with pytest.raises(DegenerateInputError, match="180 deg"):
        ob.o_img_exact(c[0], c[1], 10 * DEG)


# ---- angles -------------------------------------------------------------------------------------------


def _circle_poses(scope, theta):
    T = scope.T_scope_head(theta)
    return np.broadcast_to(np.eye(4), T.shape).copy(), T


def test_theta_magnitude_and_sign_against_truth_and_eq6_limitation():
    scope, rng = _ideal(), np.random.default_rng(2)
    sweep = np.linspace(-150, 150, 120) * DEG
    A, B = _circle_poses(scope, sweep)
    circle = ob.estimate_rotation_centre(ob.points_in_ems1(A, B), rng=rng)
    np.testing.assert_allclose(circle.centre, scope.p_scope_rotcentre, atol=1e-6)
    th0, th = -80 * DEG, np.array([-40.0, 10.0, 95.0, 170.0]) * DEG
    p0 = scope.T_scope_head(th0)[:3, 3]
    p = scope.T_scope_head(th0 + th)[:, :3, 3]
    np.testing.assert_allclose(ob.rotation_angle_circle(circle, p0, p), th, atol=1e-6)
    np.testing.assert_allclose(ob.eq6_sign(circle.centre, p0, p), np.sign(th))
    R0, R = scope.T_scope_head(th0)[:3, :3], scope.T_scope_head(th0 + th)[:, :3, :3]
    np.testing.assert_allclose(ob.rotation_angle_screw(scope.axis_scope, R0, R), th, atol=1e-9)
    # EMS1 mounted the other way round (axis along its -z): Eq. 6's z-component sign flips, the
    # signed angle about the tip-ward axis does not
    flip = se3.from_R_t(se3.exp_so3(np.array([math.pi, 0.0, 0.0])), np.zeros(3))
    pf0, pf = flip[:3, :3] @ p0, p @ flip[:3, :3].T
    circle_f = ob.estimate_rotation_centre(ob.points_in_ems1(A, B) @ flip[:3, :3].T, rng=rng)
    axis_f = flip[:3, :3] @ scope.axis_scope
    np.testing.assert_allclose(ob.rotation_angle_circle(circle_f, pf0, pf), -th, atol=1e-6)  # wrong sign
    np.testing.assert_allclose(
        ob.rotation_angle_circle(circle_f, pf0, pf, signed_about=axis_f), th, atol=1e-6
    )


def test_guidance_direction_and_magnitude():
    ok, rem, msg = ob.guidance(168 * DEG)
    assert not ok and rem == pytest.approx(12.0) and "12.0 deg more, clockwise" in msg
    ok, rem, msg = ob.guidance(-170 * DEG)
    assert not ok and rem == pytest.approx(-10.0) and "counter-clockwise" in msg
    ok, rem, msg = ob.guidance(-172 * DEG, tolerance_deg=10)
    assert ok and "take the image" in msg
    ok, _, _ = ob.guidance(177 * DEG)
    assert ok


# ---- whole pipeline on simulated truth ----------------------------------------------------------------


@pytest.fixture(scope="module")
def noise_free_trial():
    """EM error off, ideal axis: O_EMS1 and theta must be exact; O_IMG and projections limited by SIC."""
    p = ob.Params(
        em_systematic_scale=0.0,
        em_jitter_scale=0.0,
        metal_strength_scale=0.0,
        decentre_px=0.0,
        supersample=1,
        exp3_angles_deg=(5.0, 60.0, 150.0),
    )
    return p, ob.run_trial(p, ob.RECORDED_TRIAL, exp3=True)


def test_each_step_against_simulated_truth(noise_free_trial):
    p, t = noise_free_trial
    r = t.calibration
    assert r is not None, [f.message for f in t.feedback]
    assert np.linalg.norm(r.o_ems1 - t.scope.p_scope_rotcentre) < 0.01  # exact circle, float32 only
    th_true = wrap_rad(t.theta_true("pose2") - t.theta_true("pose1"))
    assert abs(r.theta12_rad["circle"] - th_true) < 0.01 * DEG
    assert abs(wrap_rad(r.theta12_rad["screw"] - th_true)) < 0.01 * DEG
    np.testing.assert_allclose(r.axis_tip_ems1, t.scope.axis_scope, atol=1e-6)
    # O_IMG: SIC principal points are biased by a few px (division model vs radtan lens); the bias turns
    # with the image and cancels to within a few px in Eq. 2
    assert np.linalg.norm(r.o_img("eq2") - t.scope.rotation_centre_px) < 6.0
    for ob_ in (o for o in t.observations if o.label == "exp3"):
        th = wrap_rad(
            ob_.truth["theta_head_rad"] - t.still(("pose1", "pose2")[r.initial_index]).truth["theta_head_rad"]
        )
        est = r.angle(se3.inv(ob_.T_tracker_ems1) @ ob_.T_tracker_ems2)[0]
        assert abs(wrap_rad(est - th)) < 0.01 * DEG
    for protocol in ob.EXP3_PROTOCOLS:
        tab = ob.experiment3(t, protocol=protocol).query("not reference")
        # corrected projections: only SIC and Eq. 2 errors remain (a few px); uncorrected is hundreds
        assert len(tab) >= 2 and (tab["paper_px"] < 10).all() and (tab["uncorrected_px"] > 100).all()
        assert (tab["model_only_px"] < 0.5).all()  # ideal axis: Eq. 3-5 exact; detection noise only


def test_paper_reading_with_a_noise_free_field_has_only_o_img_and_theta_errors(noise_free_trial):
    """EM off: the angle is exact, so the angle's budget columns equal the model's; what remains of the
    paper's reading is O_IMG (Eq. 2) and the reference image's PnP with the SIC intrinsics."""
    _, t = noise_free_trial
    tab = ob.experiment3(t, protocol="paper")
    assert tab["reference"].sum() == 1 and tab.loc[tab["reference"], "paper_px"].isna().all()
    tab = tab.query("not reference")
    for col in ("theta_only_px", "EM_only_px", "O_EMS1_only_px"):
        np.testing.assert_allclose(tab[col], tab["model_only_px"], atol=0.02)
    assert "chain_only_px" not in tab
    assert (tab["paper_px"] <= tab["O_IMG_only_px"] + tab["SIC_only_px"] + 0.5).all()


def test_paper_reading_takes_the_em_error_through_theta_only(noise_free_trial):
    """A rigid error of the whole field (EMS1 and EMS2 moved alike) and any plate-sensor error leave the
    paper's reading unchanged; the em_chain reading moves."""
    _, t = noise_free_trial
    G = se3.from_R_t(se3.exp_so3(np.array([0.01, -0.02, 0.015])), [3.0, -2.0, 1.0])
    H = se3.from_R_t(se3.exp_so3(np.array([0.0, 0.0, 0.02])), [1.0, 0.0, 0.0])
    obs = [
        dataclasses.replace(
            o,
            T_tracker_ems1=G @ o.T_tracker_ems1,
            T_tracker_ems2=G @ o.T_tracker_ems2,
            T_tracker_plate=H @ o.T_tracker_plate,
        )
        if o.label == "exp3"
        else o
        for o in t.observations
    ]
    moved = dataclasses.replace(t, observations=obs)
    a, b = ob.experiment3(t, protocol="paper"), ob.experiment3(moved, protocol="paper")
    np.testing.assert_allclose(a["paper_px"], b["paper_px"], atol=1e-6, equal_nan=True)
    c, d = ob.experiment3(t, protocol="em_chain"), ob.experiment3(moved, protocol="em_chain")
    assert (d["paper_px"] - c["paper_px"]).abs().min() > 5.0


def test_reference_angle_moves_the_reference_image(noise_free_trial):
    _, t = noise_free_trial
    tab = ob.reference_angle_table(t, (0.0, 180.0))
    per = tab.groupby("reference_deg")
    assert (per["reference"].sum() == 1).all() and tab["reference_theta_deg"].nunique() == 2
    for _, g in per:
        assert g.loc[g["reference"], "theta_true_deg"].iloc[0] == g["reference_theta_deg"].iloc[0]


@pytest.fixture(scope="module")
def static_field_trial():
    """Systematic EM error on, jitter and metal off, the telescope not moved between Pose 1 and Pose 2,
    calibrated where Experiment 3 is evaluated."""
    p = ob.Params(
        em_jitter_scale=0.0,
        metal_strength_scale=0.0,
        telescope_shift_mm=0.0,
        telescope_turn_deg=0.0,
        supersample=1,
        exp3_angles_deg=(-40.0, 60.0, 150.0),
        exp3_calibration_site="trainer",
    )
    return p, ob.run_trial(p, ob.RECORDED_TRIAL, exp3=True)


def test_em_chain_static_error_cancels_in_place_and_not_elsewhere(static_field_trial):
    """The em_chain reading: with the calibration made where Experiment 3 is evaluated and no roll, the
    chain's static field error is absorbed by the hand-eye (only the tremor of the freehand calibration
    images is left); moved to the trainer, or rolled, it is not."""
    p, t = static_field_trial
    here = ob.experiment3(t, protocol="em_chain")
    assert (here["chain_only_px"] - here["model_only_px"]).abs().max() < 0.2
    for change in ({"exp3_calibration_site": "bench"}, {"exp3_roll_deg": 90.0}):
        moved = ob.experiment3(ob.retrack(p.replace(**change), t), protocol="em_chain")
        assert (moved["chain_only_px"] - moved["model_only_px"]).mean() > 3.0, change
    scen = ob.em_chain_scenarios(p, [("trainer", 0.0), ("bench", 0.0)], base=t).set_index("site")
    assert scen.loc["trainer", "telescope_turn_deg"] < 0.1 and scen.loc["trainer", "ems1_shift_mm"] < 0.5
    assert scen.loc["bench", "ems1_shift_mm"] > 100.0
    assert scen.loc["bench", "em_chain_mean_px"] > scen.loc["trainer", "em_chain_mean_px"] + 3.0


def test_held_view_keeps_the_calibration_and_moves_scope_and_plate_together():
    """The held plan shares everything up to Pose 2 with the re-drawn one (the same draws, so the same
    tremor); during Experiment 3 the telescope is still and the camera sees the plate as at the site's
    calibration pose, whatever the site and the roll: only the sensors' places in the field change."""
    base = ob.Params(exp3_angles_deg=(-40.0, 150.0))
    tracker = ob.build_world(base)
    plans = {
        k: ob.plan_trial(base.replace(**v), ob.RECORDED_TRIAL, exp3=True, tracker=tracker)
        for k, v in {
            "redraw": {"exp3_view": "redraw"},
            "bench": {},
            "trainer": {"exp3_calibration_site": "trainer"},
            "rolled": {"exp3_calibration_site": "trainer", "exp3_roll_deg": 120.0},
        }.items()
    }
    n_cal = [i for i, (_, _, label) in enumerate(plans["bench"].polls) if label == "pose2"][0] + 1
    for plan in plans.values():
        assert plan.tremor_seed == plans["bench"].tremor_seed and plan.polls == plans["bench"].polls
        for (ta, Ta, fa), (tb, Tb, fb) in zip(
            plan.scope_keys[:3], plans["bench"].scope_keys[:3], strict=True
        ):
            assert ta == tb and fa == fb and np.array_equal(Ta, Tb)
    t_exp3 = np.array([t for t, _, label in plans["bench"].polls[n_cal:] if label == "exp3"])
    scenes = {k: ob.build_scene(v, tracker, seed=base.seed) for k, v in plans.items()}
    cam = {k: s.true_T("cam", "grid", t_exp3) for k, s in scenes.items()}
    ems1 = {k: s.true_T("tracker", "scope", t_exp3) for k, s in scenes.items()}
    for k in ("trainer", "rolled"):
        np.testing.assert_allclose(cam[k], cam["bench"], atol=1e-9)
    np.testing.assert_allclose(ems1["trainer"][0], ems1["trainer"][1], atol=1e-12)  # held still
    assert np.linalg.norm(ems1["bench"][0, :3, 3] - ems1["trainer"][0, :3, 3]) > 100.0
    turn = np.degrees(np.linalg.norm(se3.log_so3(ems1["trainer"][0, :3, :3].T @ ems1["rolled"][0, :3, :3])))
    assert turn == pytest.approx(120.0, abs=1e-6)
    assert not np.allclose(cam["redraw"], cam["bench"], atol=1.0)


def test_held_pose_stays_in_the_em_volume():
    """Carried to the trainer, the Pose-2 pose of some freehand views would leave the EM volume: the
    set-up is then turned about the vertical until every sensor is in it (seeds 1 and 6 need it)."""
    for seed in (1, 6):
        p = ob.Params(seed=seed, exp3_angles_deg=(-40.0, 150.0))
        tracker = ob.build_world(p)
        plan = ob.plan_trial(p, ob.RECORDED_TRIAL, exp3=True, tracker=tracker)
        scene = ob.build_scene(plan, tracker, seed=seed)
        t = np.array([t for t, _, label in plan.polls if label == "exp3"])
        for tool in ("scope", "head", "gridmarker"):
            assert scene.in_volume(tool, t).all(), (seed, tool)
    V2, plate = plan.scope_keys[2][1], plan.plate_keys[0][1]
    with pytest.raises(DegenerateInputError, match="heading"):
        ob.exp3_hold_pose(p.replace(clinical_offset_mm=(900.0, 0.0, 0.0)), plan.scope, V2, plate, tracker)


def test_recorded_calibration_then_simulated_experiment3():
    ses = ob.SessionSource(ob.default_session_path())
    p = ses.params.replace(exp3_view="held", exp3_angles_deg=(60.0,), supersample=1)
    obs = list(ob.RecordedCalibrationSource(ses, p).observations())
    rec = [o for o in ses.observations() if o.label != "exp3"]
    assert [o.label for o in obs] == [o.label for o in rec] + ["exp3"]
    for a, b in zip(obs[:-1], rec, strict=True):
        assert np.array_equal(a.T_tracker_ems1, b.T_tracker_ems1) and a.t_s == b.t_s
    last = obs[-1]
    assert last.image is not None and last.image.shape == (720, 1280) and last.truth is not None
    tracker = ob.build_world(p)
    plan = ob.recording_plan(p, tracker)
    direct = ob.SimulatedSource(p, plan, ob.build_scene(plan, tracker, seed=p.seed), render=False)
    (d,) = direct.observations(labels=("exp3",))
    np.testing.assert_array_equal(d.T_tracker_ems1, last.T_tracker_ems1)


def test_step1_alone_gives_table1s_circles():
    p = ob.Params(supersample=1)
    tab = ob.step1_circles(p)
    r = ob.run_trial(p, 0, tracker=ob.build_world(p)).calibration
    assert tab.loc[0, "distance_sd_mm"] == r.circle.distance_sd_mm
    assert tab.loc[0, "distance_mean_mm"] == r.circle.radius_mm


def test_table1_sd_grows_with_the_light_post_not_with_the_head():
    """Table 1's candidate causes: the light post (fixed to the telescope, in EMS2's path) bends the
    circle, its sd grows with the post's strength; the head's own metal turns with EMS2, so it moves the
    circle (O_EMS1) but hardly widens it."""
    p = ob.Params()
    post = (
        ob.table1_sd_sweep(p, "light_post_distortion_mm", (0.0, 8.0, 16.0))
        .groupby("value")
        .mean(numeric_only=True)
    )
    assert post["distance_sd_mm"].is_monotonic_increasing and post["distance_sd_mm"].iloc[-1] > 0.4
    head = ob.table1_sd_sweep(p, "head_distortion_mm", (0.0, 4.0)).groupby("value").mean(numeric_only=True)
    assert abs(head["distance_sd_mm"].diff().iloc[-1]) < 0.03
    assert head["O_EMS1_err_mm"].diff().iloc[-1] > 1.0
    with pytest.raises(InputError, match="tracking parameter"):
        ob.table1_sd_sweep(p, "decentre_px", (1.0,))


def test_stateful_class_agrees_with_the_function(noise_free_trial):
    p, t = noise_free_trial
    r = t.calibration
    sweep = np.array(
        [se3.inv(o.T_tracker_ems1) @ o.T_tracker_ems2 for o in t.observations if o.kind == "sweep"]
    )
    r2 = ob.calibrate_from(
        sweep,
        *r.calibrations,
        rng=np.random.default_rng([p.seed, 19, ob.RECORDED_TRIAL]),
        image_size=p.image_size,
    )
    np.testing.assert_allclose(r2.o_ems1, r.o_ems1)
    np.testing.assert_allclose(r2.o_img("eq2"), r.o_img("eq2"))


# ---- recorded session == direct simulation ------------------------------------------------------------


def test_noise_blocks_match_the_emulator():
    assert ob.EmulatorSource(ob.Params(), render=False).sim.stream.block_frames == CHUNK


def test_session_source_refuses_another_experiments_session():
    """Given paper 001's session, SessionSource gave no observations and the notebook failed a cell later
    (calibration=None, AttributeError); papers 001 and 002 refuse another experiment's session by name."""
    other = ob.default_session_path().parent / "board_motion_001"
    with pytest.raises(
        InputError, match=r"board_motion_001 is not a paper-000 session \(experiment='paper001"
    ):
        ob.SessionSource(other)


def test_recorded_session_equals_direct_simulation():
    """data/oblique_000 (emulator + driver + recorder) against the direct simulation of the same seed.

    The NDI BX reply carries float32 values: positions agree to 1e-4 mm and rotations to 1e-6, so the
    calibration numbers agree to 1e-3 mm / 1e-3 deg / 1e-3 px (the images are the same JPEG bytes).
    """
    ses = ob.SessionSource(ob.default_session_path())
    params = ses.params
    assert ses.session.manifest["simulated"] is True
    rec = list(ses.observations())
    tracker = ob.build_world(params)
    plan = ob.recording_plan(params, tracker)
    sim = ob.SimulatedSource(params, plan, ob.build_scene(plan, tracker, seed=params.seed), render=False)
    direct = list(sim.observations())
    assert [o.label for o in rec] == [o.label for o in direct]
    for a, b in zip(rec, direct, strict=True):
        for k in ("T_tracker_ems1", "T_tracker_ems2", "T_tracker_plate"):
            A, B = getattr(a, k), getattr(b, k)
            assert np.abs(A[:3, 3] - B[:3, 3]).max() < 1e-4 and np.abs(A[:3, :3] - B[:3, :3]).max() < 1e-6
    # one still re-rendered directly is the stored frame, pixel for pixel
    s1 = next(o for o in rec if o.label == "pose1")
    tex = ob.plate_texture(params)
    k = int(round(s1.t_s * 40))
    raw = ob.render_view(
        plan.scope,
        s1.truth["theta_head_rad"],
        s1.truth["T_cam_grid"],
        tex,
        params=params,
        rng=np.random.default_rng([params.seed, 17, k]),
    )
    import cv2

    img = cv2.imdecode(np.frombuffer(_jpeg_bytes(raw, params.jpeg_quality), np.uint8), cv2.IMREAD_GRAYSCALE)
    # pixel for pixel with the OpenCV that recorded the session; other OpenCV builds resample and
    # JPEG-encode slightly differently, so there the frame must agree to within grey-level rounding
    diff = np.abs(img.astype(np.int16) - s1.image.astype(np.int16))
    recorded_with = ses.session.manifest.get("software", {}).get("opencv", "")
    if recorded_with.startswith(cv2.__version__):
        assert np.array_equal(img, s1.image)
    else:  # measured with OpenCV 4.14 against 5.1: mean 0.56 DN, 99.9th percentile 7 DN
        assert diff.mean() < 1.0 and np.percentile(diff, 99.9) <= 10
    direct_img = [dataclasses.replace(b, image=a.image) for a, b in zip(rec, direct, strict=True)]
    t_rec = ob.run_trial(params, ob.RECORDED_TRIAL, source=ob.ListSource(rec))
    t_dir = ob.run_trial(params, ob.RECORDED_TRIAL, source=ob.ListSource(direct_img))
    a, b = t_rec.calibration, t_dir.calibration
    assert np.abs(a.o_ems1 - b.o_ems1).max() < 1e-3
    assert abs(a.theta12_rad["circle"] - b.theta12_rad["circle"]) < 1e-3 * DEG
    assert np.abs(a.o_img("eq2") - b.o_img("eq2")).max() < 1e-3


def test_emulator_live_polls_equal_the_direct_stream():
    """A few planned polls through the emulator process and the real driver (no recording)."""
    params = ob.Params()
    src = ob.EmulatorSource(params)
    plan = src.plan
    from endolab.acquire import EmulatedTrackerSource

    with EmulatedTrackerSource("aurora", scenario=src.scenario()) as trk:
        for t, _, _ in plan.polls[:3] + plan.polls[180:182]:
            frame = trk.poll_at(t, margin_s=1e-7)
            direct = src.sim.stream.frame(int(round(t * 40)))
            for tool in ("scope", "head", "gridmarker"):
                A = frame.pose(tool)
                assert np.abs(A[:3, 3] - direct.tools[tool].T_tracker_tool[:3, 3]).max() < 1e-4


# ---- bad input ----------------------------------------------------------------------------------------


def _cal(rng):
    p = ob.Params()
    return ob.ObliqueScopeCalibration(
        p.pattern, ob.T_plate_grid_default(p), p.image_size, rng=rng, sic_options={"on_reject": "return"}
    )


def test_too_few_rotation_samples_gives_a_clear_message():
    scope, cal = _ideal(), _cal(np.random.default_rng(3))
    A, B = _circle_poses(scope, np.linspace(-150, 150, 12) * DEG)
    for a, b in zip(A, B, strict=True):
        cal.add_sweep_sample(a, b)
    fb = cal.finish_sweep()
    assert not fb.ok and "at least 30" in fb.message and "180 samples" in fb.message
    assert cal.circle is None
    with pytest.raises(InputError, match="at least 30"):
        ob.estimate_rotation_centre(ob.points_in_ems1(A, B), rng=np.random.default_rng(0))


def test_short_arc_gives_a_clear_message():
    scope, cal = _ideal(), _cal(np.random.default_rng(4))
    A, B = _circle_poses(scope, np.linspace(0, 60, 180) * DEG)
    for a, b in zip(A, B, strict=True):
        cal.add_sweep_sample(a, b)
    fb = cal.finish_sweep()
    assert not fb.ok and "arc" in fb.message and "60 deg" in fb.message and cal.circle is None


def _synthetic_detection(scope, theta, rng):
    """Noise-free corners of the plate seen 80 mm away, tilted 30 deg (an exact image of the scope)."""
    p = ob.Params()
    from endolab.sim.motions import look_at

    L = p.squares * p.square_mm
    target = np.array([L / 2, L / 2, 0.0])
    eye = target + 80 * np.array([math.sin(30 * DEG), 0.0, -math.cos(30 * DEG)])
    T_grid_cam = look_at(eye, target, (0.0, -1.0, 0.0))
    pts = p.pattern.points_grid
    T_scope_grid = scope.T_scope_cam @ se3.inv(T_grid_cam)
    uv = scope.project(se3.transform_points(T_scope_grid, pts), theta, outside="nan")
    w, h = scope.camera.image_size
    keep = np.isfinite(uv).all(1) & (uv[:, 0] > 5) & (uv[:, 0] < w - 5) & (uv[:, 1] > 5) & (uv[:, 1] < h - 5)

    class Det:
        object_points, image_points = pts[keep], uv[keep] + rng.normal(0, 0.05, (keep.sum(), 2))

    return Det(), T_scope_grid


def test_second_pose_far_from_180_is_refused_with_guidance():
    scope, rng = _ideal(), np.random.default_rng(5)
    cal = _cal(rng)
    A, B = _circle_poses(scope, np.linspace(-150, 150, 180) * DEG)
    for a, b in zip(A, B, strict=True):
        cal.add_sweep_sample(a, b)
    assert cal.finish_sweep().ok
    th1 = -80 * DEG
    det, T_scope_grid = _synthetic_detection(scope, th1, rng)
    T_plate = T_scope_grid @ se3.inv(ob.T_plate_grid_default(ob.Params()))  # tracker = EMS1 frame here
    fb1 = cal.add_image(det, np.eye(4), scope.T_scope_head(th1), T_plate)
    assert fb1.ok, fb1.message
    th2 = th1 + 150 * DEG
    det2, _ = _synthetic_detection(scope, th2, rng)
    fb2 = cal.add_image(det2, np.eye(4), scope.T_scope_head(th2), T_plate)
    assert not fb2.ok and "Pose 2 not accepted" in fb2.message and "30.0 deg more, clockwise" in fb2.message
    assert cal.result is None and len(cal.calibrations) == 1
    fb3 = cal.add_image(det2, np.full((4, 4), np.nan), scope.T_scope_head(th2), T_plate)
    assert not fb3.ok and "not tracked" in fb3.message


def test_rejected_sic_is_reported_not_used():
    scope, rng = _ideal(), np.random.default_rng(5)
    p = ob.Params()
    cal = ob.ObliqueScopeCalibration(p.pattern, ob.T_plate_grid_default(p), p.image_size, rng=rng)
    A, B = _circle_poses(scope, np.linspace(-150, 150, 180) * DEG)
    for a, b in zip(A, B, strict=True):
        cal.add_sweep_sample(a, b)
    cal.finish_sweep()

    class Few:
        object_points = p.pattern.points_grid[:50]
        image_points = np.random.default_rng(0).uniform(0, 700, (50, 2))

    fb = cal.add_image(Few(), np.eye(4), np.eye(4), np.eye(4))
    assert not fb.ok and "not accepted" in fb.message and not cal.calibrations


def test_image_before_step1_is_refused():
    cal = _cal(np.random.default_rng(6))
    fb = cal.add_image(None, np.eye(4), np.eye(4), np.eye(4))
    assert not fb.ok and "step 1" in fb.message


# ---- parameters ---------------------------------------------------------------------------------------


def test_params_round_trip_and_unknown_field():
    p = ob.Params(decentre_px=5.0, metal_distance_mm=(30.0, 40.0, 50.0), em_rot_jitter_deg=0.05, seed=3)
    q = ob.Params.from_dict(p.to_dict())
    assert q == p and isinstance(q.metal_distance_mm, tuple)
    with pytest.raises(InputError, match="unknown Params field"):
        ob.Params.from_dict({"decentre": 5.0})


def test_em_overrides_reach_the_tracker():
    spec = ob.build_world(
        ob.Params(em_rot_jitter_deg=0.05, em_rot_accuracy_deg=0.2, em_jitter_scale=0.5)
    ).spec
    assert spec.jitter_rot_rms_deg == 0.05 and spec.accuracy_rot_rms_deg == 0.2
    default = ob.build_world(ob.Params()).spec
    assert spec.jitter_pos_rms_mm == pytest.approx(0.5 * default.jitter_pos_rms_mm)
    assert ob.build_world(ob.Params(em_correlation_length_mm=400.0)).spec.correlation_length_mm == 400.0


# ---- the emulator honours any Params ------------------------------------------------------------------


def test_emulator_source_honours_non_default_params():
    """Scene, scope and tracker parameters travel to the emulator process (scenario ``scene_args``): its
    polls equal the direct simulation of the same parameters and differ from the default ones."""
    params = ob.Params(
        seed=4,
        decentre_px=5.0,
        em_jitter_scale=0.5,
        em_rot_accuracy_deg=0.3,
        metal_distance_mm=(30.0, 40.0, 50.0),
        clinical_offset_mm=(100.0, 30.0, 0.0),
    )
    src = ob.EmulatorSource(params, render=False)
    assert src.scenario()["scene_args"]["params"] == params.to_dict()
    default = ob.EmulatorSource(ob.Params(seed=4), render=False)
    from endolab.acquire import EmulatedTrackerSource

    polls = src.plan.polls[:2] + src.plan.polls[-2:]  # step 1 and Experiment 3 (in the trainer, near metal)
    worst_vs_default = 0.0
    with EmulatedTrackerSource("aurora", scenario=src.scenario()) as trk:
        for t, _, _ in polls:
            frame = trk.poll_at(t, margin_s=1e-7)
            k = int(round(t * 40))
            direct, other = src.sim.stream.frame(k), default.sim.stream.frame(k)
            for tool in ("scope", "head", "gridmarker"):
                A = frame.pose(tool)
                assert np.abs(A[:3, 3] - direct.tools[tool].T_tracker_tool[:3, 3]).max() < 1e-4
                assert np.abs(A[:3, :3] - direct.tools[tool].T_tracker_tool[:3, :3]).max() < 1e-5
                worst_vs_default = max(
                    worst_vs_default, np.abs(A[:3, 3] - other.tools[tool].T_tracker_tool[:3, 3]).max()
                )
    assert worst_vs_default > 1.0  # mm: the trainer moved by (20, 10, 10) mm, so the params mattered


def test_scene_args_need_a_scene_and_a_mapping():
    from endolab.io.emulator import _scene_with_args

    assert _scene_with_args({"scene": "endolab.experiments.oblique.sources:recording_scene"}, None) is None
    with pytest.raises(ValueError, match="needs 'scene'"):
        _scene_with_args({"scene_args": {"params": {}}}, 0)
    with pytest.raises(ValueError, match="mapping"):
        _scene_with_args(
            {"scene": "endolab.experiments.oblique.sources:recording_scene", "scene_args": [1]}, 0
        )
    with pytest.raises(InputError, match="unknown Params field"):
        _scene_with_args(
            {
                "scene": "endolab.experiments.oblique.sources:recording_scene",
                "scene_args": {"params": {"bogus": 1}},
            },
            0,
        )


# ---- what Fig. 7 depends on ---------------------------------------------------------------------------


def test_lever_arm_sensitivity(noise_free_trial):
    """An EMS1 orientation error acts over the ~380 mm from EMS1 to the plate; the plate sensor's over
    less than 100 mm; the paper's circle angle ignores EMS2's orientation."""
    _, t = noise_free_trial
    s = ob.em_sensitivity(t, delta_deg=0.1, delta_mm=0.1).set_index(["sensor", "error"])
    ems1, plate = s.loc[("ems1", "orientation")], s.loc[("plate", "orientation")]
    assert ems1["lever_mm"] > 300 and plate["lever_mm"] < 150
    assert ems1["shift_px"] > 3 * plate["shift_px"]
    for row in (ems1, plate, s.loc[("ems1", "position")], s.loc[("plate", "position")]):
        # first order f L delta / Z: within the spread of depths and the lever's direction (not all of
        # the lever is perpendicular to every rotation axis)
        assert 0.4 < row["shift_px"] / row["first_order_px"] < 1.2
    assert s.loc[("ems2", "orientation"), "shift_px"] < 1e-9
    assert s.loc[("ems2", "position"), "shift_px"] > 0.05  # through the head angle


def test_rotation_jitter_sweep_and_bad_name(noise_free_trial):
    p, t = noise_free_trial
    tab = ob.exp3_sweep(p, "em_rot_jitter_deg", (0.0, 0.3), base=t, protocol="em_chain")
    assert tab.loc[1, "EM_only_px"] > tab.loc[0, "EM_only_px"] + 3.0
    assert tab.loc[0, "EM_only_px"] < 1.0  # no EM error at all: the true chain
    with pytest.raises(InputError, match="Params field"):
        ob.exp3_sweep(p, "rot_jitter", (0.0,), base=t)


def test_metal_distance_sweep_decays_with_distance(noise_free_trial):
    p, t = noise_free_trial
    tab = ob.metal_distance_sweep(
        p.replace(metal_strength_scale=1.0), (20.0, 80.0), base=t, protocol="em_chain"
    )
    near, far, none = tab.iloc[0], tab.iloc[1], tab.iloc[2]
    assert np.isnan(none["metal_distance_mm"]) and none["plate_metal_rot_deg"] == 0.0
    # dipole law: (80 / 20)^3 = 64 at a reference above the saturation distance; allow the direction terms
    assert near["plate_metal_rot_deg"] > 10 * far["plate_metal_rot_deg"] > 0
    assert near["EM_only_px"] > far["EM_only_px"] + 2.0 and far["EM_only_px"] < none["EM_only_px"] + 2.0
    with pytest.raises(InputError, match="distances_mm"):
        ob.metal_distance_sweep(p, (0.0,), base=t)


def test_em_decomposition_isolates_each_part(noise_free_trial):
    p, t = noise_free_trial
    tab = ob.em_decomposition(p.replace(em_rot_accuracy_deg=0.5), base=t, protocol="em_chain").set_index(
        "case"
    )
    assert tab.loc["orientation accuracy only", "rot_accuracy_deg"] == 0.5
    assert tab.loc["orientation accuracy only", "EM_only_px"] > tab.loc["no EM error", "EM_only_px"] + 5.0
    # the fixture has no jitter, no position error and no metal: those parts change nothing
    for case in ("orientation jitter only", "position only", "metal only"):
        assert tab.loc[case, "EM_only_px"] == pytest.approx(tab.loc["no EM error", "EM_only_px"], abs=1e-6)


# ---- the recorded dataset and run ---------------------------------------------------------------------


def test_the_shipped_session_was_recorded_with_the_dataset_params():
    assert ob.SessionSource(ob.default_session_path()).params == ob.dataset_params()
    assert ob.dataset_params(3) == ob.Params(seed=3, exp3_view="redraw")  # the plan it was recorded with


def test_run_refuses_an_unknown_source_and_foreign_params():
    with pytest.raises(InputError, match="source must be one of"):
        ob.run(ob.Params(), "camera")
    with pytest.raises(InputError, match="oblique.Params"):
        ob.run({"seed": 0}, "simulate")


# ---- the Monte-Carlo study of Fig. 7 ------------------------------------------------------------------


def test_the_study_has_the_papers_grid():
    angles = get_study("paper000-angles")
    assert angles.n_points == 1 and len(OBLIQUE_ANGLE_SETS[angles.points[0]["angles"]]) == 16
    fast, slow = get_study("paper000-angles", fast=True), get_study("paper000-angles")
    assert fast.n_trials < slow.n_trials and fast.name == slow.name == "paper000-angles"


def test_the_study_refuses_what_a_trial_cannot_take():
    with pytest.raises(InputError, match="are not Params fields"):
        oblique_angle_study(decentre=5.0)
    with pytest.raises(InputError, match="angles must be one of"):
        oblique_angle_trial({"angles": "all"}, 0)
    with pytest.raises(InputError, match="world must be"):
        oblique_angle_trial({"world": "mine"}, 0)


def test_the_converter_gives_one_row_per_calibration_and_angle_found():
    """Stored rows (columns ``q__a<k>``) back as Experiment 3's long table: trials in order, each image
    under the planned head angle of its index, angles without corners (every value missing) left out."""
    nan = float("nan")
    rows = pd.DataFrame(
        {
            "status": ["ok", "ok", "error"],
            "grid_index": [0, 0, 0],
            "trial_index": [1, 0, 2],
            "angles": ["fast", "fast", "fast"],
            "experiment_seed": [11, 10, 12],
            "initial_pose": ["pose2", "pose1", None],
            "paper_px__a00": [4.0, 1.0, None],
            "paper_px__a01": [nan, 2.0, None],
            "paper_px__a02": [6.0, 3.0, None],
            "theta_true_deg__a00": [-41.0, -39.0, None],
            "theta_true_deg__a01": [nan, 51.0, None],
            "theta_true_deg__a02": [nan, 139.0, None],
            "error": [None, None, "no corners"],
        }
    )
    got = oblique_angle_table(rows)
    assert list(got.trial) == [0, 0, 0, 1, 1] and list(got.experiment_seed) == [10, 10, 10, 11, 11]
    assert list(got.exp3_angle_deg) == [-40.0, 50.0, 140.0, -40.0, 140.0]  # OBLIQUE_ANGLE_SETS["fast"]
    assert list(got.initial_pose) == ["pose1"] * 3 + ["pose2"] * 2 and set(got.angles) == {"fast"}
    assert list(got.paper_px) == [1.0, 2.0, 3.0, 4.0, 6.0]
    assert got.theta_true_deg.iloc[:4].tolist() == [-39.0, 51.0, 139.0, -41.0]
    assert np.isnan(got.theta_true_deg.iloc[4])  # one value missing: the row stays


def test_the_converter_refuses_rows_it_cannot_read():
    empty = pd.DataFrame({"status": ["error"], "grid_index": [0], "trial_index": [0]})
    with pytest.raises(InputError, match="no finished trial"):
        oblique_angle_table(empty)
    with pytest.raises(InputError, match="load_results"):
        oblique_angle_table({"not": "a frame"})
    foreign = pd.DataFrame({"status": ["ok"], "grid_index": [0], "trial_index": [0], "tip_err_mm": [1.0]})
    with pytest.raises(InputError, match="no columns of oblique_angle_trial"):
        oblique_angle_table(foreign)
