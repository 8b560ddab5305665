"""Background tasks stop at shutdown even when a cancel is swallowed (rtctl.tasks)."""

from __future__ import annotations

import asyncio

import pytest

from rtctl.tasks import cancel_and_wait


async def test_a_poll_loop_that_swallows_a_cancel_is_stopped() -> None:
    # A poll loop like the spindle driver's: each request waits for its reply with a timeout.
    replies: list[asyncio.Future[None]] = []
    polls = 0

    async def poll() -> None:
        nonlocal polls
        while True:
            fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
            replies.append(fut)
            try:
                await asyncio.wait_for(fut, timeout=1.0)
            except asyncio.CancelledError:
                # What Python 3.11's wait_for does when the reply and the cancel meet (gh-86296):
                # the reply wins and the cancel is lost.  Forced here so every version shows it.
                if fut.done() and not fut.cancelled():
                    continue
                raise
            polls += 1

    task = asyncio.create_task(poll(), name="poll")
    await asyncio.sleep(0)
    replies[-1].set_result(None)  # the reply arrives in the same loop iteration as the cancel
    await asyncio.wait_for(cancel_and_wait(task), timeout=5.0)
    assert task.cancelled()
    assert len(replies) >= 2  # the first cancel was swallowed and the loop went round again


async def test_a_task_that_will_not_stop_is_named_not_waited_on_for_ever() -> None:
    ignored = 0

    async def stubborn() -> None:
        nonlocal ignored
        while True:
            try:
                await asyncio.sleep(1.0)
            except asyncio.CancelledError:
                ignored += 1
                if ignored > 5:  # bounded, so that the test can still end it
                    raise

    task = asyncio.create_task(stubborn(), name="stubborn-link")
    await asyncio.sleep(0)
    with pytest.raises(RuntimeError, match="stubborn-link"):
        await cancel_and_wait(task, max_tries=3)
    assert ignored == 3 and not task.done()
    await cancel_and_wait(task)
    assert task.cancelled()


async def test_none_and_finished_tasks_are_nothing_to_do() -> None:
    await cancel_and_wait(None)
    done = asyncio.create_task(asyncio.sleep(0))
    await done
    await cancel_and_wait(done)
    assert done.done() and not done.cancelled()
