"""Minimal sd_notify client and a watchdog fed by the control loop's own health.

``sd_notify`` is one AF_UNIX datagram to ``$NOTIFY_SOCKET`` (a path, or ``@name`` for the
abstract namespace); without the variable (not under systemd) every call is a no-op.  systemd sets
``WATCHDOG_USEC`` (and ``WATCHDOG_PID``) when the unit has ``WatchdogSec=``; we ping at half that
period, as sd_watchdog_enabled(3) recommends.

The point of :class:`Watchdog` is that a *stalled control loop* stops the pings: the loop calls
:meth:`Watchdog.loop_alive` every cycle (a float store), and the ping task only sends WATCHDOG=1 if
the loop reported within the last ping period.  An event loop that is alive while the control loop
is stuck (waiting on a dead peer, wedged in a state) therefore still gets the daemon restarted.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import time
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Self

from rtctl.tasks import cancel_and_wait


class Notifier:
    """Sends state strings to systemd; ``enabled`` is False when there is no NOTIFY_SOCKET."""

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        env = os.environ if env is None else env
        addr = env.get("NOTIFY_SOCKET", "")
        self._addr: str | bytes | None = None
        if addr.startswith("@"):
            self._addr = "\0" + addr[1:]  # abstract namespace: leading NUL instead of '@'
        elif addr.startswith("/"):
            self._addr = addr
        self._sock: socket.socket | None = None
        if self._addr is not None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)  # a datagram to a live systemd never blocks; never wait on it
        self.watchdog_period_s = _watchdog_period_s(env)
        self.errors = 0

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, state: str) -> bool:
        """Send ``state`` (e.g. "READY=1\\nSTATUS=..."); False if not sent (no socket or an error)."""
        if self._sock is None or self._addr is None:
            return False
        try:
            self._sock.sendto(state.encode(), self._addr)
        except OSError:
            self.errors += 1  # systemd gone or busy: nothing the daemon could do about it
            return False
        return True

    def ready(self, status: str | None = None) -> bool:
        return self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def stopping(self, status: str | None = None) -> bool:
        return self.notify("STOPPING=1" + (f"\nSTATUS={status}" if status else ""))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _watchdog_period_s(env: Mapping[str, str]) -> float | None:
    """Half of WATCHDOG_USEC, or None when there is no watchdog for *this* process."""
    usec = env.get("WATCHDOG_USEC")
    pid = env.get("WATCHDOG_PID")
    if not usec or (pid and pid != str(os.getpid())):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 2e6 if value > 0 else None


class Watchdog:
    """``async with Watchdog(notifier) as wd:`` runs the ping task; the loop calls ``wd.loop_alive()``.

    ``period_s`` defaults to the notifier's (half of WATCHDOG_USEC); without a watchdog the task is
    not started and loop_alive stays a cheap store.  ``healthy``: pings are withheld while it says
    no, too (the reply path's liveness check, when it cannot answer the robot itself).
    """

    def __init__(
        self,
        notifier: Notifier,
        period_s: float | None = None,
        healthy: Callable[[], bool] = lambda: True,
    ) -> None:
        self.notifier = notifier
        self.healthy = healthy
        self.period_s = period_s if period_s is not None else notifier.watchdog_period_s
        self.pings = 0
        self.missed = 0  # periods in which the loop did not report: pings withheld
        self._alive_s = time.monotonic()
        self._stack = contextlib.AsyncExitStack()
        self._task: asyncio.Task[None] | None = None

    def loop_alive(self, now_s: float | None = None) -> None:
        """Called from the control cycle: O(1), no syscall unless ``now_s`` is omitted."""
        self._alive_s = time.monotonic() if now_s is None else now_s

    async def __aenter__(self) -> Self:
        if self.period_s is not None and self.notifier.enabled:
            tg = await self._stack.enter_async_context(asyncio.TaskGroup())
            self._task = tg.create_task(self._run(self.period_s), name="sd-watchdog")
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await cancel_and_wait(self._task)
        await self._stack.aclose()

    async def _run(self, period_s: float) -> None:
        while True:
            await asyncio.sleep(period_s)
            if time.monotonic() - self._alive_s <= period_s and self.healthy():
                if self.notifier.watchdog():
                    self.pings += 1
            else:
                self.missed += 1
