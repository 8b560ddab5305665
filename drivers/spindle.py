"""The spindle interface every spindle backend implements."""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass

from rtctl.drivers.link import Backoff, SupervisedLink


@dataclass(frozen=True, slots=True)
class SpindleState:
    """Last state read back from the spindle drive."""

    setpoint_rpm: float
    speed_rpm: float
    running: bool
    fault: bool
    fault_code: int
    t_mono_s: float  # time.monotonic() of the read

    def at_speed(self, tolerance_frac: float) -> bool:
        """Running, no fault, and within ``tolerance_frac`` of a non-zero setpoint."""
        if not self.running or self.fault or self.setpoint_rpm <= 0.0:
            return False
        return abs(self.speed_rpm - self.setpoint_rpm) <= tolerance_frac * self.setpoint_rpm


class Spindle(SupervisedLink):
    """Async-context-managed spindle link (drivers/link.py); the backend's session polls the drive.

    An unreachable drive does not fail ``async with``: the daemon comes up and shows "spindle down"
    rather than crash-loop under systemd.
    """

    def __init__(self, what: str = "spindle", backoff: Backoff | None = None) -> None:
        super().__init__(what, backoff)
        self._state: SpindleState | None = None

    def state(self) -> SpindleState | None:
        """The newest read-back, or None before the first; never blocks."""
        return self._state

    @abstractmethod
    async def set_speed(self, rpm: float) -> None:
        """Command a speed (rpm ≥ 0; 0 stops the spindle)."""

    @abstractmethod
    async def stop(self) -> None:
        """Stop the spindle."""

    @abstractmethod
    async def reset_fault(self) -> None:
        """Acknowledge a drive fault."""
