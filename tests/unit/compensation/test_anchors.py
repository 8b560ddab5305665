"""The planner's numbers for the thesis's configuration, pinned (4 mm coupon, the thesis's forces,
the default mesh and grid).

Tolerances: refining the mesh 2x changes the column maximum by 0.72 % (docs/planner.md), so 2 % on
the error fractions and 3 % on the predicted face leave room for the platform's arithmetic and
nothing else; a change beyond them is a change of the model and must be looked at (and these
numbers re-derived) on purpose.  For scale, the thesis measured an error fraction of 0.22 on the
4 mm wall (table 3.2) and a 0.365° face tilt (§4.7); the plate alone explains a third of that.
"""

from __future__ import annotations

import pytest

from rtctl.compensation.cell import CellCompliance
from rtctl.compensation.planner import PlanInputs, PlanResult, plan_model
from rtctl.compensation.predictive import PredictiveResult, build_plate, predictive_plans

pytestmark = pytest.mark.slow  # a module fixture of several seconds: the full suite's


@pytest.fixture(scope="module")
def thesis_4mm() -> tuple[PlanResult, PredictiveResult]:
    r = plan_model(PlanInputs(thickness_mm=4.0, material="6061-T6-thesis"))
    return r, predictive_plans(build_plate(r.inputs, r.grid), CellCompliance())


def test_thesis_recipe_error_fractions(thesis_4mm: tuple[PlanResult, PredictiveResult]) -> None:
    r, _ = thesis_4mm
    assert r.eps_rigid == pytest.approx(0.2210, rel=0.02)
    assert r.eps_compliant == pytest.approx(0.1942, rel=0.02)
    assert r.angle_fit.angle_deg == pytest.approx(0.1515, rel=0.03)


def test_predicted_face_of_the_plate_alone(thesis_4mm: tuple[PlanResult, PredictiveResult]) -> None:
    _, p = thesis_4mm
    # The face a scan would measure with a rigid cell: a third of the recipe's column-max figure.
    assert p.none.stats.error_mm == pytest.approx(0.0685, rel=0.03)
    assert p.none.stats.tilt_deg == pytest.approx(0.223, rel=0.03)
    assert p.plans["static"].offset_y_mm[0] == pytest.approx(0.0715, rel=0.03)
    assert p.plans["spatial + angle"].tilt_deg.mean() == pytest.approx(0.2226, rel=0.03)
