"""The recorder: every cycle on disk, off the loop; a failing disk is reported."""

from __future__ import annotations

from pathlib import Path

from rtctl.recording import RECORD_FIELDS, CycleRow, load_recording
from rtctl.runtime.recorder import Recorder
from rtctl.summary import summarize


def record(i: int, state: str = "running", phase: str = "cut") -> CycleRow:
    vals: list[object] = [1000 + 4 * i, 10_000 * i, 0, state, phase, 0]
    vals += [float(i)] * 6 + [float(i)] * 6 + [0.01, 0.0, 0.0, 0.0, 0.0, 0.0] + [0.0] * 6 + [0, 100, i, 0]
    vals += ["prepared", "closed"]
    assert len(vals) == len(RECORD_FIELDS)
    return CycleRow(*vals)  # type: ignore[arg-type]


async def test_every_cycle_is_written_with_its_reply_time(tmp_path: Path) -> None:
    async with Recorder(tmp_path, flush_interval_s=0.01) as rec:
        for i in range(2000):
            rec.append(record(i))
            rec.stamp_tx(1000 + 4 * i, 10_000 * i, 10_000 * i + 50_000)
    cols = load_recording(rec.file)
    assert len(cols["ipoc"]) == 2000 == rec.written
    assert (cols["t_tx_ns"] - cols["t_rx_ns"] == 50_000).all()
    s = summarize(cols)
    assert s["cycles"] == 2000
    assert abs(s["error_cut_mm"]["rms"] - 0.01) < 1e-9  # type: ignore[index]


async def test_an_unstamped_last_cycle_is_kept(tmp_path: Path) -> None:
    async with Recorder(tmp_path, flush_interval_s=0.01) as rec:
        rec.append(record(0))
    assert len(load_recording(rec.file)["ipoc"]) == 1


async def test_torn_last_line_is_ignored_by_the_reader(tmp_path: Path) -> None:
    async with Recorder(tmp_path, flush_interval_s=0.01) as rec:
        for i in range(10):
            rec.append(record(i))
            rec.stamp_tx(1000 + 4 * i, 0, 1)
    with open(rec.file, "a") as f:
        f.write("1040,400000,0,runn")  # what a SIGKILL mid-write leaves
    assert len(load_recording(rec.file)["ipoc"]) == 10


async def test_disk_full_is_reported_not_swallowed(tmp_path: Path) -> None:
    rec = Recorder(Path("/dev"), flush_interval_s=0.01, name="full")  # /dev/full: ENOSPC on write
    async with rec:
        for i in range(100):
            rec.append(record(i))
            rec.stamp_tx(1000 + 4 * i, 0, 1)
    assert rec.error is not None and "No space left" in rec.error


async def test_after_a_write_error_rows_are_dropped_and_counted_not_queued() -> None:
    """A full disk holds the robot; the daemon may hold for hours, so it must not grow meanwhile."""
    import asyncio

    async with Recorder("/dev", flush_interval_s=0.01, name="full") as rec:  # /dev/full: ENOSPC
        rec.append(record(0))
        rec.stamp_tx(1000, 0, 1)
        for _ in range(200):  # the writer thread's first flush fails within a few 10 ms
            if rec.error is not None:
                break
            await asyncio.sleep(0.01)
        assert rec.error is not None and "No space left" in rec.error
        dropped0 = rec.dropped  # the header may fail first, and row 0 with it
        for i in range(1, 1001):
            rec.append(record(i))
            rec.stamp_tx(1000 + 4 * i, 0, 1)
        assert rec.dropped - dropped0 == 1000
        assert len(rec._queue) == 0
