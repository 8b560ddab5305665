"""What a simulated AT960 measures: true pose + the tracker's stated noise + injected faults.

Shared by the TCP simulator (:mod:`rtctl.sim.at960`) and the ADS peer (:mod:`rtctl.sim.ads_peer`),
so both transports deliver the same measurements and obey the same fault commands.

Noise: Leica states the AT960 6DOF accuracy as ±15 µm + 6 µm/m (position) and ±0.01° (rotation),
as maximum permissible errors. We read the ± figure as 2σ and apply it **per axis**, which is
slightly pessimistic for the 3D error but makes the control loop face at least the real noise.
At 3 m: σ = (15 + 6·3) / 2 = 16.5 µm per axis.

>>> m = TrackerModel(static_pose_source((3000.0, 0, 0, 0, 0, 0)), TrackerNoiseConfig(), seed=1)
>>> round(m.position_sigma_mm(np.array([3000.0, 0.0, 0.0])), 6)
0.0165
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rtctl.drivers.tracker import TrackerStatus
from rtctl.geometry import quat_exp, quat_mul, rot_to_quat_wxyz, rot_zyx_deg

#: True probe pose in the tracker frame at monotonic time t: (position mm (3,), quaternion wxyz (4,)).
PoseSource = Callable[[float], tuple[NDArray[np.float64], NDArray[np.float64]]]

_NOISE_BATCH = 1024  # normal deviates drawn per refill: one numpy call per ~1/6 s at 1 kHz


def static_pose_source(pose_xyzabc: tuple[float, ...]) -> PoseSource:
    """A pose source that always returns one pose (x, y, z mm, A, B, C deg, KUKA ZYX)."""
    x, y, z, a, b, c = (float(v) for v in pose_xyzabc)
    position_mm = np.array([x, y, z])
    quat_wxyz = rot_to_quat_wxyz(rot_zyx_deg(a, b, c))
    return lambda _t: (position_mm, quat_wxyz)


@dataclass(frozen=True, slots=True)
class TrackerNoiseConfig:
    """Stated accuracy of the simulated tracker (the ± figures are maximum permissible errors)."""

    position_mpe_um: float = 15.0  # constant part, µm
    position_mpe_um_per_m: float = 6.0  # distance-dependent part, µm per m from the tracker origin
    orientation_mpe_deg: float = 0.01
    mpe_sigmas: float = 2.0  # how many σ the ± figure is
    enabled: bool = True


@dataclass(slots=True)
class FaultState:
    """Active faults, as monotonic end times (0 = inactive) and counts."""

    beam_broken_until: float = 0.0
    dropout_until: float = 0.0
    noise_until: float = 0.0
    noise_sigma_mm: float = 0.0
    not_ready_until: float = 0.0
    speed_warning_until: float = 0.0
    invalid_6d_until: float = 0.0
    outliers_left: int = 0
    outlier_mm: float = 0.0


@dataclass(slots=True)
class Measurement:
    """One simulated measurement (plain floats: it is formatted 1000 times a second)."""

    position_mm: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    status: int


@dataclass(slots=True)
class ModelCounters:
    """What the model produced, by kind."""

    measured: int = 0
    dropped: int = 0  # in a dropout: measured but not delivered
    beam_broken: int = 0
    not_ready: int = 0
    speed_warning: int = 0
    invalid_6d: int = 0
    outliers: int = 0


@dataclass
class TrackerModel:
    """Turns the true pose into what the tracker reports at time t (seeded, deterministic)."""

    pose_source: PoseSource
    noise: TrackerNoiseConfig = field(default_factory=TrackerNoiseConfig)
    seed: int = 0
    faults: FaultState = field(default_factory=FaultState)
    counters: ModelCounters = field(default_factory=ModelCounters)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._normals: list[float] = []
        self._last_valid: Measurement | None = None

    # -- fault injection (times are relative to the t passed to measure()) ----------------------

    def beam_break(self, duration_s: float, now_s: float) -> None:
        self.faults.beam_broken_until = now_s + _positive("duration_s", duration_s)

    def dropout(self, duration_s: float, now_s: float) -> None:
        self.faults.dropout_until = now_s + _positive("duration_s", duration_s)

    def noise_burst(self, duration_s: float, sigma_mm: float, now_s: float) -> None:
        self.faults.noise_until = now_s + _positive("duration_s", duration_s)
        self.faults.noise_sigma_mm = _positive("sigma_mm", sigma_mm)

    def outliers(self, count: int, magnitude_mm: float) -> None:
        if count < 1:
            raise ValueError(f"count must be ≥ 1 (got {count})")
        self.faults.outliers_left = count
        self.faults.outlier_mm = _positive("magnitude_mm", magnitude_mm)

    def not_ready(self, duration_s: float, now_s: float) -> None:
        self.faults.not_ready_until = now_s + _positive("duration_s", duration_s)

    def speed_warning(self, duration_s: float, now_s: float) -> None:
        self.faults.speed_warning_until = now_s + _positive("duration_s", duration_s)

    def invalid_6d(self, duration_s: float, now_s: float) -> None:
        self.faults.invalid_6d_until = now_s + _positive("duration_s", duration_s)

    def clear(self) -> None:
        self.faults = FaultState()

    # -- measurement ------------------------------------------------------------------------------

    def position_sigma_mm(self, position_mm: NDArray[np.float64]) -> float:
        """Per-axis σ of the position noise at this point (tracker frame, mm)."""
        n = self.noise
        dist_m = float(np.linalg.norm(position_mm)) / 1000.0
        return (n.position_mpe_um + n.position_mpe_um_per_m * dist_m) / 1000.0 / n.mpe_sigmas

    def _normal(self) -> float:
        if not self._normals:
            self._normals = self._rng.standard_normal(_NOISE_BATCH).tolist()
        return self._normals.pop()

    def measure(self, t_s: float) -> Measurement | None:
        """The tracker's report for a measurement at monotonic time ``t_s``; None in a dropout."""
        f = self.faults
        c = self.counters
        c.measured += 1
        if t_s < f.dropout_until:
            c.dropped += 1
            return None
        status = 0
        if t_s < f.beam_broken_until:
            status |= TrackerStatus.BEAM_BROKEN
            c.beam_broken += 1
        if t_s < f.not_ready_until:
            status |= TrackerStatus.NOT_READY
            c.not_ready += 1
        if t_s < f.speed_warning_until:
            status |= TrackerStatus.SPEED_WARNING
            c.speed_warning += 1
        if t_s < f.invalid_6d_until:
            status |= TrackerStatus.INVALID_6D
            c.invalid_6d += 1
        last = self._last_valid
        if status & (TrackerStatus.BEAM_BROKEN | TrackerStatus.NOT_READY) and last is not None:
            # No lock: a tracker has nothing new to say, so it repeats the last valid pose.
            return Measurement(last.position_mm, last.quat_wxyz, status)
        m = self._noisy(t_s, status)
        if status & TrackerStatus.INVALID_6D and last is not None:
            m = Measurement(m.position_mm, last.quat_wxyz, status)
        if not status & (TrackerStatus.BEAM_BROKEN | TrackerStatus.NOT_READY):
            self._last_valid = m
        return m

    def _noisy(self, t_s: float, status: int) -> Measurement:
        pos, quat = self.pose_source(t_s)
        x, y, z = float(pos[0]), float(pos[1]), float(pos[2])
        q = (float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3]))
        f = self.faults
        nrm = self._normal
        if self.noise.enabled:
            sp = self.position_sigma_mm(pos)
            x, y, z = x + sp * nrm(), y + sp * nrm(), z + sp * nrm()
            sr = math.radians(self.noise.orientation_mpe_deg / self.noise.mpe_sigmas)
            # Noise as a small rotation about the probe's axes, composed onto the true orientation,
            # so it stays a unit quaternion and has no Euler-angle singularities.
            q = quat_mul(q, quat_exp(sr * nrm(), sr * nrm(), sr * nrm()))
        if t_s < f.noise_until:
            s = f.noise_sigma_mm
            x, y, z = x + s * nrm(), y + s * nrm(), z + s * nrm()
        if f.outliers_left > 0:
            f.outliers_left -= 1
            self.counters.outliers += 1
            dx, dy, dz = nrm(), nrm(), nrm()
            k = f.outlier_mm / max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-9)
            x, y, z = x + k * dx, y + k * dy, z + k * dz
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        return Measurement((x, y, z), (q[0] / n, q[1] / n, q[2] / n, q[3] / n), status)

    # -- text commands (the simulator's control port) ------------------------------------------

    def command(self, line: str, now_s: float) -> str:
        """Apply one fault command (docs/tracker-protocol.md); returns ``ok ...`` or ``error ...``."""
        words = line.split()
        if not words:
            return "error empty command"
        name, args = words[0], words[1:]
        arity = {"beam_break": 1, "dropout": 1, "noise_burst": 2, "outliers": 2, "not_ready": 1}
        arity |= {"speed_warning": 1, "invalid_6d": 1, "clear": 0}
        if name not in arity:
            return f"error unknown command {name!r}"
        if len(args) != arity[name]:
            return f"error {name} takes {arity[name]} argument(s), got {len(args)}"
        try:
            if name == "clear":
                self.clear()
            elif name == "outliers":
                self.outliers(int(args[0]), float(args[1]))
            elif name == "noise_burst":
                self.noise_burst(float(args[0]), float(args[1]), now_s)
            else:
                getattr(self, name)(float(args[0]), now_s)
        except ValueError as exc:
            return f"error {name}: {exc}"
        return f"ok {line.strip()}"


def _positive(name: str, value: float) -> float:
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a positive number (got {value!r})")
    return value
