"""The virtual part: a thin wall that bends away from the cutter, and the surface the cut leaves.

Frames: everything here is in the robot base frame of the thesis cell (rtctl.examples): the plate
spans ``plate_x_mm``, its machined face is near y = 0 with the material at y > 0, its top at
``top_z_mm``; part-frame heights (those of the FE grid) are ``z_base - vise_z_mm``.

Physics of one cycle (:meth:`PartModel.step`), all precomputed tables, no FE in the cycle:

* The cutter's edge at height z is the true tool axis there plus the tool radius (+Y).
* The wall deflects by ``delta`` (+Y, away from the tool) at the FE grid's heights, so the actual
  radial depth is ``a = edge - delta - face_ahead``; the cutting force at each height is the mean
  force of the twin's own power law (sim/forcelaw.py: Kienzle per tooth, runout, the true diameter)
  at that depth and feed per tooth, per mm of height, from a table bilinear in depth and log feed;
  the deflection is the influence matrix (the FE wall's, mapped onto the true plate, interpolated
  along the feed, plus the end mill's bending, the vise and the holder + spindle of sim/fixture.py)
  times those forces, plus the vise's seating.  ``delta = G F(n - delta)`` is solved by Newton's
  method warm-started from the last cycle: the cut advances ~6 µm per cycle, so one step usually
  holds it at equilibrium, and at most three are taken.
* Where the tool axis passes a column of the height map, the face there becomes
  ``max(old, edge - delta)``: what the cutter removed from the *deflected* wall, seen after the wall
  springs back (the map is in the unloaded part's frame).  Thin walls come out thick at the top.

The surface generation point and the force centre are taken at the tool axis (thesis §4.3); the
mean force over a revolution stands in for the instantaneous one (the thesis's cut has a flute
entering before the previous one leaves: the ripple is ~5 %).
"""

from __future__ import annotations

import functools
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from rtctl.sim.fixture import Fixture, Holder, WallTorsion
from rtctl.sim.forcelaw import Cutter, KienzleLaw, MeanForceTable

FloatArray = NDArray[np.float64]


class WallGrid(Protocol):
    """What the part reads of a compliance grid (the twin's own, rtctl.sim.twin_grid.TwinGrid):
    ``influence_mm_n[i, k, j]`` = deflection (mm, +y) at ``z_mm[k]`` per N at ``z_mm[j]``, tool at
    ``x_mm[i]`` (part frame: x from the entry edge, z from the jaws)."""

    x_mm: FloatArray
    z_mm: FloatArray
    influence_mm_n: FloatArray


def tool_influence_mm_n(z_above_tip_mm: FloatArray, stickout_mm: float, ei_nmm2: float) -> FloatArray:
    """(k, j) bending of the end mill, a cantilever from the holder, at height k per N at height j.

    Heights are measured up from the tool tip; the holder clamps the tool ``stickout_mm`` above the
    tip.  With ``a`` = distance of the load from the holder and ``b`` that of the point read, the
    Euler-Bernoulli cantilever gives ``b² (3a - b) / (6 EI)`` for ``b <= a`` (and symmetric).

    >>> g = tool_influence_mm_n(np.array([0.0]), 50.0, 1.0)
    >>> round(float(g[0, 0]), 3) == round(50.0**3 / 3, 3)  # a tip load: L³ / 3EI
    True
    """
    d = stickout_mm - np.asarray(z_above_tip_mm, float)  # from the holder
    a, b = np.meshgrid(d, d, indexing="xy")  # a: the load's (column j), b: the point's (row k)
    near, far = np.minimum(a, b), np.maximum(a, b)
    return near**2 * (3.0 * far - near) / (6.0 * ei_nmm2)


# Equilibrium solve per cycle: Newton steps until the residual is below the tolerance, at most this
# many (each is one 15x15 solve (the twin grid's heights), ~10 µs).
NEWTON_TOL_MM = 1e-7  # a step is taken above this, as when one step was the rule
NEWTON_STEPS_MAX = 3


# The plate as programmed (thesis §3.4: 45 mm free above the jaws, top at z = 845 mm here): the twin's
# FE grids are built for it, and a drawn free-height error maps onto them (PartModel).
NOMINAL_HEIGHT_MM = 45.0
NOMINAL_TOP_Z_MM = 845.0


