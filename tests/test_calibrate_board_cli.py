"""``endolab calibrate hand-eye --setup``: paper 001's three set-ups end to end through the command line,
against simulated truth, and their bad inputs.

The world is endolab.sim's: a forward scope (``FORWARD_0``), a board with its own marker
(``T_GRIDMARKER_GRID``), a Polaris Spectra whose spheres jitter by the data sheet's 0.25 mm RMS (the
systematic field switched off, so that the error is the noise the bound models); the moving body visits
views of the board (``views_of_board``) by ``hold_and_move`` and the tracker is sampled while it is held
(``TrackerStream``). The camera's side is PnP on corners projected with pixel noise, or on corners the
real detector finds in rendered images. Each estimate is compared with the truth within a tolerance made
from the noise: the Cramér-Rao bound of the true poses (the tracker's noise measured by repeating the
tracker's own measurement at each pose, the pixel noise as simulated) times a factor for the closed forms'
inefficiency.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from endolab import se3
from endolab.camera import project_points
from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.io.calibration_files import CalibrationRecord, read_calibration, write_calibration
from endolab.io.seqfile import write_ndi_csv
from endolab.sim import endoscopes as E
from endolab.sim import motions as M
from endolab.sim import trackers as tr
from endolab.sim.scene import SimScene
from endolab.sim.streams import TrackerStream
from endolab.solvers import CornerObservations, PoseNoise
from endolab.solvers.bounds import axbyc_bound, hand_eye_bound
from endolab.solvers.pnp import solve_pnp
from tests.helpers.cli import one_error_line
from tests.helpers.frames import tracker_frames
from tests.helpers.layouts import BOARD, T_GRIDMARKER_GRID, T_WORLD_GRID

SCOPE = E.FORWARD_0
CAMERA = SCOPE.camera
SIGMA_PX = 0.3  # corner noise of the pose-file tests (px per coordinate)
# The data sheet's 0.25 mm RMS as random sphere jitter, no systematic field (the bound models no bias).
SPEC = dataclasses.replace(tr.POLARIS_SPECTRA, accuracy_rms_mm=0.0, jitter_rms_mm=0.25)
TOOLS = {"scope": tr.GENERIC_SCOPE_TOOL, "gridmarker": tr.GENERIC_4_MARKER_TOOL}
# The closed forms are not efficient: over 40 simulated acquisitions of 15 views their error reached
# 4.7 x the Cramer-Rao RMS (median 1.3-1.5 x), and a 3-D error beyond 2.5 x its RMS is rare; 6 x leaves
# room for both and is still well below the error of a wrong set-up or a swapped pose file.
BOUND_FACTOR = 6.0


@dataclasses.dataclass
class Acquisition:
    """One simulated calibration: truth, measurements, and the bound of the truth."""

    X: np.ndarray  # T_scope_cam
    Y: np.ndarray  # T_gridmarker_grid
    A: np.ndarray  # true T_tracker_scope (N, 4, 4)
    B: np.ndarray  # true T_tracker_gridmarker
    C: np.ndarray  # true T_cam_grid
    A_meas: np.ndarray
    B_meas: np.ndarray
    C_meas: np.ndarray  # PnP of noisy projected corners
    noise: dict  # PoseNoise per tool, measured from the tracker's own repeated samples

    @property
    def T_tracker_grid(self) -> np.ndarray:
        return self.B[0] @ self.Y


def _scene(setup: str, views: np.ndarray, seed: int):
    """The scene and the hold times: the board (moving-board) or the scope visits ``views`` (T_cam_grid)."""
    X, Y = SCOPE.T_scope_cam, T_GRIDMARKER_GRID
    T_world_cam = M.look_at([0.0, 0.0, 80.0], [0.0, 0.0, 0.0], up_parent=(0.0, 1.0, 0.0))
    if setup == "moving-board":
        board = M.hold_and_move(T_world_cam @ views @ se3.inv(Y), dwell_s=0.5, move_s=0.5)
        scope, t = T_world_cam @ se3.inv(X), board.t_s[::2]
    else:
        board = T_WORLD_GRID @ se3.inv(Y)
        scope = M.hold_and_move(T_WORLD_GRID @ se3.inv(views) @ se3.inv(X), dwell_s=0.5, move_s=0.5)
        t = scope.t_s[::2]
    T_world_tracker = M.tracker_facing([0.0, 0.0, 200.0], [0.0, -0.5, 1.0], SPEC.volume.mid_depth_mm)
    scene = SimScene(SPEC, T_world_tracker=T_world_tracker, rng=np.random.default_rng(seed))
    scene.add_endoscope(SCOPE, scope)
    scene.add_board(board, p_grid=BOARD, T_gridmarker_grid=Y)
    return scene, t


def _measured_noise(scene, tool, T_true: np.ndarray, repeats: int = 200) -> PoseNoise:
    """The tracker's pose noise at each true pose, from ``repeats`` of its own measurements."""
    cov = np.empty((len(T_true), 6, 6))
    for i, T in enumerate(T_true):
        m = scene.tracker.measure(tool, np.repeat(T[None], repeats, axis=0)).T_tracker_tool
        w = se3.log_so3(T[:3, :3].T @ m[:, :3, :3])  # PoseNoise: R_meas = R exp(w), t_meas = t + rho
        cov[i] = np.cov(np.c_[w, m[:, :3, 3] - T[:3, 3]].T)
    return PoseNoise(covariance=cov)


