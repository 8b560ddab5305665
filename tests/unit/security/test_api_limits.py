"""The control API bounds every request: its length, its time, and the connections at once."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest

from rtctl.api import ApiServer, call
from rtctl.errors import ConfigError
from rtctl.runtime.config import ApiConfig, Config, load_config

TIMEOUT_S = 0.2  # the server's request time limit here; every wait below is bounded by 5 s


@pytest.fixture
async def server(tmp_path: Path) -> AsyncIterator[tuple[ApiServer, list[dict[str, Any]]]]:
    seen: list[dict[str, Any]] = []

    async def handle(req: dict[str, Any]) -> dict[str, Any]:
        seen.append(req)
        return {"ok": True}

    srv = ApiServer(
        tmp_path / "api.sock", handle, max_request_bytes=64 * 1024, request_timeout_s=TIMEOUT_S, max_clients=2
    )
    async with srv:
        yield srv, seen


async def test_a_5_mb_line_is_refused_before_it_is_read_whole(
    server: tuple[ApiServer, list[dict[str, Any]]],
) -> None:
    srv, seen = server
    reader, writer = await asyncio.open_unix_connection(str(srv.path))
    writer.write(b'{"cmd": "load", "path": "' + b"a" * (5 * 1024 * 1024))  # no newline, ever
    try:  # the refusal, unless the hang-up with the rest of the line unread resets it first
        reply = await asyncio.wait_for(reader.read(), 5.0)
        assert reply in (b'{"ok": false, "error": "request too long"}\n', b"")
    except ConnectionResetError:
        pass
    writer.transport.abort()
    assert srv.too_long == 1 and seen == []
    assert (await call(srv.path, "status"))["ok"]  # the next client is served


@pytest.mark.parametrize("drip", [False, True])
async def test_a_slow_loris_is_hung_up_on(server: tuple[ApiServer, list[dict[str, Any]]], drip: bool) -> None:
    """A request that does not arrive whole in time, whether it stalls or trickles a byte at a time."""
    srv, seen = server
    reader, writer = await asyncio.open_unix_connection(str(srv.path))
    writer.write(b'{"cmd": "sta')

    async def trickle() -> None:
        for _ in range(100):  # 5 s of a byte every 50 ms, unless hung up on first
            await asyncio.sleep(0.05)
            writer.write(b" ")
            await writer.drain()

    task = asyncio.create_task(trickle()) if drip else None
    try:
        try:  # hung up on: the end of the stream, or a reset if a byte came after the close
            assert await asyncio.wait_for(reader.read(), 5.0) == b""
        except ConnectionResetError:
            pass
    finally:
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        writer.transport.abort()
    assert srv.timed_out == 1 and seen == []


async def test_connections_past_the_limit_are_told_busy(
    server: tuple[ApiServer, list[dict[str, Any]]],
) -> None:
    srv, _ = server
    held = [await asyncio.open_unix_connection(str(srv.path)) for _ in range(2)]
    await asyncio.sleep(0)  # let the server accept them
    for _ in range(10):
        if srv.clients == 2:
            break
        await asyncio.sleep(0.01)
    reader, writer = await asyncio.open_unix_connection(str(srv.path))
    assert b"busy" in await asyncio.wait_for(reader.readline(), 5.0)
    writer.close()
    for _, w in held:
        w.close()


@pytest.mark.parametrize("key", ["max_path_bytes", "max_request_bytes", "request_timeout_s", "max_clients"])
def test_limits_must_be_positive(key: str) -> None:
    with pytest.raises(ConfigError, match=rf"api\.{key}: must be > 0 \(got 0\)"):
        Config(api=ApiConfig(**{key: 0})).checked()


def test_the_limits_are_read_from_the_config_file(tmp_path: Path) -> None:
    f = tmp_path / "rtctl.toml"
    f.write_text(
        '[api]\npath_dirs = ["/srv/paths", "cuts"]\nmax_path_bytes = 1000000\n'
        "max_request_bytes = 4096\nrequest_timeout_s = 2.5\nmax_clients = 4\n"
        "[mqtt]\ncommand_max_bytes = 2048\ncommand_timeout_s = 1.0\ncommand_queue = 8\n"
    )
    cfg = load_config(f)
    assert cfg.api == ApiConfig(
        path_dirs=("/srv/paths", "cuts"),
        max_path_bytes=1_000_000,
        max_request_bytes=4096,
        request_timeout_s=2.5,
        max_clients=4,
    )
    assert (cfg.mqtt.command_max_bytes, cfg.mqtt.command_timeout_s, cfg.mqtt.command_queue) == (2048, 1.0, 8)
    f.write_text("[mqtt]\ncommand_queue = 0\n")
    with pytest.raises(ConfigError, match=r"rtctl\.toml: mqtt\.command_queue: must be >= 1 \(got 0\)"):
        load_config(f)
