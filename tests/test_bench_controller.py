"""The controller benchmark: both laws per set and configuration, a verdict only where a target
exists, and the bench name wired into `ssmp bench`."""

from __future__ import annotations

from ssmp_tools.benchmarks import bench_controller
from ssmp_tools.benchmarks.runner import BENCHMARKS, IN_ALL


def test_a_short_run_reports_both_laws_for_each_configuration() -> None:
    result = bench_controller.run(sets=("1234", "14"), repeats=3, loops=2)
    rows = result["rows"]
    assert [(r["constraint_set"], r["configuration"]) for r in rows] == [
        ("1234", "paper"),
        ("1234", "default"),
        ("14", "paper"),
        ("14", "default"),
    ]
    for row in rows:
        assert row["general_us"] > 0.0 and row["generated_us"] > 0.0
        assert abs(row["ratio"] - row["general_us"] / row["generated_us"]) < 1e-12
    assert [r["target_us"] for r in rows] == [10.0, None, 12.0, None]
    table = bench_controller.format_table(result)
    assert table.count("| 1234 |") == 2 and "≤ 10:" in table and "≤ 12:" in table


def test_the_benchmark_steps_the_law_it_names() -> None:
    general = bench_controller._controller("14", "paper", "general")
    generated = bench_controller._controller("14", "paper", "generated")
    assert type(general).__name__ == "TrackingController"
    assert type(generated).__name__ == "GeneratedTrackingController"
    assert not generated.settings.slip_compensation and generated.traction is None


def test_controller_is_part_of_bench_all() -> None:
    assert "controller" in BENCHMARKS and "controller" in IN_ALL
