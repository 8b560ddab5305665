"""SocketSource over a real Unix socket: the daemon's own ApiServer, and peers that misbehave."""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import pytest
from textual.widgets import Static

from rtctl.api import ApiServer
from rtctl.tui.app import OperatorApp
from rtctl.tui.fake import EXAMPLE_STATUS, wait_until, widget_text
from rtctl.tui.source import NoReply, SocketSource, Unreachable

Conn = Callable[[asyncio.StreamReader, asyncio.StreamWriter], Any]


@asynccontextmanager
async def raw_server(path: Path, client: Conn) -> AsyncIterator[None]:
    writers: list[asyncio.StreamWriter] = []

    async def tracked(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writers.append(writer)
        await client(reader, writer)

    server = await asyncio.start_unix_server(tracked, path=str(path))
    try:
        yield
    finally:
        server.close()
        for w in writers:  # a handler still parked ends on the EOF this gives it
            w.close()
        await server.wait_closed()


async def test_status_and_commands_through_the_daemons_api_server(tmp_path: Path) -> None:
    seen: list[dict[str, Any]] = []

    async def handle(req: dict[str, Any]) -> dict[str, Any]:  # ApiServer awaits its handler
        seen.append(req)
        return dict(EXAMPLE_STATUS) if req["cmd"] == "status" else {"ok": False, "error": "nope"}

    sock = tmp_path / "d.sock"
    async with ApiServer(sock, handle):
        src = SocketSource(sock)
        assert (await src.call("status", 1.0))["state"] == "running"
        assert await src.call("load", 1.0, path="/x.path") == {"ok": False, "error": "nope"}
    assert seen[-1] == {"cmd": "load", "path": "/x.path"}


async def test_no_socket_file(tmp_path: Path) -> None:
    with pytest.raises(Unreachable, match="no socket at"):
        await SocketSource(tmp_path / "none.sock").call("status", 1.0)


async def test_with_several_sockets_the_first_that_answers_is_used_or_all_are_named(tmp_path: Path) -> None:
    user, service = tmp_path / "user.sock", tmp_path / "service.sock"
    src = SocketSource(user, service)
    with pytest.raises(Unreachable, match=rf"{user}: no socket; {service}: no socket$"):
        await src.call("status", 1.0)

    async def handle(req: dict[str, Any]) -> dict[str, Any]:
        return {"ok": True, "state": "idle"}

    async with ApiServer(service, handle):
        assert (await src.call("status", 1.0))["state"] == "idle"
    assert src.label == str(service)


async def test_stale_socket_file_is_refused(tmp_path: Path) -> None:
    sock = tmp_path / "stale.sock"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(sock))  # bound, never listening: what a SIGKILLed daemon leaves behind
    try:
        with pytest.raises(Unreachable, match="connection refused"):
            await SocketSource(sock).call("status", 1.0)
    finally:
        s.close()


async def test_a_hung_daemon_times_out_in_bounded_time(tmp_path: Path) -> None:
    async def never_answer(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        await reader.read()  # take the request, answer nothing, until the client gives up

    sock = tmp_path / "hung.sock"
    async with raw_server(sock, never_answer):
        t0 = time.monotonic()
        with pytest.raises(NoReply, match=r"no reply within 0\.3 s"):
            await SocketSource(sock).call("status", 0.3)
        assert time.monotonic() - t0 < 1.0


@pytest.mark.parametrize("reply", [b"", b"not json\n", b"[1, 2]\n"])
async def test_garbage_or_hang_up_is_unreachable_not_a_crash(tmp_path: Path, reply: bytes) -> None:
    async def answer(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        await reader.readline()
        writer.write(reply)
        await writer.drain()
        writer.close()

    sock = tmp_path / "bad.sock"
    async with raw_server(sock, answer):
        with pytest.raises(Unreachable, match="bad reply"):
            await SocketSource(sock).call("status", 1.0)


async def test_app_says_unreachable_for_a_hung_daemon_and_keeps_answering_keys(tmp_path: Path) -> None:
    async def never_answer(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        await reader.read()  # take the request, answer nothing, until the client gives up

    sock = tmp_path / "hung.sock"
    async with raw_server(sock, never_answer):
        app = OperatorApp(SocketSource(sock), poll_hz=10, timeout_s=1.0, command_timeout_s=1.0)
        async with asyncio.timeout(30), app.run_test(size=(120, 40)) as pilot:
            await wait_until(
                pilot,
                lambda: "no reply within 1 s" in widget_text(app.query_one("#banner", Static)),
                10,
                "the no-reply banner",
            )
            await pilot.press("x")
            await wait_until(pilot, lambda: app.command_log, 10, "stop outcome")
            # Delivered but unanswered: the TUI must not claim it failed, only that it is unknown.
            assert app.command_log[-1].startswith("stop NO REPLY (no reply within 1 s)")
            assert "may have been carried out" in app.command_log[-1]
            assert "pendant or E-stop" in app.command_log[-1]
