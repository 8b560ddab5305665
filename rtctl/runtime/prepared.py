"""Reply first: the answer to the robot's next packet is computed before the packet arrives.

The robot is the clock: its packets come every ``rsi.cycle_ms`` and their IPOC advances by as
much.  After each reply the preparer estimates when the next packet is due (the phase, smoothed
over the arrivals) and, ``rsi.prepare_lead_ms`` before that, has the controller compute the reply
for it (:meth:`Controller.prepare`) and formats it with the expected IPOC.  When the packet
comes, the link (drivers/rsi.py) has checked its whole shape but read only its IPOC and Delay;
:meth:`ReplyPreparer.take` checks that the prepared reply still fits those and hands over the
bytes, which go out at once.  The packet's numbers are read after the send, and the bookkeeping
they bring (RSol and joint angles, the recording row) runs then (:meth:`committed`).

A prepared reply is not used, and the packet's reply is computed on arrival as before, when
(the kinds counted in ``counts`` and written in the recording's ``reply`` column):

- ``first``: nothing was prepared (the first packet of a session, or the one after a fallback);
- ``early``: the packet came before the preparation ran (a late timer, or an early packet);
- ``ipoc``: its IPOC is not the one expected (a packet lost on the way, a new RSI session);
- ``delay``: the robot counted a late reply since (C is not what the reply assumed);
- ``changed``: a command or an alarm since the preparation, and the packet came before the
  event loop prepared its reply again (:meth:`ReplyPreparer.dropped`);
- ``stale``: it came more than a whole cycle after it was due;
- ``joint``, ``retract``: not prepared in joint mode or during a spindle-fault retract;
- ``repeat``: the IPOC of the packet before (a duplicated datagram): answered "stay still", and
  the reply prepared for the next packet is kept for it.

Nothing is lost either way: the preparation is a step of the cycle on predicted inputs, which
changes nothing until its reply is sent (:meth:`Controller.commit`); a reply not used is simply
dropped (:meth:`Controller.discard`).

docs/control.md says why the cycle of delay the prepared reply adds is safe.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import Counter
from collections.abc import Callable

from rtctl.drivers.rsi_protocol import ReplyBuilder, RobotPacket
from rtctl.errors import RobotLinkError
from rtctl.runtime.control import Controller, Prepared
from rtctl.runtime.gap import ReplyGap
from rtctl.runtime.safety import State

log = logging.getLogger(__name__)

PHASE_GAIN = 0.05  # how fast the phase estimate follows the arrivals (per packet)
TIMER_SLACK_NS = 1_000_000  # the event loop's timer granularity (see _schedule)
# How replies are made, as the status and the recording name them: prepared, the fallbacks (see
# above), and "off" for every reply with preparation switched off (rsi.prepare_lead_ms = 0).
KINDS = (
    "prepared",
    "first",
    "early",
    "ipoc",
    "delay",
    "changed",
    "stale",
    "joint",
    "retract",
    "repeat",
    "watch",
    "off",
)


def reply_counts(counts: dict[str, int] | None, cycles: int) -> dict[str, int]:
    """The status's ``replies``: every kind, zeros too (one shape for every consumer)."""
    if counts is None:
        return {k: cycles if k == "off" else 0 for k in KINDS}
    return {k: counts.get(k, 0) for k in KINDS}


