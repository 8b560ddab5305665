"""What every device link shares (drivers/link.py): one backoff, one config check, one warning per
outage.  Each link's own reconnect test (tests/unit/drivers, test_telemetry.py) runs it for real."""

from __future__ import annotations

import logging

import pytest

from rtctl.configcheck import validated
from rtctl.drivers.ads_tracker import AdsTrackerConfig
from rtctl.drivers.at960 import AT960Config
from rtctl.drivers.link import Backoff, OutageLog
from rtctl.drivers.modbus_spindle import SpindleConfig
from rtctl.errors import ConfigError
from rtctl.runtime.telemetry import MqttConfig


def test_the_backoff_doubles_to_its_cap_and_a_new_outage_starts_again() -> None:
    b = Backoff(0.1, 1.0)
    assert [b.next_s() for _ in range(6)] == [0.1, 0.2, 0.4, 0.8, 1.0, 1.0]
    b.reset()
    assert b.next_s() == 0.1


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


def test_an_outage_is_warned_once_however_many_retries(caplog: pytest.LogCaptureFixture) -> None:
    log = logging.getLogger("rtctl.test.link")
    out = OutageLog(log, "spindle link 127.0.0.1:5020")
    with caplog.at_level(logging.WARNING, logger="rtctl.test.link"):
        for _ in range(5):
            out.down(OSError("connection refused"))
        out.up()
        out.down(TimeoutError("no answer"))
    assert [r.getMessage() for r in caplog.records] == [
        "spindle link 127.0.0.1:5020 down (connection refused); retrying with backoff",
        "spindle link 127.0.0.1:5020 down (no answer); retrying with backoff",
    ]
