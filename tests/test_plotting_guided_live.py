"""The live display of a guided hand-eye session (endolab.plotting.guided_live), fed by a real session.

One short guided session through the real parts (endolab.experiments.guided_live.live_session: the NDI
emulator read by the real driver, a SimulatedVideoSource rendering the chessboard, a simulated hand; the
loop ``calibrate_hand_eye_guided``), tolerance 0.3 mm (a few views, about 2 s), with two displays as its
status callback: a headless one, and one that builds its widgets (outside a kernel they are updated but
not displayed) on a simulated wall clock. Checked against the session's own records and the scene's
truth: the true corners at the true pose of the last frame, every view's tracked pose.
"""

from __future__ import annotations

import itertools

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pytest

from endolab import se3
from endolab.acquire.view_gate import ACCEPTED
from endolab.camera import project_points
from endolab.errors import InputError
from endolab.experiments import guided_acquisition as ga
from endolab.experiments import guided_live as gl
from endolab.plotting.guidance import plot_error_history
from endolab.plotting.guided_live import LiveGuidanceView, draw_frame

TOL_MM = 0.3
CAMERA_HZ = 15.0  # the simulated wall clock: one frame every 1/15 s, as a real-time camera


@pytest.fixture(scope="module")
def session():
    headless = LiveGuidanceView(ga.BOARD, achieved_tip_mm=gl.achieved_tip_mm, show=False)
    ticks = itertools.count()
    shown = LiveGuidanceView(ga.BOARD, show=True, clock=lambda: next(ticks) / CAMERA_HZ)

    def both(status):
        headless(status)
        shown(status)

    s = gl.live_session("guided", 0, tolerance_mm=TOL_MM, on_status=both)
    yield s, headless, shown
    plt.close("all")


def _true_corners_px(session, t_s):
    """The board's corners projected through the true camera at the hand's true pose at ``t_s`` (px)."""
    X, Y = ga._truth()
    T_cam_grid = se3.inv(X) @ se3.inv(session.hand.log[t_s]) @ Y
    return project_points(se3.transform_points(T_cam_grid, ga.BOARD.points_grid), ga.SCOPE.camera)


def test_the_display_keeps_the_last_frame_with_its_corners_and_every_view(session):
    s, view, _ = session
    run = s.run
    assert view.widget is None and view.n_frames == len(s.statuses)
    # every view: its tracked pose and the loop's status after it, in order
    assert len(view.poses) == len(view.history) == len(run.views) >= 3
    for A, v in zip(view.poses, run.views, strict=True):
        np.testing.assert_array_equal(A, v.T_tracker_scope)
    assert all(h is r for h, r in zip(view.history, run.history, strict=True))
    # the last frame is the view that stopped the session; its corners are the true ones (< 1 px)
    last = s.statuses[-1]
    assert view.status.frame_index == last.frame_index and view.status.state == ACCEPTED and view.status.stop
    assert view.image.shape == (*ga.SCOPE.camera.image_size[::-1], 3)
    uv, truth = view.image_points, _true_corners_px(s, last.t_s)
    assert uv.shape == (ga.BOARD.n_points, 2)
    d = np.linalg.norm(uv[:, None, :] - truth[None, :, :], axis=2).min(axis=1)
    assert d.max() < 1.0
    np.testing.assert_array_equal(uv, run.views[-1].image_points)
    # the session's own records drop the images (memory); the display had them
    assert all(st.image is None for st in s.statuses)
    # the achieved error per view is the truth's, the last one that of the result
    assert np.isnan(view.achieved_mm[:2]).all()
    final = float(se3.trans_err_mm(run.result.T_scope_cam, ga._truth()[0]))
    assert view.achieved_mm[-1] == pytest.approx(final, abs=1e-6)
    state, progress = view.text.split("\n")
    assert state.startswith("accepted") and progress.startswith(f"{len(run.views)} views")
    assert "stop" in progress and f"tolerance {TOL_MM:g} mm" in progress


