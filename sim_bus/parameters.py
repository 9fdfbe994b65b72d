"""Physical parameters of the simulated platform and of the wheel-ground surface.

All quantities are SI. Lengths are in the body frame (x forward, y left) measured from the body
reference point (x, y) on the longitudinal centre line. Wheel order: 1 front-left, 2 rear-left,
3 rear-right, 4 front-right. This module is the simulator's own reading of the configuration; it
never imports ``firmware_py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from sim_bus import checks

if TYPE_CHECKING:
    from ssmp_config.schema import GroundSection, PlatformSection

WHEEL_COUNT = 4
PLATFORM_KEYS: tuple[str, ...] = (
    "chassis_mass",
    "wheel_mass",
    "axle_distance",
    "half_width",
    "wheel_radius",
    "wheel_inertia",
    "yaw_inertia",
    "com_offset",
    "wheel_x",
    "torque_limit",
    "gravity",
)
SURFACE_KEYS: tuple[str, ...] = (
    "lateral_friction_coefficient",
    "lateral_viscous",
    "smoothing_velocity",
    "rolling_resistance",
)


def _real(section: str, key: str, value: Any) -> float:
    """Return ``value`` as a finite float or raise ``ValueError`` naming ``section.key``."""
    return checks.real(f"{section}.{key}", value)


def _positive(section: str, key: str, value: Any) -> float:
    return checks.positive(f"{section}.{key}", value)


def _non_negative(section: str, key: str, value: Any) -> float:
    return checks.non_negative(f"{section}.{key}", value)


def _vector(section: str, key: str, value: Any, length: int) -> tuple[float, ...]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence) or len(value) != length:
        raise ValueError(f"{section}.{key}: expected a list of {length} numbers, got {value!r}")
    return tuple(_real(section, f"{key}[{index}]", item) for index, item in enumerate(value))


@dataclass(frozen=True)
class SurfaceParameters:
    """Wheel-ground resistance law, identical at the four contacts.

    lateral_friction_coefficient: mu (-), smoothed Coulomb force mu*N*tanh(v_lat/v_s).
    lateral_viscous: c_v (N*s/m per contact), viscous lateral force c_v*v_lat.
    smoothing_velocity: v_s (m/s) > 0, the tanh smoothing scale of both Coulomb laws.
    rolling_resistance: c_rr (-), spin torque c_rr*N*r*tanh(r*wheel_rate/v_s).
    """

    lateral_friction_coefficient: float
    lateral_viscous: float
    smoothing_velocity: float
    rolling_resistance: float

    def __post_init__(self) -> None:
        for key in ("lateral_friction_coefficient", "lateral_viscous", "rolling_resistance"):
            object.__setattr__(self, key, _non_negative("surface", key, getattr(self, key)))
        object.__setattr__(
            self,
            "smoothing_velocity",
            _positive("surface", "smoothing_velocity", self.smoothing_velocity),
        )

    @classmethod
    def paper_default(cls) -> SurfaceParameters:
        """The project's default surface: mu = 0.5, c_v = 20 N*s/m, v_s = 0.05 m/s, c_rr = 0."""
        return cls(0.5, 20.0, 0.05, 0.0)

    def frictionless(self) -> SurfaceParameters:
        """A copy with every force term zero (v_s is a scale, not a force; it is kept)."""
        return replace(
            self, lateral_friction_coefficient=0.0, lateral_viscous=0.0, rolling_resistance=0.0
        )

    @property
    def is_frictionless(self) -> bool:
        """True when no surface term can produce a force."""
        return (
            self.lateral_friction_coefficient == 0.0
            and self.lateral_viscous == 0.0
            and self.rolling_resistance == 0.0
        )


