"""The command line: each command loads only what it needs, and a broken install is one clear line."""

from __future__ import annotations

import subprocess
import sys

import pytest

from rtctl import cli


def modules_loaded_by(*argv: str) -> set[str]:
    code = (
        "import sys\nfrom rtctl.cli import build_parser\n"
        f"build_parser({list(argv)!r})\n"
        "print('\\n'.join(sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_the_daemon_and_the_emulators_start_without_the_planner_or_the_tui() -> None:
    # Every `rtctl run` (a service restart) and every emulator process paid ~2 s for these.
    for argv in (["run", "--dry-run"], ["sim", "cell"], ["-v", "status"]):
        loaded = modules_loaded_by(*argv)
        heavy = {"rtctl.compensation.planner", "rtctl.tui.app", "rtctl.demo.run", "skfem", "textual"}
        assert not heavy & loaded, (argv, heavy & loaded)


def test_a_command_gets_its_own_arguments() -> None:
    assert "rtctl.compensation.planner" in modules_loaded_by("plan", "model")
    args = cli.build_parser(["bench", "cycle", "--seconds", "3"]).parse_args(
        ["bench", "cycle", "--seconds", "3"]
    )
    assert args.seconds == 3.0 and args.fn is cli._bench


def test_help_lists_every_command_with_its_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for cmd, (_mod, _entry, help_text) in cli.ELSEWHERE.items():
        assert cmd in out and help_text in out


def test_a_command_whose_module_cannot_load_says_so_in_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(cli.ELSEWHERE, "tui", ("rtctl.no_such_module", "run", "operator console"))
    assert cli.main(["tui"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rtctl: error: rtctl tui: cannot load rtctl.no_such_module") and "\n" not in err
