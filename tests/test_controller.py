"""The kinematic and dynamic laws, checked against the errata's closed forms and by
differentiation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.control.factitious import DynamicGains, FactitiousForceController
from firmware_py.control.samson import BodyTwist, Pose, SamsonGains, samson_law
from firmware_py.control.tracking import (
    ControllerSettings,
    ControllerState,
    Measurement,
    TrackingController,
)
from firmware_py.model import (
    ConstraintSet,
    GroundModel,
    InfeasibleConstraintSet,
    PlatformParameters,
    ReducedModel,
)
from firmware_py.trajectory import Circle, Figure8
from tests.strategies import platforms

SOLVABLE = ["1234", "124", "134", "14"]


def _controller(params: PlatformParameters, label: str, dt: float = 0.002):
    gains = DynamicGains((15.0, 25.0), 12.0)
    return FactitiousForceController(ReducedModel(params, ConstraintSet.parse(label)), gains, dt)


@settings(max_examples=80, deadline=None)
@given(platforms(), st.sampled_from(SOLVABLE), st.data())
def test_factitious_inputs_vanish_for_any_state(params, label, data):
    ctl = _controller(params, label)
    m = ctl.model.m
    vec = st.lists(st.floats(-5, 5), min_size=m, max_size=m)
    eta = np.asarray(data.draw(vec))
    extra = np.asarray(data.draw(vec))[2:]
    ref = tuple(data.draw(st.lists(st.floats(-5, 5), min_size=2, max_size=2)))
    ref_dot = tuple(data.draw(st.lists(st.floats(-5, 5), min_size=2, max_size=2)))
    command, _ = ctl.step(eta, ref, ref_dot, extra)
    scale = 1.0 + np.abs(command.torque_unclipped).max()
    assert np.abs(command.factitious).max() < 1e-9 * scale


@pytest.mark.parametrize("label", ["124", "134", "14"])
def test_free_wheel_reference_follows_erratum_e5(label):
    """u_k = 0 for a free wheel k on side s: η̇kr = K(ηk − ηkr)/Iw − (η̇1r + s·b·η̇2r)."""
    p = PlatformParameters.paper()
    ctl = _controller(p, label)
    s = ctl.model.constraint_set
    rng = np.random.default_rng(1)
    eta = rng.normal(size=s.dof)
    extra = rng.normal(size=s.dof - 2)
    ref, ref_dot = (0.7, -0.3), (0.4, 0.9)
    command, _ = ctl.step(eta, ref, ref_dot, extra)
    k = ctl.gains.k_factitious
    for column, wheel in enumerate(s.free_wheels, start=3):
        side = -1 if wheel in (1, 2) else 1
        expected = k * (eta[column] - command.eta_ref[column]) / p.wheel_inertia - (
            ref_dot[0] + side * p.half_width * ref_dot[1]
        )
        assert command.eta_ref_dot[column] == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_lateral_reference_follows_erratum_e6():
    """η̇3r = dx·η̇2r + φ̇(η1r − dy·η2r) + (K(η3 − η3r) − D*3)/(mc r²), φ̇ = r·η2 measured."""
    p = PlatformParameters.paper()
    ctl = _controller(p, "1234")
    eta = np.array([3.1, 0.4, 0.05])
    extra = np.array([0.02])
    ref, ref_dot = (3.0, 0.35), (0.2, -0.1)
    command, _ = ctl.step(eta, ref, ref_dot, extra)
    dx, dy = p.com_offset
    phidot = p.wheel_radius * eta[1]
    d3 = ctl.model.resistance(eta)[2]
    k = ctl.gains.k_factitious
    expected = (
        dx * ref_dot[1]
        + phidot * (ref[0] - dy * ref[1])
        + (k * (eta[2] - extra[0]) - d3) / (p.chassis_mass * p.wheel_radius**2)
    )
    assert command.eta_ref_dot[2] == pytest.approx(expected, rel=1e-10)


def test_set_23_is_refused_by_the_controller():
    with pytest.raises(InfeasibleConstraintSet, match="23"):
        _controller(PlatformParameters.paper(), "23")


def test_torque_limit_clips_and_flags():
    p = PlatformParameters.paper()
    ctl = _controller(p, "1234")
    command, _ = ctl.step(np.zeros(3), (50.0, 0.0), (500.0, 0.0), np.zeros(1))
    assert command.saturated
    assert np.all(np.abs(command.torque) <= p.torque_limit)
    assert np.abs(command.torque_unclipped).max() > p.torque_limit
    calm, _ = ctl.step(np.zeros(3), (0.1, 0.0), (0.0, 0.0), np.zeros(1))
    assert not calm.saturated
    assert np.array_equal(calm.torque, calm.torque_unclipped)


def test_extra_reference_integration_is_stable_for_stiff_wheel_modes():
    """K/Iw·dt ≈ 2.5 at 100 Hz: explicit Euler would diverge, the implicit update converges."""
    p = PlatformParameters.paper()
    ctl = FactitiousForceController(
        ReducedModel(p, ConstraintSet.parse("14")), DynamicGains((20.0, 20.0), 25.0), 0.01
    )
    eta = np.array([1.0, 0.1, 0.0, 0.5, -0.5])
    extra = np.zeros(3)
    for _ in range(400):
        _, extra = ctl.step(eta, (1.0, 0.1), (0.0, 0.0), extra)
    assert np.all(np.isfinite(extra))
    assert np.abs(extra[1:] - eta[3:]).max() < 1e-6  # the wheel-slip references settle on η


def _twist_along(t: float) -> tuple[Pose, BodyTwist]:
    """A smooth pose history and its body twist (consistent by construction)."""
    phi = 0.3 + 0.2 * math.sin(0.7 * t)
    phidot = 0.14 * math.cos(0.7 * t)
    xdot, ydot = 1.0 + 0.1 * math.cos(t), 0.3 * math.sin(0.5 * t)
    x = 0.5 + t + 0.1 * math.sin(t)
    y = -0.2 - 0.6 * math.cos(0.5 * t)
    c, s = math.cos(phi), math.sin(phi)
    return Pose(x, y, phi), BodyTwist(c * xdot + s * ydot, -s * xdot + c * ydot, phidot)


@pytest.mark.parametrize("trajectory", [Circle(), Figure8()], ids=["circle", "figure8"])
@pytest.mark.parametrize("t", [0.7, 3.3, 8.1])
def test_samson_derivatives_are_exact(trajectory, t):
    gains = SamsonGains(1.3, 0.8, 2.2)
    h = 1e-5

    def law(time: float):
        pose, twist = _twist_along(time)
        return samson_law(pose, twist, trajectory.sample(time + 5.0), gains)

    now = law(t)
    v_fd = (law(t + h).v - law(t - h).v) / (2 * h)
    w_fd = (law(t + h).omega - law(t - h).omega) / (2 * h)
    assert now.v_dot == pytest.approx(v_fd, rel=1e-5, abs=1e-7)
    assert now.omega_dot == pytest.approx(w_fd, rel=1e-5, abs=1e-7)


def test_tracking_controller_starts_without_a_jump_and_maps_v_to_eta():
    p = PlatformParameters.paper(GroundModel.frictionless())
    settings = ControllerSettings(ConstraintSet.parse("124"), SamsonGains(), DynamicGains())
    ctl = TrackingController(p, settings)
    circle = Circle()
    d = circle.sample(0.0)
    nu = np.array([d.v * math.cos(0.0), 0.0, d.omega, 0, 0, 0, 0])
    nu[3:] = [(d.v + s * p.half_width * d.omega) / p.wheel_radius for s in (-1, -1, 1, 1)]
    state, out = ctl.step(ControllerState(), Measurement(Pose(d.x, d.y, d.phi), nu), d)
    assert out.eta_ref[0] == pytest.approx(d.v / p.wheel_radius)  # v = r·η1
    assert out.eta_ref[1] == pytest.approx(d.omega / p.wheel_radius)  # ω = r·η2
    assert np.allclose(out.eta_ref[2:], out.eta[2:])  # extras start at the measurement
    assert state.extra_ref is not None and state.extra_ref.shape == (2,)
