"""Fit the cell's own compliance from a measured cut, and update it from later ones (``rtctl plan
calibrate-cell [--prior CELL]``).

The hybrid of the thesis's two approaches: one test cut teaches the planner what its FE model of the
plate cannot know (the vise, the tool, the spindle; :mod:`rtctl.compensation.cell`), and the model
then plans every other thickness on that fixture.

Data, as a user has them: the planed and milled scans of the cut (``x,y,z`` in the robot base frame,
the thesis cell's frame: the face's outward normal is -Y, so the material and a deeper cut lie at
+Y), the wall thickness, and the path that was run (its commanded poses give the programmed depth at
every height, tilt and per-point offsets included). The depth of each milled point is its distance
from the planed plane (robust: :func:`~rtctl.compensation.measure.fit_plane`), less the milled
scan's registration error where both scans see the raw face below the cut
(:func:`~rtctl.compensation.measure.register_on_band`); the milled face's outliers are dropped.
Scans that are not of this plate and this path are refused. The points are averaged in bins (5 mm
along the feed x 5 mm of height), and the two parameters are fitted by least squares on the bins'
mean depths against the planner's prediction of that very cut
(:class:`~rtctl.compensation.predict.SurfaceModel`).

Uncertainty: the covariance ``s² (JᵀJ)⁻¹`` with ``s²`` from the bins' residuals, so the model's own
misfit counts, not only the scanner's noise, plus the model-form term as an error the whole face
shares (:func:`fit_cell`; :mod:`rtctl.compensation.uncertainty`). A parameter is *identified* when
one standard deviation of it moves the predicted part error (the face's mean) by at most
``identify_tol_mm``; if not, the fit is refused with the reason, unless the user fixes that
parameter (``--fix``). Vise and translational terms separate through the face's tilt: the vise turns
the wall (more give higher up), the translational term moves it evenly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import RegularGridInterpolator
from scipy.optimize import least_squares

from rtctl.compensation.cell import PARAM_SCALE, PARAMS, CellCompliance
from rtctl.compensation.cutscan import (
    CutGeometry,
    bins,
    check_on_plate,
    check_same_plate,
    cut_band_face,
    programmed_depth_mm,
    raw_band_z_mm,
)
from rtctl.compensation.measure import Registration, fit_plane, register_on_band
from rtctl.compensation.planing import PlaningPass
from rtctl.compensation.predict import SurfaceModel
from rtctl.compensation.uncertainty import (
    LEVEL,
    PRIOR,
    CutRecord,
    LeaveOneOut,
    half_width_mm,
    model_form,
    within_interval,
)
from rtctl.errors import CalibrationError, InputError, PointCloudError
from rtctl.path import ToolPath

FloatArray = NDArray[np.float64]
# Unknowns are fitted in units where both are of order one: µrad per N·m-ish and µm per N.
SCALE = PARAM_SCALE
MIN_COVER = 0.6  # the milled scan must span this share of the plate's width and of the cut's height


@dataclass
class CellFit:
    cell: CellCompliance  # with its covariance, model-form term and the cuts it rests on
    sigma: dict[str, float]  # 1 σ of each parameter (its own unit); 0 when fixed
    effect_sigma_mm: dict[str, float]  # how far 1 σ moves the predicted part error (face mean)
    correlation: float
    fixed: dict[str, float]
    rms_residual_mm: float  # bins about the fitted prediction
    n_points: int
    n_bins: int
    measured_error_mm: float  # desired - mean depth, from the bins (as the scan says)
    predicted_error_mm: float  # the same from the fitted model
    notes: list[str] = field(default_factory=list)
    n_rejected: int = 0  # milled points dropped as outliers
    registration: Registration = field(default_factory=lambda: Registration("none", reason="not asked"))
    prior_predicted_mm: float | None = None  # the prior cell's prediction of this cut, before it
    prior_interval_mm: float | None = None  # and its 90 % half-width
    loo: list[LeaveOneOut] = field(default_factory=list)
    interval_mm: float = 0.0  # the fitted cell's 90 % half-width for this cut (in-sample)

    @property
    def prior_inside(self) -> bool | None:
        return within_interval(self.measured_error_mm, self.prior_predicted_mm, self.prior_interval_mm)

    def loo_inside(self) -> tuple[int, int]:
        """How many of the cuts' leave-one-out predictions held their measured error in the 90 %
        interval (each with its own parameter uncertainty and the model-form term)."""
        mf = self.cell.model_form
        n_in = sum(
            bool(within_interval(x.measured_error_mm, x.predicted_mm, half_width_mm(x.sigma_param_mm, mf)))
            for x in self.loo
        )
        return int(n_in), len(self.loo)

    def as_dict(self) -> dict[str, Any]:
        inside, n = self.loo_inside()
        return {
            **{k: getattr(self.cell, k) for k in PARAMS},
            "sigma": self.sigma,
            "effect_sigma_mm": self.effect_sigma_mm,
            "correlation": self.correlation,
            "covariance": self.cell.covariance,
            "model_form": self.cell.model_form.as_dict(),
            "fixed": self.fixed,
            "rms_residual_mm": self.rms_residual_mm,
            "n_points": self.n_points,
            "n_bins": self.n_bins,
            "n_outliers_rejected": self.n_rejected,
            "registration": self.registration.as_dict(),
            "measured_error_mm": self.measured_error_mm,
            "predicted_error_mm": self.predicted_error_mm,
            "predicted_mm": self.predicted_error_mm,
            "interval_mm": self.interval_mm,
            "n_cuts": len(self.cell.cuts),
            "prior_prediction": None
            if self.prior_predicted_mm is None
            else {
                "predicted_mm": self.prior_predicted_mm,
                "interval_mm": self.prior_interval_mm,
                "measured_mm": self.measured_error_mm,
                "inside": self.prior_inside,
            },
            "leave_one_out": [
                {
                    "cut": x.index + 1,
                    "thickness_mm": x.thickness_mm,
                    "measured_mm": x.measured_error_mm,
                    "predicted_mm": x.predicted_mm,
                    "interval_mm": half_width_mm(x.sigma_param_mm, self.cell.model_form),
                }
                for x in self.loo
            ],
            "leave_one_out_inside": {"inside": inside, "of": n, "level": LEVEL},
            "notes": self.notes,
        }


def fit_cell(
    model_for: Any,
    planed_mm: FloatArray,
    milled_mm: FloatArray,
    path: ToolPath,
    geo: CutGeometry,
    *,
    fixed: dict[str, float] | None = None,
    identify_tol_mm: float = 0.01,
    sources: tuple[str, str] = ("planed", "milled"),
    plate: dict[str, Any] | None = None,
    prior: CellCompliance | None = None,
    thickness_mm: float | None = None,
    planing: PlaningPass | None = None,
) -> CellFit:
    """Fit the cell compliance; ``model_for(cell)`` builds the :class:`SurfaceModel` of this cut's
    plate for a trial cell (the FE grid is built once by the caller and shared).

    With ``planing`` (the pass that made the planed face), the programmed depth is the cut's edge
    past the planing pass's plus what that pass sprang back on each trial cell
    (:mod:`rtctl.compensation.planing`), not past the planed scan's plane: that scan's registration
    error stays out of the fit.

    With ``prior`` (a cell fitted before, with its covariance), this cut *updates* it: the least
    squares add ``(θ - θ0)ᵀ Σ0⁻¹ (θ - θ0)`` to the bins' misfit (over their variance ``s²``, itself
    estimated from the bins), so the result is the Gaussian combination of the prior and this cut,
    for any path that was run (compensated, tilted, per-point offsets).  Parameters the prior holds
    with zero variance stay fixed at its value.  The cut is appended to the cell's ``cuts``, and the
    model-form term is re-estimated over them (:mod:`rtctl.compensation.uncertainty`).
    """
    fixed = dict(fixed or {})
    for k in fixed:
        if k not in PARAMS:
            raise CalibrationError(f"unknown parameter (known: {', '.join(PARAMS)})", field="--fix", value=k)
    notes: list[str] = []
    if prior is not None:
        if prior.covariance is None:
            raise InputError(
                "the prior cell has no covariance (an rtctl-cell/1 file): it cannot be weighed against "
                "a new cut; fit it again from its cut with this version",
                source=prior.source,
                field="covariance",
            )
        if plate:
            prior.check_plate(
                plate["height_mm"], plate["width_mm"], plate["material"], plate.get("coefficients")
            )
        for i, k in enumerate(PARAMS):
            if prior.covariance[i][i] == 0.0 and k not in fixed:
                fixed[k] = prior.params()[i]
                notes.append(f"{k} held at the prior's {fixed[k]:g} (the prior has no variance in it)")
    free = [k for k in PARAMS if k not in fixed]
    if not free:
        raise CalibrationError("every parameter is fixed: nothing to fit", field="--fix", value=fixed)
    base = model_for(CellCompliance())
    g = base.grid.geometry
    face = cut_band_face(planed_mm, geo, g, sources[0])
    p, n = face.plane, face.normal
    reg = register_on_band(planed_mm, milled_mm, raw_band_z_mm(geo, g), min_width_mm=MIN_COVER * g.width_mm)
    depth = (milled_mm - p.centroid_mm) @ n - reg.correction_mm(milled_mm)
    x_part = milled_mm[:, 0] - geo.plate_start_x_mm
    z_part = milled_mm[:, 2] - geo.vise_z_mm
    check_on_plate(x_part, z_part, g, sources[1])
    gx, gz = base.grid.x_mm, base.z_mm
    on = (x_part >= gx[0]) & (x_part <= gx[-1]) & (z_part >= gz[0]) & (z_part <= gz[-1])
    span_x = np.ptp(x_part[on]) if on.any() else 0.0
    span_z = np.ptp(z_part[on]) if on.any() else 0.0
    if span_x < MIN_COVER * g.width_mm or span_z < MIN_COVER * g.axial_depth_mm:
        raise PointCloudError(
            f"the milled scan does not cover the face: it spans {span_x:.1f} mm of the "
            f"{g.width_mm:g} mm plate and {span_z:.1f} mm of the {g.axial_depth_mm:g} mm cut "
            f"(at least {MIN_COVER:.0%} of each is needed), part-frame x "
            f"{x_part.min():.1f}..{x_part.max():.1f}, z {z_part.min():.1f}..{z_part.max():.1f} mm",
            source=sources[1],
        )
    # Outliers of the milled face: the robust plane of the cut band's points decides.
    inl = fit_plane(milled_mm[on], sources[1]).inliers
    assert inl is not None
    n_rejected = int((~inl).sum())
    idx = np.flatnonzero(on)[inl]
    region = (
        (max(float(x_part[idx].min()), gx[0]), min(float(x_part[idx].max()), gx[-1])),
        (max(float(z_part[idx].min()), gz[0]), min(float(z_part[idx].max()), gz[-1])),
    )
    bx, bz, bd, bn = bins(x_part[idx], z_part[idx], depth[idx], region)
    # The programmed depth on a trial cell's model: past the scan's plane it is the same on every
    # cell; past the planing pass it carries that pass's spring-back on the trial cell.
    if planing is None:
        scan_prog = programmed_depth_mm(path, geo, face, gx, gz)

        def programmed(m: SurfaceModel) -> FloatArray:
            return scan_prog
    else:
        pass_, past_planing = planing, planing.relative_mm(path, geo, gx, gz)

        def programmed(m: SurfaceModel) -> FloatArray:
            return past_planing + pass_.springback_mm(m)

    prog = programmed(base)  # on the rigid cell: for the plausibility check only
    pts = np.stack([bx, bz], axis=1)
    prog_at = np.asarray(RegularGridInterpolator((gx, gz), prog)(pts))
    w = bn / bn.sum()
    check_same_plate(
        g,
        float(w @ prog_at),
        float(prog_at.max()),
        float(w @ bd),
        base.desired_doc_mm,
        sources,
    )
    weight = np.sqrt(bn / bn.mean())
    scale = np.array([SCALE[k] for k in free])

    def cell_of(u: FloatArray) -> CellCompliance:
        vals = dict(fixed)
        vals.update({k: float(u[i]) * SCALE[k] for i, k in enumerate(free)})
        return CellCompliance(vals[PARAMS[0]], vals[PARAMS[1]], plate=plate or {})

    def predicted(u: FloatArray) -> FloatArray:
        m = model_for(cell_of(np.maximum(u, 0.0)))
        d = m.predict(programmed(m)).depth_mm
        return np.asarray(RegularGridInterpolator((gx, gz), d)(pts))

    fi = [PARAMS.index(k) for k in free]
    if prior is not None:
        assert prior.covariance is not None
        u0 = np.array([prior.params()[i] for i in fi]) / scale
        cov0 = np.array(prior.covariance)[np.ix_(fi, fi)] / np.outer(scale, scale)
        lam0 = np.linalg.inv(cov0)
        chol0 = np.linalg.cholesky(lam0)  # Λ0 = C Cᵀ: the prior's rows are Cᵀ (u - u0)
    else:
        u0, lam0, chol0 = np.ones(len(free)), np.zeros((len(free), len(free))), None
    s_bins = float(prior.fit.get("rms_residual_mm", 0.01)) if prior is not None else 0.01

    def resid(u: FloatArray) -> FloatArray:
        r = (predicted(u) - bd) * weight / s_bins
        return r if chol0 is None else np.concatenate([r, chol0.T @ (u - u0)])

    x0 = np.maximum(u0, 1e-6)
    dof = max(1, bd.size - len(free))
    for _ in range(2 if prior is not None else 1):  # the second pass with s² from the first's bins
        res = least_squares(resid, x0=x0, bounds=(0.0, np.inf), x_scale=1.0, diff_step=1e-3)
        r_bins = (predicted(res.x) - bd) * weight
        s_bins, x0 = max(math.sqrt(float(r_bins @ r_bins) / dof), 1e-6), res.x
    u = res.x
    jac = _jacobianbins(predicted, u, weight)
    r_bins = (predicted(u) - bd) * weight
    s2 = s_bins**2
    jtj = jac.T @ jac
    sens = np.sqrt(np.mean(jac**2, axis=0))  # mm of face per unit (scaled) parameter, RMS
    if prior is None and (np.linalg.cond(jtj) > 1e12 or np.any(sens < 1e-9)):
        weak = [free[i] for i in range(len(free)) if sens[i] < 1e-9] or free
        raise CalibrationError(
            "this cut cannot identify " + ", ".join(weak) + ": the measured face does not change with it "
            "(no cutting force, or the scan misses the heights that tell the terms apart); "
            "cut deeper or scan more of the face, or fix it with --fix NAME=VALUE",
            source=sources[1],
            field=weak[0],
        )
    info = jtj / s2  # what the scan's own scatter tells
    # A cut's face can also be off as a whole, by the model-form term σ_m (a registration offset,
    # cut-to-cut scatter, what the model lacks): an error the bins share, which the fit passes on
    # to the parameters by ``a = Jᵀ v / s²`` (v: the bins' weights).  Covariance of the estimate
    # (prior included): A⁻¹ (H + σ_m² a aᵀ + Λ0) A⁻¹ with A = H + Λ0.
    sig_m = (prior.model_form if prior is not None else PRIOR).sigma_mm
    a_off = jac.T @ weight / s2
    cov_scan = np.linalg.inv(info + lam0)  # identified is what the scan's scatter pins down
    cov = cov_scan @ (info + sig_m**2 * np.outer(a_off, a_off) + lam0) @ cov_scan
    sig_u = np.sqrt(np.diag(cov))
    corr = float(cov[0, 1] / (sig_u[0] * sig_u[1])) if len(free) == 2 else 0.0
    # What 1 σ of a parameter does to the number the plan is made of: the face's mean error.
    dmean = w @ (jac / weight[:, None])
    effect = np.sqrt(np.diag(cov_scan)) * np.abs(dmean)
    sigma = {k: float(sig_u[i]) * SCALE[k] for i, k in enumerate(free)}
    effect_mm = {k: float(effect[i]) for i, k in enumerate(free)}
    bad = [k for k in free if effect_mm[k] > identify_tol_mm]
    if bad:
        raise CalibrationError(
            "this cut cannot identify "
            + ", ".join(f"{k} (1 σ moves the predicted part error {effect_mm[k]:.4f} mm)" for k in bad)
            + f", more than {identify_tol_mm:g} mm"
            + (f"; the two terms are correlated {corr:+.2f}" if len(free) == 2 else "")
            + ": scan more of the face's height, or fix it with --fix NAME=VALUE",
            source=sources[1],
            field=bad[0],
        )
    for k in fixed:
        if not any(k in note for note in notes):
            notes.append(f"{k} fixed at {fixed[k]:g} by the user")
    pred = predicted(u)
    measured = float(base.desired_doc_mm - w @ bd)
    predicted_mm = float(base.desired_doc_mm - w @ pred)
    # This cut in the linearised information form (uncertainty.CutRecord), physical units.
    full = np.zeros((2, 2))
    full[np.ix_(fi, fi)] = cov * np.outer(scale, scale)
    full = 0.5 * (full + full.T)  # symmetric to the last bit, as the file reader checks
    h_phys, eta_phys, grad_phys = np.zeros((2, 2)), np.zeros(2), np.zeros(2)
    h_phys[np.ix_(fi, fi)] = info / np.outer(scale, scale)
    eta_phys[fi] = (info @ u - jac.T @ r_bins / s2) / scale
    off_phys = np.zeros(2)
    off_phys[fi] = a_off / scale
    grad_phys[fi] = -dmean / scale
    fitted = cell_of(u)
    prior_pred = prior_half = None
    if prior is not None:
        assert prior.covariance is not None
        prior_pred = float(base.desired_doc_mm - w @ predicted(u0))
        sp = float(grad_phys @ np.array(prior.covariance) @ grad_phys)
        prior_half = half_width_mm(math.sqrt(max(sp, 0.0)), prior.model_form)
    record = CutRecord(
        thickness_mm=float(thickness_mm if thickness_mm is not None else g.thickness_mm),
        milled=sources[1],
        measured_error_mm=measured,
        predicted_error_mm=predicted_mm,
        params_at=fitted.params(),
        gradient_mm=(float(grad_phys[0]), float(grad_phys[1])),
        information=((float(h_phys[0, 0]), float(h_phys[0, 1])), (float(h_phys[1, 0]), float(h_phys[1, 1]))),
        eta=(float(eta_phys[0]), float(eta_phys[1])),
        offset_information=(float(off_phys[0]), float(off_phys[1])),
        prior_predicted_mm=prior_pred,
        prior_interval_mm=prior_half,
    )
    cuts = [*(prior.cuts if prior is not None else ()), record]
    mf, loo = model_form(cuts, (SCALE[PARAMS[0]], SCALE[PARAMS[1]]))
    cell = CellCompliance(
        fitted.vise_rad_per_n_mm,
        fitted.translational_mm_per_n,
        plate=dict(plate or {}),
        covariance=((float(full[0, 0]), float(full[0, 1])), (float(full[1, 0]), float(full[1, 1]))),
        model_form=mf,
        cuts=tuple(cuts),
    )
    return CellFit(
        cell=cell,
        sigma={**sigma, **dict.fromkeys(fixed, 0.0)},
        effect_sigma_mm={**effect_mm, **dict.fromkeys(fixed, 0.0)},
        correlation=corr,
        fixed=fixed,
        rms_residual_mm=float(np.sqrt(np.sum(w * (pred - bd) ** 2))),
        n_points=int(idx.size),
        n_bins=int(bd.size),
        measured_error_mm=measured,
        predicted_error_mm=predicted_mm,
        notes=notes,
        n_rejected=n_rejected,
        registration=reg,
        prior_predicted_mm=prior_pred,
        prior_interval_mm=prior_half,
        loo=loo,
        interval_mm=half_width_mm(math.sqrt(max(float(grad_phys @ full @ grad_phys), 0.0)), mf),
    )


def _jacobianbins(predicted: Any, u: FloatArray, weight: FloatArray) -> FloatArray:
    """d(weighted bin depth)/du by central differences (the solver's own Jacobian is of the
    prior-augmented residual at its last step, not at the answer)."""
    cols = []
    for i in range(u.size):
        h = 1e-3 * max(1.0, abs(float(u[i])))
        up, dn = u.copy(), u.copy()
        up[i] += h
        dn[i] = max(dn[i] - h, 0.0)
        cols.append((predicted(up) - predicted(dn)) * weight / (up[i] - dn[i]))
    return np.stack(cols, axis=1)
