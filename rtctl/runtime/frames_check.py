"""Frames that cannot be wrong silently: the arm and start checks that need the cell's frames.

With tracker feedback the PID steers the robot towards where the tracker says the tool should be.
With the default identity frames (never calibrated) that is an arbitrary place: the PID would walk
the tool 0.1 mm a cycle, up to the 3 mm limit, in some direction next to the part.  So arming
with feedback is refused (code ``frames``), and so is a start (the start blocker the status shows
while armed: the tracker may have moved since), while

- the frames are the uncalibrated defaults (``[frames] calibrated_by`` is empty: ``rtctl
  calibrate`` writes it), or
- the tool pose the tracker measures and the pose the robot reports differ by more than
  ``[frames] max_pose_disagreement_mm`` (wrong frames, a wrong tool number on the robot, the
  tracker locked on the wrong target).

Without feedback (``--dry-run``) neither matters: the robot follows the path open-loop.  The
checks are the controller's ``arm_checks``, which the daemon installs (rtctl/runtime/daemon.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller


def frames_blockers(cfg: Config, ctl: Controller) -> list[Callable[[], str | None]]:
    """The start checks for ``cfg``: none without feedback."""
    if not cfg.control.feedback:
        return []
    f = cfg.frames

    def calibrated() -> str | None:
        if f.calibrated_by:
            return None
        return (
            "the frames are the uncalibrated defaults ([frames] calibrated_by is empty): measure pairs "
            "and run rtctl calibrate --pairs FILE --config FILE first (docs/commissioning.md)"
        )

    def agree() -> str | None:
        p0 = ctl.p0
        if p0 is None:
            return None  # no robot pose yet: the robot's own start blocker says so
        sample = ctl.pose_source.latest()
        if sample is None or not sample.status.usable:
            return None  # no tool pose: the tracker's own start blocker says so
        meas = ctl.pose_source.measure(sample)  # the raw sample through the frames, no estimate
        robot = p0 + ctl.total
        d_mm = math.dist(meas[:3].tolist(), robot[:3].tolist())
        if d_mm <= f.max_pose_disagreement_mm:
            return None
        return (
            f"the tracker sees the tool {d_mm:.1f} mm from where the robot says it is (limit "
            f"[frames] max_pose_disagreement_mm = {f.max_pose_disagreement_mm:g}): check [frames], "
            "the robot's $TOOL and the tracker's target"
        )

    return [calibrated, agree]
