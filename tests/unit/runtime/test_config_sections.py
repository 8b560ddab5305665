"""Every config section's ranges, taken from the sections' own ``check()`` (rtctl/configcheck.py):
an out-of-range value in a TOML file is refused naming the file, the dotted key and the value, and
a config built in code is refused the same way when the daemon starts."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

import pytest

from rtctl.configcheck import InRange, sections
from rtctl.errors import ConfigError
from rtctl.runtime.config import Config, RsiConfig, load_config
from rtctl.runtime.daemon import Daemon


def _scalar_type(section: object, key: str) -> type:
    """int or float: the field's type, or its elements' for a ``tuple[int, ...]``."""
    tp = typing.get_type_hints(type(section))[key]
    if typing.get_origin(tp) is tuple:
        tp = typing.get_args(tp)[0]
    assert tp in (int, float), f"{key}: a range on a {tp} field"
    return typing.cast(type, tp)


def _outside(r: InRange, tp: type) -> list[tuple[str, Any]]:
    """(which bound, a value just past it) for each bound the rule has."""
    out: list[tuple[str, Any]] = []
    if r.lo is not None:
        out.append(("below", tp(r.lo if r.lo_open else r.lo - 1)))
    if r.hi is not None:
        out.append(("above", tp(r.hi if r.hi_open else r.hi + 1)))
    return out


def rules(section: object) -> list[Any]:
    return list(section.check()) if hasattr(section, "check") else []  # FramesConfig has none


def cases() -> list[Any]:
    found = []
    for sec, section in sections(Config()):
        for r in rules(section):
            if not isinstance(r, InRange):
                continue
            tp = _scalar_type(section, r.key)
            is_tuple = typing.get_origin(typing.get_type_hints(type(section))[r.key]) is tuple
            for side, v in _outside(r, tp):
                key = f"{sec}{r.key}"
                found.append(pytest.param(sec.rstrip("."), r.key, v, is_tuple, id=f"{key}-{side}"))
    return found


CASES = cases()


def test_the_walk_reaches_every_section_and_every_number_has_a_range() -> None:
    walked = {sec for sec, _ in sections(Config())}
    assert {"rsi.", "tracker.at960.", "tracker.ads.", "spindle.modbus.", "mqtt.", "rt.", "api."} <= walked
    for sec, section in sections(Config()):
        ranged = {r.key for r in rules(section)}  # api.mode's is a Require: it says "octal"
        hints = typing.get_type_hints(type(section))
        for f in dataclasses.fields(section):
            if hints[f.name] in (int, float) or hints[f.name] == tuple[int, ...]:
                assert f.name in ranged, f"{sec}{f.name}: a number with no rule in its section's check()"


@pytest.mark.parametrize(("table", "key", "value", "is_tuple"), CASES)
def test_an_out_of_range_value_is_refused_naming_the_file_the_dotted_key_and_the_value(
    tmp_path: Path, table: str, key: str, value: int | float, is_tuple: bool
) -> None:
    f = tmp_path / "rtctl.toml"
    # A list of numbers in the config is free in length (rt.cpus) or one per joint (six).
    f.write_text(f"[{table}]\n{key} = {[value] * 6 if is_tuple else value!r}\n")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    dotted = f"{table}.{key}[0]" if is_tuple else f"{table}.{key}"
    assert str(info.value).startswith(f"{f}: {dotted}: must be "), info.value
    assert str(info.value).endswith(f"(got {value!r})"), info.value


def test_the_cases_cover_the_nested_sections_and_the_ranges_that_follow_another_key() -> None:
    ids = {p.id for p in CASES}
    assert {"tracker.at960.port-above", "spindle.modbus.reconnect_max_s-below", "rt.cpus-below"} <= ids
    assert {"rsi.prepare_lead_ms-above", "interlock.hold_drop_frac-below", "spindle.rpm-above"} <= ids


def test_the_bound_taken_from_another_key_is_named_with_its_value(tmp_path: Path) -> None:
    f = tmp_path / "config.toml"
    f.write_text("[rsi]\nprepare_lead_ms = 5\n")
    with pytest.raises(
        ConfigError,
        match=r"config\.toml: rsi\.prepare_lead_ms: must be in \[0, rsi\.cycle_ms - 1 = 3\) \(got 5\.0\)$",
    ):
        load_config(f)
    f.write_text("[rsi]\ncycle_ms = 12\nprepare_lead_ms = 5\n")
    assert load_config(f).rsi.prepare_lead_ms == 5.0  # a 12 ms cycle has room for it


def test_a_config_built_in_code_is_refused_by_the_daemon_naming_the_key() -> None:
    bad = dataclasses.replace(Config(), rsi=RsiConfig(prepare_lead_ms=3.5))
    with pytest.raises(ConfigError, match=r"^config built in code: rsi\.prepare_lead_ms: must be in \[0, "):
        bad.checked()
    with pytest.raises(ConfigError, match=r"rsi\.prepare_lead_ms"):
        Daemon(bad)
    assert Config().checked() == Config()
