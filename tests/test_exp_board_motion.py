"""Paper 001 experiment (endolab.experiments.board_motion): exact recovery, Eq. 10's chain, the t-test, the
motion script, the recorded session against direct simulation, corners, findings. No published number is
asserted."""

import dataclasses
import math

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from endolab import se3
from endolab.camera import project_grid, project_points
from endolab.errors import InputError
from endolab.experiments import board_motion as bm
from endolab.experiments.board_motion.params import true_camera
from endolab.experiments.board_motion.simulation import measure_direct, measured_acquisition, segment_truth
from endolab.experiments.board_motion.sources import EMULATOR_SCENES, dataset_params
from endolab.plotting import board_motion as bmplot
from endolab.sim.trackers import GENERIC_4_MARKER_TOOL, POLARIS_SPECTRA, OpticalTracker
from endolab.solvers import solve_axbyc
from endolab.studies import trial_seed

pytestmark = pytest.mark.slow  # experiment level: paper 001 end to end (stage 2 of make test)

NOISE_FREE = bm.Params(corner_noise_px=0.0, tremor=False, n_trials=1)


def _perfect_tracker():
    spec = dataclasses.replace(POLARIS_SPECTRA, accuracy_rms_mm=0.0, jitter_rms_mm=0.0)
    return OpticalTracker(spec, rng=np.random.default_rng(0))


@pytest.fixture(scope="module")
def noise_free_acquisitions():
    out = {}
    for name in bm.LAYOUTS:
        lay = bm.build_layout(NOISE_FREE, name)
        rng = np.random.default_rng(3)
        out[name] = (
            lay,
            {
                m: bm.simulate_acquisition(NOISE_FREE, lay, _perfect_tracker(), true_camera(), m, 12, rng)
                for m in ("endoscope", "board")
            },
        )
    return out


@pytest.mark.parametrize("solver", bm.SOLVERS)
@pytest.mark.parametrize("method", bm.METHODS)
@pytest.mark.parametrize("layout", list(bm.LAYOUTS))
def test_formulations_recover_noise_free_truth(noise_free_acquisitions, layout, method, solver):
    """Every solver set at its own mounting (the poses relabelled) recovers the truth in that frame."""
    lay, sim = noise_free_acquisitions[layout]
    T_mount = bm.mount_relabelling(bm.solver_mount_deg(NOISE_FREE, solver))
    acq = {m: bm.mounted(a, T_mount) for m, a in sim.items()}
    X_true = bm.mounted_T_scope_cam(lay, T_mount)
    X, Y = bm.solve_method(
        method, acq[bm.MOTION_OF[method]], NOISE_FREE, solver, camera=true_camera(), pixel_sigma_px=0.1
    )
    # PnP converges to ~1e-7 rad; Li's mixed-unit system (camera pose on the left) amplifies that ~10x
    tol = 1e-2 if (method, solver) == ("AX=YB", "rxpi-li") else 1e-3
    assert se3.trans_err_mm(X, X_true) < tol
    assert se3.rot_err_deg(X, X_true) < 1e-4
    assert se3.trans_err_mm(Y, lay.T_gridmarker_grid) < tol
    # and Eq. 10/11 on held-out noise-free poses of either motion is zero
    for ev in acq.values():
        uv = bm.eq10_project(
            X,
            Y,
            ev.T_tracker_scope,
            ev.T_tracker_gridmarker,
            NOISE_FREE.board.points_grid,
            true_camera(),
        )
        assert bm.eq11_error_px(ev.uv, uv) < tol


def test_noise_free_acquisition_is_the_truth(noise_free_acquisitions):
    lay, acq = noise_free_acquisitions["layout 1"]
    a = acq["endoscope"]
    np.testing.assert_allclose(a.T_tracker_scope, a.T_tracker_scope_true, atol=1e-9)
    np.testing.assert_allclose(a.T_cam_grid, a.T_cam_grid_true, atol=1e-6)
    # moving the endoscope: the board marker is static; moving the board: the scope marker is
    assert np.ptp(a.T_tracker_gridmarker[:, :3, 3], axis=0).max() < 1e-9
    assert np.ptp(acq["board"].T_tracker_scope[:, :3, 3], axis=0).max() < 1e-9


# ---- the marker's mounting, Tsai-Lenz's singular point, the paper's AX = YB ---------------------------


def _exact(acq):
    """The acquisition with the true scope and camera poses (exact motions, float rounding only)."""
    return dataclasses.replace(acq, T_tracker_scope=acq.T_tracker_scope_true, T_cam_grid=acq.T_cam_grid_true)


def _tsai_eq12_singular_ratio(acq) -> float:
    """sigma_min / sigma_max of Tsai & Lenz's stacked Eq. 12 matrix skew(P_g + P_c) over all pairs."""
    A, C = acq.T_tracker_scope, acq.T_cam_grid
    i, j = np.triu_indices(len(A), 1)
    Pg = 2.0 * se3.quat_from_R((se3.inv(A[j]) @ A[i])[:, :3, :3])[:, 1:]
    Pc = 2.0 * se3.quat_from_R((C[j] @ se3.inv(C[i]))[:, :3, :3])[:, 1:]
    sv = np.linalg.svd(se3.hat(Pg + Pc).reshape(-1, 3), compute_uv=False)
    return float(sv[-1] / sv[0])


