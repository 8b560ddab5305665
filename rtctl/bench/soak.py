"""``rtctl bench soak``: the full emulated cell for a long, bounded run, with the other core loaded.

The daemon runs the example path in a loop (approach, settle, cut; then arm and start again, like
an operator), the KRC4 emulator and the simulated AT960 (1 kHz) feed it, ``stress-ng --cpu 1``
keeps one core busy, and the bench polls ``status`` twice a second like the TUI.  It reports:

- **late replies** and **reply latency** percentiles as the robot measured them (kernel receive
  stamp of each reply), for the whole window and per slice of the run, so drift shows;
- **memory**: the daemon's RSS, sampled every
  ``--sample-s``; the least-squares slope after the first slice must be flat
  (``--max-rss-slope-kb-min``);
- **nothing lost**: cycles the robot sent while the daemon listened = cycles the daemon received
  = lines in its recording.

Every process is bounded (``--max-seconds`` past the window) and stopped at the end.  Exit status
0 when nothing was lost, RSS is flat and RSI never timed out; 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.bench.cycle import (
    FIFO_ROBOT,
    FIFO_SENSOR,
    _fifo,
    latency_summary,
    machine,
    machine_cpu,
    new_alarms,
    stress,
)
from rtctl.examples import thesis_cut_path
from rtctl.path import save_path
from rtctl.recording import read_header
from rtctl.testing.host import CpuTimes
from rtctl.testing.procs import CellProcess, DaemonProcess, free_port, temp_workdir

CYCLE_MS = 4


def rss_kb(pid: int) -> int | None:
    """Resident set size of ``pid`` in kB, or None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def slope_per_min(t_s: list[float], kb: list[int]) -> float:
    """Least-squares slope of ``kb`` over ``t_s``, in kB per minute.

    >>> round(slope_per_min([0.0, 60.0, 120.0], [100, 110, 120]), 3)
    10.0
    """
    if len(t_s) < 2:
        return float("nan")
    a = np.polyfit(np.asarray(t_s) / 60.0, np.asarray(kb, dtype=float), 1)
    return float(a[0])


def scan_recording(file: Path) -> dict[str, Any]:
    """Line count and IPOC continuity of a recording, streamed (a soak's file is large)."""
    rows = torn = holes = restarts = 0
    prev: int | None = None
    with file.open(encoding="ascii") as f:
        n_fields = len(read_header(f, str(file)))
        for line in f:
            parts = line.rstrip("\n").split(",")
            if len(parts) != n_fields or not line.endswith("\n"):
                torn += 1
                continue
            ipoc = int(parts[0])
            rows += 1
            if prev is not None and ipoc - prev != CYCLE_MS:
                # Robot-side: RSI restarted (IPOC jumps by ≥ 1 s or goes back), or packets the
                # robot never sent or the kernel dropped.
                if ipoc <= prev or ipoc - prev > 1000:
                    restarts += 1
                else:
                    holes += 1
            prev = ipoc
    return {"rows": rows, "torn": torn, "ipoc_holes": holes, "rsi_restarts_seen": restarts}


class Operator:
    """What an operator at the TUI does to keep the path running; counts what got in the way."""

    def __init__(self, daemon: DaemonProcess) -> None:
        self.daemon = daemon
        self.loops = {"paths_started": 0, "resumes": 0, "fault_recoveries": 0}
        self.alarms: dict[str, int] = {}
        self._last: list[dict[str, Any]] = []
        self.state_polls: dict[str, int] = {}

    def tick(self) -> None:
        d = self.daemon
        st = d.api("status")
        for a in new_alarms(self._last, st["alarms"]):
            self.alarms[a["code"]] = self.alarms.get(a["code"], 0) + 1
        self._last = st["alarms"]
        s = st["state"]
        self.state_polls[s] = self.state_polls.get(s, 0) + 1
        if s == "done":
            d.api("arm")
            self.loops["paths_started"] += int(d.api("start").get("ok", False))
        elif s == "hold":
            self.loops["resumes"] += int(d.api("resume").get("ok", False))
        elif s == "fault":
            d.api("ack")
            d.api("arm")
            self.loops["fault_recoveries"] += int(d.api("start").get("ok", False))
        elif s == "armed":
            self.loops["paths_started"] += int(d.api("start").get("ok", False))


