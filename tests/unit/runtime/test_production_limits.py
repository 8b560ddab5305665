"""Every safety limit at its production default, on an injected clock.

The controller runs with ``Config()`` as shipped (estimator on, 20 ms staleness, 0.1 mm steps, …)
against a robot and a tracker that live on a test clock: one robot packet every 4 ms, tracker
samples at the AT960's 1 kHz in between unless the test silences them.  No wall time is read, so
19 ms and 21 ms are exactly that, on any machine.  Each test first pins the default it exercises:
changing a default must be a decision that shows up here.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.drivers.tracker import TrackerStatus
from rtctl.errors import SafetyError
from rtctl.examples import thesis_cut_path
from rtctl.recording import RECORD_FIELDS
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.interlocks import InterlockConfig
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES
from rtctl.runtime.safety import Phase, Refusal, State
from rtctl.testing.memory import MemoryTracker

CYCLE_S = 0.004
SAMPLE_S = 0.001  # the AT960 at 1 kHz
EMULATOR_START = np.array([1470.0, -25.0, 830.0, 0.0, 0.0, 180.0])  # sim/krc4.py's start pose
ZERO6 = (0.0,) * 6
Q_HOME = (0.0, -90.0, 90.0, 0.0, 45.0, 0.0)


class Clock:
    """Monotonic seconds that move only when the test says so."""

    def __init__(self) -> None:
        self.t_s = 5000.0

    def __call__(self) -> float:
        return self.t_s


class Cell:
    """A robot that obeys RSI (or, with ``frozen``, a POSCORR window that lets nothing through)
    and reports RSol, a tracker on the tool, and the controller between them."""

    def __init__(
        self,
        cfg: Config | None = None,
        start: np.ndarray = EMULATOR_START,
        error: np.ndarray | None = None,
        joints: bool = True,
    ) -> None:
        self.clock = Clock()
        self.tracker = MemoryTracker(self.clock)
        self.rows: list[tuple[object, ...]] = []  # the recording's rows (RECORD_FIELDS)
        self.ctl = Controller(cfg or Config(), self.tracker, clock=self.clock, record=self.rows.append)
        self.start = start.copy()
        self.commanded = start.copy()
        self.error = np.zeros(6) if error is None else error  # tool pose − robot's commanded pose
        self.joints = joints
        self.frozen = False
        self.samples_per_cycle: int | None = None  # None: the AT960's 1 kHz
        self.tracker_status: TrackerStatus | None = TrackerStatus.OK  # None: no samples at all
        self.ipoc = 100_000
        self.late = 0  # the robot's <Delay>: replies it got too late to apply
        self.drop_next = False  # the next reply reaches the robot too late
        # Joint corrections: the robot applies AKorr to its joint angles, its pose follows them.
        model = self.ctl.robot_model
        self.q0_deg = model.inverse_kinematics(start, Q_HOME) if model is not None else np.array(Q_HOME)
        self.q_deg = self.q0_deg.copy()

    def step(self, dt_s: float = CYCLE_S) -> tuple[float, ...]:
        """One packet ``dt_s`` after the last, its reply applied the way the robot applies it."""
        t_s = self.clock.t_s + dt_s
        if self.tracker_status is not None:  # 1 kHz samples, the newest at the packet's time
            n = max(1, round(dt_s / SAMPLE_S)) if self.samples_per_cycle is None else self.samples_per_cycle
            for i in range(n):
                self.clock.t_s = t_s - (n - 1 - i) * SAMPLE_S
                self.tracker.put(self.commanded + self.error, self.tracker_status)
        self.clock.t_s = t_s
        here = tuple(float(v) for v in self.commanded)
        q = tuple(float(v) for v in self.q_deg) if self.joints else None
        pkt = RobotPacket(self.ipoc, here, here, q, q, self.late)  # type: ignore[arg-type]
        self.ipoc += 4
        out = self.ctl.cycle(pkt, round(self.clock.t_s * 1e9))
        self.ctl.after_reply()
        relative = self.ctl.cfg.rsi.mode == "relative"
        if self.drop_next:
            self.drop_next, self.late = False, self.late + 1
        elif self.frozen:
            pass
        elif self.ctl.cfg.rsi.correction == "joint":
            self.q_deg = self.q_deg + np.array(out) if relative else self.q0_deg + np.array(out)
            if self.ctl.robot_model is not None:
                self.commanded = self.ctl.robot_model.tool_pose_in_base(self.q_deg)
        elif relative:
            self.commanded = self.commanded + np.array(out)
        else:
            self.commanded = self.start + np.array(out)
        return out

    def start_path(self) -> None:
        for _ in range(MIN_SESSION_CYCLES):
            self.step()
        self.ctl.load_path(thesis_cut_path())
        self.ctl.command("arm")
        self.ctl.command("start")

    def run_until(self, pred: object, max_cycles: int) -> int:
        assert callable(pred)
        for k in range(max_cycles):
            if pred():
                return k
            self.step()
        raise AssertionError(f"not reached in {max_cycles} cycles: {self.ctl.state}, {self.ctl.alarms}")

    def cut(self) -> None:
        """Start the thesis's path and run into the cut."""
        self.start_path()
        self.run_until(lambda: self.ctl.phase is Phase.CUT, 2000)
        for _ in range(10):
            self.step()
        assert self.ctl.state is State.RUNNING


