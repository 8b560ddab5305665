"""One drawn cell through the user's protocol (``rtctl bench robustness``; issue 28).

What a user with a dynamometer, a scanner and this planner does on a new cell, here on a drawn
twin (``rtctl.sim.cells``) in the fast physics mode (``rtctl.sim.fastcell``):

1. slotting tests on a dynamometer (``rtctl sim slotting``) → ``plan calibrate`` → coefficients;
2. the 6 mm plate: planing pass, the uncompensated 1 mm cut and its scans → ``calibrate-cell``;
3. at each of 5, 4 and 3 mm, on the planed plate (restored before every cut, as the thesis planed
   before every test): none; data-driven (from that plate's own uncompensated cut, thesis ch. 3);
   the thesis recipe's rigid and compliant plans; predictive static; predictive spatial + angle;
   then the cell updated from the spatial + angle cut's own scan, and that plan cut again; last,
   the spatial + angle path without the tracker (rtctl/bench/robustness_robot.py).

The planner sees only the CSV, the scans and the paths, never the drawn truth, which is returned
beside the figures for the report.  Every cut except the calibration cut is out of sample: its
measured error is checked against the interval the planner stated before it was cut.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.bench.robustness_robot import robot_kit
from rtctl.compensation.cell import CellCompliance
from rtctl.compensation.cutscan import path_raw_band_z_mm
from rtctl.compensation.measure import analyse_cut
from rtctl.compensation.models import error_fraction, geometric_series_doc_mm
from rtctl.compensation.pathout import compensated_path
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.robotplan import RobotKit
from rtctl.compensation.uncertainty import within_interval
from rtctl.demo.experiment import NO_TRACKER
from rtctl.demo.experiment_plans import PREDICTIVE, PlatePredictor, calibrate, thesis_plan
from rtctl.demo.slotting import calibrated_coefficients, dial_tool, plan_inputs
from rtctl.errors import RtctlError
from rtctl.examples import thesis_cut_path
from rtctl.path import ToolPath
from rtctl.sim.cells import draw_cell
from rtctl.sim.fastcell import FastCell

FloatArray = np.ndarray
DESIRED_DOC_MM = 1.0
# The names the demo prints (rtctl.demo.experiment), and the one step past it: the spatial + angle
# plan replanned from the cell updated with that plan's own scan.
UPDATED = "predictive spatial + angle, updated"
PLANS = (
    "none",
    "data-driven",
    "rigid",
    "compliant",
    "predictive",
    "predictive spatial + angle",
    UPDATED,
    NO_TRACKER,
)
TARGET_PLANS = frozenset((*PREDICTIVE, UPDATED, NO_TRACKER))  # their "predicted" is the plan's target (~0)


@dataclass(frozen=True)
class StudyConfig:
    """What one study runs; JSON-able, so a Dask worker gets it as it is."""

    workdir: str
    cache_dir: str | None = None
    thicknesses_mm: tuple[float, ...] = (5.0, 4.0, 3.0)
    calibration_mm: float = 6.0
    ideal: tuple[str, ...] = ()  # hidden-physics groups switched off (the ablation of a missed goal)
    # What the predictive plans and the cell's fit take the cut's depth past: the planing pass
    # (``--planing-path``, rtctl/compensation/planing.py) or the planed scan's plane.
    face: str = "planing"


@dataclass
class CutRow:
    plan: str
    programmed: str  # radial depth / tilt, as the demo prints it
    error_mm: float | None = None  # nominal - actual depth from the scans (None: not cut)
    predicted_mm: float | None = None
    interval_mm: float | None = None  # half-width of the stated 90 % interval
    note: str = ""

    def as_dict(self, none_error_mm: float | None) -> dict[str, Any]:
        imp = None
        if self.error_mm is not None and none_error_mm:
            imp = (1.0 - abs(self.error_mm) / abs(none_error_mm)) * 100.0
        return {
            "plan": self.plan,
            "programmed": self.programmed,
            "error_mm": self.error_mm,
            "improvement_pct": imp,
            "predicted_mm": self.predicted_mm,
            "predicted_is_target": self.plan in TARGET_PLANS,
            "interval_mm": self.interval_mm,
            "in_interval": within_interval(self.error_mm, self.predicted_mm, self.interval_mm),
            "note": self.note,
        }


@dataclass
class Plate:
    """One planed plate of the drawn cell and the planner's view of it."""

    cell: FastCell
    inputs: PlanInputs
    work: Path
    cache: Path
    nominal: ToolPath = field(default_factory=lambda: thesis_cut_path(DESIRED_DOC_MM))
    face: str = "planing"  # StudyConfig.face

    def __post_init__(self) -> None:
        self.recipe, self.grid = thesis_plan(self.inputs, self.cache)  # on the thesis's tool
        self.cell.reset()
        planing = self.cell.planing_pass()
        self.cell.snapshot("planed")
        t = self.inputs.thickness_mm
        self.name = f"cell{self.cell.truth.seed}-{t:g}mm"  # every scan its own scanner draw
        self.planed_pts = self.cell.scan(f"{self.name}-planed")
        self.cuts = 0
        # The raw face below the cut, which both scans see: the milled scan is registered there.
        self.raw_band_z_mm = path_raw_band_z_mm(self.nominal, self.grid.geometry, self.inputs.tool.radius_mm)
        self.planing_path = planing if self.face == "planing" else None  # the pass run, as the user has it

    def predictor(self, cell: CellCompliance) -> PlatePredictor:
        return PlatePredictor(self.inputs, self.grid, cell, self.planed_pts, self.nominal, self.planing_path)

    def cut(self, path: ToolPath, tracker: bool = True) -> tuple[float, float, FloatArray]:
        """(error mm, actual depth mm, milled scan) of ``path`` cut on the restored planed plate,
        with the tracker loop or without it (open loop)."""
        self.cell.restore("planed")
        self.cell.run(path, tracker=tracker)
        self.cuts += 1
        milled = self.cell.scan(f"{self.name}-milled-{self.cuts}")
        m = analyse_cut(self.planed_pts, milled, DESIRED_DOC_MM, raw_band_z_mm=self.raw_band_z_mm)
        return m.error_mm, m.actual_doc_mm, milled

    def static_path(self, doc_mm: float, tilt_deg: float = 0.0, strategy: str = "") -> ToolPath:
        return compensated_path(
            self.nominal,
            static_y_mm=doc_mm - DESIRED_DOC_MM,
            tilt_deg=tilt_deg,
            provenance={"strategy": strategy},
        )


