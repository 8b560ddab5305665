"""The twin without the real-time loop: the same part stepped along a path's commanded poses.

:class:`FastCell` cuts the plate of a drawn cell as the real-time cell does (``rtctl sim cell``
with ``rtctl run``, rtctl/demo/experiment.py), minus the processes and the 4 ms clock:

* the tool follows the path's commanded poses at the programmed feed (times ``feed_scale``, as a
  quick demo runs), in quasi-static steps of ``STEP_MM`` of travel (whole cycles: at 82 mm/min 9
  cycles, at 12x one); the part's physics (``PartModel.step``) are the real-time cell's own;
* plus what the tracker loop leaves of the robot's deflection under the cutting force
  (:class:`LoopResidual`): in the real cell the KR500 model's joint compliance moves the tool
  ~0.3 mm under the cut's force and the tracker-fed PID takes it out again, all but a transient
  where the force changes (the plate's entry and exit).  At the programmed feed that transient
  moves the face mean by ~0.3 µm; at a quick run's 12x by a few µm, which this model carries
  (``rtctl bench fastmode`` measures FastCell against the real-time cell on drawn cells: its
  figures are in BENCHMARKS.md);
* plus the cell's cut-to-cut variability (sim/variability.py): the robot's residual, the tracker's
  noise, the spindle's growth, which the loop cannot see;
* the robot's pose-dependent kinematic error is left out: the loop removes it as it removes the
  deflection, and along a cut it changes far slower than the force does.

Between passes the real-time demo backs the tool off the wall and returns in front of the plate:
in air, so nothing of it is stepped here.  ``scan`` is the honest scan (sim/scan.py) of the cell.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rtctl.errors import InputError
from rtctl.path import ToolPath
from rtctl.sim.cut import tool_z_axis
from rtctl.sim.part import PartModel
from rtctl.sim.scan import ScanErrors, scan_points
from rtctl.sim.variability import CutVariability

FloatArray = NDArray[np.float64]
CYCLE_S = 0.004
STEP_MM = 0.05  # travel per quasi-static step (the height map's columns are 0.25 mm apart)
PLANING_FEED_MM_MIN = 41.0  # thesis §3.4: planing at half the cutting feed

BuildPart = Callable[..., PartModel]


class LoopResidual:
    """What the tracker loop leaves of a disturbance of the tool (mm, base frame, per axis alike).

    The daemon's loop as the real-time cell runs it: each cycle the PID (velocity form, ``kp`` per
    cycle, ``ki`` per s and cycle: rtctl/runtime/pid.py's defaults) acts on the tool position
    measured ``measure_delay_cycles`` ago; the robot applies the summed correction after
    ``dead_cycles`` and a first-order servo lag ``servo_tau_s`` (sim/world.py's ServoModel).  The
    tool's residual is the applied correction plus the disturbance.  Linear, so a step of ``n``
    cycles with the disturbance held is one matrix product (``A^n``, ``sum A^i B``).
    """

    def __init__(
        self,
        kp: float = 0.05,
        ki: float = 0.3,
        dead_cycles: int = 2,
        servo_tau_s: float = 0.012,
        measure_delay_cycles: int = 1,
    ) -> None:
        self.kp, self.ki = kp, ki
        self.dead, self.delay = dead_cycles, max(1, measure_delay_cycles)
        self.alpha = 1.0 - math.exp(-CYCLE_S / servo_tau_s)
        # State: [c, I, pipe_1..pipe_D, a, r_1..r_L] (r_1: last cycle's residual).
        self.n = 3 + self.dead + self.delay
        self.i_a = 2 + self.dead
        a = np.stack([self._f(np.eye(self.n)[j], 0.0) for j in range(self.n)], axis=1)
        b = self._f(np.zeros(self.n), 1.0)
        self._a1, self._b1 = a, b
        self._cache: dict[int, tuple[FloatArray, FloatArray]] = {}
        self.x = np.zeros((self.n, 3))

    def _f(self, x: FloatArray, d: float) -> FloatArray:
        """One cycle of the loop (the definition the matrices are read from)."""
        c, i = x[0], x[1]
        pipe = x[2 : 2 + self.dead]
        a = x[self.i_a]
        past = x[self.i_a + 1 :]
        e = -past[-1]  # setpoint - measured, measured `delay` cycles ago
        i = i + e * CYCLE_S
        c = c + self.kp * e + self.ki * i
        delayed = pipe[0] if self.dead else c
        pipe = np.concatenate([pipe[1:], [c]]) if self.dead else pipe
        a = a + self.alpha * (delayed - a)
        r = a + d
        past = np.concatenate([[r], past[:-1]])
        return np.concatenate([[c, i], pipe, [a], past])

    def _step_matrices(self, cycles: int) -> tuple[FloatArray, FloatArray]:
        if cycles not in self._cache:
            an = np.eye(self.n)
            bn = np.zeros(self.n)
            for _ in range(cycles):
                bn = self._a1 @ bn + self._b1
                an = self._a1 @ an
            self._cache[cycles] = (an, bn)
        return self._cache[cycles]

    def reset(self) -> None:
        self.x[:] = 0.0

    def step(self, disturbance_mm: FloatArray, cycles: int) -> FloatArray:
        """Advance ``cycles`` with the disturbance held; the tool's residual (3,) after them."""
        an, bn = self._step_matrices(cycles)
        self.x = an @ self.x + np.outer(bn, disturbance_mm)
        out: FloatArray = self.x[self.i_a] + disturbance_mm
        return out


class OpenLoopRobot:
    """The twin's robot with no tracker in the loop: where the tool really is when the robot is told
    a pose.  Its kinematic error (sim/robot_error.py, the real-time cell's model world) and its
    arm's deflection under the cut's force with the drawn stiffness, linear in the force (the
    model world's play under a torque, a few µm, is left out).  Also what a tracker reads of the
    robot standing on a pose, for a local calibration (the tracker's noise of the drawn cell)."""

    def __init__(self, truth: Any) -> None:
        from rtctl.sim.cells import arm  # type: ignore[import-not-found,unused-ignore]
        from rtctl.sim.robot_world import ModelWorld  # type: ignore[import-not-found,unused-ignore]

        self.world = ModelWorld(arm=arm(truth))
        self.tracker_sd_mm = float(truth["variability.tracker_noise_mm"])

    def at(self, poses_mm_deg: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(N, 3) the tool's error unloaded and (N, 3, 3) the arm's compliance (mm/N) at poses."""
        kin, comp = np.empty((len(poses_mm_deg), 3)), np.empty((len(poses_mm_deg), 3, 3))
        for i, pose in enumerate(poses_mm_deg):
            self.world.ptp(pose)
            self.world.load(np.zeros(3))
            kin[i] = self.world.true_tool_pose()[:3] - pose[:3]
            comp[i] = self.world.arm_compliance_mm_per_N()
        return kin, comp

    def tracker_mm(self, pose_mm_deg: FloatArray, rng: np.random.Generator) -> FloatArray:
        """The tool's position as the tracker reads it with the robot standing on the pose."""
        kin, _ = self.at(np.asarray(pose_mm_deg, float)[None, :])
        return np.asarray(pose_mm_deg[:3] + kin[0] + rng.normal(0.0, self.tracker_sd_mm, 3), float)


def robot_compliance_mm_n(
    joint_stiffness_nm_per_rad: tuple[float, ...] | None = None,
    pose_mm_deg: tuple[float, ...] = (1525.0, -11.7, 810.0, 0.0, 0.0, 180.0),
) -> FloatArray:
    """(3, 3) the arm's translational compliance at the thesis cut's pose: the KR500 model's
    kinematics with the drawn arm's joint stiffness (what the real-time cell's model world deflects
    the tool with, sim/robot_world.py); None: the model's own stiffness."""
    from rtctl.robot.model import (
        KR500_JOINT_STIFFNESS_NM_PER_RAD,
        THESIS_HOME_Q_DEG,
        THESIS_TOOL_POSE,
        RobotModel,
    )

    k = joint_stiffness_nm_per_rad or KR500_JOINT_STIFFNESS_NM_PER_RAD
    robot = RobotModel(tool_pose=THESIS_TOOL_POSE, joint_stiffness_Nm_per_rad=k)
    q = robot.inverse_kinematics(np.array(pose_mm_deg), THESIS_HOME_Q_DEG)
    return np.asarray(robot.cartesian_compliance_mm_per_N(q))


def _default_build() -> BuildPart:
    from rtctl.sim.cells import build_part  # type: ignore[import-not-found,unused-ignore]

    return build_part  # type: ignore[no-any-return,unused-ignore]


class FastCell:
    """One drawn cell's plate, cut without the real-time loop (module docstring)."""

    def __init__(
        self,
        truth: Any,
        thickness_mm: float,
        *,
        cache_dir: Any = None,
        seed: int = 0,
        feed_scale: float = 1.0,
        build_part: BuildPart | None = None,
        loop: bool = True,
        tracker_noise: bool = True,
    ) -> None:
        build = build_part or _default_build()
        self.truth = truth
        self.feed_scale = float(feed_scale)
        self.part: PartModel = build(
            truth, thickness_mm, cache_dir=cache_dir, time_scale=feed_scale, seed=seed
        )
        self.variability = CutVariability(truth, seed, plate_mm=thickness_mm, tracker_noise=tracker_noise)
        self.scan_errors = ScanErrors.of(truth)
        self.loop = LoopResidual() if loop else None
        if loop:
            from rtctl.sim.cells import arm  # type: ignore[import-not-found,unused-ignore]

            self._compliance = robot_compliance_mm_n(arm(truth).joint_stiffness_nm_per_rad)
        else:
            self._compliance = np.zeros((3, 3))
        self._snapshots: dict[str, FloatArray] = {}
        self.open_loop: OpenLoopRobot | None = None  # made for the first cut without the tracker
        self.last_cut: tuple[FloatArray, FloatArray] = (np.zeros((0, 6)), np.zeros((0, 3)))
        self.steps = 0  # quasi-static steps taken since the cell was made (tests bound it)

    # ----- the plate -----
    def reset(self) -> None:
        """A fresh raw plate."""
        self.part.reset()

    def snapshot(self, name: str) -> None:
        self._snapshots[name] = self.part.snapshot()

    def restore(self, name: str) -> None:
        if name not in self._snapshots:
            raise InputError(
                f"no snapshot {name!r}; have {sorted(self._snapshots)}", field="name", value=name
            )
        self.part.restore(self._snapshots[name])

    # ----- cutting -----
    def planing_pass(self, feed_mm_min: float = PLANING_FEED_MM_MIN) -> ToolPath:
        """The demo's planing pass: the thesis cut at 0 mm radial depth (the datum); returns the
        path it ran, as the user has it (``--planing-path``)."""
        from rtctl.examples import thesis_cut_path

        path = thesis_cut_path(0.0, feed_mm_min)
        self.run(path)
        return path

    def run(self, path: ToolPath, tracker: bool = True) -> None:
        """Cut along the path's commanded poses at its feed (x ``feed_scale``), from rest; with the
        tracker loop (``tracker``), or open loop: the robot's own error and the arm's whole
        deflection in the cut (:class:`OpenLoopRobot`)."""
        part = self.part
        poses = path.commanded_mm_deg
        seg = np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1)
        s_mm = np.concatenate([[0.0], np.cumsum(seg)])
        v_mm_s = path.feed_mm_min * self.feed_scale / 60.0
        cycles = max(1, round(STEP_MM / (v_mm_s * CYCLE_S)))
        n = int(s_mm[-1] / (v_mm_s * CYCLE_S * cycles)) + 1
        at = np.minimum(np.arange(n + 1) * v_mm_s * CYCLE_S * cycles, s_mm[-1])
        pose = np.stack([np.interp(at, s_mm, poses[:, j]) for j in range(6)], axis=1)
        self.variability.start_cut()
        if self.loop is not None:
            self.loop.reset()
        part.restore(part.snapshot())  # the wall at rest, as after the demo's back-off
        force_tool = np.zeros(3)
        dt_s = CYCLE_S * cycles
        if not tracker:
            kin_pts, comp_pts = self._open_loop().at(poses)  # at the path's points; smooth between
            kin = np.stack([np.interp(at, s_mm, kin_pts[:, j]) for j in range(3)], axis=1)
            comp = np.stack([np.interp(at, s_mm, comp_pts[:, j // 3, j % 3]) for j in range(9)], axis=1)
        forces = np.empty((len(pose), 3))
        for k, p in enumerate(pose):
            tip = p[:3].copy()
            if not tracker:
                tip += kin[k] + comp[k].reshape(3, 3) @ force_tool
            elif self.loop is not None:
                tip += self.loop.step(self._compliance @ force_tool, cycles)
            tip += self.variability.tool_offset_mm(float(p[0]))
            part._v_mm_s = v_mm_s  # the feed is given; the part's filter is for real cycles
            part._last_tip = None
            res = part.step(tip, -tool_z_axis(p), dt_s)
            force_tool = -res.force_part_n
            forces[k] = force_tool
            self.steps += 1
        self.last_cut = (pose, forces)

    def _open_loop(self) -> OpenLoopRobot:
        """The twin's robot without the tracker, made on first use (the model world: ~1 s)."""
        if self.open_loop is None:
            self.open_loop = OpenLoopRobot(self.truth)
        return self.open_loop

    def arm_deflection_seen_mm(self, x_mm: tuple[float, float], rng: np.random.Generator) -> FloatArray:
        """What the tracker loop took out of the arm's deflection over ``x_mm`` of the last cut: the
        mean force there on the arm's true compliance, with the tracker's noise over those cycles
        (what rtctl/demo/tracker_free.py reads from a recording in the real-time cell)."""
        pose, forces = self.last_cut
        inside = (pose[:, 0] > x_mm[0]) & (pose[:, 0] < x_mm[1])
        robot = self._open_loop()
        _kin, comp = robot.at(pose[inside][len(pose[inside]) // 2][None, :])
        n = max(1, int(inside.sum()))
        noise = rng.normal(0.0, robot.tracker_sd_mm / math.sqrt(n), 3)
        return np.asarray(comp[0] @ forces[inside].mean(axis=0) + noise, float)

    # ----- measuring -----
    def scan(self, name: str | None = None, *, surface: str = "current") -> FloatArray:
        """(N, 3) the honest scan of the face (or of a snapshot), seeded by ``name`` as the
        demo seeds the control port's scans (the same name, the same scanner draw)."""
        face = self.part.snapshot() if surface == "current" else self._snapshots[surface]
        seed = zlib.crc32((name or "scan").encode()) % 10_000
        return scan_points(self.part, face, self.scan_errors, np.random.default_rng(seed))
