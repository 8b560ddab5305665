"""What every device link shares (drivers/link.py): the supervisor, its backoff and outage log, the
counters, the config check and the log throttle, on a scripted session and an injected clock.  Each
link's own reconnect test (tests/unit/drivers, test_telemetry.py) runs it against a real peer."""

from __future__ import annotations

import asyncio
import logging

import pytest

from rtctl.configcheck import validated
from rtctl.drivers.ads_tracker import AdsTrackerConfig
from rtctl.drivers.at960 import AT960Config
from rtctl.drivers.link import Backoff, LogThrottle, SupervisedLink
from rtctl.drivers.modbus_spindle import SpindleConfig
from rtctl.errors import ConfigError, TrackerError
from rtctl.runtime.telemetry import MqttConfig

WHAT = "fake link at 127.0.0.1:1"


class ScriptedLink(SupervisedLink):
    """Each session runs the next step of ``script``: "up" comes up and runs until :attr:`lose` is
    set, "bug" raises a ValueError, "hang" never connects nor fails, anything else is refused with
    that reason.  Time is fake: each backoff sleep is recorded and advances the clock."""

    def __init__(self, script: list[str]) -> None:
        super().__init__(WHAT, Backoff(0.1, 1.0))
        self.script = script
        self.sessions = self.cleaned_up = 0
        self.lose = asyncio.Event()
        self.now_s = 100.0
        self.sleeps: list[float] = []
        self.clock = lambda: self.now_s
        self.sleep = self._fake_sleep

    async def _fake_sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now_s += s
        await asyncio.sleep(0)

    async def _session(self) -> None:
        self.sessions += 1
        try:
            step = self.script.pop(0) if self.script else "hang"
            if step == "up":
                self._up()
                await self.lose.wait()
                self.lose.clear()
                raise ConnectionResetError("peer closed")
            if step == "bug":
                raise ValueError("a bug, not an outage")
            if step == "hang":
                await asyncio.Event().wait()
            raise ConnectionRefusedError(step)
        finally:
            self.cleaned_up += 1


class RequiredLink(ScriptedLink):
    required_at_start = True
    start_error = TrackerError


async def until(pred: object, max_steps: int = 10_000) -> None:
    """Let the supervisor run (fake sleeps only yield) until ``pred()``; bounded."""
    for _ in range(max_steps):
        if pred():  # type: ignore[operator]
            return
        await asyncio.sleep(0)
    raise AssertionError("condition not met")


def other_tasks() -> set[asyncio.Task[object]]:
    return asyncio.all_tasks() - {asyncio.current_task()}  # type: ignore[operator]


async def test_one_warning_per_outage_and_one_line_when_back_with_the_outage_duration(
    caplog: pytest.LogCaptureFixture,
) -> None:
    link = ScriptedLink(["refused"] * 4 + ["up"] + ["refused"] * 6 + ["up"])
    with caplog.at_level(logging.INFO, logger=__name__):
        async with link:
            await until(lambda: link.connected)
            link.lose.set()
            await until(lambda: link.connected and not link.script)
            status = link.link_status()
    lines = [(r.levelname, r.getMessage()) for r in caplog.records]
    assert lines == [
        ("WARNING", f"{WHAT} down (refused); retrying with backoff"),
        ("INFO", f"{WHAT} back after 1.5 s down"),  # 0.1 + 0.2 + 0.4 + 0.8
        ("WARNING", f"{WHAT} down (peer closed); retrying with backoff"),
        ("INFO", f"{WHAT} back after 4.5 s down"),
    ]
    # The first up (after an outage at start) is not a reconnect; the second is.
    assert status == {"connected": True, "reconnects": 1, "outages": 2, "last_error": "refused"}
    assert link.sessions == link.cleaned_up == 12


async def test_the_backoff_doubles_to_its_max_and_starts_again_after_a_success() -> None:
    link = ScriptedLink(["refused"] * 4 + ["up"] + ["refused"] * 6 + ["up"])
    async with link:
        await until(lambda: link.connected)
        link.lose.set()
        await until(lambda: link.connected and not link.script)
    first_outage, after_the_success = link.sleeps[:4], link.sleeps[4:]
    assert first_outage == [0.1, 0.2, 0.4, 0.8]
    assert after_the_success == [0.1, 0.2, 0.4, 0.8, 1.0, 1.0, 1.0]


