"""Run the emulated cell and the daemon as separate processes on loopback.

Used by ``rtctl demo``, the benchmarks and the HIL pytest plugin.  Every process is bounded
(``--max-seconds``) and is terminated, then killed, when its ``with`` block ends, so nothing
outlives the caller.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from rtctl.sim.control import request

TWIN_FRAMES = "the twin (rtctl sim cell): its tracker frame is the base frame, its probe the tool"


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _toml(v: Any) -> str:
    """A TOML value for the simple types a config uses."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def _rtctl_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "rtctl.cli", *args]


class _Proc:
    def __init__(self, argv: list[str], log_file: Path) -> None:
        self.argv = argv
        self.log_file = log_file
        self.proc: subprocess.Popen[bytes] | None = None

    def _spawn(self) -> None:
        self._log = open(self.log_file, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            self.argv,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=os.environ.copy(),
        )

    def signal(self, sig: int) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)

    def wait(self, timeout_s: float) -> int:
        assert self.proc is not None
        return self.proc.wait(timeout=timeout_s)

    def stop(self, timeout_s: float = 5.0) -> int | None:
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=timeout_s)
        self._log.close()
        return p.returncode

    def output(self) -> str:
        try:
            return self.log_file.read_text(errors="replace")
        except OSError:
            return ""


class CellProcess(_Proc):
    """``rtctl sim cell`` (or ``krc4`` with ``tracker=False``) as a process."""

    def __init__(
        self,
        workdir: Path,
        daemon_port: int,
        *extra: str,
        tracker: bool = True,
        max_seconds: float = 600.0,
        tracker_kind: str = "at960",
    ) -> None:
        self.workdir = workdir
        self.tracker_kind = tracker_kind
        self.ready = workdir / f"cell-ready-{daemon_port}.json"
        self.tracker_port = free_port() if tracker else None
        argv = _rtctl_cmd(
            "sim",
            "cell" if tracker else "krc4",
            "--daemon-port",
            str(daemon_port),
            "--ready-file",
            str(self.ready),
            "--max-seconds",
            str(max_seconds),
            *extra,
        )
        if tracker:
            argv += ["--tracker-port", str(self.tracker_port), "--tracker", tracker_kind]
        super().__init__(argv, workdir / f"cell-{daemon_port}.log")
        self.control_port = 0

    def __enter__(self) -> Self:
        self._spawn()
        try:
            deadline = time.monotonic() + 30.0
            while not self.ready.exists():
                if self.proc is not None and self.proc.poll() is not None:
                    raise RuntimeError(f"cell exited early:\n{self.output()}")
                if time.monotonic() > deadline:
                    raise RuntimeError(f"cell did not become ready:\n{self.output()}")
                time.sleep(0.05)
            self.control_port = int(json.loads(self.ready.read_text())["control_port"])
        except BaseException:
            self.stop()  # never leave a half-started cell behind
            raise
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def request(self, cmd: str, **args: Any) -> dict[str, Any]:
        return request(self.control_port, cmd, **args)

    def tracker(self, line: str) -> str:
        return str(self.request("tracker", line=line).get("reply"))


def merge_config(
    sections: dict[str, dict[str, Any]], extra: dict[str, dict[str, Any]] | None
) -> dict[str, dict[str, Any]]:
    """Merge ``extra``'s sections key by key into ``sections`` (in place; returned for chaining)."""
    for key, values in (extra or {}).items():
        sections.setdefault(key, {}).update(values)
    return sections


class DaemonProcess(_Proc):
    """``rtctl run`` as a process, with a generated config pointing at a cell."""

    def __init__(
        self,
        workdir: Path,
        rsi_port: int,
        tracker_port: int | None,
        *extra: str,
        config_text: str = "",
        max_seconds: float = 600.0,
        name: str = "daemon",
        tracker_kind: str = "at960",
        config: dict[str, dict[str, Any]] | None = None,
    ) -> None:
        self.workdir = workdir
        self.socket = workdir / f"{name}.sock"
        self.recordings = workdir / f"{name}-recordings"
        cfg = workdir / f"{name}.toml"
        sections: dict[str, dict[str, Any]] = {
            "rsi": {"listen_port": rsi_port},
            "recorder": {"directory": str(self.recordings)},
            "tracker": {"backend": "none" if not tracker_port else tracker_kind},
            # The twin's tracker measures in the robot's base frame and its probe is the tool: the
            # identity frames are the twin's true ones, said so (rtctl/runtime/frames_check.py).
            "frames": {"calibrated_by": TWIN_FRAMES},
        }
        if tracker_port and tracker_kind == "at960":
            sections["tracker.at960"] = {"port": tracker_port}
        elif tracker_port:
            sections["tracker.ads"] = {"tcp_port": tracker_port}
        merge_config(sections, config)
        text = "".join(
            f"[{k}]\n" + "".join(f"{n} = {_toml(v)}\n" for n, v in vs.items()) for k, vs in sections.items()
        )
        cfg.write_text(text + config_text)
        self.config = cfg
        argv = _rtctl_cmd(
            "run",
            "--config",
            str(cfg),
            "--socket",
            str(self.socket),
            "--max-seconds",
            str(max_seconds),
            *extra,
        )
        super().__init__(argv, workdir / f"{name}.log")

    def __enter__(self) -> Self:
        self._spawn()
        deadline = time.monotonic() + 30.0
        while not self.socket.exists():
            if self.proc is not None and self.proc.poll() is not None:
                raise RuntimeError(f"daemon exited early:\n{self.output()}")
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"daemon did not come up:\n{self.output()}")
            time.sleep(0.05)
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def api(self, cmd: str, **args: Any) -> dict[str, Any]:
        import asyncio

        from rtctl.api import call

        return asyncio.run(call(self.socket, cmd, **args))

    def recording(self) -> Path:
        files = sorted(self.recordings.glob("*.csv"))
        if not files:
            raise FileNotFoundError(f"no recording in {self.recordings}")
        return files[-1]


def temp_workdir(prefix: str = "rtctl-") -> tempfile.TemporaryDirectory[str]:
    return tempfile.TemporaryDirectory(prefix=prefix)
