"""The machine's wake-up limit: cyclictest's histogram, the Python sleep probe, the fallback."""

from __future__ import annotations

import shutil

import pytest

from ssmp_tools.benchmarks import wakeup

HISTOGRAM = """# /dev/cpu_dma_latency set to 0us
# Histogram
000060 000005
000061 000990
000700 000003
# Total: 000001000
# Min Latencies: 00060
# Avg Latencies: 00063
# Max Latencies: 03913
# Histogram Overflows: 00002
# Histogram Overflow at cycle number:
# Thread 0: 00012 00400
"""


def test_cyclictest_histogram_gives_percentiles_and_the_wakeups_a_period_late() -> None:
    profile = wakeup.parse_cyclictest(HISTOGRAM, 1000.0)
    assert profile.source == "cyclictest" and profile.samples == 1000
    assert profile.p50_us == 61.0
    assert profile.p99_us == 61.0  # 995 of 1000 samples at or below 61 µs
    assert profile.p999_us == pytest.approx(3913.0)  # the overflows, taken at the maximum
    assert profile.max_us == 3913.0
    assert profile.late_by_a_period == 2


def test_output_without_a_histogram_is_refused() -> None:
    with pytest.raises(ValueError, match="no histogram"):
        wakeup.parse_cyclictest("# Total: 0\n", 1000.0)


def test_the_python_probe_sleeps_to_every_deadline_of_the_period() -> None:
    profile = wakeup.python_probe(500.0, 0.2)
    assert profile.source == "python sleep probe" and profile.samples == 100
    assert 0.0 <= profile.p50_us <= profile.p99_us <= profile.p999_us <= profile.max_us
    assert 0 <= profile.late_by_a_period <= profile.samples


def test_without_cyclictest_the_probe_is_used(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert wakeup.cyclictest_profile(1000.0, 0.1) is None
    assert wakeup.machine_profile(1000.0, 0.1).source == "python sleep probe"


@pytest.mark.skipif(shutil.which("cyclictest") is None, reason="cyclictest is not installed")
def test_a_short_cyclictest_run_beside_us_is_collected() -> None:
    profile = wakeup.collect(wakeup.start_beside(1000.0, 0.3), timeout_s=30.0)
    assert profile is not None and profile.source == "cyclictest"
    assert profile.samples == 300
