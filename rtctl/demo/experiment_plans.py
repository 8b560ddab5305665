"""The planner's side of the experiment (rtctl.demo.experiment): the thesis recipe's plan, the cell's
compliance fitted from one measured cut, the predictive plans, and a prediction for every cut.

The planner learns the cell only as a user could: from the scans the cell writes and the paths that
were run (and, with a dynamometer, from slotting tests: :func:`inputs_with_coefficients`).  Its FE
grids are its own (cached here, keyed by the planner's inputs and source); the twin builds its part
model on its own (sim/), and nothing here reads it.

For the demo and the bench::

    inputs = inputs_with_coefficients(inputs, "coeffs.toml")     # rtctl plan calibrate --out
    cell, fit = calibrate(inputs, grid, planed, milled, path, out_file, sources, planing_path=pp)
    cell2, fit2 = calibrate(inputs, grid, planed, milled, path2, out2, sources, prior=cell, planing_path=pp)
    pred = PlatePredictor(inputs, grid, cell, planed, nominal, pp).predict(path)  # pp: the planing pass
    pred.error_mm, pred.tilt_deg, pred.interval_mm, pred.inside(measured_mm)
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.compensation.cell import CellCompliance, save_cell
from rtctl.compensation.cellfit import CellFit, fit_cell
from rtctl.compensation.coefficients import load_coefficients
from rtctl.compensation.compliance import ComplianceGrid
from rtctl.compensation.cutscan import cut_band_face, cut_geometry, programmed_depth_mm
from rtctl.compensation.fem import MeshSpec, PlateGeometry, SolveTimes
from rtctl.compensation.intervals import Interval, error_interval
from rtctl.compensation.pathout import compensated_path
from rtctl.compensation.planing import planing_pass
from rtctl.compensation.planner import PlanInputs, PlanResult, plan_model
from rtctl.compensation.predict import FaceStats, SurfaceModel
from rtctl.compensation.predictive import Kind, PredictivePlan, build_plate, plan, plate_keys
from rtctl.examples import PLATE_X_MM
from rtctl.path import ToolPath
from rtctl.plan_cache import plan_file

FloatArray = np.ndarray
PREDICTIVE = {"predictive": "static", "predictive spatial + angle": "spatial + angle"}


@dataclass(frozen=True)
class ModelPlan:
    """What the thesis-recipe cuts need from the planner's model-based plan."""

    eps_rigid: float
    eps_compliant: float
    doc_rigid_mm: float | None
    doc_compliant_mm: float | None
    angle_comp_deg: float
    notes: tuple[str, ...]
    plan_s: float


def _save_grid(grid: ComplianceGrid, file: Path) -> None:
    file.parent.mkdir(parents=True, exist_ok=True)
    tmp = file.with_name(file.name + ".tmp.npz")
    np.savez(
        tmp,
        x_mm=grid.x_mm,
        z_mm=grid.z_mm,
        influence_mm_n=grid.influence_mm_n,
        geometry=json.dumps(asdict(grid.geometry)),
        mesh=json.dumps(asdict(grid.mesh)),
    )
    tmp.replace(file)


def _load_grid(file: Path) -> ComplianceGrid:
    with np.load(file) as d:
        return ComplianceGrid(
            PlateGeometry(**json.loads(str(d["geometry"]))),
            MeshSpec(**json.loads(str(d["mesh"]))),
            np.array(d["x_mm"]),
            np.array(d["z_mm"]),
            np.array(d["influence_mm_n"]),
            SolveTimes(),
        )


def inputs_with_coefficients(inputs: PlanInputs, coefficients_file: Path | str) -> PlanInputs:
    """The same plan inputs with a cell's own cutting coefficients (``rtctl plan calibrate --out``;
    ``plan model --coefficients``); the elastic constants stay the material's."""
    return replace(inputs, coefficients=load_coefficients(coefficients_file))


