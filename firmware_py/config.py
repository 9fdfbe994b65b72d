"""Configuration: YAML → validated, fully resolved settings, or one clear error line.

Every key is declared in :data:`SCHEMA` with its type, range and default; unknown keys, wrong
types and out-of-range values raise :class:`ConfigError` whose message names the file and the dotted
key.  A file may start with ``extends: other.yaml`` (relative to itself) and override only what
differs.  Nothing here opens a bus or reads a clock.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

CONFIG_DIR = Path(str(resources.files("ssmp_config")))  # config/ in a checkout, package data
DEFAULT_CONFIG = CONFIG_DIR / "default.yaml"


class ConfigError(ValueError):
    """Invalid configuration; the message is one line naming the key and the value.

    ``keys`` are the dotted keys a cross-field rule involves (the first is the one the message
    names), so that a caller that merged overrides (the CLI) can blame the one the user gave.
    """

    def __init__(self, message: str, keys: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.keys = keys


#: The longest run ``sim.duration_s`` accepts: one day of simulated time.
MAX_DURATION_S = 86_400.0


class _Loader(yaml.SafeLoader):
    """YAML 1.1 as PyYAML reads it, plus exponent numbers without a dot (``1e9``) as floats."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


Check = Callable[[Any], str | None]


def positive(value: Any) -> str | None:
    return None if value > 0 else f"must be > 0, got {value!r}"


def non_negative(value: Any) -> str | None:
    return None if value >= 0 else f"must be >= 0, got {value!r}"


def in_range(low: float, high: float) -> Check:
    def check(value: Any) -> str | None:
        return None if low <= value <= high else f"must be in [{low}, {high}], got {value!r}"

    return check


@dataclass(frozen=True)
class Field:
    """One leaf key: ``kind`` is float, int, bool, str, 'floats' (a list) or 'any-scalar'."""

    kind: Any
    default: Any
    check: Check | None = None
    nullable: bool = False
    length: int | None = None  # for 'floats'
    choices: tuple[str, ...] | None = None  # for str
    doc: str = ""


Schema = Mapping[str, "Field | Schema"]

GROUND_SCHEMA: dict[str, Field] = {
    "lateral_friction_coefficient": Field(
        float, 0.45, non_negative, doc="μ of the smoothed Coulomb lateral friction"
    ),
    "lateral_viscous": Field(float, 0.0, non_negative, doc="N·s/m per contact"),
    "smoothing_velocity": Field(
        float, 0.09, positive, doc="m/s, tanh smoothing of Coulomb friction"
    ),
    "rolling_resistance": Field(
        float, 0.0, non_negative, doc="dimensionless rolling resistance coefficient"
    ),
}