def simulate(setup: str, n: int, seed: int, *, p_grid=BOARD) -> Acquisition:
    """``n`` views of one set-up in which both markers are tracked (of ``2 n`` drawn)."""
    rng = np.random.default_rng(seed)
    scene, t = _scene(setup, M.views_of_board(rng, CAMERA, p_grid, 2 * n), seed)
    X, Y = SCOPE.T_scope_cam, T_GRIDMARKER_GRID
    A, B = scene.true_T("tracker", "scope", t), scene.true_T("tracker", "gridmarker", t)
    stream = TrackerStream(scene)
    meas = {k: np.stack([stream.frame_at(x).tools[k].T_tracker_tool for x in t]) for k in TOOLS}
    tracked = np.isfinite(meas["scope"]).all((1, 2)) & np.isfinite(meas["gridmarker"]).all((1, 2))
    ok = np.flatnonzero(tracked)[:n]
    assert len(ok) == n, f"only {len(ok)} views tracked"
    C = scene.true_T("cam", "grid", t[ok])
    uv = [
        project_points(se3.transform_points(c, p_grid), CAMERA) + rng.normal(0, SIGMA_PX, (len(p_grid), 2))
        for c in C
    ]
    C_meas = np.stack([solve_pnp(p_grid, u, CAMERA).T_cam_grid for u in uv])
    noise = {k: _measured_noise(scene, TOOLS[k], T) for k, T in (("scope", A[ok]), ("gridmarker", B[ok]))}
    return Acquisition(X, Y, A[ok], B[ok], C, meas["scope"][ok], meas["gridmarker"][ok], C_meas, noise)


def bound(setup: str, acq: Acquisition, corners: CornerObservations):
    """The Cramér-Rao bound of the truth: X and the set-up's Y."""
    if setup == "moving-board":
        return axbyc_bound(
            acq.A,
            acq.B,
            acq.X,
            acq.Y,
            tracker_noise=acq.noise["scope"],
            gridmarker_noise=acq.noise["gridmarker"],
            corners=corners,
        )
    return hand_eye_bound(acq.A, acq.X, acq.T_tracker_grid, tracker_noise=acq.noise["scope"], corners=corners)


# ---- pose files --------------------------------------------------------------------------------------


def write_folder(folder, T: np.ndarray):
    """One 4x4 text file per pose, named by index."""
    folder.mkdir()
    for i, Ti in enumerate(T):
        np.savetxt(folder / f"{i}.txt", Ti)
    return folder


def write_csv(path, poses: dict):
    """An NDI-style CSV, one row per view holding every tool of ``poses`` (name -> (N, 4, 4))."""
    return write_ndi_csv(path, tracker_frames(poses))


def _within_bound(T, T_true, rot_rmse_deg, trans_rmse_mm, what):
    rot, trans = float(se3.rot_err_deg(T, T_true)), float(se3.trans_err_mm(T, T_true))
    assert rot < BOUND_FACTOR * rot_rmse_deg, f"{what}: {rot:.3f} deg, bound {rot_rmse_deg:.3f} deg"
    assert trans < BOUND_FACTOR * trans_rmse_mm, f"{what}: {trans:.3f} mm, bound {trans_rmse_mm:.3f} mm"


