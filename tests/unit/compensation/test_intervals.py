"""The interval's model-form term grows with the wall's predicted give (issue 28: the 3 mm
plate's intervals were too narrow with one absolute term), and its relative part is learned from
the cell's own cuts by leave-one-cut-out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl.compensation.cell import CellCompliance
from rtctl.compensation.intervals import error_interval
from rtctl.compensation.planner import PlanInputs, PlanResult
from rtctl.compensation.predictive import build_plate
from rtctl.compensation.uncertainty import PRIOR, PRIOR_REL, PRIOR_SIGMA_MM, CutRecord, model_form

from .conftest import FAST

CELL = CellCompliance(vise_rad_per_n_mm=1.8e-6, translational_mm_per_n=1e-4)  # no covariance


def test_the_interval_grows_with_the_predicted_deflection(plans: dict[float, PlanResult]) -> None:
    ivs = []
    for t in (6.0, 3.0):
        plate = build_plate(PlanInputs(thickness_mm=t, **FAST), plans[t].grid)  # type: ignore[arg-type]
        for doc_mm in (0.5, 1.0):
            prog = plate.model(CELL).programmed(doc_mm - 1.0)  # a static offset from the 1 mm cut
            ivs.append(error_interval(plate, CELL, prog))
    defl = [iv.deflection_mm for iv in ivs]
    half = [iv.interval_mm for iv in ivs]
    assert all(d > 0 for d in defl)
    # A deeper cut and a thinner wall bend more; the interval (model-form only: the cell has no
    # covariance) widens with the give, as sqrt(sigma_a^2 + (sigma_rel delta)^2).
    order = np.argsort(defl)
    assert list(np.array(half)[order]) == sorted(half) and half[order[-1]] > 1.5 * half[order[0]]
    for iv in ivs:
        assert iv.sigma_model_mm == pytest.approx(math.hypot(PRIOR_SIGMA_MM, PRIOR_REL * iv.deflection_mm))


def _synthetic_cuts(sigma_abs_mm: float, sigma_rel: float, n: int, seed: int) -> list[CutRecord]:
    """Cuts of a cell whose parameters every cut pins down (large information, all consistent with
    one truth), each measured off its prediction by a draw of sd sqrt(sigma_abs^2 + (sigma_rel
    delta)^2) at its own deflection delta (0.02..0.4 mm: thick to thin walls)."""
    rng = np.random.default_rng(seed)
    theta = np.array([1.8e-6, 1e-4])
    h = np.diag([1.0 / (1e-8) ** 2, 1.0 / (1e-6) ** 2])  # the cut's information about theta
    cuts = []
    for _ in range(n):
        d = float(rng.uniform(0.02, 0.4))
        pred = d - 0.0  # an uncompensated cut: its predicted error is its deflection
        meas = pred + float(rng.normal(0.0, math.hypot(sigma_abs_mm, sigma_rel * d)))
        cuts.append(
            CutRecord(
                thickness_mm=3.0,
                milled="synthetic",
                measured_error_mm=meas,
                predicted_error_mm=pred,
                params_at=(float(theta[0]), float(theta[1])),
                gradient_mm=(1e4, 100.0),
                information=((h[0, 0], 0.0), (0.0, h[1, 1])),
                eta=(float(h[0, 0] * theta[0]), float(h[1, 1] * theta[1])),
                deflection_mm=d,
            )
        )
    return cuts


@pytest.mark.parametrize(("sigma_abs_mm", "sigma_rel"), [(0.005, 0.25), (0.02, 0.05)])
def test_the_relative_term_is_recovered_from_synthetic_cuts(sigma_abs_mm: float, sigma_rel: float) -> None:
    cuts = _synthetic_cuts(sigma_abs_mm, sigma_rel, 120, seed=3)
    mf, loo = model_form(cuts, (1e-6, 1e-4))
    assert len(loo) == 120 and mf.dof == PRIOR.dof + 120
    assert mf.sigma_rel == pytest.approx(sigma_rel, abs=0.3 * sigma_rel + 0.02)
    assert mf.sigma_mm == pytest.approx(sigma_abs_mm, abs=0.4 * sigma_abs_mm + 0.003)


def test_without_cuts_the_prior_and_without_deflection_the_absolute_term_alone() -> None:
    assert model_form([], (1e-6, 1e-4))[0] == PRIOR
    flat = [
        CutRecord(**{**c.__dict__, "deflection_mm": 0.0})  # type: ignore[arg-type]
        for c in _synthetic_cuts(0.02, 0.0, 40, seed=4)
    ]
    mf, loo = model_form(flat, (1e-6, 1e-4))
    excess = sum(x.error_mm**2 - x.sigma_param_mm**2 for x in loo)
    # With no give and (here) no parameter uncertainty: the pooling as before the relative term,
    # (3 sigma0^2 + sum) / (3 + n).
    assert mf.sigma_mm == pytest.approx(
        math.sqrt((3 * PRIOR_SIGMA_MM**2 + excess) / (3 + len(loo))), rel=1e-3
    )
    assert mf.sigma_rel == pytest.approx(PRIOR_REL)  # nothing learned about it
