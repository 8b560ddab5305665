"""Mechanistic milling-force model (thesis fig. 4.1, after Altintas), vectorized over angle,
flute and disk.

The flutes are cut into disks of height ``da`` along the tool axis.  For flute ``k`` at tool rotation
``theta`` the disk at height ``z`` (from the tip) has immersion
``phi = theta + k * pitch - 2 z tan(beta) / D`` (the helix makes higher disks lag); it cuts when
``phi`` lies in the immersion window of :mod:`tooling`.  Its chip is what the last flute that cut
there left: ``h = min over m = 1..N of (m c sin(phi) + r_k - r_(k+m))``, with ``r_k`` the radius
of flute k under runout (``r_k - r_(k+1)`` alone unless the runout takes a flute out of the cut,
as it does at the thesis's few-µm chips), and its forces are ``dFt = (Ktc h + Kte) da`` etc.

Forces are returned **on the part, in the cut frame** (X feed, Y into the material, Z toward the
spindle), so ``Fy > 0`` pushes the wall away from the tool.  With the tooth velocity and the
radial direction written in that frame (see :mod:`tooling`) this gives, per flute-disk::

    Fx = Ft cos(phi) + Fr sin(phi)
    Fy = Ft sin(phi) - Fr cos(phi)     climb (phi in [pi - kappa, pi], cos(phi) < 0)
    Fy = Fr cos(phi) - Ft sin(phi)     up    (phi in [0, kappa])
    Fz = Fa                            (taken toward the spindle; not used for wall thickness)

Torque is ``R * sum(dFt)`` and power ``torque * omega``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rtctl.compensation.materials import CuttingCoefficients, Material, get_material
from rtctl.compensation.tooling import CutConditions, EndMill, immersion_limits_rad

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ForceHistory:
    """Forces over one revolution. Angle index i, flute k, disk j."""

    theta_rad: FloatArray  # (n,) rotation of flute 0 at the tip
    z_mm: FloatArray  # (L,) disk centres above the tip
    fx_n: FloatArray  # (n,) totals on the part, cut frame
    fy_n: FloatArray
    fz_n: FloatArray
    torque_nm: FloatArray  # (n,)
    power_w: FloatArray  # (n,)
    dfy_n: FloatArray  # (n, N, L) Y force of each flute-disk
    x_contact_mm: FloatArray  # (n, N, L) feed-direction position of the contact, from the tool axis

    def single_flute_fy_n(self, flute: int = 0) -> FloatArray:
        """Y force of one flute alone over the revolution (thesis fig. 4.4)."""
        return self.dfy_n[:, flute, :].sum(axis=1)

    def single_flute_centre_mm(self, flute: int = 0) -> FloatArray:
        """Height of the Y-force centre of one flute (nan where it does not cut)."""
        d = self.dfy_n[:, flute, :]
        tot = d.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(tot > 0, (d * self.z_mm).sum(axis=1) / tot, np.nan)

    def centre_mm(self) -> FloatArray:
        """Height of the total Y-force centre at each angle (nan when nothing cuts)."""
        d = self.dfy_n.sum(axis=1)
        tot = d.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(tot > 0, (d * self.z_mm).sum(axis=1) / tot, np.nan)

    def mean_distribution_n_mm(self) -> FloatArray:
        """Mean over a revolution of the Y force per mm of height, (L,) in N/mm."""
        dz = float(self.z_mm[1] - self.z_mm[0]) if self.z_mm.size > 1 else 1.0
        return self.dfy_n.sum(axis=1).mean(axis=0) / dz

    def height_profile_n(self, heights_mm: FloatArray, flute: int = 0) -> FloatArray:
        """Single-flute Y force when its force centre is at each height (thesis table 4.2).

        The centre climbs monotonically from the tip to the top of the cut while the flute passes
        through the cut, so force against centre height is a function; zero outside the cut.
        """
        f = self.single_flute_fy_n(flute)
        zc = self.single_flute_centre_mm(flute)
        ok = np.isfinite(zc)
        order = np.argsort(zc[ok])
        return np.interp(np.asarray(heights_mm, float), zc[ok][order], f[ok][order], left=0.0, right=0.0)


def _coefficients(material: Material | CuttingCoefficients | str) -> CuttingCoefficients:
    if isinstance(material, str):
        return get_material(material).coefficients
    if isinstance(material, Material):
        return material.coefficients
    return material


def simulate(
    tool: EndMill,
    cut: CutConditions,
    material: Material | CuttingCoefficients | str = "6061-T6",
    *,
    n_angle: int = 360,
    disk_mm: float = 0.1,
    theta_rad: FloatArray | None = None,
) -> ForceHistory:
    """Forces over one revolution (``n_angle`` steps) or at the given rotation angles.

    >>> h = simulate(EndMill(), CutConditions(feed_mm_min=41.0), n_angle=720)
    >>> bool(h.fy_n.min() > 0)   # the thesis: a flute enters before the previous one leaves
    True
    """
    tool.validate()
    cut.validate(tool)
    k = _coefficients(material)
    n_disk = max(1, math.ceil(cut.axial_depth_mm / disk_mm))
    da = cut.axial_depth_mm / n_disk
    z = np.asarray((np.arange(n_disk) + 0.5) * da, dtype=np.float64)
    theta = np.asarray(
        np.arange(n_angle) * (2.0 * math.pi / n_angle) if theta_rad is None else theta_rad, dtype=np.float64
    )
    c = cut.feed_per_tooth_mm(tool)
    st, ex = immersion_limits_rad(cut.radial_depth_mm, tool.diameter_mm, cut.mode)
    flutes = np.arange(tool.flutes)
    lag = 2.0 * math.tan(math.radians(tool.helix_deg)) / tool.diameter_mm * z
    phi = theta[:, None, None] + flutes[None, :, None] * tool.pitch_rad - lag[None, None, :]
    phi = np.mod(phi, 2.0 * math.pi)
    cutting = (phi >= st) & (phi <= ex)
    # Runout: flute k sits at R + rho cos(lambda - k pitch).  Flute k+m is m pitches further round
    # (larger phi), so it passed this spot m tooth periods earlier: flute k removes what the last
    # flute that cut left, which is flute k+1 unless the runout took that one out of the cut.
    lam = math.radians(tool.runout_phase_deg)
    r_k = tool.runout_mm * np.cos(lam - flutes * tool.pitch_rad)
    s = np.sin(phi)
    h = c * s
    if tool.runout_mm > 0.0:
        h = np.full(phi.shape, np.inf)
        for m in range(1, tool.flutes + 1):
            dr = r_k - np.roll(r_k, -m)
            h = np.minimum(h, m * c * s + dr[None, :, None])
    cutting &= h > 0
    h = np.where(cutting, h, 0.0)
    on = cutting.astype(float) * da
    dft = (k.ktc_n_mm2 * h + k.kte_n_mm) * on
    dfr = (k.krc_n_mm2 * h + k.kre_n_mm) * on
    dfa = (k.kac_n_mm2 * h + k.kae_n_mm) * on
    sin_p, cos_p = s, np.cos(phi)
    dfx = dft * cos_p + dfr * sin_p
    dfy = (dfr * cos_p - dft * sin_p) if cut.mode == "up" else (dft * sin_p - dfr * cos_p)
    torque = tool.radius_mm * dft.sum(axis=(1, 2)) / 1000.0
    omega = cut.spindle_rpm * 2.0 * math.pi / 60.0
    return ForceHistory(
        theta_rad=theta,
        z_mm=z,
        fx_n=dfx.sum(axis=(1, 2)),
        fy_n=dfy.sum(axis=(1, 2)),
        fz_n=dfa.sum(axis=(1, 2)),
        torque_nm=torque,
        power_w=torque * omega,
        dfy_n=dfy,
        x_contact_mm=tool.radius_mm * sin_p,
    )


@dataclass(frozen=True)
class ForceSummary:
    """Forces of one engagement, for callers that want numbers, not histories (digital twin)."""

    mean_fx_n: float
    mean_fy_n: float
    mean_fz_n: float
    peak_fy_n: float
    peak_single_flute_fy_n: float
    mean_torque_nm: float
    mean_power_w: float
    centre_height_mm: float  # mean Y-force centre above the tool tip


def force_at_engagement(
    radial_depth_mm: float,
    axial_depth_mm: float,
    feed_mm_min: float,
    spindle_rpm: float,
    *,
    tool: EndMill | None = None,
    material: Material | CuttingCoefficients | str = "6061-T6",
    mode: str = "climb",
    n_angle: int = 360,
) -> ForceSummary:
    """Mean and peak forces (on the part, cut frame) of a peripheral cut at one engagement."""
    cut = CutConditions(radial_depth_mm, axial_depth_mm, feed_mm_min, spindle_rpm, mode)  # type: ignore[arg-type]
    hist = simulate(tool or EndMill(), cut, material, n_angle=n_angle)
    centre = hist.centre_mm()
    return ForceSummary(
        mean_fx_n=float(hist.fx_n.mean()),
        mean_fy_n=float(hist.fy_n.mean()),
        mean_fz_n=float(hist.fz_n.mean()),
        peak_fy_n=float(hist.fy_n.max()),
        peak_single_flute_fy_n=float(hist.single_flute_fy_n().max()),
        mean_torque_nm=float(hist.torque_nm.mean()),
        mean_power_w=float(hist.power_w.mean()),
        centre_height_mm=float(np.nanmean(centre)) if np.any(np.isfinite(centre)) else float("nan"),
    )
