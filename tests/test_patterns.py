"""Calibration patterns: geometry, printables, exact rendering, and detection that never mislabels.

Ground truth comes from rendering each pattern through a known camera (endolab.sim.render) and
projecting its points with endolab.camera; detection must reproduce the projections and ids.
"""

from __future__ import annotations

import re
import struct
import zlib

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from endolab import se3
from endolab.camera import CameraModel, project_grid
from endolab.errors import DetectionError, InputError
from endolab.io.printable import save_printable
from endolab.patterns import (
    CharucoBoard,
    Chessboard,
    Detection,
    DotGrid,
    FovCircle,
    SingleDot,
    check_chessboard_labelling,
    detect_pattern,
    fit_fov_circle,
)
from endolab.sim.render import render_pattern, render_plane

K = np.array([[950.0, 0.0, 640.3], [0.0, 950.0, 360.7], [0.0, 0.0, 1.0]])
PINHOLE = CameraModel(K, np.zeros(0), (1280, 720))
RADTAN = CameraModel(K, np.array([-0.25, 0.08, 4e-4, -3e-4, 0.0]), (1280, 720))
FOV = ((652.0, 371.0), 560.0)  # the scope's circular field of view, px


def pose_looking_at(pattern, angles_deg, distance_mm, offset_mm=(0.0, 0.0)) -> np.ndarray:
    """``T_cam_grid`` of a camera ``distance_mm`` in front of the pattern's centre (+ offset),
    rotated by ``angles_deg`` (rotation vector, deg)."""
    p = pattern.points_grid
    centre = (p.max(axis=0) + p.min(axis=0)) / 2 + np.array([offset_mm[0], offset_mm[1], 0.0])
    R = se3.exp_so3(np.radians(angles_deg))
    return se3.from_R_t(R, -R @ centre + np.array([0.0, 0.0, distance_mm]))


def truth_px(pattern, T, camera):
    return project_grid(pattern.points_grid, T, camera, behind="nan", outside="nan")


def pnp(det: Detection, camera: CameraModel) -> np.ndarray:
    dist = camera.dist if camera.dist.size else None
    ok, rvec, tvec = cv2.solvePnP(
        det.object_points, det.image_points, camera.K, dist, flags=cv2.SOLVEPNP_ITERATIVE
    )
    assert ok
    rvec, tvec = cv2.solvePnPRefineLM(det.object_points, det.image_points, camera.K, dist, rvec, tvec)
    return se3.from_rvec_tvec(rvec, tvec)


def lattice_map(det: Detection, truth: np.ndarray, n_cols: int):
    """Integer map true_label = R @ detected_label + t fitted over all points, with the largest label
    misfit and the largest pixel distance to the nearest projected true corner."""
    ok = np.isfinite(truth).all(axis=1)
    dist, nearest = cKDTree(truth[ok]).query(det.image_points)
    true_id = np.flatnonzero(ok)[nearest]
    true_lab = np.column_stack([true_id % n_cols, true_id // n_cols])
    A = np.column_stack([det.grid_indices, np.ones(len(true_lab))])
    M = np.linalg.lstsq(A, true_lab, rcond=None)[0]
    misfit = np.abs(A @ M - true_lab).max()
    return np.rint(M[:2].T).astype(int), misfit, dist.max()


# --------------------------------------------------------------------------------------------------
# geometry, ids, sizes


def test_chessboard_points_ids_size():
    b = Chessboard(9, 6, 5.0)
    assert b.points_grid.shape == (54, 3) and b.ids.tolist() == list(range(54))
    np.testing.assert_allclose(b.points_grid[0], [5, 5, 0])
    np.testing.assert_allclose(b.points_grid[10], [10, 10, 0])  # id = r * inner_cols + c: (1, 1)
    np.testing.assert_allclose(b.points_grid[-1], [45, 30, 0])
    assert b.size_mm == (60.0, 45.0)  # 10 x 7 squares plus a 5 mm (one-square) margin
    assert Chessboard(9, 6, 5.0, margin_mm=2).size_mm == (54.0, 39.0)
    assert not b.points_grid.flags.writeable


def test_charuco_geometry_matches_opencv():
    b = CharucoBoard(7, 5, 10.0, 7.5)
    cv_board = cv2.aruco.CharucoBoard(
        (7, 5), 10.0, 7.5, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_1000)
    )
    np.testing.assert_allclose(
        b.points_grid, np.asarray(cv_board.getChessboardCorners(), dtype=float), atol=1e-5
    )
    assert b.n_points == 24 and len(b.marker_squares) == 17
    assert b.size_mm == (90.0, 70.0)
    plate = CharucoBoard.endoscope_plate()
    assert (plate.squares_x, plate.squares_y, plate.square_mm, plate.marker_mm) == (31, 31, 4.0, 3.0)
    assert plate.n_points == 900 and plate.squares_y % 2 == 1  # odd rows: legacy and new layouts agree


def test_charuco_render_equals_opencv_generate_image():
    b = CharucoBoard(6, 5, 10.0, 6.0, margin_mm=0.0)  # 10 px modules at 10 px/mm: integer geometry
    ref = cv2.aruco.CharucoBoard(
        (6, 5), 10.0, 6.0, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_1000)
    )
    np.testing.assert_array_equal(b.render(10.0), ref.generateImage((600, 500), marginSize=0, borderBits=1))


