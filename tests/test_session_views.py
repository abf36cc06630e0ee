"""Picking a session's usable views (``endolab.acquire.session_views``, ``view_rules``) on sessions written
by the Recorder: a tool held at stations and moved between them, video frames that carry their station.

The frames are small grey images whose level says what they show (0: nothing; 100 + 10 k: station k);
the detector reads that level, so the rules are tested without a pattern detector's cost. The pattern
detectors themselves are exercised by tests/test_calibrate_session.py on rendered video.
"""

from __future__ import annotations

import numpy as np
import pytest

from endolab import se3
from endolab.acquire.session_views import select_views, session_cameras
from endolab.acquire.view_rules import ViewCriteria, ViewPicker, pose_motion
from endolab.errors import DetectionError, InputError
from endolab.io.session import Recorder, Session
from endolab.io.tracking import TrackerFrame

RATE_HZ, FPS = 60.0, 10.0
HOLD_S, MOVE_S = 1.0, 0.5
STATIONS = [
    se3.from_R_t(se3.exp_so3(np.radians([20.0 * k, -10.0 * k, 5.0])), [30.0 * k, 0.0, -1500.0])
    for k in range(4)
]


def _pose(t: float) -> np.ndarray:
    times = np.repeat(np.arange(len(STATIONS)) * (HOLD_S + MOVE_S), 2) + np.tile([0.0, HOLD_S], len(STATIONS))
    return se3.interpolate_poses(times, np.repeat(STATIONS, 2, axis=0), [min(t, times[-1])])[0]


def _frame(seq: int, t_ns: int, T, tool: str = "scope") -> TrackerFrame:
    ok = T is not None
    q, p = se3.to_quat_wxyz(T) if ok else (np.full(4, np.nan), np.full(3, np.nan))
    return TrackerFrame(
        seq=seq,
        t_tx_ns=t_ns,
        t_rx_ns=t_ns,
        dev="ndi0",
        tools=(tool,),
        handles=(10,),
        state=("OK" if ok else "MISSING",),
        q_wxyz=np.asarray(q, float)[None],
        t_mm=np.asarray(p, float)[None],
        error=np.array([0.1]),
        port_status=np.array([0x31]),
        frame=np.array([seq]),
        system_status=0,
        reply="BX",
        dup=np.array([False]),
    )


def _level(t: float) -> int:
    """What the camera shows at ``t``: station k's level while it is held (0.2 s margins), else 0."""
    k, phase = divmod(t, HOLD_S + MOVE_S)
    return int(100 + 10 * k) if 0.2 <= phase <= HOLD_S - 0.2 and k < len(STATIONS) else 0


def _session(tmp_path, *, cams=("cam0",), lost=(), right_lag_s=0.0, rng=None):
    """A session: the tool on the stations' timeline at 60 Hz (``lost``: (t0, t1) spans without it), and
    video at 10 Hz on each camera (a second camera ``right_lag_s`` behind the first)."""
    t_end = len(STATIONS) * (HOLD_S + MOVE_S)
    base = 10**12
    with Recorder(tmp_path, session_id="s") as rec:
        rec.add_tracker("ndi0", kind="tracker", source="test")
        for cam in cams:
            rec.add_camera(cam, kind="video", source="test")
        for j in range(int(t_end * RATE_HZ)):
            t = j / RATE_HZ
            T = None if any(a <= t <= b for a, b in lost) else _pose(t)
            if T is not None and rng is not None:
                T = T @ se3.from_R_t(np.eye(3), rng.normal(0.0, 0.05, 3))
            rec.write_frame(_frame(j, base + int(t * 1e9), T))
        for i in range(int(t_end * FPS)):
            t = i / FPS
            for c, cam in enumerate(cams):
                lag = right_lag_s if c else 0.0
                image = np.full((24, 32, 3), _level(t), np.uint8)
                rec.write_video_frame(cam, image, t_grab_ns=base + int((t + lag) * 1e9))
    return tmp_path / "s"


class _Obs:
    def __init__(self, level: float):
        self.level = level
        self.ids = np.arange(4)
        self.image_points = np.full((4, 2), level)  # the "corners" move with the station


class _Detect:
    what, hint = "test pattern", "check the test"

    def __call__(self, images):
        level = float(images[0].mean())
        if level < 50:
            raise DetectionError("nothing in view")
        return _Obs(level)


