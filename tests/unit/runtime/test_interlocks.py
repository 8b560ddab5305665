"""SpindleInterlock decisions and the retract plan (pure logic)."""

from __future__ import annotations

import math

import pytest

from rtctl.drivers.spindle import SpindleState
from rtctl.errors import ConfigError
from rtctl.runtime.interlocks import InterlockConfig, RetractPlan, SpindleInterlock


def st(t: float, speed: float, sp: float = 10000.0, running: bool = True, fault: int = 0) -> SpindleState:
    return SpindleState(sp, speed, running, bool(fault), fault, t)


def test_start_needs_at_speed_for_settle_time() -> None:
    il = SpindleInterlock(tolerance_frac=0.02, settle_s=1.0)
    assert il.may_start(None, 0.0) == (False, "no spindle state yet")
    ok, why = il.may_start(st(0.0, 5000.0), 0.01)
    assert not ok and "5000 rpm" in why
    for i in range(10):  # at speed from t=1.0, polled every 50 ms
        il.observe(st(1.0 + 0.05 * i, 9900.0))
    ok, why = il.may_start(st(1.5, 9900.0), 1.5)
    assert not ok and "settle" in why
    for i in range(11, 22):
        il.observe(st(1.0 + 0.05 * i, 10100.0))
    ok, why = il.may_start(st(2.1, 10000.0), 2.1)
    assert ok, why


def test_a_dip_or_a_gap_restarts_the_settle_time() -> None:
    il = SpindleInterlock(0.02, 1.0, max_age_s=0.5)
    il.observe(st(0.0, 10000.0))
    il.observe(st(0.5, 9000.0))  # dip
    for i in range(6, 15):
        il.observe(st(0.1 * i, 10000.0))
    assert not il.may_start(st(1.5, 10000.0), 1.5)[0]  # 0.9 s since the dip
    assert il.may_start(st(1.6, 10000.0), 1.6)[0]
    il.observe(st(3.0, 10000.0))  # 1.4 s without a state: unknown what happened in between
    assert not il.may_start(st(3.1, 10000.0), 3.1)[0]


def test_start_refused_on_fault_stopped_or_stale_state() -> None:
    il = SpindleInterlock(0.02, 0.0)
    assert "fault (code 0x2310)" in il.may_start(st(0.0, 10000.0, fault=0x2310), 0.0)[1]
    assert il.may_start(st(0.0, 0.0, running=False), 0.0) == (False, "spindle not running")
    ok, why = il.may_start(st(0.0, 10000.0), 2.0)
    assert not ok and "stale" in why
    assert il.may_start(st(2.0, 10000.0), 2.0)[0]


def test_must_hold_on_fault_drop_stop_and_silence_but_not_on_small_load_sag() -> None:
    il = SpindleInterlock(0.02, 0.5, hold_drop_frac=0.05)
    assert il.must_hold(st(0.0, 10000.0), 0.0) is None
    assert il.must_hold(st(0.05, 9600.0), 0.05) is None  # 4 % sag under load: keep cutting
    assert "dropped to 9400 rpm" in (il.must_hold(st(0.1, 9400.0), 0.1) or "")
    assert "fault" in (il.must_hold(st(0.15, 10000.0, fault=3), 0.15) or "")
    assert il.must_hold(st(0.2, 10000.0, running=False), 0.2) == "spindle not running"
    assert "stale" in (il.must_hold(st(0.2, 10000.0), 1.0) or "")
    assert il.must_hold(None, 1.0) == "no spindle state yet"


def test_retract_plan_moves_along_normal_by_distance_at_speed() -> None:
    plan = RetractPlan((3.0, 4.0, 0.0), distance_mm=2.0, speed_mm_s=2.0)
    steps = list(plan.increments_mm(cycle_s=0.004))
    assert len(steps) == 250  # 1 s at 2 mm/s in 4 ms cycles
    total = [sum(s[i] for s in steps) for i in range(3)]
    assert total == pytest.approx([1.2, 1.6, 0.0])
    assert max(math.hypot(*s) for s in steps) == pytest.approx(0.008)  # 2 mm/s × 4 ms, never faster
    with pytest.raises(ValueError):
        RetractPlan((0.0, 0.0, 0.0), 1.0, 1.0)


def test_interlock_config_validation() -> None:
    assert isinstance(InterlockConfig().interlock(), SpindleInterlock)
    with pytest.raises(ConfigError, match=r"interlock\.retract_mm: must be in \(0, 4\] \(got 6\.0\)"):
        InterlockConfig(retract_mm=6.0).interlock()
    with pytest.raises(
        ConfigError, match=r"interlock\.hold_drop_frac: must be in \[interlock\.tolerance_frac = 0\.1,"
    ):
        InterlockConfig(tolerance_frac=0.1, hold_drop_frac=0.05).interlock()
