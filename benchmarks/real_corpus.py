"""The real-image corpus (``endolab.io.datasets.load_pattern_photos``) and OpenCV's detectors on it: the
reference corners the tests and ``bench_real_patterns`` compare endolab's detector with.

Reference corners (``data/<set>/reference_corners.json``, written by ``python -m benchmarks.real_corpus``):

* chessboards: ``cv2.findChessboardCorners`` (default flags; its own small refinement, no further
  ``cornerSubPix``: a window from the square size pulls the outermost corners towards the paper's edge
  when it cuts the border squares narrow, by up to 5 px on ``right02``), checked against
  ``cv2.findChessboardCornersSB`` where SB finds the board: every corner must have an SB corner within
  a fifth of a square, else the view has no reference. Both are off by 1-2 px at blurred outermost
  corners; these corners check ids and recall (a wrong id is a whole square off), accuracy is compared
  through calibration (``bench_real_patterns``). OpenCV orders the
  corners but does not look at the square colours: the ids are
  endolab's (``Chessboard``: the square to the lower right of corner ``(c, r)`` is black when ``c + r`` is
  even, the board seen from the front), from OpenCV's grid by the lattice symmetry that satisfies both;
  on a board that looks the same turned by 180 deg, row 0 is the one higher in the image (OpenCV's
  rule);
* the ChArUco board: ``cv2.aruco.CharucoDetector`` with OpenCV's default parameters (ids from the
  markers).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from endolab.io.datasets import PATTERN_PHOTO_SETS, data_dir, load_pattern_photos
from endolab.patterns import CharucoBoard

SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.001)


def gray_of(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def grid_square_px(corners: np.ndarray, cols: int, rows: int) -> float:
    """Median distance between neighbouring corners of a full ``cols x rows`` grid in OpenCV's order, px."""
    g = corners.reshape(rows, cols, 2)
    d = np.concatenate(
        [
            np.linalg.norm(np.diff(g, axis=1), axis=2).ravel(),
            np.linalg.norm(np.diff(g, axis=0), axis=2).ravel(),
        ]
    )
    return float(np.median(d))


def half_window_px(square_px: float) -> int:
    """``cornerSubPix`` half-window for squares of ``square_px``: a quarter square, at least 2 px."""
    return max(2, int(round(0.25 * square_px)))


def opencv_classic(gray, cols, rows, half_window=None):
    """``findChessboardCorners`` + ``cornerSubPix`` (half-window ``half_window`` px, default from the
    square size): (M, 2) px in OpenCV's order, or None."""
    ok, c = cv2.findChessboardCorners(gray, (cols, rows))
    if not ok:
        return None
    hw = half_window_px(grid_square_px(c.reshape(-1, 2), cols, rows)) if half_window is None else half_window
    return cv2.cornerSubPix(gray, c, (hw, hw), (-1, -1), SUBPIX_CRITERIA).reshape(-1, 2).astype(np.float64)


def opencv_sb(gray, cols, rows):
    """``findChessboardCornersSB`` (default flags): (M, 2) px in OpenCV's order, or None."""
    ok, c = cv2.findChessboardCornersSB(gray, (cols, rows))
    return c.reshape(-1, 2).astype(np.float64) if ok else None


def colour_ids(gray: np.ndarray, corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """endolab's ids of OpenCV's full grid (``corners`` (cols * rows, 2) in OpenCV's order): the lattice
    symmetry that makes the board a front view (``+c`` then ``+r`` turning clockwise on screen) with a
    black square to the lower right of every corner whose ``c + r`` is even."""
    c, r = np.arange(cols * rows) % cols, np.arange(cols * rows) // cols
    g = corners.reshape(rows, cols, 2)
    ex, ey = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
    if ex[0] * ey[1] - ex[1] * ey[0] < 0:  # seen from the back: mirror the columns
        c = cols - 1 - c
    # the cell to the lower right of the corner now labelled (0, 0) must be black
    lab = np.column_stack([c, r])
    at = {tuple(v): k for k, v in enumerate(lab.tolist())}
    quad = corners[[at[(0, 0)], at[(1, 0)], at[(0, 1)], at[(1, 1)]]].mean(axis=0)
    other = corners[[at[(1, 0)], at[(2, 0)], at[(1, 1)], at[(2, 1)]]].mean(axis=0)
    sample = lambda p: float(gray[int(round(p[1])), int(round(p[0]))])  # noqa: E731
    if sample(quad) > sample(other):
        c, r = cols - 1 - c, rows - 1 - r
    if (cols + rows) % 2 == 0:  # the board looks the same turned by 180 deg: row 0 higher in the image
        ids = r * cols + c
        first, last = corners[np.argmax(ids == 0)], corners[np.argmax(ids == (rows - 1) * cols)]
        if first[1] > last[1]:
            c, r = cols - 1 - c, rows - 1 - r
    return r * cols + c


def reference_chessboard(image, pattern):
    """Reference ids (M,) and corners (M, 2) of a chessboard view, or None (see the module docstring)."""
    gray = gray_of(image)
    cols, rows = pattern.inner_cols, pattern.inner_rows
    ok, classic = cv2.findChessboardCorners(gray, (cols, rows))
    if not ok:
        return None
    classic = classic.reshape(-1, 2).astype(np.float64)
    sb = opencv_sb(gray, cols, rows)
    tol = 0.2 * grid_square_px(classic, cols, rows)
    if sb is not None and np.linalg.norm(classic[:, None] - sb[None], axis=2).min(axis=1).max() > tol:
        return None
    ids = colour_ids(gray, classic, cols, rows)
    order = np.argsort(ids)
    return ids[order], classic[order]


def reference_charuco(image, pattern: CharucoBoard):
    """OpenCV's ``CharucoDetector`` (default parameters): ids (M,) and corners (M, 2), or None."""
    board, _ = pattern.opencv_board()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray_of(image))
    if ids is None:
        return None
    order = np.argsort(ids.ravel())
    return ids.ravel()[order].astype(np.int64), corners.reshape(-1, 2)[order].astype(np.float64)


def references(name: str) -> dict:
    """``{view name: {"ids": [...], "uv": [[u, v], ...]}}`` of one photo set (views without a reference
    left out)."""
    photos = load_pattern_photos(name)
    ref = reference_charuco if isinstance(photos.pattern, CharucoBoard) else reference_chessboard
    out = {}
    for view, image in zip(photos.names, photos.images, strict=True):
        r = ref(image, photos.pattern)
        if r is not None:
            out[view] = {"ids": r[0].tolist(), "uv": np.round(r[1], 4).tolist()}
    return out


def main() -> int:
    for name in PATTERN_PHOTO_SETS:
        path = Path(data_dir()) / name / "reference_corners.json"
        doc = {
            "what": "reference corners of the real views (benchmarks/real_corpus.py, module docstring)",
            "opencv": cv2.__version__,
            "views": references(name),
        }
        path.write_text(json.dumps(doc, indent=1) + "\n")
        sys.stdout.write(f"{path}: {len(doc['views'])} views\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
