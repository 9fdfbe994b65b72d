"""PausablePath: pause = a controlled stop on the path, resume = back to the path's speed."""

from __future__ import annotations

import itertools
import math

import pytest

from firmware_py.trajectory import Circle, PausablePath, TrajectoryError, WaypointTrajectory

DT = 0.002


def test_runs_the_base_path_at_full_speed_when_running() -> None:
    circle = Circle(radius=10.0, angular_rate=0.1)
    path = PausablePath(circle, ramp_s=2.0, running=True)
    for k in range(1, 1001):
        sample = path.sample(k * DT)
    assert sample == circle.sample(2.0)
    assert path.path_speed_ratio == 1.0 and path.progress is None


def test_pause_stops_on_the_path_and_resume_returns_to_speed() -> None:
    circle = Circle(radius=10.0, angular_rate=0.1)
    path = PausablePath(circle, ramp_s=2.0, running=True)
    path.sample(10.0)
    path.pause(10.0)
    samples = [path.sample(10.0 + k * DT) for k in range(1, 2501)]
    assert path.path_speed_ratio == 0.0 and samples[-1].v == 0.0
    for sample in samples:  # every reference point lies on the circle: the stop is on the path
        assert math.hypot(sample.x, sample.y) == pytest.approx(10.0)
    speeds = [s.v for s in samples]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(speeds))
    accels = [s.v_dot for s in samples]
    assert max(abs(a) for a in accels) <= 1.0 / 2.0 * circle.sample(0.0).v + 1e-9
    held = path.path_time_s
    path.sample(20.0)
    assert path.path_time_s == held  # stays put while paused
    path.resume(20.0)
    path.sample(25.0)
    assert path.path_speed_ratio == 1.0 and path.path_time_s > held


def test_starts_paused_and_clamps_at_the_end_of_a_finite_path() -> None:
    line = WaypointTrajectory(times=(0.0, 1.0, 2.0), xs=(0.0, 1.0, 2.0), ys=(0.0, 0.0, 0.0))
    path = PausablePath(line, ramp_s=1.0)
    assert path.sample(1.0).v == 0.0 and path.path_time_s == 0.0
    path.resume(1.0)
    path.sample(100.0)
    assert path.progress == 1.0


def test_time_must_not_go_back() -> None:
    path = PausablePath(Circle(), running=True)
    path.sample(1.0)
    with pytest.raises(TrajectoryError, match="before the last sample"):
        path.sample(0.0)
