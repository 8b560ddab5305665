"""How sure the planner is: the 90 % interval of a predicted part error, and what it rests on.

A prediction of the face-mean error ``E`` (nominal - mean depth, mm) is uncertain for two reasons:

* **the cell's parameters** (:mod:`rtctl.compensation.cell`): their covariance ``Σ`` from the fit
  (and its updates) carried to ``E`` by its gradient ``g = dE/dθ`` for the path in question:
  ``σ_θ² = gᵀ Σ g``;
* **the model's form**: everything the planner's model of the cell does not contain (a fixture
  that is not a hinge at the jaws, a force law that is not linear in the chip, runout, the stock's
  tolerances, the scans' registration and cut-to-cut scatter).  Its standard deviation ``σ_m`` is
  estimated from the cell's own cuts by leave-one-cut-out: refit the cell without cut ``j`` (in
  the linearised information form every cut is kept in, :class:`CutRecord`), predict cut ``j``,
  and take what the parameters' uncertainty does not explain, ``e_j² - σ_θ,j²``.  These are pooled
  with a documented prior worth :data:`PRIOR_DOF` cuts (a scaled-inverse-χ² prior on the variance):
  ``σ_m² = (ν0 σ0² + Σ_j max(0, e_j² - σ_θ,j²)) / (ν0 + n)``.

The prior, ``σ0`` = :data:`PRIOR_SIGMA_MM`: the thesis's four uncompensated cuts (table 3.1:
0.15 / 0.17 / 0.22 / 0.27 mm at 6 / 5 / 4 / 3 mm) against this planner's predictions for them
(0.023 / 0.036 / 0.066 / 0.143 mm, thesis forces, 45 mm plate; ``docs/planner-vs-thesis.md``) with
one constant fitted, as the cell's translational term does: residual RMS 0.0128 mm on 3 degrees of
freedom.  With one cut it is all the planner has; it weighs as three cuts against the cell's own.

The interval: half-width ``t(0.95, ν) · sqrt(σ_θ² + σ_m²)``, ``ν = ν0 + n`` (Student's t: the
model-form variance is itself estimated from few cuts), nominal level 90 %.

>>> round(half_width_mm(0.0, ModelForm(PRIOR_SIGMA_MM, PRIOR_DOF, 0, "prior")), 4)
0.0301
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import t as student_t

FloatArray = NDArray[np.float64]
LEVEL = 0.90
PRIOR_SIGMA_MM = 0.0128
PRIOR_DOF = 3.0
PRIOR_SOURCE = (
    "prior: thesis table 3.1 (4 uncompensated cuts, 6-3 mm) against the planner's predictions, one "
    "constant fitted: residual RMS 0.0128 mm, 3 dof (docs/planner-vs-thesis.md)"
)
COND_MAX = 1e10  # a leave-one-out information matrix worse than this cannot predict the cut left out


@dataclass(frozen=True)
class ModelForm:
    sigma_mm: float
    dof: float
    n_cuts: int  # cuts whose leave-one-out error entered
    source: str

    def as_dict(self) -> dict[str, Any]:
        return {"sigma_mm": self.sigma_mm, "dof": self.dof, "n_cuts": self.n_cuts, "source": self.source}


PRIOR = ModelForm(PRIOR_SIGMA_MM, PRIOR_DOF, 0, PRIOR_SOURCE)


def t_factor(dof: float, level: float = LEVEL) -> float:
    """Student's t quantile for a two-sided interval of ``level``.

    >>> round(t_factor(1e9), 3), round(t_factor(3.0), 3)
    (1.645, 2.353)
    """
    return float(student_t.ppf(0.5 + level / 2.0, dof))


def within_interval(
    measured_mm: float | None, predicted_mm: float | None, interval_mm: float | None
) -> bool | None:
    """Whether a measured error lies in a stated interval (``predicted_mm ± interval_mm``); None
    when the cut was not measured or no interval was stated.  The one place this is decided
    (:meth:`rtctl.compensation.intervals.Interval.inside` and every report's ``in_interval``).

    >>> [within_interval(m, 0.04, 0.02) for m in (0.05, 0.07, None)]
    [True, False, None]
    """
    if measured_mm is None or predicted_mm is None or interval_mm is None:
        return None
    return abs(measured_mm - predicted_mm) <= interval_mm


def half_width_mm(sigma_param_mm: float, mf: ModelForm, level: float = LEVEL) -> float:
    return t_factor(mf.dof, level) * math.sqrt(sigma_param_mm**2 + mf.sigma_mm**2)


@dataclass(frozen=True)
class CutRecord:
    """One measured cut, as the cell file keeps it (``[[cuts]]``): enough to take it out again.

    ``information`` and ``eta`` are the cut's term in the linearised least squares (physical units
    of the two parameters, ``vise_rad_per_n_mm`` and ``translational_mm_per_n``): its objective is
    ``½ θᵀ H θ - ηᵀ θ + const`` near the fit, so the cells without it solve ``(Σ H) θ = Σ η``."""

    thickness_mm: float
    milled: str
    measured_error_mm: float
    predicted_error_mm: float  # by the cell fitted with this cut, at params_at
    params_at: tuple[float, float]
    gradient_mm: tuple[float, float]  # dE/dθ at params_at (mm per unit of each parameter)
    information: tuple[tuple[float, float], tuple[float, float]]
    eta: tuple[float, float]
    offset_information: tuple[float, float] = (0.0, 0.0)  # Jᵀv/s²: how a whole-face offset moves θ
    prior_predicted_mm: float | None = None  # what the cell before this cut predicted for it
    prior_interval_mm: float | None = None

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "thickness_mm": self.thickness_mm,
            "milled": self.milled,
            "measured_error_mm": self.measured_error_mm,
            "predicted_error_mm": self.predicted_error_mm,
            "params_at": list(self.params_at),
            "gradient_mm": list(self.gradient_mm),
            "information": [list(r) for r in self.information],
            "eta": list(self.eta),
            "offset_information": list(self.offset_information),
        }
        if self.prior_predicted_mm is not None:
            d["prior_predicted_mm"] = self.prior_predicted_mm
            d["prior_interval_mm"] = self.prior_interval_mm
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> CutRecord:
        return CutRecord(
            float(d["thickness_mm"]),
            str(d.get("milled", "")),
            float(d["measured_error_mm"]),
            float(d["predicted_error_mm"]),
            (float(d["params_at"][0]), float(d["params_at"][1])),
            (float(d["gradient_mm"][0]), float(d["gradient_mm"][1])),
            (
                (float(d["information"][0][0]), float(d["information"][0][1])),
                (float(d["information"][1][0]), float(d["information"][1][1])),
            ),
            (float(d["eta"][0]), float(d["eta"][1])),
            (
                float(d.get("offset_information", (0.0, 0.0))[0]),
                float(d.get("offset_information", (0.0, 0.0))[1]),
            ),
            None if d.get("prior_predicted_mm") is None else float(d["prior_predicted_mm"]),
            None if d.get("prior_interval_mm") is None else float(d["prior_interval_mm"]),
        )


@dataclass(frozen=True)
class LeaveOneOut:
    index: int
    thickness_mm: float
    measured_error_mm: float
    predicted_mm: float  # by the cell fitted on the other cuts
    sigma_param_mm: float

    @property
    def error_mm(self) -> float:
        return self.measured_error_mm - self.predicted_mm


def _inverse_scaled(h: FloatArray, scale: FloatArray) -> FloatArray | None:
    """H⁻¹, inverted in units where both parameters are of order one; None if H cannot be
    inverted there (the remaining cuts do not identify both parameters)."""
    d = np.diag(scale)
    hs = d @ h @ d
    if not np.all(np.isfinite(hs)) or np.linalg.cond(hs) > COND_MAX:
        return None
    return np.asarray(d @ np.linalg.inv(hs) @ d)


def leave_one_out(cuts: list[CutRecord], scale: tuple[float, float], sigma_m_mm: float) -> list[LeaveOneOut]:
    """Each cut predicted by the cell of the others (linearised least squares over their
    information; the parameters' covariance carries the others' model-form term ``sigma_m_mm``
    as the fit does); cuts the others cannot predict (too little information left) are skipped."""
    if len(cuts) < 2:
        return []
    sc = np.asarray(scale, float)
    hs = [np.asarray(c.information, float) for c in cuts]
    es = [np.asarray(c.eta, float) for c in cuts]
    bs = [
        h + sigma_m_mm**2 * np.outer(c.offset_information, c.offset_information)
        for h, c in zip(hs, cuts, strict=True)
    ]
    h_all, e_all, b_all = sum(hs), sum(es), sum(bs)
    out = []
    for j, c in enumerate(cuts):
        inv = _inverse_scaled(h_all - hs[j], sc)
        if inv is None:
            continue
        theta = inv @ (e_all - es[j])
        cov = inv @ (b_all - bs[j]) @ inv
        g = np.asarray(c.gradient_mm, float)
        pred = c.predicted_error_mm + float(g @ (theta - np.asarray(c.params_at, float)))
        out.append(
            LeaveOneOut(j, c.thickness_mm, c.measured_error_mm, pred, math.sqrt(max(0.0, g @ cov @ g)))
        )
    return out


def model_form(cuts: list[CutRecord], scale: tuple[float, float]) -> tuple[ModelForm, list[LeaveOneOut]]:
    """The pooled model-form term (module docstring) and the leave-one-out predictions it rests on.
    The leave-one-out covariances depend on the term itself: a few fixed-point steps settle it."""
    sigma, loo = PRIOR_SIGMA_MM, []
    for _ in range(20):
        loo = leave_one_out(cuts, scale, sigma)
        excess = sum(max(0.0, x.error_mm**2 - x.sigma_param_mm**2) for x in loo)
        new = math.sqrt((PRIOR_DOF * PRIOR_SIGMA_MM**2 + excess) / (PRIOR_DOF + len(loo)))
        if abs(new - sigma) < 1e-7:
            break
        sigma = new
    if not loo:
        return PRIOR, loo
    src = f"leave-one-cut-out over {len(loo)} of {len(cuts)} cuts, pooled with the {PRIOR_SOURCE}"
    return ModelForm(sigma, PRIOR_DOF + len(loo), len(loo), src), loo


def track_record(cuts: list[CutRecord], scale: tuple[float, float], mf: ModelForm) -> dict[str, Any]:
    """How the cell's intervals did on the cuts it was fitted on: out of sample (each cut against
    the interval the cell gave before it was cut) and leave-one-cut-out."""
    before = [c for c in cuts if c.prior_predicted_mm is not None and c.prior_interval_mm is not None]
    inside_before = sum(
        bool(within_interval(c.measured_error_mm, c.prior_predicted_mm, c.prior_interval_mm)) for c in before
    )
    loo = leave_one_out(cuts, scale, mf.sigma_mm)
    inside_loo = sum(
        bool(within_interval(x.measured_error_mm, x.predicted_mm, half_width_mm(x.sigma_param_mm, mf)))
        for x in loo
    )
    return {
        "level": LEVEL,
        "cuts": len(cuts),
        "before_cut": {"inside": int(inside_before), "of": len(before)},
        "leave_one_out": {"inside": int(inside_loo), "of": len(loo)},
    }


def track_record_text(rec: dict[str, Any]) -> str:
    b, lo = rec["before_cut"], rec["leave_one_out"]
    parts = []
    if b["of"]:
        parts.append(
            f"{b['inside']} of {b['of']} later cuts measured inside the 90 % interval given before them"
        )
    if lo["of"]:
        parts.append(f"{lo['inside']} of {lo['of']} inside their leave-one-cut-out 90 % interval")
    return (
        "; ".join(parts)
        if parts
        else f"no measured cut to check the intervals against yet ({rec['cuts']} fitted)"
    )
