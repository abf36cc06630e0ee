"""Rendering one 1280 x 720 endoscope frame (issue 3, item 4: target 20 ms per frame).

Scene: paper 000's frame (``PRESETS["paper000"]``: the OBLIQUE_30 camera, Viking radtan lens, field of
view 560 px), the ChArUco endoscope plate at 85 mm tilted about 30 deg, its texture built once
(1.5 texels per output pixel where the plate is nearest: 6508 x 6508 px). Rows:

* ``first frame``: the ray lattice of a new camera (undistorting about 233 000 lattice rays; cached
  afterwards per base camera, whatever the head angle) plus one render;
* each sampling (``supersample`` 1, 2, 3; mip-mapped per tile, ``"mip"``; per pixel, ``"trilinear"``,
  the one that meets the precision checks of ``supersample=3``: ``tests/test_patterns.py``,
  ``tests/test_sim_render.py``) with three photometries:

  - ``none``: geometry only (ray-plane homography on the lattice, maps, ``cv2.remap``, averaging);
  - ``item 4``: what the issue's item 4 names: point light, cos^4 vignetting, auto exposure, the
    circular field of view, blur 0.8 px and sensor noise 2 DN (the study's "clean" condition without
    its JPEG);
  - ``clean``: the same plus JPEG q90 (the "clean" condition: the frame as a video link delivers it);
* the oblique scope at a head angle (``ImageRotation`` camera, and a tilted axis through its exact
  ``RayModel``): the cached lattice is looked up bilinearly at ``H^-1 u``.

Times: CPU time per frame (``time.process_time``, one OpenCV thread, BLAS pinned to one thread by
``benchmarks/__main__``), median and minimum over ``repeats`` (31) frames, the configurations timed
round-robin (``benchmarks._timing.interleaved_ms``) so that a noisy spell of the shared machine slows
them alike; contention still inflates the median, the minimum is the better estimate of the cost.
The last rows are wall-clock latency with OpenCV on all cores (``cv2.remap``, ``cv2.resize`` and the
blur run in parallel; the numpy steps do not). ``ratio_to_target`` is median / 20 ms, ``min_ratio``
minimum / 20 ms: on this shared VM the median of the same row moves by 20 % between runs, the
minimum by 5 %.

Run: ``python -m benchmarks.bench_render`` (or ``make bench``).
"""

from __future__ import annotations

import math
import sys
import time

import cv2
import numpy as np

from benchmarks._timing import interleaved_ms, opencv_single_thread
from endolab import se3
from endolab.patterns import CharucoBoard
from endolab.sim import endoscopes as E
from endolab.sim import render as R
from endolab.sim.rays import RayModel

TARGET_MS = 20.0
PHOTOMETRY_NOTES = {
    "none": "geometry only",
    "item 4": "lighting, vignetting, fov, blur 0.8, noise 2 DN",
    "clean": "item 4 + JPEG q90",
}


def _pose(pattern, angles_deg=(20.0, 25.0, 10.0), distance_mm: float = 85.0) -> np.ndarray:
    """``T_cam_grid``: the camera ``distance_mm`` in front of the pattern's centre, turned by
    ``angles_deg``."""
    p = pattern.points_grid
    centre = (p.max(axis=0) + p.min(axis=0)) / 2
    Rm = se3.exp_so3(np.radians(angles_deg))
    return se3.from_R_t(Rm, -Rm @ centre + np.array([0.0, 0.0, distance_mm]))


def _row(name, supersample, photometry, median_ms, min_ms, repeats, note="") -> dict:
    return {
        "name": name,
        "supersample": supersample,
        "photometry": photometry,
        "median_ms": median_ms,
        "min_ms": min_ms,
        "n": repeats,
        "target_ms": TARGET_MS,
        "ratio_to_target": median_ms / TARGET_MS,
        "min_ratio": min_ms / TARGET_MS,
        "note": note,
    }