# --- issue 11: robust control (traction, governor, ground estimation, clipping feedback) ---------
ROBUST_CONTROL_SCHEMA: dict[str, Any] = {
    "clip_feedback": Field(
        bool, True, doc="feed the clipped torques back into the integrated extra references"
    ),
    "sideslip_rate": Field(
        bool, False, doc="slip compensation also feeds β̇ forward (off: see control-core.md)"
    ),
    "traction": {
        "enabled": Field(bool, True, doc="slip limiter on the driven wheels (M/T rates)"),
        "slip_ratio_limit": Field(
            float, 0.2, positive, doc="allowed |r·θ̇ − v_c| / max(|v_c|, speed_floor)"
        ),
        "speed_floor": Field(float, 0.1, positive, doc="m/s, floor of the slip denominator"),
        "proportional_gain": Field(
            float, 100.0, non_negative, doc="N·m per m/s of slip above the allowed"
        ),
        "integral_gain": Field(float, 400.0, positive, doc="N·m/s per m/s of slip margin"),
        "headroom": Field(
            float, 2.0, positive, doc="N·m the bound may sit above the torque last applied"
        ),
        "recovery_rate": Field(
            float, 20.0, positive, doc="N·m/s the bound climbs back while the wheel grips"
        ),
    },
    "governor": {
        "enabled": Field(bool, True, doc="re-time the path (0 ≤ ṡ ≤ 1) while limited"),
        "deceleration": Field(float, 0.5, positive, doc="1/s, ṡ falls this fast while limited"),
        "acceleration": Field(float, 0.1, positive, doc="1/s, ṡ recovers this fast towards 1"),
        "min_ratio": Field(float, 0.02, in_range(0.0, 1.0), doc="lowest path-speed ratio ṡ"),
        "target_usage": Field(
            float, 0.8, doc="limit usage ρ* held: max(|τ|/τ_max, |slip|/allowed), in (0, 1]"
        ),
        "gain": Field(float, 2.0, positive, doc="1/s of s̈ per unit of usage error"),
        "count_torque_limit": Field(
            bool, False, doc="usage also counts |τ asked|/τ_max; false: the slip usage only"
        ),
        "lookahead_s": Field(
            float, 2.0, non_negative, doc="s of path time scanned for turns ahead (0: off)"
        ),
        "lookahead_step_s": Field(
            float, 0.05, positive, doc="s of path time per look-ahead interval"
        ),
        "heading_tolerance": Field(
            float, 0.5, non_negative, doc="rad: the usage also counts |φd − φ|/this (0: off)"
        ),
    },
    "ground_estimation": {
        "enabled": Field(bool, True, doc="adapt θ = (lateral scale, c_rr) of platform.ground"),
        "lateral_gain": Field(float, 0.02, non_negative, doc="Γ of the lateral scale"),
        "rolling_gain": Field(float, 0.03, non_negative, doc="Γ of c_rr"),
        "lateral_scale_bounds": Field(
            "floats", [0.2, 5.0], length=2, doc="[low, high] of the lateral scale (1: as given)"
        ),
        "rolling_bounds": Field("floats", [0.0, 0.2], length=2, doc="[low, high] of c_rr"),
        "min_speed": Field(float, 0.2, non_negative, doc="m/s, frozen below this forward speed"),
    },
}


def robust_control_settings(c: Mapping[str, Any]) -> dict[str, Any]:
    """The ``ControllerSettings`` fields of the block above, from the ``controller`` section."""
    from firmware_py.control.governor import GovernorSettings
    from firmware_py.control.ground_estimation import GroundEstimationSettings
    from firmware_py.control.traction import TractionSettings

    g, t, e = c["governor"], c["traction"], c["ground_estimation"]
    return {
        "clip_feedback": c["clip_feedback"],
        "sideslip_rate": c["sideslip_rate"],
        "traction": TractionSettings(
            t["enabled"],
            t["slip_ratio_limit"],
            t["speed_floor"],
            t["proportional_gain"],
            t["integral_gain"],
            t["headroom"],
            t["recovery_rate"],
        ),
        "governor": GovernorSettings(
            g["enabled"],
            g["deceleration"],
            g["acceleration"],
            g["min_ratio"],
            g["target_usage"],
            g["gain"],
            g["count_torque_limit"],
            g["lookahead_s"],
            g["lookahead_step_s"],
            g["heading_tolerance"],
        ),
        "ground_estimation": GroundEstimationSettings(
            e["enabled"],
            e["lateral_gain"],
            e["rolling_gain"],
            (e["lateral_scale_bounds"][0], e["lateral_scale_bounds"][1]),
            (e["rolling_bounds"][0], e["rolling_bounds"][1]),
            e["min_speed"],
        ),
    }


def _check_robust_control(cfg: Mapping[str, Any], source: str) -> None:
    from firmware_py.control.governor import GovernorSettingsError
    from firmware_py.control.ground_estimation import GroundEstimationSettingsError
    from firmware_py.control.traction import TractionSettingsError

    try:
        robust_control_settings(cfg["controller"])
    except (GovernorSettingsError, GroundEstimationSettingsError, TractionSettingsError) as exc:
        raise ConfigError(f"{source}: {exc}") from None


# -------------------------------------------------------------------------------------------------


def _realtime_fields(what: str) -> dict[str, Field]:
    """The real-time section (runtime.realtime, sim.realtime) for the process running ``what``."""
    return {
        "sched_fifo_priority": Field(
            int, None, in_range(1, 99), nullable=True, doc="SCHED_FIFO priority; null: off"
        ),
        "mlockall": Field(bool, False, doc="lock the process memory"),
        "cpu_affinity": Field("ints", None, nullable=True, doc=f"CPUs to pin {what} to"),
        "gc_freeze": Field(bool, True, doc="freeze the GC after start-up, none in the loop"),
    }


