"""A tracker held in memory, for unit tests of everything above the tracker link.

The real links (AT960, ADS) are tested against their emulators in tests/unit/drivers and the HIL
tests; this one only publishes what a test puts in, stamped on the test's clock.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import numpy as np

from rtctl.drivers.tracker import Tracker, TrackerSample, TrackerStatus
from rtctl.geometry import pose_to_matrix, rot_to_quat_wxyz


class MemoryTracker(Tracker):
    """Connected from the start; :meth:`put` publishes a probe pose as a sample."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        self.clock = clock  # monotonic seconds: the samples' receive (and tracker) time
        self.connected = True

    async def _session(self) -> None:
        await asyncio.Event().wait()  # a link that never drops

    def put(
        self,
        pose: np.ndarray,
        status: TrackerStatus = TrackerStatus.OK,
        t_s: float | None = None,
        age_s: float = 0.0,
        quat_scale: float = 1.0,
    ) -> None:
        """The probe at ``pose`` (x, y, z mm, a, b, c deg; tracker frame), received at ``t_s``
        (default: the clock now), ``age_s`` ago; the tracker's own stamp is the same time.
        ``quat_scale``: the quaternion sent that much off unit length (the drivers accept 1e-3)."""
        T = pose_to_matrix(pose)
        q = rot_to_quat_wxyz(T[:3, :3]) * quat_scale
        seq = self._latest.seq + 1 if self._latest else 0
        t = (self.clock() if t_s is None else t_s) - age_s
        pos = (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]))
        self._publish(TrackerSample(seq, t, t, pos, (q[0], q[1], q[2], q[3]), status))
