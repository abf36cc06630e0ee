"""Paper 002 experiment (endolab.experiments.progressive): truth recovery, progressive == batch, the outlier
and the paper's recovery from it, dot centres, the emulator recording against direct simulation, the
Monte-Carlo repeats (the study, its converters, the direct route), the error sources against simulated truth
and the fidelity items. No published number is asserted."""

import dataclasses
import functools
import math

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from endolab import se3
from endolab.camera import project_points
from endolab.errors import InputError
from endolab.experiments import progressive as prog
from endolab.experiments.progressive.calibration import _paper_progressive
from endolab.patterns import SingleDot, cone_normals, detect_dot, stereo_normal
from endolab.sim.endoscopes import STEREO_002
from endolab.sim.render import render_pattern

pytestmark = pytest.mark.slow  # experiment level: paper 002 end to end (stage 2 of make test)

PARAMS = prog.Params()
TRUE_RIG = prog.StereoRig(STEREO_002.left, STEREO_002.right, se3.inv(STEREO_002.T_left_right))


@pytest.fixture(scope="module")
def sim():
    """One direct simulation with the true rig (skips the checkerboard) and its results."""
    acq = prog.simulate_acquisition(PARAMS, rig=TRUE_RIG)
    return acq, prog.run(PARAMS, acquisition=acq)


# ---- truth recovery ------------------------------------------------------------------------------


def test_every_scheme_recovers_the_truth_from_noise_free_measurements(sim):
    acq, _ = sim
    tr = acq.truth
    _, cal = prog.split_frames(PARAMS)
    T = tr["T_tracker_scope_true"][cal][:12]
    T_cam_tracker = se3.inv(T @ tr["T_scope_left"])
    p = np.einsum("nij,j->ni", T_cam_tracker[:, :3, :3], tr["p_tracker_dot"]) + T_cam_tracker[:, :3, 3]
    for ests in (
        _paper_progressive(T, p, 3, "identity"),
        _paper_progressive(T, p, 5, "linear"),
        prog.endolab_progressive(T, p),
    ):
        est = ests[-1]
        assert se3.rot_err_deg(est.T_scope_left, tr["T_scope_left"]) < 1e-6
        assert np.linalg.norm(est.p_tracker_point - tr["p_tracker_dot"]) < 1e-6
    x = prog.closed_form_start(T, p)
    assert np.linalg.norm(x[6:] - tr["p_tracker_dot"]) < 1e-6


def test_pipeline_without_image_noise_finds_the_dot_to_a_small_fraction_of_a_pixel():
    params = dataclasses.replace(PARAMS, noise_sigma_dn=0.0)
    acq = prog.simulate_acquisition(params, rig=TRUE_RIG)
    dots = prog.measure_dots(acq, params)
    p_true = acq.truth["T_left_grid_true"][:, :3, 3]
    uv_true = project_points(p_true, STEREO_002.left)
    assert np.sqrt(np.mean(np.sum((dots.uv_left_px - uv_true) ** 2, 1))) < 0.03
    assert np.median(np.linalg.norm(dots.p_left_mm - p_true, axis=1)) < 0.05


# ---- progressive == batch, outlier, tolerance -----------------------------------------------------


def test_progressive_equals_batch_on_the_same_frames(sim):
    _, res = sim
    for data in ("with outlier", "clean"):
        rows = res.batch[res.batch.data == data].set_index("method")
        for name, batch in (
            ("paper", "batch (linear)"),
            ("closed_form_start", "batch (linear)"),
            ("endolab_robust", "batch (cauchy)"),
        ):
            prog_row = rows.loc[f"progressive {name}, iteration {PARAMS.n_iterations}"]
            assert abs(prog_row.q_error_mm - rows.loc[batch].q_error_mm) < 1e-4
            assert abs(prog_row.forward_error_mm - rows.loc[batch].forward_error_mm) < 1e-4


