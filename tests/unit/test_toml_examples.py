"""Every TOML example the docs show loads through the daemon's own config loader.

An operator copies these into /etc/rtctl/rtctl.toml; one that the loader refuses (an unknown key,
a section in the wrong place) fails the service at start.  The ```toml blocks of README.md, docs/
and krl/ and the shipped systemd/*.toml.example are found here by themselves, so an example added
later is checked too.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from rtctl.runtime.config import load_config
from rtctl.runtime.datadir import resolve

REPO = Path(__file__).resolve().parents[2]
BLOCK = re.compile(r"^```toml[ \t]*\n(.*?)^```", re.MULTILINE | re.DOTALL)


def examples() -> list[tuple[str, str]]:
    """(where, TOML text) of every example: file and line of each block, or the whole file."""
    found = []
    pages = [
        REPO / "README.md",
        *sorted((REPO / "docs").rglob("*.md")),
        *sorted((REPO / "krl").rglob("*.md")),
    ]
    for page in pages:
        text = page.read_text(encoding="utf-8")
        for m in BLOCK.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            found.append((f"{page.relative_to(REPO)}:{line}", m.group(1)))
    for shipped in [
        *sorted((REPO / "systemd").glob("*.toml.example")),
        *sorted((REPO / "examples").glob("*.toml")),
    ]:
        found.append((str(shipped.relative_to(REPO)), shipped.read_text(encoding="utf-8")))
    return found


def test_the_examples_are_found() -> None:
    where = [w for w, _text in examples()]
    assert "systemd/rtctl.toml.example" in where
    assert any(w.startswith("docs/spindle-modbus.md:") for w in where)
    assert any(w.startswith("docs/mqtt.md:") for w in where)


@pytest.mark.parametrize(("where", "text"), examples(), ids=[w for w, _t in examples()])
def test_every_toml_example_loads_through_the_config_loader(tmp_path: Path, where: str, text: str) -> None:
    file = tmp_path / "rtctl.toml"
    file.write_text(text, encoding="utf-8")
    load_config(file)  # raises ConfigError naming the key on anything the daemon would refuse


def test_the_shipped_cell_config_documents_every_key_it_sets() -> None:
    # "every key with its unit and why": each key line has a comment on it or right above it.
    lines = (REPO / "systemd" / "rtctl.toml.example").read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if re.match(r"^\w+\s*=", line):
            assert "#" in line or lines[i - 1].startswith("#") or re.match(r"^\w+\s*=", lines[i - 1]), line
    cfg = load_config(REPO / "systemd" / "rtctl.toml.example")
    assert cfg.rsi.with_stop and cfg.rsi.listen_host != "0.0.0.0"
    # Nothing relative to the unit's working directory (/): the directories follow the state one.
    dirs = resolve(cfg, None, {"STATE_DIRECTORY": "/var/lib/rtctl", "INVOCATION_ID": "1"}, Path("/"))
    assert dirs.recordings == Path("/var/lib/rtctl/recordings")
    assert dirs.paths == (Path("/var/lib/rtctl/paths"),)


def test_the_twins_example_config_says_what_the_test_harness_says_of_its_frames() -> None:
    """README's two-terminal run and the HIL harness start the same twin with the same frames."""
    import tomllib

    from rtctl.testing.procs import TWIN_FRAMES

    twin = tomllib.loads((REPO / "examples" / "twin.toml").read_text(encoding="utf-8"))
    assert twin["frames"]["calibrated_by"] == TWIN_FRAMES
