"""The papers' live runs over OpenIGTLink: paper 001's protocol from the PlusServer stand-in (``PlusPeer``:
its tracked frames and its IMAGE stream, 127.0.0.1, a free port, stopping by itself), and the settings
each experiment takes (``igtl``, ``igtl_names``, ``igtl_image``) refused where they do not fit.

The truth is the sender's: at capture ``k`` the peer sends the scope's marker at ``x = k`` mm and the
``k``-th rendered view of the board; each capture must hold that pose (float32 on the wire) and the
corners detected in that view.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from endolab import se3
from endolab.errors import InputError
from endolab.experiments import board_motion as bm
from endolab.experiments.board_motion.simulation import detect_corners
from endolab.io.igtl import PlusPeer

SMALL = bm.Params(n_intrinsic_views=3, n_trials=1, n_poses=3, n_eval_poses=1, layouts=("layout 1",))
NAMES = {"ScopeToTracker": "scope", "BoardToTracker": "gridmarker"}


def _at(x_mm: float) -> np.ndarray:
    return se3.from_R_t(se3.exp_so3([0.0, 0.0, 0.3]), [x_mm, 0.0, -1400.0])


class _Operator:
    """Sets capture ``k`` up on the peer before each capture (a new pose, a new view) and waits until the
    peer has sent it: what an operator does before pressing Enter."""

    def __init__(self, views):
        self.views, self.k, self.lock = views, 0, threading.Lock()

    def pose(self, _t_s: float) -> np.ndarray:
        with self.lock:
            return _at(float(self.k))

    def image(self, _t_s: float) -> np.ndarray:
        with self.lock:
            return self.views[self.k]

    def __call__(self, step) -> None:
        with self.lock:
            self.k = step.taken
        time.sleep(0.15)  # > 2 image periods (20 fps) and 7 tracker periods (50 Hz)


def test_paper_001_live_over_openigtlink_captures_what_the_peer_sent(tmp_path, tol):
    V = bm.relative_views(SMALL, np.random.default_rng(5), 11)
    views = [bm.render_view(SMALL, T, np.random.default_rng([5, i])) for i, T in enumerate(V)]
    op = _Operator(views)
    poses = {"ScopeToTracker": op.pose, "BoardToTracker": lambda t: _at(-100.0)}
    peer = PlusPeer(poses, rate_hz=50.0, image=op.image, fps=20.0, duration_s=10.0).start()
    try:
        path = bm.acquire_live(
            SMALL, igtl=peer.address, igtl_names=NAMES, igtl_image="Image_Reference", out=tmp_path, trigger=op
        )
    finally:
        peer.stop()
    rs = bm.load_session(path)
    assert rs.manifest["devices"]["igtl0"]["source"] == "openigtlink"
    board = rs.captures[("layout 1", "board", 0)]  # captures 8-10 of the protocol
    np.testing.assert_allclose(board.T_tracker_scope[:, 0, 3], [8.0, 9.0, 10.0], atol=tol.bx_trans_mm)
    np.testing.assert_allclose(board.T_tracker_gridmarker[:, 0, 3], -100.0, atol=tol.bx_trans_mm)
    for k, uv in zip((8, 9, 10), board.uv, strict=True):  # the k-th view, lossless on the wire
        np.testing.assert_allclose(uv, detect_corners(SMALL, views[k]), atol=1e-4)  # stored to 4 decimals
    assert np.isfinite(rs.intrinsic_uv).all() and rs.intrinsic_uv.shape == (3, 20, 2)


def test_the_live_settings_over_openigtlink_are_refused_where_they_do_not_fit(tmp_path):
    from endolab.experiments import oblique as ob
    from endolab.experiments.progressive import sources

    with pytest.raises(InputError, match="igtl= is the tracker: drop tracker="):
        bm.acquire_live(SMALL, tracker="socket://127.0.0.1:9", igtl="127.0.0.1:9", camera=0, out=tmp_path)
    with pytest.raises(InputError, match="igtl_image= is the camera"):
        bm.acquire_live(SMALL, igtl="127.0.0.1:9", igtl_image="Image_Reference", camera=0, out=tmp_path)
    with pytest.raises(InputError, match="are for a live run over OpenIGTLink: give igtl='host:port'"):
        bm.acquire_live(SMALL, tracker="x", igtl_names=NAMES, camera=0, out=tmp_path)
    with pytest.raises(InputError, match="igtl= is the tracker: drop tracker_url="):
        ob.run(ob.Params(), "live", igtl="127.0.0.1:9", tracker_url="socket://127.0.0.1:9")
    with pytest.raises(InputError, match="for source='live'"):
        ob.run(ob.Params(), "simulate", igtl="127.0.0.1:9")
    with pytest.raises(InputError, match="needs the scope's camera too"):
        ob.run(ob.Params(), "live", igtl="127.0.0.1:9")
    with pytest.raises(InputError, match="needs the stereo camera too"):
        sources.acquire(sources.Params(), "live", igtl="127.0.0.1:9")
