"""The generated law against the general one: same outputs and states on random ticks, for every
constraint set the config accepts and every switch of ControllerSettings that changes the law."""

from __future__ import annotations

import itertools
import re
from dataclasses import fields

import numpy as np
import pytest

from firmware_py.config import (
    ConfigError,
    controller_settings,
    load_config,
    platform_parameters,
    settings_of,
)
from firmware_py.control.factitious import DynamicGains
from firmware_py.control.factory import build_controller
from firmware_py.control.generated import CONTROLLER_LAWS, GeneratedTrackingController
from firmware_py.control.governor import GovernorSettings
from firmware_py.control.ground_estimation import GroundEstimationSettings
from firmware_py.control.samson import Pose, SamsonGains
from firmware_py.control.tracking import (
    ControllerSettings,
    ControllerState,
    ControlOutput,
    Measurement,
    TrackingController,
)
from firmware_py.control.traction import TractionSettings
from firmware_py.model.constraint_set import ConstraintSet, all_constraint_sets
from firmware_py.model.feasibility import InfeasibleConstraintSet, require_feasible
from firmware_py.model.parameters import GroundModel
from firmware_py.slot_constructor import slot_constructor
from firmware_py.trajectory.base import TrajectorySample

RTOL = 1e-9
BASE = platform_parameters(load_config())
GROUNDS = {
    "default": BASE.ground,
    "viscous+rolling": GroundModel(0.3, 4.0, 0.05, 0.02),
    "frictionless": GroundModel(0.0, 0.0, 0.09, 0.0),
}


def _feasible_sets() -> list[str]:
    labels = []
    for s in all_constraint_sets():
        try:
            require_feasible(BASE, s)
        except InfeasibleConstraintSet:
            continue
        labels.append(s.label)
    return labels


FEASIBLE = _feasible_sets()
SWITCHES = list(itertools.product((False, True), repeat=6))


def _settings(label: str, switches: tuple[bool, ...]) -> ControllerSettings:
    slip, rate, clip, traction, ground, count = switches
    return ControllerSettings(
        constraint_set=ConstraintSet.parse(label),
        samson=SamsonGains(1.0, 0.5, 0.5),
        dynamic=DynamicGains((20.0, 25.0), 15.0),
        rate_hz=500.0,
        slip_compensation=slip,
        sideslip_rate=rate,
        clip_feedback=clip,
        traction=TractionSettings(enabled=traction, proportional_gain=50.0),
        governor=GovernorSettings(enabled=True, count_torque_limit=count),
        ground_estimation=GroundEstimationSettings(enabled=ground, rolling_bounds=(0.0, 0.1)),
    )


def _close(a: object, b: object, what: str) -> None:
    if a is None or b is None:
        assert a is b, what
        return
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    assert x.shape == y.shape, what
    scale = max(1.0, float(np.max(np.abs(x)))) if x.size else 1.0
    # Relative to the largest entry: u_v ≈ 0 and errors near 0 are round-off of larger terms.
    assert np.all(np.abs(x - y) <= RTOL * scale), f"{what}: {x} != {y}"


def _compare(general: ControlOutput, fast: ControlOutput) -> None:
    """Every field of the output (a field added to ControlOutput is compared too)."""
    for f in fields(general):
        a, b = getattr(general, f.name), getattr(fast, f.name)
        if f.name in ("kinematic", "dynamic"):
            assert a is not None and b is not None and type(a) is type(b)
            for g in fields(a):
                _close(getattr(a, g.name), getattr(b, g.name), f"{f.name}.{g.name}")
        elif isinstance(a, bool):
            assert a is b or a == b, f.name
        else:
            _close(a, b, f.name)


def _compare_state(general: ControllerState, fast: ControllerState) -> None:
    for f in fields(general):
        _close(getattr(general, f.name), getattr(fast, f.name), f.name)


def _random_tick(rng: np.random.Generator) -> tuple[Measurement, TrajectorySample]:
    pose = Pose(*(float(v) for v in rng.normal(0.0, 0.3, 3)))
    nu = rng.normal(0.0, 1.0, 7)
    nu[3:] = nu[0] / 0.254 + rng.normal(0.0, 2.0, 4)  # wheel rates near rolling, with slip
    desired = TrajectorySample(
        0.0, *(float(v) for v in rng.normal(0.0, 0.3, 3)), *rng.normal(0, 1, 4)
    )
    return Measurement(pose, nu), desired


