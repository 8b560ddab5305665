"""Spindle drive over Modbus TCP (pymodbus asyncio client).

The register map is ours (docs/spindle-modbus.md) and every address and bit is a config field, so a
real VFD's map is configured, not coded.  One named task polls the drive every ``poll_period_s`` and
publishes a :class:`SpindleState`; commands share the same client (pymodbus serialises requests with
its own lock).  The link reconnects with backoff (drivers/link.py); ``connected`` is False while it is
down and the last state keeps its old ``t_mono_s``, so consumers see its age grow (the interlock holds
on a stale state).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pymodbus.client import AsyncModbusTcpClient
from pymodbus.exceptions import ModbusException

from rtctl.configcheck import InRange, Require, Rule, backoff, port, positive, validated
from rtctl.drivers.link import Backoff
from rtctl.drivers.spindle import Spindle, SpindleState
from rtctl.errors import SpindleError

DEFAULT_PORT = 5020  # not 502: an unprivileged sim must be able to bind it, and both sides agree


@dataclass(frozen=True, slots=True)
class SpindleConfig:
    """``[spindle]``: link and register map of a Modbus TCP spindle drive.

    Addresses are 0-based protocol addresses (a manual's "40002" / "register 2" is address 1).
    Speeds travel as unsigned 16-bit counts; ``rpm_per_count`` converts (1.0 for our map; e.g. a drive
    that takes 0.01 Hz on a 2-pole-pair motor has 0.3 rpm/count).
    """

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    device_id: int = 1
    timeout_s: float = 0.5  # connect and per-request
    poll_period_s: float = 0.05
    reconnect_min_s: float = 0.1
    reconnect_max_s: float = 5.0
    max_rpm: float = 24000.0  # commands above are refused (spindle and tool rating)
    rpm_per_count: float = 1.0
    # holding registers (read/write)
    hr_command: int = 0
    hr_setpoint: int = 1
    # input registers (read only)
    ir_status: int = 0
    ir_speed: int = 1
    ir_fault_code: int = 2
    # bit numbers in the command word
    cmd_run_bit: int = 0
    cmd_reset_bit: int = 1
    # bit numbers in the status word
    st_running_bit: int = 0
    st_at_speed_bit: int = 1
    st_fault_bit: int = 2

    def check(self) -> list[Rule]:
        """The section's rules (rtctl/configcheck.py); the daemon checks them at start."""
        registers = ("hr_command", "hr_setpoint", "ir_status", "ir_speed", "ir_fault_code")
        bits = ("cmd_run_bit", "cmd_reset_bit", "st_running_bit", "st_at_speed_bit", "st_fault_bit")
        inputs = (self.ir_status, self.ir_speed, self.ir_fault_code)
        fits = self.rpm_per_count > 0 and self.max_rpm / self.rpm_per_count <= 0xFFFF
        return [
            port("port"),
            *positive("timeout_s", "poll_period_s", "max_rpm", "rpm_per_count"),
            *backoff(self.reconnect_min_s),
            InRange("device_id", 0, 247),
            *(InRange(k, 0, 0xFFFF) for k in registers),
            *(InRange(k, 0, 15) for k in bits),
            Require(
                "hr_setpoint",
                self.hr_command != self.hr_setpoint,
                "must differ from {sec}hr_command",
                self.hr_setpoint,
            ),
            Require(
                "ir_status",
                len(set(inputs)) == 3,
                "must differ from {sec}ir_speed and {sec}ir_fault_code, and they from each other",
                inputs,
            ),
            Require("max_rpm", fits, "does not fit a 16-bit register at {sec}rpm_per_count", self.max_rpm),
        ]

    def validate(self) -> None:
        """ConfigError naming the key unless every rule holds (a spindle driver built on its own)."""
        validated(self, prefix="spindle.modbus")


def contiguous_runs(addresses: Iterable[int]) -> list[tuple[int, int]]:
    """(start, count) per run of consecutive addresses: one request per run, never across gaps.

    >>> contiguous_runs([2, 0, 1, 7])
    [(0, 3), (7, 1)]
    """
    runs: list[tuple[int, int]] = []
    for a in sorted(set(addresses)):
        if runs and runs[-1][0] + runs[-1][1] == a:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1)
        else:
            runs.append((a, 1))
    return runs


