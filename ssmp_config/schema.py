"""The one schema of the config: every key declared once, as a field of a frozen dataclass.

Each section of the YAML document is a frozen dataclass here; each leaf key is a dataclass field
made by :func:`setting`, whose metadata (a :class:`Field`) holds the key's type, default, bounds
and doc (the unit leads the doc). From these classes come the validation
(:func:`firmware_py.config.validate` walks :func:`schema_of`), the typed settings
(:func:`build`, once, at the root) and the key reference of ``docs/configuration.md``.

This module imports nothing of the project, so every layer may use its section types: the
firmware its own, ``hal`` :class:`BusSection`, ``sim_bus`` :class:`SimSection`. Cross-key rules
that need the model (constraint sets, trajectories, timing) stay in ``firmware_py.config``.
"""

# setting() and subsection() return dataclasses.field(...) objects, not shared default values:
# ruff: noqa: RUF009

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

Check = Callable[[Any], str | None]

#: The longest run ``sim.duration_s`` accepts: one day of simulated time.
MAX_DURATION_S = 86_400.0
#: The largest ``sim.encoder.clock_drift_ppm``: 10 %, far beyond any crystal, still a clock.
MAX_CLOCK_DRIFT_PPM = 1.0e5


def positive(value: Any) -> str | None:
    return None if value > 0 else f"must be > 0, got {value!r}"


def non_negative(value: Any) -> str | None:
    return None if value >= 0 else f"must be >= 0, got {value!r}"


def in_range(low: float, high: float) -> Check:
    def check(value: Any) -> str | None:
        return None if low <= value <= high else f"must be in [{low}, {high}], got {value!r}"

    return check


def _duration(value: Any) -> str | None:
    if 0 < value <= MAX_DURATION_S:
        return None
    return f"must be in (0, {MAX_DURATION_S:g}] s (at most one day), got {value!r}"


def _file_path(value: Any) -> str | None:
    return None if value else f"must be a file path or null, got {value!r}"


def _clock_drift(value: Any) -> str | None:
    if abs(value) <= MAX_CLOCK_DRIFT_PPM:
        return None
    return f"must be within ±{MAX_CLOCK_DRIFT_PPM:g}, got {value!r}"


@dataclass(frozen=True)
class Field:
    """One leaf key. ``kind``: float, int, bool, str, 'floats' (a list of ``length`` numbers),
    'ints' (CPU numbers), 'names' (a non-empty list of non-empty strings), 'mapping' (validated
    as ``section`` when one is given), 'preset-or-mapping' (one of ``choices``, or a mapping
    validated as ``section``), 'entries' (a list of mappings tagged by their ``kind`` key, each
    validated as ``variants[kind]``), 'constraint-set'. ``required``: the key must be given
    (its dataclass default is never used: a document without it is refused)."""

    kind: Any
    default: Any
    check: Check | None = None
    nullable: bool = False
    length: int | None = None  # for 'floats'
    choices: tuple[str, ...] | None = None  # for str
    doc: str = ""
    section: type | None = None  # for 'mapping': the dataclass its keys follow
    variants: Mapping[str, type] | None = None  # for 'entries': kind tag → dataclass
    required: bool = False


SPEC = "ssmp.field"
SECTION = "ssmp.section"


