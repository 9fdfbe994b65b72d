"""The governor turns a heading jump of the path through instead of stepping the reference
heading (issue 11): continuous heading, bounded yaw acceleration, back on the path's heading."""

from __future__ import annotations

import math

import pytest

from firmware_py.config import ConfigError, load_config
from firmware_py.control.governor import (
    GovernorSettings,
    GovernorSettingsError,
    HeadingShaper,
    SpeedGovernor,
    reference_at,
)
from firmware_py.model import GroundModel, PlatformParameters
from firmware_py.trajectory import Circle, RampedStart, Square

DT = 0.002


def _governor(**kwargs) -> SpeedGovernor:
    params = PlatformParameters.paper().with_ground(GroundModel(0.45, 0.0, 0.09, 0.0))
    return SpeedGovernor(GovernorSettings(**kwargs), DT, params)


@pytest.mark.parametrize("offset", [math.pi / 2, -math.pi / 2, 0.3])
def test_the_shaper_returns_the_offset_to_zero_within_its_acceleration(offset):
    shaper = HeadingShaper(0.1)
    peak = math.sqrt(0.1 * abs(offset))  # bang-bang: half the angle accelerating
    o, rate, t = offset, 0.0, 0.0
    while o != 0.0 or rate != 0.0:
        o_next, rate_next, accel = shaper.step(o, rate, DT)
        assert abs(accel) <= 0.1 + 1e-9
        assert abs(rate_next) <= peak + 0.1 * DT
        assert abs(o_next) <= abs(offset) + 1e-12
        assert rate_next * offset <= 0.0 or abs(o_next) < 1e-3  # towards zero (overshoot < 1 mrad)
        o, rate, t = o_next, rate_next, t + DT
        assert t < 60.0
    assert t == pytest.approx(2.0 * math.sqrt(abs(offset) / 0.1), rel=0.05)  # ~time-optimal


def test_the_turn_ratio_slows_the_turn():
    shaper = HeadingShaper(0.1)
    o, rate = -1.0, 0.0
    for _ in range(2000):
        o, rate, _ = shaper.step(o, rate, DT, ratio=0.25)
    assert 0.0 < rate <= 0.25 * math.sqrt(2 * 0.1 * 1.0) + 1e-9


def test_a_heading_jump_is_turned_through_and_the_reference_comes_back_to_the_path():
    square = RampedStart(Square(side=10.0, speed=1.0, corner="jump"), 5.0)  # corner at 12.5 s
    governor = _governor()
    path = governor.initial()
    previous = governor.desired(square, path)
    worst_step, turned_through = 0.0, False
    while not (turned_through and path.heading_offset == 0.0 and path.heading_rate == 0.0):
        assert path.s < 20.0  # one corner only
        path = governor.advance(path, 0.0, trajectory=square)
        desired = governor.desired(square, path)
        step = abs(math.remainder(desired.phi - previous.phi, 2 * math.pi))
        worst_step = max(worst_step, step)
        if path.heading_offset != 0.0:
            turned_through = True
            # ω of the reference is the shaped heading's rate (finite difference, rad/s)
            assert step / DT == pytest.approx(abs(desired.omega), abs=0.02)
        previous = desired
    assert turned_through
    assert worst_step < 0.01  # no 90° step: at most ~ω·dt per tick
    assert path.s > 12.5
    on_path = reference_at(square, path.s, path.s_dot, path.s_ddot)
    assert governor.desired(square, path) == on_path


def test_the_heading_offset_holds_the_path_while_the_heading_turns():
    square = Square(side=10.0, speed=1.0, corner="jump")
    governor = _governor()
    path = governor.initial()
    while path.heading_offset == 0.0:
        path = governor.advance(path, 0.0, trajectory=square)
        assert path.s < 10.5
    s_at_jump = path.s
    for _ in range(round(2.0 / DT)):
        path = governor.advance(path, 0.0, trajectory=square)
    assert path.s_dot <= GovernorSettings().min_ratio + 1e-12  # |offset|/tolerance > target
    assert path.s - s_at_jump < 0.1


def test_without_shaping_or_on_a_smooth_path_the_reference_is_the_path():
    square = Square(side=10.0, speed=1.0, corner="jump")
    governor = _governor(corner_yaw_acceleration=0.0)
    assert governor.heading_shaper is None
    path = governor.initial()
    while path.s < 10.01:
        path = governor.advance(path, 0.0, trajectory=square)
    assert governor.desired(square, path).phi == pytest.approx(math.pi / 2)  # jumped
    circle = Circle(radius=10.0, angular_rate=0.1)
    governor = _governor()
    path = governor.initial()
    for _ in range(5000):
        path = governor.advance(path, 0.5, trajectory=circle)
        assert path.heading_offset == 0.0
    assert governor.desired(circle, path) == reference_at(circle, path.s, path.s_dot, path.s_ddot)


def test_bad_corner_yaw_acceleration_is_a_one_line_error_naming_the_key():
    with pytest.raises(GovernorSettingsError, match=r"controller\.governor\.corner_yaw_accel"):
        GovernorSettings(corner_yaw_acceleration=-1.0)
    with pytest.raises(ConfigError, match=r"controller\.governor\.corner_yaw_acceleration"):
        load_config(None, {"controller": {"governor": {"corner_yaw_acceleration": -0.5}}})