def test_dotgrid_points_follow_opencv_convention():
    sym = DotGrid(5, 4, 6.0, 3.0)
    np.testing.assert_allclose(sym.points_grid[[0, 1, 5]], [[0, 0, 0], [6, 0, 0], [0, 6, 0]])
    asym = DotGrid(4, 11, 5.0, 3.0, asymmetric=True)  # OpenCV sample: ((2 j + i % 2) s, i s)
    np.testing.assert_allclose(asym.points_grid[[0, 1, 4, 5]], [[0, 0, 0], [10, 0, 0], [5, 5, 0], [15, 5, 0]])
    assert asym.size_mm == (35.0 + 3.0 + 10.0, 50.0 + 3.0 + 10.0)
    assert SingleDot(1.0).points_grid.tolist() == [[0.0, 0.0, 0.0]] and SingleDot(1.0).size_mm == (11.0, 11.0)


def test_render_is_pixel_area_exact():
    # 0.1 px/mm: one pixel covers 10 x 10 mm: a 2.5 mm margin strip plus 7.5 mm of the black corner square
    img = Chessboard(4, 3, 10.0, margin_mm=2.5).render(0.1)
    assert img[0, 0] == round(255 * (1 - 0.75 * 0.75))
    dots = DotGrid(3, 3, 10.0, 4.0, margin_mm=5.0).render(20.0)
    black_area_mm2 = (255.0 - dots.astype(float)).sum() / 255.0 / 20.0**2
    assert black_area_mm2 == pytest.approx(9 * np.pi * 2.0**2, rel=2e-3)


def test_texture_map_puts_the_grid_where_it_says():
    b = Chessboard(5, 4, 4.0)
    ppm = 7.3
    tex, T_texture_grid = b.texture(ppm)
    to_tex = lambda x, y: (T_texture_grid @ [x, y, 1.0])[:2]  # noqa: E731
    # the black top-left square spans grid x, y in [0, 4] mm; its blackness centroid must map to (2, 2) mm
    u0, v0 = to_tex(-3.0, 1.0)
    u1, v1 = to_tex(6.0, 3.0)  # rows inside square row 0, columns from the margin to mid square 1
    rows = np.arange(int(np.ceil(v0)), int(np.floor(v1)) + 1)
    cols = np.arange(int(np.ceil(u0)), int(np.floor(u1)) + 1)
    black = 255.0 - tex[np.ix_(rows, cols)].astype(float)
    u_centroid = (black.sum(axis=0) * cols).sum() / black.sum()
    assert u_centroid == pytest.approx(to_tex(2.0, 2.0)[0], abs=0.01)
    assert black.sum(axis=1).mean() / 255.0 == pytest.approx(4.0 * ppm, abs=0.02)  # width of the square, px


# --------------------------------------------------------------------------------------------------
# printable files


def _png_dpi(data: bytes) -> float:
    i = data.index(b"pHYs")
    ppm_x, ppm_y, unit = struct.unpack(">IIB", data[i + 4 : i + 13])
    assert unit == 1 and ppm_x == ppm_y
    assert struct.unpack(">I", data[i + 13 : i + 17])[0] == zlib.crc32(data[i : i + 13])
    return ppm_x * 0.0254