def test_mounting_relabels_the_frame_only():
    lay = bm.build_layout(NOISE_FREE, "layout 1")
    np.testing.assert_array_equal(bm.mount_relabelling(bm.SIMULATED_MOUNT_DEG), np.eye(4))
    for angle in (0.0, 30.0, 90.0, 172.8):
        X = bm.mounted_T_scope_cam(lay, bm.mount_relabelling(angle))
        assert np.degrees(np.linalg.norm(se3.log_so3(X[:3, :3]))) == pytest.approx(angle, abs=1e-9)
        # the camera stays where it is: same distance from the marker's origin
        assert np.linalg.norm(X[:3, 3]) == pytest.approx(np.linalg.norm(lay.T_scope_cam[:3, 3]))
    assert bm.Params().scope_mount_deg != bm.SIMULATED_MOUNT_DEG
    # the default is the Viking laparoscope's hand-eye rotation (its source), to the 0.1 deg it is given to
    viking = bm.real_mounting_table().iloc[0]
    assert viking.data.startswith("Viking") and viking.X_rotation_deg == pytest.approx(172.8, abs=0.05)


@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0, 150.0, 172.8, 179.0])
def test_tsai_recovers_x_at_non_special_mountings(noise_free_acquisitions, angle):
    for lay, acq in noise_free_acquisitions.values():
        T_mount = bm.mount_relabelling(angle)
        X_true = bm.mounted_T_scope_cam(lay, T_mount)
        for data, tol in ((_exact(acq["endoscope"]), 1e-7), (acq["endoscope"], 1e-4)):  # exact, then PnP
            for form in ("tsai", "opencv-tsai"):
                X, _ = bm.solve_formulation("AX=XB", form, bm.mounted(data, T_mount))
                assert se3.rot_err_deg(X, X_true) < tol, (form, angle)
                assert se3.trans_err_mm(X, X_true) < 1e3 * tol, (form, angle)


def test_tsai_at_180_deg_fails_as_the_theory_says(noise_free_acquisitions):
    """Tsai & Lenz parametrise R_X by tan(theta/2) n: at theta = 180 deg every P_g + P_c is parallel to n,
    the stacked Eq. 12 loses a rank (its smallest singular value falls like cos(theta/2)) and the
    least-squares solution has no component along n: a wrong rotation, on exact motions."""
    for lay, acq in noise_free_acquisitions.values():
        exact = _exact(acq["endoscope"])
        ratio = {
            a: _tsai_eq12_singular_ratio(bm.mounted(exact, bm.mount_relabelling(a)))
            for a in (180.0, 179.9, 179.99)
        }
        assert ratio[180.0] < 1e-12 < 1e-5 < ratio[179.99]
        cos = {a: math.cos(math.radians(a) / 2) for a in ratio}
        assert ratio[179.9] / ratio[179.99] == pytest.approx(cos[179.9] / cos[179.99], rel=0.02)
        T_mount = bm.mount_relabelling(180.0)
        X_true = bm.mounted_T_scope_cam(lay, T_mount)
        for form in ("tsai", "opencv-tsai"):
            X, _ = bm.solve_formulation("AX=XB", form, bm.mounted(exact, T_mount))
            assert se3.rot_err_deg(X, X_true) > 90.0, form
        X, _ = bm.solve_formulation("AX=XB", "kronecker", bm.mounted(exact, T_mount))
        assert se3.rot_err_deg(X, X_true) < 1e-7


def test_paper_axyb_is_eq_2_to_7_with_the_tracker_pose_on_the_left(noise_free_acquisitions):
    for lay, acq in noise_free_acquisitions.values():
        a = acq["endoscope"]
        X, T_tracker_grid = bm.paper_axyb(a.T_tracker_scope, a.T_cam_grid)
        assert se3.rot_err_deg(X, lay.T_scope_cam) < 1e-4 and se3.trans_err_mm(X, lay.T_scope_cam) < 1e-3
        assert se3.rot_err_deg(T_tracker_grid, lay.T_tracker_grid0) < 1e-4
        assert se3.trans_err_mm(T_tracker_grid, lay.T_tracker_grid0) < 1e-3
        # it is the literal Eq. 7-9 with D = A: the board marker replaced by the tracker itself
        identity = np.broadcast_to(np.eye(4), a.T_tracker_scope.shape)
        r = solve_axbyc(a.T_tracker_scope, identity, a.T_cam_grid, method="paper001", refine=False)
        np.testing.assert_array_equal(r.T_scope_cam, X)
        np.testing.assert_array_equal(r.T_gridmarker_grid, T_tracker_grid)
    assert bm.solver_methods(NOISE_FREE, "paper") == ("tsai", "paper001", "paper001")
    assert bm.solver_methods(NOISE_FREE, "rxpi-li") == ("tsai", "li", "paper001")
    assert bm.solver_mount_deg(NOISE_FREE, "rxpi-li") == bm.SIMULATED_MOUNT_DEG
    assert bm.solver_mount_deg(NOISE_FREE, "paper") == NOISE_FREE.scope_mount_deg


@pytest.fixture(scope="module")
def small_protocol():
    p = bm.Params(n_trials=2, layouts=("layout 1",))
    return p, bm.simulate_protocol(p, camera=true_camera())


