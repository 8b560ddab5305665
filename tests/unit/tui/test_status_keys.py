"""The TUI's example status (its tests and snapshots) has exactly the daemon's status keys."""

from __future__ import annotations

import io
from dataclasses import replace
from typing import Any

from rich.console import Console

from rtctl.drivers.rsi import RsiLink, builder_for
from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.drivers.spindle import Spindle, SpindleState
from rtctl.drivers.tracker import Tracker, TrackerSample, TrackerStatus
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.daemon import Daemon
from rtctl.runtime.prepared import ReplyPreparer
from rtctl.runtime.telemetry import MqttConfig, Telemetry
from rtctl.tui import view
from rtctl.tui.fake import EXAMPLE_STATUS, EXAMPLE_STATUS_SPINDLE_MQTT


def text(renderable: object) -> str:
    c = Console(width=160, record=True, file=io.StringIO(), color_system=None)
    c.print(renderable)
    return c.export_text()


class OneSampleTracker(Tracker):
    async def _session(self) -> None: ...


def key_tree(v: Any) -> Any:
    """The shape of a status: dict keys all the way down, list items by their first element."""
    if isinstance(v, dict):
        return {k: key_tree(x) for k, x in v.items()}
    if isinstance(v, list) and v and isinstance(v[0], dict):
        return [key_tree(v[0])]
    return "value"  # a number, a string or null: the TUI copes with each (test_view)


class ReadBackSpindle(Spindle):
    """A drive whose read-back the test sets, as the Modbus backend's poll leaves it."""

    async def set_speed(self, rpm: float) -> None: ...
    async def stop(self) -> None: ...
    async def reset_fault(self) -> None: ...
    async def _session(self) -> None: ...


def daemon_with_a_cycle(cfg: Config) -> Daemon:
    """A daemon whose controller has seen one robot packet, one tracker sample and one alarm."""
    tracker = OneSampleTracker()
    tracker.connected = True
    tracker._publish(TrackerSample(0, 0.0, 0.0, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), TrackerStatus.OK))
    daemon = Daemon(cfg)
    ctl = Controller(cfg, tracker)
    daemon.controller = ctl
    builder = builder_for("ImFree", "cartesian", "RKorr", "AK", False, None)
    daemon.preparer = ReplyPreparer(ctl, builder, 0.0)
    daemon.link = RsiLink("127.0.0.1", 0, "127.0.0.1", daemon.preparer, builder)
    ctl.cycle(RobotPacket(4, (0.0,) * 6), 1)  # type: ignore[arg-type]
    ctl.raise_alarm("hold", "an alarm, so that the alarm list has its item shape")
    return daemon


CFG = replace(Config(), robot=replace(Config().robot, model="none"))  # the status has no robot-model key


async def test_example_status_has_exactly_the_keys_of_the_daemons_status() -> None:
    real = await daemon_with_a_cycle(CFG).handle({"cmd": "status"})
    assert real["ok"] is True
    assert key_tree(EXAMPLE_STATUS) == key_tree(real)


async def test_with_a_spindle_and_mqtt_the_tui_shows_every_field_the_daemon_sends() -> None:
    daemon = daemon_with_a_cycle(CFG)
    spindle = ReadBackSpindle()
    spindle.connected = True
    spindle._state = SpindleState(
        setpoint_rpm=1000.0, speed_rpm=998.0, running=True, fault=True, fault_code=0x31, t_mono_s=0.0
    )
    daemon.spindle = spindle
    daemon.telemetry = Telemetry(MqttConfig(enabled=True))  # not entered: no broker, not connected
    real = await daemon.handle({"cmd": "status"})
    assert key_tree(EXAMPLE_STATUS_SPINDLE_MQTT) == key_tree(real)
    # The spindle panel has a labelled row for each of the drive's fields, none left raw ...
    rows = text(view.spindle_table(real["spindle"])).splitlines()
    labels = [r.split()[0] for r in rows if r.strip()]
    assert labels == ["speed", "setpoint", "connected", "running", "fault"]
    assert "998 rpm" in rows[0] and "1000 rpm" in rows[1]
    assert "FAULT 49" in rows[4]  # the code with the fault (0x31)
    # ... and the telemetry link, which has no panel of its own, is listed with its fields.
    extras = text(view.extras_table(real))
    assert extras.split() == [
        *("telemetry", "connected", "False", "reconnects", "0", "outages", "0", "last_error", "—"),
        *("dropped", "0"),
    ]


async def test_a_refused_command_names_its_code_in_the_reply() -> None:
    """What the API promises a client (rtctl/api.py): a refusal says why in a word."""
    daemon = Daemon(CFG)
    daemon.controller = Controller(CFG, OneSampleTracker())
    assert await daemon.handle({"cmd": "arm"}) == {"ok": False, "error": "no path loaded", "code": "no_path"}
    resume = await daemon.handle({"cmd": "resume"})
    assert (
        resume["ok"] is False and resume["code"] == "state" and "not allowed in state idle" in resume["error"]
    )
