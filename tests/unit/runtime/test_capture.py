"""``rtctl calibrate capture``: what one pair holds, when it is refused, and the file it goes to.

The controller runs on an injected clock (robot packets every 4 ms, tracker samples at 1 kHz), as
in test_production_limits; the daemon's API and the CLI around take_pair are the HIL walk's
(tests/hil/test_commissioning.py).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rtctl.calibration import read_pairs_csv
from rtctl.calibration_capture import append_row, row_values
from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.errors import CalibrationError, SafetyError
from rtctl.examples import thesis_cut_path
from rtctl.runtime.capture import MAX_SAMPLE_AGE_MS, SETTLED_MM, take_pair
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES, SESSION_GAP_MS
from rtctl.testing.memory import MemoryTracker

POSE = (1470.0, -25.0, 830.0, 0.0, 0.0, 180.0)
Q_DEG = (1.0, -80.0, 95.0, 0.5, 30.0, -2.0)
# The probe as the tracker sees it: its own frame, 3 m from the robot; the pair keeps it raw.
PROBE_IN_TRACKER = np.array([-1810.0, 620.0, 1230.0, 30.0, 10.0, -170.0])


class Bench:
    def __init__(self, with_stop: bool = True) -> None:
        self.t_s = 100.0
        self.tracker = MemoryTracker(lambda: self.t_s)
        cfg = Config()
        cfg = replace(
            cfg,
            rsi=replace(cfg.rsi, with_stop=with_stop),
            frames=replace(cfg.frames, T_base_tracker=(3200.0, 1500.0, -400.0, -150.0, 0.0, 0.0)),
        )
        self.ctl = Controller(cfg, self.tracker, clock=lambda: self.t_s)
        self.ipoc = 10_000
        self.rist = POSE

    def packet(self, gap_ms: int = 4, sample: bool = True) -> None:
        self.t_s += gap_ms / 1000.0
        self.ipoc += gap_ms
        if sample:
            self.tracker.put(PROBE_IN_TRACKER)
        pkt = RobotPacket(self.ipoc, self.rist, POSE, Q_DEG, Q_DEG, 0)
        self.ctl.cycle(pkt, round(self.t_s * 1e9))
        self.ctl.after_reply()

    def steady(self) -> None:
        for _ in range(MIN_SESSION_CYCLES + 1):
            self.packet()


def test_a_pair_is_the_reported_pose_and_the_raw_sample_and_ends_the_session() -> None:
    b = Bench()
    b.steady()
    generation = b.ctl.generation
    pair = take_pair(b.ctl, b.t_s, move_on=True)
    assert b.ctl.generation > generation  # a reply prepared with Stop 0 is not sent: made again
    assert pair["robot_mm"] == list(POSE[:3]) and pair["robot_abc_deg"] == list(POSE[3:])
    assert pair["robot_joints_deg"] == list(Q_DEG)
    # Raw: the tracker frame's numbers, not the configured frames applied to them.
    assert np.allclose(pair["tracker_mm"], PROBE_IN_TRACKER[:3])
    assert pair["tracker_age_ms"] == 0.0
    assert b.ctl.rsi.released  # Stop 1 until the robot leaves this session
    with pytest.raises(SafetyError, match="pair is taken"):
        take_pair(b.ctl, b.t_s, move_on=True)
    b.ctl.load_path(thesis_cut_path())
    with pytest.raises(SafetyError, match="moving on from a capture pose"):
        b.ctl.command("arm")  # the robot program is leaving this session
    b.packet()
    assert b.ctl.rsi.released  # the same session: still Stop
    b.packet(gap_ms=SESSION_GAP_MS + 1500)  # RSI off, the PTP to the next pose, RSI on
    assert not b.ctl.rsi.released
    b.steady()
    assert take_pair(b.ctl, b.t_s, move_on=False)["ipoc"] == b.ipoc
    assert not b.ctl.rsi.released  # --stay: the program stays at this pose


@pytest.mark.parametrize(
    ("case", "why"),
    [
        ("armed", "the daemon is armed"),
        ("unsteady", "not steady"),
        ("moving", "still moving"),
        ("old sample", "ms old"),
        ("no stop", "rsi.with_stop is off"),
    ],
)
def test_a_pair_that_cannot_be_trusted_is_refused_naming_why(case: str, why: str) -> None:
    b = Bench(with_stop=case != "no stop")
    if case == "unsteady":
        for _ in range(MIN_SESSION_CYCLES - 5):
            b.packet()
    else:
        b.steady()
    if case == "armed":
        b.ctl.load_path(thesis_cut_path())
        b.ctl.command("arm")
    if case == "moving":
        b.rist = (POSE[0] + 2 * SETTLED_MM, *POSE[1:])
        b.packet()
    if case == "old sample":
        for _ in range(round(MAX_SAMPLE_AGE_MS / 4) + 2):
            b.packet(sample=False)
    with pytest.raises(SafetyError, match=why) as err:
        take_pair(b.ctl, b.t_s, move_on=True)
    assert err.value.code == "capture"
    assert not b.ctl.rsi.released  # refused: the robot stays at the pose


def test_captured_rows_read_back_as_pairs_with_their_joints(tmp_path: Path) -> None:
    b = Bench()
    b.steady()
    out = tmp_path / "pairs.csv"
    for k in range(3):
        assert append_row(out, f"pose{k + 1}", row_values(take_pair(b.ctl, b.t_s, move_on=False))) == k + 1
    data = read_pairs_csv(str(out))
    assert data.has_poses and data.robot_joints_deg is not None
    assert np.allclose(data.robot_mm, [POSE[:3]] * 3) and np.allclose(data.robot_joints_deg, [Q_DEG] * 3)
    assert np.allclose(data.tracker_mm, [PROBE_IN_TRACKER[:3]] * 3, atol=1e-5)


def test_a_pairs_file_capture_did_not_write_is_left_alone(tmp_path: Path) -> None:
    out = tmp_path / "pairs.csv"
    out.write_text("robot_x_mm,robot_y_mm,robot_z_mm,tracker_x_mm,tracker_y_mm,tracker_z_mm\n1,2,3,4,5,6\n")
    before = out.read_text()
    with pytest.raises(CalibrationError, match="header differs") as err:
        append_row(out, "pose1", [0.0] * 19)
    assert str(err.value).startswith(f"{out}:1: ")  # the file and its line
    assert out.read_text() == before and list(tmp_path.iterdir()) == [out]  # nothing half-written
