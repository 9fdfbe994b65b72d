"""The controller benchmark: both laws per set and configuration, a verdict only where a target
exists, and the bench name wired into `ssmp bench`."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from firmware_py.control.tracking import ControllerState
from ssmp_tools.benchmarks import bench_controller
from ssmp_tools.benchmarks.runner import BENCHMARKS, IN_ALL


def test_a_short_run_reports_both_laws_for_each_configuration() -> None:
    result = bench_controller.run(sets=("1234", "14"), repeats=3, loops=2)
    rows = result["rows"]
    assert [(r["constraint_set"], r["configuration"]) for r in rows] == [
        ("1234", "paper"),
        ("1234", "shipped"),
        ("1234", "shipped, bound reached"),
        ("14", "paper"),
        ("14", "shipped"),
        ("14", "shipped, bound reached"),
    ]
    for row in rows:
        assert row["general_us"] > 0.0 and row["generated_us"] > 0.0
        assert abs(row["ratio"] - row["general_us"] / row["generated_us"]) < 1e-12
        assert "against_us" not in row
    assert [r["target_us"] for r in rows] == [10.0, 15.0, None, 12.0, 15.0, None]
    table = bench_controller.format_table(result)
    assert table.count("| 1234 |") == 3 and "≤ 10:" in table and "≤ 12:" in table
    assert table.count("≤ 15:") == 2


def test_the_shipped_row_steps_the_shipped_config() -> None:
    """The shipped configuration is the default config's controller: every robust addition on."""
    shipped = bench_controller._controller("14", "shipped", "generated")
    settings = shipped.settings
    assert settings.slip_compensation and settings.clip_feedback
    assert shipped.traction is not None and shipped.ground is not None
    assert shipped.governor is not None


def test_the_bound_reached_row_takes_the_second_solve_in_both_laws() -> None:
    tick = bench_controller._tick()
    for law in bench_controller.LAWS:
        controller = bench_controller._controller("1234", "shipped", law)
        for configuration, limited in (("shipped", False), ("shipped, bound reached", True)):
            state = bench_controller._first_state(controller, tick, configuration, ControllerState)
            assert controller.step(state, *tick)[1].traction_limited is limited, (law, limited)


def test_against_another_tree_adds_its_generated_law_as_a_column(tmp_path: Path) -> None:
    """--against imports a second source tree in the same process (here a copy of this one) and
    leaves this tree's modules in place afterwards."""
    root = Path(__file__).resolve().parent.parent
    tree = tmp_path / "old"
    for package in bench_controller.TREE_PACKAGES:
        shutil.copytree(root / package, tree / package, ignore=shutil.ignore_patterns("*.pyc"))
    before = sys.modules["firmware_py.control.tracking"]
    result = bench_controller.run(sets=("14",), repeats=2, loops=1, against=tree)
    assert sys.modules["firmware_py.control.tracking"] is before
    assert all(row["against_us"] > 0.0 for row in result["rows"])
    assert "--against" in bench_controller.format_table(result)
    [(controller, _)] = bench_controller._tree_controllers(tree, [("14", "paper")])
    code = type(controller).__init__.__code__  # the other tree's code, not this one's
    assert Path(code.co_filename).is_relative_to(tree)
    with pytest.raises(SystemExit, match="no firmware_py"):
        bench_controller.run(sets=("14",), repeats=1, loops=1, against=tmp_path / "missing")


def test_the_benchmark_steps_the_law_it_names() -> None:
    general = bench_controller._controller("14", "paper", "general")
    generated = bench_controller._controller("14", "paper", "generated")
    assert type(general).__name__ == "TrackingController"
    assert type(generated).__name__ == "GeneratedTrackingController"
    assert not generated.settings.slip_compensation and generated.traction is None


def test_controller_is_part_of_bench_all() -> None:
    assert "controller" in BENCHMARKS and "controller" in IN_ALL
