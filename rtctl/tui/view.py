"""Status reply → Rich renderables, with no Textual in sight (so it is testable on its own).

The daemon's ``status`` reply grows over time (spindle, latency percentiles, …) and an older or
newer daemon may lack a field or send it in another type.  Every accessor here is therefore
total: a missing, null, wrongly typed or non-finite value renders as "—", never raises, and any
top-level field this module does not know is listed verbatim by :func:`extras_table`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from rich.table import Table
from rich.text import Text

from rtctl.drivers.tracker import TrackerStatus

DASH = "—"

# Colour per daemon state: motion states stand out, FAULT is impossible to miss.
STATE_STYLE = {
    "idle": "bold white on grey30",
    "armed": "bold black on cyan",
    "running": "bold black on green",
    "hold": "bold black on yellow",
    "done": "bold white on blue",
    "fault": "bold white on red",
}

KNOWN_FIELDS = frozenset(
    {
        "ok",
        "state",
        "phase",
        "progress",
        "path",
        "robot_connected",
        "cycles",
        "robot_late_count",
        "rsi_restarts",
        "replies",
        "reply_watch",
        "error_mm",
        "correction_total",
        "last_processing_us",
        "max_processing_us",
        "link",
        "tracker",
        "spindle",
        "alarms",
        "recording",
        "start_blocker",
        "path_dirs",  # not shown: where the load dialog starts (app.py, action_load)
    }
)


def num(v: object) -> float | None:
    """A finite number, or None (bools are not numbers here: True would read as 1.0 mm)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def fmt(v: object, spec: str = ".3f", unit: str = "") -> str:
    f = num(v)
    if f is None:
        return DASH
    return f"{f:{spec}}{' ' + unit if unit else ''}"


def mapping(v: object) -> Mapping[str, Any]:
    return v if isinstance(v, Mapping) else {}


def flag(v: object, yes: str = "yes", no: str = "no") -> Text:
    if v is True:
        return Text(yes, style="green")
    if v is False:
        return Text(no, style="bold red")
    return Text(DASH, style="dim")


def state_text(status: Mapping[str, Any]) -> Text:
    state = str(status.get("state") or "unknown")
    t = Text(f" {state.upper()} ", style=STATE_STYLE.get(state, "bold white on magenta"))
    phase = status.get("phase")
    if isinstance(phase, str) and phase != "none":
        t.append(f"  phase {phase}", style="bold")
    return t


def _grid(label_width: int = 9) -> Table:
    """Label/value grid.  Cells never wrap, so a table is exactly ``row_count`` lines high: the app
    relies on that to repaint a panel without a full layout pass (most of a refresh's cost).
    Labels keep their width on a narrow panel; the value is cut with an ellipsis instead."""
    g = Table.grid(padding=(0, 1))
    g.add_column(style="dim", no_wrap=True, min_width=label_width)
    g.add_column(no_wrap=True, overflow="ellipsis")
    return g


def rows_of(r: object) -> int:
    """Screen lines a renderable from this module takes (see _grid)."""
    return r.row_count if isinstance(r, Table) else 1


def _short(v: object, limit: int = 60) -> str:
    """Paths are long; the tail (file name) is what the operator recognises."""
    if not isinstance(v, str) or not v:
        return DASH
    return v if len(v) <= limit else "…" + v[-(limit - 1) :]


def job_table(status: Mapping[str, Any]) -> Table:
    g = _grid()
    g.add_row("path", _short(status.get("path")))
    g.add_row("robot", flag(status.get("robot_connected"), "connected", "NOT CONNECTED"))
    # The daemon only evaluates the blocker while ARMED; elsewhere "no blocker" means nothing.
    blocker = status.get("start_blocker")
    if blocker:
        start = Text(f"blocked: {blocker}", style="yellow")
    elif status.get("state") == "armed":
        start = Text("ready to start (s)", style="green")
    else:
        start = Text(DASH, style="dim")
    g.add_row("start", start)
    n = unacked(status.get("alarms"))
    g.add_row("alarms", Text(f"{n} unacknowledged (k)", style="bold red") if n else Text("none", style="dim"))
    g.add_row("recording", _short(status.get("recording"), 48))
    return g


