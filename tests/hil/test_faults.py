"""Fault injection against the emulated cell: what the robot did, what the operator saw, what was
recorded.

Every case runs the daemon, the KRC4 emulator and the tracker as processes on loopback, starts the
example path (``--feed-scale 5``), injects one fault a moment into the cut, and checks three things:

- **robot**: the commanded pose (the emulator's ground truth, every cycle) never moves more than
  one per-cycle step (``limits.step_mm`` / ``step_deg``) between cycles, and after a fault that
  must stop motion it does not move at all;
- **operator**: the daemon's status shows the state and an alarm naming the fault;
- **recording**: every line parses, it holds exactly the cycles the daemon received, and its IPOC
  sequence has no holes other than those the robot itself made (packets it never sent).

Faults already covered elsewhere are not repeated: the beam break's hold *within one cycle* and
resume/abort (test_tracking.py), dropout's stillness and resume and bad datagrams (test_sgm.py),
spindle fault retract, SIGTERM and a broker killed mid-run (test_ops.py).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtctl.recording import load_recording
from rtctl.runtime.config import LimitsConfig
from rtctl.runtime.rsi_session import RSI_RESTART_GAP_MS
from rtctl.testing.mosquitto import Mosquitto
from rtctl.testing.procs import DaemonProcess, free_port

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = str(REPO / "examples" / "thesis-cut.path")
FAST = ("--feed-scale", "5")
LIMITS = LimitsConfig()
CYCLE_MS = 4
# This bench shares 2 cores with other timing tests (see RELIABILITY.md): like test_tui.py, the
# robot's Timeout is raised to 1000 cycles and tracker staleness to 250 ms, so a scheduler stall
# of the *test machine* is not mistaken for the fault under test.  Faults that need the real
# Timeout say so.  Both keep their default SCHED_FIFO (as deployed, and as the other HIL tests):
# without it, other processes on a busy 2-core box starve them into faults that are not the one
# under test.
CELL_ARGS = ("--timeout-cycles", "1000")
BENCH: dict[str, dict[str, Any]] = {"limits": {"tracker_stale_ms": 250.0}}
# A robot-side reset (RSI restarted, corrections dropped) sets the commanded pose to where the
# servo actually is: a step of at most the servo lag, which is the robot's doing, not ours.
SERVO_LAG_MM = 1.0


# ----------------------------------------------------------------------------- checks


def commanded(cell: Any) -> np.ndarray:
    """The robot's commanded pose of every cycle (emulator ground truth)."""
    return np.array(cell.request("truth")["commanded"])


def assert_sent_steps_bounded(cols: dict[str, np.ndarray]) -> dict[str, float]:
    """Every correction the daemon sent (relative mode: one cycle's motion) is within one step."""
    corr = np.stack([cols[f"corr_{k}"] for k in "xyzabc"], axis=1)
    assert np.all(np.abs(corr[:, :3]) <= LIMITS.step_mm + 1e-6), np.abs(corr[:, :3]).max()
    assert np.all(np.abs(corr[:, 3:]) <= LIMITS.step_deg + 1e-6), np.abs(corr[:, 3:]).max()
    return {"max_sent_mm": float(np.abs(corr[:, :3]).max()), "max_sent_deg": float(np.abs(corr[:, 3:]).max())}


def assert_never_jumps(cmd: np.ndarray, robot_resets: int = 0) -> dict[str, float]:
    """No cycle-to-cycle change of the commanded pose beyond one per-cycle step per axis."""
    d = np.abs(np.diff(cmd, axis=0))
    d[:, 3:] = np.minimum(d[:, 3:], 360.0 - d[:, 3:])  # angle branch changes are not motion
    over = (d[:, :3] > LIMITS.step_mm + 1e-6).any(axis=1) | (d[:, 3:] > LIMITS.step_deg + 1e-6).any(axis=1)
    # Only the robot's own resets may exceed a step, and only by the servo lag.
    assert over.sum() <= robot_resets, f"{over.sum()} jumps: {d[over][:5].round(4).tolist()}"
    assert np.all(d[over][:, :3] < SERVO_LAG_MM), d[over].round(4).tolist()
    return {"max_step_mm": float(d[~over][:, :3].max()), "max_step_deg": float(d[~over][:, 3:].max())}


