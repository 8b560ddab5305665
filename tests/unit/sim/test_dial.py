"""``rtctl sim dial``: what a dial test indicator reads on a drawn cell's flutes, and the planner's
runout from it (rtctl.compensation.tooling.runout_from_dial)."""

from __future__ import annotations

import math

import pytest

from rtctl.cli import main
from rtctl.compensation.tooling import runout_from_dial
from rtctl.sim.cells import draw_cell
from rtctl.sim.dial import dial_readings_mm


@pytest.mark.parametrize("seed", range(1, 11))
def test_the_readings_give_the_drawn_runout_within_the_dials_error(seed: int) -> None:
    truth = draw_cell(seed)
    runout, phase = runout_from_dial(dial_readings_mm(truth))
    # The first harmonic of 4 readings with 1σ error s carries about s / sqrt(2) per component.
    tol = 4.0 * truth["tool.dial_error_mm"] / math.sqrt(2.0)
    true_r, true_ph = truth["tool.runout_mm"], math.radians(truth["tool.runout_phase_deg"])
    dx = runout * math.cos(math.radians(phase)) - true_r * math.cos(true_ph)
    dy = runout * math.sin(math.radians(phase)) - true_r * math.sin(true_ph)
    assert math.hypot(dx, dy) < tol


def test_an_ideal_tool_reads_only_the_dials_error_and_an_ideal_dial_the_truth() -> None:
    truth = draw_cell(3)
    no_runout = dial_readings_mm(truth.without("runout"))
    assert max(abs(v) for v in no_runout) < 4.0 * truth["tool.dial_error_mm"]
    exact = truth.without("tool")  # every tool value ideal: no runout, no dial error
    assert dial_readings_mm(exact) == pytest.approx([0.0] * 4, abs=1e-12)


def test_the_command_prints_one_reading_per_flute(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "dial", "--cell-seed", "1"]) == 0
    out = capsys.readouterr().out.split()
    assert [float(v) for v in out] == pytest.approx(dial_readings_mm(draw_cell(1)), abs=5e-5)
