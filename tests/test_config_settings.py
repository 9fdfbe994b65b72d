"""Typed settings: one schema (ssmp_config.schema) gives validation, dataclasses and the doc."""

from __future__ import annotations

import dataclasses

import pytest

from firmware_py.config import (
    ConfigError,
    load_config,
    load_settings,
    reference_markdown,
    settings_of,
    validate,
)
from firmware_py.runtime.buses import bus_section
from hal.bus import open_bus, settings_kwargs
from hal.errors import BusConfigError
from ssmp_config.schema import (
    SCHEMA,
    GroundSection,
    Settings,
    SimEncoderSection,
    schema_of,
    to_document,
)
from ssmp_tools.settings import sim_settings


def test_the_typed_settings_hold_exactly_the_validated_document() -> None:
    document = load_config()
    settings = settings_of(document)
    assert to_document(settings) == document
    assert list(to_document(settings)) == list(SCHEMA) == list(document)


def test_sections_are_frozen_and_lists_become_tuples() -> None:
    settings = load_settings(None, {"sim": {"surface": {"lateral_viscous": 3.0}}})
    assert settings.platform.wheel_x == (0.4, -0.4, -0.4, 0.4)  # resolved from axle_distance
    assert isinstance(settings.controller.kd, tuple)
    assert settings.sim.surface == GroundSection(lateral_viscous=3.0)  # defaults filled in
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.controller.k1 = 2.0  # type: ignore[misc]


def test_the_dataclass_defaults_are_the_schema_defaults() -> None:
    built = settings_of(validate({}))
    defaults = Settings()
    for name in ("controller", "estimator", "bus", "drivers", "runtime", "safety", "sim"):
        assert getattr(built, name) == getattr(defaults, name), name


def test_sim_sections_are_checked_once_by_the_schema_and_reach_the_node_as_they_are() -> None:
    with pytest.raises(ConfigError, match=r"sim\.encoder\.mode: must be one of on_sync, cyclic"):
        load_config(None, {"sim": {"encoder": {"mode": "sometimes"}}})
    with pytest.raises(ConfigError, match=r"sim\.encoder\.clock_drift_ppm: must be within"):
        load_config(None, {"sim": {"encoder": {"clock_drift_ppm": 2.0e5}}})
    with pytest.raises(ConfigError, match=r"sim\.truth_log: must be a file path or null"):
        load_config(None, {"sim": {"truth_log": ""}})
    settings = load_settings(None, {"sim": {"encoder": {"mode": "cyclic", "cycle_s": 0.005}}})
    node_settings = sim_settings(settings)
    assert node_settings.encoder is settings.sim.encoder
    assert node_settings.encoder == SimEncoderSection(mode="cyclic", cycle_s=0.005)


def test_the_reference_doc_comes_from_the_same_classes() -> None:
    table = reference_markdown()
    for section in ("encoder", "driver", "localization"):
        for key in schema_of(type(getattr(Settings().sim, section))):
            assert f"| `sim.{section}.{key}` |" in table


def test_the_bus_opens_from_its_typed_section() -> None:
    settings = load_settings()
    section = bus_section(settings, "virtual:typed-settings-test")
    assert (section.interface, section.channel) == ("virtual", "typed-settings-test")
    with open_bus(section, apply_filters=False) as bus:
        assert bus.channel_info
    wrong = dataclasses.replace(section, interface="socketcan", port=4000)
    with pytest.raises(BusConfigError, match=r"bus\.port is for interface udp_multicast"):
        settings_kwargs(wrong)
