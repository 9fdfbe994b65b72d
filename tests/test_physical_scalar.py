"""The generated scalar RK4 of the physical plant against the reference list path: the same
floats, for every surface, with and without load transfer, instant and lagged motors."""

from __future__ import annotations

import random
from dataclasses import replace

import pytest

from sim_bus.parameters import PlantParameters
from sim_bus.physical_parameters import PhysicalParameters
from sim_bus.plant.physical import PhysicalPlant


@pytest.mark.parametrize("preset", ["asphalt", "grass", "ice"])
@pytest.mark.parametrize("com_height", [0.0, 0.3])
@pytest.mark.parametrize("motor_time_constant_s", [0.0, 0.01])
def test_scalar_period_gives_the_reference_trajectory_float_for_float(
    preset: str, com_height: float, motor_time_constant_s: float
) -> None:
    physical = replace(
        PhysicalParameters.preset(preset),
        com_height=com_height,
        motor_time_constant_s=motor_time_constant_s,
    )
    fast = PhysicalPlant(PlantParameters.paper(), physical)
    reference = PhysicalPlant(PlantParameters.paper(), physical, integrator="reference")
    assert (fast.integrator, reference.integrator) == ("scalar", "reference")
    for plant in (fast, reference):
        plant.reset(0.1, -0.2, 0.3, vx=1.0, vy=0.05, omega=0.4)
    rng = random.Random(7)
    for _ in range(600):  # saturating torques and odd periods: slip, spin, several substeps
        tau1, tau4, dt = rng.uniform(-60, 60), rng.uniform(-60, 60), rng.uniform(1e-4, 5e-3)
        fast.step(tau1, tau4, dt)
        reference.step(tau1, tau4, dt)
    assert fast.state == reference.state
    assert fast.applied_torque == reference.applied_torque
    assert fast.time == reference.time
    _assert_truth_matches_the_reference(fast.truth(), reference.truth())


_ROUNDED = ("longitudinal_force", "lateral_force", "rolling_torque")
_ROUNDED_SCALARS = ("kinetic_energy", "dissipated_power")


def _assert_truth_matches_the_reference(light, full) -> None:
    """The scalar plant's truth reuses the RK4's last contact evaluation (the derivative's
    operation order: -N*g*kx*v_sx against the tyre law's -mu*N*g*(kx/mu)*v_sx): its forces,
    spin torques and energies agree with the reference to rounding; every state, slip, load and
    torque field is the same float."""
    for name in _ROUNDED:
        assert getattr(light, name) == pytest.approx(getattr(full, name), rel=1e-12, abs=1e-12)
    for name in _ROUNDED_SCALARS:
        assert getattr(light, name) == pytest.approx(getattr(full, name), rel=1e-12, abs=1e-12)
    exact = {name: getattr(full, name) for name in (*_ROUNDED, *_ROUNDED_SCALARS)}
    assert replace(light, **exact) == full


@pytest.mark.parametrize("com_height", [0.0, 0.3])
def test_truth_right_after_a_reset_and_after_steps_matches_the_reference(com_height) -> None:
    physical = replace(PhysicalParameters.preset("grass"), com_height=com_height)
    fast = PhysicalPlant(PlantParameters.paper(), physical)
    reference = PhysicalPlant(PlantParameters.paper(), physical, integrator="reference")
    for plant in (fast, reference):
        plant.reset(0.1, -0.2, 0.3, vx=1.2, vy=-0.1, omega=0.7)
    _assert_truth_matches_the_reference(fast.truth(), reference.truth())
    for k in range(50):
        for plant in (fast, reference):
            plant.step(30.0 - k, -20.0 + k, 0.002)
        _assert_truth_matches_the_reference(fast.truth(), reference.truth())
        assert fast.state == reference.state
    assert fast.truth().lateral_force != (0.0, 0.0, 0.0, 0.0)  # the comparison has content


def test_a_reset_between_steps_drops_the_reused_first_stage() -> None:
    physical = PhysicalParameters.preset("asphalt")
    fast = PhysicalPlant(PlantParameters.paper(), physical)
    reference = PhysicalPlant(PlantParameters.paper(), physical, integrator="reference")
    for plant in (fast, reference):
        plant.reset(0.0, 0.0, 0.0, vx=1.0)
        plant.step(10.0, 10.0, 0.002)
        plant.reset(1.0, 2.0, 0.5, vx=-0.5, omega=0.3)
        plant.step(-5.0, 12.0, 0.002)
    assert fast.state == reference.state
    _assert_truth_matches_the_reference(fast.truth(), reference.truth())


def test_unknown_integrator_is_refused() -> None:
    with pytest.raises(ValueError, match="integrator: must be one of"):
        PhysicalPlant(
            PlantParameters.paper(), PhysicalParameters.preset("asphalt"), integrator="euler"
        )


@pytest.mark.parametrize("com_height", [0.0, 0.3])
def test_jitted_period_gives_the_scalar_trajectory_to_1e_9(tmp_path, monkeypatch, com_height):
    pytest.importorskip("numba")
    monkeypatch.setenv("SSMP_JIT_CACHE_DIR", str(tmp_path))
    physical = replace(PhysicalParameters.preset("grass"), com_height=com_height)
    jit = PhysicalPlant(PlantParameters.paper(), physical, integrator="jit")
    scalar = PhysicalPlant(PlantParameters.paper(), physical)
    for plant in (jit, scalar):
        plant.reset(0.1, -0.2, 0.3, vx=1.0, vy=0.05, omega=0.4)
    rng = random.Random(11)
    for _ in range(2000):
        tau1, tau4 = rng.uniform(-60, 60), rng.uniform(-60, 60)
        jit.step(tau1, tau4, 0.002)
        scalar.step(tau1, tau4, 0.002)
        assert max(abs(a - b) for a, b in zip(jit.state, scalar.state, strict=True)) <= 1e-9
    assert jit.applied_torque == pytest.approx(scalar.applied_torque, abs=1e-9)
    assert list(tmp_path.glob("ssmp_physical_*.py"))  # the source numba caches against


def test_jit_without_numba_names_the_extra(monkeypatch) -> None:
    import sim_bus.plant.physical_jit as physical_jit

    monkeypatch.setattr(physical_jit, "jit_available", lambda: False)
    with pytest.raises(ValueError, match=r"integrator: .*pip install 'ssmp\[fast\]'"):
        PhysicalPlant(
            PlantParameters.paper(), PhysicalParameters.preset("asphalt"), integrator="jit"
        )


def test_tanh_is_exactly_one_from_the_saturation_point_the_generated_code_assumes() -> None:
    """The generated RK4 writes tanh(x) = +-1.0 for |x| >= TANH_SATURATION instead of calling
    math.tanh: that must be the float math.tanh returns there on this platform."""
    import math

    from sim_bus.plant.physical_scalar import TANH_SATURATION

    rng = random.Random(3)
    points = [TANH_SATURATION, math.nextafter(TANH_SATURATION, math.inf), 1e3, 1e308, math.inf]
    points += [TANH_SATURATION * (1.0 + rng.random() * 100.0) for _ in range(10_000)]
    for x in points:
        assert math.tanh(x) == 1.0
        assert math.tanh(-x) == -1.0
    assert math.tanh(1.0) != 1.0  # below saturation the call is needed
