"""``python -m rtctl.runtime.wire [--priority N] [--cpus 0,1] [--lock-memory] FDS…``: the daemon's
wire process (drivers/rsi_wire.py) with the daemon's real-time settings.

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
    ap.add_argument("--rehearse", action="store_true", help="warm the check up before each packet")
    ap.add_argument("--spin-us", type=float, default=0.0, help="stay awake this long around each packet")
    ap.add_argument("wire", nargs=6, help="UDP_FD FORWARD_FD SLOT_FD TOKEN_FD ROBOT_ADDRESS MAX_BYTES")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="rtctl wire: %(message)s")
    if args.cpus:
        set_affinity(int(c) for c in args.cpus.split(","))
    if args.priority:
        set_fifo(args.priority)
    freeze_gc()
    if args.lock_memory:
        lock_memory()
    warm = (["--rehearse"] if args.rehearse else []) + (
        ["--spin-us", str(args.spin_us)] if args.spin_us else []
    )
    return rsi_wire.main([*warm, *args.wire])


if __name__ == "__main__":
    sys.exit(main())
