"""One control cycle as a function of values: ``step(params, state, inputs) -> Step``.

Sensor-guided motion (thesis §3.4): the robot program only switches RSI on; the daemon streams
*all* motion as corrections.  Each cycle::

    setpoint  sp_k  = trajectory(t)               nominal path + offsets, base frame
    measured  m_k   = T_base_tracker · T_tracker_probe(sample) · T_probe_tool
    increment Δ_k   = (sp_k − sp_{k−1})  +  PID(sp_k − m_k)     feed-forward + feedback
    total     C_k   = C_{k−1} + Δ_k                              what the robot has accumulated

``#RELATIVE`` sends Δ_k, ``#ABSOLUTE`` sends C_k: the same motion either way.  Δ is clamped per
cycle; |(P0 + C_k) − sp_k| (how far feedback has pushed the robot off its own nominal path) is
limited in total and a breach is a fault.  Anything but RUNNING sends "stay where you are".

:class:`CycleState` is everything a cycle changes (safety state and hold cause, the sequencer,
the feed-forward's reference, the PID, the alarms); :class:`CycleInputs` is everything it reads,
gathered by the controller (rtctl/runtime/control.py), the checks already evaluated.  ``step``
reads nothing else and changes nothing: a reply prepared before its packet is a step on predicted
inputs, and the controller adopts its state when the reply is sent, or drops it.  Its arithmetic
is on six Python floats, not numpy calls on 6-vectors: this runs every cycle, and numpy's
per-call overhead would be most of its cost.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from rtctl.drivers.tracker import TrackerSample
from rtctl.geometry import wrap_deg
from rtctl.recording import CycleRow
from rtctl.runtime.config import Config, ControlConfig, LimitsConfig
from rtctl.runtime.motion import NAN6, Event, MotionState, Sequencer, Vec3
from rtctl.runtime.pid import PID_ZERO, PidState, PoseGains, pose_pid_step
from rtctl.runtime.safety import Blocker, State

if TYPE_CHECKING:
    from rtctl.robot.model import RobotModel
    from rtctl.runtime.interlocks import InterlockConfig

ZERO6: tuple[float, ...] = (0.0,) * 6
MAX_ALARMS = 50  # the newest are kept
_INFO, _WARNING = logging.INFO, logging.WARNING


def _wrap180(angle_deg: float) -> float:
    """An angle (deg) wrapped into [-180, 180)."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def _clamp(v: float, limit: float) -> float:
    """``v`` limited to ±``limit`` (a NaN stays NaN, as np.clip keeps it)."""
    return -limit if v < -limit else limit if v > limit else v


class HoldCause(enum.Enum):
    """Why the robot is held: what may resume it follows from this, never from an alarm's text."""

    OPERATOR = "operator"  # the hold command
    TRACKER = "tracker"  # stale, blocked or not-locked tracker: auto_resume may lift it
    CHECK = "check"  # a mid-cut check (the recorder, ...)
    SPINDLE = "spindle"  # spindle fault or stall: the tool is (or stays) backed off, no resume
    SETTLE = "settle"  # the error did not settle at the path's start in time
    NO_JOINTS = "no_joints"  # joint corrections without the packet's joint angles


@dataclass(frozen=True, slots=True)
class Alarm:
    code: str
    message: str
    t_mono_s: float
    acked: bool = False


class Track(NamedTuple):
    """Where the path is: the sequencer, the feed-forward's reference and the PID.  A reply the
    robot got too late (and so never applied) puts the path back to the track before it."""

    motion: MotionState
    sp_prev: tuple[float, ...]  # the setpoint the last increment led to
    pid: PidState


IDLE_TRACK = Track(MotionState(), ZERO6, PID_ZERO)


@dataclass(frozen=True, slots=True)
class CycleState:
    safety: State = State.IDLE
    hold_cause: HoldCause | None = None  # set with every hold, read only while HOLD
    retracted: bool = False  # backed off after a spindle fault: only a new start moves on
    track: Track = IDLE_TRACK
    alarms: tuple[Alarm, ...] = ()
    err_norm_mm: float = math.nan  # |sp − measured| of the last cycle (x, y, z)