def test_the_injected_outlier_is_flagged_and_the_error_returns_to_its_band(sim):
    _, res = sim
    o = res.outlier.set_index("variant")
    k = PARAMS.outlier_iteration
    assert o.loc["endolab_robust", "flagged"]
    assert o.loc["endolab_robust", "back_in_band_from_iteration"] <= k + 5
    # the plain least-squares schemes keep the wrong frame: their final error stays above the clean run's
    it = res.iterations.set_index(["variant", "iteration"])
    last = PARAMS.n_iterations
    assert it.loc[("paper", last), "forward_error_mm"] > 2 * it.loc[("paper_clean", last), "forward_error_mm"]
    assert not o.loc["paper", "flagged"]
    # the outlier is labelled as injected in every row that has it in its buffer
    bad = res.iterations[(res.iterations.variant == "paper") & res.iterations.injected_outlier_in_buffer]
    assert bad.iteration.min() == k


def test_outlier_injection_changes_only_its_frame():
    T = np.broadcast_to(np.eye(4), (8, 4, 4)).copy()
    T2 = prog.inject_outlier(T, PARAMS)
    changed = np.flatnonzero(np.abs(T2 - T).reshape(8, -1).max(1) > 0)
    assert changed.tolist() == [PARAMS.outlier_iteration - 1]
    assert abs(se3.rot_err_deg(T2[changed[0]], T[0]) - PARAMS.outlier_rot_deg) < 1e-9


def test_first_iterations_have_no_estimate_before_nine_residuals(sim):
    _, res = sim
    it = res.iterations
    paper = it[it.variant == "paper"].set_index("iteration")
    assert paper.loc[[1, 2], "forward_error_mm"].isna().all()
    assert np.isfinite(paper.loc[3, "forward_error_mm"])
    robust = it[it.variant == "endolab_robust"].set_index("iteration")
    assert robust.loc[[1, 2, 3, 4], "forward_error_mm"].isna().all()


def test_tolerance_table_is_the_first_iteration_meeting_it(sim):
    _, res = sim
    t = res.tolerance
    row = t[(t.variant == "endolab_robust_clean") & (t.error == "forward_mm") & (t.tolerance == 2.0)].iloc[0]
    g = res.iterations[res.iterations.variant == "endolab_robust_clean"]
    assert row.first_iteration == g[g.forward_error_mm <= 2.0].iteration.min()


def test_crlb_shrinks_with_frames(sim):
    _, res = sim
    c = res.crlb.crlb_q_mm.to_numpy()
    assert np.all(np.diff(c) <= 1e-9) and c[-1] < 0.5 * c[0]


def test_live_iterations_stop_at_the_tolerance_and_the_monitor_draws_headless(sim):
    from endolab.plotting.progressive import LiveErrorPlot

    acq, _ = sim
    rows = list(prog.live_iterations(PARAMS, acq=acq))
    assert len(rows) == PARAMS.n_iterations
    mon = LiveErrorPlot(tolerance_mm=PARAMS.tolerance_mm, tolerance_px=PARAMS.tolerance_px)
    mon.run(iter(rows))
    stops = [r["iteration"] for r in rows if r["stop"]]
    if stops:
        assert len(mon.rows) == stops[0] and mon.stopped_by.startswith("tolerance")
    else:
        assert len(mon.rows) == len(rows)


# ---- dot centre ------------------------------------------------------------------------------------


@pytest.mark.parametrize("tilt_deg", [0.0, 20.0, 40.0, 60.0])
def test_dot_detection_finds_the_projected_centre_not_the_centroid(tilt_deg):
    cam = STEREO_002.left  # with the webcam's radial distortion
    dot = SingleDot(6.0)  # large and close, so the perspective shift is well above 0.1 px
    R = se3.exp_so3(np.array([math.radians(tilt_deg), 0.0, 0.0])) @ se3.exp_so3(np.array([0.0, 0.0, 0.4]))
    T = se3.from_R_t(R, [6.0, -4.0, 60.0])
    img = render_pattern(dot, cam, T, background=255)
    n_cam = T[:3, :3] @ [0.0, 0.0, 1.0]
    obs = detect_dot(img, cam, smoothing_sigma_px=1.0, n_cam=n_cam)
    true = project_points(T[None, :3, 3], cam)[0]
    assert np.linalg.norm(obs.uv_px - true) < 0.1
    if tilt_deg >= 20:
        assert np.linalg.norm(obs.uv_centroid_px - true) > 0.2  # the uncorrected centroid is off
    # the plane normal from the ellipse alone: one of the two candidates is the true one
    if tilt_deg >= 20:
        assert np.max(np.abs(cone_normals(obs.conic) @ n_cam)) > 0.999