def deviation_from_nominal(cell: Cell) -> np.ndarray:
    return np.abs(cell.commanded - cell.ctl.sp)


# ------------------------------------------------------------------ tracker staleness


def stream_stops(cell: Cell, after_ms: int) -> None:
    """The tracker's stream stops ``after_ms`` into the cycle after the last packet (its samples
    up to then were read); the link stays up.  The robot keeps its 4 ms clock."""
    t_packet = cell.clock.t_s
    for i in range(1, after_ms + 1):
        cell.clock.t_s = t_packet + i * SAMPLE_S
        cell.tracker.put(cell.commanded + cell.error, TrackerStatus.OK)
    cell.clock.t_s = t_packet
    cell.tracker_status = None


@pytest.mark.parametrize("mode", ["relative", "absolute"])
@pytest.mark.parametrize(("age_ms", "holds"), [(19.0, False), (21.0, True)])
def test_a_sample_older_than_20_ms_holds_within_one_cycle(mode: str, age_ms: float, holds: bool) -> None:
    assert Config().limits.tracker_stale_ms == 20.0
    cfg = Config()
    cell = Cell(replace(cfg, rsi=replace(cfg.rsi, mode=mode)))
    cell.cut()
    # The last sample comes 1 ms (3 ms) after a packet: at the packets after it, on the robot's
    # 4 ms clock, it is 3, 7, 11, 15 and 19 ms old (1, 5, 9, 13, 17 and 21 ms).
    stream_stops(cell, 1 if age_ms == 19.0 else 3)
    n_before = 4 if age_ms == 19.0 else 5
    for _ in range(n_before):
        out = cell.step()
        assert cell.ctl.state is State.RUNNING
    still = cell.ctl.hold_correction()  # what "stay where you are" is before this packet
    out = cell.step()  # this packet sees the sample exactly age_ms old
    assert cell.ctl.pose_source.age_ms(cell.tracker.latest(), cell.clock.t_s) == pytest.approx(age_ms)
    if not holds:
        assert cell.ctl.state is State.RUNNING
        assert out != still  # still moving along the path
        still = cell.ctl.hold_correction()
        out = cell.step()  # 23 ms: the next cycle holds
    assert cell.ctl.state is State.HOLD
    assert "tracker sample is stale" in cell.ctl.alarms[-1].message
    # "Stay still": a zero increment (relative), the unchanged total (absolute).
    assert out == still
    assert (out == ZERO6) is (mode == "relative")
    hold = cell.ctl.hold_correction()
    pose = cell.commanded.copy()
    for _ in range(100):
        assert cell.step() == hold
    assert np.array_equal(cell.commanded, pose)


