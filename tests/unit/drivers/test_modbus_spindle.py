"""ModbusSpindle against the simulated drive over loopback (real pymodbus client and server)."""

from __future__ import annotations

import asyncio
import dataclasses
import time
from collections.abc import Callable
from typing import Any

import pytest

from rtctl.drivers.modbus_spindle import ModbusSpindle, SpindleConfig, contiguous_runs
from rtctl.errors import ConfigError, SpindleError
from rtctl.sim.spindle import SpindleServer, SpindleSimConfig


async def wait_for(pred: Callable[[], bool], timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        await asyncio.sleep(0.01)


def fast(port: int, **kw: Any) -> SpindleConfig:
    """A config that polls and reconnects quickly, so the tests stay short."""
    base = SpindleConfig(port=port, poll_period_s=0.02, reconnect_min_s=0.05, reconnect_max_s=0.2)
    return dataclasses.replace(base, **kw)


async def test_speed_ramps_at_configured_rate_and_reports_at_speed() -> None:
    # The drive's clock is stepped by the test, so the ramp is checked exactly, whatever the
    # machine's speed: 10000 rpm/s for 0.1 s is 1000 rpm, poll after poll.
    now_s = 0.0
    async with (
        SpindleServer(SpindleSimConfig(port=0, ramp_rpm_s=10000.0), clock=lambda: now_s) as drive,
        ModbusSpindle(fast(drive.port)) as spindle,
    ):
        await wait_for(lambda: spindle.connected)
        await spindle.set_speed(6000.0)
        seen = []
        for step in range(1, 8):
            now_s = 0.1 * step
            want = min(1000.0 * step, 6000.0)
            await wait_for(lambda w=want: (s := spindle.state()) is not None and s.speed_rpm == w)
            s = spindle.state()
            assert s is not None and s.running and s.setpoint_rpm == 6000.0
            seen.append((s.speed_rpm, s.at_speed(0.02), spindle.drive_at_speed))
        # Below the setpoint neither the driver nor the drive says "at speed"; at it, both do.
        assert all(not ours and not drives for rpm, ours, drives in seen if rpm < 5800.0), seen
        await wait_for(lambda: spindle.drive_at_speed)
        last = spindle.state()
        assert last is not None and last.speed_rpm == 6000.0 and last.at_speed(0.02)


async def test_fault_shows_and_reset_clears_without_restarting() -> None:
    async with (
        SpindleServer(SpindleSimConfig(port=0, ramp_rpm_s=50000.0)) as drive,
        ModbusSpindle(fast(drive.port)) as spindle,
    ):
        await wait_for(lambda: spindle.connected)
        await spindle.set_speed(3000.0)
        await wait_for(lambda: (s := spindle.state()) is not None and s.at_speed(0.02))
        drive.inject_fault(0x2310)
        await wait_for(lambda: (s := spindle.state()) is not None and s.fault)
        s = spindle.state()
        assert s is not None and s.fault_code == 0x2310 and not s.running
        await spindle.set_speed(3000.0)  # RUN while tripped is ignored by the drive
        await asyncio.sleep(0.1)
        s = spindle.state()
        assert s is not None and s.fault and not s.running
        await spindle.reset_fault()
        await wait_for(lambda: (s := spindle.state()) is not None and not s.fault)
        await asyncio.sleep(0.1)
        s = spindle.state()
        assert s is not None and s.fault_code == 0 and not s.running, "reset must not restart the spindle"
        await spindle.set_speed(3000.0)
        await wait_for(lambda: (s := spindle.state()) is not None and s.running)


async def test_server_down_shows_disconnected_and_reconnects() -> None:
    drive_cfg = SpindleSimConfig(port=0)
    async with SpindleServer(drive_cfg) as drive:
        port = drive.port
        spindle = ModbusSpindle(fast(port))
        async with spindle:
            await wait_for(lambda: spindle.connected)
            await drive.__aexit__(None, None, None)  # the drive goes away mid-run
            await wait_for(lambda: not spindle.connected, timeout_s=2.0)
            with pytest.raises(SpindleError, match="not connected"):
                await spindle.set_speed(1000.0)
            last = spindle.state()
            await asyncio.sleep(0.2)
            assert spindle.state() is last  # no fresh data while down: its age grows
            async with SpindleServer(SpindleSimConfig(port=port)):
                await wait_for(lambda: spindle.connected, timeout_s=3.0)
                assert spindle.link_status() | {"last_error": None} == {
                    "connected": True,
                    "reconnects": 1,
                    "outages": 1,  # one, however many attempts failed while the drive was away
                    "last_error": None,
                }
                assert spindle.link.last_error is not None
                await spindle.set_speed(1000.0)


async def test_poll_period_is_honoured() -> None:
    async with SpindleServer(SpindleSimConfig(port=0)) as drive:
        async with ModbusSpindle(SpindleConfig(port=drive.port, poll_period_s=0.05)) as spindle:
            await wait_for(lambda: spindle.connected)
            n0 = drive.requests
            await asyncio.sleep(1.0)
            polls = (drive.requests - n0) / 2  # one input + one holding read per poll
        assert 16 <= polls <= 21


async def test_custom_register_map_and_device_id() -> None:
    regs = SpindleConfig(hr_command=100, hr_setpoint=102, ir_status=200, ir_speed=201, ir_fault_code=210)
    async with SpindleServer(SpindleSimConfig(port=0, device_id=7, ramp_rpm_s=1e6), regs) as drive:
        cfg = fast(
            drive.port,
            device_id=7,
            hr_command=100,
            hr_setpoint=102,
            ir_status=200,
            ir_speed=201,
            ir_fault_code=210,
        )
        async with ModbusSpindle(cfg) as spindle:
            await wait_for(lambda: spindle.connected)
            await spindle.set_speed(1234.0)
            await wait_for(lambda: (s := spindle.state()) is not None and s.speed_rpm == 1234.0)
        wrong = fast(
            drive.port,
            device_id=3,
            hr_command=100,
            hr_setpoint=102,
            ir_status=200,
            ir_speed=201,
            ir_fault_code=210,
        )
        async with ModbusSpindle(wrong) as spindle:
            await asyncio.sleep(0.5)
            assert not spindle.connected and spindle.state() is None


async def test_refuses_out_of_range_speed() -> None:
    async with SpindleServer(SpindleSimConfig(port=0)) as drive, ModbusSpindle(fast(drive.port)) as spindle:
        await wait_for(lambda: spindle.connected)
        with pytest.raises(SpindleError, match="max_rpm"):
            await spindle.set_speed(30000.0)
        with pytest.raises(SpindleError):
            await spindle.set_speed(-1.0)
        assert drive.setpoint_counts == 0


def test_config_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match=r"spindle\.modbus\.poll_period_s: must be > 0 \(got 0\.0\)"):
        ModbusSpindle(SpindleConfig(poll_period_s=0.0))
    with pytest.raises(ConfigError, match=r"spindle\.modbus\.hr_setpoint: must differ from .*\.hr_command"):
        SpindleConfig(hr_command=5, hr_setpoint=5).validate()
    with pytest.raises(ConfigError, match="max_rpm"):
        SpindleConfig(max_rpm=100000.0).validate()


def test_contiguous_runs() -> None:
    assert contiguous_runs([201, 200, 210]) == [(200, 2), (210, 1)]
