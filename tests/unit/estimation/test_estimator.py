"""PoseEstimator: smoothing, prediction, outlier gate, orientation across ±180°."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl.errors import ConfigError
from rtctl.geometry import pose_to_matrix, quat_wxyz_to_rot, rot_to_quat_wxyz
from rtctl.runtime.estimation import EstimatorConfig, EstimatorNotReady, PoseEstimator

DOWN_Q = (0.0, 1.0, 0.0, 0.0)  # tool pointing down: 180° about X (KUKA A 0/180, B 0, C 180)
SIGMA_MM = EstimatorConfig().sigma_pos_mm
SIGMA_RAD = math.radians(EstimatorConfig().sigma_rot_deg)


def noisy_quat(R: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Quaternion of R perturbed by a small random rotation with the tracker's angular noise."""
    r = rng.normal(0.0, SIGMA_RAD, 3)
    th = np.linalg.norm(r)
    k = r / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    dR = np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K
    q = rot_to_quat_wxyz(R @ dR)
    return q if rng.random() < 0.5 else -q  # the tracker may send either sign


def angle_between_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def run_linear(est: PoseEstimator, v_mm_s: float, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    truth = np.column_stack([1500.0 + v_mm_s * t, np.zeros(n), np.full(n, 800.0)])
    meas = truth + rng.normal(0.0, SIGMA_MM, (n, 3))
    filt = np.empty((n, 3))
    for i in range(n):
        assert est.update(t[i], meas[i], DOWN_Q)
        filt[i] = est.predict_pose(t[i])[:3]
    return filt - truth, meas - truth


def test_noise_is_reduced_vs_raw_samples() -> None:
    err, raw = run_linear(PoseEstimator(), v_mm_s=20.0, n=3000)
    rms_f = np.sqrt(np.mean(err[500:] ** 2))
    rms_r = np.sqrt(np.mean(raw[500:] ** 2))
    assert rms_f < 0.5 * rms_r
    assert abs(np.mean(err[500:, 0])) < 0.3 * SIGMA_MM  # no lag on a constant-feed move


@pytest.mark.parametrize("kind", ["constant_velocity", "sinusoid"])
def test_prediction_beats_last_raw_sample(kind: str) -> None:
    horizon_s = 0.012  # sample age + reply + robot interpolation, the daemon's case
    rng = np.random.default_rng(3)
    est = PoseEstimator()
    n = 3000
    t = np.arange(n) * 1e-3

    def truth(tt: np.ndarray | float) -> np.ndarray:
        if kind == "constant_velocity":
            x = 1500.0 + 50.0 * np.asarray(tt)
        else:
            x = 1500.0 + 5.0 * np.sin(2 * math.pi * 0.5 * np.asarray(tt))
        return np.stack([x, np.zeros_like(x), np.full_like(x, 800.0)], axis=-1)

    meas = truth(t) + rng.normal(0.0, SIGMA_MM, (n, 3))
    e_pred, e_raw = [], []
    for i in range(n):
        est.update(t[i], meas[i], DOWN_Q)
        if i > 500:
            target = truth(t[i] + horizon_s)
            e_pred.append(est.predict_pose(t[i] + horizon_s)[:3] - target)
            e_raw.append(meas[i] - target)
    rms_pred = np.sqrt(np.mean(np.square(e_pred)))
    rms_raw = np.sqrt(np.mean(np.square(e_raw)))
    assert rms_pred < 0.5 * rms_raw


def test_outliers_rejected_counted_and_never_change_state() -> None:
    rng = np.random.default_rng(5)
    est = PoseEstimator()
    n = 2000
    bad = set(rng.choice(np.arange(200, n), size=20, replace=False).tolist())
    R_down = pose_to_matrix([0, 0, 0, 0, 0, 180])[:3, :3]
    for i in range(n):
        t = i * 1e-3
        p = np.array([1500.0 + 10.0 * t, 0.0, 800.0]) + rng.normal(0, SIGMA_MM, 3)
        q = noisy_quat(R_down, rng)
        if i in bad:
            if i % 2:
                p = p + np.array([0.0, 0.5, 0.0])  # 0.5 mm spike: 30σ
            else:
                q = rot_to_quat_wxyz(R_down @ pose_to_matrix([0, 0, 0, 0.3, 0, 0])[:3, :3])  # 0.3° spike
            before = est.predict_pose(t + 0.01)
            assert est.update(t, p, q) is False
            np.testing.assert_array_equal(est.predict_pose(t + 0.01), before)
        else:
            est.update(t, p, q)
    assert est.rejected == 20
    assert est.accepted == n - 20


def test_orientation_across_plus_minus_180_is_smooth() -> None:
    # Tool down with A and C oscillating around 180°: raw Euler angles jump by 360° here.
    rng = np.random.default_rng(8)
    est = PoseEstimator()
    worst_f, worst_r, errs_f, errs_r = 0.0, 0.0, [], []
    for i in range(3000):
        t = i * 1e-3
        a = 180.0 + 0.5 * math.sin(2 * math.pi * 0.7 * t)
        c = 180.0 - 0.3 * math.sin(2 * math.pi * 0.4 * t)
        R = pose_to_matrix([0, 0, 0, a, 0.2, c])[:3, :3]
        q = noisy_quat(R, rng)
        assert est.update(t, [1500.0, 0.0, 800.0], q)
        if i > 300:
            T = est.predict_matrix(t)
            errs_f.append(angle_between_deg(T[:3, :3], R))
            errs_r.append(angle_between_deg(quat_wxyz_to_rot(q), R))
            pose = est.predict_pose(t)
            assert np.all(np.isfinite(pose)) and np.all(np.abs(pose[3:]) <= 180.0)
    worst_f, worst_r = max(errs_f), max(errs_r)
    assert np.sqrt(np.mean(np.square(errs_f))) < 0.6 * np.sqrt(np.mean(np.square(errs_r)))
    assert worst_f < worst_r
    assert est.rejected == 0


def test_large_slow_rotation_tracked_through_reanchoring() -> None:
    # 60° about Z in 3 s (crosses A = ±180°): the rotation vector is re-anchored many times.
    rng = np.random.default_rng(9)
    est = PoseEstimator()
    for i in range(3000):
        t = i * 1e-3
        R = pose_to_matrix([0, 0, 0, 150.0 + 20.0 * t, 0, 180])[:3, :3]
        assert est.update(t, [1500.0, 0.0, 800.0], noisy_quat(R, rng))
    assert angle_between_deg(est.predict_matrix(t)[:3, :3], R) < 0.005
    # 50 ms ahead the rate matters (1° at 20°/s); a well-estimated rate leaves a hundredth of that.
    a_deg = est.predict_pose(t + 0.05)[3]
    assert abs(((a_deg - (150.0 + 20.0 * (t + 0.05))) + 180.0) % 360.0 - 180.0) < 0.01


def test_settled_after_steady_samples_and_reset() -> None:
    est = PoseEstimator()
    assert not est.settled
    with pytest.raises(EstimatorNotReady):
        est.predict_pose(0.0)
    run_linear(est, v_mm_s=0.0, n=200)
    assert est.settled
    est.reset()
    assert not est.settled and not est.initialised
    with pytest.raises(EstimatorNotReady):
        est.predict_pose(0.0)


def test_invalid_and_out_of_order_samples_are_rejected_not_raised() -> None:
    est = PoseEstimator()
    assert est.update(0.0, [1.0, 2.0, 3.0], DOWN_Q)
    assert not est.update(0.001, [np.nan, 2.0, 3.0], DOWN_Q)
    assert not est.update(0.001, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 0.0])
    assert not est.update(0.0, [1.0, 2.0, 3.0], DOWN_Q)  # same time again
    assert est.invalid == 2 and est.out_of_order == 1 and est.rejected == 3


def test_real_jump_reinitialises_after_consecutive_rejects() -> None:
    cfg = EstimatorConfig(max_consecutive_rejects=10)
    est = PoseEstimator(cfg)
    for i in range(100):
        est.update(i * 1e-3, [0.0, 0.0, 0.0], DOWN_Q)
    for i in range(100, 120):
        est.update(i * 1e-3, [5.0, 0.0, 0.0], DOWN_Q)  # the probe really is somewhere else now
    assert est.reinitialised == 1
    assert abs(est.predict_pose(0.119)[0] - 5.0) < 0.01
    assert not est.settled


@pytest.mark.parametrize("field", ["bandwidth_hz", "tracker_range_m", "settle_samples"])
@pytest.mark.parametrize("bad", [0, -1.0, float("nan")])
def test_bad_config_names_the_key(field: str, bad: float) -> None:
    with pytest.raises(ConfigError, match=f"estimator.{field}"):
        PoseEstimator(EstimatorConfig(**{field: bad}))  # type: ignore[arg-type]
