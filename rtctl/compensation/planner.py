"""Model-based plan for one wall thickness: force model + FE grid -> rigid / compliant error
fractions, compensated depth, surface angle, and the past-the-thesis offsets.

The thesis's recipe (§4.4-4.5), kept exactly so it can be compared with its tables:

1. force at each load height: the single-flute Y force when its centre is at that height,
2. deflection at each grid point = point compliance x that force (rigid), or the equilibrium of
   :func:`rtctl.compensation.models.solve_equilibrium` (compliant),
3. the maximum over each column (the tool cuts the whole height at once), averaged along the feed
   without the last ``exclude_exit_columns`` columns (the tool leaves the plate there, §4.4.1),
4. eps = that average / desired depth, programmed depth = DOC / (1 - eps),
5. surface angle: row means of the deflection against height, line through the vise, theta / (1 -
   theta / 90°).

Past the thesis (same physics, fewer assumptions):

* ``equilibrium`` static offset: the one offset for which the *mean* actual depth over the cut equals
  the desired one (the mean plane is what the thesis measured).  Under the compliant model the
  exact programmed depth at a point is ``DOC + c F(DOC)``: at the target the actual depth *is* DOC,
  so the force is the force of DOC, and no series is needed.
* ``spatial`` offsets: per tool position, the least-squares line of that exact programmed depth over
  height: a Y offset at the tool tip plus a tilt about the feed axis.
* every strategy's predicted residual error (actual - desired depth) under the compliant model.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from rtctl.compensation.compliance import ComplianceGrid, compliance_grid
from rtctl.compensation.fem import MeshSpec, PlateGeometry
from rtctl.compensation.forcetable import ForceTable, force_table
from rtctl.compensation.materials import CuttingCoefficients, get_material
from rtctl.compensation.models import (
    LineFit,
    angle_compensation_deg,
    fit_through_origin,
    geometric_series_doc_mm,
    robot_compliance_y_mm_n,
    solve_equilibrium,
)
from rtctl.compensation.tooling import CutConditions, EndMill, engagement
from rtctl.errors import InputError

FloatArray = NDArray[np.float64]
Model = Literal["rigid", "compliant"]


@dataclass(frozen=True)
class PlanInputs:
    thickness_mm: float = 4.0
    model: Model = "compliant"
    tool: EndMill = field(default_factory=EndMill)
    cut: CutConditions = field(default_factory=CutConditions)  # radial depth = the desired depth
    material: str = "6061-T6"
    plate: PlateGeometry = field(default_factory=PlateGeometry)  # thickness/depths taken from above
    mesh: MeshSpec = field(default_factory=MeshSpec)
    robot_compliance_mm_n: tuple[tuple[float, ...], ...] = ((0.0,) * 3,) * 3
    exclude_exit_columns: int = 2
    x_mm: tuple[float, ...] | None = None
    z_mm: tuple[float, ...] | None = None
    # A cell's own coefficients (``rtctl plan calibrate``, :func:`~rtctl.compensation.coefficients.
    # load_coefficients`) instead of the material set's; the elastic constants stay the material's.
    coefficients: CuttingCoefficients | None = None

    def cutting_coefficients(self) -> CuttingCoefficients:
        """The coefficients the forces are computed with: the cell's own if given, else the material's."""
        return (
            self.coefficients if self.coefficients is not None else get_material(self.material).coefficients
        )

    def geometry(self) -> PlateGeometry:
        p = self.plate
        return PlateGeometry(
            self.thickness_mm,
            p.width_mm,
            p.height_mm,
            p.base_height_mm,
            p.base_thickness_mm,
            self.cut.radial_depth_mm,
            self.cut.axial_depth_mm,
        )


@dataclass
class Strategy:
    """Predicted outcome of one way of programming the cut (compliant physics)."""

    name: str
    nominal_mm: FloatArray  # (nx, nz) programmed depth at each grid point
    error_mm: FloatArray  # actual - desired (negative: wall left too thick)
    iterations: int

    def summary(self, use: NDArray[np.bool_]) -> dict[str, float]:
        e = self.error_mm[use]
        return {
            "mean_error_mm": float(e.mean()),
            "rms_error_mm": float(np.sqrt(np.mean(e**2))),
            "max_abs_error_mm": float(np.abs(e).max()),
        }


@dataclass
class PlanResult:
    inputs: PlanInputs
    grid: ComplianceGrid
    forces: ForceTable
    exit_factor: FloatArray  # (nx,) share of the contact still on the plate
    deflection_rigid_mm: FloatArray  # (nx, nz)
    deflection_compliant_mm: FloatArray
    eps_rigid: float
    eps_compliant: float
    doc_rigid_mm: float | None  # None: not compensable (reason in notes)
    doc_compliant_mm: float | None
    compliant_iterations: int
    angle_fit: LineFit
    angle_comp_deg: float
    equilibrium_offset_mm: float
    spatial_offset_y_mm: FloatArray  # (nx,) at the tool tip
    spatial_tilt_deg: FloatArray  # (nx,) surface tilt to compensate (+: more depth higher up)
    strategies: list[Strategy]
    used_columns: NDArray[np.bool_]
    robot_compliance_y_mm_n: float
    timings_s: dict[str, float]
    notes: list[str]

    @property
    def eps(self) -> float:
        return self.eps_compliant if self.inputs.model == "compliant" else self.eps_rigid

    @property
    def doc_mm(self) -> float | None:
        return self.doc_compliant_mm if self.inputs.model == "compliant" else self.doc_rigid_mm


def _column_mean_of_max(defl: FloatArray, use: NDArray[np.bool_]) -> float:
    return float(defl.max(axis=1)[use].mean())


def inputs_grid(inputs: PlanInputs) -> ComplianceGrid:
    """The plate's FE compliance grid for ``inputs``: its plate, the material's elastic constants,
    the mesh and the tool's contact width (not the cutting coefficients: one grid serves every
    set of coefficients for one plate)."""
    mat = get_material(inputs.material)
    return compliance_grid(
        inputs.geometry(),
        mat.youngs_modulus_mpa,
        mat.poisson_ratio,
        contact_width_mm=engagement(inputs.tool, inputs.cut).contact_width_mm,
        mesh=inputs.mesh,
        x_mm=None if inputs.x_mm is None else np.array(inputs.x_mm),
        z_mm=None if inputs.z_mm is None else np.array(inputs.z_mm),
    )


def plan_model(inputs: PlanInputs, grid: ComplianceGrid | None = None) -> PlanResult:
    """Run the whole model-based plan for one thickness (see the module docstring).

    ``grid``: the plate's FE grid when the caller has it for these inputs (it depends on the
    plate, the material's elastic constants and the mesh, not on the cutting coefficients), so a
    cell's own coefficients do not cost another FE solve."""
    t_start = time.perf_counter()
    geo = inputs.geometry()
    geo.validate()
    get_material(inputs.material)  # an unknown material is refused with a grid given too
    eng = engagement(inputs.tool, inputs.cut)
    doc = inputs.cut.radial_depth_mm
    if inputs.exclude_exit_columns < 0:
        raise InputError("must be >= 0", field="exclude_exit_columns", value=inputs.exclude_exit_columns)
    grid = grid if grid is not None else inputs_grid(inputs)
    t_fe = time.perf_counter()
    heights_tool = grid.z_mm - geo.cut_bottom_mm  # above the tool tip
    forces = force_table(
        inputs.tool, inputs.cut, inputs.cutting_coefficients(), heights_tool, max(3.0 * doc, 2.0)
    )
    hist = forces.nominal
    fy_mean = float(hist.fy_n.mean())
    ratios = (float(hist.fx_n.mean()) / fy_mean, float(hist.fz_n.mean()) / fy_mean) if fy_mean else (0, 0)
    c_robot = robot_compliance_y_mm_n(np.array(inputs.robot_compliance_mm_n, float), ratios)
    c = grid.diagonal_mm_n + c_robot  # (nx, nz) mm/N, wall and robot in series
    nx = grid.x_mm.size
    use = np.ones(nx, bool)
    if inputs.exclude_exit_columns:
        use[-inputs.exclude_exit_columns :] = False
    if not use.any():
        raise InputError(
            "excluding the exit columns leaves none",
            field="exclude_exit_columns",
            value=inputs.exclude_exit_columns,
        )
    exit_factor = np.clip((geo.width_mm - grid.x_mm) / eng.contact_width_mm, 0.0, 1.0)

    def force_of(depth: FloatArray) -> FloatArray:
        return exit_factor[:, None] * forces(depth)

    notes: list[str] = []
    desired = np.full(c.shape, doc)
    defl_rigid = c * force_of(desired)
    eps_rigid = _column_mean_of_max(defl_rigid, use) / doc
    eq = solve_equilibrium(desired, c, force_of)
    defl_comp = eq.deflection_mm
    eps_comp = _column_mean_of_max(defl_comp, use) / doc

    def series(eps: float, label: str) -> float | None:
        try:
            return geometric_series_doc_mm(doc, eps)
        except Exception as exc:  # NotCompensableError: report it, the other model may still work
            notes.append(f"{label}: {exc}")
            return None

    doc_rigid, doc_comp = series(eps_rigid, "rigid"), series(eps_comp, "compliant")
    model_defl = defl_comp if inputs.model == "compliant" else defl_rigid
    fit = fit_through_origin(grid.z_mm, model_defl[use].mean(axis=0))
    theta_c = angle_compensation_deg(fit.angle_deg)

    # Past the thesis: exact programmed depth per point, its best static and per-column forms.
    exact = desired + c * force_of(desired)
    z_rel = grid.z_mm - geo.cut_bottom_mm
    design = np.stack([np.ones_like(z_rel), z_rel], axis=1)
    coef, *_ = np.linalg.lstsq(design, exact.T, rcond=None)  # (2, nx)
    spatial_nominal = (design @ coef).T

    def outcome(name: str, nominal: FloatArray) -> Strategy:
        e = solve_equilibrium(nominal, c, force_of)
        return Strategy(name, nominal, e.actual_depth_mm - doc, e.iterations)

    def mean_error(offset: float) -> float:
        return float(outcome("", desired + offset).error_mm[use].mean())

    hi = float(np.max(exact - desired)) + 1e-9
    eq_offset = brentq(mean_error, 0.0, hi, xtol=1e-6) if mean_error(0.0) < 0 else 0.0
    strategies = [
        outcome("none", desired),
        outcome("equilibrium static", desired + eq_offset),
        outcome("spatial + tilt", spatial_nominal),
    ]
    tilt_slope = math.tan(math.radians(theta_c))
    for label, dd in (("thesis rigid", doc_rigid), ("thesis compliant", doc_comp)):
        if dd is not None:
            strategies.append(outcome(label, np.full(c.shape, dd)))
            strategies.append(outcome(label + " + angle", dd + tilt_slope * np.broadcast_to(z_rel, c.shape)))
    t_end = time.perf_counter()
    return PlanResult(
        inputs=inputs,
        grid=grid,
        forces=forces,
        exit_factor=exit_factor,
        deflection_rigid_mm=defl_rigid,
        deflection_compliant_mm=defl_comp,
        eps_rigid=eps_rigid,
        eps_compliant=eps_comp,
        doc_rigid_mm=doc_rigid,
        doc_compliant_mm=doc_comp,
        compliant_iterations=eq.iterations,
        angle_fit=fit,
        angle_comp_deg=theta_c,
        equilibrium_offset_mm=float(eq_offset),
        spatial_offset_y_mm=coef[0] - doc,
        spatial_tilt_deg=np.degrees(np.arctan(coef[1])),
        strategies=strategies,
        used_columns=use,
        robot_compliance_y_mm_n=c_robot,
        timings_s={
            "total": t_end - t_start,
            "fe_grid": t_fe - t_start,
            "factorize": grid.times.factorize_s,
            "solve": grid.times.solve_s,
            "assemble": grid.times.assemble_s,
            "force_and_models": t_end - t_fe,
        },
        notes=notes,
    )
