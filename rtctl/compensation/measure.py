"""Measurement analysis of scanned surfaces (thesis §3.5.1): planed and milled point clouds ->
least-squares planes, RMS residuals, actual radial depth, error and error fraction.

CSV format: one point per line, ``x,y,z`` in mm (any frame, the same for both files); an optional
header line ``x,y,z``; blank lines and lines starting with ``#`` are skipped.  Anything else is a
PointCloudError naming the file, line and field.

The actual depth is the distance from the planed plane to the milled points' centroid, along the
planed plane's normal (for the near-parallel planes of a peripheral cut this is the distance between
the mean planes).  The angle between the planes is reported too: the thesis's surface tilt
(§4.7: 0.365° measured on the 4 mm wall).

Honest scans carry outliers (spray, edges, dust) and a registration error per scan (the scanner's
pose relative to the part, 0.01-0.03 mm along the normal and a small tilt).  So:

* every plane is fitted robustly (:func:`fit_plane`): total least squares on the half of the
  points nearest the plane (least trimmed squares, three concentration steps), then points farther
  than 3.5 robust standard deviations (1.4826 x the median absolute residual) are dropped and the
  plane refitted, until nothing changes; the count dropped is reported.  Keeping fewer than half
  the points is refused (the cloud is not one face).
* given where the raw face below the cut lies (``raw_band_z_mm``: between the jaws and the cut,
  both scans see it, the cut never touched it), the milled scan is registered onto the planed one
  there (:func:`register_on_band`): its offset along the normal and its tilt about both in-plane
  axes, fitted to the planed scan's band, are taken out of the milled points before the depth is
  measured, so a registration offset does not land in the measured error.  Without a band in the
  scans (today's scans cover only the cut), nothing is registered, and the report says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rtctl.compensation.models import error_fraction
from rtctl.errors import InputError, PointCloudError

FloatArray = NDArray[np.float64]
MIN_POINTS = 10
OUTLIER_K = 3.5  # robust standard deviations beyond which a point is an outlier
MIN_INLIER_SHARE = 0.5  # a plane keeping fewer than this share of the cloud does not describe it
MAX_ROBUST_ITER = 20
# Nor is a point within this of the plane: a quantised or two-level scan has a median absolute
# deviation near 0, and must not make outliers of its own points.
MIN_OUTLIER_MM = 0.05
MIN_BAND_POINTS = 30
BAND_CUT_GAP_MM = 2.0  # milled points this close above the raw band are the cut's corner: neither


def parse_point_cloud(text: str, source: str = "<text>") -> FloatArray:
    """(N, 3) points from CSV text."""
    rows: list[list[float]] = []
    names = ("x", "y", "z")
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = [p.strip() for p in line.split(",")]
        if not rows and [p.lower() for p in parts] == list(names):
            continue  # header
        if len(parts) != 3:
            raise PointCloudError(
                "expected 3 comma-separated values x,y,z", source=source, line=lineno, value=line
            )
        row = []
        for name, tok in zip(names, parts, strict=True):
            try:
                v = float(tok)
            except ValueError:
                raise PointCloudError(
                    "not a number", source=source, line=lineno, field=name, value=tok
                ) from None
            if not math.isfinite(v):
                raise PointCloudError("must be finite", source=source, line=lineno, field=name, value=tok)
            row.append(v)
        rows.append(row)
    if len(rows) < MIN_POINTS:
        raise PointCloudError(
            f"need at least {MIN_POINTS} points for a plane fit", source=source, value=len(rows)
        )
    return np.array(rows)


def load_point_cloud(file: Path | str) -> FloatArray:
    file = Path(file)
    if file.suffix.lower() in (".ply", ".e57", ".xyz", ".txt", ".asc"):  # rtctl.compensation.clouds
        from rtctl.compensation.clouds import load_cloud

        return load_cloud(file)
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PointCloudError(f"cannot read: {exc}", source=str(file)) from exc
    return parse_point_cloud(text, source=str(file))


@dataclass(frozen=True)
class Plane:
    centroid_mm: FloatArray
    normal: FloatArray  # unit
    rms_residual_mm: float  # of the points kept
    n_points: int  # kept
    n_rejected: int = 0  # dropped as outliers
    inliers: NDArray[np.bool_] | None = None  # (N,) over the points given

    def distance_mm(self, points_mm: FloatArray) -> FloatArray:
        """Signed distance of points from the plane along its normal."""
        return np.asarray((np.asarray(points_mm, float) - self.centroid_mm) @ self.normal)


def _tls(pts: FloatArray, source: str) -> tuple[FloatArray, FloatArray]:
    c = pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(pts - c, full_matrices=False)
    # A plane needs two clear in-plane directions; a line of points (scan of one row) has one.
    if sv.size < 3 or sv[1] < 1e-6 * max(sv[0], 1e-30):
        raise PointCloudError("points are (nearly) on a line: no plane is defined", source=source)
    return c, vt[2]


def robust_scale(resid: FloatArray) -> float:
    """1.4826 x the median absolute deviation: the standard deviation of Gaussian residuals,
    unmoved by a minority of outliers.

    >>> round(robust_scale(np.array([-1.0, 0.0, 1.0, 100.0])), 4)
    1.4826
    """
    r = np.asarray(resid, float)
    return float(1.4826 * np.median(np.abs(r - np.median(r))))


def fit_plane(points_mm: FloatArray, source: str = "<points>", *, robust: bool = True) -> Plane:
    """Total least-squares plane (SVD of the centred points), refitted without outliers (module).

    >>> p = fit_plane(np.array([[x, 0.01 * (-1) ** x, z] for x in range(5) for z in range(4)], float))
    >>> [round(float(abs(v)), 6) for v in p.normal], round(p.rms_residual_mm, 4), p.n_rejected
    ([0.0, 1.0, 0.0], 0.0098, 0)
    """
    pts = np.asarray(points_mm, float)
    keep = np.ones(len(pts), bool)
    c, n = _tls(pts, source)
    if robust:
        # Start from the half of the points nearest the plane, refitted a few times (least trimmed
        # squares' concentration steps): a plain fit through a heavily sprayed cloud would judge
        # the outliers by a scale they set themselves.
        for _ in range(3):
            r = np.abs((pts - c) @ n)
            keep = r <= np.median(r)
            c, n = _tls(pts[keep], source)
    for _ in range(MAX_ROBUST_ITER if robust else 0):
        resid = (pts - c) @ n
        scale = robust_scale(resid[keep])
        new = np.abs(resid - np.median(resid[keep])) <= max(OUTLIER_K * scale, MIN_OUTLIER_MM)
        if np.array_equal(new, keep):
            break
        keep = new
        c, n = _tls(pts[keep], source)
    if keep.sum() < max(MIN_POINTS, MIN_INLIER_SHARE * len(pts)):
        raise PointCloudError(
            f"the plane fit keeps too few points: {int(keep.sum())} of {len(pts)} lie within "
            f"{OUTLIER_K:g} robust standard deviations of it (the cloud is not one face: crop it)",
            source=source,
        )
    resid = (pts[keep] - c) @ n
    return Plane(c, n, float(np.sqrt(np.mean(resid**2))), int(keep.sum()), int((~keep).sum()), keep)


@dataclass(frozen=True)
class Registration:
    """How the milled scan was put onto the planed one (``method`` "raw band" or "none")."""

    method: str
    offset_mm: float = 0.0  # milled - planed along the planed normal, at the band's centroid
    tilt_z_deg: float = 0.0  # d(offset)/d(height), as an angle
    tilt_x_deg: float = 0.0  # d(offset)/d(feed), as an angle
    n_points: int = 0
    n_rejected: int = 0
    reason: str = ""
    centroid_mm: FloatArray | None = None
    normal: FloatArray | None = None

    def correction_mm(self, points_mm: FloatArray) -> FloatArray:
        """The registration error along the normal at each point (subtract it from the depth)."""
        pts = np.asarray(points_mm, float)
        if self.method == "none" or self.centroid_mm is None:
            return np.zeros(len(pts))
        d = pts - self.centroid_mm
        return (
            self.offset_mm
            + math.tan(math.radians(self.tilt_z_deg)) * d[:, 2]
            + math.tan(math.radians(self.tilt_x_deg)) * d[:, 0]
        )

    def as_dict(self) -> dict[str, object]:
        return {
            "method": self.method,
            "offset_mm": self.offset_mm,
            "tilt_z_deg": self.tilt_z_deg,
            "tilt_x_deg": self.tilt_x_deg,
            "n_points": self.n_points,
            "n_rejected": self.n_rejected,
            "reason": self.reason,
        }


def _robust_lstsq(a: FloatArray, d: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Least squares refitted without the points beyond 3.5 robust standard deviations."""
    keep = np.ones(len(d), bool)
    coef = np.zeros(a.shape[1])
    for _ in range(MAX_ROBUST_ITER):
        sol, *_ = np.linalg.lstsq(a[keep], d[keep], rcond=None)
        coef = np.asarray(sol, float)
        r = d - a @ coef
        new = np.abs(r) <= max(OUTLIER_K * robust_scale(r[keep]), MIN_OUTLIER_MM)
        if np.array_equal(new, keep) or new.sum() < MIN_BAND_POINTS:
            break
        keep = new
    return coef, keep


