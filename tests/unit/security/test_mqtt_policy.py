"""MQTT commands: off by default, never able to start motion, refused without auth at load time.

tests/unit/runtime/test_telemetry.py already proves, against a real broker, that the command topic
is ignored when off, and that forged, replayed, stale, foreign-cell and motion commands are
rejected.  What is added here is the daemon's side: its default config, and that a config *file*
asking for commands without credentials never gets as far as a running daemon.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from rtctl.errors import ConfigError
from rtctl.runtime.config import Config, load_config
from rtctl.runtime.mqtt_auth import ALLOWED_COMMANDS
from rtctl.runtime.safety import _ALLOWED


def test_the_daemon_starts_with_telemetry_and_commands_off() -> None:
    cfg = Config()
    assert cfg.mqtt.enabled is False and cfg.mqtt.commands is False


def test_no_motion_starting_command_is_ever_allowed_over_mqtt() -> None:
    motion = {"arm", "start", "resume", "load", "ack", "spindle"}
    assert motion & ALLOWED_COMMANDS == set()
    # Every MQTT command is one the state machine knows to stop or keep motion stopped.
    assert ALLOWED_COMMANDS - {"status"} <= {"hold", "stop"} <= set(_ALLOWED)


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ("", "requires mqtt.username"),
        ('username = "rtctl"\n', "requires mqtt.username and a password"),
        ('username = "rtctl"\npassword = "x"\n', "command_secret_file"),
        (
            'username = "rtctl"\npassword = "x"\ncommand_secret_file = "/s"\ncommand_names = ["start"]\n',
            "not allowed",
        ),
    ],
)
def test_a_config_file_asking_for_commands_without_auth_is_refused(
    tmp_path: Path, extra: str, needle: str
) -> None:
    f = tmp_path / "rtctl.toml"
    f.write_text("[mqtt]\nenabled = true\ncommands = true\n" + extra)
    with pytest.raises(ConfigError, match=needle):
        load_config(f)
