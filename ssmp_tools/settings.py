"""The whole config as the tooling reads it: the firmware's validation plus the simulator's.

Every key, ``sim.*`` included, is declared once in :mod:`ssmp_config.schema` and validated by
:func:`firmware_py.config.load_config`, which never imports the simulator. :func:`load_config`
here adds :func:`check_simulator`: the two parts of ``sim`` whose keys depend on a choice inside
them, the fault entries (:mod:`sim_bus.faults`) and the physical plant's surface
(:mod:`sim_bus.physical_parameters`): their keys are the schema's, their rules between keys are
checked by building them, with one error line naming the key.
Everything that simulates, studies or benchmarks loads its config through this module and
hands the simulator typed settings (:func:`sim_settings`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from firmware_py import config as firmware_config
from firmware_py.config import ConfigError, Settings, settings_of
from sim_bus.physical_parameters import PhysicalParameters
from sim_bus.settings import SimSettings, SimSettingsError, parse_faults
from ssmp_config.schema import SimSection, build


def check_simulator(cfg: dict[str, Any], source: str) -> None:
    """The rules between keys of ``sim.faults`` and ``sim.physical`` (their keys are checked
    by the schema walk): the fault records and the physical parameters are built once from
    the typed section; raises ConfigError naming the key."""
    sim = build(SimSection, cfg["sim"])
    try:
        parse_faults(sim.faults)
    except SimSettingsError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    try:
        PhysicalParameters.from_section(sim.physical)
    except ValueError as exc:
        raise ConfigError(f"{source}: sim.physical.{exc}") from None


CHECKS = (check_simulator,)


def load_config(
    path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Read, merge ``overrides``, validate (firmware and simulator) and resolve."""
    return firmware_config.load_config(path, overrides, checks=CHECKS)


def load_settings(
    path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> Settings:
    """:func:`load_config`, typed."""
    return settings_of(load_config(path, overrides))


def validate(
    data: Mapping[str, Any], source: str = "config", base_dir: Path | None = None
) -> dict[str, Any]:
    """:func:`firmware_py.config.validate` with the simulator's checks."""
    return firmware_config.validate(data, source, base_dir, checks=CHECKS)


def sim_settings(cfg: Settings | Mapping[str, Any]) -> SimSettings:
    """What the simulator node takes of the (validated) config's ``sim`` section."""
    return SimSettings.from_section(settings_of(cfg).sim)