@dataclass(frozen=True, slots=True)
class CycleParams:
    """What a cycle reads from the configuration, fixed for the controller's life."""

    control: ControlConfig
    limits: LimitsConfig
    seq: Sequencer
    gains: PoseGains
    absolute: bool  # rsi.mode: the reply is the total C, else the increment
    joint: bool  # rsi.correction: AKorr, converted with ``model``
    model: RobotModel | None
    retract: tuple[Vec3, ...] | None  # the spindle-fault back-off's increments (None: no plan)
    retract_mm: float


class CycleInputs(NamedTuple):
    """What one cycle reads, gathered by the controller (Controller._inputs)."""

    now: float  # the packet's time, monotonic s (its due time, when prepared)
    clock_s: float  # the controller's clock: the time stamp of an alarm raised
    sample: TrackerSample | None
    meas: list[float] | None  # the tool pose, base frame (None: no usable measurement)
    age_us: int  # the sample's age as the staleness limit judged it; -1: no sample
    tracker: Blocker | None  # why the tracker may not steer (judged while running or tracker-held)
    settled: bool  # the estimate has settled on fresh samples (auto_resume)
    hold_reason: str | None  # the first mid-cut check that says hold
    retract_reason: str | None  # the first check whose hold backs the tool off the wall
    here: list[float] | None  # P0 + C_{k−1}: the commanded pose by our own sum (None: no session)
    rsol: Sequence[float] | None  # the commanded pose as the robot says (RSol; None: use ``here``)
    total: Sequence[float]  # what #ABSOLUTE adds to: C_{k−1}, or the joint total in joint mode
    q_deg: tuple[float, ...] | None  # the robot's joint angles (joint mode)
    ipoc: int  # for the row:
    t_rx_ns: int
    robot_delay: int
    est_rejected: int
    reply: str
    loop: str  # the row's "loop" (control.loop_mode)


class Step(NamedTuple):
    state: CycleState
    reply: tuple[float, ...]  # the values the reply carries, for the RSI mode and correction
    row: CycleRow
    delta: tuple[float, ...]  # the Cartesian increment Δ_k (mm, deg)
    dq: tuple[float, ...] | None  # Δ_k as a joint increment (joint mode)
    undo: Track | None  # the track before a running cycle: what a late reply is undone to
    log: tuple[tuple[int, str], ...]  # what to log once the state is adopted


def with_alarm(alarms: tuple[Alarm, ...], code: str, message: str, t_s: float) -> tuple[Alarm, ...]:
    return (*alarms, Alarm(code, message, t_s))[-MAX_ALARMS:]