def _programmed(doc_mm: float, tilt_deg: float = 0.0) -> str:
    return f"{doc_mm:.3f}" + (f"/{tilt_deg:.2f}°" if tilt_deg else "")


def _predict(predictor: PlatePredictor, path: ToolPath) -> tuple[float, float]:
    p = predictor.predict(path)
    return p.error_mm, p.interval_mm


def run_plate(
    t: float, plate: Plate, cell: CellCompliance, kit: RobotKit | None = None
) -> tuple[list[CutRow], dict[str, Any]]:
    """Every plan of the protocol on one planed plate (step 3 of the module docstring); with
    ``kit``, the spatial + angle plan again without the tracker (rtctl/bench/robustness_robot.py)."""
    rows: list[CutRow] = []
    predictor = plate.predictor(cell)

    def cut(
        plan: str, path: ToolPath, programmed: str, note: str = "", p: PlatePredictor = predictor
    ) -> CutRow:
        pred, half = _predict(p, path)  # stated before the cut
        err, _, milled = plate.cut(path)
        row = CutRow(plan, programmed, err, pred, half, note)
        rows.append(row)
        row_milled[plan] = (path, milled)
        return row

    row_milled: dict[str, tuple[ToolPath, FloatArray]] = {}
    none = cut("none", plate.nominal, _programmed(DESIRED_DOC_MM))
    assert none.error_mm is not None
    eps = error_fraction(DESIRED_DOC_MM, DESIRED_DOC_MM - none.error_mm)
    try:
        dd = geometric_series_doc_mm(DESIRED_DOC_MM, eps)
        cut("data-driven", plate.static_path(dd, strategy="data-driven"), _programmed(dd), f"eps {eps:.3f}")
    except RtctlError as exc:
        rows.append(CutRow("data-driven", "-", note=str(exc)))
    r = plate.recipe
    for plan, doc in (("rigid", r.doc_rigid_mm), ("compliant", r.doc_compliant_mm)):
        if doc is None:  # the recipe said "not compensable" (its eps >= 1): reported, not cut
            rows.append(CutRow(plan, "-", note="; ".join(r.notes) or "not compensable"))
            continue
        cut(plan, plate.static_path(doc, strategy=plan), _programmed(doc))
    for plan in PREDICTIVE:
        try:
            pp, path = predictor.plan(plan)
        except RtctlError as exc:
            rows.append(CutRow(plan, "-", note=str(exc)))
            continue
        cut(plan, path, _programmed(DESIRED_DOC_MM + float(pp.offset_y_mm.mean()), float(pp.tilt_deg.mean())))
    updated_cell = None
    own = row_milled.get("predictive spatial + angle")
    if own is not None:  # the cell updated from that plan's own scan (calibrate-cell --prior)
        path, milled = own
        updated_cell, _ = calibrate(
            plate.inputs,
            plate.grid,
            plate.planed_pts,
            milled,
            path,
            plate.work / "cell-updated.toml",
            ("planed scan", "spatial + angle scan"),
            prior=cell,
            planing_path=plate.planing_path,
        )
        p2 = plate.predictor(updated_cell)
        try:
            pp, path2 = p2.plan("predictive spatial + angle")
            cut(
                UPDATED,
                path2,
                _programmed(DESIRED_DOC_MM + float(pp.offset_y_mm.mean()), float(pp.tilt_deg.mean())),
                p=p2,
            )
        except RtctlError as exc:
            rows.append(CutRow(UPDATED, "-", note=str(exc)))
    # Last, so the cuts before it (and their scanner and cut-to-cut draws) are as without it.
    best = row_milled.get("predictive spatial + angle")
    if kit is not None and best is not None:
        assert plate.inputs.coefficients is not None  # the cell's own, from its slotting tests
        free, _off = kit.compensate(best[0], plate.inputs, plate.inputs.coefficients)
        pred, half = _predict(predictor, best[0])
        err, _, _ = plate.cut(free, tracker=False)
        rows.append(CutRow(NO_TRACKER, "open loop", err, pred, half, "the spatial + angle path, no tracker"))
    info: dict[str, Any] = {"data_driven_eps": eps, "recipe_notes": list(r.notes), "cuts": plate.cuts}
    if kit is not None and best is not None:
        # The baseline of that cut's distance from the tracker-guided one: the same path cut again
        # with the tracker, its own cut-to-cut variability and scan.
        info["guided_again_error_mm"] = plate.cut(best[0])[0]
    if updated_cell is not None:
        info["updated_cell"] = updated_cell.as_dict()
    return rows, info


