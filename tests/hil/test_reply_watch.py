"""A stalled reply path, as the robot sees it: the KRC4 emulator (a process of its own) sends every
4 ms; the link, the preparer and the controller run on this test's event loop, which a call then
blocks for 300 ms, as a stuck call would block the daemon's.

The robot must lose at most two replies to the stall, keep its RSI session, and the controller
must carry the alarm once the loop runs again.  A window with more misses is tried again, up to
three times (this shared machine's own stalls are misses too).
"""

from __future__ import annotations

import asyncio
import sys
import time
from dataclasses import replace

import pytest

from rtctl.drivers.rsi import RsiLink, builder_for
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.daemon import GIL_SWITCH_S
from rtctl.runtime.prepared import ReplyPreparer
from rtctl.testing.plugin import HilCell, shared_machine_cell

pytestmark = pytest.mark.hil

BLOCK_S = 0.3


async def one_stall(cell: HilCell) -> tuple[int, dict[str, object], Controller, RsiLink]:
    cfg = Config()
    cfg = replace(
        cfg,
        control=replace(cfg.control, feedback=False),
        robot=replace(cfg.robot, model="none"),
        recorder=replace(cfg.recorder, enabled=False),
    )
    ctl = Controller(cfg, None)
    r = cfg.rsi
    builder = builder_for(r.sentype, r.correction, r.cartesian_element, r.joint_element, False, None)
    prep = ReplyPreparer(ctl, builder, r.prepare_lead_ms, asyncio.get_running_loop().call_later)
    link = RsiLink(
        "127.0.0.1",
        cell.rsi_port,
        "127.0.0.1",
        prep,
        builder,
        cycle_ms=r.cycle_ms,
        on_stall=lambda why: ctl.raise_alarm("reply_path", why),
    )
    async with link:
        await asyncio.sleep(1.5)  # connected, answering
        before = cell.request("stats")
        time.sleep(BLOCK_S)  # the loop blocks
        await asyncio.sleep(0.5)
        after = cell.request("stats")
    assert link.watch is not None
    misses = int(after["late_replies"]) - int(before["late_replies"])  # type: ignore[call-overload]
    return misses, after, ctl, link


def test_a_blocked_loop_costs_the_robot_at_most_two_replies_and_is_an_alarm(rtctl_cell) -> None:  # type: ignore[no-untyped-def]
    before = sys.getswitchinterval()
    sys.setswitchinterval(GIL_SWITCH_S)  # the daemon's (rtctl/runtime/daemon.py)
    try:
        for attempt in range(3):
            cell = rtctl_cell(*shared_machine_cell(), tracker=False)
            misses, robot, ctl, link = asyncio.run(one_stall(cell))
            assert link.watch is not None
            counters = link.watch.counters
            print(f"attempt {attempt}: misses {misses}, watch {counters}, robot {robot}")
            if misses <= 2:
                break
            cell.stop()
    finally:
        sys.setswitchinterval(before)
    assert misses <= 2
    assert robot["rsi_timeouts"] == 0 and not robot["rsi_stopped"]
    assert counters.stalls >= 1 and counters.answered >= BLOCK_S / 0.004 - 3
    assert counters.longest_stall_ms >= BLOCK_S * 1000 * 0.8
    assert [a.code for a in ctl.alarms].count("reply_path") == 1  # the block; short stalls are counted only
