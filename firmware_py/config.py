"""Configuration: YAML → validated, fully resolved settings, or one clear error line.

Every key is declared once, in :mod:`ssmp_config.schema` (a frozen dataclass per section, each
key a field with its type, range, default and doc); :func:`validate` walks that schema, so
unknown keys, wrong types and out-of-range values raise :class:`ConfigError` whose message names
the file and the dotted key, then checks the cross-key rules that need the model.  A file may
start with ``extends: other.yaml`` (relative to itself) and override only what differs.
:func:`load_config` gives the resolved document (a nested dict), :func:`settings_of` /
:func:`load_settings` the typed :class:`~ssmp_config.schema.Settings` built from it once at the
root.  Nothing here opens a bus or reads a clock.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import yaml

from ssmp_config.schema import (
    MAX_DURATION_S,
    SCHEMA,
    ControllerSection,
    Field,
    GroundSection,
    PlatformSection,
    Settings,
    TrajectorySection,
    build,
    schema_of,
)

CONFIG_DIR = Path(str(resources.files("ssmp_config")))  # config/ in a checkout, package data
DEFAULT_CONFIG = CONFIG_DIR / "default.yaml"

SectionT = TypeVar("SectionT")


class ConfigError(ValueError):
    """Invalid configuration; the message is one line naming the key and the value.

    ``keys`` are the dotted keys a cross-field rule involves (the first is the one the message
    names), so that a caller that merged overrides (the CLI) can blame the one the user gave.
    """

    def __init__(self, message: str, keys: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.keys = keys


class _Loader(yaml.SafeLoader):
    """YAML 1.1 as PyYAML reads it, plus exponent numbers without a dot (``1e9``) as floats."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def robust_control_settings(c: ControllerSection) -> dict[str, Any]:
    """The ``ControllerSettings`` fields of the robust additions (issue 11) of ``controller``."""
    from firmware_py.control.governor import GovernorSettings
    from firmware_py.control.ground_estimation import GroundEstimationSettings
    from firmware_py.control.traction import TractionSettings

    g, t, e = c.governor, c.traction, c.ground_estimation
    return {
        "clip_feedback": c.clip_feedback,
        "sideslip_rate": c.sideslip_rate,
        "traction": TractionSettings(
            t.enabled,
            t.slip_ratio_limit,
            t.speed_floor,
            t.proportional_gain,
            t.integral_gain,
            t.headroom,
            t.recovery_rate,
        ),
        "governor": GovernorSettings(
            g.enabled,
            g.deceleration,
            g.acceleration,
            g.min_ratio,
            g.target_usage,
            g.gain,
            g.count_torque_limit,
            g.lookahead_s,
            g.lookahead_step_s,
            g.heading_tolerance,
            g.corner_yaw_acceleration,
        ),
        "ground_estimation": GroundEstimationSettings(
            e.enabled,
            e.lateral_gain,
            e.rolling_gain,
            (e.lateral_scale_bounds[0], e.lateral_scale_bounds[1]),
            (e.rolling_bounds[0], e.rolling_bounds[1]),
            e.min_speed,
        ),
    }


def _check_robust_control(cfg: Mapping[str, Any], source: str) -> None:
    from firmware_py.control.governor import GovernorSettingsError
    from firmware_py.control.ground_estimation import GroundEstimationSettingsError
    from firmware_py.control.traction import TractionSettingsError

    try:
        robust_control_settings(build(ControllerSection, cfg["controller"]))
    except (GovernorSettingsError, GroundEstimationSettingsError, TractionSettingsError) as exc:
        raise ConfigError(f"{source}: {exc}") from None


def _type_name(kind: Any) -> str:
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        kind, str(kind)
    )


