"""The virtual cell: KRC4 emulator + simulated AT960 (+ spindle) sharing one world, one process.

``rtctl sim cell`` runs it on loopback with the daemon's defaults, so ``rtctl run`` finds it with
no config file.  The KRC4 cycle runs in its own thread (its clock must not wait on asyncio); the
tracker stream and the spindle server run on this process's event loop; the control port
(sim/control.py) lets tests read what the robot saw and inject faults.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import logging
import os
import signal
import sys
from contextlib import AsyncExitStack
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.errors import RtctlError
from rtctl.geometry import pose_to_matrix
from rtctl.sim.at960 import AT960Server, AT960ServerConfig
from rtctl.sim.control import ControlServer
from rtctl.sim.krc4 import Krc4Config, Krc4Emulator
from rtctl.sim.robot_world import DEFAULT_ERROR_SEED
from rtctl.sim.world import DEFAULT_KINEMATIC_ERROR, DEFAULT_START_POSE, World

log = logging.getLogger(__name__)
IPO_SWITCH_S = 0.0001  # the GIL switch interval of the emulator process, as the daemon's (GIL_SWITCH_S)


def add_arguments(p: argparse.ArgumentParser, tracker: bool = True) -> None:
    p.add_argument("--daemon-port", type=int, help="daemon's RSI port (default 49152 or --rsi-config's)")
    p.add_argument(
        "--rsi-config",
        type=Path,
        help="configure the robot from its RSI ETHERNET config, e.g. krl/rtctl_relative_ethernet.xml "
        "(and --krl's RSI_ON): it then sets mode, cycle, HOLDON and correction (sim/krc4_config.py)",
    )
    p.add_argument("--krl", type=Path, help="with --rsi-config: the KRL program (default: the kit's pair)")
    p.add_argument("--cycle-ms", type=int, choices=(4, 12), default=4)
    p.add_argument("--mode", choices=("relative", "absolute"), default="relative")
    p.add_argument("--holdon", type=int, choices=(0, 1), default=0)
    p.add_argument("--correction", choices=("cartesian", "joint"), default="cartesian")
    p.add_argument("--timeout-cycles", type=int, default=100)
    p.add_argument("--limit-mm", type=float, default=150.0, help="robot-side POSCORR total limit")
    p.add_argument("--limit-deg", type=float, default=5.0)
    p.add_argument(
        "--start-pose",
        type=float,
        nargs=6,
        default=list(DEFAULT_START_POSE),
        metavar=("X", "Y", "Z", "A", "B", "C"),
    )
    p.add_argument(
        "--world",
        choices=("model", "simple"),
        default="model",
        help="model: joint-space KR500 model with a pose-dependent error field (default); "
        "simple: Cartesian robot with a static --kinematic-error",
    )
    p.add_argument(
        "--error-seed",
        type=int,
        default=DEFAULT_ERROR_SEED,
        help="seed of the model world's kinematic error field",
    )
    p.add_argument(
        "--kinematic-error",
        type=float,
        nargs=6,
        default=list(DEFAULT_KINEMATIC_ERROR),
        metavar=("DX", "DY", "DZ", "DA", "DB", "DC"),
        help="simple world: static robot error only the tracker sees (mm, deg)",
    )
    p.add_argument("--control-port", type=int, default=0, help="JSON control port (0 = any free)")
    p.add_argument("--ready-file", type=Path, help="write {'control_port': …} here once running")
    p.add_argument("--stats-out", type=Path, help="write the robot's statistics here at exit")
    p.add_argument("--max-seconds", type=float, default=3600.0, help="stop by itself after this long")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--fifo",
        type=int,
        default=45,
        help="SCHED_FIFO priority for the emulator where allowed (0: normal scheduling)",
    )
    p.add_argument(
        "--rsi-retry-s",
        type=float,
        default=1.0,
        help="after RSI shuts down, call RSI_ON again after this long (< 0: end instead)",
    )
    p.add_argument(
        "--capture-poses",
        nargs="+",
        type=_pose,
        metavar="X,Y,Z,A,B,C",
        help="run the capture program (krl/rtctl_capture.src): RSI on at each pose in turn (mm, deg,"
        " base frame), the next after each Stop (needs --rsi-config)",
    )
    p.add_argument(
        "--ptp-s", type=float, default=1.5, help="with --capture-poses: how long each PTP move takes (s)"
    )
    if tracker:
        _add_cut_arguments(p)
        p.add_argument(
            "--tracker-frame",
            nargs=6,
            type=float,
            metavar=("X", "Y", "Z", "A", "B", "C"),
            help="where the tracker stands: its frame in the robot's base, mm and deg (default: the"
            " base frame itself); what rtctl calibrate must find",
        )
        p.add_argument("--tracker-port", type=int, default=AT960ServerConfig().port)
        p.add_argument(
            "--spindle-port",
            type=int,
            default=-1,
            help="run the simulated Modbus spindle drive on this port (-1: no spindle; "
            "5020 is the drivers' default)",
        )
        p.add_argument(
            "--tracker",
            choices=("at960", "ads"),
            default="at960",
            help="how the cell delivers tracker samples: the AT960 line protocol, or PLC "
            "variables over ADS (a TwinCAT cell); --tracker-port is the ADS/TCP port then",
        )


def _pose(text: str) -> tuple[float, ...]:
    try:
        pose = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a pose X,Y,Z,A,B,C: {text!r}") from None
    if len(pose) != 6:
        raise argparse.ArgumentTypeError(f"a pose has six numbers X,Y,Z,A,B,C, not {len(pose)}: {text!r}")
    return pose


def _add_cut_arguments(p: argparse.ArgumentParser) -> None:
    from rtctl.sim.cut import add_cut_arguments

    add_cut_arguments(p)


def krc4_config(args: argparse.Namespace) -> Krc4Config:
    cfg = Krc4Config(
        daemon_port=49152 if args.daemon_port is None else args.daemon_port,
        cycle_ms=args.cycle_ms,
        mode=args.mode,
        holdon=args.holdon,
        timeout_cycles=args.timeout_cycles,
        correction=args.correction,
        element="AK" if args.correction == "joint" else "RKorr",
        limit_mm=args.limit_mm,
        limit_deg=args.limit_deg,
        max_seconds=args.max_seconds,
        rsi_retry_s=args.rsi_retry_s,
        capture_poses=tuple(args.capture_poses or ()),
        ptp_s=args.ptp_s,
    )
    if args.rsi_config is None:
        return cfg
    from rtctl.sim.krc4_config import krc4_config_from_files

    return krc4_config_from_files(args.rsi_config, args.krl, cfg, args.daemon_port)


def robot_handlers(robot: Krc4Emulator) -> dict[str, Any]:
    def stats(_req: dict[str, Any]) -> dict[str, Any]:
        return robot.stats.summary() | {"running": not robot.stopped_event.is_set()}

    def latencies(_req: dict[str, Any]) -> dict[str, Any]:
        return {"latencies_us": list(robot.stats.latencies_us)}

    def pose(_req: dict[str, Any]) -> dict[str, Any]:
        w = robot.world
        return {
            "true_tool": w.true_tool_pose().tolist(),
            "actual": w.actual.tolist(),
            "commanded": w.commanded.tolist(),
            "kinematic_error": w.kinematic_error().tolist(),
            "correction_total": robot.total.tolist(),
        }

    def truth(req: dict[str, Any]) -> dict[str, Any]:
        """True tool and commanded poses, every ``every``-th cycle of the last ``last`` cycles."""
        rows = list(robot.truth)[-int(req.get("last", 150_000)) :: max(1, int(req.get("every", 1)))]
        return {"true_tool": [r[0] for r in rows], "commanded": [r[1] for r in rows]}

    def drop(req: dict[str, Any]) -> dict[str, Any]:
        robot.drop_next = int(req.get("count", 1))
        return {"ok": True}

    def late(req: dict[str, Any]) -> dict[str, Any]:
        robot.late_extra_ms = float(req.get("extra_ms", 3.0))
        robot.late_next = int(req.get("count", 1))
        return {"ok": True}

    def restart(_req: dict[str, Any]) -> dict[str, Any]:
        robot.restart_requested = True
        return {"ok": True}

    def rsi_off(_req: dict[str, Any]) -> dict[str, Any]:
        robot.rsi_off_requested = True
        robot.stopped_event.wait(2.0)
        return {"ok": True}

    return {
        "rsi_off": rsi_off,
        "stats": stats,
        "latencies": latencies,
        "pose": pose,
        "truth": truth,
        "drop": drop,
        "late": late,
        "restart_rsi": restart,
    }


def make_world(args: argparse.Namespace) -> World:
    frame = getattr(args, "tracker_frame", None)
    T_base_tracker = None if frame is None else pose_to_matrix(frame)
    if args.world == "model":
        from rtctl.sim.robot_world import ModelWorld

        return ModelWorld(
            start_pose=tuple(args.start_pose), error_seed=args.error_seed, T_base_tracker=T_base_tracker
        )
    if args.correction == "joint":
        raise SystemExit("joint corrections need --world model")
    return World(
        start_pose=tuple(args.start_pose),
        kinematic_error=tuple(args.kinematic_error),
        T_base_tracker=T_base_tracker,
    )


async def _wait_for_stop(robot: Krc4Emulator) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    # After RSI_OFF the cell stays up (its stats can still be read) until told to stop.
    while not stop.is_set() and not (robot.stopped_event.is_set() and not robot.stats.rsi_off):
        try:
            await asyncio.wait_for(stop.wait(), 0.1)
        except TimeoutError:
            pass


async def run_cell(args: argparse.Namespace, with_tracker: bool = True) -> int:
    world = make_world(args)
    robot = Krc4Emulator(krc4_config(args), world)
    handlers = robot_handlers(robot)
    async with AsyncExitStack() as stack:
        if with_tracker and args.tracker == "ads":
            from rtctl.sim.ads_peer import AdsPeer, AdsPeerConfig

            peer = await stack.enter_async_context(
                AdsPeer(world.probe_in_tracker, AdsPeerConfig(port=args.tracker_port, seed=args.seed))
            )
            handlers["tracker"] = lambda req: {"reply": peer.command(str(req["line"]))}
        elif with_tracker:
            tcfg = AT960ServerConfig(port=args.tracker_port, seed=args.seed)
            tracker = await stack.enter_async_context(AT960Server(world.probe_in_tracker, tcfg))
            loop = asyncio.get_running_loop()

            def tracker_cmd(req: dict[str, Any]) -> dict[str, Any]:
                # Fault injection runs on the loop that owns the tracker's state.
                fut = asyncio.run_coroutine_threadsafe(_call(tracker.command, str(req["line"])), loop)
                return {"reply": fut.result(timeout=5.0)}

            handlers["tracker"] = tracker_cmd
        if with_tracker and args.spindle_port >= 0:
            from rtctl.sim.spindle import SpindleServer, SpindleSimConfig

            drive = await stack.enter_async_context(SpindleServer(SpindleSimConfig(port=args.spindle_port)))
            sp_loop = asyncio.get_running_loop()

            def spindle_fault(req: dict[str, Any]) -> dict[str, Any]:
                sp_loop.call_soon_threadsafe(drive.inject_fault, int(req.get("code", 0x12)))
                return {"ok": True}

            handlers["spindle_fault"] = spindle_fault
            handlers["spindle"] = lambda _req: {"speed_rpm": drive.speed_rpm}
        if with_tracker:
            # The part being cut: cutting force, part and robot deflection, the machined surface
            # (sim/cut.py); absent unless the cell was started with a part.
            from rtctl.sim.cut import attach_cut_physics

            handlers.update(attach_cut_physics(robot, world, args))
        ctl = stack.enter_context(ControlServer(handlers, args.control_port))
        # Everything set up so far lives as long as the cell: out of the collector's reach, so a
        # full collection (tens of ms with the model loaded, several 4 ms cycles) never stalls the
        # robot's clock.
        gc.collect()
        gc.freeze()
        robot.start()
        if args.ready_file:
            # Written whole, then renamed: a reader polling for the file never sees it half-written.
            tmp = args.ready_file.with_name(args.ready_file.name + ".tmp")
            tmp.write_text(json.dumps({"control_port": ctl.port}))
            tmp.replace(args.ready_file)
        log.info(
            "cell running: RSI → %s:%d, control port %d",
            robot.cfg.daemon_host,
            robot.cfg.daemon_port,
            ctl.port,
        )
        try:
            await _wait_for_stop(robot)
        finally:
            robot.stop()
            if args.stats_out:
                args.stats_out.write_text(json.dumps(robot.stats.summary()))
    return 0


async def _call(fn: Any, *a: Any) -> Any:
    return fn(*a)


def _realtime(priority: int) -> None:
    """Run the emulator SCHED_FIFO where allowed: a real KRC4's clock does not wait for a busy PC.

    Threads started afterwards (the IPO cycle, the tracker stream) inherit it.  Refused (no
    CAP_SYS_NICE) → one log line, and the figures then include this machine's scheduling noise.
    """
    if priority <= 0:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        log.info("emulator runs SCHED_FIFO %d", priority)
    except (OSError, AttributeError) as exc:
        log.warning("emulator stays SCHED_OTHER (%s): timing figures include scheduler noise", exc)


def main(argv: list[str] | None = None, with_tracker: bool = True) -> int:
    p = argparse.ArgumentParser(prog="rtctl sim cell" if with_tracker else "rtctl sim krc4")
    add_arguments(p, tracker=with_tracker)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    np.random.seed(args.seed)
    _realtime(args.fifo)
    # The IPO thread shares this process's GIL with the tracker stream's event loop; at Python's
    # default switch interval (5 ms) a busy tracker side could hold the robot's send back by more
    # than a cycle, where a real KRC4's clock waits for nothing.
    sys.setswitchinterval(IPO_SWITCH_S)
    try:
        return asyncio.run(run_cell(args, with_tracker))
    except RtctlError as exc:  # a bad --cell-file or --rsi-config: one line naming it, no traceback
        print(f"rtctl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
