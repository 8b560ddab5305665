"""The gap after a reply: where the event loop does work that is not the robot's.

An operator's request (a status poll, a command) is a few hundred microseconds of Python on the
event loop.  A robot packet that arrives meanwhile waits for it: in the daemon's 10-minute windows
the status the bench polls twice a second was among the longest stretches the loop was busy
(BENCHMARKS.md, "What the loop is doing when a packet waits").  Just after a reply the next packet
is most of a cycle away (the next reply's preparation starts ``rsi.prepare_lead_ms`` + 1 ms before
it), so requests wait for that moment: :meth:`ReplyGap.wait` returns just after the next reply,
or after :data:`MAX_WAIT_CYCLES` cycles when none comes (no robot connected).  The operator sees
at most that much delay, a few milliseconds.
"""

from __future__ import annotations

import asyncio

MAX_WAIT_CYCLES = 1.5  # a robot that is connected answers within one cycle


class ReplyGap:
    """``replied()`` after every reply (the reply path); ``await wait()`` before other work."""

    def __init__(self, cycle_ms: float) -> None:
        self.max_wait_s = MAX_WAIT_CYCLES * cycle_ms / 1000.0
        self._waiters: set[asyncio.Future[None]] = set()

    def replied(self) -> None:
        """The reply is out (and its bookkeeping done): the waiting work may run now."""
        waiters, self._waiters = self._waiters, set()
        for f in waiters:
            if not f.done():
                f.set_result(None)

    async def wait(self) -> None:
        """Until just after the next reply, or ``max_wait_s`` if none comes."""
        f: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiters.add(f)
        try:
            await asyncio.wait_for(f, self.max_wait_s)
        except TimeoutError:
            pass  # no robot packet to keep clear of
        finally:
            # With no robot the supervisor waits every 20 ms and nothing calls replied(): a waiter
            # left behind would be kept for as long as the daemon runs.
            self._waiters.discard(f)

    @property
    def waiting(self) -> int:
        return len(self._waiters)
