"""Kalman estimator of the tool pose from laser-tracker 6DOF samples.

Model: per-axis **constant velocity** (state: 6 "positions" and their rates) driven by white
acceleration noise.  The six positions are x, y, z in mm and a rotation vector r in rad that
describes the orientation relative to a reference rotation R_ref (R = R_ref·exp(r)): filtering a
small rotation vector is smooth everywhere, whereas KUKA A/B/C jump by 360° at ±180° and are
singular at B = ±90°.  When |r| exceeds ``reanchor_rad`` the reference is moved onto the estimate
and r reset to zero, so r stays small and nearly linear.

Why constant velocity and not constant acceleration: milling paths are long constant-feed moves;
a CV model follows them with zero steady-state lag, and extrapolating 10–20 ms ahead with an
acceleration estimated from 1 kHz samples with ±15 µm noise would add more noise than it removes
lag.  Robot vibration above the filter bandwidth is noise to this filter by design.

Tuning (see docs/estimator.md): the measurement noise follows the AT960 + T-Mac figures (±15 µm
+ 6 µm/m, ±0.01°, read as 2σ); the process noise is set from a chosen bandwidth ``bandwidth_hz``:
for a CV filter the steady-state loop has natural frequency ω = (q / r_c)^(1/4) with r_c = σ²·dt,
so q = ω⁴·σ²·dt.  Outliers are rejected by a χ² gate on the normalised innovation squared (6 dof);
a rejected sample never changes the state.

>>> est = PoseEstimator()
>>> est.update(0.000, [1500.0, 0.0, 800.0], [0.0, 1.0, 0.0, 0.0])
True
>>> est.update(0.001, [1500.0, 0.0, 850.0], [0.0, 1.0, 0.0, 0.0])  # a 50 mm jump in 1 ms: outlier
False
>>> est.rejected
1
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from rtctl.configcheck import InRange, Rule, positive, validated
from rtctl.errors import RtctlError
from rtctl.geometry import quat_conj, quat_exp, quat_log, quat_mul, quat_to_zyx_deg, quat_wxyz_to_rot

Vec = NDArray[np.float64]


class EstimatorNotReady(RtctlError):
    """The estimator has no accepted sample yet (or was reset)."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Estimator tuning (``[estimator]``); every field must be > 0 (:meth:`check`)."""

    tracker_range_m: float = 3.0  # tracker-to-probe distance, for the distance-dependent noise
    sigma_rot_deg: float = 0.005  # ±0.01° read as 2σ
    sample_rate_hz: float = 1000.0  # nominal tracker rate, sets r_c = σ²/rate
    bandwidth_hz: float = 20.0  # natural frequency of the steady-state filter
    gate_false_reject_prob: float = 1e-5  # χ² tail probability: one false rejection per 100 s at 1 kHz
    max_consecutive_rejects: int = 50  # then re-initialise on the measurement (a real jump)
    reinit_gap_s: float = 0.1  # a gap longer than this re-initialises (velocity is stale)
    sigma_vel0_mm_s: float = 100.0  # initial velocity uncertainty
    sigma_rate0_deg_s: float = 10.0
    settle_samples: int = 50  # accepted samples in a row needed for ``settled``
    settle_pos_std_mm: float = 0.01
    settle_rot_std_deg: float = 0.005
    reanchor_rad: float = 0.1

    @property
    def sigma_pos_mm(self) -> float:
        """1σ position noise: (15 µm + 6 µm/m · range) / 2."""
        return (0.015 + 0.006 * self.tracker_range_m) / 2.0

    def check(self) -> list[Rule]:
        gate = "gate_false_reject_prob"  # a probability: 1 would reject every sample
        return [
            *positive(*(f.name for f in fields(self) if f.name != gate)),
            InRange(gate, 0, 1, lo_open=True, hi_open=True),
        ]


