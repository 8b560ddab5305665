"""The cut without the tracker in the robustness study (issue 31): what a user measures on a drawn
cell's robot before cutting without the tracker, in the fast physics mode.

As rtctl/demo/tracker_free.py measures it in the real-time cell, with the product's own fits:

1. a local calibration: the pose plan of ``rtctl calibrate local plan`` (24 poses around the thesis
   cut), the tracker's reading of the twin's robot standing on each (its kinematic error, the
   drawn cell's tracker noise), ``fit_local``;
2. the arm's stiffness: ``rtctl sim load-cell``'s measurement of the drawn arm, ``fit_stiffness``
   with the KR500 figures as the prior;
3. the cut's force on the arm: what the tracker loop took out of the arm's deflection in the 6 mm
   calibration cut, on the force model's (:func:`~rtctl.compensation.robotplan.force_scale`).

Then each plate's best plan is cut again open loop (``FastCell.run(tracker=False)``) with the
robot's predicted error planned into its path (``RobotKit.compensate``).
"""

from __future__ import annotations

import zlib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.compensation.materials import CuttingCoefficients
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.robotplan import RobotKit, force_scale
from rtctl.compensation.toolload import full_engagement_x_mm
from rtctl.demo.tracker_free import POSES
from rtctl.examples import PLATE_X_MM
from rtctl.path import ToolPath
from rtctl.robot.localcal import DEFAULT_MARGIN_MM, fit_local, plan_poses
from rtctl.robot.model import THESIS_HOME_Q_DEG
from rtctl.robot.stiffness import Loads, fit_stiffness
from rtctl.runtime.config import RobotConfig
from rtctl.runtime.robotsetup import robot_model
from rtctl.sim.fastcell import FastCell, OpenLoopRobot
from rtctl.sim.loadcell import measure

LOAD_N = 300.0  # rtctl sim load-cell's default


def robot_kit(
    truth: Any,
    seed: int,
    calibration: FastCell,
    nominal: ToolPath,
    inputs: PlanInputs,
    coefficients: CuttingCoefficients,
    actual_doc_mm: float,
) -> tuple[RobotKit, dict[str, Any]]:
    """Steps 1-3 of the module docstring; ``calibration`` has just cut the calibration cut
    (tracker-guided) that removed ``actual_doc_mm``."""
    robot = robot_model(RobotConfig())
    assert robot is not None  # the config's default is the KR500 model
    rng = np.random.default_rng([seed, zlib.crc32(b"local calibration")])
    plan = plan_poses(robot, nominal.commanded_mm_deg, POSES, THESIS_HOME_Q_DEG, DEFAULT_MARGIN_MM)
    twin_robot = OpenLoopRobot(truth)
    measured = np.array([twin_robot.tracker_mm(p, rng) for p in plan.poses_mm_deg])
    model = fit_local(plan.poses_mm_deg[:, :3], measured, plan.box, source=f"cell {seed}")

    rows = np.array(measure(truth, LOAD_N, seed))
    loads = Loads(
        f"cell {seed} load cell", list(range(1, len(rows) + 1)), rows[:, :6], rows[:, 6:9], rows[:, 9:12]
    )
    stiffness = fit_stiffness(robot, loads)
    kit = RobotKit(Path("-"), model, stiffness.model(robot), Path("-"), {})

    window = full_engagement_x_mm(PLATE_X_MM, actual_doc_mm, inputs.tool.radius_mm)
    seen = calibration.arm_deflection_seen_mm(window, rng)
    where = np.array([0.5 * sum(window), *nominal.commanded_mm_deg[0, 1:3]])
    scale, force = force_scale(kit, seen, where, inputs, coefficients, actual_doc_mm)
    info = {
        "held_out_rms_mm": model.rms_loo_mm,
        "stiffness_loo_rms_mm": stiffness.rms_loo_mm,
        **force,
    }
    return replace(kit, report=info, force_scale=scale), info
