"""Real-time settings applied at start: SCHED_FIFO, CPU affinity, locked memory, a frozen GC, and
for the daemon's lifetime the CPUs held out of slow idle states (:class:`CpuWakeupHold`).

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
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

from rtctl.configcheck import InRange, Rule, validated

log = logging.getLogger(__name__)

MCL_CURRENT = 1  # <sys/mman.h> on Linux
MCL_FUTURE = 2
# The kernel's PM QoS request for the CPUs' wake-up latency: a limit holds while the file stays open.
CPU_DMA_LATENCY = Path("/dev/cpu_dma_latency")


@dataclass(frozen=True, slots=True)
class RtConfig:
    """``[rt]``: what to ask of the kernel at start."""

    sched_fifo: bool = True
    priority: int = 40  # below the kernel's threaded IRQs (50): the NIC's IRQ thread must beat us
    cpus: tuple[int, ...] = ()  # () = leave the affinity alone; on the cell e.g. (3,) = the isolated core
    lock_memory: bool = True
    gc_freeze: bool = True
    # Keep the CPUs out of idle states slower to leave than this while the daemon runs (PM QoS, as
    # cyclictest does).  The robot's packet finds the CPU awake, and on a VM the vCPU is not given
    # back to the host between packets, so the hot path does not run from cold caches.
    hold_cpu_awake: bool = True
    cpu_wakeup_latency_us: int = 0

    def check(self) -> list[Rule]:
        return [
            InRange("priority", 1, 99),
            InRange("cpu_wakeup_latency_us", 0, 1_000_000),
            InRange("cpus", 0),
        ]


@dataclass(frozen=True, slots=True)
class RtResult:
    name: str  # "sched_fifo", "affinity", "mlockall", "gc_freeze", "cpu_awake"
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


BACKGROUND_PRIORITY = 1  # SCHED_FIFO's lowest: below the cycle and the watch, above ordinary processes


def background_thread() -> None:
    """The daemon's worker thread (path reads and checks; a thread pool's initializer): the
    lowest real-time priority when the daemon is real time, else left as it is.

    It shares the GIL with the cycle.  When a robot packet wakes the cycle's thread while the
    worker holds the GIL, the cycle preempts it and then waits for the worker to run again and let
    go.  As an ordinary thread the worker has to win its CPU back from every ordinary process
    first: with a CPU hog beside it the cycle waited a whole cycle and more, and a ``load`` or
    ``start`` under load cost the robot late replies (``rtctl bench background``, BENCHMARKS.md).
    At SCHED_FIFO 1 it runs again at once, so the cycle waits no longer than the GIL's switch
    interval.  Inherited, the daemon's own priority would be worse: at equal priority a packet
    does not preempt the worker at all, which keeps the CPU until it blocks.  Its work is bounded
    (api.max_path_bytes, one path's check) and comes only with an operator's request.  With the
    daemon at priority 1 there is nothing lower in SCHED_FIFO, and the worker runs as an ordinary
    thread, as before.
    """
    try:
        if os.sched_getscheduler(0) != os.SCHED_FIFO:
            return  # not real time: nothing the worker could wait behind that the cycle does not
        if os.sched_getparam(0).sched_priority > BACKGROUND_PRIORITY:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(BACKGROUND_PRIORITY))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError as exc:  # not expected: lowering one's own priority is always allowed
        log.warning("background thread stays at the daemon's policy: %s", exc)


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
    validated(config, prefix="rt")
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


class CpuWakeupHold:
    """``with CpuWakeupHold(config):`` keeps the CPUs' wake-up latency at most
    ``rt.cpu_wakeup_latency_us`` (0: the idle loop polls instead of halting) until the block ends.

    The kernel keeps a PM QoS request for as long as its file is open, and drops it when the file
    is closed, also when the process dies.  Where the file cannot be opened (not root, or the
    shipped unit's PrivateDevices=), the hold is refused with one line and the daemon runs on.
    """

    def __init__(self, config: RtConfig, device: Path = CPU_DMA_LATENCY) -> None:
        self.config = config
        self.device = device
        self.result: RtResult | None = None
        self._fd: int | None = None

    def __enter__(self) -> Self:
        us = self.config.cpu_wakeup_latency_us
        if not self.config.hold_cpu_awake:
            return self
        try:
            fd = os.open(self.device, os.O_WRONLY | os.O_CLOEXEC)
            try:
                os.write(fd, struct.pack("=i", us))  # the kernel's ABI: a native 32-bit integer
            except OSError:
                os.close(fd)
                raise
        except OSError as exc:
            self.result = _refused(
                "cpu_awake",
                f"a wake-up latency of at most {us} µs ({self.device})",
                exc,
                "the CPU may sleep between packets and answer the next one from cold caches",
                "run as root, or hold it outside (tuned's latency-performance profile)",
            )
            return self
        self._fd = fd
        self.result = RtResult("cpu_awake", True, f"wake-up latency at most {us} µs ({self.device})")
        log.info("real-time: %s: %s", self.result.name, self.result.detail)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._fd is not None:
            os.close(self._fd)  # the kernel drops the request
            self._fd = None