def _validate_leaf(key: str, field: Field, value: Any) -> Any:
    if value is None:
        if field.nullable:
            return None
        raise ConfigError(f"{key}: must be set, got null")
    kind = field.kind
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: must be an integer, got {value!r}")
    elif kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: must be true or false, got {value!r}")
    elif kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: must be a string, got {value!r}")
        if field.choices is not None and value not in field.choices:
            raise ConfigError(f"{key}: must be one of {', '.join(field.choices)}; got {value!r}")
    elif kind == "floats":
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: must be a list of {field.length} numbers, got {value!r}")
        if field.length is not None and len(value) != field.length:
            raise ConfigError(f"{key}: must have {field.length} numbers, got {len(value)}")
        items = []
        for index, item in enumerate(value):
            items.append(_validate_leaf(f"{key}[{index}]", Field(float, None), item))
        value = items
    elif kind == "ints":
        if not isinstance(value, list | tuple) or not value:
            raise ConfigError(f"{key}: must be a non-empty list of integers, got {value!r}")
        for index, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, int) or item < 0:
                raise ConfigError(f"{key}[{index}]: must be a CPU number >= 0, got {item!r}")
        value = list(value)
    elif kind == "names":
        if isinstance(value, str) or not isinstance(value, list | tuple) or not value:
            raise ConfigError(f"{key}: must be a non-empty list of names, got {value!r}")
        for index, item in enumerate(value):
            if not isinstance(item, str) or not item:
                raise ConfigError(f"{key}[{index}]: must be a name, got {item!r}")
        value = list(value)
    elif kind == "entries":
        return _validate_entries(key, field, value)
    elif kind == "preset-or-mapping" and isinstance(value, str):
        if field.choices is not None and value not in field.choices:
            raise ConfigError(f"{key}: must be one of {', '.join(field.choices)}; got {value!r}")
    elif kind in ("mapping", "preset-or-mapping"):
        if not isinstance(value, Mapping):
            expected = "a preset name or a mapping" if kind != "mapping" else "a mapping"
            raise ConfigError(f"{key}: must be {expected}, got {value!r}")
        if field.section is not None:
            return _validate_section(key, schema_of(field.section), value)
        value = dict(value)
    elif kind == "constraint-set":
        if isinstance(value, bool) or not isinstance(value, str | int):
            raise ConfigError(f"{key}: must be a string of wheel numbers like '124', got {value!r}")
        value = str(value)
    if field.check is not None:
        problem = field.check(value)
        if problem is not None:
            raise ConfigError(f"{key}: {problem}")
    return value


def _validate_entries(key: str, field: Field, value: Any) -> list[dict[str, Any]]:
    """A list of mappings tagged by ``kind``: each walked as the dataclass of its kind."""
    variants = field.variants or {}
    if not isinstance(value, list | tuple):
        raise ConfigError(f"{key}: must be a list, got {value!r}")
    every_key = {name for cls in variants.values() for name in schema_of(cls)}
    entries = []
    for index, entry in enumerate(value):
        where = f"{key}[{index}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where}: must be a mapping, got {entry!r}")
        if "kind" not in entry:
            raise ConfigError(f"{where}.kind: missing (one of {', '.join(variants)})")
        tag = entry["kind"]
        if not isinstance(tag, str) or tag not in variants:
            raise ConfigError(f"{where}.kind: must be one of {', '.join(variants)}; got {tag!r}")
        schema = schema_of(variants[tag])
        for name in entry:
            if name not in schema and name in every_key:
                raise ConfigError(f"{where}.{name}: not used by kind {tag}")
        entries.append(_validate_section(where, schema, entry))
    return entries


def _validate_section(prefix: str, schema: Mapping[str, Any], data: Any) -> dict[str, Any]:
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix}: must be a mapping, got {data!r}")
    unknown = [k for k in data if k not in schema]
    if unknown:
        known = ", ".join(schema) or "none"
        raise ConfigError(f"{prefix}.{unknown[0]}: unknown key (known keys: {known})")
    out: dict[str, Any] = {}
    for name, spec in schema.items():
        key = f"{prefix}.{name}"
        if isinstance(spec, Field):
            if spec.required and name not in data:
                raise ConfigError(f"{key}: missing")
            value = data.get(name, copy.deepcopy(spec.default))
            out[name] = _validate_leaf(key, spec, value)
        else:
            out[name] = _validate_section(key, spec, data.get(name))
    return out


