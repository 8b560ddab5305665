"""What the daemon's worker thread costs the cycle: its wait for the GIL while a path is loaded.

The daemon reads and checks paths in one worker thread (rtctl/runtime/daemon.py), which shares
the GIL with the cycle.  This bench runs a cycle thread as the daemon's (SCHED_FIFO 40, one CPU,
the daemon's GIL switch interval) waking every 4 ms, beside a CPU hog on the same CPU
(``stress-ng --cpu 1``, an ordinary process), and measures how late each wake-up gets to run,
GIL included.  Three windows in one run:

- ``floor``: no worker;
- ``ordinary``: the worker as an ordinary thread (SCHED_OTHER), doing what a ``load`` and a
  ``start`` ask of it again and again, 50 ms apart: the path file read, and the path's check
  (the IK of every point, rtctl/robot/pathcheck.py);
- ``daemon``: the same worker started by the daemon's own initializer (``rt.background_thread``).

A wait of a whole cycle is a late reply.  Needs root or CAP_SYS_NICE (SCHED_FIFO)::

    rtctl bench background [--seconds 20] [--points 500]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from rtctl.path import ToolPath, save_path
from rtctl.path_frames import in_base
from rtctl.pathread import read_path_file
from rtctl.robot import THESIS_HOME_Q_DEG, THESIS_TOOL_POSE, RobotModel
from rtctl.robot.pathcheck import check_path
from rtctl.runtime.daemon import GIL_SWITCH_S
from rtctl.runtime.rt import RtConfig, background_thread

CYCLE_S = 0.004
PAUSE_S = 0.05  # between two loads: an operator, or a script, loading and starting again and again


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=20.0, help="each window (default 20)")
    parser.add_argument("--points", type=int, default=500, help="points of the loaded path (default 500)")


def _ordinary() -> None:
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _path(n: int) -> ToolPath:
    """A straight cut along X, 5 µm apart, tool down (the HIL operator-input test's path)."""
    pts = np.zeros((n, 6))
    pts[:, 0] = 1480.0 + np.arange(n) * 0.005
    pts[:, 1:3] = (-11.7, 810.0)
    pts[:, 5] = 180.0
    return ToolPath(pts, 82.0, point_offsets_mm_deg=np.zeros((n, 6)))


Work = Callable[[threading.Event], None]


def _window(seconds: float, work: Work | None, init: Callable[[], None]) -> np.ndarray:
    """Wake-up lateness (µs) of a 4 ms cycle over ``seconds``, with ``work`` in a worker thread."""
    stop = threading.Event()
    pool = ThreadPoolExecutor(1, "bench-background", initializer=init)
    job = pool.submit(work, stop) if work is not None else None
    late: list[float] = []
    t0 = time.perf_counter()
    k = 0
    try:
        while time.perf_counter() - t0 < seconds:
            k += 1
            due = t0 + k * CYCLE_S
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            late.append((time.perf_counter() - due) * 1e6)  # time.sleep returns holding the GIL
    finally:
        stop.set()
        pool.shutdown(wait=True)
    if job is not None:
        job.result()  # a load that failed would make the window meaningless
    return np.array(late)


def run(args: argparse.Namespace) -> int:
    if args.seconds <= 0 or args.points < 2:
        raise SystemExit("rtctl bench background: --seconds must be > 0 and --points at least 2")
    hog = shutil.which("stress-ng")
    if hog is None:
        raise SystemExit("rtctl bench background: needs stress-ng (apt-get install stress-ng)")
    cpu = max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RtConfig().priority))
    except PermissionError:
        raise SystemExit(
            "rtctl bench background: SCHED_FIFO refused (run as root, or with CAP_SYS_NICE)"
        ) from None
    sys.setswitchinterval(GIL_SWITCH_S)
    with tempfile.TemporaryDirectory(prefix="rtctl-bench-background-") as tmp:
        file = Path(tmp) / "cut.path"
        save_path(_path(args.points), file)
        dirs = (Path(tmp),)
        size = file.stat().st_size
        loads = [0]
        robot = RobotModel(tool_pose=THESIS_TOOL_POSE)

        def load_again_and_again(stop: threading.Event) -> None:
            while not stop.is_set():
                path = in_base(read_path_file(str(file), dirs, size), (0.0,) * 6)
                check_path(robot.copy(), path.commanded_mm_deg, THESIS_HOME_Q_DEG)
                loads[0] += 1
                stop.wait(PAUSE_S)

        total = 3 * args.seconds + 10
        proc = subprocess.Popen(
            [hog, "--cpu", "1", "--taskset", str(cpu), "--timeout", f"{int(total)}s", "--quiet"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            time.sleep(0.5)  # the hog spun up
            print(
                f"cycle SCHED_FIFO {RtConfig().priority} on CPU {cpu}, stress-ng --cpu 1 beside it; "
                f"a {args.points}-point path ({size / 1000:.0f} kB) loaded and checked, "
                f"{PAUSE_S * 1000:.0f} ms apart"
            )
            print(
                f"{'window':<10} {'loads':>6} {'p50':>7} {'p99':>7} {'p99.9':>7} {'max':>7}  "
                f"{'>2 ms':>6} {'>4 ms':>6}  (wake-up lateness, µs)"
            )
            for name, work, init in (
                ("floor", None, _ordinary),
                ("ordinary", load_again_and_again, _ordinary),
                ("daemon", load_again_and_again, background_thread),
            ):
                loads[0] = 0
                us = _window(args.seconds, work, init)
                p50, p99, p999 = np.percentile(us, [50, 99, 99.9])
                print(
                    f"{name:<10} {loads[0]:>6d} {p50:>7.0f} {p99:>7.0f} {p999:>7.0f} {us.max():>7.0f}  "
                    f"{int((us > 2000).sum()):>6d} {int((us > 4000).sum()):>6d}"
                )
        finally:
            proc.terminate()
            proc.wait(timeout=10)
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="rtctl bench background")
    add_arguments(p)
    raise SystemExit(run(p.parse_args()))
