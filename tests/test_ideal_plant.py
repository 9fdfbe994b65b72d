"""Tests of the ideal plant (sim_bus.plant.ideal) and its parameters (sim_bus.parameters)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_bus.parameters import PlantParameters, SurfaceParameters
from sim_bus.plant import lagrangian
from sim_bus.plant.body_dynamics import BodyFrameDynamics
from sim_bus.plant.ideal import IdealPlant, PlantTruth
from sim_bus.plant.integrate import RK4_REAL_AXIS_LIMIT, rk4_step

PAPER_SETS = ("1234", "124", "134", "14", "23")
ROLLING_SURFACE = SurfaceParameters(
    lateral_friction_coefficient=0.5,
    lateral_viscous=20.0,
    smoothing_velocity=0.05,
    rolling_resistance=0.02,
)


def paper_with_rolling() -> PlantParameters:
    return PlantParameters.paper(ROLLING_SURFACE)


def world_kinetic_energy(params: PlantParameters, q: np.ndarray, qdot: np.ndarray) -> float:
    """T from its definition: CoM translation + centroidal yaw + wheel spin (J)."""
    mc = params.chassis_mass
    dx, dy = params.com_offset
    phi, phidot = q[2], qdot[2]
    com_velocity = qdot[0:2] + phidot * np.array(
        [-math.sin(phi) * dx - math.cos(phi) * dy, math.cos(phi) * dx - math.sin(phi) * dy]
    )
    centroidal = params.yaw_inertia - mc * (dx * dx + dy * dy)
    wheels = params.wheel_inertia * float(qdot[3:] @ qdot[3:])
    return (
        0.5 * mc * float(com_velocity @ com_velocity)
        + 0.5 * centroidal * phidot**2
        + (0.5 * wheels)
    )


def test_paper_parameters_and_normal_loads() -> None:
    params = PlantParameters.paper()
    a, b, r, mw, mc = 0.8, 0.3, 0.254, 3.0, 30.0
    assert params.wheel_inertia == pytest.approx(0.5 * mw * r * r)
    yaw_inertia = 2 * mw * a * a + mw * r * r + mc * (a * a + b * b) / 3
    assert params.yaw_inertia == pytest.approx(yaw_inertia)
    assert params.com_offset == pytest.approx((a / 4, -b / 4))
    assert params.wheel_y == (b, b, -b, -b)
    loads = params.static_normal_loads()
    weight = mc * 9.81
    assert sum(loads) == pytest.approx(weight)
    # front share 0.75, left share 0.375; moments of the loads put the CoM at d
    assert loads == pytest.approx(
        (weight * 0.75 * 0.375, weight * 0.25 * 0.375, weight * 0.25 * 0.625, weight * 0.75 * 0.625)
    )
    moment_x = sum(n * x for n, x in zip(loads, params.wheel_x, strict=True)) / weight
    moment_y = sum(n * y for n, y in zip(loads, params.wheel_y, strict=True)) / weight
    assert (moment_x, moment_y) == pytest.approx(params.com_offset)
    assert params.surface == SurfaceParameters(0.5, 20.0, 0.05, 0.0)
    dry = params.frictionless().surface
    assert dry.lateral_friction_coefficient == dry.lateral_viscous == 0.0
    assert dry.rolling_resistance == 0.0 and dry.is_frictionless


def paper_config() -> tuple[dict, dict]:
    platform = {
        "chassis_mass": 30.0,
        "wheel_mass": 3.0,
        "axle_distance": 0.8,
        "half_width": 0.3,
        "wheel_radius": 0.254,
        "wheel_inertia": 0.5 * 3.0 * 0.254**2,
        "yaw_inertia": 2 * 3.0 * 0.64 + 3.0 * 0.254**2 + 30.0 * (0.64 + 0.09) / 3,
        "com_offset": [0.2, -0.075],
        "wheel_x": [0.4, -0.4, -0.4, 0.4],
        "torque_limit": 40.0,
        "gravity": 9.81,
    }
    surface = {
        "lateral_friction_coefficient": 0.5,
        "lateral_viscous": 20.0,
        "smoothing_velocity": 0.05,
        "rolling_resistance": 0.0,
    }
    return platform, surface


def build(platform: dict[str, object], surface: dict[str, object]) -> PlantParameters:
    return PlantParameters(**platform, surface=SurfaceParameters(**surface))  # type: ignore[arg-type]


def test_the_paper_values_build_the_paper_platform() -> None:
    assert build(*paper_config()) == PlantParameters.paper()


@pytest.mark.parametrize(
    ("section", "key", "value", "named"),
    [
        ("platform", "chassis_mass", -1.0, "platform.chassis_mass"),
        ("platform", "wheel_radius", "0.25", "platform.wheel_radius"),
        ("platform", "gravity", float("nan"), "platform.gravity"),
        ("platform", "half_width", True, "platform.half_width"),
        ("platform", "wheel_mass", -3.0, "platform.wheel_mass"),
        ("platform", "com_offset", [0.1], "platform.com_offset"),
        ("platform", "com_offset", [0.1, "x"], "platform.com_offset[1]"),
        ("platform", "com_offset", [0.6, 0.0], "platform.com_offset"),
        ("platform", "com_offset", [0.0, 0.35], "platform.com_offset"),
        ("platform", "wheel_x", [0.4, -0.4, 0.4], "platform.wheel_x"),
        ("platform", "wheel_x", [-0.4, 0.4, -0.4, 0.4], "platform.wheel_x"),
        ("platform", "yaw_inertia", 0.5, "platform.yaw_inertia"),
        ("platform", "torque_limit", 0.0, "platform.torque_limit"),
        ("surface", "lateral_friction_coefficient", -0.1, "surface.lateral_friction_coefficient"),
        ("surface", "smoothing_velocity", 0.0, "surface.smoothing_velocity"),
        ("surface", "rolling_resistance", float("inf"), "surface.rolling_resistance"),
    ],
)
def test_bad_parameters_raise_value_error_naming_the_key(
    section: str, key: str, value: object, named: str
) -> None:
    platform, surface = paper_config()
    (platform if section == "platform" else surface)[key] = value
    with pytest.raises(ValueError, match=named.replace("[", r"\[").replace("]", r"\]")):
        build(platform, surface)


@pytest.mark.parametrize("bad", ["", "15", "112", "ab", [0, 1], [1.0, 2.0], 14])
def test_bad_constraint_set_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="constraint_set"):
        IdealPlant(PlantParameters.paper(), bad)  # type: ignore[arg-type]


def test_constraint_set_spellings() -> None:
    params = PlantParameters.paper()
    assert IdealPlant(params, [4, 1]).constraint_set == "14"
    assert IdealPlant(params, "241").constrained_wheels == (1, 2, 4)


def test_bad_step_arguments_are_refused() -> None:
    plant = IdealPlant(PlantParameters.paper(), "1234")
    with pytest.raises(ValueError, match="dt"):
        plant.step(0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="tau4"):
        plant.step(0.0, float("nan"), 0.01)
    with pytest.raises(ValueError, match="vy"):
        plant.reset(0.0, 0.0, 0.0, vy=float("inf"))
    with pytest.raises(ValueError, match="baumgarte"):
        IdealPlant(PlantParameters.paper(), "1234", baumgarte=-1.0)


def test_step_above_the_stability_limit_is_refused() -> None:
    params = PlantParameters.paper()
    limit = IdealPlant(params, "1234").stable_step_limit_s
    IdealPlant(params, "1234", max_step_s=0.99 * limit)
    with pytest.raises(ValueError, match="max_step_s"):
        IdealPlant(params, "1234", max_step_s=1.01 * limit)


def test_reset_state_and_rolling_wheels() -> None:
    params = PlantParameters.paper()
    plant = IdealPlant(params, "14")
    plant.reset(1.0, -2.0, 0.5, vx=0.8, vy=0.1, omega=0.3)
    truth = plant.truth()
    assert isinstance(truth, PlantTruth)
    assert (truth.x, truth.y, truth.phi, truth.time) == (1.0, -2.0, 0.5, 0.0)
    assert (truth.vx, truth.vy, truth.omega) == (0.8, 0.1, 0.3)
    b, r = params.half_width, params.wheel_radius
    expected = ((0.8 - 0.3 * b) / r,) * 2 + ((0.8 + 0.3 * b) / r,) * 2
    assert truth.wheel_rate == pytest.approx(expected)
    assert truth.wheel_angle == (0.0, 0.0, 0.0, 0.0)
    assert max(abs(s) for s in truth.longitudinal_slip) < 1e-15
    qdot = plant.qdot
    assert qdot[0:3] == pytest.approx(
        [0.8 * math.cos(0.5) - 0.1 * math.sin(0.5), 0.8 * math.sin(0.5) + 0.1 * math.cos(0.5), 0.3]
    )
    assert truth.lateral_velocity == pytest.approx([0.1 + 0.3 * x for x in params.wheel_x])
    assert plant.kinetic_energy() == pytest.approx(
        world_kinetic_energy(params, plant.q, qdot), rel=1e-12
    )


def test_substeps_compose_exactly() -> None:
    params = PlantParameters.paper()
    one, two = IdealPlant(params, "124"), IdealPlant(params, "124")
    for plant in (one, two):
        plant.reset(0.0, 0.0, 0.2, vx=0.5, vy=0.05, omega=-0.2)
    one.step(3.0, -1.0, 0.004)
    for _ in range(4):
        two.step(3.0, -1.0, 0.001)
    assert one.time == pytest.approx(0.004)
    np.testing.assert_array_equal(one.q, two.q)
    np.testing.assert_array_equal(one.qdot, two.qdot)


@pytest.mark.parametrize("constraint_set", PAPER_SETS)
def test_constraints_hold_with_random_torques(constraint_set: str) -> None:
    rng = np.random.default_rng(sum(map(ord, constraint_set)))
    plant = IdealPlant(paper_with_rolling(), constraint_set)
    plant.reset(0.0, 0.0, rng.uniform(-3, 3), vx=0.5, vy=0.2, omega=0.4)
    wheels = [int(c) - 1 for c in constraint_set]
    free = [i for i in range(4) if i not in wheels]
    largest_free_slip = 0.0
    for _ in range(400):
        plant.step(*rng.uniform(-20.0, 20.0, size=2), 0.005)
        truth = plant.truth()
        assert truth.constraint_residual < 1e-11
        assert max(abs(truth.longitudinal_slip[i]) for i in wheels) < 1e-11
        free_slips = [abs(truth.longitudinal_slip[i]) for i in free]
        largest_free_slip = max([largest_free_slip, *free_slips])
        q, qdot = plant.q, plant.qdot
        A = lagrangian.constraint_matrix(plant.params, plant.constrained_wheels, q)
        assert np.max(np.abs(A @ qdot)) < 1e-11
    if free:
        assert largest_free_slip > 1e-2  # the free wheels really do slip


@pytest.mark.parametrize("constraint_set", ["1234", "14", "23"])
def test_frictionless_zero_torque_conserves_energy(constraint_set: str) -> None:
    params = PlantParameters.paper().frictionless()
    plant = IdealPlant(params, constraint_set)
    plant.reset(0.0, 0.0, 0.3, vx=1.0, vy=0.4, omega=0.8)
    start = world_kinetic_energy(params, plant.q, plant.qdot)
    start_vx = plant.truth().vx
    for _ in range(100):
        plant.step(0.0, 0.0, 0.05)
        energy = world_kinetic_energy(params, plant.q, plant.qdot)
        assert energy == pytest.approx(start, rel=1e-9)
    assert abs(plant.truth().vx - start_vx) > 1e-2  # energy moved between the coordinates


@pytest.mark.parametrize("constraint_set", PAPER_SETS)
def test_friction_zero_torque_dissipates_and_comes_to_rest(constraint_set: str) -> None:
    params = paper_with_rolling()
    plant = IdealPlant(params, constraint_set, max_step_s=0.004)
    plant.reset(0.0, 0.0, 1.0, vx=1.0, vy=0.3, omega=-0.6)
    energy = plant.kinetic_energy()
    for _ in range(400):  # 40 s; S = 23 brakes the chassis on the lightly loaded rear wheels only
        plant.step(0.0, 0.0, 0.1)
        truth = plant.truth()
        assert truth.kinetic_energy <= energy + 1e-12
        assert truth.dissipated_power >= 0.0
        energy = truth.kinetic_energy
    assert energy < 1e-12
    assert np.max(np.abs(plant.qdot)) < 1e-6
    parked = plant.q
    for _ in range(50):
        plant.step(0.0, 0.0, 0.2)
    assert np.max(np.abs(plant.q[0:3] - parked[0:3])) < 1e-7


def test_exact_rest_stays_exactly_at_rest() -> None:
    plant = IdealPlant(PlantParameters.paper(), "124")
    plant.reset(2.0, 3.0, -1.0)
    for _ in range(200):
        plant.step(0.0, 0.0, 0.01)
    np.testing.assert_array_equal(plant.q, [2.0, 3.0, -1.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(plant.qdot, np.zeros(7))


@pytest.mark.parametrize("com_x", [0.0, 0.2, -0.1])
def test_straight_line_acceleration_matches_energy_balance(com_x: float) -> None:
    # T = 1/2 (mc + 4 Iw / r^2) v^2 and power tau1*w1 + tau4*w4 = (tau1 + tau4) v / r give
    # (4 Iw + mc r^2) vdot = r (tau1 + tau4).
    params = replace(PlantParameters.paper(), com_offset=(com_x, 0.0))
    plant = IdealPlant(params, "1234")
    plant.reset(0.0, 0.0, 0.7)
    torque = 6.0
    r, Iw, mc = params.wheel_radius, params.wheel_inertia, params.chassis_mass
    acceleration = r * 2.0 * torque / (4.0 * Iw + mc * r * r)
    plant.step(torque, torque, 2.0)
    truth = plant.truth()
    assert truth.vx == pytest.approx(acceleration * 2.0, rel=1e-12)
    assert abs(truth.vy) < 1e-12 and abs(truth.omega) < 1e-12
    distance = 0.5 * acceleration * 4.0
    assert truth.x == pytest.approx(distance * math.cos(0.7), rel=1e-10)
    assert truth.y == pytest.approx(distance * math.sin(0.7), rel=1e-10)
    # Newton on the chassis: the longitudinal ground forces accelerate mc
    assert sum(truth.multipliers) == pytest.approx(mc * acceleration, rel=1e-10)


@pytest.mark.parametrize("constraint_set", ["1234", "134", "23"])
def test_power_balance_along_a_random_run(constraint_set: str) -> None:
    params = paper_with_rolling()
    rng = np.random.default_rng(7)
    plant = IdealPlant(params, constraint_set)
    plant.reset(0.0, 0.0, 0.0, vx=0.6, vy=-0.1, omega=0.5)
    loads = params.static_normal_loads()
    surface = params.surface
    work = 0.0
    start = world_kinetic_energy(params, plant.q, plant.qdot)
    scale = 0.0

    def net_power(torques: np.ndarray) -> float:
        """Input power of ``torques`` minus the power dissipated by D (W), from the truth."""
        truth = plant.truth()
        dissipated = 0.0
        for i in range(4):
            v = truth.lateral_velocity[i]
            expected = -(
                surface.lateral_friction_coefficient * loads[i] * math.tanh(v / 0.05)
                + surface.lateral_viscous * v
            )
            assert truth.lateral_force[i] == pytest.approx(expected, rel=1e-12, abs=1e-12)
            dissipated -= truth.lateral_force[i] * v + truth.rolling_torque[i] * truth.wheel_rate[i]
        assert truth.dissipated_power == pytest.approx(dissipated, rel=1e-12, abs=1e-12)
        return torques[0] * truth.wheel_rate[0] + torques[1] * truth.wheel_rate[3] - dissipated

    h = 0.001
    for _ in range(100):
        torques = rng.uniform(-15.0, 15.0, size=2)
        samples = [net_power(torques)]
        for _ in range(10):
            plant.step(*torques, h)
            samples.append(net_power(torques))
        # composite Simpson over the 10 ms hold (torques constant, power smooth)
        odd, even = sum(samples[1:-1:2]), sum(samples[2:-1:2])
        work += h / 3.0 * (samples[0] + samples[-1] + 4.0 * odd + 2.0 * even)
        scale += h * sum(abs(value) for value in samples)
    change = world_kinetic_energy(params, plant.q, plant.qdot) - start
    assert scale > 1.0
    assert change == pytest.approx(work, abs=1e-6 * scale)


@settings(max_examples=60, deadline=None)
@given(
    constraint_set=st.sampled_from(PAPER_SETS),
    phi=st.floats(-math.pi, math.pi),
    twist=st.tuples(*[st.floats(-2.0, 2.0)] * 3),
    wheel_rates=st.tuples(*[st.floats(-8.0, 8.0)] * 4),
    torques=st.tuples(*[st.floats(-30.0, 30.0)] * 2),
)
def test_body_frame_closed_form_equals_world_kkt_solution(
    constraint_set: str,
    phi: float,
    twist: tuple[float, float, float],
    wheel_rates: tuple[float, ...],
    torques: tuple[float, float],
) -> None:
    params = replace(paper_with_rolling(), com_offset=(0.15, 0.05))
    wheels = tuple(int(c) for c in constraint_set)
    dynamics = BodyFrameDynamics(params, wheels, baumgarte=13.0)
    state = [0.3, -0.2, phi, 0.0, 0.0, 0.0, 0.0, *twist, *wheel_rates]
    rate = dynamics.derivative(state, *torques)
    details = dynamics.accelerations(state, *torques)
    vx, vy, om = twist
    ax, ay, aw = rate[7:10]
    c, s = math.cos(phi), math.sin(phi)
    q = np.array(state[:7])
    qdot = np.array([vx * c - vy * s, vx * s + vy * c, om, *wheel_rates])
    qddot_body = np.array(
        [
            ax * c - ay * s - om * (vx * s + vy * c),
            ax * s + ay * c + om * (vx * c - vy * s),
            aw,
            *rate[10:],
        ]
    )
    qddot, multipliers = lagrangian.kkt_accelerations(
        params, wheels, q, qdot, np.array(torques), baumgarte=13.0
    )
    np.testing.assert_allclose(qddot_body, qddot, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(details.multipliers, multipliers, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(rate[0:7], qdot, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    phi=st.floats(-math.pi, math.pi),
    qdot=st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7),
)
def test_lagrangian_matrices_properties(phi: float, qdot: list[float]) -> None:
    params = replace(PlantParameters.paper(), com_offset=(0.1, -0.07))
    q = np.array([0.5, 0.1, phi, 0.2, 0.0, -0.3, 1.0])
    v = np.array(qdot)
    Q = lagrangian.mass_matrix(params, q)
    assert np.allclose(Q, Q.T) and np.linalg.eigvalsh(Q).min() > 0.0
    assert 0.5 * v @ Q @ v == pytest.approx(world_kinetic_energy(params, q, v), rel=1e-12)
    C = lagrangian.coriolis_matrix(params, q, v)
    step = 1e-6
    shifted = [q.copy(), q.copy()]
    shifted[0][2] += step
    shifted[1][2] -= step
    dQ = lagrangian.mass_matrix(params, shifted[0]) - lagrangian.mass_matrix(params, shifted[1])
    dQ /= 2 * step
    Qdot = dQ * v[2]
    skew = Qdot - 2.0 * C
    np.testing.assert_allclose(skew, -skew.T, atol=1e-8)
    # Euler-Lagrange: C qd = Qdot qd - dT/dq (only dT/dphi is non-zero)
    dT_dq = np.zeros(7)
    dT_dq[2] = 0.5 * v @ dQ @ v
    np.testing.assert_allclose(C @ v, Qdot @ v - dT_dq, atol=1e-7)
    # the constraint-rate term is the time derivative of A
    A_plus = lagrangian.constraint_matrix(params, (1, 2, 3, 4), q + step * v)
    A_minus = lagrangian.constraint_matrix(params, (1, 2, 3, 4), q - step * v)
    Adot = lagrangian.constraint_matrix_rate(params, (1, 2, 3, 4), q, v)
    np.testing.assert_allclose(Adot, (A_plus - A_minus) / (2 * step), atol=1e-7)


def world_rk4_run(
    params: PlantParameters,
    wheels: tuple[int, ...],
    q: np.ndarray,
    qdot: np.ndarray,
    torques: np.ndarray,
    h: float,
    steps: int,
    baumgarte: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the world-frame KKT equations directly (state q, qdot) with RK4."""

    def rate(state: np.ndarray) -> np.ndarray:
        qq, vv = state[:7], state[7:]
        acc, _ = lagrangian.kkt_accelerations(params, wheels, qq, vv, torques, baumgarte)
        return np.concatenate((vv, acc))

    state = np.concatenate((q, qdot))
    for _ in range(steps):
        k1 = rate(state)
        k2 = rate(state + 0.5 * h * k1)
        k3 = rate(state + 0.5 * h * k2)
        k4 = rate(state + h * k3)
        state = state + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return state[:7], state[7:]


