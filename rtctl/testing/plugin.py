"""pytest plugin ``rtctl_hil`` (entry point ``pytest11``): hardware-in-the-loop fixtures.

A cell integrator writes HIL tests for their own configuration with these::

    def test_my_cell_holds_on_beam_break(rtctl_cell, rtctl_daemon):
        cell = rtctl_cell()                                   # KRC4 emulator + AT960 sim process
        daemon = rtctl_daemon(cell, "--path", "my.path", config_text=MY_TOML)
        daemon.wait_state("running", "cut")
        cell.tracker("beam_break 1.0")                        # fault injection
        daemon.wait_state("hold")
        assert cell.request("stats")["rsi_stopped"] is False   # what the robot saw

Every process is started with a time bound and is stopped when the test ends, pass or fail.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest

from rtctl.testing.procs import CellProcess, DaemonProcess, free_port, merge_config

# On a shared test machine the emulated cell's process (robot *and* tracker, one process) can stall:
# gaps of 20-48 ms in both streams were measured on a quiet 2-vCPU VM (steal time).  A real tracker
# does not share a process with the robot, so the 20 ms production default is right for a cell and
# wrong for a test that is not about staleness; such tests use this.
SHARED_MACHINE_TRACKER_STALE_MS = 100.0


# The same machine stalls this whole process group for hundreds of milliseconds now and then (a CI
# run's recording: the daemon read a backlog of 60 and more packets back to back).  With KUKA's
# example Timeout of 100 cycles (0.4 s) the robot then stops RSI and the run faults; a test that is
# not about that runs the robot with this.  The daemon's answer to an RSI stop is tested at 100 and
# 250 cycles (tests/hil/test_faults.py), the limits of its own deterministically.
SHARED_MACHINE_TIMEOUT_CYCLES = 1000


def shared_machine_cell(*args: str) -> tuple[str, ...]:
    """The cell's arguments ``args`` with the robot's RSI Timeout a shared test machine needs."""
    return ("--timeout-cycles", str(SHARED_MACHINE_TIMEOUT_CYCLES), *args)


def shared_machine_config(config: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """``config`` (sections of key/values) with the tracker staleness a shared test machine needs."""
    return merge_config({"limits": {"tracker_stale_ms": SHARED_MACHINE_TRACKER_STALE_MS}}, config)


class HilDaemon(DaemonProcess):
    def status(self) -> dict[str, Any]:
        return self.api("status")

    def wait_state(self, state: str, phase: str | None = None, timeout_s: float = 60.0) -> dict[str, Any]:
        """Poll the control API until the daemon is in ``state`` (and ``phase``)."""
        return self._wait(
            lambda st: st["state"] == state and (phase is None or st["phase"] == phase),
            f"daemon not in {state}/{phase}",
            timeout_s,
        )

    def wait_connected(self, timeout_s: float = 30.0) -> dict[str, Any]:
        """Poll until the robot's RSI packets arrive (a path cannot start before)."""
        return self._wait(lambda st: bool(st.get("robot_connected")), "robot not connected", timeout_s)

    def _wait(self, done: Callable[[dict[str, Any]], bool], what: str, timeout_s: float) -> dict[str, Any]:
        """The status once ``done(status)``; fails at once if the daemon exits, else after timeout."""
        deadline = time.monotonic() + timeout_s
        st: dict[str, Any] = {}
        while time.monotonic() < deadline:
            if self.proc is not None and self.proc.poll() is not None:
                raise AssertionError(f"daemon exited ({self.proc.returncode}):\n{self.output()[-3000:]}")
            try:
                st = self.status()
            except (OSError, ValueError):
                time.sleep(0.05)
                continue
            if done(st):
                return st
            time.sleep(0.05)
        raise AssertionError(f"{what} after {timeout_s} s; last status {st}")


class HilCell(CellProcess):
    rsi_port: int


@pytest.fixture
def rtctl_cell(tmp_path: Path) -> Iterator[Callable[..., HilCell]]:
    """Factory: ``rtctl_cell(*extra_args, tracker=True)`` starts an emulated cell process."""
    with ExitStack() as stack:

        def start(
            *extra: str, tracker: bool = True, max_seconds: float = 600.0, tracker_kind: str = "at960"
        ) -> HilCell:
            port = free_port(socket.SOCK_DGRAM)
            cell = HilCell(
                tmp_path, port, *extra, tracker=tracker, max_seconds=max_seconds, tracker_kind=tracker_kind
            )
            cell.rsi_port = port
            return stack.enter_context(cell)

        yield start


@pytest.fixture
def rtctl_daemon(tmp_path: Path) -> Iterator[Callable[..., HilDaemon]]:
    """Factory: ``rtctl_daemon(cell, *run_args, config_text="", name="daemon")`` runs ``rtctl run``."""
    with ExitStack() as stack:
        count = [0]

        def start(
            cell: HilCell,
            *args: str,
            config: dict[str, dict[str, Any]] | None = None,
            config_text: str = "",
            name: str | None = None,
            max_seconds: float = 600.0,
        ) -> HilDaemon:
            count[0] += 1
            d = HilDaemon(
                tmp_path,
                cell.rsi_port,
                cell.tracker_port,
                *args,
                config=config,
                config_text=config_text,
                name=name or f"daemon{count[0]}",
                max_seconds=max_seconds,
                tracker_kind=cell.tracker_kind,
            )
            return stack.enter_context(d)

        yield start
