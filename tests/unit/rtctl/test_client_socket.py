"""A client finds the daemon: the user's own socket, else the service's; or says where it looked."""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path
from typing import Any

import pytest

from rtctl import api, cli
from rtctl.api import ApiServer, DaemonUnreachable, call_first, client_socket_paths


@pytest.fixture
def places(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, Path]:
    """The user socket and the service socket, moved into ``tmp_path``; no $RTCTL_SOCKET."""
    (tmp_path / "tmp").mkdir()
    (tmp_path / "run").mkdir()
    monkeypatch.setattr(api, "USER_SOCKET_DIR", tmp_path / "tmp")
    monkeypatch.setattr(api, "SERVICE_SOCKET", tmp_path / "run" / "rtctl.sock")
    monkeypatch.delenv("RTCTL_SOCKET", raising=False)
    monkeypatch.delenv("RUNTIME_DIRECTORY", raising=False)
    user, service = client_socket_paths()
    assert user.parent == tmp_path / "tmp" and service == tmp_path / "run" / "rtctl.sock"
    return user, service


async def answer(req: dict[str, Any]) -> dict[str, Any]:
    return {"ok": True, "state": "idle", "cmd": req["cmd"]}


async def test_with_no_user_daemon_the_service_socket_answers(places: tuple[Path, Path]) -> None:
    _user, service = places
    async with ApiServer(service, answer):
        used, reply = await call_first(client_socket_paths(), "status", timeout_s=1.0)
    assert used == service and reply["cmd"] == "status"


async def test_a_stale_user_socket_does_not_hide_the_service(places: tuple[Path, Path]) -> None:
    user, service = places
    stale = socket.socket(socket.AF_UNIX)
    stale.bind(str(user))  # what a killed hand-run daemon leaves behind: refuses connections
    try:
        async with ApiServer(service, answer):
            used, _reply = await call_first(client_socket_paths(), "status", timeout_s=1.0)
    finally:
        stale.close()
    assert used == service


async def test_a_running_user_daemon_comes_first(places: tuple[Path, Path]) -> None:
    user, service = places
    async with ApiServer(user, answer), ApiServer(service, answer):
        used, _reply = await call_first(client_socket_paths(), "status", timeout_s=1.0)
    assert used == user


def test_status_with_no_daemon_names_every_place_it_looked(
    places: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    user, service = places
    assert cli.main(["status"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"rtctl: cannot reach the daemon: {user}: no socket; {service}: no socket"


def test_rtctl_socket_alone_is_used_when_set(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("RTCTL_SOCKET", str(tmp_path / "mine.sock"))
    assert client_socket_paths() == (tmp_path / "mine.sock",)
    with pytest.raises(DaemonUnreachable, match=r"mine\.sock: no socket$"):
        asyncio.run(call_first(client_socket_paths(), "status", timeout_s=1.0))
