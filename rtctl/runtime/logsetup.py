"""The daemon's logging: a log call only queues the record, a thread writes it out.

The control cycle logs now and then (an alarm, "path done", a malformed robot packet, rate
limited).  Under systemd stderr is a pipe to journald, and a write to it can wait for
milliseconds when the journal is busy; inside the RSI datagram callback that wait would delay the
robot's answer.  So while the daemon runs, the root logger's handlers sit behind a queue: the
calling thread formats the record and queues it, and a listener thread does the writing.
"""

from __future__ import annotations

import logging
import logging.handlers
import queue
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def queued_logging() -> Iterator[logging.handlers.QueueListener]:
    """Put the root logger's current handlers behind a queue for the block; everything queued
    is written before it ends."""
    root = logging.getLogger()
    sinks = root.handlers[:]
    q: queue.SimpleQueue[logging.LogRecord] = queue.SimpleQueue()
    listener = logging.handlers.QueueListener(q, *sinks, respect_handler_level=True)
    root.handlers = [logging.handlers.QueueHandler(q)]
    listener.start()
    try:
        yield listener
    finally:
        listener.stop()  # writes what is queued, then joins the thread
        root.handlers = sinks