class ModbusSpindle(Spindle):
    """:class:`Spindle` backend for a VFD on Modbus TCP."""

    link_errors = (SpindleError, ModbusException, OSError, TimeoutError)

    def __init__(self, config: SpindleConfig) -> None:
        config.validate()
        self.config = config
        super().__init__(
            f"spindle {config.host}:{config.port} device {config.device_id}",
            Backoff(config.reconnect_min_s, config.reconnect_max_s),
        )
        self.status_word = 0  # raw, for status displays (the drive's own at-speed bit lives here)
        self._client: AsyncModbusTcpClient | None = None

    @property
    def drive_at_speed(self) -> bool:
        """The drive's own at-speed bit from the last poll."""
        return bool(self.status_word >> self.config.st_at_speed_bit & 1)

    # -- commands -------------------------------------------------------------------------------
    async def set_speed(self, rpm: float) -> None:
        c = self.config
        if not 0.0 <= rpm <= c.max_rpm:
            raise SpindleError(f"spindle speed {rpm} rpm outside 0..{c.max_rpm} (spindle.max_rpm)")
        if rpm == 0.0:
            await self.stop()
            return
        # setpoint first so the drive never runs at a stale setpoint, then RUN
        await self._write(c.hr_setpoint, round(rpm / c.rpm_per_count))
        await self._write(c.hr_command, 1 << c.cmd_run_bit)

    async def stop(self) -> None:
        await self._write(self.config.hr_command, 0)

    async def reset_fault(self) -> None:
        # A pulse with RUN clear: edge-triggered drives see the rising edge, and a drive that would
        # restart on reset with RUN still set cannot surprise anyone.
        await self._write(self.config.hr_command, 1 << self.config.cmd_reset_bit)
        await self._write(self.config.hr_command, 0)

    async def _write(self, address: int, value: int) -> None:
        client = self._client
        if client is None or not self.connected:
            raise SpindleError(f"spindle {self.config.host}:{self.config.port} not connected")
        try:
            rr = await client.write_register(address, value, device_id=self.config.device_id)
        except (TimeoutError, ModbusException, OSError) as exc:
            raise SpindleError(f"spindle write of register {address} failed: {exc}") from exc
        if rr.isError():
            raise SpindleError(f"spindle refused write of register {address}: {rr}")

    # -- the session ----------------------------------------------------------------------------
    async def _session(self) -> None:
        c = self.config
        client = AsyncModbusTcpClient(
            c.host, port=c.port, name="spindle", timeout=c.timeout_s, retries=0, reconnect_delay=0
        )
        try:
            if not await client.connect():
                raise SpindleError(f"cannot connect to {c.host}:{c.port}")
            self._client = client
            await self._poll(client)  # returns only by raising
        finally:
            self._client = None
            client.close()

    async def _poll(self, client: AsyncModbusTcpClient) -> None:
        c = self.config
        ir_runs = contiguous_runs((c.ir_status, c.ir_speed, c.ir_fault_code))
        hr_runs = contiguous_runs((c.hr_setpoint,))
        next_s = time.monotonic()
        while True:
            ir = await self._read(client.read_input_registers, ir_runs)
            hr = await self._read(client.read_holding_registers, hr_runs)
            status = ir[c.ir_status]
            self.status_word = status
            self._state = SpindleState(
                setpoint_rpm=hr[c.hr_setpoint] * c.rpm_per_count,
                speed_rpm=ir[c.ir_speed] * c.rpm_per_count,
                running=bool(status >> c.st_running_bit & 1),
                fault=bool(status >> c.st_fault_bit & 1),
                fault_code=ir[c.ir_fault_code],
                t_mono_s=time.monotonic(),
            )
            self._up()  # after the first read: a port that accepts but does not answer is not up
            # absolute deadlines: the period does not drift by the request time
            next_s += c.poll_period_s
            now = time.monotonic()
            if next_s < now:
                next_s = now
            await asyncio.sleep(next_s - now)

    async def _read(self, fn: Callable[..., Awaitable[Any]], runs: list[tuple[int, int]]) -> dict[int, int]:
        out: dict[int, int] = {}
        for start, count in runs:
            rr = await fn(start, count=count, device_id=self.config.device_id)
            if rr.isError():
                raise SpindleError(f"spindle refused read of registers {start}..{start + count - 1}: {rr}")
            out.update(zip(range(start, start + count), rr.registers, strict=True))
        return out
