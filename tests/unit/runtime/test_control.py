"""The control cycle against an in-memory tracker (the real tracker link is tested in drivers/)."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.drivers.tracker import TrackerStatus
from rtctl.errors import SafetyError
from rtctl.examples import thesis_cut_path
from rtctl.runtime.config import Config, LimitsConfig
from rtctl.runtime.control import Controller
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES
from rtctl.runtime.safety import Phase, State
from rtctl.testing.memory import MemoryTracker

START = np.array([1470.0, -25.0, 830.0, 0.0, 0.0, 180.0])


class Robot:
    """Minimal robot: applies relative corrections at once; the tool is off by a fixed error."""

    def __init__(
        self, ctl: Controller, tracker: MemoryTracker | None, error: np.ndarray | None = None
    ) -> None:
        self.ctl, self.tracker = ctl, tracker
        self.commanded = START.copy()
        self.error = np.zeros(6) if error is None else error
        self.ipoc = 1000
        self.late = 0  # what <Delay> reports: replies the robot got too late to apply
        self.drop_next = False  # the next reply arrives late: not applied

    def connect(self) -> None:
        """Packets until the RSI session is steady enough for motion to start."""
        for _ in range(MIN_SESSION_CYCLES):
            self.step()

    def step(self) -> tuple[float, ...]:
        if self.tracker is not None:
            self.tracker.put(self.commanded + self.error)
        pkt = RobotPacket(self.ipoc, tuple(self.commanded), delay=self.late)  # type: ignore[arg-type]
        self.ipoc += 4
        out = self.ctl.cycle(pkt, time.monotonic_ns())
        if self.drop_next:
            self.drop_next = False
            self.late += 1
        elif self.ctl.cfg.rsi.mode == "relative":
            self.commanded = self.commanded + np.array(out)
        else:
            self.commanded = START + np.array(out)
        return out


def make(
    mode: str = "relative", feedback: bool = True, estimator: bool = False, **limits: float
) -> tuple[Controller, MemoryTracker, Robot]:
    # The estimator is off here: this loop runs far faster than real time, so sample times mean
    # nothing; the estimator has its own tests and a HIL comparison against raw samples.
    cfg = Config()
    cfg = replace(
        cfg,
        rsi=replace(cfg.rsi, mode=mode),
        control=replace(cfg.control, feedback=feedback, feed_scale=10.0, estimator=estimator),
        limits=replace(LimitsConfig(), **limits),
    )
    tr = MemoryTracker()
    ctl = Controller(cfg, tr)
    return ctl, tr, Robot(ctl, tr)


def start_example_path(ctl: Controller, robot: Robot) -> None:
    """Connect the robot (one packet), then load, arm and start the thesis's cut."""
    robot.connect()
    ctl.load_path(thesis_cut_path())
    ctl.command("arm")
    ctl.command("start")


def test_idle_answers_every_packet_with_no_motion() -> None:
    ctl, _tr, robot = make()
    for _ in range(10):
        assert robot.step() == (0.0,) * 6
    assert ctl.state is State.IDLE and ctl.stats.cycles == 10


def test_absolute_mode_hold_keeps_the_total_not_zero() -> None:
    ctl, _tr, robot = make(mode="absolute")
    robot.step()
    ctl.total = np.array([1.0, 2.0, 0, 0, 0, 0])
    assert ctl.hold_correction() == (1.0, 2.0, 0.0, 0.0, 0.0, 0.0)  # zero would snap back to start


def test_nothing_starts_without_arm_and_preconditions() -> None:
    ctl, tr, robot = make()
    with pytest.raises(SafetyError, match="not allowed in state idle"):
        ctl.command("start")
    with pytest.raises(SafetyError, match="no path"):
        ctl.command("arm")
    ctl.load_path(thesis_cut_path())
    ctl.command("arm")
    with pytest.raises(SafetyError, match="robot not connected"):
        ctl.command("start")
    robot.step()  # the first packet of a session that may yet time out
    with pytest.raises(SafetyError, match="RSI session not steady yet"):
        ctl.command("start")
    robot.connect()
    tr.put(START, TrackerStatus.BEAM_BROKEN)
    with pytest.raises(SafetyError, match="tracker status"):
        ctl.command("start")
    tr.put(START, age_s=0.05)
    with pytest.raises(SafetyError, match="stale"):
        ctl.command("start")