def test_stereo_pair_resolves_the_normal_ambiguity():
    dot = SingleDot(6.0)
    T_left = se3.from_R_t(se3.exp_so3(np.array([0.6, 0.2, 0.0])), [30.0, 0.0, 90.0])
    T_right = se3.inv(STEREO_002.T_left_right) @ T_left
    obs = [
        detect_dot(render_pattern(dot, c, T, background=255), c)
        for c, T in ((STEREO_002.left, T_left), (STEREO_002.right, T_right))
    ]
    n = stereo_normal(obs[0].conic, obs[1].conic, se3.inv(STEREO_002.T_left_right)[:3, :3])
    assert abs(n @ (T_left[:3, :3] @ [0.0, 0.0, 1.0])) > 0.999


# ---- emulator recording vs direct simulation -----------------------------------------------------


def test_session_recorded_through_the_emulator_matches_direct_simulation(tmp_path):
    """The NDI BX reply carries the quaternion and translation as float32: poses agree to about 1e-4
    (mm, and per matrix element); the images are the same bytes, so the errors agree to well below 0.01."""
    info = prog.record_dataset(PARAMS, tmp_path / "progressive_002")
    path = tmp_path / "progressive_002"
    assert info["path"] == str(path) and info["polls"] == 220 and info["views"] == PARAMS.n_frames
    rec = prog.load_acquisition(path)
    direct = prog.simulate_acquisition(PARAMS, rig=rec.rig)
    assert np.abs(rec.T_tracker_scope - direct.T_tracker_scope).max() < 1e-3
    assert np.array_equal(rec.rois_left, direct.rois_left)
    assert np.array_equal(rec.rois_right, direct.rois_right)
    assert np.array_equal(rec.rois_right, direct.rois_right)
    rows = [list(prog.live_iterations(PARAMS, acq=a, variant="paper")) for a in (rec, direct)]
    for col in ("forward_error_mm", "backward_error_px"):
        a, b = (np.array([r[col] for r in rr]) for rr in rows)
        assert np.array_equal(np.isnan(a), np.isnan(b))
        assert np.nanmax(np.abs(a - b)) < 0.01
    size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    assert size < 5e6 and info["bytes"] == size


def test_shipped_session_loads_and_is_labelled_simulated():
    from endolab.io.session import Session

    s = Session(prog.default_session_path())
    assert s.closed and s.manifest["simulated"] is True and s.manifest["experiment"] == "progressive_002"
    acq = prog.load_acquisition(prog.default_session_path())
    assert acq.T_tracker_scope.shape == (PARAMS.n_frames, 4, 4) and np.isfinite(acq.T_tracker_scope).all()


def test_the_record_dataset_command_refuses_an_existing_folder(tmp_path, capsys):
    from endolab.cli import main

    (tmp_path / "s").mkdir()
    assert main(["record-dataset", "002", "--out", str(tmp_path / "s"), "--quiet"]) == 3  # input error
    assert "exists; pass --force" in capsys.readouterr().err
    assert (tmp_path / "s").is_dir()


# ---- contracts -------------------------------------------------------------------------------------


def test_stereo_rig_json_round_trip(tmp_path):
    from endolab.io.session import Recorder, Session

    rig = TRUE_RIG
    with Recorder(tmp_path, session_id="rig") as rec:
        rec.write_json("stereo_calibration.json", rig.to_json())
    back = prog.StereoRig.from_json(Session(tmp_path / "rig").read_json("stereo_calibration.json"))
    assert back.camera_left == rig.camera_left and np.allclose(back.T_right_left, rig.T_right_left)


