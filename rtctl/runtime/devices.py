"""Pick device backends from the typed config (python-can style registry).

The daemon holds each device by its interface (:class:`Tracker`, :class:`Spindle`); which backend
sits behind it is the config's business and this module's.  (Every backend's module is loaded
anyway: each owns its config section, which ``rtctl.runtime.config`` imports.)
"""

from __future__ import annotations

from rtctl.drivers.spindle import Spindle
from rtctl.drivers.tracker import Tracker
from rtctl.runtime.config import SpindleLinkConfig, TrackerLinkConfig


def make_tracker(cfg: TrackerLinkConfig) -> Tracker | None:
    """The configured tracker backend, not yet opened (``async with`` it); None for "none"."""
    if cfg.backend == "none":
        return None
    if cfg.backend == "at960":
        from rtctl.drivers.at960 import AT960Tracker

        return AT960Tracker(cfg.at960)
    if cfg.backend == "ads":
        from rtctl.drivers.ads_tracker import AdsTracker

        return AdsTracker(cfg.ads)
    raise AssertionError(cfg.backend)  # Literal-validated by the config loader


def make_spindle(cfg: SpindleLinkConfig) -> Spindle | None:
    """The configured spindle backend, not yet opened (``async with`` it); None for "none"."""
    if cfg.backend == "none":
        return None
    if cfg.backend == "modbus":
        from rtctl.drivers.modbus_spindle import ModbusSpindle

        return ModbusSpindle(cfg.modbus)
    raise AssertionError(cfg.backend)  # Literal-validated by the config loader
