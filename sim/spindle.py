"""Simulated VFD spindle drive: a pymodbus asyncio TCP server speaking our register map.

The physics is a linear ramp: the actual speed moves toward the effective target (the
setpoint while RUN is on and no fault is latched, else 0) at ``ramp_rpm_s``.  The model is advanced
lazily from ``time.monotonic()`` (or the clock given) on every request (and on
:attr:`SpindleServer.speed_rpm`), so the sim needs no background task and its answers do not depend
on a timer's jitter.

Command word semantics (docs/spindle-modbus.md): RUN is level-sensitive; RESET acts on its rising
edge and clears a latched fault.  A fault clears RUN in the command register (the drive drops the
run command, as real drives do on trip), and RUN written while a fault is latched is ignored, so a
reset never restarts the spindle by itself.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Self, cast

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from rtctl.drivers.modbus_spindle import DEFAULT_PORT, SpindleConfig

log = logging.getLogger(__name__)

_READ_IR = 4
_HR_FCS = (3, 6, 16, 22, 23)


@dataclass(frozen=True, slots=True)
class SpindleSimConfig:
    """``[sim.spindle]``: where the emulated drive listens and how it behaves."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT  # 0 picks a free port (tests); read it back from SpindleServer.port
    device_id: int = 1
    ramp_rpm_s: float = 2000.0
    max_rpm: float = 24000.0
    at_speed_frac: float = 0.02  # the drive's own at-speed window


