"""Operations end to end: systemd notify/watchdog, SIGTERM mid-cut, spindle interlock, MQTT outage."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtctl.recording import load_recording
from rtctl.testing.mosquitto import Mosquitto
from rtctl.testing.plugin import shared_machine_cell
from rtctl.testing.procs import free_port

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = str(REPO / "examples" / "thesis-cut.path")


def test_daemon_notifies_ready_and_feeds_the_watchdog(tmp_path: Path, rtctl_cell) -> None:  # type: ignore[no-untyped-def]
    cell = rtctl_cell(*shared_machine_cell())
    sock_path = tmp_path / "notify.sock"
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(sock_path))
    notify.settimeout(10.0)
    cfg = tmp_path / "d.toml"
    cfg.write_text(
        f"[rsi]\nlisten_port = {cell.rsi_port}\n[tracker.at960]\nport = {cell.tracker_port}\n"
        f'[recorder]\ndirectory = "{tmp_path / "rec"}"\n'
    )
    env = os.environ | {"NOTIFY_SOCKET": str(sock_path), "WATCHDOG_USEC": "400000"}
    log = open(tmp_path / "daemon.log", "wb")  # noqa: SIM115 - closed with the process below
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rtctl.cli",
            "run",
            "--config",
            str(cfg),
            "--socket",
            str(tmp_path / "api.sock"),
            "--max-seconds",
            "60",
        ],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        msgs: list[str] = []
        deadline = time.monotonic() + 20
        while not any("READY=1" in m for m in msgs) and time.monotonic() < deadline:
            msgs.append(notify.recv(4096).decode())
        assert any("READY=1" in m for m in msgs)
        t0 = time.monotonic()
        pings = 0
        while time.monotonic() - t0 < 1.5:
            pings += "WATCHDOG=1" in notify.recv(4096).decode()
        assert pings >= 4  # every 0.2 s (half of WATCHDOG_USEC) while the loop is alive
        proc.send_signal(signal.SIGSTOP)  # a stalled daemon: no pings
        notify.settimeout(0.6)
        with pytest.raises(TimeoutError):
            while True:
                if "WATCHDOG=1" in notify.recv(4096).decode():
                    break
        proc.send_signal(signal.SIGCONT)
        notify.settimeout(5.0)
        got = ""
        while "WATCHDOG=1" not in got:
            got = notify.recv(4096).decode()
        proc.send_signal(signal.SIGTERM)
        notify.settimeout(5.0)
        rest = ""
        while "STOPPING=1" not in rest:
            rest = notify.recv(4096).decode()
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        notify.close()
        log.close()


TIMEOUT_CYCLES = 250


def test_sigterm_mid_cut_holds_flushes_and_exits_cleanly(rtctl_cell, rtctl_daemon) -> None:  # type: ignore[no-untyped-def]
    # The robot's Timeout at 250 cycles (1 s), not KUKA's example 100: long enough for this
    # machine's stalls before the cut, short enough to watch the robot stop itself after the exit.
    cell = rtctl_cell("--timeout-cycles", str(TIMEOUT_CYCLES))
    daemon = rtctl_daemon(cell, "--path", EXAMPLE, "--feed-scale", "5")
    daemon.wait_state("running", "cut", timeout_s=60)
    time.sleep(0.5)
    daemon.signal(signal.SIGTERM)
    assert daemon.wait(15) == 0
    time.sleep(TIMEOUT_CYCLES * 0.004 + 0.3)  # RSI times out after Timeout silent cycles
    robot = cell.request("stats")
    truth = np.array(cell.request("truth", last=2000)["commanded"])
    cols = load_recording(daemon.recording())
    assert cols["state"][-1] == "hold"
    held = len(cols["state"]) - int(np.flatnonzero(cols["state"] != "hold")[-1]) - 1
    assert held >= 10  # the daemon held for its grace before it went
    # From the hold on (the held cycles, then the robot's own Timeout ones before it stops) the
    # commanded pose did not move by even a micrometre: no jump, no drift.  Two cycles for the
    # reply in flight when the hold began.
    moved = np.flatnonzero(np.abs(np.diff(truth, axis=0)).max(axis=1) > 1e-6)
    still = len(truth) - 1 - (int(moved[-1]) + 1 if len(moved) else 0)
    assert still >= held + TIMEOUT_CYCLES - 2, (still, held)
    # Every reply the robot got is in the recording (nothing lost at exit).
    assert len(cols["ipoc"]) >= robot["replies"]
    assert robot["rsi_timeouts"] == 1  # the robot's own stop once the daemon was gone


def test_spindle_interlock_and_fault_retract(rtctl_cell, rtctl_daemon) -> None:  # type: ignore[no-untyped-def]
    sp_port = free_port()
    cell = rtctl_cell(*shared_machine_cell("--spindle-port", str(sp_port)))
    cfg = {"spindle": {"backend": "modbus"}, "spindle.modbus": {"port": sp_port}}
    daemon = rtctl_daemon(cell, config=cfg)
    st = daemon.wait_connected()
    assert st["spindle"]["connected"] is True
    assert daemon.api("load", path=EXAMPLE)["ok"]
    assert daemon.api("arm")["ok"]
    refused = daemon.api("start")
    assert not refused["ok"] and "spindle" in refused["error"]
    assert daemon.api("spindle", rpm=1000)["ok"]
    deadline = time.monotonic() + 10
    while True:  # ramps at 2000 rpm/s, then must stay at speed for the settle time (1 s)
        reply = daemon.api("start")
        if reply["ok"]:
            break
        assert "spindle" in reply["error"] and time.monotonic() < deadline, reply
        time.sleep(0.2)
    daemon.wait_state("running", "cut", timeout_s=60)
    y_before = cell.request("pose")["commanded"][1]
    cell.request("spindle_fault", code=0x31)
    st = daemon.wait_state("hold", timeout_s=5)
    assert any(a["code"] == "spindle" and "fault" in a["message"] for a in st["alarms"])
    time.sleep(1.6)  # 2 mm at 2 mm/s
    y_after = cell.request("pose")["commanded"][1]
    assert y_after == pytest.approx(y_before - 2.0, abs=0.1)  # backed off along −Y, out of the wall
    assert not daemon.api("resume")["ok"]  # never straight back into the cut
    assert daemon.api("stop")["ok"]
    assert cell.request("stats")["rsi_timeouts"] == 0


def _p50_per_second_us(cell: Any, seconds: int) -> list[float]:
    """The robot's reply-latency median in each second of a window (µs)."""
    p50s = []
    for _ in range(seconds):
        n0 = len(cell.request("latencies")["latencies_us"])
        time.sleep(1.0)
        p50s.append(float(np.median(cell.request("latencies")["latencies_us"][n0:])))
    return p50s