def test_only_the_frame_dependent_closed_forms_change_with_the_mounting(small_protocol):
    p, proto = small_protocol
    rows = bm.score_mountings(p, proto, true_camera(), (0.0, 120.0, 172.8, 180.0))
    t = rows.pivot_table(
        index=["trial", "method", "closed_form"], columns="scope_mount_deg", values="eq11_px"
    )
    x = rows.pivot_table(
        index=["trial", "method", "closed_form"], columns="scope_mount_deg", values="X_rot_err_deg"
    )
    for (trial, method, form), r in x.iterrows():
        if form in ("tsai", "opencv-tsai"):
            assert r[180.0] > 5 * r[172.8], (trial, form)  # the singular point, on noisy data
            continue
        np.testing.assert_allclose(r.to_numpy(), r[180.0], rtol=1e-6, err_msg=f"{method} {form}")
        np.testing.assert_allclose(
            t.loc[(trial, method, form)].to_numpy(), t.loc[(trial, method, form), 180.0], rtol=1e-8
        )
    # the sweep at a solver set's mounting is that set's row of score_trials (one code path)
    tr = bm.score_trials(p, proto, true_camera(), pixel_sigma_px=0.2).set_index(["trial", "solver", "method"])
    for solver, method, form in (
        ("paper", "AX=XB", "tsai"),
        ("paper", "AX=YB", "paper001"),
        ("rxpi-li", "AX=YB", "li"),
    ):
        mount = bm.solver_mount_deg(p, solver)
        for trial in (0, 1):
            sweep = rows[(rows.trial == trial) & (rows.closed_form == form) & (rows.method == method)]
            sweep = sweep[sweep.scope_mount_deg == mount].iloc[0]
            for col in ("eq11_px", "X_rot_err_deg", "X_trans_err_mm"):
                assert sweep[col] == tr.loc[(trial, solver, method), col], (solver, method, col)
    m = bm.mounting_table(rows)
    assert list(m.scope_mount_deg.unique()) == [0.0, 120.0, 172.8, 180.0]
    assert (m.n_trials == 2).all() and set(m.closed_form) == {f for _, f in bm.MOUNT_SWEEP_FORMS}


def test_eq10_chain_equals_direct_projection():
    rng = np.random.default_rng(11)
    cam = true_camera()
    P = NOISE_FREE.board.points_grid
    lay = bm.build_layout(NOISE_FREE, "layout 2")
    V = bm.relative_views(NOISE_FREE, rng, 5)
    X, Y = lay.T_scope_cam, lay.T_gridmarker_grid
    B = lay.T_tracker_cam0 @ V @ se3.inv(Y)
    B = np.array([b @ se3.from_R_t(se3.exp_so3(rng.normal(0, 0.1, 3)), rng.normal(0, 5, 3)) for b in B])
    A = B @ Y @ se3.inv(V) @ se3.inv(X)  # any A, B with A X C = B Y, C = T_grid_cam
    uv = bm.eq10_project(X, Y, A, B, P, cam)
    direct = np.array([project_grid(P, Vi, cam) for Vi in V])
    np.testing.assert_allclose(uv, direct, atol=1e-9)
    # Eq. 10 as printed (K only) differs from the distorted projection by the lens
    uv_k = bm.eq10_project(X, Y, A, B, P, cam, distortion=False)
    assert np.abs(uv_k - direct).max() > 1.0


def test_eq11_is_the_mean_distance():
    a = np.zeros((2, 3, 2))
    b = np.zeros((2, 3, 2))
    b[0, 0] = (3.0, 4.0)  # one point 5 px off among 6
    assert bm.eq11_error_px(a, b) == pytest.approx(5.0 / 6.0)


def test_welch_one_sided_on_known_data():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([3.0, 4.0, 5.0, 6.0])
    r = bm.one_sided_ttest(a, b)
    # means 2.5 and 4.5, variances 5/3 each: t = -2 / sqrt(5/6), Welch dof = 6
    t = -2.0 / math.sqrt(5.0 / 6.0)
    assert r["t"] == pytest.approx(t)
    assert r["dof"] == pytest.approx(6.0)
    assert r["p_one_sided"] == pytest.approx(stats.t.cdf(t, 6))
    assert r["significant"] and r["test"] == "Welch"
    assert not bm.one_sided_ttest(b, a)["significant"]  # the other direction


def test_paired_one_sided_on_known_data():
    a, b = np.array([1.0, 2.0, 3.0, 5.0]), np.array([2.0, 3.0, 5.0, 6.0])
    d = a - b  # -1 -1 -2 -1: mean -1.25, sd 0.5
    r = bm.one_sided_ttest(a, b, paired=True)
    t = -1.25 / (0.5 / 2.0)
    assert r["t"] == pytest.approx(t)
    assert r["p_one_sided"] == pytest.approx(stats.t.cdf(t, 3))
    assert d.mean() == -1.25


def test_trials_table_shape_and_noise_effect():
    p = dataclasses.replace(bm.Params(n_trials=2), layouts=("layout 1",), solvers=("endolab", "ml"))
    trials = bm.run_trials(p)
    assert len(trials) == 2 * 2 * 3
    assert set(trials.method) == set(bm.METHODS) and (trials.error == "").all()
    assert (trials.eq11_px > 0).all() and (trials.X_trans_err_mm > 0).all()
    tt = bm.ttest_table(trials)
    assert len(tt) == 2 * 2 and set(tt.H1) == {"AX=BYC < AX=XB", "AX=BYC < AX=YB"}


def test_moving_the_endoscope_moves_its_marker_further():
    mv = bm.movement_table(bm.Params())
    for _, d in mv.groupby("layout"):
        m = d.set_index("motion")
        assert m.loc["endoscope", "marker_rms_travel_mm"] > 2 * m.loc["board", "marker_rms_travel_mm"]


def test_layout_depths_follow_the_layout_names():
    t = bm.layout_table(bm.Params()).set_index("layout")
    assert t.loc["layout 2", "scope_marker_depth_mm"] > t.loc["layout 1", "scope_marker_depth_mm"] + 300
    assert t.loc["layout 3", "board_marker_depth_mm"] > t.loc["layout 1", "board_marker_depth_mm"] + 300


