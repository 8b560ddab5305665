"""``rtctl bench cycle``: reply latency of the daemon as the robot sees it, against a bare echo.

Two targets, each measured by the KRC4 emulator (``rtctl sim cell`` / ``rtctl sim krc4``) in its
own process, from just before its ``sendto`` to the kernel's receive stamp of the reply:

- **daemon**: the real daemon with tracker feedback (cell = KRC4 emulator + simulated AT960
  streaming 1 kHz).  It runs the example path *in a loop* — approach, settle, cut at the
  programmed feed; when the path is done the bench arms and starts it again — so the window is
  spent in the states a cut spends its time in (RUNNING, mostly CUT), with the recorder writing
  every cycle and the bench polling ``status`` twice a second like an operator's TUI.
- **echo**: :mod:`rtctl.bench.echo`, an asyncio process that answers each ``<Rob>`` with a fixed
  ``<Sen>`` echoing the IPOC: the floor for a Python daemon on this machine.

Targets run one after the other, never together (they would share the two cores).  A warm-up is
dropped from each window; percentiles use numpy's default (linear) interpolation, as the
emulator's own summary does.  ``--load`` runs ``stress-ng --cpu 1`` for the whole bench;
``--fifo`` starts the target SCHED_FIFO as the shipped unit does (and the emulator above it);
``--loop uvloop`` puts the echo and the daemon (through :mod:`rtctl.bench.uvrun`) on uvloop.
Figures and how to read them: BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.examples import thesis_cut_path
from rtctl.path import save_path
from rtctl.recording import read_header
from rtctl.runtime.rt import RtConfig
from rtctl.testing.host import CpuTimes, busy_share, steal_share
from rtctl.testing.procs import CellProcess, DaemonProcess, _Proc, free_port, temp_workdir

GOAL_P999_US = 1000.0
GOAL_P50_RATIO = 3.0


# ----------------------------------------------------------------------------- pure helpers


def latency_summary(latencies_us: Sequence[float]) -> dict[str, float]:
    """p50 / p99 / p99.9 / max and n of reply latencies in µs (NaN when there are none).

    >>> latency_summary([100.0, 200.0, 300.0, 400.0, 500.0])["p50"]
    300.0
    """
    if len(latencies_us) == 0:
        nan = float("nan")
        return {"p50": nan, "p99": nan, "p99.9": nan, "max": nan, "n": 0}
    lat = np.asarray(latencies_us, dtype=float)
    p50, p99, p999 = np.percentile(lat, [50.0, 99.0, 99.9])
    return {
        "p50": float(p50),
        "p99": float(p99),
        "p99.9": float(p999),
        "max": float(lat.max()),
        "n": len(lat),
    }


def p50_ratio(results: dict[str, dict[str, Any]]) -> float | None:
    """p50(daemon) / p50(echo), or None when either target did not run."""
    if "daemon" not in results or "echo" not in results:
        return None
    echo = results["echo"]["latency_us"]["p50"]
    return float(results["daemon"]["latency_us"]["p50"] / echo) if echo > 0 else None


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """The side-by-side table: one row per target, latencies in µs."""
    head = f"{'target':<8} {'cycles':>7} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>9} {'late':>5}"
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        lat = r["latency_us"]
        lines.append(
            f"{name:<8} {r['cycles']:>7d} {lat['p50']:>8.0f} {lat['p99']:>8.0f} {lat['p99.9']:>8.0f} "
            f"{lat['max']:>9.0f} {r['late_replies']:>5d}"
        )
    ratio = p50_ratio(results)
    if ratio is not None:
        lines.append(f"p50(daemon) / p50(echo) = {ratio:.2f}  (goal ≤ {GOAL_P50_RATIO:g})")
    return "\n".join(lines)


def new_alarms(before: list[dict[str, Any]], now: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Alarms in ``now`` that were not in ``before``; both are the daemon's last-N window.

    The status shows only the newest alarms, so new ones are what follows the longest overlap
    of ``before``'s tail with ``now``'s head (at most one window is missed per poll).

    >>> a, b, c = ({"code": x} for x in "abc")
    >>> new_alarms([a, b], [a, b, c]), new_alarms([a, b], [b, c]), new_alarms([], [a])
    ([{'code': 'c'}], [{'code': 'c'}], [{'code': 'a'}])
    """
    key = [(a.get("code"), a.get("message")) for a in before]  # not "acked": ack changes it
    nkey = [(a.get("code"), a.get("message")) for a in now]
    for k in range(min(len(key), len(nkey)), 0, -1):
        if key[-k:] == nkey[:k]:
            return now[k:]
    return now


