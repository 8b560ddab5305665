"""The product's model-based plans: programmed depths whose *predicted face* is where it belongs.

Each plan is found by Newton's method on the prediction of :class:`~rtctl.compensation.predict.
SurfaceModel` (finite-difference Jacobian; every evaluation is a full equilibrium of the cut):

* ``static``: one +Y offset, so the scanned face's mean plane lies at the desired depth;
* ``static + angle``: one offset and one tool tilt, so that plane is also upright;
* ``spatial``: one offset per tool position (the wall is stiffer near its clamped sides and the
  contact leaves the plate at the exit), each column's mean depth at the desired depth;
* ``spatial + angle``: one offset and one tilt per tool position, each column's line upright at
  the desired depth.

What is left is reported with the plan: the predicted part error, tilt and flatness, and the
iterations it took.  An answer that does not converge raises ConvergenceError; a wall that gives way
as fast as the tool advances, NotCompensableError.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rtctl.compensation.cell import CellCompliance, cell_track_record, coefficients_id
from rtctl.compensation.compliance import ComplianceGrid
from rtctl.compensation.intervals import Interval, error_interval
from rtctl.compensation.materials import get_material
from rtctl.compensation.planner import PlanInputs, inputs_grid
from rtctl.compensation.predict import FacePrediction, MeanForce, SurfaceModel, mean_force
from rtctl.compensation.tooling import engagement
from rtctl.errors import ConvergenceError, NotCompensableError

FloatArray = NDArray[np.float64]
Kind = Literal["static", "static + angle", "spatial", "spatial + angle"]
TOL_MM = 1e-6  # on the residual depth the plan aims at
MAX_ITER = 30
FD_STEP_MM = 1e-4  # finite-difference step of the Jacobian (the model is smooth at this scale)
MAX_OFFSET_MM = 3.0  # more than this and the "compensation" is a different cut: refuse


@dataclass
class PredictivePlan:
    kind: Kind
    offset_y_mm: FloatArray  # (nx,) at the tool tip, + = deeper (same value everywhere if static)
    tilt_deg: FloatArray  # (nx,) lean into the wall, + = more depth higher up
    prediction: FacePrediction
    iterations: int  # outer Newton iterations (each a full equilibrium of the cut)
    interval: Interval | None = None  # of the error the cut will measure, about the target

    @property
    def spatial(self) -> bool:
        return self.kind.startswith("spatial")

    @property
    def angle(self) -> bool:
        return self.kind.endswith("angle")

    def summary(self) -> dict[str, object]:
        s = self.prediction.stats
        out: dict[str, object] = {
            "kind": self.kind,
            # The plan drives the model's error to zero: its predicted error is the target, not a
            # prediction; the interval says how far from it the cut may measure.
            "target_mm": s.error_mm,
            "predicted_mm": s.error_mm,
            "interval_mm": None if self.interval is None else self.interval.interval_mm,
            "interval": None if self.interval is None else self.interval.as_dict(),
            "predicted": s.as_dict(),
            "iterations": self.iterations,
            "equilibrium_iterations": self.prediction.iterations,
        }
        if self.spatial:
            out["offset_y_mm"] = self.offset_y_mm.tolist()
            out["tilt_deg"] = self.tilt_deg.tolist()
        else:
            out["offset_y_mm"] = float(self.offset_y_mm[0])
            out["tilt_deg"] = float(self.tilt_deg[0])
        return out


def _column_fit(model: SurfaceModel, depth_mm: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per tool position: mean depth shortfall and depth slope over the scanned heights (the
    heights weighted by their tributary lengths inside the scanned band)."""
    z = model.z_mm
    z0, z1 = model.region.z_mm
    zc = np.clip(z, z0, z1)
    mid = np.concatenate([[zc[0]], 0.5 * (zc[1:] + zc[:-1]), [zc[-1]]])
    w = np.diff(mid)
    w = w / w.sum()
    zbar = float(w @ z)
    mean = depth_mm @ w
    slope = ((depth_mm - mean[:, None]) * (z - zbar)) @ w / float(w @ (z - zbar) ** 2)
    return model.desired_doc_mm - mean, slope


