"""The planner's cutting force on the tool along a path: what the arm deflects under when no tracker
corrects it (issue 31: a cut without the tracker, ``LocalModel.compensate`` with the arm's
deflection).

The force is the force model's mean over a revolution (:func:`force_at_engagement`, the cell's
own coefficients) at the cut's engagement; the arm's lowest modes are far slower than a tooth
period, so it is the mean it bends under.  A predictive plan aims the actual depth at the desired
one, so the engagement is the desired depth's.  Along the path the force rises from nothing as the
cutter's contact arc enters the plate and falls as it leaves: linearly over the arc's length along
the feed, ``2 sqrt(d (2r - d))``, centred on the plate's ends.

The geometry is the thesis cut's, which the planner assumes throughout (rtctl.examples): the feed
along +X of the base, the wall's material on +Y, the spindle up (+Z); there the cut frame of the
force model (X feed, Y into the material, Z toward the spindle) is the base frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rtctl.compensation.forces import force_at_engagement
from rtctl.compensation.materials import CuttingCoefficients
from rtctl.compensation.tooling import CutConditions, EndMill
from rtctl.errors import InputError

FloatArray = NDArray[np.float64]


def contact_half_arc_mm(radial_depth_mm: float, radius_mm: float) -> float:
    """Half the length, along the feed, of the cutter's contact arc at a radial depth."""
    return math.sqrt(radial_depth_mm * (2.0 * radius_mm - radial_depth_mm))


def full_engagement_x_mm(
    plate_x_mm: tuple[float, float], radial_depth_mm: float, radius_mm: float, margin_mm: float = 5.0
) -> tuple[float, float]:
    """Where along the feed the whole contact arc is in the plate, ``margin_mm`` inside its ends."""
    half = contact_half_arc_mm(radial_depth_mm, radius_mm)
    return plate_x_mm[0] + half + margin_mm, plate_x_mm[1] - half - margin_mm


def full_engagement_force_n(
    tool: EndMill, cut: CutConditions, coefficients: CuttingCoefficients
) -> FloatArray:
    """(3,) the mean force on the tool (N, base frame) with the whole contact arc in the plate."""
    s = force_at_engagement(
        cut.radial_depth_mm,
        cut.axial_depth_mm,
        cut.feed_mm_min,
        cut.spindle_rpm,
        tool=tool,
        material=coefficients,
        mode=cut.mode,
    )
    return -np.array([s.mean_fx_n, s.mean_fy_n, s.mean_fz_n])  # the part's reaction


def tool_force_n(
    points_mm: ArrayLike,
    plate_x_mm: tuple[float, float],
    tool: EndMill,
    cut: CutConditions,
    coefficients: CuttingCoefficients,
) -> FloatArray:
    """(N, 3) the mean cutting force on the tool (N, base frame) at each path point (N, >= 3 mm)."""
    p = np.asarray(points_mm, float)
    x = p[:, 0]
    if p.shape[0] < 1 or np.any(np.diff(x) < 0.0):
        raise InputError(
            "the cut's force is modelled for a pass along +X of the base (the thesis cut); "
            "this path does not run that way",
            field="points",
        )
    on_tool = full_engagement_force_n(tool, cut, coefficients)
    half_arc_mm = contact_half_arc_mm(cut.radial_depth_mm, tool.radius_mm)
    x0, x1 = plate_x_mm
    entered = np.clip((x - (x0 - half_arc_mm)) / (2.0 * half_arc_mm), 0.0, 1.0)
    left = np.clip(((x1 + half_arc_mm) - x) / (2.0 * half_arc_mm), 0.0, 1.0)
    return np.asarray(np.minimum(entered, left)[:, None] * on_tool, float)
