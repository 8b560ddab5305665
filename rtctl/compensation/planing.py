"""The face a cut starts from, referenced to the planing pass that made it (``--planing-path``).

A cut's programmed depth is its cutter edge past the planed face.  Taken from the planed scan's
plane (:func:`rtctl.compensation.cutscan.cut_band_face`), it carries that one scan's registration
error (its offset along the normal, 1σ 0.01-0.03 mm), one for one, into every plan on the plate
and into the cell's fit.  The thesis programmed its depths past the planing pass instead: both
passes run under the same tracker loop, so their relative place is what the robot repeats.  The
face then lies where the planing pass's cutter edge ran, less what the planing pass itself sprang
back (``δ_p``: the raw stock it took pushes the wall and the tool away, some 0.02-0.07 mm on these
plates)::

    programmed depth = (cut's edge - planing pass's edge) + δ_p

``δ_p`` is the model's (the calibrated cell's, the same model as the cut's), for the planing
engagement that leaves the planing depth the planed scan shows: the planed face past the raw face
below the cut, measured within that one scan, so its registration drops out.  The raw face is
taken as flat above that band (a sawn face's waviness is what is left).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rtctl.compensation.cutscan import CutGeometry, cut_band_face, edge_y_mm, raw_band_z_mm
from rtctl.compensation.fem import PlateGeometry
from rtctl.compensation.measure import MIN_BAND_POINTS
from rtctl.compensation.predict import SurfaceModel
from rtctl.errors import InputError, PointCloudError
from rtctl.path import ToolPath

FloatArray = NDArray[np.float64]
MAX_STOCK_MM = 1.0  # a planing pass takes a skim; more than this is not a planing pass
# The nominal path runs its desired depth past the planing pass; this far off, the planing path is
# another plate's or another pass (the plans' own offsets stay under 3 mm: predictive.MAX_OFFSET_MM).
MAX_NOMINAL_MISMATCH_MM = 0.5


@dataclass(frozen=True)
class PlaningPass:
    """The pass that made the planed face: its path, and its depth past the raw face as the planed
    scan shows it (``measured_depth_mm``, within one scan)."""

    path: ToolPath
    measured_depth_mm: float
    source: str  # the planed scan's name, for errors

    def relative_mm(
        self, path: ToolPath, geo: CutGeometry, x_part_mm: FloatArray, z_part_mm: FloatArray
    ) -> FloatArray:
        """(nx, nz) ``path``'s cutter edge past this pass's."""
        return edge_y_mm(path, geo, x_part_mm, z_part_mm) - edge_y_mm(self.path, geo, x_part_mm, z_part_mm)

    def nominal_mm(
        self,
        nominal: ToolPath,
        geo: CutGeometry,
        x_part_mm: FloatArray,
        z_part_mm: FloatArray,
        desired_mm: float,
    ) -> FloatArray:
        """:meth:`relative_mm` of the nominal path, refused unless it runs about ``desired_mm`` past
        this pass (a planing path of another plate, or the cut's own path given as the planing one)."""
        rel = self.relative_mm(nominal, geo, x_part_mm, z_part_mm)
        mean = float(rel.mean())
        if not abs(mean - desired_mm) <= MAX_NOMINAL_MISMATCH_MM:
            raise InputError(
                f"the nominal path runs {mean:+.3f} mm past the planing path, where the desired depth is "
                f"{desired_mm:g} mm: the planing path is not the pass that made this plate's planed face",
                source=self.path.source,
                field="--planing-path",
            )
        return rel

    def springback_mm(self, model: SurfaceModel, tol_mm: float = 1e-5) -> FloatArray:
        """(nx, nz) ``δ_p``: what this pass sprang back on ``model``'s plate and cell, for the even
        engagement (the raw stock) that leaves the measured planing depth (secant on the face's
        mean depth, which grows with the stock)."""

        def mean_depth(stock_mm: float) -> tuple[float, FloatArray]:
            p = model.predict(np.full((model.grid.x_mm.size, model.z_mm.size), stock_mm))
            return model.desired_doc_mm - p.stats.error_mm, p.deflection_mm

        target = self.measured_depth_mm
        s_prev, d_prev = target, mean_depth(target)[0]
        s = target + (target - d_prev)  # first guess: a stock that springs back as much again
        for _ in range(8):
            d, dfl = mean_depth(s)
            if abs(d - target) < tol_mm or d == d_prev or not 0.0 < s < MAX_STOCK_MM:
                break
            s_prev, d_prev, s = s, d, s + (target - d) * (s - s_prev) / (d - d_prev)
        if not 0.0 < s < MAX_STOCK_MM or abs(d - target) > 1e-3:
            raise PointCloudError(
                f"no planing engagement leaves the measured planing depth {target:.3f} mm on this model "
                f"(last tried {s:.3f} mm of stock, {d:.3f} mm left): the planed scan, the plate or the "
                "cell is not this plate's",
                source=self.source,
            )
        return np.asarray(dfl, float)


def measured_planing_depth_mm(
    planed_mm: FloatArray, geo: CutGeometry, plate: PlateGeometry, source: str
) -> float:
    """The planed face past the raw face below the cut, within the planed scan: the planed band's
    plane at its centre less the raw band's median (both in the one scan, so its registration
    offset drops out)."""
    band = raw_band_z_mm(geo, plate)
    z = planed_mm[:, 2]
    raw = planed_mm[(z >= band[0]) & (z <= band[1])] if band is not None else planed_mm[:0]
    if raw.shape[0] < MIN_BAND_POINTS:
        raise PointCloudError(
            f"the planed scan shows {raw.shape[0]} points of the raw face below the cut (base Z "
            + (f"{band[0]:.1f}..{band[1]:.1f} mm" if band is not None else "none on this plate")
            + f"; at least {MIN_BAND_POINTS} are needed): the planing pass's depth cannot be measured; "
            "scan down to the jaws, or leave out --planing-path",
            source=source,
        )
    face = cut_band_face(planed_mm, geo, plate, source)
    c = face.plane.centroid_mm
    depth = float(face.y_mm(float(c[0]), np.array([c[2]]))[0] - np.median(raw[:, 1]))
    if not 0.0 < depth < MAX_STOCK_MM:
        raise PointCloudError(
            f"the planed face lies {depth:+.3f} mm past the raw face below the cut, where a planing pass "
            f"takes 0..{MAX_STOCK_MM:g} mm: the scan is not of a planed plate",
            source=source,
        )
    return depth


def planing_pass(
    planed_mm: FloatArray, planing_path: ToolPath, geo: CutGeometry, plate: PlateGeometry, source: str
) -> PlaningPass:
    """The planing pass of this plate: ``planing_path`` and its depth measured on the planed scan."""
    if planing_path.commanded_mm_deg.shape[0] < 2:
        raise InputError("the planing path has fewer than 2 poses", source=planing_path.source, field="poses")
    return PlaningPass(planing_path, measured_planing_depth_mm(planed_mm, geo, plate, source), source)
