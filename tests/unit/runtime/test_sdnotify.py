"""sd_notify and the loop-fed watchdog, against a real AF_UNIX datagram socket as NOTIFY_SOCKET."""

from __future__ import annotations

import asyncio
import os
import socket
import time
from collections.abc import Iterator

import pytest

from rtctl.runtime.sdnotify import Notifier, Watchdog


@pytest.fixture
def notify_socket(tmp_path: os.PathLike[str]) -> Iterator[tuple[socket.socket, str]]:
    path = os.path.join(os.fspath(tmp_path), "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(1.0)
    yield s, path
    s.close()


def drain(s: socket.socket) -> list[bytes]:
    out = []
    s.setblocking(False)
    try:
        while True:
            out.append(s.recv(4096))
    except BlockingIOError:
        return out
    finally:
        s.settimeout(1.0)


def test_ready_status_stopping_reach_the_socket(notify_socket: tuple[socket.socket, str]) -> None:
    s, path = notify_socket
    n = Notifier({"NOTIFY_SOCKET": path})
    assert n.enabled and n.watchdog_period_s is None
    assert n.ready("links up")
    assert s.recv(4096) == b"READY=1\nSTATUS=links up"
    n.status("cutting 12 %")
    assert s.recv(4096) == b"STATUS=cutting 12 %"
    n.stopping()
    assert s.recv(4096) == b"STOPPING=1"
    n.close()


def test_abstract_namespace_socket() -> None:
    name = f"rtctl-test-{os.getpid()}-{time.monotonic_ns()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        s.bind("\0" + name)
        s.settimeout(1.0)
        n = Notifier({"NOTIFY_SOCKET": "@" + name})
        assert n.watchdog()
        assert s.recv(4096) == b"WATCHDOG=1"
        n.close()


def test_noop_without_notify_socket_and_watchdog_period_from_env() -> None:
    n = Notifier({})
    assert not n.enabled and n.ready() is False and n.watchdog() is False
    assert Notifier({"WATCHDOG_USEC": "2000000"}).watchdog_period_s == 1.0
    assert Notifier({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}).watchdog_period_s is None  # not us
    mine = {"WATCHDOG_USEC": "500000", "WATCHDOG_PID": str(os.getpid())}
    assert Notifier(mine).watchdog_period_s == 0.25


def test_socket_gone_is_counted_not_raised(tmp_path: os.PathLike[str]) -> None:
    n = Notifier({"NOTIFY_SOCKET": os.path.join(os.fspath(tmp_path), "nobody-listens")})
    assert n.ready() is False and n.errors == 1


async def test_watchdog_pings_while_the_loop_is_alive_and_stops_when_it_stalls(
    notify_socket: tuple[socket.socket, str],
) -> None:
    s, path = notify_socket
    n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"})  # ping every 50 ms
    async with Watchdog(n) as wd:
        assert wd.period_s == 0.05
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:  # a healthy 4 ms control loop
            wd.loop_alive(time.monotonic())
            await asyncio.sleep(0.004)
        alive = drain(s)
        # Pings while the loop is alive (how many in 0.5 s is the event loop's timing, not ours).
        assert alive and set(alive) == {b"WATCHDOG=1"}
        await asyncio.sleep(0.1)  # the control loop stalls; the event loop does not
        drain(s)  # at most the ping of the period in which the loop was last seen
        missed0 = wd.missed
        await asyncio.sleep(0.4)
        assert drain(s) == []  # not one ping for a stalled control loop
        assert wd.missed > missed0
        wd.loop_alive(time.monotonic())  # it recovers: pings resume
        await asyncio.sleep(0.03)
        wd.loop_alive(time.monotonic())
        await asyncio.sleep(0.06)
        assert drain(s) != []
    n.close()


async def test_watchdog_without_systemd_is_inert() -> None:
    async with Watchdog(Notifier({})) as wd:
        wd.loop_alive()
        await asyncio.sleep(0.02)
        assert wd.pings == 0 and wd._task is None
