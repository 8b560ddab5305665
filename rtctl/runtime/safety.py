"""The daemon's state machine.

::

    IDLE ──load+arm──▶ ARMED ──start──▶ RUNNING ──path end──▶ DONE
      ▲                   │               │  ▲                  │
      │                   │ stop     hold │  │ resume           │ stop/arm
      │◀──────────────────┘               ▼  │                  ▼
      │◀──────stop──────────────────────  HOLD                 IDLE/ARMED
      │
      └──ack── FAULT ◀── limit exceeded, robot restarted RSI mid-path, settle timeout ...

Every state answers every robot packet.  Only RUNNING issues new motion; HOLD, FAULT, DONE, IDLE
and ARMED send a correction that keeps the robot exactly where it is (zero increment in
``#RELATIVE`` mode, the unchanged total in ``#ABSOLUTE`` mode).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from rtctl.errors import SafetyError


class State(enum.Enum):
    IDLE = "idle"
    ARMED = "armed"
    RUNNING = "running"
    HOLD = "hold"
    DONE = "done"
    FAULT = "fault"


class Refusal(enum.Enum):
    """Why a command is refused, as the API reply's ``code`` names it."""

    STATE = "state"  # the command is not allowed in this state
    NO_PATH = "no_path"
    RETRACTED = "retracted"  # resume after a spindle-fault retract
    ROBOT_NOT_CONNECTED = "robot_not_connected"  # no RSI packets
    RSI_NOT_STEADY = "rsi_not_steady"  # the session's first cycles
    RSI_CYCLE = "rsi_cycle"  # the robot's IPOC step and rsi.cycle_ms disagree
    NO_TRACKER = "no_tracker"
    TRACKER_LOST = "tracker_lost"  # the tracker's link is down
    TRACKER_NO_SAMPLE = "tracker_no_sample"
    TRACKER_STATUS = "tracker_status"  # not locked, blocked beam, ...
    TRACKER_STALE = "tracker_stale"  # the newest sample is older than limits.tracker_stale_ms
    PATH_TOO_FAST = "path_too_fast"  # feed-forward alone over 80 % of limits.step_mm
    ENVELOPE = "envelope"  # a path point outside the correction envelope
    PRECONDITION = "precondition"  # the daemon's own checks: the recorder, the spindle
    FRAMES = "frames"  # uncalibrated frames, or the tracker and the robot disagree (frames_check.py)


@dataclass(frozen=True, slots=True)
class Blocker:
    """Why motion may not start (or resume) now: the code to act on and the words to show."""

    code: Refusal
    text: str

    def __str__(self) -> str:
        return self.text


class Phase(enum.Enum):
    """Sub-phase of RUNNING (and remembered through HOLD)."""

    NONE = "none"
    APPROACH = "approach"  # robot pose at RSI_ON → first path point, at approach speed
    SETTLE = "settle"  # at the first point until the tracked error is small
    CUT = "cut"  # the path at its feed


_ALLOWED: dict[str, tuple[set[State], State]] = {
    "arm": ({State.IDLE, State.DONE, State.ARMED}, State.ARMED),
    "start": ({State.ARMED}, State.RUNNING),
    "hold": ({State.RUNNING}, State.HOLD),
    "resume": ({State.HOLD}, State.RUNNING),
    "stop": ({State.ARMED, State.RUNNING, State.HOLD, State.DONE}, State.IDLE),
}


def next_state(state: State, command: str) -> State:
    """The state an operator ``command`` leads to, or SafetyError saying why not.

    ``ack`` acknowledges the alarms in every state (a hold's alarm too); only in FAULT does it
    also change the state, to IDLE.
    """
    if command == "ack":
        return State.IDLE if state is State.FAULT else state
    try:
        allowed, target = _ALLOWED[command]
    except KeyError:
        raise SafetyError(f"unknown command {command!r}", Refusal.STATE.value) from None
    if state not in allowed:
        names = ", ".join(sorted(s.value for s in allowed))
        raise SafetyError(
            f"'{command}' is not allowed in state {state.value} (only in: {names})", Refusal.STATE.value
        )
    return target
