"""The thesis's experiment on the virtual cell (issue 5): for each starting thickness, a planing pass,
a non-compensated cut, a scan, the data-driven plan from that scan, the compensated cut, and cuts
with the rigid, compliant and compliant-with-angle model plans, each scanned and measured the way
the thesis measured its plates (least-squares planes of the planed and milled faces).

Everything runs as processes on loopback (``rtctl sim cell`` with a part, ``rtctl run``), the RSI
loop at its real 4 ms; ``feed_scale`` > 1 moves the tool faster for quick runs (the cell speeds its
spindle up alike, so the chip and the force are those of the programmed feed).  Each cut starts from
the same planed plate (the cell restores a snapshot: the thesis planed a fresh face before every
test).  Between cuts the tool backs off the wall (−Y) before it returns along X.

Scenario functions for tests and tools: :func:`run_thickness` and :func:`run_experiment`; the table
of the thesis's tables 4.7/4.8 is :func:`table`.  ``rtctl demo`` (rtctl/demo/run.py) is the CLI.
"""

from __future__ import annotations

import logging
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from rtctl.compensation.cell import CellCompliance, load_cell
from rtctl.compensation.cutscan import path_raw_band_z_mm
from rtctl.compensation.materials import CuttingCoefficients
from rtctl.compensation.measure import analyse_cut, load_point_cloud
from rtctl.compensation.models import error_fraction, geometric_series_doc_mm
from rtctl.compensation.pathout import compensated_path
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.robotplan import RobotKit, measured_force_scale
from rtctl.compensation.tooling import CutConditions, EndMill
from rtctl.compensation.uncertainty import within_interval
from rtctl.demo.experiment_plans import PREDICTIVE, PlatePredictor, calibrate, thesis_plan
from rtctl.demo.tracker_free import calibrate_robot
from rtctl.errors import RtctlError
from rtctl.examples import PLATE_X_MM, TIP_Z_MM, TOOL_DOWN_ABC_DEG, thesis_cut_path
from rtctl.path import ToolPath, save_path
from rtctl.recording import cut_stretches, load_recording
from rtctl.runtime.safety import Refusal
from rtctl.testing.procs import CellProcess, DaemonProcess, free_port, merge_config

log = logging.getLogger(__name__)

NO_TRACKER = "predictive, no tracker"  # the spatial + angle plan cut open loop (issue 31)
AIR_X_MM = (1482.0, 1568.0)  # the open-loop pass's straight stretch, away from its ends
PLANING_FEED_MM_MIN = 41.0  # thesis §3.4: planing at half the cutting feed
STRATEGIES = (
    "none",
    "data-driven",
    "rigid",
    "compliant",
    "compliant + angle",
    "predictive",
    "predictive spatial + angle",
    NO_TRACKER,
)
# The README's first command (rtctl demo --quick, one plate, under 3 minutes): the reference, the
# thesis's tables 4.7/4.8 (data-driven, rigid, compliant) and the product's best plan.  The rest
# (compliant + angle, thesis figs. 4.19/4.20; predictive static) with --all-plans or --all.
QUICK_STRATEGIES = ("none", "data-driven", "rigid", "compliant", "predictive spatial + angle")
# Which rows are the thesis's method and which go past it (thesis §5.3: the face a scan measures,
# the cell's compliance learnt from one cut).
METHOD = {
    "none": "reference",
    "data-driven": "thesis ch. 3",
    "rigid": "thesis ch. 4",
    "compliant": "thesis ch. 4",
    "compliant + angle": "thesis ch. 4",
    "predictive": "past the thesis",
    "predictive spatial + angle": "past the thesis",
    NO_TRACKER: "past the thesis",  # §5.3: the offline model without the tracker
}
CYCLE_S = 0.004
# The cell the demo cuts unless told otherwise (--cell-seed): a fixed draw, so two runs cut the
# same cell; any seed draws another from the committed ranges (rtctl bench robustness: many).
DEMO_CELL_SEED = 1


@dataclass
class ExperimentConfig:
    thicknesses_mm: tuple[float, ...] = (4.0,)
    feed_scale: float = 1.0
    # The planner's elastic constants; its cutting coefficients are the cell's own, from slotting
    # tests on the drawn cell (rtctl.demo.slotting) unless ``coefficients`` is given.  The twin's
    # physics are its own (sim/cells.toml), never these.
    material: str = "6061-T6"
    cell_seed: int = DEMO_CELL_SEED  # the true cell, drawn from sim/cells.toml
    cell_without: tuple[str, ...] = ()  # groups of the twin's physics switched to ideal (ablations)
    coefficients: CuttingCoefficients | None = None
    tool: EndMill | None = None  # the planner's end mill: its runout from `rtctl sim dial` (run_experiment)
    desired_doc_mm: float = 1.0
    open_loop_pass: bool = True  # an air pass without tracker feedback, for the tracking figure
    workdir: Path = Path(".")
    cache_dir: Path | None = None
    scan_dir: Path | None = None  # point clouds (default: workdir/<t>mm/scans)
    # The daemon's per-cycle step limit (limits.step_mm).  The path's feed (x feed_scale) must stay
    # under 80 % of it per 4 ms cycle; approach and retract run at 60 %.  Tests raise it for speed.
    step_mm: float = 0.1
    progress: Callable[[str], None] = field(default=lambda _m: None)
    # Every daemon status polled during a pass, with the pass's label (rtctl/demo/progress.py shows it).
    on_status: Callable[[str, dict[str, Any]], None] = field(default=lambda _l, _s: None)
    seed: int = 0
    # The predictive plans' cell compliance: fitted from one uncompensated cut, of the run's first
    # plate (None) or of a plate of this thickness (cut first, on its own plate when it is not in
    # the run), or given (``cell``).
    calibration_thickness_mm: float | None = None
    cell: CellCompliance | None = None
    strategies: tuple[str, ...] = STRATEGIES  # the plans cut on each plate ("none" always)
    # The robot's local model and identified stiffness, for the cut without the tracker: measured
    # once per run before the plates (rtctl/demo/tracker_free.py) unless given.
    robot_kit: RobotKit | None = None

    def __post_init__(self) -> None:
        unknown = [s for s in self.strategies if s not in STRATEGIES]
        if unknown:
            known = ", ".join(STRATEGIES)
            raise RtctlError(f"unknown plan(s) {', '.join(map(repr, unknown))}; known: {known}")
        if "none" not in self.strategies:
            self.strategies = ("none", *self.strategies)  # the reference every plan is judged against