def run(repeats: int = 31) -> list[dict]:
    """Time the renderer (see the module docstring); one row per configuration."""
    with opencv_single_thread():
        rows = _rows(repeats)
    return rows + _wall_rows(repeats)


def _plate_frame():
    """``frame(camera=paper 000's, **options) -> image`` of the benchmark's scene, the clean condition's
    options, and the texture (read-only, as ``render_pattern``'s cached textures: the renderer may keep
    its transpose and pyramid)."""
    plate = CharucoBoard.endoscope_plate()
    preset = R.PRESETS["paper000"]
    T = _pose(plate)
    ppm = R.texture_px_per_mm(plate.size_mm, preset.camera, T)
    tex, T_tex = plate.texture(ppm)
    tex.setflags(write=False)
    photo = {**preset.options("clean"), "rng": np.random.default_rng(0)}

    def frame(camera=preset.camera, **kw):
        return R.render_plane(tex, ppm, camera, T, T_texture_grid=T_tex, **kw)

    return frame, photo, tex


def _wall_rows(repeats: int) -> list[dict]:
    frame, photo, _ = _plate_frame()
    photometries = {"item 4": {**photo, "jpeg_quality": None}, "clean": photo}
    fns = {
        (ss, name): (lambda ss=ss, kw=kw: frame(supersample=ss, **kw))
        for ss in ("trilinear", 3)
        for name, kw in photometries.items()
    }
    note = f"wall clock, OpenCV threads {cv2.getNumThreads()}"
    times = interleaved_ms(fns, repeats, clock=time.perf_counter)
    return [
        _row("1280 x 720 frame, all cores", ss, name, *times[ss, name], repeats, note) for ss, name in fns
    ]


def _rows(repeats: int) -> list[dict]:
    frame, photo, tex = _plate_frame()
    cam = R.PRESETS["paper000"].camera
    R.clear_ray_cache()
    t0 = time.process_time()
    frame(supersample=3, **photo)
    first = 1e3 * (time.process_time() - t0)
    rows = [
        _row(
            "first frame (ray lattice of a new camera + render)",
            3,
            "clean",
            first,
            first,
            1,
            f"texture {tex.shape[1]} x {tex.shape[0]} px built beforehand",
        )
    ]
    frame(supersample="mip")  # builds the texture's mip pyramid (cached)
    first_mip = 1e3 * (time.process_time() - t0) - first
    rows.append(_row("first mip frame (pyramid + render)", "mip", "none", first_mip, first_mip, 1))
    photometries = {"none": {}, "item 4": {**photo, "jpeg_quality": None}, "clean": photo}
    fns = {
        ("1280 x 720 frame", ss, name, PHOTOMETRY_NOTES[name]): (
            lambda ss=ss, kw=kw: frame(supersample=ss, **kw)
        )
        for ss in ("trilinear", "mip", 1, 2, 3)
        for name, kw in photometries.items()
    }
    rotated = E.OBLIQUE_30.camera_at(math.radians(70.0)).camera
    tilt, az = E.axis_tilt_for_decentre([15.0, 0.0], cam)
    tilted = E.oblique_scope(30.0, axis_tilt_rad=tilt, axis_tilt_azimuth_rad=az)
    rays = RayModel.oblique(tilted, math.radians(70.0))
    for ss in ("trilinear", 3):
        key = ("oblique, head at 70 deg (ImageRotation)", ss, "clean", "bilinear lattice lookup")
        fns[key] = lambda ss=ss: frame(rotated, supersample=ss, **photo)
        key = ("oblique, tilted axis (exact RayModel)", ss, "clean", "O_IMG decentred 15 px")
        fns[key] = lambda ss=ss: frame(rays=rays, supersample=ss, **photo)
    times = interleaved_ms(fns, repeats)
    rows += [_row(name, ss, ph, *times[name, ss, ph, note], repeats, note) for name, ss, ph, note in fns]
    return rows


if __name__ == "__main__":
    from benchmarks.__main__ import _print_table

    _print_table("bench_render", run(int(sys.argv[1]) if len(sys.argv) > 1 else 31))
