"""The demo's HTML report: generic over its rows and columns, self-contained, drawn by a browser.

The browser tests open the report in headless Chromium (Debian's ``chromium``) with every network
route closed, and check the screenshot: each embedded figure is found by its frame and must hold
a drawn plot, not a blank or broken image.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib import image as mpimg

from rtctl.demo.experiment import Cut, ThicknessResult
from rtctl.demo.plots import write_plots
from rtctl.demo.report import render, write_report
from rtctl.testing.browser import CHROMIUM, chromium, drawn, figure_frames, screenshot

REPO = Path(__file__).resolve().parents[3]
SCANS = REPO / "examples" / "planner"
# A small synthetic demo summary (the shape of results.json) with real figures.  Not the demo's
# list of strategies: the report must take its columns from the rows, whatever they are.
STRATEGIES = ("none", "data-driven", "rigid", "compliant", "calibration cut")


def cut_entry(doc: float | None, error: float | None, improvement: float | None) -> dict[str, Any]:
    return {
        "programmed_doc_mm": doc,
        "tilt_deg": 0.0,
        "error_mm": error,
        "improvement_pct": improvement,
        "note": "" if doc is not None else "eps >= 1",
    }


def synthetic_summary(out: Path) -> dict[str, Any]:
    rng = np.random.default_rng(1)
    cuts = [
        Cut(
            strategy=s,
            programmed_doc_mm=1.0 + 0.05 * i,
            error_mm=0.187 - 0.04 * i,
            scan_file=str(SCANS / "milled-4mm.csv"),
            tracking_trace_mm=np.abs(rng.normal(0.03, 0.01, 300)).tolist(),
        )
        for i, s in enumerate(STRATEGIES[:3])
    ]
    result = ThicknessResult(
        thickness_mm=4.0,
        cuts=cuts,
        planed_scan=str(SCANS / "planed-4mm.csv"),
        plan={},
        robot={},
        part={},
        open_loop_tracking_mm={"rms": 0.94, "max": 0.985},
        wall_s=131.0,
    )
    plots = write_plots([result], out)
    row = {
        "thickness_mm": 4.0,
        "none": cut_entry(1.0, 0.187, None),
        "data-driven": cut_entry(1.229, -0.009, 95.3),
        "rigid": cut_entry(1.284, -0.054, 70.9),
        "compliant": cut_entry(None, None, None),
        "calibration cut": cut_entry(1.1, 0.25, -33.7),
    }
    return {
        "feed_scale": 12.0,
        "wall_s": 140.2,
        "table": {
            "error_sign": "nominal - actual (mm)",
            "improvement": "(1 - |e|/|e_none|) x 100",
            "rows": [row],
        },
        "loop": [
            {
                "thickness_mm": 4.0,
                "cycles": 28998,
                "late_replies": 61,
                "rsi_stopped": False,
                "reply_latency_us": {"p50": 376.0, "p99": 886.0, "max": 3830.0},
                "tracking_error_mm": {"with_feedback": {"rms": 0.035, "max": 0.15}},
                "wall_s": 131.0,
            }
        ],
        "plots": [str(p) for p in plots],
    }


needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium not installed (apt-get install chromium)"
)


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("report")
    summary = synthetic_summary(out)
    return write_report(summary, out, "rtctl demo --quick"), summary


def test_every_column_and_figure_is_in_the_page_and_nothing_comes_from_outside(
    report: tuple[Path, dict[str, Any]],
) -> None:
    file, summary = report
    text = file.read_text()
    for s in STRATEGIES:
        assert f"<th>{s}</th>" in text
    assert "not compensable" in text and "+0.250 &nbsp; -33.7 %" in text
    assert "<td class=bad>61</td>" in text  # late replies stand out
    assert text.count("data:image/png;base64,") == len(summary["plots"]) == 2
    assert not re.search(r"""(src|href)\s*=\s*["']?(?!data:)[a-z]+:""", text)
    assert "default-src 'none'" in text
    assert "rtctl demo --quick" in text and "feed x12" in text


@pytest.mark.slow
@needs_chromium
def test_the_report_loads_offline_and_every_figure_is_drawn(
    report: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    file, summary = report
    dom = chromium(file.as_uri(), "--dump-dom")
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert 'id="part-error"' in dom.stdout and 'id="loop"' in dom.stdout
    assert "+0.187" in dom.stdout and "95.3 %" in dom.stdout
    frames = figure_frames(screenshot(file, tmp_path))
    assert len(frames) == len(summary["plots"])
    assert all(drawn(f) for f in frames)
    # The surface-error figure is about 3x as wide as high; the page must not squash it.
    h, w = frames[0].shape[:2]
    assert 2.0 < w / h < 5.0


@pytest.mark.slow
@needs_chromium
def test_the_screenshot_check_catches_a_blank_and_a_broken_figure(
    report: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    _file, summary = report
    blank = tmp_path / "blank.png"
    mpimg.imsave(blank, np.ones((400, 1200, 3)))
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    bad = tmp_path / "bad.html"
    bad.write_text(render(dict(summary, plots=[str(blank), str(broken)]), {}))
    frames = figure_frames(screenshot(bad, tmp_path))
    assert len(frames) == 1  # the broken image leaves no figure-sized frame
    assert not drawn(frames[0])


def test_surface_error_figure_title_panel_titles_and_labels_do_not_overlap(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rtctl.demo.plots import surface_error_figure

    cuts = [
        Cut(strategy=s, programmed_doc_mm=1.0, error_mm=0.1, scan_file=str(SCANS / "milled-4mm.csv"))
        for s in STRATEGIES
    ]
    r = ThicknessResult(4.0, cuts, str(SCANS / "planed-4mm.csv"), {}, {}, {}, None, 1.0)
    fig = surface_error_figure(r)
    assert fig is not None
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
        canvas = fig.bbox
        title = fig._suptitle.get_window_extent(renderer)  # type: ignore[union-attr]
        for ax in fig.axes[: len(cuts)]:
            panel_title = ax.title.get_window_extent(renderer)
            assert not title.overlaps(panel_title), ax.title.get_text()
            label = ax.xaxis.label.get_window_extent(renderer)
            assert label.y0 >= canvas.y0 and label.x1 <= canvas.x1, "x label cut off"
        for t in fig.axes[0].get_xticklabels():
            assert t.get_window_extent(renderer).y0 >= canvas.y0
    finally:
        plt.close(fig)
