"""Camera calibrations from real photographs, one per corner detector, side by side.

For the OpenCV right-camera set (13 views, 9 x 6 corners) and SciKit-Surgery's webcam set (12 views,
14 x 10 corners): ``endolab.solvers.calibrate_camera`` (5 distortion coefficients) from the corners of
endolab's ``Chessboard.detect``, OpenCV's ``findChessboardCorners`` as it returns them and refined by
``cornerSubPix`` with half-windows of 5, 7 and 11 px (OpenCV's ``winSize``; 11 is its tutorial's) and
one from the square size (a quarter square), and ``findChessboardCornersSB``; for the webcam set also
the corners scikit-surgerycalibration saved, with and without views 10 and 11 (whose saved corners are
half a square off along the board's edges).

Columns: the views used, fx, fy, cx, cy (px), k1, k2, p1, p2, k3, the overall RMS and the largest
per-view RMS (px), as text with fixed decimals. Speed is not measured here (``bench_real_patterns``,
``bench_real_speed``). On the webcam set the 11 x 11 window gives back scikit-surgerycalibration's saved
calibration (fx 608.7, RMS 1.41 px): that is how its corners of views 10 and 11 were pulled half a
square along the edges of squares 11-13 px wide.

Run: ``python -m benchmarks.bench_real_calibration`` (or ``make bench``).
"""

from __future__ import annotations

import sys

from benchmarks.bench_real_patterns import chessboard_detectors
from benchmarks.real_corpus import gray_of
from endolab.io.datasets import load_bard_webcam, load_pattern_photos
from endolab.solvers import calibrate_camera


def _row(name, label, obj, img, size) -> dict:
    res = calibrate_camera(obj, img, size)
    k = res.camera.K
    d = res.camera.dist
    return {
        "set": name,
        "corners": label,
        "views": len(obj),
        "fx": f"{k[0, 0]:.1f}",
        "fy": f"{k[1, 1]:.1f}",
        "cx": f"{k[0, 2]:.1f}",
        "cy": f"{k[1, 2]:.1f}",
        **{c: f"{v:.4f}" for c, v in zip(("k1", "k2", "p1", "p2", "k3"), d, strict=True)},
        "rms_px": f"{res.rms_px:.3f}",
        "view_rms_max_px": f"{res.per_view_rms_px.max():.3f}",
    }


def run() -> list[dict]:
    """One row per photo set and corner source (see the module docstring)."""
    rows = []
    detectors = chessboard_detectors(half_windows=(5, 7, 11, None))
    for name in ("opencv_right_640x480", "bard_webcam_640x480"):
        photos = load_pattern_photos(name)
        grays = [gray_of(im) for im in photos.images]
        size = tuple(grays[0].shape[::-1])
        for label, fn in detectors.items():
            dets = [d for d in (fn(g, photos.pattern) for g in grays) if d is not None]
            rows.append(
                _row(name, label, [d.object_points for d in dets], [d.image_points for d in dets], size)
            )
        if name == "bard_webcam_640x480":
            bard = load_bard_webcam()
            rows.append(
                _row(name, "saved by scikit-surgerycalibration", bard.object_points, bard.image_points, size)
            )
            keep = [i for i in range(len(bard.image_points)) if i not in (10, 11)]
            rows.append(
                _row(
                    name,
                    "saved, without views 10 and 11",
                    [bard.object_points[i] for i in keep],
                    [bard.image_points[i] for i in keep],
                    size,
                )
            )
    return rows


if __name__ == "__main__":
    from benchmarks.__main__ import _print_table

    _print_table("bench_real_calibration", run())
    sys.exit(0)
