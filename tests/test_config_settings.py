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
    BusOffFault,
    CommandSection,
    DelayFault,
    GroundSection,
    Settings,
    SimEncoderSection,
    SquareSection,
    TyreSurfaceSection,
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
    for name in (
        "controller",
        "estimator",
        "trajectory",
        "bus",
        "drivers",
        "runtime",
        "safety",
        "sim",
    ):
        assert getattr(built, name) == getattr(defaults, name), name


def test_trajectory_kinds_surfaces_and_fault_entries_are_typed_sections() -> None:
    document = load_config(
        None,
        {
            "trajectory": {"square": {"corner": "round"}, "command": {"timeout_s": 0.25}},
            "sim": {
                "physical": {"surface": {"preset": "grass", "mu": 0.5}},
                "faults": [
                    {"kind": "delay", "frames": ["WheelEncoder1"], "cycles": 2},
                    {"kind": "bus_off", "start_s": 1.0},
                ],
            },
        },
    )
    settings = settings_of(document)
    assert to_document(settings) == document  # nothing lost, every default filled in
    assert settings.trajectory.square == SquareSection(corner="round")
    assert settings.trajectory.command == CommandSection(timeout_s=0.25)
    assert settings.sim.physical.surface == TyreSurfaceSection(preset="grass", mu=0.5)
    assert settings.sim.faults == (
        DelayFault(kind="delay", frames=("WheelEncoder1",), cycles=2),
        BusOffFault(kind="bus_off", start_s=1.0),
    )
    assert load_settings(None, {"sim": {"physical": {"surface": "ice"}}}).sim.physical.surface == (
        "ice"
    )


def test_every_key_of_the_schema_is_typed() -> None:
    """No key is an opaque mapping or list: each nested mapping has its dataclass, each list
    of entries its dataclass per kind."""

    def walk(prefix: str, schema: dict) -> None:
        for name, spec in schema.items():
            key = f"{prefix}.{name}" if prefix else name
            if isinstance(spec, dict):
                walk(key, spec)
            elif spec.kind in ("mapping", "preset-or-mapping"):
                assert spec.section is not None, key
                walk(key, schema_of(spec.section))
            elif spec.kind == "entries":
                assert spec.variants, key
                for tag, variant in spec.variants.items():
                    walk(f"{key}[{tag}]", schema_of(variant))
            else:
                assert spec.kind in (
                    float,
                    int,
                    bool,
                    str,
                    "floats",
                    "ints",
                    "names",
                    "constraint-set",
                ), key

    walk("", SCHEMA)


def test_below_the_roots_no_code_indexes_the_config_document() -> None:
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    roots = {"firmware_py/config.py", "ssmp_tools/settings.py"}  # they check the raw document
    readers = [
        str(path.relative_to(repo))
        for package in ("firmware_py", "hal", "sim_bus", "ssmp_tools")
        for path in sorted((repo / package).rglob("*.py"))
        if str(path.relative_to(repo)) not in roots and "cfg[" in path.read_text(encoding="utf-8")
    ]
    assert readers == []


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