class SpindleServer:
    """``async with SpindleServer(cfg) as drive:`` serves until the block exits.

    ``registers`` is the map to emulate (default: ours); pass a non-default :class:`SpindleConfig` to
    emulate a drive whose registers sit elsewhere.
    """

    def __init__(
        self,
        config: SpindleSimConfig,
        registers: SpindleConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self._clock = clock  # seconds; a test steps its own to check the ramp exactly
        self.map = registers if registers is not None else SpindleConfig()
        self.map.validate()
        self.setpoint_counts = 0
        self.command_word = 0
        self.fault_code = 0
        self._speed_rpm = 0.0
        self._t_s = clock()
        self.requests = 0
        self._server: ModbusTcpServer | None = None
        self.port = config.port

    # -- model ----------------------------------------------------------------------------------
    @property
    def run_cmd(self) -> bool:
        return bool(self.command_word >> self.map.cmd_run_bit & 1)

    @property
    def setpoint_rpm(self) -> float:
        return self.setpoint_counts * self.map.rpm_per_count

    @property
    def speed_rpm(self) -> float:
        self._advance()
        return self._speed_rpm

    def _advance(self) -> None:
        now = self._clock()
        dt_s, self._t_s = now - self._t_s, now
        target = min(self.setpoint_rpm, self.config.max_rpm) if self.run_cmd and not self.fault_code else 0.0
        step = self.config.ramp_rpm_s * dt_s
        err = target - self._speed_rpm
        self._speed_rpm = target if abs(err) <= step else self._speed_rpm + (step if err > 0 else -step)

    def status_word(self) -> int:
        m = self.map
        running = self.run_cmd and not self.fault_code
        sp = self.setpoint_rpm
        at_speed = running and sp > 0 and abs(self._speed_rpm - sp) <= self.config.at_speed_frac * sp
        return (
            (int(running) << m.st_running_bit)
            | (int(at_speed) << m.st_at_speed_bit)
            | (int(bool(self.fault_code)) << m.st_fault_bit)
        )

    def inject_fault(self, code: int) -> None:
        """Trip the drive with ``code`` (non-zero, e.g. 0x2310 over-current); cleared by RESET."""
        if not 0 < code <= 0xFFFF:
            raise ValueError(f"fault code must be 1..65535 (got {code})")
        self._advance()
        self.fault_code = code
        self.command_word &= ~(1 << self.map.cmd_run_bit)

    def _write_command(self, word: int) -> int:
        m = self.map
        reset_edge = (word >> m.cmd_reset_bit & 1) and not (self.command_word >> m.cmd_reset_bit & 1)
        if reset_edge:
            self.fault_code = 0
        elif self.fault_code:
            word &= ~(1 << m.cmd_run_bit)  # RUN ignored while tripped
        self.command_word = word
        return word

    # -- pymodbus hook ---------------------------------------------------------------------------
    async def _action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        """Called by pymodbus before it answers; registers are the accessed block, edited in place."""
        self.requests += 1
        self._advance()
        m = self.map
        if function_code in _HR_FCS:
            if set_values is not None:
                words = cast(list[int], set_values)  # holding registers carry ints
                for i, value in enumerate(words):
                    a = address + i
                    if a == m.hr_command:
                        words[i] = self._write_command(int(value))
                    elif a == m.hr_setpoint:
                        self.setpoint_counts = int(value)
                self._advance()  # a new setpoint/RUN takes effect from now
            registers[m.hr_command - start_address] = self.command_word
            registers[m.hr_setpoint - start_address] = self.setpoint_counts
        elif function_code == _READ_IR:
            registers[m.ir_status - start_address] = self.status_word()
            registers[m.ir_speed - start_address] = round(self._speed_rpm / m.rpm_per_count)
            registers[m.ir_fault_code - start_address] = self.fault_code
        return None

    def _device(self) -> SimDevice:
        m = self.map

        def regs(addresses: tuple[int, ...], readonly: bool) -> list[SimData]:
            return [SimData(a, values=0, datatype=DataType.UINT16, readonly=readonly) for a in addresses]

        # Separate blocks: coils, discrete inputs (unused, but pymodbus wants each non-empty),
        # holding registers, input registers; addresses outside the map answer ILLEGAL_ADDRESS.
        return SimDevice(
            id=self.config.device_id,
            simdata=(
                [SimData(0, values=False, datatype=DataType.BITS)],
                [SimData(0, values=False, datatype=DataType.BITS)],
                regs((m.hr_command, m.hr_setpoint), readonly=False),
                regs((m.ir_status, m.ir_speed, m.ir_fault_code), readonly=True),
            ),
            action=self._action,
        )

    # -- lifetime -------------------------------------------------------------------------------
    async def __aenter__(self) -> Self:
        c = self.config
        self._server = ModbusTcpServer(self._device(), address=(c.host, c.port))
        try:
            await self._server.serve_forever(background=True)
        except RuntimeError as exc:
            raise OSError(f"spindle sim cannot listen on {c.host}:{c.port}") from exc
        transport = self._server.transport
        sockets = getattr(transport, "sockets", None)
        if sockets:
            self.port = sockets[0].getsockname()[1]
        log.info("spindle sim listening on %s:%d (device %d)", c.host, self.port, c.device_id)
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._server is not None:
            await self._server.shutdown()  # also drops every client connection
            self._server = None


async def _serve(config: SpindleSimConfig) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with SpindleServer(config) as drive:
        print(f"spindle sim on {config.host}:{drive.port}", flush=True)
        await stop.wait()


def main(argv: list[str] | None = None) -> int:
    """``rtctl sim spindle [--host H] [--port P] [--ramp-rpm-s R] [--device-id N]``."""
    p = argparse.ArgumentParser(prog="rtctl sim spindle", description="Simulated Modbus TCP spindle drive")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=DEFAULT_PORT)
    p.add_argument("--device-id", type=int, default=1)
    p.add_argument("--ramp-rpm-s", type=float, default=2000.0)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = SpindleSimConfig(
        host=args.host, port=args.port, device_id=args.device_id, ramp_rpm_s=args.ramp_rpm_s
    )
    with contextlib.suppress(KeyboardInterrupt):
        try:
            asyncio.run(_serve(cfg))
        except OSError as exc:
            print(f"rtctl sim spindle: {exc}", flush=True)
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