def goal_verdict(r: dict[str, Any]) -> str:
    ok = r["latency_us"]["p99.9"] < GOAL_P999_US and r["late_replies"] == 0
    return "meets" if ok else "misses"


# ----------------------------------------------------------------------------- machine facts


def machine() -> dict[str, Any]:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "nproc": os.cpu_count(),
        "cpu": model,
        "kernel": platform.release(),
        "python": platform.python_version(),
    }


def machine_cpu(before: CpuTimes | None, after: CpuTimes | None) -> dict[str, float | None]:
    """How busy the machine was during a window, and how much of it the host stole (a VM)."""
    busy, steal = busy_share(before, after), steal_share(before, after)
    return {
        "machine_cpu_busy": None if busy is None else round(busy, 3),
        "machine_cpu_steal": None if steal is None else round(steal, 3),
    }


def _pct(share: float | None) -> str:
    return "unknown" if share is None else f"{100 * share:.0f} %"


# ----------------------------------------------------------------------------- processes


class EchoProcess(_Proc):
    """``python -m rtctl.bench.echo`` bound to ``port``, bounded by ``max_seconds``."""

    def __init__(
        self, workdir: Path, port: int, loop: str, max_seconds: float, cpu_wakeup_latency_us: int | None
    ) -> None:
        self.ready = workdir / f"echo-ready-{port}.json"
        self.stamps = workdir / f"echo-stamps-{port}.json"
        argv = [sys.executable, "-m", "rtctl.bench.echo", "--port", str(port), "--loop", loop]
        argv += ["--max-seconds", str(max_seconds), "--ready-file", str(self.ready)]
        argv += ["--stamps-file", str(self.stamps)]
        if cpu_wakeup_latency_us is not None:  # hold the CPUs awake, as the daemon's [rt] does
            argv += ["--cpu-wakeup-latency-us", str(cpu_wakeup_latency_us)]
        super().__init__(argv, workdir / f"echo-{port}.log")

    def __enter__(self) -> EchoProcess:
        self._spawn()
        deadline = time.monotonic() + 20.0
        while not self.ready.exists():
            if (self.proc is not None and self.proc.poll() is not None) or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"echo did not come up:\n{self.output()}")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