SCHEMA: dict[str, Any] = {
    "platform": {
        "chassis_mass": Field(float, 30.0, positive, doc="kg, wheel masses lumped in"),
        "wheel_mass": Field(float, 3.0, positive, doc="kg"),
        "axle_distance": Field(float, 0.8, positive, doc="a, m"),
        "half_width": Field(float, 0.3, positive, doc="b, m"),
        "wheel_radius": Field(float, 0.254, positive, doc="r, m"),
        "wheel_inertia": Field(float, None, positive, nullable=True, doc="Iw kg·m²; null: ½·mw·r²"),
        "yaw_inertia": Field(
            float,
            None,
            positive,
            nullable=True,
            doc="Icw kg·m² about (x, y); null: 2·mw·a² + mw·r² + mc·(a² + b²)/3",
        ),
        "com_offset": Field(
            "floats", None, nullable=True, length=2, doc="m body frame; null: (a/4, −b/4)"
        ),
        "wheel_x": Field(
            "floats",
            None,
            nullable=True,
            length=4,
            doc="m body frame; null: (a/2, −a/2, −a/2, a/2)",
        ),
        "torque_limit": Field(float, 40.0, positive, doc="N·m per driven wheel"),
        "gravity": Field(float, 9.81, positive, doc="m/s²"),
        "ground": GROUND_SCHEMA,
    },
    "controller": {
        "constraint_set": Field("constraint-set", "1234", doc="wheels without longitudinal slip"),
        "k1": Field(float, 1.0, positive, doc="1/s"),
        "k2": Field(float, 0.5, positive, doc="1/s"),
        "k3": Field(float, 0.5, positive, doc="1/m², Samson's lateral-error gain"),
        "kd": Field("floats", [20.0, 20.0], length=2, doc="N·m·s/rad for η1, η2"),
        "k_factitious": Field(float, 20.0, positive, doc="N·m·s/rad for η3 and free-wheel slips"),
        "rate_hz": Field(float, 500.0, positive, doc="control rate"),
        "slip_compensation": Field(
            bool, False, doc="feed the slip estimate η3r into the kinematic law"
        ),
        "kind": Field(
            str,
            "factitious",
            choices=("factitious", "baseline"),
            doc="factitious: the model-based law; baseline: Samson + per-wheel PI speed loops",
        ),
        **ROBUST_CONTROL_SCHEMA,
        "baseline": {
            "kp": Field(float, 40.0, positive, doc="N·m·s/rad, wheel-speed loop P gain"),
            "ki": Field(float, 1376.0, non_negative, doc="N·m/rad, wheel-speed loop I gain"),
            "integral_limit": Field(
                float, None, positive, nullable=True, doc="N·m; null: platform.torque_limit"
            ),
            "track_scale": Field(
                float, 1.0, positive, doc="effective half track / b (skid-steer calibration)"
            ),
        },
    },
    "estimator": {
        "counts_per_rev": Field(int, 4096, positive, doc="quadrature edges per wheel revolution"),
        "timer_hz": Field(float, 1.0e6, positive, doc="encoder node timer"),
        "max_edge_age_s": Field(float, 0.5, positive, doc="no edge for this long → velocity 0"),
        "stale_after_s": Field(float, 0.02, positive, doc="no frame for this long → invalid"),
    },
    "trajectory": {
        "kind": Field(str, "circle", choices=("circle", "square", "figure8", "file", "command")),
        "circle": Field("mapping", {}),
        "square": Field("mapping", {}),
        "figure8": Field("mapping", {}),
        "file": Field(str, None, nullable=True, doc="CSV path with t,x,y"),
        "command": Field(
            "mapping",
            {},
            doc="kind command: limits of the reference unicycle (docs/commands.md)",
        ),
        "start_ramp_s": Field(
            float, 5.0, non_negative, doc="ramp up from standstill over this time; 0: none"
        ),
    },
    "bus": {
        "interface": Field(str, "virtual", doc="python-can interface"),
        "channel": Field(str, "ssmp", doc="python-can channel"),
        "bitrate": Field(int, 1_000_000, positive, doc="bit/s"),
        "fd": Field(bool, False),
        "receive_own_messages": Field(bool, False),
        "port": Field(
            int,
            None,
            in_range(1, 65535),
            nullable=True,
            doc="UDP port of interface udp_multicast; null: python-can's 43113",
        ),
    },
    "drivers": {
        "protocol": Field(str, "native", choices=("native", "cia402")),
        "left_node_id": Field(int, 1, in_range(1, 127), doc="CANopen node id of the wheel-1 drive"),
        "right_node_id": Field(
            int, 2, in_range(1, 127), doc="CANopen node id of the wheel-4 drive"
        ),
        "status_timeout_s": Field(float, 0.05, positive),
        "rated_torque_nm": Field(float, 40.0, positive, doc="CiA 402 0x6076 fallback"),
        "heartbeat_timeout_s": Field(
            float, 0.15, positive, doc="CiA 402: drive heartbeat lost after this"
        ),
        "sdo_timeout_s": Field(float, 0.1, positive, doc="CiA 402: one SDO request"),
        "command_timeout_s": Field(
            float, 0.02, positive, doc="native: timeout the drive applies to torque commands"
        ),
    },
    "runtime": {
        "encoder_timeout_s": Field(
            float, 0.02, positive, doc="an encoder silent (or invalid) this long → FAULT"
        ),
        "localization_timeout_s": Field(
            float, 0.02, positive, doc="no pose/twist frame this long → FAULT"
        ),
        "driver_timeout_s": Field(float, 0.05, positive, doc="no driver status this long → FAULT"),
        "collect_timeout_s": Field(
            float, 0.0005, non_negative, doc="bounded wait for this cycle's frames after SYNC"
        ),
        "collect_poll": Field(
            bool, True, doc="poll the bus in that wait (no wake-up per frame; burns CPU there)"
        ),
        "measurement": Field(
            str,
            "current_cycle",
            choices=("current_cycle", "previous_cycle"),
            doc="control on the answers to this tick's SYNC (waited for) or on those to the "
            "previous one (read while the loop waits for its deadline; one period more delay)",
        ),
        "max_consecutive_misses": Field(int, 5, positive, doc="deadline misses in a row → FAULT"),
        "e2e_reject_limit": Field(
            int, 20, positive, doc="rejected frames within e2e_reject_window_s → FAULT"
        ),
        "e2e_reject_window_s": Field(float, 1.0, positive),
        "heartbeat_period_s": Field(float, 0.01, positive, doc="ControllerHeartbeat period"),
        "startup_timeout_s": Field(
            float, 2.0, positive, doc="READY needs fresh inputs within this"
        ),
        "tick_history": Field(int, 4096, positive, doc="ring buffer of per-tick figures"),
        "realtime": _realtime_fields("the loop"),
        "telemetry": {
            "path": Field(str, None, nullable=True, doc="telemetry file per run; null: none"),
            "decimation": Field(int, 1, positive, doc="write every N-th tick"),
        },
        "mission": {  # the mission socket (docs/commands.md), served off the control thread
            "socket_path": Field(
                str, None, nullable=True, doc="Unix socket of `ssmp ctl` (mode 0660); null: off"
            ),
            "socket_group": Field(
                str, None, nullable=True, doc="group owning the socket; null: the daemon's"
            ),
            "max_clients": Field(int, 8, positive, doc="connections at once; more are refused"),
            "max_line_bytes": Field(int, 65536, positive, doc="longest request line"),
            "idle_timeout_s": Field(
                float, 30.0, positive, doc="close a connection without a request this long"
            ),
            "reply_timeout_s": Field(
                float, 1.0, positive, doc="the loop must take a request within this"
            ),
            "max_requests_per_s": Field(float, 50.0, positive, doc="per connection"),
            "max_pending": Field(int, 4, positive, doc="requests in flight per connection"),
            "pause_ramp_s": Field(
                float, 2.0, positive, doc="pause/stop: path-speed ratio from 1 to 0 in this time"
            ),
            "max_start_offset_m": Field(
                float, 0.5, positive, doc="start refused when the path begins farther away"
            ),
        },
        "odometry": {  # OdometryPose/OdometryTwist out (docs/commands.md)
            "period_s": Field(
                float, 0.02, positive, doc="odometry frame pair period; DBC cycle time 20 ms"
            ),
        },
    },
    # Issue 12, safety: E-stop and drive supervision, receive budget, fault reset (docs/deploy.md).
    "safety": {
        "estop_timeout_s": Field(
            float,
            None,
            positive,
            nullable=True,
            doc="no valid EStop frame this long (once heard) → ESTOP EStopTimeout; "
            "null: from the DBC, 3 EStop cycles of 100 ms = 0.3 s",
        ),
        "estop_required": Field(
            bool, False, doc="READY only once the E-stop node has been heard (vehicle: true)"
        ),
        "torque_ramp_s": Field(
            float,
            0.5,
            non_negative,
            doc="after any (re-)enable the torque limit ramps from 0 to platform.torque_limit "
            "over this; 0: no ramp",
        ),
        "torque_tolerance_nm": Field(
            float, 10.0, positive, doc="N·m, |reported − commanded| torque beyond this …"
        ),
        "torque_implausible_s": Field(
            float, 0.1, positive, doc="… for longer than this → FAULT TorqueImplausible"
        ),
        "loop_stall_s": Field(
            float,
            None,
            positive,
            nullable=True,
            doc="a tick this long after the previous one → FAULT LoopStall; "
            "null: drivers.command_timeout_s",
        ),
        "receive_max_frames": Field(
            int,
            None,
            positive,
            nullable=True,
            doc="frames one tick's drain may read; null: ceil(bitrate / 47 bit / rate_hz)",
        ),
        "receive_max_time_s": Field(
            float,
            None,
            positive,
            nullable=True,
            doc="time one tick's drain may take; null: a quarter of the control period",
        ),
        "flood_ticks": Field(
            int, 3, positive, doc="ticks in a row with the receive budget exhausted → FAULT"
        ),
        "spin_slip_m_s": Field(
            float, 1.5, positive, doc="m/s, a wheel's longitudinal slip beyond this …"
        ),
        "spin_time_s": Field(float, 0.2, positive, doc="… for longer than this → FAULT WheelSpin"),
        "fault_reset_pulse_s": Field(
            float, 0.02, positive, doc="reset: FaultReset / controlword bit 7 held high this long"
        ),
        "fault_reset_timeout_s": Field(
            float,
            1.0,
            positive,
            doc="reset: drives not ready this long after it → FAULT FaultResetFailed",
        ),
    },
    "sim": {
        "plant": Field(
            str,
            "ideal",
            choices=("ideal", "physical"),
            doc="ideal: constrained model of the same S; physical: tyre friction, no constraints",
        ),
        "physical": Field(
            "mapping", {}, doc="physical plant: surface preset/mapping, motor, bearings"
        ),
        "link": Field(
            str,
            "bus",
            choices=("bus", "direct"),
            doc="bus: CAN frames on the in-process virtual bus; direct: control core only",
        ),
        "duration_s": Field(
            float,
            100.0,
            lambda v: (
                None
                if 0 < v <= MAX_DURATION_S
                else f"must be in (0, {MAX_DURATION_S:g}] s (at most one day), got {v!r}"
            ),
            doc="simulated seconds, at most 86400 (one day); a CSV trajectory's length if unset",
        ),
        "max_step_s": Field(float, 0.001, positive, doc="plant integration step"),
        "surface": Field(
            "mapping", None, nullable=True, doc="plant surface; null: platform.ground"
        ),
        "initial_offset": Field(
            "floats",
            [0.0, 0.5, 0.2],
            length=3,
            doc="forward m, lateral m, heading rad from the path at t=0",
        ),
        "seed": Field(int, 0, non_negative),
        "encoder": Field("mapping", {}, doc="encoder nodes: counts_per_rev, timer_hz, mode, …"),
        "driver": Field("mapping", {}, doc="emulated drivers: command_timeout_s, status_period_s"),
        "localization": Field("mapping", {}, doc="localisation node noise"),
        "faults": Field("list", [], doc="fault injections (docs/simulator.md)"),
        "truth_log": Field(str, None, nullable=True, doc="CSV of the plant's truth per SYNC"),
        "realtime": _realtime_fields("the plant"),  # `ssmp plant` only (its own process)
    },
}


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
    elif kind == "list":
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: must be a list, got {value!r}")
        value = list(value)
    elif kind == "mapping":
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: must be a mapping, got {value!r}")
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


