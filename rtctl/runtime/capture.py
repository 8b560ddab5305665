"""One frame-calibration pair, for ``rtctl calibrate capture`` (docs/commissioning.md, section 6).

The robot program ``krl/rtctl_capture.src`` stands the robot on one taught pose after another,
each time with RSI on.  The daemon, idle, answers zero corrections: the robot stands still.  On the
operator's command the daemon takes, from the same moment, the pose the robot reports (RIst, base
frame, and its joint angles) and the tracker's raw sample (probe in the tracker frame, before any
frame is applied: these are what the fit solves for), and then, unless asked to stay, answers
``Stop`` 1 until the session ends so that the program's ``RSI_MOVECORR()`` returns and it moves
on to the next pose.  ``rtctl calibrate --pairs`` reads the rows these make.

A pair is refused, naming why, unless it can be trusted: the daemon idle (no path armed or
running: the Stop would end that path's program), the robot's RSI session steady, the robot
settled where it was sent (RIst within SETTLED_MM of RSol), and a usable tracker sample fresher
than MAX_SAMPLE_AGE_MS.
"""

from __future__ import annotations

import math
from typing import Any

from rtctl.errors import SafetyError
from rtctl.runtime.control import Controller
from rtctl.runtime.safety import State

# RIst this close to RSol: the servo has settled on the pose (a KR500 at rest: a few µm; one
# still moving at 1 mm/s over the servo's ~12 ms lag: 12 µm and more).
SETTLED_MM = 0.05
# The tracker sample at most this old: the AT960 streams at 1 kHz, so an older one means a
# stalled stream, and the robot's pose and the sample would no longer be one moment.
MAX_SAMPLE_AGE_MS = 20.0

CODE = "capture"


def take_pair(ctl: Controller, now_s: float, move_on: bool) -> dict[str, Any]:
    """The pair for this moment, as the reply's ``pair``; with ``move_on`` the session is then
    told to Stop.  Raises :class:`SafetyError` (code ``capture``) naming why not."""

    def refuse(why: str) -> SafetyError:
        return SafetyError(f"no pair captured: {why}", CODE)

    if ctl.state is not State.IDLE:
        raise refuse(f"the daemon is {ctl.state.value}; capture only while idle, with no path armed")
    if move_on and not ctl.cfg.rsi.with_stop:
        raise refuse(
            "rsi.with_stop is off, so the robot program cannot be told to move on; set it "
            "(the kit's ETHERNET config has the Stop element) or capture with --stay"
        )
    if ctl.rsi.released:
        raise refuse("this pose's pair is taken; the robot is moving on to the next pose")
    blocker = ctl.rsi.blocker(now_s)
    if blocker is not None:
        raise refuse(str(blocker))
    rist, rsol = ctl.last_rist, ctl.last_rsol
    if rist is None or rsol is None:
        raise refuse("the robot's packets carry no RIst and RSol (the ETHERNET config's SEND list)")
    if ctl.last_q_deg is None:
        raise refuse("the robot's packets carry no joint angles (AIPos/ASPos in the SEND list)")
    off_mm = math.dist(rist[:3], rsol[:3])
    if off_mm > SETTLED_MM:
        raise refuse(f"the robot is still moving (RIst {off_mm:.3f} mm from RSol); capture again")
    sample = ctl.pose_source.latest()
    if sample is None:
        raise refuse("no tracker sample")
    if not sample.status.usable:
        raise refuse(f"the tracker reports {sample.status.name}")
    age_ms = sample.age_s(now_s) * 1000.0
    if age_ms > MAX_SAMPLE_AGE_MS:
        raise refuse(f"the newest tracker sample is {age_ms:.0f} ms old (limit {MAX_SAMPLE_AGE_MS:g})")
    pair = {
        "ipoc": ctl.rsi.last_ipoc,
        "robot_mm": [float(v) for v in rist[:3]],
        "robot_abc_deg": [float(v) for v in rist[3:6]],
        "robot_joints_deg": [float(v) for v in ctl.last_q_deg],
        "tracker_mm": [float(v) for v in sample.position_mm],
        "tracker_quat_wxyz": [float(v) for v in sample.quat_wxyz],
        "tracker_seq": sample.seq,
        "tracker_age_ms": round(age_ms, 2),
    }
    if move_on:
        ctl.release_session()
    return pair
