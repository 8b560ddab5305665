"""The estimator's per-axis filter is the generic 12-state Kalman filter, only cheaper.

The reference is filterpy's ``KalmanFilter`` (a test dependency) with the model written out as
12×12 matrices: the same samples, the same estimates to rounding, the same gate decisions.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter

from rtctl.geometry import quat_conj, quat_log, quat_mul, rot_to_quat_wxyz
from rtctl.runtime.estimation import PoseEstimator


def _rot_z(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_the_per_axis_filter_gives_the_12_state_filters_estimates_and_gate_decisions() -> None:
    est = PoseEstimator()
    rng = np.random.default_rng(7)
    R = np.diag(est._R)
    kf = KalmanFilter(dim_x=12, dim_z=6)
    kf.H = np.hstack([np.eye(6), np.zeros((6, 6))])
    kf.R = R
    a = est.accel_psd
    t, q_ref = 0.0, None
    decisions = []
    for k in range(600):
        t += 0.001 * (1.0 + 0.3 * rng.random())  # 1 kHz with jitter
        p = np.array([1500.0 + 20.0 * t, -30.0 + 5.0 * math.sin(3.0 * t), 800.0]) + rng.normal(0, 0.01, 3)
        q = rot_to_quat_wxyz(_rot_z(2.0 * t + rng.normal(0, 0.005)))  # well inside reanchor_rad
        if k in (200, 201, 400):
            p = p + np.array([0.0, 0.0, 5.0])  # outliers the gate must reject
        ok = est.update(t, p, q)
        if q_ref is None:  # the first sample initialises both
            q_ref = q
            kf.x = np.concatenate([p, np.zeros(9)])
            kf.P = np.diag(np.concatenate([est._R, est._P0_vel]))
            t_last = t
            decisions.append(ok)
            continue
        dt = t - t_last
        F = np.eye(12)
        F[range(6), range(6, 12)] = dt
        Q = np.zeros((12, 12))
        Q[range(6), range(6)] = a * dt**3 / 3.0
        Q[range(6), range(6, 12)] = Q[range(6, 12), range(6)] = a * dt**2 / 2.0
        Q[range(6, 12), range(6, 12)] = a * dt
        z = np.concatenate([p, quat_log(quat_mul(quat_conj(q_ref), q))])
        x0, P0 = kf.x.copy(), kf.P.copy()
        kf.predict(F=F, Q=Q)
        y = z - kf.x[:6]
        accept = float(y @ np.linalg.solve(kf.P[:6, :6] + R, y)) <= est.gate_nis
        if accept:
            kf.update(z)
            t_last = t
        else:
            kf.x, kf.P = x0, P0
        decisions.append(accept)
        assert ok == accept, k
        assert np.allclose(est._x, kf.x[:6], rtol=0, atol=1e-9), k
        assert np.allclose(est._v, kf.x[6:], rtol=1e-9, atol=1e-9), k
        assert np.allclose(est._P00, np.diag(kf.P)[:6], rtol=1e-9, atol=0), k
    assert decisions.count(False) == 3 and est.rejected == 3
