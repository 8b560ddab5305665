"""HIL: the thesis's experiment on the digital twin (cell with a part + daemon, as processes).

One run of rtctl.demo.experiment for 6 and 3 mm (module fixture), as ``rtctl demo --all`` runs it: the
6 mm plate first, whose uncompensated cut calibrates the cell for the predictive plans of the 3 mm
one, the thinnest and farthest from it; then the issue's claims are checked on its figures.  The
4 mm plate is the README's demo (tests/hil/test_demo_script.py).  The 5 mm plate, between 6 and
4 mm, is left to ``rtctl demo --all``: each plate is ~2.5 min of the suite's time.

Quick settings: the tool moves 12x faster than programmed (the twin's spindle alike, so forces are
those of the programmed feed); the RSI loop still runs at 4 ms.  Faster (16x, 24x with the step
limit raised) the feedback's lead over the servo lag and a stale-sample hold reach the daemon's
±3 mm path-deviation fault on a busy machine.  The planner's plans and FE grids and the twin's own
part model are cached ($RTCTL_CACHE or ~/.cache/rtctl), so only a first run pays for them.

The twin's part model is its own (sim/), not the planner's: these are tests of the planner against
a cell it can only learn from scans.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import pytest

from rtctl.compensation.cell import load_cell
from rtctl.demo.experiment import ExperimentConfig, ThicknessResult, run_thickness, table
from rtctl.plan_cache import default_cache_dir

pytestmark = [pytest.mark.hil, pytest.mark.timeout(1200)]

FEED_SCALE = 12.0
STEP_MM = 0.1
THICKNESSES_MM = (6.0, 3.0)  # and 4 mm: the README's demo (tests/hil/test_demo_script.py)
CALIBRATION_MM = 6.0  # the one uncompensated cut the cell is fitted from, for every plate
THESIS_TABLE_3_1_MM = {6.0: 0.15, 5.0: 0.17, 4.0: 0.22, 3.0: 0.27}  # measured, non-compensated
MAX_HOLDS_PER_PLATE = 3  # tracker-stale holds redone; more says the loop, not the machine, is slow


@pytest.fixture(scope="module")
def twin(tmp_path_factory: pytest.TempPathFactory) -> dict[float, ThicknessResult]:
    work = tmp_path_factory.mktemp("twin")
    log: list[str] = []
    out: dict[float, ThicknessResult] = {}
    cfg = ExperimentConfig(
        feed_scale=FEED_SCALE,
        step_mm=STEP_MM,
        workdir=work,
        cache_dir=Path(os.environ.get("RTCTL_CACHE") or default_cache_dir()) / "twin",
        progress=log.append,
        calibration_thickness_mm=CALIBRATION_MM,
    )
    try:
        for t in THICKNESSES_MM:
            one = replace(cfg, thicknesses_mm=(t,), open_loop_pass=False)  # the demo test has it
            if t != CALIBRATION_MM:
                one = replace(one, cell=load_cell(Path(out[CALIBRATION_MM].cell["file"])))
            out[t] = run_thickness(t, one)
    finally:
        print("\n".join(log))
    return out


def improvement(r: ThicknessResult, name: str) -> float | None:
    return r.cut(name).improvement_pct(r.cut("none").error_mm)


def test_tracker_feedback_holds_the_tool_to_the_path(twin: dict[float, ThicknessResult]) -> None:
    # Every cut follows the path to 0.1 mm RMS despite the robot's ~1 mm of kinematic error (the
    # open-loop air pass that shows it is the demo's, tests/hil/test_demo_script.py) and the force.
    for r in twin.values():
        for c in r.cuts:
            if c.tracking_rms_mm is not None:
                assert c.tracking_rms_mm <= 0.1, (r.thickness_mm, c.strategy, c.tracking_rms_mm)
        # KUKA's example Timeout (0.4 s) in the virtual robot: a stall of this machine that long
        # stops RSI and the pass is redone; the figures are what that must not spoil.
        print(f"{r.thickness_mm:g} mm: {r.robot['rsi_timeouts']} RSI stops, {r.holds} holds")


def test_uncompensated_error_grows_and_matches_the_thesis_where_not_fitted(
    twin: dict[float, ThicknessResult],
) -> None:
    e = {t: twin[t].cut("none").error_mm for t in THICKNESSES_MM}
    assert all(v is not None and v > 0.05 for v in e.values()), e  # left thick, above scan noise
    assert [e[t] for t in THICKNESSES_MM] == sorted(e[t] for t in THICKNESSES_MM), e  # type: ignore[type-var]
    # The twin's fixture was fitted to the 6 mm error only: 3 mm (and the demo's 4 mm) its predictions.
    for t in (3.0,):
        got, want = e[t], THESIS_TABLE_3_1_MM[t]
        assert got is not None and abs(got - want) <= 0.25 * want, (t, got, want)


@pytest.mark.parametrize("t", THICKNESSES_MM)
def test_data_driven_removes_90_percent(twin: dict[float, ThicknessResult], t: float) -> None:
    imp = improvement(twin[t], "data-driven")
    assert imp is not None and imp >= 90.0, table([twin[t]])


@pytest.mark.parametrize("t", THICKNESSES_MM)
@pytest.mark.parametrize("plan", ["predictive", "predictive spatial + angle"])
def test_predictive_plan_calibrated_on_one_cut_removes_80_percent_as_predicted(
    twin: dict[float, ThicknessResult], t: float, plan: str
) -> None:
    c = twin[t].cut(plan)
    imp = improvement(twin[t], plan)
    assert c.error_mm is not None and c.predicted_error_mm is not None, c.note
    assert imp is not None and imp >= 80.0, table([twin[t]])
    assert abs(c.predicted_error_mm - c.error_mm) <= 0.03, (c.predicted_error_mm, c.error_mm)


def test_the_model_predicts_every_cut_it_did_not_plan(twin: dict[float, ThicknessResult]) -> None:
    # The calibrated model's prediction of the uncompensated cut on plates it never saw.
    for t in (3.0,):
        c = twin[t].cut("none")
        assert c.predicted_error_mm is not None and c.error_mm is not None
        assert abs(c.predicted_error_mm - c.error_mm) <= 0.03, (t, c.predicted_error_mm, c.error_mm)


@pytest.mark.parametrize("t", [3.0])
def test_spatial_angle_plan_halves_the_face_tilt(twin: dict[float, ThicknessResult], t: float) -> None:
    static, spatial = twin[t].cut("predictive"), twin[t].cut("predictive spatial + angle")
    assert static.angle_deg is not None and spatial.angle_deg is not None
    assert spatial.angle_deg <= 0.5 * static.angle_deg, (static.angle_deg, spatial.angle_deg)


def test_thesis_recipe_plans_are_cut_and_reported(twin: dict[float, ThicknessResult]) -> None:
    for r in twin.values():
        for name in ("rigid", "compliant", "compliant + angle"):
            c = r.cut(name)
            if c.programmed_doc_mm is None:
                assert c.note and c.error_mm is None  # said so, did not cut
            else:
                assert c.error_mm is not None and c.scan_file, (r.thickness_mm, name)


def test_holds_during_the_cuts_are_few(twin: dict[float, ThicknessResult]) -> None:
    for r in twin.values():
        assert r.holds <= MAX_HOLDS_PER_PLATE, (r.thickness_mm, r.holds)


def test_twin_physics_fits_the_cycle(twin: dict[float, ThicknessResult]) -> None:
    for r in twin.values():
        # Equilibrium held as the cut advanced: within 2 µm, an order below the scan's noise.
        assert r.part["max_residual_mm"] < 2e-3
        assert r.part["step_us"]["p50"] < 300.0
        # The thesis's ~170 N at 1 mm; the thesis-recipe plans program up to ~2.1 mm at 3 mm
        # (the rigid one), whose force the force model puts near 250 N.
        assert 100.0 < r.part["max_force_n"] < 300.0