def test_path_outside_the_correction_envelope_is_refused() -> None:
    ctl, _tr, robot = make(envelope_mm=20.0)
    robot.connect()
    ctl.load_path(thesis_cut_path())
    ctl.command("arm")
    with pytest.raises(SafetyError, match="outside the correction envelope"):
        ctl.command("start")


def run_to_end(ctl: Controller, robot: Robot, max_cycles: int = 20000) -> int:
    for k in range(max_cycles):
        robot.step()
        if ctl.state is not State.RUNNING:
            return k
    raise AssertionError("path did not finish")


def test_without_feedback_increments_the_robot_dropped_are_made_up() -> None:
    ctl, _tr, robot = make(feedback=False)
    start_example_path(ctl, robot)
    for k in range(400):  # every 40th reply late, from the approach into the cut
        robot.drop_next = k % 40 == 5
        robot.step()
    assert robot.late == 10
    run_to_end(ctl, robot)
    assert ctl.state is State.DONE
    assert ctl.path is not None
    end = ctl.path.commanded_mm_deg[-1]
    assert np.allclose(robot.commanded[:3], end[:3], atol=1e-9), robot.commanded[:3] - end[:3]
    assert np.allclose(ctl.total, robot.commanded - START, atol=1e-9)  # C is what the robot applied


@pytest.mark.parametrize("feedback", [True, False])
def test_a_run_of_late_replies_holds_the_path_back_not_the_robot(feedback: bool) -> None:
    """20 replies in a row reach the robot too late (a stalled PC): it stands still for them, and
    the path waits for it instead of running 20 steps ahead, which feedback would then chase."""
    ctl, _tr, robot = make(feedback=feedback)
    start_example_path(ctl, robot)
    while ctl.phase is not Phase.CUT:
        robot.step()

    def worst_off_path_mm(cycles: int) -> float:
        worst = 0.0
        for _ in range(cycles):
            robot.step()
            worst = max(worst, float(np.abs(robot.commanded - ctl.sp)[:3].max()))
        return worst

    before_mm = worst_off_path_mm(200)  # the feedback's own lead, and the step in flight
    assert ctl.state is State.RUNNING
    assert ctl.path is not None
    step_mm = ctl.path.feed_mm_min / 60.0 * ctl.cfg.control.feed_scale * ctl.dt_s  # 0.055 mm
    progress = ctl.progress
    for _ in range(20):
        robot.drop_next = True
        robot.step()
    after_mm = worst_off_path_mm(200)
    # No further off the path than before (run on, the setpoint would be 20 steps ahead).
    assert after_mm <= before_mm + 1e-3, (after_mm, before_mm, 20 * step_mm)
    assert robot.late == 20 and ctl.stats.lost_steps_redone == 20
    # The path moved on by the 200 cycles the robot applied, not by 220.
    duration_s = ctl.cycle_state.track.motion.traj.duration_s  # type: ignore[union-attr]
    assert ctl.progress - progress == pytest.approx(200 * 0.004 / duration_s, rel=1e-6)
    run_to_end(ctl, robot)
    assert ctl.state is State.DONE
    end = thesis_cut_path().commanded_mm_deg[-1, :3]
    assert np.allclose(robot.commanded[:3], end, atol=0.02)


def test_a_late_reply_across_an_operator_command_is_not_undone() -> None:
    ctl, _tr, robot = make()
    start_example_path(ctl, robot)
    while ctl.phase is not Phase.CUT:
        robot.step()
    for _ in range(100):  # up to the cut's feed
        robot.step()
    robot.drop_next = True
    robot.step()
    ctl.command("hold")  # between the late reply and the packet that says so
    ctl.command("resume")
    sp = ctl.sp.copy()
    robot.step()  # Delay +1: C is taken back, but the path is not put back across the resume
    assert ctl.stats.lost_steps_redone == 0
    assert np.linalg.norm(ctl.sp[:3] - sp[:3]) > 0.01  # moved on from where it was


def test_feedback_removes_a_static_robot_error_and_follows_the_path() -> None:
    ctl, _tr, robot = make()
    robot.error = np.array([0.6, -0.5, 0.5, 0.0, 0.0, 0.0])
    start_example_path(ctl, robot)
    errs = []
    for _ in range(20000):
        robot.step()
        if ctl.phase is Phase.CUT and ctl.state is State.RUNNING:
            errs.append(np.linalg.norm(ctl.sp[:3] - (robot.commanded + robot.error)[:3]))
        if ctl.state is not State.RUNNING:
            break
    assert ctl.state is State.DONE
    tool_end = (robot.commanded + robot.error)[:3]
    assert np.allclose(tool_end, thesis_cut_path().commanded_mm_deg[-1, :3], atol=0.02)
    assert np.sqrt(np.mean(np.square(errs))) < 0.1  # the issue's ≤ 0.1 mm, here at 10× the feed


