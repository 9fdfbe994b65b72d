"""Python source of one whole controller step, generated from a built general controller.

:mod:`~firmware_py.control.generated_source` generates the law (kinematic + dynamic, with the
ground estimator's update); this module writes ``step`` around it, the rest of
:meth:`~firmware_py.control.tracking.TrackingController.step` as straight-line scalar code with
the settings as literals, in one function (the law's lines inline, on locals), so a tick is one
call instead of a few dozen:

* the sideslip β and its filtered rate β̇ — transcribes ``TrackingController._sideslip`` and
  ``_sideslip_rate``;
* the traction limiter's bound and the integral bounds one period later — the blocks of
  :mod:`~firmware_py.control.generated_traction` (which says what each mirrors); the second
  solve with the direction-keeping bounds is in the law's lines, as a second clip of the same
  ue (what the general law's second solve recomputes);
* the governor's limit usage ρ — transcribes ``TrackingController._limit_usage``;
* the output objects: ``torque``, ``factitious`` and ``eta_error`` one small array each; the
  other vectors, the dynamic command and the kinematic reference made when first read, by the
  generated ``complete`` (:mod:`~firmware_py.control.generated_output`); the state keeps plain
  tuples (ηx,r, the traction bounds, θ̂), which the next step reads without converting.

``step(state, measurement, desired)`` has the signature, the arguments and the result of
:meth:`TrackingController.step` (it is :meth:`GeneratedTrackingController.step
<firmware_py.control.generated.GeneratedTrackingController.step>`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from firmware_py.control.factitious import DynamicCommand
from firmware_py.control.generated_output import SLOTS, GeneratedControlOutput
from firmware_py.control.generated_source import (
    auxiliary_source,
    kinematic_inputs,
    kinematic_offset_lines,
    law_lines,
    law_names,
    tuple_literal,
)
from firmware_py.control.generated_traction import (
    bound_lines,
    larger,
    next_caps_lines,
    smaller,
)
from firmware_py.control.samson import UnicycleReference
from firmware_py.control.tracking import (
    SIDESLIP_FADE_SPEED,
    SIDESLIP_LIMIT,
    SIDESLIP_RATE_TIME_CONSTANT_S,
    ControllerState,
    ControlOutput,
    TrackingController,
)
from firmware_py.control.traction import WHEEL_RATE_INDEX
from firmware_py.model.parameters import DRIVEN_WHEELS
from firmware_py.model.reduced import N_KINEMATIC
from firmware_py.slot_constructor import slot_constructor
from firmware_py.trajectory.base import wrap_angle


@dataclass(frozen=True, slots=True)
class ControllerCode:
    """The compiled functions of one controller and the source they were compiled from."""

    source: str
    auxiliary: Callable[[Sequence[float]], tuple[float, ...]]
    step: Callable[..., tuple[ControllerState, ControlOutput]]


def _literal(value: float) -> str:
    return repr(float(value))


def _sideslip_lines(controller: TrackingController) -> list[str]:
    """β into ``beta`` and β̇ into ``beta_rate`` (both 0.0 without slip compensation) from
    ``slip_estimate`` (m/s) and ν (``nu0``: vx, m/s)."""
    settings = controller.settings
    if not settings.slip_compensation:
        return ["    beta = beta_rate = 0.0"]
    limit, low = _literal(SIDESLIP_LIMIT), _literal(-SIDESLIP_LIMIT)
    lines = [
        f"    fade = nu0 * nu0 / (nu0 * nu0 + {_literal(SIDESLIP_FADE_SPEED**2)})",
        "    beta = fade * atan2(slip_estimate, abs(nu0))",
        f"    beta = {smaller(limit, 'beta')}",
        f"    beta = {larger(low, 'beta')}",
    ]
    if not settings.sideslip_rate:
        return [*lines, "    beta_rate = 0.0"]
    dt = controller.dt
    alpha = _literal(dt / (SIDESLIP_RATE_TIME_CONSTANT_S + dt))
    return [
        *lines,
        "    previous_beta = state.sideslip",
        "    if previous_beta is None:",
        "        beta_rate = 0.0",
        "    else:",
        "        previous_rate = state.sideslip_rate",
        f"        raw = (beta - previous_beta) / {_literal(dt)}",
        f"        beta_rate = previous_rate + {alpha} * (raw - previous_rate)",
    ]


def _usage_lines(controller: TrackingController) -> list[str]:
    """ρ into ``usage`` from ``slip_usage``, the kinematic law's eφ (``kephi``) and the torques
    asked (``u0, u1``, N·m), as ``TrackingController._limit_usage`` computes it."""
    cfg = controller.settings.governor
    lines = ["    usage = slip_usage"]
    if cfg.heading_tolerance > 0.0:
        lines += [
            # |remainder(φ − φd, 2π)| is |eφ| of the kinematic law (wrap(φd − φ)): the IEEE
            # remainder is exact and odd, and wrap's fix-up only turns −π into π
            f"    ratio = abs(kephi) / {_literal(cfg.heading_tolerance)}",
            f"    usage = {larger('usage', 'ratio')}",
        ]
    if cfg.count_torque_limit:
        lines += [
            "    r1, r4 = abs(u0), abs(u1)",  # the torques asked, N·m
            f"    ratio = {larger('r1', 'r4')} / {_literal(controller.params.torque_limit)}",
            f"    usage = {larger('usage', 'ratio')}",
        ]
    return lines


def _construct(maker: str, cls: type, arguments: dict[str, str]) -> str:
    """``maker(…)`` with ``arguments`` (field name → expression) in the field order of the
    dataclass ``cls``: positional (cheaper than keywords), and a field of ``cls`` that is not
    given, or a name that is not a field, fails the generation instead of shifting the rest."""
    names = [f.name for f in fields(cls)]
    if sorted(names) != sorted(arguments):
        raise ValueError(f"{cls.__name__}: fields {names}, given {sorted(arguments)}")
    return f"{maker}({', '.join(arguments[name] for name in names)})"


def _state_lines(controller: TrackingController) -> list[str]:
    """ν into ``nu0..nu6``, the pose into ``x, y, phi``, ηx,r into ``x0..``, ``slip_estimate``
    (m/s, the body-frame vy implied by η3r) and θ̂ into ``theta`` and ``th0, th1`` (None without
    the ground estimator), from the step's arguments."""
    k = controller.model.m - N_KINEMATIC
    lines = [
        "    nu = measurement.body_velocity",  # ν: a vector, or a tuple of floats
        "    if type(nu) is not tuple:",
        "        nu = nu.tolist()",
        f"    {', '.join(f'nu{i}' for i in range(7))} = nu",
        "    pose = measurement.pose",
        "    x, y, phi = pose.x, pose.y, pose.phi",
        "    extra_ref = state.extra_ref  # this law's own state holds a tuple; a vector works too",
        "    if extra_ref is None:",
        f"        extra_ref = auxiliary(nu)[{N_KINEMATIC}:]",
        f"    {', '.join(f'x{j}' for j in range(k))}, = extra_ref",
        f"    slip_estimate = {_literal(-controller.params.wheel_radius)} * x0",
    ]
    ground = controller.ground
    if ground is None:
        return [*lines, "    theta = None"]
    start = tuple(float(v) for v in ground.initial())
    return [
        *lines,
        "    theta = state.ground_estimate",
        "    if theta is None:",
        f"        theta = {start!r}",
        "    elif type(theta) is not tuple:",
        "        theta = (float(theta[0]), float(theta[1]))",
        "    th0, th1 = theta",
    ]


