"""Cut-to-cut variability (sim/variability.py): drawn amplitudes, redrawn per cut, thermal warm-up.

A dict stands in for a drawn cell (rtctl.sim.cells.CellTruth reads the same ``variability.*`` keys);
the twin's cuts with it are in test_fastcell.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from rtctl.errors import InputError
from rtctl.sim.variability import CutVariability, thermal_growth_mm, tracker_share


def truth(rep: float = 0.0, noise: float = 0.0, per_cut: float = 0.0, g_max: float = 0.0) -> dict[str, float]:
    return {
        "variability.robot_repeatability_mm": rep,
        "variability.tracker_noise_mm": noise,
        "variability.spindle_growth_mm_per_cut": per_cut,
        "variability.spindle_growth_max_mm": g_max,
    }


def offsets(v: CutVariability, xs: np.ndarray) -> np.ndarray:
    v.start_cut()
    return np.array([v.tool_offset_mm(float(x)) for x in xs])


def test_residual_has_the_drawn_amplitude_mostly_along_the_normal() -> None:
    v = CutVariability(truth(rep=0.01), seed=1)  # type: ignore[arg-type]
    xs = np.linspace(1500.0, 1550.0, 26)
    cuts = np.stack([offsets(v, xs) for _ in range(300)])  # (cut, x, axis)
    sd = cuts.std(axis=0).mean(axis=0)
    assert sd[1] == pytest.approx(0.01, rel=0.12)  # 1 sigma at any point, along Y
    assert sd[0] == pytest.approx(0.01 / 3, rel=0.15) and sd[2] == pytest.approx(0.01 / 3, rel=0.15)
    one = cuts[0, :, 1]
    assert np.abs(np.diff(one)).max() < 0.5 * np.ptp(one)  # smooth along the path, not white


def test_no_variability_no_offset() -> None:
    v = CutVariability(truth(), seed=3)  # type: ignore[arg-type]
    for _ in range(3):
        assert not offsets(v, np.linspace(1490.0, 1560.0, 15)).any()


def test_tracker_noise_through_the_loop() -> None:
    v = CutVariability(truth(noise=0.01), seed=2)  # type: ignore[arg-type]
    y = offsets(v, np.linspace(1500.0, 1550.0, 2001))[:, 1]
    assert y.std() == pytest.approx(0.01 * tracker_share(), rel=0.15)
    assert v.tracker_mm == pytest.approx(0.00158, rel=0.01)
    off = CutVariability(truth(noise=0.01), seed=2, tracker_noise=False)  # type: ignore[arg-type]
    assert not offsets(off, np.linspace(1500.0, 1550.0, 11)).any()


def test_spindle_grows_between_cuts_towards_saturation() -> None:
    v = CutVariability(truth(per_cut=0.004, g_max=0.02), seed=4)  # type: ignore[arg-type]
    g = []
    for _ in range(30):
        v.start_cut()
        g.append(abs(float(v.tool_offset_mm(1525.0)[1])))
    assert g[0] == 0.0 and g[1] == pytest.approx(thermal_growth_mm(1, 0.004, 0.02))
    assert np.all(np.diff(g) > 0) and g[-1] == pytest.approx(0.02, rel=0.01)


def test_same_seed_same_cuts_and_bad_values() -> None:
    a = CutVariability(truth(rep=0.01, noise=0.005), seed=9)  # type: ignore[arg-type]
    b = CutVariability(truth(rep=0.01, noise=0.005), seed=9)  # type: ignore[arg-type]
    xs = np.linspace(1500.0, 1550.0, 5)
    assert np.array_equal(offsets(a, xs), offsets(b, xs))
    with pytest.raises(InputError, match="repeatability_mm"):
        CutVariability(truth(rep=-1.0))  # type: ignore[arg-type]


def test_each_plate_of_a_cell_has_its_own_cuts() -> None:
    """Cut k of the 5 mm plate is not cut k of the 6 mm one: a planner fitted on one plate must not
    find the same robot residual waiting on the next."""
    xs = np.linspace(1500.0, 1550.0, 5)
    six = CutVariability(truth(rep=0.01), seed=9, plate_mm=6.0)  # type: ignore[arg-type]
    five = CutVariability(truth(rep=0.01), seed=9, plate_mm=5.0)  # type: ignore[arg-type]
    for _ in range(3):
        a, b = offsets(six, xs), offsets(five, xs)
        assert np.abs(a - b).max() > 1e-4
