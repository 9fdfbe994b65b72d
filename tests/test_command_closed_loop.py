"""The command reference tracked in closed loop on the physical plant (grass), with the
commands of a drive/turn/stop file fed the way the daemon's command path will feed them."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_py.config import load_config
from firmware_py.trajectory import (
    CommandLimits,
    CommandReference,
    CommandState,
    MotionCommand,
    TrajectorySample,
)
from sim_bus.command_source import CommandRow, CommandSchedule
from ssmp_tools.simulation import run_simulation

DRIVE_TURN_STOP = (
    CommandRow(0.0, 0.5, 0.0),
    CommandRow(4.0, 0.5, 0.1),
    CommandRow(10.0, 0.5, -0.1),
    CommandRow(16.0, 0.5, 0.0),  # the stream stops after this row: the timeout ends the motion
)


class ScheduledCommands:
    """A CommandReference fed from a CommandSchedule before each sample (test stand-in for the
    daemon's MotionCommand path)."""

    name = "command"
    duration_s = None

    def __init__(self, schedule: CommandSchedule) -> None:
        self.reference = CommandReference(CommandLimits())
        self.schedule = schedule

    def admissible(self) -> bool:
        return True

    def sample(self, t: float) -> TrajectorySample:
        for signals in self.schedule.due(t):
            command = MotionCommand(signals["LinearVelocity"], signals["YawRate"])
            self.reference.command(t, command, running=True)
        return self.reference.sample(t)


@pytest.mark.slow
def test_drive_turn_stop_is_tracked_and_the_timeout_brings_it_to_rest() -> None:
    cfg = load_config(
        None, {"sim": {"plant": "physical", "duration_s": 22.0, "initial_offset": [0, 0, 0]}}
    )
    commands = ScheduledCommands(CommandSchedule(DRIVE_TURN_STOP, 50.0))
    outcome = run_simulation(cfg, trajectory=commands, link="direct")
    report, record = outcome.report, outcome.record
    assert report["faults"] == []
    assert report["rms_position_error_m"] <= 0.1
    assert commands.reference.timeouts == 1 and commands.reference.state is CommandState.HOLDING
    time = np.asarray(record.time)
    pose = np.asarray(record.pose)
    last = time >= time[-1] - 1.0
    speed = np.hypot(*np.gradient(pose[last, :2], time[last], axis=0).T)
    assert float(np.mean(speed)) < 0.05  # at rest after the stop