# Each set-up from another kind of pose file: moving-scope from a CSV and a folder, tracked-board from
# three folders, moving-board from one CSV holding both tools. moving-scope uses Kronecker: Tsai's
# tan(theta / 2) parametrisation is singular for this scope's 180 deg T_scope_cam (its marker faces back).
CASES = {
    "moving-scope": (11, ["--method", "kronecker"]),
    "tracked-board": (12, []),
    "moving-board": (13, []),
}


@pytest.mark.parametrize("setup", list(CASES))
def test_each_setup_recovers_the_simulated_truth_from_pose_files(setup, tmp_path, capsys):
    seed, extra = CASES[setup]
    acq = simulate(setup, 15, seed)
    camera = write_folder(tmp_path / "T_cam_grid", acq.C_meas)
    if setup == "moving-scope":
        poses = ["--scope-poses", str(write_csv(tmp_path / "scope.csv", {"scope": acq.A_meas}))]
    elif setup == "tracked-board":
        poses = ["--scope-poses", str(write_folder(tmp_path / "scope", acq.A_meas))]
        poses += ["--board-poses", str(write_folder(tmp_path / "board", acq.B_meas))]
    else:
        both = str(write_csv(tmp_path / "poses.csv", {"scope": acq.A_meas, "board": acq.B_meas}))
        poses = ["--scope-poses", both, "--tool", "scope", "--board-poses", both, "--board-tool", "board"]
    out, report = tmp_path / "he.json", tmp_path / "he.html"
    argv = ["calibrate", "hand-eye", "--setup", setup, *poses, "--camera-poses", str(camera), *extra]
    assert main([*argv, "--out", str(out), "--report", str(report), "--quiet"]) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert f"set-up: {setup}" in printed and "Cramer-Rao bound" in printed
    rec = read_calibration(out)
    b = bound(
        setup, acq, CornerObservations(BOARD, [np.zeros((len(BOARD), 2))] * len(acq.C), CAMERA, SIGMA_PX)
    )
    _within_bound(rec.transforms["T_scope_cam"], acq.X, b.X_rot_rmse_deg, b.X_trans_rmse_mm, "T_scope_cam")
    y_name, Y_true = (
        ("T_gridmarker_grid", acq.Y) if setup == "moving-board" else ("T_tracker_grid", acq.T_tracker_grid)
    )
    _within_bound(rec.transforms[y_name], Y_true, b.Y_rot_rmse_deg, b.Y_trans_rmse_mm, y_name)
    expected = {
        "moving-scope": {"T_scope_cam", "T_tracker_grid"},
        "tracked-board": {"T_scope_cam", "T_tracker_grid", "T_gridmarker_grid"},
        "moving-board": {"T_scope_cam", "T_gridmarker_grid"},
    }[setup]
    assert set(rec.transforms) == expected
    if setup == "tracked-board":  # through the still board's mean pose: its jitter adds < 1 mm here
        assert (
            se3.trans_err_mm(rec.transforms["T_gridmarker_grid"], acq.Y)
            < BOUND_FACTOR * b.Y_trans_rmse_mm + 1.0
        )
    prov = rec.provenance
    assert prov["setup"] == setup and prov["n_views"] == 15 and len(prov["solvers"]) == 1
    assert ("still_motion_mm_deg" in prov) == (setup != "moving-scope")
    page = report.read_text()
    assert "residual (mm)" in page and "Cramer-Rao" in page and (tmp_path / "he.png").exists()