def test_the_frame_drawn_changes_only_the_corners_and_the_border(session):
    s, view, _ = session
    grey = view.image[:, :, 0]
    drawn = draw_frame(grey, view.image_points, ACCEPTED)
    changed = np.any(drawn != cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), axis=2)
    allowed = np.zeros(changed.shape, np.uint8)  # discs of 10 px about the corners, a 12 px border
    for u, v in np.round(view.image_points).astype(int):
        cv2.circle(allowed, (int(u), int(v)), 10, 1, -1)
    allowed[:12], allowed[-12:], allowed[:, :12], allowed[:, -12:] = 1, 1, 1, 1
    allowed = allowed.astype(bool)
    assert changed.any() and not (changed & ~allowed).any()
    green = drawn[allowed & changed & (np.arange(drawn.shape[1]) > 12)[None, :]]
    assert (green[:, 1] >= green[:, 2]).mean() > 0.9  # green over red: the whole pattern was found
    small = draw_frame(grey, view.image_points, ACCEPTED, width_px=360)
    assert small.shape == (288, 360, 3)


def test_the_widgets_refresh_at_most_5_hz_and_redraw_after_each_view_only(session):
    s, _, view = session
    n_frames, n_views = len(s.statuses), len(s.run.views)
    assert view.n_frames == n_frames and view.n_redraws == n_views
    # frames every 1/15 s of wall time, refreshes at most every 1/5 s (3 frames; 4 when the sum of the
    # steps falls a rounding error short), plus every view and the stop
    assert n_frames / 4 - 1 <= view.n_refreshes <= n_frames / 3 + n_views + 1
    line, images = view.widget.children  # the status line above the frame and the plots
    frame_widget, plots_widget = images.children
    frame = cv2.imdecode(np.frombuffer(frame_widget.value, np.uint8), cv2.IMREAD_COLOR)
    assert frame.shape == (384, 480, 3)  # 720 x 576 scaled to 480 px wide
    plots = cv2.imdecode(np.frombuffer(plots_widget.value, np.uint8), cv2.IMREAD_COLOR)
    assert plots.shape == (304, 720, 3)  # 9 x 3.8 in at 80 dpi
    assert "accepted" in line.value and "stop" in line.value
    assert np.isnan(view.achieved_mm).all()  # no truth given to this one


def test_the_figures_draw_the_kept_state(session):
    s, view, _ = session
    ax = view.frame_figure()
    assert ax.images[0].get_array().shape == view.image.shape
    ax3 = view.poses_figure()
    numbers = sorted(int(t.get_text()) for t in ax3.texts)
    assert numbers == list(range(1, len(s.run.views) + 1))
    axe = view.error_figure()
    labels = [ln.get_label() for ln in axe.get_lines()]
    assert any(lb.startswith("achieved") for lb in labels)
    predicted = axe.get_lines()[0].get_ydata()
    np.testing.assert_allclose(predicted, [h.predicted_tip_mm for h in s.run.history])
    plt.close("all")


def test_without_a_truth_the_error_history_draws_the_prediction_only():
    steps = {"n_poses": [3, 4], "predicted_tip_mm": [0.5, 0.3], "achieved_tip_mm": [np.nan, np.nan]}
    ax = plot_error_history(steps, tolerance_mm=0.25)
    assert not any(ln.get_label().startswith("achieved") for ln in ax.get_lines())
    plt.close("all")


def test_the_display_refuses_what_it_cannot_show():
    with pytest.raises(InputError, match="points_grid"):
        LiveGuidanceView(object())
    with pytest.raises(InputError, match="frame_hz"):
        LiveGuidanceView(ga.BOARD, frame_hz=0.0)
    with pytest.raises(InputError, match="achieved_tip_mm"):
        LiveGuidanceView(ga.BOARD, achieved_tip_mm=0.1)
    view = LiveGuidanceView(ga.BOARD, show=False)
    with pytest.raises(InputError, match="FrameStatus"):
        view("moving")
    with pytest.raises(InputError, match="no frame yet"):
        view.frame_figure()
    with pytest.raises(InputError, match="no estimate yet"):
        view.poses_figure()
    with pytest.raises(InputError, match="no predicted error yet"):
        view.error_figure()
    plt.close("all")
    with pytest.raises(InputError, match="uint8"):
        draw_frame(np.zeros((4, 4), float))