@pytest.mark.parametrize("constraint_set", ["1234", "124", "23"])
def test_trajectory_matches_direct_world_frame_kkt_integration(constraint_set: str) -> None:
    params = paper_with_rolling()
    plant = IdealPlant(params, constraint_set)
    plant.reset(1.0, 2.0, 0.4, vx=0.7, vy=0.15, omega=0.9)
    torques = np.array([8.0, -5.0])
    q0, qdot0 = plant.q, plant.qdot
    plant.step(*torques, 0.5)
    q, qdot = world_rk4_run(params, plant.constrained_wheels, q0, qdot0, torques, 0.001, 500, 20.0)
    np.testing.assert_allclose(plant.q, q, atol=1e-8)
    np.testing.assert_allclose(plant.qdot, qdot, atol=1e-7)


@pytest.mark.parametrize(
    ("constraint_set", "torques"), [("1234", (-14.0, 15.0)), ("124", (-20.0, 20.0))]
)
def test_constant_torques_converge_to_a_steady_turn(
    constraint_set: str, torques: tuple[float, float]
) -> None:
    params = paper_with_rolling()
    plant = IdealPlant(params, constraint_set, max_step_s=0.004)
    plant.reset(0.0, 0.0, 0.0)
    plant.step(*torques, 30.0)
    before = plant.truth()
    plant.step(*torques, 10.0)
    after = plant.truth()
    assert abs(after.omega) > 0.1
    for name in ("vx", "vy", "omega"):
        assert getattr(after, name) == pytest.approx(getattr(before, name), abs=1e-7)
    # In a steady turn the CoM runs on a circle: total force = mc * omega x v_com, and the
    # moment of the contact forces about the CoM vanishes.
    mc = params.chassis_mass
    dx, dy = params.com_offset
    om = after.omega
    com_velocity = (after.vx - om * dy, after.vy + om * dx)
    force_x = sum(after.longitudinal_force)
    force_y = sum(after.lateral_force)
    assert force_x == pytest.approx(-mc * om * com_velocity[1], abs=1e-6)
    assert force_y == pytest.approx(mc * om * com_velocity[0], abs=1e-6)
    moment = sum(
        (x - dx) * fy - (y - dy) * fx
        for x, y, fx, fy in zip(
            params.wheel_x,
            params.wheel_y,
            after.longitudinal_force,
            after.lateral_force,
            strict=True,
        )
    )
    assert moment == pytest.approx(0.0, abs=1e-6)
    assert after.input_power == pytest.approx(after.dissipated_power, rel=1e-6)


