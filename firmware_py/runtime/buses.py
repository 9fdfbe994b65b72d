"""The ``--bus`` command-line value: ``virtual[:CHANNEL]`` or ``socketcan:CHANNEL`` (or any
python-can ``INTERFACE:CHANNEL``), merged over the config's ``bus`` section."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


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