class PoseEstimator:
    """Constant-velocity Kalman filter over tracker poses; see the module docstring.

    Call :meth:`update` for every tracker sample (in time order; several per control cycle is
    fine) and :meth:`predict_pose` once per cycle for the moment the correction takes effect.
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = validated(config or EstimatorConfig(), prefix="estimator")
        c = self.config
        dt = 1.0 / c.sample_rate_hz
        s_pos, s_rot = c.sigma_pos_mm, math.radians(c.sigma_rot_deg)
        w4 = (2.0 * math.pi * c.bandwidth_hz) ** 4
        # White-acceleration PSD per axis: mm²/s³ for x, y, z and rad²/s³ for r.
        self.accel_psd = np.array([w4 * s_pos**2 * dt] * 3 + [w4 * s_rot**2 * dt] * 3)
        # The model is six independent constant-velocity axes: F, Q, H and R are block-diagonal per
        # axis (its value and its rate), and so the covariance stays.  The filter keeps each
        # axis's 2×2 covariance as three lists over the axes (P00 value, P01, P11 rate) and
        # updates them in closed form: the same filter as a 12-state one, a quarter of its cost.
        # Plain float lists, not arrays: this runs for every tracker sample (1 kHz), and numpy's
        # per-call overhead on six numbers is most of the work (``rtctl bench estimator`` shows it).
        self._a = [float(v) for v in self.accel_psd]
        self._R = [s_pos**2] * 3 + [s_rot**2] * 3  # measurement variance per axis
        self._P0_vel = [c.sigma_vel0_mm_s**2] * 3 + [math.radians(c.sigma_rate0_deg_s) ** 2] * 3
        self.gate_nis = float(chi2.isf(c.gate_false_reject_prob, 6))
        self._x = [0.0] * 6  # x, y, z (mm) and the rotation vector r (rad)
        self._v = [0.0] * 6  # their rates
        self._P00 = [0.0] * 6
        self._P01 = [0.0] * 6
        self._P11 = [0.0] * 6
        self.reset()

    # -- state --------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: the next sample initialises the filter.  Counters are kept."""
        self._initialised = False
        self._q_ref: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self._t_last = -math.inf
        self._streak = 0
        self.consecutive_rejected = 0
        if not hasattr(self, "accepted"):
            self.accepted = 0
            self.rejected = 0
            self.invalid = 0
            self.out_of_order = 0
            self.reinitialised = 0
        self.last_nis = math.nan

    def _init_on(self, t_s: float, p: tuple[float, ...], q: tuple[float, float, float, float]) -> None:
        self._q_ref = q
        self._x = [p[0], p[1], p[2], 0.0, 0.0, 0.0]
        self._v = [0.0] * 6
        self._P00, self._P01, self._P11 = list(self._R), [0.0] * 6, list(self._P0_vel)
        self._t_last = t_s
        self._initialised = True
        self._streak = 1
        self.consecutive_rejected = 0

    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def settled(self) -> bool:
        """True after ``settle_samples`` accepted samples in a row with small covariance."""
        if not self._initialised or self._streak < self.config.settle_samples:
            return False
        P00 = self._P00
        pos_std = math.sqrt(max(P00[0], P00[1], P00[2]))
        rot_std = math.degrees(math.sqrt(max(P00[3], P00[4], P00[5])))
        return pos_std <= self.config.settle_pos_std_mm and rot_std <= self.config.settle_rot_std_deg

    # -- measurement update -------------------------------------------------------------------
    def update(self, t_s: float, position_mm: ArrayLike, quat_wxyz: ArrayLike) -> bool:
        """Feed one tracker sample (time s, position mm, orientation quaternion w,x,y,z in the
        same frame as the position).  Returns True if accepted; rejected samples only count."""
        p = _floats(position_mm, 3)
        qa = _floats(quat_wxyz, 4)
        qn = math.sqrt(sum(v * v for v in qa)) if qa is not None else math.nan
        if p is None or qa is None or not (math.isfinite(sum(p)) and math.isfinite(qn) and qn > 0.5):
            self.invalid += 1
            self.rejected += 1
            return False
        q = (qa[0] / qn, qa[1] / qn, qa[2] / qn, qa[3] / qn)
        if not self._initialised or t_s - self._t_last > self.config.reinit_gap_s:
            if self._initialised:
                self.reinitialised += 1
            self._init_on(t_s, p, q)
            self.accepted += 1
            return True
        dt = t_s - self._t_last
        if not dt > 0.0:
            self.out_of_order += 1
            self.rejected += 1
            return False
        z = (*p, *quat_log(quat_mul(quat_conj(self._q_ref), q)))

        # Predict each axis (x += v·dt; P = F P Fᵀ + Q with the white-acceleration Q) and gate the
        # innovation: S is diagonal, so its NIS is a sum of squares.  One loop over the six axes
        # in plain floats; nothing is stored until the sample is accepted.
        c00, c01, c11, dt2, dtdt = dt**3 / 3.0, dt * dt / 2.0, dt, 2.0 * dt, dt * dt
        predicted = []
        nis = 0.0
        for p00, p01, p11, ai, ri, xi, vi, zi in zip(
            self._P00, self._P01, self._P11, self._a, self._R, self._x, self._v, z
        ):
            m00 = p00 + dt2 * p01 + dtdt * p11 + ai * c00
            m01 = p01 + dt * p11 + ai * c01
            xm = xi + dt * vi
            s, y = m00 + ri, zi - xm
            nis += y * y / s
            predicted.append((m00, m01, p11 + ai * c11, xm, vi, y, s))
        self.last_nis = nis
        if nis > self.gate_nis:
            # A rejected sample never changes the state.
            self.rejected += 1
            self.consecutive_rejected += 1
            self._streak = 0
            if self.consecutive_rejected >= self.config.max_consecutive_rejects:
                # Not an outlier but a real jump the model cannot follow: start again from here.
                self.reinitialised += 1
                self._init_on(t_s, p, q)
            return False
        x, v, P00, P01, P11 = [], [], [], [], []
        for m00, m01, m11, xm, vi, y, s in predicted:
            k0, k1 = m00 / s, m01 / s  # the gain, value and rate
            x.append(xm + k0 * y)
            v.append(vi + k1 * y)
            P00.append((1.0 - k0) * m00)
            P01.append((1.0 - k0) * m01)
            P11.append(m11 - k1 * m01)
        self._x, self._v, self._P00, self._P01, self._P11 = x, v, P00, P01, P11
        self._t_last = t_s
        self.accepted += 1
        self._streak += 1
        self.consecutive_rejected = 0
        r0, r1, r2 = self._x[3], self._x[4], self._x[5]
        if r0 * r0 + r1 * r1 + r2 * r2 > self.config.reanchor_rad**2:
            # Move the reference onto the estimate; rates are body rates and stay as they are.
            self._q_ref = quat_mul(self._q_ref, quat_exp(r0, r1, r2))
            self._x[3:6] = [0.0, 0.0, 0.0]
        return True

    # -- outputs ------------------------------------------------------------------------------
    def _require(self) -> None:
        if not self._initialised:
            raise EstimatorNotReady("pose estimator has no accepted tracker sample yet")

    def _extrapolate(
        self, t_s: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """Position (mm) and orientation quaternion extrapolated to ``t_s``, in floats."""
        self._require()
        x, v = self._x, self._v
        dt = t_s - self._t_last
        pos = (x[0] + v[0] * dt, x[1] + v[1] * dt, x[2] + v[2] * dt)
        q = quat_mul(self._q_ref, quat_exp(x[3] + v[3] * dt, x[4] + v[4] * dt, x[5] + v[5] * dt))
        return pos, q

    def predict_state(self, t_s: float) -> tuple[Vec, tuple[float, float, float, float]]:
        """Position (mm) and orientation quaternion (w, x, y, z) extrapolated to ``t_s``."""
        pos, q = self._extrapolate(t_s)
        return np.array(pos), q

    def predict_matrix(self, t_s: float) -> Vec:
        """4×4 pose extrapolated to ``t_s`` (mm); use this to form rotation errors without Euler angles."""
        pos, q = self._extrapolate(t_s)
        T = np.eye(4)
        T[:3, :3] = quat_wxyz_to_rot(q)
        T[:3, 3] = pos
        return T

    def predict_pose(self, t_s: float) -> Vec:
        """Pose (x, y, z mm, a, b, c deg; KUKA ZYX) extrapolated to ``t_s`` (tracker time base)."""
        pos, q = self._extrapolate(t_s)  # the once-per-cycle output: floats until the last step
        return np.array([*pos, *quat_to_zyx_deg(q)])

    @property
    def t_last_s(self) -> float:
        """Time of the last accepted sample."""
        return self._t_last

    @property
    def velocity_mm_s(self) -> Vec:
        self._require()
        return np.array(self._v[:3])

    @property
    def position_std_mm(self) -> Vec:
        self._require()
        return np.sqrt(np.array(self._P00[:3]))


def _floats(v: ArrayLike, n: int) -> tuple[float, ...] | None:
    """``v`` as ``n`` floats (a tuple, a list or any array of that many), or None: wrong shape."""
    if not isinstance(v, tuple | list):
        v = np.asarray(v, dtype=float).reshape(-1).tolist()
    if len(v) != n:
        return None
    try:
        return tuple(float(c) for c in v)
    except (TypeError, ValueError):
        return None