def step(p: CycleParams, s: CycleState, i: CycleInputs) -> Step:
    """This cycle's state, reply and recording row."""
    safety, cause, retracted, alarms = s.safety, s.hold_cause, s.retracted, s.alarms
    motion, sp_prev, pid = s.track
    log: tuple[tuple[int, str], ...] = ()
    c, meas = p.control, i.meas
    raised: tuple[HoldCause | None, str, str] | None = None  # a hold (or fault) and its alarm
    tracker_held = safety is State.HOLD and cause is HoldCause.TRACKER and c.auto_resume
    # Auto-resume only once the estimate has settled, and never into a spindle fault.
    if tracker_held and i.tracker is None and i.settled and not i.hold_reason and not i.retract_reason:
        pid, cause, safety = PID_ZERO, None, State.RUNNING
        log = ((_INFO, "tracker re-locked and settled: resuming"),)
    delta = ZERO6
    if safety is State.RUNNING:
        # The spindle first: with a faulted spindle not even this cycle's cut step is sent (the
        # back-off starts next cycle), and the decision to retract sees the tracker as it is
        # now, blind or not, rather than after a tracker hold has hidden the fault.
        if i.retract_reason:
            retracted = True
            if p.retract is None or (c.feedback and i.tracker is not None):
                # No plan, or the tracker cannot see the tool: standing still beats a blind move.
                raised = (HoldCause.SPINDLE, "spindle", f"holding (no retract): {i.retract_reason}")
            else:
                motion = p.seq.begin_retract(motion, p.retract)
                msg = f"holding and retracting {p.retract_mm:g} mm off the wall: {i.retract_reason}"
                raised = (HoldCause.SPINDLE, "spindle", msg)
        elif c.feedback and i.tracker is not None:
            # Which check holds decides what may resume it (auto_resume: only the tracker's own
            # hold), so that is kept by where the reason came from, never read from its text.
            raised = (HoldCause.TRACKER, "hold", f"holding: {i.tracker}")
        elif i.hold_reason:
            raised = (HoldCause.CHECK, "hold", f"holding: {i.hold_reason}")
        else:
            motion, event = p.seq.advance(motion, meas)
            if event is Event.DONE:
                safety = State.DONE
                log = (*log, (_INFO, "path done"))
            elif event is Event.SETTLE_TIMEOUT:
                why = f"error did not settle below {c.settle_tolerance_mm} mm within {c.settle_timeout_s} s"
                raised = (HoldCause.SETTLE, "settle_timeout", why)
            else:
                pid, delta, fault = _increment(p, i, motion.sp, sp_prev, pid)
                if fault is not None:
                    raised = (None, "correction_limit", fault)
                else:
                    sp_prev = motion.sp
    elif motion.retract is not None:
        motion, delta, event = p.seq.retract_step(motion)
        sp_prev = motion.sp
        if event is Event.RETRACT_DONE:
            log = (*log, (_INFO, "retract done"))
    if raised is not None:
        safety, cause, alarms, log = _raise(raised, safety, cause, alarms, log, i.clock_s)
    sp = motion.sp
    err = NAN6
    if meas is not None and (safety is State.RUNNING or safety is State.HOLD):
        e = [a - b for a, b in zip(sp, meas)]
        err = (e[0], e[1], e[2], wrap_deg(e[3]), wrap_deg(e[4]), wrap_deg(e[5]))
    err_norm = math.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2])
    row_state = safety  # as computed: a joint-mode hold below shows from the next row on
    dq: tuple[float, ...] | None = None
    if p.joint:
        dq = ZERO6
        if any(delta):
            if i.q_deg is None or p.model is None:
                # Cannot convert without the joint angles: stay still and say why.
                delta = ZERO6
                if safety is State.RUNNING:
                    why = "joint corrections need AIPos/ASPos in the packets"
                    raised = (HoldCause.NO_JOINTS, "no_joints", why)
                    safety, cause, alarms, log = _raise(raised, safety, cause, alarms, log, i.clock_s)
            else:
                dq = tuple(p.model.cartesian_to_joint_correction(i.q_deg, np.array(delta)).tolist())
    inc = delta if dq is None else dq
    reply = tuple(t + d for t, d in zip(i.total, inc)) if p.absolute else inc
    track = s.track
    if motion is not track.motion or sp_prev is not track.sp_prev or pid is not track.pid:
        track = Track(motion, sp_prev, pid)
    sample = i.sample
    row = CycleRow._make(
        (
            i.ipoc,
            i.t_rx_ns,
            0,
            row_state.value,
            motion.phase.value,
            i.robot_delay,
            *sp,
            *(meas if meas is not None else NAN6),
            *err,
            *reply,
            int(sample.status) if sample else -1,
            i.age_us,
            sample.seq if sample else -1,
            i.est_rejected,
            i.reply,
            i.loop,
        )
    )
    state = CycleState(safety, cause, retracted, track, alarms, err_norm)
    ran = s.safety is State.RUNNING and row_state is State.RUNNING
    return Step(state, reply, row, delta, dq, s.track if ran else None, log)


