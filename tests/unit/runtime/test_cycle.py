"""The cycle as a value (rtctl.runtime.cycle): a step reads its inputs and returns a new state; a
prepared reply that is not sent leaves nothing behind; the recording row is read by name."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.examples import thesis_cut_path
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller, Prepared
from rtctl.runtime.cycle import CycleInputs, HoldCause, step
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES
from rtctl.runtime.safety import Blocker, Phase, Refusal, State
from rtctl.testing.memory import MemoryTracker

CYCLE_NS = 4_000_000
START = np.array([1470.0, -25.0, 830.0, 0.0, 0.0, 180.0])


class Cell:
    """A controller, a tracker on the tool and a robot that adds each reply (#RELATIVE)."""

    def __init__(self) -> None:
        cfg = Config()
        cfg = replace(cfg, control=replace(cfg.control, estimator=False, feed_scale=10.0))
        self.t_ns = 10_000 * CYCLE_NS
        self.tracker = MemoryTracker(lambda: self.t_ns / 1e9)
        self.rows: list[object] = []
        self.ctl = Controller(cfg, self.tracker, record=self.rows.append, clock=lambda: self.t_ns / 1e9)
        self.commanded = START.copy()
        self.ipoc = 1_000_000

    def packet(self) -> RobotPacket:
        here = tuple(float(v) for v in self.commanded)
        return RobotPacket(self.ipoc, here, here, None, None, 0)  # type: ignore[arg-type]

    def next_packet(self, sample: bool = True) -> RobotPacket:
        self.ipoc += 4
        self.t_ns += CYCLE_NS
        if sample:
            self.tracker.put(self.commanded + np.array([0.02, -0.01, 0.0, 0.0, 0.0, 0.0]))
        return self.packet()

    def step(self, sample: bool = True) -> tuple[float, ...]:
        out = self.ctl.cycle(self.next_packet(sample), self.t_ns)
        self.commanded = self.commanded + np.array(out)
        return out

    def prepare(self) -> Prepared:
        p = self.ctl.prepare(self.ipoc + 4, self.t_ns + CYCLE_NS)
        assert isinstance(p, Prepared), p
        return p

    def into_the_cut(self) -> None:
        for _ in range(MIN_SESSION_CYCLES):
            self.step()
        self.ctl.load_path(thesis_cut_path())
        self.ctl.command("arm")
        self.ctl.command("start")
        for _ in range(3000):
            self.step()
            if self.ctl.phase is Phase.CUT:
                break
        assert self.ctl.phase is Phase.CUT and self.ctl.state is State.RUNNING


@pytest.fixture
def cell() -> Cell:
    c = Cell()
    c.into_the_cut()
    return c


def test_a_prepared_reply_that_is_discarded_leaves_the_controller_as_it_was(cell: Cell) -> None:
    before, total, cycles = cell.ctl.cycle_state, cell.ctl.total.copy(), cell.ctl.stats.cycles
    p = cell.prepare()
    assert any(p.out) and p.step.state is not before  # it moves the robot, from a state of its own
    assert cell.ctl.cycle_state is before  # preparing changed nothing ...
    cell.ctl.discard(p)
    assert cell.ctl.cycle_state is before  # ... and neither does discarding
    assert np.array_equal(cell.ctl.total, total) and cell.ctl.stats.cycles == cycles
    # The packet (no newer sample) then gets the reply computed on its arrival: the prepared one.
    assert cell.step(sample=False) == p.out


def test_a_committed_reply_adopts_its_state_and_books_the_packet(cell: Cell) -> None:
    p = cell.prepare()
    pkt = cell.next_packet()
    cell.ctl.commit(p, pkt, cell.t_ns)
    assert cell.ctl.cycle_state is p.step.state
    assert cell.rows[-1] == p.step.row._replace(t_rx_ns=cell.t_ns)


def test_a_command_between_preparation_and_packet_makes_the_reply_unsendable(cell: Cell) -> None:
    seen: list[tuple[State, int]] = []
    cell.ctl.on_drop = lambda: seen.append((cell.ctl.state, cell.ctl.generation))
    before = cell.ctl.cycle_state
    p = cell.prepare()
    cell.ctl.command("hold")
    # The notification came once, after the change: the state is whole, the generation new.
    assert seen == [(State.HOLD, p.generation + 1)] and cell.ctl.generation != p.generation
    now = cell.ctl.cycle_state
    assert now.safety is State.HOLD and now.hold_cause is HoldCause.OPERATOR
    assert now.track is before.track  # the prepared cycle's step was never adopted
    cell.ctl.discard(p)  # as the preparer does with a reply of an old generation
    assert cell.ctl.cycle_state is now
    assert cell.step() == (0.0,) * 6  # held: "stay still"


def test_a_refused_command_changes_nothing_and_keeps_the_prepared_reply(cell: Cell) -> None:
    p = cell.prepare()
    before = cell.ctl.cycle_state
    with pytest.raises(Exception, match="not allowed in state running"):
        cell.ctl.command("start")
    assert cell.ctl.cycle_state is before and cell.ctl.generation == p.generation


def test_the_row_says_what_the_cycle_did_by_name(cell: Cell) -> None:
    out = cell.step()
    row = cell.rows[-1]
    assert row.state == "running" and row.phase == "cut" and row.reply == "off"  # type: ignore[attr-defined]
    assert row.loop == "closed"  # type: ignore[attr-defined]  # the cell's tracker steers
    assert row.ipoc == cell.ipoc and row.t_rx_ns == cell.t_ns and row.t_tx_ns == 0  # type: ignore[attr-defined]
    sp = (row.sp_x, row.sp_y, row.sp_z, row.sp_a, row.sp_b, row.sp_c)  # type: ignore[attr-defined]
    assert np.array_equal(sp, cell.ctl.sp)
    corr = (row.corr_x, row.corr_y, row.corr_z, row.corr_a, row.corr_b, row.corr_c)  # type: ignore[attr-defined]
    assert corr == out
    assert row.e_x == pytest.approx(row.sp_x - row.m_x)  # type: ignore[attr-defined]
    assert row.tracker_seq == cell.tracker.latest().seq and row.est_rejected == -1  # type: ignore[attr-defined,union-attr]


def inputs(ctl: Controller, **given: object) -> CycleInputs:
    """A running cycle's inputs: the tool where the setpoint is, nothing blocking."""
    sp = ctl.cycle_state.track.motion.sp
    here = list(sp)
    base = CycleInputs(
        1.0,
        1.0,
        None,
        list(sp),
        100,
        None,
        False,
        None,
        None,
        here,
        None,
        [0.0] * 6,
        None,
        4,
        4,
        0,
        -1,
        "off",
        "closed",
    )
    return base._replace(**given)


def test_the_step_is_a_function_of_its_state_and_inputs(cell: Cell) -> None:
    s, prm = cell.ctl.cycle_state, cell.ctl._params
    a, b = step(prm, s, inputs(cell.ctl)), step(prm, s, inputs(cell.ctl))
    assert a.state == b.state and a.reply == b.reply and a.row == b.row
    assert a.state.track.motion.t_phase_s > s.track.motion.t_phase_s  # the path moved on, in a
    assert cell.ctl.cycle_state is s  # the controller's state did not


def test_a_check_passed_in_as_a_value_holds_the_robot_and_says_why(cell: Cell) -> None:
    s, prm = cell.ctl.cycle_state, cell.ctl._params
    stale = Blocker(Refusal.TRACKER_STALE, "tracker sample is stale (25.0 ms old)")
    for given, cause in (
        ({"tracker": stale}, HoldCause.TRACKER),
        ({"hold_reason": "disk full"}, HoldCause.CHECK),
    ):
        st = step(prm, s, inputs(cell.ctl, **given))
        assert st.state.safety is State.HOLD and st.state.hold_cause is cause
        assert st.reply == (0.0,) * 6 and st.state.track.motion is s.track.motion  # no step of the path
        assert st.state.alarms[-1].code == "hold" and "holding: " in st.state.alarms[-1].message
        assert st.state.alarms[:-1] == s.alarms and s.safety is State.RUNNING  # the old state is as it was
