"""Where the tool should be, cycle by cycle: approach, settle, cut, and the spindle-fault retract.

The sequencer's position is a value, :class:`MotionState`; :class:`Sequencer` holds only the
configuration and moves a state one cycle on (``advance``, ``retract_step``), returning the new
state and what happened, so a cycle computed and then not used leaves nothing behind.  It says
when a phase ends in a way the controller must act on (the cut reached the path's end, or the
error did not settle at the path's start in time) and never decides whether the robot may move:
the controller asks for a step only while RUNNING (``advance``) or while backing the tool off the
wall (``retract_step``).  The setpoint is six Python floats, base frame, mm and deg.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np

from rtctl.path import ToolPath
from rtctl.runtime.config import ControlConfig
from rtctl.runtime.safety import Phase
from rtctl.runtime.trajectory import Trajectory

NAN6: tuple[float, ...] = (float("nan"),) * 6
Vec3 = tuple[float, float, float]


class Event(enum.Enum):
    """What ``advance`` reports besides the new setpoint."""

    DONE = "done"  # the cut reached the path's end
    SETTLE_TIMEOUT = "settle_timeout"  # not settled within control.settle_timeout_s
    RETRACT_DONE = "retract_done"  # retract_step: the back-off is complete


class MotionState(NamedTuple):
    phase: Phase = Phase.NONE
    progress: float = 0.0  # fraction of the cut done
    sp: tuple[float, ...] = NAN6  # this cycle's setpoint
    path: ToolPath | None = None
    traj: Trajectory | None = None  # the approach's or the cut's
    t_phase_s: float = 0.0  # time into the phase
    settled_s: float = 0.0  # how long the low-passed error has been inside the tolerance
    settle_err: Vec3 = (1.0, 1.0, 1.0)  # start "unsettled" (1 mm) so noise cannot pass at once
    retract: tuple[Vec3, ...] | None = None  # the back-off's increments (None: not retracting)
    retract_i: int = 0  # how many of them were sent

    @property
    def retracting(self) -> bool:
        return self.retract is not None


class Sequencer:
    """The phases' configuration; every method maps a state to the next one."""

    def __init__(self, control: ControlConfig, dt_s: float) -> None:
        self.cfg = control
        self.dt_s = dt_s

    @staticmethod
    def abort(m: MotionState) -> MotionState:
        """No motion under way any more (stopped, armed again, or the robot restarted RSI); the
        progress stays, to show where the path ended."""
        return m._replace(phase=Phase.NONE, retract=None, retract_i=0)

    @staticmethod
    def reset(m: MotionState) -> MotionState:
        """A new path: nothing of it done."""
        return m._replace(phase=Phase.NONE, retract=None, retract_i=0, progress=0.0)

    def begin(self, m: MotionState, path: ToolPath, here: np.ndarray) -> MotionState:
        """From the robot's commanded pose ``here`` to the path's start (if not there), then on."""
        m = m._replace(path=path, t_phase_s=0.0)
        start = path.commanded_mm_deg[0]
        if np.linalg.norm(start[:3] - here[:3]) > 1e-3 or np.any(np.abs(start[3:] - here[3:]) > 1e-4):
            c = self.cfg
            traj = Trajectory(np.vstack([here, start]), c.approach_speed_mm_s, c.accel_mm_s2)
            return m._replace(traj=traj, phase=Phase.APPROACH)
        return self._start_settle(m)

    @staticmethod
    def resumed(m: MotionState) -> MotionState:
        """After a hold the settle is judged afresh (the error may have changed meanwhile)."""
        return m._replace(settled_s=0.0)

    def _start_settle(self, m: MotionState) -> MotionState:
        m = m._replace(settled_s=0.0, settle_err=(1.0, 1.0, 1.0), t_phase_s=0.0)
        if self.cfg.feedback:
            return m._replace(phase=Phase.SETTLE)
        return self._start_cut(m)  # open loop there is no error to wait for

    def _start_cut(self, m: MotionState) -> MotionState:
        assert m.path is not None
        feed_mm_s = m.path.feed_mm_min / 60.0 * self.cfg.feed_scale
        traj = Trajectory(m.path.commanded_mm_deg, feed_mm_s, self.cfg.accel_mm_s2)
        return m._replace(traj=traj, phase=Phase.CUT, t_phase_s=0.0)

    def advance(self, m: MotionState, meas: list[float] | None) -> tuple[MotionState, Event | None]:
        """The setpoint one cycle on along the current phase (``meas``: the tool, or None)."""
        path = m.path
        assert path is not None
        t = m.t_phase_s + self.dt_s
        c = self.cfg
        phase = m.phase
        if phase is Phase.APPROACH:
            traj = m.traj
            assert traj is not None
            m = m._replace(sp=tuple(traj.pose_at(t).tolist()), t_phase_s=t)
            if t >= traj.duration_s:
                m = self._start_settle(m)
        elif phase is Phase.SETTLE:
            sp = tuple(path.commanded_mm_deg[0].tolist())
            # Judge the settle on the low-passed error (τ = 50 ms): tracker noise alone is
            # ~0.02–0.03 mm in norm per sample, the bias we wait out is what matters.
            err = m.settle_err
            e = math.inf
            if meas is not None:
                a = self.dt_s / (self.dt_s + 0.05)
                x, y, z = ((1 - a) * err[k] + a * (sp[k] - meas[k]) for k in range(3))
                err = (x, y, z)
                e = math.sqrt(x * x + y * y + z * z)
            settled_s = m.settled_s + self.dt_s if e < c.settle_tolerance_mm else 0.0
            m = m._replace(sp=sp, t_phase_s=t, settle_err=err, settled_s=settled_s)
            if settled_s >= c.settle_time_s:
                m = self._start_cut(m)
            elif t > c.settle_timeout_s:
                return m, Event.SETTLE_TIMEOUT
        elif phase is Phase.CUT:
            traj = m.traj
            assert traj is not None
            sp = tuple(traj.pose_at(t).tolist())
            m = m._replace(sp=sp, t_phase_s=t, progress=min(1.0, t / traj.duration_s))
            if t >= traj.duration_s:
                return m, Event.DONE
        else:
            m = m._replace(t_phase_s=t)
        return m, None

    # ----- the spindle-fault retract -----

    @staticmethod
    def begin_retract(m: MotionState, increments_mm: tuple[Vec3, ...]) -> MotionState:
        return m._replace(retract=increments_mm, retract_i=0)

    @staticmethod
    def retract_step(m: MotionState) -> tuple[MotionState, tuple[float, ...], Event | None]:
        """The retract's next increment (zero once it is done); the setpoint goes along."""
        steps = m.retract
        assert steps is not None
        if m.retract_i >= len(steps):
            return m._replace(retract=None, retract_i=0), (0.0,) * 6, Event.RETRACT_DONE
        dx, dy, dz = steps[m.retract_i]
        delta = (dx, dy, dz, 0.0, 0.0, 0.0)
        sp = tuple(s + d for s, d in zip(m.sp, delta))  # errors stay meaningful in the record
        return m._replace(sp=sp, retract_i=m.retract_i + 1), delta, None