def assert_still(cell: Any, seconds: float = 0.4) -> None:
    a = np.array(cell.request("pose")["commanded"])
    time.sleep(seconds)
    b = np.array(cell.request("pose")["commanded"])
    assert np.array_equal(a, b), f"robot moved while it should be still: {np.round(b - a, 5).tolist()}"


def alarm(st: dict[str, Any], needle: str) -> dict[str, Any]:
    hits = [a for a in st["alarms"] if needle in a["code"] or needle in a["message"]]
    assert hits, f"no alarm with {needle!r}: {st['alarms']}"
    return hits[-1]


def check_recording(file: Path, received: int, malformed: int = 0, gaps: int = 0) -> dict[str, np.ndarray]:
    """Every line parses, one line per cycle the daemon received, no IPOC holes but ``gaps``."""
    cols = load_recording(file)
    n = len(cols["ipoc"])
    assert n == received - malformed, f"recorded {n} cycles, the daemon received {received - malformed}"
    step = np.diff(cols["ipoc"])
    holes = np.flatnonzero(step != CYCLE_MS)
    assert len(holes) <= gaps, f"IPOC holes at rows {holes[:10].tolist()}: {step[holes][:10].tolist()}"
    assert np.all(cols["t_tx_ns"][:-1] > 0)  # every reply stamped (the last may be mid-flight)
    return cols


# ----------------------------------------------------------------------------- the fault table


@dataclass(frozen=True)
class Fault:
    """One injected fault and what must follow from it."""

    inject: Callable[[Any], object]
    state: str  # the daemon's state after the fault
    alarm: str | None  # text in an alarm's code or message; None: no alarm expected (see note)
    still: bool  # the robot must not move at all afterwards
    gaps: int = 0  # IPOC holes the robot makes itself (packets it never sent)
    resets: int = 0  # robot-side RSI restarts (each may step by the servo lag)
    after: Callable[[Any, Any, dict[str, Any]], None] | None = None
    note: str = ""
    cell_args: tuple[str, ...] = CELL_ARGS


def _tracker_reconnects(cell: Any, daemon: Any, st: dict[str, Any]) -> None:
    deadline = time.monotonic() + 10
    while True:
        tr = daemon.status()["tracker"]
        if tr["connected"] and tr["age_ms"] is not None and tr["age_ms"] < 50:
            break
        assert time.monotonic() < deadline, f"tracker did not reconnect: {tr}"
        time.sleep(0.1)
    assert_still(cell)  # reconnected, but nothing moves until the operator says so
    assert daemon.status()["state"] == "hold"
    reply = daemon.api("resume")
    assert reply["ok"], reply
    daemon.wait_state("running", "cut", timeout_s=5)


def _robot_counted_misses(cell: Any, daemon: Any, st: dict[str, Any]) -> None:
    robot = cell.request("stats")
    assert robot["late_replies"] >= 5 and robot["rsi_timeouts"] == 0
    time.sleep(0.1)
    assert daemon.status()["robot_late_count"] >= 5  # the operator sees the robot's own count


def _robot_stopped_itself(cell: Any, daemon: Any, st: dict[str, Any]) -> None:
    robot = cell.request("stats")
    # Stopped, then RSI_ON again (sessions that nobody answered, before the daemon was up, aside).
    assert robot["rsi_timeouts"] == 1 and robot["sessions"] - robot["rsi_on_failures"] == 2


# Each of the 50 packets sent 3 ms late leaves the daemon 1 ms of its cycle to answer.  A daemon
# that answers in the datagram callback makes most of them (reply p50 ~0.3 ms, ~0.7 ms on this VM
# at a load of 6); one that waited for the robot's schedule or a timer would miss every one.  The
# bound is loose on purpose: it separates those two, it does not benchmark the machine.
LATE_BURST_MAX_MISSED = 40
# A machine that stalls for a quarter second misses a whole burst whatever answers it, so a burst
# that missed more is sent again, up to this many in all: a daemon that waits misses every one.
LATE_BURSTS = 3


def late_bursts(cell: Any) -> list[int]:
    """Bursts of 50 packets 3 ms late (one is already sent), until one is answered inside its
    cycles or LATE_BURSTS were sent; the misses of each."""
    missed: list[int] = []
    while True:
        robot = cell.request("stats")
        assert robot["late_sent"] == 50 * (len(missed) + 1), robot
        missed.append(robot["late_sent_missed"] - sum(missed))
        if missed[-1] <= LATE_BURST_MAX_MISSED or len(missed) == LATE_BURSTS:
            return missed
        cell.request("late", count=50, extra_ms=3.0)
        time.sleep(1.0)


