"""The ``--bus`` command-line value: ``virtual[:CHANNEL]`` or ``socketcan:CHANNEL`` (or any
python-can ``INTERFACE:CHANNEL``), merged over the config's ``bus`` section."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import can

from hal.bus import open_bus
from hal.codec import Codec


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


def bus_section(cfg: Mapping[str, Any], spec: str | None) -> dict[str, Any]:
    """The config's bus section with the --bus override applied."""
    section = dict(cfg["bus"])
    if spec is not None:
        section.update(parse_bus_spec(spec))
    return section


def open_node_bus(
    cfg: Mapping[str, Any],
    section: Mapping[str, Any],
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
        apply_filters=cfg["drivers"]["protocol"] == "native",
        own_nodes=own_nodes,
    )
