"""While the daemon runs, a log call never waits for the write (rtctl/runtime/logsetup.py)."""

from __future__ import annotations

import logging
import threading

from rtctl.runtime.logsetup import queued_logging


class StalledSink(logging.Handler):
    """A sink that blocks every write until released: journald's pipe when the journal is busy."""

    def __init__(self) -> None:
        super().__init__()
        self.unstall = threading.Event()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.unstall.wait(timeout=30)
        self.lines.append(self.format(record))


def test_a_log_call_from_the_cycle_returns_while_the_sink_is_stalled_and_nothing_is_lost() -> None:
    root = logging.getLogger()
    sink = StalledSink()
    saved, root.handlers = root.handlers, [sink]
    try:
        with queued_logging():
            logged = threading.Event()

            def cycle() -> None:
                for i in range(3):
                    logging.getLogger("rtctl.runtime.control").warning("alarm %d", i)
                logged.set()

            t = threading.Thread(target=cycle)
            t.start()
            assert logged.wait(timeout=10), "a log call waited for the stalled write"
            assert sink.lines == []  # nothing written yet: the sink is still stalled
            sink.unstall.set()
        assert sink.lines == ["alarm 0", "alarm 1", "alarm 2"]  # written, in order, before it ends
        assert root.handlers == [sink]  # and the handlers are back as they were
        t.join()
    finally:
        sink.unstall.set()
        root.handlers = saved
