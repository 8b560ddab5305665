"""A cycle's inputs, gathered: what :func:`rtctl.runtime.cycle.step` reads, as values.

The checks (the tracker's blocker, the mid-cut hold and retract checks, the estimate's settle)
are evaluated here, by the controller before the step, and only where the state has use for
them: while RUNNING, and while held for the tracker with ``control.auto_resume``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from rtctl.runtime.cycle import ZERO6, CycleInputs, HoldCause
from rtctl.runtime.safety import State

if TYPE_CHECKING:
    from rtctl.path import ToolPath
    from rtctl.runtime.control import Controller


def first_reason(checks: list[Callable[[], str | None]]) -> str | None:
    for check in checks:
        reason = check()
        if reason:
            return reason
    return None


def gather(
    ctl: Controller,
    now: float,
    rsol: Sequence[float] | None,
    q: tuple[float, ...] | None,
    ipoc: int,
    t_rx_ns: int,
    reply: str,
) -> CycleInputs:
    """What ``ctl``'s step reads: ``now`` the packet's time (monotonic s), ``rsol`` the robot's
    commanded pose (None: our own sum); the checks only where the state has use for them."""
    s, c, rsi = ctl.cycle_state, ctl.cfg.control, ctl.rsi
    hold = retract = here = None
    auto = s.safety is State.HOLD and s.hold_cause is HoldCause.TRACKER and c.auto_resume
    checks = s.safety is State.RUNNING or auto
    sample, meas, age_us, tracker, settled = ctl.pose_source.view(now, checks and (c.feedback or auto), auto)
    if checks:
        retract, hold = first_reason(ctl.retract_checks), first_reason(ctl.hold_checks)
        here = (rsi.p0 + rsi.total).tolist() if rsi.p0 is not None else None
    prm = ctl._params
    total = (rsi.total_joint_deg if prm.joint else rsi.total).tolist() if prm.absolute else ZERO6
    est = ctl.pose_source.estimator
    return CycleInputs(
        now,
        ctl.clock(),
        sample,
        meas,
        age_us,
        tracker,
        settled,
        hold,
        retract,
        here,
        rsol,
        total,
        q,
        ipoc,
        t_rx_ns,
        rsi.last_delay,
        est.rejected if est is not None else -1,
        reply,
        loop_mode(c.feedback, ctl.path),
    )


def loop_mode(feedback: bool, path: ToolPath | None) -> str:
    """The recording's ``loop`` column (rtctl/recording.py): what steers the cut."""
    if feedback:
        return "closed"
    return "open-planned" if path is not None and path.robot_offsets is not None else "open"