def test_a_stall_the_robot_stood_still_through_is_not_a_stale_tracker() -> None:
    """Nothing came for 30 ms, robot packets nor samples (an emulated cell's process stalled: the
    robot's clock, its IPOC, moved one cycle); then a packet before the tracker's next sample.
    By the wall the sample is 34 ms old, but the robot moved for one cycle on it: the cut goes on.
    The robot on its own clock with the stream stopped still holds at 21 ms, as above."""
    cell = Cell()
    cell.cut()
    cell.clock.t_s += 0.030
    cell.tracker_status = None
    cell.step()  # IPOC +4: the robot's schedule moved on, it did not send what it never ran
    sample = cell.tracker.latest()
    assert sample is not None and (cell.clock.t_s - sample.t_rx_mono_s) * 1000.0 == pytest.approx(34.0)
    assert cell.ctl.pose_source.age_ms(sample, cell.clock.t_s) == pytest.approx(4.0)
    assert cell.ctl.state is State.RUNNING
    cell.tracker_status = TrackerStatus.OK
    for _ in range(50):
        cell.step()
    assert cell.ctl.state is State.RUNNING and not cell.ctl.alarms
    stream_stops(cell, 3)
    for _ in range(5):  # 1 .. 17 ms
        cell.step()
    assert cell.ctl.state is State.RUNNING
    cell.step()  # 21 ms
    assert cell.ctl.state is State.HOLD and "stale (21.0 ms old)" in cell.ctl.alarms[-1].message


def recorded_tool_pose(cell: Cell) -> np.ndarray:
    """The tool pose the last cycle measured (the recording's m_x .. m_c)."""
    i = RECORD_FIELDS.index("m_x")
    return np.array(cell.rows[-1][i : i + 6], dtype=float)


def test_a_stall_the_robot_stood_still_through_is_not_extrapolated_into_a_phantom_error() -> None:
    """The whole cell stalls 12 ms mid-cut at 14 mm/s (robot and tracker: IPOC +4, no samples).
    The estimate is predicted by the robot's clock since its newest sample, where the tool is,
    not 16 ms on by the wall: 0.17 mm ahead, an error the PID would steer against."""
    cfg = Config()
    cell = Cell(replace(cfg, control=replace(cfg.control, feed_scale=10.0)))
    cell.cut()
    for _ in range(200):  # up to the cut's feed
        cell.step()
    off_mm = np.linalg.norm(recorded_tool_pose(cell)[:3] - cell.commanded[:3])
    assert off_mm < 0.06  # one 4 ms step at 14 mm/s: the pose the reply's motion starts from
    cell.clock.t_s += 0.012
    cell.samples_per_cycle = 1  # the tracker stalled too: its next sample comes with the packet
    before = cell.commanded.copy()
    cell.step()
    assert cell.ctl.state is State.RUNNING
    assert np.linalg.norm(recorded_tool_pose(cell)[:3] - before[:3]) < off_mm + 0.01


def test_a_backlog_of_robot_packets_read_with_the_tracker_gone_holds_by_the_robots_clock() -> None:
    """This process stalled 40 ms while the robot kept its clock, and the tracker stopped too: the
    ten packets waiting are read back to back.  Their replies are all too late to move the robot;
    the sample's age grows by a cycle with each of them, so the hold comes at the sixth (22 ms),
    before any packet that could still be answered in time."""
    cell = Cell()
    cell.cut()
    stream_stops(cell, 2)  # the last sample 2 ms after the last packet read on time
    cell.clock.t_s += 0.040 - 0.0001
    states = []
    for _ in range(10):
        cell.step(0.0001)  # IPOC +4 each, read 0.1 ms apart
        states.append(cell.ctl.state)
    assert states[:5] == [State.RUNNING] * 5 and states[5] is State.HOLD
    assert "stale (22.0 ms old)" in cell.ctl.alarms[-1].message


