"""The motion sequencer on its own: approach, settle, cut and the retract (rtctl.runtime.motion)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rtctl.path import ToolPath
from rtctl.runtime.config import ControlConfig
from rtctl.runtime.motion import Event, MotionState, Sequencer
from rtctl.runtime.safety import Phase

DT_S = 0.004
PTS = np.array([[1500.0, -10.0, 830.0, 0.0, 0.0, 180.0], [1510.0, -10.0, 830.0, 0.0, 0.0, 180.0]])
PATH = ToolPath(PTS, feed_mm_min=600.0)  # 10 mm at 10 mm/s: about a second


def run(
    seq: Sequencer, m: MotionState, meas_of_sp: bool = True, n: int = 10_000
) -> tuple[MotionState, list[tuple[Phase, Event | None]]]:
    """Advance until an event (or n cycles); the tool is wherever the setpoint is."""
    seen = []
    for _ in range(n):
        finite = all(np.isfinite(m.sp))
        m, ev = seq.advance(m, list(m.sp) if meas_of_sp and finite else None)
        seen.append((m.phase, ev))
        if ev is not None:
            break
    return m, seen


def test_approach_settle_cut_done_in_order_and_the_cut_ends_on_the_last_point() -> None:
    seq = Sequencer(ControlConfig(), DT_S)
    m = seq.begin(MotionState(), PATH, here=PTS[0] - np.array([5.0, 0, 0, 0, 0, 0]))
    assert m.phase is Phase.APPROACH
    m, seen = run(seq, m)
    phases = [p for p, _ in seen]
    assert phases[0] is Phase.APPROACH and Phase.SETTLE in phases and phases[-1] is Phase.CUT
    order = [p for i, p in enumerate(phases) if i == 0 or p is not phases[i - 1]]
    assert order == [Phase.APPROACH, Phase.SETTLE, Phase.CUT]
    assert seen[-1][1] is Event.DONE and m.progress == 1.0
    assert np.allclose(m.sp, PTS[-1])
    # The settle held the first point for settle_time_s at least (0.3 s = 75 cycles).
    assert phases.count(Phase.SETTLE) >= 75


def test_a_step_is_a_new_value_and_the_old_one_is_unchanged() -> None:
    seq = Sequencer(ControlConfig(), DT_S)
    m0 = seq.begin(MotionState(), PATH, here=PTS[0] - np.array([5.0, 0, 0, 0, 0, 0]))
    m1, _ = seq.advance(m0, None)
    m2, _ = seq.advance(m0, None)
    assert m1 == m2 and m1 is not m0  # the same step from the same value, however often
    assert m0.t_phase_s == 0.0 and m1.t_phase_s == DT_S
    assert np.isnan(m0.sp[0]) and m1.sp[0] > PTS[0][0] - 5.0


def test_already_at_the_start_there_is_no_approach() -> None:
    seq = Sequencer(ControlConfig(), DT_S)
    assert seq.begin(MotionState(), PATH, here=PTS[0].copy()).phase is Phase.SETTLE


def test_open_loop_goes_straight_to_the_cut() -> None:
    seq = Sequencer(replace(ControlConfig(), feedback=False), DT_S)
    assert seq.begin(MotionState(), PATH, here=PTS[0].copy()).phase is Phase.CUT


def test_a_tool_that_never_reaches_the_start_times_the_settle_out() -> None:
    seq = Sequencer(replace(ControlConfig(), settle_timeout_s=1.0), DT_S)
    m = seq.begin(MotionState(), PATH, here=PTS[0].copy())
    _, seen = run(seq, m, meas_of_sp=False)  # no measurement: the error is never known to be small
    assert seen[-1] == (Phase.SETTLE, Event.SETTLE_TIMEOUT)
    assert abs(len(seen) * DT_S - 1.0) <= 2 * DT_S


def test_the_cut_follows_the_feed_scale() -> None:
    # A stiff acceleration so that the feed, not the ramps, sets the cut's time.
    cfg = replace(ControlConfig(), accel_mm_s2=2000.0)
    n = []
    for k in (1.0, 4.0):
        seq = Sequencer(replace(cfg, feed_scale=k), DT_S)
        _, seen = run(seq, seq.begin(MotionState(), PATH, here=PTS[0].copy()))
        n.append(sum(p is Phase.CUT for p, _ in seen))
    assert 3.4 < n[0] / n[1] < 4.1, n  # 250 cycles at 10 mm/s, 62.5 at 40 mm/s, plus the ramps


def test_abort_keeps_where_the_path_ended_and_a_new_path_starts_from_nothing() -> None:
    seq = Sequencer(ControlConfig(), DT_S)
    m, _ = run(seq, seq.begin(MotionState(), PATH, here=PTS[0].copy()))
    m = seq.abort(m)
    assert m.phase is Phase.NONE and m.progress == 1.0
    assert seq.reset(m).progress == 0.0


def test_the_retract_moves_the_setpoint_along_and_ends_with_zero() -> None:
    seq = Sequencer(ControlConfig(), DT_S)
    m, _ = seq.advance(seq.begin(MotionState(), PATH, here=PTS[0].copy()), list(PTS[0]))
    sp0 = np.array(m.sp)
    m = seq.begin_retract(m, ((0.0, -0.01, 0.0), (0.0, -0.01, 0.0)))
    steps = []
    for _ in range(2):
        m, d, ev = seq.retract_step(m)
        steps.append(np.array(d))
        assert ev is None
    assert m.retracting
    assert np.allclose(sum(steps), [0, -0.02, 0, 0, 0, 0]) and np.allclose(np.array(m.sp) - sp0, sum(steps))
    m, d, ev = seq.retract_step(m)
    assert d == (0.0,) * 6 and ev is Event.RETRACT_DONE and not m.retracting
    assert not seq.abort(seq.begin_retract(m, ((0.0, -0.01, 0.0),))).retracting
