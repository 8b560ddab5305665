"""A failed test's report names the host's CPU steal (tests/conftest.py, rtctl/testing/host.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from rtctl.testing.host import CpuTimes, steal_share

pytest_plugins = ["pytester"]
SUITE_CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"


def test_a_failed_test_reports_the_steal_and_a_passed_one_does_not(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(SUITE_CONFTEST.read_text())
    pytester.makepyfile(
        test_inner="def test_fails():\n    assert 1 == 2\n\ndef test_passes():\n    assert True\n"
    )
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-rA")
    result.assert_outcomes(failed=1, passed=1)
    out = result.stdout.str()
    assert out.count("CPU steal while the test ran:") == 1
    result.stdout.re_match_lines([r".*CPU steal while the test ran: \d+ % of the machine's time.*"])


def test_a_malformed_proc_stat_is_refused_with_what_it_read() -> None:
    with pytest.raises(ValueError, match="not the cpu total"):
        CpuTimes.parse("intr 1 2 3\n")


def test_no_time_passed_gives_no_share() -> None:
    assert steal_share(CpuTimes(1000, 40, 800), CpuTimes(1000, 40, 800)) is None
    assert steal_share(None, CpuTimes(1000, 40, 800)) is None


def test_the_machine_now_reads_a_total_that_only_grows() -> None:
    a = CpuTimes.now()
    b = CpuTimes.now()
    assert a is not None and b is not None  # Linux: the suite runs there
    assert b.total >= a.total and 0 <= b.steal <= b.total


def test_the_benchmarks_report_busy_and_stolen_shares_from_the_same_readings() -> None:
    from rtctl.bench.cycle import machine_cpu

    # 200 ticks pass: 100 idle, 50 of the busy 100 stolen
    before = CpuTimes.parse("cpu  100 0 50 800 10 0 0 40 0 0\n")
    after = CpuTimes.parse("cpu  130 0 70 880 30 0 0 90 0 0\n")
    assert machine_cpu(before, after) == {"machine_cpu_busy": 0.5, "machine_cpu_steal": 0.25}
    assert machine_cpu(None, after) == {"machine_cpu_busy": None, "machine_cpu_steal": None}