def _still_running(cell: Any, daemon: Any, st: dict[str, Any]) -> None:
    missed = late_bursts(cell)
    robot = cell.request("stats")
    assert robot["rsi_timeouts"] == 0
    print(
        f"late bursts: {missed} of 50 late packets missed their cycle; {robot['late_replies']} late"
        f" replies in the run, state {st['state']}"
    )
    assert missed[-1] <= LATE_BURST_MAX_MISSED, robot  # answered at once


FAULTS: dict[str, Fault] = {
    "tracker-beam-break": Fault(lambda c: c.tracker("beam_break 1.0"), "hold", "BEAM_BROKEN", still=True),
    "tracker-stale": Fault(lambda c: c.tracker("dropout 1.0"), "hold", "stale", still=True),
    "tracker-not-ready": Fault(lambda c: c.tracker("not_ready 1"), "hold", "NOT_READY", still=True),
    "tracker-disconnect": Fault(
        lambda c: c.tracker("disconnect"), "hold", "tracker", still=True, after=_tracker_reconnects
    ),
    "robot-drop-5": Fault(
        lambda c: c.request("drop", count=5),
        "running",
        None,
        still=False,
        gaps=1,
        after=_robot_counted_misses,
        note="5 packets lost: the path time is counted in cycles, so nothing jumps; no alarm, the "
        "robot's own late count in status is what the operator sees",
    ),
    "robot-drop-beyond-timeout": Fault(
        lambda c: c.request("drop", count=300),
        "fault",
        "rsi_restart",
        still=True,
        gaps=1,
        resets=1,
        after=_robot_stopped_itself,
        note="more than RSI's Timeout: the robot stops itself, calls RSI_ON again after 1 s",
        cell_args=("--timeout-cycles", "250"),
    ),
    "robot-late-burst": Fault(
        lambda c: c.request("late", count=50, extra_ms=3.0),
        "running",
        None,
        still=False,
        after=_still_running,
        note="50 packets each 3 ms late: answered at once, inside the cycle",
    ),
    "robot-restart-rsi": Fault(
        lambda c: c.request("restart_rsi"), "fault", "rsi_restart", still=True, gaps=1, resets=1
    ),
}


@pytest.mark.parametrize("name", list(FAULTS))
def test_fault(name: str, rtctl_cell: Any, rtctl_daemon: Any) -> None:
    f = FAULTS[name]
    cell = rtctl_cell(*f.cell_args)
    daemon = rtctl_daemon(cell, "--path", EXAMPLE, *FAST, config=BENCH)
    daemon.wait_state("running", "cut", timeout_s=60)
    time.sleep(0.3)
    f.inject(cell)
    if f.state == "running":
        time.sleep(1.0)
        st = daemon.status()
        assert st["state"] in ("running", "done"), st
    else:
        st = daemon.wait_state(f.state, timeout_s=5)
    if f.alarm is not None:
        alarm(st, f.alarm)
    if f.still:
        time.sleep(0.2)  # the servo settles on the held command
        assert_still(cell)
    if f.after is not None:
        f.after(cell, daemon, st)
    cell.request("rsi_off")
    final = daemon.status()
    cmd = commanded(cell)
    steps = assert_never_jumps(cmd, f.resets)
    daemon.stop()
    cols = check_recording(daemon.recording(), final["link"]["received"], final["link"]["malformed"], f.gaps)
    steps |= assert_sent_steps_bounded(cols)
    if f.still and name != "tracker-disconnect":
        # From the fault on, no recorded cycle asked for motion.
        # (the recording starts before the path does: idle and armed rows come first)
        started = int(np.argmax(cols["state"] == "running"))
        first = started + int(np.argmax(cols["state"][started:] != "running"))
        corr = np.stack([cols[f"corr_{k}"] for k in "xyzabc"], axis=1)
        assert np.all(corr[first:] == 0.0)
        assert np.all(cols["state"][first:] != "running")
    print(f"{name}: state {st['state']}, alarms {[a['code'] for a in st['alarms']]}, steps {steps}")


# ----------------------------------------------------------------------------- broker down at start


