"""Tests of the physical (slipping) plant and its parameters (sim_bus.plant.physical)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.config import ConfigError
from sim_bus.parameters import PlantParameters, SurfaceParameters
from sim_bus.physical_parameters import (
    DEFAULT_MOTOR_TIME_CONSTANT_S,
    SURFACE_PRESETS,
    PhysicalParameters,
    TyreSurface,
)
from sim_bus.plant.ideal import IdealPlant
from sim_bus.plant.integrate import rk4_step
from sim_bus.plant.physical import DEFAULT_STEP_FRACTION, PhysicalPlant
from sim_bus.plant.physical_dynamics import BASE_STATE_SIZE, TWIST, WHEEL_RATE
from sim_bus.plant.tyre import SERIES_LIMIT, saturation_factor, tyre_force
from ssmp_config.schema import SURFACE_PRESET_NAMES, PhysicalSection
from ssmp_tools.settings import load_settings

DT = 0.002  # the 500 Hz control period (s)
TorqueProfile = Callable[[float], tuple[float, float]]


def symmetric_platform() -> PlantParameters:
    """The paper's platform with the CoM on the centre line (equal left/right loads)."""
    return replace(PlantParameters.paper(), com_offset=(0.2, 0.0))


def ideal_motor(surface: TyreSurface) -> PhysicalParameters:
    """No motor lag, no bearing friction, spin smoothing at the tyre's lateral scale mu/kappa_y:
    the physical plant then differs from the ideal one only by tyre compliance."""
    return PhysicalParameters(
        surface,
        motor_time_constant_s=0.0,
        bearing_viscous=0.0,
        bearing_coulomb=0.0,
        smoothing_velocity=surface.lateral_saturation_slip,
    )


def run(plant: PhysicalPlant | IdealPlant, profile: TorqueProfile, duration: float) -> None:
    for k in range(round(duration / DT)):
        plant.step(*profile(k * DT), DT)


# -- parameters -----------------------------------------------------------------------------


def test_presets_are_ordered_by_grip_and_stiffness() -> None:
    asphalt, grass, ice = (SURFACE_PRESETS[name] for name in ("asphalt", "grass", "ice"))
    assert (asphalt.mu, grass.mu, ice.mu) == (0.9, 0.45, 0.1)
    assert asphalt.longitudinal_stiffness > grass.longitudinal_stiffness
    assert asphalt.lateral_stiffness > grass.lateral_stiffness
    assert grass.rolling_resistance > asphalt.rolling_resistance > 0.0
    assert asphalt.longitudinal_saturation_slip == pytest.approx(0.9 / 20.0)
    physical = PhysicalParameters.preset("grass")
    assert physical.surface is grass
    assert physical.motor_time_constant_s == DEFAULT_MOTOR_TIME_CONSTANT_S == 0.005


def physical_of(section: dict) -> PhysicalParameters:
    """``sim.physical`` through the config's load, then built as the harness builds it."""
    return PhysicalParameters.from_section(
        load_settings(None, {"sim": {"physical": section}}).sim.physical
    )


def test_from_section_preset_name_overrides_and_full_mapping() -> None:
    assert PhysicalParameters.from_section(PhysicalSection()) == PhysicalParameters.preset(
        "asphalt"
    )  # the schema's defaults are the parameters' defaults
    by_name = physical_of({"surface": "ice", "bearing_viscous": 0.0})
    assert by_name.surface == SURFACE_PRESETS["ice"] and by_name.bearing_viscous == 0.0
    overridden = physical_of(
        {"surface": {"preset": "grass", "mu": 0.5}, "motor_time_constant_s": 0.01}
    )
    assert overridden.surface.mu == 0.5
    assert overridden.surface.lateral_stiffness == SURFACE_PRESETS["grass"].lateral_stiffness
    assert overridden.motor_time_constant_s == 0.01
    full = {"mu": 0.7, "longitudinal_stiffness": 9, "lateral_stiffness": 8, "rolling_resistance": 0}
    custom = physical_of({"surface": full, "com_height": 0.2}).surface
    assert (custom.mu, custom.longitudinal_stiffness, custom.lateral_stiffness) == (0.7, 9.0, 8.0)
    assert custom.name == "custom"
    assert set(SURFACE_PRESET_NAMES) == set(SURFACE_PRESETS)


