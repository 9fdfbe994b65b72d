"""The generated scalar RK4 of the ideal plant against the reference path: the same floats for
every constraint set, with and without rolling resistance."""

from __future__ import annotations

import random
from dataclasses import replace

import pytest

from sim_bus.parameters import PlantParameters
from sim_bus.plant.ideal import IdealPlant


@pytest.mark.parametrize("constraint_set", ["1234", "124", "134", "14", "23", "1"])
@pytest.mark.parametrize("rolling", [True, False])
def test_scalar_period_gives_the_reference_trajectory_float_for_float(
    constraint_set: str, rolling: bool
) -> None:
    params = PlantParameters.paper()
    if not rolling:
        params = replace(params, surface=replace(params.surface, rolling_resistance=0.0))
    fast = IdealPlant(params, constraint_set)
    reference = IdealPlant(params, constraint_set, integrator="reference")
    assert (fast.integrator, reference.integrator) == ("scalar", "reference")
    for plant in (fast, reference):
        plant.reset(0.3, -0.1, 0.2, vx=0.8, vy=0.02, omega=0.3)
    rng = random.Random(5)
    for _ in range(500):
        tau1, tau4, dt = rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(1e-4, 4e-3)
        fast.step(tau1, tau4, dt)
        reference.step(tau1, tau4, dt)
    assert fast._state == reference._state
    assert fast.truth() == reference.truth()


def test_unknown_integrator_is_refused() -> None:
    with pytest.raises(ValueError, match="integrator: must be one of"):
        IdealPlant(PlantParameters.paper(), "1234", integrator="euler")


@pytest.mark.parametrize("constraint_set", ["1234", "124", "14", "23"])
def test_generated_derivative_is_the_reference_derivative_on_random_states(constraint_set) -> None:
    from sim_bus.plant.ideal_scalar import compile_derivative

    plant = IdealPlant(PlantParameters.paper(), constraint_set, integrator="reference")
    dynamics = plant._dynamics
    derivative = compile_derivative(dynamics)
    rng = random.Random(9)
    for _ in range(200):
        state = [rng.uniform(-3.0, 3.0) for _ in plant._state]
        tau1, tau4 = rng.uniform(-40, 40), rng.uniform(-40, 40)
        assert derivative(state, tau1, tau4) == dynamics.derivative(state, tau1, tau4)


@pytest.mark.parametrize("constraint_set", ["1234", "124", "23", "1"])
@pytest.mark.parametrize("rolling", [True, False])
def test_generated_truth_is_the_reference_truth_at_every_step(
    constraint_set: str, rolling: bool
) -> None:
    """The generated truth_at (inlined derivative, literal parameters) against the reference
    truth after each period: every field the same float, signed zeros included (repr)."""
    params = PlantParameters.paper()
    if not rolling:
        params = replace(params, surface=replace(params.surface, rolling_resistance=0.0))
    fast = IdealPlant(params, constraint_set)
    reference = IdealPlant(params, constraint_set, integrator="reference")
    for plant in (fast, reference):
        plant.reset(0.3, -0.1, 0.2, vx=0.8, vy=0.02, omega=0.3)
    assert repr(fast.truth()) == repr(reference.truth())
    rng = random.Random(13)
    for _ in range(150):
        tau1, tau4 = rng.uniform(-40, 40), rng.uniform(-40, 40)
        fast.step(tau1, tau4, 0.002)
        reference.step(tau1, tau4, 0.002)
        assert repr(fast.truth()) == repr(reference.truth())
    truth = fast.truth()
    assert truth.multipliers and truth.dissipated_power != 0.0  # the comparison has content
    for plant in (fast, reference):
        plant.reset(0.0, 0.0, 0.0)  # exact rest: zeros of either sign must agree too
    assert repr(fast.truth()) == repr(reference.truth())
