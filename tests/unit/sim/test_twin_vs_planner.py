"""The twin's wall against the planner's own model, on the planner's real FE grid (3 mm, ~15 s).

The twin (rtctl.sim.part) and the planner share the FE grid and the force model but not the
recipe: the twin loads the wall with the mean force spread over the height and measures the face's
mean depth, the planner's thesis recipe loads one height at a time and keeps each column's maximum.
These tests pin down both facts docs/twin.md uses to explain the model plans at 3 mm.
"""

from __future__ import annotations

import logging

import pytest

from rtctl.compensation.planner import PlanInputs, PlanResult, plan_model
from rtctl.examples import FEED_MM_MIN, TIP_Z_MM
from rtctl.sim.part import PartModel, PartSpec, straight_pass


@pytest.fixture(scope="module")
def plan_3mm() -> PlanResult:
    logging.getLogger("skfem").setLevel(logging.WARNING)
    return plan_model(PlanInputs(thickness_mm=3.0, material="6061-T6-thesis"))


def depth_lost_mm(p: PartModel, programmed_mm: float) -> float:
    p.reset()
    straight_pass(p, programmed_mm - p.radius_mm, tip_z_mm=TIP_Z_MM, feed_mm_min=FEED_MM_MIN, step_cycles=5)
    return programmed_mm - p.mean_depth_mm(TIP_Z_MM)


def rigid_vise_part(plan: PlanResult) -> PartModel:
    spec = PartSpec(thickness_mm=3.0, stock_mm=0.0, waviness_mm=0.0, fixture_stiffness_nmm_rad=None)
    return PartModel(spec, plan.grid)


def test_the_twin_wall_loses_what_the_planner_model_predicts_over_the_face(plan_3mm: PlanResult) -> None:
    use = plan_3mm.used_columns
    none = next(s for s in plan_3mm.strategies if s.name == "none")
    predicted_mm = -none.summary(use)["mean_error_mm"]  # error_mm is actual - desired
    lost_mm = depth_lost_mm(rigid_vise_part(plan_3mm), 1.0)
    print(f"3 mm, 1 mm cut, rigid vise: twin loses {lost_mm:.3f} mm, planner predicts {predicted_mm:.3f}")
    assert predicted_mm > 0.05  # the 3 mm wall does give way
    assert lost_mm == pytest.approx(predicted_mm, rel=0.15)


def test_the_thesis_recipe_keeps_column_maxima_so_its_eps_is_several_face_means(plan_3mm: PlanResult) -> None:
    use = plan_3mm.used_columns
    face_mean_mm = float(plan_3mm.deflection_compliant_mm[use].mean())
    eps = plan_3mm.eps_compliant
    ratio = eps * 1.0 / face_mean_mm  # eps of a 1 mm desired depth, in mm
    print(f"3 mm: eps compliant {eps:.3f}, face mean {face_mean_mm:.3f} mm, ratio {ratio:.2f}")
    assert ratio > 2.5
    # so a plan made from it cuts deeper than the wall gives way, even with no vise to add to it
    lost_mm = depth_lost_mm(rigid_vise_part(plan_3mm), plan_3mm.doc_compliant_mm or 0.0)
    assert (plan_3mm.doc_compliant_mm or 0.0) - lost_mm > 1.2
