"""The simulated world on the KR500-class robot model: joint-space state, like the real KRC4.

The controller side (what the KRC4 believes) uses the *nominal* model: RIst = FK(q_actual),
RSol = FK(q_commanded), AIPos/ASPos = the joint angles.  Cartesian corrections are turned into
joint motion every cycle by one damped-least-squares step (the KRC's own interpolation does the
same job); joint corrections (``AK``) add to the joints directly.  The physical side uses the
*true* model (rtctl.sim.robot_error): a pose-dependent error field of up to ~1.5 mm over the
workspace that only the tracker sees, plus the robot's joint compliance under an external force.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from rtctl.geometry import matrix_to_pose, wrap_deg
from rtctl.robot.model import THESIS_HOME_Q_DEG, THESIS_TOOL_POSE, RobotModel
from rtctl.sim.cells import ArmTruth, centre_cell
from rtctl.sim.cells import arm as cell_arm
from rtctl.sim.robot_error import KinematicErrorModel
from rtctl.sim.world import DEFAULT_START_POSE, ServoModel, Vec, World

# Seed of the error field: ~1.05 mm of tool-position error along the thesis cut (a typical
# uncalibrated KR500 figure; other seeds give 0.5–1.7 mm there).
DEFAULT_ERROR_SEED = 5
_IK_TOL = 1e-6  # mm and deg: far below the robot's 0.01 mm resolution
_IK_MAX_STEPS = 4
HYSTERESIS_TORQUE_NM = 20.0  # well below the cut's joint torques (170 N at ~1.5 m: ~250 N·m)
DEG = math.pi / 180.0


class ModelWorld(World):
    def __init__(
        self,
        start_pose: tuple[float, ...] = DEFAULT_START_POSE,
        error_seed: int = DEFAULT_ERROR_SEED,
        max_error_mm: float = 1.5,
        tool_pose: tuple[float, ...] = THESIS_TOOL_POSE,
        q_seed_deg: tuple[float, ...] = THESIS_HOME_Q_DEG,
        T_base_tracker: Vec | None = None,
        T_tool_probe: Vec | None = None,
        servo: ServoModel | None = None,
        arm: ArmTruth | None = None,
    ) -> None:
        self.robot = RobotModel(tool_pose=tool_pose)
        self.set_arm(arm if arm is not None else cell_arm(centre_cell()))
        self.errors = KinematicErrorModel(
            error_seed, max_error_mm=max_error_mm, nominal=RobotModel(tool_pose=tool_pose)
        )
        self.errors.set_tool(tool_pose)
        q0 = self.robot.inverse_kinematics(start_pose, q_seed_deg)
        self.q_start = q0.copy()
        self.q_cmd = q0.copy()
        self.q_act = q0.copy()
        self.external_force_N = np.zeros(3)  # on the tool, base frame (set by the cut physics)
        super().__init__(
            start_pose=tuple(self.robot.tool_pose_in_base(q0)),
            kinematic_error=(0.0,) * 6,
            T_base_tracker=T_base_tracker,
            T_tool_probe=T_tool_probe,
            servo=servo,
        )
        self._q_pipe: deque[Vec] = deque([q0.copy()] * (self.servo.dead_cycles + 1))
        self._update_outputs()

    def set_arm(self, arm: ArmTruth) -> None:
        """The arm's physics (a drawn cell's, sim/cells.toml [robot]): its own joint stiffness,
        not the controller's model's, and the play each joint settles into under a torque."""
        self.arm = arm
        self._physical = RobotModel(
            tool_pose=self.robot.tool_pose, joint_stiffness_Nm_per_rad=arm.joint_stiffness_nm_per_rad
        )

    def load(self, force_N: Vec) -> None:
        """A force on the tool (N, base frame) from now, standing still: the true pose under it."""
        self.external_force_N = np.asarray(force_N, float).copy()
        self._update_outputs()

    def reset_robot(self, pose: Vec | None = None) -> None:
        super().reset_robot(pose)
        self.q_start = self.q_act.copy()
        self.q_cmd = self.q_act.copy()
        self._q_pipe = deque([self.q_act.copy()] * (self.servo.dead_cycles + 1))
        self.start_pose = self.robot.tool_pose_in_base(self.q_act)

    def ptp(self, pose: Vec | tuple[float, ...]) -> None:
        """The robot program moved the robot with RSI off (a PTP): it stands on ``pose``, in the
        configuration connected to where it was (the controller's nominal inverse kinematics)."""
        q = self.robot.inverse_kinematics(np.asarray(pose, float), self.q_act)
        self.q_act = q.copy()
        self.reset_robot(self.robot.tool_pose_in_base(q))
        self._update_outputs()

    def robot_step(self, dt_s: float, correction_total: Vec, joint: bool = False) -> None:
        if joint:
            self.q_cmd = self.q_start + correction_total
        else:
            # The real controller's inverse kinematics is exact: Newton steps until the commanded
            # pose is the target to 1e-6 mm/deg, and none once it is (a held target stays put
            # bit for bit; one step per cycle would keep creeping by its residual).
            target = self.start_pose + correction_total
            for _ in range(_IK_MAX_STEPS):
                d = target - self.robot.tool_pose_in_base(self.q_cmd)
                for i in (3, 4, 5):
                    d[i] = wrap_deg(float(d[i]))
                if np.max(np.abs(d)) < _IK_TOL:
                    break
                self.q_cmd = self.q_cmd + self.robot.cartesian_to_joint_correction(self.q_cmd, d)
        self._q_pipe.append(self.q_cmd.copy())
        delayed = self._q_pipe.popleft()
        alpha = 1.0 - math.exp(-dt_s / self.servo.tau_s)
        self.q_act = self.q_act + alpha * (delayed - self.q_act)
        self._update_outputs()

    def _update_outputs(self) -> None:
        self.commanded = self.robot.tool_pose_in_base(self.q_cmd)
        self.actual = self.robot.tool_pose_in_base(self.q_act)
        q_loaded = self.q_act
        if np.any(self.external_force_N):
            wrench = np.concatenate([self.external_force_N, np.zeros(3)])
            dq_deg = self._physical.joint_deflection_deg(self.q_act, wrench)
            q_loaded = self.q_act + dq_deg
            if self.arm.hysteresis_deg:
                # Each joint settles on the side of its play that its torque pushes it to
                # (smoothly: a torque of HYSTERESIS_TORQUE_NM takes most of it up).
                tau_nm = dq_deg * DEG * np.asarray(self.arm.joint_stiffness_nm_per_rad)
                q_loaded = q_loaded + self.arm.hysteresis_deg * np.tanh(tau_nm / HYSTERESIS_TORQUE_NM)
        true = matrix_to_pose(self.errors.true_matrix(q_loaded, "tool"))
        for i in (3, 4, 5):  # keep the angles on the same branch as the nominal ones
            true[i] = self.actual[i] + wrap_deg(float(true[i] - self.actual[i]))
        self._true = true + self.deflection

    def kinematic_error(self) -> Vec:
        e: Vec = self._true - self.actual
        return e

    def arm_compliance_mm_per_N(self) -> Vec:
        """(3, 3) the arm's own translational compliance where it stands (its drawn stiffness)."""
        return np.asarray(self._physical.cartesian_compliance_mm_per_N(self.q_act), float)
