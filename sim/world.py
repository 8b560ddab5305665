"""The simulated world the emulators share: where the robot thinks it is and where it really is.

Robot side (what the KRC4 knows)::

    commanded = start_pose + correction_total        (RSol)
    actual    = servo-lagged commanded                (RIst: the robot's own kinematics)

Physical side (what only the tracker sees)::

    true_tool = actual + kinematic_error(actual) + deflection     (base frame)

The kinematic error is the uncalibrated robot's error: by default a static ~1 mm offset, or a
pose-dependent field from the robot model.  The tracker sees the probe on the *true* tool, in its
own frame: ``T_tracker_probe = inv(T_base_tracker) · T_base_tool · T_tool_probe``.

Thread-safety: the KRC4 loop thread writes ``_true`` as one new array per cycle and readers take
that reference; CPython's GIL makes the swap atomic, so no lock is needed in the 4 ms path.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rtctl.geometry import invert, pose_to_matrix, rot_to_quat_wxyz

Vec = NDArray[np.float64]

# Default start pose (where the robot program calls RSI_ON): clear of the plate, before its entry
# edge and above the cut; tool axis −Z
# (C = 180° turns the tool Z axis, the spindle axis, onto −Z base; B stays far from ±90°, where
# A and C are not defined separately).
DEFAULT_START_POSE: tuple[float, ...] = (1470.0, -25.0, 830.0, 0.0, 0.0, 180.0)
# About 1 mm of position error plus a few hundredths of a degree: an uncalibrated KR500's order.
DEFAULT_KINEMATIC_ERROR: tuple[float, ...] = (0.62, -0.48, 0.55, 0.02, -0.015, 0.01)


@dataclass
class ServoModel:
    """Robot position loop: dead time + first-order lag from command to actual pose."""

    tau_s: float = 0.012
    dead_cycles: int = 2


class World:
    def __init__(
        self,
        start_pose: tuple[float, ...] = DEFAULT_START_POSE,
        kinematic_error: Callable[[Vec], Vec] | tuple[float, ...] = DEFAULT_KINEMATIC_ERROR,
        T_base_tracker: Vec | None = None,
        T_tool_probe: Vec | None = None,
        servo: ServoModel | None = None,
    ) -> None:
        self.start_pose = np.array(start_pose, dtype=float)
        if callable(kinematic_error):
            self._kin_err: Callable[[Vec], Vec] = kinematic_error
        else:
            fixed = np.array(kinematic_error, dtype=float)
            self._kin_err = lambda _pose: fixed
        self.T_tracker_base = invert(T_base_tracker if T_base_tracker is not None else np.eye(4))
        self.T_tool_probe = T_tool_probe if T_tool_probe is not None else np.eye(4)
        self.servo = servo or ServoModel()
        self.commanded = self.start_pose.copy()
        self.actual = self.start_pose.copy()
        self._pipeline: deque[Vec] = deque([self.start_pose.copy()] * (self.servo.dead_cycles + 1))
        self.deflection = np.zeros(6)  # robot deflection under load (set by the cut physics)
        self._true = self.actual + self._kin_err(self.actual)

    def reset_robot(self, pose: Vec | None = None) -> None:
        """RSI restarted: corrections are gone; the robot is where it is."""
        here = self.actual.copy() if pose is None else np.asarray(pose, float)
        self.start_pose = here.copy()
        self.commanded = here.copy()
        self._pipeline = deque([here.copy()] * (self.servo.dead_cycles + 1))

    def ptp(self, pose: Vec | tuple[float, ...]) -> None:
        """The robot program moved the robot with RSI off (a PTP): it stands on ``pose``."""
        self.reset_robot(np.asarray(pose, float))
        self.actual = self.start_pose.copy()
        self._true = self.actual + self._kin_err(self.actual) + self.deflection

    def robot_step(self, dt_s: float, correction_total: Vec, joint: bool = False) -> None:
        """Advance the robot one interpolation cycle under the accumulated correction."""
        if joint:
            raise ValueError("joint corrections need the robot model: run the cell with --robot-model")
        self.commanded = self.start_pose + correction_total
        self._pipeline.append(self.commanded.copy())
        delayed = self._pipeline.popleft()
        alpha = 1.0 - math.exp(-dt_s / self.servo.tau_s)
        self.actual = self.actual + alpha * (delayed - self.actual)
        self._true = self.actual + self._kin_err(self.actual) + self.deflection

    def true_tool_pose(self) -> Vec:
        return self._true

    def kinematic_error(self) -> Vec:
        return self._kin_err(self.actual)

    def probe_in_tracker(self, _t_s: float | None = None) -> tuple[Vec, Vec]:
        """(position mm, quaternion wxyz) of the probe in the tracker frame: the AT960's view."""
        T = self.T_tracker_base @ pose_to_matrix(self._true) @ self.T_tool_probe
        return T[:3, 3].copy(), rot_to_quat_wxyz(T[:3, :3])