@pytest.mark.parametrize(
    ("constraint_set", "mirror_set"), [("124", "134"), ("1234", "1234"), ("14", "14")]
)
def test_mirrored_run_gives_mirrored_motion(constraint_set: str, mirror_set: str) -> None:
    params = paper_with_rolling()
    plant = IdealPlant(params, constraint_set)
    mirror = IdealPlant(params.mirrored(), mirror_set)
    plant.reset(1.0, 0.5, 0.3, vx=0.4, vy=0.1, omega=0.2)
    mirror.reset(1.0, -0.5, -0.3, vx=0.4, vy=-0.1, omega=-0.2)
    rng = np.random.default_rng(3)
    swap = [3, 2, 1, 0]
    for _ in range(100):
        tau1, tau4 = rng.uniform(-10.0, 10.0, size=2)
        plant.step(tau1, tau4, 0.01)
        mirror.step(tau4, tau1, 0.01)
        one, two = plant.truth(), mirror.truth()
        assert (two.x, two.y, two.phi) == pytest.approx((one.x, -one.y, -one.phi), abs=1e-10)
        assert (two.vx, two.vy, two.omega) == pytest.approx(
            (one.vx, -one.vy, -one.omega), abs=1e-10
        )
        assert [two.wheel_rate[i] for i in swap] == pytest.approx(one.wheel_rate, abs=1e-9)
        assert [two.lateral_force[i] for i in swap] == pytest.approx(
            [-f for f in one.lateral_force], abs=1e-8
        )
    assert abs(plant.truth().y - 0.5) > 0.05  # the run really turned