def correction_table(v: object) -> Table:
    """Total correction sent so far: X Y Z in mm, A B C in degrees (rotations about Z, Y, X)."""
    vals = list(v) if isinstance(v, list | tuple) else []
    vals += [None] * (6 - len(vals))
    g = _grid(label_width=1)
    g.add_column(style="dim", no_wrap=True)
    g.add_column(no_wrap=True, overflow="ellipsis")
    for i, (lin, rot) in enumerate(zip("XYZ", "ABC")):
        g.add_row(lin, fmt(vals[i], "+.3f", "mm"), rot, fmt(vals[i + 3], "+.4f", "°"))
    return g


def cycle_table(status: Mapping[str, Any]) -> Table:
    link = mapping(status.get("link"))
    g = _grid(label_width=11)
    g.add_row("processing", f"last {fmt(status.get('last_processing_us'), '.0f', 'µs')}")
    g.add_row("", f"max  {fmt(status.get('max_processing_us'), '.0f', 'µs')}")
    late = num(status.get("robot_late_count"))
    g.add_row("robot late", Text(fmt(late, ".0f"), style="bold red" if late else ""))
    restarts = num(status.get("rsi_restarts"))
    if restarts:  # the robot switched RSI on again (its Timeout, or the operator): worth a line
        g.add_row("RSI restarts", Text(fmt(restarts, ".0f"), style="bold yellow"))
    watch = mapping(status.get("reply_watch"))
    if num(watch.get("stalls")):  # the event loop stalled and the watch answered: worth a line
        longest = fmt(watch.get("longest_stall_ms"), ".0f", "ms")
        stalls = f"{fmt(watch.get('stalls'), '.0f')}, longest {longest}"
        g.add_row("loop stalls", Text(stalls, style="bold red"))
    g.add_row("cycles", fmt(status.get("cycles"), ".0f"))
    g.add_row("rx / tx", f"{fmt(link.get('received'), '.0f')} / {fmt(link.get('replied'), '.0f')}")
    bad = {k: v for k, v in link.items() if k not in ("received", "replied") and num(v)}
    g.add_row("link errors", Text(_kv(bad), style="bold red") if bad else Text("none", style="dim"))
    return g


def tracker_bits(v: object) -> Text:
    f = num(v)
    if f is None:
        return Text(DASH, style="dim")
    bits = int(f)
    if bits == 0:
        return Text("OK (locked)", style="green")
    names = [m.name or "?" for m in TrackerStatus if m.value and bits & m.value]
    unknown = bits & ~sum(m.value for m in TrackerStatus)
    if unknown:
        names.append(f"0x{unknown:x}")
    style = "yellow" if TrackerStatus(bits & 0x0F).usable else "bold red"
    return Text(" | ".join(names), style=style)


def tracker_table(v: object) -> Table:
    g = _grid()
    if not isinstance(v, Mapping):
        g.add_row("", Text("no tracker configured", style="dim"))
        return g
    if v.get("used") is False:
        # Feedback off (a dry run): say so first, so nobody reads the numbers as closed loop.  Cells
        # never wrap (see _grid), so the verdict and the cause get short rows of their own and the
        # daemon's detail ("feedback off; <detail>") the next, cut with an ellipsis if narrow.
        head, _, why = str(v.get("not_used") or "feedback off").partition("; ")
        g.add_row("use", Text("NOT USED", style="bold yellow"))
        g.add_row("why", Text(head, style="yellow"))
        if why and why != "recorded only":
            g.add_row("", Text(why, style="yellow"))
        if v.get("open_loop"):
            g.add_row("plan", Text(str(v["open_loop"]), style="yellow"))
        if "samples" not in v:
            return g  # no tracker opened at all
    g.add_row("link", flag(v.get("connected"), "connected", "DISCONNECTED"))
    outage_row(g, v)
    g.add_row("status", tracker_bits(v.get("status")))
    g.add_row("age", fmt(v.get("age_ms"), ".1f", "ms"))
    g.add_row("samples", fmt(v.get("samples"), ".0f"))
    bad = num(v.get("malformed"))
    g.add_row("malformed", Text(fmt(bad, ".0f"), style="bold red" if bad else ""))
    return g