def _raise(
    raised: tuple[HoldCause | None, str, str],
    safety: State,
    cause: HoldCause | None,
    alarms: tuple[Alarm, ...],
    log: tuple[tuple[int, str], ...],
    t_s: float,
) -> tuple[State, HoldCause | None, tuple[Alarm, ...], tuple[tuple[int, str], ...]]:
    """A hold with its cause and alarm; no cause: the correction limit's fault."""
    new_cause, code, message = raised
    if new_cause is None:
        safety = State.FAULT
    else:
        safety, cause = State.HOLD, new_cause
    log = (*log, (_WARNING, f"alarm {code}: {message}"))
    return safety, cause, with_alarm(alarms, code, message, t_s), log


def _increment(
    p: CycleParams, i: CycleInputs, sp: tuple[float, ...], sp_prev: tuple[float, ...], pid: PidState
) -> tuple[PidState, tuple[float, ...], str | None]:
    """A running cycle's increment: feed-forward plus feedback, clamped per cycle; or, if it would
    push the robot too far off the nominal path, zero and why (the fault)."""
    feedback, lim = p.control.feedback, p.limits
    here = i.here
    assert here is not None  # running: connected, the start pose is known
    # Feed-forward: to the new setpoint from where the robot was told to be.  Without feedback
    # nothing else would make up an increment the robot dropped (a late reply), so there it is
    # measured from C, which RsiSession keeps honest; with feedback the PID does.
    ref = here if not feedback and not p.joint else sp_prev
    d = [a - b for a, b in zip(sp, ref)]
    # Angles may sit on different ±360° branches (the robot reports C = −180, a path says 180):
    # every angular difference is wrapped, so a branch change never becomes motion.
    d[3:] = [_wrap180(x) for x in d[3:]]
    meas = i.meas
    if feedback and meas is not None:
        err = [a - b for a, b in zip(sp, meas)]
        err[3:] = [wrap_deg(e) for e in err[3:]]
        pid, u = pose_pid_step(p.gains, pid, err)
        d = [a + b for a, b in zip(d, u)]
    d = [_clamp(x, lim.step_mm) for x in d[:3]] + [_clamp(x, lim.step_deg) for x in d[3:]]
    # How far the robot's commanded pose is off the nominal path after this step.  RSol is the
    # robot's own account of its commanded pose, so an increment the robot never applied (a
    # missed reply in #RELATIVE mode) is not counted as a push; without RSol, our own sum.
    commanded = i.rsol if i.rsol is not None else here
    dev = [a + b - s for a, b, s in zip(commanded, d, sp)]
    dev[3:] = [_wrap180(x) for x in dev[3:]]
    if any(abs(x) > lim.feedback_total_mm for x in dev[:3]) or any(
        abs(x) > lim.feedback_total_deg for x in dev[3:]
    ):
        return (
            pid,
            ZERO6,
            (
                f"feedback correction would exceed ±{lim.feedback_total_mm:g} mm / "
                f"±{lim.feedback_total_deg:g}° off the nominal path "
                f"(deviation {[round(x, 3) for x in dev]}); motion stopped"
            ),
        )
    return pid, tuple(d), None


def cycle_params(config: Config, model: RobotModel | None, interlock: InterlockConfig | None) -> CycleParams:
    """The cycle's fixed parameters; ``interlock``: the spindle's retract plan (None: none)."""
    c, lim, r = config.control, config.limits, config.rsi
    dt_s = r.cycle_ms / 1000.0
    retract = None
    if interlock is not None:
        from rtctl.runtime.interlocks import RetractPlan

        plan = RetractPlan(c.retract_normal_out, interlock.retract_mm, interlock.retract_speed_mm_s)
        retract = tuple(plan.increments_mm(dt_s))
    gains = PoseGains(
        c.kp, c.ki, c.kd, dt_s, lim.step_mm, lim.step_deg, c.integral_limit_mm_s, c.integral_limit_deg_s
    )
    return CycleParams(
        c,
        lim,
        Sequencer(c, dt_s),
        gains,
        r.mode == "absolute",
        r.correction == "joint",
        model,
        retract,
        interlock.retract_mm if interlock is not None else 0.0,
    )
