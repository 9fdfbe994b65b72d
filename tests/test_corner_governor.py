"""The governor's corner look-ahead, its heading term, the direction-keeping traction clip and the
traction bound's recovery rate (issue 11, second round)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from firmware_py.config import ConfigError, load_config
from firmware_py.control.corner_lookahead import (
    CornerLookahead,
    TurnLimitTable,
    turn_limit_table,
)
from firmware_py.control.factitious import DynamicGains
from firmware_py.control.governor import GovernorSettings, GovernorSettingsError, SpeedGovernor
from firmware_py.control.samson import Pose, SamsonGains
from firmware_py.control.tracking import (
    ControllerSettings,
    ControllerState,
    Measurement,
    TrackingController,
)
from firmware_py.control.traction import TractionLimiter, TractionSettings, TractionSettingsError
from firmware_py.model import ConstraintSet, GroundModel, PlatformParameters
from firmware_py.trajectory import Circle, Square

DT = 0.002
GRASS_LIKE = GroundModel(0.45, 0.0, 0.09, 0.0)  # the default config's platform.ground


def _params() -> PlatformParameters:
    return PlatformParameters.paper().with_ground(GRASS_LIKE)


# --- the turn-limit table ------------------------------------------------------------------------
def test_turn_limit_table_interpolates_and_holds_its_ends():
    table = TurnLimitTable((0.0, 1.0, 2.0), (0.1, 0.3, 0.5), (0.2, 0.2, 0.2))
    assert table.max_yaw_rate(0.5, +1.0) == pytest.approx(0.2)
    assert table.max_yaw_rate(-1.5, +1.0) == pytest.approx(0.4)  # |speed|
    assert table.max_yaw_rate(9.0, +1.0) == pytest.approx(0.5)
    assert table.max_yaw_rate(0.5, -1.0) == pytest.approx(0.2)


def test_turn_limit_table_is_the_steady_turn_model_and_none_without_friction():
    table = turn_limit_table(_params())
    assert 0.05 < table.max_yaw_rate(0.0, +1.0) < 1.0
    assert turn_limit_table(_params()) is table  # computed once per platform
    frictionless = PlatformParameters.paper().with_ground(GroundModel.frictionless())
    assert math.isinf(turn_limit_table(frictionless).max_yaw_rate(1.0, +1.0))


# --- the look-ahead cap --------------------------------------------------------------------------
def _lookahead(limit: float = 0.16, braking: float = 0.4) -> CornerLookahead:
    table = TurnLimitTable((0.0,), (limit,), (limit,))
    return CornerLookahead(table, horizon_s=2.0, step_s=0.05, braking=braking)


def test_the_cap_brakes_towards_a_heading_jump_and_is_one_on_the_straight():
    square = Square(side=10.0, speed=1.0, corner="jump")  # first corner at path time 10 s
    look = _lookahead()
    assert look.ratio_cap(square, 2.0) == 1.0  # the corner is beyond the horizon
    at_corner = look.ratio_cap(square, 9.99)
    assert at_corner < 0.01  # a 90° jump within 0.05 s of path time: ω_max/w ≈ 0.005
    one_metre_before = look.ratio_cap(square, 9.0)
    assert one_metre_before == pytest.approx(math.sqrt(at_corner**2 + 2 * 0.4 * 0.95), rel=0.05)
    caps = [look.ratio_cap(square, s) for s in np.arange(7.0, 10.0, 0.01)]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(caps))  # falls monotonically
    assert look.ratio_cap(square, 10.06) == 1.0  # past the corner: the straight again


def test_the_cap_lets_a_feasible_circle_run_at_full_speed_and_slows_an_infeasible_one():
    assert _lookahead(limit=0.16).ratio_cap(Circle(radius=10.0, angular_rate=0.1), 3.0) == 1.0
    tight = _lookahead(limit=0.16).ratio_cap(Circle(radius=1.0, angular_rate=0.5), 3.0)
    assert tight == pytest.approx(0.16 / 0.5, rel=1e-6)


def test_the_governor_arrives_slow_at_the_corner_and_never_exceeds_unit_speed():
    cfg = GovernorSettings()
    governor = SpeedGovernor(cfg, DT, _params())
    square = Square(side=10.0, speed=1.0, corner="jump")
    path = governor.initial()
    ratios = []
    while path.s < 10.0:
        path = governor.advance(path, 0.0, trajectory=square)
        ratios.append(path.s_dot)
        assert len(ratios) < 100_000
    assert max(ratios) <= 1.0
    assert ratios[-1] <= 0.05  # at the corner
    assert ratios[round(5.0 / DT)] == 1.0  # full speed well before it
    without = SpeedGovernor(GovernorSettings(lookahead_s=0.0), DT, _params())
    assert without.lookahead is None
    assert without.advance(without.initial(), 0.0, trajectory=square).s_dot == 1.0


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"lookahead_s": -1.0}, "lookahead_s"),
        ({"lookahead_step_s": 0.0}, "lookahead_step_s"),
        ({"lookahead_s": 0.01, "lookahead_step_s": 0.05}, "lookahead_step_s"),
        ({"heading_tolerance": -0.1}, "heading_tolerance"),
    ],
)
def test_bad_lookahead_settings_name_the_key(kwargs, key):
    with pytest.raises(GovernorSettingsError, match=rf"controller\.governor\.{key}"):
        GovernorSettings(**kwargs)


def test_bad_lookahead_and_recovery_keys_are_config_errors():
    with pytest.raises(ConfigError, match=r"controller\.governor\.lookahead_s"):
        load_config(None, {"controller": {"governor": {"lookahead_s": -2.0}}})
    with pytest.raises(ConfigError, match=r"controller\.traction\.recovery_rate"):
        load_config(None, {"controller": {"traction": {"recovery_rate": 0.0}}})


# --- the controller: heading term and direction-keeping clip ----------------------------------
def _controller(**kwargs) -> TrackingController:
    settings = ControllerSettings(
        ConstraintSet.parse("1234"),
        SamsonGains(),
        DynamicGains(),
        traction=TractionSettings(),
        governor=GovernorSettings(**kwargs),
    )
    return TrackingController(_params(), settings)


def _nu(vx: float, omega: float, w1: float, w4: float) -> np.ndarray:
    return np.array([vx, 0.0, omega, w1, 0.0, 0.0, w4])


def test_the_limit_usage_counts_the_heading_error():
    square = Square(side=10.0, speed=1.0, corner="jump")
    desired = square.sample(10.0)  # just after the corner: heading π/2
    grip = _nu(0.1, 0.0, 0.1 / 0.254, 0.1 / 0.254)
    measurement = Measurement(Pose(desired.x, desired.y, 0.0), grip)
    _, out = _controller().step(ControllerState(), measurement, desired)
    assert out.limit_usage == pytest.approx((math.pi / 2) / 0.5, rel=1e-9)
    _, off = _controller(heading_tolerance=0.0).step(ControllerState(), measurement, desired)
    assert off.limit_usage < 1.0


def test_a_traction_bound_scales_both_driven_torques_by_one_factor_at_standstill():
    """Clipping one wheel alone would turn the asked yaw moment into a forward push."""
    square = Square(side=10.0, speed=1.0, corner="jump")
    desired = square.sample(10.0)
    standing = Measurement(Pose(desired.x, desired.y, 0.0), _nu(0.0, 0.0, 0.0, 0.0))
    ctl = _controller()
    _, free = ctl.step(ControllerState(), standing, desired)
    asked = free.dynamic.torque_unclipped
    assert abs(asked[0]) > 1.0 and abs(asked[1]) > 1.0
    assert np.sign(asked[0]) != np.sign(asked[1])  # a turn: the wheels push opposite ways
    weak = 0.25 * float(np.abs(asked).min())
    state = ControllerState(traction_caps=np.array([weak, 40.0]))
    _, out = ctl.step(state, standing, desired)
    assert out.traction_limited
    scale = out.torque / out.dynamic.torque_unclipped
    assert scale[0] == pytest.approx(scale[1], rel=1e-9)
    assert abs(out.torque[0]) == pytest.approx(weak, rel=1e-9)
    assert out.factitious == pytest.approx(np.zeros_like(out.factitious), abs=1e-9)


def test_at_cruising_speed_each_driven_wheel_is_bounded_nearly_on_its_own():
    desired = Circle(radius=10.0, angular_rate=0.1).sample(0.0)
    rate = 3.0 / 0.254  # gripping at 3 m/s
    moving = Measurement(Pose(desired.x, desired.y, desired.phi + 0.3), _nu(3.0, 0.0, rate, rate))
    ctl = _controller()
    _, free = ctl.step(ControllerState(), moving, desired)
    asked = free.dynamic.torque_unclipped
    weak = 0.25 * float(abs(asked[0]))
    _, out = ctl.step(ControllerState(traction_caps=np.array([weak, 40.0])), moving, desired)
    assert abs(out.torque[0]) == pytest.approx(weak, rel=1e-6)
    weight = 0.3**2 / (3.0**2 + 0.3**2)  # the direction-keeping share at 3 m/s
    kept = abs(asked[1]) * weak / abs(asked[0])
    expected = weight * kept + (1.0 - weight) * min(abs(asked[1]), 40.0)
    assert abs(out.torque[1]) == pytest.approx(expected, rel=1e-6)
    assert abs(out.torque[1]) > 0.9 * min(abs(asked[1]), 40.0)


# --- traction recovery ---------------------------------------------------------------------------
def test_the_traction_bound_climbs_back_at_the_recovery_rate_while_gripping():
    p = PlatformParameters.paper()
    cfg = TractionSettings(recovery_rate=200.0, headroom=2.0)
    limiter = TractionLimiter(p, cfg, DT)
    grip = _nu(1.0, 0.0, 1.0 / 0.254, 1.0 / 0.254)
    caps = np.zeros(2)
    applied = np.full(2, 30.0)
    check = limiter.bound(caps, grip)
    after = limiter.next_caps(caps, check, applied)
    margin_term = DT * cfg.integral_gain * check.margin
    assert after == pytest.approx(margin_term + DT * 200.0)  # 0.416 N·m, not 0.016
    for _ in range(round(0.25 / DT)):
        check = limiter.bound(caps, grip)
        caps = limiter.next_caps(caps, check, np.minimum(applied, check.bound))
    assert caps == pytest.approx([32.0, 32.0])  # at the headroom over what is applied
    spin = _nu(1.0, 0.0, 3.0 / 0.254, 1.0 / 0.254)
    check = limiter.bound(caps, spin)
    slipping = limiter.next_caps(caps, check, applied)
    assert slipping[0] < caps[0]  # no recovery while the wheel slips


def test_bad_recovery_rate_names_the_key():
    with pytest.raises(TractionSettingsError, match=r"controller\.traction\.recovery_rate"):
        TractionSettings(recovery_rate=-1.0)


# --- the path-speed ratio in telemetry and in the console summary -------------------------------
def test_the_path_speed_ratio_reaches_telemetry_and_the_console_summary(tmp_path, capsys):
    from firmware_py.runtime.telemetry import read_telemetry
    from ssmp_tools.cli import main

    telemetry, report = tmp_path / "run.csv", tmp_path / "report.json"
    args = ["sim", "--plant", "physical", "--trajectory", "square", "--duration", "14"]
    assert main([*args, "--telemetry", str(telemetry), "--report", str(report)]) == 0
    ratio = read_telemetry(telemetry).column("path_speed_ratio")
    assert ratio[0] == 1.0
    assert np.all((ratio >= 0.0) & (ratio <= 1.0))
    assert ratio.min() < 0.2  # braking for the first corner (at 10 m + the start ramp)
    summary = capsys.readouterr().out
    assert "path-speed ratio, minimum" in summary
    assert "RMS contour error" in summary


def test_a_non_finite_path_sample_does_not_break_the_lookahead():
    class Broken:
        duration_s = None

        def sample(self, t: float):
            good = Square().sample(t)
            return good if t < 1.0 else type(good)(t, *([math.nan] * 7))

    assert _lookahead().ratio_cap(Broken(), 0.5) == 1.0
