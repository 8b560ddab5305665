"""Where recordings go and load reads from: config key > --data-dir > $STATE_DIRECTORY > cwd."""

from __future__ import annotations

import os
import stat
from dataclasses import replace
from pathlib import Path

import pytest

from rtctl.errors import ConfigError
from rtctl.runtime.config import ApiConfig, Config, RecorderConfig
from rtctl.runtime.datadir import make_paths_folder, resolve

STATE = {"STATE_DIRECTORY": "/var/lib/rtctl", "INVOCATION_ID": "0123"}  # what systemd sets
CWD = Path("/")  # the unit's working directory


def test_under_the_unit_everything_is_in_the_state_directory() -> None:
    d = resolve(Config(), None, STATE, CWD)
    assert (d.root, d.source) == (Path("/var/lib/rtctl"), "$STATE_DIRECTORY")
    assert d.recordings == Path("/var/lib/rtctl/recordings")
    assert d.paths == (Path("/var/lib/rtctl/paths"),) and d.paths_folder == Path("/var/lib/rtctl/paths")


def test_data_dir_beats_the_state_directory_and_a_config_key_beats_both(tmp_path: Path) -> None:
    d = resolve(Config(), tmp_path, STATE, CWD)
    assert d.recordings == tmp_path / "recordings" and d.paths == (tmp_path.resolve() / "paths",)
    cfg = Config(
        recorder=RecorderConfig(directory="/srv/rec"),
        api=ApiConfig(path_dirs=("/srv/cuts", "mine")),
    )
    d = resolve(cfg, tmp_path, STATE, CWD)
    assert d.recordings == Path("/srv/rec")
    assert d.paths == (Path("/srv/cuts"), tmp_path.resolve() / "mine")  # relative: under the data dir
    assert d.paths_folder is None  # an explicit list is the operator's own: nothing is created


def test_by_hand_the_working_directory_as_before(tmp_path: Path) -> None:
    cut = tmp_path / "cuts" / "a.path"
    # INVOCATION_ID too: a shell in a desktop terminal (a systemd user service) inherits it.
    d = resolve(Config(), None, {"INVOCATION_ID": "0123"}, tmp_path, cut)
    assert d.source == "working directory" and d.recordings == tmp_path / "recordings"
    assert d.paths == (tmp_path.resolve(), (tmp_path / "cuts").resolve()) and d.paths_folder is None


def test_a_relative_data_dir_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"--data-dir: must be an absolute directory \(got 'data'\)"):
        resolve(Config(), Path("data"), {}, CWD)


def test_from_root_without_a_state_directory_it_is_refused_unless_every_place_is_absolute() -> None:
    env = {"INVOCATION_ID": "0123"}  # a unit without StateDirectory=: cwd / is no place to write
    with pytest.raises(ConfigError, match=r"recorder\.directory: 'recordings' is relative.*StateDirectory="):
        resolve(Config(), None, env, CWD)
    cfg = Config(recorder=RecorderConfig(directory="/srv/rec"), api=ApiConfig(path_dirs=("/srv/cuts",)))
    assert resolve(cfg, None, env, CWD).recordings == Path("/srv/rec")
    off = replace(cfg, recorder=RecorderConfig(enabled=False))
    assert resolve(off, None, env, CWD).recordings is None


def test_the_paths_folder_is_made_group_writable_despite_the_units_umask(tmp_path: Path) -> None:
    old = os.umask(0o027)  # the unit's UMask=
    try:
        make_paths_folder(tmp_path / "paths")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "paths").stat().st_mode) == 0o2770
    os.chmod(tmp_path / "paths", 0o750)  # an admin's own choice is left alone
    make_paths_folder(tmp_path / "paths")
    assert stat.S_IMODE((tmp_path / "paths").stat().st_mode) == 0o750
