"""Suite-wide guards: no test may leave child processes running, and no skip passes in CI.

A failed test's report also says how much of the machine's CPU the host stole while it ran
(``/proc/stat``): a real-time test on a starved VM measures the host, and the reader should know.

Every skip in this suite is for a missing privilege or tool (root, mount(8), atheris, …). Off CI
the reason is printed in the short summary (``-ra``); with ``CI=true`` (``.ci/run`` sets it) a
skip is a failure: CI that cannot run a test must say so in red, not stay green.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from rtctl.testing.host import CpuTimes, steal_share


def _children() -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        try:
            out |= {int(p) for p in (task / "children").read_text().split()}
        except OSError:
            pass
    alive = set()
    for pid in out:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


@pytest.fixture(autouse=True)
def no_leftover_processes() -> Iterator[None]:
    before = _children()
    yield
    deadline = time.monotonic() + 3.0
    left = _children() - before
    while left and time.monotonic() < deadline:
        time.sleep(0.05)
        left = _children() - before
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"test left child processes running: {sorted(left)}"


_STEAL_KEY = pytest.StashKey[CpuTimes | None]()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Iterator[None]:
    item.stash[_STEAL_KEY] = CpuTimes.now()
    yield


def _steal_section(item: pytest.Item) -> str | None:
    share = steal_share(item.stash.get(_STEAL_KEY, None), CpuTimes.now())
    if share is None:
        return None
    return (
        f"CPU steal while the test ran: {100 * share:.0f} % of the machine's time (/proc/stat). "
        "Above ~10 % a real-time test measures the host: the robot emulator cannot keep its own 4 ms."
    )


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    rep = outcome.get_result()  # type: ignore[attr-defined]
    if call.when == "call" and rep.failed and (steal := _steal_section(item)) is not None:
        rep.sections.append(("host", steal))
    if rep.skipped and not hasattr(rep, "wasxfail") and os.environ.get("CI") == "true":
        why = rep.longrepr[2] if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        rep.outcome = "failed"
        rep.longrepr = f"skipped under CI=true, which fails instead (a missing privilege or tool): {why}"
