"""The local calibration: a pose plan a robot can run, a model that predicts the twin's robot from
measurements alone, and refusals that name what is wrong.

The twin's robot (sim/robot_error.py: a perturbed kinematic chain) is the truth here; the model is
a quadratic in Cartesian coordinates, a different form, that sees it only through noisy tracker
samples, as on a cell.  tests/hil/test_local_calibration.py runs the same through the daemon.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rtctl.calibration_capture import append_row, row_values
from rtctl.errors import CalibrationError
from rtctl.path import load_path
from rtctl.robot.localcal import MIN_POSES, Box, fit_local, load_local, plan_poses
from rtctl.robot.model import THESIS_HOME_Q_DEG, THESIS_TOOL_POSE, RobotModel
from rtctl.sim.robot_world import ModelWorld

REPO = Path(__file__).resolve().parents[3]
EXAMPLE = REPO / "examples" / "thesis-cut.path"
TRACKER_NOISE_MM = 0.01  # per axis, 1 sigma: the AT960's few micrometres plus the probe's


def thesis_points() -> np.ndarray:
    return load_path(EXAMPLE).commanded_mm_deg


def measure(world: ModelWorld, poses: np.ndarray, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """What the robot reports and where the tracker sees the tool (frames exact, noise added)."""
    rng = np.random.default_rng(seed)
    robot, seen = [], []
    for p in poses:
        world.ptp(p)
        robot.append(world.actual[:3].copy())
        seen.append(world.true_tool_pose()[:3] + rng.normal(0.0, TRACKER_NOISE_MM, 3))
    return np.array(robot), np.array(seen)


def landing_error_mm(world: ModelWorld, told: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    out = []
    for p, w in zip(told, wanted, strict=True):
        world.ptp(p)
        out.append(np.linalg.norm(world.true_tool_pose()[:3] - w[:3]))
    return np.array(out)


def test_thirty_poses_take_the_robots_millimetre_out_of_the_cut_to_micrometres() -> None:
    robot = RobotModel(tool_pose=THESIS_TOOL_POSE)
    path = thesis_points()
    plan = plan_poses(robot, path, 30, THESIS_HOME_Q_DEG)
    # The poses spread over the box, with the path's orientation, each one a reachable pose.
    assert np.all(plan.box.outside_mm(plan.poses_mm_deg[:, :3]) == 0.0)
    span = np.ptp(plan.poses_mm_deg[:, :3], axis=0) / (plan.box.hi_mm - plan.box.lo_mm)
    assert np.all(span > 0.8), span
    assert np.allclose(plan.poses_mm_deg[:, 3:], path[0, 3:])
    world = ModelWorld()
    model = fit_local(*measure(world, plan.poses_mm_deg), plan.box)
    # Held out, each pose is predicted to about the tracker's noise (sqrt(3) * 0.01 mm per pose).
    assert model.rms_fit_mm < model.rms_loo_mm < 0.03
    xs = np.linspace(path[0, 0], path[-1, 0], 60)
    line = np.tile(path[0], (60, 1))
    line[:, 0] = xs
    moved, offsets = model.compensate(line)
    before = landing_error_mm(world, line, line)
    after = landing_error_mm(world, moved, line)
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    print(f"static tool error along the cut: {rms(before):.4f} mm open loop, {rms(after):.4f} mm compensated")
    assert rms(before) > 0.5  # the twin's robot is off by about a millimetre here
    assert rms(after) < 0.02 and after.max() < 0.04
    assert np.allclose(offsets[:, 3:], 0.0)  # positions only


def test_a_pose_out_of_reach_is_refused_naming_it() -> None:
    robot = RobotModel(tool_pose=THESIS_TOOL_POSE)
    far = thesis_points().copy()
    far[:, 0] += 2500.0  # 4 m out: past the KR500's reach
    with pytest.raises(CalibrationError, match=r"pose 1 of the plan \(.*mm\): .*unreachable"):
        plan_poses(robot, far, 30, THESIS_HOME_Q_DEG)


def test_too_few_poses_are_refused_in_the_plan_and_in_the_fit() -> None:
    robot = RobotModel(tool_pose=THESIS_TOOL_POSE)
    with pytest.raises(CalibrationError, match=f"at least {MIN_POSES} poses"):
        plan_poses(robot, thesis_points(), MIN_POSES - 1, THESIS_HOME_Q_DEG)
    box = Box(np.array([0.0, 0, 0]), np.array([10.0, 10, 10]))
    pts = np.random.default_rng(0).random((MIN_POSES - 1, 3)) * 10
    with pytest.raises(CalibrationError, match=f"{MIN_POSES - 1} poses are too few"):
        fit_local(pts, pts, box, source="pairs.csv")


def test_poses_on_one_plane_do_not_determine_the_model() -> None:
    box = Box(np.array([0.0, 0, 0]), np.array([10.0, 10, 10]))
    pts = np.random.default_rng(0).random((30, 3)) * 10
    pts[:, 2] = 5.0
    with pytest.raises(CalibrationError, match="all three directions"):
        fit_local(pts, pts + 0.1, box)


def test_outside_the_calibrated_volume_is_refused_naming_the_point_and_distance() -> None:
    box = Box(np.array([0.0, 0, 0]), np.array([10.0, 10, 10]))
    rng = np.random.default_rng(2)
    pts = rng.random((30, 3)) * 10
    model = fit_local(pts, pts + np.array([0.3, -0.2, 0.1]), box)
    path = np.zeros((3, 6))
    path[:, 0] = [5.0, 9.0, 17.0]
    with pytest.raises(CalibrationError, match=r"point 2 lies 7\.0 mm outside the calibrated volume"):
        model.compensate(path)
    moved, _ = model.compensate(path, allow_extrapolation=True)
    assert np.allclose(moved[:, :3] - path[:, :3], [-0.3, 0.2, -0.1])  # the constant error, taken out


def rtctl(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtctl.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
        check=False,
    )


@pytest.mark.slow
def test_plan_fit_apply_from_the_command_line(tmp_path: Path) -> None:
    """The steps an operator runs, with the pairs a capture would write (the twin measured)."""
    done = rtctl(
        "calibrate",
        "local",
        "plan",
        "--path",
        str(EXAMPLE),
        "--out",
        "plan.json",
        "--krl",
        "krl",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    plan = json.loads((tmp_path / "plan.json").read_text())
    dat = (tmp_path / "krl" / "rtctl_local.dat").read_text()
    assert f"DECL INT RTCTL_LOCAL_N={len(plan['poses_mm_deg'])}" in dat and "XLOC[30]={X " in dat
    assert "FOR i = 1 TO RTCTL_LOCAL_N" in (tmp_path / "krl" / "rtctl_local.src").read_text()
    world = ModelWorld()
    rng = np.random.default_rng(3)
    for k, p in enumerate(plan["poses_mm_deg"], start=1):
        world.ptp(p)
        pos, quat = world.probe_in_tracker()
        pair = {
            "robot_mm": world.actual[:3].tolist(),
            "robot_abc_deg": world.actual[3:].tolist(),
            "tracker_mm": (pos + rng.normal(0.0, TRACKER_NOISE_MM, 3)).tolist(),
            "tracker_quat_wxyz": list(quat),
            "robot_joints_deg": world.q_act.tolist(),
        }
        append_row(tmp_path / "pairs.csv", f"local{k}", row_values(pair))
    config = tmp_path / "rtctl.toml"
    config.write_text('[frames]\ncalibrated_by = "the twin\'s own frames"\n')
    fit = rtctl(
        "calibrate", "local", "fit", "--pairs", "pairs.csv", "--plan", "plan.json", "--config", str(config),
        "--out", "local.json", cwd=tmp_path,
    )  # fmt: skip
    assert fit.returncode == 0, fit.stderr
    assert "held out (leave-one-out)" in fit.stdout
    model = load_local(tmp_path / "local.json")
    assert model.n_poses == 30 and model.rms_loo_mm < 0.03
    applied = rtctl(
        "calibrate",
        "local",
        "apply",
        str(EXAMPLE),
        "--local",
        "local.json",
        "--out",
        "comp.path",
        cwd=tmp_path,
    )
    assert applied.returncode == 0, applied.stderr
    comp = load_path(tmp_path / "comp.path")
    assert comp.provenance["robot_local"]["held_out_rms_mm"] == round(model.rms_loo_mm, 4)  # type: ignore[index]
    assert comp.point_offsets_mm_deg is not None
    after = landing_error_mm(world, comp.commanded_mm_deg, comp.points_mm_deg)
    assert float(np.sqrt(np.mean(after**2))) < 0.02
    # For a robot program without the daemon, the offsets go into the KRL positions.
    exported = rtctl("path", "export", "comp.path", "--krl", "comp.src", cwd=tmp_path)
    assert exported.returncode == 0, exported.stderr
    found = re.findall(
        r"DECL POS XP\d+=\{X ([-\d.]+),Y ([-\d.]+),Z ([-\d.]+)", (tmp_path / "comp.dat").read_text()
    )
    assert np.allclose(np.array(found, float), comp.commanded_mm_deg[:, :3], atol=1e-5)


def test_the_fit_refuses_uncalibrated_frames_and_a_model_file_is_checked(tmp_path: Path) -> None:
    (tmp_path / "rtctl.toml").write_text("")
    failed = rtctl(
        "calibrate", "local", "fit", "--pairs", "p.csv", "--plan", "plan.json", "--config", "rtctl.toml",
        "--out", "local.json", cwd=tmp_path,
    )  # fmt: skip
    assert failed.returncode != 0 and "uncalibrated defaults" in failed.stderr
    bad = tmp_path / "local.json"
    bad.write_text(
        json.dumps({"format": "rtctl-robot-local/1", "box_lo_mm": [0, 0, 0], "box_hi_mm": [1, 1, 1]})
    )
    with pytest.raises(CalibrationError, match="coef_mm") as info:
        load_local(bad)
    assert str(bad) in str(info.value)