def setting(
    kind: Any,
    default: Any,
    check: Check | None = None,
    *,
    nullable: bool = False,
    length: int | None = None,
    choices: tuple[str, ...] | None = None,
    doc: str = "",
    section: type | None = None,
    variants: Mapping[str, type] | None = None,
    required: bool = False,
) -> Any:
    """A dataclass field for one key; its typed default is the schema default made immutable."""
    spec = Field(kind, default, check, nullable, length, choices, doc, section, variants, required)
    metadata = {SPEC: spec}
    if isinstance(default, Mapping):
        return dataclasses.field(default_factory=lambda: dict(default), metadata=metadata)
    if isinstance(default, list):
        return dataclasses.field(default=tuple(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def subsection(cls: type) -> Any:
    """A dataclass field holding the nested section ``cls``."""
    return dataclasses.field(default_factory=cls, metadata={SECTION: cls})


def schema_of(cls: type) -> dict[str, Any]:
    """The section ``cls`` as the validator walks it: key → :class:`Field` or nested dict."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if SECTION in f.metadata:
            out[f.name] = schema_of(f.metadata[SECTION])
        else:
            out[f.name] = f.metadata[SPEC]
    return out


def build(cls: type, document: Mapping[str, Any]) -> Any:
    """The dataclass ``cls`` from its already validated and resolved section ``document``
    (no checks here: :func:`firmware_py.config.validate` made it). Lists become tuples."""
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        value = document[f.name]
        if SECTION in f.metadata:
            values[f.name] = build(f.metadata[SECTION], value)
            continue
        spec: Field = f.metadata[SPEC]
        if value is None:
            values[f.name] = None
        elif spec.kind == "entries" and spec.variants is not None:
            values[f.name] = tuple(build(spec.variants[e["kind"]], e) for e in value)
        elif spec.section is not None and isinstance(value, Mapping):
            values[f.name] = build(spec.section, value)
        elif spec.kind in ("floats", "ints", "names"):
            values[f.name] = tuple(value)
        elif spec.kind == "mapping":
            values[f.name] = dict(value)
        else:
            values[f.name] = value
    return cls(**values)


def to_document(section: Any) -> dict[str, Any]:
    """A section back as the plain nested mapping of the YAML document (tuples as lists)."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, Mapping):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [plain(v) for v in value]
        return value

    return plain(section)


# --- platform -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GroundSection:
    """The wheel–ground contact model (``platform.ground``; ``sim.surface`` for the plant)."""

    lateral_friction_coefficient: float = setting(
        float, 0.45, non_negative, doc="μ of the smoothed Coulomb lateral friction"
    )
    lateral_viscous: float = setting(float, 0.0, non_negative, doc="N·s/m per contact")
    smoothing_velocity: float = setting(
        float, 0.09, positive, doc="m/s, tanh smoothing of Coulomb friction"
    )
    rolling_resistance: float = setting(
        float, 0.0, non_negative, doc="dimensionless rolling resistance coefficient"
    )


@dataclass(frozen=True)
class PlatformSection:
    """The vehicle (body frame: x forward, y left, origin on the wheel-base centre). The
    nullable keys are resolved at load, so a loaded section holds numbers in all of them."""

    chassis_mass: float = setting(float, 30.0, positive, doc="kg, wheel masses lumped in")
    wheel_mass: float = setting(float, 3.0, positive, doc="kg")
    axle_distance: float = setting(float, 0.8, positive, doc="a, m")
    half_width: float = setting(float, 0.3, positive, doc="b, m")
    wheel_radius: float = setting(float, 0.254, positive, doc="r, m")
    wheel_inertia: float = setting(
        float, None, positive, nullable=True, doc="Iw kg·m²; null: ½·mw·r²"
    )
    yaw_inertia: float = setting(
        float,
        None,
        positive,
        nullable=True,
        doc="Icw kg·m² about (x, y); null: 2·mw·a² + mw·r² + mc·(a² + b²)/3",
    )
    com_offset: tuple[float, float] = setting(
        "floats", None, nullable=True, length=2, doc="m body frame; null: (a/4, −b/4)"
    )
    wheel_x: tuple[float, float, float, float] = setting(
        "floats",
        None,
        nullable=True,
        length=4,
        doc="m body frame; null: (a/2, −a/2, −a/2, a/2)",
    )
    torque_limit: float = setting(float, 40.0, positive, doc="N·m per driven wheel")
    gravity: float = setting(float, 9.81, positive, doc="m/s²")
    ground: GroundSection = subsection(GroundSection)


# --- controller -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class TractionSection:
    """Slip limiter on the driven wheels (issue 11)."""

    enabled: bool = setting(bool, True, doc="slip limiter on the driven wheels (M/T rates)")
    slip_ratio_limit: float = setting(
        float, 0.2, positive, doc="allowed |r·θ̇ − v_c| / max(|v_c|, speed_floor)"
    )
    speed_floor: float = setting(float, 0.1, positive, doc="m/s, floor of the slip denominator")
    proportional_gain: float = setting(
        float, 100.0, non_negative, doc="N·m per m/s of slip above the allowed"
    )
    integral_gain: float = setting(float, 400.0, positive, doc="N·m/s per m/s of slip margin")
    headroom: float = setting(
        float, 2.0, positive, doc="N·m the bound may sit above the torque last applied"
    )
    recovery_rate: float = setting(
        float, 5.0, positive, doc="N·m/s the bound climbs back while the wheel grips"
    )


@dataclass(frozen=True)
class GovernorSection:
    """Feasible-speed governor: re-times the path while a limit is active (issue 11)."""

    enabled: bool = setting(bool, True, doc="re-time the path (0 ≤ ṡ ≤ 1) while limited")
    deceleration: float = setting(float, 0.5, positive, doc="1/s, ṡ falls this fast while limited")
    acceleration: float = setting(float, 0.1, positive, doc="1/s, ṡ recovers this fast towards 1")
    min_ratio: float = setting(float, 0.02, in_range(0.0, 1.0), doc="lowest path-speed ratio ṡ")
    target_usage: float = setting(
        float, 0.8, doc="limit usage ρ* held: max(|τ|/τ_max, |slip|/allowed), in (0, 1]"
    )
    gain: float = setting(float, 2.0, positive, doc="1/s of s̈ per unit of usage error")
    count_torque_limit: bool = setting(
        bool, False, doc="usage also counts |τ asked|/τ_max; false: the slip usage only"
    )
    lookahead_s: float = setting(
        float, 2.0, non_negative, doc="s of path time scanned for turns ahead (0: off)"
    )
    lookahead_step_s: float = setting(
        float, 0.05, positive, doc="s of path time per look-ahead interval"
    )
    heading_tolerance: float = setting(
        float, 0.5, non_negative, doc="rad: the usage also counts |φd − φ|/this (0: off)"
    )
    corner_yaw_acceleration: float = setting(
        float, 0.5, non_negative, doc="rad/s²: a path heading jump is turned through (0: off)"
    )


@dataclass(frozen=True)
class GroundEstimationSection:
    """Online estimate of the ground: θ = (lateral scale, c_rr) of ``platform.ground``."""

    enabled: bool = setting(bool, True, doc="adapt θ = (lateral scale, c_rr) of platform.ground")
    lateral_gain: float = setting(float, 0.02, non_negative, doc="Γ of the lateral scale")
    rolling_gain: float = setting(float, 0.03, non_negative, doc="Γ of c_rr")
    lateral_scale_bounds: tuple[float, float] = setting(
        "floats", [0.2, 5.0], length=2, doc="[low, high] of the lateral scale (1: as given)"
    )
    rolling_bounds: tuple[float, float] = setting(
        "floats", [0.0, 0.2], length=2, doc="[low, high] of c_rr"
    )
    min_speed: float = setting(float, 0.2, non_negative, doc="m/s, frozen below this forward speed")


@dataclass(frozen=True)
class BaselineSection:
    """The baseline controller: Samson + per-wheel PI speed loops."""

    kp: float = setting(float, 40.0, positive, doc="N·m·s/rad, wheel-speed loop P gain")
    ki: float = setting(float, 1376.0, non_negative, doc="N·m/rad, wheel-speed loop I gain")
    integral_limit: float | None = setting(
        float, None, positive, nullable=True, doc="N·m; null: platform.torque_limit"
    )
    track_scale: float = setting(
        float, 1.0, positive, doc="effective half track / b (skid-steer calibration)"
    )


@dataclass(frozen=True)
class ControllerSection:
    """The control law, its gains (SI) and rate."""

    constraint_set: str = setting("constraint-set", "1234", doc="wheels without longitudinal slip")
    k1: float = setting(float, 1.0, positive, doc="1/s")
    k2: float = setting(float, 0.5, positive, doc="1/s")
    k3: float = setting(float, 0.5, positive, doc="1/m², Samson's lateral-error gain")
    kd: tuple[float, float] = setting("floats", [20.0, 20.0], length=2, doc="N·m·s/rad for η1, η2")
    k_factitious: float = setting(
        float, 20.0, positive, doc="N·m·s/rad for η3 and free-wheel slips"
    )
    rate_hz: float = setting(float, 500.0, positive, doc="control rate")
    slip_compensation: bool = setting(
        bool, False, doc="feed the slip estimate η3r into the kinematic law"
    )
    kind: str = setting(
        str,
        "factitious",
        choices=("factitious", "baseline"),
        doc="factitious: the model-based law; baseline: Samson + per-wheel PI speed loops",
    )
    law: str = setting(
        str,
        "generated",
        choices=("generated", "general"),
        doc="factitious law's code: generated per constraint set (fast), or the general model",
    )
    clip_feedback: bool = setting(
        bool, True, doc="feed the clipped torques back into the integrated extra references"
    )
    sideslip_rate: bool = setting(
        bool, False, doc="slip compensation also feeds β̇ forward (off: see control-core.md)"
    )
    traction: TractionSection = subsection(TractionSection)
    governor: GovernorSection = subsection(GovernorSection)
    ground_estimation: GroundEstimationSection = subsection(GroundEstimationSection)
    baseline: BaselineSection = subsection(BaselineSection)


# --- estimator, trajectory, bus, drivers ---------------------------------------------------------


@dataclass(frozen=True)
class EstimatorSection:
    """The M/T wheel-velocity estimators of the encoder bank."""

    counts_per_rev: int = setting(int, 4096, positive, doc="quadrature edges per wheel revolution")
    timer_hz: float = setting(float, 1.0e6, positive, doc="encoder node timer")
    max_edge_age_s: float = setting(float, 0.5, positive, doc="no edge for this long → velocity 0")
    stale_after_s: float = setting(float, 0.02, positive, doc="no frame for this long → invalid")


def _direction(value: Any) -> str | None:
    if value in (1, -1):
        return None
    return f"must be +1 (counter-clockwise) or -1 (clockwise), got {value!r}"


#: The square's corner treatments (``firmware_py.trajectory.square`` describes each).
CORNER_MODES: tuple[str, ...] = ("jump", "stop-and-turn", "round")


@dataclass(frozen=True)
class CircleSection:
    """``trajectory.circle``: uniform motion on a circle, heading on the tangent (world frame)."""

    radius: float = setting(float, 10.0, positive, doc="m")
    angular_rate: float = setting(
        float, 0.1, positive, doc="rad/s about the centre (the sense is direction)"
    )
    centre: tuple[float, float] = setting("floats", [0.0, 0.0], length=2, doc="m, world frame")
    direction: int = setting(int, 1, _direction, doc="+1 counter-clockwise, -1 clockwise")
    start_angle: float = setting(
        float, 0.0, doc="rad, polar angle of the start point about the centre"
    )


@dataclass(frozen=True)
class SquareSection:
    """``trajectory.square``: the paper's square path, with its corner treatment."""

    side: float = setting(float, 10.0, positive, doc="m")
    speed: float = setting(float, 1.0, positive, doc="m/s along the sides")
    start: tuple[float, float] = setting(
        "floats", [0.0, 0.0], length=2, doc="m, world frame, first corner"
    )
    start_heading: float = setting(float, 0.0, doc="rad, heading of the first side")
    direction: int = setting(int, 1, _direction, doc="+1 left turns, -1 right turns")
    corner: str = setting(
        str,
        "jump",
        choices=CORNER_MODES,
        doc="jump: the paper's heading jump; stop-and-turn; round: a fillet of corner_radius",
    )
    turn_rate: float = setting(float, 0.5, positive, doc="rad/s, corner stop-and-turn only")
    corner_radius: float = setting(float, 1.0, positive, doc="m, corner round only, at most side/2")


@dataclass(frozen=True)
class Figure8Section:
    """``trajectory.figure8``: the lemniscate of Gerono at a uniform phase rate."""

    size: float = setting(float, 10.0, positive, doc="m, half-extent along world x")
    period: float = setting(float, 120.0, positive, doc="s for one full figure")
    centre: tuple[float, float] = setting(
        "floats", [0.0, 0.0], length=2, doc="m, world frame, the crossing point"
    )


@dataclass(frozen=True)
class CommandSection:
    """``trajectory.command``: limits of the reference unicycle driven by MotionCommand frames
    (docs/commands.md); every value > 0."""

    max_speed_m_s: float = setting(float, 1.0, positive, doc="m/s, |v| above is clipped")
    max_yaw_rate_rad_s: float = setting(float, 1.0, positive, doc="rad/s, |omega| above is clipped")
    max_accel_m_s2: float = setting(float, 0.5, positive, doc="m/s², |dv/dt|")
    max_yaw_accel_rad_s2: float = setting(float, 1.0, positive, doc="rad/s², |domega/dt|")
    max_jerk_m_s3: float = setting(float, 2.0, positive, doc="m/s³, |d²v/dt²|")
    max_yaw_jerk_rad_s3: float = setting(float, 4.0, positive, doc="rad/s³, |d²omega/dt²|")
    stop_decel_m_s2: float = setting(float, 0.5, positive, doc="m/s², |dv/dt| of a controlled stop")
    timeout_s: float = setting(
        float, 0.5, positive, doc="s without a valid command → controlled stop"
    )


@dataclass(frozen=True)
class TrajectorySection:
    """The reference path (world frame), built by ``firmware_py.trajectory.make_trajectory``.
    Every kind's parameters are checked, not only the selected one's; ``file`` is absolute
    once loaded."""

    kind: str = setting(str, "circle", choices=("circle", "square", "figure8", "file", "command"))
    circle: CircleSection = subsection(CircleSection)
    square: SquareSection = subsection(SquareSection)
    figure8: Figure8Section = subsection(Figure8Section)
    file: str | None = setting(str, None, nullable=True, doc="CSV path with t,x,y")
    command: CommandSection = subsection(CommandSection)
    start_ramp_s: float = setting(
        float, 5.0, non_negative, doc="ramp up from standstill over this time; 0: none"
    )


@dataclass(frozen=True)
class BusSection:
    """The python-can bus (``hal.bus.open_bus`` takes it as is)."""

    interface: str = setting(str, "virtual", doc="python-can interface")
    channel: str = setting(str, "ssmp", doc="python-can channel")
    bitrate: int = setting(int, 1_000_000, positive, doc="bit/s")
    fd: bool = setting(bool, False)
    receive_own_messages: bool = setting(bool, False)
    port: int | None = setting(
        int,
        None,
        in_range(1, 65535),
        nullable=True,
        doc="UDP port of interface udp_multicast; null: python-can's 43113",
    )


@dataclass(frozen=True)
class DriversSection:
    """The motor drives and their protocol."""

    protocol: str = setting(str, "native", choices=("native", "cia402"))
    left_node_id: int = setting(
        int, 1, in_range(1, 127), doc="CANopen node id of the wheel-1 drive"
    )
    right_node_id: int = setting(
        int, 2, in_range(1, 127), doc="CANopen node id of the wheel-4 drive"
    )
    status_timeout_s: float = setting(float, 0.05, positive)
    rated_torque_nm: float = setting(float, 40.0, positive, doc="CiA 402 0x6076 fallback")
    heartbeat_timeout_s: float = setting(
        float, 0.15, positive, doc="CiA 402: drive heartbeat lost after this"
    )
    sdo_timeout_s: float = setting(float, 0.1, positive, doc="CiA 402: one SDO request")
    command_timeout_s: float = setting(
        float, 0.02, positive, doc="native: timeout the drive applies to torque commands"
    )


# --- runtime ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RealtimeSection:
    """Real-time set-up of a process (``runtime.realtime``: the loop; ``sim.realtime``: the
    plant of ``ssmp plant``)."""

    sched_fifo_priority: int | None = setting(
        int, None, in_range(1, 99), nullable=True, doc="SCHED_FIFO priority; null: off"
    )
    mlockall: bool = setting(bool, False, doc="lock the process memory")
    cpu_affinity: tuple[int, ...] | None = setting(
        "ints", None, nullable=True, doc="CPUs to pin the process to"
    )
    gc_freeze: bool = setting(bool, True, doc="freeze the GC after start-up, none in the loop")


@dataclass(frozen=True)
class TelemetrySection:
    """The per-run telemetry file."""

    path: str | None = setting(str, None, nullable=True, doc="telemetry file per run; null: none")
    decimation: int = setting(int, 1, positive, doc="write every N-th tick")


@dataclass(frozen=True)
class MissionSection:
    """The mission socket (docs/commands.md), served off the control thread."""

    socket_path: str | None = setting(
        str, None, nullable=True, doc="Unix socket of `ssmp ctl` (mode 0660); null: off"
    )
    socket_group: str | None = setting(
        str, None, nullable=True, doc="group owning the socket; null: the daemon's"
    )
    max_clients: int = setting(int, 8, positive, doc="connections at once; more are refused")
    max_line_bytes: int = setting(int, 65536, positive, doc="longest request line")
    idle_timeout_s: float = setting(
        float, 30.0, positive, doc="close a connection without a request this long"
    )
    reply_timeout_s: float = setting(
        float, 1.0, positive, doc="the loop must take a request within this"
    )
    max_requests_per_s: float = setting(float, 50.0, positive, doc="per connection")
    max_pending: int = setting(int, 4, positive, doc="requests in flight per connection")
    pause_ramp_s: float = setting(
        float, 2.0, positive, doc="pause/stop: path-speed ratio from 1 to 0 in this time"
    )
    max_start_offset_m: float = setting(
        float, 0.5, positive, doc="start refused when the path begins farther away"
    )


@dataclass(frozen=True)
class OdometrySection:
    """OdometryPose/OdometryTwist out (docs/commands.md)."""

    period_s: float = setting(
        float, 0.02, positive, doc="odometry frame pair period; DBC cycle time 20 ms"
    )


@dataclass(frozen=True)
class RuntimeSection:
    """The control loop's timing, supervision and services."""

    encoder_timeout_s: float = setting(
        float, 0.02, positive, doc="an encoder silent (or invalid) this long → FAULT"
    )
    localization_timeout_s: float = setting(
        float, 0.02, positive, doc="no pose/twist frame this long → FAULT"
    )
    driver_timeout_s: float = setting(
        float, 0.05, positive, doc="no driver status this long → FAULT"
    )
    collect_timeout_s: float = setting(
        float, 0.0005, non_negative, doc="bounded wait for this cycle's frames after SYNC"
    )
    collect_poll: bool = setting(
        bool, True, doc="poll the bus in that wait (no wake-up per frame; burns CPU there)"
    )
    measurement: str = setting(
        str,
        "current_cycle",
        choices=("current_cycle", "previous_cycle"),
        doc="control on the answers to this tick's SYNC (waited for) or on those to the "
        "previous one (read while the loop waits for its deadline; one period more delay)",
    )
    max_consecutive_misses: int = setting(int, 5, positive, doc="deadline misses in a row → FAULT")
    e2e_reject_limit: int = setting(
        int, 20, positive, doc="rejected frames within e2e_reject_window_s → FAULT"
    )
    e2e_reject_window_s: float = setting(float, 1.0, positive)
    heartbeat_period_s: float = setting(float, 0.01, positive, doc="ControllerHeartbeat period")
    startup_timeout_s: float = setting(
        float, 2.0, positive, doc="READY needs fresh inputs within this"
    )
    tick_history: int = setting(int, 4096, positive, doc="ring buffer of per-tick figures")
    realtime: RealtimeSection = subsection(RealtimeSection)
    telemetry: TelemetrySection = subsection(TelemetrySection)
    mission: MissionSection = subsection(MissionSection)
    odometry: OdometrySection = subsection(OdometrySection)


@dataclass(frozen=True)
class SafetySection:
    """E-stop and drive supervision, receive budget, fault reset (issue 12, docs/deploy.md)."""

    estop_timeout_s: float | None = setting(
        float,
        None,
        positive,
        nullable=True,
        doc="no valid EStop frame this long (once heard) → ESTOP EStopTimeout; "
        "null: from the DBC, 3 EStop cycles of 100 ms = 0.3 s",
    )
    estop_required: bool = setting(
        bool, False, doc="READY only once the E-stop node has been heard (vehicle: true)"
    )
    torque_ramp_s: float = setting(
        float,
        0.5,
        non_negative,
        doc="after any (re-)enable the torque limit ramps from 0 to platform.torque_limit "
        "over this; 0: no ramp",
    )
    torque_tolerance_nm: float = setting(
        float, 10.0, positive, doc="N·m, |reported − commanded| torque beyond this …"
    )
    torque_implausible_s: float = setting(
        float, 0.1, positive, doc="… for longer than this → FAULT TorqueImplausible"
    )
    loop_stall_s: float | None = setting(
        float,
        None,
        positive,
        nullable=True,
        doc="a tick this long after the previous one → FAULT LoopStall; "
        "null: drivers.command_timeout_s",
    )
    receive_max_frames: int | None = setting(
        int,
        None,
        positive,
        nullable=True,
        doc="frames one tick's drain may read; null: ceil(bitrate / 47 bit / rate_hz)",
    )
    receive_max_time_s: float | None = setting(
        float,
        None,
        positive,
        nullable=True,
        doc="time one tick's drain may take; null: a quarter of the control period",
    )
    flood_ticks: int = setting(
        int, 3, positive, doc="ticks in a row with the receive budget exhausted → FAULT"
    )
    spin_slip_m_s: float = setting(
        float, 1.5, positive, doc="m/s, a wheel's longitudinal slip beyond this …"
    )
    spin_time_s: float = setting(
        float, 0.2, positive, doc="… for longer than this → FAULT WheelSpin"
    )
    fault_reset_pulse_s: float = setting(
        float, 0.02, positive, doc="reset: FaultReset / controlword bit 7 held high this long"
    )
    fault_reset_timeout_s: float = setting(
        float,
        1.0,
        positive,
        doc="reset: drives not ready this long after it → FAULT FaultResetFailed",
    )


# --- sim (the simulator and the study harness; the vehicle never reads it) ------------------------


@dataclass(frozen=True)
class SimEncoderSection:
    """Emulated encoder nodes."""

    counts_per_rev: int = setting(int, 4096, positive, doc="quadrature edges per wheel revolution")
    timer_hz: float = setting(float, 1.0e6, positive, doc="Hz, encoder node timer")
    mode: str = setting(
        str,
        "on_sync",
        choices=("on_sync", "cyclic"),
        doc="on_sync: a frame per Sync; cyclic: one every cycle_s of simulated time",
    )
    cycle_s: float = setting(float, 0.002, positive, doc="s, frame period in mode cyclic")
    edge_jitter_s: float = setting(
        float, 0.0, non_negative, doc="s, standard deviation of the edge-time jitter"
    )
    clock_drift_ppm: float = setting(
        float, 0.0, _clock_drift, doc="ppm, node clock drift, within ±1e5"
    )


@dataclass(frozen=True)
class SimDriverSection:
    """Emulated motor drivers."""

    command_timeout_s: float = setting(
        float, 0.02, positive, doc="s; a command's non-zero CommandTimeout overrides it"
    )
    status_period_s: float = setting(
        float, 0.01, positive, doc="s, wall-time status period in real-time mode"
    )


@dataclass(frozen=True)
class SimLocalizationSection:
    """Standard deviations of the Gaussian noise on the emulated localization frames."""

    position_noise_m: float = setting(float, 0.0, non_negative, doc="m, world x and y")
    heading_noise_rad: float = setting(float, 0.0, non_negative, doc="rad")
    velocity_noise_m_s: float = setting(float, 0.0, non_negative, doc="m/s, body vx and vy")
    yaw_rate_noise_rad_s: float = setting(float, 0.0, non_negative, doc="rad/s")


#: The physical plant's surface presets (their numbers: ``sim_bus.physical_parameters``).
SURFACE_PRESET_NAMES: tuple[str, ...] = ("asphalt", "grass", "ice")


@dataclass(frozen=True)
class TyreSurfaceSection:
    """``sim.physical.surface`` as a mapping: a preset to start from and the keys it
    overrides, or (without ``preset``) every key."""

    preset: str | None = setting(
        str, None, nullable=True, choices=SURFACE_PRESET_NAMES, doc="the preset it starts from"
    )
    mu: float | None = setting(
        float, None, positive, nullable=True, doc="friction coefficient, the tyre force ≤ μ·N"
    )
    longitudinal_stiffness: float | None = setting(
        float, None, positive, nullable=True, doc="κx s/m: κx·N newton per m/s of slip"
    )
    lateral_stiffness: float | None = setting(
        float, None, positive, nullable=True, doc="κy s/m: κy·N newton per m/s of slip"
    )
    rolling_resistance: float | None = setting(
        float, None, non_negative, nullable=True, doc="c_rr, spin torque c_rr·N·r"
    )


@dataclass(frozen=True)
class PhysicalSection:
    """``sim.physical``: what the physical plant adds to the rigid body (docs/plant-physical.md)."""

    surface: str | TyreSurfaceSection = setting(
        "preset-or-mapping",
        "asphalt",
        choices=SURFACE_PRESET_NAMES,
        section=TyreSurfaceSection,
        doc="tyre surface: a preset name, or a mapping of the keys below",
    )
    motor_time_constant_s: float = setting(
        float, 0.005, non_negative, doc="s, first-order torque response of the motors"
    )
    bearing_viscous: float = setting(float, 0.01, non_negative, doc="N·m·s/rad per wheel")
    bearing_coulomb: float = setting(
        float, 0.05, non_negative, doc="N·m, smoothed Coulomb bearing torque"
    )
    smoothing_velocity: float = setting(
        float, 0.01, positive, doc="m/s, tanh scale of rolling and bearing Coulomb torques"
    )
    com_height: float = setting(
        float, 0.0, non_negative, doc="m, for load transfer (0: static loads)"
    )
    load_transfer_time_constant_s: float = setting(
        float, 0.02, positive, doc="s, low-pass of the acceleration driving load transfer"
    )


#: The simulator's device nodes a fault can silence or take off the bus (``sim_bus.faults``).
SIM_DEVICE_NODES: tuple[str, ...] = (
    "encoder1",
    "encoder2",
    "encoder3",
    "encoder4",
    "driverL",
    "driverR",
    "localization",
)
#: What a ``driver_fault`` entry makes its drive latch.
DRIVER_FAULT_CAUSES: tuple[str, ...] = ("over_temperature", "over_current")


def _standard_id(value: Any) -> str | None:
    return None if 0 <= value <= 0x7FF else f"must be an 11-bit id 0..0x7FF, got {value!r}"


@dataclass(frozen=True)
class FaultWindow:
    """What every ``sim.faults`` entry has: its kind (the tag that selects the other keys)
    and the window of simulated time ``start_s <= t < end_s`` it is active on."""

    kind: str = setting(str, "", doc="the fault kind; it selects the entry's other keys")
    start_s: float = setting(float, 0.0, non_negative, doc="s of simulated time it begins")
    end_s: float | None = setting(
        float, None, nullable=True, doc="s it ends (exclusive, > start_s); null: never"
    )


@dataclass(frozen=True)
class FrameFault(FaultWindow):
    """A fault on frames named by the DBC, on whichever path they travel."""

    frames: tuple[str, ...] = setting("names", None, required=True, doc="DBC frame names")
    probability: float = setting(
        float, 1.0, in_range(0.0, 1.0), doc="per matching frame, in [0, 1]"
    )


@dataclass(frozen=True)
class DropFault(FrameFault):
    """``drop``: the frame is discarded."""


@dataclass(frozen=True)
class DuplicateFault(FrameFault):
    """``duplicate``: the frame is passed twice (same bytes)."""


@dataclass(frozen=True)
class ReorderFault(FrameFault):
    """``reorder``: the frame is passed right after the next one on the same path."""


@dataclass(frozen=True)
class CorruptFault(FrameFault):
    """``corrupt``: one byte is inverted, so the E2E check fails."""


@dataclass(frozen=True)
class DelayFault(FrameFault):
    """``delay``: the frame is held back; exactly one of ``cycles`` and ``delay_s`` is set."""

    cycles: int = setting(int, 0, non_negative, doc="Syncs to hold the frame back")
    delay_s: float = setting(float, 0.0, non_negative, doc="s to hold the frame back")


@dataclass(frozen=True)
class SilenceFault(FaultWindow):
    """``silence``: a device node sends nothing (it still receives)."""

    node: str = setting(str, None, choices=SIM_DEVICE_NODES, required=True, doc="device node")


@dataclass(frozen=True)
class DriverFault(FaultWindow):
    """``driver_fault``: at ``start_s`` the drive latches ``fault``; its cause lasts until
    ``end_s`` (null: gone at once, so a FaultReset clears it)."""

    node: str = setting(str, None, choices=("driverL", "driverR"), required=True, doc="the drive")
    fault: str = setting(
        str, None, choices=DRIVER_FAULT_CAUSES, required=True, doc="what it latches"
    )


@dataclass(frozen=True)
class BabbleFault(FaultWindow):
    """``babble``: a foreign node floods one id with random bytes."""

    frame_id: int = setting(int, 0x001, _standard_id, doc="11-bit id it floods")
    frames_per_cycle: int = setting(int, 10, positive, doc="frames per Sync")


@dataclass(frozen=True)
class BusOffFault(FaultWindow):
    """``bus_off``: a device (null: the whole simulator node) neither sends nor receives."""

    node: str | None = setting(
        str, None, nullable=True, choices=SIM_DEVICE_NODES, doc="device node; null: all"
    )


FAULT_KINDS: dict[str, type[FaultWindow]] = {
    "drop": DropFault,
    "delay": DelayFault,
    "duplicate": DuplicateFault,
    "reorder": ReorderFault,
    "corrupt": CorruptFault,
    "silence": SilenceFault,
    "driver_fault": DriverFault,
    "babble": BabbleFault,
    "bus_off": BusOffFault,
}
"""Each ``sim.faults`` entry's dataclass by its ``kind`` (docs/simulator.md)."""


@dataclass(frozen=True)
class SimSection:
    """The plant, its emulated CAN nodes and the run (``ssmp sim``, ``ssmp plant``). Each
    fault entry's keys depend on its ``kind`` (:data:`FAULT_KINDS`)."""

    plant: str = setting(
        str,
        "ideal",
        choices=("ideal", "physical"),
        doc="ideal: constrained model of the same S; physical: tyre friction, no constraints",
    )
    physical: PhysicalSection = subsection(PhysicalSection)
    link: str = setting(
        str,
        "bus",
        choices=("bus", "direct"),
        doc="bus: CAN frames on the in-process virtual bus; direct: control core only",
    )
    duration_s: float = setting(
        float,
        100.0,
        _duration,
        doc="simulated seconds, at most 86400 (one day); a CSV trajectory's length if unset",
    )
    max_step_s: float = setting(float, 0.001, positive, doc="plant integration step")
    surface: GroundSection | None = setting(
        "mapping",
        None,
        nullable=True,
        doc="plant surface (keys of platform.ground); null: platform.ground",
        section=GroundSection,
    )
    initial_offset: tuple[float, float, float] = setting(
        "floats",
        [0.0, 0.5, 0.2],
        length=3,
        doc="forward m, lateral m, heading rad from the path at t=0",
    )
    seed: int = setting(int, 0, non_negative)
    encoder: SimEncoderSection = subsection(SimEncoderSection)
    driver: SimDriverSection = subsection(SimDriverSection)
    localization: SimLocalizationSection = subsection(SimLocalizationSection)
    faults: tuple[FaultWindow, ...] = setting(
        "entries", [], variants=FAULT_KINDS, doc="fault injections (docs/simulator.md)"
    )
    truth_log: str | None = setting(
        str, None, _file_path, nullable=True, doc="CSV of the plant's truth per SYNC"
    )
    realtime: RealtimeSection = subsection(RealtimeSection)  # `ssmp plant` only


@dataclass(frozen=True)
class Settings:
    """The whole validated config, one frozen section per top-level key."""

    platform: PlatformSection = subsection(PlatformSection)
    controller: ControllerSection = subsection(ControllerSection)
    estimator: EstimatorSection = subsection(EstimatorSection)
    trajectory: TrajectorySection = subsection(TrajectorySection)
    bus: BusSection = subsection(BusSection)
    drivers: DriversSection = subsection(DriversSection)
    runtime: RuntimeSection = subsection(RuntimeSection)
    safety: SafetySection = subsection(SafetySection)
    sim: SimSection = subsection(SimSection)


SCHEMA: dict[str, Any] = schema_of(Settings)
"""Every section and key, as :func:`schema_of` gives it."""
