"""Corner sets on rendered images: what the detectors return on the fixed set of rendered views of
``tests/helpers/rendered_views.py`` (the papers' stills and frames, the endoscope cases), against the table
recorded before the saddle-point graph became ``Chessboard.detect``'s default (issue 17).

* ``seed="sb"`` and every ChArUco detection: bit for bit the same corners; ``seed="saddle"`` too, except
  on paper 001's two stills, where it now finds all 20 corners (16 and 17 before, and relative ids on the
  capture) since the X-junction test's edge samples look half a pixel across the edge
  (:data:`~endolab.patterns.lattice.EDGE_SLACK_PX`): the default's ids, each within 0.025 px of its corner.
* The default chessboard detector on whole boards (paper 001's two stills, paper 002's checkerboard pair,
  the 9 x 6 board through a pinhole and a distorting lens): the same corners with the same ids, each
  within 0.025 px of where it was (cornerSubPix stops within its 0.005 px tolerance of a start that now
  comes from the graph instead of the grown lattice; the largest move is 0.021 px, on paper 001's
  intrinsics still).
* The default on the partial endoscope views of the 40 x 40 board: relative ids as before, within 5 % of
  the corners (556 -> 578 and 723 -> 721); their labels are checked against the truth in
  ``tests/test_patterns.py``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from endolab.patterns import Chessboard
from tests.helpers import rendered_views as rv

pytestmark = pytest.mark.slow  # renders and detects 13 views (about 10 s)

BEFORE = json.loads(rv.TABLE.read_text())
POINTS_BEFORE = np.load(rv.TABLE.parent / "rendered_default_before.npz")
WHOLE_BOARDS = (
    "p001_capture",
    "p001_intrinsics",
    "p002_boardleft",
    "p002_boardright",
    "chess9x6_pinhole",
    "chess9x6_radtan_tri",
)
MOVE_PX = 0.025


@pytest.fixture(scope="module")
def now():
    views = rv.views()
    table, dets = {}, {}
    for name, pattern, image, calls in views:
        for call, kwargs in calls.items():
            det = pattern.detect(image, **kwargs)
            table[f"{name}/{call}"] = rv.digest(det)
            dets[f"{name}/{call}"] = det
    kinds = {name: isinstance(pattern, Chessboard) for name, pattern, _, _ in views}
    return table, dets, kinds


def test_the_stored_points_are_the_recorded_detections():
    for name in WHOLE_BOARDS:
        ids, uv = POINTS_BEFORE[f"{name}__ids"], POINTS_BEFORE[f"{name}__uv"]
        digest = BEFORE[f"{name}/default"]
        assert len(ids) == digest["n"]
        assert (
            rv.hashlib.sha256(np.ascontiguousarray(uv, np.float64).tobytes()).hexdigest()[:16]
            == digest["points"]
        )


def test_explicit_seeds_and_charuco_are_bit_for_bit_unchanged(now):
    table, _, kinds = now
    assert set(table) == set(BEFORE)
    same = [k for k in BEFORE if not (kinds[k.split("/")[0]] and k.endswith("/default"))]
    more = ["p001_capture/saddle", "p001_intrinsics/saddle"]
    assert len(same) == 22  # 16 explicit-seed calls on 8 chessboard views, 6 ChArUco detections
    assert {k: table[k] for k in same if k not in more} == {k: BEFORE[k] for k in same if k not in more}
    for k in more:  # every corner now (it was 16 and 17 of 20)
        assert (table[k]["n"], BEFORE[k]["n"]) in ((20, 16), (20, 17))


def test_the_saddle_seed_now_finds_the_whole_board_where_the_default_does(now):
    _, dets, _ = now
    for name in ("p001_capture", "p001_intrinsics"):
        det = dets[f"{name}/saddle"]
        before = dets[f"{name}/default"]  # the whole board, within 0.025 px of the recorded default
        assert det.n_corners == 20 and set(det.ids) == set(before.ids)
        assert np.abs(det.image_points - before.image_points).max() < MOVE_PX


@pytest.mark.parametrize("name", WHOLE_BOARDS)
def test_default_detector_keeps_whole_boards_within_a_fortieth_of_a_pixel(now, name):
    table, dets, _ = now
    key = f"{name}/default"
    assert {k: table[key][k] for k in ("n", "absolute", "ids")} == {
        k: BEFORE[key][k] for k in ("n", "absolute", "ids")
    }
    move = np.abs(dets[key].image_points - POINTS_BEFORE[f"{name}__uv"]).max()
    assert move < MOVE_PX


@pytest.mark.parametrize("name", ["scope_chess39", "scope_chess39_sublattice"])
def test_default_detector_on_partial_scope_views(now, name):
    table, _, _ = now
    key = f"{name}/default"
    assert not table[key]["absolute"] and not BEFORE[key]["absolute"]
    assert abs(table[key]["n"] - BEFORE[key]["n"]) <= 0.05 * BEFORE[key]["n"]