# ---- the motion script --------------------------------------------------------------------------------


def test_script_holds_still_at_every_capture_and_pairs_the_nearest_tracker_frame():
    p = bm.Params(tremor=False)
    lay = bm.build_layout(p, "layout 1")
    seg = bm.plan_segment(
        p, lay, bm.make_tracker(p), "endoscope", 10, np.random.default_rng(4), t_start_s=100.0
    )
    traj = seg.trajectory()
    rate = POLARIS_SPECTRA.update_rate_hz
    # the exposure lies within one video frame before the press, the tracker frame within half a period
    assert np.all(
        (seg.t_press_s - seg.t_exposure_s >= 0) & (seg.t_press_s - seg.t_exposure_s <= 1 / p.camera_fps)
    )
    assert np.abs(seg.tracker_frame / rate - seg.t_exposure_s).max() <= 0.5 / rate + 1e-12
    # both sample the body at rest at the planned view
    A_exp, A_trk = traj.at(seg.t_exposure_s), traj.at(seg.tracker_frame / rate)
    planned = lay.T_tracker_grid0 @ se3.inv(seg.T_cam_grid_nominal) @ se3.inv(lay.T_scope_cam)
    np.testing.assert_allclose(A_exp, planned, atol=1e-9)
    np.testing.assert_allclose(A_trk, planned, atol=1e-9)
    assert seg.n_attempts >= seg.n_captures == 10 and seg.key_t_s[0] == 100.0


def test_trial_k_is_the_same_script_whatever_the_number_of_trials():
    p = bm.Params()
    trk = bm.make_tracker(p)
    _, a = bm.layout_protocol(p, "layout 2", trk, range(2))
    _, b = bm.layout_protocol(p, "layout 2", trk, range(4))
    for key in (("board", 1), ("endoscope", -1)):
        np.testing.assert_array_equal(a[key].tracker_frame, b[key].tracker_frame)
        np.testing.assert_array_equal(a[key].key_T, b[key].key_T)


def test_acquisition_time_follows_the_hand_speed():
    """The times are the script's: a slower hand takes longer, the same views in the same order."""
    lay = bm.build_layout(bm.Params(), "layout 2")
    trk = bm.make_tracker(bm.Params())
    fast, slow = (
        bm.plan_segment(bm.Params(hand_speed_mm_s=v), lay, trk, "endoscope", 8, np.random.default_rng(5))
        for v in (100.0, 50.0)
    )
    np.testing.assert_allclose(fast.T_cam_grid_nominal, slow.T_cam_grid_nominal)
    assert slow.duration_s > fast.duration_s + 1.0


# ---- the recorded session == direct simulation ----------------------------------------------------------


@pytest.fixture(scope="module")
def session():
    return bm.load_session()


def test_shipped_session_is_labelled_simulated_and_polled_the_planned_frames(session):
    assert session.manifest["simulated"] is True and session.manifest["status"] == "closed"
    assert dataset_params(session.params.seed) == bm.dataset_params()
    # the scene is the recording's; only analysis fields (the solver sets and the mounting, which run()
    # takes from the caller) have new defaults since the session was recorded
    rec, now = session.params, bm.dataset_params()
    changed = {f.name for f in dataclasses.fields(rec) if getattr(rec, f.name) != getattr(now, f.name)}
    assert changed <= {"solvers", "axxb_method", "axyb_method", "axbyc_method", "scope_mount_deg"}
    assert session.trials == list(range(bm.RECORDED_TRIALS))
    for c in session.captures.values():
        np.testing.assert_array_equal(c.device_frame, c.frame)


