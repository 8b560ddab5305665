"""Tracker samples from TwinCAT PLC variables over ADS (docs/ads-tracker.md), as a :class:`Tracker`.

::

    async with AdsTracker(AdsTrackerConfig(ams_net_id="5.12.34.56.1.1", host="192.168.10.2")) as t:
        t.latest()                              # as for every tracker
        t.publish_state({"GVL_Rtctl.nState": 2})  # optional, non-blocking, newest value wins

pyads is blocking, so each session (connect, then poll the sample structure until a read fails)
runs in a worker thread through ``asyncio.to_thread``; it hands new samples to the event loop with
``call_soon_threadsafe``. Nothing here blocks the loop; the reconnects are the link's
(drivers/link.py).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import logging
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import pyads

from rtctl.configcheck import Require, Rule, backoff, port, positive
from rtctl.drivers.link import Backoff, LogThrottle
from rtctl.drivers.tracker import Tracker
from rtctl.drivers.tracker_checks import sample_or_reason
from rtctl.errors import AdsError

log = logging.getLogger(__name__)

#: ST_TrackerSample: nSeq, nTimestamp_us (ULINT), x y z qw qx qy qz (LREAL), nStatus, nReserved (UDINT)
SAMPLE_LAYOUT = struct.Struct("<QQ7dII")
_SAMPLE_CTYPE = ctypes.c_ubyte * SAMPLE_LAYOUT.size
_ADS_ERRORS = (pyads.ADSError, RuntimeError, OSError)  # RuntimeError: pyads cannot open a router port


@dataclass(frozen=True, slots=True)
class AdsTrackerConfig:
    """ADS tracker link (the ``[tracker.ads]`` section); field meanings in docs/ads-tracker.md."""

    ams_net_id: str = "127.0.0.1.1.1"
    ams_port: int = 851  # TwinCAT 3 PLC runtime 1
    host: str = "127.0.0.1"
    tcp_port: int = 48898  # ADS/TCP standard port
    local_ams_net_id: str | None = None
    sample_var: str = "GVL_Tracker.stSample"
    poll_period_s: float = 0.001
    timeout_s: float = 0.2
    connect_timeout_s: float = 2.0
    reconnect_min_s: float = 0.05
    reconnect_max_s: float = 2.0

    def check(self) -> list[Rule]:
        """The section's rules (rtctl/configcheck.py); the daemon checks them at start."""
        parts = self.ams_net_id.split(".")
        net_id_ok = len(parts) == 6 and all(p.isascii() and p.isdigit() and int(p) < 256 for p in parts)
        return [
            Require("ams_net_id", net_id_ok, "must look like 5.12.34.56.1.1", self.ams_net_id),
            port("ams_port"),
            port("tcp_port"),
            *positive("poll_period_s", "timeout_s", "connect_timeout_s"),
            *backoff(self.reconnect_min_s),
        ]

    @property
    def where(self) -> str:
        return f"ADS {self.ams_net_id}:{self.ams_port} at {self.host}:{self.tcp_port}"


@dataclass(slots=True)
class StateCounters:
    """Controller-state writes to the PLC."""

    writes: int = 0
    errors: int = 0


def _plc_type(name: str, value: object) -> type[Any]:
    if isinstance(value, bool):
        return pyads.PLCTYPE_BOOL
    if isinstance(value, int):
        return pyads.PLCTYPE_DINT
    if isinstance(value, float):
        return pyads.PLCTYPE_LREAL
    raise TypeError(f"publish_state: {name!r} must be bool, int or float (got {type(value).__name__})")


