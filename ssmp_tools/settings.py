"""The whole config as the tooling reads it: the firmware's validation plus the simulator's.

:func:`firmware_py.config.load_config` checks what the vehicle needs and never imports the
simulator; :func:`load_config` here adds :func:`check_simulator`, which parses ``sim`` with
``sim_bus``'s own settings classes (one error line naming the key, as for every other key).
Everything that simulates, studies or benchmarks loads its config through this module.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from firmware_py import config as firmware_config
from firmware_py.config import ConfigError
from sim_bus.physical_parameters import PhysicalParameters
from sim_bus.settings import SimSettings, SimSettingsError


def check_simulator(cfg: dict[str, Any], source: str) -> None:
    """``sim.*`` as the simulator parses it; raises ConfigError naming the key."""
    try:
        SimSettings.from_mapping(cfg["sim"])
    except SimSettingsError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    try:
        PhysicalParameters.from_config(cfg["sim"]["physical"])
    except ValueError as exc:
        raise ConfigError(f"{source}: sim.physical.{str(exc).removeprefix('physical.')}") from None


CHECKS = (check_simulator,)


def load_config(
    path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Read, merge ``overrides``, validate (firmware and simulator) and resolve."""
    return firmware_config.load_config(path, overrides, checks=CHECKS)


def validate(
    data: Mapping[str, Any], source: str = "config", base_dir: Path | None = None
) -> dict[str, Any]:
    """:func:`firmware_py.config.validate` with the simulator's checks."""
    return firmware_config.validate(data, source, base_dir, checks=CHECKS)
