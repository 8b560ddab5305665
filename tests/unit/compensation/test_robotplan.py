"""The cut's force on the arm, measured from a tracker-guided cut's recording (rtctl/demo/tracker_free.py).

The recording is made here with a known arm deflection: the loop held the measured tool on the path,
so its corrections carry the robot's kinematic error (the local model's) and the deflection; the
estimate must find the force's scale on the force model's, per axis, whatever the kinematic error.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rtctl.compensation.coefficients import save_coefficients
from rtctl.compensation.materials import get_material
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.robotplan import RobotKit, measured_force_scale
from rtctl.compensation.tooling import CutConditions
from rtctl.compensation.toolload import tool_force_n
from rtctl.errors import RtctlError
from rtctl.examples import PLATE_X_MM, TOOL_DOWN_ABC_DEG, thesis_cut_path
from rtctl.path import load_path, save_path
from rtctl.recording import HEADER, CycleRow, format_value
from rtctl.robot.localcal import N_TERMS, LocalModel, path_box
from rtctl.robot.model import THESIS_HOME_Q_DEG
from rtctl.runtime.config import RobotConfig
from rtctl.runtime.robotsetup import robot_model

COEF = get_material("6061-T6").coefficients
ACTUAL_DOC_MM = 0.8  # what the calibration cut removed


def write_recording(file: Path, kit: RobotKit, scale: float, along_x: bool = True) -> None:
    inputs = PlanInputs()
    path = thesis_cut_path(1.0).points_mm_deg
    x = np.arange(path[0, 0], path[-1, 0], 0.0656)  # 16.4 mm/s, one 4 ms cycle each
    if not along_x:
        x = x[::-1]
    sp = np.column_stack([x, np.full_like(x, path[0, 1]), np.full_like(x, path[0, 2])])
    cut = CutConditions(radial_depth_mm=ACTUAL_DOC_MM)
    f = tool_force_n(sp if along_x else sp[::-1], PLATE_X_MM, inputs.tool, cut, COEF)
    f = f if along_x else f[::-1]
    q = kit.robot.inverse_kinematics(
        np.array([1525.0, sp[0, 1], sp[0, 2], *TOOL_DOWN_ABC_DEG]), THESIS_HOME_Q_DEG
    )
    deflection = scale * f @ kit.robot.cartesian_compliance_mm_per_N(q).T
    rng = np.random.default_rng(3)
    m = sp + rng.normal(0.0, 0.002, sp.shape)  # the loop held it there, to the tracker's noise
    total = m - np.array([1480.0, -12.0, 845.0]) - kit.model.error_mm(sp) - deflection  # C_k
    corr = np.diff(total, axis=0, prepend=total[:1])  # #RELATIVE: each cycle's increment
    with file.open("w") as out:
        out.write(HEADER)
        for k in range(len(x)):
            row = CycleRow._make((
                k, 0, 0, "running", "cut", 0, *sp[k], *TOOL_DOWN_ABC_DEG, *m[k], *TOOL_DOWN_ABC_DEG,
                *(sp[k] - m[k]), 0.0, 0.0, 0.0, *corr[k], 0.0, 0.0, 0.0, 0, 1000, k, 0, "ok", "closed",
            ))  # fmt: skip
            out.write(",".join(format_value(v) for v in row) + "\n")


@pytest.fixture(scope="module")
def kit(tmp_path_factory: pytest.TempPathFactory) -> RobotKit:
    robot = robot_model(RobotConfig())
    assert robot is not None
    box = path_box(thesis_cut_path(1.0).points_mm_deg[:, :3])
    coef = np.zeros((N_TERMS, 3))
    coef[0] = [0.4, -0.7, 0.2]  # the robot's error: an offset, and a slope along x in y
    coef[1, 1] = 0.3
    model = LocalModel(box, coef, 0.003, 0.004, 0.008, 24)
    return RobotKit(Path("local.json"), model, robot, Path("cell.toml"), {})


@pytest.mark.parametrize("scale", [0.575, 1.2])
def test_the_arms_deflection_under_the_calibration_cut_gives_the_forces_scale(
    kit: RobotKit, tmp_path: Path, scale: float
) -> None:
    rec = tmp_path / "cut.csv"
    write_recording(rec, kit, scale)
    found, info = measured_force_scale(kit, rec, PlanInputs(), COEF, ACTUAL_DOC_MM)
    assert found == pytest.approx((scale, scale, scale), rel=0.03)
    assert info["measured_deflection_mm"][1] < 0  # pushed off the wall
    assert info["cycles"] > 300


def test_a_recording_without_a_cut_over_the_plate_is_refused_naming_it(kit: RobotKit, tmp_path: Path) -> None:
    rec = tmp_path / "retract.csv"
    write_recording(rec, kit, 1.0, along_x=False)  # a retract: back along -X
    with pytest.raises(RtctlError, match=r"retract\.csv: no cut pass over the plate"):
        measured_force_scale(kit, rec, PlanInputs(), COEF, ACTUAL_DOC_MM)


def rtctl(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtctl.cli", *args], cwd=cwd, capture_output=True, text=True, check=False
    )


@pytest.mark.slow  # two CLI runs, ~3 s
def test_the_commands_measure_the_force_and_plan_the_arms_deflection_along_the_path(
    kit: RobotKit, tmp_path: Path
) -> None:
    # rtctl calibrate local force: the scale from the calibration cut's recording; then apply
    # --cut-force: each point moved by the robot's predicted error under the planner's force.
    write_recording(tmp_path / "cut.csv", kit, 0.6)
    (tmp_path / "local.json").write_text(json.dumps(kit.model.to_json()))
    (tmp_path / "rtctl.toml").write_text("")  # the KR500 model's stiffness (warned: not identified)
    save_coefficients(COEF, tmp_path / "k.toml")
    save_path(thesis_cut_path(1.0), tmp_path / "cut.path")
    common = (
        "--local",
        "local.json",
        "--config",
        "rtctl.toml",
        "--coefficients",
        "k.toml",
        "--plate-x-mm",
        "1500",
        "1550",
    )
    measured = rtctl(
        "calibrate", "local", "force", "cut.csv", "--removed-mm", str(ACTUAL_DOC_MM), *common, cwd=tmp_path
    )
    assert measured.returncode == 0, measured.stderr
    scale = re.search(r"--force-scale ([\d.]+) ([\d.]+) ([\d.]+)", measured.stdout)
    assert scale is not None and [float(v) for v in scale.groups()] == pytest.approx([0.6] * 3, rel=0.03)
    applied = rtctl(
        "calibrate", "local", "apply", "cut.path", "--cut-force", "--force-scale", *scale.groups(),
        "--out", "open.path", *common, cwd=tmp_path,
    )  # fmt: skip
    assert applied.returncode == 0, applied.stderr
    out = load_path(tmp_path / "open.path")
    assert out.robot_offsets is not None and out.point_offsets_mm_deg is not None
    # In the plate's middle: minus the kinematic error and minus the deflection under the scaled
    # force (the arm pushed off the wall, -Y: the offset moves the tool into it, +Y).
    i = int(np.argmin(np.abs(out.points_mm_deg[:, 0] - 1525.0)))
    cut = CutConditions(radial_depth_mm=1.0)
    f = 0.6 * tool_force_n(out.points_mm_deg[i : i + 1, :3], PLATE_X_MM, PlanInputs().tool, cut, COEF)[0]
    q = kit.robot.inverse_kinematics(out.points_mm_deg[i], THESIS_HOME_Q_DEG)
    want = -(
        kit.model.error_mm(out.points_mm_deg[i : i + 1, :3])[0]
        + kit.robot.cartesian_compliance_mm_per_N(q) @ f
    )
    assert out.point_offsets_mm_deg[i, :3] == pytest.approx(want, abs=0.01)
    assert out.point_offsets_mm_deg[i, 1] > 0.1
    # Outside the plate no force: the kinematic error only.
    assert out.point_offsets_mm_deg[0, :3] == pytest.approx(
        -kit.model.error_mm(out.points_mm_deg[:1, :3])[0], abs=0.005
    )


@pytest.mark.slow  # two CLI runs, ~3 s
def test_the_cut_force_needs_its_coefficients_and_plate_and_not_a_second_force(
    kit: RobotKit, tmp_path: Path
) -> None:
    (tmp_path / "local.json").write_text(json.dumps(kit.model.to_json()))
    save_path(thesis_cut_path(1.0), tmp_path / "cut.path")
    base = (
        "calibrate",
        "local",
        "apply",
        "cut.path",
        "--local",
        "local.json",
        "--out",
        "o.path",
        "--config",
        "c.toml",
    )
    (tmp_path / "c.toml").write_text("")
    missing = rtctl(*base, "--cut-force", cwd=tmp_path)
    assert missing.returncode != 0 and "--coefficients" in missing.stderr
    both = rtctl(*base, "--cut-force", "--force-n", "0", "-100", "0", cwd=tmp_path)
    assert both.returncode != 0 and "not both" in both.stderr
    assert not (tmp_path / "o.path").exists()
