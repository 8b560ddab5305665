"""The TUI's example status (its tests and snapshots) has exactly the daemon's status keys."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from rtctl.drivers.rsi import RsiLink, builder_for
from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.drivers.tracker import Tracker, TrackerSample, TrackerStatus
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.daemon import Daemon
from rtctl.tui.fake import EXAMPLE_STATUS


class OneSampleTracker(Tracker):
    async def _open(self) -> None: ...
    async def _close(self) -> None: ...


def key_tree(v: Any) -> Any:
    """The shape of a status: dict keys all the way down, list items by their first element."""
    if isinstance(v, dict):
        return {k: key_tree(x) for k, x in v.items()}
    if isinstance(v, list) and v and isinstance(v[0], dict):
        return [key_tree(v[0])]
    return "value"  # a number, a string or null: the TUI copes with each (test_view)


async def test_example_status_has_exactly_the_keys_of_the_daemons_status() -> None:
    cfg = Config()
    cfg = replace(cfg, robot=replace(cfg.robot, model="none"))  # the status has no robot-model key
    tracker = OneSampleTracker()
    tracker.connected = True
    tracker._publish(TrackerSample(0, 0.0, 0.0, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), TrackerStatus.OK))
    daemon = Daemon(cfg)
    ctl = Controller(cfg, tracker)
    daemon.controller = ctl
    daemon.link = RsiLink(
        "127.0.0.1",
        0,
        "127.0.0.1",
        ctl.cycle,
        ctl.hold_correction,
        builder_for("ImFree", "cartesian", "RKorr", "AK", False, None),
    )
    ctl.cycle(RobotPacket(4, (0.0,) * 6), 1)  # type: ignore[arg-type]
    ctl.raise_alarm("hold", "an alarm, so that the alarm list has its item shape")
    real = await daemon.handle({"cmd": "status"})
    assert real["ok"] is True
    assert key_tree(EXAMPLE_STATUS) == key_tree(real)


async def test_a_refused_command_names_its_code_in_the_reply() -> None:
    """What the API promises a client (rtctl/api.py): a refusal says why in a word."""
    cfg = replace(Config(), robot=replace(Config().robot, model="none"))
    daemon = Daemon(cfg)
    daemon.controller = Controller(cfg, OneSampleTracker())
    assert await daemon.handle({"cmd": "arm"}) == {"ok": False, "error": "no path loaded", "code": "no_path"}
    resume = await daemon.handle({"cmd": "resume"})
    assert (
        resume["ok"] is False and resume["code"] == "state" and "not allowed in state idle" in resume["error"]
    )
