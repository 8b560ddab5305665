"""The robot's RSI session, as its packets show it.

From nothing but the packets this knows: when the robot switched RSI on (a new session: the first
packet, an IPOC going backwards, or a jump past ``RSI_RESTART_GAP_MS``; the controller answers a
repeated IPOC, a duplicated datagram, without passing it on), whether the session has
run long enough for motion to start, the robot's cycle (its smallest IPOC step), and the total
correction C the robot has really applied.  A reply that reaches the robot too late is never
applied; the robot says so by raising ``<Delay>``, and that increment is taken back out of C.

It decides nothing about motion: the controller asks it (``blocker``) and tells it what it sent
(``sent``).  All times are monotonic seconds, the packet's receive time.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Sequence

import numpy as np

from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.runtime.safety import Blocker, Refusal

log = logging.getLogger(__name__)

Vec6 = np.ndarray | Sequence[float]  # six floats: a tuple from the cycle, or an array

# A packet more than this far from the last IPOC (or going backwards) means RSI was restarted.
RSI_RESTART_GAP_MS = 1000
# A gap this long in the IPOC ends a session that was told to Stop: the robot left RSI_MOVECORR(),
# switched RSI off and on again (10 cycles of 4 ms with no packet; a live session loses no more).
SESSION_GAP_MS = 40
# Motion starts only once the robot's RSI session has run this many cycles: a session seen for a
# packet or two may be one the robot is about to time out (it kept calling RSI_ON while nobody
# answered), and a path started on it would fault on the robot's next RSI_ON.
MIN_SESSION_CYCLES = 25
# No packet for this long: the robot is not connected (50 of its 4 ms cycles).
SILENCE_S = 0.2


class RsiSession:
    """IPOC, Delay and C of the robot's current RSI session."""

    def __init__(self, cycle_ms: int) -> None:
        self.cycle_ms = cycle_ms  # rsi.cycle_ms: what the robot's IPOC steps must agree with
        self.p0: np.ndarray | None = None  # robot pose at RSI_ON (RIst of the session's first packet)
        self.total = np.zeros(6)  # accumulated Cartesian correction C, mm and deg
        self.total_joint_deg = np.zeros(6)  # accumulated joint correction (joint mode)
        self.last_ipoc: int | None = None
        self.cycles = 0  # packets since the robot's RSI_ON
        # Smallest IPOC step of the session: the robot's cycle in ms (a lost packet only makes a
        # step larger).  The one robot-side RSI setting its packets reveal; see cycle_mismatch.
        self.min_ipoc_step: int | None = None
        # Increments sent, newest last: the Cartesian one, the joint one it became (joint mode,
        # else None) and the caller's note of how to undo its cycle.  A late reply's increment is
        # never applied by the robot (it says so by raising <Delay>), so it is taken back out of
        # the totals (_forget_lost), in either correction mode and either RSI mode.
        self._sent: deque[tuple[Vec6, Vec6 | None, object]] = deque(maxlen=32)
        # The notes of the increments this packet's <Delay> took back, oldest first.
        self.lost: list[object] = []
        self.restarts = 0  # sessions after the first
        # Stop 1 in every reply until this session ends: ``rtctl calibrate capture`` has its
        # pair, and the capture program's RSI_MOVECORR() returns to move on (capture.py).
        self.released = False
        # (receive time, IPOC) of this session's latest packets: the robot's clock, see robot_ms_since.
        self._clock: deque[tuple[float, int]] = deque(maxlen=64)
        self.last_rx_mono_s = 0.0
        self.last_delay = 0  # the robot's <Delay>: replies it got too late, this session

    def on_packet(self, pkt: RobotPacket, now_s: float) -> bool:
        """Account for one packet; True if it opened a new session (C is then zero)."""
        self.last_rx_mono_s = now_s
        prev_delay, self.last_delay = self.last_delay, pkt.delay or 0
        self.lost = []
        last = self.last_ipoc
        if self.released and last is not None and pkt.ipoc - last > SESSION_GAP_MS:
            self.released = False  # the robot left RSI_MOVECORR(), switched RSI off and on
        new = last is None or pkt.ipoc <= last or pkt.ipoc - last > RSI_RESTART_GAP_MS
        if new:
            self._open(pkt)
        else:
            assert last is not None
            self._forget_lost(self.last_delay - prev_delay)
            step = pkt.ipoc - last
            if self.min_ipoc_step is None or step < self.min_ipoc_step:
                self.min_ipoc_step = step
        self.last_ipoc = pkt.ipoc
        self.cycles += 1
        self._clock.append((now_s, pkt.ipoc))
        return new

    def robot_ms_since(self, t_s: float, now_s: float) -> float | None:
        """How long the robot has run since the instant ``t_s``, by its own clock (IPOC), until
        ``now_s`` (monotonic s; the packet's receive time in the cycle); None when this
        session's packets do not reach back to ``t_s``.

        On a real robot this is the wall time: it sends every cycle, its IPOC counts the
        milliseconds.  It is less when the robot's packets were read late: a daemon that stalled
        reads a backlog, and a sample read just before the stall was taken a cycle of the
        robot's, not the stall, before the first packet of it.  It is also less when the robot
        itself stood still (an emulated cell whose process stalled, robot, tracker and all): it
        moved for none of that time, on nothing it had not been told.  The instant ``t_s`` is
        placed after the newest packet read before it, by at most one cycle, so that a late
        read makes the answer larger, never smaller.
        """
        clock = self._clock
        if not clock or t_s < clock[0][0]:
            return None
        t_j, ipoc_j = next(entry for entry in reversed(clock) if entry[0] <= t_s)
        robot_at_t_ms = ipoc_j + min((t_s - t_j) * 1000.0, float(self.cycle_ms))
        t_last, ipoc_last = clock[-1]
        return ipoc_last - robot_at_t_ms + max(now_s - t_last, 0.0) * 1000.0

    def _open(self, pkt: RobotPacket) -> None:
        if self.last_ipoc is not None:
            self.restarts += 1
        log.info("robot switched RSI on: IPOC %d, session %d", pkt.ipoc, self.restarts + 1)
        self.cycles = 0
        self.min_ipoc_step = None
        self._sent.clear()
        self._clock.clear()  # a new session's IPOC is a new clock
        self.p0 = np.array(pkt.rist, dtype=float) if pkt.rist is not None else None
        self.total = np.zeros(6)
        self.total_joint_deg = np.zeros(6)

    def sent(self, delta: Vec6, note: object = None, joint_deg: Vec6 | None = None) -> None:
        """This cycle's increment went out: the robot adds it to C (if it is in time).

        ``delta`` is the Cartesian increment (mm, deg); in joint mode ``joint_deg`` is the joint
        increment the reply carries for it.  ``note`` comes back in :attr:`lost` if the robot says
        the reply was late: what the caller needs to undo the cycle (the controller puts the path
        back where it was).
        """
        self.total += delta
        if joint_deg is not None:
            self.total_joint_deg += joint_deg
        self._sent.append((delta, joint_deg, note))

    def seal(self) -> None:
        """The cycles sent so far can no longer be undone (an operator command came between):
        their increments are still taken back if late, but without their notes."""
        self._sent = deque(((d, q, None) for d, q, _ in self._sent), maxlen=self._sent.maxlen)

    def _forget_lost(self, n_late: int) -> None:
        """The robot counted ``n_late`` more late replies: their increments never moved it.

        True in both modes with the right HOLDON: ``#RELATIVE`` + HOLDON=0 adds nothing for a
        missed reply, ``#ABSOLUTE`` + HOLDON=1 keeps the last total it got.  C then stays what
        the robot has, and the next reply's total is one limited step from it, not a catch-up
        jump of every step the robot missed.  The same holds for AKorr's joint totals.
        """
        for _ in range(min(max(n_late, 0), len(self._sent))):
            delta, joint_deg, note = self._sent.pop()
            self.total -= delta
            if joint_deg is not None:
                self.total_joint_deg -= joint_deg
            self.lost.insert(0, note)

    @property
    def just_steady(self) -> bool:
        """This packet made the session steady (once a session): time to check its settings."""
        return self.cycles == MIN_SESSION_CYCLES

    def blocker(self, now_s: float) -> Blocker | None:
        """Why motion may not start on this session now, or None."""
        if self.p0 is None or now_s - self.last_rx_mono_s > SILENCE_S:
            return Blocker(Refusal.ROBOT_NOT_CONNECTED, "robot not connected (no RSI packets)")
        if self.cycles < MIN_SESSION_CYCLES:
            return Blocker(
                Refusal.RSI_NOT_STEADY,
                f"robot's RSI session not steady yet ({self.cycles} of {MIN_SESSION_CYCLES} cycles)",
            )
        mismatch = self.cycle_mismatch()
        return Blocker(Refusal.RSI_CYCLE, mismatch) if mismatch else None

    def cycle_mismatch(self) -> str | None:
        """The robot's cycle (from its IPOC steps) against ``rsi.cycle_ms``, or None if they agree.

        Of the robot's RSI settings only the cycle shows in its packets (IPOC is a millisecond
        stamp).  ``#RELATIVE``/``#ABSOLUTE`` and HOLDON do not: nothing in ``<Rob>`` tells them.
        """
        step, want = self.min_ipoc_step, self.cycle_ms
        if step is None or step == want:
            return None
        return (
            f"the robot's IPOC advances by {step} ms a packet but rsi.cycle_ms = {want}: "
            f"RSI_ON's cycle (#IPO_FAST 4 ms, #IPO 12 ms) and the daemon disagree, the path "
            f"would run {want / step:.3g}x its speed"
        )