def test_broker_down_at_start_the_cut_runs_and_telemetry_connects_later(
    rtctl_cell: Any, rtctl_daemon: Any
) -> None:
    port = free_port()
    cell = rtctl_cell(*CELL_ARGS)
    cfg = {**BENCH, "mqtt": {"enabled": True, "port": port, "cell": "hil", "reconnect_max_s": 1.0}}
    daemon = rtctl_daemon(cell, "--path", EXAMPLE, *FAST, config=cfg)
    st = daemon.wait_state("running", "cut", timeout_s=60)  # no broker: the cut starts anyway
    assert st["telemetry"]["connected"] is False
    with Mosquitto(port=port):
        deadline = time.monotonic() + 10
        while not daemon.status()["telemetry"]["connected"]:
            assert time.monotonic() < deadline, "telemetry never connected to the late broker"
            time.sleep(0.1)
        assert daemon.status()["state"] in ("running", "done")
    cell.request("rsi_off")
    final = daemon.status()
    assert_never_jumps(commanded(cell))
    daemon.stop()
    assert_sent_steps_bounded(check_recording(daemon.recording(), final["link"]["received"]))
    assert cell.request("stats")["rsi_timeouts"] == 0


# ----------------------------------------------------------------------------- disk full


@contextmanager
def small_tmpfs(size: str) -> Iterator[Path]:
    """A tmpfs of ``size`` mounted for the test (needs root / CAP_SYS_ADMIN), unmounted after."""
    if shutil.which("mount") is None or os.geteuid() != 0:
        pytest.skip("needs root and mount(8) for a size-limited tmpfs")
    d = Path(tempfile.mkdtemp(prefix="rtctl-full-"))
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        d.rmdir()
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)
        d.rmdir()


def fill(directory: Path) -> None:
    """Take every free byte of the file system ``directory`` is on."""
    with open(directory / "filler", "wb") as f:
        try:
            while True:
                f.write(b"\0" * 65536)
        except OSError:
            pass


DISK_FULL_MAX_RSS_GROWTH_KB = 128


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def test_recorder_disk_full_holds_the_robot_and_keeps_what_was_written(
    rtctl_cell: Any, rtctl_daemon: Any
) -> None:
    with small_tmpfs("4m") as fs:
        cell = rtctl_cell(*CELL_ARGS)
        daemon = rtctl_daemon(
            cell, "--path", EXAMPLE, *FAST, config={**BENCH, "recorder": {"directory": str(fs)}}
        )
        daemon.wait_state("running", "cut", timeout_s=60)
        time.sleep(0.3)
        fill(fs)
        st = daemon.wait_state("hold", timeout_s=5)
        a = alarm(st, "recording")
        assert "No space left" in a["message"]
        time.sleep(0.2)
        assert_still(cell)
        assert not daemon.api("resume")["ok"]  # no cut we cannot record
        # What the daemon does with cycles it can no longer write: measured, see RELIABILITY.md.
        assert daemon.proc is not None
        rss0 = rss_kb(daemon.proc.pid)
        time.sleep(3.0)
        growth_kb = rss_kb(daemon.proc.pid) - rss0
        print(f"disk full: daemon RSS grew {growth_kb} kB in 3 s while holding")
        # 750 cycles in those 3 s: a recorder that queued the rows it cannot write would grow by
        # ~300 B a cycle, over 200 kB; holding must not turn into a leak that ends in the OOM killer.
        assert growth_kb < DISK_FULL_MAX_RSS_GROWTH_KB, growth_kb
        cell.request("rsi_off")
        assert_never_jumps(commanded(cell))
        robot = cell.request("stats")
        daemon.stop()
        rec = next(fs.glob("rtctl-*.csv"))
        cols = load_recording(rec)  # every complete line parses; a torn last line is dropped
        assert_sent_steps_bounded(cols)
        ipoc = cols["ipoc"]
        assert len(ipoc) > 500 and np.all(np.diff(ipoc) == CYCLE_MS)  # complete up to the fault
        # Written up to the moment the disk filled: the last recorded cycle is one that ran.
        assert "running" in set(cols["state"])
        assert robot["rsi_timeouts"] == 0
        print(f"disk full: {len(ipoc)} cycles on disk, last state {cols['state'][-1]}")


# ----------------------------------------------------------------------------- SIGKILL + restart