# ------------------------------------------------------------------ steady session, connection


def test_motion_starts_only_after_25_cycles_of_one_session_with_packets_fresh() -> None:
    cell = Cell()
    cell.ctl.load_path(thesis_cut_path())
    cell.ctl.command("arm")
    for _ in range(MIN_SESSION_CYCLES - 1):
        cell.step()
    with pytest.raises(SafetyError, match=r"RSI session not steady yet \(24 of 25 cycles\)") as refused:
        cell.ctl.command("start")
    assert refused.value.code == Refusal.RSI_NOT_STEADY.value
    cell.step()
    assert cell.ctl.start_blocker() is None
    # No packet for 199 ms: still connected; 201 ms: not (the tracker stays fresh meanwhile).
    cell.clock.t_s += 0.199
    cell.tracker.put(cell.commanded)
    assert cell.ctl.start_blocker() is None
    cell.clock.t_s += 0.002
    cell.tracker.put(cell.commanded)
    gone = cell.ctl.start_blocker()
    assert gone is not None and gone.code is Refusal.ROBOT_NOT_CONNECTED
    # A new session (the IPOC jumped: RSI_ON again) starts the count from zero.
    cell.ipoc += 10_000
    cell.step()
    assert "1 of 25" in str(cell.ctl.start_blocker())


# ------------------------------------------------------------------ per-cycle and total limits


def test_feedback_is_limited_to_0_1_mm_and_0_02_deg_per_cycle() -> None:
    lim = Config().limits
    assert (lim.step_mm, lim.step_deg) == (0.1, 0.02)
    # 2.5 mm and 0.5° off: the PID's first answers (Kp 0.05 → 0.125 mm, 0.025°) exceed one step.
    cell = Cell(error=np.array([0.0, 2.5, 0.0, 0.0, 0.0, 0.5]))
    cell.start_path()
    outs = np.array([cell.step() for _ in range(400)])
    # Pushed at the limit (unlimited, the first answers would be ≥ 0.125 mm / 0.025°), never past it.
    assert 0.099 < np.abs(outs[:, :3]).max() <= 0.1 + 1e-12
    assert 0.0199 < np.abs(outs[:, 3:]).max() <= 0.02 + 1e-12
    assert cell.ctl.state is State.RUNNING  # a limited push is not a fault


# 2.5 mm, not 2.9: the PID's integral overshoots a large start error during the approach (by
# ~0.37 mm here), so a static error from 2.8 mm up already faults at the 3 mm limit.
@pytest.mark.parametrize(("error_mm", "faults"), [(2.5, False), (3.1, True)])
def test_feedback_past_3_mm_off_the_nominal_path_is_a_fault(error_mm: float, faults: bool) -> None:
    assert Config().limits.feedback_total_mm == 3.0
    cell = Cell(error=np.array([0.0, error_mm, 0.0, 0.0, 0.0, 0.0]))
    cell.start_path()
    worst = 0.0
    for _ in range(3000):
        out = cell.step()
        if cell.ctl.state is State.RUNNING:
            worst = max(worst, float(deviation_from_nominal(cell)[1]))
        if cell.ctl.state is not State.RUNNING:
            break
        if cell.ctl.phase is Phase.CUT:
            break
    if faults:
        assert cell.ctl.state is State.FAULT and cell.ctl.alarms[-1].code == "correction_limit"
        assert out == ZERO6  # the step that would have crossed the limit was not sent
        assert worst <= 3.0 + 1e-9
        assert cell.step() == ZERO6
    else:
        assert cell.ctl.state is State.RUNNING and cell.ctl.phase is Phase.CUT
        assert error_mm <= worst <= 3.0  # overshoot included, inside the limit
        assert deviation_from_nominal(cell)[1] == pytest.approx(error_mm, abs=0.02)  # all corrected