def test_broker_outage_does_not_touch_the_cycle_and_telemetry_resumes(rtctl_cell, rtctl_daemon) -> None:  # type: ignore[no-untyped-def]
    with Mosquitto() as broker:
        cell = rtctl_cell(*shared_machine_cell())
        cfg = {"mqtt": {"enabled": True, "port": broker.port, "cell": "hil", "rate_hz": 10.0}}
        daemon = rtctl_daemon(cell, config=cfg)
        seen: list[float] = []
        stop = threading.Event()
        sub = subprocess.Popen(
            ["mosquitto_sub", "-p", str(broker.port), "-t", "rtctl/hil/status", "-v"],
            stdout=subprocess.PIPE,
            text=True,
        )

        def reader() -> None:
            assert sub.stdout is not None
            for _line in sub.stdout:
                seen.append(time.monotonic())
                if stop.is_set():
                    break

        th = threading.Thread(target=reader, daemon=True)
        th.start()
        try:
            time.sleep(2.0)
            assert len(seen) >= 5
            up = _p50_per_second_us(cell, 4)
            broker.kill()
            down = _p50_per_second_us(cell, 6)
            st = daemon.status()
            assert st["telemetry"]["connected"] is False
            n_before = len(seen)
            sub.kill()
            broker.start()
            sub = subprocess.Popen(
                ["mosquitto_sub", "-p", str(broker.port), "-t", "rtctl/hil/status", "-v"],
                stdout=subprocess.PIPE,
                text=True,
            )
            out = subprocess.run(
                ["mosquitto_sub", "-p", str(broker.port), "-t", "rtctl/hil/status", "-C", "3", "-W", "15"],
                capture_output=True,
                text=True,
                timeout=20,
            )
            assert out.returncode == 0 and len(out.stdout.splitlines()) == 3
            assert json.loads(out.stdout.splitlines()[-1])["state"] == "idle"
            assert n_before >= 5
        finally:
            stop.set()
            sub.kill()
            sub.wait()
        print(f"reply latency p50 per second, broker up {up} µs; down {down} µs")
        # "Does not touch the cycle": an outage that cost every cycle something (a blocking publish or
        # connect in the loop) would raise every second's median, so the best second of the outage is
        # compared with the typical second before it. A starved host raises some seconds of either
        # window by itself (a CI run here: 500-1 400 µs a second from the kill on, the robot emulator
        # sending 175-205 packets a second instead of 250); the benchmark gives the precise figures.
        assert min(down) < 2.0 * float(np.median(up)) + 100.0
        assert cell.request("stats")["rsi_timeouts"] == 0
