"""The safety benchmark: the health check timed with and without the run's safety state."""

from __future__ import annotations

from ssmp_tools.benchmarks import bench_safety
from ssmp_tools.benchmarks.runner import BENCHMARKS, IN_ALL


def test_a_short_run_reports_the_safety_share_of_the_health_check() -> None:
    result = bench_safety.run(repeats=3, loops=2)
    with_us, without_us = result["health_with_safety_us"], result["health_without_safety_us"]
    assert with_us > 0.0 and without_us > 0.0 and result["torque_ramps_us"] > 0.0
    assert abs(result["safety_in_health_us"] - (with_us - without_us)) < 1e-12
    table = bench_safety.format_table(result)
    assert "safety's share of the health check" in table


def test_safety_is_part_of_bench_all() -> None:
    assert "safety" in BENCHMARKS and "safety" in IN_ALL