async def test_leaving_the_block_cancels_the_session_and_leaves_no_task_behind() -> None:
    link = ScriptedLink(["up"])
    async with link:
        await until(lambda: link.connected)
        assert {t.get_name() for t in other_tasks()} == {f"link {WHAT}"}
    assert not link.connected and link.sessions == link.cleaned_up == 1
    assert other_tasks() == set()
    link = ScriptedLink(["refused"])  # leaving while it retries: the same
    async with link:
        await until(lambda: link.sessions == 2)
    assert link.cleaned_up == 2 and other_tasks() == set()


async def test_a_link_required_at_start_raises_its_error_and_does_not_retry() -> None:
    link = RequiredLink(["refused"])
    with pytest.raises(TrackerError, match=f"^{WHAT}: refused$") as info:
        async with link:
            pass
    assert isinstance(info.value.__cause__, ConnectionRefusedError)
    assert link.sessions == link.cleaned_up == 1 and link.link.outages == 0
    assert other_tasks() == set()


async def test_a_link_required_at_start_that_never_answers_is_given_up_in_time() -> None:
    link = RequiredLink(["hang"])
    link.start_timeout_s = 0.05
    with pytest.raises(TrackerError, match=f"^{WHAT}: no answer within 0.05 s$"):
        async with link:
            pass
    assert link.cleaned_up == 1 and other_tasks() == set()


async def test_a_bug_in_a_session_is_raised_not_retried() -> None:
    link = ScriptedLink(["bug"])
    with pytest.raises(BaseExceptionGroup) as info:
        async with link:
            await asyncio.sleep(5.0)  # the TaskGroup cancels this at once
    assert info.group_contains(ValueError, match="a bug")  # type: ignore[attr-defined]
    assert link.sessions == 1 and link.sleeps == []


def test_the_throttle_logs_once_per_interval_per_message_and_counts_the_rest(
    caplog: pytest.LogCaptureFixture,
) -> None:
    now = [0.0]
    throttle = LogThrottle(logging.getLogger(__name__), interval_s=1.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger=__name__):
        for i in range(1000):  # 1 kHz of bad lines for one second
            now[0] = i * 1e-3
            throttle.warning("bad line %r", i)
            if i == 500:
                throttle.warning("other trouble")  # not hidden by the flood
        now[0] = 1.0
        throttle.warning("bad line %r", 1000)
    assert [r.getMessage() for r in caplog.records] == [
        "bad line 0",
        "other trouble",
        "bad line 1000 (999 similar suppressed)",
    ]


@pytest.mark.parametrize(
    ("make", "section"),
    [
        (lambda **kw: validated(AT960Config(**kw), prefix="tracker.at960"), "tracker.at960"),
        (lambda **kw: validated(AdsTrackerConfig(**kw), prefix="tracker.ads"), "tracker.ads"),
        (lambda **kw: SpindleConfig(**kw).validate(), "spindle.modbus"),
        (lambda **kw: MqttConfig(**kw).validate(), "mqtt"),
    ],
)
@pytest.mark.parametrize(
    ("kw", "says"),
    [
        (
            {"reconnect_min_s": 2.0, "reconnect_max_s": 1.0},
            "{s}.reconnect_max_s: must be >= {s}.reconnect_min_s = 2 (got 1.0)",
        ),
        ({"reconnect_min_s": 0.0}, "{s}.reconnect_min_s: must be > 0 (got 0.0)"),
        ({"reconnect_max_s": float("nan")}, "{s}.reconnect_max_s: must be >= {s}.reconnect_min_s"),
    ],
)
def test_every_link_refuses_a_bad_backoff_naming_its_key(make, section: str, kw: dict, says: str) -> None:  # type: ignore[no-untyped-def]
    # The ADS tracker and MQTT took a maximum below the minimum before the check was shared.
    with pytest.raises(ConfigError) as info:
        make(**kw)
    assert says.format(s=section) in str(info.value)