def trajectory_section(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The ``trajectory`` section as :func:`firmware_py.trajectory.make_trajectory` takes it."""
    return {k: v for k, v in cfg["trajectory"].items() if v is not None}


def _check_trajectory(cfg: dict[str, Any], source: str, base_dir: Path | None) -> float | None:
    """Build the trajectory once (errors name the key or FILE:line); its length in s when it
    has one (a waypoint file), which is the run's default ``sim.duration_s``."""
    from firmware_py.trajectory import TrajectoryError, make_trajectory

    section = cfg["trajectory"]
    if section["file"] is not None and base_dir is not None:
        path = Path(section["file"])
        section["file"] = str(path if path.is_absolute() else (base_dir / path).resolve())
    try:
        trajectory = make_trajectory(trajectory_section(cfg))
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
    for section in ("sim",):
        surface = cfg[section]["surface"]
        if surface is not None:
            try:
                cfg[section]["surface"] = _validate_section(
                    f"{section}.surface", GROUND_SCHEMA, surface
                )
            except ConfigError as exc:
                raise ConfigError(f"{source}: {exc}") from None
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


def ground_model(section: Mapping[str, Any]):  # -> GroundModel (imported lazily)
    from firmware_py.model.parameters import GroundModel

    return GroundModel(
        lateral_friction_coefficient=section["lateral_friction_coefficient"],
        lateral_viscous=section["lateral_viscous"],
        smoothing_velocity=section["smoothing_velocity"],
        rolling_resistance=section["rolling_resistance"],
    )


def platform_parameters(cfg: Mapping[str, Any]):  # -> PlatformParameters
    from firmware_py.model.parameters import PlatformParameters

    p = cfg["platform"]
    return PlatformParameters(
        chassis_mass=p["chassis_mass"],
        wheel_mass=p["wheel_mass"],
        axle_distance=p["axle_distance"],
        half_width=p["half_width"],
        wheel_radius=p["wheel_radius"],
        wheel_inertia=p["wheel_inertia"],
        yaw_inertia=p["yaw_inertia"],
        com_offset=(p["com_offset"][0], p["com_offset"][1]),
        wheel_x=(p["wheel_x"][0], p["wheel_x"][1], p["wheel_x"][2], p["wheel_x"][3]),
        torque_limit=p["torque_limit"],
        gravity=p["gravity"],
        ground=ground_model(p["ground"]),
    )


def controller_settings(cfg: Mapping[str, Any]):  # -> ControllerSettings
    from firmware_py.control.factitious import DynamicGains
    from firmware_py.control.samson import SamsonGains
    from firmware_py.control.tracking import ControllerSettings
    from firmware_py.model.constraint_set import ConstraintSet

    c = cfg["controller"]
    return ControllerSettings(
        constraint_set=ConstraintSet.parse(c["constraint_set"]),
        samson=SamsonGains(c["k1"], c["k2"], c["k3"]),
        dynamic=DynamicGains((c["kd"][0], c["kd"][1]), c["k_factitious"]),
        rate_hz=c["rate_hz"],
        slip_compensation=c["slip_compensation"],
        **robust_control_settings(c),
    )


def plant_surface(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The surface the simulated plant uses: ``sim.surface`` or, when null, ``platform.ground``."""
    surface = cfg["sim"]["surface"]
    return dict(surface if surface is not None else cfg["platform"]["ground"])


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

    def walk(prefix: str, schema: Mapping[str, Any]) -> None:
        for name, spec in schema.items():
            key = f"{prefix}.{name}" if prefix else name
            if isinstance(spec, Field):
                kind = spec.kind if isinstance(spec.kind, str) else _type_name(spec.kind)
                if spec.choices:
                    kind = " \\| ".join(spec.choices)
                default = "null" if spec.default is None else json_scalar(spec.default)
                lines.append(f"| `{key}` | {kind} | `{default}` | {spec.doc} |")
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
