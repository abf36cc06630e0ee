"""Sessions: crash-safe recording, reading, replay, alignment, and the .seq.mha / CSV interchange formats."""

import json
import signal
import subprocess
import sys
import textwrap
import time

import cv2
import numpy as np
import pytest

from endolab.acquire import (
    CaptureVideoSource,
    EmulatedTrackerSource,
    ReplayTrackerSource,
    ReplayVideoSource,
    SimulatedVideoSource,
    TrackerSource,
    align_poses_to_frames,
    export_session_seq_mha,
    record_session,
)
from endolab.errors import DataError, DeviceError, InputError
from endolab.io.seqfile import read_ndi_csv, read_seq_mha, write_ndi_csv, write_seq_mha
from endolab.io.session import Recorder, Session
from endolab.io.tracking import EndOfStream, TrackerFrame
from endolab.se3 import random_T, rot_err_deg, trans_err_mm
from endolab.sim.ndi_device import build_device
from tests.helpers.tolerances import TOL


def make_frame(seq, *, states=("OK", "MISSING"), t_ns=None):
    rng = np.random.default_rng(seq)
    q = rng.normal(size=(2, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t = rng.normal(scale=100, size=(2, 3))
    ok = np.array([s in ("OK", "OOV") for s in states])
    q[~ok], t[~ok] = np.nan, np.nan
    t_ns = 1_000_000_000 + seq * 25_000_000 if t_ns is None else t_ns
    return TrackerFrame(
        seq=seq,
        t_tx_ns=t_ns - 1000,
        t_rx_ns=t_ns,
        dev="ndi0",
        tools=("scope", "ref"),
        handles=(10, 11),
        state=tuple(states),
        q_wxyz=q,
        t_mm=t,
        error=np.where(ok, 0.25, np.nan),
        port_status=np.array([0x31, 0x31]),
        frame=np.array([8 * seq, 8 * seq]),
        system_status=0,
        reply="BX",
        dup=np.zeros(2, bool),
    )


def assert_same_frame(a, b):
    assert (a.seq, a.t_tx_ns, a.t_rx_ns, a.tools, a.handles, a.state) == (
        b.seq,
        b.t_tx_ns,
        b.t_rx_ns,
        b.tools,
        b.handles,
        b.state,
    )
    for name in ("q_wxyz", "t_mm", "error", "port_status", "frame", "dup", "T_tracker_tool"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_recorder_round_trip_is_exact(tmp_path):
    frames = [make_frame(i, states=("OK", "MISSING" if i % 3 else "OK")) for i in range(20)]
    with Recorder(tmp_path, session_id="s") as rec:
        rec.add_tracker("ndi0", profile="aurora")
        for f in frames:
            rec.write_frame(f, err_kind="indicator")
        rec.write_events([{"t_ns": 1, "dev": "ndi0", "type": "crc_error", "detail": {}}])
    s = Session(tmp_path / "s")
    assert s.closed and s.manifest["status"] == "closed" and s.manifest["counts"]["ndi0.poses"] == 40
    for a, b in zip(frames, s.tracker_frames(), strict=True):
        assert_same_frame(a, b)
    assert s.events()[0]["type"] == "crc_error"
    assert "tracker/ndi0.poses.jsonl" in s.manifest["integrity"]["files"]


def test_reader_drops_a_torn_last_line_but_not_corruption(tmp_path):
    rec = Recorder(tmp_path, session_id="s")
    for i in range(5):
        rec.write_frame(make_frame(i))
    rec.flush()
    path = tmp_path / "s" / "tracker" / "ndi0.poses.jsonl"
    with open(path, "ab") as fh:
        fh.write(b'{"seq": 5, "t_tx_ns": 12')  # the writer died here
    s = Session(tmp_path / "s")
    assert not s.closed and s.manifest["status"] == "recording"
    assert len(s.tracker_frames()) == 5
    lines = path.read_bytes().split(b"\n")
    lines[2] = b"garbage"
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(DataError, match=r"tracker/ndi0.poses.jsonl: line 3 is not valid JSON"):
        Session(tmp_path / "s").pose_records()


def test_session_folder_must_be_new_and_must_be_a_session(tmp_path):
    Recorder(tmp_path, session_id="s").close()
    with pytest.raises(InputError, match="exists"):
        Recorder(tmp_path, session_id="s")
    with pytest.raises(InputError, match="manifest.json is missing"):
        Session(tmp_path)


def test_replace_session_folder_refuses_without_force_and_keeps_the_folder(tmp_path):
    from endolab.io.session import replace_session_folder

    old = tmp_path / "s"
    old.mkdir()
    (old / "manifest.json").write_text("{}")
    with pytest.raises(InputError, match="exists; pass --force"):
        replace_session_folder(old, force=False)
    assert (old / "manifest.json").exists()  # refused: nothing lost
    assert replace_session_folder(old, force=True) == old and not old.exists()
    assert replace_session_folder(tmp_path / "new", force=False) == tmp_path / "new"
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match="is a file"):
        replace_session_folder(tmp_path / "f", force=True)
    assert (tmp_path / "f").exists()


def test_record_dataset_refuses_an_existing_folder(tmp_path, capsys):
    from endolab.cli import main

    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "keep.txt").write_text("mine")
    for paper in ("000", "001", "002"):
        assert main(["record-dataset", paper, "--out", str(tmp_path / "s"), "--quiet"]) == 3  # input
        assert "exists; pass --force" in capsys.readouterr().err
    assert (tmp_path / "s" / "keep.txt").read_text() == "mine"  # nothing lost


def test_video_segments_index_and_crc(tmp_path):
    rec = Recorder(tmp_path, session_id="v", segment_frames=4)
    rec.add_camera("cam0", width=64, height=48)
    cam = SimulatedVideoSource(
        lambda t: np.full((48, 64, 3), int(10 * t * 30) % 250, np.uint8), fps=30, n_frames=10, realtime=False
    )
    with cam:
        for f in cam:
            rec.write_video_frame("cam0", f.image, t_grab_ns=f.t_grab_ns)
    rec.write_still("cam0", np.arange(48 * 64 * 3, dtype=np.uint8).reshape(48, 64, 3), 3)
    rec.close()
    s = Session(tmp_path / "v")
    idx = s.video_index("cam0")
    assert [e.i for e in idx] == list(range(10)) and {e.seg for e in idx} == {0, 1, 2}
    assert abs(int(s.read_image("cam0", idx[9])[0, 0, 0]) - 90) <= 3  # JPEG of a flat image
    still = cv2.imread(str(s.stills("cam0")[0]))
    np.testing.assert_array_equal(still, np.arange(48 * 64 * 3, dtype=np.uint8).reshape(48, 64, 3))
    seg = tmp_path / "v" / "video" / "cam0.000001.mjpeg"
    data = bytearray(seg.read_bytes())
    data[idx[5].off - idx[4].off + 200] ^= 0xFF  # damage frame 5 (second frame of segment 1)
    seg.write_bytes(bytes(data))
    with pytest.raises(DataError, match=r"cam0.000001.mjpeg: its sha256 differs"):
        Session(tmp_path / "v").video_index("cam0")  # was: frame 5 silently dropped
    readable = Session(tmp_path / "v", damaged="readable")
    assert [e.i for e in readable.video_index("cam0")] == [0, 1, 2, 3, 4, 6, 7, 8, 9]
    assert (
        "video/cam0.000001.mjpeg: frame 5 (bytes" in readable.problems[-1]
        and "CRC32" in readable.problems[-1]
    )
    replay = ReplayVideoSource(readable)
    with replay:
        assert len(list(replay)) == 9


def test_replay_source_reproduces_the_recording(tmp_path):
    frames = [make_frame(i) for i in range(30)]
    with Recorder(tmp_path, session_id="r") as rec:
        for f in frames:
            rec.write_frame(f)
    src = ReplayTrackerSource(tmp_path / "r")
    with src:
        out = list(src)
        with pytest.raises(EndOfStream):
            src.poll()
    for a, b in zip(frames, out, strict=True):
        assert_same_frame(a, b)
    rt = ReplayTrackerSource(tmp_path / "r", mode="realtime", speed=10.0)  # 0.725 s recorded -> 72.5 ms
    t0 = time.monotonic()
    with rt:
        assert len(list(rt)) == 30
    assert 0.06 < time.monotonic() - t0 < 1.0
    with pytest.raises(InputError, match="mode"):
        ReplayTrackerSource(tmp_path / "r", mode="slow")


@pytest.mark.slow  # a separate process (emulator or command line)
def test_recording_through_the_emulator_equals_the_simulator(tmp_path):
    # BX carries float32: the stated tolerance is 1e-3 mm and 1e-3 deg (float32 at ~1.7 m is ~1e-4 mm)
    sc = {
        "device": "spectra",
        "seed": 11,
        "clock": {"mode": "virtual", "scale": 100, "step_on_poll": True},
        "tools": [
            {
                "name": "scope",
                "geometry": "generic_scope_marker",
                "trajectory": {"type": "circle", "center_mm": [0, 0, -1600], "radius_mm": 60, "period_s": 2},
            },
            {"name": "ref", "trajectory": {"type": "static", "pose": {"t_mm": [50, 20, -1500]}}},
        ],
    }
    summary = record_session(tmp_path, EmulatedTrackerSource("spectra", scenario=sc), n_polls=150)
    assert summary.n_polls == 150 and summary.stopped_by == "limit"
    world = build_device(sc).world
    s = Session(summary.path)
    n = 0
    for f in s.tracker_frames():
        for i, tool in enumerate(f.tools):
            truth = world.sample(tool, int(f.frame[i]))
            if truth.status != "OK":
                assert f.state[i] == "MISSING"
                continue
            assert f.state[i] == "OK"
            assert trans_err_mm(f.T_tracker_tool[i], truth.T_meas) < TOL.bx_trans_mm
            assert rot_err_deg(f.T_tracker_tool[i], truth.T_meas) < TOL.bx_rot_deg
            assert abs(f.error[i] - truth.error) < 1e-6
            n += 1
    assert n >= 250


SIGKILL_CHILD = textwrap.dedent("""
    import sys, numpy as np
    from endolab.io.session import Recorder
    from endolab.io.tracking import TrackerFrame
    rec = Recorder(sys.argv[1], session_id="k", flush_interval_s=0.05, flush_records=16)
    rec.add_tracker("ndi0")
    rec.add_camera("cam0")
    img = np.zeros((120, 160, 3), np.uint8)
    i = 0
    while True:
        q = np.array([[1.0, 0, 0, 0]]); t = np.array([[i, 0.0, -300]])
        rec.write_frame(TrackerFrame(seq=i, t_tx_ns=i, t_rx_ns=i, dev="ndi0", tools=("scope",), handles=(10,),
                        state=("OK",), q_wxyz=q, t_mm=t, error=np.zeros(1), port_status=np.array([49]),
                        frame=np.array([8 * i]), system_status=0, reply="BX", dup=np.zeros(1, bool)))
        img[:, :, 0] = i % 256
        rec.write_video_frame("cam0", img, t_grab_ns=i)
        if i % 50 == 0:
            rec.flush()
            print(i + 1, flush=True)
        i += 1
""")


@pytest.mark.slow  # a separate process (emulator or command line)
def test_sigkill_loses_at_most_the_frames_after_the_last_flush(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", SIGKILL_CHILD, str(tmp_path)], stdout=subprocess.PIPE)
    flushed = 0
    while flushed < 400:
        flushed = int(proc.stdout.readline())
    live = Session(tmp_path / "k", damaged="readable").ending
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    assert live.startswith("still recording: a live recorder is writing this session")
    s = Session(tmp_path / "k")
    assert not s.closed and s.manifest["status"] == "recording"
    assert s.ending.startswith("unfinished: the recorder was killed at about t=")
    frames = s.tracker_frames()
    assert len(frames) >= flushed
    assert [f.seq for f in frames] == list(range(len(frames)))
    assert all(f.t_mm[0, 0] == f.seq for f in frames)  # nothing silently corrupted
    idx = s.video_index("cam0")
    assert len(idx) >= flushed and [e.i for e in idx] == list(range(len(idx)))
    assert int(s.read_image("cam0", idx[-1])[0, 0, 0]) == pytest.approx(idx[-1].i % 256, abs=3)


@pytest.mark.slow  # a separate process (emulator or command line)
def test_cli_record_stops_cleanly_on_ctrl_c(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "endolab", "record", "--out", str(tmp_path), "--emulate", "aurora", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 30
    poses = []
    while time.monotonic() < deadline and not (poses and poses[0].stat().st_size > 2000):
        time.sleep(0.1)
        poses = list(tmp_path.glob("*/tracker/ndi0.poses.jsonl"))
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert b"stopped by interrupt" in out
    s = Session(poses[0].parents[1])
    assert s.closed and len(s.tracker_frames()) > 5


# ---- alignment -------------------------------------------------------------------------------------------


def _linear_track(n=11):
    t = np.arange(n) * 0.1
    T = np.repeat(np.eye(4)[None], n, 0)
    T[:, 0, 3] = 10.0 * t  # 10 mm/s along x
    return t, T


def test_alignment_interpolates_between_ok_samples():
    t, T = _linear_track()
    a = align_poses_to_frames(t, T, [0.05, 0.42, 1.0], max_gap_s=0.15)
    assert a.valid.all()
    np.testing.assert_allclose(a.T[:, 0, 3], [0.5, 4.2, 10.0], atol=1e-12)
    np.testing.assert_allclose(a.nearest_dt_s, [0.05, 0.02, 0.0], atol=1e-12)


def test_alignment_never_bridges_missing_samples_or_gaps():
    t, T = _linear_track()
    T[4] = np.nan
    a = align_poses_to_frames(t, T, [0.35, 0.45, 0.55, 1.5, -0.1], max_gap_s=0.15)
    assert a.valid.tolist() == [False, False, True, False, False]
    assert np.isnan(a.T[0]).all()
    b = align_poses_to_frames(np.delete(t, 4), np.delete(_linear_track()[1], 4, 0), [0.45], max_gap_s=0.15)
    assert not b.valid[0]  # 0.2 s between samples > max_gap_s
    c = align_poses_to_frames(t, _linear_track()[1], [0.45], max_gap_s=0.15, offset_s=0.05)
    assert c.T[0, 0, 3] == pytest.approx(5.0)


def test_alignment_argument_errors():
    t, T = _linear_track()
    with pytest.raises(InputError, match="T_pose must have shape"):
        align_poses_to_frames(t, T[:3], [0.1], max_gap_s=0.1)
    with pytest.raises(InputError, match="max_gap_s"):
        align_poses_to_frames(t, T, [0.1], max_gap_s=0)


# ---- interchange formats ---------------------------------------------------------------------------------


@pytest.mark.parametrize("compress", [False, True])
def test_seq_mha_round_trip_with_images(tmp_path, compress, rng):
    T = random_T(rng, 6)
    T[2] = np.nan
    images = rng.integers(0, 256, (6, 8, 10, 3), dtype=np.uint8)
    path = write_seq_mha(
        tmp_path / "a.seq.mha",
        np.arange(6) * 0.033,
        {"scope": T},
        frame_numbers=np.arange(6) * 8,
        images=images,
        compress=compress,
    )
    m = read_seq_mha(path)
    np.testing.assert_allclose(m.transforms["scope"], T, rtol=0, atol=1e-12)
    assert np.isnan(m.transforms["scope"][2]).all()
    np.testing.assert_array_equal(m.images, images)
    np.testing.assert_array_equal(m.t_s, np.arange(6) * 0.033)
    assert m.frame_numbers.tolist() == list(range(0, 48, 8))
    text = path.read_bytes().split(b"ElementDataFile")[0].decode()
    assert (
        "Seq_Frame0000_ScopeToTrackerTransform = " in text
        and "Seq_Frame0002_ScopeToTrackerTransformStatus = INVALID" in text
    )
    assert "DimSize = 10 8 6" in text


def test_seq_mha_tracking_only_and_session_export(tmp_path):
    frames = [make_frame(i, states=("OK", "OK")) for i in range(10)]
    with Recorder(tmp_path, session_id="e") as rec:
        rec.add_camera("cam0")
        for i, f in enumerate(frames):
            rec.write_frame(f)
            if i % 2:
                rec.write_video_frame(
                    "cam0", np.full((16, 16, 3), 100, np.uint8), t_grab_ns=f.t_rx_ns + 12_500_000
                )
    m = read_seq_mha(export_session_seq_mha(tmp_path / "e", tmp_path / "t.seq.mha"))
    assert m.images is None and m.transforms["scope"].shape == (10, 4, 4)
    np.testing.assert_allclose(m.transforms["ref"], [f.pose("ref") for f in frames], atol=1e-12)
    v = read_seq_mha(
        export_session_seq_mha(tmp_path / "e", tmp_path / "v.seq.mha", cam="cam0", max_gap_s=0.03)
    )
    assert v.images.shape == (5, 16, 16, 3) and np.isfinite(v.transforms["scope"][:4]).all()


def test_seq_mha_argument_errors(tmp_path):
    with pytest.raises(InputError, match="shape"):
        write_seq_mha(tmp_path / "x.seq.mha", [0.0, 1.0], {"scope": np.eye(4)[None]})
    (tmp_path / "bad.mha").write_text("ObjectType = Image\n")
    with pytest.raises(InputError, match="ElementDataFile"):
        read_seq_mha(tmp_path / "bad.mha")


def test_ndi_csv_round_trip(tmp_path):
    frames = [make_frame(i, states=("OK", "MISSING" if i % 2 else "OK")) for i in range(8)]
    path = write_ndi_csv(tmp_path / "p.csv", frames)
    header = path.read_text().splitlines()[0]
    assert header.startswith(
        "#Tools,ToolInfo,Frame#,PortHandle,Face#,TransformStatus,Q0,Qx,Qy,Qz,Tx,Ty,Tz,Error"
    )
    back = read_ndi_csv(path)
    for a, b in zip(frames, back, strict=True):
        assert a.state == b.state and a.tools == b.tools and a.handles == b.handles
        np.testing.assert_array_equal(a.q_wxyz, b.q_wxyz)
        np.testing.assert_array_equal(a.t_mm, b.t_mm)
        np.testing.assert_array_equal(a.frame, b.frame)
        assert a.t_rx_ns == b.t_rx_ns
    assert ",Missing,,,,,,,,," in path.read_text()


# ---- video capture -----------------------------------------------------------------------------------------


def test_capture_video_source_reads_a_file_with_timestamps(tmp_path):
    path = str(tmp_path / "clip.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 25, (64, 48))
    for i in range(5):
        w.write(np.full((48, 64, 3), 40 * i, np.uint8))
    w.release()
    src = CaptureVideoSource(path)
    with src:
        frames = list(src)
    assert len(frames) == 5 and frames[0].image.shape == (48, 64, 3)
    assert all(b.t_grab_ns > a.t_grab_ns for a, b in zip(frames, frames[1:], strict=False))
    assert abs(int(frames[3].image[0, 0, 0]) - 120) <= 4
    with pytest.raises(DeviceError, match="cannot open camera .*nope.avi: no such file"):
        CaptureVideoSource(str(tmp_path / "nope.avi")).start()


def test_simulated_camera_hook_checks_its_images():
    cam = SimulatedVideoSource(lambda t: np.zeros((4, 4), np.uint8), realtime=False)
    with pytest.raises(InputError, match="uint8 image"):
        cam.read()


@pytest.mark.slow  # a separate process (emulator or command line)
def test_recording_stores_the_rom_files_and_paces_polls(tmp_path):
    sc = {"device": "vega", "clock": {"mode": "real"}}
    summary = record_session(
        tmp_path, EmulatedTrackerSource("vega", scenario=sc), duration_s=0.5, poll_rate_hz=120
    )
    s = Session(summary.path)
    shas = s.manifest["devices"]["ndi0"]["rom_sha256"]
    assert set(shas) == {"scope", "ref"}
    for sha in shas.values():
        assert (summary.path / "tracker" / "roms" / f"{sha}.rom").read_bytes()[:3] == b"NDI"
    assert summary.n_polls <= 0.5 * 120 + 2


@pytest.mark.slow  # a separate process (emulator or command line)
def test_cli_replay_summarises_and_exports(tmp_path):
    frames = [make_frame(i, states=("OK", "MISSING" if i % 2 else "OK")) for i in range(10)]
    with Recorder(tmp_path, session_id="c") as rec:
        rec.add_tracker("ndi0")
        for f in frames:
            rec.write_frame(f)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "endolab",
            "replay",
            str(tmp_path / "c"),
            "--quiet",
            "--export-csv",
            str(tmp_path / "c.csv"),
            "--export-mha",
            str(tmp_path / "c.seq.mha"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert "scope" in out and "100.0 % OK" in out and "ref" in out and "50.0 % OK" in out
    assert len(read_ndi_csv(tmp_path / "c.csv")) == 10
    assert read_seq_mha(tmp_path / "c.seq.mha").transforms["ref"].shape == (10, 4, 4)


@pytest.mark.slow  # a separate process (emulator or command line)
def test_recording_logs_the_frame_clock_fit_in_sync_clock_jsonl(tmp_path):
    sc = {"device": "spectra", "clock": {"mode": "real"}}
    summary = record_session(
        tmp_path, EmulatedTrackerSource("spectra", scenario=sc), duration_s=1.6, poll_rate_hz=180
    )
    s = Session(summary.path)
    recs = s.clock_records("ndi0")
    assert len(recs) >= 2 and all({"t_mono_ns", "t_real_ns", "frame_fit"} <= set(r) for r in recs)
    last = recs[-1]["frame_fit"]
    # ~96 frames in 1.6 s at 60 Hz; a loaded machine polls fewer of them (33 seen at load 4), so the
    # fit is asked to hold a good part of the recording, not a fixed count
    assert last["nominal_ns_per_frame"] == pytest.approx(1e9 / 60) and last["n"] >= 20
    assert {"a_ns", "b_ns_per_frame", "n", "resid_ns_rms", "b_se_ns", "drift_ppm"} <= set(last)
    fit = s.frame_clock("ndi0")  # refitted offline on the whole recording
    assert abs(fit.drift_ppm) < max(6 * fit.drift_se_ppm, 300)  # the emulator runs on the host clock
    assert s.manifest["devices"]["ndi0"]["timeouts_source"] == "default"  # Spectra: no Info.Timeout


def test_clock_records_round_trip(tmp_path):
    from endolab.io.ndi.timesync import FrameClockFit, fit_frame_clock

    fit = fit_frame_clock(np.arange(10) * 8, 1e9 + np.arange(10) * 25e6, nominal_ns_per_frame=25e6 / 8)
    with Recorder(tmp_path, session_id="k") as rec:
        rec.write_clock("ndi0", fit)
        rec.write_clock("ndi0", None)
    recs = Session(tmp_path / "k").clock_records("ndi0")
    assert FrameClockFit.from_json(recs[0]["frame_fit"]) == fit and recs[1]["frame_fit"] is None


# ---- wire transcript of a recording (record --wire, spec B.10 / C.3) ---------------------------------------


@pytest.mark.slow  # a separate process (emulator or command line)
def test_cli_record_wire_keeps_every_byte_and_replay_summarises_it(tmp_path):
    import base64
    import hashlib
    import json

    from endolab.io.ndi import summarize_transcript

    run = [sys.executable, "-m", "endolab"]
    out = subprocess.run(
        [*run, "record", "--out", str(tmp_path), "--emulate", "vega", "--polls", "40", "--wire", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    (path,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    wire = path / "tracker" / "ndi0.wire.jsonl"
    assert f"wire transcript {wire}" in out
    s = Session(path)
    assert s.manifest["devices"]["ndi0"]["wire"] == "tracker/ndi0.wire.jsonl"
    # hashed after the tracker closed: the transcript in the manifest is the whole of it
    entry = s.manifest["integrity"]["files"]["tracker/ndi0.wire.jsonl"]
    assert entry["sha256"] == hashlib.sha256(wire.read_bytes()).hexdigest()
    recs = [json.loads(line) for line in wire.read_text().splitlines()]
    h2d = b"".join(base64.b64decode(r["b64"]) for r in recs if r["dir"] == "h2d")
    assert h2d.startswith(b"INIT:E3A5\r") and b"TSTOP:" in h2d  # from the bring-up to the stop
    w = summarize_transcript(wire)
    frames = s.tracker_frames()
    assert w["commands"]["BX"] == len(frames) == 40 and w["replies"]["binary"] == 40
    assert w["bad_crc"] == 0 and w["unframed_bytes"] == 0
    rep = subprocess.run(
        [*run, "replay", str(path), "--wire", "--quiet"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert "wire tracker/ndi0.wire.jsonl" in rep and "BX 40" in rep and "binary 40" in rep
    helptext = subprocess.run([*run, "record", "--help"], capture_output=True, text=True, check=True).stdout
    assert "--wire" in helptext and "wire.jsonl" in helptext


@pytest.mark.slow  # a separate process (emulator or command line)
def test_wire_transcript_needs_a_source_with_a_wire(tmp_path):
    with Recorder(tmp_path, session_id="r") as rec:
        rec.add_tracker("ndi0")
        rec.write_frame(make_frame(0))
    with pytest.raises(InputError, match="wire=True needs a live or emulated tracker source"):
        record_session(tmp_path, ReplayTrackerSource(tmp_path / "r"), n_polls=1, wire=True)
    rep = subprocess.run(
        [sys.executable, "-m", "endolab", "replay", str(tmp_path / "r"), "--wire", "--quiet"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert "no wire transcript for ndi0 in this session (record it with --wire)" in rep


def test_summarize_transcript_counts_damaged_replies(tmp_path):
    import base64
    import json

    from endolab.io.ndi import crc16, encode_command, summarize_transcript

    okay = b"OKAYA896\r"
    err = b"ERROR0C" + b"%04X\r" % crc16(b"ERROR0C")
    bad = b"OKAYA897\r"
    with open(tmp_path / "w.jsonl", "w") as fh:
        for d, data in (
            ("h2d", encode_command("INIT")),
            ("d2h", okay),
            ("h2d", encode_command("BX", "0801")),
            ("d2h", err + bad),
            ("d2h", b"\x01\x02"),
        ):
            fh.write(
                json.dumps({"t_ns": 1, "vt": None, "dir": d, "b64": base64.b64encode(data).decode()}) + "\n"
            )
        fh.write('{"t_ns": 2, "dir": "d2h", "b64": "tor')  # a torn last line is dropped
    w = summarize_transcript(tmp_path / "w.jsonl")
    assert w["commands"] == {"INIT": 1, "BX": 1} and w["replies"] == {"OKAY": 1, "ERROR0C": 1}
    assert w["bad_crc"] == 1 and w["unframed_bytes"] == 2 and w["records"] == 5


# ---- sessions verify themselves (issue 16: D2, D3, D10) ---------------------------------------------------


def _recorded(root, name="s", n=12, *, close=True, video=True):
    """A session of ``n`` polls of two tools and (``video``) 6 video frames, closed unless ``close=False``."""
    rec = Recorder(root, session_id=name, segment_frames=4)
    rec.add_tracker("ndi0", profile="aurora")
    if video:
        rec.add_camera("cam0", width=32, height=24)
    for i in range(n):
        rec.write_frame(make_frame(i))
        if video and i % 2:
            img = np.full((24, 32, 3), 20 * i, np.uint8)
            rec.write_video_frame("cam0", img, t_grab_ns=make_frame(i).t_rx_ns + 1)
    rec.write_events([{"t_ns": 5, "dev": "ndi0", "type": "crc_error", "detail": {}}])
    if close:
        rec.close()
    else:
        rec.flush()
    return root / name


def _edit(path, func):
    path.write_bytes(func(path.read_bytes()))


POSES = "tracker/ndi0.poses.jsonl"


def test_a_closed_session_is_checked_against_its_manifest(tmp_path):
    """D2: cut, grown, missing and added files were read silently; now they are refused by name."""
    s = _recorded(tmp_path)
    whole = Session(s, verify=True)
    assert whole.problems == [] and whole.ending == "finished" and len(whole.tracker_frames()) == 12
    frames = whole.tracker_frames()

    _edit(s / POSES, lambda b: b[: len(b) * 6 // 10])  # cut to 60 %: was 60 % of the polls, exit 0
    with pytest.raises(DataError, match=rf"{POSES}: \d+ bytes, the manifest records \d+ \(cut short"):
        Session(s)
    readable = Session(s, damaged="readable")
    part = readable.tracker_frames()
    assert 0 < len(part) < 12 and readable.problems  # only whole polls, each exactly as recorded
    for a, b in zip(frames, part, strict=False):
        assert_same_frame(a, b)
    assert any("is torn" in p for p in readable.verify())


def test_a_changed_number_of_the_same_length_is_caught_by_the_hash(tmp_path):
    """D2: one changed digit gave a wrong pose with no error."""
    s = _recorded(tmp_path)
    data = (s / POSES).read_bytes()
    i = data.index(b'"t_mm": [') + 10
    digit = b"1" if data[i : i + 1] != b"1" else b"2"
    (s / POSES).write_bytes(data[:i] + digit + data[i + 1 :])
    opened = Session(s)  # the fast check (sizes) cannot see it ...
    with pytest.raises(DataError, match=rf"{POSES}: its sha256 differs from the manifest's"):
        opened.tracker_frames()  # ... but every file read whole is read against its hash
    with pytest.raises(DataError, match="sha256 differs"):
        Session(s, verify=True)


def test_deleted_lines_a_torn_last_line_and_video_damage_are_located(tmp_path):
    """D2: deleted lines lost polls silently; a torn last line lost a tool; a flipped MJPEG byte or a cut
    index lost frames without a word."""
    s = _recorded(tmp_path / "del")
    _edit(s / POSES, lambda b: b"\n".join(b.split(b"\n")[:6] + b.split(b"\n")[10:]))  # lines 7-10
    problems = Session(s, damaged="readable").verify()
    assert f"{POSES}: line 7: poll 5 follows poll 2 (lines before it are missing or moved)" in problems
    assert any("20 lines, the manifest counts 24" in p for p in problems)

    s = _recorded(tmp_path / "torn")
    _edit(s / POSES, lambda b: b[:-30])
    with pytest.raises(DataError, match="cut short"):
        Session(s)
    readable = Session(s, damaged="readable")
    assert len(readable.tracker_frames()) == 11  # the poll that lost a tool is dropped whole
    assert f"{POSES}: line 24 is torn (the file ends without a newline)" in readable.problems

    s = _recorded(tmp_path / "flip")
    seg = s / "video" / "cam0.000000.mjpeg"
    _edit(seg, lambda b: b[:300] + bytes([b[300] ^ 0xFF]) + b[301:])
    readable = Session(s, damaged="readable")
    assert [e.i for e in readable.video_index("cam0")] == [1, 2, 3, 4, 5]
    assert "video/cam0.000000.mjpeg: frame 0 (bytes 0-" in readable.problems[-1]
    with pytest.raises(DataError, match="cam0.000000.mjpeg: its sha256 differs"):
        Session(s, verify=True)

    s = _recorded(tmp_path / "index")
    idx = s / "video" / "cam0.000000.index.jsonl"
    _edit(idx, lambda b: b[: len(b) // 2])
    with pytest.raises(DataError, match=r"cam0.000000.index.jsonl: \d+ bytes, the manifest records"):
        Session(s)


def test_files_missing_or_added_after_closing_are_damage(tmp_path):
    s = _recorded(tmp_path)
    (s / "video" / "cam0.000001.mjpeg").unlink()
    (s / "tracker" / "ndi9.poses.jsonl").write_bytes((s / POSES).read_bytes())
    problems = Session(s, damaged="readable").problems
    assert any(p.startswith("video/cam0.000001.mjpeg: missing (the manifest lists it") for p in problems)
    assert "tracker/ndi9.poses.jsonl: not in the manifest (added after the recording closed)" in problems
    with pytest.raises(DataError, match="missing"):
        Session(s)


@pytest.mark.parametrize(
    ("line", "match"),
    [
        (lambda ln: ln.replace(b'"seq"', b'"sEq"'), r"line 5 has no 'seq'"),  # was KeyError
        (lambda ln: b"42", r"line 5 is a JSON int, not the object of a pose record"),  # was TypeError
        (lambda ln: ln.replace(b'"ph": "0A"', b'"ph": null'), r"line 5 has 'ph' = null"),  # TypeError
        (lambda ln: ln.replace(b'"state": "OK"', b'"state": "KO"'), r"line 5 has 'state' = \"KO\""),
        (lambda ln: ln.replace(b'"q": [', b'"q": [9, ', 1), r"line 5 has 'q' = \[9, .*not null or 4 numbers"),
        (lambda ln: b"[" * 100_000, r"line 5 is not valid JSON"),  # was RecursionError
        (lambda ln: b"\xff\xfe{}", r"line 5 is not valid JSON"),  # was UnicodeDecodeError
    ],
)
def test_structural_damage_is_a_data_error_naming_the_file_and_line(tmp_path, line, match):
    """D10: damage inside a line escaped as KeyError or TypeError; an unfinished session has no hashes,
    so each line's structure is what protects it."""
    s = _recorded(tmp_path, close=False, video=False)

    def damage(data):
        lines = data.split(b"\n")
        lines[4] = line(lines[4])
        return b"\n".join(lines)

    _edit(s / POSES, damage)
    with pytest.raises(DataError, match=match) as err:
        Session(s).tracker_frames()
    assert POSES in str(err.value)
    assert len(Session(s, damaged="readable").tracker_frames()) == 10  # polls 1 and 2 may hold line 5


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (lambda t: t[:300], r"manifest.json is not valid JSON \(it is cut short\)"),  # was JSONDecodeError
        (lambda t: b"[1, 2]", r"manifest.json is a JSON list, not a manifest object"),  # AttributeError
        (lambda t: b'{"format": "endolab-session", "format_version": 9}', "format_version 9"),
        (lambda t: t.replace(b'"status": "closed"', b'"status": 3'), "status 3"),
        (lambda t: t.replace(b'"devices": {', b'"devices": {"x": 1, ', 1), "device 'x' is not an object"),
        (lambda t: t.replace(b'"sha256": "', b'"sha256": "z', 1), "integrity entry of .* is damaged"),
    ],
)
def test_a_damaged_manifest_is_a_data_error(tmp_path, text, match):
    s = _recorded(tmp_path)
    _edit(s / "manifest.json", text)
    with pytest.raises(DataError, match=match):
        Session(s)


def test_the_manifest_records_how_the_recording_ended(tmp_path):
    """D3: a recording ended by an error was 'closed' like a finished one."""
    assert Session(_recorded(tmp_path, "done")).manifest["ended"] == "finished"
    with pytest.raises(DeviceError), Recorder(tmp_path, session_id="err") as rec:
        rec.write_frame(make_frame(0))
        raise DeviceError("NDI device answered BX with ERROR04")
    s = Session(tmp_path / "err")
    assert s.ending == "error: DeviceError: NDI device answered BX with ERROR04"
    assert s.manifest["stopped_by"] == "error" and s.manifest["status"] == "closed"
    with pytest.raises(KeyboardInterrupt), Recorder(tmp_path, session_id="user"):
        raise KeyboardInterrupt
    assert Session(tmp_path / "user").ending == "stopped by user"
    old = _recorded(tmp_path, "old")
    _edit(old / "manifest.json", lambda t: t.replace(b'"ended": "finished"', b'"x": 0'))
    assert Session(old).ending.startswith("closed; how it ended is unknown")


def test_an_unfinished_session_says_when_the_recorder_was_killed(tmp_path):
    """D3: a SIGKILLed session replayed like a finished one."""
    s = _recorded(tmp_path, n=5, close=False, video=False)  # polls 1 s + 0 ... 100 ms, never closed
    ending = Session(s).ending
    assert ending.startswith("unfinished: the recorder was killed at about t=0.1 s")
    assert "after its last record" in ending
    empty = Recorder(tmp_path, session_id="empty").path
    assert Session(empty).ending.startswith("unfinished: the recorder was killed before its first record")


class _Frames(TrackerSource):
    """A tracker of ``make_frame`` polls whose link dies after ``n_ok`` polls (``fail_start``: at once)."""

    def __init__(self, n_ok=10**9, *, fail_start=False):
        self.n_ok, self.fail_start, self.i = n_ok, fail_start, 0

    def start(self):
        if self.fail_start:
            raise DeviceError("cannot open 'socket://127.0.0.1:1' (connection refused)")

    def poll(self):
        if self.i >= self.n_ok:
            raise DeviceError("ndi0: no valid reply after a reconnect; check the device and cable")
        self.i += 1
        return make_frame(self.i - 1)


def test_record_session_records_a_fatal_error_and_raises_it(tmp_path):
    """D3: the fatal error was in neither the manifest nor the events."""
    with pytest.raises(DeviceError, match="no valid reply"):
        record_session(tmp_path / "out", _Frames(7), n_polls=100, session_id="r")
    s = Session(tmp_path / "out" / "r", verify=True)
    assert (
        s.ending == "error: DeviceError: ndi0: no valid reply after a reconnect; check the device and cable"
    )
    assert s.manifest["stopped_by"] == "error" and len(s.tracker_frames()) == 7
    assert s.events()[-1]["type"] == "error" and s.events()[-1]["detail"]["error"] == "DeviceError"
    done = record_session(tmp_path / "out", _Frames(), n_polls=5, session_id="ok")
    assert Session(done.path).manifest["ended"] == "finished" and done.stopped_by == "limit"
    stop = __import__("threading").Event()
    stop.set()
    user = record_session(tmp_path / "out", _Frames(), stop=stop, session_id="user")
    assert Session(user.path).ending == "stopped by user" and user.stopped_by == "stop"


def test_a_failed_start_leaves_no_session_folder(tmp_path):
    """D4: a failed start left a closed, valid-looking, empty session folder."""
    with pytest.raises(DeviceError, match="connection refused"):
        record_session(tmp_path / "out", _Frames(fail_start=True), n_polls=3, session_id="x")
    assert not (tmp_path / "out").exists()  # nor the --out folder it made
    (tmp_path / "kept").mkdir()
    with pytest.raises(DeviceError, match="connection refused"):
        record_session(tmp_path / "kept", _Frames(fail_start=True), n_polls=3, session_id="x")
    assert (tmp_path / "kept").is_dir() and not any((tmp_path / "kept").iterdir())  # one it found stays


def test_a_session_being_recorded_says_so_until_its_recorder_closes_it(tmp_path):
    """The D3 reproduction killed the timeout wrapper, not the recorder: a live session read as killed."""
    rec = Recorder(tmp_path, session_id="live")
    rec.add_tracker("ndi0", profile="aurora")
    rec.write_frame(make_frame(0))
    rec.flush()
    assert Session(rec.path).ending.startswith("still recording: a live recorder is writing this session")
    rec.close()
    assert Session(rec.path).ending == "finished"


def test_a_manifest_without_hashes_is_read_and_says_it_cannot_be_checked(tmp_path, capsys):
    from endolab.cli import main

    s = _recorded(tmp_path)
    man = json.loads((s / "manifest.json").read_text())
    del man["integrity"]
    (s / "manifest.json").write_text(json.dumps(man))
    opened = Session(s, verify=True)
    assert opened.problems == [] and "records no file sizes or hashes" in opened.notes[0]
    assert main(["verify", str(s)]) == 0
    assert "note: the manifest records no file sizes or hashes" in capsys.readouterr().out


def test_cli_verify_and_replay_say_how_it_ended_and_what_is_damaged(tmp_path, capsys):
    from endolab.cli import main

    s = _recorded(tmp_path)
    assert main(["verify", str(s)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"session {s}: finished" and out.splitlines()[-1].startswith("whole:")
    assert main(["replay", str(s), "--quiet"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == f"session {s}: finished"
    _edit(s / POSES, lambda b: b[:-100])
    (s / "video" / "stray.txt").write_text("x")
    assert main(["verify", str(s)]) == 5
    lines = capsys.readouterr().out.splitlines()
    damaged = [ln for ln in lines if ln.startswith("damaged: ")]
    assert len(damaged) == 5 and lines[-1] == "5 problems: the session is damaged"
    assert f"damaged: {POSES}: line 23 starts poll 11, which has 1 of its 2 lines" in damaged  # cut short
    assert main(["replay", str(s), "--quiet"]) == 5  # data
    assert "is damaged: tracker/ndi0.poses.jsonl" in capsys.readouterr().err
    assert main(["replay", str(s), "--quiet", "--readable"]) == 0
    out = capsys.readouterr().out
    assert "scope" in out and "damaged: video/stray.txt: not in the manifest" in out
    unfinished = _recorded(tmp_path, "u", close=False)
    assert main(["replay", str(unfinished), "--quiet"]) == 0
    assert capsys.readouterr().out.startswith(f"session {unfinished}: unfinished: the recorder was killed")


def test_a_line_whose_poll_size_was_changed_is_named(tmp_path):
    """make fuzz found it: the problem named the poll's first line, not the line that was changed."""
    s = _recorded(tmp_path, close=False, video=False)
    lines = (s / POSES).read_bytes().split(b"\n")
    rec = json.loads(lines[5])  # the second line of poll 2
    rec["poll_size"] = 1
    lines[5] = json.dumps(rec).encode()
    (s / POSES).write_bytes(b"\n".join(lines))
    with pytest.raises(DataError, match=f"{POSES}: line 6 says its poll 2 has 1 lines; the poll has 2"):
        Session(s).tracker_frames()
