"""Per-axis PID in velocity (incremental) form, as the thesis's cell ran it over RSI.

Form and units (chosen deliberately, see docs/control.md)::

    e_k        = setpoint − measured                       [mm | deg]
    I_k        = clamp(I_{k−1} + e_k·dt, ±integral_limit)   [mm·s | deg·s]
    u_k        = Kp·e_k + Ki·I_k + Kd·(e_k − e_{k−1})/dt     [mm | deg] per cycle
    u_k        = clamp(u_k, ±output_limit)

``u_k`` is an *increment* of the correction for this cycle (what RSI ``#RELATIVE`` mode adds to
the accumulated correction; in ``#ABSOLUTE`` mode the daemon sums it and sends the total).  So
Kp is per cycle: Kp = 0.05 removes 5 % of the error every cycle, and with the robot's lag the
error of a 1 mm step falls below 0.01 mm in about 0.6 s at 4 ms.  Ki is in 1/(s·cycle), Kd in
s/cycle.  Anti-windup: the integral is clamped, and it is not integrated in a cycle whose output
saturated in the direction of the error (conditional integration).

The controller's six axes are a value (:class:`PidState`) stepped by a pure function
(:func:`pose_pid_step`): a reply computed and then not sent leaves nothing behind.

>>> gains = PoseGains(0.05, 0.3, 0.0, 0.004, 1.0, 1.0, 1.0, 1.0)
>>> state, u = pose_pid_step(gains, PID_ZERO, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
>>> round(u[0], 6), state.integral[0]   # 0.05·1 + 0.3·(1·0.004)
(0.0512, 0.004)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple


def axis_step(
    kp: float,
    ki: float,
    kd: float,
    dt_s: float,
    output_limit: float,
    integral_limit: float,
    integral: float,
    prev_error: float | None,
    error: float,
) -> tuple[float, float, bool]:
    """One axis, one cycle: (increment, new integral, saturated) for ``error`` (setpoint − measured).

    >>> axis_step(0.5, 0.0, 0.0, 0.004, 0.05, 1.0, 0.0, None, 10.0)   # clamped to the limit
    (0.05, 0.0, True)
    """
    d = 0.0 if prev_error is None else (error - prev_error) / dt_s
    new_i = integral + error * dt_s
    new_i = max(-integral_limit, min(integral_limit, new_i))
    u = kp * error + ki * new_i + kd * d
    if u > output_limit or u < -output_limit:
        u = output_limit if u > 0 else -output_limit
        # Conditional integration: don't wind up while the output is pinned in this direction.
        if (new_i > integral) == (u > 0):
            new_i = integral
        return u, new_i, True
    return u, new_i, False


@dataclass
class AxisPid:
    """One axis with its state kept here (docs/control_step.py's step response, the tests)."""

    kp: float
    ki: float
    kd: float
    dt_s: float
    output_limit: float  # |u| per cycle, mm or deg
    integral_limit: float  # |I|, mm·s or deg·s
    integral: float = 0.0
    prev_error: float | None = None
    saturated: bool = False

    def step(self, error: float) -> float:
        """One cycle: the increment to apply for ``error`` (setpoint − measured)."""
        u, self.integral, self.saturated = axis_step(
            self.kp,
            self.ki,
            self.kd,
            self.dt_s,
            self.output_limit,
            self.integral_limit,
            self.integral,
            self.prev_error,
            error,
        )
        self.prev_error = error
        return u


class PoseGains(NamedTuple):
    """The six axes' gains and limits: x, y, z in mm and a, b, c in degrees."""

    kp: float
    ki: float
    kd: float
    dt_s: float
    step_limit_mm: float
    step_limit_deg: float
    integral_limit_mm_s: float
    integral_limit_deg_s: float


class PidState(NamedTuple):
    """The six integrators (mm·s, deg·s) and last errors (None: no error seen since a reset)."""

    integral: tuple[float, ...]
    prev_error: tuple[float, ...] | None


PID_ZERO = PidState((0.0,) * 6, None)  # after a reset: the integrators empty, no last error


def pose_pid_step(g: PoseGains, s: PidState, error: list[float]) -> tuple[PidState, list[float]]:
    """Six independent axis PIDs, one cycle: the new state and the six increments."""
    prev = s.prev_error
    us: list[float] = []
    integrals: list[float] = []
    for k in range(6):
        lin = k < 3
        u, i, _ = axis_step(
            g.kp,
            g.ki,
            g.kd,
            g.dt_s,
            g.step_limit_mm if lin else g.step_limit_deg,
            g.integral_limit_mm_s if lin else g.integral_limit_deg_s,
            s.integral[k],
            None if prev is None else prev[k],
            error[k],
        )
        us.append(u)
        integrals.append(i)
    return PidState(tuple(integrals), tuple(error)), us
