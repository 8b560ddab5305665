"""The app against the in-process fake daemon: bindings, confirmation, refusals, unreachable."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from textual.widgets import DataTable, Input, Static

from rtctl.examples import thesis_cut_path
from rtctl.path import format_path
from rtctl.tui.app import OperatorApp
from rtctl.tui.fake import FakeSource, wait_until, widget_text
from rtctl.tui.screens import ConfirmScreen, LoadScreen, PathFileTree

SIZE = (120, 40)


def sent(src: FakeSource) -> list[str]:
    return [c for c, _ in src.calls if c != "status"]


async def test_hold_and_stop_go_out_at_once_without_a_dialog() -> None:
    src = FakeSource()
    app = OperatorApp(src, poll_hz=20)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, lambda: app.status is not None, 5, "first status")
        await pilot.press("h")
        await wait_until(pilot, lambda: app.command_log, 5, "hold outcome")
        assert not isinstance(app.screen, ConfirmScreen)
        assert sent(src) == ["hold"]
        assert app.command_log[-1] == "hold: ok → hold"
        await wait_until(pilot, lambda: "HOLD" in widget_text(app.query_one("#state", Static)), 5, "HOLD")
        await pilot.press("x")
        await wait_until(pilot, lambda: len(app.command_log) == 2, 5, "stop outcome")
        assert sent(src) == ["hold", "stop"]


async def test_hold_and_stop_work_while_a_confirmation_is_open() -> None:
    src = FakeSource()
    app = OperatorApp(src, poll_hz=0)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await pilot.press("a")
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("h")
        await wait_until(pilot, lambda: app.command_log, 5, "hold outcome")
        assert not isinstance(app.screen, ConfirmScreen)
        assert sent(src) == ["hold"]
        await pilot.press("r", "x")
        await wait_until(pilot, lambda: len(app.command_log) == 2, 5, "stop outcome")
        assert sent(src) == ["hold", "stop"]


async def test_start_needs_confirmation_and_cancel_is_the_default() -> None:
    src = FakeSource(dict(FakeSource().status, state="armed", phase="none"))
    app = OperatorApp(src, poll_hz=20)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await pilot.press("s")
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("enter")  # focus starts on Cancel: a stray Enter must not start a cut
        assert not isinstance(app.screen, ConfirmScreen)
        assert "start" not in sent(src)
        assert "cancelled" in widget_text(app.query_one("#message", Static))
        await pilot.press("s", "y")
        await wait_until(pilot, lambda: app.command_log, 5, "start outcome")
        assert sent(src) == ["start"]
        assert src.status["state"] == "running"


async def test_resume_and_arm_are_confirmed_buttons_too() -> None:
    src = FakeSource(dict(FakeSource().status, state="hold"))
    app = OperatorApp(src, poll_hz=0)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await pilot.click("#btn-resume")
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.click("#yes")
        await wait_until(pilot, lambda: app.command_log, 5, "resume outcome")
        assert sent(src) == ["resume"]
        await pilot.press("a")
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("n")
        assert sent(src) == ["resume"]


async def test_refusal_shows_the_daemons_reason() -> None:
    src = FakeSource()  # running: 'arm' is refused (ack is accepted in every state)
    app = OperatorApp(src, poll_hz=0)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await pilot.press("a")
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.click("#yes")
        await wait_until(pilot, lambda: app.command_log, 5, "arm outcome")
        msg = widget_text(app.query_one("#message", Static))
        assert "arm REFUSED: 'arm' is not allowed in state running (only in: armed, done, idle)" in msg


async def test_ack_marks_alarms_acknowledged_on_screen() -> None:
    src = FakeSource(dict(FakeSource().status, state="fault"))
    app = OperatorApp(src, poll_hz=20)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, lambda: app.status is not None, 5, "first status")
        table = app.query_one("#alarms", DataTable)
        assert [table.get_row_at(i)[2] for i in range(table.row_count)] == ["NO", "yes"]
        await pilot.press("k")
        await wait_until(
            pilot,
            lambda: [table.get_row_at(i)[2] for i in range(table.row_count)] == ["yes", "yes"],
            5,
            "acked",
        )
        assert app.status is not None and app.status["state"] == "idle"


def write_path(file: Path) -> Path:
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_text(format_path(thesis_cut_path()))
    return file


def load_app(tmp_path: Path) -> tuple[OperatorApp, FakeSource]:
    src = FakeSource(dict(FakeSource().status, state="idle", path=None))
    app = OperatorApp(src, poll_hz=0)
    app.base_dir = tmp_path  # the TUI's working directory, as Path.cwd() at start gives it
    return app, src


async def test_load_resolves_the_path_and_typing_it_triggers_no_command(tmp_path: Path) -> None:
    write_path(tmp_path / "hxs.path")
    app, src = load_app(tmp_path)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await pilot.press("l")
        assert isinstance(app.screen, LoadScreen)
        # 'h', 'x', 's' in a file name are letters here, not hold/stop/start.
        await pilot.press(*"hxs", "full_stop", *"path", "enter")
        await wait_until(pilot, lambda: app.command_log, 5, "load outcome")
        assert sent(src) == ["load"]
        # Relative to the TUI's directory, not the daemon's (nor this test process's).
        assert src.calls[-1][1] == {"path": str((tmp_path / "hxs.path").resolve())}
        assert Path.cwd() != tmp_path
        await pilot.press("l")
        assert app.screen.query_one(Input).value == str(tmp_path / "hxs.path")  # offered again
        await pilot.press("escape")
        assert sent(src) == ["load"]


@pytest.mark.parametrize(
    ("name", "text", "expected"),
    [
        ("missing.path", None, "missing.path: no such file"),
        ("bad.path", "format rtctl-path/1\nfeed_mm_min fast\n", "bad.path:2"),
        ("sub", "", "is a directory"),
    ],
)
async def test_a_bad_path_file_is_refused_in_the_dialog_and_never_sent(
    tmp_path: Path, name: str, text: str | None, expected: str
) -> None:
    if text == "":
        (tmp_path / name).mkdir()
    elif text is not None:
        (tmp_path / name).write_text(text)
    app, src = load_app(tmp_path)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await pilot.press("l", *name, "enter")
        await pilot.pause()
        assert isinstance(app.screen, LoadScreen)  # still open, so the name can be corrected
        error = widget_text(app.screen.query_one("#load-error", Static))
        assert error.startswith("not loaded: ") and expected in error, error
        assert str(tmp_path) in error  # names the file as resolved
        assert sent(src) == []
        await pilot.press("escape")
        assert sent(src) == []


async def test_the_tree_picks_a_path_file_and_shows_only_path_files(tmp_path: Path) -> None:
    write_path(tmp_path / "cuts" / "wall.path")
    (tmp_path / "notes.txt").write_text("not a path")
    (tmp_path / ".hidden").mkdir()
    app, src = load_app(tmp_path)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await pilot.press("l")
        tree = app.screen.query_one(PathFileTree)
        await wait_until(pilot, lambda: tree.root.children, 5, "tree loaded")
        assert [str(n.label) for n in tree.root.children] == ["cuts"]  # no .hidden, no notes.txt
        tree.focus()
        await pilot.press("down", "enter")  # the root is line 0; expand "cuts"
        await wait_until(pilot, lambda: tree.root.children[0].children, 5, "cuts expanded")
        assert [str(n.label) for n in tree.root.children[0].children] == ["wall.path"]
        await pilot.press("down", "enter")
        await wait_until(pilot, lambda: app.command_log, 5, "load outcome")
        assert not isinstance(app.screen, LoadScreen)
        assert src.calls[-1] == ("load", {"path": str(tmp_path / "cuts" / "wall.path")})


async def test_the_dialog_starts_in_the_daemons_paths_folder(tmp_path: Path) -> None:
    paths = tmp_path / "state" / "paths"  # the service's <data>/paths, which the status names
    write_path(paths / "part.path")
    write_path(tmp_path / "elsewhere.path")
    src = FakeSource(dict(FakeSource().status, state="idle", path=None, path_dirs=[str(paths)]))
    app = OperatorApp(src, poll_hz=0)
    app.base_dir = tmp_path
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        app.apply_status(src.status)  # the poller's first reply
        await pilot.press("l")
        assert app.screen.query_one(Input).value == f"{paths}/"
        tree = app.screen.query_one(PathFileTree)
        await wait_until(pilot, lambda: tree.root.children, 5, "tree loaded")
        assert [str(n.label) for n in tree.root.children] == ["part.path"]
        await pilot.press("ctrl+u", *"part.path", "enter")  # a bare name: taken in that folder
        await wait_until(pilot, lambda: app.command_log, 5, "load outcome")
        assert src.calls[-1] == ("load", {"path": str(paths / "part.path")})


async def test_unreachable_banner_keeps_the_screen_alive_and_recovers() -> None:
    src = FakeSource()
    app = OperatorApp(src, poll_hz=20)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        banner = app.query_one("#banner", Static)
        await wait_until(pilot, lambda: app.reachable, 5, "reachable")
        assert not banner.has_class("shown")
        src.down = True
        await wait_until(pilot, lambda: app.reachable is False, 5, "unreachable")
        assert banner.has_class("shown") and banner.display
        assert "DAEMON UNREACHABLE" in widget_text(banner)
        assert "RUNNING" in widget_text(app.query_one("#state", Static))  # last figures, marked stale
        assert app.query_one("#state-panel").has_class("stale")
        await pilot.press("h")
        await wait_until(pilot, lambda: app.command_log, 5, "hold outcome")
        assert "hold FAILED: daemon unreachable" in app.command_log[-1]
        assert "pendant" in app.command_log[-1]
        src.down = False
        await wait_until(pilot, lambda: app.reachable, 5, "reconnected")
        assert not banner.has_class("shown")
        assert not app.query_one("#state-panel").has_class("stale")


async def test_a_status_it_cannot_draw_does_not_crash_the_app(monkeypatch: object) -> None:
    src = FakeSource()
    app = OperatorApp(src, poll_hz=0)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        app.apply_status({"state": 3, "alarms": {"x": 1}, "correction_total": "big", "error_mm": "1"})
        await pilot.pause()
        app.apply_status({"ok": False, "error": "busy"})
        await pilot.pause()
        assert "DAEMON ERROR — it refused status: busy" in widget_text(app.query_one("#banner", Static))
        app.apply_status(src.status)
        await pilot.pause()
        assert not app.query_one("#banner").has_class("shown")


async def test_a_source_that_raises_something_unexpected_shows_a_banner_and_polling_goes_on() -> None:
    class Buggy(FakeSource):
        fail = True

        async def call(self, cmd: str, timeout_s: float, **args: object) -> dict[str, object]:
            if self.fail:
                raise KeyError("surprise")
            return await super().call(cmd, timeout_s, **args)

    src = Buggy()
    app = OperatorApp(src, poll_hz=20)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, lambda: app.reachable is False, 5, "banner")
        assert "TUI error while polling: KeyError" in widget_text(app.query_one("#banner", Static))
        src.fail = False
        await wait_until(pilot, lambda: app.reachable, 5, "polling resumed")


async def test_sparkline_keeps_recent_errors_only() -> None:
    app = OperatorApp(FakeSource(), poll_hz=0)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        for i in range(400):
            app.apply_status({"state": "running", "error_mm": i / 1000})
        app.apply_status({"state": "idle", "error_mm": None})  # no error outside a run: no point
        await pilot.pause()
        assert len(app.history) == 150 and app.history[-1] == 0.399
        assert "0.399 mm" in widget_text(app.query_one("#error-value", Static))
        assert "—" in widget_text(app.query_one("#error-value", Static)).split("peak")[0]


async def test_a_hold_does_not_queue_behind_a_command_that_hangs() -> None:
    class Slow(FakeSource):
        async def call(self, cmd: str, timeout_s: float, **args: object) -> dict[str, object]:
            if cmd == "start":
                await asyncio.sleep(timeout_s)  # a daemon that takes the whole timeout to answer
            return await super().call(cmd, timeout_s, **args)

    src = Slow(dict(FakeSource().status, state="armed"))
    app = OperatorApp(src, poll_hz=20, command_timeout_s=5.0)
    async with asyncio.timeout(20), app.run_test(size=SIZE) as pilot:
        await pilot.press("s", "y")
        await pilot.press("h")
        await wait_until(pilot, lambda: app.command_log, 5, "first outcome")
        # The hold was answered while the start was still waiting for its reply (15 s).
        assert app.command_log[0].startswith("hold"), app.command_log