class AdsTracker(Tracker):
    """Reads ``ST_TrackerSample`` cyclically over ADS; optionally writes controller state back."""

    start_error = AdsError

    def __init__(self, config: AdsTrackerConfig | None = None) -> None:
        cfg = self.config = config or AdsTrackerConfig()
        super().__init__(cfg.where, Backoff(cfg.reconnect_min_s, cfg.reconnect_max_s))
        self.start_timeout_s = cfg.connect_timeout_s
        self.state_counters = StateCounters()
        self._state_lock = threading.Lock()
        self._pending_state: dict[str, bool | int | float] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._idle = threading.Event()  # no session thread running
        self._idle.set()
        self._throttle = LogThrottle(log)

    def publish_state(self, values: Mapping[str, bool | int | float]) -> None:
        """Queue controller state for the PLC; never blocks; the newest value per variable wins."""
        for name, value in values.items():
            _plc_type(name, value)  # refuse a bad value here, where the caller can see it
        with self._state_lock:
            self._pending_state.update(values)

    async def _session(self) -> None:
        self._loop = asyncio.get_running_loop()
        stop = threading.Event()
        self._idle.clear()
        try:
            await asyncio.to_thread(self._run, stop)
        finally:
            stop.set()  # the thread sees it within one poll period or one ADS request

    async def _close(self) -> None:
        await super()._close()
        # Leave with the connection closed: wait (bounded) for the session thread to see its stop.
        cfg = self.config
        await asyncio.to_thread(self._idle.wait, cfg.timeout_s + cfg.poll_period_s + 0.5)

    def _call(self, fn: Callable[..., None], *args: Any) -> None:
        """Run ``fn(*args)`` on the loop thread; drop it if the loop is already gone."""
        assert self._loop is not None
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(fn, *args)

    def _on_malformed(self, reason: str) -> None:
        self.counters.malformed += 1
        self._throttle.warning("%s: malformed sample skipped (%s)", self.what, reason)

    # -- worker thread --------------------------------------------------------------------------

    def _run(self, stop: threading.Event) -> None:
        """One session: connect, then poll until a read fails (AdsError) or ``stop`` is set."""
        cfg = self.config
        try:
            try:
                conn, handle = self._connect()
            except _ADS_ERRORS as exc:
                raise AdsError(f"cannot read {cfg.sample_var}: {exc}") from exc
            try:
                if not stop.is_set():
                    self._call(self._up, f"reading {cfg.sample_var}")
                    self._poll(conn, handle, stop)
            finally:
                with contextlib.suppress(*_ADS_ERRORS):
                    conn.close()
        finally:
            self._idle.set()

    def _connect(self) -> tuple[pyads.Connection, int]:
        cfg = self.config
        if cfg.local_ams_net_id is not None:
            pyads.set_local_address(cfg.local_ams_net_id)
        address = cfg.host if cfg.tcp_port == 48898 else f"{cfg.host}:{cfg.tcp_port}"
        conn = pyads.Connection(cfg.ams_net_id, cfg.ams_port, address)
        conn.open()
        try:
            conn.set_timeout(max(1, round(cfg.timeout_s * 1000)))
            handle = conn.get_handle(cfg.sample_var)
            _read(conn, handle)  # proves the symbol has the documented size
        except BaseException:
            conn.close()
            raise
        return conn, handle

    def _poll(self, conn: pyads.Connection, handle: int, stop: threading.Event) -> None:
        cfg = self.config
        state_handles: dict[str, int] = {}
        last_seq: int | None = None
        next_s = time.monotonic()
        while not stop.is_set():
            try:
                raw = _read(conn, handle)
            except _ADS_ERRORS as exc:
                raise AdsError(f"read failed: {exc}") from exc
            t_rx = time.monotonic()
            seq, t_us, x, y, z, qw, qx, qy, qz, status, _ = SAMPLE_LAYOUT.unpack(raw)
            if seq != last_seq:  # the PLC holds a sample until the next one: publish each once
                last_seq = seq
                result = sample_or_reason(seq, t_us * 1e-6, x, y, z, qw, qx, qy, qz, status, t_rx)
                if isinstance(result, str):
                    self._call(self._on_malformed, result)
                else:
                    self._call(self._publish, result)
            self._write_state(conn, state_handles)
            # Absolute schedule; after a stall (a slow read) restart it instead of bursting.
            next_s += cfg.poll_period_s
            delay_s = next_s - time.monotonic()
            if delay_s < -10 * cfg.poll_period_s:
                next_s = time.monotonic()
            elif delay_s > 0:
                stop.wait(delay_s)

    def _write_state(self, conn: pyads.Connection, handles: dict[str, int]) -> None:
        with self._state_lock:
            if not self._pending_state:
                return
            pending, self._pending_state = self._pending_state, {}
        for name, value in pending.items():
            try:
                handle = handles.get(name)
                if handle is None:
                    handle = handles[name] = conn.get_handle(name)
                conn.write_by_name("", value, _plc_type(name, value), handle=handle)
                self.state_counters.writes += 1
            except _ADS_ERRORS as exc:
                # A missing symbol is a cell-configuration problem, not a dead link: the next
                # sample read decides about the link.
                self.state_counters.errors += 1
                self._throttle.warning("%s: writing %s failed: %s", self.what, name, exc)


def _read(conn: pyads.Connection, handle: int) -> bytes:
    raw = conn.read(pyads.constants.ADSIGRP_SYM_VALBYHND, handle, _SAMPLE_CTYPE, return_ctypes=True)
    return bytes(raw)
