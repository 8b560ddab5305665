"""The gap after a reply (rtctl/runtime/gap.py): an operator's request waits for the robot's
reply to go out, and does not wait for a robot that is not there."""

from __future__ import annotations

import asyncio

from rtctl.runtime.gap import ReplyGap


async def test_a_request_runs_just_after_the_next_reply_not_before() -> None:
    gap = ReplyGap(cycle_ms=4)
    gap.max_wait_s = 60.0  # a robot that is there but slow: only the reply may end this wait
    request = asyncio.create_task(gap.wait())
    for _ in range(5):
        await asyncio.sleep(0)
    assert not request.done()
    gap.replied()
    await asyncio.wait_for(request, 1.0)
    gap.replied()  # nobody waiting: nothing to do


async def test_every_waiting_request_goes_after_the_same_reply() -> None:
    gap = ReplyGap(cycle_ms=4)
    gap.max_wait_s = 60.0
    requests = [asyncio.create_task(gap.wait()) for _ in range(3)]
    await asyncio.sleep(0)
    gap.replied()
    await asyncio.wait_for(asyncio.gather(*requests), 1.0)


async def test_with_no_robot_a_request_waits_at_most_one_and_a_half_cycles() -> None:
    gap = ReplyGap(cycle_ms=4)
    assert gap.max_wait_s == 0.006
    for _ in range(3):
        await asyncio.wait_for(gap.wait(), 5.0)  # ends by itself: no reply ever comes
    assert gap.waiting == 0  # a daemon with no robot keeps nothing of its timed-out waits
    gap.replied()
