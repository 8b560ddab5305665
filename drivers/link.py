"""What every device link shares (tracker over TCP or ADS, spindle, MQTT): the supervisor that
reconnects with backoff, one warning per outage, ``connected``, the link counters, and the one log
throttle.

A link implements only :meth:`SupervisedLink._session`: connect, call :meth:`~SupervisedLink._up`
once the link works, run until it is lost (raise one of ``link_errors``, or return), clean up.
``async with link:`` starts the supervisor in a TaskGroup the link owns; leaving the block cancels
it, which cancels the session.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Awaitable, Callable
from contextlib import AsyncExitStack
from dataclasses import asdict, dataclass
from types import TracebackType
from typing import Any, ClassVar, Self

from rtctl.errors import DeviceError
from rtctl.tasks import cancel_and_wait


class Backoff:
    """Exponential reconnect backoff: ``min_s`` first, doubling per failed attempt, at most
    ``max_s``; :meth:`reset` once the link is up, so a fresh outage starts from ``min_s`` again.

    >>> b = Backoff(0.05, 0.3)
    >>> [b.next_s() for _ in range(5)]
    [0.05, 0.1, 0.2, 0.3, 0.3]
    >>> b.reset()
    >>> b.next_s()
    0.05
    """

    __slots__ = ("_next_s", "max_s", "min_s")

    def __init__(self, min_s: float, max_s: float) -> None:
        self.min_s, self.max_s = min_s, max_s
        self._next_s = min_s

    def next_s(self) -> float:
        """The wait before the next attempt."""
        d = self._next_s
        self._next_s = min(2.0 * d, self.max_s)
        return d

    def reset(self) -> None:
        self._next_s = self.min_s


class LogThrottle:
    """At most one warning per message (its format string) per ``interval_s``; the next one says
    how many were suppressed meanwhile.  Bad input can come 1000 times a second, and one log line
    each would itself stall the loop; keyed by message, one kind of trouble never hides another.
    """

    def __init__(
        self, logger: logging.Logger, interval_s: float = 1.0, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self._log, self.interval_s, self.clock = logger, interval_s, clock
        self._held: dict[str, tuple[float, int]] = {}  # message → (quiet until, suppressed since)

    def warning(self, msg: str, *args: object) -> None:
        now = self.clock()
        until_s, suppressed = self._held.get(msg, (-math.inf, 0))
        if now < until_s:
            self._held[msg] = (until_s, suppressed + 1)
            return
        self._held[msg] = (now + self.interval_s, 0)
        if suppressed:
            self._log.warning(msg + " (%d similar suppressed)", *args, suppressed)
        else:
            self._log.warning(msg, *args)


@dataclass(slots=True)
class LinkCounters:
    """The same for every link, and in the status of each (:meth:`SupervisedLink.link_status`)."""

    reconnects: int = 0  # sessions that came up after the first
    outages: int = 0  # times the link went down, or did not come up at first (not per retry)
    last_error: str | None = None  # why it last went down or failed to come up


class SupervisedLink(ABC):
    """Base of every device link: runs :meth:`_session` again and again with backoff between attempts.

    ``clock`` (monotonic seconds) and ``sleep`` are attributes so that a test can inject them.
    """

    #: What a session raises when the link is lost; anything else is a bug and propagates.
    link_errors: ClassVar[tuple[type[Exception], ...]] = (DeviceError, OSError, TimeoutError)
    #: True: ``async with`` waits for the first session to come up and raises ``start_error`` if
    #: it fails (a tracker with feedback on); False: it returns at once and the link comes up later.
    required_at_start: ClassVar[bool] = False
    start_error: ClassVar[type[DeviceError]] = DeviceError
    start_timeout_s: float | None = None  # with required_at_start: the first session's limit

    def __init__(self, what: str = "link", backoff: Backoff | None = None) -> None:
        self.what = what  # "AT960 at 127.0.0.1:29960": the subject of its log lines
        self.backoff = backoff or Backoff(0.05, 2.0)
        self.connected = False
        self.link = LinkCounters()
        self.clock: Callable[[], float] = time.monotonic
        self.sleep: Callable[[float], Awaitable[None]] = asyncio.sleep
        self._log = logging.getLogger(type(self).__module__)
        self._ever_up = False
        self._down_since_s: float | None = None
        self._first: asyncio.Future[None] | None = None
        self._task: asyncio.Task[None] | None = None
        self._stack = AsyncExitStack()

    def link_status(self) -> dict[str, Any]:
        """``connected`` and the counters: the keys every link has in the daemon's status."""
        return {"connected": self.connected, **asdict(self.link)}

    @abstractmethod
    async def _session(self) -> None:
        """Connect, :meth:`_up`, run until the link is lost, clean up (the subclass's one job)."""

    def _up(self, detail: str = "") -> None:
        """Called by the session once its link works (again idempotent within one session)."""
        if self.connected:
            return
        self.connected = True
        self.backoff.reset()
        more = f" ({detail})" if detail else ""
        if self._down_since_s is None:
            self._log.info("%s connected%s", self.what, more)
        else:
            down_s = self.clock() - self._down_since_s
            self._log.info("%s back after %.1f s down%s", self.what, down_s, more)
            self._down_since_s = None
        if self._ever_up:
            self.link.reconnects += 1
        self._ever_up = True
        if self._first is not None and not self._first.done():
            self._first.set_result(None)

    def _down(self, reason: BaseException) -> None:
        self.connected = False
        self.link.last_error = _text(reason)
        if self._down_since_s is None:
            self._down_since_s = self.clock()
            self.link.outages += 1
            self._log.warning("%s down (%s); retrying with backoff", self.what, self.link.last_error)

    async def _supervise(self) -> None:
        while True:
            reason: BaseException = DeviceError("the session ended")
            try:
                await self._session()
            except* self.link_errors as group:
                reason = group.exceptions[0]
                while isinstance(reason, BaseExceptionGroup):  # from the session's own TaskGroup
                    reason = reason.exceptions[0]
            finally:
                self.connected = False
            if self._first is not None and not self._first.done():
                err = self.start_error(f"{self.what}: {_text(reason)}")
                # A session's worded error (TrackerError("cannot connect: ...")) passes its cause on.
                err.__cause__ = reason.__cause__ or reason
                self._first.set_exception(err)
                return
            self._down(reason)
            await self.sleep(self.backoff.next_s())

    async def _open(self) -> None:
        tg = await self._stack.enter_async_context(asyncio.TaskGroup())
        if self.required_at_start:
            self._first = asyncio.get_running_loop().create_future()
        self._task = tg.create_task(self._supervise(), name=f"link {self.what}")
        if self._first is None:
            return
        try:
            async with asyncio.timeout(self.start_timeout_s):
                await self._first
        except TimeoutError:
            await self._close()
            raise self.start_error(f"{self.what}: no answer within {self.start_timeout_s} s") from None
        except BaseException:
            await self._close()
            raise
        finally:
            self._first = None

    async def _close(self) -> None:
        try:
            await cancel_and_wait(self._task)
            await self._stack.aclose()
        finally:
            self._task = None
            self.connected = False

    async def __aenter__(self) -> Self:
        await self._open()
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self._close()


def _text(reason: BaseException) -> str:
    return str(reason) or type(reason).__name__
