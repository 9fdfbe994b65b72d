"""Settings of the simulator's CAN face, read from the ``sim`` config mapping.

Keys (defaults in brackets; times in s, rates in Hz)::

    sim.encoder:      counts_per_rev [4096], timer_hz [1.0e6], mode [on_sync | cyclic],
                      cycle_s [0.002], edge_jitter_s [0], clock_drift_ppm [0]
    sim.driver:       command_timeout_s [0.02], status_period_s [0.01]
    sim.localization: position_noise_m [0], heading_noise_rad [0], velocity_noise_m_s [0],
                      yaw_rate_noise_rad_s [0]
    sim.faults:       [] (list of fault mappings, see sim_bus.faults)
    sim.seed:         [0]
    sim.truth_log:    [null] (CSV path: lockstep streams rows to it, real time writes it at close)

Other keys of the ``sim`` section (plant, surface, duration, ...) belong to the plant and the
runtime and are ignored here; unknown keys inside ``encoder``, ``driver``, ``localization`` and
the fault entries are errors. Every error is a ``ValueError`` naming ``sim.<key>``. Note: YAML
reads ``1e6`` as a string; write ``1.0e6``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from hal.frames import Catalog, default_catalog
from sim_bus import checks
from sim_bus.faults import Fault, FaultError, FaultInjector

ENCODER_MODES = ("on_sync", "cyclic")
MAX_CLOCK_DRIFT_PPM = 1.0e5  # 10 %: far beyond any crystal, still a clock


class SimSettingsError(ValueError):
    """A ``sim`` setting is missing, unknown, of the wrong type or out of range."""


def _number(key: str, value: Any) -> float:
    return checks.real(key, value, SimSettingsError)


def _positive(key: str, value: Any) -> float:
    return checks.positive(key, value, SimSettingsError)


def _non_negative(key: str, value: Any) -> float:
    return checks.non_negative(key, value, SimSettingsError)


def _section(key: str, value: Any, known: tuple[str, ...]) -> Mapping[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise SimSettingsError(f"{key}: must be a mapping, got {value!r}")
    unknown = sorted(str(k) for k in value if k not in known)
    if unknown:
        raise SimSettingsError(f"{key}.{unknown[0]}: unknown key (known: {', '.join(known)})")
    return value


def _names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


@dataclass(frozen=True)
class EncoderSettings:
    """Encoder nodes: quadrature edges per wheel revolution, node timer (Hz), sampling mode
    (``on_sync``: a frame per Sync; ``cyclic``: every ``cycle_s`` s of simulated time),
    Gaussian edge-time jitter (s, standard deviation) and node clock drift (ppm)."""

    counts_per_rev: int = 4096
    timer_hz: float = 1.0e6
    mode: str = "on_sync"
    cycle_s: float = 0.002
    edge_jitter_s: float = 0.0
    clock_drift_ppm: float = 0.0

    def __post_init__(self) -> None:
        key = "sim.encoder"
        cpr = self.counts_per_rev
        if isinstance(cpr, bool) or not isinstance(cpr, int) or cpr < 1:
            raise SimSettingsError(f"{key}.counts_per_rev: must be an integer >= 1, got {cpr!r}")
        object.__setattr__(self, "timer_hz", _positive(f"{key}.timer_hz", self.timer_hz))
        if self.mode not in ENCODER_MODES:
            raise SimSettingsError(
                f"{key}.mode: must be one of {', '.join(ENCODER_MODES)}; got {self.mode!r}"
            )
        object.__setattr__(self, "cycle_s", _positive(f"{key}.cycle_s", self.cycle_s))
        jitter = _non_negative(f"{key}.edge_jitter_s", self.edge_jitter_s)
        object.__setattr__(self, "edge_jitter_s", jitter)
        drift = _number(f"{key}.clock_drift_ppm", self.clock_drift_ppm)
        if abs(drift) > MAX_CLOCK_DRIFT_PPM:
            raise SimSettingsError(
                f"{key}.clock_drift_ppm: must be within ±{MAX_CLOCK_DRIFT_PPM:g}, got {drift!r}"
            )
        object.__setattr__(self, "clock_drift_ppm", drift)

    @classmethod
    def from_mapping(cls, section: Any) -> EncoderSettings:
        """From ``sim.encoder`` (None or missing keys: defaults)."""
        return cls(**_section("sim.encoder", section, _names(cls)))


@dataclass(frozen=True)
class DriverSettings:
    """Emulated motor drivers: command timeout (s; a command's non-zero CommandTimeout
    overrides it) and the wall-time status period of real-time mode (s)."""

    command_timeout_s: float = 0.02
    status_period_s: float = 0.01

    def __post_init__(self) -> None:
        for name in ("command_timeout_s", "status_period_s"):
            value = _positive(f"sim.driver.{name}", getattr(self, name))
            object.__setattr__(self, name, value)

    @classmethod
    def from_mapping(cls, section: Any) -> DriverSettings:
        """From ``sim.driver`` (None or missing keys: defaults)."""
        return cls(**_section("sim.driver", section, _names(cls)))


@dataclass(frozen=True)
class LocalizationSettings:
    """Standard deviations of the Gaussian noise on the localization frames: position (m,
    world x and y), heading (rad), body velocities vx, vy (m/s), yaw rate (rad/s)."""

    position_noise_m: float = 0.0
    heading_noise_rad: float = 0.0
    velocity_noise_m_s: float = 0.0
    yaw_rate_noise_rad_s: float = 0.0

    def __post_init__(self) -> None:
        for name in _names(type(self)):
            value = _non_negative(f"sim.localization.{name}", getattr(self, name))
            object.__setattr__(self, name, value)

    @classmethod
    def from_mapping(cls, section: Any) -> LocalizationSettings:
        """From ``sim.localization`` (None or missing keys: defaults)."""
        return cls(**_section("sim.localization", section, _names(cls)))


@dataclass(frozen=True)
class SimSettings:
    """Everything the simulator node takes from the ``sim`` section (see module doc)."""

    encoder: EncoderSettings = field(default_factory=EncoderSettings)
    driver: DriverSettings = field(default_factory=DriverSettings)
    localization: LocalizationSettings = field(default_factory=LocalizationSettings)
    faults: tuple[Fault, ...] = ()
    seed: int = 0
    truth_log: str | None = None

    def __post_init__(self) -> None:
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SimSettingsError(f"sim.seed: must be an integer >= 0, got {seed!r}")
        log = self.truth_log
        if log is not None and (not isinstance(log, str) or not log):
            raise SimSettingsError(f"sim.truth_log: must be a file path or null, got {log!r}")
        if not all(isinstance(f, Fault) for f in self.faults):
            raise SimSettingsError("sim.faults: every entry must be a Fault")
        object.__setattr__(self, "faults", tuple(self.faults))

    @classmethod
    def from_mapping(
        cls, sim_section: Mapping[str, Any] | None, *, catalog: Catalog | None = None
    ) -> SimSettings:
        """From the ``sim`` config section; fault frame names are checked against ``catalog``
        (default: the project's DBC). Raises :class:`SimSettingsError` naming ``sim.<key>``."""
        if sim_section is None:
            sim_section = {}
        if not isinstance(sim_section, Mapping):
            raise SimSettingsError(f"sim: must be a mapping, got {sim_section!r}")
        faults = _faults(sim_section.get("faults"), catalog)
        return cls(
            encoder=EncoderSettings.from_mapping(sim_section.get("encoder")),
            driver=DriverSettings.from_mapping(sim_section.get("driver")),
            localization=LocalizationSettings.from_mapping(sim_section.get("localization")),
            faults=faults,
            seed=sim_section.get("seed", 0),
            truth_log=sim_section.get("truth_log"),
        )


def _faults(entries: Any, catalog: Catalog | None) -> tuple[Fault, ...]:
    if entries is None:
        return ()
    if isinstance(entries, str | bytes | Mapping) or not isinstance(entries, list | tuple):
        raise SimSettingsError(f"sim.faults: must be a list of fault mappings, got {entries!r}")
    checker = FaultInjector(catalog if catalog is not None else default_catalog())
    parsed = []
    for index, entry in enumerate(entries):
        where = f"sim.faults[{index}]"
        try:
            fault = Fault.from_mapping(entry, where)
            checker.add(fault)
        except FaultError as exc:
            key = exc.key if exc.key.startswith("sim.") else f"{where}.{exc.key}"
            raise SimSettingsError(f"{key}: {exc.reason}") from None
        parsed.append(fault)
    return tuple(parsed)