@pytest.mark.parametrize(
    ("section", "named"),
    [
        (
            {"surface": "mud"},
            r"sim\.physical\.surface: must be one of asphalt, grass, ice; got 'mud'",
        ),
        ({"surface": {"preset": "sand"}}, r"sim\.physical\.surface\.preset: must be one of"),
        ({"surface": {"preset": "grass", "grip": 1.0}}, r"surface\.grip: unknown key"),
        (
            {"surface": {"mu": 0.5, "longitudinal_stiffness": 5, "rolling_resistance": 0.0}},
            r"sim\.physical\.surface\.lateral_stiffness: missing",
        ),
        ({"surface": {"preset": "grass", "mu": 0.0}}, r"surface\.mu: must be > 0"),
        ({"surface": {"preset": "grass", "mu": "high"}}, r"surface\.mu: must be a number"),
        ({"surface": {"preset": "ice", "lateral_stiffness": -1}}, r"surface\.lateral_stiffness"),
        (
            {"surface": {"preset": "ice", "rolling_resistance": math.nan}},
            r"surface\.rolling_resistance",
        ),
        ({"surface": 3}, r"surface: must be a preset name or a mapping"),
        ({"motor_time_constant_s": -0.001}, r"motor_time_constant_s: must be >= 0"),
        ({"bearing_viscous": True}, r"bearing_viscous: must be a number"),
        ({"bearing_coulomb": math.inf}, r"bearing_coulomb: must be finite"),
        ({"smoothing_velocity": 0.0}, r"smoothing_velocity: must be > 0"),
        ({"com_height": -0.1}, r"com_height: must be >= 0"),
        ({"load_transfer_time_constant_s": 0}, r"load_transfer_time_constant_s: must be > 0"),
        ({"motor_lag": 0.005}, r"sim\.physical\.motor_lag: unknown key"),
    ],
)
def test_bad_parameters_raise_one_line_naming_the_key(section: dict, named: str) -> None:
    with pytest.raises(ConfigError, match=named) as info:
        physical_of(section)
    assert "\n" not in str(info.value)


def test_constructor_and_inputs_refuse_bad_values() -> None:
    params, physical = PlantParameters.paper(), PhysicalParameters.preset("asphalt")
    with pytest.raises(ValueError, match="physical: expected PhysicalParameters"):
        PhysicalPlant(params, {"surface": "asphalt"})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="params: expected PlantParameters"):
        PhysicalPlant(physical, physical)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_step_s: must be > 0"):
        PhysicalPlant(params, physical, max_step_s=0.0)
    with pytest.raises(ValueError, match="max_step_s: expected a finite number"):
        PhysicalPlant(params, physical, max_step_s=math.nan)
    plant = PhysicalPlant(params, physical)
    with pytest.raises(ValueError, match="tau1: expected a finite number"):
        plant.step(math.nan, 0.0, DT)
    with pytest.raises(ValueError, match="tau4: expected a number"):
        plant.step(0.0, "1", DT)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dt: must be > 0"):
        plant.step(0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="omega: expected a finite number"):
        plant.reset(0.0, 0.0, 0.0, omega=math.inf)


def test_inputs_are_checked_also_after_a_period_was_kept() -> None:
    plant = PhysicalPlant(PlantParameters.paper(), PhysicalParameters.preset("asphalt"))
    plant.step(1.0, 1.0, DT)  # the substeps of DT are kept from here on
    state = plant.state
    for tau1, tau4, dt, message in (
        (math.nan, 0.0, DT, "tau1: expected a finite number"),
        (0.0, math.inf, DT, "tau4: expected a finite number"),
        (0.0, 0.0, math.nan, "dt: expected a finite number"),
        (0.0, 0.0, -DT, "dt: must be > 0"),
    ):
        with pytest.raises(ValueError, match=message):
            plant.step(tau1, tau4, dt)
    assert plant.state == state
    limit = plant.params.torque_limit
    plant.step(10.0 * limit, -10.0 * limit, DT)
    assert plant.commanded_torque == (limit, -limit)
    plant.step(1, -2, DT)  # integers are taken as floats
    assert plant.commanded_torque == (1.0, -2.0)


# -- tyre law -------------------------------------------------------------------------------

slips = st.floats(-5.0, 5.0, allow_nan=False)


def test_saturation_factor_is_continuous_across_the_series_switch() -> None:
    below = saturation_factor((SERIES_LIMIT * (1.0 - 1e-9)) ** 2)
    above = saturation_factor((SERIES_LIMIT * (1.0 + 1e-9)) ** 2)
    assert above == pytest.approx(below, rel=1e-14, abs=0.0)
    assert saturation_factor(0.0) == 1.0
    assert saturation_factor(4.0) == pytest.approx(math.tanh(2.0) / 2.0, rel=1e-15)


