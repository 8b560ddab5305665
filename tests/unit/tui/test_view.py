"""The status → text layer: every field may be missing, null or of the wrong type."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from rtctl.tui import view
from rtctl.tui.fake import EXAMPLE_STATUS


def text(renderable: object) -> str:
    c = Console(width=160, record=True, file=io.StringIO(), color_system=None)
    c.print(renderable)
    return c.export_text()


@pytest.mark.parametrize("v", [None, "1.0", True, float("nan"), float("inf"), [1], {}])
def test_num_rejects_what_is_not_a_finite_number(v: object) -> None:
    assert view.num(v) is None
    assert view.fmt(v) == view.DASH


def test_fmt_units() -> None:
    assert view.fmt(0.02314, ".3f", "mm") == "0.023 mm"
    assert view.fmt(3, ".0f") == "3"


def test_tracker_bits_decode_names_and_unknown_bits() -> None:
    assert text(view.tracker_bits(0)).strip() == "OK (locked)"
    assert text(view.tracker_bits(1)).strip() == "BEAM_BROKEN"
    assert text(view.tracker_bits(0x04 | 0x08)).strip() == "SPEED_WARNING | INVALID_6D"
    assert "0x40" in text(view.tracker_bits(0x41))
    assert text(view.tracker_bits(None)).strip() == view.DASH


@pytest.mark.parametrize(
    "status",
    [
        {},
        {"state": None, "progress": "half", "tracker": "yes", "alarms": "none", "link": [1, 2]},
        {"correction_total": [1.0], "alarms": [None, 3, {"code": 1}], "spindle": 7, "cycles": True},
        {k: None for k in EXAMPLE_STATUS},
    ],
)
def test_every_table_survives_odd_statuses(status: dict[str, object]) -> None:
    out = "".join(
        text(r)
        for r in (
            view.state_text(status),
            view.job_table(status),
            view.correction_table(status.get("correction_total")),
            view.cycle_table(status),
            view.tracker_table(status.get("tracker")),
            view.spindle_table(status.get("spindle")),
        )
    )
    assert view.DASH in out
    view.alarm_rows(status.get("alarms"))
    view.extras_table(status)


def test_spindle_fields_and_unknown_spindle_fields() -> None:
    out = text(
        view.spindle_table(
            {
                "speed_rpm": 11990.4,
                "setpoint_rpm": 12000,
                "running": True,
                "fault": True,
                "fault_code": 17,
                "at_speed": False,
                "temperature_c": 41.5,
            }
        )
    )
    assert "11990 rpm" in out and "12000 rpm" in out
    assert "FAULT 17" in out and "temperature_c" in out and "41.5" in out
    assert "not reported" in text(view.spindle_table(None))
    unknown = text(view.spindle_table({"connected": False, "speed_rpm": None, "fault": None}))
    assert "none" not in unknown and "no" in unknown  # link down; fault unknown, not "none"


def test_a_link_that_had_an_outage_says_how_many_and_why_in_both_panels() -> None:
    link = {"connected": True, "reconnects": 2, "outages": 3, "last_error": "connection refused"}
    for table in (view.tracker_table, view.spindle_table):
        out = text(table(link))
        assert "outages" in out and "3 (2 back), last: connection refused" in out
        assert "outages" not in text(table({**link, "outages": 0}))  # a quiet link: no line
        assert "last_error" not in out and "reconnects" not in out  # no raw key rows


def test_unknown_top_level_fields_are_listed_not_dropped() -> None:
    status = dict(EXAMPLE_STATUS, latency_us={"p50": 210.0, "p99": 612.0}, uptime_s=12)
    out = text(view.extras_table(status))
    assert "latency_us" in out and "p99 612" in out and "uptime_s" in out
    assert view.extras_table(EXAMPLE_STATUS) is None
    assert view.extras_table(dict(EXAMPLE_STATUS, telemetry=None)) is None  # a feature switched off


def test_alarms_newest_first_and_unacked_count() -> None:
    rows = view.alarm_rows(EXAMPLE_STATUS["alarms"])
    assert [r[0] for r in rows] == ["sigterm", "hold"]
    assert rows[0][2] == "NO"
    assert view.unacked(EXAMPLE_STATUS["alarms"]) == 1


def test_start_line_depends_on_state() -> None:
    assert "ready to start" in text(view.job_table({"state": "armed", "start_blocker": None}))
    blocked = text(view.job_table({"state": "armed", "start_blocker": "no tracker sample yet"}))
    assert "blocked: no tracker sample yet" in blocked
    assert "ready" not in text(view.job_table({"state": "running", "start_blocker": None}))


def test_rsi_restarts_show_only_once_the_robot_has_restarted_rsi() -> None:
    assert "RSI restarts" not in text(view.cycle_table(EXAMPLE_STATUS))
    out = text(view.cycle_table(dict(EXAMPLE_STATUS, rsi_restarts=3)))
    assert "RSI restarts 3" in out