def test_printable_png_has_true_size_and_dpi(tmp_path):
    b = CharucoBoard(5, 4, 8.0, 6.0)
    path = save_printable(b, tmp_path / "board.png", dpi=300)
    data = path.read_bytes()
    assert data == b.printable_bytes("png", dpi=300)  # the core encodes, endolab.io writes
    assert abs(_png_dpi(data) - 300) < 0.01
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    w_px, h_px = int(np.ceil(b.size_mm[0] * 300 / 25.4)), int(np.ceil(b.size_mm[1] * 300 / 25.4))
    strip_mm = b.printable_size_mm[1] - b.size_mm[1]
    assert strip_mm >= 12.0 and b.printable_size_mm[0] == b.size_mm[0]
    assert img.shape == (h_px + int(round(strip_mm * 300 / 25.4)), w_px)
    np.testing.assert_array_equal(img[:h_px], b.render(300 / 25.4))  # the pattern itself is untouched
    bar_row = img[h_px + int(round(3.5 * 300 / 25.4))] == 0  # through the middle of the scale bar
    start = int(np.argmax(bar_row))
    run = int(np.argmin(bar_row[start:]))
    assert start == round(3.0 * 300 / 25.4) and abs(run - 10.0 * 300 / 25.4) <= 1  # the 10 mm scale bar


def test_printable_pdf_page_is_true_size(tmp_path):
    b = Chessboard(7, 5, 6.0)
    data = save_printable(b, tmp_path / "board.pdf", dpi=200).read_bytes()
    assert data == b.printable_bytes("pdf", dpi=200)
    assert data.startswith(b"%PDF-")
    box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]+)\]", data).group(1).split()]
    w_mm, h_mm = (v * 25.4 / 72 for v in box[2:])
    assert w_mm == pytest.approx(b.size_mm[0], abs=1e-3) and w_mm == pytest.approx(48 + 12, abs=1e-3)
    assert h_mm == pytest.approx(b.printable_size_mm[1], abs=1e-3)  # pattern + caption strip
    assert b.printable_size_mm[1] >= b.size_mm[1] + 12.0
    assert rb"Chessboard\(inner_cols=7," in data and b"square_mm=6.0" in data and b"(10 mm)" in data


# --------------------------------------------------------------------------------------------------
# renderer


def test_render_plane_geometry_is_unbiased():
    b = Chessboard(15, 11, 4.0)
    T = pose_looking_at(b, (25, -10, 12), 110.0)
    img = render_pattern(b, RADTAN, T)
    truth = truth_px(b, T, RADTAN)
    found = cv2.cornerSubPix(
        img,
        np.ascontiguousarray(truth, dtype=np.float32).reshape(-1, 1, 2),
        (6, 6),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4),
    ).reshape(-1, 2)
    err = found - truth
    assert np.abs(err.mean(axis=0)).max() < 0.01  # no systematic shift (pixel-centre convention)
    assert np.sqrt((err**2).sum(axis=1).mean()) < 0.06  # cornerSubPix's own error on 8-bit edges
    exact = render_pattern(b, RADTAN, T, map_step_px=1)
    assert np.abs(exact.astype(int) - img.astype(int)).max() <= 2  # interpolated rays are as good


def test_render_plane_options_and_contracts():
    b = SingleDot(2.0)
    tex, T_tex = b.texture(10.0)
    T = pose_looking_at(b, (0, 0, 0), 60.0)
    img = render_plane(
        tex, 10.0, PINHOLE, T, T_texture_grid=T_tex, background=200, fov_circle=((640, 360), 300)
    )
    assert img.shape == (720, 1280) and img[0, 0] == 0 and img[360, 100 + 300] == 200 and img[360, 640] < 20
    assert render_plane(tex, 10.0, PINHOLE, T, fov_circle=((640, 360), 300), border_value=30)[0, 0] == 30
    with pytest.raises(InputError, match="rng"):
        render_plane(tex, 10.0, PINHOLE, T, noise_sigma_dn=2.0)
    with pytest.raises(InputError, match="texture_img"):
        render_plane(tex.astype(float), 10.0, PINHOLE, T)
    with pytest.raises(InputError, match="camera"):
        render_plane(tex, 10.0, "not a camera", T)
    with pytest.raises(InputError, match="T_cam_grid"):
        render_plane(tex, 10.0, PINHOLE, np.ones((4, 4)))
    noisy = render_plane(
        tex, 10.0, PINHOLE, T, T_texture_grid=T_tex, noise_sigma_dn=3.0, rng=np.random.default_rng(7)
    )
    again = render_plane(
        tex, 10.0, PINHOLE, T, T_texture_grid=T_tex, noise_sigma_dn=3.0, rng=np.random.default_rng(7)
    )
    np.testing.assert_array_equal(noisy, again)