def test_pose_motion_is_the_displacement_over_the_window_and_inf_where_not_covered():
    t = np.arange(0.0, 2.0, 1 / RATE_HZ)
    v_mm_s, w_deg_s = 50.0, 10.0
    T = np.stack(
        [se3.from_R_t(se3.exp_so3([0.0, 0.0, np.radians(w_deg_s * s)]), [v_mm_s * s, 0, 0]) for s in t]
    )
    trans, rot = pose_motion(t, T, [1.0, 0.02, 1.97], window_s=0.1, max_gap_s=0.05)
    np.testing.assert_allclose([trans[0], rot[0]], [2 * 0.1 * v_mm_s, 2 * 0.1 * w_deg_s], rtol=0.1)
    assert np.isinf(trans[1:]).all() and np.isinf(rot[1:]).all()  # windows past the first / last sample
    T[60] = np.nan  # one sample without a pose inside the window: not known to be still
    assert np.isinf(pose_motion(t, T, [1.0], window_s=0.1, max_gap_s=0.05)[0][0])


def test_frame_poses_judge_the_tool_or_the_board_relative_to_it():
    """A scope and a board carried together (a rigid pair moving at 50 mm/s): the scope moves, the board
    relative to the scope does not; a frame where the board has no pose has no judged pose."""
    from endolab.acquire.view_rules import frame_poses

    t = np.arange(0.0, 2.0, 1 / RATE_HZ)
    scope = np.stack([se3.from_R_t(se3.exp_so3([0.0, 0.0, 0.2 * s]), [50.0 * s, 0, -1500]) for s in t])
    T_scope_board = se3.from_R_t(se3.exp_so3([3.0, 0.1, 0.0]), [20.0, -30.0, -400.0])
    board = scope @ T_scope_board
    board[90] = np.nan  # the board lost at 1.5 s
    c = ViewCriteria()
    tracks, frames = [(t, scope), (t, board)], [1.0, 1.5]
    by_scope = frame_poses(tracks, frames, c)
    assert by_scope.motion_mm[0] == pytest.approx(2 * c.still_window_s * 50.0, rel=1e-3)
    np.testing.assert_allclose(by_scope.T[0, 0], se3.interpolate_poses(t, scope, [1.0])[0], atol=1e-9)
    relative = frame_poses(tracks, frames, c, board_moves=True)
    assert relative.motion_mm[0] < 1e-6 and relative.motion_deg[0] < 1e-6
    np.testing.assert_allclose(relative.T_judged[0], T_scope_board, atol=1e-9)
    for fp in (by_scope, relative):  # the board's dropout: no judged pose, whatever the scope's
        assert np.isnan(fp.T_judged[1]).all() and np.isinf(fp.motion_mm[1])
    with pytest.raises(InputError, match="tracks must be"):
        frame_poses(tracks[:1], frames, c, board_moves=True)


def test_each_station_gives_one_still_view_paired_with_the_pose_at_its_time(tmp_path):
    path = _session(tmp_path, rng=np.random.default_rng(0))
    views = select_views(path, _Detect(), cams=("cam0",), tracked=True, min_views=4)
    assert len(views.labels) == len(STATIONS) and views.tool == "scope"
    for k, T in enumerate(views.T_tracker_tool):  # each view is its own station, at the right pose
        assert views.observations[k].level == pytest.approx(100 + 10 * k, abs=3)
        assert se3.trans_err_mm(T, STATIONS[k]) < 0.2 and se3.rot_err_deg(T, STATIONS[k]) < 0.05
    assert np.all(views.pose_offset_s <= 0.5 / RATE_HZ + 1e-6)  # the frame's time, not the nearest sample
    assert views.rejected["moving"] > 0 and views.rejected["too close to a view kept"] > 0
    text = dict(views.summary())
    assert "4 of 60 frames" in text["views picked"] and "moving" in text["views picked"]
    assert any("cam0 - nearest ndi0" in line for label, line in views.summary() if label == "timing")
    prov = views.provenance()
    assert prov["session_views"] == list(views.labels) and prov["session_tool"] == "scope"


