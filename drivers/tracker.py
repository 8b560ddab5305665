"""The laser-tracker interface every tracker backend implements.

A tracker delivers 6DOF samples of the probe (T-Mac) in the *tracker* frame.  The control loop
never waits for a sample: it asks for the newest one with :meth:`Tracker.latest` and decides from
its age and status whether it may use it.  Loss of lock shows up as a status, not as silence, on a
real AT960; silence (a dead link) shows up as a growing age.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import dataclass

from rtctl.drivers.link import Backoff, SupervisedLink
from rtctl.errors import TrackerError


class TrackerStatus(enum.IntFlag):
    """Status bits of one sample (the documented wire values of our AT960 protocol)."""

    OK = 0
    BEAM_BROKEN = 0x01  # no lock on the probe: position/orientation are not valid
    NOT_READY = 0x02  # tracker warming up / not initialised
    SPEED_WARNING = 0x04  # probe moving faster than the tracker trusts
    INVALID_6D = 0x08  # position valid, orientation (6D) not

    @property
    def usable(self) -> bool:
        """Whether position *and* orientation may be fed to the controller."""
        # On the plain int: IntFlag's & and | build enum members on every call, and this runs
        # twice per RSI cycle and once per tracker sample (1 kHz).
        return not (int(self) & _UNUSABLE_MASK)


_UNUSABLE_MASK = int(TrackerStatus.BEAM_BROKEN | TrackerStatus.NOT_READY | TrackerStatus.INVALID_6D)


@dataclass(frozen=True, slots=True)
class TrackerSample:
    """One 6DOF measurement of the probe in the tracker frame."""

    seq: int
    t_tracker_s: float  # tracker's own clock at measurement
    t_rx_mono_s: float  # local time.monotonic() when the sample arrived
    position_mm: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    status: TrackerStatus

    def age_s(self, now_mono_s: float | None = None) -> float:
        """Seconds since the sample arrived here (the loop's measure of staleness)."""
        return (time.monotonic() if now_mono_s is None else now_mono_s) - self.t_rx_mono_s


@dataclass(slots=True)
class TrackerCounters:
    """What a tracker link has seen; exported in status and telemetry."""

    samples: int = 0
    malformed: int = 0
    gaps: int = 0  # samples missing by sequence number


class Tracker(SupervisedLink):
    """Async-context-managed tracker link (drivers/link.py: reconnects, ``connected``, ``link``).

    ``async with backend as tracker:`` connects and starts the stream, or raises
    :class:`TrackerError` if the first connection fails; leaving the block stops it.  Backends
    implement ``_session`` and call :meth:`_publish` for each parsed sample; the base keeps the newest.
    """

    required_at_start = True  # with feedback on, the daemon must not come up blind
    start_error = TrackerError

    def __init__(self, what: str = "tracker", backoff: Backoff | None = None) -> None:
        super().__init__(what, backoff)
        self._latest: TrackerSample | None = None
        self.counters = TrackerCounters()
        # Called with every sample as it arrives (e.g. the pose estimator), on the loop thread.
        self.on_sample: Callable[[TrackerSample], None] | None = None

    def latest(self) -> TrackerSample | None:
        """The newest sample, or None before the first; never blocks."""
        return self._latest

    def _publish(self, sample: TrackerSample) -> None:
        prev = self._latest
        if prev is not None and sample.seq > prev.seq + 1:
            self.counters.gaps += sample.seq - prev.seq - 1
        self.counters.samples += 1
        self._latest = sample
        if self.on_sample is not None:
            self.on_sample(sample)