def test_moving_board_from_rendered_images_through_the_detector(tmp_path, capsys):
    """Paper 001's set-up from the images the still scope took of the moving board, detected and posed."""
    from endolab.patterns import CharucoBoard
    from endolab.sim.render import render_pattern

    pattern = CharucoBoard(7, 5, 6.0, 4.5, "DICT_4X4_50")
    acq = simulate("moving-board", 10, 21, p_grid=pattern.points_grid)
    views = tmp_path / "views"
    views.mkdir()
    for i, C in enumerate(acq.C):
        cv2.imwrite(str(views / f"view{i}.png"), render_pattern(pattern, CAMERA, C))
    both = str(write_csv(tmp_path / "poses.csv", {"scope": acq.A_meas, "board": acq.B_meas}))
    camera = tmp_path / "camera.json"
    write_calibration(CalibrationRecord(K=CAMERA.K, dist=CAMERA.dist, image_size=CAMERA.image_size), camera)
    out = tmp_path / "he.json"
    argv = ["calibrate", "hand-eye", "--setup", "moving-board", "--scope-poses", both, "--tool", "scope"]
    argv += ["--board-poses", both, "--board-tool", "board", "--images", str(views), "--camera", str(camera)]
    argv += ["--charuco", "7x5", "--square-mm", "6", "--marker-mm", "4.5", "--dictionary", "DICT_4X4_50"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    rec = read_calibration(out)
    prov = rec.provenance
    assert prov["setup"] == "moving-board" and prov["n_views"] == 10 and not prov["views_rejected"]
    # the detector's noise per coordinate from its PnP residuals: K rms^2 = (2 K - 6) sigma^2 per view
    k = len(pattern.points_grid)
    sigma_px = float(np.sqrt(np.mean(np.square(prov["pnp_rms_px"])) * k / (2 * k - 6)))
    uv = [np.zeros((k, 2))] * len(acq.C)
    b = bound("moving-board", acq, CornerObservations(pattern.points_grid, uv, CAMERA, sigma_px))
    _within_bound(rec.transforms["T_scope_cam"], acq.X, b.X_rot_rmse_deg, b.X_trans_rmse_mm, "T_scope_cam")
    _within_bound(rec.transforms["T_gridmarker_grid"], acq.Y, b.Y_rot_rmse_deg, b.Y_trans_rmse_mm, "Y")


# ---- bad inputs ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Pose folders of a moving scope before a still tracked board (``scope``, ``board``, ``camera``) and
    of a moving board before a still scope (``moving_*``), and the poses of the first two."""
    root = tmp_path_factory.mktemp("files")
    out = {}
    for prefix, setup, seed in (("", "tracked-board", 31), ("moving_", "moving-board", 32)):
        acq = simulate(setup, 8, seed)
        for name, T in (("scope", acq.A_meas), ("board", acq.B_meas), ("camera", acq.C_meas)):
            out[prefix + name] = write_folder(root / (prefix + name), T)
            out[prefix + name + "_T"] = T
    return out


def _run(tmp_path, files, setup, *more, prefix="", board=True) -> int:
    """``calibrate hand-eye --setup SETUP`` on the folders of ``files`` (``board``: with --board-poses)."""
    argv = ["--setup", setup, "--scope-poses", str(files[prefix + "scope"])]
    argv += ["--camera-poses", str(files[prefix + "camera"])]
    argv += ["--board-poses", str(files[prefix + "board"])] if board else []
    return main(["calibrate", "hand-eye", *argv, *more, "--out", str(tmp_path / "he.json"), "--quiet"])


def test_board_setups_without_board_poses_or_with_the_wrong_method(files, tmp_path, capsys):
    for setup in ("tracked-board", "moving-board"):
        assert _run(tmp_path, files, setup, board=False) == EXIT["input"]
        one_error_line(capsys, f"--setup {setup}", "needs the board marker's poses: --board-poses PATH")
    assert _run(tmp_path, files, "moving-scope") == EXIT["input"]
    one_error_line(capsys, "--setup is moving-scope", "--setup tracked-board")
    assert _run(tmp_path, files, "moving-board", "--method", "tsai") == EXIT["input"]
    one_error_line(
        capsys, "--method tsai is not a moving-board (AX = BYC) method", "rotation-first, paper001"
    )
    assert not (tmp_path / "he.json").exists()


def test_different_counts_are_one_line(files, tmp_path, capsys):
    short = dict(files, board=write_folder(tmp_path / "board", files["board_T"][:-1]))
    assert _run(tmp_path, short, "tracked-board") == EXIT["input"]
    one_error_line(capsys, "8 scope poses, 8 camera poses but 7 board poses", "pairs them by order")


def _largest_move_mm(T: np.ndarray) -> float:
    """Independently of the library: the marker origin's largest distance from its mean (mm)."""
    t = T[:, :3, 3]
    return float(np.linalg.norm(t - t.mean(0), axis=1).max())


def test_a_still_body_that_moved_says_by_how_much(files, tmp_path, capsys):
    # the moving scope's files given as moving-board: the "still" scope moved
    assert _run(tmp_path, files, "moving-board") == EXIT["input"]
    line = one_error_line(capsys, "the scope marker moved by up to", "--setup moving-scope or tracked-board")
    moved = _largest_move_mm(files["scope_T"])
    assert f"{moved:.2f} mm" in line and moved > 20.0
    # the moving board's files given as tracked-board: the "still" board moved
    assert _run(tmp_path, files, "tracked-board", prefix="moving_") == EXIT["input"]
    line = one_error_line(capsys, "the board marker moved by up to", "use --setup moving-board")
    assert f"{_largest_move_mm(files['moving_board_T']):.2f} mm" in line
    # past the check (a generous tolerance), AX = YB on a still scope is what the solver then refuses
    loose = ("--still-tol-mm", "1000", "--still-tol-deg", "180")
    assert _run(tmp_path, files, "tracked-board", *loose, prefix="moving_") == EXIT["input"]
    one_error_line(capsys, "T_tracker_scope: the poses differ by translations only")


def test_rotations_about_one_axis_are_degenerate(tmp_path, capsys):
    """A board turned about its normal only in front of the still scope: D = inv(B) A turns about one axis."""
    X, Y = SCOPE.T_scope_cam, T_GRIDMARKER_GRID
    A = np.repeat(se3.from_R_t(np.eye(3), [0.0, 0.0, -1000.0])[None], 6, axis=0)
    C0 = se3.from_R_t(np.eye(3), [-20.0, -15.0, 80.0])  # the board facing the camera
    turns = se3.exp_so3(np.radians(np.arange(6) * 25.0)[:, None] * [0.0, 0.0, 1.0])
    C = C0 @ se3.from_R_t(turns, np.zeros((6, 3)))
    poses = {"scope": A, "board": A @ X @ C @ se3.inv(Y), "camera": C}
    folders = {k: write_folder(tmp_path / k, T) for k, T in poses.items()}
    assert _run(tmp_path, folders, "moving-board") == EXIT["input"]
    one_error_line(capsys, "all rotations are about one axis", "rotate the board relative to the endoscope")
    assert not (tmp_path / "he.json").exists()


def test_a_csv_of_several_tools_asks_for_the_board_tool(files, tmp_path, capsys):
    T = files["scope_T"]
    both = str(write_csv(tmp_path / "poses.csv", {"scope": T, "ref": T, "board": T}))
    csv = dict(files, scope=f"{both}", board=both)
    assert _run(tmp_path, csv, "tracked-board", "--tool", "scope") == EXIT["input"]
    one_error_line(capsys, "holds 3 tools (scope, ref, board); pick one with --board-tool NAME")
    assert _run(tmp_path, csv, "tracked-board", "--tool", "scope", "--board-tool", "plate") == EXIT["input"]
    one_error_line(capsys, "no tool 'plate'", "check --board-tool")


@pytest.mark.parametrize("setup", ["tracked-board", "moving-board"])
def test_a_corrupted_view_is_flagged_as_the_outlier(setup):
    """One camera pose turned by 3 deg (a glitch): the report flags that view and no other."""
    from endolab.acquire.calibrate_handeye import calibrate_hand_eye_poses
    from endolab.io.calibration_inputs import ToolPoses

    acq = simulate(setup, 12, 41)
    C = acq.C_meas.copy()
    C[5] = C[5] @ se3.from_R_t(se3.exp_so3(np.radians([3.0, 0.0, 0.0])), np.zeros(3))

    def poses(T, name):
        return ToolPoses(T, np.arange(len(T), dtype=float), name, (name,), "test")

    run = calibrate_hand_eye_poses(
        poses(acq.A_meas, "scope"), poses(C, "camera"), board=poses(acq.B_meas, "board"), setup=setup
    )
    rep = run.report
    assert np.flatnonzero(rep.outliers).tolist() == [5] and rep.rows[5][-1] == "outlier"
    rot_deg = [float(r[2]) for r in rep.rows]  # its consistency residual in rotation is the largest
    assert np.argmax(rot_deg) == 5 and run.record.provenance["n_outliers"] == 1
    assert len(rep.coverage_points) == 12 and rep.columns == (
        "view",
        "residual (mm)",
        "residual (deg)",
        "flag",
    )
