"""Build the desired trajectory from the typed ``trajectory`` settings (and a CLI override).

The section is :class:`ssmp_config.schema.TrajectorySection`, already validated key by key
(``firmware_py.config`` parses a config's section, and a mission request's, into it)::

    trajectory:
      kind: circle            # circle | square | figure8 | file | command
      circle:  {radius: 10.0, angular_rate: 0.1, centre: [0.0, 0.0], direction: 1}
      square:  {side: 10.0, speed: 1.0, corner: jump}
      figure8: {size: 10.0, period: 120.0}
      file: paths/lap.csv     # waypoint CSV, relative to base_dir when one is given
      command: {max_speed_m_s: 1.0, timeout_s: 0.5}   # CommandLimits fields

Each parametric sub-section has the fields of its trajectory class, ``command`` those of
:class:`CommandLimits`. ``command`` builds a :class:`CommandReference` (driven by MotionCommand
frames); it has its own acceleration and jerk limits, so ``start_ramp_s`` does not apply to it.

Every parametric kind is built, not only the selected one, so that the rules between keys (a
round corner's radius at most half the side) are checked for all. Errors are TrajectoryError
naming the key path (``trajectory.square.corner_radius``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from firmware_py.trajectory.base import Trajectory, TrajectoryError, TrajectoryParameterError
from firmware_py.trajectory.circle import Circle
from firmware_py.trajectory.command import CommandLimits, CommandReference
from firmware_py.trajectory.figure8 import Figure8
from firmware_py.trajectory.ramp import RampedStart
from firmware_py.trajectory.square import Square
from firmware_py.trajectory.waypoints import WaypointTrajectory
from ssmp_config.schema import TrajectorySection

PARAMETRIC_KINDS: dict[str, type[Circle] | type[Square] | type[Figure8]] = {
    "circle": Circle,
    "square": Square,
    "figure8": Figure8,
}
KINDS: tuple[str, ...] = (*PARAMETRIC_KINDS, "file", "command")


def make_trajectory(
    section: TrajectorySection,
    override: str | None = None,
    *,
    base_dir: str | Path | None = None,
) -> Trajectory:
    """The trajectory the section selects, or the one ``override`` names.

    ``override`` is the CLI's ``--trajectory`` value: ``circle``, ``square`` or ``figure8``
    select that kind with the section's parameters, ``file`` the section's CSV, ``command``
    the command reference, and any other string is a CSV path (relative to the working
    directory). ``base_dir`` resolves a relative ``trajectory.file`` (normally the config
    file's directory).
    """
    built = {kind: _build_parametric(kind, getattr(section, kind)) for kind in PARAMETRIC_KINDS}
    limits = CommandLimits(**_fields(section.command))
    kind, override_path = _selected_kind(section, override)
    if kind == "command":
        return CommandReference(limits)
    trajectory: Trajectory
    if kind in PARAMETRIC_KINDS:
        trajectory = built[kind]
    else:
        path = override_path if override_path is not None else _configured_file(section, base_dir)
        if path is None:
            raise TrajectoryError(
                "trajectory.file is missing: kind 'file' needs a waypoint CSV path"
            )
        trajectory = WaypointTrajectory.from_csv(path)
    ramp = section.start_ramp_s
    return RampedStart(trajectory, ramp) if ramp > 0.0 else trajectory


def _fields(section: Any) -> dict[str, Any]:
    return {f.name: getattr(section, f.name) for f in dataclasses.fields(section)}


def _selected_kind(section: TrajectorySection, override: str | None) -> tuple[str, Path | None]:
    """(kind, CSV path given by the override or None)."""
    if override is None:
        return section.kind, None
    if not isinstance(override, str) or not override.strip():
        raise TrajectoryError(
            f"--trajectory must be one of {', '.join(KINDS)} or a CSV path, got {override!r}"
        )
    if override in KINDS:
        return override, None
    return "file", Path(override)


def _configured_file(section: TrajectorySection, base_dir: str | Path | None) -> Path | None:
    """The ``trajectory.file`` path (resolved against base_dir when relative), or None."""
    if section.file is None:
        return None
    path = Path(section.file)
    if base_dir is not None and not path.is_absolute():
        path = Path(base_dir) / path
    return path


def _build_parametric(kind: str, parameters: Any) -> Circle | Square | Figure8:
    """Construct ``kind`` from its typed sub-section, restating errors under
    ``trajectory.<kind>``."""
    try:
        return PARAMETRIC_KINDS[kind](**_fields(parameters))
    except TrajectoryParameterError as exc:
        raise TrajectoryError(f"trajectory.{kind}.{exc.key} {exc.problem}") from exc