def test_a_frame_while_the_tool_moves_is_refused_even_if_it_shows_the_pattern():
    c = ViewCriteria()
    picker = ViewPicker(_Detect(), c, tracked=True)
    image = (np.full((24, 32), 120, np.uint8),)
    assert picker.offer(0.0, "a", lambda: image, STATIONS[0], (c.still_mm * 1.01, 0.0)) == "moving"
    assert picker.offer(1.0, "b", lambda: image, STATIONS[0], (0.0, c.still_deg * 1.01)) == "moving"
    assert picker.offer(2.0, "c", lambda: image, None) == "no tracked pose"
    assert picker.offer(3.0, "d", lambda: image, STATIONS[0], (0.1, 0.1)) == "kept"
    assert picker.offer(4.0, "e", lambda: image, STATIONS[0], (0.1, 0.1)) == "too close to a view kept"


def test_a_tool_lost_while_held_gives_no_view_there(tmp_path):
    path = _session(tmp_path, lost=[(1.5, 3.0)])  # the whole second station
    views = select_views(path, _Detect(), cams=("cam0",), tracked=True)
    assert [round(o.level) for o in views.observations] == [100, 120, 130]
    assert views.rejected["no tracked pose"] > 0


def test_untracked_views_are_distinct_by_image_and_thinned_evenly(tmp_path):
    path = _session(tmp_path)
    views = select_views(path, _Detect(), cams=("cam0",), criteria=ViewCriteria(min_change_px=5.0))
    assert [round(o.level) for o in views.observations] == [100, 110, 120, 130]
    assert views.T_tracker_tool is None and views.pose_offset_s is None
    few = select_views(path, _Detect(), cams=("cam0",), criteria=ViewCriteria(min_change_px=5.0, max_views=2))
    assert [round(o.level) for o in few.observations] == [100, 130]  # first and last: spread
    assert few.rejected["thinned to --max-views"] == 2


def test_two_cameras_pair_frames_nearest_in_time_within_the_limit(tmp_path):
    path = _session(tmp_path, cams=("left", "right"), right_lag_s=0.004)
    s = Session(path)
    assert session_cameras(s, None, stereo=True) == ("left", "right")
    views = select_views(s, _Detect(), cams=("left", "right"), criteria=ViewCriteria(min_change_px=5.0))
    assert len(views.labels) == 4 and all("|right#" in label for label in views.labels)
    with pytest.raises(InputError, match="no video frames in pairs"):
        select_views(s, _Detect(), cams=("left", "right"), criteria=ViewCriteria(max_pair_s=0.001))


def test_the_errors_say_what_to_change(tmp_path):
    with pytest.raises(
        InputError, match=r"--session .*nowhere is not a recorded session \(it does not exist\)"
    ):
        select_views(tmp_path / "nowhere", _Detect(), cams=("cam0",))
    path = _session(tmp_path, cams=("left", "right"))
    s = Session(path)
    with pytest.raises(InputError, match=r"2 cameras \(left, right\); pick one with --cam NAME"):
        session_cameras(s, None)
    with pytest.raises(InputError, match=r"no camera 'cam9' \(it has: left, right\); check --cam"):
        session_cameras(s, "cam9")
    with pytest.raises(InputError, match=r"no tool 'pointer' \(it has: scope\); check --tool"):
        select_views(s, _Detect(), cams=("left",), tracked=True, tool="pointer")

    class Never(_Detect):
        def __call__(self, images):
            raise DetectionError("no grid here")

    with pytest.raises(
        DetectionError,
        match=r"test pattern was not found in any of the \d+ frames .*no grid here.*check the test",
    ):
        select_views(s, Never(), cams=("left",))
    with pytest.raises(InputError, match=r"4 usable views .*needs at least 5: hold the scope at more poses"):
        select_views(s, _Detect(), cams=("left",), tracked=True, min_views=5, needed_for="x")
    holds = [
        (k * (HOLD_S + MOVE_S) - 0.05, k * (HOLD_S + MOVE_S) + HOLD_S + 0.05) for k in range(len(STATIONS))
    ]
    hidden = _session(
        tmp_path / "hidden", lost=[*holds, (holds[-1][1], 1e9)]
    )  # the tool out of the tracker's view at every hold
    with pytest.raises(
        InputError, match=r"0 usable views .*no tracked pose \d+.*needs at least 3: hold the scope still"
    ):
        select_views(hidden, _Detect(), cams=("cam0",), tracked=True, min_views=3, needed_for="x")
    with pytest.raises(InputError, match="--max-views must be a whole number >= 1"):
        ViewCriteria(max_views=0)