def thesis_plan(inputs: PlanInputs, cache_dir: Path) -> tuple[ModelPlan, ComplianceGrid]:
    """The thesis recipe's plan and the planner's FE grid, cached side by side (a second run, or the
    tests after a demo, skip the FE work).  The recipe runs on the thesis's tool whatever runout
    ``inputs`` carries ("cutter runout was not considered", §4.4); the predictive plans use it."""
    inputs = replace(inputs, tool=replace(inputs.tool, runout_mm=0.0, runout_phase_deg=0.0))
    pfile = plan_file(inputs, cache_dir)
    if inputs.coefficients is not None:  # the plan (not the grid) depends on them: a file of its own
        k = inputs.coefficients
        tag = hashlib.sha256(repr(asdict(replace(k, source=""))).encode()).hexdigest()[:8]
        pfile = pfile.with_name(f"{pfile.stem}-k{tag}{pfile.suffix}")
    # The grid depends on the plate, the elastic constants and the mesh, not on the coefficients:
    # one file per plate, shared by every cell's coefficients (no FE solve per cell).
    gfile = plan_file(replace(inputs, coefficients=None), cache_dir).with_suffix(".grid.npz")
    if gfile.exists() and pfile.exists():
        d = json.loads(pfile.read_text())
        return ModelPlan(**{**d, "notes": tuple(d["notes"]), "plan_s": 0.0}), _load_grid(gfile)
    logging.getLogger("skfem").setLevel(logging.WARNING)  # one INFO line per basis otherwise
    r: PlanResult = plan_model(inputs, _load_grid(gfile) if gfile.exists() else None)
    mp = ModelPlan(
        r.eps_rigid,
        r.eps_compliant,
        r.doc_rigid_mm,
        r.doc_compliant_mm,
        r.angle_comp_deg,
        tuple(r.notes),
        r.timings_s["total"],
    )
    _save_grid(r.grid, gfile)
    pfile.write_text(json.dumps({**mp.__dict__, "notes": list(mp.notes)}))
    return mp, r.grid


def calibrate(
    inputs: PlanInputs,
    grid: ComplianceGrid,
    planed_pts: FloatArray,
    milled_pts: FloatArray,
    path: ToolPath,
    out_file: Path,
    sources: tuple[str, str],
    prior: CellCompliance | None = None,
    planing_path: ToolPath | None = None,
) -> tuple[CellCompliance, CellFit]:
    """``rtctl plan calibrate-cell`` on one cut of this run (with ``prior``: ``--prior``, the cut
    updates that cell; with ``planing_path``: ``--planing-path``, depths past the planing pass);
    the cell file is written to ``out_file``."""
    plate = build_plate(inputs, grid)
    where = cut_geometry(path, grid.geometry, inputs.tool.radius_mm)
    keys = plate_keys(inputs)
    planing = (
        None
        if planing_path is None
        else planing_pass(planed_pts, planing_path, where, grid.geometry, sources[0])
    )
    fit = fit_cell(
        plate.model,
        planed_pts,
        milled_pts,
        path,
        where,
        sources=sources,
        plate=keys,
        prior=prior,
        thickness_mm=inputs.thickness_mm,
        planing=planing,
    )
    details = {
        "thickness_mm": inputs.thickness_mm,
        "planed": sources[0],
        "milled": sources[1],
        "vise_rad_per_n_mm_sigma": fit.sigma["vise_rad_per_n_mm"],
        "translational_mm_per_n_sigma": fit.sigma["translational_mm_per_n"],
        "correlation": fit.correlation,
        "rms_residual_mm": fit.rms_residual_mm,
        "outliers_rejected": fit.n_rejected,
        "registration": fit.registration.method,
        "face": "planing pass" if planing is not None else "planed scan",
    }
    cell = replace(fit.cell, fit=details, source=str(out_file))
    out_file.parent.mkdir(parents=True, exist_ok=True)
    save_cell(cell, out_file)
    return cell, fit


