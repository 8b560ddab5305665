"""The daemon: links up, the control cycle on every robot packet, the supervisor around it.

Lifetimes nest as ``async with`` blocks, inner ones closing first: tracker → recorder → RSI
socket → control API; one TaskGroup owns the background tasks (supervisor, signals).  On
SIGTERM the daemon holds the robot, keeps answering for a moment so the robot sees "stay still"
rather than silence, flushes the recording and exits 0.

With feedback off (``--dry-run``) the tracker is optional (:func:`open_tracker`): commissioning
RSI on a new robot comes before any tracker is set up.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import AsyncExitStack
from pathlib import Path
from typing import Any, TypeVar

from rtctl.api import ApiServer, default_socket_path
from rtctl.drivers.rsi import RsiLink, builder_for
from rtctl.drivers.spindle import Spindle
from rtctl.drivers.tracker import Tracker
from rtctl.errors import DeviceError, PathFileError, RtctlError, SafetyError
from rtctl.path import ToolPath, load_path
from rtctl.path_frames import in_base
from rtctl.pathread import read_path_file
from rtctl.runtime.capture import take_pair
from rtctl.runtime.config import Config
from rtctl.runtime.control import Check, Controller, Interlocks
from rtctl.runtime.datadir import make_paths_folder
from rtctl.runtime.datadir import resolve as resolve_dirs
from rtctl.runtime.devices import make_spindle, make_tracker
from rtctl.runtime.frames_check import frames_blockers
from rtctl.runtime.gap import ReplyGap
from rtctl.runtime.prepared import ReplyPreparer
from rtctl.runtime.recorder import Recorder
from rtctl.runtime.rt import CpuWakeupHold, background_thread
from rtctl.runtime.rt import apply as apply_rt
from rtctl.runtime.safety import State
from rtctl.runtime.sdnotify import Notifier, Watchdog
from rtctl.runtime.status import daemon_status
from rtctl.runtime.telemetry import Telemetry

log = logging.getLogger(__name__)

# How long another thread (the recorder's writer, the reply watch) may hold the GIL once the loop
# wants it: the robot's reply waits that long at worst.  At 0.5 ms the daemon's p99.9 reply
# latency was 1.86x the bare echo's, at 0.1 ms 1.12x (rtctl bench cycle, paired 150 s windows,
# BENCHMARKS.md); CPython's default is 5 ms.
GIL_SWITCH_S = 0.0001

T = TypeVar("T")
SIGTERM_GRACE_S = 0.3  # keep answering "hold" this long after SIGTERM before closing the socket


async def open_tracker(cfg: Config, stack: AsyncExitStack) -> tuple[Tracker | None, str | None]:
    """The configured tracker, opened on ``stack``, and why it is not used (None: it is).

    With feedback on, a tracker that cannot be opened stops the daemon (DeviceError naming the
    device): a closed-loop cut never starts blind.  With feedback off (``--dry-run``, the first
    thing an integrator runs on a new robot) the tracker is optional: it is opened if it answers,
    so the recording still shows what it measured, and otherwise the daemon runs without one.
    """
    tracker = make_tracker(cfg.tracker)
    feedback = cfg.control.feedback
    if tracker is None:
        return None, None if feedback else "feedback off; no tracker configured"
    if feedback:
        await stack.enter_async_context(tracker)
        return tracker, None
    try:
        await stack.enter_async_context(tracker)
    except DeviceError as exc:
        log.warning("feedback off: running without the tracker (%s)", exc)
        return None, f"feedback off; {exc}"
    log.info("feedback off: the tracker is recorded but does not steer the robot")
    return tracker, "feedback off; recorded only"


class Daemon:
    def __init__(
        self,
        config: Config,
        path_file: Path | None = None,
        auto_start: bool = False,
        socket_path: Path | None = None,
        max_seconds: float | None = None,
        exit_when_done: bool = False,
        data_dir: Path | None = None,
    ) -> None:
        self.cfg = config.checked()  # a config built in code is checked as a file's is (configcheck)
        self.path_file = path_file
        self.auto_start = auto_start
        self.socket_path = socket_path or (
            Path(config.api.socket) if config.api.socket else default_socket_path()
        )
        self.max_seconds = max_seconds
        self.exit_when_done = exit_when_done
        self.controller: Controller | None = None
        self.link: RsiLink | None = None
        self.preparer: ReplyPreparer | None = None
        self.recorder: Recorder | None = None
        self.spindle: Spindle | None = None
        self.telemetry: Telemetry | None = None
        self.watchdog: Watchdog | None = None
        self.tracker_unused: str | None = None  # why the loop does not use the tracker, if it does not
        self._stop = asyncio.Event()
        self.gap = ReplyGap(self.cfg.rsi.cycle_ms)  # requests and the supervisor run just after a reply
        # Path reads and checks: below the cycle, above ordinary processes (rt.background_thread).
        self._background = ThreadPoolExecutor(1, "rtctl-background", initializer=background_thread)
        # Recordings and load's directories: config key > --data-dir > $STATE_DIRECTORY > cwd
        self.dirs = resolve_dirs(self.cfg, data_dir, os.environ, Path.cwd(), path_file)
        self.path_dirs = self.dirs.paths
        self.started_mono_s = time.monotonic()

    def new_controller(self, tracker: Tracker | None) -> Controller:
        """The loop's controller (with the robot model ``[robot]`` describes), built with its
        interlocks; the frame checks, which read the controller itself, are added to it."""
        record = self.recorder.append if self.recorder else None
        ctl = Controller(
            self.cfg, tracker, record, interlocks=interlocks(self.cfg, self.recorder, self.spindle)
        )
        ctl.arm_checks.extend(frames_blockers(self.cfg, ctl))
        return ctl

    # ----- API -----
    async def handle(self, req: dict[str, Any]) -> dict[str, Any]:
        ctl = self.controller
        assert ctl is not None
        cmd = str(req.get("cmd"))
        await self.gap.wait()  # not while a robot packet may be waiting (rtctl/runtime/gap.py)
        try:
            if cmd == "status":
                return {"ok": True, **self.status()}
            if cmd == "load":
                ctl.load_path(await self.read_path(req.get("path")))
                await self._in_background(ctl.outside_envelope)  # the start's check, off the loop
                return {"ok": True, "state": ctl.state.value}
            if cmd == "spindle":
                if self.spindle is None:
                    return {"ok": False, "error": "no spindle configured (spindle.backend)"}
                rpm = float(req.get("rpm", self.cfg.spindle.rpm))
                if not (0.0 <= rpm <= self.cfg.spindle.modbus.max_rpm):
                    return {"ok": False, "error": f"rpm must be in 0..{self.cfg.spindle.modbus.max_rpm:g}"}
                if rpm == 0.0:
                    await self.spindle.stop()
                else:
                    await self.spindle.set_speed(rpm)
                return {"ok": True}
            if cmd == "pair":  # rtctl calibrate capture (rtctl/runtime/capture.py)
                pair = take_pair(ctl, time.monotonic(), move_on=not req.get("stay", False))
                return {"ok": True, "pair": pair}
            if cmd == "start":
                await self.check_path()
            if cmd in ("arm", "start", "hold", "resume", "stop", "ack"):
                ctl.command(cmd)
                if cmd == "arm":
                    await self._in_background(ctl.outside_envelope)  # before the status polls ask
                return {"ok": True, "state": ctl.state.value}
        except SafetyError as exc:
            return {"ok": False, "error": str(exc), "code": exc.code}
        except RtctlError as exc:
            return {"ok": False, "error": str(exc)}
        return {"ok": False, "error": f"unknown command {cmd!r}"}

    async def read_path(self, name: object) -> ToolPath:
        """The path in file ``name``, read and parsed in a worker thread, one file at a time.

        Only a whole, valid path reaches the controller; the file is held to the allowed
        directories, a regular file and ``api.max_path_bytes`` (rtctl/pathread.py).  One at a
        time (the worker is one thread): a second ``load`` waits rather than doubling the memory
        a large file takes.  A path in the part frame comes back in the base frame
        (``[frames] part``, rtctl/path_frames.py).
        """
        if not isinstance(name, str):
            raise PathFileError("load needs a file name, 'path'", source="<request>")
        path = await self._in_background(read_path_file, name, self.path_dirs, self.cfg.api.max_path_bytes)
        return await self._in_background(in_base, path, self.cfg.frames.part)  # once, off the loop

    async def _in_background(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` in the daemon's one worker thread, below the cycle (rt.background_thread)."""
        return await asyncio.get_running_loop().run_in_executor(
            self._background, functools.partial(fn, *args)
        )

    async def check_path(self) -> None:
        """Reachability, joint limits and singularities of the loaded path, off the event loop.

        The IK of every point takes tens of milliseconds: in a worker thread the RSI cycle keeps
        its slot (the GIL switch interval is 0.1 ms, GIL_SWITCH_S).  Raises RobotModelError naming the first
        bad point.
        """
        ctl = self.controller
        assert ctl is not None
        if ctl.path is None or ctl.robot_model is None or not self.cfg.robot.check_paths:
            return
        from rtctl.robot.model import THESIS_HOME_Q_DEG
        from rtctl.robot.pathcheck import check_path

        seed = ctl.last_q_deg if ctl.last_q_deg is not None else THESIS_HOME_Q_DEG
        points = ctl.path.commanded_mm_deg
        model = ctl.robot_model.copy()  # its own Data: not shared with the cycle
        report = await self._in_background(check_path, model, points, seed)
        log.info(
            "path check passed: %d points, worst singularity measure at point %d",
            len(points),
            report.worst_sigma_index,
        )

    def status(self) -> dict[str, Any]:
        """The control API's and MQTT's ``status`` (rtctl/runtime/status.py)."""
        ctl, link, prep = self.controller, self.link, self.preparer
        if ctl is None or link is None or prep is None:
            raise RtctlError("the daemon is not running yet: no status")
        st = daemon_status(ctl, link, prep, self.recorder, self.spindle, self.telemetry, self.tracker_unused)
        # Where `load` takes files from (the data directory's paths/ first): the TUI's load dialog
        # starts there, and an operator sees where to put a file the service may read.
        return {**st, "path_dirs": [str(d) for d in self.path_dirs]}

    # ----- supervisor: everything that must not sit in the cycle -----
    async def _supervise(self) -> None:
        ctl = self.controller
        assert ctl is not None
        started = checked = spun_up = False
        alarms_sent = 0
        while not self._stop.is_set():
            await asyncio.sleep(0.02)
            await self.gap.wait()  # the status for MQTT and the checks below: in the gap after a reply
            now = time.monotonic()
            if self.watchdog is not None:
                self.watchdog.loop_alive(now)  # a stalled event loop stops the systemd pings
            tm = self.telemetry
            if tm is not None:
                tm.offer_status(self.status())
                for a in ctl.alarms[alarms_sent:]:
                    tm.alarm({"code": a.code, "message": a.message})
            alarms_sent = len(ctl.alarms)
            if self.auto_start and not spun_up and self.spindle is not None and ctl.state is State.ARMED:
                spun_up = True
                try:
                    await self.spindle.set_speed(self.cfg.spindle.rpm)
                except RtctlError as exc:
                    ctl.raise_alarm("spindle", f"cannot start the spindle: {exc}")
            if self.auto_start and not started and ctl.state is State.ARMED and ctl.start_blocker() is None:
                try:
                    if not checked:
                        await self.check_path()
                        checked = True
                    ctl.command("start")
                    started = True
                except SafetyError as exc:  # a precondition flickered (e.g. one late sample): retry
                    log.info("auto-start deferred: %s", exc)
                except RtctlError as exc:
                    started = True  # the path itself is bad: never retry it
                    ctl.raise_alarm("start_refused", str(exc))
                    log.error("path not started: %s", exc)
            if self.exit_when_done and started and ctl.state in (State.DONE, State.FAULT):
                log.info("path finished in state %s; exiting", ctl.state.value)
                self._stop.set()
            if self.max_seconds is not None and time.monotonic() - self.started_mono_s > self.max_seconds:
                log.warning("max run time reached; exiting")
                self._stop.set()

    async def _on_signal(self) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self._terminate)
        await self._stop.wait()

    def _terminate(self) -> None:
        ctl = self.controller
        if ctl is not None and ctl.state is State.RUNNING:
            try:
                ctl.command("hold")
                ctl.raise_alarm("sigterm", "daemon stopping: robot held")
            except SafetyError:
                pass
        log.info("stop requested")
        self._stop.set()

    async def run(self) -> int:
        cfg = self.cfg
        notifier = Notifier()
        async with AsyncExitStack() as stack:
            stack.callback(notifier.close)
            stack.callback(self._background.shutdown, wait=False, cancel_futures=True)
            tracker, self.tracker_unused = await open_tracker(cfg, stack)
            spindle = make_spindle(cfg.spindle)
            if spindle is not None:
                self.spindle = await stack.enter_async_context(spindle)
            if cfg.recorder.enabled:
                self.recorder = await stack.enter_async_context(
                    Recorder(self.dirs.recordings or "", cfg.recorder.flush_interval_s)
                )
            ctl = self.new_controller(tracker)
            self.controller = ctl
            # Real-time scheduling, locked memory and a frozen GC once everything is loaded, and
            # before the robot's socket exists: mlockall of a big process takes a few hundred ms,
            # which must not fall between a robot packet and its answer (rtctl/runtime/rt.py; a refusal is
            # one clear log line and the daemon carries on).
            apply_rt(cfg.rt)
            stack.enter_context(CpuWakeupHold(cfg.rt))  # until the daemon stops
            r = cfg.rsi
            builder = builder_for(
                r.sentype, r.correction, r.cartesian_element, r.joint_element, r.with_stop, r.digital_out
            )
            loop = asyncio.get_running_loop()
            self.preparer = ReplyPreparer(ctl, builder, r.prepare_lead_ms, loop.call_later, gap=self.gap)
            self.link = await stack.enter_async_context(
                RsiLink(
                    r.listen_host,
                    r.listen_port,
                    r.robot_address,
                    self.preparer,
                    builder,
                    r.max_datagram_bytes,
                    self.recorder.stamp_tx if self.recorder else None,
                    r.cycle_ms,
                    on_stall=lambda why: ctl.raise_alarm("reply_path", why),
                )
            )
            a = cfg.api
            await stack.enter_async_context(
                ApiServer(
                    self.socket_path,
                    self.handle,
                    a.mode,
                    max_request_bytes=a.max_request_bytes,
                    request_timeout_s=a.request_timeout_s,
                    max_clients=a.max_clients,
                )
            )
            if self.dirs.paths_folder is not None:
                make_paths_folder(self.dirs.paths_folder)
            log.info(
                "data directory %s (%s); load reads path files under %s",
                self.dirs.root,
                self.dirs.source,
                ", ".join(map(str, self.path_dirs)),
            )
            if cfg.mqtt.enabled:
                self.telemetry = await stack.enter_async_context(
                    Telemetry(cfg.mqtt, on_command=self._mqtt_command if cfg.mqtt.commands else None)
                )
            link = self.link
            self.watchdog = await stack.enter_async_context(Watchdog(notifier, healthy=lambda: link.healthy))
            if self.path_file is not None:
                path = await self._in_background(load_path, self.path_file)  # the RSI link is up
                ctl.load_path(await self._in_background(in_base, path, self.cfg.frames.part))
                try:
                    ctl.command("arm")
                except SafetyError as exc:  # uncalibrated frames: loaded, not armed, and said so
                    ctl.raise_alarm("arm_refused", str(exc))
            sys.setswitchinterval(GIL_SWITCH_S)  # helper threads must hand the GIL back quickly
            notifier.ready(f"RSI on {r.listen_host}:{self.link.bound_port}")
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._supervise(), name="supervisor")
                tg.create_task(self._on_signal(), name="signals")
            notifier.stopping("holding the robot and flushing the recording")
            # Answer "hold" for a moment so the robot sees "stay still", not silence, then close.
            await asyncio.sleep(SIGTERM_GRACE_S)
        log.info("daemon stopped")
        return 0

    async def _mqtt_command(self, name: str, args: dict[str, Any]) -> None:
        """Authenticated MQTT commands (rtctl/runtime/telemetry.py allows only status, hold and stop)."""
        ctl = self.controller
        if ctl is None or name == "status":
            return
        await self.gap.wait()
        try:
            ctl.command(name)
        except SafetyError as exc:
            log.warning("MQTT command %s refused: %s", name, exc)


def interlocks(cfg: Config, recorder: Recorder | None, spindle: Spindle | None) -> Interlocks:
    """The recorder's and the spindle's checks: no cut we cannot record, none into a faulted or
    stalled spindle (which also backs the tool off the wall)."""
    pre: list[Check] = []
    hold: list[Check] = []
    retract: list[Check] = []
    if recorder is not None:
        rec = recorder
        pre.append(lambda: rec.error)
        hold.append(lambda: rec.error)
    if spindle is None:
        return Interlocks(tuple(pre), tuple(hold))
    sp = spindle
    interlock = cfg.interlock.interlock()

    def may_start() -> str | None:
        ok, why = interlock.may_start(sp.state(), time.monotonic())
        return None if ok else why

    pre.append(may_start)
    retract.append(lambda: interlock.must_hold(sp.state(), time.monotonic()))
    return Interlocks(tuple(pre), tuple(hold), tuple(retract), cfg.interlock)
