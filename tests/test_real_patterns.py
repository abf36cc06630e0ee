"""Pattern detection on real photographs (``endolab.io.datasets.load_pattern_photos``): every visible inner
corner with the right id, never a wrong one; the narrow outer column that used to cost a whole column;
SciKit-Surgery's two webcam views whose saved corners are half a square off; bad input refused by name.

The reference corners (``data/<set>/reference_corners.json``) come from OpenCV's detectors, labelled by
the square colours (``benchmarks/real_corpus.py``); a wrong id is a whole square from its reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from endolab.errors import DetectionError, InputError
from endolab.io.datasets import load_bard_webcam, load_pattern_photos
from endolab.patterns import CharucoBoard, Chessboard, compare_with_reference
from endolab.solvers import calibrate_camera

SETS = ("opencv_right_640x480", "bard_webcam_640x480", "opencv_charuco_tutorial")
PHOTOS = {name: load_pattern_photos(name) for name in SETS}
# Least recall per view where it is below 1: the occluded ChArUco view, whose one corner beside the
# occluder has too few neighbours to be cross-checked. Every chessboard view: every corner (the webcam's
# views 2 and 10 lost 1 and 5 before the edge samples looked half a pixel across the edge).
LEAST_RECALL = {"chocclusion_original.jpg": 0.9}
VIEWS = [(name, view) for name in SETS for view in PHOTOS[name].names]


@pytest.mark.parametrize("name,view", VIEWS, ids=[v for _, v in VIEWS])
def test_every_visible_corner_with_its_id_and_never_a_wrong_one(name, view):
    photos = PHOTOS[name]
    det = photos.pattern.detect(photos.images[photos.names.index(view)])
    agree = compare_with_reference(det, *photos.reference[view])
    assert agree.wrong_ids.size == 0
    assert agree.recall >= LEAST_RECALL.get(view, 1.0), f"{agree.n_found} of {agree.n_reference}"
    assert det.absolute_ids  # full views of the chessboards; ChArUco always
    assert agree.median_px < 1.0  # the references are good to 1-2 px at blurred outermost corners


def test_a_photograph_without_a_board_is_refused():
    photos = PHOTOS["opencv_right_640x480"]
    with pytest.raises(DetectionError):
        photos.pattern.detect(photos.no_pattern["right.jpg"])


def test_the_occluded_charuco_view_keeps_absolute_ids_around_the_occluder():
    photos = PHOTOS["opencv_charuco_tutorial"]
    full, occluded = (photos.pattern.detect(im) for im in photos.images)
    assert full.n_corners == photos.pattern.n_points and occluded.absolute_ids
    assert 12 <= occluded.n_corners < full.n_corners


# --------------------------------------------------------------------------------------------------
# the narrow outer column (issue 17's reproduction)


def test_issue_reproduction_the_half_width_last_column():
    b = Chessboard(9, 6, 10.0)
    img = b.render(3.0)  # 30 px squares from x = 30 px; the last inner corners at x = 299.5
    im = img.copy()
    im[:, 315:] = 255  # the last column of squares cut to half width
    d = b.detect(im)
    assert d.n_corners == 54 and d.absolute_ids


@pytest.mark.parametrize("fraction", [0.3, 0.5, 0.6])
@pytest.mark.parametrize("sides", ["right", "all"])
def test_border_squares_cut_narrow_keep_every_corner(fraction, sides):
    """The paper's edge cuts the outermost squares to ``fraction`` of a square (on one side or all four);
    blur 1 px, noise 2 grey levels."""
    import cv2

    b = Chessboard(9, 6, 10.0)
    img = b.render(3.0)
    w = int(round(fraction * 30))
    img[:, 300 + w :] = 255
    if sides == "all":
        img[:, : 60 - w] = 255
        img[210 + w :, :] = 255
        img[: 60 - w, :] = 255
    noisy = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 1.0) + np.random.default_rng(0).normal(
        0, 2, img.shape
    )
    d = b.detect(np.clip(noisy, 0, 255).astype(np.uint8))
    truth = b.points_grid[d.ids, :2] * 3.0 + 30 - 0.5  # texture px of the rendered board's corners
    assert d.n_corners == 54 and d.absolute_ids
    assert np.abs(d.image_points - truth).max() < 0.06


# --------------------------------------------------------------------------------------------------
# SciKit-Surgery's webcam set


def test_webcam_views_10_and_11_have_saved_corners_half_a_square_off():
    bard = load_bard_webcam()
    photos = PHOTOS["bard_webcam_640x480"]
    saved = calibrate_camera(bard.object_points, bard.image_points, (640, 480))
    assert np.flatnonzero(saved.per_view_rms_px > 1.0).tolist() == [10, 11]
    assert saved.per_view_rms_px[[10, 11]] == pytest.approx([3.51, 3.16], abs=0.02)
    dets = [photos.pattern.detect(im) for im in photos.images]
    for i in (
        10,
        11,
    ):  # endolab's corners there: where OpenCV's detectors put them, not where they were saved
        order = np.argsort(bard.ids[i])
        ids, uv = bard.ids[i][order], bard.image_points[i][order]
        found = np.isin(ids, dets[i].ids)
        off = np.linalg.norm(
            uv[found] - dets[i].image_points[np.searchsorted(dets[i].ids, ids[found])], axis=1
        )
        assert (off > 1.0).sum() > 40 and off.max() > 6.0
        assert compare_with_reference(dets[i], *photos.reference[photos.names[i]]).wrong_ids.size == 0
    ours = calibrate_camera([d.object_points for d in dets], [d.image_points for d in dets], (640, 480))
    assert ours.per_view_rms_px.max() < 0.6 and not ours.outlier_views.any()
    keep = [i for i in range(12) if i not in (10, 11)]
    without = calibrate_camera(
        [bard.object_points[i] for i in keep], [bard.image_points[i] for i in keep], (640, 480)
    )
    assert bard.K[0, 0] == pytest.approx(608.7, abs=0.05)
    assert without.camera.fx == pytest.approx(628.4, abs=0.5) and ours.camera.fx == pytest.approx(
        630.2, abs=1.0
    )


# --------------------------------------------------------------------------------------------------
# bad input: accepted or refused by name


def _board_image():
    b = Chessboard(9, 6, 10.0)
    return b, b.render(3.0)


@pytest.mark.parametrize(
    "convert",
    [
        lambda im: np.dstack([im] * 3),  # BGR
        lambda im: np.dstack([im] * 4),  # BGRA
        lambda im: im[:, :, None],  # (H, W, 1)
        lambda im: im[::-1, ::-1],  # negative strides
        lambda im: np.dstack([im] * 3)[:, ::-1],  # a non-contiguous colour view
        lambda im: np.asfortranarray(im),
    ],
    ids=["bgr", "bgra", "hw1", "flipped", "colour-view", "fortran"],
)
def test_colour_and_non_contiguous_images_are_accepted(convert):
    b, img = _board_image()
    det = b.detect(convert(img))
    assert det.n_corners == 54 and det.absolute_ids


@pytest.mark.parametrize(
    "image,match",
    [
        (lambda im: im.astype(np.uint16) * 257, "uint16; scale it to 8 bits"),
        (lambda im: im.astype(np.float32), "float32; convert"),
        (lambda im: im > 0, "bool"),
        (lambda im: im[:10, :12], r"too small .* 16 x 16"),
        (lambda im: np.dstack([im] * 3)[:10, :10], "too small"),
        (lambda im: np.zeros((0, 0), np.uint8), "empty"),
        (lambda im: np.zeros((0, 0, 3), np.uint8), "empty"),
        (lambda im: im[None, :, :, None], "shape"),
    ],
    ids=["uint16", "float", "bool", "tiny", "tiny-colour", "empty", "empty-colour", "4-d"],
)
def test_other_images_are_refused_by_name(image, match):
    b, img = _board_image()
    with pytest.raises(InputError, match=f"image .*{match}|image is {match}"):
        b.detect(image(img))


def test_wrong_pattern_sizes_say_which_size_to_pass():
    b, img = _board_image()
    with pytest.raises(DetectionError, match=r"has 9 x 6 inner corners, not 10 x 7: pass Chessboard\(9, 6"):
        Chessboard(10, 7, 10.0).detect(img)
    with pytest.raises(DetectionError, match=r"has 9 x 6 inner corners, not 7 x 4: pass Chessboard\(9, 6"):
        Chessboard(7, 4, 10.0).detect(img)
    partial = img[
        :, :200
    ]  # 6 x 6 corners of the board: more rows than a 7 x 4 board has, not the whole board
    with pytest.raises(DetectionError, match="does not fit a board of 7 x 4 inner corners; check inner_cols"):
        Chessboard(7, 4, 10.0).detect(partial)


def test_a_board_larger_than_the_image_is_partial_never_complete():
    b, img = _board_image()
    view = img[45:165, 45:195]  # 5 x 4 of the 9 x 6 corners, the board cut by the image on every side
    det = b.detect(view)
    assert det.n_corners == 20 and not det.absolute_ids and det.coverage < 0.4
    with pytest.raises(DetectionError, match="show more of the board"):
        b.detect(view, min_corners=24)
    with pytest.raises(DetectionError):
        b.detect(img[45:105, 45:135])  # 3 x 2 corners: no 3 x 3 block


def test_charuco_bad_input_is_refused_by_name():
    board = CharucoBoard(5, 7, 40.0, 20.0, "DICT_6X6_250")
    with pytest.raises(InputError, match="uint8"):
        board.detect(np.zeros((480, 640), np.uint16))
    with pytest.raises(InputError, match="empty"):
        board.detect(np.zeros((0, 640, 3), np.uint8))
