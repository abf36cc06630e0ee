"""endolab's OpenIGTLink server, read by pyigtl's own client and by endolab's (header v1 and v2).

pyigtl's client never sends a message, so the server answers it in header v1, as PlusServer would; endolab's
client announces v2 and gets PlusServer's status metadata. Servers listen on 127.0.0.1, port 0.
"""

import time

import numpy as np
import pyigtl
import pytest

from endolab import se3
from endolab.acquire import IgtlTrackerSource
from endolab.errors import DeviceError, InputError
from endolab.io.igtl import IgtlServer


def _wait(predicate, timeout_s: float = 5.0) -> bool:
    t_end = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < t_end:
        time.sleep(0.005)
    return predicate()


def test_pyigtls_client_receives_transforms_and_images(rng, tol):
    T = se3.random_T(rng, max_trans_mm=300)
    grey = rng.integers(0, 256, (24, 40), dtype=np.uint8)
    bgr = rng.integers(0, 256, (9, 13, 3), dtype=np.uint8)
    with IgtlServer(0) as server:
        client = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port=server.port)
        try:
            assert server.wait_for_client(5)
            assert server.send_transform("T_tracker_cam", T) is not None
            got = client.wait_for_message("T_tracker_cam", timeout=5)
            server.send_image("endo_grey", grey)
            got_grey = client.wait_for_message("endo_grey", timeout=5)
            server.send_image("endo", bgr)
            got_rgb = client.wait_for_message("endo", timeout=5)
        finally:
            client.stop()
    assert got.header_version == 1 and got.metadata == {}  # v1: the client never spoke v2
    assert se3.trans_err_mm(np.asarray(got.matrix, float), T) < tol.bx_trans_mm
    assert se3.rot_err_deg(np.asarray(got.matrix, float), T) < tol.bx_rot_deg
    assert abs(got.timestamp - time.time()) < 10  # UTC, as Slicer and PlusServer stamp
    assert np.array_equal(got_grey.image, grey[None])
    assert np.array_equal(got_rgb.image, bgr[None, ..., ::-1])  # sent as RGB


def test_endolabs_client_gets_v2_with_plus_status_and_a_status_reply(rng, tol):
    T = se3.random_T(rng, max_trans_mm=300)
    with IgtlServer(0) as server:
        tracker = IgtlTrackerSource(f"127.0.0.1:{server.port}", {"T_tracker_cam": "cam"}, group_timeout_s=0.0)
        with tracker:
            assert server.wait_for_client(5)
            assert _wait(
                lambda: tracker.client.last_status is not None
            )  # the GET_STATUS reply: v2 from now on
            server.send_transform("T_tracker_cam", T, message_id=5)
            server.send_transform("T_tracker_cam", T, status="OUT_OF_VIEW", message_id=6)
            ok, lost = tracker.poll(), tracker.poll()
        events = []  # the server sees the client go a moment after it closed
        gone = lambda: events.extend(server.drain_events()) or "client_gone" in [e["type"] for e in events]  # noqa: E731
        assert _wait(gone)
    assert tracker.client is None and tracker.link.client is None
    assert ok.state == ("OK",) and ok.frame[0] == 5 and se3.trans_err_mm(ok.pose("cam"), T) < tol.bx_trans_mm
    assert lost.state == ("MISSING",) and lost.frame[0] == 6 and np.isnan(lost.pose("cam")).all()
    assert [e["type"] for e in events] == ["client", "client_gone"]


def test_server_refuses_what_it_cannot_send(rng):
    with IgtlServer(0) as server:
        with pytest.raises(InputError, match="at most 20 bytes"):
            server.send_transform("T_tracker_cam_refined_by_axbyc", np.eye(4))
        with pytest.raises(InputError, match="rigid|rotation|orthonormal"):
            server.send_transform("T", np.diag([2.0, 1.0, 1.0, 1.0]))
        with pytest.raises(InputError, match="uint8"):
            server.send_image("img", np.zeros((4, 4), np.float32))
        assert server.send_transform("T", np.eye(4)) is None  # no client: nothing sent
        taken = server.port
        with pytest.raises(DeviceError, match="cannot listen"):
            IgtlServer(taken).start()
    with pytest.raises(InputError, match="header_version"):
        IgtlServer(0, header_version=3)