@dataclass(frozen=True)
class PredictedFace:
    """A path's predicted face (:class:`FaceStats`' fields) with its 90 % interval.  For a
    predictive plan's own path ``error_mm`` is the plan's target (~0 by construction), and
    ``interval_mm`` says how far from it the cut may measure."""

    error_mm: float
    tilt_deg: float
    flatness_rms_mm: float
    flatness_pv_mm: float
    interval_mm: float  # half-width, 90 %
    interval: Interval

    def inside(self, measured_error_mm: float) -> bool:
        return self.interval.inside(measured_error_mm)

    def as_dict(self) -> dict[str, Any]:
        return {
            "predicted_mm": self.error_mm,
            "interval_mm": self.interval_mm,
            "tilt_deg": self.tilt_deg,
            "flatness_rms_mm": self.flatness_rms_mm,
            "flatness_pv_mm": self.flatness_pv_mm,
            "interval": self.interval.as_dict(),
        }


class PlatePredictor:
    """The planner's view of one planed plate: its FE grid, the calibrated cell and the planed face,
    as scanned or (``planing_path``) as the planing pass made it; it plans the predictive cuts and
    predicts any path's face."""

    def __init__(
        self,
        inputs: PlanInputs,
        grid: ComplianceGrid,
        cell: CellCompliance,
        planed_pts: FloatArray,
        nominal: ToolPath,
        planing_path: ToolPath | None = None,
    ) -> None:
        self.plate = build_plate(inputs, grid)
        self.where = cut_geometry(nominal, grid.geometry, inputs.tool.radius_mm)
        self.face = cut_band_face(planed_pts, self.where, grid.geometry, "planed scan")
        self.planing = (
            None
            if planing_path is None
            else planing_pass(planed_pts, planing_path, self.where, grid.geometry, "planed scan")
        )
        self.springback_mm: FloatArray | None = None
        if self.planing is not None:  # another plate's planing path is refused before any solve
            g = self.plate.grid
            self.planing.nominal_mm(nominal, self.where, g.x_mm, g.z_mm, inputs.cut.radial_depth_mm)
            self.springback_mm = self.planing.springback_mm(self.plate.model(cell))
        self.nominal = nominal
        self.cell = cell
        self.base = self.programmed(nominal)
        self.model: SurfaceModel = self.plate.model(cell, self.base)

    def programmed(self, path: ToolPath) -> FloatArray:
        g = self.plate.grid
        if self.planing is not None and self.springback_mm is not None:
            return self.planing.relative_mm(path, self.where, g.x_mm, g.z_mm) + self.springback_mm
        return programmed_depth_mm(path, self.where, self.face, g.x_mm, g.z_mm)

    def predict(self, path: ToolPath) -> PredictedFace:
        """The face ``path`` leaves on this plate, with its 90 % interval."""
        prog = self.programmed(path)
        st: FaceStats = self.model.predict(prog).stats
        iv = error_interval(self.plate, self.cell, prog, self.base, st.error_mm)
        return PredictedFace(
            st.error_mm, st.tilt_deg, st.flatness_rms_mm, st.flatness_pv_mm, iv.interval_mm, iv
        )

    def plan(self, strategy: str) -> tuple[PredictivePlan, ToolPath]:
        kind: Kind = PREDICTIVE[strategy]  # type: ignore[assignment]
        p = plan(self.model, kind)
        p.interval = error_interval(
            self.plate, self.cell, p.prediction.programmed_mm, self.base, p.prediction.stats.error_mm
        )
        prov: dict[str, Any] = {
            "strategy": strategy,
            "target_error_mm": p.prediction.stats.error_mm,
            "interval_mm": p.interval.interval_mm,
        }
        if p.spatial:
            path = compensated_path(
                self.nominal,
                provenance=prov,
                spatial_x_mm=self.plate.grid.x_mm,
                spatial_y_mm=p.offset_y_mm,
                spatial_tilt_deg=p.tilt_deg if p.angle else None,
                plate_start_x_mm=PLATE_X_MM[0],
            )
        else:
            path = compensated_path(
                self.nominal,
                provenance=prov,
                static_y_mm=float(p.offset_y_mm[0]),
                tilt_deg=float(p.tilt_deg[0]),
            )
        return p, path
