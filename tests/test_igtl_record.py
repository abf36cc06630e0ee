"""record_session from a PlusServer stand-in through the OpenIGTLink sources, read back as a Session.

The truth is the peer's: simulator trajectories (``endolab.sim.motions.Trajectory``) sampled at each
tracked frame's time ``(message ID - 1) / rate``, a lost-tool interval, and the pixels it sent (RGB).
"""

import numpy as np

from endolab import se3
from endolab.acquire import IgtlTrackerSource, IgtlVideoSource, record_session
from endolab.acquire import video as acquire_video
from endolab.io.igtl import PlusPeer, sample_and_hold
from endolab.io.session import Session
from endolab.sim.motions import Trajectory


def test_record_session_from_openigtlink_reads_back_the_senders_poses(tmp_path, rng, tol):
    rate = 50.0
    poses = {
        "ProbeToReference": Trajectory([0.0, 3.0], se3.random_T(rng, 2, max_trans_mm=300)),
        "GridToReference": Trajectory.static(se3.random_T(rng, max_trans_mm=300)),
    }
    lost = {"ProbeToReference": [(0.4, 0.6)]}
    frames = [acquire_video.test_pattern(k / 30.0, 96, 64) for k in range(90)]  # what the peer sends, as RGB
    peer = PlusPeer(
        poses, rate_hz=rate, lost=lost, image=lambda t: frames[int(round(t * 30))], fps=30.0, duration_s=2.5
    ).start()
    names = {"ProbeToReference": "scope", "GridToReference": "gridmarker"}
    link_options = {"clock_window_s": 5.0}
    tracker = IgtlTrackerSource(peer.address, names, **link_options)
    video = IgtlVideoSource(peer.address, cam="endo", _link=tracker.link)  # the same connection
    summary = record_session(tmp_path, tracker, video, duration_s=1.0)
    peer.stop()
    s = Session(summary.path, verify=True)
    assert s.trackers == ["igtl0"] and s.cameras == ["endo"] and summary.stopped_by == "limit"
    assert s.manifest["devices"]["igtl0"]["source"] == "openigtlink"
    n_bad = 0
    for plus, tool in names.items():
        t_rx, T, state, frame = s.track(tool, "igtl0")
        assert len(frame) == summary.n_polls >= 40 and (np.diff(frame) == 1).all()  # every frame, in order
        for k in range(len(frame)):
            t_s = (frame[k] - 1) / rate
            if any(a <= t_s < b for a, b in lost.get(plus, ())):
                assert state[k] == "MISSING" and np.isnan(T[k]).all()
                n_bad += 1
            else:
                assert state[k] == "OK"
                assert se3.trans_err_mm(T[k], poses[plus].at(t_s)) < tol.bx_trans_mm  # float32 on the wire
                assert se3.rot_err_deg(T[k], poses[plus].at(t_s)) < tol.bx_rot_deg
    assert n_bad == 10  # 0.2 s at 50 Hz
    index = s.video_index("endo")
    assert summary.n_video_frames == len(index) >= 25
    for e in index[:5]:
        sent = frames[e.i]  # the k-th image the peer sent is frame k (none skipped)
        got = s.read_image("endo", e).astype(float)
        err, err_swapped = np.abs(got - sent[..., ::-1]).mean(), np.abs(got - sent).mean()
        assert err < 10 and err < err_swapped / 3  # BGR now, with JPEG's loss only
    clock = [r["frame_fit"] for r in s.clock_records("igtl0") if r["frame_fit"]]
    assert clock and clock[-1]["kind"] == "igtl_offset" and abs(clock[-1]["sender_minus_host_s"]) < 0.02
    frames_rec = s.tracker_frames("igtl0")
    assert all(f.t_tx_ns <= f.t_rx_ns for f in frames_rec)


def test_a_recorded_session_replays_through_the_peer(tmp_path, rng, tol):
    """Record, then replay the recorded track with sample_and_hold: the replay's poses are the recording's."""
    T0 = se3.random_T(rng, 2, max_trans_mm=300)
    peer = PlusPeer({"ProbeToReference": Trajectory([0.0, 1.0], T0)}, rate_hz=50.0, duration_s=0.6).start()
    summary = record_session(tmp_path, IgtlTrackerSource(peer.address), n_polls=25)
    peer.stop()
    t_rx, T, state, frame = Session(summary.path).track("scope", "igtl0")
    t_s = (frame - 1) / 50.0  # the recorded frames' sample times
    replay = PlusPeer({"ProbeToReference": sample_and_hold(t_s, T)}, rate_hz=50.0, duration_s=0.3).start()
    with IgtlTrackerSource(replay.address) as tracker:
        again = list(tracker)
    assert len(again) == 15 and all(f.state == ("OK",) for f in again)
    for f in again:
        assert se3.trans_err_mm(f.pose("scope"), T[f.frame[0] - 1]) < tol.bx_trans_mm
