"""The planner's cutting coefficients for a drawn cell, learnt as a user learns them: slotting tests
on a dynamometer (the twin writes the CSV, ``rtctl sim slotting``), fitted with ``rtctl plan
calibrate`` (thesis eq. 4.1) into a coefficients file that every plan of the cell then uses
(``--coefficients``).  The demo and ``rtctl bench robustness`` both start a cell with this."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rtctl.compensation.calibration import calibrate, load_mean_forces
from rtctl.compensation.coefficients import load_coefficients, save_coefficients
from rtctl.compensation.materials import CuttingCoefficients
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.tooling import CutConditions, EndMill, runout_from_dial
from rtctl.sim.cells import CellTruth
from rtctl.sim.dial import dial_readings_mm
from rtctl.sim.slotting import SLOT_DEPTH_MM, SLOT_TOOL, write_series

MATERIAL = "6061-T6"  # the elastic constants; the cutting coefficients come from the slotting fit


def calibrated_coefficients(truth: CellTruth, work: Path) -> tuple[CuttingCoefficients, dict[str, Any]]:
    """``rtctl sim slotting`` for this cell, then ``rtctl plan calibrate --out`` on its CSV: the
    coefficients file the cell's plans use (read back from the file, as ``--coefficients`` does)."""
    csv = write_series(truth, work / "slotting.csv")
    feeds, forces = load_mean_forces(csv)
    flutes, depth = int(SLOT_TOOL["flutes"]), SLOT_DEPTH_MM
    cal = calibrate(feeds, forces, flutes=flutes, axial_depth_mm=depth, source=str(csv))
    file = work / "coefficients.toml"
    save_coefficients(cal.coefficients, file, cal.provenance())
    k = load_coefficients(file)
    return k, {**k.as_dict(), "tests": cal.n_tests}


def plan_inputs(
    thickness_mm: float, coefficients: CuttingCoefficients, tool: EndMill | None = None
) -> PlanInputs:
    return PlanInputs(
        thickness_mm=thickness_mm,
        material=MATERIAL,
        cut=CutConditions(radial_depth_mm=1.0),
        tool=tool or EndMill(),
        coefficients=coefficients,
    )


def dial_tool(truth: CellTruth) -> tuple[EndMill, dict[str, Any]]:
    """The end mill as the planner knows it after ``rtctl sim dial``: the thesis's nominal tool
    with the runout of the dial's readings (``rtctl plan model --dial-mm``)."""
    readings = dial_readings_mm(truth)
    runout, phase = runout_from_dial(readings, source="rtctl sim dial")
    return EndMill(runout_mm=runout, runout_phase_deg=phase), {
        "dial_mm": readings,
        "runout_mm": runout,
        "runout_phase_deg": phase,
    }
