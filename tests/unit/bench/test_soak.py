"""``rtctl bench soak``'s memory figure counts the daemon's wire process too."""

from __future__ import annotations

import os
import subprocess
import sys

from rtctl.bench.soak import children, rss_kb


def test_the_soak_finds_the_processes_a_daemon_started_and_their_memory() -> None:
    code = "import time; print('up', flush=True); time.sleep(30)"
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    try:
        assert child.stdout is not None and child.stdout.readline() == b"up\n"  # Python is loaded
        assert child.pid in children(os.getpid())
        assert (rss_kb(child.pid) or 0) > 1000  # a Python process: megabytes, not nothing
    finally:
        child.kill()
        child.wait()
    assert child.pid not in children(os.getpid())
    assert children(2**22 + 1) == []  # no such process: nothing, not an error
