"""The corner look-ahead's incremental window gives the brute-force cap; the governor bench."""

from __future__ import annotations

import math
import random

import pytest

from firmware_py.control.corner_lookahead import CornerLookahead, TurnLimitTable, turn_limit_table
from firmware_py.model import GroundModel, PlatformParameters
from firmware_py.trajectory import Circle, Figure8, RampedStart, Square
from ssmp_tools.benchmarks import bench_governor
from tests.test_bench_revision import _in_a_checkout


def _brute_force(look: CornerLookahead, trajectory, s: float) -> float:
    """min over the horizon's intervals of sqrt(a_j² + 2D·max(0, σ_j − s)) (the module doc)."""
    s = max(0.0, s)
    first = math.floor(s / look.step_s)
    last = math.floor((s + look.horizon_s) / look.step_s)
    cap = 1.0
    for j in range(first, last + 1):
        a = look.interval_ratio(trajectory, j)
        if a < 1.0:
            cap = min(cap, math.sqrt(a * a + 2.0 * look.braking * max(0.0, j * look.step_s - s)))
    return cap


def _table() -> TurnLimitTable:
    params = PlatformParameters.paper().with_ground(GroundModel(0.45, 0.0, 0.09, 0.0))
    return turn_limit_table(params)


@pytest.mark.parametrize(
    "trajectory",
    [
        RampedStart(Square(side=10.0, speed=1.0, corner="jump"), 5.0),
        Square(side=3.0, speed=1.0, corner="round", corner_radius=0.5),
        Circle(radius=1.0, angular_rate=0.5),
        Figure8(),
    ],
)
def test_the_window_cap_equals_the_brute_force_minimum(trajectory):
    rng = random.Random(7)
    look = CornerLookahead(_table(), 2.0, 0.05, 0.4)
    reference = CornerLookahead(_table(), 2.0, 0.05, 0.4)
    s, limited = 0.0, 0
    for _ in range(6000):
        s += rng.choice((0.0, 0.0001, 0.002, 0.02, 0.3 * rng.random()))
        cap = look.ratio_cap(trajectory, s)
        assert cap == _brute_force(reference, trajectory, s)
        limited += cap < 1.0
    assert limited > 100  # the paths do turn faster than the table allows somewhere


def test_the_window_restarts_when_s_goes_back_or_the_path_changes():
    look = CornerLookahead(_table(), 2.0, 0.05, 0.4)
    square = Square(side=10.0, speed=1.0, corner="jump")
    near_corner = look.ratio_cap(square, 9.9)
    assert near_corner < 0.3
    assert look.ratio_cap(square, 2.0) == 1.0  # back on the straight: nothing stale
    circle = Circle(radius=1.0, angular_rate=0.5)
    assert look.ratio_cap(circle, 2.0) == _brute_force(look, circle, 2.0) < 1.0
    assert look.ratio_cap(square, 9.9) == near_corner


def test_the_governor_bench_reports_a_cost_per_tick():
    result = bench_governor.run(("square",), repeats=2, ticks=200)
    (row,) = result["rows"]
    assert row["trajectory"] == "square" and 0.0 < row["tick_us"] < 10_000.0
    assert "| square |" in bench_governor.format_table(result)


@pytest.mark.skipif(not _in_a_checkout(), reason="needs the git checkout")
def test_the_governor_bench_times_the_table_build_against_an_earlier_solver():
    result = bench_governor.setup_cost(against="HEAD", repeats=1)
    assert 0.0 < result["new_s"] < 60.0 and 0.0 < result["old_s"] < 60.0
    assert result["tables_equal"]
    assert "tables equal" in bench_governor.format_setup(result)
