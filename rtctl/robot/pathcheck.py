"""Check a tool path against the robot model before it runs.

Every point is solved by inverse kinematics seeded with the previous point's solution (the robot
moves continuously, so the configuration it will actually use is the one connected to the seed),
then checked, in this order:

1. **reachable** – IK converges to the pose within its tolerance;
2. **joint limits** – every joint at least ``limit_margin_deg`` inside its software limit;
3. **singularity** – the smallest singular value σ_min of the 6×6 tool Jacobian (linear rows in
   m/rad, angular rows in rad/rad) is at least ``sigma_min_limit``.  For the KR500-class model
   σ_min ≈ 0.04 at A5 = 5° (the wrist singularity is A5 = 0), ≈ 0.24 at A5 = 30°;
4. **continuity** – no joint moves more than ``max_joint_step_deg`` between consecutive points
   (a larger jump means IK switched configuration, e.g. a wrist flip).

The first failing point raises :class:`PathPointError` (a :class:`RobotModelError`) naming the
point index, what failed, the measure and the threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rtctl.errors import RobotModelError
from rtctl.robot.model import FrameName, RobotModel

Vec = NDArray[np.float64]


class PathPointError(RobotModelError):
    """A path point fails a check; ``index`` is 0-based, ``kind`` one of the check names."""

    def __init__(self, message: str, *, index: int, kind: str, value: float, limit: float) -> None:
        self.index = index
        self.detail = message  # what failed, without the point's index
        self.kind = kind
        self.value = value
        self.limit = limit
        super().__init__(f"path point {index}: {message}")


@dataclass(frozen=True)
class PathReport:
    """Result of a passed check: per-point joint solution and margins."""

    q_deg: Vec  # (N, 6) joint angles, deg
    sigma_min: Vec  # (N,) smallest Jacobian singular value
    limit_margin_deg: Vec  # (N,) smallest distance of any joint to its limit, deg
    max_joint_step_deg: float  # largest joint change between consecutive points, deg

    @property
    def worst_sigma_index(self) -> int:
        """Index of the point closest to a singularity."""
        return int(np.argmin(self.sigma_min))


def check_path(
    robot: RobotModel,
    points_mm_deg: ArrayLike,
    q_seed_deg: ArrayLike,
    *,
    frame: FrameName = "tool",
    limit_margin_deg: float = 1.0,
    sigma_min_limit: float = 0.03,
    max_joint_step_deg: float = 30.0,
) -> PathReport:
    """Solve and check every point (N×6: x, y, z mm, a, b, c deg); raise on the first bad one."""
    pts = np.asarray(points_mm_deg, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 6 or pts.shape[0] == 0:
        raise RobotModelError(f"path points must be an (N, 6) array with N ≥ 1, got shape {pts.shape}")
    n = pts.shape[0]
    q_all = np.empty((n, 6))
    sig = np.empty(n)
    margin = np.empty(n)
    max_step = 0.0
    q_prev = np.asarray(q_seed_deg, dtype=float)
    for i in range(n):
        if not np.all(np.isfinite(pts[i])):
            raise PathPointError(
                f"not a finite pose: {pts[i].tolist()}",
                index=i,
                kind="invalid",
                value=float("nan"),
                limit=float("nan"),
            )
        try:
            q = robot.inverse_kinematics(pts[i], q_prev, frame=frame)
        except RobotModelError as exc:
            raise PathPointError(
                f"unreachable ({exc})", index=i, kind="unreachable", value=float("nan"), limit=float("nan")
            ) from exc
        below = q - robot.lower_deg
        above = robot.upper_deg - q
        m = np.minimum(below, above)
        j = int(np.argmin(m))
        if m[j] < limit_margin_deg:
            raise PathPointError(
                f"joint A{j + 1} at {q[j]:.2f} deg is {m[j]:.2f} deg from its limit "
                f"[{robot.lower_deg[j]:.1f}, {robot.upper_deg[j]:.1f}] "
                f"(margin required {limit_margin_deg} deg)",
                index=i,
                kind="joint_limit",
                value=float(m[j]),
                limit=limit_margin_deg,
            )
        s = robot.sigma_min(q, frame)
        if s < sigma_min_limit:
            raise PathPointError(
                f"too close to a singularity: Jacobian sigma_min {s:.4f} < {sigma_min_limit} "
                f"(A5 = {q[4]:.2f} deg)",
                index=i,
                kind="singularity",
                value=s,
                limit=sigma_min_limit,
            )
        if i > 0:
            step = float(np.max(np.abs(q - q_prev)))
            if step > max_joint_step_deg:
                k = int(np.argmax(np.abs(q - q_prev)))
                raise PathPointError(
                    f"joint A{k + 1} jumps {step:.1f} deg from the previous point "
                    f"(limit {max_joint_step_deg} deg): configuration change",
                    index=i,
                    kind="joint_jump",
                    value=step,
                    limit=max_joint_step_deg,
                )
            max_step = max(max_step, step)
        q_all[i], sig[i], margin[i] = q, s, m[j]
        q_prev = q
    return PathReport(q_deg=q_all, sigma_min=sig, limit_margin_deg=margin, max_joint_step_deg=max_step)
