"""What the simulator node takes of the typed ``sim`` section (``ssmp_config.schema.SimSection``).

The keys, their types, units and bounds are declared once, in the schema; the root (the tooling)
validates the document and builds the typed section, so nothing is checked again here. The
section types of the emulated encoder nodes, drivers and localization node are the schema's own
(``EncoderSettings``, ``DriverSettings``, ``LocalizationSettings`` below). The fault entries
arrive typed too (a dataclass per kind, ``ssmp_config.schema.FAULT_KINDS``); here they become
the injector's :class:`~sim_bus.faults.Fault` records, whose rules between keys (a window's end
after its start, a delay by cycles or by time) and frame names (against the DBC catalogue)
are checked.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from hal.frames import Catalog, default_catalog
from sim_bus.faults import Fault, FaultError, FaultInjector
from ssmp_config.schema import FaultWindow, SimSection
from ssmp_config.schema import SimDriverSection as DriverSettings
from ssmp_config.schema import SimEncoderSection as EncoderSettings
from ssmp_config.schema import SimLocalizationSection as LocalizationSettings

__all__ = [
    "DriverSettings",
    "EncoderSettings",
    "LocalizationSettings",
    "SimSettings",
    "SimSettingsError",
    "parse_faults",
]


class SimSettingsError(ValueError):
    """A ``sim`` setting the simulator cannot use (a fault entry, the truth-log file); the
    message names ``sim.<key>``."""


@dataclass(frozen=True)
class SimSettings:
    """Everything the simulator node takes from the ``sim`` section: the encoder nodes, the
    emulated drivers, the localization noise, the parsed faults, the noise seed and the
    truth-log CSV path (None: none)."""

    encoder: EncoderSettings = field(default_factory=EncoderSettings)
    driver: DriverSettings = field(default_factory=DriverSettings)
    localization: LocalizationSettings = field(default_factory=LocalizationSettings)
    faults: tuple[Fault, ...] = ()
    seed: int = 0
    truth_log: str | None = None

    @classmethod
    def from_section(cls, sim: SimSection, *, catalog: Catalog | None = None) -> SimSettings:
        """From the typed, validated ``sim`` section; the fault entries are parsed and their
        names checked against ``catalog`` (default: the project's DBC). Raises
        :class:`SimSettingsError` naming ``sim.faults[i].<key>``."""
        return cls(
            encoder=sim.encoder,
            driver=sim.driver,
            localization=sim.localization,
            faults=parse_faults(sim.faults, catalog),
            seed=sim.seed,
            truth_log=sim.truth_log,
        )


def parse_faults(
    entries: Sequence[FaultWindow], catalog: Catalog | None = None
) -> tuple[Fault, ...]:
    """The typed ``sim.faults`` entries as :class:`Fault` records, each checked against
    ``catalog``; :class:`SimSettingsError` names ``sim.faults[i].<key>``."""
    checker = FaultInjector(catalog if catalog is not None else default_catalog())
    parsed = []
    for index, entry in enumerate(entries):
        where = f"sim.faults[{index}]"
        try:
            fault = Fault.from_entry(entry)
            checker.add(fault)
        except FaultError as exc:
            key = exc.key if exc.key.startswith("sim.") else f"{where}.{exc.key}"
            raise SimSettingsError(f"{key}: {exc.reason}") from None
        parsed.append(fault)
    return tuple(parsed)
