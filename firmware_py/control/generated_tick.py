"""Python source of one whole controller step, generated from a built general controller.

:mod:`~firmware_py.control.generated_source` generates the law (kinematic + dynamic, with the
ground estimator's update); this module wraps it in ``step``, the rest of
:meth:`~firmware_py.control.tracking.TrackingController.step` as straight-line scalar code with
the settings as literals, so a tick is two calls (``step`` and ``law``) instead of a few
dozen:

* the sideslip β and its filtered rate β̇ — transcribes ``TrackingController._sideslip`` and
  ``_sideslip_rate``;
* the traction limiter's bound and the integral bounds one period later — the blocks of
  :mod:`~firmware_py.control.generated_traction` (which says what each mirrors); the second
  solve with the direction-keeping bounds runs inside ``law``, as a second clip of the same ue
  (what the general law's second solve recomputes);
* the governor's limit usage ρ — transcribes ``TrackingController._limit_usage``;
* the output objects: every vector of the tick is a view into one float64 buffer packed from
  the law's flat values (one allocation instead of eight arrays); the state keeps plain tuples
  (ηx,r, the traction bounds, θ̂), which the next step reads without converting.

``step(state, measurement, desired)`` has the signature, the arguments and the result of
:meth:`TrackingController.step` (it is :meth:`GeneratedTrackingController.step
<firmware_py.control.generated.GeneratedTrackingController.step>`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from firmware_py.control.factitious import DynamicCommand
from firmware_py.control.generated_source import law_source, value_layout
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
    law: Callable[..., tuple[Any, ...]]
    step: Callable[..., tuple[ControllerState, ControlOutput]]


def _literal(value: float) -> str:
    return repr(float(value))


def _sideslip_lines(controller: TrackingController) -> list[str]:
    """β into ``beta`` and β̇ into ``beta_rate`` (both 0.0 without slip compensation) from
    ``slip_estimate`` (m/s) and ν."""
    settings = controller.settings
    if not settings.slip_compensation:
        return ["    beta = beta_rate = 0.0"]
    limit, low = _literal(SIDESLIP_LIMIT), _literal(-SIDESLIP_LIMIT)
    lines = [
        "    vx = nu[0]",
        f"    fade = vx * vx / (vx * vx + {_literal(SIDESLIP_FADE_SPEED**2)})",
        "    beta = fade * atan2(slip_estimate, abs(vx))",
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
    """ρ into ``usage`` from ``slip_usage``, the kinematic law's eφ and the torques asked
    (``values[2], values[3]``, N·m), as ``TrackingController._limit_usage`` computes it."""
    cfg = controller.settings.governor
    lines = ["    usage = slip_usage"]
    if cfg.heading_tolerance > 0.0:
        lines += [
            # |remainder(φ − φd, 2π)| is |eφ| of the kinematic law (wrap(φd − φ)): the IEEE
            # remainder is exact and odd, and wrap's fix-up only turns −π into π
            "    heading = abs(kinematic.ephi)",
            f"    ratio = heading / {_literal(cfg.heading_tolerance)}",
            f"    usage = {larger('usage', 'ratio')}",
        ]
    if cfg.count_torque_limit:
        lines += [
            "    r1, r4 = abs(values[2]), abs(values[3])",  # the torques asked, N·m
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


def _slice(part: slice) -> str:
    return f"values[{part.start}:{part.stop}]"


def step_source(controller: TrackingController) -> str:
    """The source of ``step`` for the general controller ``controller`` (see module doc)."""
    limit = _literal(controller.dynamic.torque_limit)
    lines = [
        "def step(state, measurement, desired):",
        "    nu = measurement.body_velocity",  # ν: a vector, or a tuple of floats
        "    if type(nu) is not tuple:",
        "        nu = nu.tolist()",
        "    pose = measurement.pose",
        "    x, y, phi = pose.x, pose.y, pose.phi",
        "    extra_ref = state.extra_ref  # this law's own state holds a tuple; a vector works too",
        "    if extra_ref is None:",
        f"        extra_ref = auxiliary(nu)[{N_KINEMATIC}:]",
        # m/s, the body-frame vy implied by η3r
        f"    slip_estimate = {_literal(-controller.params.wheel_radius)} * extra_ref[0]",
    ]
    ground = controller.ground
    if ground is None:
        lines.append("    theta = None")
    else:
        start = tuple(float(v) for v in ground.initial())
        lines += [
            "    theta = state.ground_estimate",
            "    if theta is None:",
            f"        theta = {start!r}",
            "    elif type(theta) is not tuple:",
            "        theta = (float(theta[0]), float(theta[1]))",
        ]
    lines += _sideslip_lines(controller)
    call = "law(nu, x, y, phi, desired, extra_ref, beta, beta_rate, theta, {0}, {1}, {2}, {3})"
    result = "values, kinematic, clipped, theta_next, limited"
    limiter = controller.traction
    if limiter is None:
        lines += [
            f"    {result} = {call.format(limit, limit, limit, limit)}",
            "    slip_usage = 0.0",
            "    caps_next = None",
        ]
    else:
        rates = ", ".join(f"nu[{WHEEL_RATE_INDEX[w]}]" for w in DRIVEN_WHEELS)
        lines += [
            "    vx, omega = nu[0], nu[2]",  # m/s, rad/s (body frame)
            f"    w1, w4 = {rates}",
            "    caps = state.traction_caps",
            f"    c1, c4 = ({limit}, {limit}) if caps is None else caps",
            *bound_lines(limiter),
            f"    lim1 = {smaller(limit, 'b1')}",
            f"    lim4 = {smaller(limit, 'b4')}",
            # the law takes the traction bound's second solve itself (see generated_source)
            f"    {result} = {call.format('lim1', 'lim4', 'b1', 'b4')}",
            *next_caps_lines(limiter, ("values[0]", "values[1]")),
            "    caps_next = (n1, n4)",
        ]
    lines += _usage_lines(controller)
    layout = value_layout(controller.model.m)
    views = {name: f"flat[{name.upper()}]" for name in layout}  # slices bound at compile
    lines += [
        "    # one buffer for every vector of the tick; the vectors are views into it",
        "    flat = from_buffer(bytearray(pack(*values)))",
        f"    torque, eta_ref, eta_error = {views['torque']}, {views['eta_ref']},"
        f" {views['eta_error']}",
        f"    factitious = {views['factitious']}",
        "    command = "
        + _construct(
            "make_command",
            DynamicCommand,
            {
                "torque": "torque",
                "torque_unclipped": views["torque_unclipped"],
                "saturated": "clipped",
                "factitious": "factitious",
                "eta_ref": "eta_ref",
                "eta_ref_dot": views["eta_ref_dot"],
                "eta_error": "eta_error",
            },
        ),
        "    output = "
        + _construct(
            "make_output",
            ControlOutput,
            {
                "torque": "torque",
                "saturated": "clipped",
                "factitious": "factitious",
                "eta": views["eta"],
                "eta_ref": "eta_ref",
                "eta_error": "eta_error",
                "kinematic": "kinematic",
                "lateral_slip_estimate": "slip_estimate",
                "sideslip": "beta",
                "dynamic": "command",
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
                "extra_ref": _slice(layout["next_extra"]),
                "wheel_integral": "None",
                "traction_caps": "caps_next",
                "ground_estimate": "theta_next",
                "sideslip": "beta",
                "sideslip_rate": "beta_rate",
            },
        ),
        "    return following, output",
    ]
    return "\n".join(lines) + "\n"


def compile_controller(controller: TrackingController) -> ControllerCode:
    """Generate and compile ``auxiliary``, ``law`` and ``step`` for ``controller``'s settings."""
    settings = controller.settings
    source = (
        law_source(
            controller.dynamic,
            settings.samson,
            settings.slip_compensation,
            controller.ground,
            controller.traction,
        )
        + "\n\n"
        + step_source(controller)
    )
    layout = value_layout(controller.model.m)
    size = max(part.stop for part in layout.values())
    label = controller.model.constraint_set.label
    namespace: dict[str, Any] = {
        "cos": math.cos,
        "sin": math.sin,
        "tanh": math.tanh,
        "atan2": math.atan2,
        "remainder": math.remainder,
        "abs": abs,
        "float": float,
        "tuple": tuple,
        "type": type,
        "wrap_angle": wrap_angle,
        "from_buffer": np.frombuffer,
        "pack": struct.Struct(f"{size}d").pack,
        "_kinematic": slot_constructor(UnicycleReference),
        "make_command": slot_constructor(DynamicCommand),
        "make_output": slot_constructor(ControlOutput),
        "make_state": slot_constructor(ControllerState),
        **{name.upper(): part for name, part in layout.items()},
    }
    exec(compile(source, f"<controller, set {label}>", "exec"), namespace)
    return ControllerCode(source, namespace["auxiliary"], namespace["law"], namespace["step"])