@dataclass(frozen=True)
class PartSpec:
    """The plate in the cell, and how the tool meets it: the truth, which the planner never reads.

    ``thickness_mm`` is the nominal plate (the FE grid's); the plate is ``thickness_error_mm``
    thicker.  ``top_z_mm`` and ``height_mm`` are where the plate really sits, ``free_height_error_mm``
    higher in the jaws than programmed (the jaws stay at ``vise_z_mm``).
    ``rtctl.sim.cells.build_part`` fills all of it from a drawn cell."""

    thickness_mm: float = 4.0
    plate_x_mm: tuple[float, float] = (1500.0, 1550.0)
    face_y_mm: float = 0.0  # the planed face (datum); the raw stock stands proud of it
    top_z_mm: float = NOMINAL_TOP_Z_MM
    height_mm: float = NOMINAL_HEIGHT_MM  # free height above the vise jaws
    thickness_error_mm: float = 0.0
    free_height_error_mm: float = 0.0  # height_mm - the grid's (nominal) free height
    stock_mm: float = 0.3  # raw stock proud of the datum, removed by the planing pass
    waviness_mm: float = 0.05  # amplitude of the raw (sawn) face's unevenness
    tool: Cutter = field(default_factory=Cutter)
    # The twin's own force law (sim/forcelaw.py); None: the centre of sim/cells.toml's ranges.
    law: KienzleLaw | None = None
    spindle_rpm: float = 1000.0
    # Quick runs move the tool K times faster; the spindle is taken K times faster too, so the
    # chip (feed per tooth), hence the force, is the programmed one ("time-lapse").
    time_scale: float = 1.0
    # The vise and the holder + spindle (sim/fixture.py); None: rigid.
    fixture: Fixture | None = None
    holder: Holder | None = None
    # The end mill bends away from the wall under the cutting force, which takes depth off the cut
    # as the wall's deflection does; the tracker's probe sits on the spindle, so neither it nor the
    # PID sees this.  The thesis's tool is a TiN-coated HSS end mill (§3.4, McMaster 8919A56), so
    # HSS's E; the fluted part bends like a solid of ~0.8 D; the stick-out from the holder is not
    # given: 60 mm (the 35 mm cut, the flutes' 2 in length, a little shank).  None: a rigid tool.
    tool_youngs_mpa: float | None = 2.1e5
    tool_bending_diameter_ratio: float = 0.8
    tool_stickout_mm: float = 60.0
    pitch_x_mm: float = 0.25  # height map columns
    pitch_z_mm: float = 0.5  # height map rows
    seed: int = 0

    @property
    def vise_z_mm(self) -> float:
        return self.top_z_mm - self.height_mm

    @property
    def true_thickness_mm(self) -> float:
        return self.thickness_mm + self.thickness_error_mm


@dataclass
class StepResult:
    force_part_n: FloatArray  # (3,) total on the part, base frame
    deflection_mm: FloatArray  # (k,) at the grid heights
    depth_mm: FloatArray  # (k,) actual radial depth at the grid heights


@functools.lru_cache(maxsize=16)
def _force_table(law: KienzleLaw, tool: Cutter) -> MeanForceTable:
    """One table per (law, tool): a cell's plates and cuts share it (0.4 s to build)."""
    return MeanForceTable.build(law, tool)


