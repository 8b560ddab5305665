"""The emulators' control port never delays a device: its threads run below them."""

from __future__ import annotations

import os

import pytest

from rtctl.testing.sched import fifo, in_child

_CHILD = """
import json, sys
from rtctl.sim.control import ControlServer, request
if sys.argv[1] != "other":
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[1])))  # as sim/cell.py's _realtime
with ControlServer({"policy": lambda _req: {"policy": now()}}) as srv:
    handler = request(srv.port, "policy")["policy"]
print(json.dumps({"request": handler, "emulator": now()}))
"""


@pytest.mark.parametrize(
    ("emulator", "request_thread"),
    [
        ("45", [os.SCHED_FIFO, 1]),  # below the robot's clock (46) and the tracker stream (45)
        ("1", [os.SCHED_FIFO, 1]),  # nothing lower in SCHED_FIFO: left as it is
        ("other", [os.SCHED_OTHER, 0]),  # not real time: left as it is
    ],
)
def test_a_control_request_runs_below_the_emulators_devices(emulator: str, request_thread: list[int]) -> None:
    """A ``stats`` request that computed for tens of milliseconds at the tracker stream's priority
    kept the stream's loop off the CPU as long."""
    if emulator != "other" and os.geteuid() != 0:
        pytest.skip("needs root to run the child SCHED_FIFO")
    assert in_child(_CHILD, emulator) == {"request": request_thread, "emulator": fifo(emulator)}
