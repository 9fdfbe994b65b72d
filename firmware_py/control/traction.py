"""Traction limit on the driven wheels: a slip-velocity limiter in the style of traction control.

The factitious-force law's feedback is the chassis twist; a driven wheel that loses grip spins up
without the law noticing.  This limiter closes that gap with the wheels' own M/T rates θ̇1, θ̇4.
For driven wheel i (body frame, y1 = +b, y4 = −b)::

    v_c,i = vx − ω·y_i                          contact point's ground speed (m/s)
    v_s,i = r·θ̇i − v_c,i                        rim speed against the ground (m/s)
    a_i   = λ·max(|v_c,i|, v_floor)             allowed slip (m/s)

Each wheel gets a torque bound c_i (N·m) with integral action on the slip margin and a
proportional term on the excess::

    bound  = clip(c_i − k_p·max(0, |v_s,i| − a_i), 0, τ_max)
    c̃_i    = min(c_i + dt·k_i·(a_i − |v_s,i|), |τ_i| + h)
    c_i⁺   = clip(c̃_i, 0, τ_max)                                    while it slips (|v_s,i| > a_i)
    c_i⁺   = clip(min(c̃_i + dt·R, |τ_i| + h), 0, τ_max)             while it grips

so |v_s,i| settles at a_i whenever the ground cannot take the torque asked, and the bound
returns to τ_max (the motor limit) once the wheel grips again.  The integral bound never winds
up more than the headroom h above the torque last applied |τ_i|: a slip excess then cuts into
the applied torque at once instead of first integrating down from τ_max.  While the wheel grips
the bound climbs back at the recovery rate R besides the integral (20 N·m/s: from 0 to the
40 N·m motor limit in 2 s).  Without R it climbed by dt·k_i·a_i only (0.016 N·m per period at
1 m/s), which rate-limited the law's torque steps at the ideal square's corners long after the
grip had returned (ideal square 0.98 m RMS); R = 20 N·m/s gives 0.23 m there.  A faster R
(200 N·m/s, or the bound at |τ_i| + h at once) makes the bound chatter between zero and the
torque asked on the asphalt circle, where the ground cannot take the yaw moment the law asks
(contour 0.83 m in 30 s against 0.17 m), and spins the wheel at a reference step on ice.
The mechanism needs no friction coefficient: it measures what the ground transmits, which the
model with a default ground cannot know.  It acts after the dynamic law has solved ue, on the
real torques only, so the factitious entries u_v of ue stay exactly as the law computed them
(zero); the clipping is fed back into the extra references instead
(:mod:`firmware_py.control.factitious`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from firmware_py.model.parameters import DRIVEN_WHEELS, PlatformParameters

Vector = NDArray[np.float64]

WHEEL_RATE_INDEX = {1: 3, 4: 6}  # index of θ̇1, θ̇4 in ν = (vx, vy, ω, θ̇1..θ̇4)


class TractionSettingsError(ValueError):
    """A traction setting outside its admissible range (the message names the config key)."""


@dataclass(frozen=True, slots=True)
class TractionSettings:
    """``controller.traction``: λ (-), v_floor (m/s), k_p (N·m·s/m), k_i (N·m/m), h (N·m),
    recovery rate R (N·m/s)."""

    enabled: bool = True
    slip_ratio_limit: float = 0.2
    speed_floor: float = 0.1
    proportional_gain: float = 100.0
    integral_gain: float = 400.0
    headroom: float = 2.0
    recovery_rate: float = (
        5.0  # N·m/s (the config's default), the fastest the bound climbs back while gripping
    )

    def __post_init__(self) -> None:
        keys = ("slip_ratio_limit", "speed_floor", "integral_gain", "headroom", "recovery_rate")
        for key in keys:
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise TractionSettingsError(
                    f"controller.traction.{key}: must be a positive number, got {value!r}"
                )
        if not (math.isfinite(self.proportional_gain) and self.proportional_gain >= 0.0):
            raise TractionSettingsError(
                "controller.traction.proportional_gain: must be a number >= 0, "
                f"got {self.proportional_gain!r}"
            )


def driven_wheel_slip(params: PlatformParameters, nu: Vector) -> tuple[Vector, Vector]:
    """(v_s, v_c) of wheels 1 and 4 in m/s from ν = (vx, vy, ω, θ̇1..θ̇4) (body frame)."""
    vx, omega = float(nu[0]), float(nu[2])
    contact = np.array([vx - omega * params.wheel_y(w) for w in DRIVEN_WHEELS])
    rim = params.wheel_radius * np.array([float(nu[WHEEL_RATE_INDEX[w]]) for w in DRIVEN_WHEELS])
    return rim - contact, contact


class SlipCheck(NamedTuple):
    """One tick of the limiter: bounds (N·m), margins a − |v_s| and allowed slips a (m/s) of
    wheels 1 and 4, and the usage max |v_s|/a (-)."""

    bound: Vector
    margin: Vector
    allowed: Vector
    usage: float


class TractionLimiter:
    """The per-wheel torque bounds; the state is the integral bounds c (N·m, one per wheel)."""

    def __init__(self, params: PlatformParameters, settings: TractionSettings, dt: float) -> None:
        self.params = params
        self.settings = settings
        self.dt = dt
        self.torque_limit = params.torque_limit

    def initial(self) -> Vector:
        return np.full(len(DRIVEN_WHEELS), self.torque_limit)

    def bound(self, caps: Vector, nu: Vector) -> SlipCheck:
        """The bounds on |τ1|, |τ4| for this tick, from ν and the integral bounds ``caps``."""
        cfg = self.settings
        slip, contact = driven_wheel_slip(self.params, nu)
        allowed = cfg.slip_ratio_limit * np.maximum(np.abs(contact), cfg.speed_floor)
        margin = allowed - np.abs(slip)
        excess = np.maximum(0.0, -margin)
        bound = np.clip(caps - cfg.proportional_gain * excess, 0.0, self.torque_limit)
        return SlipCheck(bound, margin, allowed, float(np.max(np.abs(slip) / allowed)))

    def next_caps(self, caps: Vector, check: SlipCheck, applied: Vector) -> Vector:
        """The integral bounds one period later, given the torques (τ1, τ4) applied now.

        The bound integrates the slip margin, never above ``headroom`` over the torque applied;
        while the wheel grips (margin ≥ 0) it also climbs at ``recovery_rate``.
        """
        cfg = self.settings
        ceiling = np.abs(applied) + cfg.headroom
        integrated = np.minimum(caps + self.dt * cfg.integral_gain * check.margin, ceiling)
        recovered = np.minimum(integrated + self.dt * cfg.recovery_rate, ceiling)
        raised = np.where(check.margin >= 0.0, recovered, integrated)
        return np.clip(raised, 0.0, self.torque_limit)
