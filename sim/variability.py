"""Cut-to-cut variability of the twin: the same path cut twice does not leave the same face.

Three causes, each a tool offset (base frame, mm) that the part sees and the tracker does not
correct, added to the tool position the part is cut with (sim/fastcell.py; the real-time cell's
hook in sim/cut.py uses the same object):

* **The robot's residual under the tracker loop** (``variability.robot_repeatability_mm``, 1 σ at
  any point of the path): a smooth random function of the path position, redrawn every cut, a
  constant plus waves of 10-80 mm (the loop holds the mean pose; what it leaves varies along the
  path with the cut's force and the arm's pose).  Mostly along the face normal (Y, where the
  cutting force and hence the loop's work are largest); along X and Z a third of it.
* **The tracker's noise fed back by the loop** (``variability.tracker_noise_mm``, 1 σ of one
  sample): the PID follows the noise through its bandwidth, a first-order loop of
  ``LOOP_TAU_S`` sampled every 4 ms passes ``sqrt((1 - a) / (1 + a))`` of it (``a = exp(-dt/τ)``),
  uncorrelated beyond the tool's travel in one loop time constant.  Along all three axes.
  Leave it out (``tracker_noise=False``) where a simulated tracker's own noise is already in the
  loop (the real-time cell).
* **The spindle's thermal growth** (``variability.spindle_growth_mm_per_cut`` towards
  ``variability.spindle_growth_max_mm``): after ``n`` cuts the tool sits
  ``g_max (1 - exp(-n g_1 / g_max))`` off (first-order warm-up, slope ``g_1`` per cut at the start),
  constant through a cut.  The tracker's probe is on the spindle housing, so it cannot see the
  tool move.  Only the radial part (the housing's radial drift with the tool's own expansion)
  changes the face; the axial part moves the cut's floor alone and is not modelled.  Its sign
  along Y (towards or away from the wall) is the cell's, drawn once from the cell's seed.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from rtctl.errors import InputError

FloatArray = NDArray[np.float64]

WAVELENGTHS_MM = (10.0, 20.0, 40.0, 80.0)  # the residual's waves, plus a constant term
SHARE_XZ = 1.0 / 3.0  # of the residual's amplitude along X and Z (Y: 1)
# The tracker loop's time constant (the daemon's PID, Kp 0.05 per 4 ms cycle: ~80 ms).
LOOP_TAU_S = 0.08
CYCLE_S = 0.004


class Truth(Protocol):
    """What this module reads of a drawn cell (rtctl.sim.cells.CellTruth)."""

    seed: int

    def __getitem__(self, key: str) -> float: ...


def tracker_share(tau_s: float = LOOP_TAU_S, dt_s: float = CYCLE_S) -> float:
    """The share of white per-cycle tracker noise a first-order loop of time constant ``tau_s``
    passes on to the tool (its output's σ over the input's).

    >>> round(tracker_share(), 3)
    0.158
    """
    a = math.exp(-dt_s / tau_s)
    return math.sqrt((1.0 - a) / (1.0 + a))


def thermal_growth_mm(n_cuts: int, per_cut_mm: float, max_mm: float) -> float:
    """The spindle's growth after ``n_cuts`` cuts: first-order approach to ``max_mm``.

    >>> round(thermal_growth_mm(1, 0.004, 0.02), 5), round(thermal_growth_mm(100, 0.004, 0.02), 5)
    (0.00363, 0.02)
    """
    if max_mm <= 0.0 or per_cut_mm <= 0.0:
        return 0.0
    return max_mm * (1.0 - math.exp(-n_cuts * per_cut_mm / max_mm))


class CutVariability:
    """The tool offsets of one cell's cuts: call :meth:`start_cut` before each cut (its first
    included), then :meth:`tool_offset_mm` at the tool's x along the cut."""

    def __init__(
        self,
        truth: Truth,
        seed: int = 0,
        *,
        plate_mm: float = 0.0,
        feed_mm_min: float = 82.0,
        x_range_mm: tuple[float, float] = (1400.0, 1650.0),
        tracker_noise: bool = True,
    ) -> None:
        self.repeatability_mm = float(truth["variability.robot_repeatability_mm"])
        self.tracker_mm = (
            float(truth["variability.tracker_noise_mm"]) * tracker_share() if tracker_noise else 0.0
        )
        self.growth_per_cut_mm = float(truth["variability.spindle_growth_mm_per_cut"])
        self.growth_max_mm = float(truth["variability.spindle_growth_max_mm"])
        for name in ("repeatability_mm", "tracker_mm", "growth_per_cut_mm", "growth_max_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise InputError("cut variability: must be finite and >= 0", field=name, value=v)
        # Each plate its own stream (``plate_mm``, its nominal thickness): cut k of one plate is not
        # cut k of the next, as on a real cell.
        self._rng = np.random.default_rng(
            [int(getattr(truth, "seed", 0)), int(seed), 28, round(1000 * float(plate_mm))]
        )
        self._growth_sign = float(self._rng.choice([-1.0, 1.0]))
        # The tracker term is uncorrelated beyond the tool's travel in one loop time constant
        # (0.11 mm at 82 mm/min); a node every max(that, 0.25 mm: the height map's pitch) is as fine
        # as the face can show.
        step = max(feed_mm_min / 60.0 * LOOP_TAU_S, 0.25)
        self._x_nodes = np.arange(x_range_mm[0], x_range_mm[1] + step, step)
        self.cuts = 0
        self._c = np.zeros(3)
        self._a = np.zeros((len(WAVELENGTHS_MM), 3))
        self._b = np.zeros((len(WAVELENGTHS_MM), 3))
        self._noise = np.zeros((self._x_nodes.size, 3))
        self._thermal = np.zeros(3)

    def start_cut(self) -> None:
        """A new cut: the loop's residual and the noise redrawn, the spindle grown by the cuts
        before this one."""
        r = self._rng
        k = len(WAVELENGTHS_MM) + 1  # terms sharing the variance: waves and the constant
        amp = self.repeatability_mm / math.sqrt(k) * np.array([SHARE_XZ, 1.0, SHARE_XZ])
        # a cos + b sin with a, b ~ N(0, 1): each wave has variance amp² at every x, as the constant.
        self._c = r.normal(0.0, 1.0, 3) * amp
        self._a = r.normal(0.0, 1.0, (len(WAVELENGTHS_MM), 3)) * amp
        self._b = r.normal(0.0, 1.0, (len(WAVELENGTHS_MM), 3)) * amp
        if self.tracker_mm:
            self._noise = r.normal(0.0, self.tracker_mm, (self._x_nodes.size, 3))
        g = thermal_growth_mm(self.cuts, self.growth_per_cut_mm, self.growth_max_mm)
        self._thermal = np.array([0.0, self._growth_sign * g, 0.0])
        self.cuts += 1

    @property
    def thermal_mm(self) -> FloatArray:
        """The spindle's offset through the current cut."""
        return self._thermal.copy()

    def tool_offset_mm(self, x_mm: float) -> FloatArray:
        """(3,) the tool's offset from where the tracker loop holds it, at path position ``x_mm``."""
        w = 2.0 * np.pi * x_mm / np.asarray(WAVELENGTHS_MM)
        out = self._c + np.cos(w) @ self._a + np.sin(w) @ self._b + self._thermal
        if self.tracker_mm:  # piecewise constant: each node's draw holds over its stretch
            xs = self._x_nodes
            i = int(min(max(round((x_mm - xs[0]) / (xs[1] - xs[0])), 0), xs.size - 1))
            out = out + self._noise[i]
        return np.asarray(out)
