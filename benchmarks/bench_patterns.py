"""Pattern detection on rendered 1280 x 720 endoscope images (specs/single_image_calibration.md, 5).

Scenes: a laparoscope-like camera (f = 950 px, radial distortion k1 = -0.25, k2 = 0.08), the circular
field of view (radius 560 px, clipped top and bottom by the sensor) with its dark border, blur
sigma 0.8 px and noise 2 grey levels (the study's "clean" condition, without JPEG), a grey table
around the pattern, views at 80 mm tilted 30-40 deg: a partial view of each pattern.

Rows: the pipeline, median and minimum CPU time per image (ms, one OpenCV thread,
``time.process_time`` so that other processes' time does not count; on a loaded machine contention
still inflates the median), repetitions ``n``, corners returned, and the target (50 ms per image;
the study's unoptimised front end took 180-400 ms, OpenCV's SB with ACCURACY alone about 390 ms).
OpenCV's own detectors on the same images are the reference rows.

Run: ``python -m benchmarks.bench_patterns`` (or ``make bench``).
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from benchmarks._timing import opencv_single_thread, time_ms
from endolab import se3
from endolab.camera import CameraModel
from endolab.patterns import CharucoBoard, Chessboard, fit_fov_circle
from endolab.sim.render import render_pattern

TARGET_MS = 50.0
_K = np.array([[950.0, 0.0, 640.3], [0.0, 950.0, 360.7], [0.0, 0.0, 1.0]])
CAMERA = CameraModel(_K, np.array([-0.25, 0.08, 4e-4, -3e-4, 0.0]), (1280, 720))
FOV = ((652.0, 371.0), 560.0)


def _pose(pattern, angles_deg, distance_mm, offset_mm=(0.0, 0.0)) -> np.ndarray:
    p = pattern.points_grid
    centre = (p.max(axis=0) + p.min(axis=0)) / 2 + np.array([*offset_mm, 0.0])
    R = se3.exp_so3(np.radians(angles_deg))
    return se3.from_R_t(R, -R @ centre + np.array([0.0, 0.0, distance_mm]))


def _scene(pattern, angles_deg, offset_mm=(0.0, 0.0), seed=0) -> np.ndarray:
    T = _pose(pattern, angles_deg, 80.0, offset_mm)
    return render_pattern(
        pattern,
        CAMERA,
        T,
        fov_circle=FOV,
        background=90,
        blur_sigma_px=0.8,
        noise_sigma_dn=2.0,
        rng=np.random.default_rng(seed),
    )


def _row(name, fn, repeats, count, note=""):
    ms, fastest, out = time_ms(fn, repeats)
    return {
        "name": name,
        "median_ms": ms,
        "min_ms": fastest,  # on a shared machine the minimum is the better estimate of the cost
        "n": repeats,
        "corners": count(out),
        "target_ms": TARGET_MS,
        "note": note,
    }


def run(repeats: int = 11) -> list[dict]:
    """Time each pipeline ``repeats`` times per image; one row per pipeline (see the module docstring)."""
    with opencv_single_thread():
        return _rows(repeats)


def _rows(repeats: int) -> list[dict]:
    plate = CharucoBoard.endoscope_plate()
    chess = Chessboard(39, 39, 3.2)  # the study's 40 x 40 board of 3.2 mm squares
    img_plate = _scene(plate, (30, 10, 200), offset_mm=(10.0, -5.0))
    img_chess = _scene(chess, (30, 10, 20), seed=1)
    fov = fit_fov_circle(img_chess)
    n = lambda d: d.n_corners  # noqa: E731
    rows = [
        _row(
            "fit_fov_circle",
            lambda: fit_fov_circle(img_chess),
            repeats,
            lambda f: 0,
            "once per video for a straight scope",
        ),
        _row(
            "ChArUco plate (endoscope_plate)",
            lambda: plate.detect(img_plate),
            repeats,
            n,
            "CharucoDetector(checkMarkers=False) or marker interpolation + neighbour check + cornerSubPix",
        ),
        _row("ChArUco plate, fov_mask", lambda: plate.detect(img_plate, fov_mask=fov), repeats, n),
        _row(
            "chessboard 3.2 mm, default (seed='auto')",
            lambda: chess.detect(img_chess),
            repeats,
            n,
            "saddle-point graph, labelled in one pass, tolerant check, growth",
        ),
        _row(
            "chessboard 3.2 mm, seed='saddle'",
            lambda: chess.detect(img_chess, seed="saddle"),
            repeats,
            n,
            "saddle-point seed + lattice growth",
        ),
        _row(
            "chessboard 3.2 mm, seed='saddle', fov_mask",
            lambda: chess.detect(img_chess, seed="saddle", fov_mask=fov),
            repeats,
            n,
        ),
        _row(
            "chessboard 3.2 mm, seed='sb'",
            lambda: chess.detect(img_chess, seed="sb"),
            repeats,
            n,
            "SB(LARGER|EXHAUSTIVE) at 0.5 scale + lattice check/repair + growth",
        ),
    ]
    rows += _opencv_reference(plate, img_plate, img_chess, repeats)
    return rows


def _opencv_reference(plate, img_plate, img_chess, repeats) -> list[dict]:
    board, _ = plate.opencv_board()
    params = cv2.aruco.CharucoParameters()
    if hasattr(params, "checkMarkers"):  # OpenCV >= 4.11
        params.checkMarkers = False
    detector = cv2.aruco.CharucoDetector(board, params)

    def charuco():
        return detector.detectBoard(img_plate)[1]

    def sb(flags):
        return lambda: cv2.findChessboardCornersSBWithMeta(img_chess, (5, 5), flags)[1]

    big = cv2.CALIB_CB_LARGER | cv2.CALIB_CB_EXHAUSTIVE
    count = lambda c: 0 if c is None else len(c)  # noqa: E731
    return [
        _row(
            "OpenCV CharucoDetector (default ArUco parameters)",
            charuco,
            repeats,
            count,
            "reference, no checks",
        ),
        _row(
            "OpenCV SB LARGER|EXHAUSTIVE, full resolution",
            sb(big),
            repeats,
            count,
            "reference; labelling unchecked",
        ),
        _row(
            "OpenCV SB LARGER|EXHAUSTIVE|ACCURACY, full resolution",
            sb(big | cv2.CALIB_CB_ACCURACY),
            repeats,
            count,
            "reference; the study's sb_raw",
        ),
    ]


def _print(rows: list[dict]) -> None:
    cols = list(rows[0])
    cells = [[f"{r[c]:.1f}" if isinstance(r[c], float) else str(r[c]) for c in cols] for r in rows]
    widths = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(cols)]
    sys.stdout.write("  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)) + "\n")
    for x in cells:
        sys.stdout.write("  ".join(v.ljust(w) for v, w in zip(x, widths, strict=True)) + "\n")


if __name__ == "__main__":
    _print(run())
