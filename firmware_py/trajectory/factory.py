"""Build the desired trajectory from the ``trajectory`` config section (and a CLI override).

Section layout (every key optional except ``kind``; sub-mapping keys are the constructor
argument names, lists stand for tuples)::

    trajectory:
      kind: circle            # circle | square | figure8 | file | command
      circle:  {radius: 10.0, angular_rate: 0.1, centre: [0.0, 0.0], direction: 1}
      square:  {side: 10.0, speed: 1.0, corner: jump}
      figure8: {size: 10.0, period: 120.0}
      file: paths/lap.csv     # waypoint CSV, relative to base_dir when one is given
      command: {max_speed_m_s: 1.0, timeout_s: 0.5}   # CommandLimits fields

``command`` builds a :class:`CommandReference` (driven by MotionCommand frames); it has its own
acceleration and jerk limits, so ``start_ramp_s`` does not apply to it.

Every present parametric sub-section is validated, not only the selected one, so a config check
finds all mistakes. Errors are TrajectoryError naming the key path (``trajectory.circle.radius``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

from firmware_py.trajectory.base import Trajectory, TrajectoryError, TrajectoryParameterError
from firmware_py.trajectory.circle import Circle
from firmware_py.trajectory.command import CommandLimits, CommandReference
from firmware_py.trajectory.figure8 import Figure8
from firmware_py.trajectory.ramp import RampedStart
from firmware_py.trajectory.square import Square
from firmware_py.trajectory.waypoints import WaypointTrajectory

PARAMETRIC_KINDS: dict[str, type[Circle] | type[Square] | type[Figure8]] = {
    "circle": Circle,
    "square": Square,
    "figure8": Figure8,
}
KINDS: tuple[str, ...] = (*PARAMETRIC_KINDS, "file", "command")
SECTION_KEYS: tuple[str, ...] = ("kind", *KINDS, "start_ramp_s")


def make_trajectory(
    section: Mapping[str, object],
    override: str | None = None,
    *,
    base_dir: str | Path | None = None,
) -> Trajectory:
    """The trajectory the config section selects, or the one ``override`` names.

    ``override`` is the CLI's ``--trajectory`` value: ``circle``, ``square`` or ``figure8``
    select that kind with the section's parameters, ``file`` the section's CSV, and any other
    string is a CSV path (relative to the working directory). ``base_dir`` resolves a relative
    ``trajectory.file`` from the config (normally the config file's directory).
    """
    if not isinstance(section, Mapping):
        raise TrajectoryError(f"trajectory must be a mapping, got {type(section).__name__}")
    for key in section:
        if key not in SECTION_KEYS:
            raise TrajectoryError(
                f"trajectory.{key}: unknown key; expected one of {', '.join(SECTION_KEYS)}"
            )
    built = {
        kind: _build_parametric(kind, section[kind]) for kind in PARAMETRIC_KINDS if kind in section
    }
    configured_file = _configured_file(section, base_dir)
    limits = _command_limits(section)
    kind, override_path = _selected_kind(section, override)
    ramp = _start_ramp(section)
    trajectory: Trajectory
    if kind == "command":
        return CommandReference(limits)
    if kind in PARAMETRIC_KINDS:
        trajectory = built[kind] if kind in built else PARAMETRIC_KINDS[kind]()
    else:
        path = override_path if override_path is not None else configured_file
        if path is None:
            raise TrajectoryError(
                "trajectory.file is missing: kind 'file' needs a waypoint CSV path"
            )
        trajectory = WaypointTrajectory.from_csv(path)
    return RampedStart(trajectory, ramp) if ramp > 0.0 else trajectory


def _command_limits(section: Mapping[str, object]) -> CommandLimits:
    """``trajectory.command``: the limits of the command reference (checked even if unused)."""
    parameters = section.get("command") or {}
    if not isinstance(parameters, Mapping):
        raise TrajectoryError(
            f"trajectory.command must be a mapping of limits, got {type(parameters).__name__}"
        )
    return CommandLimits.from_mapping(parameters, "trajectory.command")


def _start_ramp(section: Mapping[str, object]) -> float:
    """``trajectory.start_ramp_s``: seconds to ramp up from standstill (0: start at speed)."""
    value = section.get("start_ramp_s", 0.0)
    if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0.0:
        raise TrajectoryError(f"trajectory.start_ramp_s must be a number >= 0 s, got {value!r}")
    return float(value)


def _selected_kind(section: Mapping[str, object], override: str | None) -> tuple[str, Path | None]:
    """(kind, CSV path given by the override or None)."""
    if override is not None:
        if not isinstance(override, str) or not override.strip():
            raise TrajectoryError(
                f"--trajectory must be one of {', '.join(KINDS)} or a CSV path, got {override!r}"
            )
        if override in KINDS:
            return override, None
        return "file", Path(override)
    if "kind" not in section:
        raise TrajectoryError(f"trajectory.kind is missing; expected one of {', '.join(KINDS)}")
    kind = section["kind"]
    if not isinstance(kind, str) or kind not in KINDS:
        raise TrajectoryError(f"trajectory.kind must be one of {', '.join(KINDS)}, got {kind!r}")
    return kind, None


def _configured_file(section: Mapping[str, object], base_dir: str | Path | None) -> Path | None:
    """The ``trajectory.file`` path (resolved against base_dir when relative), or None."""
    if "file" not in section:
        return None
    value = section["file"]
    if not isinstance(value, str) or not value.strip():
        raise TrajectoryError(f"trajectory.file must be a CSV path string, got {value!r}")
    path = Path(value)
    if base_dir is not None and not path.is_absolute():
        path = Path(base_dir) / path
    return path


def _build_parametric(kind: str, parameters: object) -> Circle | Square | Figure8:
    """Construct ``kind`` from its sub-mapping, restating errors under ``trajectory.<kind>``."""
    cls = PARAMETRIC_KINDS[kind]
    if parameters is None:
        parameters = {}
    if not isinstance(parameters, Mapping):
        raise TrajectoryError(
            f"trajectory.{kind} must be a mapping of parameters, got {type(parameters).__name__}"
        )
    accepted = [f.name for f in dataclasses.fields(cls) if f.init]
    kwargs: dict[str, object] = {}
    for key, value in parameters.items():
        if key not in accepted:
            raise TrajectoryError(
                f"trajectory.{kind}.{key}: unknown key; expected one of {', '.join(accepted)}"
            )
        kwargs[str(key)] = value  # constructors take any 2-sequence for a point
    try:
        return cls(**kwargs)  # type: ignore[arg-type]
    except TrajectoryParameterError as exc:
        raise TrajectoryError(f"trajectory.{kind}.{exc.key} {exc.problem}") from exc
