"""Mission paths run under the feasible-speed governor (issue 11): the path-speed ratio is the
pause ramp's times the governor's, a pause still stops in wall time, ṡ never exceeds 1."""

from __future__ import annotations

import itertools
import math

import pytest

from firmware_py.control.governor import GovernorSettings, SpeedGovernor
from firmware_py.mission.runtime import GovernedPath, MissionRuntime
from firmware_py.model import GroundModel, PlatformParameters
from firmware_py.trajectory import Circle, PausablePath, Square
from tests.test_mission_runtime import RATE_HZ, Rig

DT = 1.0 / RATE_HZ


def _governor(**kwargs) -> SpeedGovernor:
    params = PlatformParameters.paper().with_ground(GroundModel(0.45, 0.0, 0.09, 0.0))
    return SpeedGovernor(GovernorSettings(**kwargs), DT, params)


def _run(path: GovernedPath, seconds: float, usage: float, start: float = 0.0) -> float:
    t = start
    for _ in range(round(seconds / DT)):
        t += DT
        path.sample(t)
        path.govern(usage)
        assert 0.0 <= path.path_speed_ratio <= 1.0
    return t


def test_the_governor_slows_a_mission_path_that_the_limits_bite_and_it_recovers():
    circle = Circle(radius=10.0, angular_rate=0.1)
    path = GovernedPath(circle, _governor())
    path.resume(0.0)
    t = _run(path, 4.0, usage=0.0)
    assert path.path_speed_ratio == pytest.approx(1.0)
    s_free = path.path_time_s
    t = _run(path, 2.0, usage=3.0, start=t)  # a limit bites: ṡ_g falls at the deceleration
    assert path.governor_ratio == pytest.approx(0.0 + GovernorSettings().min_ratio, abs=0.01)
    assert path.path_time_s - s_free < 2.0
    sample = path.sample(t)
    base = circle.sample(path.path_time_s)
    assert sample.v == pytest.approx(path.path_speed_ratio * base.v, rel=1e-9)
    assert (sample.x, sample.y) == pytest.approx((base.x, base.y))
    _run(path, 12.0, usage=0.0, start=t)
    assert path.path_speed_ratio == pytest.approx(1.0)


def test_a_pause_stops_a_governed_path_in_the_ramps_wall_time():
    path = GovernedPath(Circle(radius=10.0, angular_rate=0.1), _governor(), ramp_s=2.0)
    path.resume(0.0)
    t = _run(path, 3.0, usage=0.0)
    path.pause(t)
    t = _run(path, 3.0, usage=0.0, start=t)
    assert path.path_speed_ratio == 0.0 and path.paused
    held = path.path_time_s
    _run(path, 1.0, usage=0.0, start=t)
    assert path.path_time_s == held  # stopped on the path, however long the pause


def test_a_governed_square_brakes_before_its_corner_and_turns_the_heading_jump_through():
    square = Square(side=10.0, speed=1.0, corner="jump")
    path = GovernedPath(square, _governor())
    path.resume(0.0)
    t, headings = 0.0, []
    while path.path_time_s < 10.2:
        t = _run(path, 0.1, usage=0.0, start=t)
        headings.append(path.sample(t).phi)
        assert t < 200.0
    assert path.governor_ratio < 0.2  # at the corner: braked by the look-ahead
    steps = [abs(math.remainder(b - a, 2 * math.pi)) for a, b in itertools.pairwise(headings)]
    assert max(steps) < 0.2  # 0.1 s apart: turned through, no 90° jump


def test_the_mission_runtime_governs_a_started_path():
    rig = Rig()
    rig.run(0.2)
    assert rig.ask('{"verb": "load", "trajectory": {"kind": "square"}}')["ok"]
    assert rig.ask('{"verb": "start"}')["ok"]
    runtime: MissionRuntime = rig.runtime
    assert isinstance(runtime.path, GovernedPath)
    assert runtime.path.governor is rig.loop.controller.governor
    rig.run(2.0)
    status = rig.mailbox.status
    assert status is not None and status.path_speed_ratio == pytest.approx(
        runtime.path.path_speed_ratio
    )
    assert 0.3 < status.path_time_s < 2.1  # the resume ramp from rest, then near full speed


def test_without_a_governor_a_mission_path_is_a_plain_pausable_path():
    rig = Rig()
    rig.loop.controller.governor = None
    rig.run(0.2)
    assert rig.ask('{"verb": "load", "trajectory": {"kind": "square"}}')["ok"]
    assert rig.ask('{"verb": "start"}')["ok"]
    assert type(rig.runtime.path) is PausablePath
