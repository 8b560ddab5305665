"""Mechanistic force model: closed forms, the thesis's force shape, runout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl.compensation.forces import force_at_engagement, simulate
from rtctl.compensation.materials import THESIS_PEAK_SINGLE_FLUTE_FY_N, CuttingCoefficients
from rtctl.compensation.tooling import CutConditions, EndMill

K = CuttingCoefficients(700.0, 210.0, 150.0, 20.0, 25.0, 2.0)


def test_mean_force_matches_the_closed_form_of_the_linear_model() -> None:
    # Mean over a revolution of each disk is the same for any helix, so for up milling
    # mean Fy = N a / (2 pi) [Kre sin k - Kte (1 - cos k) + c (Krc sin^2 k / 2 - Ktc (k/2 - sin 2k / 4))].
    tool, cut = EndMill(), CutConditions(radial_depth_mm=3.0, mode="up")
    h = simulate(tool, cut, K, n_angle=2880, disk_mm=0.05)
    k = math.acos(1 - 2 * 3.0 / 25.4)
    c = cut.feed_per_tooth_mm(tool)
    n_a = 4 * 35.0 / (2 * math.pi)
    fy = n_a * (
        K.kre_n_mm * math.sin(k)
        - K.kte_n_mm * (1 - math.cos(k))
        + c * (K.krc_n_mm2 * math.sin(k) ** 2 / 2 - K.ktc_n_mm2 * (k / 2 - math.sin(2 * k) / 4))
    )
    assert h.fy_n.mean() == pytest.approx(fy, rel=2e-3)
    # Torque: R * mean Ft = R N a / (2 pi) (Kte k + Ktc c (1 - cos k)).
    torque = 12.7e-3 * n_a * (K.kte_n_mm * k + K.ktc_n_mm2 * c * (1 - math.cos(k)))
    assert h.torque_nm.mean() == pytest.approx(torque, rel=2e-3)
    assert h.power_w.mean() == pytest.approx(torque * 1000 * 2 * math.pi / 60, rel=2e-3)


def test_thesis_cut_force_shape_matches_the_thesis() -> None:
    # §4.2 (41 mm/min): mean radial force 166.79 N, min 164.51, max 174.82, single flute 164.73.
    # The coefficients differ from the thesis's (unpublished) ones, so compare the ratios.
    h = simulate(EndMill(), CutConditions(feed_mm_min=41.0), n_angle=1440, disk_mm=0.05)
    mean = h.fy_n.mean()
    assert h.fy_n.min() / mean == pytest.approx(164.51 / 166.79, abs=0.01)
    assert h.fy_n.max() / mean == pytest.approx(174.82 / 166.79, abs=0.01)
    assert h.single_flute_fy_n().max() / mean == pytest.approx(164.73 / 166.79, abs=0.01)


def test_one_flute_cuts_for_the_engagement_angle_and_two_overlap() -> None:
    h = simulate(EndMill(), CutConditions(), n_angle=3600, disk_mm=0.05)
    step = 360 / 3600
    assert np.count_nonzero(h.single_flute_fy_n() > 0) * step == pytest.approx(114.1, abs=0.3)
    both = (h.dfy_n[:, 0, :].sum(axis=1) > 0) & (h.dfy_n[:, 1, :].sum(axis=1) > 0)
    assert np.count_nonzero(both) * step == pytest.approx(24.1, abs=0.3)


def test_force_pushes_the_wall_away_in_climb_and_up_milling() -> None:
    for mode in ("climb", "up"):
        h = simulate(EndMill(), CutConditions(mode=mode), n_angle=360)
        assert h.fy_n.min() > 0


def test_height_profile_is_zero_off_the_cut_and_flat_in_full_engagement() -> None:
    h = simulate(EndMill(), CutConditions(), n_angle=1440, disk_mm=0.05)
    f = h.height_profile_n(np.array([-1.0, 0.0, 10.0, 17.5, 25.0, 35.0, 36.0]))
    assert f[0] == 0 and f[1] == 0 and f[-2] == 0 and f[-1] == 0
    assert f[2] == pytest.approx(f[3], rel=0.01) == pytest.approx(f[4], rel=0.01)
    assert f[2] == pytest.approx(h.single_flute_fy_n().max(), rel=0.01)


def test_runout_loads_flutes_unequally() -> None:
    base = simulate(EndMill(), CutConditions(), K, n_angle=720)
    run = simulate(EndMill(runout_mm=0.003, runout_phase_deg=0.0), CutConditions(), K, n_angle=720)
    peaks = [run.dfy_n[:, k, :].sum(axis=1).max() for k in range(4)]
    even = [base.dfy_n[:, k, :].sum(axis=1).max() for k in range(4)]
    assert max(even) - min(even) < 1e-6
    # Offset toward flute 0: radii R + rho (1, 0, -1, 0); flute k removes r_k - r_(k+1) extra,
    # i.e. +rho for flutes 0 and 1, -rho for flutes 2 and 3.
    assert min(peaks[0], peaks[1]) > max(peaks[2], peaks[3]) + 1.0


def test_a_runout_larger_than_the_chip_takes_flutes_out_and_moves_their_chips_to_the_next() -> None:
    # The thesis cut (0.0205 mm per tooth, 1 mm radial: chips of at most 8 µm) with 0.015 mm of
    # runout toward flute 1, radii R + rho (0, 1, 0, -1): flutes 0 and 3 (r_k - r_(k+1) = -rho)
    # pass inside the surface and cut nothing; flute 1 removes what they left.  The material
    # removed is the same, so without edge terms the linear model's mean forces do not move.
    k = CuttingCoefficients(700.0, 210.0, 150.0, 0.0, 0.0, 0.0)
    base = simulate(EndMill(), CutConditions(), k, n_angle=1440)
    run = simulate(EndMill(runout_mm=0.015, runout_phase_deg=90.0), CutConditions(), k, n_angle=1440)
    per_flute = [float(np.abs(run.dfy_n[:, f, :]).sum()) for f in range(4)]
    assert per_flute[0] == per_flute[3] == 0.0
    assert per_flute[1] > 5 * per_flute[2] > 0.0
    assert run.fy_n.mean() == pytest.approx(base.fy_n.mean(), rel=1e-6)
    assert run.fx_n.mean() == pytest.approx(base.fx_n.mean(), rel=1e-6)


def test_force_at_engagement_summary() -> None:
    s = force_at_engagement(1.0, 35.0, 41.0, 1000.0, material="6061-T6-thesis", n_angle=1440)
    assert s.peak_single_flute_fy_n == pytest.approx(THESIS_PEAK_SINGLE_FLUTE_FY_N, rel=0.01)
    assert 0 < s.centre_height_mm < 35
    assert s.mean_power_w > 0