@settings(max_examples=200, deadline=None)
@given(
    slips,
    slips,
    st.one_of(st.just(0.0), st.floats(1e-6, 500.0)),  # physical loads: no subnormal numbers
    st.sampled_from(sorted(SURFACE_PRESETS)),
)
def test_tyre_force_is_bounded_dissipative_and_linear_near_zero(
    sx: float, sy: float, load: float, preset: str
) -> None:
    surface = SURFACE_PRESETS[preset]
    fx, fy = tyre_force(sx, sy, load, surface)
    assert math.hypot(fx, fy) <= surface.mu * load * (1.0 + 1e-12)  # friction circle
    assert fx * sx + fy * sy <= 0.0  # never supplies power
    small = 1e-6
    fx0, fy0 = tyre_force(small * sx, small * sy, load, surface)
    # tanh(u)/u = 1 - u^2/3 + ...: relative deviation from the linear law below (kappa v/mu)^2
    assert fx0 == pytest.approx(-load * surface.longitudinal_stiffness * small * sx, rel=1e-5)
    assert fy0 == pytest.approx(-load * surface.lateral_stiffness * small * sy, rel=1e-5)


def test_tyre_force_saturates_at_mu_n_for_large_slip() -> None:
    surface = SURFACE_PRESETS["ice"]
    fx, fy = tyre_force(3.0, 4.0, 100.0, surface)
    assert math.hypot(fx, fy) == pytest.approx(0.1 * 100.0, rel=1e-9)
    assert tyre_force(0.0, 0.0, 100.0, surface) == (0.0, 0.0)


# -- equations of motion --------------------------------------------------------------------

twist = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(twist, twist, twist, st.lists(twist, min_size=4, max_size=4), twist, twist, st.booleans())
def test_hot_path_matches_the_reference_contact_law(
    vx: float, vy: float, omega: float, slip: list[float], tau1: float, tau4: float, lift: bool
) -> None:
    params = PlantParameters.paper()
    physical = replace(PhysicalParameters.preset("grass"), com_height=0.25 if lift else 0.0)
    plant = PhysicalPlant(params, physical)
    state = list(plant.state)
    r = params.wheel_radius
    state[TWIST : TWIST + 3] = [vx, vy, omega]
    for i, wy in enumerate(params.wheel_y):
        state[WHEEL_RATE + i] = (vx - omega * wy - slip[i]) / r
    if lift:
        state[BASE_STATE_SIZE:] = [3.0 * vy, -2.0 * vx]
    rate = plant.dynamics.derivative(state, 10.0 * tau1, 10.0 * tau4)
    contacts = plant.dynamics.contacts(state)
    assert contacts.longitudinal_slip == pytest.approx(slip, abs=1e-12)
    fx, fy = contacts.longitudinal_force, contacts.lateral_force
    force = sum(
        np.array([fx[i], fy[i], params.wheel_x[i] * fy[i] - params.wheel_y[i] * fx[i]])
        for i in range(4)
    )
    mc = params.chassis_mass
    dx, dy = params.com_offset
    gyroscopic = mc * np.array(
        [-omega * vy - omega**2 * dx, omega * vx - omega**2 * dy, omega * (dx * vx + dy * vy)]
    )
    expected_twist = np.linalg.solve(plant.dynamics.mass_matrix, force - gyroscopic)
    assert rate[TWIST : TWIST + 3] == pytest.approx(expected_twist, rel=1e-9, abs=1e-9)
    torques = (10.0 * tau1, 0.0, 0.0, 10.0 * tau4)
    for i in range(4):
        spin = torques[i] - r * fx[i] + contacts.resistance_torque[i]
        assert rate[WHEEL_RATE + i] == pytest.approx(spin / params.wheel_inertia, abs=1e-8)
    assert sum(contacts.normal_load) == pytest.approx(mc * params.gravity)


def test_energy_balance_input_minus_dissipation() -> None:
    plant = PhysicalPlant(PlantParameters.paper(), PhysicalParameters.preset("grass"))
    plant.reset(0.0, 0.0, 0.3, vx=1.2, vy=0.1, omega=0.3)
    run(plant, lambda t: (15.0, -5.0), 0.2)
    before = plant.truth()
    h = 1e-5
    plant.step(15.0, -5.0, h)
    after = plant.truth()
    measured = (after.kinetic_energy - before.kinetic_energy) / h
    balance = 0.5 * (before.input_power + after.input_power) - 0.5 * (
        before.dissipated_power + after.dissipated_power
    )
    assert before.dissipated_power > 1.0
    assert measured == pytest.approx(balance, rel=1e-4)


