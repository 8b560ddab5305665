"""The unit files verify with systemd-analyze, and say what the issue asks of them.

`systemd-analyze verify` checks that ExecStart= exists, so each unit is verified as a copy whose
/usr/local/bin/rtctl is rewritten to the rtctl of the running interpreter's environment.
"""

from __future__ import annotations

import configparser
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

from rtctl.drivers.rsi_watch import watch_priority

UNITS = pathlib.Path(__file__).resolve().parents[3] / "systemd"
INSTALLED = "/usr/local/bin/rtctl"


def analyze() -> str:
    exe = shutil.which("systemd-analyze")
    if exe is None:
        pytest.fail("systemd-analyze not found: install the Debian package `systemd`")
    return exe


def local_copy(name: str, tmp: pathlib.Path, edit: tuple[str, str] | None = None) -> pathlib.Path:
    rtctl = pathlib.Path(sys.executable).parent / "rtctl"
    assert rtctl.exists(), f"{rtctl} missing: install the project (pip install -e .)"
    text = (UNITS / name).read_text().replace(INSTALLED, str(rtctl))
    if edit:
        text = text.replace(*edit)
    out = tmp / name
    out.write_text(text)
    return out


def verify(path: pathlib.Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "SYSTEMD_LOG_LEVEL": "warning"}
    return subprocess.run(
        [analyze(), "verify", str(path)], capture_output=True, text=True, env=env, timeout=60
    )


def directives(name: str) -> dict[str, list[str]]:
    p = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    p.optionxform = str  # type: ignore[assignment,method-assign]
    seen: dict[str, list[str]] = {}
    for raw in (UNITS / name).read_text().splitlines():
        line = raw.strip()
        if line and not line.startswith(("#", "[")) and "=" in line:
            k, v = line.split("=", 1)
            seen.setdefault(k, []).append(v)
    return seen


@pytest.mark.parametrize("name", ["rtctl.service", "rtctl-sim-cell.service"])
def test_unit_verifies_without_any_warning(name: str, tmp_path: pathlib.Path) -> None:
    r = verify(local_copy(name, tmp_path))
    assert r.returncode == 0 and r.stderr.strip() == "", r.stderr


def test_verify_catches_a_bad_unit(tmp_path: pathlib.Path) -> None:
    """The check above can fail: a typo'd value warns, a missing binary is an error."""
    r = verify(
        local_copy("rtctl.service", tmp_path, ("CPUSchedulingPolicy=fifo", "CPUSchedulingPolicy=fifoo"))
    )
    assert "CPU scheduling policy" in r.stderr
    bad = tmp_path / "nobin.service"
    bad.write_text((UNITS / "rtctl.service").read_text().replace(INSTALLED, "/nonexistent/rtctl"))
    assert verify(bad).returncode != 0


def test_daemon_unit_has_notify_watchdog_rt_and_hardening() -> None:
    d = directives("rtctl.service")
    one = {k: v[-1] for k, v in d.items()}
    assert one["Type"] == "notify" and one["NotifyAccess"] == "main"
    assert one["ExecStart"] == f"{INSTALLED} run --config /etc/rtctl/rtctl.toml"
    assert 0 < float(one["WatchdogSec"]) <= 5 and one["Restart"] == "on-failure"
    assert one["CPUSchedulingPolicy"] == "fifo" and 0 < int(one["CPUSchedulingPriority"]) < 50
    # The reply watch asks for one step above the event loop (drivers/rsi_watch.py), below the IRQs.
    watch = watch_priority(int(one["CPUSchedulingPriority"]))
    assert int(one["LimitRTPRIO"]) >= watch == int(one["CPUSchedulingPriority"]) + 1 < 50
    assert one["LimitMEMLOCK"] == "infinity" and one["RestrictRealtime"] == "no"
    for key, value in {
        "ProtectSystem": "strict",
        "NoNewPrivileges": "yes",
        "PrivateTmp": "yes",
        "ProtectHome": "yes",
        "PrivateDevices": "yes",
        "User": "rtctl",
        "StateDirectory": "rtctl",
        "RuntimeDirectory": "rtctl",
        "RestrictAddressFamilies": "AF_INET AF_INET6 AF_UNIX",
        "KillSignal": "SIGTERM",
    }.items():
        assert one[key] == value, key
    assert "TimeoutStopSec" in one and one["CapabilityBoundingSet"] == ""


def test_sysusers_creates_the_service_user() -> None:
    lines = [
        ln.split()
        for ln in (UNITS / "rtctl.sysusers.conf").read_text().splitlines()
        if ln.strip() and not ln.startswith("#")
    ]
    assert lines[0][:2] == ["u", "rtctl"]