class PartModel:
    """Height map of the face, the wall's equilibrium deflection, the cutting force."""

    def __init__(self, spec: PartSpec, grid: WallGrid, forces: MeanForceTable | None = None) -> None:
        self.spec = spec
        self.grid = grid
        # The grid is the nominal plate's; the true plate is mapped onto it.  Thickness: bending
        # compliance as (t_nom / t)³, which neglects that the 6.35 mm base and the 1 mm layer being cut
        # do not scale with the error (a 0.02 mm error on 3 mm: 2 % of compliance, the neglect a
        # fraction of that).  Free height: the cut's heights stretched from the cut bottom (the tool
        # tip stays 10 mm above the jaws) to the true top and the compliance scaled as (H / H_nom)³, a
        # cantilever's; it neglects that the unloaded base does not stretch.
        h_nom = spec.height_mm - spec.free_height_error_mm
        zc = float(grid.z_mm[0])
        stretch = (spec.height_mm - zc) / (h_nom - zc)
        self.z_part_mm = zc + (np.asarray(grid.z_mm, float) - zc) * stretch
        scale = (spec.thickness_mm / spec.true_thickness_mm) ** 3 * (spec.height_mm / h_nom) ** 3
        self.influence_mm_n = grid.influence_mm_n * scale
        s_tip = self.z_part_mm - self.z_part_mm[0]  # the tip sits at the cut bottom
        if spec.tool_youngs_mpa:
            # The tool's bending adds to the wall's at every tool position (both move the edge
            # away from the face).
            d_mm = spec.tool_bending_diameter_ratio * spec.tool.diameter_mm
            ei_nmm2 = spec.tool_youngs_mpa * np.pi * d_mm**4 / 64.0
            self.tool_influence_mm_n = tool_influence_mm_n(s_tip, spec.tool_stickout_mm, ei_nmm2)
            self.influence_mm_n += self.tool_influence_mm_n[None, :, :]
        # The vise and the holder + spindle: linear parts into every position's influence, the
        # vise's seating in the Newton solve (sim/fixture.py).
        # The vise's twist is resisted by the wall's torsion: a wall half-way through the cut, t - 0.5.
        nx = np.asarray(grid.x_mm).size
        self.cell_influence_mm_n = np.zeros((nx, s_tip.size, s_tip.size))
        if spec.fixture is not None:
            wall = WallTorsion(spec.true_thickness_mm - 0.5, height_mm=spec.height_mm)
            for i, x in enumerate(np.asarray(grid.x_mm, float)):
                self.cell_influence_mm_n[i] += spec.fixture.influence_mm_n(self.z_part_mm, float(x), wall)
        if spec.holder is not None:
            self.cell_influence_mm_n += spec.holder.influence_mm_n(s_tip)[None, :, :]
        self.influence_mm_n += self.cell_influence_mm_n
        seat = spec.fixture is not None and spec.fixture.seating_rad > 0.0
        self._seat_lever_mm = spec.fixture.lever_mm(self.z_part_mm) if seat and spec.fixture else None
        self._seat_uu = (
            None if self._seat_lever_mm is None else np.outer(self._seat_lever_mm, self._seat_lever_mm)
        )
        self.radius_mm = spec.tool.cutting_radius_mm
        x0, x1 = spec.plate_x_mm
        self.cols_x_mm = np.arange(x0, x1 + 1e-9, spec.pitch_x_mm)
        self.rows_z_mm = np.arange(spec.vise_z_mm, spec.top_z_mm + 1e-9, spec.pitch_z_mm)
        self.grid_z_base_mm = spec.vise_z_mm + self.z_part_mm
        if forces is None:
            law = spec.law
            if law is None:
                from rtctl.sim.cells import centre_law  # the ranges' centre (sim/cells.toml)

                law = centre_law()
            forces = _force_table(law, spec.tool)
        self.forces = forces
        # Tributary height of each grid point (trapezoid weights): the force per mm times this is
        # the load lumped at that point.
        z = self.grid_z_base_mm
        mid = np.concatenate([[z[0]], 0.5 * (z[1:] + z[:-1]), [z[-1]]])
        self.tributary_mm = np.diff(mid)
        self.lock = threading.Lock()
        self._eye = np.eye(z.size)
        self.delta_mm = np.zeros(z.size)
        self.force_part_n = np.zeros(3)
        self._v_mm_s = 0.0
        self._last_tip: FloatArray | None = None
        self._last_col: int | None = None
        self.step_ns: deque[int] = deque(maxlen=50_000)
        self.max_force_n = 0.0
        self.max_deflection_mm = 0.0
        self.residual_mm = 0.0
        self.max_residual_mm = 0.0
        self._settled_cycles = 0
        self.truth: Any = None  # the drawn cell (rtctl.sim.cells.CellTruth) when built from one
        self.reset()

    # ----- state -----
    def reset(self) -> None:
        """A fresh plate: the raw face stands ``stock_mm`` proud of the datum, gently uneven (each
        nominal thickness its own plate, its own sawn face)."""
        s = self.spec
        rng = np.random.default_rng([s.seed, round(1000 * s.thickness_mm)])  # each plate its own
        xx, zz = np.meshgrid(self.cols_x_mm, self.rows_z_mm, indexing="ij")
        wav = np.zeros_like(xx)
        for _ in range(3):  # a few long waves: a sawn, unplaned face
            kx, kz, ph = rng.uniform(0.02, 0.15), rng.uniform(0.02, 0.15), rng.uniform(0, 2 * np.pi)
            wav += np.sin(kx * xx + kz * zz + ph)
        with self.lock:
            self.face_y_mm = s.face_y_mm - s.stock_mm + s.waviness_mm / 3 * wav
            self.delta_mm = np.zeros(self.grid_z_base_mm.size)
            self._last_col = None

    def snapshot(self) -> FloatArray:
        with self.lock:
            return self.face_y_mm.copy()

    def restore(self, face_y_mm: FloatArray) -> None:
        with self.lock:
            self.face_y_mm = face_y_mm.copy()
            self.delta_mm[:] = 0.0
            self._last_col = None

    # ----- the cycle -----
    def _influence(self, x_part_mm: float) -> FloatArray:
        gx = self.grid.x_mm
        x = min(max(x_part_mm, float(gx[0])), float(gx[-1]))
        i = min(int(np.searchsorted(gx, x, side="right")) - 1, gx.size - 2)
        t = (x - gx[i]) / (gx[i + 1] - gx[i])
        g = self.influence_mm_n
        return np.asarray((1 - t) * g[i] + t * g[i + 1])

    def step(self, tip_mm: FloatArray, axis_up: FloatArray, dt_s: float) -> StepResult:
        """One cycle with the true tool tip (base frame) and the unit tool axis (tip → spindle)."""
        t0 = time.perf_counter_ns()
        with self.lock:
            res = self._step(tip_mm, axis_up, dt_s)
        self.step_ns.append(time.perf_counter_ns() - t0)
        return res

    def _step(self, tip: FloatArray, axis_up: FloatArray, dt_s: float) -> StepResult:
        s = self.spec
        if self._last_tip is not None:
            v = float(np.hypot(*(tip[:2] - self._last_tip[:2]))) / dt_s
            self._v_mm_s += (1.0 - np.exp(-dt_s / 0.02)) * (v - self._v_mm_s)  # τ 20 ms: servo-smooth
        self._last_tip = tip.copy()
        z = self.grid_z_base_mm
        slope_y = axis_up[1] / axis_up[2] if abs(axis_up[2]) > 1e-9 else 0.0
        edge = tip[1] + (z - tip[2]) * slope_y + self.radius_mm
        above_tip = z >= tip[2] - 1e-6
        x0, x1 = s.plate_x_mm
        xc = float(tip[0])
        # The contact arc lies ahead of the axis (climb, feed +X): from the axis to where the
        # cutter circle meets the uncut face, sqrt(2 R a) ahead for a small depth a.  The face
        # is read in the middle of that arc, where the material has not been cut yet.
        col_mid = int(np.clip(round((xc + 2.5 - x0) / s.pitch_x_mm), 0, self.cols_x_mm.size - 1))
        nominal = np.where(above_tip, edge - np.interp(z, self.rows_z_mm, self.face_y_mm[col_mid]), 0.0)
        ahead = float(np.sqrt(2.0 * self.radius_mm * max(float(nominal.max()), 0.05)))
        share = max(0.0, min(xc + ahead, x1) - max(xc, x0)) / ahead
        delta = self.delta_mm
        zero = np.zeros(z.size)
        if share <= 0.0 or not np.any(nominal > 0):
            self._settled_cycles = 0
            self.delta_mm = zero
            self.force_part_n = np.zeros(3)
            self._generate(xc, tip, slope_y, zero)
            return StepResult(self.force_part_n, zero, zero)
        c_tooth = self._v_mm_s / (s.spindle_rpm * s.time_scale / 60.0 * s.tool.flutes)
        g = self._influence(xc - x0)
        w = share * self.tributary_mm * above_tip
        # Newton's method warm-started from the last cycle's deflection: the cut moves ~6 µm a
        # cycle, so the start is already close and one step (quadratic convergence) is the rule.
        # A fast change of depth (a held tool backed off the wall in -Y) may take a second or
        # third; the residual left is tracked (``max_residual_mm``) so a test can hold it to account.
        # The vise's seating adds u_k theta_s(M), M = u . F the moment about its clamp line: its
        # tangent is a rank-one term in the Jacobian.
        u = self._seat_lever_mm
        depth = np.maximum(nominal - delta, 0.0)
        f, dfy = self.forces.per_mm(depth, c_tooth)
        r, gt = self._residual(delta, g, w * f[1], u)
        for _ in range(NEWTON_STEPS_MAX):
            if float(np.abs(r).max()) <= NEWTON_TOL_MM:
                break
            delta = np.maximum(delta - np.linalg.solve(self._eye + gt * (w * dfy), r), 0.0)
            depth = np.maximum(nominal - delta, 0.0)
            f, dfy = self.forces.per_mm(depth, c_tooth)
            r, gt = self._residual(delta, g, w * f[1], u)
        self.residual_mm = float(np.abs(r).max())
        if self._settled_cycles > 25:  # the first cycles of contact converge from zero
            self.max_residual_mm = max(self.max_residual_mm, self.residual_mm)
        self._settled_cycles += 1
        self.delta_mm = delta
        self.force_part_n = (f * w).sum(axis=1)
        self.max_force_n = max(self.max_force_n, float(self.force_part_n[1]))
        self.max_deflection_mm = max(self.max_deflection_mm, float(delta.max()))
        self._generate(xc, tip, slope_y, delta)
        return StepResult(self.force_part_n, delta, depth)

    def _residual(
        self, delta: FloatArray, g: FloatArray, load_n: FloatArray, lever: FloatArray | None
    ) -> tuple[FloatArray, FloatArray]:
        """Equilibrium residual and the influence's tangent (with the vise's seating, if any)."""
        r = delta - g @ load_n
        if lever is None or self.spec.fixture is None or self._seat_uu is None:
            return r, g
        theta, dtheta = self.spec.fixture.seating(float(lever @ load_n))
        return r - lever * theta, g + dtheta * self._seat_uu

    def _generate(self, xc: float, tip: FloatArray, slope_y: float, delta: FloatArray) -> None:
        """Cut the columns the tool axis passed since the last cycle."""
        s = self.spec
        col = int(np.floor((xc - s.plate_x_mm[0]) / s.pitch_x_mm))
        last = self._last_col
        self._last_col = col
        if last is None or col == last:
            return
        lo, hi = (last + 1, col) if col > last else (col + 1, last)
        lo, hi = max(lo, 0), min(hi, self.cols_x_mm.size - 1)
        if lo > hi:
            return
        rows = self.rows_z_mm
        cut = rows >= tip[2]
        edge = tip[1] + (rows - tip[2]) * slope_y + self.radius_mm
        left = np.where(cut, edge - np.interp(rows, self.grid_z_base_mm, delta), -np.inf)
        np.maximum(self.face_y_mm[lo : hi + 1], left[None, :], out=self.face_y_mm[lo : hi + 1])

    def mean_depth_mm(self, z_from_mm: float, inset_mm: float = 2.0) -> float:
        """Mean depth cut below the datum over the face above ``z_from_mm`` (the cut), ``inset_mm``
        in from its edges: what a mean plane of a scan measures, without the scanner's noise."""
        xs, zs = self.cols_x_mm, self.rows_z_mm
        x0, x1 = self.spec.plate_x_mm
        cols = (xs >= x0 + inset_mm) & (xs <= x1 - inset_mm)
        rows = (zs >= z_from_mm + inset_mm) & (zs <= self.spec.top_z_mm - inset_mm)
        with self.lock:
            return float(self.face_y_mm[cols][:, rows].mean() - self.spec.face_y_mm)

    def timing_us(self) -> dict[str, float]:
        ns = np.array(self.step_ns, float) if self.step_ns else np.array([np.nan])
        return {
            "p50": float(np.percentile(ns, 50)) / 1e3,
            "p99": float(np.percentile(ns, 99)) / 1e3,
            "max": float(np.max(ns)) / 1e3,
            "n": len(self.step_ns),
        }


def straight_pass(
    part: PartModel,
    y_axis_mm: float,
    *,
    tip_z_mm: float,
    feed_mm_min: float,
    x_mm: tuple[float, float] = (1480.0, 1570.0),
    tilt_deg: float = 0.0,
    step_cycles: int = 1,
    dt_s: float = 0.004,
) -> None:
    """One pass along +X at a given feed with no robot in the loop (tests, the fast mode's checks).

    ``tilt_deg`` leans the spindle toward +Y (into the wall: more depth higher up).  With
    ``step_cycles`` > 1 the tool moves that many cycles' feed per step: the wall's physics is the
    same (it is quasi-static), the pass is faster to compute.
    """
    v_mm_s = feed_mm_min / 60.0
    th = np.radians(tilt_deg)
    axis_up = np.array([0.0, np.sin(th), np.cos(th)])
    for x in np.arange(x_mm[0], x_mm[1], v_mm_s * dt_s * step_cycles):
        part._v_mm_s = v_mm_s  # the feed is given; the velocity filter is for real robot cycles
        part._last_tip = None
        part.step(np.array([x, y_axis_mm, tip_z_mm]), axis_up, dt_s)
