"""The baseline controller: per-wheel PI speed loops under Samson's law, and its factory."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.config import (
    ConfigError,
    controller_settings,
    load_config,
    platform_parameters,
    settings_of,
)
from firmware_py.control.baseline import (
    BaselineController,
    BaselineGainError,
    BaselineGains,
    DifferentialDriveModel,
    WheelSpeedPI,
)
from firmware_py.control.factory import baseline_gains, build_controller
from firmware_py.control.samson import Pose
from firmware_py.control.tracking import ControllerState, Measurement, TrackingController
from firmware_py.trajectory.base import TrajectorySample
from ssmp_tools.simulation import run_simulation

DT = 0.002  # s, the default control period
LIMIT = 40.0  # N·m


def simulate_wheel(
    loops: WheelSpeedPI,
    setpoint: np.ndarray,
    *,
    inertia: float = 1.2,
    viscous: float = 0.5,
    load: np.ndarray | None = None,
    seconds: float = 3.0,
    integral: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list[bool]]:
    """Two wheels J·ẇ = τ − c·w − load, torque held per period, exact over each period."""
    load = np.zeros(2) if load is None else load
    w = np.zeros(2)
    integral = np.zeros(2) if integral is None else integral
    integrals, saturated = [], []
    decay = math.exp(-viscous * loops.dt / inertia)
    for _ in range(round(seconds / loops.dt)):
        out = loops.step(setpoint, w, integral)
        integral = out.next_integral
        integrals.append(integral.copy())
        saturated.append(out.saturated)
        w_inf = (out.torque - load) / viscous
        w = w_inf + (w - w_inf) * decay
    return w, integral, integrals, saturated


def test_wheel_speed_loop_converges_and_the_integrator_removes_the_load_error() -> None:
    setpoint = np.array([3.0, -2.0])  # rad/s
    load = np.array([4.0, -3.0])  # N·m of constant resistance
    pi = WheelSpeedPI(BaselineGains(kp=20.0, ki=300.0, integral_limit=LIMIT), LIMIT, DT)
    w, integral, _, saturated = simulate_wheel(pi, setpoint, load=load)
    assert np.allclose(w, setpoint, atol=1e-4)
    # At rest the integral carries the load plus the viscous torque c·w.
    assert np.allclose(integral, load + 0.5 * setpoint, atol=1e-3)
    assert not any(saturated[-100:])
    p_only = WheelSpeedPI(BaselineGains(kp=20.0, ki=0.0, integral_limit=LIMIT), LIMIT, DT)
    w_p, _, _, _ = simulate_wheel(p_only, setpoint, load=load)
    # Without the integrator the same load leaves a steady error of (load + c·w*)/(kp + c).
    assert np.allclose(setpoint - w_p, (load + 0.5 * setpoint) / (20.0 + 0.5), atol=1e-3)


def test_anti_windup_freezes_the_integrator_while_the_torque_is_clipped() -> None:
    # No clamp on the integral: conditional integration alone must keep it bounded.
    gains = BaselineGains(kp=20.0, ki=300.0, integral_limit=1.0e6)
    pi = WheelSpeedPI(gains, LIMIT, DT)
    load = np.array([10.0, -10.0])  # N·m
    reachable = np.array([30.0, -30.0])  # rad/s: needs 10 + 0.5·30 = 25 N·m
    w, integral, _, _ = simulate_wheel(pi, reachable, load=load, seconds=4.0)
    assert np.allclose(integral, [25.0, -25.0], atol=0.1)
    unreachable = np.array([100.0, -100.0])  # would need 60 N·m
    w, wound, history, saturated = simulate_wheel(
        pi, unreachable, load=load, seconds=20.0, integral=integral
    )
    assert all(saturated)
    assert np.allclose(w, [60.0, -60.0], atol=0.05)  # (limit − load)/c
    # Frozen while clipped: not one increment in 20 s (a plain integrator would pass 1e5).
    assert np.all(np.array(history) == integral)
    w, final, _, saturated = simulate_wheel(pi, reachable, load=load, seconds=3.0, integral=wound)
    assert np.allclose(w, reachable, atol=0.05)
    assert np.allclose(final, [25.0, -25.0], atol=0.5)
    assert not any(saturated[-250:])


@settings(max_examples=60, deadline=None)
@given(
    kp=st.floats(0.1, 200.0),
    ki=st.floats(0.0, 5000.0),
    limit=st.floats(1.0, 40.0),
    error=st.lists(st.floats(-500.0, 500.0), min_size=2, max_size=2),
    start=st.lists(st.floats(-40.0, 40.0), min_size=2, max_size=2),
)
def test_torque_and_integral_always_within_their_limits(
    kp: float, ki: float, limit: float, error: list[float], start: list[float]
) -> None:
    pi = WheelSpeedPI(BaselineGains(kp, ki, integral_limit=limit), LIMIT, DT)
    integral = np.clip(np.array(start), -limit, limit)
    out = pi.step(np.array(error), np.zeros(2), integral)
    assert np.all(np.abs(out.torque) <= LIMIT)
    assert np.all(np.abs(out.next_integral) <= limit)
    assert out.saturated == bool(np.any(np.abs(out.torque_unclipped) > LIMIT))


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"kp": 0.0, "ki": 1.0, "integral_limit": 1.0}, "controller.baseline.kp"),
        ({"kp": 1.0, "ki": -1.0, "integral_limit": 1.0}, "controller.baseline.ki"),
        ({"kp": 1.0, "ki": 1.0, "integral_limit": 0.0}, "controller.baseline.integral_limit"),
        ({"kp": math.nan, "ki": 1.0, "integral_limit": 1.0}, "controller.baseline.kp"),
    ],
)
def test_bad_gains_are_refused_naming_the_key(kwargs: dict[str, float], key: str) -> None:
    with pytest.raises(BaselineGainError, match=key):
        BaselineGains(**kwargs)


def test_config_refuses_an_unknown_controller_kind_and_bad_baseline_gains() -> None:
    with pytest.raises(ConfigError, match=r"controller\.kind: must be one of factitious"):
        load_config(None, {"controller": {"kind": "pid"}})
    with pytest.raises(ConfigError, match=r"controller\.baseline\.kp: must be > 0"):
        load_config(None, {"controller": {"baseline": {"kp": -1.0}}})
    with pytest.raises(ConfigError, match=r"controller\.baseline\.gain: unknown key"):
        load_config(None, {"controller": {"baseline": {"gain": 1.0}}})


def test_factory_builds_the_configured_controller() -> None:
    cfg = load_config(None, {"controller": {"kind": "baseline", "baseline": {"kp": 7.0}}})
    params, settings_ = platform_parameters(cfg), controller_settings(cfg)
    built = build_controller(settings_of(cfg).controller, params, settings_)
    assert isinstance(built, BaselineController)
    assert built.gains.kp == 7.0
    assert built.gains.integral_limit == cfg["platform"]["torque_limit"]  # null → the limit
    baseline = settings_of(cfg).controller.baseline
    assert baseline_gains(baseline, 40.0).ki == cfg["controller"]["baseline"]["ki"]
    assert baseline_gains(baseline, 12.5).integral_limit == 12.5  # null → the given limit
    default = load_config()
    assert isinstance(
        build_controller(
            settings_of(default).controller,
            platform_parameters(default),
            controller_settings(default),
        ),
        TrackingController,
    )


def test_kinematics_map_body_velocity_to_the_driven_wheels() -> None:
    model = DifferentialDriveModel(wheel_radius=0.25, half_width=0.3)
    left, right = model.wheel_rates(1.0, 0.5)
    assert left == pytest.approx((1.0 - 0.15) / 0.25)
    assert right == pytest.approx((1.0 + 0.15) / 0.25)
    assert model.m == 2


def _baseline() -> BaselineController:
    cfg = load_config(
        None, {"controller": {"kind": "baseline", "baseline": {"kp": 10.0, "ki": 100.0}}}
    )
    built = build_controller(
        settings_of(cfg).controller, platform_parameters(cfg), controller_settings(cfg)
    )
    assert isinstance(built, BaselineController)
    return built


def test_step_uses_the_driven_wheel_rates_and_reports_no_slip_estimate() -> None:
    ctl = _baseline()
    r, b = ctl.params.wheel_radius, ctl.params.half_width
    desired = TrajectorySample(0.0, 1.0, 2.0, 0.3, 1.0, 0.1, 0.0, 0.0)
    pose = Pose(1.0, 2.0, 0.3)  # on the path: Samson gives (vd, ωd)
    on_setpoint = np.array([1.0, 0.0, 0.1, (1.0 - b * 0.1) / r, 9.0, 9.0, (1.0 + b * 0.1) / r])
    state, out = ctl.step(ControllerState(), Measurement(pose, on_setpoint), desired)
    assert np.allclose(out.torque, 0.0, atol=1e-12)  # wheels 2, 3 (9 rad/s) are ignored
    assert out.factitious.size == 0
    assert out.lateral_slip_estimate == 0.0
    assert out.dynamic is None
    assert np.allclose(out.eta_ref, (1.0 / r, 0.1 / r))
    assert state.wheel_integral is not None and np.allclose(state.wheel_integral, 0.0)
    slow_left = on_setpoint.copy()
    slow_left[3] -= 1.5  # wheel 1 1.5 rad/s below its set-point
    state, out = ctl.step(ControllerState(), Measurement(pose, slow_left), desired)
    assert out.torque[0] == pytest.approx(10.0 * 1.5)
    assert out.torque[1] == pytest.approx(0.0, abs=1e-12)
    assert state.wheel_integral is not None
    assert state.wheel_integral[0] == pytest.approx(100.0 * 1.5 * ctl.dt)
    state, out = ctl.step(state, Measurement(pose, slow_left), desired)
    assert out.torque[0] == pytest.approx(10.0 * 1.5 + 100.0 * 1.5 * ctl.dt)


@pytest.mark.slow
def test_closed_loop_baseline_tracks_the_circle_on_the_ideal_plant() -> None:
    cfg = load_config(
        None,
        {
            "controller": {"kind": "baseline"},
            "trajectory": {"kind": "circle", "start_ramp_s": 5.0},
            "sim": {"plant": "ideal", "duration_s": 16.0, "initial_offset": [0.0, 0.0, 0.0]},
        },
    )
    outcome = run_simulation(cfg, link="direct")
    report = outcome.report
    assert report["faults"] == []
    assert report["max_abs_factitious_input"] == 0.0
    assert report["rms_position_error_m"] < 0.03
    assert report["max_position_error_m"] < 0.06
    # Once off the ramp the wheels follow their set-points: steady torque, no limit.
    assert report["saturated_ticks"] == 0
    assert report["rms_heading_error_rad"] < 0.05