@contextmanager
def stress(load: bool, seconds: float) -> Iterator[subprocess.Popen[bytes] | None]:
    """``stress-ng --cpu 1`` for the bench (bounded by its own --timeout as well)."""
    if not load:
        yield None
        return
    exe = shutil.which("stress-ng")
    if exe is None:
        raise SystemExit("rtctl bench cycle: --load needs stress-ng (apt-get install stress-ng)")
    proc = subprocess.Popen(
        [exe, "--cpu", "1", "--timeout", f"{int(seconds) + 5}s", "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    try:
        time.sleep(0.5)  # let the worker spin up before anything is measured
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def _window(cell: CellProcess, warmup_s: float, seconds: float, tick: Any = None) -> dict[str, Any]:
    """Measure ``seconds`` after ``warmup_s``; ``tick()`` runs every 0.5 s in between."""
    time.sleep(warmup_s)
    s0 = cell.request("stats")
    cpu0 = CpuTimes.now()
    t0 = time.monotonic_ns()
    while (time.monotonic_ns() - t0) / 1e9 < seconds:
        time.sleep(0.5)
        if tick is not None:
            tick()
    t1 = time.monotonic_ns()
    s1 = cell.request("stats")  # counts first; the big latency list after the window is closed
    cpu1 = CpuTimes.now()
    n0, n1 = s0["latency_us"]["n"], s1["latency_us"]["n"]
    lat = cell.request("latencies")["latencies_us"][n0:n1]
    return {
        "seconds": round((t1 - t0) / 1e9, 1),
        "cycles": s1["cycles"] - s0["cycles"],
        "replies": n1 - n0,
        "late_replies": s1["late_replies"] - s0["late_replies"],
        "wrong_ipoc": s1["wrong_ipoc"] - s0["wrong_ipoc"],
        "rsi_timeouts": s1["rsi_timeouts"] - s0["rsi_timeouts"],
        # The robot emulator's own late sends (its process stalled): not the target's misses, but
        # a window with many of them was a rough one for the machine.
        "robot_late_sends": s1["own_late_sends"] - s0["own_late_sends"],
        "max_consecutive_misses": s1["max_consecutive_misses"],  # since the emulator started
        "latency_us": latency_summary(lat),
        **machine_cpu(cpu0, cpu1),
        "t_mono_ns": (t0, t1),
    }


def _recording_window(file: Path, t0_ns: int, t1_ns: int) -> dict[str, Any]:
    """From the daemon's own recording: its processing time (rx → sendto), that of the prepared
    replies alone, how the replies were made (rtctl/runtime/prepared.py) and the state mix."""
    proc_us: list[float] = []
    prepared_us: list[float] = []
    states: dict[str, int] = {}
    kinds: dict[str, int] = {}
    with file.open(encoding="ascii") as f:
        names = read_header(f, str(file))
        for row in csv.DictReader(f, fieldnames=names):
            try:
                t_rx, t_tx = int(row["t_rx_ns"]), int(row["t_tx_ns"])
            except (KeyError, TypeError, ValueError):
                continue  # a torn last line
            if t0_ns <= t_rx < t1_ns and t_tx > 0:
                proc_us.append((t_tx - t_rx) / 1000.0)
                key = f"{row['state']}/{row['phase']}"
                states[key] = states.get(key, 0) + 1
                kind = row.get("reply") or "?"
                kinds[kind] = kinds.get(kind, 0) + 1
                if kind == "prepared":
                    prepared_us.append((t_tx - t_rx) / 1000.0)
    return {
        "processing_us": latency_summary(proc_us),
        "processing_prepared_us": latency_summary(prepared_us),
        "reply_kinds": kinds,
        "states": states,
    }


# The shipped unit runs the daemon SCHED_FIFO 40 (systemd/rtctl.service); the robot is a real-time
# controller, so its emulator goes one step above: it must never be the one that is starved.
FIFO_SENSOR, FIFO_ROBOT = 40, 45


def cpu_split(args: argparse.Namespace) -> tuple[str | None, str | None]:
    """``--cpus``: the CPUs of the measured target and of its robot emulator, for ``taskset -c``
    (None, None: both float over all of them).

    ``split`` is the cell's layout: the robot is another machine, and the daemon has a core of its
    own (``rt.cpus``).  On the bench the emulator, the twin and the tracker take the other CPUs.
    """
    if args.cpus == "shared":
        return None, None
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        raise SystemExit(
            f"rtctl bench cycle: --cpus split needs 2 CPUs or more (this process may use {cpus})"
        )
    return str(cpus[-1]), ",".join(str(c) for c in cpus[:-1])


def _pin(proc: _Proc, cpus: str | None) -> None:
    """Start ``proc`` on ``cpus`` only (all its threads), as ``rt.cpus`` would place the daemon."""
    if cpus is not None:
        proc.argv = ["taskset", "-c", cpus, *proc.argv]


def _cpus_text(split: tuple[str | None, str | None]) -> str:
    target, robot = split
    return "CPUs shared" if target is None else f"target on CPU {target}, robot emulator on CPU {robot}"


def _fifo(proc: _Proc, priority: int | None) -> None:
    """Start ``proc`` under SCHED_FIFO (all its threads inherit it), as systemd would."""
    if priority is not None:
        proc.argv = ["chrt", "-f", str(priority), *proc.argv]


def _as_uvloop(daemon: DaemonProcess) -> None:
    # The daemon has no --loop switch; rtctl.bench.uvrun installs uvloop's policy, then runs the CLI.
    i = daemon.argv.index("rtctl.cli")
    daemon.argv = [*daemon.argv[:i], "rtctl.bench.uvrun", *daemon.argv[i + 1 :]]


def bench_daemon(work: Path, args: argparse.Namespace, bound_s: float) -> dict[str, Any]:
    port = free_port(kind=2)  # SOCK_DGRAM
    target_cpus, robot_cpus = cpu_split(args)
    with ExitStack() as stack:
        cell = CellProcess(work, port, max_seconds=bound_s)
        _pin(cell, robot_cpus)
        _fifo(cell, FIFO_ROBOT if args.fifo else None)
        stack.enter_context(cell)
        lead = args.prepare_lead_ms
        config: dict[str, Any] = {"rt": {"hold_cpu_awake": args.cpu_awake == "held"}}
        if lead is not None:
            config["rsi"] = {"prepare_lead_ms": lead}
        daemon = DaemonProcess(
            work, port, cell.tracker_port, "--path", str(args.path), max_seconds=bound_s, config=config
        )
        if args.loop == "uvloop":
            _as_uvloop(daemon)
        _pin(daemon, target_cpus)
        _fifo(daemon, target_priority(args))
        stack.enter_context(daemon)
        deadline = time.monotonic() + 60.0  # a busy machine can keep the tracker stale for a while
        while (st := daemon.api("status"))["state"] != "running":
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"daemon did not start the path (state {st['state']}, blocker "
                    f"{st.get('start_blocker')!r}):\n{daemon.output()[-2000:]}"
                )
            if st["state"] == "armed":
                daemon.api("start")  # the auto-start is tried once; try again like an operator
            time.sleep(0.1)
        loops = {"restarts": 0, "resumes": 0, "fault_recoveries": 0}
        alarms: dict[str, int] = {}
        last: list[list[dict[str, Any]]] = [daemon.api("status")["alarms"]]

        def tick() -> None:
            # Like an operator at the TUI: keep the path running, and count what got in the way.
            st = daemon.api("status")
            for a in new_alarms(last[0], st["alarms"]):
                alarms[a["code"]] = alarms.get(a["code"], 0) + 1
            last[0] = st["alarms"]
            if st["state"] == "done":  # the path again: approach back, settle, cut
                daemon.api("arm")
                loops["restarts"] += int(daemon.api("start").get("ok", False))
            elif st["state"] == "hold":  # e.g. a stale tracker sample on a busy machine
                loops["resumes"] += int(daemon.api("resume").get("ok", False))
            elif st["state"] == "fault":  # e.g. RSI restarted after a timeout
                daemon.api("ack")
                daemon.api("arm")
                loops["fault_recoveries"] += int(daemon.api("start").get("ok", False))
            elif st["state"] == "armed":  # a start that was refused (robot or tracker not ready)
                daemon.api("start")

        out = _window(cell, args.warmup_s, args.seconds, tick)
        out["reply_watch"] = daemon.api("status")["reply_watch"]  # stalls of its event loop
        daemon.stop()
        rec = _recording_window(daemon.recording(), *out["t_mono_ns"])
    return out | rec | loops | {"alarms": alarms}


def bench_echo(work: Path, args: argparse.Namespace, bound_s: float) -> dict[str, Any]:
    port = free_port(kind=2)
    echo, cell = echo_target(work, port, args, bound_s)
    with echo, cell:
        out = _window(cell, args.warmup_s, args.seconds)
    return out | {"processing_us": echo_processing(echo.stamps, *out["t_mono_ns"])}


def echo_processing(stamps_file: Path, t0_ns: int, t1_ns: int) -> dict[str, float]:
    """The echo's own rx → sendto for the replies of the window, as the daemon's is measured."""
    try:
        stamps = json.loads(stamps_file.read_text())["stamps_ns"]
    except (OSError, ValueError, KeyError) as exc:
        raise RuntimeError(f"the echo left no stamps in {stamps_file}: {exc}") from exc
    return latency_summary([(tx - rx) / 1000.0 for rx, tx in stamps if t0_ns <= rx < t1_ns])


def target_priority(args: argparse.Namespace) -> int | None:
    """The SCHED_FIFO priority of the measured target, daemon or echo alike: the two are only
    compared fairly when both run as the unit runs the daemon."""
    return FIFO_SENSOR if args.fifo else None


def echo_target(
    work: Path, port: int, args: argparse.Namespace, bound_s: float
) -> tuple[EchoProcess, CellProcess]:
    """The bare echo and its robot emulator, scheduled as the daemon and its robot are."""
    held = args.cpu_awake == "held"  # as the daemon holds them (rt.hold_cpu_awake, the default)
    echo = EchoProcess(work, port, args.loop, bound_s, RtConfig().cpu_wakeup_latency_us if held else None)
    target_cpus, robot_cpus = cpu_split(args)
    _pin(echo, target_cpus)
    _fifo(echo, target_priority(args))
    cell = CellProcess(work, port, tracker=False, max_seconds=bound_s)
    _pin(cell, robot_cpus)
    _fifo(cell, FIFO_ROBOT if args.fifo else None)
    return echo, cell


# ----------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=60.0, help="measured window per target (default 60)")
    parser.add_argument("--warmup-s", type=float, default=3.0, help="dropped before each window (default 3)")
    parser.add_argument("--load", action="store_true", help="run stress-ng --cpu 1 for the whole bench")
    parser.add_argument(
        "--loop",
        choices=("asyncio", "uvloop"),
        default="asyncio",
        help="event loop of the daemon and the echo (the daemon via rtctl.bench.uvrun)",
    )
    parser.add_argument(
        "--fifo",
        action="store_true",
        help=f"as deployed: target SCHED_FIFO {FIFO_SENSOR}, robot emulator {FIFO_ROBOT} (root/CAP_SYS_NICE)",
    )
    parser.add_argument(
        "--prepare-lead-ms",
        type=float,
        default=None,
        help="the daemon's rsi.prepare_lead_ms (reply first; 0: on arrival; default: the config's, 1.0)",
    )
    parser.add_argument(
        "--cpu-awake",
        choices=("held", "free"),
        default="held",
        help="held: both targets hold the CPUs awake as the daemon does by default (rt.hold_cpu_awake); "
        "free: neither does",
    )
    parser.add_argument(
        "--cpus",
        choices=("shared", "split"),
        default="shared",
        help="shared: every process on every CPU; split: the target (daemon or echo) alone on the last "
        "CPU and its robot emulator on the others, as in the cell (default shared)",
    )
    parser.add_argument("--targets", choices=("both", "daemon", "echo"), default="both")
    parser.add_argument("--path", type=Path, help="path the daemon runs in a loop (default: thesis cut)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--keep", type=Path, help="copy the processes' logs and the recording here")


def run(args: argparse.Namespace) -> int:
    targets = ("daemon", "echo") if args.targets == "both" else (args.targets,)
    if args.loop == "uvloop" and importlib.util.find_spec("uvloop") is None:
        raise SystemExit("rtctl bench cycle: --loop uvloop needs uvloop (pip install 'rtctl[fast]')")
    if args.fifo and (
        shutil.which("chrt") is None or subprocess.run(["chrt", "-f", "1", "true"]).returncode != 0
    ):
        raise SystemExit("rtctl bench cycle: --fifo needs chrt (util-linux) and the right to SCHED_FIFO")
    bound_s = args.warmup_s + args.seconds + 60.0  # every process stops by itself after this
    info: dict[str, Any] = {
        "machine": machine(),
        "loadavg_before": [round(x, 2) for x in os.getloadavg()],
        "seconds": args.seconds,
        "load": "stress-ng --cpu 1" if args.load else None,
        "loop": args.loop,
        "sched": f"SCHED_FIFO {FIFO_SENSOR} (robot {FIFO_ROBOT})" if args.fifo else "SCHED_OTHER",
        "cpu_awake": args.cpu_awake,
        "cpus": _cpus_text(cpu_split(args)),
        "command": "rtctl bench cycle "
        + " ".join(sys.argv[3:] if sys.argv[1:3] == ["bench", "cycle"] else []),
    }
    results: dict[str, dict[str, Any]] = {}
    with stress(args.load, len(targets) * (bound_s + 10)), temp_workdir("rtctl-bench-cycle-") as tmp:
        work = Path(tmp)
        if args.path is None:  # the same cut as examples/thesis-cut.path, also when installed
            args.path = work / "thesis-cut.path"
            save_path(thesis_cut_path(), args.path)
        for t in targets:
            if not args.json:
                print(f"measuring {t} for {args.seconds:g} s …", file=sys.stderr, flush=True)
            results[t] = (bench_daemon if t == "daemon" else bench_echo)(work, args, bound_s)
            results[t].pop("t_mono_ns", None)
        if args.keep:
            shutil.copytree(work, args.keep, dirs_exist_ok=True)
    info["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    info["results"] = results
    info["p50_ratio"] = p50_ratio(results)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    m = info["machine"]
    print(
        f"{m['nproc']} × {m['cpu']}, kernel {m['kernel']}, Python {m['python']}, loop {args.loop}, "
        f"{info['sched']}, "
        + ("CPUs held awake" if info["cpu_awake"] == "held" else "CPUs free to sleep")
        + f", {info['cpus']}"
    )
    print(f"load: {info['load'] or 'none added'}; loadavg before {info['loadavg_before']}")
    print(format_table(results))
    for name, r in results.items():
        extra = f"machine CPU busy {_pct(r['machine_cpu_busy'])}, stolen {_pct(r['machine_cpu_steal'])}"
        if name == "echo":
            pr = r["processing_us"]
            extra += f"; in-echo rx→sendto p50 {pr['p50']:.0f} µs p99.9 {pr['p99.9']:.0f} µs"
        if name == "daemon":
            pr = r["processing_us"]
            extra += (
                f"; in-daemon rx→sendto p50 {pr['p50']:.0f} µs p99.9 {pr['p99.9']:.0f} µs max "
                f"{pr['max']:.0f} µs; path restarts {r['restarts']}, resumes {r['resumes']}, fault "
                f"recoveries {r['fault_recoveries']}, alarms {r['alarms']}; states {r['states']}; "
                f"replies {r['reply_kinds']}; reply watch {r['reply_watch']}"
            )
        print(f"{name}: {goal_verdict(r)} the goal (p99.9 < 1 ms, no late reply); {extra}")
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="rtctl bench cycle")
    add_arguments(p)
    raise SystemExit(run(p.parse_args()))