@pytest.mark.parametrize("constraint_set", ["1234", "14", "23"])
def test_at_rest_jacobian_and_rk4_stability_limit(constraint_set: str) -> None:
    params = paper_with_rolling()
    wheels = tuple(int(c) for c in constraint_set)
    dynamics = BodyFrameDynamics(params, wheels, baumgarte=20.0)
    analytic = dynamics.velocity_jacobian_at_rest()
    rest = [0.0] * 14
    step = 1e-7
    numeric = np.zeros((7, 7))
    for column in range(7):
        plus, minus = list(rest), list(rest)
        plus[7 + column] += step
        minus[7 + column] -= step
        numeric[:, column] = (
            np.array(dynamics.derivative(plus, 0.0, 0.0)[7:])
            - np.array(dynamics.derivative(minus, 0.0, 0.0)[7:])
        ) / (2 * step)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-4)
    eigenvalues = np.linalg.eigvals(analytic)
    assert np.max(np.abs(eigenvalues.imag)) < 1e-9
    limit = dynamics.stable_step_limit()
    assert limit == pytest.approx(RK4_REAL_AXIS_LIMIT / np.max(np.abs(eigenvalues)), rel=1e-9)
    assert limit > 20 * 0.001  # the default 1 ms step has a wide margin

    def lateral_growth(h: float) -> float:
        state = [0.0] * 14
        state[8] = 1e-9  # a tiny lateral velocity, well inside the tanh-linear range
        for _ in range(60):
            state = rk4_step(lambda s: dynamics.derivative(s, 0.0, 0.0), state, h)
        return abs(state[8]) + abs(state[9])

    assert lateral_growth(0.95 * limit) < 1e-9
    assert lateral_growth(1.05 * limit) > 1e-6