def register_on_band(
    planed_mm: FloatArray,
    milled_mm: FloatArray,
    raw_band_z_mm: tuple[float, float] | None,
    *,
    min_width_mm: float = 0.0,
    sources: tuple[str, str] = ("planed", "milled"),
) -> Registration:
    """The milled scan's offset along the normal and its tilt, from the raw face below the cut
    (``raw_band_z_mm``, the scans' own z) where both scans see the same, untouched material.

    The planed scan's band points give a reference plane (robust); the milled band points'
    distances from it are fitted (robustly) by ``a + c (x - xc)``: an offset and a tilt along the
    band; a tilt about the feed axis is not fitted (the band is short, the cut tall: see below).
    With fewer than :data:`MIN_BAND_POINTS` in either scan, or a band narrower along x than
    ``min_width_mm``, the result is ``method = "none"`` with the reason.  A band that is not two
    finite heights, low below high, or a scan that is not N x 3 points, is an InputError.
    """
    if raw_band_z_mm is None:
        return Registration("none", reason="no raw band given")
    lo, hi = (float(v) for v in raw_band_z_mm)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InputError(
            "the raw band must be two finite heights (mm, the scans' z), the low one first",
            field="raw_band_z_mm",
            value=raw_band_z_mm,
        )
    for name, pts in zip(sources, (planed_mm, milled_mm), strict=True):
        shape = np.shape(pts)
        if len(shape) != 2 or shape[1] != 3:
            raise InputError(
                "a scan must be N x 3 points (x, y, z mm)", source=name, field="points", value=shape
            )
    pb = planed_mm[(planed_mm[:, 2] >= lo) & (planed_mm[:, 2] <= hi)]
    mb = milled_mm[(milled_mm[:, 2] >= lo) & (milled_mm[:, 2] <= hi)]
    for name, b in zip(sources, (pb, mb), strict=True):
        if len(b) < MIN_BAND_POINTS or np.ptp(b[:, 0]) < min_width_mm:
            return Registration(
                "none",
                reason=f"{name} has {len(b)} points on the raw band z {lo:g}..{hi:g} mm "
                f"(spanning {np.ptp(b[:, 0]) if len(b) else 0:.1f} mm along x): too few to register on",
            )
    ref = fit_plane(pb, sources[0])
    n = ref.normal if ref.normal[1] > 0 else -ref.normal
    d = (mb - ref.centroid_mm) @ n
    # The offset and the tilt about the vertical (along the 50 mm of x: well resolved).  Not the tilt
    # about the feed axis: the band is ~3.5 mm tall, so the scan's noise leaves that tilt uncertain
    # by ~0.1°, which carried up the 35 mm of the cut is ~0.05 mm on the face mean, while a scan's
    # own tilt (±0.01°, the tracker's rotational accuracy) moves it by ~6 µm.  Fitting it, even only
    # when "resolved" at 2 standard errors, put ±0.1 mm errors into some measured cuts.
    a = np.stack([np.ones(len(mb)), mb[:, 0] - ref.centroid_mm[0]], axis=1)
    c2, keep = _robust_lstsq(a, d)
    coef = np.array([c2[0], 0.0, c2[1]])
    return Registration(
        "raw band",
        float(coef[0]),
        math.degrees(math.atan(float(coef[1]))),
        math.degrees(math.atan(float(coef[2]))),
        int(keep.sum()),
        int((~keep).sum()),
        centroid_mm=ref.centroid_mm,
        normal=n,
    )