def test_contracts():
    with pytest.raises(InputError, match="n_frames"):
        prog.Params(n_iterations=50)
    with pytest.raises(InputError, match="source must be"):
        prog.acquire(PARAMS, "webcam")
    with pytest.raises(InputError, match="needs the stereo camera too"):
        prog.acquire(PARAMS, "live", tracker_url="/dev/ttyUSB0")
    with pytest.raises(InputError, match="emulator builds its scene"):
        prog.record_dataset(dataclasses.replace(PARAMS, cone_angle_deg=40.0), "/nonexistent/x")
    with pytest.raises(InputError, match="emulator builds its scene"):
        prog.acquire(dataclasses.replace(PARAMS, cone_angle_deg=40.0), "live")
    assert prog.dataset_params() == PARAMS and prog.dataset_params(7) == prog.Params(seed=7)


# ---- the Monte-Carlo repeats (endolab.studies) -------------------------------------------------------


def test_repeats_are_the_study_run_in_process():
    """The one route: repeat_table is the study run in this process, then its converter (12 calibration
    frames, not 60); the frames-to-tolerance table has the same trials and variants in the same order."""
    from endolab.studies import run_in_process
    from endolab.studies.trials import experiment_seed

    p = prog.Params(n_iterations=12, n_frames=22)
    study = prog.progressive_tolerance_study(seed=p.seed, trials=2, cone_angles_deg=(60.0,), n_iterations=12)
    assert list(study.points) == [
        {"cone_angle_deg": 60.0, "tolerance_mm": 2.0, "tolerance_px": 2.0, "n_iterations": 12}
    ]
    rows = run_in_process(study)
    rep = prog.progressive_repeat_table(rows)
    pd.testing.assert_frame_equal(prog.repeat_table(p, 2), rep, check_exact=True)
    first, recovery = list(prog.VARIANTS)[:3], list(prog.VARIANTS)[3:]  # the recovery schemes run last
    order = [*first, *(v + "_clean" for v in first), *recovery, *(v + "_clean" for v in recovery)]
    assert list(rep.variant.unique()) == order
    assert sorted(set(rep.seed)) == sorted(experiment_seed(study.seed_of(0, t)) for t in range(2))
    tol = prog.progressive_tolerance_table(
        rows
    )  # frames to tolerance, per (trial, variant), in the same order
    assert list(tol.variant) == list(rep.variant) and list(tol.seed) == list(rep.seed)
    f = tol.frames_to_tol.dropna()
    assert ((f >= 3) & (f <= 12) & (f == f.round())).all()
    with pytest.raises(InputError, match="vary only"):
        prog.repeat_table(dataclasses.replace(p, dot_diameter_mm=2.0), 2)


def test_the_repeat_converter_refuses_rows_it_cannot_read():
    empty = pd.DataFrame({"status": ["error"], "grid_index": [0], "trial_index": [0]})
    with pytest.raises(InputError, match="no finished trial"):
        prog.progressive_repeat_table(empty)
    with pytest.raises(InputError, match="load_results"):
        prog.progressive_repeat_table({"not": "a frame"})


# ---- the error sources the idealised simulation leaves out (issue 15, item 4) ----------------------


def _probe_truth(params, errors):
    acq = prog.simulate_acquisition(params, rig=TRUE_RIG, errors=errors)
    return prog.ground_truth_point(acq).p_tracker_dot_mm, acq.truth["p_tracker_dot"], acq