# The same for the angles, at 1°: 0.8° corrects (with the integral's overshoot), 1.1° faults.
@pytest.mark.parametrize(("error_deg", "faults"), [(0.8, False), (1.1, True)])
def test_feedback_past_1_deg_off_the_nominal_path_is_a_fault(error_deg: float, faults: bool) -> None:
    assert Config().limits.feedback_total_deg == 1.0
    cell = Cell(error=np.array([0.0, 0.0, 0.0, error_deg, 0.0, 0.0]))  # the tool turned about Z (A)
    cell.start_path()
    worst = 0.0
    for _ in range(3000):
        out = cell.step()
        if cell.ctl.state is not State.RUNNING or cell.ctl.phase is Phase.CUT:
            break
        worst = max(worst, float(deviation_from_nominal(cell)[3]))
    if faults:
        assert cell.ctl.state is State.FAULT and cell.ctl.alarms[-1].code == "correction_limit"
        assert "±1° off the nominal path" in cell.ctl.alarms[-1].message
        assert out == ZERO6  # the step that would have crossed the limit was not sent
        assert worst <= 1.0 + 1e-9
        assert cell.step() == ZERO6
    else:
        assert cell.ctl.state is State.RUNNING and cell.ctl.phase is Phase.CUT
        assert error_deg <= worst <= 1.0
        assert deviation_from_nominal(cell)[3] == pytest.approx(error_deg, abs=0.01)  # all corrected


# ------------------------------------------------------------------ correction envelope


def envelope_start(offset: np.ndarray) -> np.ndarray:
    """A robot pose at RSI_ON ``offset`` from the path's farthest reach: x past its far end
    (the path runs along +X), the rest from its first point."""
    pts = thesis_cut_path().commanded_mm_deg
    start = pts[0].copy()
    start[0] = pts[:, 0].max()
    return start + offset


@pytest.mark.parametrize(
    ("offset", "refused"),
    [
        # the path's far end 149.9 mm (150.1 mm) from the robot, along X
        ((-149.9, 0.0, 0.0, 0.0, 0.0, 0.0), False),
        ((-150.1, 0.0, 0.0, 0.0, 0.0, 0.0), True),
        # the robot's C 4.9° (5.1°) from the path's 180°, on the other branch of ±180°
        ((0.0, 0.0, 0.0, 0.0, 0.0, -355.1), False),
        ((0.0, 0.0, 0.0, 0.0, 0.0, -354.9), True),
    ],
)
def test_a_path_beyond_150_mm_or_5_deg_of_the_start_pose_is_refused(
    offset: tuple[float, ...], refused: bool
) -> None:
    lim = Config().limits
    assert (lim.envelope_mm, lim.envelope_deg) == (150.0, 5.0)
    cell = Cell(start=envelope_start(np.array(offset)))
    for _ in range(MIN_SESSION_CYCLES):
        cell.step()
    cell.ctl.load_path(thesis_cut_path())
    cell.ctl.command("arm")
    if refused:
        with pytest.raises(SafetyError, match=r"outside the correction envelope \(±150 mm, ±5°\)") as exc:
            cell.ctl.command("start")
        assert exc.value.code == Refusal.ENVELOPE.value and cell.ctl.state is State.ARMED
        assert cell.step() == ZERO6  # and the robot is told to stay where it is
    else:
        cell.ctl.command("start")
        assert cell.ctl.state is State.RUNNING
        assert cell.step() != ZERO6  # on its way to the path


