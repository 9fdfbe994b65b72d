"""The glue benchmark: the per-tick stages outside frames, law and plant, each timed."""

from __future__ import annotations

from ssmp_tools.benchmarks import bench_glue
from ssmp_tools.benchmarks.runner import BENCHMARKS, IN_ALL


def test_a_short_run_times_every_stage() -> None:
    result = bench_glue.run(repeats=3, loops=2)
    figures = [result[f"{name}_us"] for name in bench_glue.STAGES]
    assert all(value > 0.0 for value in figures)
    summed = [result[f"{name}_us"] for name in bench_glue.SUMMED]
    assert abs(result["sum_us"] - sum(summed)) < 1e-9 and "loop_tick" not in bench_glue.SUMMED
    table = bench_glue.format_table(result)
    assert "supervisor update" in table and "truth log: one row" in table
    assert "loop tick" in table


def test_the_stage_calls_do_what_the_tick_does() -> None:
    calls = bench_glue.stage_calls()
    assert set(calls) == set(bench_glue.STAGES)
    assert calls["supervisor"]().name == "RUNNING"  # the common tick: inputs fresh
    assert all(calls["encoder_readings"]()[1])  # every wheel valid
    assert calls["trajectory"]().v > 0.0
    first, second = calls["loop_tick"](), calls["loop_tick"]()
    assert first.state.name == "RUNNING" and second.time > first.time
    assert second.desired.t > first.desired.t  # the governor moves along the path


def test_glue_is_part_of_bench_all() -> None:
    assert "glue" in BENCHMARKS and "glue" in IN_ALL