def _traction_lines(controller: TrackingController) -> list[str]:
    """The torque bounds ``lim1, lim4`` (and ``b1, b4``, ``slip_usage``) before the law."""
    limit = _literal(controller.dynamic.torque_limit)
    limiter = controller.traction
    if limiter is None:
        return [f"    lim1 = lim4 = {limit}", "    slip_usage = 0.0"]
    rates = ", ".join(f"nu{WHEEL_RATE_INDEX[w]}" for w in DRIVEN_WHEELS)
    return [
        "    vx, omega = nu0, nu2",  # m/s, rad/s (body frame)
        f"    w1, w4 = {rates}",
        "    caps = state.traction_caps",
        f"    c1, c4 = ({limit}, {limit}) if caps is None else caps",
        *bound_lines(limiter),
        f"    lim1 = {smaller(limit, 'b1')}",
        f"    lim4 = {smaller(limit, 'b4')}",
    ]


def step_source(controller: TrackingController) -> str:
    """The source of ``step`` for the general controller ``controller`` (see module doc)."""
    settings = controller.settings
    lines = ["def step(state, measurement, desired):"]
    lines += _state_lines(controller)
    lines += _sideslip_lines(controller)
    lines += _traction_lines(controller)
    lines += law_lines(
        controller.dynamic,
        settings.samson,
        settings.slip_compensation,
        controller.ground,
        controller.traction,
    )
    if controller.traction is None:
        lines.append("    caps_next = None")
    else:
        lines += [
            *next_caps_lines(controller.traction, ("tau1", "tau4")),
            "    caps_next = (n1, n4)",
        ]
    lines += _usage_lines(controller)
    names = law_names(controller.model.m)
    vectors = {name: f"array({tuple_literal(names[name])})" for name in ("torque", "factitious")}
    lines += [
        # the vectors every tick's consumers read; the other fields wait (generated_output)
        f"    torque, factitious = {vectors['torque']}, {vectors['factitious']}",
        f"    eta_error = array({tuple_literal(names['eta_error'])})",
        f"    pending = (complete, {', '.join(_pending_names(controller))})",
        "    output = "
        + _construct(
            "make_output",
            ControlOutput,
            {
                "torque": "torque",
                "saturated": "clipped",
                "factitious": "factitious",
                "eta": "pending",
                "eta_ref": "pending",
                "eta_error": "eta_error",
                "kinematic": "pending",
                "lateral_slip_estimate": "slip_estimate",
                "sideslip": "beta",
                "dynamic": "pending",
                "traction_limited": "limited",
                "limit_usage": "usage",
                "ground_estimate": "theta",
            },
        ),
        "    following = "
        + _construct(
            "make_state",
            ControllerState,
            {
                "extra_ref": tuple_literal(names["next_extra"]),
                "wheel_integral": "None",
                "traction_caps": "caps_next",
                "ground_estimate": "None" if controller.ground is None else "(nt0, nt1)",
                "sideslip": "beta",
                "sideslip_rate": "beta_rate",
            },
        ),
        "    return following, output",
    ]
    return "\n".join(lines) + "\n"