@dataclass
class Cut:
    strategy: str
    programmed_doc_mm: float | None  # None: the model said "not compensable"; no cut
    tilt_deg: float = 0.0
    note: str = ""
    error_mm: float | None = None  # nominal - actual depth (> 0: wall left too thick)
    actual_doc_mm: float | None = None
    angle_deg: float | None = None  # between the planed and milled planes
    tracking_rms_mm: float | None = None
    tracking_max_mm: float | None = None
    wall_s: float = 0.0
    holds: int = 0  # tracker-stale holds resumed during the cut (a dwell mark each)
    scan_file: str = ""
    tracking_trace_mm: list[float] = field(default_factory=list)
    predicted_error_mm: float | None = None  # the calibrated predictive model's, for this cut's path
    predicted_tilt_deg: float | None = None
    predicted_interval_mm: float | None = None  # half-width of its 90 % interval

    @property
    def predicted_is_target(self) -> bool:
        """A predictive plan drives its own model's error to ~0: its "prediction" is the target
        (the cut without the tracker is the best predictive plan's path)."""
        return self.strategy in PREDICTIVE or self.strategy == NO_TRACKER

    @property
    def in_interval(self) -> bool | None:
        return within_interval(self.error_mm, self.predicted_error_mm, self.predicted_interval_mm)

    @property
    def method(self) -> str:
        return METHOD.get(self.strategy, "")

    def improvement_pct(self, none_error_mm: float | None) -> float | None:
        """Share of the non-compensated error removed: (1 - |e| / |e_none|) * 100."""
        if self.error_mm is None or not none_error_mm:
            return None
        return (1.0 - abs(self.error_mm) / abs(none_error_mm)) * 100.0


@dataclass
class ThicknessResult:
    thickness_mm: float
    cuts: list[Cut]
    planed_scan: str
    plan: dict[str, Any]
    robot: dict[str, Any]
    part: dict[str, Any]
    open_loop_tracking_mm: dict[str, float] | None
    wall_s: float
    holds: int = 0
    cell: dict[str, Any] = field(default_factory=dict)  # the cell the predictions used, and its fit
    late_redos: int = 0  # passes redone because the host did not run them in real time
    real_time_wait_s: float = 0.0  # waited after interrupted passes for the host to keep time again

    def cut(self, strategy: str) -> Cut:
        return next(c for c in self.cuts if c.strategy == strategy)


def _pose_path(points: list[tuple[float, float]], feed_mm_min: float, label: str) -> ToolPath:
    pts = np.array([[x, y, TIP_Z_MM, *TOOL_DOWN_ABC_DEG] for x, y in points])
    return ToolPath(pts, feed_mm_min, provenance={"description": label})


def travel_mm_s(step_mm: float) -> float:
    """Approach and retract speed, in air: 75 % of the daemon's per-cycle step limit (a path's feed
    must stay under 80 % of it), at most 18 mm/s.

    Faster, the feedback's lead over the servo lag (~70 ms of dead time and lag in the loop) comes
    near the daemon's ±3 mm "off the nominal path" limit: at 45 mm/s it faulted there.  A quick
    run's cuts already move at 16.4 mm/s (82 mm/min x 12); the retracts are half of a run's time.
    """
    return min(0.75 * step_mm / CYCLE_S, 18.0)


def retract_path(end_y_mm: float, feed_scale: float, step_mm: float = 0.1) -> ToolPath:
    """Off the wall in −Y past the exit edge (the cutter's edge 3 mm clear of the raw face), then
    back along X in front of the plate: never back through the material."""
    x_end, x_start = PLATE_X_MM[1] + 20.0, PLATE_X_MM[0] - 20.0
    feed = travel_mm_s(step_mm) * 60.0 / feed_scale  # the daemon multiplies every path's feed
    return _pose_path([(x_end, end_y_mm), (x_end, -16.0), (x_start, -16.0)], feed, "retract")


# The daemon's refusal code for a stalled tracker stream: a start or resume worth trying again.
_STALE = Refusal.TRACKER_STALE.value


class HeldCut(RtctlError):
    """The daemon held the robot during a cut: redo it (the part is restored first)."""


# A pass in which more than this share of the replies reached the robot too late (its <Delay>)
# was not run in real time: on a host that starves the cell of CPU the robot stands still for
# those cycles while its servo settles on its commanded pose, and the pass's figures measure the
# host, not the controller.  A host that keeps the 4 ms cycle has ~0.1 %; the CI runs whose
# tracking figures went past 0.1 mm had 16-20 % in the cut that did.
LATE_REPLY_REDO_SHARE = 0.05
# After an interrupted pass the next one waits until the cell runs in real time again: at most this
# share of late replies in a window of the robot standing still.  A starved host stays starved for
# a minute or more (a CI run here: 16-34 % late replies in every pass for a minute, while the VM's
# steal time was 30-40 %, and a cut's four tries were all spent in it), so redoing at once only
# spends the tries.
REAL_TIME_LATE_SHARE = 0.01
REAL_TIME_WINDOW_S = 2.0
REAL_TIME_WAIT_MAX_S = 120.0


