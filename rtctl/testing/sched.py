"""Scheduling tests in a child process: a SCHED_FIFO pytest would outlive the test.

The child's code gets its arguments in ``sys.argv[1:]`` and prints one JSON object; ``POLICY``
defines ``now()``, the calling thread's ``[policy, priority]``, for it to report.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from typing import Any

POLICY = "import os\ndef now():\n    return [os.sched_getscheduler(0), os.sched_getparam(0).sched_priority]\n"


def in_child(code: str, *args: str) -> dict[str, Any]:
    """Run ``POLICY + code`` in a fresh interpreter with ``args``; the JSON object it printed."""
    p = subprocess.run(
        [sys.executable, "-c", POLICY + code, *args], capture_output=True, text=True, timeout=30
    )
    assert p.returncode == 0, p.stderr
    out: dict[str, Any] = json.loads(p.stdout)
    return out


def fifo(priority: str) -> list[int]:
    """What ``now()`` reports for ``priority`` ("other": not real time)."""
    return [os.SCHED_OTHER, 0] if priority == "other" else [os.SCHED_FIFO, int(priority)]