def test_the_envelope_is_judged_around_each_sessions_start_pose_and_each_path() -> None:
    cell = Cell(start=envelope_start(np.array([-150.1, 0.0, 0.0, 0.0, 0.0, 0.0])))
    for _ in range(MIN_SESSION_CYCLES):
        cell.step()
    cell.ctl.load_path(thesis_cut_path())
    cell.ctl.command("arm")
    blocker = cell.ctl.start_blocker()
    assert blocker is not None and blocker.code is Refusal.ENVELOPE
    # The robot is jogged 0.2 mm nearer and RSI switched on again: a new start pose
    cell.commanded = cell.commanded + np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    cell.ipoc += 10_000
    for _ in range(MIN_SESSION_CYCLES):
        cell.step()
    assert cell.ctl.start_blocker() is None
    # A path that reaches 1 mm farther is judged anew
    far = thesis_cut_path()
    far.points_mm_deg[-1, 0] += 1.0
    cell.ctl.load_path(far)
    cell.ctl.command("arm")
    blocker = cell.ctl.start_blocker()
    assert blocker is not None and blocker.code is Refusal.ENVELOPE


# ------------------------------------------------------------------ settle timeout


def test_a_start_that_never_settles_holds_after_15_s() -> None:
    c = Config().control
    assert (c.settle_timeout_s, c.settle_tolerance_mm) == (15.0, 0.02)
    path0 = thesis_cut_path().commanded_mm_deg[0]
    # The robot stands 0.5 mm off the path start and lets no correction through (a POSCORR
    # window of zero): the error never settles, and RSol shows the robot not moving.
    cell = Cell(start=path0 + np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
    cell.frozen = True
    cell.samples_per_cycle = 1  # 15 s of cycles: the settle judges the error, not the sample rate
    cell.start_path()
    cell.run_until(lambda: cell.ctl.phase is Phase.SETTLE, 100)
    cycles = cell.run_until(lambda: cell.ctl.state is not State.RUNNING, 4000)
    assert 15.0 < cycles * CYCLE_S <= 15.0 + 2 * CYCLE_S
    assert cell.ctl.state is State.HOLD and cell.ctl.alarms[-1].code == "settle_timeout"
    assert cell.step() == ZERO6


# ------------------------------------------------------------------ auto_resume


def break_beam_for(cell: Cell, cycles: int) -> None:
    cell.tracker_status = TrackerStatus.BEAM_BROKEN
    for _ in range(cycles):
        assert cell.step() == ZERO6
    cell.tracker_status = TrackerStatus.OK


def test_by_default_a_tracker_hold_waits_for_the_operator() -> None:
    assert Config().control.auto_resume is False
    cell = Cell()
    cell.cut()
    break_beam_for(cell, 10)
    assert cell.ctl.state is State.HOLD
    for _ in range(500):  # 2 s of a clean, settled tracker: still held
        assert cell.step() == ZERO6
    assert cell.ctl.state is State.HOLD
    cell.ctl.command("resume")
    cell.step()
    assert cell.ctl.state is State.RUNNING


def test_auto_resume_waits_for_the_estimate_to_settle_and_never_over_a_spindle_fault() -> None:
    cfg = Config()
    cfg = replace(cfg, control=replace(cfg.control, auto_resume=True))
    need = cfg.estimator.settle_samples
    assert cfg.estimator.reinit_gap_s < 0.5
    cell = Cell(cfg)
    cell.cut()
    break_beam_for(cell, 125)  # 0.5 s: past the estimator's re-init gap, so it must settle anew
    assert cell.ctl.state is State.HOLD
    cycles = cell.run_until(lambda: cell.ctl.state is State.RUNNING, 500)
    assert cycles * 4 >= need  # not before `need` accepted 1 kHz samples
    assert cell.ctl.pose_source.estimator is not None and cell.ctl.pose_source.estimator.settled
    # The same with the spindle faulted meanwhile: held, whatever the tracker does.
    spindle_fault: list[str | None] = [None]
    cell.ctl.retract_checks.append(lambda: spindle_fault[0])
    break_beam_for(cell, 125)
    spindle_fault[0] = "spindle fault (code 0x2310)"
    for _ in range(500):
        assert cell.step() == ZERO6
    assert cell.ctl.state is State.HOLD


def test_auto_resume_resumes_only_the_trackers_own_hold() -> None:
    # A hold from another check (a cell interlock) waits for the operator even with auto_resume
    # on, once the check clears: what held is kept by the check, not read from the reason's text.
    cfg = Config()
    cell = Cell(replace(cfg, control=replace(cfg.control, auto_resume=True)))
    cell.cut()
    guard: list[str | None] = ["tracker stand guard door open"]  # its text starts with "tracker"
    cell.ctl.hold_checks.append(lambda: guard[0])
    assert cell.step() == ZERO6 and cell.ctl.state is State.HOLD
    guard[0] = None
    for _ in range(500):  # 2 s with every check clear and the tracker settled
        assert cell.step() == ZERO6
    assert cell.ctl.state is State.HOLD


@pytest.mark.slow  # 15 s of 1 kHz samples through the estimator: ~10 s here
def test_auto_resume_never_lifts_a_settle_timeout_even_after_a_tracker_hold() -> None:
    # What held is set with every hold: a tracker hold the operator resumed must not make the
    # next hold, a settle timeout, look like the tracker's own (it would resume, time out at once
    # and hold again, every cycle).
    cfg = Config()
    cfg = replace(cfg, control=replace(cfg.control, auto_resume=True))
    path0 = thesis_cut_path().commanded_mm_deg[0]
    cell = Cell(cfg, start=path0 + np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
    cell.frozen = True  # the error never settles (as in the settle-timeout test)
    cell.start_path()
    cell.run_until(lambda: cell.ctl.phase is Phase.SETTLE, 100)
    break_beam_for(cell, 10)
    assert cell.ctl.state is State.HOLD
    cell.step()
    cell.ctl.command("resume")
    cell.run_until(lambda: cell.ctl.state is not State.RUNNING, 4000)
    assert cell.ctl.state is State.HOLD and cell.ctl.alarms[-1].code == "settle_timeout"
    for _ in range(500):
        assert cell.step() == ZERO6
        assert cell.ctl.state is State.HOLD  # never resumed, not even for one cycle
    assert [a.code for a in cell.ctl.alarms].count("settle_timeout") == 1


# ------------------------------------------------------------------ no_joints


@pytest.mark.parametrize("joints", [True, False])
def test_joint_corrections_without_joint_angles_hold_at_the_first_move(joints: bool) -> None:
    cfg = Config()
    cfg = replace(cfg, rsi=replace(cfg.rsi, correction="joint"))
    cell = Cell(cfg, joints=joints)
    cell.start_path()
    out = cell.step()
    if joints:
        assert cell.ctl.state is State.RUNNING and out != ZERO6  # AK increments toward the path
    else:
        assert cell.ctl.state is State.HOLD and cell.ctl.alarms[-1].code == "no_joints"
        assert out == ZERO6
        assert np.array_equal(cell.ctl.total, np.zeros(6))  # nothing counted as sent


@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_joint_replies_the_robot_got_too_late_hold_the_path_back(mode: str) -> None:
    """A stall of 25 late replies mid-cut in joint mode: the robot stood still for them, and the
    path waits for it (as in Cartesian mode) instead of running 25 steps, 1.4 mm, ahead."""
    cfg = Config()
    cfg = replace(cfg, rsi=replace(cfg.rsi, correction="joint", mode=mode))
    cell = Cell(cfg)
    cell.cut()
    for _ in range(300):  # up to the cut's feed
        cell.step()
    q_before = cell.q_deg.copy()
    for _ in range(25):
        cell.drop_next = True
        cell.step()
    assert np.array_equal(cell.q_deg, q_before)  # the robot really stood still
    cell.step()  # Delay +25: the path goes back to before the first lost step
    assert cell.ctl.stats.lost_steps_redone == 25
    worst = 0.0
    for _ in range(200):
        cell.step()
        worst = max(worst, float(deviation_from_nominal(cell)[:3].max()))
    assert cell.ctl.state is State.RUNNING
    assert worst < 0.2, worst  # the feedback's own lead, not a 1.4 mm gap to chase
    # The joint total is what the robot holds: absolute replies carry no catch-up jump.
    assert np.allclose(cell.ctl.rsi.total_joint_deg, cell.q_deg - cell.q0_deg, atol=1e-9)


# ------------------------------------------------------------------ spindle fault while blind


def spindle_cell() -> tuple[Cell, list[str | None]]:
    cell = Cell()
    cell.ctl.interlock_cfg = InterlockConfig()
    fault: list[str | None] = [None]
    cell.ctl.retract_checks.append(lambda: fault[0])
    cell.cut()
    return cell, fault


def test_a_spindle_fault_with_the_tracker_seeing_backs_off_along_the_wall_normal() -> None:
    cell, fault = spindle_cell()
    fault[0] = "spindle fault (code 0x2310)"
    assert cell.step() == ZERO6  # the fault cycle: not even the cut's feed-forward
    assert cell.ctl.state is State.HOLD and "retracting 2 mm" in cell.ctl.alarms[-1].message
    before = cell.commanded.copy()
    for _ in range(400):
        cell.step()
    moved = cell.commanded - before
    assert moved[1] == pytest.approx(-2.0, abs=1e-9)  # −Y: out of the material
    assert np.allclose(moved[[0, 2, 3, 4, 5]], 0.0)


@pytest.mark.parametrize("blind", ["stale", "beam_broken"])
def test_a_spindle_fault_while_the_tracker_is_blind_holds_without_moving(blind: str) -> None:
    cell, fault = spindle_cell()
    fault[0] = "spindle fault (code 0x2310)"
    if blind == "stale":
        fault[0] = None
        stream_stops(cell, 3)
        for _ in range(5):  # up to 17 ms old; at the next packet 21 ms
            cell.step()
        assert cell.ctl.state is State.RUNNING
        fault[0] = "spindle fault (code 0x2310)"
        out = cell.step()
    else:
        cell.tracker_status = TrackerStatus.BEAM_BROKEN
        out = cell.step()
    assert out == ZERO6 and cell.ctl.state is State.HOLD
    assert cell.ctl.alarms[-1].message.startswith("holding (no retract): spindle fault")
    still = cell.commanded.copy()
    cell.tracker_status = TrackerStatus.OK  # the tracker sees again: still no blind move later
    for _ in range(400):
        assert cell.step() == ZERO6
    assert np.array_equal(cell.commanded, still)
    with pytest.raises(SafetyError, match="retracted after a spindle fault"):
        cell.ctl.command("resume")


# ------------------------------------------------------------------ angle branches


@pytest.mark.parametrize("robot_c_deg", [-180.0, 179.99])
def test_an_angle_on_the_other_branch_of_180_deg_is_never_motion(robot_c_deg: float) -> None:
    """The robot reports C = −180 where the path says 180 (the same orientation): no 360° step."""
    start = EMULATOR_START.copy()
    start[5] = robot_c_deg
    cell = Cell(start=start)
    cell.start_path()
    outs_l = []
    while cell.ctl.phase is not Phase.CUT and len(outs_l) < 2000:  # approach, settle, the cut
        outs_l.append(cell.step())
    outs = np.array(outs_l + [cell.step() for _ in range(20)])
    assert cell.ctl.state is State.RUNNING and cell.ctl.phase is Phase.CUT
    assert np.abs(outs[:, 3:]).max() <= 0.02 + 1e-12
    # Only the 0.01° the robot really is off the path (when it is) was corrected, not 359.99°.
    assert abs(float(np.sum(outs[:, 5]))) <= 0.0100001
