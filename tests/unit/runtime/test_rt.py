"""rtctl.runtime.rt: each setting succeeds where the kernel allows it and degrades with one line where not.

Both paths run in a child process: a SCHED_FIFO or mlockall'ed pytest would outlive the test.
The degrade child has its limits cut to zero and, when started as root, CAP_SYS_NICE and
CAP_IPC_LOCK dropped from its bounding set, so the kernel refuses with EPERM as it would for an
unprivileged daemon without LimitRTPRIO/LimitMEMLOCK.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import resource
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from rtctl.errors import ConfigError
from rtctl.runtime.rt import RtConfig, apply
from rtctl.testing.sched import fifo, in_child

CHILD = """
import json, logging, os, sys
logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(levelname)s %(message)s")
from rtctl.runtime.rt import RtConfig, apply
cpus = tuple(sorted(os.sched_getaffinity(0)))[:1]
res = apply(RtConfig(priority=10, cpus=cpus))
print(json.dumps({r.name: [r.ok, r.detail] for r in res}))
print(json.dumps({"policy": os.sched_getscheduler(0), "affinity": sorted(os.sched_getaffinity(0))}))
"""

PR_CAPBSET_DROP = 24
CAP_IPC_LOCK = 14
CAP_SYS_NICE = 23


def run_child(unprivileged: bool) -> tuple[dict[str, list[object]], dict[str, object], str]:
    def drop() -> None:
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        resource.setrlimit(resource.RLIMIT_MEMLOCK, (0, 0))
        libc = ctypes.CDLL(None, use_errno=True)
        for cap in (CAP_SYS_NICE, CAP_IPC_LOCK):
            libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0)  # fails harmlessly when we have no caps anyway

    p = subprocess.run(
        [sys.executable, "-c", CHILD],
        capture_output=True,
        text=True,
        timeout=30,
        preexec_fn=drop if unprivileged else None,
    )
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    return json.loads(lines[0]), json.loads(lines[1]), p.stderr


def privileged() -> bool:
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return os.geteuid() == 0 or soft >= 10


def test_degrades_with_one_clear_line_each_when_refused() -> None:
    res, now, log = run_child(unprivileged=True)
    assert res["sched_fifo"] == [False, "EPERM: Operation not permitted"]
    assert res["mlockall"][0] is False and str(res["mlockall"][1]).startswith("EPERM")
    assert res["gc_freeze"][0] is True and res["affinity"][0] is True
    assert now["policy"] == os.SCHED_OTHER
    warnings = [ln for ln in log.splitlines() if ln.startswith("WARNING")]
    assert len(warnings) == 2
    assert "SCHED_FIFO priority 10 refused (EPERM" in warnings[0] and "LimitRTPRIO=10" in warnings[0]
    assert "mlockall" in warnings[1] and "LimitMEMLOCK=infinity" in warnings[1]


def test_succeeds_where_the_kernel_allows() -> None:
    if not privileged():  # the degrade path has its own test above; this one needs the privilege
        pytest.skip("needs root or RLIMIT_RTPRIO >= 10 (LimitRTPRIO=10) to test the privileged path")
    res, now, log = run_child(unprivileged=False)
    assert res["sched_fifo"] == [True, "SCHED_FIFO priority 10"]
    assert res["mlockall"] == [True, "MCL_CURRENT|MCL_FUTURE"]
    assert now["policy"] == os.SCHED_FIFO and len(now["affinity"]) == 1  # type: ignore[arg-type]
    assert "WARNING" not in log


def test_bad_affinity_degrades_instead_of_raising() -> None:
    from rtctl.runtime.rt import set_affinity

    before = os.sched_getaffinity(0)
    r = set_affinity([4095])
    assert not r.ok and r.detail.startswith("EINVAL")
    assert os.sched_getaffinity(0) == before


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match=r"rt\.priority"):
        apply(RtConfig(priority=0))


def _cpu_latency_now_us() -> int:
    from rtctl.runtime.rt import CPU_DMA_LATENCY

    with CPU_DMA_LATENCY.open("rb") as f:  # the kernel's aggregate of every request held now
        (us,) = struct.unpack("=i", f.read(4))
    return int(us)


def test_the_cpu_wakeup_limit_holds_while_the_daemon_runs_and_is_dropped_after() -> None:
    from rtctl.runtime.rt import CPU_DMA_LATENCY, CpuWakeupHold

    if not os.access(CPU_DMA_LATENCY, os.R_OK | os.W_OK):
        pytest.skip(f"needs root to open {CPU_DMA_LATENCY} (the refusal has its own test below)")
    before = _cpu_latency_now_us()
    assert before > 3, f"another process holds the CPUs at {before} µs already; cannot tell ours apart"
    with CpuWakeupHold(RtConfig(cpu_wakeup_latency_us=3)) as hold:
        assert hold.result is not None and hold.result.ok
        assert _cpu_latency_now_us() == 3
    assert _cpu_latency_now_us() == before


def test_the_cpu_wakeup_limit_is_refused_with_one_line_and_the_daemon_runs_on(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from rtctl.runtime.rt import CpuWakeupHold

    missing = tmp_path / "cpu_dma_latency"
    with caplog.at_level(logging.WARNING), CpuWakeupHold(RtConfig(), device=missing) as hold:
        assert hold.result is not None and not hold.result.ok
        assert hold.result.detail.startswith("ENOENT")
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and str(missing) in warnings[0] and "at most 0 µs" in warnings[0]


def test_the_cpu_wakeup_limit_can_be_switched_off(tmp_path: Path) -> None:
    from rtctl.runtime.rt import CpuWakeupHold

    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with CpuWakeupHold(RtConfig(hold_cpu_awake=False), device=device) as hold:
        assert hold.result is None
    assert device.read_bytes() == b""  # not opened, nothing written


def test_the_cpu_wakeup_limit_is_validated() -> None:
    with pytest.raises(ConfigError, match=r"rt\.cpu_wakeup_latency_us: must be in \[0, 1000000\] \(got -1\)"):
        apply(RtConfig(cpu_wakeup_latency_us=-1))


_WORKER_CHILD = """
import json, sys
from concurrent.futures import ThreadPoolExecutor
from rtctl.runtime.rt import background_thread
if sys.argv[1] != "other":
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[1])))  # the daemon, as set_fifo does
with ThreadPoolExecutor(1, initializer=background_thread) as pool:  # as the daemon builds its own
    worker = pool.submit(now).result()
print(json.dumps({"worker": worker, "daemon": now()}))
"""


@pytest.mark.parametrize(
    ("daemon", "worker"),
    [
        ("10", [os.SCHED_FIFO, 1]),  # below the cycle, above every ordinary process
        ("1", [os.SCHED_OTHER, 0]),  # nothing lower in SCHED_FIFO: equal would be worse
        ("other", [os.SCHED_OTHER, 0]),  # not real time: left as it is
    ],
)
def test_the_worker_thread_runs_below_the_cycle_and_above_ordinary_processes(
    daemon: str, worker: list[int]
) -> None:
    """The worker shares the GIL with the cycle: preempted while it holds it, it must run again at
    once to hand it over, not wait for a CPU hog's time slice (rtctl bench background)."""
    if daemon != "other" and not privileged():
        pytest.skip("needs root or RLIMIT_RTPRIO >= 10 to run the child SCHED_FIFO")
    assert in_child(_WORKER_CHILD, daemon) == {"worker": worker, "daemon": fifo(daemon)}
