"""Parameters of the physical plant: tyre/track surface, wheel bearings, motors, load transfer.

The rigid-body part (masses, geometry, torque limit, gravity) is ``sim_bus.parameters.
PlantParameters``; this module holds only what the unconstrained (slipping) plant adds. All
quantities are SI. The tyre law is in ``sim_bus.plant.tyre``; docs/plant-physical.md explains
every key and the presets. This module never imports ``firmware_py``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace
from typing import Any

from sim_bus import checks
from ssmp_config.schema import PhysicalSection, TyreSurfaceSection

SURFACE_KEYS: tuple[str, ...] = (
    "mu",
    "longitudinal_stiffness",
    "lateral_stiffness",
    "rolling_resistance",
)


def _real(key: str, value: Any) -> float:
    return checks.real(key, value)


def _positive(key: str, value: Any) -> float:
    return checks.positive(key, value)


def _non_negative(key: str, value: Any) -> float:
    return checks.non_negative(key, value)


@dataclass(frozen=True)
class TyreSurface:
    """Wheel-ground contact law of one surface, identical at the four contacts.

    mu: friction coefficient (-) > 0; the tyre force never exceeds mu*N (friction circle).
    longitudinal_stiffness, lateral_stiffness: kappa_x, kappa_y (s/m) > 0, the slip stiffness
        per newton of normal load: in the linear region the contact force is
        -kappa*N*v_slip, i.e. kappa*N newton per m/s of slip velocity. The force saturates at
        the slip velocity mu/kappa.
    rolling_resistance: c_rr (-) >= 0, spin torque -c_rr*N*r*tanh(r*wheel_rate/v_s).
    name: the preset the values came from ("custom" for a mapping without ``preset``).
    """

    mu: float
    longitudinal_stiffness: float
    lateral_stiffness: float
    rolling_resistance: float
    name: str = "custom"

    def __post_init__(self) -> None:
        for key in ("mu", "longitudinal_stiffness", "lateral_stiffness"):
            object.__setattr__(self, key, _positive(f"surface.{key}", getattr(self, key)))
        object.__setattr__(
            self,
            "rolling_resistance",
            _non_negative("surface.rolling_resistance", self.rolling_resistance),
        )
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"surface.name: expected a non-empty string, got {self.name!r}")

    @property
    def longitudinal_saturation_slip(self) -> float:
        """mu/kappa_x (m/s): the longitudinal slip velocity where the linear law reaches mu*N."""
        return self.mu / self.longitudinal_stiffness

    @property
    def lateral_saturation_slip(self) -> float:
        """mu/kappa_y (m/s): the lateral slip velocity where the linear law reaches mu*N."""
        return self.mu / self.lateral_stiffness

    @classmethod
    def preset(cls, name: str) -> TyreSurface:
        """One of ``SURFACE_PRESETS`` by name; ``ValueError`` naming ``surface.preset``."""
        if not isinstance(name, str) or name not in SURFACE_PRESETS:
            raise ValueError(
                f"surface.preset: unknown surface {name!r}; "
                f"expected one of {', '.join(sorted(SURFACE_PRESETS))}"
            )
        return SURFACE_PRESETS[name]

    @classmethod
    def from_section(cls, surface: str | TyreSurfaceSection) -> TyreSurface:
        """The typed ``sim.physical.surface``: a preset name, or a mapping that overrides some
        keys of its ``preset`` or, without one, gives every key of ``SURFACE_KEYS``
        (``ValueError`` naming ``surface.<key>`` when one is missing)."""
        if isinstance(surface, str):
            return cls.preset(surface)
        overrides = {
            key: getattr(surface, key) for key in SURFACE_KEYS if getattr(surface, key) is not None
        }
        if surface.preset is not None:
            base = cls.preset(surface.preset)
            name = base.name if not overrides else f"{base.name}+overrides"
            return replace(base, name=name, **overrides)
        for key in SURFACE_KEYS:
            if key not in overrides:
                raise ValueError(f"surface.{key}: missing (give it, or a preset to start from)")
        return cls(**overrides)


SURFACE_PRESETS: dict[str, TyreSurface] = {
    "asphalt": TyreSurface(
        mu=0.9,
        longitudinal_stiffness=20.0,
        lateral_stiffness=20.0,
        rolling_resistance=0.015,
        name="asphalt",
    ),
    "grass": TyreSurface(
        mu=0.45,
        longitudinal_stiffness=6.0,
        lateral_stiffness=5.0,
        rolling_resistance=0.06,
        name="grass",
    ),
    "ice": TyreSurface(
        mu=0.1,
        longitudinal_stiffness=5.0,
        lateral_stiffness=5.0,
        rolling_resistance=0.01,
        name="ice",
    ),
}
"""The surface presets (see docs/plant-physical.md for the reasoning behind each number)."""

DEFAULT_MOTOR_TIME_CONSTANT_S = 0.005
DEFAULT_BEARING_VISCOUS = 0.01
DEFAULT_BEARING_COULOMB = 0.05
DEFAULT_SMOOTHING_VELOCITY = 0.01
DEFAULT_COM_HEIGHT = 0.0
DEFAULT_LOAD_TRANSFER_TIME_CONSTANT_S = 0.02


@dataclass(frozen=True)
class PhysicalParameters:
    """What the physical plant adds to ``PlantParameters`` (SI units).

    surface: the tyre law (``TyreSurface``).
    motor_time_constant_s: T_m (s) >= 0 of the first-order torque response of the motors on
        wheels 1 and 4 (0: the applied torque equals the limited command at once).
    bearing_viscous: c_b (N*m*s/rad) >= 0, viscous bearing torque -c_b*w on every wheel.
    bearing_coulomb: T_b (N*m) >= 0, smoothed Coulomb bearing torque -T_b*tanh(r*w/v_s).
    smoothing_velocity: v_s (m/s) > 0, the rim speed scale of the rolling-resistance and
        bearing Coulomb tanh laws (not of the tyre law, whose scale is mu/kappa).
    com_height: h (m) >= 0, centre-of-mass height for longitudinal and lateral load transfer
        (0: static loads, as the ideal plant and the controller's model have).
    load_transfer_time_constant_s: tau_N (s) > 0 of the low-pass filter on the CoM
        acceleration that drives the load transfer (suspension/pitch lag; keeps the model
        explicit).
    """

    surface: TyreSurface
    motor_time_constant_s: float = DEFAULT_MOTOR_TIME_CONSTANT_S
    bearing_viscous: float = DEFAULT_BEARING_VISCOUS
    bearing_coulomb: float = DEFAULT_BEARING_COULOMB
    smoothing_velocity: float = DEFAULT_SMOOTHING_VELOCITY
    com_height: float = DEFAULT_COM_HEIGHT
    load_transfer_time_constant_s: float = DEFAULT_LOAD_TRANSFER_TIME_CONSTANT_S

    def __post_init__(self) -> None:
        if not isinstance(self.surface, TyreSurface):
            raise ValueError(f"surface: expected TyreSurface, got {self.surface!r}")
        for key in ("motor_time_constant_s", "bearing_viscous", "bearing_coulomb", "com_height"):
            object.__setattr__(self, key, _non_negative(key, getattr(self, key)))
        for key in ("smoothing_velocity", "load_transfer_time_constant_s"):
            object.__setattr__(self, key, _positive(key, getattr(self, key)))

    @classmethod
    def preset(cls, name: str) -> PhysicalParameters:
        """The surface preset ``name`` with every other key at its default."""
        return cls(surface=TyreSurface.preset(name))

    @classmethod
    def from_section(cls, section: PhysicalSection) -> PhysicalParameters:
        """From the typed ``sim.physical`` section (keys checked at load); ``ValueError``
        naming ``surface.<key>`` for a surface mapping that is incomplete."""
        values = {
            f.name: getattr(section, f.name)
            for f in dataclasses.fields(section)
            if f.name != "surface"
        }
        return cls(surface=TyreSurface.from_section(section.surface), **values)

    def with_surface(self, surface: TyreSurface | str) -> PhysicalParameters:
        """A copy on another surface (a ``TyreSurface`` or a preset name)."""
        chosen = TyreSurface.preset(surface) if isinstance(surface, str) else surface
        return replace(self, surface=chosen)
