"""What operator commands and the robot's session do to the cycle's state, as pure functions.

The controller (rtctl/runtime/control.py) checks a command against the robot and the tracker
(its start blockers), then adopts the state these functions return.  They are functions of the
state alone: a command changes the controller's generation, so a reply prepared before it is
dropped, not sent (rtctl/runtime/prepared.py, ``changed``), and the next one is prepared from the
state the command left.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rtctl.errors import SafetyError
from rtctl.path import ToolPath
from rtctl.runtime.cycle import Alarm, CycleState, HoldCause, Track, with_alarm
from rtctl.runtime.motion import Sequencer
from rtctl.runtime.pid import PID_ZERO
from rtctl.runtime.safety import Refusal, State, next_state


def check_command(s: CycleState, name: str, path: ToolPath | None) -> State:
    """The state ``name`` leads to, or SafetyError saying why the state does not allow it."""
    target = next_state(s.safety, name)
    if name == "arm" and path is None:
        raise SafetyError("no path loaded", Refusal.NO_PATH.value)
    if name == "resume" and s.retracted:
        raise SafetyError(
            "refused to resume: the tool was retracted after a spindle fault; "
            "stop, then arm and start the path again",
            Refusal.RETRACTED.value,
        )
    return target


def command_state(
    seq: Sequencer, s: CycleState, name: str, path: ToolPath | None, here: np.ndarray | None
) -> CycleState:
    """The state after the command ``name``; ``here``: the robot's commanded pose P0 + C (start)."""
    target = check_command(s, name, path)
    track, cause, retracted, alarms = s.track, s.hold_cause, s.retracted, s.alarms
    if name == "start":
        assert path is not None and here is not None  # checked: armed, connected
        track = Track(seq.begin(track.motion, path, here), tuple(here.tolist()), PID_ZERO)
    elif name == "hold":
        cause = HoldCause.OPERATOR
    elif name == "resume":
        # The error may have changed while holding; restart the integrator from zero so it
        # does not release a stale push.
        track = Track(seq.resumed(track.motion), track.sp_prev, PID_ZERO)
    elif name == "ack":
        alarms = tuple(Alarm(a.code, a.message, a.t_mono_s, True) for a in alarms)
    elif name in ("stop", "arm"):
        track = track._replace(motion=seq.abort(track.motion))
        retracted = False
    return CycleState(target, cause, retracted, track, alarms, s.err_norm_mm)


def loaded(s: CycleState) -> CycleState:
    """A new path (refused while running or held): nothing of it done."""
    if s.safety in (State.RUNNING, State.HOLD):
        raise SafetyError(f"cannot load a path while {s.safety.value}; stop first")
    return replace(s, safety=State.IDLE, track=s.track._replace(motion=Sequencer.reset(s.track.motion)))


def alarmed(s: CycleState, code: str, message: str, t_s: float) -> CycleState:
    return replace(s, alarms=with_alarm(s.alarms, code, message, t_s))


RSI_RESTART = "robot restarted RSI mid-path; corrections reset"


def reconnected(s: CycleState, p0: np.ndarray | None, t_s: float) -> CycleState:
    """The robot switched RSI on (again): its corrections so far are gone, and a path under way
    (a retract too: its increments mean nothing without C) faults."""
    track = s.track._replace(sp_prev=tuple(p0.tolist()) if p0 is not None else (0.0,) * 6)
    if s.safety not in (State.RUNNING, State.HOLD):
        return replace(s, track=track)
    track = track._replace(motion=Sequencer.abort(track.motion))
    alarms = with_alarm(s.alarms, "rsi_restart", RSI_RESTART, t_s)
    return replace(s, safety=State.FAULT, track=track, alarms=alarms)