def test_recorded_session_equals_direct_simulation(session):
    """data/board_motion_001 (emulator + driver + recorder) against the direct simulation of the same seed.

    Quantisation: the BX reply carries the quaternion and the translation as float32 (about 1e-4 mm at
    1.8 m, 6e-8 per rotation element); corners are stored to 1e-4 px; host timestamps to 1 ns. A trial's
    numbers agree to 1e-4 px (Eq. 11), 1e-4 mm and 5e-5 deg (X) with endolab's solvers and ML (measured:
    1.3e-5 px, 3.5e-5 mm, 1.2e-5 deg), and to 1e-3 relative with the paper's and the earlier set (measured
    6e-4: Tsai at its singular point and Li's mixed-unit system amplify the quantisation).
    """
    analysis = ("solvers", "axxb_method", "axyb_method", "axbyc_method", "scope_mount_deg")
    params = dataclasses.replace(session.params, **{n: getattr(bm.Params(), n) for n in analysis})
    cal = session.calibrate()
    name = "layout 3"
    scene, segs = bm.layout_protocol(params, name, bm.make_tracker(params), [0])
    rec = session.protocol(cal.camera, trials=[0], layouts=(name,))
    direct_acq = {}
    for (motion, trial), seg in segs.items():
        c = session.captures[(name, motion, trial)]
        A, B = measure_direct(scene, seg)
        assert np.abs(c.T_tracker_scope - A).max() < 2e-4 and np.abs(c.T_tracker_gridmarker - B).max() < 2e-4
        np.testing.assert_allclose(c.t_s, seg.t_exposure_s - seg.t_start_s, atol=2e-9)
        # the corners: re-rendered and re-detected here (the first 10 evaluation views, all the trial's)
        n = 10 if trial < 0 else seg.n_captures
        truth = segment_truth(scene, seg).subset(slice(0, n))
        uv = bm.corner_views(params, truth.T_cam_grid, seg.capture_seeds()[:n], "rendered")
        # the session was detected before the X-junction test's edge samples looked half a pixel across
        # the edge (patterns.lattice.EDGE_SLACK_PX): today's detector finds more corners, never fewer
        # (layout 3, measured: 1 and 0 of 200 in the evaluation views, 2 and 25 of 600 in trial 0's);
        # the comparison keeps the recorded ones
        now, then = np.isfinite(uv[..., 0]), np.isfinite(c.uv[:n][..., 0])
        assert not (then & ~now).any() and (now & ~then).sum() <= 0.05 * now.size
        uv = np.where((now & ~then)[..., None], np.nan, uv)
        both = np.isfinite(uv) & np.isfinite(c.uv[:n])
        assert np.abs(uv[both] - c.uv[:n][both]).max() < 2e-3  # 1e-4 rounding; 2e-3: other OpenCV builds
        direct_acq[(name, motion, trial)] = measured_acquisition(
            params, motion, A[:n], B[:n], uv, cal.camera, truth, c.t_s[:n]
        )[0]
    rec_acq = {k: (v.subset(slice(0, 10)) if k[2] < 0 else v) for k, v in rec.acquisitions.items()}
    p = dataclasses.replace(params, layouts=(name,), n_trials=1)
    sigma = bm.pixel_sigma_from(cal)
    rows = [
        bm.score_trials(
            p,
            bm.Protocol(src, p, acq, rec.segments, rec.times_s, rec.losses),
            cal.camera,
            pixel_sigma_px=sigma,
        )
        for src, acq in (("recorded", rec_acq), ("simulate", direct_acq))
    ]
    a, b = (r.set_index(["solver", "method"]) for r in rows)
    kronecker_systems = ["paper", "rxpi-li"]
    for col, tol in (("eq11_px", 1e-4), ("X_trans_err_mm", 1e-4), ("X_rot_err_deg", 5e-5)):
        d = (a[col] - b[col]).abs()
        assert d.drop(kronecker_systems, level="solver").max() < tol, col
        # the paper's solvers and the earlier set amplify the quantisation (Li's mixed-unit system most:
        # 0.03 of 53 px; Tsai at its singular point)
        for sv in kronecker_systems:
            assert (d[sv] / b[col][sv]).max() < 1e-3, (sv, col)


def test_the_recorded_session_is_relabelled_to_the_mounting_not_rewritten(session):
    before = bm.session_checksum(session.path)
    p = bm.Params(n_trials=2, layouts=("layout 1",), solvers=("paper", "rxpi-li"), scope_mount_deg=150.0)
    res = bm.run(p, "recorded")
    assert session.params.scope_mount_deg == bm.Params().scope_mount_deg  # not in the manifest: the default
    mounts = res.trials.groupby("solver").scope_mount_deg.unique()
    assert list(mounts["paper"]) == [150.0] and list(mounts["rxpi-li"]) == [bm.SIMULATED_MOUNT_DEG]
    assert (res.trials.error == "").all() and bm.session_checksum(session.path) == before


def test_acquisition_times_come_from_the_host_timestamps(session):
    cal = session.calibrate()
    proto = session.protocol(cal.camera, trials=[0, 1], layouts=("layout 1",))
    times = bm.acquisition_time_table(proto)
    for _, r in times.iterrows():
        seg = proto.segments[(r.layout, r.motion, r.trial)]
        assert r.time_s == pytest.approx(seg.t_exposure_s[-1] - seg.t_start_s, abs=1e-6)
        assert r.n_images == seg.n_captures
    pose = bm.pose_time_table(proto)
    assert pose.groupby(["motion", "trial"]).dt_s.sum().to_numpy() == pytest.approx(
        times.set_index(["motion", "trial"]).time_s.to_numpy()
    )


def test_a_few_polls_through_the_emulator_equal_the_stream():
    """The emulator process plays recording_scene; the real driver reads what TrackerStream measures."""
    from endolab.acquire import EmulatedTrackerSource

    params = dataset_params(2017)
    scene, segs = bm.layout_protocol(params, "layout 1", bm.make_tracker(params), range(bm.RECORDED_TRIALS))
    seg = segs[("board", -1)]
    A, B = measure_direct(scene, seg)
    scenario = {
        "scene": EMULATOR_SCENES["layout 1"],
        "seed": 2017,
        "clock": {"mode": "virtual", "scale": 1000.0},
    }
    with EmulatedTrackerSource("spectra", scenario=scenario, seed=2017) as src:
        rate = float(src.emulator.frame_rate_hz)
        for i in range(3):
            f = src.poll_at((seg.tracker_frame[i] + 0.5) / rate)
            assert int(f.frame[f.index("gridmarker")]) == seg.tracker_frame[i]
            assert np.abs(f.pose("gridmarker") - B[i]).max() < 2e-4
            assert np.abs(f.pose("scope") - A[i]).max() < 2e-4


# ---- corners, noise models, ML ------------------------------------------------------------------------


def test_rendered_corners_are_detected_near_the_truth_and_projected_ones_carry_the_assumed_noise():
    p = bm.Params()
    V = bm.relative_views(p, np.random.default_rng(8), 40)
    P = p.board.points_grid
    true = np.array([project_points(se3.transform_points(T, P), true_camera()) for T in V])
    proj = bm.corner_views(p, V, [(1, i) for i in range(len(V))], "projected")
    assert np.std(proj - true) == pytest.approx(p.corner_noise_px, rel=0.1)
    rend = bm.corner_views(p, V[:4], [(2, i) for i in range(4)], "rendered")
    e = (rend - true[:4])[np.isfinite(rend)]
    assert bm.usable_views(rend).all() and np.abs(e).max() < 0.3 and np.sqrt(np.mean(e**2)) < 0.15


