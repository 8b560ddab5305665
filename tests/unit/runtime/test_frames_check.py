"""Frames that cannot be wrong silently (rtctl/runtime/frames_check.py): arming (and starting)
with tracker feedback is refused with the default frames, and when the tracker's tool pose and the
robot's own disagree by more than the limit; without feedback neither check exists."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.errors import SafetyError
from rtctl.examples import thesis_cut_path
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.frames_check import frames_blockers
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES
from rtctl.runtime.safety import Refusal, State
from rtctl.testing.memory import MemoryTracker

START = np.array(
    [1470.0, -25.0, 830.0, 0.0, 0.0, 180.0]
)  # the robot at RSI_ON, base frame (as test_prepared)


def loaded(cfg: Config, tool_at: np.ndarray) -> tuple[Controller, MemoryTracker, list[float]]:
    """A controller with the example path loaded, the robot at START, the tracker seeing ``tool_at``."""
    t = [100.0]
    tracker = MemoryTracker(lambda: t[0])
    ctl = Controller(cfg, tracker, clock=lambda: t[0])
    ctl.arm_checks.extend(frames_blockers(cfg, ctl))
    here = tuple(float(v) for v in START)
    for k in range(MIN_SESSION_CYCLES + 2):
        t[0] += 0.004
        tracker.put(tool_at)
        ctl.cycle(RobotPacket(1000 + 4 * k, here, here), int(t[0] * 1e9))  # type: ignore[arg-type]
    ctl.load_path(thesis_cut_path())
    return ctl, tracker, t


def armed(cfg: Config, tool_at: np.ndarray) -> Controller:
    ctl = loaded(cfg, tool_at)[0]
    ctl.command("arm")
    return ctl


def refused_arm(cfg: Config, tool_at: np.ndarray) -> str:
    ctl = loaded(cfg, tool_at)[0]
    with pytest.raises(SafetyError) as err:
        ctl.command("arm")
    assert err.value.code == "frames" and ctl.state is State.IDLE
    return str(err.value)


def calibrated(cfg: Config, **frames: object) -> Config:
    return replace(cfg, frames=replace(cfg.frames, calibrated_by="rtctl calibrate (test)", **frames))


def test_the_default_frames_refuse_to_arm_with_feedback_and_say_how_to_calibrate() -> None:
    cfg = replace(Config(), robot=replace(Config().robot, model="none"))
    why = refused_arm(cfg, START)
    assert "uncalibrated defaults" in why and "rtctl calibrate" in why
    assert armed(calibrated(cfg), START).start_blocker() is None  # the same cell, calibrated


def test_a_tracker_pose_far_from_the_robots_refuses_the_start_and_names_the_distance() -> None:
    cfg = calibrated(replace(Config(), robot=replace(Config().robot, model="none")))
    limit = cfg.frames.max_pose_disagreement_mm  # 5 mm
    near = START + np.array([0.8 * limit, 0, 0, 0, 0, 0])
    far = START + np.array([0.0, 0.6 * limit, 0.8 * limit + 0.1, 0, 0, 0])  # just over the limit
    ctl = armed(cfg, near)
    seen = ctl.pose_source.measure(ctl.pose_source.latest())  # type: ignore[arg-type]
    assert np.allclose(seen[:3], near[:3])  # the check had a tool pose to compare: not vacuous
    assert ctl.start_blocker() is None
    why = refused_arm(cfg, far)
    assert "mm from where the robot says it is" in why
    assert f"{np.linalg.norm(far[:3] - START[:3]):.1f} mm" in why


def test_a_tracker_that_moves_off_after_arming_blocks_the_start() -> None:
    cfg = calibrated(replace(Config(), robot=replace(Config().robot, model="none")))
    ctl, tracker, t = loaded(cfg, START)
    ctl.command("arm")
    t[0] += 0.001
    tracker.put(START + np.array([0.0, 0.0, 2 * cfg.frames.max_pose_disagreement_mm, 0, 0, 0]))
    blocker = ctl.start_blocker()
    assert blocker is not None and blocker.code is Refusal.FRAMES
    with pytest.raises(SafetyError, match=r"refused to start: .*mm from where the robot says"):
        ctl.command("start")


def test_without_feedback_the_frames_are_not_checked() -> None:
    cfg = Config()
    cfg = replace(cfg, control=replace(cfg.control, feedback=False), robot=replace(cfg.robot, model="none"))
    assert frames_blockers(cfg, Controller(cfg, None)) == []
    assert armed(cfg, START + 50.0).start_blocker() is None  # default frames, far off: open loop
