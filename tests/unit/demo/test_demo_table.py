"""The demo's printed table: the numbers of the run, and a plain word where a plan made it worse."""

from __future__ import annotations

from typing import Any

import pytest

from rtctl.demo.experiment import STRATEGIES
from rtctl.demo.run import print_summary


def summary(errors_mm: dict[str, float | None]) -> dict[str, Any]:
    e_none = errors_mm["none"]
    assert e_none is not None
    row: dict[str, Any] = {"thickness_mm": 3.0}
    for n in STRATEGIES:
        e = errors_mm.get(n)
        row[n] = {
            "programmed_doc_mm": None if e is None else 1.2,
            "error_mm": e,
            "improvement_pct": None if n == "none" or e is None else (1 - abs(e) / abs(e_none)) * 100,
        }
    return {"table": {"rows": [row]}, "loop": [], "feed_scale": 1.0, "wall_s": 1.0}


def test_plans_worse_than_none_are_named_with_the_reason(capsys: pytest.CaptureFixture[str]) -> None:
    errors = {"none": 0.244, "data-driven": -0.017, "rigid": None, "compliant": -0.372}
    print_summary(summary(errors | {"compliant + angle": 0.1}))
    out = capsys.readouterr().out
    assert "+0.244" in out and "-0.372" in out and " -52.5 %" in out
    # Each row says whose method it is.
    assert next(x for x in out.splitlines() if " compliant  " in x).split()[2:5] == ["thesis", "ch.", "4"]
    assert "not compensable" in out  # the rigid plan's cell
    line = next(x for x in out.splitlines() if x.startswith("Worse than no compensation"))
    assert "3 mm compliant," not in line and "3 mm compliant." in line  # not "compliant + angle"
    assert "column's largest deflection" in line


def test_no_note_when_every_plan_improves(capsys: pytest.CaptureFixture[str]) -> None:
    print_summary(summary(dict.fromkeys(STRATEGIES, 0.05) | {"none": 0.2}))
    assert "Worse than no compensation" not in capsys.readouterr().out
