"""The ``rtctl`` command line.  Every subcommand returns an exit code; user errors exit 2 with
one clear line, never a traceback."""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rtctl.errors import RtctlError

Runner = Callable[[argparse.Namespace], int]


def _run(args: argparse.Namespace) -> int:
    from rtctl.runtime.config import load_config
    from rtctl.runtime.daemon import Daemon

    cfg = load_config(args.config)
    if args.dry_run:
        from dataclasses import replace

        cfg = replace(cfg, control=replace(cfg.control, feedback=False))
    if args.feed_scale is not None:
        from dataclasses import replace

        cfg = replace(cfg, control=replace(cfg.control, feed_scale=args.feed_scale))
        cfg = cfg.checked(where="--feed-scale")
    if args.path is not None:
        from rtctl.path import load_path

        load_path(args.path)  # validate before any link comes up: a bad file never gets near a robot
    daemon = Daemon(
        cfg,
        args.path,
        auto_start=args.path is not None,
        socket_path=args.socket,
        max_seconds=args.max_seconds,
        exit_when_done=args.exit_when_done,
        data_dir=args.data_dir,
    )
    from rtctl.runtime.logsetup import queued_logging

    with queued_logging():  # the cycle never waits on a log write
        return asyncio.run(daemon.run())


def _api(args: argparse.Namespace) -> int:
    from rtctl.api import DaemonUnreachable, call_first, client_socket_paths

    extra: dict[str, Any] = {"path": str(Path(args.file).resolve())} if args.cmd == "load" else {}
    paths = (args.socket,) if args.socket else client_socket_paths()
    try:
        _path, reply = asyncio.run(call_first(paths, args.cmd, **extra))
    except DaemonUnreachable as exc:
        print(f"rtctl: {exc}", file=sys.stderr)
        return 1
    except (OSError, TimeoutError) as exc:  # connected, then no (whole) reply
        print(f"rtctl: the daemon did not answer: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(reply, indent=2))
    return 0 if reply.get("ok") else 1


def _sim(args: argparse.Namespace) -> int:
    rest = args.rest
    if args.device == "cell":
        from rtctl.sim.cell import main as cell_main

        return cell_main(rest)
    if args.device == "krc4":
        from rtctl.sim.cell import main as cell_main

        return cell_main(rest, with_tracker=False)
    if args.device == "at960":
        from rtctl.sim.at960_main import main as at_main

        return at_main(rest)
    if args.device == "spindle":
        from rtctl.sim.spindle import main as sp_main

        return sp_main(rest)
    if args.device == "slotting":
        from rtctl.sim.slotting import main as slot_main

        return slot_main(rest)
    if args.device == "dial":
        from rtctl.sim.dial import main as dial_main

        return dial_main(rest)
    if args.device == "load-cell":
        from rtctl.sim.loadcell import main as load_main

        return load_main(rest)
    raise AssertionError(args.device)


def _summarize(args: argparse.Namespace) -> int:
    from rtctl.recording import load_recording
    from rtctl.summary import summarize

    print(json.dumps(summarize(load_recording(args.file)), indent=2))
    return 0


def _bench(args: argparse.Namespace) -> int:
    return int(_module(f"rtctl.bench.{args.what}", f"bench {args.what}").run(args))


# Subcommands whose arguments live in their own modules, with their help.  Only the module of the
# command being run is imported: the planner, the FE stack and the TUI cost ~2 s of imports, paid
# by every `rtctl run` and `rtctl sim` start (a service restart, every emulator) when eager.
# Each: (module, its entry point, help); the planner registers its own subcommands instead.
ELSEWHERE: dict[str, tuple[str, str | None, str]] = {
    "demo": ("rtctl.demo.run", "run_demo", "run the example cut on the simulated cell"),
    "plan": ("rtctl.compensation.cli", None, "offline compensation planner (thesis ch. 3-4)"),
    "calibrate": ("rtctl.calibration_cli", "run", "fit the tracker and probe frames from measured pairs"),
    "tui": ("rtctl.tui.app", "run", "operator console"),
    "rsi": ("rtctl.rsi_check", None, "the robot-side RSI kit (krl/): check a robot's config"),
    "path": ("rtctl.pathio.cli", None, "import CSV / KRL / G-code paths, export KRL or CSV"),
    "doctor": ("rtctl.doctor", "run", "check this host for the 4 ms RSI cycle (docs/host.md)"),
}
BENCHES = ("cycle", "background", "plan", "estimator", "telemetry", "soak", "fastmode", "robustness")


def _module(name: str, command: str) -> Any:
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError as exc:  # a broken install: say what is missing, not a traceback
        raise RtctlError(
            f"rtctl {command}: cannot load {name} ({exc}); reinstall: bash scripts/setup.sh"
        ) from exc


def _positionals(argv: list[str]) -> list[str]:
    # The only option before the subcommand is -v/--verbose: the rest is the command's.
    return [a for a in argv if not a.startswith("-")]


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser for ``argv`` (default: the process's): the arguments of the command named there
    are complete; the other commands appear in ``--help`` with their help line only."""
    words = _positionals(sys.argv[1:] if argv is None else argv)
    wanted = words[0] if words else None
    p = argparse.ArgumentParser(prog="rtctl", description=__doc__)
    p.add_argument("-v", "--verbose", action="store_true")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run the daemon")
    r.add_argument(
        "--config", type=Path, help="TOML config (default: built-in defaults, emulators on loopback)"
    )
    r.add_argument("--path", type=Path, help="path file to run once the robot is connected")
    r.add_argument("--dry-run", action="store_true", help="stream the path without tracker feedback")
    r.add_argument("--socket", type=Path, help="control API socket")
    r.add_argument(
        "--data-dir",
        type=Path,
        help="absolute directory for recordings/ and paths/ (default: $STATE_DIRECTORY, else the"
        " working directory; docs/commissioning.md)",
    )
    r.add_argument("--feed-scale", type=float, help="multiply the path feed (quick tests only)")
    r.add_argument("--max-seconds", type=float, help="exit after this long (bounded runs)")
    r.add_argument("--exit-when-done", action="store_true", help="exit once the path is done or faulted")
    r.set_defaults(fn=_run)

    for cmd in ("status", "load", "arm", "start", "hold", "resume", "stop", "ack"):
        a = sub.add_parser(cmd, help=f"send '{cmd}' to the running daemon")
        if cmd == "load":
            a.add_argument("file", type=Path)
        a.add_argument(
            "--socket",
            type=Path,
            help="default: $RTCTL_SOCKET, else the first of /tmp/rtctl-$UID.sock and"
            " /run/rtctl/rtctl.sock that answers",
        )
        a.set_defaults(fn=_api, cmd=cmd)

    s = sub.add_parser(
        "sim",
        help="emulators: krc4, at960, cell, spindle; slotting (a drawn cell's dynamometer series), "
        "load-cell (its arm's stiffness measurement), dial (its end mill's runout on a dial indicator)",
        add_help=False,
    )
    s.add_argument("device", choices=("krc4", "at960", "cell", "spindle", "slotting", "load-cell", "dial"))
    s.add_argument("rest", nargs=argparse.REMAINDER)
    s.set_defaults(fn=_sim)

    m = sub.add_parser("summarize", help="summarize a recording")
    m.add_argument("file", type=Path)
    m.set_defaults(fn=_summarize)

    b = sub.add_parser("bench", help="benchmarks (figures for BENCHMARKS.md)")
    bsub = b.add_subparsers(dest="what", required=True)
    for what in BENCHES:
        bp = bsub.add_parser(what)
        if wanted == "bench" and words[1:2] == [what]:
            _module(f"rtctl.bench.{what}", f"bench {what}").add_arguments(bp)
        bp.set_defaults(fn=_bench)

    for cmd, (modname, entry, help_text) in ELSEWHERE.items():
        if cmd != wanted:
            sub.add_parser(cmd, help=help_text)
            continue
        mod = _module(modname, cmd)
        if entry is None:
            mod.add_subcommands(sub)
        else:
            cp = sub.add_parser(cmd, help=help_text)
            mod.add_arguments(cp)
            cp.set_defaults(fn=getattr(mod, entry))
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser(argv)
    except RtctlError as exc:
        print(f"rtctl: error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    try:
        return int(args.fn(args))
    except RtctlError as exc:
        print(f"rtctl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