# -- step-size bound --------------------------------------------------------------------------


def test_step_bound_is_computed_enforced_and_real() -> None:
    params, physical = PlantParameters.paper(), PhysicalParameters.preset("asphalt")
    plant = PhysicalPlant(params, physical)
    limit = plant.stable_step_limit_s
    assert plant.max_step_s == pytest.approx(DEFAULT_STEP_FRACTION * limit)
    assert PhysicalPlant(params, physical, max_step_s=limit).max_step_s == limit
    with pytest.raises(ValueError, match=r"max_step_s: .* exceeds the RK4 stability limit"):
        PhysicalPlant(params, physical, max_step_s=1.01 * limit)
    stiffer = physical.with_surface(
        replace(physical.surface, longitudinal_stiffness=40.0, lateral_stiffness=40.0)
    )
    assert PhysicalPlant(params, stiffer).stable_step_limit_s < 0.6 * limit

    def growth(h: float) -> float:
        """Amplification of a tiny at-rest slip perturbation over 400 plain RK4 steps."""
        state = list(plant.state)
        state[WHEEL_RATE] = state[WHEEL_RATE + 3] = 1e-6
        start = math.hypot(*state[TWIST:BASE_STATE_SIZE])

        def rate(s: object) -> list[float]:
            return plant.dynamics.derivative(s, 0.0, 0.0)  # type: ignore[arg-type]

        for _ in range(400):
            state = rk4_step(rate, state, h)
        return math.hypot(*state[TWIST:BASE_STATE_SIZE]) / start

    assert growth(0.97 * limit) < 1.0
    assert growth(1.05 * limit) > 1e3


def test_load_transfer_moves_load_rearward_and_tightens_the_bound() -> None:
    params = PlantParameters.paper()
    flat = PhysicalParameters.preset("asphalt")
    tall = replace(flat, com_height=0.3)
    static = PhysicalPlant(params, flat)
    moving = PhysicalPlant(params, tall)
    assert moving.stable_step_limit_s <= static.stable_step_limit_s
    assert moving.truth().normal_load == pytest.approx(params.static_normal_loads(), abs=1e-12)
    run(static, lambda t: (20.0, 20.0), 0.5)
    run(moving, lambda t: (20.0, 20.0), 0.5)
    assert static.truth().normal_load == params.static_normal_loads()
    loads = moving.truth().normal_load
    static_loads = params.static_normal_loads()
    assert sum(loads) == pytest.approx(sum(static_loads))
    forward_acceleration = moving.state[BASE_STATE_SIZE]
    assert forward_acceleration > 1.0
    rear_gain = loads[1] + loads[2] - static_loads[1] - static_loads[2]
    wheel_base = params.wheel_x[0] - params.wheel_x[1]
    expected = params.chassis_mass * forward_acceleration * 0.3 / wheel_base
    assert rear_gain == pytest.approx(expected, rel=1e-6)


# -- motors -----------------------------------------------------------------------------------


def test_motor_torque_is_limited_and_lags_exactly_first_order() -> None:
    params = PlantParameters.paper()
    plant = PhysicalPlant(params, PhysicalParameters.preset("asphalt"))
    tm = plant.physical.motor_time_constant_s
    plant.step(10.0, -500.0, tm)
    applied1, applied4 = plant.applied_torque
    assert plant.commanded_torque == (10.0, -params.torque_limit)
    assert applied1 == pytest.approx(10.0 * (1.0 - math.exp(-1.0)), rel=1e-12)
    assert applied4 == pytest.approx(-params.torque_limit * (1.0 - math.exp(-1.0)), rel=1e-12)
    split = PhysicalPlant(params, PhysicalParameters.preset("asphalt"))
    for _ in range(5):
        split.step(10.0, -500.0, tm / 5)
    assert split.applied_torque == pytest.approx(plant.applied_torque, rel=1e-12)
    assert plant.truth().torque == plant.applied_torque
    instant = PhysicalPlant(params, replace(plant.physical, motor_time_constant_s=0.0))
    instant.step(7.0, 60.0, DT)
    assert instant.applied_torque == (7.0, params.torque_limit)


