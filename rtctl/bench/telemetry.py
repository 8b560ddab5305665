"""``rtctl bench telemetry``: what an offer_* call costs the control loop, broker up and down.

Each sample times one ``offer_status`` + ``offer_metrics`` + ``alarm`` (one cycle's worth) with
``time.perf_counter_ns``; between samples the loop sleeps like a 4 ms control cycle would, so the
publisher task and the reconnect attempts run as they would in the daemon.  "up" runs against a
Mosquitto started here on a free loopback port; "down" against a port where nothing listens.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import time

from rtctl.runtime.telemetry import MqttConfig, Telemetry
from rtctl.testing.mosquitto import Mosquitto, free_port


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cycles", type=int, default=2000, help="samples per case (default 2000)")
    parser.add_argument("--cycle-ms", type=float, default=4.0, help="sleep between samples (default 4)")
    parser.add_argument("--case", choices=("up", "down", "both"), default="both")


async def _measure(port: int, cycles: int, cycle_s: float) -> tuple[list[int], Telemetry]:
    cfg = MqttConfig(enabled=True, port=port, rate_hz=10.0, reconnect_min_s=0.1, reconnect_max_s=1.0)
    status = {"state": "cutting", "progress": 0.5, "err_mm": 0.012, "corr_mm": [0.1, -0.2, 0.0]}
    cost_ns: list[int] = []
    async with Telemetry(cfg) as tm:
        await asyncio.sleep(0.2)  # let it connect (or fail to)
        for i in range(cycles):
            t = time.perf_counter_ns()
            tm.offer_status(status)
            tm.offer_metrics({"cycle": i, "lat_us": 85.0})
            if i % 100 == 0:
                tm.alarm({"code": "BENCH", "i": i})
            cost_ns.append(time.perf_counter_ns() - t)
            await asyncio.sleep(cycle_s)
    return cost_ns, tm


def _report(case: str, cost_ns: list[int], tm: Telemetry) -> None:
    us = sorted(c / 1000.0 for c in cost_ns)
    p99 = us[min(len(us) - 1, int(0.99 * len(us)))]
    print(
        f"{case:>5}: n={len(us)} median={statistics.median(us):.2f} µs p99={p99:.2f} µs max={us[-1]:.1f} µs"
        f"  connected={tm.connected} published={tm.counters.published} dropped={tm.counters.dropped}"
    )


def run(args: argparse.Namespace) -> int:
    cycle_s = args.cycle_ms / 1000.0
    print(
        f"offer_status + offer_metrics (+ alarm every 100th) per sample; {args.cycle_ms} ms between samples"
    )
    if args.case in ("up", "both"):
        with Mosquitto() as broker:
            _report("up", *asyncio.run(_measure(broker.port, args.cycles, cycle_s)))
    if args.case in ("down", "both"):
        _report("down", *asyncio.run(_measure(free_port(), args.cycles, cycle_s)))
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="rtctl bench telemetry")
    add_arguments(p)
    raise SystemExit(run(p.parse_args()))