def outage_row(g: Table, v: Mapping[str, Any]) -> None:
    """A device link's outages (drivers/link.py: every link reports these keys), once it had one."""
    n = num(v.get("outages"))
    if n:
        last = v.get("last_error") or DASH
        g.add_row("outages", Text(f"{n:.0f} ({v.get('reconnects', 0)} back), last: {last}", style="yellow"))


_LINK_KEYS = {"connected", "reconnects", "outages", "last_error"}

# Labels for the spindle fields the Modbus driver knows (drivers/spindle.py: SpindleState).
_SPINDLE_LABELS = {
    "speed_rpm": ("speed", ".0f", "rpm"),
    "setpoint_rpm": ("setpoint", ".0f", "rpm"),
}


def spindle_table(v: object) -> Table:
    g = _grid()
    if not isinstance(v, Mapping):
        g.add_row("", Text("not reported", style="dim"))
        return g
    for key, (label, spec, unit) in _SPINDLE_LABELS.items():
        if key in v:
            g.add_row(label, fmt(v[key], spec, unit))
    for key in ("connected", "running", "at_speed"):
        if key in v:
            g.add_row(key.replace("_", " "), flag(v[key]))
    if "fault" in v:
        fault = v["fault"]
        code = v.get("fault_code")
        if fault is None:  # connected but no reading yet: unknown is not "no fault"
            g.add_row("fault", Text(DASH, style="dim"))
        else:
            g.add_row(
                "fault", Text(f"FAULT {code}" if fault else "none", style="bold red" if fault else "dim")
            )
    outage_row(g, v)
    shown = {*_SPINDLE_LABELS, *_LINK_KEYS, "running", "at_speed", "fault", "fault_code"}
    for key, val in v.items():
        if key not in shown:
            g.add_row(str(key), _scalar(val))
    return g


def alarm_rows(v: object) -> list[tuple[str, str, str]]:
    """(code, message, acked) per alarm, newest first: the newest is what the operator acts on."""
    rows = []
    for a in v if isinstance(v, list) else []:
        a = mapping(a)
        acked = a.get("acked")
        rows.append((str(a.get("code", "?")), str(a.get("message", "")), "yes" if acked else "NO"))
    return rows[::-1]


def unacked(v: object) -> int:
    return sum(1 for a in (v if isinstance(v, list) else []) if not mapping(a).get("acked"))


def _scalar(v: object) -> str:
    if v is None:
        return DASH
    if isinstance(v, float):
        return fmt(v, ".4g")
    return str(v)


def _kv(m: Mapping[str, Any]) -> str:
    return "  ".join(f"{k} {_scalar(val)}" for k, val in m.items())


def extras_table(status: Mapping[str, Any]) -> Table | None:
    """Fields a newer daemon sends that this TUI has no panel for (e.g. latency percentiles).

    Null ones are left out: a daemon reports a feature it has switched off (``"telemetry":
    null``) that way, and a permanent "—" line would only push the alarms down."""
    extra = {k: v for k, v in status.items() if k not in KNOWN_FIELDS and v is not None}
    if not extra:
        return None
    g = _grid()
    for k, v in extra.items():
        g.add_row(str(k), _kv(v) if isinstance(v, Mapping) else _scalar(v))
    return g