def _pending_names(controller: TrackingController) -> list[str]:
    """The step's locals that ``complete`` makes the waiting fields from (in its order)."""
    names = law_names(controller.model.m)
    vectors = ("eta", "eta_ref", "torque_unclipped", "eta_ref_dot")
    return [
        *(name for vector in vectors for name in names[vector]),
        *kinematic_inputs(controller.settings.slip_compensation),
    ]


def complete_source(controller: TrackingController) -> str:
    """The source of ``complete(output, pending)``: the fields of a
    :class:`~firmware_py.control.generated_output.GeneratedControlOutput` that wait until read
    (η, ηr, the dynamic command, the kinematic reference), made from the floats the step left in
    ``pending`` and stored in their slots."""
    names = law_names(controller.model.m)
    vector = {name: f"array({tuple_literal(names[name])})" for name in names}
    command = _construct(
        "make_command",
        DynamicCommand,
        {
            "torque": "output.torque",
            "torque_unclipped": vector["torque_unclipped"],
            "saturated": "output.saturated",
            "factitious": "output.factitious",
            "eta_ref": "eta_ref",
            "eta_ref_dot": vector["eta_ref_dot"],
            "eta_error": "output.eta_error",
        },
    )
    lines = [
        "def complete(output, pending):",
        f"    _, {', '.join(_pending_names(controller))} = pending",
        f"    eta_ref = {vector['eta_ref']}",
        f"    set_eta(output, {vector['eta']})",
        "    set_eta_ref(output, eta_ref)",
        f"    set_dynamic(output, {command})",
        *kinematic_offset_lines(controller.settings.slip_compensation),
        "    set_kinematic(output, make_kinematic(kv, kw, kv_dot, kw_dot, kex, key, kephi))",
    ]
    return "\n".join(lines) + "\n"


def compile_controller(controller: TrackingController) -> ControllerCode:
    """Generate and compile ``auxiliary``, ``step`` and ``complete`` for ``controller``'s
    settings."""
    source = "\n\n".join(
        (auxiliary_source(controller.dynamic), step_source(controller), complete_source(controller))
    )
    label = controller.model.constraint_set.label
    namespace: dict[str, Any] = {
        "cos": math.cos,
        "sin": math.sin,
        "tanh": math.tanh,
        "atan2": math.atan2,
        "remainder": math.remainder,
        "abs": abs,
        "float": float,
        "type": type,
        "wrap_angle": wrap_angle,
        "array": np.array,
        "make_kinematic": slot_constructor(UnicycleReference),
        "make_command": slot_constructor(DynamicCommand),
        "make_output": slot_constructor(GeneratedControlOutput),
        "make_state": slot_constructor(ControllerState),
        **{f"set_{name}": slot.__set__ for name, slot in SLOTS.items()},
    }
    exec(compile(source, f"<controller, set {label}>", "exec"), namespace)
    return ControllerCode(source, namespace["auxiliary"], namespace["step"])
