"""How the experiment starts a pass through the daemon's API (rtctl.demo.experiment._Session).

The daemon is a script of API replies here: what is checked is the harness's answer to them, the
daemon's own refusals are tested in tests/unit/runtime/test_production_limits.py and the HIL tests.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtctl.demo.experiment import ExperimentConfig, HeldCut, _cut_segments, _Session
from rtctl.errors import RtctlError
from rtctl.examples import thesis_cut_path
from rtctl.recording import HEADER

NOT_CONNECTED = {
    "ok": False,
    "error": "refused to start: robot not connected (no RSI packets)",
    "code": "robot_not_connected",
}


class ScriptedDaemon:
    """Answers ``start`` and ``resume`` from a list; ``status`` says whether the robot is connected,
    from a list, and the daemon's state."""

    def __init__(self, starts: list[dict[str, Any]], connected: list[bool]) -> None:
        self.starts, self.connected = starts, connected
        self.calls: list[str] = []
        self.state = "armed"

    def api(self, cmd: str, **_args: Any) -> dict[str, Any]:
        self.calls.append(cmd)
        if cmd in ("start", "resume"):
            return self.starts.pop(0)
        if cmd == "status":
            up = self.connected.pop(0) if len(self.connected) > 1 else self.connected[0]
            return {"robot_connected": up, "state": self.state, "tracker": {"connected": True}}
        return {"ok": True}


def _session(daemon: ScriptedDaemon, tmp_path: Path, said: list[str]) -> _Session:
    cfg = ExperimentConfig(workdir=tmp_path, progress=said.append)
    return _Session(cfg, cell=None, daemon=daemon, work=tmp_path)  # type: ignore[arg-type]


def test_a_start_refused_while_the_robot_restarts_rsi_is_tried_again_when_it_is_back(tmp_path: Path) -> None:
    # connected before the first start; down right after its refusal; down, down, back.
    d = ScriptedDaemon([NOT_CONNECTED, {"ok": True}], connected=[True, False, False, False, True])
    said: list[str] = []
    _session(d, tmp_path, said)._start("planing")
    assert d.calls.count("start") == 2
    assert len(said) == 1 and "planing: start refused (refused to start: robot not connected" in said[0]


def test_a_start_refused_on_a_stale_tracker_sample_is_tried_again(tmp_path: Path) -> None:
    # A stalled tracker stream, with the robot connected all along: the operator presses again.
    stale = {
        "ok": False,
        "error": "refused to start: tracker sample is stale (33.0 ms old)",
        "code": "tracker_stale",
    }
    d = ScriptedDaemon([stale, stale, {"ok": True}], connected=[True])
    _session(d, tmp_path, [])._start("planing")
    assert d.calls.count("start") == 3


@pytest.mark.parametrize(
    ("error", "code", "state_after"),
    [
        # The stream stalled again (seen in CI: 127 ms old): still held, the next poll resumes.
        ("refused to resume: tracker sample is stale (126.7 ms old)", "tracker_stale", "hold"),
        # The robot restarted RSI between the poll and the resume (seen in CI): the next poll
        # sees the fault and redoes the pass.
        ("'resume' is not allowed in state fault (only in: hold)", "state", "fault"),
        # The robot's RSI timed out and is not back yet (seen in the demo): still held.
        ("refused to resume: robot not connected (no RSI packets)", "robot_not_connected", "hold-robot-down"),
    ],
)
def test_a_resume_refusal_the_next_status_explains_is_left_to_it(
    tmp_path: Path, error: str, code: str, state_after: str
) -> None:
    robot_down = state_after == "hold-robot-down"
    d = ScriptedDaemon([{"ok": False, "error": error, "code": code}], connected=[not robot_down])
    d.state = "hold" if robot_down else state_after
    said: list[str] = []
    _session(d, tmp_path, said)._resume("retract")
    assert said == [f"    retract: resume refused ({error})"]


def test_a_resume_refused_while_still_held_for_another_reason_is_final(tmp_path: Path) -> None:
    error = "refused to resume: the tool was retracted after a spindle fault"
    d = ScriptedDaemon([{"ok": False, "error": error, "code": "retracted"}], connected=[True])
    d.state = "hold"
    with pytest.raises(RtctlError, match="daemon refused resume for retract: refused to resume: the tool"):
        _session(d, tmp_path, [])._resume("retract")


def test_the_refusals_code_decides_not_its_words(tmp_path: Path) -> None:
    # A precondition whose message happens to speak of a stale sample is not the tracker's stall.
    refused = {
        "ok": False,
        "error": "refused to start: recorder: tracker sample is stale",
        "code": "precondition",
    }
    d = ScriptedDaemon([refused, {"ok": True}], connected=[True])
    with pytest.raises(RtctlError, match="refused start for cut"):
        _session(d, tmp_path, [])._start("cut")
    assert d.calls.count("start") == 1


