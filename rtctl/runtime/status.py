"""The daemon's ``status``: one dict, the same over the control API, MQTT and in the TUI.

Built from the running parts on every poll (the TUI polls at 5 Hz, the supervisor at 50 Hz for
MQTT), on the event loop: only reads of counters and the controller's state, no I/O.  The TUI
checks its panels against these keys (tests/unit/tui/test_status_keys.py).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from rtctl.drivers.rsi import RsiLink
from rtctl.drivers.rsi_watch import WatchCounters
from rtctl.drivers.spindle import Spindle
from rtctl.runtime.control import Controller
from rtctl.runtime.prepared import ReplyPreparer, reply_counts
from rtctl.runtime.recorder import Recorder
from rtctl.runtime.safety import State
from rtctl.runtime.telemetry import Telemetry

LINK_COUNTERS = ("received", "replied", "foreign", "malformed", "no_ipoc", "oversized", "handler_errors")


def daemon_status(
    ctl: Controller,
    link: RsiLink,
    preparer: ReplyPreparer,
    recorder: Recorder | None,
    spindle: Spindle | None,
    telemetry: Telemetry | None,
    tracker_unused: str | None,
) -> dict[str, Any]:
    now = time.monotonic()
    blocker = ctl.start_blocker() if ctl.state is State.ARMED else None
    return {
        "state": ctl.state.value,
        "phase": ctl.phase.value,
        "progress": round(ctl.progress, 4),
        "path": ctl.path.source if ctl.path else None,
        "robot_connected": ctl.robot_connected(now),  # and its RSI session steady
        "cycles": ctl.stats.cycles,
        "robot_late_count": ctl.rsi.last_delay,
        "rsi_restarts": ctl.rsi.restarts,  # robot RSI_ON calls after its first session
        # How the replies were made: prepared before their packet, or computed on arrival
        # and why (rtctl/runtime/prepared.py).
        "replies": reply_counts(preparer.counts, ctl.stats.cycles),
        # The reply path's liveness check (drivers/rsi_watch.py): how often the event loop
        # stalled with a packet waiting, and the packets the watch answered "stay still".
        "reply_watch": dataclasses.asdict(link.watch.counters if link.watch else WatchCounters()),
        "error_mm": None if ctl.stats.err_norm_mm != ctl.stats.err_norm_mm else ctl.stats.err_norm_mm,
        "correction_total": [round(float(v), 4) for v in ctl.total],
        "last_processing_us": link.counters.last_reply_ns / 1000.0,
        "max_processing_us": link.counters.max_reply_ns / 1000.0,
        "link": {k: getattr(link.counters, k) for k in LINK_COUNTERS},
        "tracker": tracker_status(ctl, tracker_unused, now),
        "alarms": [{"code": a.code, "message": a.message, "acked": a.acked} for a in ctl.alarms[-10:]],
        "recording": str(recorder.file) if recorder else None,
        "start_blocker": None if blocker is None else blocker.text,
        "spindle": spindle_status(spindle),
        "telemetry": None
        if telemetry is None
        else {**telemetry.link_status(), "dropped": telemetry.counters.dropped},
    }


def tracker_status(ctl: Controller, unused: str | None, now: float) -> dict[str, Any] | None:
    """None: no tracker and feedback on (a start is refused); ``used`` False: feedback off."""
    tr = ctl.pose_source.tracker
    out: dict[str, Any] = {"used": unused is None}
    if unused is not None:
        out["not_used"] = unused
        out["open_loop"] = open_loop(ctl)
    if tr is None:
        return None if unused is None else out | {"connected": False}
    sample = tr.latest()
    return out | {
        **tr.link_status(),  # connected, reconnects, outages, last_error: as for every link
        "status": int(sample.status) if sample else None,
        "age_ms": round(ctl.pose_source.age_ms(sample, now), 2) if sample else None,
        "samples": tr.counters.samples,
        "malformed": tr.counters.malformed,
    }


def open_loop(ctl: Controller) -> str:
    """What a cut without the tracker rests on: the robot's own accuracy, or the planned offsets."""
    planned = ctl.path.robot_offsets if ctl.path is not None else None
    if planned is None:
        return "uncompensated: the robot's own absolute accuracy is in the cut"
    return (
        f"compensated: the robot's predicted error planned into the path ({planned.get('model')}, "
        f"held out {planned.get('held_out_rms_mm')} mm RMS, offsets up to {planned.get('offset_max_mm')} mm)"
    )


def spindle_status(spindle: Spindle | None) -> dict[str, Any] | None:
    if spindle is None:
        return None
    s = spindle.state()
    return {
        **spindle.link_status(),
        "speed_rpm": s.speed_rpm if s else None,
        "setpoint_rpm": s.setpoint_rpm if s else None,
        "running": s.running if s else None,
        "fault": s.fault if s else None,
        "fault_code": s.fault_code if s else None,
    }
