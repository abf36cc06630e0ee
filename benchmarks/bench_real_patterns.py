"""Pattern detectors on real photographs, side by side: recall, wrong ids, per-view RMS, time.

Per photo set (``endolab.io.datasets.load_pattern_photos``) and detector:

* chessboards: endolab's ``Chessboard.detect`` (default), OpenCV's ``findChessboardCorners`` as it
  returns them, the same refined by ``cornerSubPix`` with a half-window from the square size
  (``benchmarks.real_corpus.half_window_px``: a quarter square) and ``findChessboardCornersSB``;
* the ChArUco board: endolab's ``CharucoBoard.detect`` and OpenCV's ``CharucoDetector`` (default
  parameters).

Columns: views found, recall (reference corners returned over the set; ``data/<set>/reference_corners.json``),
wrong ids (corners returned more than a quarter square from the reference corner of their id; OpenCV's
chessboard corners get ids from the square colours as the reference does), the median and largest per-view
RMS after calibrating from that detector's corners (``endolab.solvers.calibrate_camera``, 5 distortion
coefficients; ChArUco: the two views with the tutorial's intrinsics, PnP per view), and the median time
per image as a ratio to ``findChessboardCorners`` (chessboards) or ``CharucoDetector`` in the same run
(interleaved, CPU time, one OpenCV thread).

Run: ``python -m benchmarks.bench_real_patterns`` (or ``make bench``).
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from benchmarks._timing import interleaved_ms, opencv_single_thread
from benchmarks.real_corpus import (
    SUBPIX_CRITERIA,
    colour_ids,
    gray_of,
    grid_square_px,
    half_window_px,
    opencv_sb,
    reference_charuco,
)
from endolab.errors import DetectionError
from endolab.io.datasets import load_pattern_photos
from endolab.patterns import CharucoBoard, compare_with_reference
from endolab.patterns.detection import make_detection
from endolab.solvers import calibrate_camera


def classic(gray, pattern, half_window: int | None = 0):
    """``findChessboardCorners`` (``half_window=0``: as it returns them; None: ``cornerSubPix`` with a
    half-window from the square size; an int: that half-window): corners (M, 2) in OpenCV's order."""
    cols, rows = pattern.inner_cols, pattern.inner_rows
    ok, c = cv2.findChessboardCorners(gray, (cols, rows))
    if not ok:
        return None
    if half_window != 0:
        hw = (
            half_window_px(grid_square_px(c.reshape(-1, 2), cols, rows))
            if half_window is None
            else half_window
        )
        c = cv2.cornerSubPix(gray, c, (hw, hw), (-1, -1), SUBPIX_CRITERIA)
    return c.reshape(-1, 2).astype(np.float64)


def chessboard_detectors(half_windows=(None,)) -> dict:
    """``{name: f(gray, pattern) -> Detection or None}`` for the chessboard detectors compared."""

    def opencv(fn):
        def detect(gray, pattern):
            c = fn(gray, pattern)
            if c is None:
                return None
            ids = colour_ids(gray, c, pattern.inner_cols, pattern.inner_rows)
            return make_detection(pattern, ids, c, gray.shape)

        return detect

    def endolab(gray, pattern):
        try:
            return pattern.detect(gray)
        except DetectionError:
            return None

    out = {"endolab": endolab, "OpenCV classic": opencv(lambda g, p: classic(g, p, 0))}
    for hw in half_windows:
        label = "square-size" if hw is None else f"{hw}x{hw}"
        out[f"OpenCV classic + cornerSubPix {label}"] = opencv(lambda g, p, hw=hw: classic(g, p, hw))
    out["OpenCV SB"] = opencv(lambda g, p: opencv_sb(g, p.inner_cols, p.inner_rows))
    return out


def charuco_detectors() -> dict:
    def endolab(gray, pattern):
        try:
            return pattern.detect(gray)
        except DetectionError:
            return None

    def opencv(gray, pattern):
        r = reference_charuco(gray, pattern)
        return None if r is None else make_detection(pattern, r[0], r[1], gray.shape)

    return {"endolab": endolab, "OpenCV CharucoDetector": opencv}


def calibrate(dets, image_size, K=None, dist=None):
    """Calibration from the detections found (None: too few views); with ``K`` given, per-view PnP RMS."""
    found = [d for d in dets if d is not None and d.n_corners >= 6]
    if K is not None:
        rms = []
        for d in found:
            ok, rv, tv = cv2.solvePnP(d.object_points, d.image_points, K, dist)
            proj = cv2.projectPoints(d.object_points, rv, tv, K, dist)[0].reshape(-1, 2)
            rms.append(float(np.sqrt(((proj - d.image_points) ** 2).sum(axis=1).mean())))
        return None, np.array(rms)
    if len(found) < 3:
        return None, np.zeros(0)
    res = calibrate_camera([d.object_points for d in found], [d.image_points for d in found], image_size)
    return res, res.per_view_rms_px


def run(repeats: int = 5) -> list[dict]:
    """One row per photo set and detector (see the module docstring)."""
    with opencv_single_thread():
        return _rows(repeats)


def _rows(repeats: int) -> list[dict]:
    rows = []
    for name in ("opencv_right_640x480", "bard_webcam_640x480", "opencv_charuco_tutorial"):
        photos = load_pattern_photos(name)
        charuco = isinstance(photos.pattern, CharucoBoard)
        detectors = charuco_detectors() if charuco else chessboard_detectors()
        grays = [gray_of(im) for im in photos.images]
        times = {k: [] for k in detectors}
        for g in grays:
            t = interleaved_ms(
                {k: (lambda f=f, g=g, p=photos.pattern: f(g, p)) for k, f in detectors.items()}, repeats
            )
            for k in detectors:
                times[k].append(t[k][0])
        ref = "OpenCV CharucoDetector" if charuco else "OpenCV classic"
        for label, fn in detectors.items():
            dets = [fn(g, photos.pattern) for g in grays]
            rows.append(
                _row(name, label, photos, dets, np.array(times[label]) / np.array(times[ref]), charuco)
            )
    return rows


def _row(name, label, photos, dets, ratios, charuco) -> dict:
    found = n_ref = wrong = 0
    for view, d in zip(photos.names, dets, strict=True):
        ids, uv = photos.reference[view]
        n_ref += len(ids)
        if d is not None:
            a = compare_with_reference(d, ids, uv)
            found += a.n_found
            wrong += int(a.wrong_ids.size)
    size = tuple(photos.images[0].shape[1::-1])
    _, rms = calibrate(dets, size, photos.K, photos.dist) if charuco else calibrate(dets, size)
    return {
        "set": name,
        "detector": label,
        "views": f"{sum(d is not None for d in dets)}/{len(dets)}",
        "recall": found / n_ref,
        "wrong_ids": wrong,
        "view_rms_median_px": float(np.median(rms)) if rms.size else float("nan"),
        "view_rms_max_px": float(rms.max()) if rms.size else float("nan"),
        "time_ratio_median": float(np.median(ratios)),
    }


if __name__ == "__main__":
    from benchmarks.__main__ import _print_table

    _print_table("bench_real_patterns", run())
    sys.exit(0)
