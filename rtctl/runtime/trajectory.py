"""Setpoint generation: a polyline of poses traversed at a speed with limited acceleration.

The daemon advances the trajectory by one cycle's ``dt`` per running cycle (not by wall time), so
a hold freezes the setpoint exactly where it was and a resume continues from there.

>>> import numpy as np
>>> tr = Trajectory(np.array([[0, 0, 0, 0, 0, 0], [10, 0, 0, 0, 0, 0]], float), 1.0, 10.0)
>>> round(tr.duration_s, 3)   # 10 mm at 1 mm/s, plus 0.1 s for the accel/decel ramps
10.1
>>> float(tr.pose_at(tr.duration_s)[0])
10.0
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


class Trajectory:
    """Trapezoidal speed profile along the arc length of a pose polyline (mm, deg)."""

    def __init__(self, poses_mm_deg: NDArray[np.float64], speed_mm_s: float, accel_mm_s2: float) -> None:
        if speed_mm_s <= 0 or accel_mm_s2 <= 0:
            raise ValueError("speed and acceleration must be positive")
        self.poses = np.array(poses_mm_deg, dtype=float)
        # Unwrap A, B, C so that 179° → −179° interpolates through 180°, not through 0°.
        self.poses[:, 3:] = np.degrees(np.unwrap(np.radians(self.poses[:, 3:]), axis=0))
        seg = np.linalg.norm(np.diff(self.poses[:, :3], axis=0), axis=1)
        self.s_knots = np.concatenate([[0.0], np.cumsum(seg)])
        self.length_mm = float(self.s_knots[-1])
        # Trapezoid (or triangle when the path is too short to reach full speed).
        t_acc = speed_mm_s / accel_mm_s2
        s_acc = 0.5 * accel_mm_s2 * t_acc**2
        if 2 * s_acc > self.length_mm:
            t_acc = math.sqrt(self.length_mm / accel_mm_s2)
            speed_mm_s = accel_mm_s2 * t_acc
            s_acc = 0.5 * self.length_mm
        self.v_mm_s = speed_mm_s
        self.a_mm_s2 = accel_mm_s2
        self.t_acc_s = t_acc
        self.s_acc_mm = s_acc
        self.t_cruise_s = (self.length_mm - 2 * s_acc) / speed_mm_s if speed_mm_s > 0 else 0.0
        self.duration_s = 2 * t_acc + self.t_cruise_s

    def s_at(self, t_s: float) -> float:
        """Arc length reached at time ``t_s`` after the start."""
        if t_s <= 0.0:
            return 0.0
        if t_s >= self.duration_s:
            return self.length_mm
        if t_s < self.t_acc_s:
            return 0.5 * self.a_mm_s2 * t_s * t_s
        if t_s < self.t_acc_s + self.t_cruise_s:
            return self.s_acc_mm + self.v_mm_s * (t_s - self.t_acc_s)
        tr = self.duration_s - t_s
        return self.length_mm - 0.5 * self.a_mm_s2 * tr * tr

    def pose_at(self, t_s: float) -> NDArray[np.float64]:
        """Interpolated pose at ``t_s`` (positions linear; ABC linear, fine for small changes)."""
        s = self.s_at(t_s)
        i = int(np.searchsorted(self.s_knots, s, side="right")) - 1
        i = min(max(i, 0), len(self.poses) - 2)
        s0, s1 = self.s_knots[i], self.s_knots[i + 1]
        f = 0.0 if s1 <= s0 else (s - s0) / (s1 - s0)
        out: NDArray[np.float64] = self.poses[i] + f * (self.poses[i + 1] - self.poses[i])
        return out
