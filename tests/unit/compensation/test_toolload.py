"""The planner's force on the tool along the thesis cut: the arm deflects under it without a tracker."""

from __future__ import annotations

import numpy as np
import pytest

from rtctl.compensation.forces import force_at_engagement
from rtctl.compensation.materials import get_material
from rtctl.compensation.tooling import CutConditions, EndMill
from rtctl.compensation.toolload import tool_force_n
from rtctl.errors import InputError
from rtctl.examples import PLATE_X_MM, thesis_cut_path

COEF = get_material("6061-T6").coefficients


def test_the_force_is_the_parts_reaction_over_the_plate_and_nothing_in_air() -> None:
    pts = thesis_cut_path(1.0, step_mm=0.5).points_mm_deg[:, :3]
    tool, cut = EndMill(), CutConditions()
    f = tool_force_n(pts, PLATE_X_MM, tool, cut, COEF)
    s = force_at_engagement(1.0, 35.0, 82.0, 1000.0, tool=tool, material=COEF)
    x = pts[:, 0]
    middle = (x > PLATE_X_MM[0] + 5) & (x < PLATE_X_MM[1] - 5)
    # On the tool: pushed off the wall (-Y, the wall's material is on +Y), by the part's reaction.
    assert np.allclose(f[middle], -np.array([s.mean_fx_n, s.mean_fy_n, s.mean_fz_n]))
    assert np.all(f[middle, 1] < -50.0)
    outside = (x < PLATE_X_MM[0] - 5) | (x > PLATE_X_MM[1] + 5)  # the arc: 2 sqrt(d (2r - d)) = 9.9 mm
    assert np.all(f[outside] == 0.0)
    # The contact arc enters and leaves over its length: half the force at the plate's ends.
    ends = np.isin(x, PLATE_X_MM)
    assert np.allclose(f[ends], 0.5 * f[middle][0])


def test_a_path_that_does_not_run_along_plus_x_is_refused() -> None:
    pts = thesis_cut_path(1.0).points_mm_deg[::-1, :3]
    with pytest.raises(InputError, match="along \\+X"):
        tool_force_n(pts, PLATE_X_MM, EndMill(), CutConditions(), COEF)
