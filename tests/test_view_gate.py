"""The live acquisition's frame states (endolab.acquire.view_gate) on synthetic tracker poses.

Poses are sampled at 60 Hz with the tracker noise of the guided experiment (0.1 mm, 0.0007 rad per
axis); frames at 30 Hz. The truth of each scenario (still, moving at a known speed, lost) is set here.
"""

import math

import numpy as np
import pytest

from endolab import se3
from endolab.acquire.view_gate import (
    ACCEPTED,
    HOLDING,
    MOVING,
    NO_PATTERN,
    SCOPE_NOT_SEEN,
    STATES,
    TOO_CLOSE,
    ViewGate,
    ViewRule,
)
from endolab.errors import InputError

A0 = se3.from_R_t(se3.exp_so3([0.3, -0.2, 0.1]), [20.0, -40.0, -1500.0])
RATE_HZ, FPS = 60.0, 30.0
SIGMA_MM, SIGMA_RAD = 0.1, 0.0007


def _noisy(rng, T):
    w = rng.normal(0.0, SIGMA_RAD, 3)
    return se3.from_R_t(T[:3, :3] @ se3.exp_so3(w), T[:3, 3] + rng.normal(0.0, SIGMA_MM, 3))


def _run(gate, rng, pose_at, t0, t1, pattern_ok=lambda t: True):
    """Feed poses at 60 Hz and frames at 30 Hz over [t0, t1); the (t, state) of each frame."""
    out = []
    for k in range(int(round((t1 - t0) * RATE_HZ))):
        t = t0 + k / RATE_HZ
        T = pose_at(t)
        gate.add_pose(t, None if T is None else _noisy(rng, T))
        if k % int(RATE_HZ / FPS) == 0:
            Tf = None if T is None else _noisy(rng, T)
            state = gate.pose_state(t, Tf)
            if state is None:
                state = gate.hold_state(t, pattern_ok(t))
            out.append((t, state, Tf))
    return out


def _still(t):
    return A0


def test_a_still_scope_is_accepted_after_the_hold_time_and_not_before(rng):
    gate = ViewGate()
    frames = _run(gate, rng, _still, 0.0, 1.0)
    states = [s for _, s, _ in frames]
    assert set(states) <= set(STATES)
    t_acc = [t for t, s, _ in frames if s == ACCEPTED]
    assert t_acc, "a still scope is never accepted"
    first_passing = min(t for t, s, _ in frames if s in (HOLDING, ACCEPTED))
    assert t_acc[0] - first_passing == pytest.approx(gate.rule.hold_s, abs=1.0 / FPS + 1e-9)
    assert states[0] == MOVING  # too few poses to tell yet ("settling")
    assert gate.speed_mm_s < gate.rule.max_speed_mm_s and gate.speed_deg_s < gate.rule.max_speed_deg_s


@pytest.mark.parametrize(("v_mm_s", "w_deg_s"), [(5.0, 0.0), (0.0, 3.0), (20.0, 10.0)])
def test_a_moving_scope_is_never_accepted_and_its_speed_is_measured(rng, v_mm_s, w_deg_s):
    axis = np.array([0.6, 0.0, 0.8])

    def moving(t):
        R = se3.exp_so3(math.radians(w_deg_s) * t * np.array([0.0, 1.0, 0.0]))
        return se3.from_R_t(A0[:3, :3] @ R, A0[:3, 3] + v_mm_s * t * axis)

    gate = ViewGate()
    frames = _run(gate, rng, moving, 0.0, 2.0)
    assert all(s == MOVING for _, s, _ in frames)
    assert gate.speed_mm_s == pytest.approx(v_mm_s, abs=1.0)  # the velocity noise of the window
    assert gate.speed_deg_s == pytest.approx(w_deg_s, abs=0.3)


def test_a_slow_drift_below_the_threshold_counts_as_still(rng):
    def drifting(t):
        return se3.from_R_t(A0[:3, :3], A0[:3, 3] + np.array([0.5 * t, 0.0, 0.0]))  # 0.5 mm/s

    frames = _run(ViewGate(), rng, drifting, 0.0, 1.0)
    assert any(s == ACCEPTED for _, s, _ in frames)


