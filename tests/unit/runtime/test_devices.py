"""The daemon holds devices by their interface; the config picks the backend (rtctl/runtime/devices.py)."""

from __future__ import annotations

import pytest

from rtctl.drivers.spindle import Spindle
from rtctl.drivers.tracker import Tracker
from rtctl.runtime.config import SpindleLinkConfig, TrackerLinkConfig
from rtctl.runtime.devices import make_spindle, make_tracker


@pytest.mark.parametrize("backend", ["modbus", "none"])
def test_the_spindle_is_picked_by_config_behind_its_interface(backend: str) -> None:
    s = make_spindle(SpindleLinkConfig(backend=backend))  # type: ignore[arg-type]
    assert (s is None) == (backend == "none")
    assert s is None or (isinstance(s, Spindle) and type(s).__name__ == "ModbusSpindle")


@pytest.mark.parametrize("backend", ["at960", "ads", "none"])
def test_the_tracker_is_picked_by_config_behind_its_interface(backend: str) -> None:
    t = make_tracker(TrackerLinkConfig(backend=backend))  # type: ignore[arg-type]
    assert (t is None) == (backend == "none") and (t is None or isinstance(t, Tracker))
