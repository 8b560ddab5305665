"""The tool-pose source (rtctl/runtime/tool_pose.py): frames, estimator and tracker health, on their own."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rtctl.drivers.tracker import TrackerStatus
from rtctl.geometry import invert, matrix_to_pose, pose_to_matrix
from rtctl.runtime.config import Config
from rtctl.runtime.safety import Blocker, Refusal
from rtctl.runtime.tool_pose import ToolPoseSource
from rtctl.testing.memory import MemoryTracker

T_BASE_TRACKER = (2500.0, -300.0, 50.0, 90.0, 0.0, 0.0)
T_TOOL_PROBE = (0.0, 40.0, 120.0, 0.0, 0.0, 0.0)
PROBE = np.array([1000.0, 200.0, 800.0, 10.0, 5.0, 170.0])  # in the tracker frame


def source(estimator: bool) -> tuple[ToolPoseSource, MemoryTracker]:
    cfg = Config()
    cfg = replace(
        cfg,
        frames=replace(cfg.frames, T_base_tracker=T_BASE_TRACKER, T_tool_probe=T_TOOL_PROBE),
        control=replace(cfg.control, estimator=estimator),
    )
    tracker = MemoryTracker()
    return ToolPoseSource(cfg, tracker), tracker


def test_the_tool_is_the_probe_carried_through_the_cells_frames() -> None:
    src, tracker = source(estimator=False)
    tracker.put(PROBE, t_s=10.0)
    want = matrix_to_pose(
        pose_to_matrix(T_BASE_TRACKER) @ pose_to_matrix(PROBE) @ invert(pose_to_matrix(T_TOOL_PROBE))
    )
    got = src.tool_pose(src.latest(), 10.0)
    assert got is not None and np.allclose(got, want, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_the_estimator_is_fed_the_tool_the_frames_make_of_the_probe(seed: int) -> None:
    # The 1 kHz feed composes the frames in quaternions: it must give the matrices' tool pose,
    # for frames and probe poses turned every way (a first sample initialises the estimate on it),
    # also from a quaternion the drivers accept a little off unit length.
    rng = np.random.default_rng(seed)
    poses = [(*rng.uniform(-2000, 2000, 3), *rng.uniform(-179, 179, 3)) for _ in range(3)]
    cfg = Config()
    cfg = replace(cfg, frames=replace(cfg.frames, T_base_tracker=poses[0], T_tool_probe=poses[1]))
    tracker = MemoryTracker()
    src = ToolPoseSource(cfg, tracker)
    # The quaternion a little off unit length, as the drivers still accept (|q|² within 1e-3).
    tracker.put(np.array(poses[2]), t_s=10.0, quat_scale=1.0004)
    src.after_reply()
    assert src.estimator is not None and src.estimator.accepted == 1
    want = pose_to_matrix(poses[0]) @ pose_to_matrix(poses[2]) @ invert(pose_to_matrix(poses[1]))
    got = pose_to_matrix(src.estimator.predict_pose(src.estimator.t_last_s))
    assert np.allclose(got, want, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    ("status", "says"),
    [
        (TrackerStatus.BEAM_BROKEN, "tracker status"),
        (TrackerStatus.NOT_READY, "tracker status"),
        (TrackerStatus.INVALID_6D, "tracker status"),
    ],
)
def test_an_unusable_sample_is_no_pose_and_says_why(status: TrackerStatus, says: str) -> None:
    src, tracker = source(estimator=False)
    tracker.put(PROBE, status, t_s=10.0)
    assert src.tool_pose(src.latest(), 10.0) is None
    blocker = src.blocker(10.0)
    assert blocker is not None and blocker.code is Refusal.TRACKER_STATUS and blocker.text.startswith(says)


def test_a_sample_past_the_staleness_limit_blocks_and_a_lost_link_blocks_at_once() -> None:
    src, tracker = source(estimator=False)
    assert src.blocker(0.0) == Blocker(Refusal.TRACKER_NO_SAMPLE, "no tracker sample yet")
    tracker.put(PROBE, t_s=10.0)
    assert src.blocker(10.019) is None
    stale = src.blocker(10.021)
    assert stale is not None and stale.code is Refusal.TRACKER_STALE and "stale (21.0 ms old)" in stale.text
    tracker.connected = False
    assert src.blocker(10.0) == Blocker(Refusal.TRACKER_LOST, "tracker link lost (disconnected)")


def test_samples_reach_the_estimator_only_after_the_reply_and_never_unusable_ones() -> None:
    src, tracker = source(estimator=True)
    est = src.estimator
    assert est is not None
    for k in range(5):
        tracker.put(PROBE, t_s=10.0 + 0.001 * k)
    assert est.accepted == 0  # the cycle has not answered yet: nothing fed in between
    src.after_reply()
    assert est.accepted == 5
    tracker.put(PROBE, TrackerStatus.BEAM_BROKEN, t_s=10.006)
    src.after_reply()
    assert est.accepted == 5 and est.rejected == 0  # never fed, not even as a rejection
    pose = src.tool_pose(src.latest(), 10.006)
    assert pose is None  # the newest sample is unusable: no pose this cycle


def test_settled_means_settled_on_fresh_samples() -> None:
    src, tracker = source(estimator=True)
    assert not src.settled(10.0)  # nothing yet
    for k in range(200):  # 0.2 s of a still probe at 1 kHz
        tracker.put(PROBE, t_s=10.0 + 0.001 * k)
        src.after_reply()
    t_last = 10.0 + 0.199
    assert src.settled(t_last + 0.019)
    assert not src.settled(t_last + 0.021)  # settled before the samples stopped is not settled
    assert source(estimator=False)[0].settled(0.0)  # no estimator: nothing to wait for
