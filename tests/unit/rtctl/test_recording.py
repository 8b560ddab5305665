"""The recording's one schema (rtctl.recording): what the recorder writes, every reader reads,
the benchmarks' streaming readers included; another format is refused by name."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from rtctl.bench.cycle import _recording_window
from rtctl.bench.soak import scan_recording
from rtctl.errors import InputError
from rtctl.recording import FORMAT_LINE, HEADER, RECORD_FIELDS, CycleRow, load_recording
from rtctl.runtime.recorder import Recorder


def row(i: int) -> CycleRow:
    vals: list[object] = [1000 + 4 * i, 10_000 * i, 0, "running", "cut", 0]
    vals += [float(i)] * 6 + [math.nan] * 6 + [0.0] * 12 + [0, 100, i, -1, "prepared", "open"]
    return CycleRow(*vals)  # type: ignore[arg-type]


def test_the_header_is_the_columns_users_read_in_their_order() -> None:
    xyzabc = ("x", "y", "z", "a", "b", "c")
    names = ["ipoc", "t_rx_ns", "t_tx_ns", "state", "phase", "robot_delay"]
    names += [f"{kind}_{ax}" for kind in ("sp", "m", "e", "corr") for ax in xyzabc]
    names += ["tracker_status", "tracker_age_us", "tracker_seq", "est_rejected", "reply", "loop"]
    assert "# rtctl recording v1\n" + ",".join(names) + "\n" == HEADER
    r = row(7)
    assert (r.ipoc, r.state, r.sp_x, r.corr_c, r.reply) == (1028, "running", 7.0, 0.0, "prepared")


async def recorded(tmp_path: Path, n: int) -> Path:
    async with Recorder(tmp_path, flush_interval_s=0.01) as rec:
        for i in range(n):
            rec.append(row(i))
            rec.stamp_tx(1000 + 4 * i, 10_000 * i, 10_000 * i + 40_000)
    return rec.file


async def test_every_reader_reads_what_the_recorder_wrote(tmp_path: Path) -> None:
    f = await recorded(tmp_path, 50)
    cols = load_recording(f)
    assert tuple(cols) == RECORD_FIELDS
    assert cols["sp_x"][7] == 7.0 and math.isnan(cols["m_x"][7]) and cols["phase"][7] == "cut"
    assert cols["reply"][7] == "prepared"
    assert scan_recording(f) == {"rows": 50, "torn": 0, "ipoc_holes": 0, "rsi_restarts_seen": 0}
    window = _recording_window(f, 0, 10**12)
    assert window["states"] == {"running/cut": 50} and window["processing_us"]["p50"] == 40.0


@pytest.mark.parametrize(
    ("first_lines", "says"),
    [
        ("# rtctl recording v0\nipoc,state\n", "recording format '# rtctl recording v0', this rtctl reads"),
        ("ipoc,t_rx_ns\n1,2\n", "not an rtctl recording"),
        (FORMAT_LINE + "\nipoc,t_rx_ns,state\n", "column(s) t_tx_ns, phase missing"),
    ],
)
def test_another_format_is_refused_by_every_reader_naming_the_file(
    tmp_path: Path, first_lines: str, says: str
) -> None:
    f = tmp_path / "old.csv"
    f.write_text(first_lines + "1,2,3\n")
    for read in (load_recording, scan_recording, lambda p: _recording_window(p, 0, 1)):
        with pytest.raises(InputError, match=rf"old\.csv:\d: {re.escape(says)}"):
            read(f)


def test_a_recording_from_before_the_reply_column_still_reads(tmp_path: Path) -> None:
    old_fields = [n for n in RECORD_FIELDS if n != "reply"]
    f = tmp_path / "before.csv"
    line = ",".join(str(v) for v in row(3)[:-1])
    f.write_text(FORMAT_LINE + "\n" + ",".join(old_fields) + "\n" + line + "\n")
    cols = load_recording(f)
    assert "reply" not in cols and cols["ipoc"][0] == 1012 and cols["state"][0] == "running"
    assert scan_recording(f)["rows"] == 1