# -- rest, decay, creep -----------------------------------------------------------------------


def test_at_rest_with_zero_torque_nothing_moves_at_all() -> None:
    plant = PhysicalPlant(PlantParameters.paper(), PhysicalParameters.preset("ice"))
    plant.reset(1.0, -2.0, 0.7)
    start = plant.state
    run(plant, lambda t: (0.0, 0.0), 10.0)
    assert plant.state == start


@pytest.mark.parametrize("preset", ["asphalt", "grass"])
def test_coasting_platform_loses_energy_monotonically_stops_and_does_not_creep(
    preset: str,
) -> None:
    plant = PhysicalPlant(PlantParameters.paper(), PhysicalParameters.preset(preset))
    plant.reset(0.0, 0.0, 0.5, vx=1.5, vy=0.1, omega=0.4)
    energy = plant.kinetic_energy()
    assert energy > 30.0
    stopped_at = None
    while plant.time < 15.0:
        plant.step(0.0, 0.0, DT)
        now = plant.kinetic_energy()
        assert now <= energy
        energy = now
        truth = plant.truth()
        if stopped_at is None and math.hypot(truth.vx, truth.vy) < 1e-3 > abs(truth.omega):
            stopped_at = (truth.x, truth.y, truth.phi)
            run(plant, lambda t: (0.0, 0.0), 10.0)
            break
    assert stopped_at is not None, "the platform never stopped"
    truth = plant.truth()
    assert math.hypot(truth.x - stopped_at[0], truth.y - stopped_at[1]) < 1e-3
    assert abs(truth.phi - stopped_at[2]) < 1e-3
    assert truth.kinetic_energy < 1e-12


# -- traction ---------------------------------------------------------------------------------


def test_straight_run_below_the_traction_limit_barely_slips() -> None:
    params = symmetric_platform()
    physical = PhysicalParameters.preset("asphalt")
    plant = PhysicalPlant(params, physical)
    run(plant, lambda t: (3.0, 3.0), 3.0)
    truth = plant.truth()
    assert truth.vx > 1.4
    assert abs(truth.y) < 1e-9 and abs(truth.phi) < 1e-9  # symmetric: straight
    for slip, force, load in zip(
        truth.longitudinal_slip, truth.longitudinal_force, truth.normal_load, strict=True
    ):
        assert abs(slip) < 0.005 * truth.vx  # under 0.5 % slip ratio
        # linear tyre region: v_sx = -Fx / (kappa N)
        assert slip == pytest.approx(-force / (20.0 * load), rel=0.02)
    driven = truth.longitudinal_force[0] + truth.longitudinal_force[3]
    assert driven < 2.0 * 3.0 / params.wheel_radius < 0.3 * (0.9 * sum(truth.normal_load))


def test_torque_above_the_traction_limit_on_ice_spins_the_wheels() -> None:
    params = symmetric_platform()
    physical = PhysicalParameters.preset("ice")
    plant = PhysicalPlant(params, physical)
    loads = params.static_normal_loads()
    torque = 10.0
    assert torque > 0.1 * loads[0] * params.wheel_radius  # above what ice can transmit
    run(plant, lambda t: (torque, torque), 1.0)
    early = plant.truth()
    run(plant, lambda t: (torque, torque), 1.0)
    late = plant.truth()
    assert -late.longitudinal_slip[0] > -early.longitudinal_slip[0] > 5.0  # spinning up
    assert abs(late.longitudinal_slip[1]) < 0.01  # the free wheels keep rolling
    acceleration = (late.vx - early.vx) / 1.0
    r, iw, surface = params.wheel_radius, params.wheel_inertia, physical.surface
    free_wheel_rate = 0.5 * (early.vx + late.vx) / r
    resistance = (
        surface.rolling_resistance * (loads[1] + loads[2])
        + 2.0 * (physical.bearing_coulomb + physical.bearing_viscous * free_wheel_rate) / r
    )
    traction = surface.mu * (loads[0] + loads[3])
    predicted = (traction - resistance) / (params.chassis_mass + 2.0 * iw / r**2)
    assert acceleration == pytest.approx(predicted, rel=0.01)
    front_share = (loads[0] + loads[3]) / sum(loads)
    assert acceleration == pytest.approx(0.1 * params.gravity * front_share, rel=0.15)


# -- the ideal plant as the high-friction limit ------------------------------------------------