def test_without_error_sources_the_simulation_is_todays_bit_for_bit():
    a0 = prog.simulate_acquisition(PARAMS, rig=TRUE_RIG)
    a1 = prog.simulate_acquisition(PARAMS, rig=TRUE_RIG, errors=prog.ErrorSources.none())
    for f in (
        "T_tracker_scope",
        "T_tracker_pointer_probe",
        "T_tracker_pointer_pivot",
        "rois_left",
        "rois_right",
    ):
        assert np.array_equal(getattr(a0, f), getattr(a1, f)), f
    for k in a0.truth:
        assert np.array_equal(a0.truth[k], a1.truth[k]), k
    # each source at zero with the others on leaves its own part unchanged: no landing, same probe
    only_sync = dataclasses.replace(prog.ErrorSources.none(), sync_offset_s=0.1)
    a2 = prog.simulate_acquisition(PARAMS, rig=TRUE_RIG, errors=only_sync)
    assert np.array_equal(a0.T_tracker_pointer_probe, a2.T_tracker_pointer_probe)
    assert np.array_equal(a0.T_tracker_scope, a2.T_tracker_scope)  # the poses; only the images move
    none_rig = prog.rig_with_corner_noise(PARAMS, prog.ErrorSources.none())
    assert np.array_equal(none_rig.T_right_left, prog.simulate_acquisition(PARAMS).rig.T_right_left)


def test_the_probe_moves_by_its_landing_offset_and_a_larger_landing_error_is_larger_on_average():
    errs = {r: dataclasses.replace(prog.ErrorSources.none(), landing_mm=r) for r in (0.0, 2.0)}
    probe_err = {r: [] for r in errs}
    for seed in range(4):
        p = prog.Params(seed=seed)
        q0, truth, a0 = _probe_truth(p, errs[0.0])
        q2, _, a2 = _probe_truth(p, errs[2.0])
        # the same tracker draws: the probed point moves by the landing offset (world -> tracker), to the
        # systematic field's change over 2 mm
        T_tracker_world = se3.inv(prog.build_scene(p).true_T("world", "tracker", 0.0))
        shift = T_tracker_world[:3, :3] @ prog.landing_offset(p, errs[2.0])
        assert np.linalg.norm((q2 - q0) - shift) < 0.02
        assert np.linalg.norm(prog.landing_offset(p, errs[2.0])) <= 2.0
        probe_err[0.0].append(np.linalg.norm(q0 - truth))
        probe_err[2.0].append(np.linalg.norm(q2 - truth))
    assert np.mean(probe_err[2.0]) > np.mean(probe_err[0.0])


def test_landing_offsets_follow_their_distribution():
    p = [prog.Params(seed=s) for s in range(400)]
    uni = np.array([prog.landing_offset(q, prog.ErrorSources(landing_mm=1.0)) for q in p])
    gau = np.array(
        [
            prog.landing_offset(q, prog.ErrorSources(landing_mm=1.0, landing_distribution="gaussian"))
            for q in p
        ]
    )
    r = np.linalg.norm(uni, axis=1)
    assert r.max() <= 1.0 and abs(r.mean() - 2 / 3) < 0.05  # uniform on the disc: E r = 2 R / 3
    assert np.all(uni[:, 2] == 0) and np.all(gau[:, 2] == 0)  # in the table's plane
    assert abs(gau[:, :2].std() - 1.0) < 0.1


def test_a_sync_offset_changes_nothing_for_a_still_scope_and_something_when_it_moves():
    sync = dataclasses.replace(prog.ErrorSources.none(), sync_offset_s=0.1)  # inside the 0.5 s hold
    still = dataclasses.replace(PARAMS, tremor=False)
    a, b = (prog.simulate_acquisition(still, rig=TRUE_RIG, errors=e) for e in (None, sync))
    assert np.array_equal(a.rois_left, b.rois_left) and np.array_equal(a.rois_right, b.rois_right)
    c, d = (prog.simulate_acquisition(PARAMS, rig=TRUE_RIG, errors=e) for e in (None, sync))  # tremor
    assert not np.array_equal(c.rois_left, d.rois_left)
    moved = se3.trans_err_mm(c.truth["T_left_grid_true"], d.truth["T_left_grid_true"])
    assert moved.max() > 0.01 and np.array_equal(c.T_tracker_scope, d.T_tracker_scope)
    assert np.all(prog.sync_delays(PARAMS, sync, 5) == 0.1)
    j = prog.sync_delays(PARAMS, prog.ErrorSources(), 1000)
    assert j.min() >= 0 and j.max() < prog.TRACKER_FRAME_S