def test_a_refusal_with_the_robot_connected_is_final_and_named(tmp_path: Path) -> None:
    refused = {"ok": False, "error": "refused to start: spindle not at speed", "code": "precondition"}
    d = ScriptedDaemon([refused, {"ok": True}], connected=[True])
    with pytest.raises(RtctlError, match="refused start for cut: refused to start: spindle not at speed"):
        _session(d, tmp_path, [])._start("cut")
    assert d.calls.count("start") == 1


def test_a_robot_that_never_comes_back_ends_the_pass_within_the_bound(tmp_path: Path) -> None:
    d = ScriptedDaemon([NOT_CONNECTED] * 5, connected=[True, False])
    with pytest.raises(RtctlError, match="did not connect"):
        _session(d, tmp_path, [])._start("planing", timeout_s=0.3)


# One scan of the demo's, in a fresh interpreter; the cell records the request and prints its seed.
_SEED_OF = """
from pathlib import Path
from rtctl.demo.experiment import ExperimentConfig, _Session
class Cell:
    def request(self, cmd, **args):
        print(args["seed"])
        return {"file": "scan.xyz"}
s = _Session(ExperimentConfig(workdir=Path(".")), cell=Cell(), daemon=None, work=Path("."))
s.scan("uncompensated 4 mm")
"""