def test_pixel_sigma_from_a_calibration_recovers_the_corner_noise():
    cal = bm.calibrate_intrinsics(bm.Params(corner_noise_px=0.3))
    assert bm.pixel_sigma_from(cal) == pytest.approx(0.3, rel=0.1)


def test_tracker_pose_noise_is_the_covariance_of_a_rigid_fit():
    """Monte Carlo: white isotropic sphere error of the spec's RMS, Kabsch refit, (w, rho) covariance."""
    rng = np.random.default_rng(9)
    tool = GENERIC_4_MARKER_TOOL
    T = se3.from_R_t(se3.exp_so3(np.array([0.3, -0.5, 1.0])), np.array([20.0, -30.0, -1500.0]))
    cov = bm.tracker_pose_noise(tool, T).covariance[0]
    sigma = math.sqrt(POLARIS_SPECTRA.accuracy_rms_mm**2 + POLARIS_SPECTRA.jitter_rms_mm**2) / math.sqrt(3)
    P = tool.p_tool_markers
    Q = se3.transform_points(T, P)
    xs = []
    for _ in range(4000):
        q = Q + rng.normal(0.0, sigma, Q.shape)
        pc, qc = P.mean(0), q.mean(0)
        U, _, Vt = np.linalg.svd((P - pc).T @ (q - qc))
        R = Vt.T @ np.diag([1, 1, np.linalg.det(Vt.T @ U.T)]) @ U.T
        t = qc - R @ pc
        xs.append(np.r_[se3.log_so3(T[:3, :3].T @ R), t - T[:3, 3]])
    emp = np.cov(np.array(xs).T)
    np.testing.assert_allclose(np.sqrt(np.diag(emp)), np.sqrt(np.diag(cov)), rtol=0.06)


def test_ml_beats_the_literal_solvers_on_noisy_data():
    """On the same simulated acquisitions, ML's X is closer to the truth than the paper's literal Eq. 7-9
    (AX = BYC) and Eq. 2-7 (AX = YB), and than Li's mixed-unit AX = YB (camera pose on the left)."""
    p = bm.Params(n_trials=3, layouts=("layout 1",), solvers=("paper", "rxpi-li", "ml"))
    t = bm.run_trials(p).groupby(["solver", "method"]).X_trans_err_mm.mean()
    assert t["ml", "AX=BYC"] < t["paper", "AX=BYC"]
    assert t["ml", "AX=YB"] < t["paper", "AX=YB"] < t["rxpi-li", "AX=YB"]


def test_poses_table_errors_and_bound_shrink_with_poses():
    p = bm.Params(solvers=("ml",))
    t = bm.poses_table(p, (6, 30), n_trials=3, n_worlds=4)
    assert set(t.layout) == {"layout 1"} and len(t) == 2 * 3
    for method, d in t.groupby("method"):
        d = d.set_index("n_poses")
        assert d.loc[30, "X_rot_rmse_deg"] < d.loc[6, "X_rot_rmse_deg"], method
        assert d.loc[30, "crlb_X_rot_rmse_deg"] < d.loc[6, "crlb_X_rot_rmse_deg"], method


# ---- the Monte-Carlo studies ----------------------------------------------------------------------------


def test_board_motion_trial_runs_the_paper_pipeline():
    from endolab.experiments.board_motion import SOLVERS
    from endolab.experiments.board_motion.study import board_motion_trial

    params = {"layout": "layout 1", "n_poses": 6}
    a = board_motion_trial(params, trial_seed(3, 0, 0))
    assert a == board_motion_trial(params, trial_seed(3, 0, 0))  # pure: the same seed, the same row
    keys = {f"eq11_px__{s}__{m}" for s in SOLVERS for m in ("AXXB", "AXYB", "AXBYC")}
    assert keys <= set(a)
    assert 0 < a["eq11_px__endolab__AXBYC"] < 50 and a["X_trans_err_mm__endolab__AXBYC"] < 20
    b = board_motion_trial(params, trial_seed(3, 0, 1))
    assert a["eq11_px__endolab__AXBYC"] != b["eq11_px__endolab__AXBYC"]


def test_paper001_converters_refuse_rows_they_cannot_read():
    from endolab.experiments.board_motion import study as board_study

    empty = pd.DataFrame({"status": ["error"], "grid_index": [0], "trial_index": [0]})
    for convert in (
        board_study.board_motion_trials,
        board_study.board_poses_table,
        board_study.board_distance_table,
    ):
        with pytest.raises(InputError, match="no finished trial"):
            convert(empty)
        with pytest.raises(InputError, match="load_results"):
            convert({"not": "a frame"})
    foreign = pd.DataFrame({"status": ["ok"], "grid_index": [0], "trial_index": [0], "tip_err_mm": [1.0]})
    with pytest.raises(InputError, match="board_motion_trial"):
        board_study.board_motion_trials(foreign)


# ---- comparison, findings, plotting --------------------------------------------------------------------


