"""HIL: the thesis's experiment on the digital twin (cell with a part + daemon, as processes).

One drawn cell (the demo's, rtctl.demo.experiment.DEMO_CELL_SEED, from sim/cells.toml's ranges) as
``rtctl demo --all`` runs it: slotting tests on it give the planner its cutting coefficients; the
6 mm plate first, whose uncompensated cut calibrates the cell for the predictive plans of the 3 mm
one, the thinnest and farthest from it; then the issue's claims are checked on its figures.  Where
each thickness is cut in the tests: 6 and 3 mm here, in the real-time cell; 4 mm is the README's
demo (tests/hil/test_demo_script.py), also real time; 5 mm runs the whole protocol in the twin's
fast physics mode (tests/unit/bench/test_robustness_study.py), the mode `rtctl bench robustness`
measures many drawn cells in, checked against the real-time cell by `rtctl bench fastmode`.  One
cell proves little about another: the distributions over cells are BENCHMARKS.md's.

Quick settings: the tool moves 12x faster than programmed (the twin's spindle alike, so forces are
those of the programmed feed); the RSI loop still runs at 4 ms.  Faster (16x, 24x with the step
limit raised) the feedback's lead over the servo lag and a stale-sample hold reach the daemon's
±3 mm path-deviation fault on a busy machine.  The planner's plans and FE grids and the twin's own
part model are cached ($RTCTL_CACHE or ~/.cache/rtctl), so only a first run pays for them.

The twin's physics are its own (sim/: its force law, vise, holder, plate tolerances, honest scans,
cut-to-cut variability), not the planner's: these are tests of the planner against a cell it can
only learn from slotting tests and scans.
"""

from __future__ import annotations

import os
import re
from dataclasses import replace
from pathlib import Path

import pytest

from rtctl.compensation.cell import load_cell
from rtctl.demo.experiment import (
    NO_TRACKER,
    STRATEGIES,
    ExperimentConfig,
    ThicknessResult,
    dial_tool_of,
    run_thickness,
    slotting_coefficients,
    table,
)
from rtctl.demo.tracker_free import calibrate_robot
from rtctl.plan_cache import default_cache_dir

pytestmark = [pytest.mark.hil, pytest.mark.timeout(1200)]

FEED_SCALE = 12.0
STEP_MM = 0.1
THICKNESSES_MM = (6.0, 3.0)  # 4 mm: tests/hil/test_demo_script.py; 5 mm: the fast mode (docstring)
CALIBRATION_MM = 6.0  # the one uncompensated cut the cell is fitted from, for every plate
THESIS_TABLE_3_1_MM = {6.0: 0.15, 5.0: 0.17, 4.0: 0.22, 3.0: 0.27}  # measured, non-compensated
MAX_HOLDS_PER_PLATE = 3  # tracker-stale holds redone; more says the loop, not the machine, is slow
MAX_REDONE_PER_PLATE = 3  # passes redone for late replies (the host starved the cell)
# Where the planner's 90 % intervals cover 80-100 % of the cuts over drawn cells (`rtctl bench
# robustness --cells 20`, BENCHMARKS.md): every plan at 6, 5 and 4 mm, and at 3 mm every plan but the
# thesis recipe's.  Its 3 mm plans program 1.8-2.3 mm, far past the 1 mm cut the cell was fitted on,
# and cover 75-85 % over the cells; the demo's cell is one of the misses (rigid -0.74 mm measured,
# -0.82 +- 0.07 predicted, in the fast mode), so they are not asserted there.
INTERVALS_HOLD_MM = (6.0, 5.0, 4.0)
RECIPE = ("rigid", "compliant", "compliant + angle")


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
        cfg = replace(cfg, coefficients=slotting_coefficients(cfg))  # the dynamometer, first
        cfg = replace(cfg, tool=dial_tool_of(cfg))  # the end mill's runout, on a dial indicator
        # The robot's local model and the arm's stiffness, for the cuts without the tracker.
        kit = calibrate_robot(work / "robot-local", cfg.cell_seed, cfg.desired_doc_mm, log.append)
        cfg = replace(cfg, robot_kit=kit)
        for t in THICKNESSES_MM:
            one = replace(cfg, thicknesses_mm=(t,), open_loop_pass=False)  # the demo test has it
            if t == CALIBRATION_MM:  # the arm's load is measured on this plate's cut: in sample
                one = replace(one, strategies=tuple(s for s in STRATEGIES if s != NO_TRACKER))
            else:
                first = out[CALIBRATION_MM].cell  # the cell and the arm's load: from its one cut
                scale = tuple(first["tool_force"]["force_scale"])
                one = replace(
                    one, cell=load_cell(Path(first["file"])), robot_kit=replace(kit, force_scale=scale)
                )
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


def test_the_robot_never_stopped_and_few_passes_were_redone(twin: dict[float, ThicknessResult]) -> None:
    for r in twin.values():
        print(f"{r.thickness_mm:g} mm: {r.late_redos} passes redone for late replies, {r.holds} holds")
        assert r.robot["rsi_stopped"] is False, r.robot  # RSI was running when the plate was done
        assert r.late_redos <= MAX_REDONE_PER_PLATE, (r.thickness_mm, r.late_redos)


