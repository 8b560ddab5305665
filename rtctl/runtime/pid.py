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

>>> pid = AxisPid(kp=0.05, ki=0.3, kd=0.0, dt_s=0.004, output_limit=1.0, integral_limit=1.0)
>>> round(pid.step(1.0), 6)   # 0.05·1 + 0.3·(1·0.004)
0.0512
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class AxisPid:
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
        d = 0.0 if self.prev_error is None else (error - self.prev_error) / self.dt_s
        self.prev_error = error
        integral = self.integral + error * self.dt_s
        integral = max(-self.integral_limit, min(self.integral_limit, integral))
        u = self.kp * error + self.ki * integral + self.kd * d
        lim = self.output_limit
        if u > lim or u < -lim:
            self.saturated = True
            u = lim if u > 0 else -lim
            # Conditional integration: don't wind up while the output is pinned in this direction.
            if (integral > self.integral) == (u > 0):
                integral = self.integral
        else:
            self.saturated = False
        self.integral = integral
        return u

    def reset(self) -> None:
        self.integral = 0.0
        self.prev_error = None
        self.saturated = False


class PosePid:
    """Six independent axis PIDs: x, y, z in mm and a, b, c in degrees."""

    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float,
        dt_s: float,
        step_limit_mm: float,
        step_limit_deg: float,
        integral_limit_mm_s: float,
        integral_limit_deg_s: float,
    ) -> None:
        self.axes = [
            AxisPid(
                kp,
                ki,
                kd,
                dt_s,
                step_limit_mm if i < 3 else step_limit_deg,
                integral_limit_mm_s if i < 3 else integral_limit_deg_s,
            )
            for i in range(6)
        ]

    def step(self, error: list[float]) -> list[float]:
        return [ax.step(e) for ax, e in zip(self.axes, error)]

    def reset(self) -> None:
        for ax in self.axes:
            ax.reset()

    def save(self) -> tuple[tuple[float, float | None, bool], ...]:
        """The integrators and last errors, for a prepared reply that may not be sent."""
        return tuple((ax.integral, ax.prev_error, ax.saturated) for ax in self.axes)

    def restore(self, saved: tuple[tuple[float, float | None, bool], ...]) -> None:
        for ax, (integral, prev, sat) in zip(self.axes, saved, strict=True):
            ax.integral, ax.prev_error, ax.saturated = integral, prev, sat