def _summary(byc_better: bool):
    rows, tts = [], []
    for name in ("layout 1", "layout 2"):
        for m, v in (("AX=XB", 2.0), ("AX=YB", 2.5), ("AX=BYC", 1.0 if byc_better else 3.0)):
            rows.append(
                {
                    "solver": "paper",
                    "layout": name,
                    "method": m,
                    "eq11_mean_px": v,
                    "eq11_std_px": v / 4,
                    "eq11_max_px": 2 * v,
                }
            )
        for other in ("AX=XB", "AX=YB"):
            tts.append(
                {
                    "solver": "paper",
                    "layout": name,
                    "H1": f"AX=BYC < {other}",
                    "p_one_sided": 0.01 if byc_better else 0.9,
                }
            )
    return pd.DataFrame(rows), pd.DataFrame(tts)


def test_findings_rows_follow_the_claim_registry():
    s, tt = _summary(True)
    f = bm.findings_table(s, tt, camera_rms_px=0.3, label="test")  # no times, sweeps, corners, movement
    assert list(f.paper) == [bm.CLAIMS[c].paper for c in ("P001-1", "P001-2", "P001-3", "P001-8")]
    assert list(f.solver) == ["paper"] * 3 + [""] and f.verdict.iloc[-1] == "not comparable"


@pytest.mark.parametrize("byc_better", [True, False])
def test_findings_read_the_verdict_from_the_numbers(byc_better):
    s, tt = _summary(byc_better)
    f = bm.findings_table(s, tt, label="test")
    first = f.iloc[0]
    assert first.verdict == ("holds" if byc_better else "does not hold")
    assert "1.00" in first.ours if byc_better else "3.00" in first.ours


def _solver_sets_summary(paper_better: bool, earlier_better: bool):
    """Three layouts, the paper's set, the earlier set and endolab's: AX=BYC better (and steadier) or not."""
    rows, tts = [], []
    for solver, better in (("paper", paper_better), ("rxpi-li", earlier_better), ("endolab", False)):
        for name in ("layout 1", "layout 2", "layout 3"):
            for m, v in (("AX=XB", 2.0), ("AX=YB", 2.5), ("AX=BYC", 1.0 if better else 3.0)):
                std = (0.1 if better else 5.0) if m == "AX=BYC" else 1.0
                rows.append(
                    {
                        "solver": solver,
                        "layout": name,
                        "method": m,
                        "eq11_mean_px": v,
                        "eq11_std_px": std,
                        "eq11_max_px": 2 * v,
                    }
                )
            for other in ("AX=XB", "AX=YB"):
                p = 0.01 if better else 0.9
                tts.append({"solver": solver, "layout": name, "H1": f"AX=BYC < {other}", "p_one_sided": p})
    return pd.DataFrame(rows), pd.DataFrame(tts)


def test_findings_registry_judges_the_new_solver_sets():
    s, tt = _solver_sets_summary(False, True)
    movement = pd.DataFrame(
        [
            {"layout": n, "motion": m, "tracker_error_envelope_rms_mm": v}
            for n in ("layout 1", "layout 2", "layout 3")
            for m, v in (("endoscope", 0.2), ("board", 0.1))
        ]
    )
    f = bm.findings_table(s, tt, movement=movement, label="test")
    each = [bm.CLAIMS[c].paper for c in ("P001-1", "P001-2", "P001-3")]
    assert (
        list(f.paper[:9]) == each * 3
        and list(f.solver[:9]) == ["paper"] * 3 + ["rxpi-li"] * 3 + ["endolab"] * 3
    )
    assert f.verdict[0] == "does not hold" and f.verdict[3] == "holds"
    # the mechanism of Fig. 4 is judged with the unit-independent sets only
    mech = f[f.paper == bm.CLAIMS["P001-4"].paper]
    assert list(mech.solver) == [sv for sv in bm.UNIT_INDEPENDENT_SOLVERS if sv in set(s.solver)]


@pytest.mark.parametrize(("paper_better", "earlier_better"), [(False, True), (True, True), (False, False)])
def test_fidelity_verdicts_follow_the_numbers_and_the_earlier_set_is_the_mechanism(
    paper_better, earlier_better
):
    from endolab.experiments.fidelity import fidelity_table

    s, tt = _solver_sets_summary(paper_better, earlier_better)
    table = fidelity_table(bm.fidelity_items(s, tt, camera_rms_px=0.07, camera_rms_projected_px=0.27))
    rows = table.set_index("item")
    tests = table[table.item.str.contains("more accurate than")]
    assert len(tests) == 6 and tests.mechanism.str.contains("rxpi-li").all()
    expected = "reproduced" if paper_better else ("differs, mechanism shown" if earlier_better else "differs")
    assert (tests.verdict == expected).all()
    camera = rows.loc["camera calibration RMS, Zhang on 30 views (Sect. 3)"]
    assert camera.verdict == "differs, mechanism shown" and camera.ratio == pytest.approx(
        0.07 / 0.26, abs=1e-3
    )
    times = table[table.item.str.startswith("time to acquire")]
    assert len(times) == 2 and (times.verdict == "not reproducible by simulation").all()
    assert (table[table.item.str.contains("Sect. 2.4")].verdict == "set from the paper").all()


def test_reading_states_what_the_tests_say():
    s, tt = _solver_sets_summary(False, True)
    r = bm.reading_table(s, tt)
    r.index = list(dict.fromkeys(s.solver))
    assert "AX=XB in none and than AX=YB in none" in r.loc["paper", "reading"]
    assert "not the better method" in r.loc["paper", "reading"]
    assert "in all and than AX=YB in all" in r.loc["rxpi-li", "reading"]
    assert "conclusion holds" in r.loc["rxpi-li", "reading"]
    assert "p = 0.9 / 0.9" in r.loc["paper", "reading"] and "1.00" not in r.loc["paper", "reading"]