# --------------------------------------------------------------------------------------------------
# render -> detect -> solvePnP


SAMPLING = pytest.mark.parametrize("sampling", [3, "trilinear"], ids=["ss3", "trilinear"])
"""The renderer's default (3 x 3 sub-samples) and its trilinear mip-mapped path, which must meet the
same precision (``endolab.sim.render``, "Mip-mapped sampling")."""


@SAMPLING
@pytest.mark.parametrize("camera", [PINHOLE, RADTAN], ids=["pinhole", "radtan"])
def test_chessboard_full_view_recovers_pose(camera, sampling):
    b = Chessboard(9, 6, 5.0)  # 9 + 6 odd: a full view fixes the board's orientation, ids are absolute
    T = pose_looking_at(b, (25, -15, 30), 120.0)
    det = b.detect(render_pattern(b, camera, T, supersample=sampling))
    assert det.n_corners == 54 and det.absolute_ids and det.coverage == 1.0
    np.testing.assert_array_equal(det.object_points, b.points_grid[det.ids])
    assert np.abs(det.image_points - truth_px(b, T, camera)[det.ids]).max() < 0.2
    T_est = pnp(det, camera)
    # 0.025 deg: the default detector (the saddle-point graph) and seed="saddle" localise these corners
    # alike (0.051 px RMS on the trilinear pinhole view, 0.0201 against 0.0199 deg; over 32 random
    # views 0.0178 against 0.0177 deg mean)
    assert se3.trans_err_mm(T_est, T) < 0.05 and se3.rot_err_deg(T_est, T) < 0.025


def test_chessboard_with_large_squares_is_found_whole():
    """Paper 001's recorded view (a close 5 x 4 board, squares of about 87 px at 720 x 576, vignetted):
    the saddle seed fails at the working scale 0.5 and is found an octave down; its growth stops one
    column short, so "auto" also runs SB and keeps SB's whole, absolutely labelled board (the corners
    the session recorded, which came from SB)."""
    from endolab.experiments.board_motion import example_capture

    b = Chessboard(5, 4, 15.0)
    img, recorded = example_capture()
    saddle = b.detect(img, seed="saddle")
    assert saddle.diagnostics["saddle_scale"] == 0.25 and saddle.n_corners >= 9
    det = b.detect(img)
    assert det.n_corners == 20 and det.absolute_ids
    assert np.abs(det.image_points - recorded[det.ids]).max() < 0.01


@SAMPLING
@pytest.mark.parametrize("camera", [PINHOLE, RADTAN], ids=["pinhole", "radtan"])
def test_charuco_recovers_pose(camera, sampling):
    b = CharucoBoard.endoscope_plate()
    T = pose_looking_at(b, (30, 10, 20), 150.0)
    det = b.detect(render_pattern(b, camera, T, supersample=sampling))
    assert det.absolute_ids and det.n_corners > 300
    assert np.abs(det.image_points - truth_px(b, T, camera)[det.ids]).max() < 0.5
    T_est = pnp(det, camera)
    assert se3.trans_err_mm(T_est, T) < 0.05 and se3.rot_err_deg(T_est, T) < 0.02


# --------------------------------------------------------------------------------------------------
# partial views, roll, field of view


@pytest.fixture(scope="module")
def scope_charuco():
    b = CharucoBoard.endoscope_plate()
    T = pose_looking_at(b, (20, 25, 180), 80.0, offset_mm=(15.0, -10.0))  # rolled 180 deg
    img = render_pattern(b, RADTAN, T, fov_circle=FOV, blur_sigma_px=0.8, background=90)  # grey table
    return b, T, img


