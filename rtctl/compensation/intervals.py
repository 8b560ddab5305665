"""The 90 % interval of a predicted part error for one path on one plate (the statistics are in
:mod:`rtctl.compensation.uncertainty`): the cell's covariance carried to the face-mean error by its
gradient, and the cell's model-form term.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from rtctl.compensation.cell import PARAM_SCALE, PARAMS, CellCompliance
from rtctl.compensation.uncertainty import LEVEL, half_width_mm, t_factor, within_interval

if TYPE_CHECKING:  # the plate's model pieces; predictive imports this module
    from rtctl.compensation.predictive import Plate

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Interval:
    """A predicted face-mean error with its 90 % interval (:mod:`rtctl.compensation.uncertainty`)."""

    predicted_mm: float
    interval_mm: float  # half-width at the nominal level
    sigma_param_mm: float  # from the cell's covariance
    sigma_model_mm: float  # the model-form term
    dof: float
    level: float = LEVEL
    notes: tuple[str, ...] = ()

    def inside(self, measured_mm: float) -> bool:
        return bool(within_interval(measured_mm, self.predicted_mm, self.interval_mm))

    def as_dict(self) -> dict[str, object]:
        return {
            "predicted_mm": self.predicted_mm,
            "interval_mm": self.interval_mm,
            "level": self.level,
            "sigma_param_mm": self.sigma_param_mm,
            "sigma_model_mm": self.sigma_model_mm,
            "t_factor": t_factor(self.dof, self.level),
            "dof": self.dof,
            "notes": list(self.notes),
        }


def _with(cell: CellCompliance, name: str, value: float) -> CellCompliance:
    if name == "vise_rad_per_n_mm":
        return replace(cell, vise_rad_per_n_mm=value)
    return replace(cell, translational_mm_per_n=value)


def error_interval(
    plate: Plate,
    cell: CellCompliance,
    programmed_mm: FloatArray,
    base_programmed_mm: FloatArray | None = None,
    predicted_mm: float | None = None,
) -> Interval:
    """The 90 % interval of the face-mean error a cut programmed so will measure: the cell's
    covariance carried by the error's gradient (central differences, two equilibria per
    parameter), and the cell's model-form term."""

    def err(c: CellCompliance) -> float:
        return plate.model(c, base_programmed_mm).predict(programmed_mm).stats.error_mm

    e0 = err(cell) if predicted_mm is None else predicted_mm
    notes: list[str] = []
    var = 0.0
    if cell.covariance is None:
        notes.append("the cell carries no covariance (rigid default or rtctl-cell/1): model-form term only")
    else:
        cov = np.array(cell.covariance)
        grad = np.zeros(2)
        for i, k in enumerate(PARAMS):
            if cov[i, i] <= 0:
                continue
            h = max(math.sqrt(cov[i, i]), 1e-3 * PARAM_SCALE[k])
            lo = max(getattr(cell, k) - h, 0.0)
            hi = getattr(cell, k) + h
            grad[i] = (err(_with(cell, k, hi)) - err(_with(cell, k, lo))) / (hi - lo)
        var = float(grad @ cov @ grad)
    sp = math.sqrt(max(var, 0.0))
    mf = cell.model_form
    return Interval(e0, half_width_mm(sp, mf), sp, mf.sigma_mm, mf.dof, LEVEL, tuple(notes))
