"""The controller: one robot packet in → one correction out, around the cycle's step function.

The cycle itself is :func:`rtctl.runtime.cycle.step`, a function of values: the controller holds
its current :class:`~rtctl.runtime.cycle.CycleState`, gathers each cycle's inputs (the packet, the
tool pose from :mod:`rtctl.runtime.tool_pose`, the checks' results), and adopts the state the step
returns.  Around it the controller owns what is not a value: the robot's RSI session
(:mod:`rtctl.runtime.rsi_session`: new RSI_ON, its cycle, the total C it has applied), the
operator's commands and the start blockers.

A reply prepared before its packet (rtctl/runtime/prepared.py) is the same step on predicted
inputs: :meth:`Controller.commit` adopts its state once the reply is sent, and
:meth:`Controller.discard` drops it, which changes nothing.  Every change a prepared reply cannot
have foreseen (a command, an alarm, a path, a new RSI session) counts up :attr:`generation`, and a
reply prepared in an older one is not sent.  :attr:`on_drop` is called after each such change,
once the controller's state is whole again.

The cycle never awaits or touches the disk, and its few log lines (alarms) only queue a record
(rtctl/runtime/logsetup.py).  The recorder and telemetry get a row appended to an in-memory queue.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rtctl.drivers.rsi_protocol import RobotPacket
from rtctl.drivers.tracker import Tracker
from rtctl.errors import PathFileError, SafetyError
from rtctl.path import ToolPath
from rtctl.path_frames import require_base
from rtctl.recording import CycleRow
from rtctl.runtime import commands
from rtctl.runtime.blockers import Envelope, arm_blocker, start_blocker
from rtctl.runtime.config import Config
from rtctl.runtime.cycle import (
    ZERO6,
    Alarm,
    CycleParams,
    CycleState,
    HoldCause,
    Step,
    Track,
    cycle_params,
    step,
)
from rtctl.runtime.inputs import gather, loop_mode
from rtctl.runtime.interlocks import InterlockConfig
from rtctl.runtime.robotsetup import robot_model
from rtctl.runtime.rsi_session import RsiSession
from rtctl.runtime.safety import Blocker, Phase, State
from rtctl.runtime.tool_pose import ToolPoseSource

log = logging.getLogger(__name__)

__all__ = ["Alarm", "Controller", "CycleStats", "HoldCause", "Prepared"]

Edit = Callable[[CycleState], CycleState]


@dataclass
class CycleStats:
    cycles: int = 0
    repeats: int = 0  # packets with the IPOC of the one before (answered "stay still")
    lost_steps_redone: int = 0  # path steps the robot got too late, sent again (_undo_lost)
    err_norm_mm: float = float("nan")  # the adopted state's (CycleState.err_norm_mm)


@dataclass(frozen=True, slots=True)
class Prepared:
    """A reply computed before its packet arrived (Controller.prepare)."""

    ipoc: int  # the packet it answers
    t_due_ns: int  # when that packet was expected (monotonic)
    delay: int  # the robot's Delay it assumes: a grown one means a reply was lost since
    generation: int  # the controller's generation it was computed in (a command changes it)
    out: tuple[float, ...]  # the reply's values
    step: Step  # the cycle's state, row and increment, adopted if the reply is sent


Check = Callable[[], str | None]  # None: fine; else why not


@dataclass(frozen=True)
class Interlocks:
    """What else refuses a start or holds a cut (the recorder, the spindle), given to the
    controller when it is built (rtctl/runtime/daemon.py); the checks run between cycles' inputs
    (rtctl/runtime/inputs.py), never inside the step."""

    preconditions: tuple[Check, ...] = ()  # start checks: the recorder works, the spindle may start
    hold: tuple[Check, ...] = ()  # mid-cut checks whose reason holds the robot
    retract: tuple[Check, ...] = ()  # ... whose hold also backs the tool off the wall (spindle)
    retract_plan: InterlockConfig | None = None  # how far and fast it backs off ([interlock])


class Controller:
    def __init__(
        self,
        config: Config,
        tracker: Tracker | None,
        record: Callable[[CycleRow], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        interlocks: Interlocks = Interlocks(),
    ) -> None:
        self.cfg = config
        # Monotonic seconds, for what happens between packets (operator commands, alarms, the
        # retract decision); the cycle itself runs on each packet's receive time.  Tests inject one.
        self.clock = clock
        self._record = record
        self.pose_source = ToolPoseSource(config, tracker)
        self.dt_s = config.rsi.cycle_ms / 1000.0
        # The model [robot] describes (the shipped KR500, another URDF, the cell's joint limits):
        # the joint corrections and the path checks use it.
        self.robot_model = robot_model(config.robot)
        self._params: CycleParams = cycle_params(config, self.robot_model, None)
        self._state = CycleState()
        self.path: ToolPath | None = None
        self.stats = CycleStats()
        self.preconditions: list[Check] = list(interlocks.preconditions)
        # Checked at arm already, and again at start: the cell's frames (frames_check.py).  An arm
        # the cut could never start from is refused while the operator is still at the cell.
        self.arm_checks: list[Check] = []
        self.hold_checks: list[Check] = list(interlocks.hold)
        self.retract_checks: list[Check] = list(interlocks.retract)
        self.rsi = RsiSession(config.rsi.cycle_ms)
        self.pose_source.robot_ms_since = self.rsi.robot_ms_since  # a sample's age on the robot's clock
        self.last_q_deg: tuple[float, ...] | None = None  # ASPos (or AIPos) of the last packet
        self.last_rsol: tuple[float, ...] | None = None  # the last packet's RSol (None: not sent)
        self.last_rist: tuple[float, ...] | None = None  # the last packet's RIst (None: not sent)
        self._last_delta: tuple[float, ...] = ZERO6  # the last increment sent
        self.generation = 0
        self._outstanding: Prepared | None = None  # prepared, neither sent nor discarded yet
        # Called after every change of the generation, once the change is made: the preparer
        # prepares again in the loop's next callback (rtctl/runtime/prepared.py).  It never calls
        # back into the controller.
        self.on_drop: Callable[[], None] | None = None
        self._interlock_cfg: InterlockConfig | None = None
        if interlocks.retract_plan is not None:
            self.interlock_cfg = interlocks.retract_plan
        self.envelope = Envelope(config.limits)

    # ----- what the status, the TUI and the daemon read -----

    @property
    def cycle_state(self) -> CycleState:
        """The current state of the cycle (a value: the next cycle replaces it)."""
        return self._state

    @property
    def state(self) -> State:
        return self._state.safety

    @property
    def alarms(self) -> tuple[Alarm, ...]:
        return self._state.alarms

    @property
    def phase(self) -> Phase:
        return self._state.track.motion.phase

    @property
    def progress(self) -> float:
        """Fraction of the cut done."""
        return self._state.track.motion.progress

    @property
    def sp(self) -> np.ndarray:
        """This cycle's setpoint (base frame, mm and deg)."""
        return np.array(self._state.track.motion.sp)

    @property
    def interlock_cfg(self) -> InterlockConfig | None:
        """The [interlock] config when a spindle is configured (the retract plan), else None."""
        return self._interlock_cfg

    @interlock_cfg.setter
    def interlock_cfg(self, value: InterlockConfig | None) -> None:
        self._interlock_cfg = value
        self._params = cycle_params(self.cfg, self.robot_model, value)

    @property
    def p0(self) -> np.ndarray | None:
        """The robot's pose at RSI_ON (RIst of the session's first packet)."""
        return self.rsi.p0

    @property
    def total(self) -> np.ndarray:
        """The accumulated Cartesian correction C the robot has applied."""
        return self.rsi.total

    @total.setter
    def total(self, value: np.ndarray) -> None:
        self.rsi.total = value

    def robot_connected(self, now: float) -> bool:
        """Packets are arriving on an RSI session steady enough for motion to start."""
        return self.rsi.blocker(now) is None

    def hold_correction(self) -> tuple[float, ...]:
        """The reply that keeps the robot still in the configured RSI mode."""
        if self._params.absolute:
            return tuple(float(v) for v in (self.rsi.total_joint_deg if self._params.joint else self.total))
        return ZERO6

    def after_reply(self) -> None:
        """The reply has gone out: the tool-pose source does its deferred work now."""
        self.pose_source.after_reply()

    # ----- operator commands (called between cycles, on the same event loop) -----

    def load_path(self, path: ToolPath) -> None:
        commands.loaded(self._state)  # refused while running or held
        require_base(path)  # the daemon takes a part-frame path through [frames] part first
        require_loop(path, self.cfg.control.feedback)
        self.path = path
        self._change(commands.loaded)

    def command(self, name: str) -> None:
        """arm / start / hold / resume / stop / ack, with their preconditions."""
        self.rsi.seal()  # a late reply from before a command is not undone across it
        target = commands.check_command(self._state, name, self.path)
        if name in ("arm", "start", "resume"):
            blocker = arm_blocker(self) if name == "arm" else self.start_blocker(name == "resume")
            if blocker:
                raise SafetyError(f"refused to {name}: {blocker}", blocker.code.value)

        def edit(s: CycleState) -> CycleState:
            here = self.p0 + self.total if self.p0 is not None else None
            return commands.command_state(self._params.seq, s, name, self.path, here)

        log.info("command %s → %s", name, target.value)
        self._change(edit)

    def start_blocker(self, resuming: bool = False) -> Blocker | None:
        """Why motion may not start now, or None."""
        return start_blocker(self, resuming)

    def outside_envelope(self) -> int | None:
        """The first point of the loaded path outside the correction envelope around the robot's
        start pose, or None (None too with no path or no pose yet); kept for the path and pose
        (rtctl/runtime/blockers.py: the daemon asks in its worker thread, the status polls)."""
        path, p0 = self.path, self.p0
        return None if path is None or p0 is None else self.envelope.first_outside(path, p0)

    def release_session(self) -> None:
        """Stop 1 in every reply until this RSI session ends (``rtctl calibrate capture``)."""
        self.rsi.released = True
        self._change(lambda s: s)  # a reply prepared before says Stop 0: it is made again

    def raise_alarm(self, code: str, message: str) -> None:
        t_s = self.clock()
        log.warning("alarm %s: %s", code, message)
        self._change(lambda s: commands.alarmed(s, code, message, t_s))

    def _change(self, edit: Edit) -> None:
        """The state changed by ``edit``: a reply prepared before is of an old generation and is
        not sent (ReplyPreparer checks it), and the preparer hears of it."""
        self._state = edit(self._state)
        self.generation += 1
        if self.on_drop is not None:
            self.on_drop()

    # ----- the cycle -----

    def cycle(self, pkt: RobotPacket, t_rx_ns: int, reply: str = "off") -> tuple[float, ...]:
        """Compute this packet's correction on its arrival. Never raises for a well-formed packet.

        ``reply`` goes into the recording: why this reply was computed on arrival rather than
        prepared before it (rtctl/runtime/prepared.py), or "off" without preparation.
        """
        if pkt.ipoc == self.rsi.last_ipoc:
            # The same datagram again (duplicated on the way): answered, and it changes nothing:
            # not a new session, no second increment, no second recording row.
            self.stats.repeats += 1
            return self.hold_correction()
        now = t_rx_ns / 1e9
        self._outstanding = None  # a reply prepared for this packet is not sent
        self._packet_in(pkt, now)
        inputs = gather(self, now, self.last_rsol, self.last_q_deg, pkt.ipoc, t_rx_ns, reply)
        st = step(self._params, self._state, inputs)
        self._state = st.state
        self._book(st, st.undo, st.row)
        return st.reply

    def prepare(self, ipoc: int, t_due_ns: int) -> Prepared | str:
        """The reply to the packet ``ipoc``, expected at ``t_due_ns``, computed now; or why not.

        The packet's own fields are not known yet: the robot's commanded pose is predicted (the
        last RSol plus the increment sent since), and its Delay is checked before the reply is
        used (ReplyPreparer).  Nothing here changes the controller but which reply is outstanding.
        """
        if self._params.joint:
            return "joint"  # the joint conversion needs the packet's own joint angles
        if self._state.track.motion.retracting:
            return "retract"  # a rare, short phase, answered on arrival
        if self.rsi.last_ipoc is None:
            return "first"
        self.pose_source.after_reply()  # every sample so far into the estimator
        last = self.last_rsol
        rsol = [r + d for r, d in zip(last, self._last_delta)] if last is not None else None
        st = step(self._params, self._state, gather(self, t_due_ns / 1e9, rsol, None, ipoc, 0, "prepared"))
        p = Prepared(ipoc, t_due_ns, self.rsi.last_delay, self.generation, st.reply, st)
        self._outstanding = p
        return p

    def commit(self, p: Prepared, pkt: RobotPacket, t_rx_ns: int) -> None:
        """The prepared reply went out in answer to ``pkt``: adopt its state, book the packet."""
        st = p.step
        if p is not self._outstanding or p.generation != self.generation:
            # A bug in the link or the preparer (they send only the current generation's reply):
            # its state is not adopted, but the robot got the increment, so C counts it.
            log.error("prepared reply for IPOC %d sent after it was superseded", p.ipoc)
            self._packet_in(pkt, t_rx_ns / 1e9)
            self.rsi.sent(st.delta, None)
            return
        self._outstanding = None
        self._state = st.state
        self._packet_in(pkt, t_rx_ns / 1e9)
        est = self.pose_source.estimator
        rejected = est.rejected if est is not None else -1
        self._book(st, st.undo, st.row._replace(t_rx_ns=t_rx_ns, est_rejected=rejected))

    def held(self, pkt: RobotPacket, t_rx_ns: int, t_tx_ns: int) -> None:
        """The reply watch answered ``pkt`` "stay still" while the loop stalled
        (drivers/rsi_watch.py): the robot did not move, so the path does not move either; the
        packet is booked as the loop would have (the RSI session, a zero increment, its row)."""
        last = self.rsi.last_ipoc
        hold = self.hold_correction()
        if last is None or pkt.ipoc > last:
            self._outstanding = None
            self._packet_in(pkt, t_rx_ns / 1e9)
            self.rsi.sent(ZERO6, None, ZERO6 if self._params.joint else None)
            self._last_delta = ZERO6
        # else the loop read a later packet first (the watch answered this one just before it
        # handed the socket back): it is recorded, but it says nothing new of the RSI session,
        # and an older IPOC must never read as the robot switching RSI on again
        if self._record is None:
            return
        s, nan6 = self._state, (float("nan"),) * 6
        sp = tuple(float(v) for v in s.track.motion.sp)
        head = (pkt.ipoc, t_rx_ns, t_tx_ns, s.safety.value, self.phase.value, self.rsi.last_delay)
        loop = loop_mode(self.cfg.control.feedback, self.path)
        self._record(CycleRow._make((*head, *sp, *nan6, *nan6, *hold, -1, -1, -1, -1, "watch", loop)))

    def discard(self, p: Prepared) -> None:
        """The prepared reply is not used: nothing of it stays."""
        if self._outstanding is p:
            self._outstanding = None

    # ----- the cycle's parts -----

    def _book(self, st: Step, undo: Track | None, row: CycleRow) -> None:
        """The reply went out: C counts its increment (kept with its path step: a late reply's
        step comes back out of the totals, and its path step is undone, RsiSession)."""
        self.rsi.sent(st.delta, undo, st.dq)
        self._last_delta = st.delta
        self.stats.err_norm_mm = st.state.err_norm_mm
        for level, message in st.log:
            log.log(level, message)
        if self._record is not None:
            self._record(row)

    def _packet_in(self, pkt: RobotPacket, now: float) -> None:
        """What the packet tells: the robot's session, its commanded pose and joint angles."""
        self.stats.cycles += 1
        rsi = self.rsi
        if rsi.on_packet(pkt, now):
            self._last_delta = ZERO6
            t_s = self.clock()
            if self._state.safety in (State.RUNNING, State.HOLD):
                log.warning("alarm rsi_restart: %s", commands.RSI_RESTART)
            self._change(lambda s: commands.reconnected(s, rsi.p0, t_s))
        if rsi.just_steady:
            reason = rsi.cycle_mismatch()  # say at once what the packets show is misconfigured
            if reason:
                self.raise_alarm("rsi_config", reason)
        self.last_rsol = pkt.rsol
        self.last_rist = pkt.rist
        self.last_q_deg = pkt.aspos if pkt.aspos is not None else pkt.aipos
        if rsi.lost:
            self._undo_lost(rsi.lost)

    def _undo_lost(self, lost: list[object]) -> None:
        """Replies the robot got too late never moved it (C is taken back already, RsiSession):
        the path goes back to the track before the oldest, and the next reply sends its step
        again.  Left to run on, the setpoint would be those steps ahead of the robot and the PID
        would chase the gap (25 cycles at 18 mm/s: 1.8 mm of the ±3 mm limit, docs/control.md).
        Only a stretch of running cycles is undone; one that held, retracted or ended is not."""
        s = self._state
        first = lost[0]
        if s.safety is not State.RUNNING or not all(isinstance(t, Track) for t in lost):
            return
        assert isinstance(first, Track)
        self._state = CycleState(s.safety, s.hold_cause, s.retracted, first, s.alarms, s.err_norm_mm)
        self.stats.lost_steps_redone += len(lost)


def require_loop(path: ToolPath, feedback: bool) -> None:
    """PathFileError if ``path`` carries the robot's predicted error and the tracker steers."""
    if feedback and path.robot_offsets is not None:
        raise PathFileError(
            "the path carries the robot's own predicted error as offsets (rtctl calibrate local "
            "apply), for a cut without the tracker; with tracker feedback the loop would take "
            "that error out a second time. Run it with feedback off (rtctl run --dry-run), or "
            "load the path before apply",
            source=path.source,
        )