def test_corner_noise_gives_the_calibration_rms_of_its_source():
    good, every = prog.webcam_calibration_rms()
    assert good == pytest.approx(prog.WEBCAM_CALIBRATION_RMS_PX, abs=1e-3)
    assert every == pytest.approx(prog.WEBCAM_CALIBRATION_RMS_ALL_PX, abs=1e-3)
    rig = prog.rig_with_corner_noise(PARAMS, prog.ErrorSources())
    assert rig.rms_px == pytest.approx(prog.WEBCAM_CALIBRATION_RMS_PX, rel=0.15)


def test_the_highlight_peaks_where_the_plane_mirrors_the_light_into_the_camera():
    cam = STEREO_002.left
    T = se3.from_R_t(np.eye(3), [0.0, 0.0, 100.0])  # fronto-parallel plane, 100 mm away
    s = prog.specular_highlight(cam, T, np.zeros(3), 50.0)  # light at the camera: the foot of the normal
    iy, ix = np.unravel_index(np.argmax(s), s.shape)
    c = project_points(np.array([[0.0, 0.0, 100.0]]), cam)[0]
    assert np.hypot(ix - c[0], iy - c[1]) <= 1.5 and s.max() == pytest.approx(1.0, abs=1e-3)
    assert s[0, 0] < 0.5 * s.max()


def test_error_source_contracts():
    with pytest.raises(InputError, match="landing_mm"):
        prog.ErrorSources(landing_mm=-1.0)
    with pytest.raises(InputError, match="landing_distribution"):
        prog.ErrorSources(landing_distribution="cauchy")
    with pytest.raises(InputError, match="specular_exponent"):
        prog.ErrorSources(specular_exponent=0.0)
    with pytest.raises(InputError, match="setting must be one of"):
        prog.error_setting("everything")
    assert prog.ErrorSources.none().is_none and not prog.ErrorSources().is_none
    assert prog.error_setting("none").n_sources == 0 and prog.error_setting("upper").n_sources == 4


# ---- the paper's recovery (section 4) ---------------------------------------------------------------


def test_the_paper_recovery_drops_the_outlier_and_returns_to_the_clean_run(sim):
    acq, res = sim
    k = PARAMS.outlier_iteration
    rec, clean = res.runs["paper_recovery"], res.runs["paper_clean"]
    assert all(not e.inliers[k - 1] for e in rec[k - 1 :]) and all(
        e.inliers.sum() == len(e.inliers) - 1 for e in rec[k:]
    )
    # after the drop it is the plain scheme on the clean frames without that frame (the same warm starts)
    _, cal = prog.split_frames(PARAMS)
    dots = res.dots
    T, p = np.delete(acq.T_tracker_scope[cal], k - 1, 0), np.delete(dots.p_left_mm[cal], k - 1, 0)
    ref = _paper_progressive(T, p, 3, "identity")
    for n in range(k, PARAMS.n_iterations):
        assert np.allclose(rec[n].T_scope_left, ref[n - 1].T_scope_left, atol=1e-9)
    # and it ends where the clean run ends, to the one frame it lacks
    assert np.linalg.norm(rec[-1].p_tracker_point - clean[-1].p_tracker_point) < 0.1
    r = res.recovery.set_index("scheme")
    assert r.loc["paper_recovery", "recovers_within_3"] and not r.loc["paper", "recovers_within_3"]
    # no false drop without the outlier; reading A (restart only) is the literal scheme again
    assert all(e is None or e.inliers.all() for e in res.runs["paper_recovery_clean"])
    last = [res.runs[v][-1].p_tracker_point for v in ("paper_restart", "paper")]
    assert np.linalg.norm(last[0] - last[1]) < 1e-4


