"""The glue benchmark: the per-tick stages outside frames, law and plant, each timed."""

from __future__ import annotations

from ssmp_tools.benchmarks import bench_glue
from ssmp_tools.benchmarks.runner import BENCHMARKS, IN_ALL


def test_a_short_run_times_every_stage() -> None:
    result = bench_glue.run(repeats=3, loops=2)
    figures = [result[f"{name}_us"] for name in bench_glue.STAGES]
    assert all(value > 0.0 for value in figures)
    assert abs(result["sum_us"] - sum(figures)) < 1e-9
    table = bench_glue.format_table(result)
    assert "supervisor update" in table and "truth log: one row" in table


def test_the_stage_calls_do_what_the_tick_does() -> None:
    calls = bench_glue.stage_calls()
    assert set(calls) == set(bench_glue.STAGES)
    assert calls["supervisor"]().name == "RUNNING"  # the common tick: inputs fresh
    assert all(calls["encoder_readings"]()[1])  # every wheel valid
    assert calls["trajectory"]().v > 0.0


def test_glue_is_part_of_bench_all() -> None:
    assert "glue" in BENCHMARKS and "glue" in IN_ALL