def sine_profile(t: float) -> tuple[float, float]:
    return 4.0 + 2.0 * math.sin(0.7 * t), 4.0 - 2.0 * math.sin(0.7 * t)


def ideal_gap(stiffness: float, duration: float = 10.0) -> tuple[float, float]:
    """Position (m) and heading (rad) difference after ``duration`` between the physical plant
    on asphalt with slip stiffness ``stiffness`` and the ideal S = 1234 plant with the same
    lateral law (tanh of scale mu/kappa_y, no viscous term)."""
    surface = replace(
        SURFACE_PRESETS["asphalt"], longitudinal_stiffness=stiffness, lateral_stiffness=stiffness
    )
    physical = PhysicalPlant(PlantParameters.paper(), ideal_motor(surface))
    ground = SurfaceParameters(
        surface.mu, 0.0, surface.lateral_saturation_slip, surface.rolling_resistance
    )
    ideal = IdealPlant(PlantParameters.paper(ground), "1234", max_step_s=1e-3)
    run(physical, sine_profile, duration)
    run(ideal, sine_profile, duration)
    p, i = physical.truth(), ideal.truth()
    assert math.hypot(i.x, i.y) > 30.0  # the run covered ground
    return math.hypot(p.x - i.x, p.y - i.y), abs(p.phi - i.phi)


def test_high_friction_physical_plant_approaches_the_ideal_plant() -> None:
    gap, heading = ideal_gap(20.0)  # the asphalt preset
    assert gap < 0.015 and heading < 2e-4
    stiffer_gap, stiffer_heading = ideal_gap(60.0)
    assert stiffer_gap < gap / 2.5 and stiffer_heading < heading / 2.5  # O(1/kappa)


# -- determinism and symmetry -------------------------------------------------------------------


def test_same_inputs_give_bit_identical_states() -> None:
    def profile(t: float) -> tuple[float, float]:
        return 30.0 * math.sin(3.0 * t), 25.0 * math.cos(2.0 * t)

    physical = replace(PhysicalParameters.preset("grass"), com_height=0.2)
    first = PhysicalPlant(PlantParameters.paper(), physical)
    second = PhysicalPlant(PlantParameters.paper(), physical)
    for plant in (first, second):
        plant.reset(1.0, 2.0, 0.3, vx=0.5)
        run(plant, profile, 1.0)
    assert first.state == second.state
    assert first.applied_torque == second.applied_torque


def test_mirror_image_motion_under_swapped_torques() -> None:
    params = PlantParameters.paper()
    physical = replace(PhysicalParameters.preset("grass"), com_height=0.2)
    plant = PhysicalPlant(params, physical)
    mirror = PhysicalPlant(params.mirrored(), physical)
    plant.reset(0.5, 0.3, 0.2, vx=0.4, vy=0.05, omega=0.3)
    mirror.reset(0.5, -0.3, -0.2, vx=0.4, vy=-0.05, omega=-0.3)

    def profile(t: float) -> tuple[float, float]:
        return 25.0 + 10.0 * math.sin(2.0 * t), -15.0

    run(plant, profile, 2.0)
    run(mirror, lambda t: profile(t)[::-1], 2.0)  # type: ignore[arg-type,return-value]
    a, b = plant.truth(), mirror.truth()
    assert abs(a.phi - 0.2) > 0.5  # it did turn
    assert (b.x, b.y, b.phi) == pytest.approx((a.x, -a.y, -a.phi), abs=1e-9)
    assert (b.vx, b.vy, b.omega) == pytest.approx((a.vx, -a.vy, -a.omega), abs=1e-9)
    assert b.wheel_rate == pytest.approx(a.wheel_rate[::-1], abs=1e-8)
    assert b.normal_load == pytest.approx(a.normal_load[::-1], abs=1e-8)


def test_truth_fields_without_constraints() -> None:
    plant = PhysicalPlant(PlantParameters.paper(), PhysicalParameters.preset("asphalt"))
    plant.reset(0.0, 0.0, 0.0, vx=1.0)
    plant.step(5.0, 5.0, DT)
    truth = plant.truth()
    assert truth.constraint_residual == 0.0 and truth.multipliers == ()
    assert truth.time == DT and truth.torque == plant.applied_torque
    assert plant.q.shape == (7,) and plant.qdot.shape == (7,)
    assert plant.qdot[0] == pytest.approx(truth.vx) and plant.q[3] == truth.wheel_angle[0]
    assert truth.kinetic_energy == pytest.approx(plant.kinetic_energy())
