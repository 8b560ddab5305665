"""Where the tool should be, cycle by cycle: approach, settle, cut, and the spindle-fault retract.

The sequencer moves the setpoint (base frame, mm and deg) one cycle along the phase it is in and
says when a phase ends in a way the controller must act on: the cut reached the path's end, or
the error did not settle at the path's start in time.  It never decides whether the robot may
move; the controller asks it for a step only while RUNNING (``advance``) or while backing the
tool off the wall (``retract_step``).
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Iterator

import numpy as np

from rtctl.path import ToolPath
from rtctl.runtime.config import ControlConfig
from rtctl.runtime.safety import Phase
from rtctl.runtime.trajectory import Trajectory

log = logging.getLogger(__name__)


class Event(enum.Enum):
    """What ``advance`` reports besides the new setpoint."""

    DONE = "done"  # the cut reached the path's end
    SETTLE_TIMEOUT = "settle_timeout"  # not settled within control.settle_timeout_s


class MotionSequencer:
    def __init__(self, control: ControlConfig, dt_s: float) -> None:
        self.cfg = control
        self.dt_s = dt_s
        self.phase = Phase.NONE
        self.progress = 0.0  # fraction of the cut done
        self.sp = np.full(6, np.nan)  # this cycle's setpoint
        self._path: ToolPath | None = None
        self._traj: Trajectory | None = None
        self._t_phase_s = 0.0
        self._settled_s = 0.0
        self._settle_err = np.full(3, 1.0)
        self._retract: Iterator[tuple[float, float, float]] | None = None

    def abort(self) -> None:
        """No motion under way any more (stopped, armed again, or the robot restarted RSI); the
        progress stays, to show where the path ended."""
        self.phase = Phase.NONE
        self._retract = None

    def reset(self) -> None:
        """A new path: nothing of it done."""
        self.abort()
        self.progress = 0.0

    def begin(self, path: ToolPath, here: np.ndarray) -> None:
        """From the robot's commanded pose ``here`` to the path's start (if not there), then on."""
        self._path = path
        start = path.commanded_mm_deg[0]
        if np.linalg.norm(start[:3] - here[:3]) > 1e-3 or np.any(np.abs(start[3:] - here[3:]) > 1e-4):
            c = self.cfg
            self._traj = Trajectory(np.vstack([here, start]), c.approach_speed_mm_s, c.accel_mm_s2)
            self.phase = Phase.APPROACH
        else:
            self._start_settle()
        self._t_phase_s = 0.0

    def resumed(self) -> None:
        """After a hold the settle is judged afresh (the error may have changed meanwhile)."""
        self._settled_s = 0.0

    def _start_settle(self) -> None:
        self._settled_s = 0.0
        self._settle_err = np.full(3, 1.0)  # start "unsettled" (1 mm) so noise cannot pass at once
        self._t_phase_s = 0.0
        if self.cfg.feedback:
            self.phase = Phase.SETTLE
        else:
            self._start_cut()  # open loop there is no error to wait for

    def _start_cut(self) -> None:
        assert self._path is not None
        feed_mm_s = self._path.feed_mm_min / 60.0 * self.cfg.feed_scale
        self._traj = Trajectory(self._path.commanded_mm_deg, feed_mm_s, self.cfg.accel_mm_s2)
        self.phase = Phase.CUT
        self._t_phase_s = 0.0

    def advance(self, meas: np.ndarray | None) -> Event | None:
        """Move the setpoint one cycle along the current phase (``meas``: the tool, or None)."""
        assert self._path is not None
        self._t_phase_s += self.dt_s
        c = self.cfg
        if self.phase is Phase.APPROACH:
            assert self._traj is not None
            self.sp = self._traj.pose_at(self._t_phase_s)
            if self._t_phase_s >= self._traj.duration_s:
                self._start_settle()
        elif self.phase is Phase.SETTLE:
            self.sp = self._path.commanded_mm_deg[0].copy()
            # Judge the settle on the low-passed error (τ = 50 ms): tracker noise alone is
            # ~0.02–0.03 mm in norm per sample, the bias we wait out is what matters.
            if meas is not None:
                a = self.dt_s / (self.dt_s + 0.05)
                self._settle_err = (1 - a) * self._settle_err + a * (self.sp[:3] - meas[:3])
            e = float(np.linalg.norm(self._settle_err)) if meas is not None else float("inf")
            self._settled_s = self._settled_s + self.dt_s if e < c.settle_tolerance_mm else 0.0
            if self._settled_s >= c.settle_time_s:
                self._start_cut()
            elif self._t_phase_s > c.settle_timeout_s:
                return Event.SETTLE_TIMEOUT
        elif self.phase is Phase.CUT:
            assert self._traj is not None
            self.sp = self._traj.pose_at(self._t_phase_s)
            self.progress = min(1.0, self._t_phase_s / self._traj.duration_s)
            if self._t_phase_s >= self._traj.duration_s:
                return Event.DONE
        return None

    def save(self) -> dict[str, object]:
        """Everything ``advance`` may change (it replaces arrays, never writes into them)."""
        return dict(vars(self))

    def restore(self, saved: dict[str, object]) -> None:
        vars(self).update(saved)

    # ----- the spindle-fault retract -----

    @property
    def retracting(self) -> bool:
        return self._retract is not None

    def begin_retract(self, increments_mm: Iterator[tuple[float, float, float]]) -> None:
        self._retract = increments_mm

    def retract_step(self) -> np.ndarray:
        """The retract's next increment (zero once it is done); the setpoint goes along."""
        assert self._retract is not None
        inc = next(self._retract, None)
        delta = np.zeros(6)
        if inc is None:
            self._retract = None
            log.info("retract done")
            return delta
        delta[:3] = inc
        self.sp = self.sp + delta  # errors stay meaningful in the record
        return delta
