"""Cycle recorder: every cycle to a CSV file, written off the event loop, nothing dropped.

The control cycle appends one row (:class:`rtctl.recording.CycleRow`; no I/O); when the reply has
gone out the RSI link stamps its send time, and the row is formatted as its CSV line and queued,
on the event loop, with the robot already answered.  A writer thread writes the queue every
``flush_interval_s`` and flushes the file, so a kill loses at most that interval and the file is
always whole lines (a torn last line is skipped by the reader).  If the disk fails, the error is
kept in :attr:`error` and the daemon holds the robot: a cut without a recording is not a cut we
can vouch for.

The writer only writes, which releases the GIL.  A writer that formatted the rows held the GIL
for about a millisecond every flush, and a robot packet that came meanwhile waited for it: most of
the daemon's replies slower than 300 µs overlapped a flush (BENCHMARKS.md, "Who holds the GIL").
"""

from __future__ import annotations

import collections
import logging
import os
import threading
import time
from pathlib import Path
from types import TracebackType
from typing import Self

from rtctl.errors import DeviceError
from rtctl.recording import HEADER, CycleRow, format_value

log = logging.getLogger(__name__)


class Recorder:
    def __init__(self, directory: Path | str, flush_interval_s: float = 0.1, name: str | None = None) -> None:
        self.directory = Path(directory)
        self.flush_interval_s = flush_interval_s
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.file = self.directory / (name or f"rtctl-{stamp}-{os.getpid()}.csv")
        self._queue: collections.deque[str] = collections.deque()  # CSV lines
        self._pending: CycleRow | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.written = 0
        self.queued = 0
        self.dropped = 0  # rows not queued because the writer had failed
        self.error: str | None = None

    # --- called from the control cycle (event-loop thread) ---
    def append(self, row: CycleRow) -> None:
        if self._pending is not None:  # a cycle whose reply was never stamped: keep it anyway
            self._push(self._pending)
        self._pending = row

    def stamp_tx(self, ipoc: int, _t_rx_ns: int, t_tx_ns: int) -> None:
        p = self._pending
        if p is not None and p.ipoc == ipoc:
            self._push(p._replace(t_tx_ns=t_tx_ns))
            self._pending = None

    def _push(self, rec: CycleRow) -> None:
        if self.error is not None:
            # The writer has stopped (disk full, I/O error): nobody will ever take this row, and
            # queueing it anyway grows the daemon by ~1 kB a cycle for as long as it holds.
            self.dropped += 1
            return
        self._queue.append(",".join([format_value(v) for v in rec]))  # atomic under the GIL: no lock
        self.queued += 1

    # --- writer thread ---
    def _write_batch(self, f: object) -> None:
        q = self._queue
        lines = []
        while q:
            lines.append(q.popleft())
        if lines:
            f.write("\n".join(lines) + "\n")  # type: ignore[attr-defined]
            f.flush()  # type: ignore[attr-defined]
            self.written += len(lines)

    def _run(self, f: object) -> None:
        try:
            f.write(HEADER)  # type: ignore[attr-defined]
            f.flush()  # type: ignore[attr-defined]
            while not self._stop.wait(self.flush_interval_s):
                self._write_batch(f)
            self._write_batch(f)
        except OSError as exc:
            self.error = f"recording to {self.file} failed: {exc}"
            log.error("%s", self.error)
            self._queue.clear()  # what it could not write it never will: free it
        finally:
            try:
                f.close()  # type: ignore[attr-defined]
            except OSError as exc:
                self.error = self.error or f"closing {self.file} failed: {exc}"

    async def __aenter__(self) -> Self:
        self.directory.mkdir(parents=True, exist_ok=True)
        try:
            f = open(self.file, "w", encoding="ascii")  # noqa: SIM115 - closed by the writer thread
        except OSError as exc:
            raise DeviceError(f"cannot create recording {self.file}: {exc}") from exc
        self._thread = threading.Thread(target=self._run, args=(f,), name="recorder", daemon=True)
        self._thread.start()
        log.info("recording to %s", self.file)
        return self

    def close(self) -> None:
        """Flush everything (including an unstamped last cycle) and stop the writer."""
        if self._pending is not None:
            self._push(self._pending)
            self._pending = None
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
