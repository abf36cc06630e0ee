"""Publishing to 3D Slicer: ``IgtlSender`` pushing to a server and ``calibrate --publish`` /
``--publish-port``, received by pyigtl (its server stands in for Slicer's OpenIGTLinkIF server connector,
its client for a client connector). 127.0.0.1, free ports; everything stops by itself.

The truth is the calibration file just written (each transform must arrive as written, to float32) and
the poses the PlusServer stand-in sent.
"""

from __future__ import annotations

import signal
import socket

import numpy as np
import pyigtl
import pytest

from endolab import se3
from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.errors import DeviceError
from endolab.io.calibration_files import read_calibration
from endolab.io.igtl import IgtlSender, PlusPeer
from tests.helpers.cli import one_error_line
from tests.helpers.pivot_motion import pivot_pose, write_pivot_file


@pytest.fixture
def slicer_server():
    """pyigtl's server on a free port (it takes SIGINT/SIGTERM over: given back afterwards)."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    server = pyigtl.OpenIGTLinkServer(port=0)
    try:
        yield server, f"127.0.0.1:{server.server_address[1]}"
    finally:
        server.stop()
        for s, h in saved.items():
            signal.signal(s, h)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _check_received(got, T, tol) -> None:
    M = np.asarray(got.matrix, float)
    assert se3.trans_err_mm(M, T) < tol.bx_trans_mm and se3.rot_err_deg(M, T) < tol.bx_rot_deg


def test_the_sender_pushes_transforms_and_images_to_a_server(slicer_server, rng, tol):
    server, address = slicer_server
    T = se3.random_T(rng, max_trans_mm=300)
    bgr = rng.integers(0, 256, (9, 13, 3), dtype=np.uint8)
    with IgtlSender(address) as sender:
        assert sender.send_transforms({"T_scope_cam": T}) == ["T_scope_cam"]
        got = server.wait_for_message("T_scope_cam", timeout=5)
        sender.send_image("endoscope", bgr)
        img = server.wait_for_message("endoscope", timeout=5)
    assert got.header_version == 2 and got.metadata["TransformStatus"] == "OK"
    _check_received(got, T, tol)
    assert np.array_equal(img.image, bgr[None, ..., ::-1])  # sent as RGB
    with pytest.raises(DeviceError, match=r"127.0.0.1:9 to publish .* connector of type server on port 9"):
        IgtlSender("127.0.0.1:9").start()


def test_calibrate_publishes_each_transform_of_the_file_to_slicers_server(
    slicer_server, tmp_path, tol, capsys
):
    server, address = slicer_server
    out = tmp_path / "tip.json"
    argv = [
        "calibrate",
        "pivot",
        "--plus-file",
        str(write_pivot_file(tmp_path / "p.seq.mha")),
        "--out",
        str(out),
    ]
    assert main([*argv, "--publish", address, "--quiet"]) == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert f"published T_tool_tip, T_tracker_pivot over OpenIGTLink to {address}" in text
    for name, T in read_calibration(out).transforms.items():
        _check_received(server.wait_for_message(name, timeout=5), T, tol)


# pyigtl's client drops the socket of each failed connection attempt without closing it: a warning of its own
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_calibrate_publishes_to_a_client_and_says_when_none_came(tmp_path, tol, capsys):
    path = str(write_pivot_file(tmp_path / "p.seq.nrrd"))
    port = _free_port()
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)  # retries until endolab listens
    try:
        argv = ["calibrate", "pivot", "--plus-file", path, "--publish-port", str(port), "--quiet"]
        assert main([*argv, "--out", str(tmp_path / "a.json")]) == 0, capsys.readouterr().err
        got = client.wait_for_message("T_tool_tip", timeout=5)
    finally:
        client.stop()
    _check_received(got, read_calibration(tmp_path / "a.json").transforms["T_tool_tip"], tol)
    assert f"to the client of 127.0.0.1:{port}" in capsys.readouterr().out
    argv = ["calibrate", "pivot", "--plus-file", path, "--publish-port", str(_free_port())]
    assert (
        main([*argv, "--publish-wait", "0.2", "--out", str(tmp_path / "b.json"), "--quiet"]) == EXIT["device"]
    )
    one_error_line(capsys, "b.json is written, but nothing was published: no OpenIGTLink client connected")
    assert (tmp_path / "b.json").is_file()
    assert main([*argv[:-2], "--publish", "127.0.0.1:9", "--out", str(tmp_path / "c.json")]) == EXIT["device"]
    one_error_line(capsys, "cannot connect to an OpenIGTLink server at 127.0.0.1:9 to publish")
    assert not (tmp_path / "c.json").exists()  # refused before any work


def test_a_live_recording_streams_the_tools_poses(slicer_server, tmp_path, tol, capsys):
    server, address = slicer_server
    peer = PlusPeer({"StylusToReference": pivot_pose}, rate_hz=50.0, duration_s=3.0).start()
    argv = ["calibrate", "pivot", "--igtl", peer.address, "--igtl-name", "StylusToReference=pointer"]
    try:
        argv += ["--duration", "1", "--publish", address, "--out", str(tmp_path / "tip.json"), "--quiet"]
        assert main(argv) == 0, capsys.readouterr().err
    finally:
        peer.stop()
    live = server.wait_for_message("T_tracker_pointer", timeout=5)
    t_s = np.linspace(0.0, 3.0, 151)  # the peer's frames (50 Hz): the one received is one of them
    err = [se3.trans_err_mm(np.asarray(live.matrix, float), pivot_pose(t)) for t in t_s]
    assert min(err) < tol.bx_trans_mm
    assert "published T_tool_tip, T_tracker_pivot" in capsys.readouterr().out
