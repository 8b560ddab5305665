"""The README's first command, as a new user runs it: ``bash scripts/demo.sh``.

Run for real (about 3 minutes with a cold plan cache): the set-up says one line per step, the
experiment on the 4 mm plate shows its progress (plain lines: the output is not a terminal here)
and prints the table and the report's path, nothing in the output is a warning, and the report
opens in headless Chromium with every figure drawn.  The 4 mm plate's figures are checked as a
user reads them from results.json: the tracker feedback holds the tool to the path while the robot
alone is ~1 mm off, the data-driven plan and the predictive plan (the cell learnt from this plate's
uncompensated cut) remove most of the error.  How long the demo takes is a benchmark figure
(README.md), not an assertion on a shared machine; tests/hil/test_twin.py runs the other plates
with the cell learnt on one of them.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest

from rtctl.demo.experiment import QUICK_STRATEGIES
from rtctl.testing.browser import chromium, drawn, figure_frames, screenshot

pytestmark = [pytest.mark.hil, pytest.mark.timeout(900)]

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess[str], Path]:
    home = tmp_path_factory.mktemp("user")
    out = home / "rtctl-demo"  # the script runs from the clone; the output goes where we say
    run = subprocess.run(
        ["bash", str(REPO / "scripts" / "demo.sh"), "--out", str(out)],
        cwd=home,  # a new user's directory, not the repo
        capture_output=True,
        text=True,
        timeout=840,
    )
    return run, out


def test_demo_script_runs_quietly_with_progress_table_and_report(
    demo: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    run, out = demo
    text = run.stdout + run.stderr
    assert run.returncode == 0, text[-4000:]
    warnings = [ln for ln in text.splitlines() if "warn" in ln.lower()]
    assert not warnings, warnings
    setup = [ln for ln in run.stdout.splitlines() if ln.startswith("setup: ")]
    assert setup and all(re.search(r" ok \(\d+ s\)$", ln) for ln in setup), setup
    # It says what it ran: the plate, the quick feed, the plans, where the cell is learnt.
    assert "rtctl demo: 4 mm, RSI 4 ms, feed x12" in run.stderr and "QUICK RUN" in run.stderr
    assert "plans: " + ", ".join(QUICK_STRATEGIES) in run.stderr
    assert "learn the cell from one uncompensated cut: the 4 mm plate's" in run.stderr
    progress = [ln for ln in run.stderr.splitlines() if ln.lstrip().startswith("progress ")]
    assert len(progress) >= len(QUICK_STRATEGIES), progress
    *running, last = progress
    assert [ln for ln in running if not re.search(r"elapsed \S+ · remaining \S+", ln)] == []
    assert re.search(r"progress 100\.0 % · done in \d+:\d\d$", last), last
    for plan in QUICK_STRATEGIES:
        assert re.search(rf"^\s+4  {re.escape(plan)}\s", run.stdout, re.MULTILINE), plan
    report = re.search(r"^report \(open in a browser\): (\S+)$", run.stdout, re.MULTILINE)
    assert report and Path(report[1]) == out / "report.html" and Path(report[1]).is_file()


def test_the_demo_report_opens_offline_with_every_figure_drawn(
    demo: tuple[subprocess.CompletedProcess[str], Path], tmp_path: Path
) -> None:
    run, out = demo
    assert run.returncode == 0, run.stderr[-4000:]
    summary = json.loads((out / "results.json").read_text())
    dom = chromium((out / "report.html").as_uri(), "--dump-dom")
    assert dom.returncode == 0, dom.stderr[-2000:]
    for plan in QUICK_STRATEGIES:
        assert f"<th>{plan}</th>" in dom.stdout
    frames = figure_frames(screenshot(out / "report.html", tmp_path))
    assert len(frames) == len(summary["plots"]) >= 2
    assert all(drawn(f) for f in frames)


def test_the_demo_plate_is_held_to_the_path_and_compensated(
    demo: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    run, out = demo
    assert run.returncode == 0, run.stderr[-4000:]
    s = json.loads((out / "results.json").read_text())
    (row,) = s["table"]["rows"]
    (loop,) = s["loop"]
    assert s["feed_scale"] == 12.0 and row["thickness_mm"] == 4.0 and row["cell_fitted_here"] is True
    # Without feedback the error is the robot's own (~1 mm), with it every cut follows to 0.1 mm.
    assert 0.5 < loop["tracking_error_mm"]["without_feedback"]["rms"] < 2.0
    assert loop["tracking_error_mm"]["with_feedback"]["rms"] <= 0.1
    # The virtual robot runs KUKA's example Timeout (100 cycles, 0.4 s): a stall of this machine
    # that long stops RSI (7 in a CI run here with a quarter of the CPU stolen), and the harness
    # redoes the pass.  The figures above are what that must not spoil; RSI's timing itself is
    # tested in tests/hil/test_faults.py and test_sgm.py.
    print(f"demo: {loop['rsi_stops']} RSI stops, {loop['late_replies']} late of {loop['cycles']} cycles")
    # Every strategy was cut and scanned: a pass the harness gave up on (interrupted on every try)
    # has no figures, and says why in its note.
    refused = {k: v["note"] for k, v in row.items() if isinstance(v, dict) and v.get("error_mm") is None}
    assert not refused, f"cuts without figures: {refused} (loop: {loop})"
    none = row["none"]["error_mm"]
    # Left thick, within 25 % of the thesis's 4 mm plate (table 3.1: 0.22 mm); the twin's fixture
    # was fitted to the 6 mm plate only (tests/hil/test_twin.py checks 3 mm alike).
    assert abs(none - 0.22) <= 0.25 * 0.22, none
    assert row["data-driven"]["improvement_pct"] >= 90.0
    best = row["predictive spatial + angle"]
    assert best["improvement_pct"] >= 80.0 and abs(best["predicted_error_mm"] - best["error_mm"]) <= 0.03
    # The spatial + angle plan takes the tilt the bending leaves out of the face.
    assert best["angle_between_planes_deg"] <= 0.5 * row["none"]["angle_between_planes_deg"]
