"""The OpenIGTLink client and sources against the PlusServer stand-in and against pyigtl's own server.

Truth is the peer's: its trajectories at the sample times (message ID ``m`` of a tool is tracker frame
``m - 1``, sent at ``t = (m - 1) / rate_hz``), its lost-tool intervals, its images and its send log.
Servers listen on 127.0.0.1, port 0, and stop by themselves after a second or two.
"""

import signal
import socket
import time

import numpy as np
import pyigtl
import pytest

from endolab import se3
from endolab.acquire import IgtlTrackerSource, IgtlVideoSource, igtl_sources
from endolab.errors import DeviceError, InputError
from endolab.io.igtl import IgtlClient, IgtlServer, PlusPeer, parse_host_port
from endolab.io.igtl.client import END
from endolab.io.tracking import EndOfStream
from endolab.sim.motions import Trajectory

NAMES = {"ProbeToReference": "scope", "StylusToReference": "stylus", "GridToReference": "gridmarker"}
RATE, DURATION = 100.0, 0.5
N = round(RATE * DURATION)  # tracked frames the peer sends


def _trajectories(rng):
    return {name: Trajectory([0.0, 2.0], se3.random_T(rng, 2, max_trans_mm=400)) for name in NAMES}


def _peer(rng, **options) -> PlusPeer:
    options = {"rate_hz": RATE, "duration_s": DURATION, **options}
    return PlusPeer(_trajectories(rng), **options).start()


def _drain(tracker) -> list:
    with tracker:
        return list(tracker)  # until EndOfStream: the peer ends with STATUS 19


def _check_poses(frames, peer, tol, clock_tool=None):
    """Every OK pose equals the peer's trajectory at its sample time (from the message ID of the tool, or
    of ``clock_tool`` when the peer leaves lost tools out); lost ones are the peer's lost ones."""
    n_ok = 0
    for f in frames:
        for device, tool in NAMES.items():
            i = f.index(tool)
            t_s = (f.frame[f.index(clock_tool or tool)] - 1) / RATE
            truth = peer.poses[device](t_s)
            if peer.lost_at(device, t_s):
                assert f.state[i] == "MISSING" and np.isnan(f.pose(tool)).all()
            else:
                assert f.state[i] == "OK"
                assert se3.trans_err_mm(f.pose(tool), truth) < tol.bx_trans_mm  # float32 on the wire
                assert se3.rot_err_deg(f.pose(tool), truth) < tol.bx_rot_deg
                n_ok += 1
    return n_ok


def test_tracker_frames_hold_every_message_with_the_senders_status(rng, tol):
    lost = {"StylusToReference": [(0.2, 0.35)]}
    peer = _peer(rng, lost=lost, clock_offset_s=2.5)
    tracker = IgtlTrackerSource(peer.address, NAMES)
    frames = _drain(tracker)
    assert peer.join(5) and peer.error is None
    assert len(frames) == N  # one frame per tracked frame: none lost, none split
    for k, f in enumerate(frames):
        assert f.tools == tuple(NAMES.values()) and (f.frame == k + 1).all()  # message IDs without a gap
        assert f.t_tx_ns <= f.t_rx_ns and f.reply == "TRANSFORM"
    assert _check_poses(frames, peer, tol) == len(frames) * 3 - 15  # 0.15 s of one tool at 100 Hz lost
    events = tracker.drain_events()
    changes = [(e["detail"]["tool"], e["detail"]["state"]) for e in events if e["type"] == "tool_state"]
    assert changes == [("stylus", "MISSING"), ("stylus", "OK")]
    fit = tracker.link.client.clock.estimate() if tracker.link.client else None
    assert fit is None  # the connection is closed once the source stopped


def test_clock_offset_is_estimated_from_the_senders_timestamps(rng):
    peer = _peer(rng, clock_offset_s=-3.25)
    tracker = IgtlTrackerSource(peer.address, NAMES)
    with tracker:
        for _ in range(N - 10):
            tracker.poll()
        fit = tracker.clock_fit()
        assert tracker.describe()["clock_offset"]["kind"] == "igtl_offset"
    peer.stop()
    # the peer's clock is 3.25 s behind the host's; the estimate is late by the minimum delay only
    assert -3.25 - 0.02 < fit.sender_minus_host_s <= -3.25 + 1e-3
    assert fit.n >= 3 * (N - 10) and 0 <= fit.spread_median_ns <= fit.spread_p95_ns


def test_tools_left_out_by_send_valid_only_are_missing_and_position_messages_read_alike(rng, tol):
    lost = {"ProbeToReference": [(0.1, 0.3)]}
    peer = _peer(rng, lost=lost, send_valid_only=True, kind="POSITION")
    frames = _drain(IgtlTrackerSource(peer.address, NAMES))
    assert len(frames) == N and {f.reply for f in frames} == {"POSITION"}
    gone = [f for f in frames if f.state[0] == "MISSING"]
    assert len(gone) == 20 and all(f.frame[0] == -1 for f in gone)  # not sent at all: no message ID
    for f in frames:
        if f.state[0] == "MISSING":
            f = type(f)(
                **{**f.__dict__, "frame": np.where(f.frame < 0, f.frame[1], f.frame), "T_tracker_tool": None}
            )
    ok = [f for f in frames if f.state[0] == "OK"]
    assert _check_poses([f for f in ok if (f.frame == f.frame[1]).all()], peer, tol) > 0


