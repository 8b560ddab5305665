"""``python -m rtctl.runtime.wire [--priority N] [--cpus 0,1] [--lock-memory] WIRE_ARGS…``: the
daemon's wire process (drivers/rsi_wire.py) with the daemon's real-time settings; the arguments
this module does not know are the wire's own (``rsi_wire.main``: its options, the fds, the robot).

It runs one step above the daemon (``rt.priority + 1``): a robot packet must not wait for the
daemon's own work, which is what the wire process is for; and below the kernel's threaded IRQs
(50), as the daemon is.  A refused setting is one log line, as in the daemon (rtctl/runtime/rt.py).
"""

from __future__ import annotations

import argparse
import logging
import sys

from rtctl.drivers import rsi_wire
from rtctl.runtime.rt import RtConfig, freeze_gc, lock_memory, set_affinity, set_fifo


def command(rt: RtConfig, rehearse: bool = False, spin_us: float = 0.0) -> list[str]:
    """The command the link starts the wire process with (it appends the fds and the robot);
    ``rehearse``, ``spin_us``: rsi.rehearse, rsi.wire_spin_us (drivers/rsi_wire.py, _Warmup)."""
    argv = [sys.executable, "-m", "rtctl.runtime.wire"]
    if rehearse:
        argv.append("--rehearse")
    if spin_us > 0:
        argv += ["--spin-us", f"{spin_us:g}"]
    if rt.sched_fifo:
        argv += ["--priority", str(wire_priority(rt))]
    if rt.cpus:
        argv += ["--cpus", ",".join(str(c) for c in rt.cpus)]
    if rt.lock_memory:
        argv.append("--lock-memory")
    return argv


def wire_priority(rt: RtConfig) -> int:
    return min(rt.priority + 1, 99)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rtctl-wire", description=__doc__)
    ap.add_argument("--priority", type=int, default=0, help="SCHED_FIFO priority (0: leave as inherited)")
    ap.add_argument("--cpus", default="", help="CPU affinity, comma-separated")
    ap.add_argument("--lock-memory", action="store_true")
    args, wire_argv = ap.parse_known_args(argv)  # the rest is the wire's, checked by rsi_wire.main
    logging.basicConfig(level=logging.WARNING, format="rtctl wire: %(message)s")
    if args.cpus:
        set_affinity(int(c) for c in args.cpus.split(","))
    if args.priority:
        set_fifo(args.priority)
    freeze_gc()
    if args.lock_memory:
        lock_memory()
    return rsi_wire.main(wire_argv)


if __name__ == "__main__":
    sys.exit(main())
