"""The motion sequencer on its own: approach, settle, cut and the retract (rtctl.runtime.motion)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rtctl.path import ToolPath
from rtctl.runtime.config import ControlConfig
from rtctl.runtime.motion import Event, MotionSequencer
from rtctl.runtime.safety import Phase

DT_S = 0.004
PTS = np.array([[1500.0, -10.0, 830.0, 0.0, 0.0, 180.0], [1510.0, -10.0, 830.0, 0.0, 0.0, 180.0]])
PATH = ToolPath(PTS, feed_mm_min=600.0)  # 10 mm at 10 mm/s: about a second


def run(seq: MotionSequencer, meas_of_sp: bool = True, n: int = 10_000) -> list[tuple[Phase, Event | None]]:
    """Advance until an event (or n cycles); the tool is wherever the setpoint is."""
    seen = []
    for _ in range(n):
        ev = seq.advance(seq.sp.copy() if meas_of_sp and np.all(np.isfinite(seq.sp)) else None)
        seen.append((seq.phase, ev))
        if ev is not None:
            break
    return seen


def test_approach_settle_cut_done_in_order_and_the_cut_ends_on_the_last_point() -> None:
    seq = MotionSequencer(ControlConfig(), DT_S)
    seq.begin(PATH, here=PTS[0] - np.array([5.0, 0, 0, 0, 0, 0]))
    assert seq.phase is Phase.APPROACH
    seen = run(seq)
    phases = [p for p, _ in seen]
    assert phases[0] is Phase.APPROACH and Phase.SETTLE in phases and phases[-1] is Phase.CUT
    order = [p for i, p in enumerate(phases) if i == 0 or p is not phases[i - 1]]
    assert order == [Phase.APPROACH, Phase.SETTLE, Phase.CUT]
    assert seen[-1][1] is Event.DONE and seq.progress == 1.0
    assert np.allclose(seq.sp, PTS[-1])
    # The settle held the first point for settle_time_s at least (0.3 s = 75 cycles).
    assert phases.count(Phase.SETTLE) >= 75


def test_already_at_the_start_there_is_no_approach() -> None:
    seq = MotionSequencer(ControlConfig(), DT_S)
    seq.begin(PATH, here=PTS[0].copy())
    assert seq.phase is Phase.SETTLE


def test_open_loop_goes_straight_to_the_cut() -> None:
    seq = MotionSequencer(replace(ControlConfig(), feedback=False), DT_S)
    seq.begin(PATH, here=PTS[0].copy())
    assert seq.phase is Phase.CUT


def test_a_tool_that_never_reaches_the_start_times_the_settle_out() -> None:
    cfg = replace(ControlConfig(), settle_timeout_s=1.0)
    seq = MotionSequencer(cfg, DT_S)
    seq.begin(PATH, here=PTS[0].copy())
    seen = run(seq, meas_of_sp=False)  # no measurement: the error is never known to be small
    assert seen[-1] == (Phase.SETTLE, Event.SETTLE_TIMEOUT)
    assert abs(len(seen) * DT_S - 1.0) <= 2 * DT_S


def test_the_cut_follows_the_feed_scale() -> None:
    # A stiff acceleration so that the feed, not the ramps, sets the cut's time.
    cfg = replace(ControlConfig(), accel_mm_s2=2000.0)
    slow, fast = (MotionSequencer(replace(cfg, feed_scale=k), DT_S) for k in (1.0, 4.0))
    n = []
    for seq in (slow, fast):
        seq.begin(PATH, here=PTS[0].copy())
        seen = run(seq)
        n.append(sum(p is Phase.CUT for p, _ in seen))
    assert 3.4 < n[0] / n[1] < 4.1, n  # 250 cycles at 10 mm/s, 62.5 at 40 mm/s, plus the ramps


def test_abort_keeps_where_the_path_ended_and_a_new_path_starts_from_nothing() -> None:
    seq = MotionSequencer(ControlConfig(), DT_S)
    seq.begin(PATH, here=PTS[0].copy())
    run(seq)
    seq.abort()
    assert seq.phase is Phase.NONE and seq.progress == 1.0
    seq.reset()
    assert seq.progress == 0.0


def test_the_retract_moves_the_setpoint_along_and_ends_with_zero() -> None:
    seq = MotionSequencer(ControlConfig(), DT_S)
    seq.begin(PATH, here=PTS[0].copy())
    seq.advance(PTS[0].copy())
    sp0 = seq.sp.copy()
    seq.begin_retract(iter([(0.0, -0.01, 0.0), (0.0, -0.01, 0.0)]))
    steps = [seq.retract_step() for _ in range(2)]
    assert seq.retracting
    assert np.allclose(sum(steps), [0, -0.02, 0, 0, 0, 0]) and np.allclose(seq.sp - sp0, sum(steps))
    assert np.array_equal(seq.retract_step(), np.zeros(6)) and not seq.retracting
    seq.begin_retract(iter([(0.0, -0.01, 0.0)]))
    seq.abort()
    assert not seq.retracting
