"""`rtctl tui` is registered by rtctl/cli.py from rtctl.tui.app's add_arguments/run."""

from __future__ import annotations

from pathlib import Path

import pytest

from rtctl.cli import build_parser
from rtctl.tui import app


def test_rtctl_tui_parses_its_options() -> None:
    args = build_parser(["tui"]).parse_args(["tui", "--socket", "/run/rtctl/rtctl.sock", "--poll-hz", "2"])
    assert args.fn is app.run
    assert args.socket == Path("/run/rtctl/rtctl.sock")
    assert args.poll_hz == 2.0 and args.timeout == 1.0


def test_defaults() -> None:
    args = build_parser(["tui"]).parse_args(["tui"])
    assert args.socket is None and args.poll_hz == 5.0


@pytest.mark.parametrize("bad", ["0", "-1", "nan"])
def test_poll_rate_must_be_positive(bad: str) -> None:
    with pytest.raises(SystemExit):
        build_parser(["tui"]).parse_args(["tui", "--poll-hz", bad])
