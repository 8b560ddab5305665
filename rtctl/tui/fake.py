"""Test support: an in-process stand-in for the daemon, and helpers to read the screen.

It answers from a fixed status dict and runs commands through the daemon's own state machine
(rtctl.runtime.safety.next_state), so refusals carry the daemon's real wording.  ``down = True``
makes every call fail as a dead daemon would.
"""

from __future__ import annotations

import copy
import io
import time
from collections.abc import Callable
from typing import Any

from rich.console import Console
from textual.content import Content
from textual.pilot import Pilot
from textual.widgets import Static

from rtctl.errors import SafetyError
from rtctl.runtime.safety import State, next_state
from rtctl.tui.source import Unreachable

# A mid-cut status with every field of Daemon.status() (figures are illustrative; spindle and
# telemetry as a default config reports them). tests/unit/tui/test_status_keys.py holds it to the
# daemon's real keys.
EXAMPLE_STATUS: dict[str, Any] = {
    "ok": True,
    "state": "running",
    "phase": "cut",
    "progress": 0.4213,
    "path": "/srv/rtctl/paths/thesis-cut.path",
    "robot_connected": True,
    "cycles": 48211,
    "robot_late_count": 2,
    "rsi_restarts": 0,
    "replies": {
        "prepared": 48187,
        "first": 3,
        "early": 14,
        "ipoc": 2,
        "delay": 2,
        "changed": 3,
        "stale": 0,
        "joint": 0,
        "retract": 0,
        "repeat": 0,
        "watch": 0,
        "off": 0,
    },
    "reply_watch": {"stalls": 0, "answered": 0, "longest_stall_ms": 0.0},
    "error_mm": 0.0231,
    "correction_total": [0.4123, -1.2031, 0.0512, 0.0012, -0.0031, 0.0104],
    "last_processing_us": 212.5,
    "max_processing_us": 1391.2,
    "link": {
        "received": 48211,
        "replied": 48211,
        "foreign": 0,
        "malformed": 0,
        "no_ipoc": 0,
        "oversized": 0,
        "handler_errors": 0,
    },
    "tracker": {
        "used": True,
        "connected": True,
        "reconnects": 0,
        "outages": 0,
        "last_error": None,
        "status": 0,
        "age_ms": 0.41,
        "samples": 192804,
        "malformed": 0,
    },
    "alarms": [
        {"code": "hold", "message": "holding: tracker status <TrackerStatus.BEAM_BROKEN: 1>", "acked": True},
        {"code": "sigterm", "message": "daemon stopping: robot held", "acked": False},
    ],
    "recording": "/var/lib/rtctl/recordings/rtctl-20261212-101500-4242.csv",
    "start_blocker": None,
    "spindle": None,  # no spindle configured (the default): the daemon reports null
    "telemetry": None,  # MQTT off (the default)
    "path_dirs": ["/var/lib/rtctl/paths"],  # where load takes files from
}

# The same with a spindle drive and MQTT configured: what the daemon reports for each then.
EXAMPLE_STATUS_SPINDLE_MQTT: dict[str, Any] = {
    **EXAMPLE_STATUS,
    "spindle": {
        "connected": True,
        "reconnects": 0,
        "outages": 0,
        "last_error": None,
        "speed_rpm": 998.0,
        "setpoint_rpm": 1000.0,
        "running": True,
        "fault": False,
        "fault_code": 0,
    },
    "telemetry": {"connected": True, "reconnects": 0, "outages": 0, "last_error": None, "dropped": 0},
}


class FakeSource:
    def __init__(self, status: dict[str, Any] | None = None) -> None:
        self.status: dict[str, Any] = copy.deepcopy(EXAMPLE_STATUS if status is None else status)
        self.down = False
        self.calls: list[tuple[str, dict[str, Any]]] = []

    @property
    def label(self) -> str:
        return "/run/rtctl/rtctl.sock (fake)"

    async def call(self, cmd: str, timeout_s: float, **args: Any) -> dict[str, Any]:
        if self.down:
            raise Unreachable("connection refused (daemon not running)")
        self.calls.append((cmd, args))
        if cmd == "status":
            return copy.deepcopy(self.status)
        if cmd == "load":
            self.status["path"] = args.get("path")
            self.status["state"] = "idle"
            return {"ok": True, "state": "idle"}
        try:
            target = next_state(State(self.status.get("state", "idle")), cmd)
        except (SafetyError, ValueError) as exc:
            return {"ok": False, "error": str(exc)}
        if cmd == "ack":
            for a in self.status.get("alarms", []):
                a["acked"] = True
        self.status["state"] = target.value
        return {"ok": True, "state": target.value}


def widget_text(widget: Static) -> str:
    """What a Static shows, as plain text (tests read the screen, not the app's attributes)."""
    console = Console(width=200, record=True, file=io.StringIO(), color_system=None)
    content = widget.content
    console.print(content.plain if isinstance(content, Content) else content)
    return console.export_text()


async def wait_until(pilot: Pilot[Any], pred: Callable[[], object], timeout_s: float, what: str) -> None:
    """Let the app run until ``pred()`` holds; fail with what the app last saw if it never does."""
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            app = pilot.app
            raise AssertionError(
                f"timed out after {timeout_s} s waiting for {what}; "
                f"commands {getattr(app, 'command_log', None)}, status {getattr(app, 'status', None)}"
            )
        await pilot.pause(0.05)