def test_dry_run_streams_the_nominal_path_open_loop() -> None:
    ctl, _tr, robot = make(feedback=False)
    robot.error = np.array([0.6, -0.5, 0.5, 0.0, 0.0, 0.0])
    start_example_path(ctl, robot)
    run_to_end(ctl, robot)
    assert ctl.state is State.DONE
    # The robot's own pose ends on the path's end; the tool is off by the uncorrected error.
    assert np.allclose(robot.commanded[:3], thesis_cut_path().commanded_mm_deg[-1, :3], atol=1e-6)


def test_lost_tracker_holds_within_one_cycle_and_never_jumps() -> None:
    ctl, tr, robot = make()
    start_example_path(ctl, robot)
    for _ in range(50):
        robot.step()
    assert ctl.state is State.RUNNING
    robot.tracker = None  # no new samples from now on
    tr.put(robot.commanded, TrackerStatus.BEAM_BROKEN)
    out = robot.step()
    assert ctl.state is State.HOLD
    assert out == (0.0,) * 6
    before = robot.commanded.copy()
    for _ in range(100):
        assert robot.step() == (0.0,) * 6
    assert np.array_equal(robot.commanded, before)
    assert any(a.code == "hold" for a in ctl.alarms)
    with pytest.raises(SafetyError, match="tracker status"):
        ctl.command("resume")  # not while the beam is still broken
    robot.tracker = tr
    robot.step()
    ctl.command("resume")
    assert ctl.state is State.RUNNING


def test_a_lost_tracker_link_holds_at_once_even_with_a_fresh_last_sample() -> None:
    ctl, tr, robot = make()
    start_example_path(ctl, robot)
    for _ in range(20):
        robot.step()
    tr.connected = False  # the driver saw the link close; the last sample is still young
    assert robot.step() == (0.0,) * 6
    assert ctl.state is State.HOLD
    assert "tracker link lost" in ctl.alarms[-1].message
    with pytest.raises(SafetyError, match="tracker link lost"):
        ctl.command("resume")
    tr.connected = True
    robot.step()
    ctl.command("resume")
    assert ctl.state is State.RUNNING


def test_per_cycle_step_is_limited() -> None:
    ctl, _tr, robot = make(step_mm=0.07)
    robot.error = np.array([2.0, 0, 0, 0, 0, 0])
    start_example_path(ctl, robot)
    for _ in range(200):
        out = robot.step()
        assert max(abs(v) for v in out[:3]) <= 0.07 + 1e-12


def test_a_path_faster_than_the_step_limit_allows_is_refused() -> None:
    ctl, _tr, robot = make(step_mm=0.02)  # 5 mm/s at 4 ms; the path runs at 13.7 mm/s here
    robot.connect()
    ctl.load_path(thesis_cut_path())
    ctl.command("arm")
    with pytest.raises(SafetyError, match="per-cycle limit"):
        ctl.command("start")


def test_feedback_beyond_the_total_limit_is_a_fault_not_a_push() -> None:
    ctl, _tr, robot = make(feedback_total_mm=0.5)
    robot.error = np.array([1.0, 0, 0, 0, 0, 0])  # needs 1 mm of feedback; only 0.5 allowed
    start_example_path(ctl, robot)
    run_to_end(ctl, robot)
    assert ctl.state is State.FAULT
    assert ctl.alarms[-1].code == "correction_limit"
    assert robot.step() == (0.0,) * 6
    ctl.command("ack")
    assert ctl.state is State.IDLE


def test_rsi_restart_mid_path_is_a_fault_and_resets_the_correction() -> None:
    ctl, _tr, robot = make()
    start_example_path(ctl, robot)
    for _ in range(100):
        robot.step()
    robot.ipoc += 5000  # RSI_OFF / RSI_ON: the millisecond stamp jumped
    robot.step()
    assert ctl.state is State.FAULT and ctl.alarms[-1].code == "rsi_restart"
    assert np.allclose(ctl.total, 0.0)
