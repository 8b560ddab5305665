"""The demo's progress display: a live rich bar on a terminal, plain lines otherwise."""

from __future__ import annotations

import io
import re

import pytest
from rich.console import Console

from rtctl.demo.progress import ExperimentProgress


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def cutting(p: float, err: float = 0.035) -> dict[str, object]:
    return {"state": "running", "phase": "cut", "progress": p, "error_mm": err}


APPROACH = {"state": "running", "phase": "approach", "progress": 0.0, "error_mm": 0.9}


def plain(clock: Clock, total: int = 4) -> tuple[ExperimentProgress, io.StringIO]:
    out = io.StringIO()
    return ExperimentProgress(total, Console(file=out), plain_every_s=15.0, clock=clock), out


def test_plain_lines_when_not_a_terminal() -> None:
    clock = Clock()
    p, out = plain(clock)
    assert not p.live
    with p:
        p.message("[4 mm] planing pass (41 mm/min)")
        p.status("planing", APPROACH)
        clock.t += 30
        p.status("planing", cutting(0.5))  # 15 s since the last line: one more
        p.message("    planing             50.0 %  tracking 0.035 mm")
        clock.t += 5
        p.status("planing", cutting(0.6))  # throttled: no line
        p.status("retract", APPROACH)  # travel: not a pass
        clock.t += 1
        p.status("none", cutting(0.0, 0.02))  # a new pass: a line at once
    lines = out.getvalue().splitlines()
    assert "\x1b" not in out.getvalue()  # no terminal control codes in a log
    assert lines[0] == "[4 mm] planing pass (41 mm/min)"
    assert lines[1].startswith("  progress   0.0 % · 4 mm planing (pass 1 of 4) 0 %")
    assert "remaining -" in lines[1] and "tracking -" in lines[1]  # approach: no tracking figure yet
    # 30 s for half of one pass of four: 12.5 %, 210 s to go.
    assert lines[2] == (
        "  progress  12.5 % · 4 mm planing (pass 1 of 4) 50 % · elapsed 0:30 · remaining 3:30"
        " · tracking 0.035 mm"
    )
    assert lines[3] == "    planing             50.0 %  tracking 0.035 mm"  # the log keeps its lines
    assert lines[4].startswith("  progress  25.0 % · 4 mm none (pass 2 of 4) 0 % · elapsed 0:36")
    assert "tracking 0.020 mm" in lines[4]
    assert lines[5] == "  progress 100.0 % · done in 0:36"
    assert len(lines) == 6


def test_redo_extra_passes_and_skips_never_pass_100_percent() -> None:
    clock = Clock()
    p, _out = plain(clock, total=2)
    with p:
        p.status("none", cutting(0.7))
        p.status("retract", APPROACH)
        p.status("none", cutting(0.1))  # redone after a hold: the same pass, not a new one
        assert (p.done, p.completed()) == (0, pytest.approx(0.1))
        p.status("rigid", cutting(1.0))
        p.status("calibration", cutting(0.5))  # not expected: the total grows
        assert p.total == 3 and p.completed() == pytest.approx(2.5)
        assert 100 * p.completed() / p.total <= 100
    assert p.completed() == p.total and p.describe() == "experiment done"


def test_live_bar_on_a_terminal() -> None:
    out = io.StringIO()
    clock = Clock()
    console = Console(file=out, force_terminal=True, width=160, color_system=None)
    p = ExperimentProgress(6, console, clock=clock)
    assert p.live
    with p:
        p.message("[4 mm] planing pass (41 mm/min)")
        p.status("planing", cutting(1.0))
        clock.t += 60
        p.status("none", cutting(0.5, 0.0412))
        p.message("    none               50.0 %  tracking 0.041 mm")  # the bar shows it already
        assert p._progress is not None
        p._progress.refresh()
        screen = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", out.getvalue())
        assert "[4 mm] planing pass (41 mm/min)" in screen  # messages scroll above the bar
        assert "50.0 %  tracking" not in screen
        assert "4 mm none (pass 2 of 6)" in screen
        assert " 25.0 %" in screen  # 1.5 of 6 passes
        assert "remaining 3:00" in screen and "tracking 0.041 mm" in screen
        assert "━" in screen  # rich's bar
    final = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", out.getvalue())
    assert "experiment done" in final and "100.0 %" in final


def test_the_bar_does_not_step_back_when_the_pass_ends() -> None:
    p, _out = plain(Clock(), total=3)
    with p:
        p.status("none", cutting(0.98))
        p.status("none", {"state": "done", "phase": "none", "progress": 1.0, "error_mm": None})
        assert p.completed() == pytest.approx(1.0)
        p.status("none", {"state": "idle", "phase": "none", "progress": 0.0})
        assert p.completed() == pytest.approx(1.0) and p.tracking_mm is None
        p.status("rigid", APPROACH)
        assert p.completed() == pytest.approx(1.0) and p.describe() == "rigid (pass 2 of 3)"