class Supervisor:
    """systemd's ``Restart=on-failure`` / ``RestartSec=``, as a loop: there is no systemd here.

    A daemon that exits non-zero or by a signal is started again after ``restart_s``; a clean
    exit (0) is left alone, as systemd would.
    """

    def __init__(self, make: Callable[[], DaemonProcess], restart_s: float = 0.5) -> None:
        self.make = make
        self.restart_s = restart_s
        self.runs: list[DaemonProcess] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, name="supervisor", daemon=True)

    @property
    def current(self) -> DaemonProcess:
        with self._lock:
            return self.runs[-1]

    def __enter__(self) -> Supervisor:
        self.runs.append(self.make().__enter__())
        self._thread.start()
        return self

    def _loop(self) -> None:
        while not self._stop.wait(0.05):
            p = self.current.proc
            assert p is not None
            rc = p.poll()
            if rc is None or rc == 0:
                continue
            if self._stop.wait(self.restart_s):
                return
            d = self.make().__enter__()
            with self._lock:
                self.runs.append(d)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(10)
        for d in self.runs:
            d.stop()


def test_sigkill_mid_cut_recording_intact_robot_stops_daemon_restarted(
    tmp_path: Path, rtctl_cell: Any
) -> None:
    cell = rtctl_cell("--timeout-cycles", "250")  # the robot stops itself within 1 s

    def make() -> DaemonProcess:
        # Same name: same config, socket and recordings directory, as a restarted unit has.
        return DaemonProcess(
            tmp_path, cell.rsi_port, cell.tracker_port, *FAST, name="unit", max_seconds=120, config=BENCH
        )

    with ExitStack() as stack:
        sup = stack.enter_context(Supervisor(make))
        first = sup.current
        # The robot calls RSI_ON on its own schedule, before the daemon listens: a daemon that
        # binds in the last cycles of such a session answers it too late, the robot stops RSI and
        # calls it again (a CI run: 10 late answers, then an IPOC gap of 1.36 s, all while idle).
        # What this test checks starts with the first steady session: the robot's counts and the
        # recording's rows are taken from there (both clocks are CLOCK_MONOTONIC).
        deadline = time.monotonic() + 30
        while not (st0 := first.api("status"))["robot_connected"]:
            assert time.monotonic() < deadline, st0
            time.sleep(0.05)
        base = cell.request("stats")  # first, so the rows after t_steady_ns are all in its counts
        t_steady_ns = time.monotonic_ns()
        assert first.api("load", path=EXAMPLE)["ok"] and first.api("arm")["ok"]
        deadline = time.monotonic() + 30
        while not (reply := first.api("start"))["ok"]:
            assert time.monotonic() < deadline, reply
            time.sleep(0.2)
        deadline = time.monotonic() + 60
        while first.api("status")["phase"] != "cut":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(1.0)
        before = cell.request("stats")
        first.signal(signal.SIGKILL)
        time.sleep(0.1)
        at_kill = cell.request("stats")
        # The robot gets silence: it holds (HOLDON=0: zero correction) and stops after Timeout.
        deadline = time.monotonic() + 5
        while not cell.request("stats")["rsi_stopped"]:
            assert time.monotonic() < deadline, "the robot did not stop after the daemon died"
            time.sleep(0.05)
        # The supervisor restarts the daemon; the robot's program calls RSI_ON again after 1 s.
        deadline = time.monotonic() + 30
        while len(sup.runs) < 2 or not _answers(sup.current):
            assert time.monotonic() < deadline, "daemon not restarted"
            time.sleep(0.1)
        second = sup.current
        deadline = time.monotonic() + 10
        while not (st := second.api("status"))["robot_connected"]:
            assert time.monotonic() < deadline, st
            time.sleep(0.1)
        # The restarted daemon is idle: it answers every packet and never resumes a cut by itself.
        assert st["state"] == "idle" and st["path"] is None
        time.sleep(0.5)
        assert_still(cell)
        cell.request("rsi_off")
        robot = cell.request("stats")
        assert_never_jumps(commanded(cell), robot_resets=1)
    files = sorted((tmp_path / "unit-recordings").glob("*.csv"), key=lambda p: p.stat().st_mtime)
    assert len(files) == 2
    cols = load_recording(files[0])  # every complete line parses; the torn last one is dropped
    assert_sent_steps_bounded(cols)
    assert_sent_steps_bounded(load_recording(files[1]))
    steady = cols["t_rx_ns"] >= t_steady_ns
    ipoc = cols["ipoc"][steady]
    assert len(ipoc) > 250, "the steady session is in the recording"
    assert np.all(np.diff(ipoc) == CYCLE_MS), "IPOC holes before the kill"
    assert "cut" in set(cols["phase"][steady])
    lost = at_kill["replies"] - base["replies"] - len(ipoc)
    print(
        f"SIGKILL: {len(ipoc)} cycles recorded, robot had {at_kill['replies']} replies "
        f"({before['replies']} 0.1 s before): {lost} cycles not on disk; robot {robot}"
    )
    # At most the recorder's flush interval (0.1 s = 25 cycles) plus a writer-thread wake-up.
    # The recording may also hold answers the robot judged late (a VM stall): it counts those as
    # misses, and reads them after their cycle closed (late_arrivals) or a cycle later as
    # wrong-IPOC, so they are not in its "replies".
    late_answers = sum(at_kill[k] - base[k] for k in ("wrong_ipoc", "late_arrivals")) + 1  # + one unread
    assert -late_answers <= lost <= 75
    # Since the steady session: the kill's timeout, and one answered session after it.
    assert robot["rsi_timeouts"] - base["rsi_timeouts"] == 1
    assert (robot["sessions"] - base["sessions"]) - (robot["rsi_on_failures"] - base["rsi_on_failures"]) == 1


