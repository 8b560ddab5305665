"""What an experiment runs: its plans and where the cell is learnt (rtctl.demo.experiment)."""

from __future__ import annotations

import argparse

import pytest

from rtctl.demo import run as demo
from rtctl.demo.experiment import QUICK_STRATEGIES, STRATEGIES, ExperimentConfig
from rtctl.errors import RtctlError


def test_an_unknown_plan_is_refused_by_name() -> None:
    with pytest.raises(RtctlError, match=r"unknown plan\(s\) 'compliant\+angle'; known: none, data-driven"):
        ExperimentConfig(strategies=("none", "compliant+angle"))


def test_the_uncompensated_cut_is_always_made() -> None:
    # Every plan is judged against it, and the cell is learnt from it.
    assert ExperimentConfig(strategies=("rigid",)).strategies == ("none", "rigid")


def test_the_quick_plans_are_the_thesis_table_and_the_best_predictive_plan() -> None:
    assert set(QUICK_STRATEGIES) < set(STRATEGIES)
    assert {"data-driven", "rigid", "compliant"} <= set(QUICK_STRATEGIES)  # tables 4.7/4.8
    assert "predictive spatial + angle" in QUICK_STRATEGIES
    assert ExperimentConfig().calibration_thickness_mm is None  # the run's first plate


def test_a_non_positive_calibration_plate_is_refused(tmp_path: object) -> None:
    p = argparse.ArgumentParser()
    demo.add_arguments(p)
    args = p.parse_args(["--calibrate-on", "0", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--calibrate-on must be a thickness in mm > 0"):
        demo.run_demo(args)
