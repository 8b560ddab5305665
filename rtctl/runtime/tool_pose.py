"""Where the tool is, in the robot base frame, from the laser tracker (one job of the cycle).

The tracker measures the probe (T-Mac) in its own frame; the tool is ::

    T_base_tool = T_base_tracker · T_tracker_probe(sample) · T_probe_tool

with the two fixed frames from ``[frames]`` (``rtctl calibrate``).  With the estimator on
(``control.estimator``) every usable sample feeds a constant-velocity Kalman filter and the cycle
takes its prediction for the moment the correction takes effect (``estimator_lead_ms`` ahead);
without it, the newest sample as measured.  :meth:`ToolPoseSource.blocker` says why the tracker
may not steer the robot now (no link, no sample, an unusable or stale one), in words for the
operator; the controller acts on *whether* it says something, never on what.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rtctl.drivers.tracker import Tracker, TrackerSample
from rtctl.geometry import (
    invert,
    matrix_to_pose,
    pose_to_matrix,
    quat_mul,
    quat_rotate,
    quat_wxyz_to_rot,
    rot_to_quat_wxyz,
)
from rtctl.runtime.config import Config
from rtctl.runtime.estimation import PoseEstimator
from rtctl.runtime.safety import Blocker, Refusal


class ToolPoseSource:
    """The tracker, the cell's frames and the estimator, behind one question per cycle:
    :meth:`tool_pose` (and :meth:`blocker` for whether it may be used)."""

    def __init__(self, config: Config, tracker: Tracker | None) -> None:
        self.tracker = tracker
        self.T_base_tracker = pose_to_matrix(config.frames.T_base_tracker)
        self.T_probe_tool = invert(pose_to_matrix(config.frames.T_tool_probe))
        # The same two frames as a quaternion and an offset each, for the estimator's 1 kHz feed.
        self._q_base_tracker, self._p_base_tracker = _quat_and_offset(self.T_base_tracker)
        self._q_probe_tool, self._p_probe_tool = _quat_and_offset(self.T_probe_tool)
        self.stale_ms = config.limits.tracker_stale_ms
        self._stale_s = self.stale_ms / 1000.0
        self._lead_s = config.control.estimator_lead_ms / 1000.0
        self._meas_cache: tuple[int, np.ndarray] | None = None
        self._clock_offset_s = float("inf")  # tracker clock → monotonic, see _update_estimator
        self._pending: list[TrackerSample] = []  # samples waiting for after_reply()
        # The robot's clock (RsiSession.robot_ms_since): a sample's age is how long the robot has
        # moved since it, see age_ms.  None: wall time only.
        self.robot_ms_since: Callable[[float, float], float | None] | None = None
        self.estimator: PoseEstimator | None = None
        if config.control.estimator and tracker is not None:
            self.estimator = PoseEstimator(config.estimator)
            tracker.on_sample = self._on_sample

    def latest(self) -> TrackerSample | None:
        return self.tracker.latest() if self.tracker is not None else None

    def tool_pose(self, sample: TrackerSample | None, now: float) -> np.ndarray | None:
        """This cycle's tool pose (x, y, z mm, a, b, c deg; base frame), or None: no usable sample."""
        if sample is None or not sample.status.usable:
            return None
        est = self.estimator
        if est is None:
            return self.measure(sample)
        if not est.initialised:
            return None
        since_s = self._since_s(est.t_last_s, now)
        if since_s > self._stale_s:
            # An estimate that has seen no sample for longer than the staleness limit (the first
            # cycle after a re-lock: this cycle's samples are fed after the reply) would
            # extrapolate the pose from before the loss: no measurement this cycle instead.
            return None
        # Extrapolated by the robot's time since the newest sample, not the wall's (age_ms): a
        # cell that stalled as a whole (robot, tracker and all, as an emulated one can) did not
        # move meanwhile, and 12 ms of wall time at 14 mm/s would be a phantom 0.17 mm error that
        # the PID then steers against.
        return est.predict_pose(est.t_last_s + since_s + self._lead_s)

    def view(
        self, now: float, blocker: bool, settled: bool
    ) -> tuple[TrackerSample | None, list[float] | None, int, Blocker | None, bool]:
        """What one cycle at ``now`` reads of the tracker: the newest sample, the tool pose as six
        floats (None: none usable), the sample's age in µs as the staleness limit judges it (-1:
        no sample), and, where asked for, the :meth:`blocker` and whether the estimate is
        :meth:`settled` (asked only when the tracker does not block)."""
        sample = self.latest()
        pose = self.tool_pose(sample, now)
        why = self.blocker(now) if blocker else None
        ok = settled and why is None and self.settled(now)
        age_us = int(self.age_ms(sample, now) * 1000.0) if sample else -1
        return sample, pose.tolist() if pose is not None else None, age_us, why, ok

    def settled(self, now: float) -> bool:
        """The estimate has settled on fresh samples (always, without an estimator): what an
        automatic resume after a tracker loss waits for.  Settled on samples from before the loss
        is not settled."""
        est = self.estimator
        return est is None or (est.settled and self._since_s(est.t_last_s, now) <= self._stale_s)

    def blocker(self, now: float) -> Blocker | None:
        """Why the tracker may not steer the robot now, or None."""
        if self.tracker is None:
            return Blocker(
                Refusal.NO_TRACKER, "no tracker configured (use --dry-run to stream without feedback)"
            )
        if not self.tracker.connected:
            # A lost link is known at once; waiting for the last sample to go stale would let
            # the cut run blind for up to limits.tracker_stale_ms.
            return Blocker(Refusal.TRACKER_LOST, "tracker link lost (disconnected)")
        s = self.tracker.latest()
        if s is None:
            return Blocker(Refusal.TRACKER_NO_SAMPLE, "no tracker sample yet")
        if not s.status.usable:
            return Blocker(Refusal.TRACKER_STATUS, f"tracker status {s.status!r}")
        age_ms = self.age_ms(s, now)
        if age_ms > self.stale_ms:
            return Blocker(Refusal.TRACKER_STALE, f"tracker sample is stale ({age_ms:.1f} ms old)")
        return None

    def age_ms(self, s: TrackerSample, now: float) -> float:
        """How old the sample ``s`` is at ``now`` (monotonic s), for the staleness limit: the
        time since it was read, or the robot's own time since then if that is less.

        What the limit bounds is how long the robot moves on a correction from a sample that old.
        A real robot's clock is the wall's, and the two agree.  They differ when the robot's
        packets were read late (this process stalled: the sample came before a cycle of the
        robot's, not before the stall, and fresher ones wait unread) or when the robot itself
        stood still (an emulated cell whose process stalled with its tracker): the robot moved
        for none of that time.  Both figures bound the robot's motion since the sample, so the
        smaller one does too.
        """
        return self._since_s(s.t_rx_mono_s, now) * 1000.0

    def _since_s(self, t_s: float, now: float) -> float:
        """Seconds from ``t_s`` to ``now`` (monotonic), the smaller of the wall's and the robot's."""
        wall_s = now - t_s
        robot_ms = self.robot_ms_since(t_s, now) if self.robot_ms_since is not None else None
        return wall_s if robot_ms is None else min(wall_s, robot_ms / 1000.0)

    def _on_sample(self, s: TrackerSample) -> None:
        """Every tracker sample (1 kHz) into the estimator, in the base frame of the tool.

        Runs in the tracker's data callback, not in the RSI cycle, so the cycle only pays for one
        prediction.  Unusable samples (beam broken, not ready, 6D invalid) are not fed: the
        estimate must never drift toward a pose the tracker does not vouch for.
        """
        if self.estimator is None or not s.status.usable:
            return
        self._pending.append(s)
        if len(self._pending) > 32:  # no robot packets for a while: nobody to defer to
            self.after_reply()

    def after_reply(self) -> None:
        """Feed the samples that arrived since the last cycle into the estimator.

        Called right after a reply has gone out, when the next robot packet is a cycle away, so
        the filter's work (its cost per sample: ``rtctl bench estimator``) never sits between a
        packet and its answer.  The next cycle's prediction extrapolates from these samples to
        its own time.
        """
        pending = self._pending
        while pending:
            self._update_estimator(pending.pop(0))

    def _update_estimator(self, s: TrackerSample) -> None:
        est = self.estimator
        assert est is not None
        # T_base_tool = T_base_tracker · T_tracker_probe · T_probe_tool, in quaternions and floats.
        # The drivers accept a quaternion within 1e-3 of unit length (drivers/tracker_checks.py);
        # normalised here, as the matrix form did, or the probe offset would be scaled by |q|².
        qw, qx, qy, qz = s.quat_wxyz
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        q_s = (qw / n, qx / n, qy / n, qz / n)
        q_bt, q_pt = self._q_base_tracker, self._q_probe_tool
        px, py, pz = quat_rotate(q_s, self._p_probe_tool)
        sx, sy, sz = s.position_mm
        dx, dy, dz = quat_rotate(q_bt, (sx + px, sy + py, sz + pz))
        bx, by, bz = self._p_base_tracker
        q_base_tool = quat_mul(quat_mul(q_bt, q_s), q_pt)
        # Samples arrive in TCP bursts that share one receive time, so time them by the tracker's
        # own clock, mapped onto ours by the smallest observed (arrival − stamp): that offset is
        # the transport latency floor, and it may drift slowly (the 1 µs/sample allowance).
        off = s.t_rx_mono_s - s.t_tracker_s
        self._clock_offset_s = off if off < self._clock_offset_s + 1e-6 else self._clock_offset_s + 1e-6
        t_s = s.t_tracker_s + self._clock_offset_s
        est.update(t_s, (bx + dx, by + dy, bz + dz), q_base_tool)

    def measure(self, s: TrackerSample) -> np.ndarray:
        """Tool pose in the base frame from one probe sample (cached per sample)."""
        if self._meas_cache is not None and self._meas_cache[0] == s.seq:
            return self._meas_cache[1]
        T = np.eye(4)
        T[:3, :3] = quat_wxyz_to_rot(s.quat_wxyz)
        T[:3, 3] = s.position_mm
        pose = matrix_to_pose(self.T_base_tracker @ T @ self.T_probe_tool)
        self._meas_cache = (s.seq, pose)
        return pose


def _quat_and_offset(T: np.ndarray) -> tuple[tuple[float, float, float, float], tuple[float, float, float]]:
    """A rigid transform as its rotation's unit quaternion (w, x, y, z) and its offset (mm)."""
    w, x, y, z = (float(c) for c in rot_to_quat_wxyz(T[:3, :3]))
    return (w, x, y, z), (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]))
