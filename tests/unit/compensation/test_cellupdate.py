"""The cell learns from every cut (calibrate-cell --prior) and says how sure it is (90 % intervals).

The scans are synthetic, made from the planner's own SurfaceModel with known cell parameters, the
scanner's noise and, where said, a known model-form error (a whole-face offset drawn per cut): these
test the fitting and the interval machinery, not the physics.  Whether the planner's model holds
for a cell with physics of its own is the twin's test (the lead's), not this one.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from rtctl.compensation.cell import CellCompliance, load_cell, parse_cell, save_cell
from rtctl.compensation.cellfit import fit_cell
from rtctl.compensation.cutscan import CutGeometry, planed_face, programmed_depth_mm
from rtctl.compensation.pathout import compensated_path
from rtctl.compensation.planner import PlanInputs, PlanResult
from rtctl.compensation.predictive import Plate, build_plate, plate_keys
from rtctl.compensation.uncertainty import PRIOR_SIGMA_MM, t_factor
from rtctl.demo.experiment_plans import PlatePredictor
from rtctl.errors import InputError, PointCloudError
from rtctl.examples import TIP_Z_MM, thesis_cut_path
from rtctl.path import ToolPath

from .conftest import FAST

pytestmark = pytest.mark.slow  # a module fixture of several seconds: the full suite's

TRUE = CellCompliance(vise_rad_per_n_mm=1.8e-6, translational_mm_per_n=1e-4)
WHERE = CutGeometry(plate_start_x_mm=1500.0, vise_z_mm=TIP_Z_MM - 10.0, tool_radius_mm=12.7)
X, Z = (a.ravel() for a in np.meshgrid(np.arange(2.0, 48.0, 2.0), np.arange(11.0, 44.0, 2.0), indexing="ij"))
BASE = np.stack([X + WHERE.plate_start_x_mm, np.zeros_like(X), Z + WHERE.vise_z_mm], axis=1)
FACE = planed_face(BASE + np.array([0.0, 1e-4, 0.0]) * np.sin(np.arange(X.size))[:, None], "nominal")


@pytest.fixture(scope="module")
def plate(plans: dict[float, PlanResult]) -> Plate:
    # The session's FE grid of the 6 mm plate (the grid depends on the plate's geometry and elastic
    # constants only): no FE build here.
    inputs = PlanInputs(thickness_mm=6.0, material="6061-T6-thesis", **FAST)  # type: ignore[arg-type]
    return build_plate(inputs, plans[6.0].grid)


def cut_scans(
    plate: Plate,
    cell: CellCompliance,
    path: ToolPath,
    rng: np.random.Generator,
    *,
    noise_mm: float = 0.01,
    model_form_mm: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Planed and milled scans of the cut ``path`` leaves with ``cell`` (+ a whole-face offset)."""
    prog = programmed_depth_mm(path, WHERE, FACE, plate.grid.x_mm, plate.grid.z_mm)
    m = plate.model(cell)
    depth = RegularGridInterpolator((m.grid.x_mm, m.grid.z_mm), m.predict(prog).depth_mm)(np.stack([X, Z], 1))
    off = rng.normal(0.0, model_form_mm) if model_form_mm else 0.0
    planed = BASE + np.array([0, 1, 0]) * rng.normal(0, noise_mm, X.size)[:, None]
    milled = BASE + np.array([0, 1, 0]) * (depth + off + rng.normal(0, noise_mm, X.size))[:, None]
    return planed, milled


def compensated(rng: np.random.Generator) -> ToolPath:
    return compensated_path(
        thesis_cut_path(1.0), static_y_mm=rng.uniform(0.0, 0.3), tilt_deg=rng.uniform(0, 0.3)
    )


def test_a_second_cut_shrinks_the_covariance_and_moves_the_estimate_toward_its_data(plate: Plate) -> None:
    rng = np.random.default_rng(1)
    keys = plate_keys(plate.inputs)
    first = fit_cell(
        plate.model,
        *cut_scans(plate, TRUE, thesis_cut_path(1.0), rng, noise_mm=0.03),
        thesis_cut_path(1.0),
        WHERE,
        plate=keys,
    )
    # The second cut, compensated (an offset and a tilt), on a cell that is stiffer in the vise and
    # softer in the spindle than the first cut said.
    other = CellCompliance(1.2e-6, 1.6e-4)
    path = compensated_path(thesis_cut_path(1.0), static_y_mm=0.15, tilt_deg=0.25)
    second = fit_cell(
        plate.model,
        *cut_scans(plate, other, path, rng, noise_mm=0.03),
        path,
        WHERE,
        plate=keys,
        prior=first.cell,
    )
    c1, c2 = np.array(first.cell.covariance), np.array(second.cell.covariance)
    assert np.all(np.diag(c2) < np.diag(c1)) and np.linalg.det(c2) < np.linalg.det(c1)
    scale = np.array([1e-6, 1e-3])
    d1 = np.linalg.norm((np.array(first.cell.params()) - other.params()) / scale)
    d2 = np.linalg.norm((np.array(second.cell.params()) - other.params()) / scale)
    assert d2 < 0.7 * d1
    assert len(second.cell.cuts) == 2 and second.prior_predicted_mm is not None
    # The prior predicted the second cut out of sample, before seeing it; the report says so.
    rep = second.as_dict()
    assert rep["prior_prediction"]["interval_mm"] > 0 and rep["n_cuts"] == 2
    assert rep["leave_one_out_inside"]["of"] == 2


