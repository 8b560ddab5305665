"""Real-time settings applied at start: SCHED_FIFO, CPU affinity, locked memory, a frozen GC.

Each step returns an :class:`RtResult` instead of raising: a workstation, a container or a unit
without ``LimitRTPRIO``/``LimitMEMLOCK`` refuses some of them (EPERM), and the daemon must still run
there, just with one clear log line per refused setting saying what it costs and how to grant it.
Under the shipped unit, systemd already sets the policy (``CPUSchedulingPolicy=fifo``); applying it
again here is harmless and covers starts outside systemd.
"""

from __future__ import annotations

import ctypes
import errno
import gc
import logging
import os
from collections.abc import Iterable
from dataclasses import dataclass

from rtctl.errors import ConfigError

log = logging.getLogger(__name__)

MCL_CURRENT = 1  # <sys/mman.h> on Linux
MCL_FUTURE = 2


@dataclass(frozen=True, slots=True)
class RtConfig:
    """``[rt]``: what to ask of the kernel at start."""

    sched_fifo: bool = True
    priority: int = 40  # below the kernel's threaded IRQs (50): the NIC's IRQ thread must beat us
    cpus: tuple[int, ...] = ()  # () = leave the affinity alone; on the cell e.g. (3,) = the isolated core
    lock_memory: bool = True
    gc_freeze: bool = True

    def validate(self) -> None:
        if not 1 <= self.priority <= 99:
            raise ConfigError(f"rt.priority must be 1..99 (got {self.priority})")
        if any(c < 0 for c in self.cpus):
            raise ConfigError(f"rt.cpus must be CPU numbers >= 0 (got {self.cpus})")


@dataclass(frozen=True, slots=True)
class RtResult:
    name: str  # "sched_fifo", "affinity", "mlockall", "gc_freeze"
    ok: bool
    detail: str


def _refused(name: str, what: str, exc: OSError, cost: str, grant: str) -> RtResult:
    code = errno.errorcode.get(exc.errno or 0, str(exc.errno))
    log.warning("real-time: %s refused (%s: %s); %s; %s", what, code, exc.strerror, cost, grant)
    return RtResult(name, False, f"{code}: {exc.strerror}")


def set_fifo(priority: int) -> RtResult:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return _refused(
            "sched_fifo",
            f"SCHED_FIFO priority {priority}",
            exc,
            "running SCHED_OTHER, cycle latency will suffer under load",
            f"grant LimitRTPRIO={priority} (systemd) or CAP_SYS_NICE",
        )
    return RtResult("sched_fifo", True, f"SCHED_FIFO priority {priority}")


def set_affinity(cpus: Iterable[int]) -> RtResult:
    wanted = set(cpus)
    try:
        os.sched_setaffinity(0, wanted)
    except OSError as exc:
        allowed = sorted(os.sched_getaffinity(0))
        return _refused(
            "affinity",
            f"CPU affinity {sorted(wanted)}",
            exc,
            f"running on CPUs {allowed}",
            "check rt.cpus against the machine and the unit's CPUAffinity=",
        )
    return RtResult("affinity", True, f"CPUs {sorted(wanted)}")


def lock_memory() -> RtResult:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return _refused(
            "mlockall",
            "mlockall(MCL_CURRENT|MCL_FUTURE)",
            OSError(err, os.strerror(err)),
            "pages may be swapped or faulted in mid-cycle",
            "grant LimitMEMLOCK=infinity (systemd) or CAP_IPC_LOCK",
        )
    return RtResult("mlockall", True, "MCL_CURRENT|MCL_FUTURE")


def freeze_gc() -> RtResult:
    """Collect once, then move every object that exists into the permanent generation.

    Start-up builds large, long-lived object graphs (config, path, models); frozen, a later
    collection no longer walks them, which keeps the collector's pauses short in the cycle.
    """
    gc.collect()
    gc.freeze()
    return RtResult("gc_freeze", True, f"{gc.get_freeze_count()} objects frozen")


def apply(config: RtConfig) -> list[RtResult]:
    """Apply what ``config`` asks for, in the order that makes sense (lock after the allocations)."""
    config.validate()
    results: list[RtResult] = []
    if config.cpus:
        results.append(set_affinity(config.cpus))
    if config.sched_fifo:
        results.append(set_fifo(config.priority))
    if config.gc_freeze:
        results.append(freeze_gc())
    if config.lock_memory:
        results.append(lock_memory())
    for r in results:
        if r.ok:
            log.info("real-time: %s: %s", r.name, r.detail)
    return results
