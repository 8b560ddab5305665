"""``rtctl doctor``: checks the cell PC as a real-time integrator would, before the first cut.

::

    rtctl doctor [--config /etc/rtctl/rtctl.toml] [--iface enp2s0]

Each check prints pass, warn or fail, and for a warn or a fail the fix; docs/host.md explains each
and why it matters for the 4 ms RSI cycle.  The exit code is 1 if any check fails, else 0 (warnings
are for the integrator to weigh: a VM or a workstation has some by nature).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from rtctl.doctor import checks, net
from rtctl.doctor.host import Check, Host

DEFAULT_CONFIG = "/etc/rtctl/rtctl.toml"  # where systemd/rtctl.service reads it


@dataclass(frozen=True)
class Cell:
    """What the checks need from the cell's config."""

    robot_address: str = "127.0.0.1"
    port: int = 49152
    priority: int = 40
    cpus: tuple[int, ...] | None = None  # None: no config given, nothing to compare with
    source: str = "built-in defaults"


def cell_of(config: Path | None, host: Host) -> Cell:
    from rtctl.runtime.config import load_config

    if config is None:
        default = host.path(DEFAULT_CONFIG)
        try:
            default.read_bytes()
        except FileNotFoundError:
            return Cell()
        except OSError as exc:  # the unit's config is 0750 root:rtctl: an operator may not read it
            return Cell(source=f"built-in defaults ({DEFAULT_CONFIG}: {exc.strerror}; give --config)")
        config = default
    cfg = load_config(config)
    return Cell(cfg.rsi.robot_address, cfg.rsi.listen_port, cfg.rt.priority, tuple(cfg.rt.cpus), str(config))


def run_checks(host: Host, cell: Cell, iface: str | None = None) -> list[Check]:
    # The reply watch runs one step above the daemon's priority (rsi_watch; the unit: LimitRTPRIO=41).
    needed = cell.priority + 1
    unit = checks.unit_limits(host, needed)
    return [
        checks.kernel(host),
        unit,
        checks.process_limits(host, needed, unit_installed=checks.read_unit(host) is not None),
        checks.isolated_cpus(host, cell.cpus),
        checks.irq_affinity(host),
        checks.governor(host),
        net.coalescing(host, iface, cell.robot_address),
        checks.clocksource(host),
        net.firewall(host, cell.port, cell.robot_address),
        checks.python_version(host),
    ]


def report(results: list[Check]) -> str:
    lines = []
    for c in results:
        lines.append(f"{c.status.upper():4}  {c.name:15} {c.detail}")
        if c.status != "pass" and c.fix:
            lines.append(f"{'':21}fix: {c.fix}")
        if c.status != "pass":
            lines.append(f"{'':21}see docs/host.md#{c.name.replace(' ', '-')}")
    n = {s: sum(c.status == s for c in results) for s in ("pass", "warn", "fail")}
    lines.append(f"{n['pass']} pass, {n['warn']} warn, {n['fail']} fail")
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help=f"the cell's config (default: {DEFAULT_CONFIG} if present)")
    p.add_argument("--iface", help="the NIC the robot is on (default: the route to [rsi] robot_address)")
    p.add_argument(
        "--root", type=Path, default=Path("/"), help="read /sys, /proc and /etc under this directory"
    )


def run(args: argparse.Namespace, host: Host | None = None) -> int:
    host = host or Host(root=args.root)
    cell = cell_of(args.config, host)
    results = run_checks(host, cell, args.iface)
    print(
        f"rtctl doctor: this host for the 4 ms RSI cycle (robot {cell.robot_address}, UDP port {cell.port}; "
        f"config: {cell.source})"
    )
    print(report(results))
    return 1 if any(c.status == "fail" for c in results) else 0
