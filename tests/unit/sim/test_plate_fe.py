"""The twin's own FE wall (sim/plate_fe.py): converged on its own mesh, inside analytic bounds.

Both tests use the production mesh (``TetMesh()``); the refined one is 1.5x finer in every
direction (~80k dof: the slow part, ~30-50 s on 2 shared cores).
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from rtctl.sim.plate_fe import TetMesh, WallGeometry, WallModel, band_edges_mm

E_MPA, NU = 68900.0, 0.33
CONTACT_MM = 4.94  # the thesis cut's contact width (rtctl.compensation.tooling doctest)


@pytest.fixture(autouse=True)
def _quiet_skfem() -> None:
    logging.getLogger("skfem").setLevel(logging.WARNING)


def cut_load_response_mm(mesh: TetMesh, thickness_mm: float, x_mm: float) -> tuple[float, float]:
    """(top, face mean) deflection per N of a load spread evenly over the cut's height, tool at x."""
    w = WallModel(WallGeometry(thickness_mm), mesh, E_MPA, NU, CONTACT_MM)
    g = w.influence_mm_n(int(np.argmin(np.abs(w.x_mm - x_mm))))
    share = np.diff(band_edges_mm(w.z_mm)) / (w.z_mm[-1] - w.z_mm[0])  # 1 N, uniform per mm
    d = g @ share
    # face mean: the trapezoid mean over the cut's height (the heights are evenly spaced)
    return float(d[-1]), float(np.sum(share * d))


@pytest.mark.slow
def test_refining_the_twin_mesh_1_5x_changes_top_and_mean_deflection_by_under_2_percent() -> None:
    base = cut_load_response_mm(TetMesh(), 4.0, 25.0)
    fine = cut_load_response_mm(TetMesh().refined(1.5), 4.0, 25.0)
    change = [abs(f - b) / f for b, f in zip(base, fine, strict=True)]
    print(
        f"4 mm, tool at 25 mm: top {base[0]:.4e} -> {fine[0]:.4e} mm/N, mean {base[1]:.4e} -> {fine[1]:.4e}"
    )
    print(f"relative change: top {change[0]:.2%}, face mean {change[1]:.2%}")
    assert max(change) < 0.02
    assert fine[0] > base[0]  # a displacement FE model is too stiff: it converges from below


@pytest.mark.slow
def test_a_full_width_cantilever_plate_lies_between_plate_and_beam_bounds() -> None:
    # 50 x 45 x 4 mm, clamped along z = 0, 1 N of traction across the full width on the top band
    # [43.75, 45] mm, read at the top.  Euler-Bernoulli plane strain (the wide plate's bending
    # stiffness E t³ / 12 (1 - ν²) per mm) with the load at the band's bottom is a lower bound;
    # plane stress with Timoshenko shear and the load at the top an upper one.
    t, w, h = 4.0, 50.0, 45.0
    geo = WallGeometry(
        t, w, h, base_height_mm=0.0, base_thickness_mm=t, radial_depth_mm=1.0, axial_depth_mm=h
    )
    model = WallModel(geo, TetMesh(), E_MPA, NU, contact_width_mm=w)
    g = model.influence_mm_n(0)  # tool at the entry edge: nothing cut yet, a plain plate
    c = float(g[-1, -1])
    i = w * t**3 / 12
    a_low = float(band_edges_mm(model.z_mm)[-2])
    lower = (1 - NU**2) * a_low**2 * (3 * h - a_low) / (6 * E_MPA * i)
    upper = h**3 / (3 * E_MPA * i) + h / ((5 / 6) * E_MPA / (2 * (1 + NU)) * w * t)
    print(f"top compliance {c:.4e} mm/N, bounds [{lower:.4e}, {upper:.4e}]")
    assert lower < c < upper
    assert upper / lower < 1.3  # tight enough to mean something


def test_the_twin_wall_imports_nothing_of_the_planner_fe_model() -> None:
    # The point of the twin's own model (no inverse crime): plain data (materials, tooling) only.
    import ast
    from pathlib import Path

    import rtctl.sim.plate_fe as fe
    import rtctl.sim.twin_grid as tg

    for mod in (fe, tg):
        tree = ast.parse(Path(str(mod.__file__)).read_text())
        names = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        names |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        planner = {n for n in names if n.startswith("rtctl.compensation")}
        assert planner <= {"rtctl.compensation.materials", "rtctl.compensation.tooling"}, (mod, planner)


@pytest.mark.slow
def test_cholmod_and_superlu_give_the_same_wall(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    pytest.importorskip("sksparse.cholmod")
    w = WallModel(WallGeometry(4.0), TetMesh(), E_MPA, NU, CONTACT_MM)
    fast = w.influence_mm_n(5)
    monkeypatch.setitem(sys.modules, "sksparse.cholmod", None)  # import fails: the SuperLU path
    slow = w.influence_mm_n(5)
    assert np.abs(fast - slow).max() <= 1e-9 * np.abs(slow).max()