def soak(work: Path, args: argparse.Namespace) -> dict[str, Any]:
    window_s = args.minutes * 60.0
    bound_s = args.warmup_s + window_s + 120.0  # every process stops by itself after this
    port = free_port(kind=2)  # SOCK_DGRAM
    with ExitStack() as stack:
        cell = CellProcess(work, port, max_seconds=bound_s)
        _fifo(cell, FIFO_ROBOT if args.fifo else None)
        stack.enter_context(cell)
        cfg = {"control": {"feed_scale": args.feed_scale}} if args.feed_scale != 1.0 else None
        daemon = DaemonProcess(
            work, port, cell.tracker_port, "--path", str(args.path), max_seconds=bound_s, config=cfg
        )
        _fifo(daemon, FIFO_SENSOR if args.fifo else None)
        stack.enter_context(daemon)
        assert daemon.proc is not None and cell.proc is not None
        op = Operator(daemon)
        time.sleep(args.warmup_s)
        s0 = cell.request("stats")
        cpu0 = CpuTimes.now()
        t0 = time.monotonic()
        rss_t: list[float] = []
        rss: list[int] = []
        cell_rss: list[int] = []
        next_sample = t0
        while (now := time.monotonic()) - t0 < window_s:
            if now >= next_sample:
                kb = rss_kb(daemon.proc.pid)
                if kb is None:
                    raise RuntimeError(f"daemon died during the soak:\n{daemon.output()[-3000:]}")
                rss_t.append(now - t0)
                rss.append(kb)
                cell_rss.append(rss_kb(cell.proc.pid) or 0)
                next_sample += args.sample_s
            op.tick()
            time.sleep(0.5)
        t1 = time.monotonic()
        cpu1 = CpuTimes.now()
        s1 = cell.request("stats")
        # Latencies after the window is closed: fetching the long list disturbs the emulator.
        lat = cell.request("latencies")["latencies_us"]
        cell.request("rsi_off")  # the robot program ends: no more packets
        final = daemon.api("status")
        robot = cell.request("stats")
        daemon.stop()
        rec = scan_recording(daemon.recording())
        if args.keep:
            shutil.copytree(work, args.keep, dirs_exist_ok=True)
    win = lat[s0["latency_us"]["n"] : s1["latency_us"]["n"]]
    n_slices = max(1, min(args.slices, len(win) // 1000))
    slices = [latency_summary(c.tolist()) for c in np.array_split(np.asarray(win), n_slices)] if win else []
    after = [i for i, t in enumerate(rss_t) if t >= window_s / n_slices] or list(range(len(rss_t)))
    slope = slope_per_min([rss_t[i] for i in after], [rss[i] for i in after])
    # Sent to a listening daemon: after its first in-time reply, and the start-up packets it did
    # answer, late (sent before it listened are the rest of the unanswered ones).
    listened = robot["cycles"] - robot["unanswered_before_connect"] + robot["replied_late_before_connect"]
    link = final["link"]
    return {
        "window_s": round(t1 - t0, 1),
        "cycles": s1["cycles"] - s0["cycles"],
        "late_replies": s1["late_replies"] - s0["late_replies"],
        "rsi_timeouts": s1["rsi_timeouts"] - s0["rsi_timeouts"],
        "max_consecutive_misses": s1["max_consecutive_misses"],
        "latency_us": latency_summary(win),
        "latency_us_by_slice": slices,
        **machine_cpu(cpu0, cpu1),
        "rss_kb": {
            "first": rss[0],
            "last": rss[-1],
            "min": min(rss),
            "max": max(rss),
            "slope_kb_per_min": round(slope, 2),
            "samples": len(rss),
        },
        "rss_kb_series": list(zip([round(t, 1) for t in rss_t], rss, strict=True)),
        "emulator_rss_kb": {"first": cell_rss[0], "last": cell_rss[-1]},
        "counts": {
            "robot_sent": robot["cycles"],
            "robot_sent_before_daemon_listened": robot["unanswered_before_connect"]
            - robot["replied_late_before_connect"],
            "robot_start_up_packets_answered_late": robot["replied_late_before_connect"],
            "robot_sent_while_listening": listened,
            "daemon_received": link["received"],
            "daemon_malformed": link["malformed"],
            "recorded": rec["rows"],
            "recording_torn_lines": rec["torn"],
            "recording_ipoc_holes": rec["ipoc_holes"],
            "rsi_restarts_in_recording": rec["rsi_restarts_seen"],
            # Cycles the robot sent to a listening daemon that never reached it (kernel drops).
            "lost_before_daemon": listened - link["received"],
            # Cycles the daemon received that are not on disk.
            "lost_before_disk": link["received"] - link["malformed"] - rec["rows"],
        },
        "operator": op.loops,
        "state_polls": op.state_polls,
        "alarms": op.alarms,
    }


def verdict(r: dict[str, Any], max_slope_kb_min: float) -> list[str]:
    """What failed, or [] when nothing was lost, RSS is flat and RSI never timed out."""
    bad = []
    c = r["counts"]
    if c["lost_before_disk"] != 0:
        bad.append(f"{c['lost_before_disk']} received cycles missing from the recording")
    if c["lost_before_daemon"] > 0:
        bad.append(f"{c['lost_before_daemon']} robot packets never reached the daemon")
    if abs(r["rss_kb"]["slope_kb_per_min"]) > max_slope_kb_min:
        bad.append(f"daemon RSS not flat: {r['rss_kb']['slope_kb_per_min']} kB/min")
    if r["rsi_timeouts"]:
        bad.append(f"RSI timed out {r['rsi_timeouts']} times")
    return bad


def format_report(info: dict[str, Any], r: dict[str, Any]) -> str:
    lat = r["latency_us"]
    c = r["counts"]
    lines = [
        f"soak: {r['window_s']:.0f} s, {r['cycles']} cycles, machine {info['machine']}, load {info['load']}",
        f"  late replies {r['late_replies']}  RSI timeouts {r['rsi_timeouts']}  "
        f"max consecutive misses {r['max_consecutive_misses']}",
        f"  reply latency µs: p50 {lat['p50']:.0f}  p99 {lat['p99']:.0f}  p99.9 {lat['p99.9']:.0f}  "
        f"max {lat['max']:.0f}",
        "  by slice (p50/p99.9 µs): "
        + "  ".join(f"{s['p50']:.0f}/{s['p99.9']:.0f}" for s in r["latency_us_by_slice"]),
        f"  daemon RSS kB: first {r['rss_kb']['first']}  last {r['rss_kb']['last']}  "
        f"max {r['rss_kb']['max']}  slope {r['rss_kb']['slope_kb_per_min']} kB/min",
        f"  cycles: robot sent {c['robot_sent_while_listening']} (+{c['robot_sent_before_daemon_listened']} "
        f"before the daemon listened; {c['robot_start_up_packets_answered_late']} start-up packets "
        f"answered late), daemon received {c['daemon_received']}, recorded {c['recorded']}",
        f"  lost before the daemon {c['lost_before_daemon']}, lost before disk {c['lost_before_disk']}, "
        f"IPOC holes {c['recording_ipoc_holes']}",
        f"  operator: {r['operator']}  alarms: {r['alarms'] or 'none'}  CPU busy {r['machine_cpu_busy']}, "
        f"stolen {r['machine_cpu_steal']}",
    ]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, default=30.0, help="measured window (default 30)")
    parser.add_argument("--warmup-s", type=float, default=5.0, help="dropped before the window (default 5)")
    parser.add_argument("--sample-s", type=float, default=5.0, help="RSS sampling interval (default 5 s)")
    parser.add_argument("--slices", type=int, default=6, help="latency percentiles per slice of the run")
    parser.add_argument("--no-load", action="store_true", help="do not run stress-ng --cpu 1")
    parser.add_argument(
        "--fifo",
        action="store_true",
        help=f"as deployed: daemon SCHED_FIFO {FIFO_SENSOR}, robot emulator {FIFO_ROBOT} (root/CAP_SYS_NICE)",
    )
    parser.add_argument("--feed-scale", type=float, default=1.0, help="path feed multiplier (default 1)")
    parser.add_argument(
        "--max-rss-slope-kb-min",
        type=float,
        default=50.0,
        help="RSS slope counted as flat (default 50 kB/min = 3 MB/h)",
    )
    parser.add_argument("--path", type=Path, help="path the daemon runs in a loop (default: thesis cut)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--keep", type=Path, help="copy the processes' logs and the recording here")


def run(args: argparse.Namespace) -> int:
    if not args.no_load and shutil.which("stress-ng") is None:
        raise SystemExit(
            "rtctl bench soak: the soak loads the other core with stress-ng, which is not installed "
            "(apt-get install stress-ng), or pass --no-load"
        )
    if args.fifo and (
        shutil.which("chrt") is None or subprocess.run(["chrt", "-f", "1", "true"]).returncode != 0
    ):
        raise SystemExit("rtctl bench soak: --fifo needs chrt (util-linux) and the right to SCHED_FIFO")
    info = {
        "machine": machine(),
        "loadavg_before": [round(x, 2) for x in os.getloadavg()],
        "load": None if args.no_load else "stress-ng --cpu 1",
        "sched": f"SCHED_FIFO {FIFO_SENSOR} (robot {FIFO_ROBOT})" if args.fifo else "SCHED_OTHER",
        "command": "rtctl bench soak " + " ".join(sys.argv[3:] if sys.argv[1:3] == ["bench", "soak"] else []),
    }
    bound_s = args.warmup_s + args.minutes * 60.0 + 120.0
    with stress(not args.no_load, bound_s + 10), temp_workdir("rtctl-bench-soak-") as tmp:
        work = Path(tmp)
        if args.path is None:
            args.path = work / "thesis-cut.path"
            save_path(thesis_cut_path(), args.path)
        if not args.json:
            print(f"soaking for {args.minutes:g} min …", file=sys.stderr, flush=True)
        result = soak(work, args)
    info["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    bad = verdict(result, args.max_rss_slope_kb_min)
    if args.json:
        print(json.dumps({**info, **result, "verdict": bad or "ok"}, indent=2))
    else:
        print(format_report(info, result))
        print("verdict: " + ("ok" if not bad else "; ".join(bad)))
    return 0 if not bad else 1


if __name__ == "__main__":
    # Until rtctl/cli.py lists "soak": python -m rtctl.bench.soak --minutes 3
    p = argparse.ArgumentParser(prog="rtctl bench soak")
    add_arguments(p)
    sys.exit(run(p.parse_args()))
