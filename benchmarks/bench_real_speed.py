"""Speed of endolab's detectors on real photographs, as ratios to OpenCV's in the same run.

Per image: ``Chessboard.detect`` (the default detector, photometric checks on) against
``cv2.findChessboardCorners`` (default flags) on the same image, and ``CharucoBoard.detect`` against
``cv2.aruco.CharucoDetector`` (OpenCV's default parameters), CPU time (``time.process_time``), one
OpenCV thread, timed round-robin after a warm-up round (``benchmarks._timing.interleaved_ms``), so a busy
spell of the shared machine slows both alike. The 640 x 480 photographs are also scaled up to 1280 x 720
and 1920 x 1080 (by 1.5 and 2.25, bicubic, padded left and right with their mean grey to 16:9).

Rows: per photo set and size, the median and the largest per-image ratio (endolab / OpenCV; the targets
are 2 and 4 for chessboards, 1.5 for ChArUco), the median OpenCV time (ms, for scale only), and the
refusal case (``right.jpg``, no board: both detectors must say so).

Run: ``python -m benchmarks.bench_real_speed`` (or ``make bench``).
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from benchmarks._timing import interleaved_ms, opencv_single_thread
from benchmarks.real_corpus import gray_of
from endolab.errors import DetectionError
from endolab.io.datasets import load_pattern_photos
from endolab.patterns import CharucoBoard

SIZES = ((640, 480), (1280, 720), (1920, 1080))
TARGET_MEDIAN, TARGET_MAX, TARGET_CHARUCO = 2.0, 4.0, 1.5


def resized(gray: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``gray`` (480 rows) scaled to ``size[1]`` rows, bicubic, padded left and right to ``size[0]``."""
    h, w = gray.shape
    if (w, h) == tuple(size):
        return gray
    s = size[1] / h
    img = cv2.resize(gray, (int(round(w * s)), size[1]), interpolation=cv2.INTER_CUBIC)
    pad = size[0] - img.shape[1]
    value = int(round(float(gray.mean())))
    return cv2.copyMakeBorder(img, 0, 0, pad // 2, pad - pad // 2, cv2.BORDER_CONSTANT, value=value)


def _quiet(fn):
    def call():
        try:
            return fn()
        except DetectionError:
            return None

    return call


def _pair(pattern, img) -> dict:
    """``{"cv": OpenCV's detector on img, "endolab": endolab's}`` as calls without arguments."""
    if isinstance(pattern, CharucoBoard):
        board, _ = pattern.opencv_board()
        cv_det = cv2.aruco.CharucoDetector(board)
        return {"cv": lambda: cv_det.detectBoard(img), "endolab": _quiet(lambda: pattern.detect(img))}
    size = (pattern.inner_cols, pattern.inner_rows)
    return {
        "cv": lambda: cv2.findChessboardCorners(img, size),
        "endolab": _quiet(lambda: pattern.detect(img)),
    }


def image_ratios(pattern, images, repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """Per image: (endolab / OpenCV time ratio, OpenCV median ms)."""
    ratios, ref_ms = [], []
    for img in images:
        t = interleaved_ms(_pair(pattern, img), repeats)
        ratios.append(t["endolab"][0] / t["cv"][0])
        ref_ms.append(t["cv"][0])
    return np.array(ratios), np.array(ref_ms)


def run(repeats: int = 9) -> list[dict]:
    """One row per photo set and image size (see the module docstring)."""
    with opencv_single_thread():
        return _rows(repeats)


def _rows(repeats: int) -> list[dict]:
    rows = []
    for name in ("opencv_right_640x480", "bard_webcam_640x480", "opencv_charuco_tutorial"):
        photos = load_pattern_photos(name)
        grays = [gray_of(im) for im in photos.images]
        charuco = isinstance(photos.pattern, CharucoBoard)
        for size in SIZES[:1] if charuco else SIZES:
            r, ms = image_ratios(photos.pattern, [resized(g, size) for g in grays], repeats)
            rows.append(_row(name, size, r, ms, charuco))
        for view, image in photos.no_pattern.items():
            r, ms = image_ratios(photos.pattern, [gray_of(image)], repeats)
            rows.append(_row(f"{name} ({view}, no board)", tuple(image.shape[1::-1]), r, ms, charuco))
    return rows


def _row(name, size, r, ms, charuco) -> dict:
    return {
        "set": name,
        "size": f"{size[0]} x {size[1]}",
        "images": len(r),
        "median_ratio": float(np.median(r)),
        "max_ratio": float(np.max(r)),
        "target": f"<= {TARGET_CHARUCO}" if charuco else f"median <= {TARGET_MEDIAN}, max <= {TARGET_MAX}",
        "reference": "CharucoDetector" if charuco else "findChessboardCorners",
        "reference_median_ms": float(np.median(ms)),
    }


if __name__ == "__main__":
    from benchmarks.__main__ import _print_table

    _print_table("bench_real_speed", run())
    sys.exit(0)
