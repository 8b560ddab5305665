"""Per-call cost of the hot-path numerics: estimator update/predict and the joint correction.

Prints median and p99 in µs per call, next to a baseline measured in the same run: a bare numpy
6-vector update (``x += k * (z - x)``), i.e. the cheapest thing a Python cycle could do with a
sample.  The daemon runs these every 4 ms (250 Hz) and may see ~4 tracker samples per cycle, so
the budget per cycle is 4 × update + 1 × predict + 1 × joint correction.

Run:  python -m rtctl.bench.estimator [--samples N]
(or ``rtctl bench estimator`` once the CLI wires ``add_arguments``/``run``).
"""

from __future__ import annotations

import argparse
import gc
import time
from collections.abc import Callable

import numpy as np

from rtctl.drivers.tracker import TrackerSample, TrackerStatus
from rtctl.robot import THESIS_HOME_Q_DEG, THESIS_TOOL_POSE, RobotModel
from rtctl.runtime.config import Config, FramesConfig
from rtctl.runtime.estimation import EstimatorConfig, PoseEstimator
from rtctl.runtime.tool_pose import ToolPoseSource


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples", type=int, default=20000, help="calls timed per item (default 20000)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the synthetic samples")
    parser.add_argument("--no-gc-freeze", action="store_true", help="leave the GC as it is (default: freeze)")


def _time_calls(fn: Callable[[int], object], n: int) -> np.ndarray:
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn(i)
        out[i] = clock() - t0
    return out / 1000.0


def _row(name: str, us: np.ndarray) -> str:
    return f"{name:<38} {np.median(us):9.2f} {np.percentile(us, 99):9.2f} {us.max():9.1f}"


def run(args: argparse.Namespace) -> int:
    n = int(args.samples)
    if n < 100:
        raise SystemExit("--samples must be at least 100")
    rng = np.random.default_rng(args.seed)
    cfg = EstimatorConfig()
    t = np.arange(n) * 1e-3
    pos = np.column_stack([1500.0 + 10.0 * t, np.zeros(n), np.full(n, 800.0)])
    pos += rng.normal(0.0, cfg.sigma_pos_mm, pos.shape)
    quat = np.tile([0.0, 1.0, 0.0, 0.0], (n, 1)) + rng.normal(0.0, 4e-5, (n, 4))
    z6 = np.hstack([pos, quat[:, 1:]])
    if not args.no_gc_freeze:
        gc.collect()
        gc.freeze()  # as the daemon does after start-up

    x = np.zeros(6)

    def baseline(i: int) -> None:
        x[:] += 0.1 * (z6[i] - x)

    est = PoseEstimator(cfg)
    # As the tracker drivers hand them over: tuples of floats, the quaternion unit length.
    pos_t = [(float(x), float(y), float(z)) for x, y, z in pos]
    quat_t = [
        (float(w), float(x), float(y), float(z))
        for w, x, y, z in quat / np.linalg.norm(quat, axis=1)[:, None]
    ]

    def update(i: int) -> None:
        est.update(float(t[i]), pos_t[i], quat_t[i])

    # The daemon's whole per-sample feed: the sample carried through the cell's frames (a
    # tracker 3 m away, a probe offset from the tool) and into its own estimator.
    frames = FramesConfig(
        T_base_tracker=(3000.0, 500.0, 200.0, 170.0, 5.0, -3.0),
        T_tool_probe=(0.0, 60.0, 40.0, 0.0, 0.0, 90.0),
    )
    feed = ToolPoseSource(Config(frames=frames), None)
    feed.estimator = PoseEstimator(cfg)
    samples = [
        TrackerSample(i, float(t[i]), float(t[i]) + 5e-4, pos_t[i], quat_t[i], TrackerStatus.OK)
        for i in range(n)
    ]

    def feed_sample(i: int) -> None:
        feed._update_estimator(samples[i])

    def predict(i: int) -> None:
        est.predict_pose(float(t[i]) + 0.012)

    robot = RobotModel(tool_pose=THESIS_TOOL_POSE)
    q = np.array(THESIS_HOME_Q_DEG)
    d = np.array([0.01, -0.004, 0.002, 0.0, 0.001, -0.001])

    def joint_corr(i: int) -> None:
        robot.cartesian_to_joint_correction(q, d)

    rows = [
        ("baseline: numpy 6-vector update", _time_calls(baseline, n)),
        ("PoseEstimator.update", _time_calls(update, n)),
        ("tracker sample → frames → update", _time_calls(feed_sample, n)),
        ("PoseEstimator.predict_pose", _time_calls(predict, n)),
        ("RobotModel.cartesian_to_joint_correction", _time_calls(joint_corr, min(n, 5000))),
    ]
    print(f"{'per call, µs':<38} {'median':>9} {'p99':>9} {'max':>9}")
    for name, us in rows:
        print(_row(name, us))
    per_cycle = 4 * np.median(rows[2][1]) + np.median(rows[3][1]) + np.median(rows[4][1])
    print(f"median per 4 ms cycle (4 samples fed + predict + joint correction): {per_cycle:.1f} µs")
    for name, e in (("update", est), ("feed", feed.estimator)):
        print(f"estimator ({name}): accepted {e.accepted}, rejected {e.rejected}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    add_arguments(parser)
    return run(parser.parse_args())


if __name__ == "__main__":
    raise SystemExit(main())
