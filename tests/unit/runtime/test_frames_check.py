"""Frames that cannot be wrong silently (rtctl/runtime/frames_check.py): a start with tracker
feedback is refused with the default frames, and when the tracker's tool pose and the robot's own
disagree by more than the limit; without feedback neither check exists."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.examples import thesis_cut_path
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.frames_check import frames_blockers
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES
from rtctl.testing.memory import MemoryTracker

START = np.array(
    [1470.0, -25.0, 830.0, 0.0, 0.0, 180.0]
)  # the robot at RSI_ON, base frame (as test_prepared)


def armed(cfg: Config, tool_at: np.ndarray) -> Controller:
    """A controller armed on the example path, the robot at START, the tracker seeing ``tool_at``."""
    t = [100.0]
    tracker = MemoryTracker(lambda: t[0])
    ctl = Controller(cfg, tracker, clock=lambda: t[0])
    ctl.preconditions.extend(frames_blockers(cfg, ctl))
    here = tuple(float(v) for v in START)
    for k in range(MIN_SESSION_CYCLES + 2):
        t[0] += 0.004
        tracker.put(tool_at)
        ctl.cycle(RobotPacket(1000 + 4 * k, here, here), int(t[0] * 1e9))  # type: ignore[arg-type]
    ctl.load_path(thesis_cut_path())
    ctl.command("arm")
    return ctl


def calibrated(cfg: Config, **frames: object) -> Config:
    return replace(cfg, frames=replace(cfg.frames, calibrated_by="rtctl calibrate (test)", **frames))


def test_the_default_frames_refuse_a_start_with_feedback_and_say_how_to_calibrate() -> None:
    cfg = replace(Config(), robot=replace(Config().robot, model="none"))
    blocker = armed(cfg, START).start_blocker()
    assert blocker is not None and "uncalibrated defaults" in blocker.text
    assert "rtctl calibrate" in blocker.text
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
    blocker = armed(cfg, far).start_blocker()
    assert blocker is not None and "mm from where the robot says it is" in blocker.text
    assert f"{np.linalg.norm(far[:3] - START[:3]):.1f} mm" in blocker.text


def test_without_feedback_the_frames_are_not_checked() -> None:
    cfg = Config()
    cfg = replace(cfg, control=replace(cfg.control, feedback=False), robot=replace(cfg.robot, model="none"))
    assert frames_blockers(cfg, Controller(cfg, None)) == []
    assert armed(cfg, START + 50.0).start_blocker() is None  # default frames, far off: open loop
