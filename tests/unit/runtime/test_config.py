"""Typed config: defaults, strict keys, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from rtctl.errors import ConfigError
from rtctl.runtime.config import load_config


def test_defaults_follow_kuka_examples_and_the_thesis() -> None:
    cfg = load_config(None)
    assert cfg.rsi.listen_port == 49152 and cfg.rsi.sentype == "ImFree"
    assert cfg.rsi.mode == "relative" and cfg.rsi.correction == "cartesian"
    assert (cfg.control.kp, cfg.control.ki, cfg.control.kd) == (0.05, 0.3, 0.0)
    assert cfg.rsi.robot_address == "127.0.0.1"


def test_values_are_read(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text('[rsi]\nmode = "absolute"\ncycle_ms = 12\n[frames]\nT_base_tracker = [1, 2, 3, 0, 0, 90]\n')
    cfg = load_config(f)
    assert cfg.rsi.mode == "absolute" and cfg.rsi.cycle_ms == 12
    assert cfg.frames.T_base_tracker == (1.0, 2.0, 3.0, 0.0, 0.0, 90.0)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[rsi]\nmode = 'sideways'\n", "rsi.mode"),
        ("[rsi]\nlisten_prot = 1\n", "rsi.listen_prot: unknown key"),
        ("[control]\nkp = 'big'\n", "control.kp"),
        ("[control]\nkp = -1.0\n", "control.kp"),
        ("[limits]\nstep_mm = 0\n", "limits.step_mm"),
        ("[frames]\nT_base_tracker = [1, 2]\n", "frames.T_base_tracker"),
        ("[control]\nkp = nan\n", "must be finite"),
        ("[rsi]\ncycle_ms = 5\n", "rsi.cycle_ms"),
        ("[rsi\n", "not valid TOML"),
        ("[tracker]\nbackend = 'laser'\n", "tracker.backend"),
        ("[api]\nmode = 0o666\n", "api.mode"),  # any local user could command the robot
        ("[api]\nmode = 660\n", "api.mode"),  # decimal: 0o1224
        ("[rsi]\nprepare_lead_ms = 3.5\n", "rsi.prepare_lead_ms: must be in [0, rsi.cycle_ms - 1 = 3"),
        ("[rsi]\nprepare_lead_ms = -1\n", "rsi.prepare_lead_ms"),
        (
            "[tracker.ads]\nams_net_id = '².1.1.1.1.1'\n",
            "tracker.ads.ams_net_id: must look like",
        ),  # int('²') fails
        ("[mqtt]\npassword = 'pw'\npassword_file = '/p'\n", "mqtt.password_file: give mqtt.password or"),
    ],
)
def test_bad_config_names_the_key(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.").replace("[", r"\[")) as ei:
        load_config(f)
    assert str(f) in str(ei.value)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")
