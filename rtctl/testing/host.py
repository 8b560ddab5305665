"""What the host took from this machine: CPU steal, from ``/proc/stat``.

On a shared VM the hypervisor runs other guests on our cores; that time is counted as *steal*.
A real-time test that fails while a third of the CPU was stolen has measured the host, and its
report says so (tests/conftest.py), so that a reader does not chase a bug that is not there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

PROC_STAT = Path("/proc/stat")


@dataclass(frozen=True)
class CpuTimes:
    """The machine's CPU time in clock ticks: all of it (user to steal), the idle part (idle and
    iowait) and the stolen part.  Guest time is left out: the kernel counts it in user already."""

    total: int
    steal: int
    idle: int

    @classmethod
    def parse(cls, proc_stat: str) -> CpuTimes:
        """From the text of ``/proc/stat``: its first line, the sum over all CPUs.

        >>> CpuTimes.parse("cpu  100 0 50 800 10 0 0 40 0 0\\ncpu0 1 2 3\\n")
        CpuTimes(total=1000, steal=40, idle=810)
        """
        first = proc_stat.splitlines()[0].split()
        if not first or first[0] != "cpu" or len(first) < 9:
            raise ValueError(f"/proc/stat: first line is not the cpu total: {proc_stat[:80]!r}")
        ticks = [int(x) for x in first[1:9]]  # user nice system idle iowait irq softirq steal
        return cls(total=sum(ticks), steal=ticks[7], idle=ticks[3] + ticks[4])

    @classmethod
    def now(cls) -> CpuTimes | None:
        """The machine's times now, or None where there is no ``/proc/stat``."""
        try:
            return cls.parse(PROC_STAT.read_text())
        except (OSError, ValueError):
            return None


def _share(before: CpuTimes | None, after: CpuTimes | None, part: Callable[[CpuTimes], int]) -> float | None:
    if before is None or after is None:
        return None
    dt = after.total - before.total
    return None if dt <= 0 else (part(after) - part(before)) / dt


def busy_share(before: CpuTimes | None, after: CpuTimes | None) -> float | None:
    """The share of the machine's CPU time not idle between two readings: ours and stolen
    (None: a reading is missing or no time passed).

    >>> busy_share(CpuTimes(1000, 40, 800), CpuTimes(1200, 90, 900))
    0.5
    """
    return _share(before, after, lambda t: t.total - t.idle)


def steal_share(before: CpuTimes | None, after: CpuTimes | None) -> float | None:
    """The share of the machine's CPU time stolen between two readings (None: a reading is
    missing or no time passed).

    >>> steal_share(CpuTimes(1000, 40, 800), CpuTimes(1200, 90, 900))
    0.25
    """
    return _share(before, after, lambda t: t.steal)
