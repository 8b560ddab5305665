"""What every device link shares (tracker over TCP or ADS, spindle, MQTT): the reconnect backoff,
its config check, and one warning per outage rather than one per retry.

Each link keeps its own loop (an asyncio task, or a worker thread for pyads's blocking calls); what
they had each written out, and checked differently, lives here once.
"""

from __future__ import annotations

import logging
import math

from rtctl.errors import ConfigError


class Backoff:
    """Exponential reconnect backoff: ``min_s`` first, doubling per failed attempt, at most
    ``max_s``; :meth:`reset` once the link is up, so a fresh outage starts from ``min_s`` again.

    >>> b = Backoff(0.05, 0.3)
    >>> [b.next_s() for _ in range(5)]
    [0.05, 0.1, 0.2, 0.3, 0.3]
    >>> b.reset()
    >>> b.next_s()
    0.05
    """

    __slots__ = ("_next_s", "max_s", "min_s")

    def __init__(self, min_s: float, max_s: float) -> None:
        self.min_s, self.max_s = min_s, max_s
        self._next_s = min_s

    def next_s(self) -> float:
        """The wait before the next attempt."""
        d = self._next_s
        self._next_s = min(2.0 * d, self.max_s)
        return d

    def reset(self) -> None:
        self._next_s = self.min_s


def check_backoff(section: str, min_s: object, max_s: object) -> None:
    """A :class:`ConfigError` naming the key unless 0 < ``reconnect_min_s`` <= ``reconnect_max_s``.

    >>> check_backoff("mqtt", 0.5, 0.1)
    Traceback (most recent call last):
    ...
    rtctl.errors.ConfigError: mqtt.reconnect_max_s (0.1) is below mqtt.reconnect_min_s (0.5)
    """
    for key, v in (("reconnect_min_s", min_s), ("reconnect_max_s", max_s)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"{section}.{key} must be a number of seconds > 0 (got {v!r})")
    assert isinstance(min_s, int | float) and isinstance(max_s, int | float)
    if max_s < min_s:
        raise ConfigError(
            f"{section}.reconnect_max_s ({max_s!r}) is below {section}.reconnect_min_s ({min_s!r})"
        )


class OutageLog:
    """One warning when a link goes down, none per failed retry (the link logs its own "up" line)."""

    __slots__ = ("_down", "_log", "what")

    def __init__(self, logger: logging.Logger, what: str) -> None:
        self._log, self.what = logger, what
        self._down = False

    def down(self, reason: object) -> None:
        if not self._down:
            self._down = True
            self._log.warning("%s down (%s); retrying with backoff", self.what, reason)

    def up(self) -> None:
        """The link is up: its next failure is a new outage, and warned about."""
        self._down = False
