"""Desired trajectories for the kinematic (Samson) tracking law.

Each trajectory gives, at time t (s), the world-frame pose and the unicycle velocities
(v in m/s, omega in rad/s) with their derivatives; see :mod:`firmware_py.trajectory.base`.
"""

from firmware_py.trajectory.base import (
    Trajectory,
    TrajectoryError,
    TrajectoryParameterError,
    TrajectorySample,
    wrap_angle,
)
from firmware_py.trajectory.circle import Circle
from firmware_py.trajectory.command import (
    CommandLimits,
    CommandMode,
    CommandReference,
    CommandState,
    CommandVerdict,
    MotionCommand,
)
from firmware_py.trajectory.factory import KINDS, make_trajectory
from firmware_py.trajectory.figure8 import Figure8
from firmware_py.trajectory.progress import PausablePath
from firmware_py.trajectory.ramp import RampedStart
from firmware_py.trajectory.square import CORNER_MODES, Square
from firmware_py.trajectory.waypoints import WaypointTrajectory, natural_cubic_coefficients

__all__ = [
    "CORNER_MODES",
    "KINDS",
    "Circle",
    "CommandLimits",
    "CommandMode",
    "CommandReference",
    "CommandState",
    "CommandVerdict",
    "Figure8",
    "MotionCommand",
    "PausablePath",
    "RampedStart",
    "Square",
    "Trajectory",
    "TrajectoryError",
    "TrajectoryParameterError",
    "TrajectorySample",
    "WaypointTrajectory",
    "make_trajectory",
    "natural_cubic_coefficients",
    "wrap_angle",
]