class ReplyPreparer:
    """What answers the robot (drivers/rsi.py, Replies): each reply prepared ``lead_ms`` before
    its packet is due, taken on arrival; with ``lead_ms`` 0 every reply is computed on arrival."""

    def __init__(
        self,
        ctl: Controller,
        builder: ReplyBuilder,
        lead_ms: float,
        call_later: Callable[[float, Callable[[], None]], asyncio.TimerHandle] | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        gap: ReplyGap | None = None,
    ) -> None:
        self.ctl = ctl
        self.gap = gap  # told after each reply: the loop's other work waits for it
        self.builder = builder
        self.cycle_ns = ctl.cfg.rsi.cycle_ms * 1_000_000
        self.lead_ns = round(lead_ms * 1e6)
        self._call_later = call_later
        self.clock_ns = clock_ns
        self.counts: Counter[str] = Counter()  # "prepared", and the fallback kinds
        self._t_est_ns: int | None = None  # smoothed arrival time of the last packet
        self._last_ipoc: int | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._prepared: Prepared | None = None
        self._reply: bytes = b""
        self._not_prepared = "first"  # why there is no prepared reply, for the next packet
        self._kind = "first"  # why this packet's reply is computed on arrival (compute())
        self._pending: Prepared | None = None  # taken, to be committed once sent
        self._redo: asyncio.TimerHandle | None = None  # the preparation again after a drop (dropped())
        # Replies since the path was done: Stop 1 once they span rsi.stop_settle_ms (stop()).
        self._stop_after = max(1, round(ctl.cfg.rsi.stop_settle_ms / ctl.cfg.rsi.cycle_ms))
        self._done_replies = 0
        ctl.on_drop = self.dropped  # every change a prepared reply cannot foresee (a command, an alarm)

    # ----- the link's side (drivers/rsi.py, Replies) -----

    def take(self, ipoc: int, delay: int | None, t_rx_ns: int) -> bytes | None:
        """The prepared reply's bytes if they fit the packet with this IPOC and Delay (then send
        them), else None.  The link has checked the packet; its numbers are read after the send."""
        if self.lead_ns == 0:
            self._kind = "off"
            self.counts["off"] += 1
            return None
        if ipoc == self._last_ipoc:
            self._kind = "repeat"
            self.counts["repeat"] += 1
            return None  # and the offer for the next packet stays
        self._observe(ipoc, t_rx_ns)
        p, self._prepared = self._prepared, None
        if p is None:
            self._fallback("early" if self._timer is not None else self._not_prepared)
            return None
        kind = self._misfit(p, ipoc, delay, t_rx_ns)
        if kind is not None:
            self.ctl.discard(p)
            self._fallback(kind)
            return None
        self._pending = p
        return self._reply

    def committed(self, pkt: RobotPacket, t_rx_ns: int) -> None:
        """The prepared reply went out: the packet's bookkeeping, then the next preparation."""
        p, self._pending = self._pending, None
        if p is None:  # a bug in the link: nothing was taken, so there is nothing to book
            raise RobotLinkError("committed() without a reply from take()")
        self.counts["prepared"] += 1
        self.ctl.commit(p, pkt, t_rx_ns)

    def dropped(self) -> None:
        """The controller's generation changed (Controller.on_drop: a command, an alarm): once
        the change is made, the reply to the next packet is prepared again, if that packet has
        not come by then.

        Without this, the packet after an operator's command or a path restart would be computed
        on its arrival (``changed``), in an event loop that may still be busy with the command.
        """
        if self._prepared is not None and self._call_later is not None and self._redo is None:
            self._redo = self._call_later(0.0, self._prepare_again)  # after the change, not inside it

    def _prepare_again(self) -> None:
        self._redo = None
        p = self._prepared
        if p is None or p.generation == self.ctl.generation:
            return  # its packet came meanwhile (and was answered on arrival), or nothing changed
        self._prepared = None  # computed in an old generation: dropped, it changed nothing
        self.prepare_now()

    def compute(self, pkt: RobotPacket, t_rx_ns: int) -> tuple[float, ...]:
        """The fallback: this packet's reply computed on its arrival (the link's handler)."""
        return self.ctl.cycle(pkt, t_rx_ns, reply=self._kind)

    def stop(self) -> bool:
        """Stop 1 in the reply (RSI_MOVECORR returns on the robot): the path has been done for
        ``rsi.stop_settle_ms``.  Only DONE ends the robot's motion: a hold or a fault keeps the
        robot in RSI, held still, for the operator to resume or abort.  ``rtctl calibrate
        capture`` ends a session too, once its pair is taken (RsiSession.released)."""
        return self._done_replies >= self._stop_after or self.ctl.rsi.released

    def held(self, pkt: RobotPacket, t_rx_ns: int, t_tx_ns: int) -> None:
        """The reply watch answered this packet "stay still" while the loop stalled (``watch``):
        what was prepared is for a packet long gone; the controller books the packet."""
        p, self._prepared = self._prepared, None
        if p is not None:
            self.ctl.discard(p)
        self._fallback("watch")
        self.ctl.held(pkt, t_rx_ns, t_tx_ns)

    def hold(self) -> tuple[float, ...]:
        """The reply values that keep the robot still (a malformed packet's answer)."""
        return self.ctl.hold_correction()

    def after_reply(self) -> None:
        """The reply is out: deferred work, the timer for the next preparation, then the gap for
        the loop's other work (rtctl/runtime/gap.py)."""
        self._done_replies = self._done_replies + 1 if self.ctl.state is State.DONE else 0
        self.ctl.after_reply()
        self._schedule()
        if self.gap is not None:
            self.gap.replied()

    # ----- internals -----

    def _fallback(self, kind: str) -> None:
        self._kind = kind
        self.counts[kind] += 1
        self._not_prepared = "first"
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _misfit(self, p: Prepared, ipoc: int, delay: int | None, t_rx_ns: int) -> str | None:
        if ipoc != p.ipoc:
            return "ipoc"
        if (delay or 0) != p.delay:
            return "delay"
        if self.ctl.generation != p.generation:
            return "changed"
        if t_rx_ns > self._deadline_ns(p):
            return "stale"
        return None

    def _deadline_ns(self, p: Prepared) -> int:
        """The last arrival a prepared reply is still sent to (after it: ``stale``).

        A packet that comes late does not make its reply wrong: the reply is for the robot's
        instant, its IPOC, whenever the packet reaches us.  The tracker's staleness limit, too, is
        judged on the robot's clock (ToolPoseSource.age_ms), which a late packet does not move on:
        the sample's age judged at the due time is its age at the packet.  Computing the reply
        afresh, on a loop that was held up with the packet, is what would make it late.  So the
        window is a whole cycle.  Later than that, the next packet was due too: the robot or this
        host stalled for longer than the cycle the reply was made for, and the reply is computed
        on what is known then.
        """
        return p.t_due_ns + self.cycle_ns

    def _observe(self, ipoc: int, t_rx_ns: int) -> None:
        """The phase: when this packet came, smoothed (the robot's clock is steady, the
        arrivals jitter); a jump of more than half a cycle starts the estimate afresh."""
        est = self._t_est_ns
        if est is not None and self._last_ipoc is not None:
            due = est + (ipoc - self._last_ipoc) * 1_000_000
            miss = t_rx_ns - due
            est = due + round(PHASE_GAIN * miss) if abs(miss) < self.cycle_ns // 2 else t_rx_ns
        else:
            est = t_rx_ns
        self._t_est_ns, self._last_ipoc = est, ipoc

    def _schedule(self) -> None:
        if self._call_later is None or self.lead_ns == 0 or self._t_est_ns is None or self._last_ipoc is None:
            return
        if self._prepared is not None:
            return  # prepared already (this reply answered a repeated packet)
        if self._timer is not None:
            self._timer.cancel()
        # asyncio's epoll wait rounds its timeout up to a whole millisecond, so a timer wakes up
        # to 1 ms after its time (plus the wake-up): it is set TIMER_SLACK_NS earlier, and the
        # preparation runs between lead and lead + 1 ms before the packet.
        t_fire_ns = self._t_est_ns + self.cycle_ns - self.lead_ns - TIMER_SLACK_NS
        delay_s = max(0.0, (t_fire_ns - self.clock_ns()) / 1e9)
        self._timer = self._call_later(delay_s, self.prepare_now)

    def prepare_now(self) -> None:
        """Prepare the reply to the next packet (the timer's callback; tests call it directly)."""
        self._timer = None
        if self._t_est_ns is None or self._last_ipoc is None:
            return
        ipoc = self._last_ipoc + self.ctl.cfg.rsi.cycle_ms
        p = self.ctl.prepare(ipoc, self._t_est_ns + self.cycle_ns)
        if isinstance(p, str):
            self._not_prepared = p
            return
        self._prepared = p
        self._reply = self.builder.build(ipoc, p.out, self.stop())