def test_charuco_partial_view_after_180_deg_roll_has_correct_ids(scope_charuco):
    b, T, img = scope_charuco
    occluded = img.copy()
    occluded[:, 640:] = 0  # hide half the board
    det = b.detect(occluded)
    truth = truth_px(b, T, RADTAN)
    assert det.absolute_ids and det.n_corners > 80
    assert det.image_points[:, 0].max() < 640
    assert np.abs(det.image_points - truth[det.ids]).max() < 0.5  # every id is the right corner
    full = b.detect(img, fov_mask=FovCircle(*FOV))
    assert full.n_corners > det.n_corners
    assert np.abs(full.image_points - truth[full.ids]).max() < 0.5


def test_charuco_marker_interpolation_path_agrees(scope_charuco):
    b, T, img = scope_charuco
    ocv = b.detect(img, use_opencv_interpolation=False)  # the OpenCV < 4.11 path, exercised here
    assert np.abs(ocv.image_points - truth_px(b, T, RADTAN)[ocv.ids]).max() < 0.5
    assert ocv.diagnostics["method"].startswith("ArucoDetector")


def test_fit_fov_circle_and_mask(scope_charuco):
    b, T, img = scope_charuco
    fov = fit_fov_circle(img)
    assert np.hypot(fov.center_px[0] - FOV[0][0], fov.center_px[1] - FOV[0][1]) < 2.0
    assert abs(fov.radius_px - FOV[1]) < 2.0
    det = b.detect(img, fov_mask=fov)
    r = np.hypot(det.image_points[:, 0] - fov.center_px[0], det.image_points[:, 1] - fov.center_px[1])
    assert r.max() < fov.radius_px
    with pytest.raises(DetectionError, match="field of view|rim"):
        fit_fov_circle(render_pattern(b, PINHOLE, pose_looking_at(b, (0, 0, 0), 60.0)))


@pytest.fixture(scope="module")
def scope_chessboard():
    b = Chessboard(39, 39, 3.2)  # the feasibility study's 40 x 40 board of 3.2 mm squares
    T = pose_looking_at(b, (10, 50, -60), 80.0, offset_mm=(-30.0, 0.0))
    img = render_pattern(
        b, RADTAN, T, fov_circle=FOV, blur_sigma_px=0.8, noise_sigma_dn=2.0, rng=np.random.default_rng(3)
    )
    return b, T, img


@pytest.mark.parametrize("seed", ["auto", "sb", "saddle"])
def test_partial_chessboard_labels_are_the_truth_up_to_a_lattice_symmetry(scope_chessboard, seed):
    b, T, img = scope_chessboard
    det = b.detect(img, seed=seed)
    assert not det.absolute_ids and det.n_corners > 300
    R, misfit, dist = lattice_map(det, truth_px(b, T, RADTAN), b.inner_cols)
    assert misfit < 1e-9  # one integer map for all points ...
    assert round(np.linalg.det(R)) == 1 and np.all(np.abs(R) <= 1)  # ... a rotation by k x 90 deg
    assert dist < 0.5
    # object points are the true ones moved by that symmetry: solvePnP still sees a rigid board
    ok, rvec, tvec = cv2.solvePnP(det.object_points, det.image_points, RADTAN.K, RADTAN.dist)
    proj, _ = cv2.projectPoints(det.object_points, rvec, tvec, RADTAN.K, RADTAN.dist)
    assert np.sqrt(((proj.reshape(-1, 2) - det.image_points) ** 2).sum(axis=1).mean()) < 0.15


def test_sb_sub_lattice_labelling_is_repaired():
    """On this view OpenCV 4.8 and 5.1 SB (LARGER | EXHAUSTIVE, half resolution) return a sub-lattice (every
    cell striped); the lattice check rejects it and the repaired, grown grid is the truth (whatever SB
    does on other OpenCV versions). SB runs on one OpenCV thread here: under load its parallel search
    once returned another grid (125 corners, no repairable basis), so its result is not a function of the
    image alone when threads race."""
    b = Chessboard(39, 39, 3.2)
    T = pose_looking_at(b, (30, 10, 20), 80.0)
    img = render_pattern(
        b, RADTAN, T, fov_circle=FOV, blur_sigma_px=0.8, noise_sigma_dn=2.0, rng=np.random.default_rng(3)
    )
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        det = b.detect(img, seed="sb")
    finally:
        cv2.setNumThreads(threads)
    _, misfit, dist = lattice_map(det, truth_px(b, T, RADTAN), b.inner_cols)
    assert misfit < 1e-9 and dist < 0.5
    if cv2.__version__.startswith(("4.8", "5.1")):  # both mislabel this view (checked)
        assert det.diagnostics["sb_labelling"].startswith("failed the lattice check")
    graph = b.detect(img)  # the default detector labels the same view without SB
    _, misfit, dist = lattice_map(graph, truth_px(b, T, RADTAN), b.inner_cols)
    assert misfit < 1e-9 and dist < 0.5 and graph.n_corners > 0.95 * det.n_corners