def _answers(d: DaemonProcess) -> bool:
    try:
        d.api("status")
    except (OSError, ValueError):
        return False
    return True


# ----------------------------------------------------------------------------- production limits


@pytest.mark.production_limits
def test_late_burst_then_tracker_loss_with_every_production_limit(rtctl_cell: Any, rtctl_daemon: Any) -> None:
    """The robot's real Timeout (100 cycles) and the daemon's 20 ms staleness, nothing raised.

    Run it on its own (``pytest -m production_limits``): a stall of a shared machine longer than
    20 ms holds the cut and one of 0.4 s stops the robot, which is exactly what these limits are for.
    """
    assert LIMITS.tracker_stale_ms == 20.0
    cell = rtctl_cell()  # --timeout-cycles 100: the emulator's default, KUKA's example value
    daemon = rtctl_daemon(cell, "--path", EXAMPLE, *FAST)  # no config: every default
    daemon.wait_state("running", "cut", timeout_s=60)
    time.sleep(0.3)
    cell.request("late", count=50, extra_ms=3.0)
    time.sleep(1.0)
    robot = cell.request("stats")
    assert daemon.status()["state"] == "running"
    missed = late_bursts(cell)
    assert missed[-1] <= LATE_BURST_MAX_MISSED, robot
    cell.tracker("dropout 1.0")  # the stream stops, the link stays up
    st = daemon.wait_state("hold", timeout_s=5)
    assert "stale" in alarm(st, "stale")["message"]
    time.sleep(0.2)
    assert_still(cell)
    cell.request("rsi_off")
    final = daemon.status()
    assert_never_jumps(commanded(cell))
    daemon.stop()
    # With the robot's real Timeout (100 cycles, 0.4 s) a robot that was switched on before the
    # daemon came up may time out on the daemon's first, cold replies and call RSI_ON again, as a
    # KRC does: a new session (an IPOC step of over a second) before the path starts.  Not a lost
    # packet; inside the run there must be none.
    rec = load_recording(daemon.recording())
    steps = np.diff(rec["ipoc"][: int(np.argmax(rec["state"] == "running")) + 1])
    restarts = steps[steps != CYCLE_MS]
    assert np.all(restarts > RSI_RESTART_GAP_MS), restarts  # new sessions, not lost packets
    cols = check_recording(
        daemon.recording(), final["link"]["received"], final["link"]["malformed"], gaps=len(restarts)
    )
    assert_sent_steps_bounded(cols)
    # Held from the first cycle that saw a sample older than 20 ms: its correction and all after it 0.
    started = int(np.argmax(cols["state"] == "running"))
    first = started + int(np.argmax(cols["state"][started:] != "running"))
    corr = np.stack([cols[f"corr_{k}"] for k in "xyzabc"], axis=1)
    assert np.all(corr[first:] == 0.0)
    age_us = cols["tracker_age_us"]
    assert age_us[first] > 20_000 and np.all(age_us[started:first] <= 20_000)
    robot = cell.request("stats")
    assert robot["rsi_timeouts"] == 0, robot
    print(
        f"production limits: late bursts {missed} of 50 missed, held at a sample"
        f" {age_us[first] / 1000:.1f} ms old, {robot['late_replies']} late replies in the run,"
        f" {len(restarts)} robot RSI restarts before the path"
    )
