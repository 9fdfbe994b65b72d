"""The ``--bus`` command-line value: ``virtual[:CHANNEL]`` or ``socketcan:CHANNEL`` (or any
python-can ``INTERFACE:CHANNEL``), merged over the config's ``bus`` section."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import replace
from typing import Any

import can

from firmware_py.config import Settings, settings_of
from hal.bus import open_bus
from hal.codec import Codec
from ssmp_config.schema import BusSection


class BusSpecError(ValueError):
    """A --bus value that is not INTERFACE[:CHANNEL]."""


def parse_bus_spec(spec: str) -> dict[str, str]:
    interface, _, channel = spec.partition(":")
    interface = interface.strip()
    if not interface or not interface.replace("_", "").isalnum():
        raise BusSpecError(f"--bus: {spec!r} is not INTERFACE[:CHANNEL], e.g. socketcan:vcan0")
    if interface != "virtual" and not channel:
        raise BusSpecError(f"--bus: {spec!r} needs a channel, e.g. {interface}:can0")
    out = {"interface": interface}
    if channel:
        out["channel"] = channel
    return out


def bus_section(cfg: Settings | Mapping[str, Any], spec: str | None) -> BusSection:
    """The config's bus section with the --bus override applied."""
    section = settings_of(cfg).bus
    if spec is not None:
        section = replace(section, **parse_bus_spec(spec))
    return section


def open_node_bus(
    cfg: Settings | Mapping[str, Any],
    section: BusSection | Mapping[str, Any],
    own_nodes: Collection[str],
    codec: Codec | None = None,
) -> can.BusABC:
    """Open ``section`` for a process that sends as the DBC nodes ``own_nodes``: the DBC's
    receive filters less the frames of those nodes (it never needs to hear itself), with the
    native drivers only (``drivers.protocol: cia402`` needs SDO, PDO and NMT ids outside the
    DBC, so that bus receives everything)."""
    return open_bus(
        section,
        codec=codec,
        apply_filters=settings_of(cfg).drivers.protocol == "native",
        own_nodes=own_nodes,
    )
