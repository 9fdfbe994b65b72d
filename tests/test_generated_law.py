"""The generated law against the general one: same outputs and states on random ticks, for every
constraint set the config accepts and every switch of ControllerSettings that changes the law."""

from __future__ import annotations

import itertools
import math
import pickle
import re
from collections.abc import Callable
from dataclasses import FrozenInstanceError, fields, replace
from typing import Any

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
from firmware_py.control.generated_tick import _construct
from firmware_py.control.generated_traction import (
    bound_lines,
    direction_keeping_lines,
    next_caps_lines,
)
from firmware_py.control.governor import GovernorSettings
from firmware_py.control.ground_estimation import GroundEstimationSettings
from firmware_py.control.samson import Pose, SamsonGains
from firmware_py.control.tracking import (
    DIRECTION_KEEPING_SPEED,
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


def _gentle_tick(rng: np.random.Generator) -> tuple[Measurement, TrajectorySample]:
    """Driving at about 0.6 m/s close to the reference: torques below the limit, so the ground
    estimator updates (on the wild ticks of :func:`_random_tick` the torque is mostly clipped)."""
    pose = Pose(*(float(v) for v in rng.normal(0.0, 0.01, 3)))
    nu = rng.normal(0.0, 0.01, 7)
    nu[0] += 0.6
    nu[3:] = nu[0] / 0.254 + rng.normal(0.0, 0.05, 4)
    desired = TrajectorySample(
        0.0, *(float(v) for v in rng.normal(0.0, 0.01, 3)), 0.6, *rng.normal(0, 0.01, 3)
    )
    return Measurement(pose, nu), desired


@pytest.mark.parametrize("label", FEASIBLE)
@pytest.mark.parametrize("ground", sorted(GROUNDS))
def test_generated_law_matches_the_general_law_on_random_states(label: str, ground: str) -> None:
    params = BASE.with_ground(GROUNDS[ground])
    rng = np.random.default_rng([*map(ord, label + ground)])
    # Branches the random ticks must reach (else a switch's generated code would go untested):
    # the traction bound's second solve at low speed (mostly one factor) and at speed (mostly
    # per wheel), the ground update both done and frozen, the heading term of the usage deciding.
    reached = dict.fromkeys(
        ("second solve slow", "second solve fast", "ground updated", "ground frozen", "heading"), 0
    )
    for switches in SWITCHES:
        settings = _settings(label, switches)
        general = TrackingController(params, settings)
        fast = GeneratedTrackingController(params, settings)
        state_g = state_f = ControllerState()
        for tick in range(6):
            measurement, desired = (_gentle_tick if tick % 3 == 2 else _random_tick)(rng)
            next_g, out_g = general.step(state_g, measurement, desired)
            next_f, out_f = fast.step(state_f, measurement, desired)
            _compare(out_g, out_f)
            _compare_state(next_g, next_f)
            vx = float(measurement.body_velocity[0])
            if out_g.traction_limited:
                slow = abs(vx) < DIRECTION_KEEPING_SPEED
                reached["second solve slow" if slow else "second solve fast"] += 1
            if next_g.ground_estimate is not None:
                frozen = tuple(next_g.ground_estimate.tolist()) == out_g.ground_estimate
                reached["ground frozen" if frozen else "ground updated"] += 1
            heading = abs(math.remainder(measurement.pose.phi - desired.phi, 2.0 * math.pi))
            reached["heading"] += out_g.limit_usage == heading / settings.governor.heading_tolerance
            state_g, state_f = next_g, next_f
    assert all(reached.values()), reached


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


def _block(arguments: str, lines: list[str], results: str) -> Callable[..., tuple[float, ...]]:
    namespace: dict[str, Any] = {}
    source = f"def block({arguments}):\n" + "\n".join(lines) + f"\n    return {results}\n"
    exec(compile(source, "<traction block>", "exec"), namespace)
    return namespace["block"]


def test_the_generated_traction_blocks_are_the_general_limiter_to_the_last_digit() -> None:
    """Bound, next bounds and direction-keeping bounds equal (==, not approximately) the numpy
    limiter's and the controller's: the blocks transcribe traction.py's operations in order."""
    settings = _settings("1234", (False, False, False, True, False, False))
    controller = TrackingController(BASE, settings)
    limiter = controller.traction
    assert limiter is not None
    bound = _block("vx, omega, w1, w4, c1, c4", bound_lines(limiter), "b1, b4, m1, m4, slip_usage")
    next_caps = _block("c1, c4, m1, m4, t1, t4", next_caps_lines(limiter, ("t1", "t4")), "n1, n4")
    keeping = _block(
        "t1, t4, b1, b4, vx", direction_keeping_lines(limiter, ("t1", "t4"), "vx"), "dk1, dk4"
    )
    rng = np.random.default_rng(16)
    for _ in range(300):
        nu = rng.normal(0.0, 1.0, 7)
        nu[3:] = nu[0] / 0.254 + rng.normal(0.0, 1.0, 4)
        caps = rng.uniform(-5.0, 45.0, 2)
        applied = rng.normal(0.0, 30.0, 2)
        check = limiter.bound(caps, nu)
        b1, b4, m1, m4, usage = bound(nu[0], nu[2], nu[3], nu[6], *caps.tolist())
        assert (b1, b4, m1, m4, usage) == (*check.bound, *check.margin, check.usage)
        assert next_caps(*caps, m1, m4, *applied) == tuple(limiter.next_caps(caps, check, applied))
        kept = controller._direction_keeping_bound(applied, check.bound, float(nu[0]))
        assert kept is not None
        assert keeping(*applied, b1, b4, nu[0]) == tuple(kept)


def test_the_generated_step_reads_the_general_laws_state() -> None:
    """A state holding vectors (as the general law and callers build it) gives exactly what the
    generated law's own tuple state gives."""
    settings = _settings("14", (True, True, True, True, True, False))
    fast = GeneratedTrackingController(BASE, settings)
    rng = np.random.default_rng(7)
    state = ControllerState()
    for _ in range(3):
        state, _ = fast.step(state, *_gentle_tick(rng))
    assert isinstance(state.extra_ref, tuple) and isinstance(state.traction_caps, tuple)
    as_vectors = ControllerState(
        np.array(state.extra_ref),
        traction_caps=np.array(state.traction_caps),
        ground_estimate=np.array(state.ground_estimate),
        sideslip=state.sideslip,
        sideslip_rate=state.sideslip_rate,
    )
    tick = _gentle_tick(rng)
    own_state, own = fast.step(state, *tick)
    read_state, read = fast.step(as_vectors, *tick)
    for f in fields(ControlOutput):
        a, b = getattr(own, f.name), getattr(read, f.name)
        if isinstance(a, np.ndarray):
            assert a.tolist() == b.tolist(), f.name
        elif f.name != "dynamic":
            assert a == b, f.name
    for f in fields(ControllerState):
        a, b = getattr(own_state, f.name), getattr(read_state, f.name)
        if isinstance(a, tuple):
            a, b = a, tuple(b)
        assert a == b, f.name


def test_the_generated_objects_follow_the_dataclass_fields() -> None:
    """The step builds its outputs positionally from a name → expression map checked against the
    dataclass's fields: a field added to ControlOutput must be given there (or generation fails)."""
    assert _construct("make", SamsonGains, {"k1": "a", "k2": "b", "k3": "c"}) == "make(a, b, c)"
    with pytest.raises(ValueError, match="SamsonGains"):
        _construct("make", SamsonGains, {"k1": "a", "k2": "b"})


@pytest.mark.parametrize("label", ["1234", "14"])
def test_the_vectors_made_when_read_are_the_general_laws(label: str) -> None:
    """η, ηr, the dynamic command and the kinematic reference wait until read: then they are
    the general law's (float64 vectors), the command shares the output's own vectors, and the
    output pickles, copies and compares like a ControlOutput (the waiting floats never show)."""
    settings = _settings(label, (True, True, True, True, True, True))
    general = TrackingController(BASE, settings)
    fast = GeneratedTrackingController(BASE, settings)
    measurement, desired = _gentle_tick(np.random.default_rng(1))
    _, out_g = general.step(ControllerState(), measurement, desired)
    _, first = fast.step(ControllerState(), measurement, desired)
    _, second = fast.step(ControllerState(), measurement, desired)
    assert isinstance(first, ControlOutput)
    assert type(ControlOutput.eta.__get__(first)) is tuple  # not made yet
    command = first.dynamic  # made on this read, with η and ηr
    assert command is first.dynamic and command.eta_ref is first.eta_ref
    assert command.torque is first.torque and command.eta_error is first.eta_error
    assert type(ControlOutput.kinematic.__get__(first)) is type(out_g.kinematic)  # made too
    for f in fields(ControlOutput):
        value = getattr(first, f.name)
        assert not isinstance(value, tuple) or f.name == "ground_estimate", f.name
        if isinstance(value, np.ndarray):
            assert value.dtype == np.float64 and value.ndim == 1 and value.flags.writeable
    _compare(out_g, first)
    assert second.eta.tolist() == first.eta.tolist()  # η read first makes the others too
    assert type(ControlOutput.dynamic.__get__(second)) is type(command)
    restored = pickle.loads(pickle.dumps(second))
    assert type(restored) is type(second)
    assert restored.dynamic.eta_ref_dot.tolist() == command.eta_ref_dot.tolist()
    assert repr(replace(second, sideslip=0.0)).startswith("GeneratedControlOutput(torque=array(")
    with pytest.raises(FrozenInstanceError):
        first.eta = first.eta  # type: ignore[misc]


@pytest.mark.parametrize("slip_compensation", [False, True])
def test_kinematic_gains_other_than_one_are_generated_as_literals(slip_compensation: bool) -> None:
    """k1 = 1 drops its product (1.0·e = e); other gains stay literal factors."""
    settings = replace(
        _settings("14", (slip_compensation, True, True, True, True, True)),
        samson=SamsonGains(1.3, 0.7, 0.4),
    )
    general = TrackingController(BASE, settings)
    fast = GeneratedTrackingController(BASE, settings)
    assert "1.3 * ex" in fast.code.source
    rng = np.random.default_rng(13)
    state_g = state_f = ControllerState()
    for tick in range(6):
        measurement, desired = (_gentle_tick if tick % 2 else _random_tick)(rng)
        state_g, out_g = general.step(state_g, measurement, desired)
        state_f, out_f = fast.step(state_f, measurement, desired)
        _compare(out_g, out_f)
        _compare_state(state_g, state_f)


def test_the_general_law_reads_the_generated_laws_tuple_state() -> None:
    """The other direction: a state made by the generated law (tuples) steps the general law
    exactly like the same state as vectors."""
    settings = _settings("14", (True, True, True, True, True, False))
    fast = GeneratedTrackingController(BASE, settings)
    general = TrackingController(BASE, settings)
    rng = np.random.default_rng(8)
    state = ControllerState()
    for _ in range(3):
        state, _ = fast.step(state, *_gentle_tick(rng))
    as_vectors = replace(
        state,
        extra_ref=np.array(state.extra_ref),
        traction_caps=np.array(state.traction_caps),
        ground_estimate=np.array(state.ground_estimate),
    )
    tick = _gentle_tick(rng)
    _, from_tuples = general.step(state, *tick)
    _, from_vectors = general.step(as_vectors, *tick)
    assert from_tuples.torque.tolist() == from_vectors.torque.tolist()
    assert from_tuples.eta_error.tolist() == from_vectors.eta_error.tolist()
    assert from_tuples.ground_estimate == from_vectors.ground_estimate


@pytest.mark.parametrize("label", ["1234", "14"])
def test_a_tuple_of_floats_for_nu_steps_exactly_like_the_vector(label: str) -> None:
    """ν may come as a tuple of floats instead of a vector: the same output to the last bit."""
    fast = GeneratedTrackingController(BASE, _settings(label, (True,) * 6))
    rng = np.random.default_rng(16)
    state_v = state_t = ControllerState()
    for _ in range(20):
        measurement, desired = _gentle_tick(rng)
        as_tuple = Measurement(measurement.pose, tuple(measurement.body_velocity.tolist()))
        state_v, out_v = fast.step(state_v, measurement, desired)
        state_t, out_t = fast.step(state_t, as_tuple, desired)
        assert out_t.torque.tobytes() == out_v.torque.tobytes()
        assert out_t.eta_error.tobytes() == out_v.eta_error.tobytes()
        assert state_t.extra_ref == state_v.extra_ref