def test_uncompensated_error_grows_and_is_of_the_thesiss_order(twin: dict[float, ThicknessResult]) -> None:
    e = {t: twin[t].cut("none").error_mm for t in THICKNESSES_MM}
    assert all(v is not None and v > 0.05 for v in e.values()), e  # left thick, above scan noise
    assert [e[t] for t in THICKNESSES_MM] == sorted(e[t] for t in THICKNESSES_MM), e  # type: ignore[type-var]
    # One drawn cell: of the order of the thesis's table 3.1; the median over drawn cells is held
    # to it within 25 % by `rtctl bench robustness` (BENCHMARKS.md).
    for t in THICKNESSES_MM:
        got, want = e[t], THESIS_TABLE_3_1_MM[t]
        assert got is not None and 0.5 * want <= got <= 1.5 * want, (t, got, want)


@pytest.mark.parametrize("t", THICKNESSES_MM)
def test_data_driven_removes_most_of_the_error_as_in_the_thesis(
    twin: dict[float, ThicknessResult], t: float
) -> None:
    imp = improvement(twin[t], "data-driven")
    assert imp is not None and imp >= 70.0, table([twin[t]])  # thesis table 4.8: 73-94 %


@pytest.mark.parametrize("t", THICKNESSES_MM)
@pytest.mark.parametrize("plan", ["predictive", "predictive spatial + angle"])
def test_predictive_plan_calibrated_on_one_cut_removes_most_of_the_error_within_its_interval(
    twin: dict[float, ThicknessResult], t: float, plan: str
) -> None:
    c = twin[t].cut(plan)
    imp = improvement(twin[t], plan)
    assert c.error_mm is not None and c.predicted_is_target, c.note
    # One drawn cell: most of the error removed.  The goal (P10 >= 80 % over drawn cells)
    # is measured by `rtctl bench robustness`: met at 4 and 3 mm, not at 5 (BENCHMARKS.md: by how much).
    assert imp is not None and imp >= 50.0, table([twin[t]])
    if t in INTERVALS_HOLD_MM:
        assert c.in_interval, (c.predicted_error_mm, c.predicted_interval_mm, c.error_mm)  # about its target


def test_every_cut_the_model_did_not_plan_measures_inside_its_interval(
    twin: dict[float, ThicknessResult],
) -> None:
    # none, data-driven and the recipe's cuts: the calibrated model's prediction with its 90 %
    # interval, stated before the cut.  The 6 mm uncompensated cut is the calibration itself.
    # Where the intervals hold over drawn cells: not the recipe's at 3 mm (INTERVALS_HOLD_MM).
    checked = []
    for r in (twin[t] for t in THICKNESSES_MM):
        for c in r.cuts:
            name = c.strategy
            if (
                c.predicted_is_target
                or c.error_mm is None
                or (r.thickness_mm == CALIBRATION_MM and name == "none")
                or (r.thickness_mm not in INTERVALS_HOLD_MM and name in RECIPE)
            ):
                continue
            checked.append((r.thickness_mm, name, c.predicted_error_mm, c.predicted_interval_mm, c.error_mm))
            assert c.in_interval, checked[-1]
    assert len(checked) >= 4, checked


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
        # The thesis's ~170 N at 1 mm, less where the drawn runout takes flutes out of the cut;
        # the thesis-recipe plans program up to ~3.6 mm at 3 mm (the rigid one).
        assert 50.0 < r.part["max_force_n"] < 400.0


def test_without_the_tracker_the_cut_follows_the_path_and_leaves_the_tracker_guided_part(
    twin: dict[float, ThicknessResult],
) -> None:
    # Issue 31: the robot's error planned out (a local model of 24 poses, the arm's identified
    # stiffness under the cut's force measured on the 6 mm calibration cut), no tracker in the
    # loop; the path error is the twin's true tool against the intended path, normal to the feed.
    # Cut at 3 mm only: the force on the arm is measured on the 6 mm plate's cut, so a 6 mm cut
    # would be in sample (`rtctl demo --all` cuts all four plates).
    for r in (twin[t] for t in THICKNESSES_MM if t != CALIBRATION_MM):
        free, guided = r.cut(NO_TRACKER), r.cut("predictive spatial + angle")
        held_out = re.search(r"held out ([\d.]+) mm", free.note)
        print(
            f"{r.thickness_mm:g} mm: without the tracker path error {free.tracking_rms_mm} mm RMS, part "
            f"error {free.error_mm} mm; tracker-guided {guided.error_mm} mm ({free.note})"
        )
        assert held_out is not None and float(held_out.group(1)) < 0.05  # the calibration's held-out residual
        assert free.tracking_rms_mm is not None and free.tracking_rms_mm <= 0.05  # guided: ~0.03, none: ~0.94
        assert free.error_mm is not None and guided.error_mm is not None
        # The goal (0.02 mm) is over drawn cells (`rtctl bench robustness`, BENCHMARKS.md: the median
        # met, the P90 0.016-0.027 mm); one cell is held to 0.03 mm.  This one, at 3 mm, measured
        # 0.019-0.022 mm in real time with depths past the planed scan's plane, where the fast mode
        # gave 0.002 mm (a gap between the fast mode's open-loop robot and the real-time cell's on
        # this path, not explained), and 0.009 mm in `rtctl demo --all` past the planing pass.
        assert abs(free.error_mm - guided.error_mm) <= 0.03, table([r])