def test_video_frames_are_bgr_of_the_senders_grey_and_rgb_images(rng):
    for shape in ((23, 37), (31, 17, 3)):
        images = [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(4)]
        peer = _peer(rng, image=lambda t, im=images: im[int(round(t * 30)) % 4], fps=30.0, duration_s=0.5)
        tracker, video = igtl_sources(peer.address, NAMES, cam="endo")
        with tracker, video:
            got = [(video.read(), video.last_message_id) for _ in range(15)]
            with pytest.raises(EndOfStream, match="ended its stream"):
                video.read()  # the peer sent 0.5 s of 30 fps, then STATUS 19
            assert len(_drain(tracker)) == N
        for k, (f, mid) in enumerate(got):
            assert mid == k + 1 and f.cam == "endo" and f.t_grab_ns <= f.t_retrieve_ns
            sent = images[int(round((mid - 1) / 30 * 30)) % 4]
            want = np.repeat(sent[..., None], 3, axis=2) if sent.ndim == 2 else sent[..., ::-1]
            assert f.image.shape == (*shape[:2], 3) and np.array_equal(f.image, want)


def test_without_the_v2_query_plus_answers_in_header_v1_and_the_identity_marks_a_lost_tool(rng):
    peer = _peer(rng, lost={"GridToReference": [(0.0, 0.2)]})
    tracker = IgtlTrackerSource(peer.address, NAMES, handshake=False)
    frames = _drain(tracker)  # ends with an EndOfStream as well: STATUS 19 needs no metadata
    assert len(frames) == N and all((f.frame == -1).all() for f in frames)  # v1: no message IDs
    assert [f.state[2] for f in frames[:21]] == ["MISSING"] * 20 + ["OK"]


def test_the_client_counts_every_message_and_reports_gaps(rng):
    peer = _peer(rng, image=lambda t: np.zeros((8, 8), np.uint8))
    client = IgtlClient("127.0.0.1", peer.port)
    q, images = client.transforms(), client.images("Image_Reference")
    with client:
        n = 0
        while q.get(timeout=5) is not END:
            n += 1
    sent = peer.log
    assert n == len(sent[sent[:, 0] < 3]) == 3 * N and images.qsize() == 15 + 1  # 15 images and END
    stats = client.stats()
    assert stats["streams"]["TRANSFORM ProbeToReference"] == {"n": 50, "gaps": 0}
    assert stats["crc_errors"] == stats["damaged"] == 0 and client.ended and client.error is None
    with IgtlServer(0, header_version=2) as server:  # a sender whose message IDs skip 3..5
        client = IgtlClient("127.0.0.1", server.port)
        q = client.transforms()
        with client:
            assert server.wait_for_client(5)
            for mid in (1, 2, 6):
                server.send_transform("ToolToReference", np.eye(4), message_id=mid)
            assert [q.get(timeout=5).message_id for _ in range(3)] == [1, 2, 6]
    assert client.stats()["streams"]["TRANSFORM ToolToReference"] == {"n": 3, "gaps": 3}
    assert [e["detail"] for e in client.drain_events() if e["type"] == "gap"] == [
        {"device": "ToolToReference", "message": "TRANSFORM", "after": 2, "next": 6}
    ]


def test_client_reads_pyigtls_own_server(rng):
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}  # pyigtl replaces them
    server = pyigtl.OpenIGTLinkServer(port=0, local_server=True)
    try:
        tracker, video = igtl_sources(f"127.0.0.1:{server.server_address[1]}", {"ToolToReference": "scope"})
        T = se3.random_T(rng, 5, max_trans_mm=200)
        image = rng.integers(0, 256, (1, 12, 20, 3), dtype=np.uint8)
        with tracker, video:
            t_end = time.monotonic() + 5
            while not server.is_connected() and time.monotonic() < t_end:
                time.sleep(0.01)
            for k in range(5):
                server.send_message(pyigtl.TransformMessage(T[k], device_name="ToolToReference"), wait=True)
            server.send_message(pyigtl.ImageMessage(image, device_name="Image_Reference"), wait=True)
            frames = [tracker.poll() for _ in range(5)]
            frame = video.read()
    finally:
        server.stop()
        for s, h in handlers.items():
            signal.signal(s, h)
    for k, f in enumerate(frames):
        assert f.state == ("OK",) and se3.trans_err_mm(f.pose("scope"), T[k]) < 1e-3
    assert np.array_equal(frame.image, image[0, ..., ::-1])


def test_errors_name_what_to_change(rng):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens there once closed
    with pytest.raises(DeviceError, match="cannot connect .* is PlusServer running"):
        IgtlTrackerSource(f"127.0.0.1:{port}").start()
    peer = _peer(rng)
    tracker = IgtlTrackerSource(peer.address, {"NeedleToReference": "needle"}, timeout_s=0.3)
    with tracker, pytest.raises(DeviceError, match=r"it sends \['GridToReference', 'ProbeToReference'"):
        tracker.poll()
    assert any(e["type"] == "ignored_device" for e in tracker.drain_events())
    peer.stop()
    with pytest.raises(InputError, match="HOST:PORT"):
        parse_host_port("127.0.0.1:99999")
    assert parse_host_port("plus.local") == ("plus.local", 18944)
    with pytest.raises(InputError, match="its own tool name"):
        IgtlTrackerSource("127.0.0.1", {"A": "scope", "B": "scope"})
    with pytest.raises(InputError, match="not started"):
        IgtlVideoSource("127.0.0.1").read()
