"""User files, by property: path files, config, point clouds, calibration pairs, recordings.

Every loader documents one error type (rtctl/errors.py).  Random bytes, random text, token- and
byte-mutated valid files, and (for the config) every key of the schema with a value of the wrong
kind must give either a result or that error: never a bare ValueError, IndexError, TypeError, ...
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import typing
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from rtctl.calibration import POINT_COLUMNS, read_pairs_csv
from rtctl.compensation.measure import load_point_cloud, parse_point_cloud
from rtctl.errors import CalibrationError, ConfigError, InputError, PathFileError, PointCloudError
from rtctl.examples import thesis_cut_path
from rtctl.path import format_path, load_path, parse_path
from rtctl.recording import load_recording
from rtctl.runtime.config import Config, load_config
from rtctl.runtime.recorder import HEADER

from .strategies import mutated, token_mutated

REPO = Path(__file__).resolve().parents[2]
PATH_TEXT = format_path(thesis_cut_path())
CLOUD_TEXT = (REPO / "examples" / "planner" / "milled-4mm.csv").read_text()
PAIRS_TEXT = (
    ",".join(POINT_COLUMNS)
    + "\n"
    + "\n".join(f"{i},{2 * i},{i * i},{i + 0.5},{2 * i + 0.5},{i * i + 0.5}" for i in range(6))
)
CONFIG_TEXT = """\
[rsi]
listen_port = 49152
mode = "relative"
cycle_ms = 4
[control]
kp = 0.05
feed_scale = 5.0
retract_normal_out = [0.0, -1.0, 0.0]
[limits]
step_mm = 0.1
[tracker]
backend = "at960"
[tracker.at960]
port = 29960
[mqtt]
enabled = false
command_names = ["status", "hold"]
[frames]
T_base_tracker = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
"""
REC_ROW = "1000,1,2,running,cut,0," + ",".join(["0.1"] * 24) + ",0,100,7,0,prepared,closed"
REC_COLUMNS = HEADER.splitlines()[1].split(",")
RECORDING_TEXT = HEADER + "\n".join([REC_ROW.replace("1000", str(1000 + 4 * i), 1) for i in range(5)]) + "\n"


@pytest.fixture(scope="module")
def scratch() -> Iterator[Path]:
    # Module-scoped: hypothesis re-runs the test body many times and a function-scoped tmp_path
    # would be shared across those examples anyway.
    with tempfile.TemporaryDirectory(prefix="rtctl-fuzz-") as d:
        yield Path(d)


def write(scratch: Path, name: str, data: bytes | str) -> Path:
    f = scratch / name
    if isinstance(data, str):
        f.write_text(data, encoding="utf-8", errors="surrogatepass")
    else:
        f.write_bytes(data)
    return f


def only(errors: type[Exception] | tuple[type[Exception], ...], fn: Callable[[], object]) -> object:
    """``fn()``'s result, or None if it raised one of ``errors``; anything else propagates."""
    try:
        return fn()
    except errors:
        return None


def texts(valid: str, sep: str = " ") -> st.SearchStrategy[str]:
    return st.one_of(
        st.text(max_size=400),
        token_mutated(valid, sep=sep),
        mutated(valid.encode()).map(lambda b: b.decode("utf-8", "replace")),
    )


# ---------------------------------------------------------------------------- path files


@given(texts(PATH_TEXT))
@example(
    PATH_TEXT.split("columns")[0]
    + "columns x_mm y_mm z_mm a_deg b_deg c_deg\n1e308 0 0 0 0 0\n-1e308 0 0 0 0 0\n"
)
@example("format rtctl-path/1\nfeed_mm_min 82\nprovenance [1]\n")
def test_path_text_parses_or_raises_path_file_error(text: str) -> None:
    path = only(PathFileError, lambda: parse_path(text))
    if path is not None:
        assert np.all(np.isfinite(path.commanded_mm_deg))  # type: ignore[attr-defined]


