"""A path carrying the robot's predicted error (rtctl calibrate local apply) is for a cut without
the tracker: refused with feedback on, and said as open loop, compensated, in the status and every
recording row with feedback off."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rtctl.errors import PathFileError
from rtctl.examples import thesis_cut_path
from rtctl.path import ROBOT_LOCAL, ToolPath
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.inputs import loop_mode
from rtctl.runtime.status import open_loop
from rtctl.tui.view import tracker_table


def planned_path() -> ToolPath:
    p = thesis_cut_path()
    offsets = np.zeros_like(p.points_mm_deg)
    offsets[:, 1] = 0.4
    info = {"model": "local.json", "held_out_rms_mm": 0.0297, "offset_max_mm": 1.02}
    return replace(p, point_offsets_mm_deg=offsets, provenance={**p.provenance, ROBOT_LOCAL: info})


def controller(feedback: bool) -> Controller:
    cfg = Config()
    return Controller(replace(cfg, control=replace(cfg.control, feedback=feedback)), None)


def loop(ctl: Controller) -> str:
    """The recording's loop column for the controller's next row."""
    return loop_mode(ctl.cfg.control.feedback, ctl.path)


def test_with_tracker_feedback_the_planned_robot_error_is_refused_naming_why() -> None:
    ctl = controller(feedback=True)
    with pytest.raises(PathFileError, match="take that error out a second time"):
        ctl.load_path(planned_path())
    assert ctl.path is None and loop(ctl) == "closed"
    ctl.load_path(thesis_cut_path())  # a plain path runs closed loop as before
    assert loop(ctl) == "closed"


def test_without_feedback_the_status_the_tui_and_the_rows_say_what_the_cut_rests_on() -> None:
    ctl = controller(feedback=False)
    assert loop(ctl) == "open" and "uncompensated" in open_loop(ctl)
    ctl.load_path(planned_path())
    assert loop(ctl) == "open-planned"
    said = open_loop(ctl)
    assert said.startswith("compensated") and "local.json" in said and "0.0297 mm" in said
    status = {"used": False, "not_used": "feedback off; recorded only", "open_loop": said, "connected": False}
    from rich.console import Console

    console = Console(width=200, record=True)
    console.print(tracker_table(status))
    assert "compensated: the robot's predicted error planned into the path" in console.export_text()
    ctl.load_path(thesis_cut_path())
    assert loop(ctl) == "open"
