"""A live progress display for a whole ``rtctl demo`` experiment, or plain lines for a log.

It consumes what the experiment already reports: its progress messages (``ExperimentConfig.
progress``) and the daemon status it polls during each pass (``ExperimentConfig.on_status``,
label and status, about 5 Hz).  On a terminal it is a ``rich.progress`` bar for the whole run
(pass, percent, elapsed, remaining, tracking error now) with the messages scrolling above it; when
its stream is not a terminal (CI logs, ``| tee``) it writes the messages and, every
``plain_every_s``, one plain progress line, so a log stays readable and grep-able.

Progress is counted in passes: each pass that moves the tool through a path (planing, every cut)
is one unit, and the running pass adds its fraction done.  The total is the caller's expectation;
a pass the experiment skips (a plan that is not compensable) leaves the bar short until the end,
and an unexpected extra one raises the total, so the figure never goes past 100 %.  Remaining time
is the elapsed time scaled by what is left, which includes planning and scans at their average.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Any, Self

from rich.console import Console
from rich.progress import BarColumn, Progress, SpinnerColumn, TaskID, TextColumn, TimeElapsedColumn

# Travel between passes, not passes: they neither count nor reset the running pass.
TRAVEL_LABELS = frozenset({"retract", "back off"})
# The experiment's own "label  25.0 %" lines: the bar shows the same, live, on a terminal.
_QUARTER_LINE = re.compile(r"^ {4}\S.* \d+\.\d %(  tracking .*)?$")
_PLATE = re.compile(r"^\[([^\]]+)\]")


def clock_text(seconds: float | None) -> str:
    """``h:mm:ss`` or ``m:ss``; ``-`` when unknown.

    >>> clock_text(62.4), clock_text(3725), clock_text(None)
    ('1:02', '1:02:05', '-')
    """
    if seconds is None:
        return "-"
    s = round(seconds)
    h, m = divmod(s // 60, 60)
    return f"{h}:{m:02d}:{s % 60:02d}" if h else f"{m}:{s % 60:02d}"


class ExperimentProgress:
    """``with ExperimentProgress(total_passes) as p:`` then hand ``p.message`` and ``p.status`` on."""

    def __init__(
        self,
        total_passes: int,
        console: Console | None = None,
        plain_every_s: float = 15.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.total = max(1, total_passes)
        self.console = console or Console(stderr=True)
        self.live = self.console.is_terminal and not self.console.is_dumb_terminal
        self.plain_every_s = plain_every_s
        self.clock = clock
        self.t0_s = clock()
        self.done = 0  # passes finished
        self.label: str | None = None  # the running pass
        self.fraction = 0.0  # of the running pass
        self.tracking_mm: float | None = None
        self.plate = ""
        self.finished = False
        self._last_plain_s = -float("inf")
        self._progress: Progress | None = None
        self._task: TaskID | None = None

    # ----- what the experiment calls -----
    def message(self, text: str) -> None:
        m = _PLATE.match(text)
        if m:
            self.plate = m.group(1)
        if not self.live:
            self.console.file.write(text + "\n")
            self.console.file.flush()
            return
        if not _QUARTER_LINE.match(text):
            self.console.print(text, markup=False, highlight=False)
        self._refresh()

    def status(self, label: str, st: Mapping[str, Any]) -> None:
        """One daemon status during pass ``label`` (its ``progress`` counts only in the cut)."""
        if label in TRAVEL_LABELS:
            return
        new_pass = label != self.label
        if new_pass and self.label is not None:
            self.done += 1
        if new_pass:
            self.label, self.fraction = label, 0.0
        self.total = max(self.total, self.done + 1)
        cutting = st.get("phase") == "cut"
        p = st.get("progress")
        if cutting and isinstance(p, int | float):
            self.fraction = min(1.0, max(0.0, float(p)))  # a redone pass starts again from its start
        elif st.get("state") == "done":
            self.fraction = 1.0
        # Approach and settle (before the cut) keep the fraction: the bar never steps back.
        err = st.get("error_mm")
        self.tracking_mm = float(err) if cutting and isinstance(err, int | float) else None
        if self.live:
            self._refresh()
        elif new_pass or self.clock() - self._last_plain_s >= self.plain_every_s:
            self._last_plain_s = self.clock()
            self.console.file.write(self.line() + "\n")
            self.console.file.flush()

    # ----- figures -----
    def completed(self) -> float:
        """Passes done, the running one's fraction included."""
        return min(self.total, self.done + self.fraction)

    def remaining_s(self) -> float | None:
        share = self.completed() / self.total
        if share < 0.02:
            return None  # too early to say
        return (self.clock() - self.t0_s) * (1.0 - share) / share

    def describe(self) -> str:
        where = f"{self.plate} " if self.plate else ""
        if self.finished:
            return "experiment done"
        if self.label is None:
            return f"{where}preparing"
        return f"{where}{self.label} (pass {min(self.done + 1, self.total)} of {self.total})"

    def tracking_text(self) -> str:
        return "tracking -" if self.tracking_mm is None else f"tracking {self.tracking_mm:.3f} mm"

    def line(self) -> str:
        """The plain progress line: what the bar shows, as text."""
        return (
            f"  progress {100 * self.completed() / self.total:5.1f} % · {self.describe()}"
            f" {100 * self.fraction:.0f} % · elapsed {clock_text(self.clock() - self.t0_s)}"
            f" · remaining {clock_text(self.remaining_s())} · {self.tracking_text()}"
        )

    # ----- the live display -----
    def _refresh(self) -> None:
        if self._progress is None or self._task is None:
            return
        self._progress.update(
            self._task,
            total=self.total,
            completed=self.completed(),
            description=self.describe(),
            remaining=clock_text(self.remaining_s()),
            tracking=self.tracking_text(),
        )

    def __enter__(self) -> Self:
        self.t0_s = self.clock()
        if self.live:
            self._progress = Progress(
                SpinnerColumn(),
                TextColumn("{task.description}", markup=False),
                BarColumn(),
                TextColumn("{task.percentage:>5.1f} %"),
                TextColumn("elapsed"),
                TimeElapsedColumn(),
                TextColumn("remaining {task.fields[remaining]}"),
                TextColumn("{task.fields[tracking]}", markup=False),
                console=self.console,
                refresh_per_second=4,
            )
            self._progress.start()
            self._task = self._progress.add_task(
                self.describe(), total=self.total, remaining="-", tracking=self.tracking_text()
            )
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        if et is None:  # finished: whatever was skipped, the experiment is done
            self.done, self.fraction, self.finished = self.total, 0.0, True
        if self._progress is not None:
            self._refresh()
            self._progress.stop()
        elif et is None:
            self.console.file.write(f"  progress 100.0 % · done in {clock_text(self.clock() - self.t0_s)}\n")
            self.console.file.flush()