def late_reply_share(first: dict[str, Any], last: dict[str, Any]) -> float:
    """The share of the robot's packets between two daemon statuses whose replies it got too late."""
    cycles = int(last["cycles"]) - int(first["cycles"])
    late = int(last["robot_late_count"]) - int(first["robot_late_count"])
    return max(late, 0) / cycles if cycles > 0 else 0.0


def _robot_restarted(status: dict[str, Any]) -> bool:
    """The daemon's fault is the robot's RSI restart (an unacknowledged ``rsi_restart`` alarm)."""
    return any(a.get("code") == "rsi_restart" and not a.get("acked") for a in status.get("alarms") or [])


class _Session:
    """One cell (with the plate) and one daemon; runs paths through the daemon's API."""

    def __init__(self, cfg: ExperimentConfig, cell: CellProcess, daemon: DaemonProcess, work: Path) -> None:
        self.cfg, self.cell, self.daemon, self.work = cfg, cell, daemon, work
        self.n = 0
        self.holds = 0
        self.late_redos = 0  # passes redone for late replies (LATE_REPLY_REDO_SHARE)
        self.interrupted = False  # the last pass ended in HeldCut: wait for real time (run)
        self.real_time_wait_s = 0.0  # spent waiting for it, in all
        self.clock, self.sleep = time.monotonic, time.sleep  # the tests inject both

    def wait_for_real_time(self, label: str) -> None:
        """Wait until the robot gets its replies in time again (REAL_TIME_LATE_SHARE over
        REAL_TIME_WINDOW_S), for at most REAL_TIME_WAIT_MAX_S; then the pass starts anyway and is
        judged by its own late replies, as every pass is."""
        t0 = self.clock()
        while True:
            first = self.daemon.api("status")
            self.sleep(REAL_TIME_WINDOW_S)
            late = late_reply_share(first, self.daemon.api("status"))
            waited = self.clock() - t0
            if late <= REAL_TIME_LATE_SHARE or waited >= REAL_TIME_WAIT_MAX_S:
                break
        self.real_time_wait_s += waited
        if waited > REAL_TIME_WINDOW_S * 1.5:
            how = "in time again" if late <= REAL_TIME_LATE_SHARE else f"still {100 * late:.0f} % late"
            self.cfg.progress(f"    {label}: waited {waited:.0f} s for the cell to run in real time ({how})")

    def run(self, path: ToolPath, label: str, timeout_s: float = 1200.0, redo_on_hold: bool = False) -> float:
        """Run one pass to its end; its wall time (s).  HeldCut: redo it (see the callers)."""
        if self.interrupted:
            self.wait_for_real_time(label)
            self.interrupted = False
        try:
            return self._run(path, label, timeout_s, redo_on_hold)
        except HeldCut:
            self.interrupted = True
            raise

    def _run(self, path: ToolPath, label: str, timeout_s: float, redo_on_hold: bool) -> float:
        self.n += 1
        f = self.work / f"{self.n:02d}-{label.replace(' ', '')}.path"
        save_path(path, f)
        t0 = time.monotonic()
        for cmd, extra in (("load", {"path": str(f)}), ("arm", {})):
            r = self.daemon.api(cmd, **extra)
            if not r.get("ok"):
                raise RtctlError(f"daemon refused {cmd} for {label}: {r.get('error')}")
        self._start(label)
        last_report = -1.0
        deadline = t0 + timeout_s
        first: dict[str, Any] | None = None
        while time.monotonic() < deadline:
            st = self.daemon.api("status")
            first = first or st
            self.cfg.on_status(label, st)
            if st["state"] == "done":
                late = late_reply_share(first, st)
                if (
                    redo_on_hold
                    and label != "retract"
                    and late > LATE_REPLY_REDO_SHARE
                    and self.late_redos < 50
                ):
                    self.late_redos += 1
                    self.cfg.progress(
                        f"    {label}: {100 * late:.0f} % of the replies reached the robot too late "
                        f"(this machine did not run the cell in real time); the pass will be redone"
                    )
                    raise HeldCut(f"{100 * late:.0f} % late replies")
                return time.monotonic() - t0
            if st["state"] == "hold" and self.holds < 50:
                # A stale tracker sample holds the robot.  Mid-cut the held tool leaves a dwell
                # mark and the resume restarts at full feed, so a held cut is redone on a fresh
                # planed plate (HeldCut); elsewhere the operator's answer is "resume".
                self.holds += 1
                alarm = (st.get("alarms") or [{}])[-1].get("message", "")
                if redo_on_hold:
                    self.cfg.progress(f"    {label}: HOLD ({alarm}); the pass will be redone")
                    self.daemon.api("stop")
                    raise HeldCut(alarm)
                self.cfg.progress(f"    {label}: HOLD ({alarm}); resuming")
                time.sleep(0.3)
                self._resume(label)
                continue
            if st["state"] == "fault" and _robot_restarted(st) and self.holds < 50:
                # The robot's RSI timed out (its Timeout: late replies in a row, on a busy
                # machine) and its program switched RSI on again; the daemon faults, as it must,
                # with the tool wherever it stopped.  The operator's answer: acknowledge, back off
                # and redo the pass, as for a held cut.
                self.holds += 1
                self.cfg.progress(
                    f"    {label}: the robot restarted RSI; acknowledged, the pass will be redone"
                )
                self.daemon.api("ack")
                raise HeldCut("robot restarted RSI")
            if st["state"] in ("fault", "hold", "idle"):
                raise RtctlError(f"{label}: daemon {st['state']}: {st.get('alarms')}")
            p = float(st.get("progress") or 0.0)
            if label != "retract" and st["phase"] == "cut" and p - last_report >= 0.25:
                last_report = p
                err = st.get("error_mm")
                self.cfg.progress(
                    f"    {label:<18} {100 * p:5.1f} %" + (f"  tracking {err:.3f} mm" if err else "")
                )
            time.sleep(0.2)
        raise RtctlError(f"{label}: not done after {timeout_s:.0f} s")

    def _resume(self, label: str) -> None:
        """Resume a held pass, as the operator does; a refusal that the next status explains is
        left to it.

        Refused on a stale tracker sample (the stream stalled again) or while the robot's RSI is
        down (it timed out and its program will switch RSI on again), the pass is still held and
        the next status poll resumes it again or sees the fault the restart brings; refused because
        the daemon left the hold meanwhile, the poll handles that state.  Refused while still held,
        with the robot there, for any other reason, it is final.
        """
        r = self.daemon.api("resume")
        if r.get("ok"):
            return
        error = str(r.get("error"))
        st = self.daemon.api("status")
        if r.get("code") != _STALE and st["state"] == "hold" and st["robot_connected"]:
            raise RtctlError(f"daemon refused resume for {label}: {error}")
        self.cfg.progress(f"    {label}: resume refused ({error})")

    def _start(self, label: str, timeout_s: float = 30.0) -> None:
        """Start the armed path, again after the robot's RSI session is back if it was down.

        On a busy machine the robot's RSI can time out (100 late replies in a row, the robot's
        Timeout) between two passes; its program calls RSI_ON again a second later.  Meanwhile
        the daemon refuses the start ("robot not connected"), as it must, and the operator presses
        start again once the robot is back.  A stalled tracker stream (its newest sample older
        than the staleness limit) is refused the same way and tried again a moment later.  Any
        other refusal is final.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            # Connected before and after a refusal: it was not the robot's RSI (its restart
            # takes a second, never the few milliseconds between these calls).
            _wait_connected(self.daemon, timeout_s=max(1.0, deadline - time.monotonic()))
            r = self.daemon.api("start")
            if r.get("ok"):
                return
            error = str(r.get("error"))
            stale = r.get("code") == _STALE
            if (not stale and self.daemon.api("status")["robot_connected"]) or time.monotonic() > deadline:
                raise RtctlError(f"daemon refused start for {label}: {error}")
            self.cfg.progress(f"    {label}: start refused ({error}); trying again")
            if stale:
                time.sleep(0.2)

    def part(self, action: str, name: str = "default") -> dict[str, Any]:
        r = self.cell.request("part", action=action, name=name)
        if "error" in r:
            raise RtctlError(f"cell part {action}: {r['error']}")
        return r

    def scan(self, name: str, surface: str = "current") -> str:
        # The scanner's noise is seeded by the scan's name, the same in every run (hash() of a
        # str is salted per process: the same experiment scanned differently each time).
        seed = zlib.crc32(name.encode()) % 10_000
        r = self.cell.request("scan", name=name, surface=surface, seed=seed, timeout_s=30.0)
        if "error" in r:
            raise RtctlError(f"cell scan: {r['error']}")
        return str(r["file"])


def path_error_mm(true_tool: np.ndarray, intended: ToolPath) -> np.ndarray:
    """The true tool's distance (mm) from the intended path, normal to the feed (Y and Z at the
    same X), over the plate; the feed's own lag is not a path error."""
    want = intended.commanded_mm_deg
    x = true_tool[:, 0]
    inside = (x > PLATE_X_MM[0]) & (x < PLATE_X_MM[1])
    dy = true_tool[inside, 1] - np.interp(x[inside], want[:, 0], want[:, 1])
    dz = true_tool[inside, 2] - np.interp(x[inside], want[:, 0], want[:, 2])
    return np.asarray(np.hypot(dy, dz), float)


