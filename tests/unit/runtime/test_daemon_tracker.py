"""Which tracker the daemon opens: feedback off runs without one, feedback on refuses without one."""

from __future__ import annotations

import io
from contextlib import AsyncExitStack
from dataclasses import replace

import pytest
from rich.console import Console

from rtctl.drivers.at960 import AT960Config
from rtctl.errors import TrackerError
from rtctl.runtime.config import Config, TrackerLinkConfig
from rtctl.runtime.daemon import open_tracker
from rtctl.testing.procs import free_port
from rtctl.tui import view


def config(feedback: bool, backend: str = "at960") -> Config:
    """Defaults, with an AT960 on a loopback port nobody listens on (connection refused at once)."""
    base = Config()
    tracker = TrackerLinkConfig(backend=backend, at960=AT960Config(port=free_port(), connect_timeout_s=1.0))  # type: ignore[arg-type]
    return replace(base, tracker=tracker, control=replace(base.control, feedback=feedback))


async def test_feedback_on_without_a_tracker_is_refused_naming_it() -> None:
    cfg = config(feedback=True)
    async with AsyncExitStack() as stack:
        with pytest.raises(TrackerError, match=f"AT960 at 127.0.0.1:{cfg.tracker.at960.port}"):
            await open_tracker(cfg, stack)


async def test_feedback_off_without_a_tracker_runs_and_says_why() -> None:
    cfg = config(feedback=False)
    async with AsyncExitStack() as stack:
        tracker, unused = await open_tracker(cfg, stack)
    assert tracker is None
    assert unused is not None and unused.startswith("feedback off")
    assert f"127.0.0.1:{cfg.tracker.at960.port}" in unused


@pytest.mark.parametrize(
    ("feedback", "expected"), [(True, None), (False, "feedback off; no tracker configured")]
)
async def test_backend_none(feedback: bool, expected: str | None) -> None:
    async with AsyncExitStack() as stack:
        assert await open_tracker(config(feedback, backend="none"), stack) == (None, expected)


def render(v: object) -> str:
    c = Console(width=120, record=True, file=io.StringIO(), color_system=None)
    c.print(view.tracker_table(v))
    return c.export_text()


def test_tui_says_the_tracker_is_not_used() -> None:
    out = render(
        {"used": False, "not_used": "feedback off; AT960 at 127.0.0.1:5: refused", "connected": False}
    )
    assert "NOT USED" in out and "feedback off" in out and "AT960 at 127.0.0.1:5: refused" in out
    assert "DISCONNECTED" not in out  # no link was ever wanted: not an alarm
    recorded = render(
        {"used": False, "not_used": "feedback off; recorded only", "connected": True, "samples": 9}
    )
    assert "NOT USED" in recorded and "feedback off" in recorded and "connected" in recorded
    assert "NOT USED" not in render({"used": True, "connected": True, "samples": 9})
