"""``[robot]``: another robot from its URDF, the cell's joint limits, each bad value refused by key."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from rtctl.errors import ConfigError, RobotModelError
from rtctl.robot import THESIS_HOME_Q_DEG, THESIS_TOOL_POSE, PathPointError, RobotModel, check_path
from rtctl.runtime.config import RobotConfig, load_config
from rtctl.runtime.robotsetup import robot_model

ARM = Path(__file__).resolve().parents[1] / "robot" / "data" / "six_r_arm.urdf"


def model_of(tmp_path: Path, robot_section: str) -> RobotModel:
    f = tmp_path / "rtctl.toml"
    f.write_text("[robot]\n" + robot_section, encoding="utf-8")
    m = robot_model(load_config(f).robot)
    assert m is not None
    return m


def refused(tmp_path: Path, robot_section: str) -> str:
    f = tmp_path / "rtctl.toml"
    f.write_text("[robot]\n" + robot_section, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    return str(info.value)


def test_default_config_is_todays_kr500(tmp_path: Path) -> None:
    built = robot_model(load_config(None).robot)
    assert built is not None
    today = RobotModel(tool_pose=THESIS_TOOL_POSE)
    np.testing.assert_allclose(built.matrix(THESIS_HOME_Q_DEG), today.matrix(THESIS_HOME_Q_DEG), atol=1e-9)
    np.testing.assert_allclose(
        built.tool_pose_in_base(THESIS_HOME_Q_DEG)[:3], [1525.0, 0.0, 800.0], atol=0.05
    )
    np.testing.assert_allclose(built.joint_stiffness_Nm_per_rad, today.joint_stiffness_Nm_per_rad)
    np.testing.assert_allclose(built.lower_deg, today.lower_deg)
    # A config written before the keys existed still loads and gives the same model.
    old = model_of(tmp_path, 'model = "kr500"\ntool_pose = [0, 0, 350, 0, 0, 0]\ncheck_paths = true\n')
    np.testing.assert_allclose(old.matrix(THESIS_HOME_Q_DEG), today.matrix(THESIS_HOME_Q_DEG), atol=1e-9)
    assert robot_model(RobotConfig(model="none")) is None


def rot_y(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


# Worked out by hand from the arm's dimensions (tests/unit/robot/data/six_r_arm.urdf), in the
# "base" link's frame (100 mm above base_link), tool0 = flange turned +90° about Y (Z out).
HAND_FK = [
    # stretched along +X: 500 + 300 + 200 + 100 mm out, shoulder 400 mm up = 300 above "base"
    ((0, 0, 0, 0, 0, 0), (1100.0, 0.0, 300.0), rot_y(90)),
    # j1 +90° about +Z: the same arm along +Y
    ((90, 0, 0, 0, 0, 0), (0.0, 1100.0, 300.0), np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]) @ rot_y(90)),
    # upper arm straight up (j2 -90°: 900 mm), forearm back horizontal (j3 +90°): 600 mm out
    ((0, -90, 90, 0, 0, 0), (600.0, 0.0, 800.0), rot_y(90)),
    # j4 +90° turns j5's axis from Y to Z: j5 +90° swings the last 100 mm from +X to +Y
    ((0, 0, 0, 90, 90, 0), (1000.0, 100.0, 300.0), None),
]


@pytest.mark.parametrize(("q", "p_mm", "R"), HAND_FK)
def test_another_urdf_matches_hand_worked_poses(
    tmp_path: Path, q: tuple[float, ...], p_mm: tuple[float, ...], R: np.ndarray | None
) -> None:
    shutil.copy(ARM, tmp_path / "arm.urdf")
    # A relative path is taken from the config file's directory; tip and base by REP-199 names.
    arm = model_of(tmp_path, 'model = "urdf"\nurdf = "arm.urdf"\ntool_pose = [0, 0, 0, 0, 0, 0]\n')
    T = arm.matrix(q, "flange")
    np.testing.assert_allclose(T[:3, 3], p_mm, atol=1e-6)
    if R is not None:
        np.testing.assert_allclose(T[:3, :3], R, atol=1e-9)
    assert arm.joint_stiffness_Nm_per_rad is None  # not the KR500's figures for another arm
    with pytest.raises(RobotModelError, match=r"robot\.joint_stiffness_nm_per_rad"):
        arm.cartesian_compliance(q)


def test_named_links_and_limits_and_stiffness_are_used(tmp_path: Path) -> None:
    arm = model_of(
        tmp_path,
        f'model = "urdf"\nurdf = "{ARM}"\nbase_link = "base_link"\ntip_link = "flange"\n'
        "tool_pose = [0, 0, 0, 0, 0, 0]\n"
        "joint_limits_deg = [[-90, 90], [-60, 60], [-90, 90], [-90, 90], [-90, 90], [-180, 180]]\n"
        "joint_stiffness_nm_per_rad = [1e6, 1e6, 1e6, 1e5, 1e5, 1e5]\n",
    )
    T = arm.matrix((0, 0, 0, 0, 0, 0), "flange")
    np.testing.assert_allclose(T[:3, 3], [1100.0, 0.0, 400.0], atol=1e-6)  # base_link: 100 mm lower
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)  # "flange": X out, as in ROS-I
    np.testing.assert_allclose(arm.upper_deg, [90, 60, 90, 90, 90, 180])
    np.testing.assert_allclose(arm.joint_stiffness_Nm_per_rad, [1e6, 1e6, 1e6, 1e5, 1e5, 1e5])
    twin = arm.copy()  # the daemon's path check has one of its own
    np.testing.assert_allclose(twin.matrix((10, 20, 30, 40, 50, 60)), arm.matrix((10, 20, 30, 40, 50, 60)))
    np.testing.assert_allclose(twin.lower_deg, arm.lower_deg)


# A revolute joint without <limit>: urdfdom's refusal, which Pinocchio alone does not say.
BROKEN = (
    '<robot name="x"><link name="a"/><joint name="j" type="revolute">'
    '<parent link="a"/><child link="b"/></joint></robot>'
)
LIMITS_OK = "[[-180, 180], [-130, 20], [-100, 144], [-350, 350], [-120, 120], [-350, 350]]"


@pytest.mark.parametrize(
    ("section", "needles"),
    [
        (
            'model = "urdf"\nurdf = "missing.urdf"\n',
            ["robot.urdf", "cannot read the URDF file", "missing.urdf"],
        ),
        (
            'model = "urdf"\nurdf = "."\n',
            ["robot.urdf", "not a regular file"],
        ),
        (
            'model = "urdf"\nurdf = "broken.urdf"\n',
            ["robot.urdf", "Pinocchio cannot read it", "does not specify limits"],
        ),
        (
            'model = "urdf"\nurdf = "arm.urdf"\ntip_link = "link_4"\n',
            ["robot.tip_link", "6 revolute joints, it is 4", "'link_4'"],
        ),
        (
            'model = "urdf"\nurdf = "arm.urdf"\ntip_link = "finger"\n',
            ["robot.tip_link", "finger_slide (JointModelPZ)"],
        ),
        (
            'model = "urdf"\nurdf = "arm.urdf"\ntip_link = "nope"\n',
            ["robot.tip_link", "no link 'nope'", "tool0"],
        ),
        (
            'model = "urdf"\nurdf = "arm.urdf"\nbase_link = "link_2"\n',
            ["robot.base_link", "moves with joint 'j2'"],
        ),
        ('urdf = "arm.urdf"\n', ["robot.urdf", "robot.model = 'urdf'", "'kr500'"]),
        ('model = "urdf"\n', ["robot.urdf", "robot.model = 'urdf'"]),
        ('model = "none"\ntip_link = "tool0"\n', ["robot.tip_link", "robot.model = 'none'", "'tool0'"]),
        ("joint_limits_deg = [[-10, 10]]\n", ["robot.joint_limits_deg", "6 [lo, hi] pairs", "[-10.0, 10.0]"]),
        (
            "joint_limits_deg = [[0, 1], [0, 1], [0, 1], [0, 1], [0, 1], [0, 1, 2]]\n",
            ["robot.joint_limits_deg[5]", "2 values"],
        ),
        (
            f"joint_limits_deg = {LIMITS_OK.replace('[-100, 144]', '[50, 50]')}\n",
            ["robot.joint_limits_deg[2]", "lo < hi", "[50.0, 50.0]"],
        ),
        (
            f"joint_limits_deg = {LIMITS_OK.replace('[-130, 20]', '[-130, 40]')}\n",
            ["robot.joint_limits_deg[1]", "inside the URDF's limits", "[-130.0, 40.0]", "20.002] deg"],
        ),
        (
            "joint_stiffness_nm_per_rad = [1e6, 1e6, 1e6]\n",
            ["robot.joint_stiffness_nm_per_rad", "6 positive", "1000000.0"],
        ),
        (
            "joint_stiffness_nm_per_rad = [1e6, 1e6, 1e6, 1e6, 0, 1e6]\n",
            ["robot.joint_stiffness_nm_per_rad[4]", "must be > 0", "0.0"],
        ),
    ],
)
def test_bad_robot_section_is_refused_naming_the_key(
    tmp_path: Path, section: str, needles: list[str]
) -> None:
    shutil.copy(ARM, tmp_path / "arm.urdf")
    (tmp_path / "broken.urdf").write_text(BROKEN, encoding="utf-8")
    message = refused(tmp_path, section)
    for needle in needles:
        assert needle in message, message
    assert str(tmp_path / "rtctl.toml") in message  # and the file


def test_the_datasheet_limits_load_and_narrowed_limits_refuse_a_path_the_default_accepts(
    tmp_path: Path,
) -> None:
    n = 26
    x = np.linspace(1500.0, 1550.0, n)
    cut = np.column_stack(
        [x, np.zeros(n), np.full(n, 800.0), np.full(n, 180.0), np.zeros(n), np.full(n, 180.0)]
    )
    as_shipped = model_of(tmp_path, f"joint_limits_deg = {LIMITS_OK.replace('-180, 180', '-185, 185')}\n")
    check_path(as_shipped, cut, THESIS_HOME_Q_DEG)  # the thesis cut needs A3 ≈ 122°
    cell = model_of(tmp_path, f"joint_limits_deg = {LIMITS_OK.replace('[-100, 144]', '[-100, 110]')}\n")
    with pytest.raises(PathPointError, match=r"path point 0: joint A3 at 12\d\.\d\d deg") as info:
        check_path(cell, cut, THESIS_HOME_Q_DEG)
    assert info.value.kind == "joint_limit"


async def test_the_daemon_checks_paths_and_corrects_joints_with_the_configured_model(tmp_path: Path) -> None:
    from rtctl.examples import thesis_cut_path
    from rtctl.runtime.daemon import Daemon

    f = tmp_path / "rtctl.toml"
    f.write_text(
        f"[robot]\njoint_limits_deg = {LIMITS_OK.replace('[-100, 144]', '[-100, 110]')}\n", encoding="utf-8"
    )
    for cfg, refuses in ((load_config(None), False), (load_config(f), True)):
        daemon = Daemon(cfg, socket_path=tmp_path / "s.sock")
        ctl = daemon.new_controller(None)
        assert ctl.robot_model is not None and ctl.robot_model.upper_deg[2] == pytest.approx(
            110.0 if refuses else 144.0, abs=0.01
        )
        daemon.controller = ctl
        ctl.load_path(thesis_cut_path())
        if refuses:
            with pytest.raises(PathPointError, match="joint A3"):
                await daemon.check_path()
        else:
            await daemon.check_path()
        daemon._background.shutdown()