def _residual(model: SurfaceModel, kind: Kind, pred: FacePrediction) -> FloatArray:
    if kind == "static":
        return np.array([pred.stats.error_mm])
    if kind == "static + angle":
        return np.array([pred.stats.error_mm, math.tan(math.radians(pred.stats.tilt_deg))])
    short, slope = _column_fit(model, pred.depth_mm)
    return short if kind == "spatial" else np.concatenate([short, -slope])


def _unpack(model: SurfaceModel, kind: Kind, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    nx = model.grid.x_mm.size
    if kind == "static":
        return np.full(nx, u[0]), np.zeros(nx)
    if kind == "static + angle":
        return np.full(nx, u[0]), np.full(nx, u[1])
    if kind == "spatial":
        return u.copy(), np.zeros(nx)
    return u[:nx].copy(), u[nx:].copy()


def plan(model: SurfaceModel, kind: Kind) -> PredictivePlan:
    """Newton's method on the programmed offsets (and tilts) until the predicted face's residual
    (mean error, tilt; per column for the spatial kinds) is below 1e-6 mm."""
    nx = model.grid.x_mm.size
    n = {"static": 1, "static + angle": 2, "spatial": nx, "spatial + angle": 2 * nx}[kind]
    u = np.zeros(n)
    wall_mm = model.grid.geometry.thickness_mm

    def evaluate(u: FloatArray) -> tuple[FloatArray, FacePrediction]:
        off, slope = _unpack(model, kind, u)
        pred = model.predict(model.programmed(off, slope))
        return _residual(model, kind, pred), pred

    try:
        r, pred = evaluate(u)
        for it in range(1, MAX_ITER + 1):
            if float(np.abs(r).max()) <= TOL_MM:
                off, slope = _unpack(model, kind, u)
                return PredictivePlan(kind, off, np.degrees(np.arctan(slope)), pred, it - 1)
            jac = _jacobian(evaluate, u, r, kind, nx)
            step = np.linalg.solve(jac, -r)
            u = u + step
            if float(np.abs(u[: (1 if not kind.startswith("spatial") else nx)]).max()) > MAX_OFFSET_MM:
                raise NotCompensableError(
                    f"the {kind} plan would need more than {MAX_OFFSET_MM:g} mm of offset: the wall "
                    "gives way nearly as fast as the tool advances"
                )
            r, pred = evaluate(u)
            through = float(pred.programmed_mm.max())
            if through >= wall_mm:
                raise NotCompensableError(
                    f"the {kind} plan would program {through:.2f} mm of radial depth into a "
                    f"{wall_mm:g} mm wall: the cutter would go through it"
                )
    except np.linalg.LinAlgError as exc:
        raise NotCompensableError(f"the {kind} plan has no unique answer: {exc}") from exc
    raise ConvergenceError(
        f"the {kind} plan did not converge in {MAX_ITER} Newton steps "
        f"(residual {float(np.abs(r).max()):.2e} mm)"
    )


def _jacobian(
    evaluate: Callable[[FloatArray], tuple[FloatArray, FacePrediction]],
    u: FloatArray,
    r: FloatArray,
    kind: Kind,
    nx: int,
) -> FloatArray:
    """Forward differences.  For the spatial kinds position i's deflection depends only on its own
    programmed depths, so the Jacobian is block-diagonal: two perturbations (all offsets, then all
    tilts) give it whole, instead of one per unknown."""
    if not kind.startswith("spatial"):
        cols = []
        for k in range(u.size):
            du = np.zeros_like(u)
            du[k] = FD_STEP_MM
            cols.append((evaluate(u + du)[0] - r) / FD_STEP_MM)
        return np.stack(cols, axis=1)
    if kind == "spatial":
        d = (evaluate(u + FD_STEP_MM)[0] - r) / FD_STEP_MM
        return np.diag(d)
    jac = np.zeros((2 * nx, 2 * nx))
    for half in (0, 1):
        du = np.zeros_like(u)
        du[half * nx : (half + 1) * nx] = FD_STEP_MM
        d = (evaluate(u + du)[0] - r) / FD_STEP_MM  # (2 nx,): short_i, -slope_i
        idx = np.arange(nx)
        jac[idx, half * nx + idx] = d[:nx]
        jac[nx + idx, half * nx + idx] = d[nx:]
    return jac


@dataclass
class PredictiveResult:
    """Every predictive plan for one thickness, with the prediction of the uncompensated cut."""

    inputs: PlanInputs
    cell: CellCompliance
    model: SurfaceModel
    none: FacePrediction
    plans: dict[Kind, PredictivePlan]
    timings_s: dict[str, float]
    none_interval: Interval | None = None

    def report(self) -> dict[str, object]:
        ni = self.none_interval
        return {
            "method": "predictive (predicted face, mean plane at the desired depth)",
            "thickness_mm": self.inputs.thickness_mm,
            "coefficients": self.inputs.cutting_coefficients().as_dict(),
            "tool": asdict(self.inputs.tool),  # its runout as the dial read it (--dial-mm)
            "cell": self.cell.as_dict(),
            "cell_track_record": cell_track_record(self.cell),
            "predicted_none": {
                **self.none.stats.as_dict(),
                "predicted_mm": self.none.stats.error_mm,
                "interval_mm": None if ni is None else ni.interval_mm,
                "interval": None if ni is None else ni.as_dict(),
            },
            "plans": {k: p.summary() for k, p in self.plans.items()},
            "timings_s": self.timings_s,
        }


def check_reach(inputs: PlanInputs, cell: CellCompliance) -> None:
    """Refuse a plan the model and the cell file cannot speak for: a plate the FE model does not
    describe (``PlateGeometry.validate``: thicker than its stock, a cut deeper than the wall, ...)
    or a fixture other than the one the cell was calibrated on."""
    geo = inputs.geometry()
    geo.validate()
    cell.check_plate(geo.height_mm, geo.width_mm, inputs.material, plate_keys(inputs)["coefficients"])


def plate_keys(inputs: PlanInputs) -> dict[str, Any]:
    """The ``[plate]`` of a cell fitted on this plate's fixture, with this force set."""
    geo = inputs.geometry()
    k = inputs.cutting_coefficients()
    return {
        "height_mm": geo.height_mm,
        "width_mm": geo.width_mm,
        "material": inputs.material,
        "coefficients": coefficients_id(k.ktc_n_mm2, k.krc_n_mm2, k.kte_n_mm, k.kre_n_mm),
    }


@dataclass
class Plate:
    """One plate's model pieces, built once (the FE grid is the costly part); any cell on top."""

    inputs: PlanInputs
    grid: ComplianceGrid
    force: MeanForce
    contact_width_mm: float

    def model(self, cell: CellCompliance, base_programmed_mm: FloatArray | None = None) -> SurfaceModel:
        check_reach(self.inputs, cell)
        return SurfaceModel(
            self.grid,
            self.force,
            cell,
            desired_doc_mm=self.inputs.cut.radial_depth_mm,
            contact_width_mm=self.contact_width_mm,
            base_programmed_mm=base_programmed_mm,
        )


def build_plate(inputs: PlanInputs, grid: ComplianceGrid | None = None) -> Plate:
    """FE grid (unless given, e.g. shared with the thesis recipe's plan) and force table."""
    check_reach(inputs, CellCompliance())
    get_material(inputs.material)  # an unknown material is refused with a grid given too
    eng = engagement(inputs.tool, inputs.cut)
    if grid is None:
        grid = inputs_grid(inputs)
    force = mean_force(
        inputs.tool, inputs.cut, inputs.cutting_coefficients(), max(3.0 * inputs.cut.radial_depth_mm, 2.0)
    )
    return Plate(inputs, grid, force, eng.contact_width_mm)


def predictive_plans(
    plate: Plate,
    cell: CellCompliance,
    kinds: tuple[Kind, ...] = ("static", "static + angle", "spatial", "spatial + angle"),
    base_programmed_mm: FloatArray | None = None,
) -> PredictiveResult:
    """Every plan of ``kinds`` for this plate and cell, with the uncompensated cut's prediction."""
    t0 = time.perf_counter()
    model = plate.model(cell, base_programmed_mm)
    none = model.predict(model.programmed(0.0))
    plans = {k: plan(model, k) for k in kinds}
    t1 = time.perf_counter()
    none_iv = error_interval(plate, cell, none.programmed_mm, base_programmed_mm, none.stats.error_mm)
    for p in plans.values():
        pr = p.prediction
        p.interval = error_interval(plate, cell, pr.programmed_mm, base_programmed_mm, pr.stats.error_mm)
    times = {"plans": t1 - t0, "intervals": time.perf_counter() - t1}
    return PredictiveResult(plate.inputs, cell, model, none, plans, times, none_iv)
