"""Physical parameters of the platform and its wheel–ground contact, as the controller knows them.

Conventions used everywhere in :mod:`firmware_py.model`:

* generalized coordinates ``q = (x, y, φ, θ1, θ2, θ3, θ4)``: (x, y) is the world-frame position (m)
  of the body reference point on the longitudinal centre line, φ the heading (rad, CCW), θi the
  wheel spin angles (rad);
* body frame: x forward, y to the left;
* wheels: 1 front-left, 2 rear-left, 3 rear-right, 4 front-right; wheels 1 and 2 sit at body
  y = +b, wheels 3 and 4 at y = −b; the side sign is ``s = −1`` on the left, ``+1`` on the right, so
  the longitudinal no-slip constraint of wheel i reads ``cos φ·ẋ + sin φ·ẏ + s_i·b·φ̇ − r·θ̇i = 0``;
* only wheels 1 and 4 are driven.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

WHEELS: tuple[int, ...] = (1, 2, 3, 4)
DRIVEN_WHEELS: tuple[int, int] = (1, 4)
SIDE_SIGN: dict[int, int] = {1: -1, 2: -1, 3: +1, 4: +1}


@dataclass(frozen=True, slots=True)
class GroundModel:
    """Wheel–ground resistance at every contact (the controller's model of the surface).

    Lateral force at contact i (body y direction), with v the contact's body-frame lateral velocity
    (m/s) and N_i its normal load (N)::

        F_lat = −(μ·N_i·tanh(v / v_s) + c_v·v)

    Rolling resistance torque on the wheel spin: ``−c_rr·N_i·r·tanh(r·θ̇i / v_s)``.
    """

    lateral_friction_coefficient: float = 0.5  # μ, dimensionless (smoothed Coulomb)
    lateral_viscous: float = 20.0  # c_v, N·s/m per contact
    smoothing_velocity: float = 0.05  # v_s, m/s
    rolling_resistance: float = 0.0  # c_rr, dimensionless

    @classmethod
    def frictionless(cls) -> GroundModel:
        """No wheel–ground force at all: the paper's model, D ≡ 0."""
        return cls(0.0, 0.0, 0.05, 0.0)

    @property
    def is_frictionless(self) -> bool:
        return (
            self.lateral_friction_coefficient == 0.0
            and self.lateral_viscous == 0.0
            and self.rolling_resistance == 0.0
        )


@dataclass(frozen=True, slots=True)
class PlatformParameters:
    """Rigid-body parameters (SI units) of the skid-steering platform.

    ``yaw_inertia`` (Icw) is about the reference point (x, y), not about the centre of mass;
    ``com_offset`` is the body-frame position (m) of the centre of mass relative to (x, y);
    ``wheel_x`` are the body-frame longitudinal positions (m) of the contacts of wheels 1..4.
    """

    chassis_mass: float  # mc, kg (wheel masses lumped in)
    wheel_mass: float  # mw, kg
    axle_distance: float  # a, m
    half_width: float  # b, m
    wheel_radius: float  # r, m
    wheel_inertia: float  # Iw, kg·m² (spin)
    yaw_inertia: float  # Icw, kg·m² about (x, y)
    com_offset: tuple[float, float]  # (dx, dy), m, body frame
    wheel_x: tuple[float, float, float, float]  # m, body frame
    torque_limit: float  # N·m per driven wheel
    gravity: float = 9.81  # m/s²
    ground: GroundModel = GroundModel()

    @classmethod
    def paper(cls, ground: GroundModel | None = None) -> PlatformParameters:
        """The paper's platform (section 6) with the centre-of-mass offset of errata E3."""
        mc, mw, a, b, r = 30.0, 3.0, 0.8, 0.3, 0.254
        return cls(
            chassis_mass=mc,
            wheel_mass=mw,
            axle_distance=a,
            half_width=b,
            wheel_radius=r,
            wheel_inertia=0.5 * mw * r**2,
            yaw_inertia=2 * mw * a**2 + mw * r**2 + mc * (a**2 + b**2) / 3.0,
            com_offset=(a / 4.0, -b / 4.0),
            wheel_x=(a / 2.0, -a / 2.0, -a / 2.0, a / 2.0),
            torque_limit=40.0,
            ground=ground if ground is not None else GroundModel(),
        )

    def with_ground(self, ground: GroundModel) -> PlatformParameters:
        return replace(self, ground=ground)

    def wheel_y(self, wheel: int) -> float:
        """Body-frame lateral position (m) of wheel ``wheel``'s contact: +b left, −b right."""
        return -SIDE_SIGN[wheel] * self.half_width

    def normal_loads(self) -> tuple[float, float, float, float]:
        """Static normal loads N1..N4 (N): bilinear split of mc·g by the centre-of-mass position."""
        x_front, x_rear = max(self.wheel_x), min(self.wheel_x)
        cx, cy = self.com_offset
        front = (cx - x_rear) / (x_front - x_rear)
        left = (cy + self.half_width) / (2.0 * self.half_width)
        weight = self.chassis_mass * self.gravity
        loads = []
        for wheel, x in zip(WHEELS, self.wheel_x, strict=True):
            along = front if x == x_front else 1.0 - front
            across = left if SIDE_SIGN[wheel] < 0 else 1.0 - left
            loads.append(weight * along * across)
        return (loads[0], loads[1], loads[2], loads[3])