@pytest.mark.parametrize("label", FEASIBLE)
@pytest.mark.parametrize("ground", sorted(GROUNDS))
def test_generated_law_matches_the_general_law_on_random_states(label: str, ground: str) -> None:
    params = BASE.with_ground(GROUNDS[ground])
    rng = np.random.default_rng([*map(ord, label + ground)])
    traction_limited = 0  # ticks that took the low-speed second solve of a traction bound
    for switches in SWITCHES:
        settings = _settings(label, switches)
        general = TrackingController(params, settings)
        fast = GeneratedTrackingController(params, settings)
        state_g = state_f = ControllerState()
        for _ in range(6):
            measurement, desired = _random_tick(rng)
            next_g, out_g = general.step(state_g, measurement, desired)
            next_f, out_f = fast.step(state_f, measurement, desired)
            _compare(out_g, out_f)
            _compare_state(next_g, next_f)
            state_g, state_f = next_g, next_f
            traction_limited += out_g.traction_limited
    assert traction_limited > 0


def test_clipping_and_its_feedback_are_exercised() -> None:
    """The random ticks above reach the torque clip (else clip_feedback would be untested)."""
    settings = _settings("1234", (False, False, True, False, False, False))
    fast = GeneratedTrackingController(BASE, settings)
    rng = np.random.default_rng(3)
    clipped = 0
    for _ in range(50):
        measurement, desired = _random_tick(rng)
        clipped += fast.step(ControllerState(), measurement, desired)[1].saturated
    assert 0 < clipped < 50


def test_generated_source_folds_the_constants_and_drops_zero_terms() -> None:
    fast = GeneratedTrackingController(BASE, _settings("1234", (False,) * 6))
    source = fast.code.source
    assert "np." not in source and "@" not in source
    kd_extra = repr(15.0)
    assert f"{kd_extra} * er2" in source  # the factitious gain of η3, as a literal
    assert re.search(r"(?<![\d.])0\.0 \*", source) is None  # no term with a zero coefficient


def test_the_config_selects_the_generated_law_by_default() -> None:
    cfg = load_config()
    built = build_controller(settings_of(cfg).controller, BASE, _cfg_settings(cfg))
    assert isinstance(built, GeneratedTrackingController)
    general = load_config(overrides={"controller": {"law": "general"}})
    built = build_controller(settings_of(general).controller, BASE, _cfg_settings(general))
    assert type(built) is TrackingController


def test_an_unknown_law_is_a_one_line_config_error() -> None:
    with pytest.raises(ConfigError, match=r"controller\.law"):
        load_config(overrides={"controller": {"law": "fast"}})


def test_slot_constructor_builds_equal_objects_and_refuses_post_init() -> None:
    make = slot_constructor(ControllerState)
    state = ControllerState(np.zeros(1), None, None, None, 0.1, 0.2)
    built = make(state.extra_ref, None, None, None, 0.1, 0.2)
    assert built == state and type(built) is ControllerState
    assert make(extra_ref=state.extra_ref, sideslip=0.1) == ControllerState(
        state.extra_ref, sideslip=0.1
    )  # plain defaults apply to fields left out
    with pytest.raises(TypeError, match="__post_init__"):
        slot_constructor(SamsonGains)


def test_the_config_offers_exactly_the_laws_the_factory_knows() -> None:
    from firmware_py.config import SCHEMA

    assert SCHEMA["controller"]["law"].choices == CONTROLLER_LAWS


def _cfg_settings(cfg: dict) -> ControllerSettings:
    return controller_settings(cfg)


def test_settings_fields_are_all_covered() -> None:
    """A new ControllerSettings switch must be added to SWITCHES above (or this test fails)."""
    covered = {
        "constraint_set",
        "samson",
        "dynamic",
        "rate_hz",
        "slip_compensation",
        "sideslip_rate",
        "clip_feedback",
        "traction",
        "governor",
        "ground_estimation",
    }
    assert {f.name for f in fields(ControllerSettings)} == covered


@pytest.mark.parametrize("heading_error", [0.0, 5e-5, -5e-5, 2e-4])
@pytest.mark.parametrize("slip_compensation", [False, True])
def test_small_heading_errors_take_the_same_sinc_branch(
    heading_error: float, slip_compensation: bool
) -> None:
    """|eφ| < 1e-4 uses sinc's series in both laws (random states almost never reach it)."""
    settings = _settings("1234", (slip_compensation, False, False, False, False, False))
    general = TrackingController(BASE, settings)
    fast = GeneratedTrackingController(BASE, settings)
    nu = np.array([0.5, 0.0, 0.05, 2.0, 2.0, 2.0, 2.0])  # vy = 0: β = 0 on the first tick
    measurement = Measurement(Pose(0.1, -0.02, 0.3), nu)
    desired = TrajectorySample(0.0, 0.12, 0.0, 0.3 + heading_error, 0.6, 0.05, 0.1, 0.01)
    _, out_g = general.step(ControllerState(), measurement, desired)
    _, out_f = fast.step(ControllerState(), measurement, desired)
    assert out_g.kinematic.ephi == out_f.kinematic.ephi
    assert abs(out_f.kinematic.ephi) == pytest.approx(abs(heading_error), abs=1e-12)
    _compare(out_g, out_f)
