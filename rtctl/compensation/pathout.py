"""Turn a plan into the compensated tool path the daemon loads (:mod:`rtctl.path`).

Geometry of the thesis cut in the robot base frame: feed +X, tool axis -Z (tip down), the machined
face's outward normal -Y, so a larger radial depth is a **+Y** offset.

Tilt sign: the wall deflects more higher up, so the surface is left thicker at the top and the tool
must reach deeper there.  KUKA's C is the rotation about X; rotating the tool about the TCP (its tip,
at the bottom of the cut) by ``C = -theta`` moves a point ``h`` above the tip by ``+h sin(theta)`` in
Y, i.e. deeper at the top.  So a compensating tilt ``theta`` (deg, positive = more depth higher up) is
written as an offset of **-theta on C**.

Spatially varying offsets go into ``point_offsets_mm_deg``; the plate's entry edge is at base X
``plate_start_x_mm`` (default: the first point's X).  A path with fewer points than needed to carry
the offsets (one per half grid pitch across the plate) is resampled along its length first; poses
are interpolated linearly, which is exact for the straight pass the planner is built for.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rtctl import __version__
from rtctl.path import ToolPath

FloatArray = NDArray[np.float64]
Y, C = 1, 5


def resample(points_mm_deg: FloatArray, max_step_mm: float) -> FloatArray:
    """Insert points so no segment is longer than ``max_step_mm`` (linear in all six values)."""
    p = np.asarray(points_mm_deg, float)
    seg = np.linalg.norm(np.diff(p[:, :3], axis=0), axis=1)
    out = [p[:1]]
    for i, length in enumerate(seg):
        n = max(1, int(np.ceil(length / max_step_mm - 1e-9)))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.append(p[i] + t * (p[i + 1] - p[i]))
    return np.concatenate(out)


def compensated_path(
    nominal: ToolPath,
    *,
    static_y_mm: float = 0.0,
    tilt_deg: float = 0.0,
    spatial_x_mm: FloatArray | None = None,
    spatial_y_mm: FloatArray | None = None,
    spatial_tilt_deg: FloatArray | None = None,
    plate_start_x_mm: float | None = None,
    provenance: dict[str, object] | None = None,
) -> ToolPath:
    """The nominal path with the plan's offsets added on top of any offsets it already carries."""
    static = nominal.static_offset_mm_deg.copy()
    static[Y] += static_y_mm
    static[C] += -tilt_deg
    points = nominal.points_mm_deg
    offsets = nominal.point_offsets_mm_deg
    if spatial_x_mm is not None:
        xg = np.asarray(spatial_x_mm, float)
        pitch = float(np.min(np.diff(xg))) if xg.size > 1 else 1.0
        if offsets is None:
            points = resample(points, 0.5 * pitch)
            offsets = np.zeros_like(points)
        x0 = float(points[0, 0]) if plate_start_x_mm is None else plate_start_x_mm
        # Outside the plate the edge values are held: no jump where the tool enters or leaves.
        x_plate = points[:, 0] - x0
        offsets = offsets.copy()
        if spatial_y_mm is not None:
            offsets[:, Y] += np.interp(x_plate, xg, np.asarray(spatial_y_mm, float))
        if spatial_tilt_deg is not None:
            offsets[:, C] += -np.interp(x_plate, xg, np.asarray(spatial_tilt_deg, float))
    prov: dict[str, object] = {"rtctl_version": __version__, "planner": "rtctl.compensation"}
    if nominal.source != "<memory>":
        prov["nominal_path"] = nominal.source
    if np.any(nominal.static_offset_mm_deg != 0) or nominal.point_offsets_mm_deg is not None:
        prov["nominal_had_offsets"] = True
    # Where the plate lies stays with the path: calibrate-cell reads it from a compensated cut too.
    for key in ("plate_x_mm", "plate"):
        if key in nominal.provenance:
            prov[key] = nominal.provenance[key]
    prov.update(provenance or {})
    # In the nominal's frame: a part-frame plan (its plate given in the part frame too) stays one.
    return ToolPath(points, nominal.feed_mm_min, static, offsets, prov, frame=nominal.frame)