def test_plotting_draws_the_tables():
    s, _ = _summary(True)
    trials = pd.DataFrame(
        [
            {
                "solver": sv,
                "layout": r.layout,
                "method": r.method,
                "trial": k,
                "eq11_px": r.eq11_mean_px + 0.1 * k,
                "X_trans_err_mm": 0.1 + 0.01 * k,
            }
            for sv in ("paper", "ml")
            for r in s.itertuples()
            for k in range(3)
        ]
    )
    times = pd.DataFrame(
        [
            {"layout": "layout 1", "motion": m, "trial": 0, "time_s": v}
            for m, v in (("endoscope", 90.0), ("board", 70.0))
        ]
    )
    pose = pd.DataFrame([{"motion": m, "dt_s": 3.0} for m in ("endoscope", "board")])
    mounting = pd.DataFrame(
        [
            {
                "layout": n,
                "scope_mount_deg": a,
                "method": m,
                "closed_form": f,
                "X_rot_err_mean_deg": 5.0 if (f == "tsai" and a == 180.0) else 0.1,
                "eq11_mean_px": 1.5,
            }
            for n in ("layout 1", "layout 2")
            for a in (0.0, 90.0, 180.0)
            for m, f in bm.MOUNT_SWEEP_FORMS
        ]
    )
    figs = [
        bmplot.plot_fig6a(trials),
        bmplot.plot_solvers(trials),
        bmplot.plot_mounting_sweep(mounting, marks={"run": 172.8, "Rx(180)": 180.0}),
        bmplot.plot_acquisition_times(times, pose, published=(93.0, 141.0)),
        bmplot.plot_corner_comparison(trials, trials.assign(eq11_px=trials.eq11_px * 1.1), solver="ml"),
        bmplot.plot_capture(np.zeros((576, 720), np.uint8), np.zeros((20, 2))),
    ]
    assert all(hasattr(f, "savefig") for f in figs)
    reading = bm.reading_table(*_solver_sets_summary(False, True))
    assert "**the paper's solvers" in bmplot.reading_markdown(reading).data
    with pytest.raises(InputError, match="lacks columns"):
        bmplot.plot_mounting_sweep(mounting.drop(columns="closed_form"))
    with pytest.raises(InputError, match="lacks columns"):
        bmplot.plot_fig6a(trials.drop(columns="eq11_px"))
    with pytest.raises(InputError, match="no rows of solver"):
        bmplot.plot_fig6a(trials, solver="endolab")


def test_contracts(tmp_path):
    with pytest.raises(InputError, match="unknown layouts"):
        bm.Params(layouts=("layout 9",))
    with pytest.raises(InputError, match="corners must be one of"):
        bm.Params(corners="drawn")
    with pytest.raises(InputError, match="unknown solvers"):
        bm.Params(solvers=("tsai",))
    with pytest.raises(InputError, match="dwell_s must exceed one video frame"):
        bm.Params(dwell_s=0.01)
    with pytest.raises(InputError, match="scope_mount_deg must lie in"):
        bm.Params(scope_mount_deg=190.0)
    with pytest.raises(InputError, match="mount_deg must lie in"):
        bm.mount_relabelling(-1.0)
    with pytest.raises(InputError, match="method must be one of"):
        bm.solve_formulation("AX=ZB", "tsai", None)
    with pytest.raises(InputError, match="needs score_mountings' rows"):
        bm.mounting_table(pd.DataFrame({"layout": ["layout 1"]}))
    s, tt = _solver_sets_summary(False, False)
    with pytest.raises(InputError, match="no 'paper' rows"):
        bm.fidelity_items(s[s.solver != "paper"], tt, camera_rms_px=0.1)
    with pytest.raises(InputError, match="solver must be one of"):
        bm.solver_mount_deg(bm.Params(), "tsai")
    with pytest.raises(InputError, match="method must be one of"):
        bm.solve_method("AX=ZB", None, bm.Params())
    lay = bm.build_layout(NOISE_FREE, "layout 1")
    acq = bm.simulate_acquisition(
        NOISE_FREE, lay, _perfect_tracker(), true_camera(), "board", 5, np.random.default_rng(0)
    )
    with pytest.raises(InputError, match="pass camera="):
        bm.solve_method("AX=BYC", acq, NOISE_FREE, "ml")
    with pytest.raises(InputError, match="motion must be"):
        bm.plan_segment(NOISE_FREE, lay, _perfect_tracker(), "tracker", 5, np.random.default_rng(0))
    with pytest.raises(InputError, match="source must be one of"):
        bm.run(bm.Params(n_trials=1), source="replay")
    with pytest.raises(InputError, match="rebuilds the recorded scene from the seed only"):
        bm.record_dataset(bm.Params(n_trials=3), tmp_path / "s")
    with pytest.raises(InputError, match="recorded session was made with other"):
        bm.run(bm.Params(n_trials=1, board_marker_offset_mm=50.0), source="recorded")
    with pytest.raises(InputError, match="mounts_deg must be angles"):
        bm.score_mountings(NOISE_FREE, None, true_camera(), (200.0,))
    with pytest.raises(InputError, match="not an endolab session"):
        bm.load_session(tmp_path)
    with pytest.raises(InputError, match="n_poses must be integers >= 3"):
        bm.poses_table(bm.Params(), (2, 5))
    with pytest.raises(InputError, match="runs its study"):
        bm.distance_table(bm.Params(tremor=False), (2300.0,))