@pytest.mark.slow
def test_a_scan_is_seeded_the_same_in_every_run() -> None:
    # Three interpreters with different string hashing, as three runs of the demo have: the scan
    # of the same name must see the same scanner noise, so that a rerun reproduces the table.
    seeds = {
        subprocess.run(
            [sys.executable, "-c", _SEED_OF],
            env={**os.environ, "PYTHONHASHSEED": str(h)},
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        for h in (1, 2, 3)
    }
    assert len(seeds) == 1 and seeds.pop().isdigit()


def test_a_cut_cycle_without_a_measurement_is_left_out_of_the_tracking_figure(tmp_path: Path) -> None:
    # A stretch of 'running/cut' rows with 0.03 mm of error, one of them without a tool pose (the
    # daemon records NaN then), then the path is done: the tracking RMS is that of the measured
    # cycles, not NaN, and the unmeasured cycle does not split the cut in two.
    f = tmp_path / "rec.csv"
    rows = []
    for i in range(10):
        state, e_y = ("running", "nan" if i == 4 else "0.03") if i < 8 else ("done", "0.5")
        zeros6 = ",".join(["0"] * 6)  # sp, m, then (after e) corr
        errors = f"0,{e_y},0,0,0,0"
        head = f"{1000 + 4 * i},{i},{i + 1},{state},cut,0"
        rows.append(f"{head},{zeros6},{zeros6},{errors},{zeros6},0,100,{i},0,prepared,closed")
    f.write_text(HEADER + "\n".join(rows) + "\n")
    (seg,) = _cut_segments(f)
    assert seg.size == 7
    assert float(np.sqrt(np.mean(seg**2))) == pytest.approx(0.03)
    # A last stretch (after a hold) with no measured cycle is there, and empty: no figure.
    blind = rows[4]  # running/cut, NaN error
    hold = rows[0].replace(",running,", ",hold,")
    f.write_text(HEADER + "\n".join([*rows, hold, blind]) + "\n")
    segs = _cut_segments(f)
    assert [s.size for s in segs] == [7, 0]


class FaultingDaemon:
    """Starts the pass, then faults with ``alarm`` (as the daemon does when the robot restarts RSI)."""

    def __init__(self, alarm: str) -> None:
        self.alarm = alarm
        self.calls: list[str] = []

    def api(self, cmd: str, **_args: Any) -> dict[str, Any]:
        self.calls.append(cmd)
        if cmd == "status":
            acked = "ack" in self.calls
            alarms = [{"code": self.alarm, "message": "robot restarted RSI mid-path", "acked": acked}]
            return {
                "robot_connected": True,
                "tracker": {"connected": True},
                "state": "fault",
                "phase": "none",
                "alarms": alarms,
            }
        return {"ok": True}


def test_a_pass_the_robot_interrupted_by_restarting_rsi_is_acknowledged_and_redone(tmp_path: Path) -> None:
    d = FaultingDaemon("rsi_restart")
    said: list[str] = []
    s = _session(d, tmp_path, said)  # type: ignore[arg-type]
    with pytest.raises(HeldCut):
        s.run(thesis_cut_path(), "planing")
    assert d.calls[-1] == "ack" and s.holds == 1
    assert "planing: the robot restarted RSI" in said[-1]


def test_any_other_fault_ends_the_pass_and_names_the_alarm(tmp_path: Path) -> None:
    d = FaultingDaemon("correction_limit")
    with pytest.raises(RtctlError, match=r"planing: daemon fault: .*correction_limit") as e:
        _session(d, tmp_path, []).run(thesis_cut_path(), "planing")
    assert not isinstance(e.value, HeldCut) and "ack" not in d.calls


class FinishingDaemon:
    """Starts the pass and finishes it; the robot counted ``late`` of the pass's 1000 replies late."""

    def __init__(self, late: int) -> None:
        self.late = late
        self.polls = 0

    def api(self, cmd: str, **_args: Any) -> dict[str, Any]:
        if cmd == "start":
            self.polls = 0
        if cmd != "status":
            return {"ok": True}
        self.polls += 1
        done = self.polls > 1  # the first poll after the start sees the pass running
        return {
            "robot_connected": True,
            "tracker": {"connected": True},
            "state": "done" if done else "running",
            "phase": "cut",
            "progress": 1.0 if done else 0.0,
            "cycles": 5000 + (1000 if done else 0),
            "robot_late_count": 7 + (self.late if done else 0),
        }


@pytest.mark.parametrize(("late", "redone"), [(50, False), (51, True)])
def test_a_pass_with_more_than_5_percent_late_replies_is_redone(
    tmp_path: Path, late: int, redone: bool
) -> None:
    said: list[str] = []
    s = _session(FinishingDaemon(late), tmp_path, said)  # type: ignore[arg-type]
    if redone:
        with pytest.raises(HeldCut, match="5 % late replies"):
            s.run(thesis_cut_path(), "compliant", redo_on_hold=True)
        assert s.late_redos == 1 and s.holds == 0
        assert "compliant: 5 % of the replies reached the robot too late" in said[-1]
    else:
        s.run(thesis_cut_path(), "compliant", redo_on_hold=True)
        assert s.late_redos == 0 and not any("too late" in line for line in said)


def test_the_last_try_of_a_pass_and_a_retract_keep_their_late_replies(tmp_path: Path) -> None:
    # The last of the tries (redo_on_hold False) is the figure, late replies and all; a retract is
    # in air, nothing to redo.
    for label, redo in (("compliant", False), ("retract", True)):
        s = _session(FinishingDaemon(400), tmp_path, [])  # type: ignore[arg-type]
        s.run(thesis_cut_path(), label, redo_on_hold=redo)
        assert s.late_redos == 0


class StarvedThenQuietDaemon(FinishingDaemon):
    """Idle between passes: ``late_per_poll`` gives the robot's late replies counted by each status
    poll while it stands still (500 cycles a 2 s window); then the pass finishes in time."""

    def __init__(self, late_per_poll: list[int]) -> None:
        super().__init__(late=0)
        self.late_per_poll = late_per_poll
        self.idle_cycles, self.idle_late = 0, 0
        self.started = False

    def api(self, cmd: str, **args: Any) -> dict[str, Any]:
        if cmd == "start":
            self.started = True
        if cmd != "status" or self.started:
            return super().api(cmd, **args)
        self.idle_cycles += 250
        self.idle_late += self.late_per_poll.pop(0) if self.late_per_poll else 0
        return {
            "robot_connected": True,
            "tracker": {"connected": True},
            "state": "idle",
            "cycles": self.idle_cycles,
            "robot_late_count": self.idle_late,
        }


def _fake_time(s: _Session) -> list[float]:
    now = [0.0]
    s.clock = lambda: now[0]

    def sleep(dt: float) -> None:
        now[0] += dt

    s.sleep = sleep
    return now


def test_a_pass_after_an_interrupted_one_waits_for_the_cell_to_keep_time_again(tmp_path: Path) -> None:
    # 100 of 250 late in the first windows (a starved host), then 2 of 250: 0.8 %, in time.
    d = StarvedThenQuietDaemon([0, 100, 0, 100, 0, 2])
    said: list[str] = []
    s = _session(d, tmp_path, said)  # type: ignore[arg-type]
    _fake_time(s)
    s.interrupted = True
    s.run(thesis_cut_path(), "compliant", redo_on_hold=True)
    assert s.real_time_wait_s == pytest.approx(6.0) and not s.interrupted
    assert d.late_per_poll == []
    assert "    compliant: waited 6 s for the cell to run in real time (in time again)" in said


def test_the_wait_for_real_time_is_bounded_and_the_pass_then_runs(tmp_path: Path) -> None:
    d = StarvedThenQuietDaemon([0, 100] * 100)
    said: list[str] = []
    s = _session(d, tmp_path, said)  # type: ignore[arg-type]
    _fake_time(s)
    s.interrupted = True
    s.run(thesis_cut_path(), "compliant", redo_on_hold=True)
    assert s.real_time_wait_s == pytest.approx(120.0) and d.started
    assert "    compliant: waited 120 s for the cell to run in real time (still 40 % late)" in said


def test_only_an_interrupted_pass_makes_the_next_one_wait(tmp_path: Path) -> None:
    s = _session(FinishingDaemon(51), tmp_path, [])  # type: ignore[arg-type]
    _fake_time(s)
    s.run(thesis_cut_path(), "compliant", redo_on_hold=False)  # kept as it is: nothing to wait for
    assert not s.interrupted
    with pytest.raises(HeldCut):
        s.run(thesis_cut_path(), "compliant", redo_on_hold=True)
    assert s.interrupted and s.real_time_wait_s == 0.0
