"""Model-based plan: physical trends, the models' own predictions, robot compliance, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from rtctl.compensation.planner import PlanInputs, PlanResult, plan_model
from rtctl.compensation.tooling import CutConditions
from rtctl.errors import InputError

from .conftest import FAST


def test_thinner_wall_loses_more_depth(plans: dict[float, PlanResult]) -> None:
    thin, thick = plans[3.0], plans[6.0]
    assert thin.eps_rigid > 3 * thick.eps_rigid
    assert thin.doc_mm is not None and thick.doc_mm is not None and thin.doc_mm > thick.doc_mm
    assert thin.angle_fit.angle_deg > thick.angle_fit.angle_deg > 0


def test_compliant_model_deflects_less_than_rigid(plans: dict[float, PlanResult]) -> None:
    for r in plans.values():
        assert r.eps_compliant < r.eps_rigid
        assert r.compliant_iterations >= 1
        assert np.all(r.deflection_compliant_mm <= r.deflection_rigid_mm + 1e-12)


def test_compliant_deflection_is_an_equilibrium(plans: dict[float, PlanResult]) -> None:
    r = plans[3.0]
    d = r.inputs.cut.radial_depth_mm - r.deflection_compliant_mm
    force = r.exit_factor[:, None] * r.forces(d)
    np.testing.assert_allclose(r.deflection_compliant_mm, r.grid.diagonal_mm_n * force, atol=2e-6)


def test_equilibrium_static_offset_zeroes_the_mean_error(plans: dict[float, PlanResult]) -> None:
    r = plans[3.0]
    by = {s.name: s.summary(r.used_columns) for s in r.strategies}
    assert by["none"]["mean_error_mm"] < -0.01  # the wall is left thick without compensation
    assert by["equilibrium static"]["mean_error_mm"] == pytest.approx(0.0, abs=1e-4)
    # Per-position offsets with tilt follow the wall better than any single offset.
    assert by["spatial + tilt"]["rms_error_mm"] < by["equilibrium static"]["rms_error_mm"]
    # The thesis's column-max + series rule overcuts under its own compliant physics.
    assert by["thesis compliant"]["mean_error_mm"] > 0


@pytest.mark.slow
def test_robot_compliance_in_series_increases_the_error() -> None:
    c_yy = 2e-4  # mm/N, a stiff-ish robot
    base = plan_model(PlanInputs(thickness_mm=6.0, **FAST))
    robot = plan_model(
        PlanInputs(thickness_mm=6.0, robot_compliance_mm_n=((0, 0, 0), (0, c_yy, 0), (0, 0, 0)), **FAST)
    )
    assert robot.robot_compliance_y_mm_n == pytest.approx(c_yy)
    assert base.robot_compliance_y_mm_n == 0.0
    extra = (robot.eps_rigid - base.eps_rigid) * 1.0
    peak = float(robot.forces.at_depth(1.0).max())
    assert 0.8 * c_yy * peak < extra <= c_yy * peak + 1e-9


@pytest.mark.slow
def test_not_compensable_is_reported_not_raised() -> None:
    # A very thin wall: the rigid model's eps >= 1 is a note (and no depth), the compliant one answers.
    r = plan_model(PlanInputs(thickness_mm=1.6, cut=CutConditions(radial_depth_mm=0.5), **FAST))
    if r.doc_rigid_mm is None:
        assert any("rigid" in n and ">= 1" in n for n in r.notes)
    assert r.doc_compliant_mm is not None


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(thickness_mm=4.0, cut=CutConditions(radial_depth_mm=4.0)), "radial_depth_mm"),
        (dict(thickness_mm=4.0, cut=CutConditions(radial_depth_mm=-1.0)), "radial_depth_mm"),
        (dict(thickness_mm=4.0, material="7075"), "material"),
    ],
)
def test_bad_plan_input_is_an_input_error(kwargs: dict, field: str) -> None:
    with pytest.raises(InputError) as exc:
        plan_model(PlanInputs(**kwargs, **FAST))
    assert exc.value.field == field
