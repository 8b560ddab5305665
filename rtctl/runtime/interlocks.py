"""Spindle interlock and the retract policy (pure: no I/O, no clock; the caller passes ``now``).

The daemon calls :meth:`SpindleInterlock.must_hold` every cycle while cutting (and may call
:meth:`SpindleInterlock.observe` while idle) so the interlock sees every state the driver
published; :meth:`SpindleInterlock.may_start` then knows how long the spindle has been at speed.
Times are ``time.monotonic()`` seconds, the clock the spindle driver stamps states with.

Retract policy (reasoning in docs/spindle-modbus.md): on any hold reason mid-cut the feed stops at
once, then the tool backs off along the wall normal, *out of* the material, by ``retract_mm`` at
``retract_speed_mm_s`` (see :class:`RetractPlan`); never along the path (it could re-enter the
part) and never automatically resumed.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

from rtctl.configcheck import InRange, Rule, positive, validated
from rtctl.drivers.spindle import SpindleState


@dataclass(frozen=True, slots=True)
class InterlockConfig:
    """``[interlock]``: spindle preconditions and the retract move."""

    tolerance_frac: float = 0.02  # start only within ±2 % of the setpoint
    settle_s: float = 1.0  # ... continuously for this long
    hold_drop_frac: float = 0.05  # mid-cut: hold below setpoint × (1 − this); > tolerance (hysteresis)
    max_age_s: float = 0.5  # a spindle state older than this is no knowledge at all
    retract_mm: float = 2.0
    retract_speed_mm_s: float = 2.0

    def check(self) -> list[Rule]:
        return [
            # Fractions of the setpoint; the hold threshold sits outside the start band (hysteresis).
            InRange("tolerance_frac", 0, 1, lo_open=True, hi_open=True),
            InRange("hold_drop_frac", self.tolerance_frac, 1, hi_open=True, lo_key="{sec}tolerance_frac"),
            InRange("settle_s", 0),
            *positive("max_age_s", "retract_speed_mm_s"),
            # RSI's POSCORR caps the total correction at about ±5 mm; a retract beyond it is silently cut
            InRange("retract_mm", 0, 4.0, lo_open=True),
        ]

    def interlock(self) -> SpindleInterlock:
        validated(self, prefix="interlock")
        return SpindleInterlock(
            self.tolerance_frac, self.settle_s, hold_drop_frac=self.hold_drop_frac, max_age_s=self.max_age_s
        )


class SpindleInterlock:
    """No cut starts unless the spindle has been at speed for ``settle_s``; hold on fault or drop."""

    def __init__(
        self, tolerance_frac: float, settle_s: float, *, hold_drop_frac: float = 0.05, max_age_s: float = 0.5
    ) -> None:
        self.tolerance_frac = tolerance_frac
        self.settle_s = settle_s
        self.hold_drop_frac = max(hold_drop_frac, tolerance_frac)
        self.max_age_s = max_age_s
        self._since_s: float | None = None  # t_mono_s of the first state of the current at-speed streak
        self._last_t_s: float | None = None

    def observe(self, state: SpindleState | None) -> None:
        """Track the at-speed streak; a gap between states longer than max_age_s breaks it."""
        if state is None:
            self._since_s = self._last_t_s = None
            return
        if self._last_t_s is not None and state.t_mono_s == self._last_t_s:
            return  # the same poll seen again (the loop runs faster than the poll)
        gap = self._last_t_s is not None and state.t_mono_s - self._last_t_s > self.max_age_s
        if not state.at_speed(self.tolerance_frac) or gap:
            self._since_s = None
        if state.at_speed(self.tolerance_frac) and self._since_s is None:
            self._since_s = state.t_mono_s
        self._last_t_s = state.t_mono_s

    def _not_valid(self, state: SpindleState | None, now: float) -> str | None:
        if state is None:
            return "no spindle state yet"
        age_s = now - state.t_mono_s
        if age_s > self.max_age_s:
            return f"spindle state stale ({age_s:.2f} s old, limit {self.max_age_s} s)"
        if state.fault:
            return f"spindle fault (code 0x{state.fault_code:04X})"
        if not state.running:
            return "spindle not running"
        return None

    def may_start(self, state: SpindleState | None, now: float) -> tuple[bool, str]:
        """(allowed, reason); the reason is shown to the operator either way."""
        self.observe(state)
        if (why := self._not_valid(state, now)) is not None:
            return False, why
        assert state is not None
        if not state.at_speed(self.tolerance_frac):
            return False, (
                f"spindle at {state.speed_rpm:.0f} rpm, setpoint {state.setpoint_rpm:.0f} rpm "
                f"(needs ±{100 * self.tolerance_frac:g} %)"
            )
        held_s = 0.0 if self._since_s is None else now - self._since_s
        if held_s < self.settle_s:
            return False, f"spindle at speed for {held_s:.2f} s of {self.settle_s:g} s settle"
        return True, f"spindle at speed ({state.speed_rpm:.0f} rpm) for {held_s:.1f} s"

    def must_hold(self, state: SpindleState | None, now: float) -> str | None:
        """The reason to hold a running cut, or None while the spindle is fine."""
        self.observe(state)
        if (why := self._not_valid(state, now)) is not None:
            return why
        assert state is not None
        floor_rpm = state.setpoint_rpm * (1.0 - self.hold_drop_frac)
        if state.setpoint_rpm <= 0.0 or state.speed_rpm < floor_rpm:
            return (
                f"spindle speed dropped to {state.speed_rpm:.0f} rpm (setpoint {state.setpoint_rpm:.0f} rpm)"
            )
        return None


@dataclass(frozen=True, slots=True)
class RetractPlan:
    """Back the tool off the wall: ``distance_mm`` along ``normal_out`` at ``speed_mm_s``.

    ``normal_out`` is the wall normal pointing out of the material, toward the side already cut
    (base frame); it is normalised here.  :meth:`increments_mm` yields per-cycle Cartesian
    increments for RSI relative mode, ending exactly at the distance.

    >>> plan = RetractPlan((0.0, -2.0, 0.0), distance_mm=1.0, speed_mm_s=2.0)
    >>> steps = list(plan.increments_mm(cycle_s=0.1))
    >>> len(steps), steps[0], round(sum(s[1] for s in steps), 9)
    (5, (0.0, -0.2, 0.0), -1.0)
    """

    normal_out: tuple[float, float, float]
    distance_mm: float
    speed_mm_s: float

    def __post_init__(self) -> None:
        n = math.sqrt(sum(c * c for c in self.normal_out))
        if not n > 1e-9:
            raise ValueError("retract normal must be non-zero")
        if not (self.distance_mm > 0 and self.speed_mm_s > 0):
            raise ValueError("retract distance and speed must be > 0")
        object.__setattr__(self, "normal_out", tuple(c / n for c in self.normal_out))

    def increments_mm(self, cycle_s: float) -> Iterator[tuple[float, float, float]]:
        step = self.speed_mm_s * cycle_s
        done = 0.0
        nx, ny, nz = self.normal_out
        while done < self.distance_mm - 1e-12:
            d = min(step, self.distance_mm - done)
            done += d
            yield (nx * d, ny * d, nz * d)