def test_a_jump_makes_the_scope_move_until_it_leaves_the_window(rng):
    A1 = se3.from_R_t(A0[:3, :3], A0[:3, 3] + [15.0, 0.0, 0.0])
    gate = ViewGate()
    frames = _run(gate, rng, lambda t: A0 if t < 1.0 else A1, 0.0, 2.5)
    after = [(t, s) for t, s, _ in frames if t >= 1.0]
    moving_until = max(t for t, s in after if s == MOVING)
    assert 1.0 + 0.5 * gate.rule.motion_window_s < moving_until <= 1.0 + gate.rule.motion_window_s + 1e-9
    accepted = [t for t, s in after if s == ACCEPTED]
    assert accepted and accepted[0] >= moving_until + gate.rule.hold_s - 1e-9


def test_a_lost_marker_resets_the_hold_and_the_window(rng):
    gate = ViewGate()
    frames = _run(gate, rng, lambda t: None if 0.4 <= t < 0.5 else A0, 0.0, 1.2)
    lost = [s for t, s, _ in frames if 0.4 <= t < 0.5]
    assert lost and set(lost) == {SCOPE_NOT_SEEN}
    assert not any(s == ACCEPTED for t, s, _ in frames if t < 0.5 + gate.rule.hold_s)
    assert [s for t, s, _ in frames if 0.5 <= t < 0.53] == [MOVING]  # the window starts again empty
    assert any(s == ACCEPTED for _, s, _ in frames)


def test_a_frame_without_the_pattern_resets_the_hold(rng):
    gate = ViewGate()
    frames = _run(gate, rng, _still, 0.0, 1.5, pattern_ok=lambda t: not 0.3 <= t < 0.35)
    assert {s for t, s, _ in frames if 0.3 <= t < 0.35} == {NO_PATTERN}
    accepted = [t for t, s, _ in frames if s == ACCEPTED]
    assert accepted[0] >= 0.35 + gate.rule.hold_s - 1e-9  # the hold starts again after the gap
    assert accepted[0] <= 0.35 + gate.rule.hold_s + 1.0 / FPS + 1e-9


def test_a_view_already_taken_is_too_close_until_the_scope_moves_far_enough(rng):
    gate = ViewGate()
    gate.take(A0)
    assert _run(gate, rng, _still, 0.0, 1.0)[-1][1] == TOO_CLOSE
    assert gate.closest_view == 0
    near = se3.from_R_t(A0[:3, :3] @ se3.exp_so3([0.0, 0.0, math.radians(3.0)]), A0[:3, 3] + [5.0, 0, 0])
    assert _final(rng, near, [A0]) == TOO_CLOSE
    turned = se3.from_R_t(A0[:3, :3] @ se3.exp_so3([0.0, 0.0, math.radians(8.0)]), A0[:3, 3])
    moved = se3.from_R_t(A0[:3, :3], A0[:3, 3] + [0.0, 12.0, 0.0])
    assert _final(rng, turned, [A0]) == ACCEPTED
    assert _final(rng, moved, [A0]) == ACCEPTED


def _final(rng, T, taken):
    gate = ViewGate()
    for V in taken:
        gate.take(V)
    frames = _run(gate, rng, lambda t: T, 0.0, 1.0)
    return ACCEPTED if any(s == ACCEPTED for _, s, _ in frames) else frames[-1][1]


def test_the_rule_refuses_thresholds_that_cannot_work():
    with pytest.raises(InputError, match="hold_s"):
        ViewRule(hold_s=0.1, motion_window_s=0.3)
    with pytest.raises(InputError, match="min_coverage"):
        ViewRule(min_coverage=0.0)
    with pytest.raises(InputError, match="max_speed_mm_s"):
        ViewRule(max_speed_mm_s=-1.0)
    with pytest.raises(InputError, match="ViewRule"):
        ViewGate({"hold_s": 1.0})
