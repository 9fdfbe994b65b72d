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
    light, full = fast.truth(), reference.truth()
    assert light.kinetic_energy == pytest.approx(full.kinetic_energy, rel=1e-13)
    assert replace(light, kinetic_energy=0.0) == replace(full, kinetic_energy=0.0)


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
