"""The arm's stiffness from a load-cell measurement of the twin's arm, and its use in the plan.

The twin's arm (sim/cells.toml [robot]) is softer than the planner's KR500 model by a drawn factor
per joint and has a few micrometres of play; the fit sees it only through the loads CSV that
``rtctl sim load-cell`` writes (a load cell's and a tracker's errors on it).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from rtctl.errors import CalibrationError
from rtctl.path import load_path
from rtctl.robot.model import THESIS_HOME_Q_DEG, THESIS_TOOL_POSE, RobotModel
from rtctl.robot.stiffness import fit_stiffness, read_loads_csv
from rtctl.sim.cells import arm, centre_cell, draw_cell
from rtctl.sim.loadcell import write_loads
from rtctl.sim.robot_world import ModelWorld
from tests.unit.robot.test_localcal import measure, rtctl

REPO = Path(__file__).resolve().parents[3]
EXAMPLE = REPO / "examples" / "thesis-cut.path"
CUT_POSE = np.array([1525.0, -11.7, 810.0, 0.0, 0.0, 180.0])
CUT_FORCE_N = np.array([-60.0, 170.0, -20.0])  # of the thesis cut's order: ~170 N into the wall


def deflection_mm(robot: RobotModel) -> np.ndarray:
    q = robot.inverse_kinematics(CUT_POSE, THESIS_HOME_Q_DEG)
    return np.asarray(robot.cartesian_compliance_mm_per_N(q) @ CUT_FORCE_N)


@pytest.mark.parametrize("seed", [None, 3, 7])
def test_the_fit_predicts_the_arms_deflection_under_the_cut_where_the_model_does_not(
    seed: int | None, tmp_path: Path
) -> None:
    truth = centre_cell() if seed is None else draw_cell(seed)
    real = RobotModel(
        tool_pose=THESIS_TOOL_POSE, joint_stiffness_Nm_per_rad=arm(truth).joint_stiffness_nm_per_rad
    )
    model = RobotModel(tool_pose=THESIS_TOOL_POSE)
    fit = fit_stiffness(model, read_loads_csv(str(write_loads(truth, tmp_path / "loads.csv", seed=1))))
    off_model = np.linalg.norm(deflection_mm(model) - deflection_mm(real))
    off_fit = np.linalg.norm(deflection_mm(fit.model(model)) - deflection_mm(real))
    print(
        f"cell {seed}: deflection under the cut off by {off_model:.4f} mm modelled, {off_fit:.4f} identified"
    )
    assert off_model > 0.03  # the twin's arm is not the model
    assert off_fit < 0.01
    assert fit.rms_loo_mm < 0.05 < fit.rms_prior_mm


def write(tmp_path: Path, text: str) -> str:
    f = tmp_path / "loads.csv"
    f.write_text(text)
    return str(f)


def test_bad_loads_are_refused_naming_the_file_line_and_field(tmp_path: Path) -> None:
    joints = ",".join(f"robot_a{j}_deg" for j in range(1, 7))
    head = joints + ",force_x_n,force_y_n,force_z_n,dx_mm,dy_mm\n"
    with pytest.raises(CalibrationError, match="required column missing") as info:
        read_loads_csv(write(tmp_path, head))
    assert "dz_mm" in str(info.value) and "loads.csv" in str(info.value)
    full = head.rstrip("\n") + ",dz_mm\n"
    with pytest.raises(CalibrationError, match="not a number") as info:
        read_loads_csv(write(tmp_path, full + "0,-70,120,0,40,0,0,300,0,0,0.6,x\n"))
    assert ":2" in str(info.value) and "dz_mm" in str(info.value)
    model = RobotModel(tool_pose=THESIS_TOOL_POSE)
    rows = "0,-70,120,0,40,0,0,300,0,0,0.6,0\n" * 5
    with pytest.raises(CalibrationError, match="5 loads are too few"):
        fit_stiffness(model, read_loads_csv(write(tmp_path, full + rows)))
    with pytest.raises(CalibrationError, match="under 10 N") as info:
        fit_stiffness(
            model, read_loads_csv(write(tmp_path, full + rows + "0,-70,120,0,40,0,0,5,0,0,0.01,0\n"))
        )
    assert ":7" in str(info.value)


def test_a_force_given_with_the_wrong_sign_is_refused_not_fitted(tmp_path: Path) -> None:
    loads = read_loads_csv(str(write_loads(centre_cell(), tmp_path / "loads.csv", seed=1)))
    flipped = type(loads)(loads.source, loads.line, loads.q_deg, -loads.force_n, loads.deflection_mm)
    with pytest.raises(CalibrationError, match="stiffer than the model"):
        fit_stiffness(RobotModel(tool_pose=THESIS_TOOL_POSE), flipped)


@pytest.mark.slow
def test_identified_stiffness_and_local_model_together_put_the_loaded_tool_on_the_path(
    tmp_path: Path,
) -> None:
    """The operator's steps on cell 3; the twin's arm, loaded with the cut's force, on the path."""
    config = tmp_path / "rtctl.toml"
    config.write_text('[frames]\ncalibrated_by = "the twin\'s own frames"\n')
    steps = [
        ("sim", "load-cell", "--cell-seed", "3", "--out", "loads.csv"),
        ("calibrate", "stiffness", "--loads", "loads.csv", "--config", str(config)),
    ]
    for step in steps:
        done = rtctl(*step, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
    k = tomllib.loads(config.read_text())["robot"]["joint_stiffness_nm_per_rad"]
    assert len(k) == 6
    # The local model, fitted on the twin's robot as in test_localcal (exact frames, noise).
    from rtctl.robot.localcal import fit_local, plan_poses

    world = ModelWorld(arm=arm(draw_cell(3)))
    plan = plan_poses(
        RobotModel(tool_pose=THESIS_TOOL_POSE), load_path(EXAMPLE).commanded_mm_deg, 30, THESIS_HOME_Q_DEG
    )
    local = fit_local(*measure(world, plan.poses_mm_deg), plan.box)
    (tmp_path / "local.json").write_text(json.dumps(local.to_json()))
    force = [str(v) for v in CUT_FORCE_N]
    for name, extra in (
        ("kinematic.path", ()),
        ("loaded.path", ("--force-n", *force, "--config", str(config))),
    ):
        done = rtctl(
            "calibrate",
            "local",
            "apply",
            str(EXAMPLE),
            "--local",
            "local.json",
            "--out",
            name,
            *extra,
            cwd=tmp_path,
        )
        assert done.returncode == 0, done.stderr

    def landing_rms_mm(name: str) -> float:
        path = load_path(tmp_path / name)
        errs = []
        for told, wanted in zip(path.commanded_mm_deg, path.points_mm_deg, strict=True):
            world.ptp(told)
            world.load(CUT_FORCE_N)
            errs.append(np.linalg.norm(world.true_tool_pose()[:3] - wanted[:3]))
            world.load(np.zeros(3))
        return float(np.sqrt(np.mean(np.square(errs))))

    without, loaded = landing_rms_mm("kinematic.path"), landing_rms_mm("loaded.path")
    print(
        f"under the cut's force: {without:.4f} mm RMS, kinematic model only; {loaded:.4f} with the deflection"
    )
    assert without > 0.3  # the arm gives ~0.4 mm under 180 N
    assert loaded < 0.02