@given(st.one_of(st.binary(max_size=400), mutated(PATH_TEXT.encode())))
def test_path_file_bytes_load_or_raise_path_file_error(scratch: Path, data: bytes) -> None:
    only(PathFileError, lambda: load_path(write(scratch, "p.path", data)))


# ---------------------------------------------------------------------------- config


def _schema(cls: type, prefix: str = "") -> Iterator[tuple[str, str, Any]]:
    """(section, key, type) of every leaf key of the config dataclasses."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from _schema(tp, f"{prefix}.{f.name}" if prefix else f.name)  # type: ignore[arg-type]
        elif prefix:
            yield prefix, f.name, tp


SCHEMA = list(_schema(Config))

_scalars = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1, 4, 12, 65535, 65536, 0.0, -0.0, 1e-300, 1e300]),
    st.text(st.characters(min_codepoint=32, max_codepoint=126, exclude_characters='"\\'), max_size=12),
    st.sampled_from(["", "relative", "joint", "none", "at960", "modbus", "fifo", "/nonexistent/x"]),
)
_values = st.one_of(_scalars, st.lists(_scalars, max_size=7))


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


@given(st.lists(st.tuples(st.sampled_from(SCHEMA), _values), min_size=1, max_size=6))
def test_any_key_with_any_value_loads_or_raises_config_error(
    scratch: Path, entries: list[tuple[tuple[str, str, Any], object]]
) -> None:
    sections: dict[str, dict[str, object]] = {}
    for (section, key, _tp), value in entries:
        sections.setdefault(section, {})[key] = value
    text = "".join(
        f"[{s}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in kv.items()) for s, kv in sections.items()
    )
    only(ConfigError, lambda: load_config(write(scratch, "c.toml", text)))


@given(st.one_of(st.binary(max_size=400), mutated(CONFIG_TEXT.encode())))
def test_config_bytes_load_or_raise_config_error(scratch: Path, data: bytes) -> None:
    only(ConfigError, lambda: load_config(write(scratch, "c.toml", data)))


def test_config_that_is_not_utf8_is_a_config_error(tmp_path: Path) -> None:
    f = write(tmp_path, "c.toml", b"\x80" + CONFIG_TEXT.encode())
    with pytest.raises(ConfigError, match="not UTF-8") as err:
        load_config(f)
    assert str(f) in str(err.value)


@given(token_mutated(CONFIG_TEXT))
def test_token_mutated_config_loads_or_raises_config_error(scratch: Path, text: str) -> None:
    only(ConfigError, lambda: load_config(write(scratch, "c.toml", text)))


def test_path_with_a_5000_digit_integer_in_its_provenance_is_a_path_file_error() -> None:
    # json.loads raises a bare ValueError (not JSONDecodeError) past int()'s 4300-digit limit.
    text = format_path(thesis_cut_path()).replace("provenance {", 'provenance {"n": ' + "9" * 5000 + ", ", 1)
    with pytest.raises(PathFileError, match="provenance is not JSON") as err:
        parse_path(text)
    assert err.value.line == 4


def test_config_with_a_5000_digit_integer_is_a_config_error(tmp_path: Path) -> None:
    # tomllib raises a bare ValueError (not TOMLDecodeError) past int()'s 4300-digit limit.
    f = write(tmp_path, "c.toml", "[rsi]\nlisten_port = " + "9" * 5000 + "\n")
    with pytest.raises(ConfigError, match="not valid TOML") as err:
        load_config(f)
    assert str(f) in str(err.value)


def test_config_nested_too_deeply_is_a_config_error(tmp_path: Path) -> None:
    # tomllib parses nested arrays recursively: thousands of "[" raise RecursionError.
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_config(write(tmp_path, "c.toml", "[rsi]\nlisten_port = " + "[" * 5000 + "\n"))


# ---------------------------------------------------------------------------- point clouds


@given(texts(CLOUD_TEXT, sep=","))
def test_point_cloud_text_parses_or_raises_point_cloud_error(text: str) -> None:
    pts = only(PointCloudError, lambda: parse_point_cloud(text))
    if pts is not None:
        assert np.all(np.isfinite(pts))  # type: ignore[call-overload]


@given(st.one_of(st.binary(max_size=400), mutated(CLOUD_TEXT.encode()[:600])))
def test_point_cloud_file_loads_or_raises_point_cloud_error(scratch: Path, data: bytes) -> None:
    only(PointCloudError, lambda: load_point_cloud(write(scratch, "cloud.csv", data)))


# ---------------------------------------------------------------------------- calibration pairs


@given(st.one_of(st.text(max_size=400), token_mutated(PAIRS_TEXT, sep=","), mutated(PAIRS_TEXT.encode())))
def test_pairs_csv_reads_or_raises_calibration_error(scratch: Path, data: str | bytes) -> None:
    only(CalibrationError, lambda: read_pairs_csv(str(write(scratch, "pairs.csv", data))))


def test_pairs_csv_that_is_not_utf8_is_a_calibration_error(tmp_path: Path) -> None:
    f = str(write(tmp_path, "pairs.csv", b"\xff\xfe" + PAIRS_TEXT.encode()))  # a UTF-16 BOM
    with pytest.raises(CalibrationError, match="not UTF-8") as err:
        read_pairs_csv(f)
    assert err.value.source == f and str(err.value).startswith(f)


# ---------------------------------------------------------------------------- recordings


@given(st.one_of(st.binary(max_size=400), mutated(RECORDING_TEXT.encode())))
def test_recording_loads_or_raises_input_error(scratch: Path, data: bytes) -> None:
    cols = only(InputError, lambda: load_recording(write(scratch, "r.csv", data)))
    if cols is not None:
        assert len({len(v) for v in cols.values()}) <= 1  # type: ignore[attr-defined]


@pytest.mark.parametrize("cut", [len(HEADER.splitlines()[0]) + 1, len(HEADER) - 5])
def test_a_recording_that_ends_inside_its_header_says_no_cycles(tmp_path: Path, cut: int) -> None:
    # What a SIGKILL right after start can leave: the first line, or part of the second.
    f = write(tmp_path, "r.csv", HEADER[:cut])
    with pytest.raises(InputError, match="no cycles recorded") as err:
        load_recording(f)
    assert err.value.source == str(f) and err.value.line == 2


def test_a_recording_with_its_header_only_has_zero_cycles(tmp_path: Path) -> None:
    cols = load_recording(write(tmp_path, "r.csv", HEADER))
    assert cols.keys() >= {"ipoc", "state"} and all(len(v) == 0 for v in cols.values())


def test_recording_with_a_garbled_number_is_an_input_error(tmp_path: Path) -> None:
    f = write(tmp_path, "r.csv", RECORDING_TEXT.replace("0.1", "0.x", 1))
    with pytest.raises(InputError, match="not a number") as err:
        load_recording(f)
    assert (err.value.source, err.value.line, err.value.value) == (str(f), 3, "0.x")
    assert err.value.field == REC_COLUMNS[6]


def test_recording_with_a_short_complete_line_is_an_input_error(tmp_path: Path) -> None:
    lines = RECORDING_TEXT.splitlines(keepends=True)
    lines[3] = lines[3][:20] + "\n"  # complete (it has its newline) but garbled
    f = write(tmp_path, "r.csv", "".join(lines))
    with pytest.raises(InputError, match=f"expected {len(REC_COLUMNS)} fields, found") as err:
        load_recording(f)
    assert err.value.line == 4


@pytest.mark.parametrize("keep", [1, 20, len(REC_ROW) - 1])
def test_a_recording_cut_off_mid_line_loads_up_to_the_last_complete_line(tmp_path: Path, keep: int) -> None:
    # A SIGKILL mid-write: the torn last line (no newline yet) is dropped, even when the cut
    # falls inside its last field and the field count still matches.
    torn = REC_ROW.replace("1000", "1020", 1)[:keep]
    cols = load_recording(write(tmp_path, "r.csv", RECORDING_TEXT + torn))
    assert cols["ipoc"].tolist() == [1000.0, 1004.0, 1008.0, 1012.0, 1016.0]
