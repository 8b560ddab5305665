"""The robot's RSI session from its packets alone (rtctl.runtime.rsi_session)."""

from __future__ import annotations

import numpy as np
import pytest

from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES, RSI_RESTART_GAP_MS, SILENCE_S, RsiSession
from rtctl.runtime.safety import Blocker, Refusal

START = (1470.0, -25.0, 830.0, 0.0, 0.0, 180.0)
STEP = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])


def feed(s: RsiSession, ipocs: list[int], send: bool = True) -> list[bool]:
    """Packets at these IPOCs (receive time = IPOC in s / 1000); one STEP sent after each."""
    out = []
    for ipoc in ipocs:
        out.append(s.on_packet(RobotPacket(ipoc, START, delay=0), ipoc / 1000.0))
        if send:
            s.sent(STEP)
    return out


def test_the_first_packet_opens_a_session_at_the_robots_pose_with_no_correction() -> None:
    s = RsiSession(4)
    assert s.blocker(0.0) == Blocker(Refusal.ROBOT_NOT_CONNECTED, "robot not connected (no RSI packets)")
    assert feed(s, [1000, 1004, 1008]) == [True, False, False]
    assert s.p0 is not None and tuple(s.p0) == START
    assert np.allclose(s.total, 3 * STEP) and s.restarts == 0


def test_motion_waits_for_a_steady_session() -> None:
    s = RsiSession(4)
    ipocs = [1000 + 4 * k for k in range(MIN_SESSION_CYCLES)]
    feed(s, ipocs[:-1])
    now = ipocs[-2] / 1000.0
    assert s.blocker(now) == Blocker(
        Refusal.RSI_NOT_STEADY, f"robot's RSI session not steady yet ({MIN_SESSION_CYCLES - 1} of 25 cycles)"
    )
    feed(s, ipocs[-1:])
    assert s.just_steady and s.blocker(ipocs[-1] / 1000.0) is None
    gone = s.blocker(ipocs[-1] / 1000.0 + SILENCE_S + 0.001)
    assert gone is not None and gone.code is Refusal.ROBOT_NOT_CONNECTED


@pytest.mark.parametrize(
    ("after_ms", "why"),
    [(RSI_RESTART_GAP_MS + 1, "a jump past the restart gap"), (0, "the same IPOC"), (-100, "backwards")],
)
def test_a_restarted_rsi_is_a_new_session_and_its_corrections_are_gone(after_ms: int, why: str) -> None:
    s = RsiSession(4)
    feed(s, [1000 + 4 * k for k in range(MIN_SESSION_CYCLES)])
    assert s.last_ipoc is not None
    assert feed(s, [s.last_ipoc + after_ms], send=False) == [True], why
    assert s.restarts == 1 and np.array_equal(s.total, np.zeros(6)) and s.cycles == 1


def test_a_gap_up_to_the_restart_gap_is_lost_packets_not_a_new_session() -> None:
    s = RsiSession(4)
    assert feed(s, [1000, 1000 + RSI_RESTART_GAP_MS]) == [True, False]
    assert s.restarts == 0


def test_increments_the_robot_got_too_late_are_taken_back_out_of_c() -> None:
    s = RsiSession(4)
    # Sent after 1000, 1004, 1008; the packet at 1012 says two replies came too late.
    feed(s, [1000, 1004, 1008], send=True)
    s.on_packet(RobotPacket(1012, START, delay=2), 1.012)
    assert np.allclose(s.total, STEP) and s.last_delay == 2
    # A Delay that does not grow takes nothing back.
    s.on_packet(RobotPacket(1016, START, delay=2), 1.016)
    assert np.allclose(s.total, STEP)


def test_a_delay_larger_than_the_increments_kept_takes_back_only_those() -> None:
    s = RsiSession(4)
    feed(s, [1000])
    s.on_packet(RobotPacket(1004, START, delay=40), 1.004)
    assert np.allclose(s.total, np.zeros(6))


def test_joint_increments_the_robot_got_too_late_come_back_out_of_both_totals() -> None:
    s = RsiSession(4)
    dq = np.array([0.0, 0.002, -0.001, 0.0, 0.0, 0.0])
    for k, ipoc in enumerate([1000, 1004, 1008]):
        s.on_packet(RobotPacket(ipoc, START, delay=0), ipoc / 1000.0)
        s.sent(STEP, note=k, joint_deg=dq)
    assert np.allclose(s.total_joint_deg, 3 * dq)
    s.on_packet(RobotPacket(1012, START, delay=2), 1.012)
    assert np.allclose(s.total_joint_deg, dq) and np.allclose(s.total, STEP)
    assert s.lost == [1, 2]  # the notes of the two lost cycles, oldest first


def test_a_robot_on_another_cycle_is_named_once_steady() -> None:
    s = RsiSession(4)
    feed(s, [1000 + 12 * k for k in range(MIN_SESSION_CYCLES)])
    blocker = s.blocker(s.last_rx_mono_s)
    assert blocker is not None and blocker.code is Refusal.RSI_CYCLE
    assert "advances by 12 ms a packet but rsi.cycle_ms = 4" in blocker.text
    assert "0.333x its speed" in blocker.text
    # A lost packet only lengthens one step: the smallest step is the cycle.
    ok = RsiSession(4)
    feed(ok, [1000, 1008, *(1012 + 4 * k for k in range(MIN_SESSION_CYCLES))])
    assert ok.cycle_mismatch() is None