@dataclass(frozen=True)
class PlantParameters:
    """Rigid-body and contact parameters of the ideal plant (SI units, body frame).

    chassis_mass: mc (kg), the total translating mass (wheel masses lumped in).
    wheel_mass: mw (kg), kept for reference; the plant uses wheel_inertia and yaw_inertia.
    axle_distance: a (m), front-to-rear axle distance.
    half_width: b (m); left wheels at body y = +b, right wheels at y = -b.
    wheel_radius: r (m).
    wheel_inertia: Iw (kg*m^2), spin inertia of one wheel.
    yaw_inertia: Icw (kg*m^2), yaw inertia of the whole platform about the reference point (x, y)
        (not about the centre of mass).
    com_offset: (dx, dy) (m), centre of mass in the body frame relative to (x, y).
    wheel_x: body-frame x (m) of the four contact points, wheels 1..4.
    torque_limit: (N*m) magnitude limit of a motor; the ideal plant applies torques as given
        (limiting is the motor driver's job), the value is carried for the drivers.
    gravity: g (m/s^2).
    surface: the wheel-ground resistance law.
    """

    chassis_mass: float
    wheel_mass: float
    axle_distance: float
    half_width: float
    wheel_radius: float
    wheel_inertia: float
    yaw_inertia: float
    com_offset: tuple[float, float]
    wheel_x: tuple[float, float, float, float]
    torque_limit: float
    gravity: float
    surface: SurfaceParameters

    def __post_init__(self) -> None:
        for key in (
            "chassis_mass",
            "axle_distance",
            "half_width",
            "wheel_radius",
            "wheel_inertia",
            "yaw_inertia",
            "torque_limit",
            "gravity",
        ):
            object.__setattr__(self, key, _positive("platform", key, getattr(self, key)))
        object.__setattr__(
            self, "wheel_mass", _non_negative("platform", "wheel_mass", self.wheel_mass)
        )
        object.__setattr__(
            self, "com_offset", _vector("platform", "com_offset", self.com_offset, 2)
        )
        object.__setattr__(
            self, "wheel_x", _vector("platform", "wheel_x", self.wheel_x, WHEEL_COUNT)
        )
        if not isinstance(self.surface, SurfaceParameters):
            raise ValueError(f"surface: expected SurfaceParameters, got {self.surface!r}")
        front_left, rear_left, rear_right, front_right = self.wheel_x
        if not (front_left > rear_left and front_right > rear_right):
            raise ValueError(
                f"platform.wheel_x: wheels 1 and 4 must lie ahead of wheels 2 and 3, "
                f"got {list(self.wheel_x)!r}"
            )
        dx, dy = self.com_offset
        rear, front = min(self.wheel_x), max(self.wheel_x)
        if not (rear <= dx <= front and -self.half_width <= dy <= self.half_width):
            raise ValueError(
                f"platform.com_offset: centre of mass {list(self.com_offset)!r} lies outside the "
                f"wheel support x in [{rear}, {front}], y in [{-self.half_width}, "
                f"{self.half_width}]"
            )
        centroidal_yaw_inertia = self.yaw_inertia - self.chassis_mass * (dx * dx + dy * dy)
        if centroidal_yaw_inertia <= 0.0:
            raise ValueError(
                f"platform.yaw_inertia: {self.yaw_inertia!r} kg*m^2 about (x, y) must exceed "
                f"chassis_mass*|com_offset|^2 = {self.yaw_inertia - centroidal_yaw_inertia!r}"
            )

    @classmethod
    def from_settings(cls, platform: PlatformSection, surface: GroundSection) -> PlantParameters:
        """From the typed, validated ``platform`` section and the plant's surface section."""
        return cls(
            **{key: getattr(platform, key) for key in PLATFORM_KEYS},
            surface=SurfaceParameters(**{key: getattr(surface, key) for key in SURFACE_KEYS}),
        )

    @classmethod
    def paper(cls, surface: SurfaceParameters | None = None) -> PlantParameters:
        """The paper's platform: mc = 30, mw = 3, a = 0.8, b = 0.3, r = 0.254, g = 9.81.

        Iw = mw r^2 / 2, Icw = 2 mw a^2 + mw r^2 + mc (a^2 + b^2) / 3, d = (a/4, -b/4) (the
        offset the paper's printed matrices imply), wheel_x = (a/2, -a/2, -a/2, a/2). The paper
        gives no torque limit; 40 N*m is the config default. Surface: ``paper_default``.
        """
        mc, mw, a, b, r = 30.0, 3.0, 0.8, 0.3, 0.254
        return cls(
            chassis_mass=mc,
            wheel_mass=mw,
            axle_distance=a,
            half_width=b,
            wheel_radius=r,
            wheel_inertia=0.5 * mw * r * r,
            yaw_inertia=2.0 * mw * a * a + mw * r * r + mc * (a * a + b * b) / 3.0,
            com_offset=(a / 4.0, -b / 4.0),
            wheel_x=(a / 2.0, -a / 2.0, -a / 2.0, a / 2.0),
            torque_limit=40.0,
            gravity=9.81,
            surface=SurfaceParameters.paper_default() if surface is None else surface,
        )

    def frictionless(self) -> PlantParameters:
        """A copy whose surface produces no force at all."""
        return replace(self, surface=self.surface.frictionless())

    def mirrored(self) -> PlantParameters:
        """The left/right mirror image: dy -> -dy, wheel_x of 1<->4 and 2<->3 swapped."""
        x1, x2, x3, x4 = self.wheel_x
        return replace(
            self, com_offset=(self.com_offset[0], -self.com_offset[1]), wheel_x=(x4, x3, x2, x1)
        )

    @property
    def wheel_y(self) -> tuple[float, float, float, float]:
        """Body-frame y (m) of the contact points: +b for wheels 1, 2 (left), -b for 3, 4."""
        b = self.half_width
        return (b, b, -b, -b)

    def static_normal_loads(self) -> tuple[float, float, float, float]:
        """Static normal loads N_i (N) of wheels 1..4: bilinear split of mc*g by the CoM.

        Front share f = (dx - x_rear)/(x_front - x_rear), left share l = (dy + b)/(2b);
        N1 = mc g f l, N2 = mc g (1-f) l, N3 = mc g (1-f)(1-l), N4 = mc g f (1-l).
        """
        dx, dy = self.com_offset
        rear, front = min(self.wheel_x), max(self.wheel_x)
        front_share = (dx - rear) / (front - rear)
        left_share = (dy + self.half_width) / (2.0 * self.half_width)
        weight = self.chassis_mass * self.gravity
        return (
            weight * front_share * left_share,
            weight * (1.0 - front_share) * left_share,
            weight * (1.0 - front_share) * (1.0 - left_share),
            weight * front_share * (1.0 - left_share),
        )
