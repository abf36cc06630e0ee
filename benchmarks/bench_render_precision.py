"""What each sampling mode costs in corner precision (the other half of ``bench_render``'s speeds).

Noise-free renders of the ChArUco endoscope plate through two cameras (``FORWARD_0`` and paper 000's
1280 x 720 ``OBLIQUE_30`` frame) at six poses (70-100 mm, tilted up to 40 deg, rolled up to 200 deg),
detected by ``endolab.patterns`` and solved by PnP (:func:`endolab.sim.fidelity.sampling_precision`).
Rows, per ``supersample``: corners found, the largest per-axis mean error (bias), the rms and 99th
percentile of the corner error against the projected truth (px), and the worst PnP error against the
true pose (issue 3's check: 0.05 mm / 0.02 deg).

Run: ``python -m benchmarks render_precision`` (or ``make bench``).
"""

from __future__ import annotations

import cv2

from benchmarks.bench_render import _pose
from endolab.patterns import CharucoBoard
from endolab.sim import endoscopes as E
from endolab.sim import render as R
from endolab.sim.fidelity import sampling_precision

POSES = [(20, -15, 10, 80), (0, 0, 0, 90), (30, 20, -40, 70), (-25, 10, 100, 100), (10, 35, 200, 85)]
POSES += [(-35, -20, -150, 75)]  # (rx, ry, rz) deg, distance mm


def run() -> list[dict]:
    """One row per sampling mode (module docstring)."""
    plate = CharucoBoard.endoscope_plate()
    cameras = (E.FORWARD_0.camera, R.PRESETS["paper000"].camera)
    views = [(cam, _pose(plate, angles, d)) for cam in cameras for *angles, d in POSES]
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return sampling_precision(plate, views).to_dict("records")
    finally:
        cv2.setNumThreads(threads)


if __name__ == "__main__":
    from benchmarks.__main__ import _print_table

    _print_table("bench_render_precision", run())
