"""Where one cut lies in its scans and its path (for :mod:`rtctl.compensation.cellfit` and the
predictive plans): the plate's place in the base frame, the planed face, the programmed depth past
it at every height, the raw band below the cut, the bins the fit compares, and the checks that the
scans are of this plate and this cut.

Frames: the scans and the path are in the robot base frame of the thesis cell (the face's outward
normal is -Y, so the material and a deeper cut lie at +Y); the part frame has x from the plate's
entry edge and z from the vise jaws.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rtctl.compensation.fem import PlateGeometry
from rtctl.compensation.measure import Plane, fit_plane
from rtctl.errors import InputError, PointCloudError
from rtctl.geometry import pose_to_matrix
from rtctl.path import ToolPath

FloatArray = NDArray[np.float64]
BIN_MM = 5.0
MAX_PLAUSIBLE_OFFSET_MM = 3.0  # the predictive plans' limit (predictive.MAX_OFFSET_MM)


@dataclass(frozen=True)
class CutGeometry:
    """Where the plate sits in the base frame, for the scans and the path of one cut."""

    plate_start_x_mm: float  # base X of the plate's entry edge (part x = 0)
    vise_z_mm: float  # base Z of the vise jaws (part z = 0)
    tool_radius_mm: float


@dataclass(frozen=True)
class PlanedFace:
    """The least-squares plane of a planed scan, its normal turned into the material (+Y)."""

    plane: Plane
    normal: FloatArray

    def y_mm(self, x_mm: float, z_mm: FloatArray) -> FloatArray:
        c, n = self.plane.centroid_mm, self.normal
        return np.asarray(c[1] - (n[0] * (x_mm - c[0]) + n[2] * (np.asarray(z_mm) - c[2])) / n[1])


def planed_face(planed_mm: FloatArray, source: str) -> PlanedFace:
    p = fit_plane(planed_mm, source)
    n = p.normal if p.normal[1] > 0 else -p.normal
    if abs(n[1]) < 0.9:
        raise PointCloudError(
            "the planed face is not facing -Y (the cell frame's cut direction): "
            f"normal {np.round(n, 3).tolist()}",
            source=source,
        )
    return PlanedFace(p, n)


def cut_band_face(planed_mm: FloatArray, geo: CutGeometry, plate: PlateGeometry, source: str) -> PlanedFace:
    """The planed face the cut started from: the cut band's points of the planed scan (below it
    the scan may see the raw face or the stock's base, which the planing pass need not touch),
    or all of them if the scan has fewer than 100 there."""
    in_band = planed_mm[:, 2] - geo.vise_z_mm >= plate.cut_bottom_mm
    return planed_face(planed_mm[in_band] if in_band.sum() >= 100 else planed_mm, source)


def plate_start_from_path(path: ToolPath) -> float | None:
    """Base X of the plate's entry edge from the path's provenance (``plate_x_mm: [x0, x1]``, or
    the text ``"plate": "x 1500..1550 ..."`` of rtctl.examples), else None."""
    prov = path.provenance
    span = prov.get("plate_x_mm")
    if isinstance(span, list) and span and isinstance(span[0], int | float):
        return float(span[0])
    hit = re.search(r"x\s*(-?[\d.]+)\s*\.\.", str(prov.get("plate", "")))
    return float(hit.group(1)) if hit else None


def cut_geometry(
    path: ToolPath, plate: PlateGeometry, tool_radius_mm: float, plate_start_x_mm: float | None = None
) -> CutGeometry:
    """Where the plate sits: its entry edge (given, else from the path's provenance) and its vise
    jaws (the path's tool tip runs along the bottom of the cut, ``cut_bottom_mm`` above them)."""
    x0 = plate_start_x_mm if plate_start_x_mm is not None else plate_start_from_path(path)
    if x0 is None:
        raise InputError(
            "the path does not say where the plate starts (provenance plate_x_mm): give --plate-start-x-mm",
            source=path.source,
            field="provenance.plate_x_mm",
        )
    cmd = path.commanded_mm_deg
    on = (cmd[:, 0] >= x0) & (cmd[:, 0] <= x0 + plate.width_mm)
    tip_z = float(np.median(cmd[on, 2] if on.any() else cmd[:, 2]))
    return CutGeometry(float(x0), tip_z - plate.cut_bottom_mm, tool_radius_mm)


def edge_y_mm(path: ToolPath, geo: CutGeometry, x_part_mm: FloatArray, z_part_mm: FloatArray) -> FloatArray:
    """(nx, nz) base-frame Y of the commanded cutter edge (tool axis + radius, leaning as the
    commanded pose leans) at part-frame positions x and heights z."""
    cmd = path.commanded_mm_deg
    order = np.argsort(cmd[:, 0])
    xs = geo.plate_start_x_mm + np.asarray(x_part_mm, float)
    tip = np.stack([np.interp(xs, cmd[order, 0], cmd[order, k]) for k in range(6)], axis=1)
    zb = geo.vise_z_mm + np.asarray(z_part_mm, float)
    out = np.empty((xs.size, zb.size))
    for i, pose in enumerate(tip):
        up = -pose_to_matrix(pose)[:3, 2]  # tool Z points tip-ward; "up" runs tip -> spindle
        slope_y = up[1] / up[2] if abs(up[2]) > 1e-9 else 0.0
        out[i] = pose[1] + (zb - pose[2]) * slope_y + geo.tool_radius_mm
    return out


def programmed_depth_mm(
    path: ToolPath, geo: CutGeometry, face: PlanedFace, x_part_mm: FloatArray, z_part_mm: FloatArray
) -> FloatArray:
    """(nx, nz) programmed radial depth at part-frame positions x and heights z: the commanded
    cutter edge past the planed face (for a face referenced to the planing pass instead:
    :mod:`rtctl.compensation.planing`)."""
    edge = edge_y_mm(path, geo, x_part_mm, z_part_mm)
    xs = geo.plate_start_x_mm + np.asarray(x_part_mm, float)
    zb = geo.vise_z_mm + np.asarray(z_part_mm, float)
    return np.stack([edge[i] - face.y_mm(float(x), zb) for i, x in enumerate(xs)])


def bins(
    x: FloatArray, z: FloatArray, d: FloatArray, region: tuple[tuple[float, float], tuple[float, float]]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    (x0, x1), (z0, z1) = region
    ex = np.linspace(x0, x1, max(2, math.ceil((x1 - x0) / BIN_MM)) + 1)
    ez = np.linspace(z0, z1, max(2, math.ceil((z1 - z0) / BIN_MM)) + 1)
    ix = np.clip(np.searchsorted(ex, x, side="right") - 1, 0, ex.size - 2)
    iz = np.clip(np.searchsorted(ez, z, side="right") - 1, 0, ez.size - 2)
    key = ix * (ez.size - 1) + iz
    n = np.bincount(key, minlength=(ex.size - 1) * (ez.size - 1))
    keep = n >= 3
    sx, sz, sd = (np.bincount(key, weights=v, minlength=n.size) for v in (x, z, d))
    return (sx[keep] / n[keep], sz[keep] / n[keep], sd[keep] / n[keep], n[keep].astype(float))


def raw_band_z_mm(geo: CutGeometry, plate: PlateGeometry) -> tuple[float, float] | None:
    """Base-frame heights of the raw face the cut never touched: above the stock's base, below the
    cut (0.5 mm off the base's step, 1 mm off the cut's corner); None if there is none."""
    lo, hi = plate.base_height_mm + 0.5, plate.cut_bottom_mm - 1.0
    return (geo.vise_z_mm + lo, geo.vise_z_mm + hi) if hi - lo >= 1.0 else None


def path_raw_band_z_mm(
    path: ToolPath, plate: PlateGeometry, tool_radius_mm: float
) -> tuple[float, float] | None:
    """The raw band (:func:`raw_band_z_mm`) below the cut ``path`` runs on ``plate``: where the
    milled scan is registered onto the planed one (:func:`rtctl.compensation.measure.analyse_cut`)."""
    return raw_band_z_mm(cut_geometry(path, plate, tool_radius_mm), plate)


def check_on_plate(x_part: FloatArray, z_part: FloatArray, g: PlateGeometry, source: str) -> None:
    inside = (
        (x_part >= -5.0) & (x_part <= g.width_mm + 5.0) & (z_part >= -5.0) & (z_part <= g.height_mm + 5.0)
    )
    if inside.mean() < 0.9:
        raise PointCloudError(
            f"the milled scan is not of this plate: {1 - inside.mean():.0%} of its points lie off the "
            f"{g.width_mm:g} x {g.height_mm:g} mm plate the path and --plate-start-x-mm place (part-frame x "
            f"{x_part.min():.1f}..{x_part.max():.1f}, z {z_part.min():.1f}..{z_part.max():.1f} mm)",
            source=source,
        )


def check_same_plate(
    g: PlateGeometry,
    prog_mean_mm: float,
    prog_max_mm: float,
    depth_mean_mm: float,
    desired_mm: float,
    sources: tuple[str, str],
) -> None:
    """Refuse scans that are not of this plate and this path: the planed face where the path's
    depth makes no sense, or a milled face cut deeper than the path went."""
    if not (-1.0 <= prog_mean_mm <= min(desired_mm + MAX_PLAUSIBLE_OFFSET_MM, g.thickness_mm)):
        raise PointCloudError(
            f"the planed face is not this plate's: the path programs {prog_mean_mm:+.3f} mm of radial "
            f"depth past it (a cut of this {g.thickness_mm:g} mm plate programs -1..{desired_mm + 3:g} mm): "
            "the scan is of another plate, or the path not the one cut",
            source=sources[0],
        )
    if not (-0.2 <= depth_mean_mm <= max(prog_max_mm, 0.0) + 0.3):
        raise PointCloudError(
            f"the milled face lies {depth_mean_mm:+.3f} mm past the planed one, where the path cut at most "
            f"{prog_max_mm:+.3f} mm: the milled scan is not of this cut (another plate, or another pass)",
            source=sources[1],
        )
