"""``rtctl tui``: the operator's screen for a running daemon.

Everything the TUI knows comes from the daemon's control API (rtctl/api.py) by polling
``status``; it holds no state of the cell itself, so it can be closed, restarted or run twice
without any effect on the cut.  Safety rules, in order:

* ``hold`` and ``stop`` go out at once, never behind a dialog and never blocked by what the TUI
  *thinks* the state is (its view is up to one poll old; the daemon decides).
* ``arm``, ``start`` and ``resume`` ask first: start and resume make the robot move, and arm may
  too (a daemon started with ``--path`` starts the cut by itself once armed and unblocked).
* All I/O is async with a timeout on Textual's event loop, each request in its own worker, so a
  dead, hung or restarting daemon never freezes the screen: the poller shows DAEMON UNREACHABLE
  and keeps trying; a fresh connection per request makes reconnecting automatic.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar

from rich.console import RenderableType
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.widgets import Button, DataTable, Footer, Header, ProgressBar, Sparkline, Static

from rtctl.tui import view
from rtctl.tui.screens import ConfirmScreen, LoadScreen
from rtctl.tui.source import NoReply, SocketSource, Source, Unreachable

HISTORY_LEN = 150  # tracking-error samples in the sparkline (30 s at the default 5 Hz)

# Why each confirmed command needs confirming; shown in the modal.
CONFIRM_TEXT = {
    "arm": (
        "Arm the loaded path?",
        "Arming validates the path against the robot's start pose. A daemon started with --path "
        "starts the cut by itself as soon as it is armed and nothing blocks the start.",
    ),
    "start": (
        "START the path? The robot will move.",
        "The robot approaches the first path point at approach speed, settles on the tracker, "
        "then cuts at the path's feed. Keep clear of the cell; h holds at any time.",
    ),
    "resume": (
        "RESUME the held path? The robot will move.",
        "The cut continues from where it was held. h holds again at any time.",
    ),
}


class OperatorApp(App[int]):
    TITLE = "rtctl operator"
    # Enter on a fresh screen lands on Hold: the one accidental press that is always safe.
    AUTO_FOCUS = "#btn-hold"
    HORIZONTAL_BREAKPOINTS = [(0, "-narrow"), (112, "-wide")]  # noqa: RUF012 - Textual declares it so
    CSS = """
    #banner {
        display: none; height: auto; padding: 0 1;
        background: $error; color: $text; text-style: bold;
    }
    #banner.shown { display: block; }
    .panel { border: round $primary; padding: 0 1; height: auto; }
    .panel.stale { border: round $error; color: $text-muted; }
    #top { height: auto; }
    /* Four panels side by side on a wide terminal, two by two on a narrow one. */
    #mid { layout: grid; grid-size: 4; grid-rows: auto; height: auto; }
    .-narrow #mid { grid-size: 2; }
    #state-panel { width: 3fr; }
    #error-panel { width: 2fr; }
    #state { height: 1; }
    #progress { margin: 1 0 0 0; }
    #error-spark { height: 3; margin: 1 0 0 0; }
    #extras-panel { display: none; }
    #extras-panel.shown { display: block; }
    #details { height: 1fr; }
    #alarms-panel.unacked { border: round $error; }
    #alarms { height: auto; max-height: 13; }
    #message { height: 1; padding: 0 1; }
    #message.bad { color: $error; text-style: bold; }
    #controls { height: auto; padding: 0 1; }
    #controls Button { width: auto; min-width: 0; margin: 0 1 0 0; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("h", "command('hold')", "Hold"),
        Binding("x", "command('stop')", "Stop"),
        Binding("a", "confirm('arm')", "Arm…"),
        Binding("s", "confirm('start')", "Start…"),
        Binding("r", "confirm('resume')", "Resume…"),
        Binding("k", "command('ack')", "Ack alarms"),
        Binding("l", "load", "Load path…"),
        Binding("q", "quit", "Quit"),
    ]

    def __init__(
        self,
        source: Source,
        poll_hz: float = 5.0,
        timeout_s: float = 1.0,
        command_timeout_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__()
        self.source = source
        self.poll_hz = poll_hz  # 0: no poller (tests and snapshots feed apply_status themselves)
        self.timeout_s = timeout_s
        self.command_timeout_s = command_timeout_s
        self.clock = clock
        self.status: dict[str, Any] | None = None
        self.reachable: bool | None = None  # None until the first poll answers or fails
        self.unreachable_reason = ""
        self.last_contact_s: float | None = None
        self.polls = 0
        self.history: deque[float] = deque(maxlen=HISTORY_LEN)
        self.command_log: list[str] = []  # every command outcome, for the operator's scrollback and tests
        self._poke = asyncio.Event()
        self._alarm_rows: list[tuple[str, str, str]] = []
        self._drawn: dict[str, tuple[object, int]] = {}  # panel id → (data drawn, lines high)
        self._load_default = ""
        self.base_dir = Path.cwd()  # relative path names are the operator's, so resolved from here

    # ----- layout -----
    def compose(self) -> ComposeResult:
        yield Header()
        yield Static(id="banner")
        with Horizontal(id="top"):
            with Vertical(id="state-panel", classes="panel"):
                yield Static(id="state")
                yield ProgressBar(id="progress", total=100, show_eta=False)
                yield Static(id="job")
            with Vertical(id="error-panel", classes="panel"):
                yield Static(id="error-value")
                yield Sparkline([], id="error-spark", summary_function=max)
        # Details scroll on a small terminal; state, banner, last outcome and controls never do.
        with VerticalScroll(id="details"):
            with Horizontal(id="mid"):
                yield Static(id="correction", classes="panel")
                yield Static(id="cycle", classes="panel")
                yield Static(id="tracker", classes="panel")
                yield Static(id="spindle", classes="panel")
            yield Static(id="extras-panel", classes="panel")
            with Vertical(id="alarms-panel", classes="panel"):
                yield DataTable(id="alarms", cursor_type="row", zebra_stripes=True)
        yield Static("ready", id="message")
        with Horizontal(id="controls"):
            yield Button("Hold (h)", id="btn-hold", variant="warning", compact=True)
            yield Button("Stop (x)", id="btn-stop", variant="error", compact=True)
            yield Button("Arm (a)", id="btn-arm", compact=True)
            yield Button("Start (s)", id="btn-start", variant="success", compact=True)
            yield Button("Resume (r)", id="btn-resume", variant="success", compact=True)
            yield Button("Ack (k)", id="btn-ack", compact=True)
            yield Button("Load (l)", id="btn-load", variant="primary", compact=True)
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = self.source.label
        titles = {
            "state-panel": "state",
            "error-panel": "tracking error",
            "correction": "correction (total)",
            "cycle": "cycle",
            "tracker": "tracker",
            "spindle": "spindle",
            "extras-panel": "more",
            "alarms-panel": "alarms",
        }
        for wid, title in titles.items():
            self.query_one(f"#{wid}").border_title = title
        table = self.query_one("#alarms", DataTable)
        table.add_columns("code", "message", "acked")
        self._render_status({})
        if self.poll_hz > 0:
            self.run_worker(self._poll_loop(), name="poll", group="poll", exit_on_error=False)

    # ----- polling -----
    async def _poll_loop(self) -> None:
        period_s = 1.0 / self.poll_hz
        while True:
            t0 = time.monotonic()
            try:
                reply = await self.source.call("status", self.timeout_s)
            except Unreachable as exc:
                self.apply_unreachable(str(exc))
            except Exception as exc:
                # A poller that died quietly would leave old figures up with no banner: the one
                # failure this screen must never have.  Say so and keep polling.
                self.log.error("status poll failed", exc_info=exc)
                self.apply_unreachable(f"TUI error while polling: {type(exc).__name__}: {exc}")
            else:
                self.apply_status(reply)
            self.polls += 1
            # Sleep the rest of the period, but wake at once after a command so its effect shows.
            self._poke.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._poke.wait(), max(0.0, period_s - (time.monotonic() - t0)))

    def apply_status(self, reply: Mapping[str, Any]) -> None:
        """Show one status reply (the poller's path, and the snapshot tests')."""
        if not reply.get("ok", True):
            # The daemon answered but could not give a status: reachable, yet nothing to show.
            self.apply_unreachable(f"it refused status: {reply.get('error')}", reached=True)
            return
        self.reachable = True
        self.last_contact_s = self.clock()
        self.status = dict(reply)
        err = view.num(reply.get("error_mm"))
        if err is not None:
            self.history.append(err)
        try:
            self._render_status(self.status)
        except Exception as exc:  # a status this TUI cannot draw must not take the screen down
            self.log.error("cannot render status", exc_info=exc)
            self._set_banner(f"cannot display this daemon's status: {type(exc).__name__}: {exc}")
            return
        self._set_banner(None)

    def apply_unreachable(self, reason: str, reached: bool = False) -> None:
        if reached:
            self.last_contact_s = self.clock()
        self.reachable = False
        self.unreachable_reason = reason
        ago = ""
        if self.last_contact_s is not None:
            ago = f"; figures below are stale (last contact {self.clock() - self.last_contact_s:.0f} s ago)"
        what = "DAEMON ERROR" if reached else "DAEMON UNREACHABLE"
        self._set_banner(f"{what} — {reason} — retrying{ago}")

    def _set_banner(self, text: str | None) -> None:
        banner = self.query_one("#banner", Static)
        banner.update(text or "")
        banner.set_class(text is not None, "shown")
        for panel in self.query(".panel"):
            panel.set_class(text is not None, "stale")

    # ----- drawing -----
    def _render_status(self, s: Mapping[str, Any]) -> None:
        self._put("state", (s.get("state"), s.get("phase"), bool(s)), lambda: self._state_line(s))
        self.query_one("#progress", ProgressBar).update(progress=100.0 * (view.num(s.get("progress")) or 0.0))
        keys = ("path", "robot_connected", "start_blocker", "state", "alarms", "recording")
        self._put("job", tuple(s.get(k) for k in keys), lambda: view.job_table(s))
        err = view.num(s.get("error_mm"))
        peak = max(self.history) if self.history else None
        self._put(
            "error-value",
            (err, peak),
            lambda: f"[b]{view.fmt(err, '.3f', 'mm')}[/b]   [dim]peak[/] {view.fmt(peak, '.3f', 'mm')}",
        )
        self.query_one("#error-spark", Sparkline).data = list(self.history)
        corr = s.get("correction_total")
        self._put("correction", corr, lambda: view.correction_table(corr))
        cycle_keys = (
            "last_processing_us",
            "max_processing_us",
            "robot_late_count",
            "rsi_restarts",
            "cycles",
            "link",
        )
        self._put("cycle", tuple(s.get(k) for k in cycle_keys), lambda: view.cycle_table(s))
        self._put("tracker", s.get("tracker"), lambda: view.tracker_table(s.get("tracker")))
        self._put("spindle", s.get("spindle"), lambda: view.spindle_table(s.get("spindle")))
        extras = view.extras_table(s)
        panel = self.query_one("#extras-panel", Static)
        panel.set_class(extras is not None, "shown")
        if extras is not None:
            panel.update(extras)
        self._render_alarms(s.get("alarms"))

    @staticmethod
    def _state_line(s: Mapping[str, Any]) -> RenderableType:
        return view.state_text(s) if s else "[dim]waiting for the daemon…[/]"

    def _put(self, wid: str, data: object, build: Callable[[], RenderableType]) -> None:
        """Repaint a panel only when its data changed, and re-lay-out only when its height did.

        At 5 Hz a full refresh of every panel costs about a third of a core; most polls change
        only a few numbers, which costs a repaint of those panels and nothing else.
        """
        old = self._drawn.get(wid)
        if old is not None and old[0] == data:
            return
        r = build()
        rows = view.rows_of(r)
        self.query_one(f"#{wid}", Static).update(r, layout=old is None or old[1] != rows)
        self._drawn[wid] = (data, rows)

    def _render_alarms(self, alarms: object) -> None:
        rows = view.alarm_rows(alarms)
        n = view.unacked(alarms)
        panel = self.query_one("#alarms-panel")
        panel.border_title = f"alarms — {n} unacknowledged (k)" if n else "alarms"
        panel.set_class(n > 0, "unacked")
        if rows == self._alarm_rows:
            return  # rebuilding every poll would reset the operator's cursor
        self._alarm_rows = rows
        table = self.query_one("#alarms", DataTable)
        table.clear()
        for code, message, acked in rows:
            table.add_row(code, message, acked)

    def _set_message(self, text: str, bad: bool = False) -> None:
        msg = self.query_one("#message", Static)
        msg.update(text)
        msg.set_class(bad, "bad")

    # ----- commands -----
    def on_button_pressed(self, event: Button.Pressed) -> None:
        cmd = (event.button.id or "").removeprefix("btn-")
        if cmd in CONFIRM_TEXT:
            self.action_confirm(cmd)
        elif cmd == "load":
            self.action_load()
        elif cmd:
            self.action_command(cmd)

    def action_command(self, cmd: str, **args: Any) -> None:
        """Send now, in its own worker: a slow reply to one command never delays the next hold."""
        self._set_message(f"{cmd}: sending…")
        self.run_worker(self._send(cmd, args), group="commands", exit_on_error=False)

    def action_confirm(self, cmd: str) -> None:
        title, body = CONFIRM_TEXT[cmd]
        blocker = (self.status or {}).get("start_blocker")
        if blocker and cmd != "arm":
            body += f"\n\nThe daemon currently reports: start blocked: {blocker}"

        def answered(yes: bool | None) -> None:
            if yes:
                self.action_command(cmd)
            else:
                self._set_message(f"{cmd}: cancelled")

        self.push_screen(ConfirmScreen(title, body), answered)

    def action_load(self) -> None:
        st = self.status or {}
        # The daemon's paths/ folder, where the service reads files from, when this host has it:
        # the tree shows it and a bare name typed is taken there.  Else the TUI's directory.
        dirs = [Path(d) for d in st.get("path_dirs") or [] if isinstance(d, str)]
        root = dirs[0] if dirs and dirs[0].is_dir() else self.base_dir
        # The last file loaded, else the daemon's path, else that folder to type a name in.
        initial = self._load_default or str(st.get("path") or (f"{root}/" if root != self.base_dir else ""))

        def chosen(text: str | None) -> None:
            if not text:
                self._set_message("load: cancelled")
                return
            self._load_default = text  # absolute and checked by the dialog (screens.check_path_file)
            self.action_command("load", path=text)

        self.push_screen(LoadScreen(initial, root), chosen)

    async def _send(self, cmd: str, args: dict[str, Any]) -> None:
        # hold/stop are instant in the daemon: no reply soon means it is hung, and the operator
        # must hear that quickly.  start checks the whole path and load parses a file: allow more.
        timeout_s = self.command_timeout_s if cmd in ("hold", "stop") else 3 * self.command_timeout_s
        try:
            reply = await self.source.call(cmd, timeout_s, **args)
        except NoReply as exc:
            # Delivered, unanswered: "failed" could be false, and after a start, dangerously so.
            self._failed(cmd, f"NO REPLY ({exc}) — it may have been carried out; watch the state")
        except Unreachable as exc:
            self._failed(cmd, f"FAILED: daemon unreachable ({exc})")
        else:
            if reply.get("ok"):
                self._outcome(f"{cmd}: ok → {reply.get('state', '?')}")
            else:
                self._outcome(f"{cmd} REFUSED: {reply.get('error', 'no reason given')}", bad=True)
        self._poke.set()

    def _failed(self, cmd: str, what: str) -> None:
        text = f"{cmd} {what}"
        if cmd in ("hold", "stop"):
            text += " — use the pendant or E-stop"
        self._outcome(text, bad=True)

    def _outcome(self, text: str, bad: bool = False) -> None:
        self.command_log.append(text)
        self._set_message(text, bad)
        if bad:
            self.notify(text, severity="error", timeout=8)


# ----- CLI glue (rtctl/cli.py registers `rtctl tui` from these two names) -----
def _positive(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError("must be > 0")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = "Operator TUI for a running daemon (keys are listed in the footer; see docs/tui.md)."
    p.add_argument(
        "--socket",
        type=Path,
        help="control API socket (default: $RTCTL_SOCKET, else the first of"
        " /tmp/rtctl-$UID.sock and /run/rtctl/rtctl.sock that answers)",
    )
    p.add_argument("--poll-hz", type=_positive, default=5.0, help="status polls per second (default 5)")
    p.add_argument(
        "--timeout", type=_positive, default=1.0, help="seconds before a poll counts as unreachable (1)"
    )


def run(args: argparse.Namespace) -> int:
    from textual.logging import TextualHandler

    from rtctl.api import client_socket_paths

    # rtctl.cli configured logging to stderr, which would scribble over the screen.
    root = logging.getLogger()
    root.handlers[:] = [TextualHandler()]
    source = SocketSource(*((args.socket,) if args.socket else client_socket_paths()))
    app = OperatorApp(source, poll_hz=args.poll_hz, timeout_s=args.timeout)
    app.run()
    return app.return_code or 0