def run_cell(seed: int, cfg: StudyConfig) -> dict[str, Any]:
    """The whole protocol on the cell drawn from ``seed`` (a worker's unit of work)."""
    t0 = time.perf_counter()
    truth = draw_cell(seed).without(*cfg.ideal)
    work = Path(cfg.workdir) / f"cell-{seed}"
    work.mkdir(parents=True, exist_ok=True)
    cache = Path(cfg.cache_dir) if cfg.cache_dir else work / "cache"
    coefficients, coeff_info = calibrated_coefficients(truth, work)
    tool, dial_info = dial_tool(truth)

    def plate(t: float) -> Plate:
        fast = FastCell(truth, t, cache_dir=cache, seed=seed)
        return Plate(fast, plan_inputs(t, coefficients, tool), work / f"{t:g}mm", cache, face=cfg.face)

    cal = plate(cfg.calibration_mm)
    cal_err, cal_doc, milled = cal.cut(cal.nominal)
    kit, kit_info = robot_kit(truth, seed, cal.cell, cal.nominal, cal.inputs, coefficients, cal_doc)
    cell, fit = calibrate(
        cal.inputs,
        cal.grid,
        cal.planed_pts,
        milled,
        cal.nominal,
        work / "cell.toml",
        ("planed scan", "milled scan"),
        planing_path=cal.planing_path,
    )
    out: dict[str, Any] = {
        "seed": seed,
        "truth": truth.as_dict(),
        "coefficients": coeff_info,
        "dial": dial_info,
        "calibration": {"thickness_mm": cfg.calibration_mm, "error_mm": cal_err, **fit.as_dict()},
        "robot_kit": kit_info,
        "thicknesses": {},
    }
    for t in cfg.thicknesses_mm:
        rows, info = run_plate(t, plate(t), cell, kit)
        none_err = next((r.error_mm for r in rows if r.plan == "none"), None)
        out["thicknesses"][f"{t:g}"] = {"plans": [r.as_dict(none_err) for r in rows], **info}
    out["wall_s"] = time.perf_counter() - t0
    return out
