"""The floor for ``rtctl bench cycle``: a bare asyncio UDP echo of the RSI handshake.

It answers every ``<Rob>`` datagram with a fixed ``<Sen>`` reply (zero Cartesian correction) that
echoes the packet's IPOC, and does nothing else: no parsing beyond the IPOC, no controller, no
tracker, no recorder.  Measured by the KRC4 emulator exactly as the daemon is, the difference
between the two is what the daemon's cycle costs on top of Python + asyncio + loopback UDP.

Runs as its own process (so it gets its own interpreter and GIL, like the daemon)::

    python -m rtctl.bench.echo --port 49152 --max-seconds 60 [--loop uvloop]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
import time
from pathlib import Path
from typing import cast

from rtctl.runtime.rt import CpuWakeupHold, RtConfig

# Preformatted like the daemon's ReplyBuilder, so the reply is the same size on the wire.
_REPLY_HEAD = (
    b'<Sen Type="ImFree"><RKorr X="0.00000" Y="0.00000" Z="0.00000" '
    b'A="0.00000" B="0.00000" C="0.00000" /><IPOC>'
)
_REPLY_TAIL = b"</IPOC></Sen>"


def reply_for(data: bytes) -> bytes | None:
    """The ``<Sen>`` reply for one ``<Rob>`` datagram, or None if it carries no IPOC.

    >>> reply_for(b"<Rob TYPE='KUKA'><IPOC>4711</IPOC></Rob>")[-23:]
    b'<IPOC>4711</IPOC></Sen>'
    """
    i = data.find(b"<IPOC>")
    if i < 0:
        return None
    i += 6
    j = data.find(b"</IPOC>", i)
    if j < 0:
        return None
    ipoc = data[i:j].strip()
    if not ipoc.isdigit():
        return None
    return _REPLY_HEAD + ipoc + _REPLY_TAIL


class EchoProtocol(asyncio.DatagramProtocol):
    def __init__(self, max_stamps: int = 0) -> None:
        self.transport: asyncio.DatagramTransport | None = None
        self.answered = 0
        # (rx, after sendto) per reply, CLOCK_MONOTONIC ns, as the daemon stamps its own (t_rx_ns,
        # t_tx_ns): the floor for the daemon's in-process figure, measured the same way.
        self.stamps: list[tuple[int, int]] = []
        self.max_stamps = max_stamps

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # Not an isinstance check: asyncio's selector transport is not a DatagramTransport subclass.
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        t_rx = time.monotonic_ns()
        reply = reply_for(data)
        if reply is not None and self.transport is not None:
            self.transport.sendto(reply, addr)
            t_tx = time.monotonic_ns()
            self.answered += 1
            if len(self.stamps) < self.max_stamps:
                self.stamps.append((t_rx, t_tx))


async def serve(
    host: str, port: int, max_seconds: float, ready_file: Path | None, stamps_file: Path | None = None
) -> int:
    loop = asyncio.get_running_loop()
    # At most one stamp per 4 ms cycle of the run (the run is bounded by max_seconds).
    max_stamps = int(max_seconds * 250) + 1 if stamps_file is not None else 0
    transport, proto = await loop.create_datagram_endpoint(
        lambda: EchoProtocol(max_stamps), local_addr=(host, port)
    )
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    if ready_file is not None:
        ready_file.write_text(json.dumps({"port": transport.get_extra_info("sockname")[1]}))
    try:
        await asyncio.wait_for(stop.wait(), max_seconds)
    except TimeoutError:
        pass  # every run is bounded
    finally:
        transport.close()
    if stamps_file is not None:
        stamps_file.write_text(json.dumps({"answered": proto.answered, "stamps_ns": proto.stamps}))
    print(f"echo: answered {proto.answered} datagrams", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rtctl.bench.echo", description=__doc__.split("\n")[0])
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=49152)
    p.add_argument("--max-seconds", type=float, default=600.0, help="exit by itself after this long")
    p.add_argument("--loop", choices=("asyncio", "uvloop"), default="asyncio")
    p.add_argument("--ready-file", type=Path, help="write {'port': …} here once listening")
    p.add_argument("--stamps-file", type=Path, help="write each reply's (rx, after sendto) ns here at exit")
    p.add_argument(
        "--cpu-wakeup-latency-us",
        type=int,
        help="hold the CPUs at this wake-up latency while serving, as the daemon's rt.hold_cpu_awake does",
    )
    args = p.parse_args(argv)
    coro = serve(args.host, args.port, args.max_seconds, args.ready_file, args.stamps_file)
    us = args.cpu_wakeup_latency_us
    with CpuWakeupHold(RtConfig(hold_cpu_awake=us is not None, cpu_wakeup_latency_us=us or 0)):
        if args.loop == "uvloop":
            import uvloop

            return uvloop.run(coro)
        return asyncio.run(coro)


if __name__ == "__main__":
    sys.exit(main())
