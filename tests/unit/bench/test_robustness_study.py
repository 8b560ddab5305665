"""The robustness study end to end on one drawn cell in the fast physics mode (slow: ~1 min).

Also where the 5 mm plate is cut in the tests (tests/hil/test_twin.py cuts 6 and 3 mm in the
real-time cell, tests/hil/test_demo_script.py 4 mm): here the study's protocol runs at 5 mm on the
same twin, stepped without the 4 ms loop.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from rtctl.bench.robustness import JSON_NAME, run_study, summarize, write_json
from rtctl.bench.robustness_cell import NO_TRACKER, PLANS, StudyConfig
from rtctl.bench.robustness_report import write_html
from rtctl.plan_cache import default_cache_dir

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[StudyConfig, list[dict]]:
    work = tmp_path_factory.mktemp("study")
    cfg = StudyConfig(workdir=str(work), cache_dir=str(default_cache_dir()), thicknesses_mm=(5.0,))
    return cfg, run_study([3], cfg, workers=1)


def test_one_cell_runs_every_plan_of_the_protocol(study: tuple[StudyConfig, list[dict]]) -> None:
    _, cells = study
    (cell,) = cells
    plans = [p["plan"] for p in cell["thicknesses"]["5"]["plans"]]
    assert plans == list(PLANS)  # all eight, in the protocol's order
    none = cell["thicknesses"]["5"]["plans"][0]
    assert 0.05 < none["error_mm"] < 0.5  # the wall bends away: it is left thick (thesis table 3.1: 0.17)
    assert cell["truth"]["seed"] == 3  # the drawn truth is reported, for the report
    # The planner's runout is the dial's reading of the drawn one (within a few µm), not the truth.
    dial, tool = cell["dial"], cell["truth"]["values"]["tool"]
    assert len(dial["dial_mm"]) == 4 and dial["runout_mm"] != tool["runout_mm"]
    assert dial["runout_mm"] == pytest.approx(tool["runout_mm"], abs=0.005)
    for p in cell["thicknesses"]["5"]["plans"]:
        if p["error_mm"] is not None:
            assert p["interval_mm"] is not None and p["interval_mm"] > 0  # stated before the cut
    # Without the tracker (the robot's error planned out from a local calibration, the arm's
    # identified stiffness and the calibration cut's force), near the tracker-guided cut: the
    # robot's own error is ~1 mm and the arm's deflection ~0.3 mm.  This cell's 5 mm plate is
    # 0.014 mm from it; the goal (0.02 mm) is measured over drawn cells by `rtctl bench robustness`
    # (its P90 is 0.018-0.023 mm, its worst cells 0.026-0.046 mm: a bound of 0.02 here could fail).
    errors = {p["plan"]: p["error_mm"] for p in cell["thicknesses"]["5"]["plans"]}
    assert abs(errors[NO_TRACKER] - errors["predictive spatial + angle"]) <= 0.05, errors
    assert cell["robot_kit"]["held_out_rms_mm"] < 0.05
    assert all(0.2 < k < 2.0 for k in cell["robot_kit"]["force_scale"])  # measured, not the model's


def test_the_json_and_html_are_written_and_say_what_the_summary_says(
    study: tuple[StudyConfig, list[dict]], tmp_path: Path
) -> None:
    _, cells = study
    doc = {"command": "test", "config": {}, "wall_s": 1.0, "summary": summarize(cells), "cells": cells}
    write_json(tmp_path / JSON_NAME, doc)
    back = json.loads((tmp_path / JSON_NAME).read_text())
    s = back["summary"]["predictive spatial + angle"]["5"]
    assert set(s) >= {"median_improvement_pct", "p10_improvement_pct", "coverage"}
    beside = back["summary"][NO_TRACKER]["5"]
    assert beside["median_abs_diff_from_guided_mm"] == beside["max_abs_diff_from_guided_mm"] > 0  # one cell
    assert beside["max_abs_diff_guided_again_mm"] >= 0.0  # the baseline: the guided path cut again
    page = write_html(back, tmp_path / "robustness.html").read_text()
    assert "predictive spatial + angle" in page and "data:image/png;base64," in page


DASK_RUN = """
import json, sys
from dataclasses import asdict
import distributed
from rtctl.bench.robustness import run_study
from rtctl.bench.robustness_cell import StudyConfig

cfg = StudyConfig(**{**json.loads(sys.argv[1]), "thicknesses_mm": (5.0,)})
one = {"n_workers": 1, "threads_per_worker": 1, "processes": True, "dashboard_address": None}
with distributed.LocalCluster(**one) as c:
    (cell,) = run_study([3], cfg, dask_address=c.scheduler_address)
    with distributed.Client(c.scheduler_address) as client:  # the cell ran there: its transitions
        ran = client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.transition_counter)
print(json.dumps({"ran": ran, "errors": [p["error_mm"] for p in cell["thicknesses"]["5"]["plans"]]}))
"""


def test_a_dask_cluster_gives_the_same_figures_as_this_machine(study: tuple[StudyConfig, list[dict]]) -> None:
    # The cluster (scheduler, nanny, worker and multiprocessing's resource tracker) lives in a
    # process of its own, as a user's would, and goes with it: nothing is left running here.
    cfg, local = study
    done = subprocess.run(
        [sys.executable, "-c", DASK_RUN, json.dumps(asdict(cfg))],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    remote = json.loads(done.stdout.strip().splitlines()[-1])
    assert remote["ran"] > 0  # the cell was a task on the cluster's scheduler, not run in the client
    a = [p["error_mm"] for p in local[0]["thicknesses"]["5"]["plans"]]
    assert a == pytest.approx(remote["errors"], abs=1e-9)  # the same drawn cell, the same cuts: deterministic
