"""Python source of one whole controller tick, generated from a built general controller.

:mod:`~firmware_py.control.generated_source` generates the law (kinematic + dynamic, with the
ground estimator's update); this module wraps it in ``tick``, the rest of
:meth:`~firmware_py.control.tracking.TrackingController.step` as straight-line scalar code with
the settings as literals, so a tick is two calls (``tick`` and ``law``) instead of a dozen:

* the sideslip β and its filtered rate β̇ — transcribes ``TrackingController._sideslip`` and
  ``_sideslip_rate``;
* the traction limiter's bound, the second solve with the direction-keeping bounds, and the
  integral bounds one period later — the blocks of :mod:`~firmware_py.control.generated_traction`
  (which says what each mirrors);
* the governor's limit usage ρ — transcribes ``TrackingController._limit_usage``.

``tick(nu, x, y, phi, desired, extra_ref, caps, theta, previous_beta, previous_beta_rate)``:
``nu`` = ν (body frame, m/s, rad/s) as a list, ``x, y, phi`` the world-frame pose (m, rad),
``desired`` the trajectory sample, ``extra_ref`` ηx,r (rad/s), ``caps`` the traction limiter's
integral bounds (N·m; None: the motor limit), ``theta`` the ground estimate or None, and the
state's β (rad, None before the first tick) and β̇ (rad/s).  Returns ``(values, kinematic,
clipped, theta_next, traction_limited, caps_next, beta, beta_rate, limit_usage)``: the first four
as ``law`` returns them (after the second solve if there was one), ``caps_next`` None without the
limiter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from firmware_py.control.generated_source import law_source
from firmware_py.control.generated_traction import (
    bound_lines,
    direction_keeping_lines,
    larger,
    next_caps_lines,
    smaller,
)
from firmware_py.control.samson import UnicycleReference
from firmware_py.control.tracking import (
    SIDESLIP_FADE_SPEED,
    SIDESLIP_LIMIT,
    SIDESLIP_RATE_TIME_CONSTANT_S,
    TrackingController,
)
from firmware_py.control.traction import WHEEL_RATE_INDEX
from firmware_py.model.parameters import DRIVEN_WHEELS
from firmware_py.slot_constructor import slot_constructor
from firmware_py.trajectory.base import wrap_angle


@dataclass(frozen=True, slots=True)
class ControllerCode:
    """The compiled functions of one controller and the source they were compiled from."""

    source: str
    auxiliary: Callable[[Sequence[float]], tuple[float, ...]]
    law: Callable[..., tuple[Any, ...]]
    tick: Callable[..., tuple[Any, ...]]


def _literal(value: float) -> str:
    return repr(float(value))


def _sideslip_lines(controller: TrackingController) -> list[str]:
    """β into ``beta`` and β̇ into ``beta_rate`` (both 0.0 without slip compensation)."""
    settings = controller.settings
    if not settings.slip_compensation:
        return ["    beta = beta_rate = 0.0"]
    limit, low = _literal(SIDESLIP_LIMIT), _literal(-SIDESLIP_LIMIT)
    lines = [
        f"    vy_estimate = {_literal(-controller.params.wheel_radius)} * extra_ref[0]",
        "    vx = nu[0]",
        f"    fade = vx * vx / (vx * vx + {_literal(SIDESLIP_FADE_SPEED**2)})",
        "    beta = fade * atan2(vy_estimate, abs(vx))",
        f"    beta = {smaller(limit, 'beta')}",
        f"    beta = {larger(low, 'beta')}",
    ]
    if not settings.sideslip_rate:
        return [*lines, "    beta_rate = 0.0"]
    dt = controller.dt
    alpha = _literal(dt / (SIDESLIP_RATE_TIME_CONSTANT_S + dt))
    return [
        *lines,
        "    if previous_beta is None:",
        "        beta_rate = 0.0",
        "    else:",
        f"        raw = (beta - previous_beta) / {_literal(dt)}",
        f"        beta_rate = previous_beta_rate + {alpha} * (raw - previous_beta_rate)",
    ]


def _usage_lines(controller: TrackingController) -> list[str]:
    """ρ into ``usage`` from ``slip_usage`` and the torques asked ``t1, t4`` (N·m), as
    ``TrackingController._limit_usage`` computes it."""
    cfg = controller.settings.governor
    lines = ["    usage = slip_usage"]
    if cfg.heading_tolerance > 0.0:
        lines += [
            f"    heading = abs(remainder(phi - desired.phi, {_literal(2.0 * math.pi)}))",
            f"    ratio = heading / {_literal(cfg.heading_tolerance)}",
            f"    usage = {larger('usage', 'ratio')}",
        ]
    if cfg.count_torque_limit:
        lines += [
            "    r1, r4 = abs(t1), abs(t4)",
            f"    ratio = {larger('r1', 'r4')} / {_literal(controller.params.torque_limit)}",
            f"    usage = {larger('usage', 'ratio')}",
        ]
    return lines


def tick_source(controller: TrackingController) -> str:
    """The source of ``tick`` for the general controller ``controller`` (see module doc)."""
    limit = _literal(controller.dynamic.torque_limit)
    lines = [
        "def tick(nu, x, y, phi, desired, extra_ref, caps, theta, previous_beta,"
        " previous_beta_rate):",
        *_sideslip_lines(controller),
    ]
    call = "law(nu, x, y, phi, desired, extra_ref, beta, beta_rate, theta, {}, {})"
    result = "values, kinematic, clipped, theta_next"
    limiter = controller.traction
    if limiter is None:
        lines += [
            f"    {result} = {call.format(limit, limit)}",
            "    slip_usage = 0.0",
            "    limited = False",
            "    caps_next = None",
            "    t1, t4 = values[2], values[3]",
        ]
    else:
        rates = ", ".join(f"nu[{WHEEL_RATE_INDEX[w]}]" for w in DRIVEN_WHEELS)
        lines += [
            "    vx, omega = nu[0], nu[2]",
            f"    w1, w4 = {rates}",
            f"    c1, c4 = ({limit}, {limit}) if caps is None else caps",
            *bound_lines(limiter),
            f"    lim1 = {smaller(limit, 'b1')}",
            f"    lim4 = {smaller(limit, 'b4')}",
            f"    {result} = {call.format('lim1', 'lim4')}",
            "    t1, t4 = values[2], values[3]",
            "    limited = abs(t1) > b1 or abs(t4) > b4",
            "    if limited:  # the second solve, with one factor at low speed",
            *direction_keeping_lines(limiter, ("t1", "t4"), indent="        "),
            f"        lim1 = {smaller(limit, 'd1')}",
            f"        lim4 = {smaller(limit, 'd4')}",
            f"        {result} = {call.format('lim1', 'lim4')}",
            "        t1, t4 = values[2], values[3]",
            *next_caps_lines(limiter, ("values[0]", "values[1]")),
            "    caps_next = (n1, n4)",
        ]
    lines += _usage_lines(controller)
    lines.append(
        f"    return {result}, limited, caps_next, beta, beta_rate, usage",
    )
    return "\n".join(lines) + "\n"


def compile_controller(controller: TrackingController) -> ControllerCode:
    """Generate and compile ``auxiliary``, ``law`` and ``tick`` for ``controller``'s settings."""
    settings = controller.settings
    source = (
        law_source(
            controller.dynamic, settings.samson, settings.slip_compensation, controller.ground
        )
        + "\n\n"
        + tick_source(controller)
    )
    label = controller.model.constraint_set.label
    namespace: dict[str, Any] = {
        "cos": math.cos,
        "sin": math.sin,
        "tanh": math.tanh,
        "atan2": math.atan2,
        "remainder": math.remainder,
        "abs": abs,
        "_kinematic": slot_constructor(UnicycleReference),
        "wrap_angle": wrap_angle,
    }
    exec(compile(source, f"<controller, set {label}>", "exec"), namespace)
    return ControllerCode(source, namespace["auxiliary"], namespace["law"], namespace["tick"])
