"""State machine transitions."""

from __future__ import annotations

import pytest

from rtctl.errors import SafetyError
from rtctl.runtime.safety import State, next_state


@pytest.mark.parametrize(
    ("state", "cmd", "target"),
    [
        (State.IDLE, "arm", State.ARMED),
        (State.ARMED, "start", State.RUNNING),
        (State.RUNNING, "hold", State.HOLD),
        (State.HOLD, "resume", State.RUNNING),
        (State.HOLD, "stop", State.IDLE),
        (State.RUNNING, "stop", State.IDLE),
        (State.FAULT, "ack", State.IDLE),
        (State.DONE, "arm", State.ARMED),
    ],
)
def test_allowed_transitions(state: State, cmd: str, target: State) -> None:
    assert next_state(state, cmd) is target


@pytest.mark.parametrize(
    ("state", "cmd"),
    [
        (State.IDLE, "start"),  # nothing moves without arming a validated path
        (State.FAULT, "start"),
        (State.FAULT, "resume"),
        (State.FAULT, "arm"),  # a fault must be acknowledged first
        (State.RUNNING, "arm"),
        (State.DONE, "resume"),
    ],
)
def test_refused_transitions_say_why(state: State, cmd: str) -> None:
    with pytest.raises(SafetyError, match=f"'{cmd}' is not allowed in state {state.value}"):
        next_state(state, cmd)


@pytest.mark.parametrize("state", [s for s in State if s is not State.FAULT])
def test_ack_acknowledges_in_any_state_without_moving_it(state: State) -> None:
    assert next_state(state, "ack") is state


def test_unknown_command() -> None:
    with pytest.raises(SafetyError, match="unknown command"):
        next_state(State.IDLE, "jog")
