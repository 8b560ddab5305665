"""Why motion may not start (or resume) now: the robot's session, the tracker, the path, the
daemon's own preconditions; the controller refuses ``start`` and ``resume`` on the first."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

import numpy as np

from rtctl.path import ToolPath
from rtctl.runtime.config import LimitsConfig
from rtctl.runtime.safety import Blocker, Refusal

if TYPE_CHECKING:
    from rtctl.runtime.control import Controller


def arm_blocker(ctl: Controller) -> Blocker | None:
    """Why the loaded path may not be armed now, or None: the frames (frames_check.py), checked
    again at start, and a session told to Stop (its capture program is leaving RSI)."""
    if ctl.rsi.released:
        return Blocker(Refusal.STATE, "the robot is moving on from a capture pose")
    return first_reason(ctl.arm_checks, Refusal.FRAMES)


def first_reason(checks: Iterable[Callable[[], str | None]], code: Refusal) -> Blocker | None:
    """The first of ``checks`` that gives a reason, as a blocker with ``code``; else None."""
    for check in checks:
        reason = check()
        if reason:
            return Blocker(code, reason)
    return None


def start_blocker(ctl: Controller, resuming: bool = False) -> Blocker | None:
    """Why motion may not start now (``resuming``: after a hold), or None."""
    path = ctl.path
    if path is None:
        return Blocker(Refusal.NO_PATH, "no path loaded")
    now = ctl.clock()
    blocker = ctl.rsi.blocker(now)
    if blocker:
        return blocker
    p0 = ctl.p0
    assert p0 is not None  # connected: the start pose is known
    if ctl.cfg.control.feedback:
        blocker = ctl.pose_source.blocker(now)
        if blocker:
            return blocker
    if not resuming:
        lim, c, dt_s = ctl.cfg.limits, ctl.cfg.control, ctl.dt_s
        fastest_mm_s = max(path.feed_mm_min / 60.0 * c.feed_scale, c.approach_speed_mm_s)
        # Feed-forward alone must fit in the per-cycle step, with room left for feedback.
        if fastest_mm_s * dt_s > 0.8 * lim.step_mm:
            return Blocker(
                Refusal.PATH_TOO_FAST,
                f"the path needs {fastest_mm_s * dt_s:.3f} mm per cycle at "
                f"{fastest_mm_s:.1f} mm/s, more than 80 % of the per-cycle limit "
                f"limits.step_mm = {lim.step_mm:g}",
            )
        bad = ctl.envelope.first_outside(path, p0)
        if bad is not None:
            return Blocker(
                Refusal.ENVELOPE,
                f"path point {bad} is outside the correction envelope "
                f"(±{lim.envelope_mm:g} mm, ±{lim.envelope_deg:g}°) around the robot's start pose",
            )
    return first_reason(ctl.preconditions, Refusal.PRECONDITION) or first_reason(
        ctl.arm_checks, Refusal.FRAMES
    )


class Envelope:
    """The correction envelope (limits.envelope_mm, envelope_deg) around the robot's start pose.

    The result is kept for the path and the pose.  The status asks for the start blocker at
    every poll while armed, on the event loop that answers the robot, and for a path of tens of
    thousands of points this takes milliseconds: the daemon asks in its worker thread after a
    load and an arm (Controller.outside_envelope), so that the poll finds it done.
    """

    def __init__(self, limits: LimitsConfig) -> None:
        self.limits = limits
        self._last: tuple[ToolPath, bytes, int | None] | None = None

    def first_outside(self, path: ToolPath, p0: np.ndarray) -> int | None:
        """The first point of ``path`` outside the envelope around ``p0``, or None."""
        key = p0.tobytes()
        last = self._last
        if last is None or last[0] is not path or last[1] != key:
            lim = self.limits
            dev = path.commanded_mm_deg - p0
            far = (np.abs(dev[:, :3]) > lim.envelope_mm).any(axis=1) | (
                np.abs((dev[:, 3:] + 180.0) % 360.0 - 180.0) > lim.envelope_deg  # wrapped, as wrap_deg
            ).any(axis=1)
            bad = np.flatnonzero(far)
            last = self._last = (path, key, int(bad[0]) if len(bad) else None)
        return last[2]