def _deep_merge(base: dict[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    merged = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = _deep_merge(dict(merged[key]), value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _read_yaml(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    path = path.resolve()
    if path in seen:
        raise ConfigError(f"{path}: 'extends' loops back to itself")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{path}:{line}: not UTF-8 (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
            "save the file as UTF-8"
        ) from None
    try:
        data = yaml.load(text, Loader=_Loader)  # a SafeLoader subclass: safe
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}:{where}: {problem}") from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: the top level must be a mapping of sections")
    data = dict(data)
    parent = data.pop("extends", None)
    if parent is not None:
        if not isinstance(parent, str):
            raise ConfigError(f"{path}: extends: must be a file name, got {parent!r}")
        base = _read_yaml(path.parent / parent, (*seen, path))
        data = _deep_merge(base, data)
    return data


SectionCheck = Callable[[dict[str, Any], str], None]
"""A check a layer above the firmware adds (the tooling checks ``sim.*`` with the simulator's own
settings classes): called with the resolved tree and the source name; raises ConfigError."""


def validate(
    data: Mapping[str, Any],
    source: str = "config",
    base_dir: Path | None = None,
    checks: tuple[SectionCheck, ...] = (),
) -> dict[str, Any]:
    """Check a raw config tree and fill every default; raises ConfigError.

    ``base_dir`` resolves a relative ``trajectory.file`` (normally the config file's folder);
    ``checks`` run last, on the resolved tree (the firmware itself never reads ``sim``).
    """
    unknown = [k for k in data if k not in SCHEMA]
    if unknown:
        raise ConfigError(
            f"{source}: {unknown[0]}: unknown section (sections: {', '.join(SCHEMA)})"
        )
    try:
        resolved = _validate_section("", SCHEMA, data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {str(exc).lstrip('.')}") from None
    _resolve_platform(resolved["platform"])
    _check_semantics(resolved, source)
    duration = _check_trajectory(resolved, source, base_dir)
    sim_given = data.get("sim")
    if duration is not None and not (
        isinstance(sim_given, Mapping) and sim_given.get("duration_s") is not None
    ):
        resolved["sim"]["duration_s"] = min(float(duration), MAX_DURATION_S)
    for check in checks:
        check(resolved, source)
    return resolved


def parse_section(cls: type[SectionT], data: Any, prefix: str) -> SectionT:
    """One section of the schema (``cls``) from a raw mapping, by the same walk and with the
    same one-line errors as a config file: unknown keys, types and bounds, defaults filled.
    The mission server parses a requested trajectory with it; raises ConfigError."""
    return build(cls, _validate_section(prefix, schema_of(cls), data))


def trajectory_section(cfg: Settings | Mapping[str, Any]) -> TrajectorySection:
    """The typed ``trajectory`` section, as :func:`firmware_py.trajectory.make_trajectory`
    takes it."""
    return settings_of(cfg).trajectory


def _check_trajectory(cfg: dict[str, Any], source: str, base_dir: Path | None) -> float | None:
    """Build the trajectory once (errors name the key or FILE:line); its length in s when it
    has one (a waypoint file), which is the run's default ``sim.duration_s``."""
    from firmware_py.trajectory import TrajectoryError, make_trajectory

    section = cfg["trajectory"]
    if section["file"] is not None and base_dir is not None:
        path = Path(section["file"])
        section["file"] = str(path if path.is_absolute() else (base_dir / path).resolve())
    try:
        trajectory = make_trajectory(build(TrajectorySection, section))
    except TrajectoryError as exc:
        key = "trajectory.file" if section["kind"] == "file" else f"trajectory.{section['kind']}"
        raise ConfigError(f"{source}: {exc}", keys=(key,)) from None
    return trajectory.duration_s if section["kind"] == "file" else None


def _resolve_platform(platform: dict[str, Any]) -> None:
    mc, mw = platform["chassis_mass"], platform["wheel_mass"]
    a, b, r = platform["axle_distance"], platform["half_width"], platform["wheel_radius"]
    if platform["wheel_inertia"] is None:
        platform["wheel_inertia"] = 0.5 * mw * r**2
    if platform["yaw_inertia"] is None:
        platform["yaw_inertia"] = 2 * mw * a**2 + mw * r**2 + mc * (a**2 + b**2) / 3.0
    if platform["com_offset"] is None:
        platform["com_offset"] = [a / 4.0, -b / 4.0]
    if platform["wheel_x"] is None:
        platform["wheel_x"] = [a / 2.0, -a / 2.0, -a / 2.0, a / 2.0]


def _check_semantics(cfg: dict[str, Any], source: str) -> None:
    # Imported here: the model imports nothing from config, config builds model objects.
    from firmware_py.model.constraint_set import ConstraintSet, ConstraintSetError
    from firmware_py.model.feasibility import InfeasibleConstraintSet, require_feasible

    platform = cfg["platform"]
    wx = platform["wheel_x"]
    if not (wx[0] == wx[3] and wx[1] == wx[2] and wx[0] > wx[1]):
        raise ConfigError(
            f"{source}: platform.wheel_x: wheels 1 and 4 form the front axle and 2 and 3 the rear "
            f"one (x1 = x4 > x2 = x3), got {wx!r}"
        )
    cx, cy = platform["com_offset"]
    if not (wx[1] <= cx <= wx[0] and -platform["half_width"] <= cy <= platform["half_width"]):
        raise ConfigError(
            f"{source}: platform.com_offset: the centre of mass must lie over the wheel base, "
            f"got {platform['com_offset']!r}"
        )
    m, icw = platform["chassis_mass"], platform["yaw_inertia"]
    if icw <= m * (cx**2 + cy**2):
        raise ConfigError(
            f"{source}: platform.yaw_inertia: {icw!r} kg·m² about (x, y) is not more than "
            f"mc·|d|² = {m * (cx**2 + cy**2):.4g}: the inertia about the centre of mass "
            "would be ≤ 0"
        )
    _check_robust_control(cfg, source)
    kd = cfg["controller"]["kd"]
    if any(k <= 0 for k in kd):
        raise ConfigError(f"{source}: controller.kd: gains must be > 0, got {kd!r}")
    try:
        constraint_set = ConstraintSet.parse(cfg["controller"]["constraint_set"])
    except ConstraintSetError as exc:
        raise ConfigError(f"{source}: controller.constraint_set: {exc}") from None
    cfg["controller"]["constraint_set"] = constraint_set.label
    try:
        require_feasible(platform_parameters(cfg), constraint_set)
    except InfeasibleConstraintSet as exc:
        raise ConfigError(f"{source}: controller.constraint_set: {exc}") from None
    _check_safety(cfg, source)
    _check_timing(cfg, source)


#: Keys whose time must exceed one control period: each is refreshed once per period (the answers
#: to every SYNC), so a window at or below the period expires between two refreshes.
PER_PERIOD_WINDOWS: tuple[tuple[str, str, str], ...] = (
    ("estimator", "stale_after_s", "an encoder frame is stale after it"),
    ("runtime", "encoder_timeout_s", "the loop faults on an encoder silent this long"),
    ("runtime", "localization_timeout_s", "the loop faults on a pose silent this long"),
    ("drivers", "command_timeout_s", "the drives drop a torque command this old"),
)


def cycle_period_range_s() -> tuple[float, float]:
    """The control periods (s) Sync.CyclePeriod can carry, from the DBC's signal range."""
    from hal.codec import Codec  # the DBC parse is cached per process

    spec = Codec.default().signal("Sync", "CyclePeriod")
    return float(spec.minimum) * 1e-6, float(spec.maximum) * 1e-6


def command_timeout_range_s() -> tuple[float, float]:
    """The drive command timeouts (s) TorqueCommandL/R.CommandTimeout can carry (1 ms steps
    from 1 ms; 0 on the bus means the drive's own), from the DBC's signal range."""
    from hal.codec import Codec  # the DBC parse is cached per process

    codec = Codec.default()
    longest = min(
        float(codec.signal(frame, "CommandTimeout").maximum)
        for frame in ("TorqueCommandL", "TorqueCommandR")
    )
    return 1e-3, longest * 1e-3


def _check_timing(cfg: dict[str, Any], source: str) -> None:
    """Cross-field rules on the control period 1/controller.rate_hz; each error names the rate
    first and lists the other key in ``keys``."""
    rate = cfg["controller"]["rate_hz"]
    period = 1.0 / rate
    rate_key = "controller.rate_hz"
    shortest, longest = cycle_period_range_s()
    if not shortest <= round(period * 1e6) * 1e-6 <= longest:
        raise ConfigError(
            f"{source}: {rate_key}: {rate:g} Hz is a period of {period * 1e3:.4g} ms, outside "
            f"the {shortest * 1e6:.0f}..{longest * 1e6:.0f} µs Sync.CyclePeriod of the DBC "
            f"carries (rates {1.0 / longest:.4g}..{1.0 / shortest:.4g} Hz)",
            keys=(rate_key,),
        )
    command_timeout = cfg["drivers"]["command_timeout_s"]
    low, high = command_timeout_range_s()
    if cfg["drivers"]["protocol"] == "native" and not low <= round(command_timeout, 3) <= high:
        raise ConfigError(
            f"{source}: drivers.command_timeout_s: {command_timeout!r} s is outside the "
            f"{low:g}..{high:g} s the DBC's TorqueCommand CommandTimeout carries (1 ms steps)",
            keys=("drivers.command_timeout_s",),
        )
    for section, name, meaning in PER_PERIOD_WINDOWS:
        window = cfg[section][name]
        if window <= period:
            raise ConfigError(
                f"{source}: {rate_key}: {rate:g} Hz is a period of {period * 1e3:.4g} ms, not "
                f"shorter than {section}.{name} = {window:g} s ({meaning}); raise the rate "
                f"above {1.0 / window:g} Hz or lengthen {section}.{name}",
                keys=(rate_key, f"{section}.{name}"),
            )
    max_step = cfg["sim"]["max_step_s"]
    if max_step > period:
        raise ConfigError(
            f"{source}: sim.max_step_s: {max_step!r} s is longer than the control period "
            f"1/{rate:g} s ({rate_key}); the plant's integration step must fit in it",
            keys=("sim.max_step_s", rate_key),
        )


def _check_safety(cfg: dict[str, Any], source: str) -> None:
    """Cross-key checks of the ``safety`` block (issue 12)."""
    safety = cfg["safety"]
    period = 1.0 / cfg["controller"]["rate_hz"]
    pulse, timeout = safety["fault_reset_pulse_s"], safety["fault_reset_timeout_s"]
    if timeout <= pulse:
        raise ConfigError(
            f"{source}: safety.fault_reset_timeout_s: {timeout!r} s must be longer than "
            f"safety.fault_reset_pulse_s ({pulse!r} s)"
        )
    budget = safety["receive_max_time_s"]
    if budget is not None and budget >= period:
        raise ConfigError(
            f"{source}: safety.receive_max_time_s: {budget!r} s leaves nothing of the control "
            f"period 1/{cfg['controller']['rate_hz']:g} s"
        )
    stall = safety["loop_stall_s"]
    if stall is not None and stall <= period:
        raise ConfigError(
            f"{source}: safety.loop_stall_s: {stall!r} s must be longer than the control "
            f"period 1/{cfg['controller']['rate_hz']:g} s"
        )


def load_config(
    path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    checks: tuple[SectionCheck, ...] = (),
) -> dict[str, Any]:
    """Read, merge ``overrides`` (a nested mapping) over the file, validate and resolve."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    data = _read_yaml(path)
    if overrides:
        data = _deep_merge(data, overrides)
    return validate(data, source=str(path), base_dir=path.resolve().parent, checks=checks)


# --- typed views ---------------------------------------------------------------------------------


def settings_of(cfg: Settings | Mapping[str, Any]) -> Settings:
    """The typed settings of a validated, resolved document (what :func:`load_config` and
    :func:`validate` return); built without any further check. Settings pass through."""
    if isinstance(cfg, Settings):
        return cfg
    return build(Settings, cfg)


def load_settings(
    path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    checks: tuple[SectionCheck, ...] = (),
) -> Settings:
    """:func:`load_config`, typed: the one parse of a config file into :class:`Settings`."""
    return settings_of(load_config(path, overrides, checks))


def ground_model(section: GroundSection):  # -> GroundModel (imported lazily)
    from firmware_py.model.parameters import GroundModel

    return GroundModel(
        lateral_friction_coefficient=section.lateral_friction_coefficient,
        lateral_viscous=section.lateral_viscous,
        smoothing_velocity=section.smoothing_velocity,
        rolling_resistance=section.rolling_resistance,
    )


def platform_parameters(cfg: Settings | Mapping[str, Any]):  # -> PlatformParameters
    """The model's platform parameters (SI, body frame) of ``platform``."""
    from firmware_py.model.parameters import PlatformParameters

    p: PlatformSection = settings_of(cfg).platform
    return PlatformParameters(
        chassis_mass=p.chassis_mass,
        wheel_mass=p.wheel_mass,
        axle_distance=p.axle_distance,
        half_width=p.half_width,
        wheel_radius=p.wheel_radius,
        wheel_inertia=p.wheel_inertia,
        yaw_inertia=p.yaw_inertia,
        com_offset=(p.com_offset[0], p.com_offset[1]),
        wheel_x=(p.wheel_x[0], p.wheel_x[1], p.wheel_x[2], p.wheel_x[3]),
        torque_limit=p.torque_limit,
        gravity=p.gravity,
        ground=ground_model(p.ground),
    )


def controller_settings(cfg: Settings | Mapping[str, Any]):  # -> ControllerSettings
    """The tracking controller's settings (gains SI, rate Hz) of ``controller``."""
    from firmware_py.control.factitious import DynamicGains
    from firmware_py.control.samson import SamsonGains
    from firmware_py.control.tracking import ControllerSettings
    from firmware_py.model.constraint_set import ConstraintSet

    c = settings_of(cfg).controller
    return ControllerSettings(
        constraint_set=ConstraintSet.parse(c.constraint_set),
        samson=SamsonGains(c.k1, c.k2, c.k3),
        dynamic=DynamicGains((c.kd[0], c.kd[1]), c.k_factitious),
        rate_hz=c.rate_hz,
        slip_compensation=c.slip_compensation,
        **robust_control_settings(c),
    )


def plant_surface(cfg: Settings | Mapping[str, Any]) -> GroundSection:
    """The surface the simulated plant uses: ``sim.surface`` or, when null, ``platform.ground``."""
    settings = settings_of(cfg)
    surface = settings.sim.surface
    return surface if surface is not None else settings.platform.ground


def dump(cfg: Mapping[str, Any]) -> str:
    """The resolved configuration as YAML."""
    return yaml.safe_dump(_plain(cfg), sort_keys=False, default_flow_style=None)


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def reference_markdown() -> str:
    """The key reference of docs/configuration.md, generated from :data:`SCHEMA`."""
    lines = ["| key | type | default | meaning |", "|---|---|---|---|"]

    def cell(text: str) -> str:
        return text.replace("|", "\\|")  # a bar inside a table cell

    def walk(prefix: str, schema: Mapping[str, Any], skip: tuple[str, ...] = ()) -> None:
        for name, spec in schema.items():
            if name in skip:
                continue
            key = f"{prefix}.{name}" if prefix else name
            if isinstance(spec, Field) and spec.kind == "entries":
                variants = {tag: schema_of(cls) for tag, cls in (spec.variants or {}).items()}
                common = [k for k in next(iter(variants.values())) if k != "kind"]
                common = [k for k in common if all(k in v for v in variants.values())]
                lines.append(
                    f"| `{key}` | list | `[]` | {cell(spec.doc)}; each entry has a `kind` "
                    f"({', '.join(variants)}), which selects its other keys: |"
                )
                walk(f"{key}[]", {k: next(iter(variants.values()))[k] for k in common})
                for tag, variant in variants.items():
                    walk(f"{key}[{tag}]", variant, skip=("kind", *common))
            elif isinstance(spec, Field):
                kind = spec.kind if isinstance(spec.kind, str) else _type_name(spec.kind)
                if spec.choices:
                    kind = " \\| ".join(spec.choices)
                if spec.kind == "preset-or-mapping":
                    kind = f"{kind} or a mapping"
                default = "null" if spec.default is None else json_scalar(spec.default)
                if spec.required:
                    default = "required"
                lines.append(f"| `{key}` | {kind} | `{default}` | {cell(spec.doc)} |")
                if spec.section is not None and spec.kind == "preset-or-mapping":
                    walk(key, schema_of(spec.section))
            elif spec:
                walk(key, spec)
            else:
                lines.append(f"| `{key}` | mapping | `{{}}` | no keys yet |")

    walk("", SCHEMA)
    return "\n".join(lines) + "\n"


def json_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return str(value)