def test_cell_file_keeps_covariance_model_form_and_cuts(plate: Plate, tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    fit = fit_cell(
        plate.model,
        *cut_scans(plate, TRUE, thesis_cut_path(1.0), rng),
        thesis_cut_path(1.0),
        WHERE,
        plate=plate_keys(plate.inputs),
    )
    f = tmp_path / "cell.toml"
    save_cell(fit.cell, f)
    back = load_cell(f)
    assert 'format = "rtctl-cell/2"' in f.read_text()
    assert np.allclose(back.covariance, fit.cell.covariance, rtol=1e-12)
    assert back.model_form == fit.cell.model_form and back.model_form.sigma_mm == PRIOR_SIGMA_MM
    assert (
        back.cuts == fit.cell.cuts and back.plate["coefficients"] == plate_keys(plate.inputs)["coefficients"]
    )
    bad = f.read_text().replace("covariance = [[", "covariance = [[-")
    with pytest.raises(InputError) as exc:
        parse_cell(bad, "bad.toml")
    assert exc.value.field == "covariance" and exc.value.source == "bad.toml"


def test_an_old_cell_file_plans_but_cannot_be_a_prior(plate: Plate) -> None:
    old = parse_cell(
        'format = "rtctl-cell/1"\nvise_rad_per_n_mm = 1.8e-6\ntranslational_mm_per_n = 1e-4\n', "old.toml"
    )
    assert old.covariance is None
    rng = np.random.default_rng(3)
    with pytest.raises(InputError) as exc:
        fit_cell(
            plate.model,
            *cut_scans(plate, TRUE, thesis_cut_path(1.0), rng),
            thesis_cut_path(1.0),
            WHERE,
            prior=old,
        )
    assert exc.value.field == "covariance" and exc.value.source == "old.toml"


def test_a_prior_from_another_fixture_or_force_set_is_refused(plate: Plate) -> None:
    rng = np.random.default_rng(4)
    keys = plate_keys(plate.inputs)
    scans = cut_scans(plate, TRUE, thesis_cut_path(1.0), rng)
    first = fit_cell(plate.model, *scans, thesis_cut_path(1.0), WHERE, plate=keys)
    for key, value in (("height_mm", 40.0), ("coefficients", "1/2/3/4")):
        prior = replace(first.cell, plate={**keys, key: value}, source="prior.toml")
        with pytest.raises(InputError) as exc:
            fit_cell(plate.model, *scans, thesis_cut_path(1.0), WHERE, plate=keys, prior=prior)
        assert exc.value.field == f"plate.{key}" and exc.value.source == "prior.toml"


@pytest.mark.parametrize(
    ("shift", "which", "needle"),
    [
        ((100.0, 0.0, 0.0), "milled", "not of this plate"),  # the scan of the next plate along
        ((0.0, -3.0, 0.0), "planed", "planed face is not this plate's"),  # a 3 mm thinner plate's face
        ((0.0, 3.0, 0.0), "milled", "not of this cut"),
    ],
)
def test_scans_of_another_plate_are_refused_naming_the_file(
    plate: Plate, shift: tuple[float, float, float], which: str, needle: str
) -> None:
    planed, milled = cut_scans(plate, TRUE, thesis_cut_path(1.0), np.random.default_rng(5))
    if which == "planed":
        planed = planed + np.array(shift)
    else:
        milled = milled + np.array(shift)
    with pytest.raises(PointCloudError, match=needle) as exc:
        fit_cell(plate.model, planed, milled, thesis_cut_path(1.0), WHERE, sources=("p.csv", "m.csv"))
    assert exc.value.source == ("p.csv" if which == "planed" else "m.csv")


def run_cell(plate: Plate, seed: int, n_cuts: int, model_form_mm: float) -> list[tuple[float, float, float]]:
    """One drawn cell cut ``n_cuts`` times (an uncompensated cut, then compensated ones), each cut
    predicted by the cell as fitted before it: (predicted, half-width, measured) per later cut."""
    rng = np.random.default_rng(seed)
    true = CellCompliance(rng.uniform(1e-6, 3e-6), rng.uniform(2e-5, 2e-4))
    prior, out = None, []
    for k in range(n_cuts):
        path = thesis_cut_path(1.0) if k == 0 else compensated(rng)
        fit = fit_cell(
            plate.model,
            *cut_scans(plate, true, path, rng, model_form_mm=model_form_mm),
            path,
            WHERE,
            prior=prior,
        )
        if fit.prior_predicted_mm is not None and fit.prior_interval_mm is not None:
            out.append((fit.prior_predicted_mm, fit.prior_interval_mm, fit.measured_error_mm))
        prior = fit.cell
    assert prior is not None
    run_cell.last = prior  # type: ignore[attr-defined]
    return out


def test_the_model_form_term_is_learned_from_the_cells_own_cuts(plate: Plate) -> None:
    run_cell(plate, seed=7, n_cuts=10, model_form_mm=0.03)
    cell: CellCompliance = run_cell.last  # type: ignore[attr-defined]
    mf = cell.model_form
    assert mf.n_cuts >= 8 and mf.dof == 3 + mf.n_cuts
    assert 0.018 < mf.sigma_mm < 0.045  # the prior said 0.0128; the cuts say ~0.03
    assert "leave-one-cut-out" in mf.source


@pytest.mark.slow
def test_intervals_cover_about_90_percent_of_later_cuts() -> None:
    """30 drawn cells x 5 later cuts, a 0.02 mm whole-face model-form error per cut (the prior
    assumes 0.0128 mm): the cells' own 90 % intervals, made before each cut, hold ~90 % of them."""
    inputs = PlanInputs(thickness_mm=6.0, material="6061-T6-thesis", **FAST)  # type: ignore[arg-type]
    plate = build_plate(inputs)
    res = [r for seed in range(30) for r in run_cell(plate, seed, 6, 0.02)]
    inside = float(np.mean([abs(m - p) <= h for p, h, m in res]))
    print(f"coverage {inside:.3f} of {len(res)} later cuts")
    assert len(res) == 150
    assert 0.82 <= inside <= 0.97, inside


def test_predictor_gives_every_path_an_interval_and_the_plans_a_target(plate: Plate) -> None:
    rng = np.random.default_rng(8)
    planed, milled = cut_scans(plate, TRUE, thesis_cut_path(1.0), rng)
    fit = fit_cell(plate.model, planed, milled, thesis_cut_path(1.0), WHERE, plate=plate_keys(plate.inputs))
    pred = PlatePredictor(plate.inputs, plate.grid, fit.cell, planed, thesis_cut_path(1.0))
    path = compensated_path(thesis_cut_path(1.0), static_y_mm=0.1)
    st = pred.predict(path)
    iv = st.interval
    assert iv.sigma_param_mm > 0 and iv.sigma_model_mm == PRIOR_SIGMA_MM
    assert st.interval_mm == pytest.approx(t_factor(3.0) * math.hypot(iv.sigma_param_mm, iv.sigma_model_mm))
    # The same cell's scan of that cut (no model-form error): inside.
    _, milled2 = cut_scans(plate, TRUE, path, rng)
    from rtctl.compensation.measure import analyse_cut

    assert st.inside(analyse_cut(planed, milled2, 1.0).error_mm)
    p, ppath = pred.plan("predictive spatial + angle")
    assert p.interval is not None and abs(p.prediction.stats.error_mm) < 1e-3  # the target
    assert ppath.provenance["interval_mm"] == pytest.approx(p.interval.interval_mm)
    assert p.summary()["target_mm"] == pytest.approx(p.prediction.stats.error_mm)


def test_plan_model_states_the_prediction_its_interval_and_the_cells_record(
    plate: Plate, capsys: pytest.CaptureFixture[str]
) -> None:
    from rtctl.compensation.cli_predictive import print_result
    from rtctl.compensation.predictive import predictive_plans

    rng = np.random.default_rng(10)
    first = fit_cell(
        plate.model, *cut_scans(plate, TRUE, thesis_cut_path(1.0), rng), thesis_cut_path(1.0), WHERE
    )
    path = compensated(rng)
    second = fit_cell(plate.model, *cut_scans(plate, TRUE, path, rng), path, WHERE, prior=first.cell)
    r = predictive_plans(plate, second.cell, ("static",))
    rep = r.report()
    none, static = rep["predicted_none"], rep["plans"]["static"]  # type: ignore[index]
    assert none["interval_mm"] > 0 and none["predicted_mm"] == none["error_mm"]
    assert abs(static["target_mm"]) < 1e-5 and static["interval_mm"] > 0
    assert rep["cell_track_record"]["before_cut"] == {"inside": 1, "of": 1}  # type: ignore[index]
    print_result(r, "static")
    out = capsys.readouterr().out
    assert "(90 %)" in out and "target error" in out and "1 of 1 later cuts measured inside" in out


def test_calibrate_cell_registers_the_milled_scan_on_the_raw_band(plate: Plate) -> None:
    """Scans that also see the raw face below the cut (part z 6..8.5 mm, never cut), each with its
    own registration offset along the normal: the fit takes the milled scan's out there."""
    rng = np.random.default_rng(11)
    planed, milled = cut_scans(plate, TRUE, thesis_cut_path(1.0), rng)
    xb, zb = (
        a.ravel() for a in np.meshgrid(np.arange(2.0, 48.0, 1.0), np.arange(6.0, 8.6, 0.5), indexing="ij")
    )
    band = np.stack([xb + WHERE.plate_start_x_mm, np.zeros_like(xb), zb + WHERE.vise_z_mm], axis=1)
    noise = lambda n: np.array([0, 1, 0]) * rng.normal(0, 0.01, n)[:, None]  # noqa: E731
    planed_b = np.concatenate([planed, band + noise(len(band))]) + np.array([0.0, 0.012, 0.0])
    milled_b = np.concatenate([milled, band + noise(len(band))]) + np.array([0.0, -0.018, 0.0])
    truth = fit_cell(plate.model, planed, milled, thesis_cut_path(1.0), WHERE)
    reg = fit_cell(plate.model, planed_b, milled_b, thesis_cut_path(1.0), WHERE)
    assert reg.registration.method == "raw band"
    assert reg.registration.offset_mm == pytest.approx(-0.030, abs=0.003)
    assert reg.measured_error_mm == pytest.approx(truth.measured_error_mm, abs=0.004)
    # Without the band in the scans the offset lands in the measured error, and it says so.
    cut_only = fit_cell(
        plate.model,
        planed + np.array([0, 0.012, 0]),
        milled + np.array([0, -0.018, 0]),
        thesis_cut_path(1.0),
        WHERE,
    )
    assert cut_only.registration.method == "none"
    assert cut_only.measured_error_mm == pytest.approx(truth.measured_error_mm + 0.030, abs=0.002)


def test_calibrate_cell_survives_an_honest_scan(plate: Plate) -> None:
    """Outliers (2 % of the milled points 0.3..2 mm off), lost edges (the first and last 4 mm of
    the plate unseen) and a registration offset per scan, with the raw band seen: the same cell as
    from the clean scan, within a few of its standard deviations."""
    rng = np.random.default_rng(12)
    planed, milled = cut_scans(plate, TRUE, thesis_cut_path(1.0), rng)
    clean = fit_cell(plate.model, planed, milled, thesis_cut_path(1.0), WHERE)
    xb, zb = (
        a.ravel() for a in np.meshgrid(np.arange(2.0, 48.0, 1.0), np.arange(6.0, 8.6, 0.5), indexing="ij")
    )
    band = np.stack([xb + WHERE.plate_start_x_mm, np.zeros_like(xb), zb + WHERE.vise_z_mm], axis=1)
    planed_h = np.concatenate([planed, band]) + np.array([0.0, 0.02, 0.0])
    milled_h = np.concatenate([milled, band]) + np.array([0.0, -0.01, 0.0])
    bad = rng.choice(len(milled), len(milled) // 50, replace=False)
    milled_h[bad, 1] += rng.choice([-1.0, 1.0], bad.size) * rng.uniform(0.3, 2.0, bad.size)
    x_part = milled_h[:, 0] - WHERE.plate_start_x_mm
    milled_h = milled_h[(x_part > 4.0) & (x_part < 46.0)]
    honest = fit_cell(plate.model, planed_h, milled_h, thesis_cut_path(1.0), WHERE)
    assert honest.registration.method == "raw band" and honest.n_rejected >= 0.9 * bad.size
    assert honest.measured_error_mm == pytest.approx(clean.measured_error_mm, abs=0.005)
    for k in ("vise_rad_per_n_mm", "translational_mm_per_n"):
        assert abs(getattr(honest.cell, k) - getattr(clean.cell, k)) < 3 * clean.sigma[k], k
