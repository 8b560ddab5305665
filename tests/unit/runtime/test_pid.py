"""PID form, step response, anti-windup and clamps."""

from __future__ import annotations

import pytest

from rtctl.runtime.pid import AxisPid


def simulate(pid: AxisPid, target: float, cycles: int, delay_cycles: int = 3) -> list[float]:
    """Robot accumulates each increment (RSI relative); the measurement lags by delay_cycles."""
    commanded = [0.0] * (delay_cycles + 1)
    for _ in range(cycles):
        measured = commanded[-1 - delay_cycles]
        commanded.append(commanded[-1] + pid.step(target - measured))
    return commanded[delay_cycles + 1 :]


def test_thesis_gains_settle_a_1mm_step_within_a_second_without_steady_error() -> None:
    pid = AxisPid(kp=0.05, ki=0.3, kd=0.0, dt_s=0.004, output_limit=0.1, integral_limit=2.0)
    pos = simulate(pid, 1.0, 1000)
    settled = next(k for k in range(len(pos)) if all(abs(1.0 - p) < 0.01 for p in pos[k:]))
    assert settled * 0.004 < 1.0  # about 0.77 s with 3 cycles of delay
    assert abs(pos[-1] - 1.0) < 1e-4
    assert max(pos) < 1.3  # Ki overshoots a little; bounded


def test_pure_p_increment_form_removes_kp_of_the_error_per_cycle() -> None:
    pid = AxisPid(kp=0.05, ki=0.0, kd=0.0, dt_s=0.004, output_limit=1.0, integral_limit=1.0)
    assert pid.step(2.0) == pytest.approx(0.1)


def test_output_is_clamped_per_cycle() -> None:
    pid = AxisPid(kp=0.5, ki=0.0, kd=0.0, dt_s=0.004, output_limit=0.05, integral_limit=1.0)
    assert pid.step(10.0) == pytest.approx(0.05)
    assert pid.step(-10.0) == pytest.approx(-0.05)
    assert pid.saturated


def test_integral_does_not_wind_up_while_saturated() -> None:
    pid = AxisPid(kp=0.05, ki=0.3, kd=0.0, dt_s=0.004, output_limit=0.001, integral_limit=100.0)
    for _ in range(5000):  # 20 s pinned at the limit by a huge error
        pid.step(10.0)
    assert abs(pid.integral) < 0.01  # conditional integration kept it from growing


def test_integral_limit_caps_the_integrator() -> None:
    pid = AxisPid(kp=0.0, ki=1.0, kd=0.0, dt_s=0.004, output_limit=100.0, integral_limit=0.5)
    for _ in range(10000):
        pid.step(1.0)
    assert pid.integral == pytest.approx(0.5)


def test_derivative_term_uses_the_error_change_per_second() -> None:
    pid = AxisPid(kp=0.0, ki=0.0, kd=0.01, dt_s=0.004, output_limit=100.0, integral_limit=1.0)
    pid.step(0.0)
    assert pid.step(0.004) == pytest.approx(0.01)  # 1 mm/s × 0.01
