"""HOLDON pairs: what the KRC4 emulator's robot does with a missed reply, against a real Controller.

No sockets and no wall time: the daemon's ``Controller`` answers each packet, and the reply is
handed to the emulator's own ``_apply`` (the code its RSI cycle runs) or, for a dropped reply,
``None``: the robot's view of a reply that did not come in time.  KUKA's documented behaviour
(krl/README.md, "HOLDON"): on a miss HOLDON=1 repeats the last RECEIVE value, HOLDON=0 uses 0.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.examples import thesis_cut_path
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES
from rtctl.runtime.safety import Phase, State
from rtctl.sim.krc4 import Krc4Config, Krc4Emulator
from rtctl.sim.world import World

START = np.array([1470.0, -25.0, 830.0, 0.0, 0.0, 180.0])
CYCLE_S = 0.004


class Pair:
    """The daemon (dry run: the path streamed open-loop) and the emulated robot, one RSI mode."""

    def __init__(self, mode: str, holdon: int) -> None:
        cfg = Config()
        cfg = replace(
            cfg,
            rsi=replace(cfg.rsi, mode=mode),
            control=replace(cfg.control, feedback=False, feed_scale=10.0),
            robot=replace(cfg.robot, model="none"),
        )
        self.t_s = 100.0
        self.ctl = Controller(cfg, None, clock=lambda: self.t_s)
        self.robot = Krc4Emulator(Krc4Config(mode=mode, holdon=holdon), World())
        self.ipoc = 1_000_000
        self.misses = 0  # what <Delay> reports

    @property
    def pose(self) -> np.ndarray:
        return START + self.robot.total  # the robot's commanded pose: start pose + its correction

    def cycle(self, drop: bool = False) -> np.ndarray:
        """One packet; the reply reaches the robot unless ``drop``. Returns the robot's pose after."""
        self.t_s += CYCLE_S
        here = tuple(float(v) for v in self.pose)
        pkt = RobotPacket(self.ipoc, here, here, None, None, self.misses)  # type: ignore[arg-type]
        self.ipoc += 4
        reply = np.array(self.ctl.cycle(pkt, round(self.t_s * 1e9)))
        if drop:
            self.misses += 1
            self.robot._apply(None)
        else:
            self.robot._apply(reply)
        return self.pose

    def start_cut(self) -> None:
        for _ in range(MIN_SESSION_CYCLES):
            self.cycle()
        self.ctl.load_path(thesis_cut_path())
        self.ctl.command("arm")
        self.ctl.command("start")
        while self.ctl.phase is not Phase.CUT:
            self.cycle()
        for _ in range(20):
            self.cycle()
        assert np.linalg.norm(self.pose[:3] - START[:3]) > 20.0  # the approach moved it 25 mm


def max_step_mm(poses: list[np.ndarray]) -> float:
    return float(np.abs(np.diff(np.array(poses)[:, :3], axis=0)).max())


@pytest.mark.parametrize(("mode", "holdon"), [("absolute", 1), ("relative", 0)])
def test_the_right_pairing_never_moves_the_robot_on_a_dropped_reply(mode: str, holdon: int) -> None:
    pair = Pair(mode, holdon)
    pair.start_cut()
    step = pair.ctl.cfg.limits.step_mm
    poses = [pair.pose]
    for k in range(200):  # mid-cut, every 7th reply lost
        before = pair.pose
        after = pair.cycle(drop=k % 7 == 3)
        if k % 7 == 3:
            assert np.array_equal(after, before), "the robot moved on a missed reply"
        poses.append(after)
    assert max_step_mm(poses) <= step + 1e-12  # no catch-up jump either
    assert pair.ctl.state is State.RUNNING
    assert pair.misses == 29
    pair.ctl.command("hold")
    still = pair.cycle()
    for k in range(100):  # held, and half the replies lost: not a bit of motion
        assert np.array_equal(pair.cycle(drop=k % 2 == 0), still)


def test_absolute_with_holdon_0_snaps_back_to_the_start_pose_on_one_missed_reply() -> None:
    pair = Pair("absolute", 0)
    pair.start_cut()
    pair.ctl.command("hold")
    held = pair.cycle()
    snapped = pair.cycle(drop=True)
    assert np.array_equal(snapped, START)  # total 0: the whole way back, in one cycle
    assert np.linalg.norm(held[:3] - snapped[:3]) > 20.0
    assert np.array_equal(pair.cycle(), held)  # and forward again with the next reply


def test_relative_with_holdon_1_re_applies_the_last_increment_on_a_missed_reply() -> None:
    pair = Pair("relative", 1)
    pair.start_cut()
    before = pair.pose
    moved = pair.cycle() - before  # this cycle's increment along the path
    assert np.linalg.norm(moved[:3]) > 0.0
    again = pair.cycle(drop=True) - (before + moved)
    assert np.allclose(again, moved, atol=1e-12)  # one step nobody commanded for this cycle
    # Each miss is one more such step: the robot ends up ahead of where the daemon believes it is
    # (the daemon takes a lost increment back out of its total, the robot applied the old one).
    drift0 = pair.pose - (pair.ctl.p0 + pair.ctl.total)  # type: ignore[operator]
    for _ in range(5):
        pair.cycle(drop=True)
        pair.cycle()
    drift = pair.pose - (pair.ctl.p0 + pair.ctl.total)  # type: ignore[operator]
    assert np.linalg.norm(drift[:3]) > np.linalg.norm(drift0[:3]) + 4 * np.linalg.norm(moved[:3]) * 0.9


def test_a_robot_cycle_other_than_rsi_cycle_ms_is_an_alarm_and_blocks_the_start() -> None:
    """The one RSI setting the robot's packets show: IPOC is a millisecond stamp."""
    pair = Pair("relative", 0)  # the daemon expects #IPO_FAST, 4 ms
    for k in range(MIN_SESSION_CYCLES):
        pair.ipoc += 8  # the robot runs #IPO: +12 per packet
        pair.cycle(drop=k == 10)  # a lost packet (a larger step) does not confuse it
    assert pair.ctl.alarms and pair.ctl.alarms[-1].code == "rsi_config"
    assert "advances by 12 ms" in pair.ctl.alarms[-1].message
    pair.ctl.load_path(thesis_cut_path())
    pair.ctl.command("arm")
    assert "rsi.cycle_ms = 4" in str(pair.ctl.start_blocker())
    # The same robot at 4 ms: no alarm, nothing blocked.
    ok = Pair("relative", 0)
    for _ in range(MIN_SESSION_CYCLES):
        ok.cycle()
    assert ok.ctl.alarms == ()
    ok.ctl.load_path(thesis_cut_path())
    ok.ctl.command("arm")
    assert ok.ctl.start_blocker() is None


@pytest.mark.parametrize(("mode", "holdon"), [("absolute", 1), ("relative", 0)])
def test_with_the_right_pairing_lost_replies_are_made_up_and_the_path_ends_on_its_end(
    mode: str, holdon: int
) -> None:
    pair = Pair(mode, holdon)
    pair.start_cut()
    poses = [pair.pose]
    for k in range(5000):
        poses.append(pair.cycle(drop=k % 11 == 4))
        if pair.ctl.state is not State.RUNNING:
            break
    assert pair.ctl.state is State.DONE and pair.misses > 50
    end = thesis_cut_path().commanded_mm_deg[-1]
    assert np.allclose(pair.pose[:3], end[:3], atol=1e-9)  # open loop: only C's bookkeeping
    assert max_step_mm(poses) <= pair.ctl.cfg.limits.step_mm + 1e-12