def test_lattice_check_rejects_skipped_rows_and_knight_steps(scope_chessboard):
    b, T, img = scope_chessboard
    truth = truth_px(b, T, RADTAN)
    lab = np.column_stack([b.ids % b.inner_cols, b.ids // b.inner_cols])
    inside = np.isfinite(truth).all(axis=1) & (np.hypot(truth[:, 0] - 652, truth[:, 1] - 371) < 300)
    pts, lab = truth[inside], lab[inside]
    good = check_chessboard_labelling(img, pts, lab)
    assert good.ok and good.n_cells > 100, good.reason
    even = lab[:, 1] % 2 == 0  # every second row, labelled as consecutive rows: a perfect projective grid
    skipped = check_chessboard_labelling(img, pts[even], np.column_stack([lab[even, 0], lab[even, 1] // 2]))
    assert not skipped.ok and skipped.n_bad_cells == skipped.n_cells  # every 1 x 2-square "cell" is striped
    knight = np.column_stack([lab[even, 0] - lab[even, 1] // 2, lab[even, 1] // 2])  # basis (1, 0), (1, 2)
    sheared = check_chessboard_labelling(img, pts[even], knight)
    assert not sheared.ok and sheared.n_bad_cells > 0.9 * sheared.n_cells


# --------------------------------------------------------------------------------------------------
# refusals


BLANK = np.full((720, 1280), 128, np.uint8)
NOISE = np.random.default_rng(11).integers(0, 256, (720, 1280)).astype(np.uint8)


@pytest.mark.parametrize(
    "pattern",
    [
        Chessboard(9, 6, 5.0),
        CharucoBoard.endoscope_plate(),
        DotGrid(4, 11, 5.0, 3.0, asymmetric=True),
        SingleDot(1.0),
    ],
    ids=["chessboard", "charuco", "dotgrid", "dot"],
)
@pytest.mark.parametrize("image", [BLANK, NOISE], ids=["blank", "noise"])
def test_detection_error_on_images_without_the_pattern(pattern, image):
    with pytest.raises(DetectionError):
        pattern.detect(image)


@pytest.mark.parametrize(
    "pattern", [Chessboard(9, 6, 5.0), CharucoBoard.endoscope_plate()], ids=["chess", "charuco"]
)
def test_detection_error_when_seen_almost_edge_on(pattern):
    T = pose_looking_at(pattern, (87, 0, 0), 120.0)
    with pytest.raises(DetectionError):
        pattern.detect(render_pattern(pattern, PINHOLE, T))


def test_wrong_board_size_is_refused():
    b = Chessboard(9, 6, 5.0)
    img = render_pattern(b, PINHOLE, pose_looking_at(b, (20, 10, 0), 110.0))
    with pytest.raises(DetectionError, match="does not fit"):
        Chessboard(7, 4, 5.0).detect(img, seed="saddle")


# --------------------------------------------------------------------------------------------------
# dots


@pytest.mark.parametrize(
    "pattern,roll",
    [(DotGrid(7, 5, 8.0, 3.0), 3.0), (DotGrid(4, 11, 5.0, 3.0, asymmetric=True), 100.0)],
    ids=["symmetric", "asymmetric"],
)
def test_dot_grid_fronto_parallel_within_0p1_px(pattern, roll):
    T = pose_looking_at(pattern, (0, 0, roll), 120.0)
    det = detect_pattern(pattern, render_pattern(pattern, PINHOLE, T, background=255))
    truth = truth_px(pattern, T, PINHOLE)
    assert det.n_corners == pattern.n_points
    if det.absolute_ids:
        err = np.abs(det.image_points - truth[det.ids]).max()
    else:  # symmetric grid: ids are right up to the 180 deg rotation
        err = min(
            np.abs(det.image_points - truth[det.ids]).max(),
            np.abs(det.image_points - truth[::-1][det.ids]).max(),
        )
    assert err < 0.1
    assert det.absolute_ids == pattern.asymmetric


def test_single_dot_fronto_parallel_within_0p1_px():
    dot = SingleDot(1.0)
    T = se3.from_R_t(np.eye(3), [3.3, -2.1, 60.0])
    img = render_pattern(dot, PINHOLE, T, background=255, fov_circle=((640, 360), 340), fov_soft_px=2.0)
    masked = img.copy()
    masked[np.hypot(*np.meshgrid(np.arange(1280) - 640, np.arange(720) - 360)) > 340] = 0  # dark scope border
    det = dot.detect(masked)
    assert np.linalg.norm(det.image_points[0] - truth_px(dot, T, PINHOLE)[0]) < 0.1
    a, b = det.diagnostics["ellipse_axes_px"]
    assert a == pytest.approx(950 * 1.0 / 60.0, rel=0.05) and b == pytest.approx(a, rel=0.02)


def test_single_dot_refuses_two_dots():
    img = np.full((400, 400), 230, np.uint8)
    cv2.circle(img, (100, 100), 8, 20, -1)
    cv2.circle(img, (300, 250), 8, 20, -1)
    with pytest.raises(DetectionError, match="2 dot-like blobs"):
        SingleDot(1.0).detect(img)


# --------------------------------------------------------------------------------------------------
# contracts


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda: Chessboard(1, 5, 3.0), "inner_cols"),
        (lambda: Chessboard(5, 5.5, 3.0), "inner_rows"),
        (lambda: Chessboard(5, 5, -3.0), "square_mm"),
        (lambda: Chessboard(5, 5, 3.0, margin_mm=-1), "margin_mm"),
        (lambda: CharucoBoard(5, 5, 4.0, 4.0), "marker_mm must be smaller"),
        (lambda: CharucoBoard(5, 5, 4.0, 3.0, dictionary="DICT_9X9"), "dictionary"),
        (lambda: CharucoBoard(12, 12, 4.0, 3.0, dictionary="DICT_4X4_50"), "needs 72 markers"),
        (lambda: DotGrid(4, 4, 5.0, 4.0), "diameter_mm"),
        (lambda: SingleDot(0.0), "diameter_mm"),
    ],
)
def test_pattern_argument_errors(make, match):
    with pytest.raises(InputError, match=match):
        make()


def test_detect_and_io_argument_errors(tmp_path):
    b = Chessboard(9, 6, 5.0)
    with pytest.raises(InputError, match="uint8"):
        b.detect(BLANK.astype(np.float32))
    with pytest.raises(InputError, match="shape"):
        b.detect(np.zeros((4, 5, 6), np.uint8))
    with pytest.raises(InputError, match="fov_mask must have the image's shape"):
        b.detect(BLANK, fov_mask=np.ones((10, 10), bool))
    with pytest.raises(InputError, match="coarse_scale"):
        b.detect(BLANK, coarse_scale=2.0)
    with pytest.raises(InputError, match="seed"):
        b.detect(BLANK, seed="magic")
    with pytest.raises(InputError, match="aruco_params"):
        CharucoBoard.endoscope_plate().detect(BLANK, aruco_params={"a": 1})
    with pytest.raises(InputError, match=r"\.png or \.pdf"):
        save_printable(b, tmp_path / "board.svg")
    with pytest.raises(InputError, match="fmt must be 'png' or 'pdf'"):
        b.printable_bytes("svg")
    with pytest.raises(InputError, match="pattern must be an endolab pattern"):
        save_printable("chessboard", tmp_path / "board.pdf")
    with pytest.raises(InputError, match="px_per_mm"):
        b.render(0.0)
    with pytest.raises(InputError, match="pattern must be an endolab pattern"):
        detect_pattern("chessboard", BLANK)
    with pytest.raises(InputError, match="unique"):
        check_chessboard_labelling(BLANK, np.zeros((4, 2)), np.zeros((4, 2), int))


def test_detection_is_immutable():
    b = Chessboard(9, 6, 5.0)
    det = b.detect(render_pattern(b, PINHOLE, pose_looking_at(b, (15, 0, 0), 110.0)), seed="saddle")
    with pytest.raises(ValueError):
        det.image_points[0, 0] = 0.0
    with pytest.raises(TypeError):
        det.diagnostics["x"] = 1
