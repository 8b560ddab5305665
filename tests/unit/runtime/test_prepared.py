"""Reply first (rtctl.runtime.prepared): each reply is computed before its packet, and when it cannot be
used the packet gets exactly the reply it would have got without preparation.

Two controllers see the same packets and tracker samples: one with the preparer, one computing
every reply on arrival (the reference).  The estimator is off so that both measure the same
sample (with it, the prepared reply also sees the samples of the last millisecond, which is the
point of preparing late).  The event loop's timer is the test's: it fires when the test says.
"""

from __future__ import annotations

import asyncio
from dataclasses import replace

import numpy as np
import pytest

from rtctl.drivers.rsi import builder_for
from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.examples import thesis_cut_path
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.gap import ReplyGap
from rtctl.runtime.prepared import KINDS, ReplyPreparer, reply_counts
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES
from rtctl.runtime.safety import Phase, State
from rtctl.testing.memory import MemoryTracker

CYCLE_NS = 4_000_000
START = np.array([1470.0, -25.0, 830.0, 0.0, 0.0, 180.0])
ZERO6 = (0.0,) * 6


LEAD_MS = 1.0  # reply-first's lead, as the default rsi.prepare_lead_ms (the tests hold it fixed)


class Handle:
    def __init__(self, delay_s: float, fn: object) -> None:
        self.delay_s, self.fn, self.cancelled = delay_s, fn, False

    def cancel(self) -> None:
        self.cancelled = True


class Timer:
    """``loop.call_later`` as the test runs it: the handles wait until :meth:`fire`."""

    def __init__(self) -> None:
        self.handles: list[Handle] = []

    def __call__(self, delay_s: float, fn: object) -> Handle:
        h = Handle(delay_s, fn)
        self.handles.append(h)
        return h

    def fire(self) -> bool:
        live = [h for h in self.handles if not h.cancelled]
        self.handles.clear()
        for h in live:
            h.fn()  # type: ignore[operator]
        return bool(live)


class Side:
    """A controller, its tracker and a robot that obeys it (#RELATIVE: it adds each reply)."""

    def __init__(self, cfg: Config, clock: list[int]) -> None:
        self.tracker = MemoryTracker(lambda: clock[0] / 1e9)
        self.rows: list[tuple[object, ...]] = []
        self.ctl = Controller(cfg, self.tracker, record=self.rows.append, clock=lambda: clock[0] / 1e9)
        self.commanded = START.copy()


