"""Stopping background tasks so that they really stop.

On Python 3.11 ``asyncio.wait_for`` swallows a cancellation that lands in the same loop iteration
as its inner future's result (CPython gh-86296, fixed in 3.12): the task goes on as if never
cancelled.  A driver's poll loop awaits a client that uses ``wait_for`` (pymodbus) every period,
so a single ``cancel()`` at shutdown sometimes misses, and a ``TaskGroup`` exit then waits for
ever (seen as a 600 s test timeout in the spindle tests).  :func:`cancel_and_wait` cancels again
until the task is done.
"""

from __future__ import annotations

import asyncio
from typing import Any

RETRY_S = 0.05  # between cancels: a loop that swallowed one reaches its next await well within this


async def cancel_and_wait(task: asyncio.Task[Any] | None, max_tries: int = 200) -> None:
    """Cancel ``task`` and wait until it has finished, cancelling again if a cancel was swallowed.

    Bounded: after ``max_tries`` cancels (10 s) it raises ``RuntimeError`` naming the task rather
    than hang the caller's shutdown.
    """
    if task is None:
        return
    for _ in range(max_tries):
        if task.done():
            return
        task.cancel()
        await asyncio.wait({task}, timeout=RETRY_S)
    if not task.done():
        raise RuntimeError(f"task {task.get_name()!r} ignored {max_tries} cancels")
