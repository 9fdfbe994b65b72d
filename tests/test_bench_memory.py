"""The memory benchmark: RSS marks of a short lockstep run and the growth per tick."""

from __future__ import annotations

from ssmp_tools.benchmarks import bench_memory
from ssmp_tools.benchmarks.runner import BENCHMARKS, IN_ALL


def test_a_short_run_reports_its_marks_and_growth_per_tick() -> None:
    result = bench_memory.run(1.0, plant="ideal")
    assert result["ticks"] == 500
    assert 0.0 < result["first_mark_s"] < 1.0
    assert result["rss_start_mb"] > 1.0  # a Python process with numpy: megabytes, not bytes
    expected = (result["rss_end_mb"] - result["rss_first_mark_mb"]) * 1e3
    ticks_between = result["ticks"] * (1.0 - result["first_mark_s"] / result["simulated_s"])
    assert abs(result["growth_kb_per_tick"] - expected / ticks_between) < 1e-9
    assert result["meets_target"] == (result["growth_kb_per_tick"] <= 0.2)
    table = bench_memory.format_table(result)
    assert "growth per tick" in table and "ideal plant, 1 s at 500 Hz" in table


def test_memory_is_a_bench_name_but_not_part_of_all() -> None:
    assert "memory" in BENCHMARKS and "memory" not in IN_ALL
    assert set(IN_ALL) == set(BENCHMARKS) - {"memory"}


def test_every_benchmark_runner_takes_the_config_and_the_duration() -> None:
    """`ssmp bench NAME --duration S` calls each runner as runner(cfg, duration_s): a runner
    with another signature fails only when a person runs it (mission did, after a merge)."""
    import inspect

    for name, (_, runner) in BENCHMARKS.items():
        parameters = list(inspect.signature(runner).parameters)
        assert len(parameters) == 2, (name, parameters)