def test_the_paper_recovery_recovers_the_truth_from_noise_free_measurements_with_an_outlier(sim):
    acq, _ = sim
    tr = acq.truth
    _, cal = prog.split_frames(PARAMS)
    T = tr["T_tracker_scope_true"][cal][:12]
    T_cam_tracker = se3.inv(T @ tr["T_scope_left"])
    p = np.einsum("nij,j->ni", T_cam_tracker[:, :3, :3], tr["p_tracker_dot"]) + T_cam_tracker[:, :3, 3]
    T_bad = prog.inject_outlier(T, PARAMS)
    test = tr["T_tracker_scope_true"][:10]
    T_ct = se3.inv(test @ tr["T_scope_left"])
    p_test = np.einsum("nij,j->ni", T_ct[:, :3, :3], tr["p_tracker_dot"]) + T_ct[:, :3, 3]

    ests = prog.paper_recovery_progressive(
        T_bad,
        p,
        functools.partial(
            prog.forward_error_mm, test, p_left_mm=p_test, p_tracker_dot_mm=tr["p_tracker_dot"]
        ),
    )
    est = ests[-1]
    assert not est.inliers[PARAMS.outlier_iteration - 1]
    assert se3.rot_err_deg(est.T_scope_left, tr["T_scope_left"]) < 1e-6
    assert np.linalg.norm(est.p_tracker_point - tr["p_tracker_dot"]) < 1e-6


# ---- the sweep and the fidelity items ------------------------------------------------------------------


def test_the_sweeps_none_setting_is_todays_simulation_through_the_study():
    from endolab.studies import run_in_process

    rows = run_in_process(prog.error_source_study(settings=["none"], worlds=1))
    tab = prog.error_source_table(rows)
    direct = prog.run(PARAMS, acquisition=prog.simulate_acquisition(PARAMS)).minimum.set_index("variant")
    row = tab.iloc[0]
    assert row.seed == PARAMS.seed and row.n_views_lost == 0
    assert row.min_forward_error_mm_paper_clean == direct.loc["paper_clean", "min_forward_error_mm"]
    assert row.min_forward_error_mm_paper_recovery == direct.loc["paper_recovery", "min_forward_error_mm"]
    s = prog.error_source_summary(tab)
    assert list(s.setting) == ["none"] and s.worlds.iloc[0] == 1


def _summary(rows):
    cols = ["setting", "note", "n_sources", "worlds", "min_forward_mm", "min_backward_px", "ratio_to_paper"]
    df = pd.DataFrame(rows, columns=cols)
    df["agrees_with_paper"] = (df.ratio_to_paper >= 1 / 1.5) & (df.ratio_to_paper <= 1.5)
    return df


def test_the_floor_mechanism_is_the_simplest_agreeing_setting_or_the_largest():
    s = _summary(
        [
            ("defaults", "", 3, 5, 0.5, 1.0, 0.4),
            ("a", "", 3, 5, 1.3, 1.0, 1.0),
            ("b", "", 1, 5, 1.8, 1.0, 1.4),
            ("c", "", 1, 5, 2.5, 1.0, 1.9),
        ]
    )
    assert prog.floor_mechanism(s).setting == "b"
    assert prog.floor_mechanism(s[s.setting.isin(["defaults", "c"])]).setting == "c"


def test_fidelity_items_are_computed_from_the_run(sim):
    from endolab.experiments.fidelity import VERDICTS, fidelity_table

    _, res = sim
    s = _summary([("defaults", "sourced", 3, 2, 0.4, 1.2, 0.3), ("x", "a cause", 1, 2, 1.0, 1.0, 0.8)])
    items = prog.fidelity_items(res, res.recovery, s)
    table = fidelity_table(items)
    assert set(table.verdict) <= set(VERDICTS)
    by = {i.item: i for i in items}
    fwd = by["minimum forward error (section 4, abstract)"]
    assert fwd.endolab == res.recovery.set_index("scheme").loc["paper_recovery", "min_forward_mm"]
    assert fwd.mechanism.value == 1.0 and "'x'" in fwd.mechanism.cause
    assert [i.from_paper for i in items].count(True) == 3  # the injected outlier (twice) and the frames
    shape = by["the error falls back into range within a few iterations of the outlier (section 4)"]
    assert shape.kind == "claim" and shape.mechanism.value is True
