"""A fixed set of rendered views and the detector calls the papers and tests make on them, with a digest of
each result: ``tests/test_detection_keep.py`` compares today's detections with the table stored in
``tests/data/rendered_detections.json`` (written by ``python -m tests.helpers.rendered_views --write``
from the code before the saddle-point graph became ``Chessboard.detect``'s default).

The views are the ones the three papers and the endoscope tests detect: paper 001's recorded stills (a
5 x 4 board of 15 mm squares), paper 002's checkerboard pair (9 x 6), two frames of paper 000's plate
video (ChArUco), the 9 x 6 board whole through a pinhole and a distorting lens, the feasibility study's
40 x 40 board of 3.2 mm squares seen partially through the scope's circular field of view (blur, noise),
the view on which SB returns a sub-lattice, and the endoscope plate rolled by 180 deg, whole and half
occluded.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from endolab import se3
from endolab.camera import CameraModel
from endolab.errors import DetectionError
from endolab.patterns import CharucoBoard, Chessboard, FovCircle
from endolab.sim.render import render_pattern

TABLE = Path(__file__).resolve().parents[1] / "data" / "rendered_detections.json"
DATA = Path(__file__).resolve().parents[2] / "data"

K = np.array([[950.0, 0.0, 640.3], [0.0, 950.0, 360.7], [0.0, 0.0, 1.0]])
PINHOLE = CameraModel(K, np.zeros(0), (1280, 720))
RADTAN = CameraModel(K, np.array([-0.25, 0.08, 4e-4, -3e-4, 0.0]), (1280, 720))
FOV = ((652.0, 371.0), 560.0)


def _pose(pattern, angles_deg, distance_mm, offset_mm=(0.0, 0.0)) -> np.ndarray:
    p = pattern.points_grid
    centre = (p.max(axis=0) + p.min(axis=0)) / 2 + np.array([offset_mm[0], offset_mm[1], 0.0])
    R = se3.exp_so3(np.radians(angles_deg))
    return se3.from_R_t(R, -R @ centre + np.array([0.0, 0.0, distance_mm]))


def views():
    """``[(name, pattern, image, calls)]``: ``calls`` maps a call's name to its ``detect`` keywords."""
    from endolab.io.session import Session

    chess_calls = {"default": {}, "sb": {"seed": "sb"}, "saddle": {"seed": "saddle"}}
    out = []
    b5 = Chessboard(5, 4, 15.0)
    s001 = Session(DATA / "board_motion_001")
    for still in ("capture", "intrinsics"):
        out.append((f"p001_{still}", b5, s001.read_still(still), chess_calls))
    b9 = Chessboard(9, 6, 25.0)
    s002 = Session(DATA / "progressive_002")
    for cam in ("boardleft", "boardright"):
        out.append((f"p002_{cam}", b9, s002.read_still(cam), chess_calls))
    s000 = Session(DATA / "oblique_000")
    plate000 = CharucoBoard(40, 40, 3.2, 2.4, "DICT_4X4_1000")
    for entry in s000.video_index("cam0")[:3]:
        out.append((f"p000_frame{entry.i}", plate000, s000.read_image("cam0", entry), {"default": {}}))
    b = Chessboard(9, 6, 5.0)
    T = _pose(b, (25, -15, 30), 120.0)
    out.append(("chess9x6_pinhole", b, render_pattern(b, PINHOLE, T), chess_calls))
    out.append(("chess9x6_radtan_tri", b, render_pattern(b, RADTAN, T, supersample="trilinear"), chess_calls))
    big = Chessboard(39, 39, 3.2)
    T = _pose(big, (10, 50, -60), 80.0, offset_mm=(-30.0, 0.0))
    img = render_pattern(
        big, RADTAN, T, fov_circle=FOV, blur_sigma_px=0.8, noise_sigma_dn=2.0, rng=np.random.default_rng(3)
    )
    out.append(("scope_chess39", big, img, chess_calls))
    T = _pose(big, (30, 10, 20), 80.0)
    img = render_pattern(
        big, RADTAN, T, fov_circle=FOV, blur_sigma_px=0.8, noise_sigma_dn=2.0, rng=np.random.default_rng(3)
    )
    out.append(("scope_chess39_sublattice", big, img, chess_calls))
    plate = CharucoBoard.endoscope_plate()
    T = _pose(plate, (20, 25, 180), 80.0, offset_mm=(15.0, -10.0))
    img = render_pattern(plate, RADTAN, T, fov_circle=FOV, blur_sigma_px=0.8, background=90)
    occluded = img.copy()
    occluded[:, 640:] = 0
    charuco_calls = {"default": {}, "fov": {"fov_mask": FovCircle(*FOV)}}
    out.append(("scope_plate_roll180", plate, img, charuco_calls))
    out.append(("scope_plate_roll180_half", plate, occluded, {"default": {}}))
    return out


def digest(det) -> dict:
    """What a detection returned, in a few comparable values."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(det.image_points, np.float64).tobytes())
    return {
        "n": int(det.n_corners),
        "absolute": bool(det.absolute_ids),
        "ids": hashlib.sha256(np.ascontiguousarray(det.ids, np.int64).tobytes()).hexdigest()[:16],
        "points": h.hexdigest()[:16],
    }


def detect_all() -> dict:
    """``{"<view>/<call>": digest or "DetectionError"}`` for every view and call."""
    table = {}
    for name, pattern, image, calls in views():
        for call, kwargs in calls.items():
            try:
                table[f"{name}/{call}"] = digest(pattern.detect(image, **kwargs))
            except DetectionError:
                table[f"{name}/{call}"] = "DetectionError"
    return table


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--write"]:
        sys.exit("the table records the detections before issue 17; rewrite it only with --write")
    TABLE.parent.mkdir(exist_ok=True)
    TABLE.write_text(json.dumps(detect_all(), indent=1, sort_keys=True) + "\n")