@dataclass(frozen=True)
class CutMeasurement:
    planed: Plane
    milled: Plane
    nominal_doc_mm: float
    actual_doc_mm: float
    error_mm: float  # nominal - actual (> 0: wall left too thick, the thesis's sign in table 3.1)
    error_fraction: float
    angle_between_deg: float
    registration: Registration = Registration("none", reason="not asked")

    def as_dict(self) -> dict[str, object]:
        return {
            "nominal_doc_mm": self.nominal_doc_mm,
            "actual_doc_mm": self.actual_doc_mm,
            "error_mm": self.error_mm,
            "error_fraction": self.error_fraction,
            "angle_between_planes_deg": self.angle_between_deg,
            "planed_rms_mm": self.planed.rms_residual_mm,
            "milled_rms_mm": self.milled.rms_residual_mm,
            "planed_points": self.planed.n_points,
            "milled_points": self.milled.n_points,
            "planed_outliers_rejected": self.planed.n_rejected,
            "milled_outliers_rejected": self.milled.n_rejected,
            "registration": self.registration.as_dict(),
        }


def analyse_cut(
    planed_mm: FloatArray,
    milled_mm: FloatArray,
    nominal_doc_mm: float,
    sources: tuple[str, str] = ("planed", "milled"),
    *,
    raw_band_z_mm: tuple[float, float] | None = None,
) -> CutMeasurement:
    """Actual depth, error and eps of one pass from the two scans.

    With ``raw_band_z_mm`` (the raw face below the cut, the scans' z), the milled scan is
    registered onto the planed one there and only the scans' points above the band (past a 2 mm
    corner) are the planed and milled faces; without it, every point is.
    """
    reg = register_on_band(planed_mm, milled_mm, raw_band_z_mm, sources=sources)
    milled, planed = np.asarray(milled_mm, float), np.asarray(planed_mm, float)
    if raw_band_z_mm is not None:  # the faces of the cut are above the band (and its corner)
        above = milled[:, 2] >= raw_band_z_mm[1] + BAND_CUT_GAP_MM
        if above.sum() >= MIN_POINTS:
            milled = milled[above]
        above = planed[:, 2] >= raw_band_z_mm[1] + BAND_CUT_GAP_MM
        if above.sum() >= MIN_POINTS:
            planed = planed[above]
    p = fit_plane(planed, sources[0])
    if reg.method != "none" and reg.normal is not None:  # a registration always carries its normal
        milled = milled - np.outer(reg.correction_mm(milled), reg.normal)
    m = fit_plane(milled, sources[1])
    depth = abs(float(p.normal @ (m.centroid_mm - p.centroid_mm)))
    cosang = min(1.0, abs(float(p.normal @ m.normal)))
    eps = error_fraction(nominal_doc_mm, depth)
    return CutMeasurement(
        p, m, nominal_doc_mm, depth, nominal_doc_mm - depth, eps, math.degrees(math.acos(cosang)), reg
    )
