"""Issue 11's additions around the factitious-force law, each on its own: governor, traction
limiter, ground estimation, clipping feedback, smooth sideslip, steady-turn feasibility, metrics."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.config import ConfigError, load_config
from firmware_py.control.factitious import DynamicGains, FactitiousForceController
from firmware_py.control.governor import (
    GovernorSettings,
    GovernorSettingsError,
    PathState,
    SpeedGovernor,
    reference_at,
)
from firmware_py.control.ground_estimation import (
    GroundEstimationSettings,
    GroundEstimationSettingsError,
    GroundEstimator,
)
from firmware_py.control.samson import Pose, SamsonGains
from firmware_py.control.tracking import (
    ControllerSettings,
    ControllerState,
    Measurement,
    TrackingController,
)
from firmware_py.control.traction import TractionLimiter, TractionSettings, driven_wheel_slip
from firmware_py.model import ConstraintSet, PlatformParameters, ReducedModel
from firmware_py.model.steady_turn import SteadyTurnModel, ground_from_surface, turn_limits
from firmware_py.trajectory import Circle
from ssmp_tools.metrics import (
    contour_errors,
    path_geometry,
    path_speed_ratio,
    wheel_slip_ratio,
)

DT = 0.002


# --- governor ------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.0, 5.0) | st.just(math.nan), min_size=1, max_size=400),
    st.floats(0.0, 2.0),
)
def test_governor_never_runs_the_reference_past_unit_speed(usages, cap):
    governor = SpeedGovernor(GovernorSettings(min_ratio=0.0, acceleration=50.0), DT)
    path = governor.initial()
    for usage in usages:
        nxt = governor.advance(path, usage, ratio_cap=cap)
        assert 0.0 <= nxt.s_dot <= 1.0
        assert nxt.s - path.s <= DT + 1e-15
        assert nxt.s >= path.s
        path = nxt


def test_governor_slows_while_limited_and_returns_to_one():
    cfg = GovernorSettings(deceleration=0.5, acceleration=0.1, min_ratio=0.2, gain=2.0)
    governor = SpeedGovernor(cfg, DT)
    path = governor.initial()
    for _ in range(round(1.0 / DT)):  # 1 s over the limit: ṡ falls at the full 0.5/s
        path = governor.advance(path, 1.5)
    assert path.s_dot == pytest.approx(0.5, abs=1e-9)
    for _ in range(round(10.0 / DT)):  # 10 s with room: back at 1 (0.1/s, needs 5 s)
        path = governor.advance(path, 0.2)
    assert path.s_dot == 1.0
    at_target = governor.advance(PathState(0.0, 0.6), cfg.target_usage)
    assert at_target.s_dot == pytest.approx(0.6)  # ρ = ρ*: ṡ holds
    near = governor.advance(PathState(0.0, 0.6), cfg.target_usage + 0.01)
    assert near.s_dot == pytest.approx(0.6 - 2.0 * 0.01 * DT)  # proportional, no jump
    steps = [governor.advance(PathState(0.0, 0.6), u).s_dot - 0.6 for u in (3.0, 0.0)]
    assert steps == pytest.approx([-0.5 * DT, 0.1 * DT])  # bounded s̈


def test_reference_at_applies_the_chain_rule():
    circle = Circle(radius=10.0, angular_rate=0.1)
    p = circle.sample(7.0)
    d = reference_at(circle, 7.0, 0.5, 0.2)
    assert (d.x, d.y, d.phi) == (p.x, p.y, p.phi)
    assert d.v == pytest.approx(0.5 * p.v)
    assert d.omega == pytest.approx(0.5 * p.omega)
    assert d.v_dot == pytest.approx(0.2 * p.v + 0.25 * p.v_dot)
    assert d.omega_dot == pytest.approx(0.2 * p.omega + 0.25 * p.omega_dot)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"deceleration": -1.0}, "controller.governor.deceleration"),
        ({"acceleration": 0.0}, "controller.governor.acceleration"),
        ({"min_ratio": 1.5}, "controller.governor.min_ratio"),
        ({"target_usage": 0.0}, "controller.governor.target_usage"),
        ({"gain": -2.0}, "controller.governor.gain"),
    ],
)
def test_bad_governor_settings_name_the_key(kwargs, key):
    with pytest.raises(GovernorSettingsError, match=key.replace(".", r"\.")):
        GovernorSettings(**kwargs)


# --- traction limiter ----------------------------------------------------------------------------
def _nu(vx: float, omega: float, w1: float, w4: float) -> np.ndarray:
    return np.array([vx, 0.0, omega, w1, 0.0, 0.0, w4])


def test_driven_wheel_slip_is_rim_speed_against_contact_speed():
    p = PlatformParameters.paper()
    slip, contact = driven_wheel_slip(p, _nu(1.0, 0.5, 5.0, 4.0))
    assert contact == pytest.approx([1.0 - 0.5 * 0.3, 1.0 + 0.5 * 0.3])
    assert slip == pytest.approx([0.254 * 5.0 - 0.85, 0.254 * 4.0 - 1.15])


def test_traction_bound_cuts_a_spinning_wheel_and_recovers_when_it_grips():
    p = PlatformParameters.paper()
    limiter = TractionLimiter(p, TractionSettings(), DT)
    caps = limiter.initial()
    grip = _nu(1.0, 0.0, 1.0 / 0.254, 1.0 / 0.254)
    spin = _nu(1.0, 0.0, 3.0 / 0.254, 1.0 / 0.254)  # wheel 1: rim 3 m/s on ground at 1 m/s
    check = limiter.bound(caps, grip)
    assert check.bound == pytest.approx([40.0, 40.0])
    assert check.usage == pytest.approx(0.0, abs=1e-12)
    applied = np.array([20.0, 20.0])
    for _ in range(50):
        check = limiter.bound(caps, spin)
        assert check.usage == pytest.approx(2.0 / 0.2)
        applied = np.minimum(applied, check.bound)
        caps = limiter.next_caps(caps, check, applied)
    assert check.bound[0] < 1.0  # the spinning wheel lost its torque within 0.1 s
    assert check.bound[1] == pytest.approx(
        20.0 + TractionSettings().headroom
    )  # the gripping one: applied + headroom
    near = _nu(1.0, 0.0, 1.15 / 0.254, 1.0 / 0.254)  # slip 0.15 of 0.2 allowed: integrating
    check = limiter.bound(caps, near)
    caps = limiter.next_caps(caps, check, np.minimum(applied, check.bound))
    assert caps[0] <= applied[0] + TractionSettings().headroom
    for _ in range(round(1.0 / DT)):
        check = limiter.bound(caps, grip)
        caps = limiter.next_caps(caps, check, np.minimum(np.full(2, 40.0), check.bound))
    assert limiter.bound(caps, grip).bound == pytest.approx([40.0, 40.0])


def test_traction_settings_name_the_key():
    with pytest.raises(ValueError, match=r"controller\.traction\.slip_ratio_limit"):
        TractionSettings(slip_ratio_limit=-0.1)


# --- ground estimation ---------------------------------------------------------------------------
def test_ground_estimate_is_projected_and_frozen_without_excitation():
    est = GroundEstimator(GroundEstimationSettings(lateral_gain=1e3), rolling=0.0, dt=DT)
    theta = est.initial()
    y = np.ones((3, 2))
    assert est.update(theta, y, np.full(3, 10.0), excited=False) is theta
    low = est.update(theta, y, np.full(3, 10.0), excited=True)
    high = est.update(theta, y, np.full(3, -10.0), excited=True)
    assert low[0] == 0.2 and high[0] == 5.0  # the bounds
    assert low[1] == 0.0 and 0.0 < high[1] <= 0.2
    assert not est.excited(0.1, limited=False)
    assert not est.excited(1.0, limited=True)
    assert est.excited(1.0, limited=False)


def test_ground_estimate_learns_a_rolling_load_the_model_lacks():
    """The reduced model with c_rr = 0.06 is the plant; the controller starts from c_rr = 0."""
    p = PlatformParameters.paper()
    plant = ReducedModel(
        p.with_ground(ground_from_surface(0.45, 5.0, 0.06)), ConstraintSet.parse("1234")
    )
    settings_ = ControllerSettings(
        ConstraintSet.parse("1234"),
        SamsonGains(),
        DynamicGains(),
        ground_estimation=GroundEstimationSettings(rolling_gain=0.05),
    )
    ctl = TrackingController(p.with_ground(ground_from_surface(0.45, 5.0, 0.0)), settings_)
    circle = Circle(radius=10.0, angular_rate=0.1)
    eta = np.array([1.0 / 0.254, 0.1 / 0.254, 0.0])
    state = ControllerState()
    pose = circle.sample(0.0)
    pose_xyphi = [pose.x, pose.y, pose.phi]
    for k in range(round(40.0 / DT)):
        d = circle.sample(k * DT)
        nu = plant.body_velocity(eta)
        state, out = ctl.step(state, Measurement(Pose(*pose_xyphi), nu), d)
        eta = eta + DT * plant.acceleration(eta, out.torque)
        c, s = math.cos(pose_xyphi[2]), math.sin(pose_xyphi[2])
        pose_xyphi[0] += DT * (c * nu[0] - s * nu[1])
        pose_xyphi[1] += DT * (s * nu[0] + c * nu[1])
        pose_xyphi[2] += DT * nu[2]
    assert state.ground_estimate[1] == pytest.approx(0.06, abs=0.015)


def test_bad_ground_estimation_bounds_name_the_key():
    with pytest.raises(GroundEstimationSettingsError, match="lateral_scale_bounds"):
        GroundEstimationSettings(lateral_scale_bounds=(2.0, 1.0))


# --- clipping feedback ---------------------------------------------------------------------------
def test_clipping_feedback_changes_nothing_unclipped_and_follows_the_clipped_torque():
    p = PlatformParameters.paper()
    model = ReducedModel(p, ConstraintSet.parse("124"))
    plain = FactitiousForceController(model, DynamicGains(), DT)
    fed = FactitiousForceController(model, DynamicGains(), DT, clip_feedback=True)
    eta, extra = np.array([2.0, 0.3, 0.1, 0.05]), np.array([0.1, 0.05])
    args = (eta, (2.1, 0.3), (0.2, 0.1), extra)
    a, next_a = plain.step(*args)
    _, next_b = fed.step(*args)
    assert not a.saturated and next_b == pytest.approx(next_a, rel=1e-12)
    c, _ = fed.step(*args, torque_bound=np.array([0.5, 0.5]))
    assert c.saturated and np.abs(c.torque).max() <= 0.5
    assert np.abs(c.factitious).max() < 1e-9  # u_v untouched
    expected = np.linalg.solve(
        model.q_star,
        model.b_star @ c.torque
        - (model.coriolis(eta) @ c.eta_ref + model.resistance(eta) - fed.kd * c.eta_error),
    )
    assert c.eta_ref_dot[2:] == pytest.approx(expected[2:], rel=1e-9, abs=1e-12)


# --- sideslip ------------------------------------------------------------------------------------
def test_sideslip_is_continuous_through_the_old_switch_speed():
    betas = [TrackingController._sideslip(0.02, vx) for vx in np.linspace(0.0, 0.1, 201)]
    assert betas[0] == 0.0
    assert max(abs(b - a) for a, b in itertools.pairwise(betas)) < 0.01


# --- steady-turn feasibility ---------------------------------------------------------------------
def test_turn_limits_order_the_surfaces_and_a_held_turn_balances():
    p = PlatformParameters.paper()
    ice = p.with_ground(ground_from_surface(0.1, 5.0, 0.01))
    grass = p.with_ground(ground_from_surface(0.45, 5.0, 0.06))
    (lim_ice,), (lim_grass,) = turn_limits(ice, (1.0,)), turn_limits(grass, (1.0,))
    assert 0.0 < lim_ice.max_yaw_rate_right < lim_grass.max_yaw_rate_right
    assert lim_grass.min_radius_right == pytest.approx(1.0 / lim_grass.max_yaw_rate_right)
    model = SteadyTurnModel(grass)
    turn = model.turn(1.0, 0.5 * lim_grass.max_yaw_rate_right)
    assert turn.holdable
    r = p.wheel_radius
    eta = np.array([1.0 / r, turn.yaw_rate / r, -turn.lateral_velocity / r])
    residual = model.model.b_star @ np.array(turn.torque) - (
        model.model.coriolis(eta) @ eta + model.model.resistance(eta)
    )
    assert np.abs(residual).max() < 1e-6
    assert not model.turn(1.0, -1.1 * lim_grass.max_yaw_rate_right).holdable


# --- metrics -------------------------------------------------------------------------------------
def test_contour_error_ignores_timing_and_measures_distance_to_the_path():
    circle = Circle(radius=10.0, angular_rate=0.1)
    geometry = path_geometry(circle, 70.0)
    angles = np.linspace(0.0, 6.0, 50)
    p0 = circle.sample(0.0)
    centre = np.array([p0.x - 10.0 * math.sin(p0.phi), p0.y + 10.0 * math.cos(p0.phi)])
    on = centre + 10.0 * np.c_[np.cos(angles), np.sin(angles)]
    out = centre + 10.3 * np.c_[np.cos(angles), np.sin(angles)]
    assert contour_errors(on, geometry).max() < 1e-4
    assert contour_errors(out, geometry) == pytest.approx(np.full(50, 0.3), abs=1e-4)


def test_wheel_slip_ratio_and_path_speed_ratio():
    assert wheel_slip_ratio(np.array([0.5, 0.01]), np.array([1.0, 0.0])) == pytest.approx(
        [0.5, 0.1]
    )
    t = np.arange(5) * 0.1
    assert path_speed_ratio(t, 0.5 * t) == pytest.approx(np.full(4, 0.5))


# --- config --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"traction": {"integral_gain": -1.0}}, "controller.traction.integral_gain"),
        ({"governor": {"deceleration": -0.5}}, "controller.governor.deceleration"),
        ({"governor": {"min_ratio": 2.0}}, "controller.governor.min_ratio"),
        (
            {"ground_estimation": {"rolling_bounds": [0.2, 0.1]}},
            "controller.ground_estimation.rolling_bounds",
        ),
        (
            {"ground_estimation": {"lateral_gain": -1.0}},
            "controller.ground_estimation.lateral_gain",
        ),
    ],
)
def test_bad_robust_settings_are_one_line_config_errors(overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")) as info:
        load_config(None, {"controller": overrides})
    assert "\n" not in str(info.value)


def test_the_geometry_of_a_real_time_reference_is_the_path_it_ran() -> None:
    """A command or mission reference cannot be sampled again after the run (it runs forward
    only): its contour geometry is the desired poses the run recorded."""
    from types import SimpleNamespace

    from ssmp_tools.metrics import path_geometry

    realtime = SimpleNamespace(retimable=False)
    desired = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.01, 0.1]])
    assert path_geometry(realtime, 5.0, desired).tolist() == desired[:, :2].tolist()
    with pytest.raises(ValueError, match="real-time reference needs the recorded poses"):
        path_geometry(realtime, 5.0)