def _cut_segments(recording: Path) -> list[np.ndarray]:
    """Per-cycle tracking error norm (mm) of each stretch of the recording in the cut phase,
    over the cycles that had a measurement."""
    cols = load_recording(recording)
    en = np.linalg.norm(np.stack([cols["e_x"], cols["e_y"], cols["e_z"]], axis=1), axis=1)
    # A cycle without a tool pose (the estimate older than the staleness limit for one cycle
    # after a stall, while the newest sample is fresh) records NaN: no error was measured, and
    # it neither ends the stretch nor makes its RMS NaN (rtctl summary leaves them out alike).
    return [en[a:b][~np.isnan(en[a:b])] for a, b in cut_stretches(cols)]


def run_thickness(t: float, cfg: ExperimentConfig, calibration_only: bool = False) -> ThicknessResult:
    """The whole experiment for one starting thickness (see the module docstring).

    Without ``cfg.cell`` the cell's compliance is fitted from this plate's uncompensated cut (only
    at ``cfg.calibration_thickness_mm`` when one is set); ``calibration_only`` stops there (planing,
    that cut, the fit): the calibration cut on a plate that is not one of the run's.
    """
    t_start = time.monotonic()
    say = cfg.progress
    if cfg.cell is None and cfg.calibration_thickness_mm not in (None, t):
        raise RtctlError(
            f"{t:g} mm: no cell compliance to predict with; calibrate on the "
            f"{cfg.calibration_thickness_mm:g} mm cut first (run_experiment does)"
        )
    work = cfg.workdir / (f"{t:g}mm" + ("-calibration" if calibration_only else ""))
    work.mkdir(parents=True, exist_ok=True)
    say(f"[{t:g} mm] model-based plan (force model + FE grid) ...")
    # The predictive plans, the cell's fit and the tool's load on the tool as the dial measured it;
    # the thesis recipe on the thesis's tool (thesis_plan).
    inputs = PlanInputs(
        thickness_mm=t,
        material=cfg.material,
        cut=CutConditions(radial_depth_mm=cfg.desired_doc_mm),
        tool=cfg.tool or EndMill(),
        coefficients=cfg.coefficients,
    )
    cache = cfg.cache_dir or cfg.workdir / "cache"
    with _twin_wall_built(t, cache):
        plan, grid = thesis_plan(inputs, cache)
    say(
        f"[{t:g} mm]   rigid {_mm(plan.doc_rigid_mm)}, compliant {_mm(plan.doc_compliant_mm)}, "
        f"angle {plan.angle_comp_deg:.3f} deg ({plan.plan_s:.1f} s{', cached' if not plan.plan_s else ''})"
    )
    k = cfg.feed_scale
    nominal = thesis_cut_path(cfg.desired_doc_mm)
    y0 = float(nominal.points_mm_deg[0, 1])
    nominal_x0 = float(nominal.points_mm_deg[0, 0])
    rsi_port = free_port(kind=2)
    cell_args = (
        "--part-thickness-mm",
        f"{t:g}",
        "--part-cache-dir",  # the cell builds or loads its own wall, never the planner's grid
        str(cfg.cache_dir or cfg.workdir / "cache"),
        "--cell-seed",
        str(cfg.cell_seed),
        *(a for g in cfg.cell_without for a in ("--cell-without", g)),
        "--part-time-scale",
        f"{k:g}",
        "--scan-out",
        str(cfg.scan_dir or work / "scans"),
        "--seed",
        str(cfg.seed),
    )
    daemon_cfg: dict[str, dict[str, Any]] = {
        "control": {"feed_scale": k, "approach_speed_mm_s": travel_mm_s(cfg.step_mm)},
        # limits.tracker_stale_ms stays at its 20 ms: longer is not free, the PID then acts on an
        # error (feed x age) stale, and 50-200 ms faulted quick runs on the ±3 mm path limit.
        "limits": {"step_mm": cfg.step_mm},
        "api": {"path_dirs": [str(work)]},  # where each pass's path file is written (_Session._run)
    }
    cuts: list[Cut] = []
    with ExitStack() as stack:
        cell = _start(stack, lambda: CellProcess(work, rsi_port, *cell_args, max_seconds=3600), say)
        daemon = _start(
            stack,
            lambda: DaemonProcess(
                work, rsi_port, cell.tracker_port, config=daemon_cfg, name="daemon", max_seconds=3600
            ),
            say,
        )
        s = _Session(cfg, cell, daemon, work)
        _wait_connected(daemon)
        say(f"[{t:g} mm] planing pass ({PLANING_FEED_MM_MIN:g} mm/min)")
        s.part("reset")

        def back_off() -> None:
            """From wherever the tool stopped: off the wall (−Y), then back in front of the plate;
            from where it stopped again if the back-off itself is held or interrupted.

            A held back-off is started afresh rather than resumed (but the last try): a new path
            starts from the commanded pose, with nothing left of the held one.  Resumed back-offs on
            a stalling machine once ended in correction_limit faults; the likely cause, late replies
            leaving the setpoint ahead of the robot, is fixed in the daemon (Controller._undo_lost).
            """
            # A back-off is a few seconds in air: on a stalling machine it is simply tried again
            # (six times: more than the four tries of a cut, each of which follows one back-off).
            tries = 6
            for attempt in range(tries):
                x, y = (float(v) for v in cell.request("pose")["commanded"][:2])
                pts = [(x, y), (x, -16.0)] if y > -15.5 else [(x, y)]
                if abs(x - nominal_x0) > 0.5:
                    pts.append((nominal_x0, -16.0))
                if len(pts) == 1:
                    return
                try:
                    path = _pose_path(pts, travel_mm_s(cfg.step_mm) * 60.0 / k, "back off")
                    s.run(path, "retract", redo_on_hold=attempt < tries - 1)
                    return
                except HeldCut:
                    continue
            raise RtctlError(f"back off: interrupted {tries} times")

        def robust(path: ToolPath, label: str, redo: Callable[[], object]) -> float:
            """Run a pass; if the daemon holds it (a stale tracker sample on a busy machine), stop,
            back off and redo it from a restored part: a resume at full feed overshoots, and a
            held cutter leaves a dwell mark.  The last of four tries resumes a hold instead (its
            figures then carry the dwell); an RSI restart interrupts even that one."""
            tries = 4
            for attempt in range(tries):
                try:
                    return s.run(path, label, redo_on_hold=attempt < tries - 1)
                except HeldCut:
                    back_off()
                    if label == "retract":
                        return 0.0  # backing off was the retract
                    redo()
            raise RtctlError(f"{label}: held or interrupted {tries} times (the last by an RSI restart)")

        # The predictive plans take their depths past this pass (rtctl/compensation/planing.py).
        planing = thesis_cut_path(0.0, PLANING_FEED_MM_MIN)
        robust(planing, "planing", lambda: s.part("reset"))
        robust(retract_path(y0 - cfg.desired_doc_mm, k, cfg.step_mm), "retract", lambda: None)
        s.part("snapshot", "planed")
        planed = s.scan(f"planed-{t:g}mm")
        planed_pts = load_point_cloud(planed)
        # The raw face below the cut, which every scan sees: each milled scan is registered there.
        raw_band = path_raw_band_z_mm(nominal, grid.geometry, inputs.tool.radius_mm)

        def cut(
            strategy: str,
            doc: float | None,
            tilt: float = 0.0,
            note: str = "",
            path: ToolPath | None = None,
            intended: ToolPath | None = None,
        ) -> Cut:
            """Cut a static plan (programmed depth ``doc``, tool tilt), or ``path`` as given.
            ``intended``: an open-loop cut's path without the robot's planned offsets, which its
            path error is measured against (the twin's true tool: no tracker measures it)."""
            c = Cut(strategy, doc, tilt, note)
            if doc is None:
                say(f"[{t:g} mm] {strategy}: not compensable ({note}); no cut")
                cuts.append(c)
                return c
            say(
                f"[{t:g} mm] {strategy}: programmed depth {doc:.3f} mm"
                + (f", tilt {tilt:.3f} deg" if tilt else "")
                + (f" ({note})" if note and path is not None else "")
            )
            s.part("restore", "planed")
            if path is None:
                path = compensated_path(
                    nominal,
                    static_y_mm=doc - cfg.desired_doc_mm,
                    tilt_deg=tilt,
                    provenance={"strategy": strategy},
                )
            paths[strategy] = path if intended is None else intended
            h0 = s.holds
            c0 = [int(cell.request("stats")["cycles"])]

            def restore() -> None:
                s.part("restore", "planed")
                c0[0] = int(cell.request("stats")["cycles"])  # the truth of the redone pass only

            c.wall_s = robust(path, strategy, restore)
            c.holds = s.holds - h0
            time.sleep(0.3)  # the recorder flushes every 0.1 s: the cut's last cycles are on disk
            if intended is None:
                seg = _cut_segments(s.daemon.recording())[-1]  # the cut phase just finished
            else:
                truth = cell.request("truth", last=int(cell.request("stats")["cycles"]) - c0[0])
                seg = path_error_mm(np.array(truth["true_tool"]), intended)
            if seg.size:  # else no cycle of it had a tool pose: no tracking figure (None)
                c.tracking_rms_mm = float(np.sqrt(np.mean(seg**2)))
                c.tracking_max_mm = float(seg.max())
                c.tracking_trace_mm = seg[:: max(1, seg.size // 400)].round(4).tolist()
            end_y = float(path.commanded_mm_deg[-1, 1])  # where the cut left the tool
            robust(retract_path(end_y, k, cfg.step_mm), "retract", lambda: None)
            c.scan_file = s.scan(f"milled-{t:g}mm-{strategy.replace(' ', '')}")
            m = analyse_cut(
                planed_pts, load_point_cloud(c.scan_file), cfg.desired_doc_mm, raw_band_z_mm=raw_band
            )
            c.error_mm, c.actual_doc_mm, c.angle_deg = m.error_mm, m.actual_doc_mm, m.angle_between_deg
            say(
                f"[{t:g} mm]   part error {m.error_mm:+.3f} mm (depth {m.actual_doc_mm:.3f} mm, "
                f"planes {m.angle_between_deg:.3f} deg apart), {c.wall_s:.0f} s"
            )
            cuts.append(c)
            return c

        paths: dict[str, ToolPath] = {}
        none = cut("none", cfg.desired_doc_mm)
        assert none.actual_doc_mm is not None
        compliance, cell_info = cfg.cell, {}
        if compliance is None:
            cal_file = work / "cell.toml"
            compliance, fit = calibrate(
                inputs,
                grid,
                planed_pts,
                load_point_cloud(none.scan_file),
                nominal,
                cal_file,
                (planed, none.scan_file),
                planing_path=planing,
            )
            cell_info = {"fitted_here": True, "file": str(cal_file), **fit.as_dict()}
            if cfg.robot_kit is not None:
                # The same tracker-guided cut measures the cut's force on the arm, for the cuts
                # without the tracker on this plate or later ones (rtctl/demo/tracker_free.py).
                scale, force_info = measured_force_scale(
                    cfg.robot_kit,
                    s.daemon.recording(),
                    inputs,
                    inputs.cutting_coefficients(),
                    none.actual_doc_mm,
                )
                cfg = replace(cfg, robot_kit=replace(cfg.robot_kit, force_scale=scale))
                cell_info["tool_force"] = force_info
                say(
                    f"[{t:g} mm] the arm under this cut: deflected "
                    f"{force_info['measured_deflection_mm']} mm, the force model's "
                    f"{force_info['model_deflection_mm']} mm: its force x {force_info['force_scale']}"
                )
            say(
                f"[{t:g} mm] cell fitted from this cut: vise {compliance.vise_rad_per_n_mm:.3e} "
                f"rad/(N·mm), translational {compliance.translational_mm_per_n:.3e} mm/N; its model "
                f"predicts {fit.predicted_error_mm:+.3f} mm for this cut, "
                f"measured {fit.measured_error_mm:+.3f} mm"
            )
        else:
            cell_info = {"fitted_here": False, **compliance.as_dict()}
        eps = error_fraction(cfg.desired_doc_mm, none.actual_doc_mm)
        want = set(cfg.strategies) if not calibration_only else set()
        if "data-driven" in want:
            try:
                cut("data-driven", geometric_series_doc_mm(cfg.desired_doc_mm, eps), note=f"eps {eps:.3f}")
            except RtctlError as exc:
                cut("data-driven", None, note=str(exc))
        notes = "; ".join(plan.notes) or "eps >= 1"
        if "rigid" in want:
            cut("rigid", plan.doc_rigid_mm, note=f"eps {plan.eps_rigid:.3f}" if plan.doc_rigid_mm else notes)
        if "compliant" in want:
            cut(
                "compliant",
                plan.doc_compliant_mm,
                note=f"eps {plan.eps_compliant:.3f}" if plan.doc_compliant_mm else notes,
            )
        if "compliant + angle" in want:
            cut(
                "compliant + angle",
                plan.doc_compliant_mm,
                plan.angle_comp_deg if plan.doc_compliant_mm else 0.0,
                note=f"tilt {plan.angle_comp_deg:.3f} deg" if plan.doc_compliant_mm else notes,
            )
        predictor = PlatePredictor(inputs, grid, compliance, planed_pts, nominal, planing)
        for strategy in (s for s in PREDICTIVE if s in want):
            try:
                pp, ppath = predictor.plan(strategy)
            except RtctlError as exc:  # NotCompensable / Convergence: said, not cut
                cut(strategy, None, note=str(exc))
                continue
            off, tilt = pp.offset_y_mm, pp.tilt_deg
            cut(
                strategy,
                cfg.desired_doc_mm + float(off.mean()),
                float(tilt.mean()),
                note=f"offset {off.min():+.3f}..{off.max():+.3f} mm"
                if pp.spatial
                else f"offset {off[0]:+.3f} mm",
                path=ppath,
            )
        # The robot's figures over the tracker-guided cuts: the cut without the tracker below
        # takes another daemon, and the robot's RSI times out while they change over.
        robot = cell.request("stats")
        if NO_TRACKER in want:
            # The best plan's path, and the robot's predicted error on top, streamed open loop by a
            # daemon without a tracker (feedback off: rtctl run --dry-run).
            try:
                pp, best = predictor.plan("predictive spatial + angle")
            except RtctlError as exc:
                cut(NO_TRACKER, None, note=str(exc))
            else:
                assert cfg.robot_kit is not None  # run_experiment calibrates it
                planned_file = work / "no-tracker.path"
                planned, _off = cfg.robot_kit.compensate(
                    best, inputs, inputs.cutting_coefficients(), out_name=str(planned_file)
                )
                save_path(planned, planned_file)
                s.daemon.stop()
                open_cfg = merge_config({"control": {"feedback": False}}, daemon_cfg)
                s.daemon = _start(
                    stack,
                    lambda: DaemonProcess(
                        work, rsi_port, None, config=open_cfg, name="no-tracker", max_seconds=3600
                    ),
                    say,
                )
                _wait_connected(s.daemon)
                said = planned.robot_offsets or {}
                cut(
                    NO_TRACKER,
                    cfg.desired_doc_mm + float(pp.offset_y_mm.mean()),
                    float(pp.tilt_deg.mean()),
                    note=f"robot offsets up to {said.get('offset_max_mm', 0.0):.3f} mm, "
                    f"local model held out {said.get('held_out_rms_mm', 0.0):.4f} mm",
                    path=planned,
                    intended=best,
                )
        for c in cuts:  # the calibrated model's prediction for every path that was cut
            if c.strategy in paths:
                st = predictor.predict(paths[c.strategy])
                c.predicted_error_mm, c.predicted_tilt_deg = st.error_mm, st.tilt_deg
                c.predicted_interval_mm = st.interval_mm
        part = s.part("state")
        s.daemon.stop()
        open_loop = None
        if cfg.open_loop_pass and not calibration_only:
            say(f"[{t:g} mm] open-loop air pass (no tracker feedback, 20 mm off the wall)")
            air = thesis_cut_path(cfg.desired_doc_mm - 20.0)
            air_file = work / "air.path"
            save_path(air, air_file)
            c0 = int(cell.request("stats")["cycles"])
            with DaemonProcess(
                work,
                rsi_port,
                cell.tracker_port,
                "--path",
                str(air_file),
                "--dry-run",
                config=daemon_cfg,
                name="open-loop",
                max_seconds=1200,
            ) as ol:
                _wait_done(ol, on_status=lambda st: cfg.on_status("open-loop air pass", st))
                ol.stop()
            # A dry run has no tracker feedback, so its recording has no measured pose: the error
            # is read from the cell's ground truth, true tool against the commanded (= nominal) path
            # over the pass.
            truth = cell.request("truth", last=int(cell.request("stats")["cycles"]) - c0)
            tool, cmd = np.array(truth["true_tool"]), np.array(truth["commanded"])
            inside = (cmd[:, 0] > AIR_X_MM[0]) & (cmd[:, 0] < AIR_X_MM[1])
            if inside.any():
                e = np.linalg.norm(tool[inside, :3] - cmd[inside, :3], axis=1)
                open_loop = {"rms": float(np.sqrt(np.mean(e**2))), "max": float(e.max()), "n": int(e.size)}
    plan_info = {
        "eps_rigid": plan.eps_rigid,
        "eps_compliant": plan.eps_compliant,
        "doc_rigid_mm": plan.doc_rigid_mm,
        "doc_compliant_mm": plan.doc_compliant_mm,
        "angle_comp_deg": plan.angle_comp_deg,
        "notes": plan.notes,
        "plan_s": plan.plan_s,
        "data_driven_eps": eps,
    }
    return ThicknessResult(
        t,
        cuts,
        planed,
        plan_info,
        robot,
        part,
        open_loop,
        time.monotonic() - t_start,
        s.holds,
        cell_info,
        s.late_redos,
        s.real_time_wait_s,
    )


@contextmanager
def _twin_wall_built(t: float, cache: Path) -> Iterator[None]:
    """Build the twin's own wall (17 s at first, cached after) in a worker process while the
    planner plans: the cell loads it from the cache, as it has only 30 s to come up.  The wall is
    the twin's 6061-T6 (its own elastic constants, sim/twin_grid.py), whatever the planner uses."""
    from rtctl.sim.twin_grid import grid_file

    material = "6061-T6"
    if grid_file(t, material, cache).exists():
        yield
        return
    with tempfile.TemporaryFile("w+") as stderr:  # a file, not a pipe: a full pipe would stall it
        argv = [sys.executable, "-m", "rtctl.sim.twin_grid", f"{t:g}", material, str(cache)]
        worker = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=stderr, text=True)
        try:
            yield
        except BaseException:  # the planner failed: do not wait for the wall
            worker.kill()
            worker.wait()
            raise
        code = worker.wait()
        if code != 0:
            stderr.seek(0)
            tail = stderr.read()[-2000:].strip()
            raise RtctlError(f"building the twin's {t:g} mm wall failed (exit {code}): {tail}")


P = TypeVar("P", CellProcess, DaemonProcess)


def _start(stack: ExitStack, make: Callable[[], P], say: Callable[[str], None], tries: int = 3) -> P:
    """Start a process, again if it did not come up in its 30 s (a busy shared machine)."""
    for i in range(tries):
        try:
            return stack.enter_context(make())
        except RuntimeError as exc:
            if i == tries - 1:
                raise
            say(f"    process start failed ({str(exc).splitlines()[0]}); retrying")
    raise AssertionError("unreachable")


def _wait_connected(daemon: DaemonProcess, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = daemon.api("status")
        tracker = st["tracker"]  # None: none configured; "used" False: feedback off, none needed
        needed = tracker is not None and tracker.get("used", True)
        if st["robot_connected"] and (not needed or tracker["connected"]):
            return
        time.sleep(0.1)
    raise RtctlError("robot or tracker did not connect to the daemon")


def _wait_done(
    daemon: DaemonProcess,
    timeout_s: float = 1200.0,
    on_status: Callable[[dict[str, Any]], None] = lambda _s: None,
) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            st = daemon.api("status")
        except (OSError, ValueError):
            time.sleep(0.2)
            continue
        on_status(st)
        if st["state"] in ("done", "fault", "hold"):
            return
        time.sleep(0.2)
    raise RtctlError("open-loop pass did not finish")


def _mm(v: float | None) -> str:
    return "not compensable" if v is None else f"{v:.3f} mm"


def slotting_coefficients(cfg: ExperimentConfig) -> CuttingCoefficients:
    """``rtctl sim slotting`` on the demo's cell and ``rtctl plan calibrate`` of its CSV."""
    from rtctl.demo.slotting import calibrated_coefficients
    from rtctl.sim.cells import draw_cell

    k, info = calibrated_coefficients(draw_cell(cfg.cell_seed), cfg.workdir / "slotting")
    cfg.progress(
        f"slotting tests on the cell (seed {cfg.cell_seed}): {info['tests']} slots -> Ktc "
        f"{k.ktc_n_mm2:.0f} Krc {k.krc_n_mm2:.0f} N/mm², Kte {k.kte_n_mm:.1f} Kre {k.kre_n_mm:.1f} N/mm"
    )
    return k


def dial_tool_of(cfg: ExperimentConfig) -> EndMill:
    """``rtctl sim dial`` on the demo's end mill: the planner's tool with the runout it reads."""
    from rtctl.demo.slotting import dial_tool
    from rtctl.sim.cells import draw_cell

    tool, info = dial_tool(draw_cell(cfg.cell_seed))
    cfg.progress(
        "dial indicator on the end mill's flutes: "
        + " ".join(f"{v * 1000:+.1f}" for v in info["dial_mm"])
        + f" µm -> runout {tool.runout_mm * 1000:.1f} µm at {tool.runout_phase_deg % 360:.0f}° from flute 0"
    )
    return tool


def run_experiment(cfg: ExperimentConfig) -> list[ThicknessResult]:
    """Every thickness of ``cfg``; the predictive plans are calibrated on *one* cut: the
    uncompensated cut of the first plate, or at ``calibration_thickness_mm`` when that thickness is
    run (first), else a calibration run on such a plate before the others (planing, the cut, the
    fit).  Before any plate, the cell's cutting coefficients from slotting tests on it (unless
    ``cfg.coefficients`` is given), as a user with a dynamometer starts."""
    if cfg.coefficients is None:
        cfg = replace(cfg, coefficients=slotting_coefficients(cfg))
    if cfg.tool is None:
        cfg = replace(cfg, tool=dial_tool_of(cfg))
    if NO_TRACKER in cfg.strategies and cfg.robot_kit is None:
        kit = calibrate_robot(cfg.workdir / "robot-local", cfg.cell_seed, cfg.desired_doc_mm, cfg.progress)
        cfg = replace(cfg, robot_kit=kit)
    thick = list(cfg.thicknesses_mm)
    cal = cfg.calibration_thickness_mm if cfg.calibration_thickness_mm is not None else thick[0]
    results: list[ThicknessResult] = []
    cell = cfg.cell
    if cell is None:
        if cal in thick:
            thick.remove(cal)
            first = run_thickness(cal, cfg)
            results.append(first)
        else:
            cfg.progress(f"[{cal:g} mm] calibration cut: the cell's compliance from one uncompensated cut")
            first = run_thickness(cal, cfg, calibration_only=True)
            cfg.progress(f"[{cal:g} mm] calibration: {first.wall_s:.0f} s")
        cell = load_cell(Path(first.cell["file"]))
        if cfg.robot_kit is not None and "tool_force" in first.cell:
            cfg = replace(
                cfg,
                robot_kit=replace(cfg.robot_kit, force_scale=tuple(first.cell["tool_force"]["force_scale"])),
            )
    for t in thick:
        results.append(run_thickness(t, replace(cfg, cell=cell, calibration_thickness_mm=cal)))
    order = {t: i for i, t in enumerate(cfg.thicknesses_mm)}
    return sorted(results, key=lambda r: order[r.thickness_mm])


def table(results: list[ThicknessResult], feed_scale: float = 1.0) -> dict[str, Any]:
    """The thesis's tables 4.7/4.8 from a run: part error (mm) and improvement (%) per strategy."""
    rows = []
    for r in results:
        e_none = r.cut("none").error_mm
        row: dict[str, Any] = {"thickness_mm": r.thickness_mm, "cell_fitted_here": r.cell.get("fitted_here")}
        for c in r.cuts:
            row[c.strategy] = {
                "programmed_doc_mm": c.programmed_doc_mm,
                "tilt_deg": c.tilt_deg,
                "error_mm": c.error_mm,
                "actual_doc_mm": c.actual_doc_mm,
                "angle_between_planes_deg": c.angle_deg,
                "improvement_pct": None if c.strategy == "none" else c.improvement_pct(e_none),
                "tracking_rms_mm": c.tracking_rms_mm,
                "tracking_max_mm": c.tracking_max_mm,
                "holds": c.holds,
                "note": c.note,
                "method": c.method,
                "predicted_error_mm": c.predicted_error_mm,
                "predicted_is_target": c.predicted_is_target,
                "predicted_interval_mm": c.predicted_interval_mm,
                "in_interval": c.in_interval,
                "predicted_tilt_deg": c.predicted_tilt_deg,
            }
        rows.append(row)
    return {
        "feed_scale": feed_scale,
        "error_sign": "nominal - actual radial depth (mm); > 0: wall left too thick",
        "improvement": "(1 - |error| / |error of the non-compensated cut|) x 100",
        "rows": rows,
    }