class Rig:
    def __init__(
        self,
        mode: str = "relative",
        correction: str = "cartesian",
        estimator: bool = False,
    ) -> None:
        cfg = Config()
        cfg = replace(
            cfg,
            rsi=replace(cfg.rsi, mode=mode, correction=correction),  # type: ignore[arg-type]
            control=replace(cfg.control, estimator=estimator, feed_scale=10.0),
        )
        self.t_ns = [10_000 * CYCLE_NS]
        self.timer = Timer()
        self.ref = Side(cfg, self.t_ns)
        self.dut = Side(cfg, self.t_ns)
        r = cfg.rsi
        builder = builder_for(r.sentype, r.correction, r.cartesian_element, r.joint_element, False, None)
        self.prep = ReplyPreparer(self.dut.ctl, builder, LEAD_MS, self.timer, clock_ns=lambda: self.t_ns[0])
        self.builder = builder
        self.ipoc = 1_000_000
        self.delay = 0
        self.kinds: list[str] = []
        self.mode = mode

    def packet(self, side: Side, ipoc: int) -> RobotPacket:
        here = tuple(float(v) for v in side.commanded)
        q = (0.0, -90.0, 90.0, 0.0, 45.0, 0.0)
        return RobotPacket(ipoc, here, here, q, q, self.delay)  # type: ignore[arg-type]

    def step(
        self,
        prepare: bool = True,
        late_ns: int = 0,
        ipoc_step: int = 4,
        between: object = None,
        samples: bool = True,
        late_reply: bool = False,
        after: object = None,
    ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """One cycle: samples of the tool, the preparation (if the timer is let fire), anything
        ``between`` (a callable on both controllers), then the packet, ``late_ns`` late, and
        anything ``after`` it;
        ``late_reply``: the reply reaches the robot too late (not applied, counted in Delay)."""
        self.ipoc += ipoc_step
        for side in (self.ref, self.dut):
            if samples:
                side.tracker.put(side.commanded)
        if prepare:
            self.timer.fire()
        if callable(between):
            between(self.ref.ctl)
            between(self.dut.ctl)
        self.t_ns[0] += ipoc_step * 1_000_000 + late_ns
        out_ref = self.ref.ctl.cycle(self.packet(self.ref, self.ipoc), self.t_ns[0])
        self.ref.ctl.after_reply()  # as the daemon's link does without preparation
        out_dut = self._link(self.packet(self.dut, self.ipoc), self.t_ns[0], after)
        if callable(after):
            after(self.ref.ctl)
        self.t_ns[0] -= late_ns  # the robot's clock does not move with one late packet
        if late_reply:
            self.delay += 1
            return out_ref, out_dut
        for side, out in ((self.ref, out_ref), (self.dut, out_dut)):
            if self.mode == "relative":
                side.commanded = side.commanded + np.array(out)
            else:
                side.commanded = START + np.array(out)
        return out_ref, out_dut

    def _link(self, pkt: RobotPacket, t_rx_ns: int, after: object = None) -> tuple[float, ...]:
        """What drivers/rsi.py does with a parsed packet."""
        if callable(after):
            after(self.dut.ctl)
        reply = self.prep.take(pkt.ipoc, pkt.delay, t_rx_ns)
        if reply is not None:
            p = self.prep._pending
            assert p is not None and reply == self.builder.build(pkt.ipoc, p.out)
            self.prep.committed(pkt, t_rx_ns)
            self.kinds.append("prepared")
            out = p.out
        else:
            out = self.prep.compute(pkt, t_rx_ns)
            self.kinds.append(self.prep._kind)
            reply = self.builder.build(pkt.ipoc, out)
        assert f"<IPOC>{pkt.ipoc}</IPOC>".encode() in reply  # every reply names its packet
        self.prep.after_reply()
        return out

    def into_the_cut(self) -> None:
        for _ in range(MIN_SESSION_CYCLES):
            self.step()
        for ctl in (self.ref.ctl, self.dut.ctl):
            ctl.load_path(thesis_cut_path())
            ctl.command("arm")
            ctl.command("start")
        for _ in range(3000):
            self.step()
            if self.dut.ctl.phase is Phase.CUT and self.ref.ctl.phase is Phase.CUT:
                break
        assert self.dut.ctl.phase is Phase.CUT and self.dut.ctl.state is State.RUNNING


def same(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    # The reply carries 5 decimals; the controllers agree to the last bit.
    return a == b


def test_a_prepared_reply_is_the_reply_computed_on_arrival_to_the_last_bit() -> None:
    rig = Rig()
    rig.into_the_cut()
    outs = [rig.step() for _ in range(200)]
    assert all(same(r, d) for r, d in outs)
    assert any(np.any(np.array(d) != 0) for _, d in outs)  # the robot moves: a real comparison
    assert rig.kinds[0] == "first" and set(rig.kinds[1:]) == {"prepared"}
    # The state the packet's bookkeeping leaves is the reference's too.
    assert np.array_equal(rig.ref.ctl.total, rig.dut.ctl.total)
    assert rig.dut.rows[-1].reply == "prepared" and rig.ref.rows[-1].reply == "off"
    # the recording says the same
    assert rig.dut.rows[-1]._replace(reply="") == rig.ref.rows[-1]._replace(reply="")


@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_every_fallback_gives_the_packet_the_reply_it_would_have_got(mode: str) -> None:
    rig = Rig(mode)
    rig.into_the_cut()

    def check(kind: str, **step: object) -> None:
        n = len(rig.kinds)
        r, d = rig.step(**step)  # type: ignore[arg-type]
        assert rig.kinds[n] == kind and same(r, d), (kind, r, d)
        r, d = rig.step()  # and the next one is prepared again, and still the same
        assert rig.kinds[n + 1] == "prepared" and same(r, d), (kind, "after")

    check("early", prepare=False)  # the packet came before the timer fired
    check("stale", late_ns=4_500_000)  # more than a cycle past due: prepared 5.5 ms before it came
    check("ipoc", ipoc_step=8)  # a packet lost on the way

    def robot_counts_a_late_reply(_ctl: Controller) -> None:
        rig.delay = 1  # both robots say so in this packet

    check("delay", between=robot_counts_a_late_reply)
    check("changed", between=lambda ctl: ctl.command("hold"))
    assert rig.dut.ctl.state is State.HOLD and rig.ref.ctl.state is State.HOLD
    check("changed", between=lambda ctl: ctl.command("resume"))
    assert rig.dut.ctl.state is State.RUNNING
    counts = reply_counts(rig.prep.counts, rig.dut.ctl.stats.cycles)
    assert set(counts) == set(KINDS) and sum(counts.values()) == rig.dut.ctl.stats.cycles
    assert [counts[k] for k in ("early", "stale", "ipoc", "delay", "changed")] == [1, 1, 1, 1, 2]


def test_a_packet_up_to_a_cycle_late_gets_its_prepared_reply() -> None:
    """The robot's instant is its IPOC, not our arrival time: a reply computed afresh for a late
    packet would be the same reply, only later (the reference computes it on arrival)."""
    rig = Rig()
    rig.into_the_cut()
    sent = "prepared"
    for late_ns, kind in ((2_500_000, sent), (4_000_000, sent), (4_000_001, "stale")):
        r, d = rig.step(late_ns=late_ns)
        assert rig.kinds[-1] == kind and same(r, d), late_ns
        assert np.any(np.array(d) != 0)  # cutting: the reply moves the robot
        r, d = rig.step()  # on the robot's grid again: the phase starts afresh from it
        assert rig.kinds[-1] == sent and same(r, d)


@pytest.mark.parametrize(("blind", "late_ns"), [(3, 1_000_000), (3, 3_900_000), (4, 1_000_000)])
def test_a_late_packet_at_the_staleness_limit_gets_the_reply_computed_on_its_arrival(
    blind: int, late_ns: int
) -> None:
    """The tracker's staleness limit (20 ms) is judged on the robot's clock, which a late packet
    does not move on: a sample 20 ms old at the due time steers the packet still, however late
    within the cycle it comes, and one 24 ms old holds the robot, as the reference (computing on
    arrival) does.  Judged by the wall clock, the prepared reply would steer where the
    reference holds."""
    rig = Rig()
    assert rig.dut.ctl.cfg.limits.tracker_stale_ms == 20.0
    rig.into_the_cut()
    rig.step()  # the last samples, 4 ms before this packet
    for _ in range(blind):  # no samples: 8, 12, 16 (and 20) ms old at these packets
        assert same(*rig.step(samples=False))
    r, d = rig.step(samples=False, late_ns=late_ns)  # 20 (24) ms old at its due time
    assert rig.kinds[-1] == "prepared" and same(r, d)
    held = State.HOLD if blind == 4 else State.RUNNING
    assert rig.dut.ctl.state is held and rig.ref.ctl.state is held


@pytest.mark.parametrize(("after_ms", "age_ms", "blind"), [(1, 19.0, 5), (3, 21.0, 6)])
def test_with_the_estimator_on_the_prepared_reply_steers_at_19_ms_and_holds_at_21(
    after_ms: int, age_ms: float, blind: int
) -> None:
    """As shipped, the estimator is on: the prepared reply is predicted from the newest sample
    to the packet's due time.  The last sample comes ``after_ms`` after a packet; at the
    packets after it, on the robot's 4 ms clock, it is 3, 7, .., 19 ms old (1, 5, .., 21 ms).
    The prepared reply still steers on a sample 19 ms old and holds the robot at 21 ms, where
    the reply computed on arrival does, and the same cycle.  (The two robots' poses are not
    compared to the bit here: each predicts to its own instant, and their paths part by µm.)"""
    rig = Rig(estimator=True)
    assert Config().control.estimator and rig.dut.ctl.pose_source.estimator is not None
    assert rig.dut.ctl.cfg.limits.tracker_stale_ms == 20.0
    rig.into_the_cut()
    rig.step()
    rig.t_ns[0] += after_ms * 1_000_000  # the tracker's last samples, then none
    for side in (rig.ref, rig.dut):
        side.tracker.put(side.commanded)
    rig.t_ns[0] -= after_ms * 1_000_000
    sent = "prepared"
    for _ in range(blind - 1):
        r, d = rig.step(samples=False)
        assert rig.kinds[-1] == sent and rig.dut.ctl.state is rig.ref.ctl.state is State.RUNNING
        assert np.any(np.array(d) != 0) and np.any(np.array(r) != 0)  # both cutting on the estimate
    still = rig.dut.ctl.hold_correction()
    r, d = rig.step(samples=False)  # the sample is age_ms old at this packet
    sample = rig.dut.tracker.latest()
    assert sample is not None
    assert rig.dut.ctl.pose_source.age_ms(sample, rig.t_ns[0] / 1e9) == pytest.approx(age_ms)
    if age_ms < 20.0:
        assert rig.kinds[-1] == sent and d != still and r != ZERO6
        assert rig.dut.ctl.state is rig.ref.ctl.state is State.RUNNING
    else:
        # "Stay still", prepared as the reference computes it on arrival.
        assert rig.kinds[-1] == sent and d == r == still == ZERO6
        assert rig.dut.ctl.state is rig.ref.ctl.state is State.HOLD
        assert "tracker sample is stale (21.0 ms old)" in rig.dut.ctl.alarms[-1].message


def test_a_prepared_reply_the_robot_got_too_late_is_undone_like_one_computed_on_arrival() -> None:
    rig = Rig()
    rig.into_the_cut()
    for _ in range(100):
        rig.step()
    for _ in range(3):  # three prepared replies in a row come too late
        assert same(*rig.step(late_reply=True))
    outs = [rig.step() for _ in range(50)]
    assert all(same(r, d) for r, d in outs)
    assert rig.dut.ctl.stats.lost_steps_redone == rig.ref.ctl.stats.lost_steps_redone == 3
    assert np.array_equal(rig.dut.ctl.sp, rig.ref.ctl.sp)
    assert np.array_equal(rig.dut.commanded, rig.ref.commanded)


def test_a_late_timer_never_prepares_for_a_packet_already_answered() -> None:
    rig = Rig()
    rig.into_the_cut()
    rig.step(prepare=False)  # answered on arrival; its timer is cancelled
    assert rig.kinds[-1] == "early"
    stale = [h for h in rig.timer.handles if h.cancelled]
    assert len(stale) == 1 and len([h for h in rig.timer.handles if not h.cancelled]) == 1


def test_a_repeated_packet_is_answered_still_and_the_next_keeps_its_prepared_reply() -> None:
    rig = Rig()
    rig.into_the_cut()
    for side in (rig.ref, rig.dut):
        side.tracker.put(side.commanded)
    rig.timer.fire()  # the reply for the next packet is prepared, on these samples
    pkt = rig.packet(rig.dut, rig.ipoc)  # the last packet, again
    total = rig.dut.ctl.total.copy()
    assert rig._link(pkt, rig.t_ns[0] + 100_000) == ZERO6
    assert rig.kinds[-1] == "repeat" and np.array_equal(rig.dut.ctl.total, total)
    assert rig.ref.ctl.cycle(rig.packet(rig.ref, rig.ipoc), rig.t_ns[0] + 100_000) == ZERO6
    assert rig.ref.ctl.state is State.RUNNING and rig.dut.ctl.state is State.RUNNING  # no "restart"
    r, d = rig.step(prepare=False, samples=False)  # no second preparation: it was prepared
    assert rig.kinds[-1] == "prepared" and same(r, d)


def test_joint_corrections_are_computed_on_arrival() -> None:
    rig = Rig(correction="joint")
    for _ in range(5):
        rig.step()
    assert rig.kinds[0] == "first" and set(rig.kinds[1:]) == {"joint"}


def test_the_preparation_runs_the_lead_before_the_packet_is_due() -> None:
    rig = Rig()
    for _ in range(3):
        rig.step(prepare=False)
    (h,) = [h for h in rig.timer.handles if not h.cancelled]
    # After a reply at t_rx (the test's clock stands there): next packet due 4 ms later; the
    # timer is set a millisecond earlier still, for the event loop's whole-millisecond waits.
    assert h.delay_s == pytest.approx((4.0 - LEAD_MS - 1.0) / 1000.0, abs=1e-9)


def test_the_phase_follows_the_robot_and_ignores_jitter() -> None:
    rig = Rig()
    for k in range(200):  # every packet 0.3 ms early or late, in turn, around the robot's 4 ms
        rig.step(late_ns=300_000 if k % 2 else -300_000)
    est = rig.prep._t_est_ns
    assert est is not None and abs(est - rig.t_ns[0]) < 40_000  # the grid, within 40 µs
    assert set(rig.kinds[1:]) == {"prepared"}  # jitter inside the lead costs no preparation


def test_after_a_command_the_next_reply_is_prepared_again() -> None:
    """A command withdraws the reply prepared before it; once the command is done, the event
    loop prepares the next packet's reply again (ReplyPreparer.dropped).  So that packet is not
    computed on its arrival, and its reply is the one computed on arrival after the command."""
    rig = Rig()
    rig.into_the_cut()
    sent = "prepared"

    def command(name: str) -> object:
        def run(ctl: Controller) -> None:
            ctl.command(name)
            if ctl is rig.dut.ctl:
                assert rig.timer.fire()  # the loop's next callback: the preparation again

        return run

    for name, state in (("hold", State.HOLD), ("resume", State.RUNNING)):
        r, d = rig.step(between=command(name))
        assert rig.kinds[-1] == sent and same(r, d), name
        assert rig.dut.ctl.state is state and rig.ref.ctl.state is state
    assert rig.prep.counts["changed"] == 0
    outs = [rig.step() for _ in range(50)]
    assert all(same(r, d) for r, d in outs) and set(rig.kinds[-50:]) == {sent}
    assert np.any(np.array(outs[-1][1]) != 0)  # resumed: the robot moves again
    assert np.array_equal(rig.ref.ctl.total, rig.dut.ctl.total)


def test_a_packet_before_the_preparation_again_is_computed_on_arrival_and_the_next_prepared() -> None:
    rig = Rig()
    rig.into_the_cut()
    r, d = rig.step(between=lambda ctl: ctl.command("hold"))  # the loop had no time to prepare
    assert rig.kinds[-1] == "changed" and same(r, d)
    r, d = rig.step()  # the preparation again finds its packet answered; this one is prepared
    assert rig.kinds[-1] == "prepared" and same(r, d)


def test_stop_is_said_once_the_path_has_been_done_for_the_settle_time_and_not_before() -> None:
    """Stop 1 (RSI_MOVECORR returns on the robot) only after DONE has lasted rsi.stop_settle_ms
    (200 ms: 50 replies), and in the prepared reply's bytes too."""
    rig = Rig()
    rig.into_the_cut()
    states: list[State] = []
    stops: list[bool] = []
    for _ in range(20000):
        rig.step()
        states.append(rig.dut.ctl.state)
        stops.append(rig.prep.stop())
        if stops[-1]:
            break
    done_at, first_stop = states.index(State.DONE), stops.index(True)
    assert not any(stops[:first_stop]) and all(s is State.DONE for s in states[done_at:])
    assert first_stop - done_at == 50 - 1  # the 50th reply since DONE is the first with Stop 1
    rig.prep.builder = builder_for("ImFree", "cartesian", "RKorr", "AK", True, None)
    rig.prep.prepare_now()  # the next packet's reply, prepared: it carries the Stop
    assert b"<Stop>1</Stop>" in rig.prep._reply
    rig.dut.ctl.command("arm")  # a new run: no Stop until that one is done
    rig.prep.after_reply()
    assert not rig.prep.stop()


def test_a_packet_the_reply_watch_answered_is_booked_still_and_the_path_waits() -> None:
    """The loop stalled and the watch answered "stay still" (drivers/rsi_watch.py): once back,
    the packet is in the recording as a "watch" row with the hold reply, and the path has not
    moved on for it (the robot did not)."""
    rig = Rig()
    rig.into_the_cut()
    ctl = rig.dut.ctl
    sp_before, total_before, rows = ctl.sp.copy(), ctl.total.copy(), len(rig.dut.rows)
    rig.ipoc += 4
    rig.t_ns[0] += 4_000_000
    rig.prep.held(rig.packet(rig.dut, rig.ipoc), rig.t_ns[0], rig.t_ns[0] + 50_000)
    row = rig.dut.rows[-1]
    assert len(rig.dut.rows) == rows + 1 and row.reply == "watch" and row.ipoc == rig.ipoc  # type: ignore[attr-defined]
    assert (row.corr_x, row.corr_y, row.corr_z) == (0.0, 0.0, 0.0)  # type: ignore[attr-defined]
    assert np.array_equal(ctl.sp, sp_before) and np.array_equal(ctl.total, total_before)
    assert ctl.state is State.RUNNING and rig.prep.counts["watch"] == 1
    _, d = rig.step()  # the next packet: computed on arrival (what was prepared is gone), and moves
    assert rig.kinds[-1] in ("first", "ipoc", "early") and np.any(np.array(d) != 0)


async def test_after_each_reply_the_preparer_lets_the_waiting_requests_run() -> None:
    rig = Rig()
    rig.prep.gap = gap = ReplyGap(cycle_ms=4)
    gap.max_wait_s = 60.0
    request = asyncio.create_task(gap.wait())
    await asyncio.sleep(0)
    assert not request.done()
    rig.step()  # a packet, its reply, the bookkeeping: then the gap
    await asyncio.wait_for(request, 1.0)
