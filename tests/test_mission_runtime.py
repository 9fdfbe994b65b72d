"""The mission hook on a real FirmwareLoop (direct link, ideal plant, lockstep on a SimClock):
motion commands, mission requests through the mailbox, status, heartbeat motion state and
odometry out."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import pytest

from firmware_py.config import load_config, settings_of
from firmware_py.mission.protocol import MissionMailbox, MissionRequest, parse_request
from firmware_py.mission.runtime import MissionRuntime, MotionState
from firmware_py.runtime.firmware import build_firmware, mission_runtime_settings
from firmware_py.runtime.loop import FirmwareLoop
from firmware_py.safety.supervisor import State
from hal.clock import SimClock
from hal.frames import default_catalog
from ssmp_tools.direct_link import DirectIO
from ssmp_tools.simulation import build_plant
from tests.test_architecture import named_payload

RATE_HZ = 200.0


class RecordingIO(DirectIO):
    """The direct link, keeping the frames the loop sends."""

    def __init__(self, plant: Any) -> None:
        super().__init__(plant)
        self.sent: list[tuple[str, dict[str, float | int]]] = []

    def send_frame(self, name: str, signals: Mapping[str, float | int] | tuple) -> None:
        self.sent.append((name, named_payload(name, signals)))


@dataclass
class Frame:
    signals: dict[str, float]


class Rig:
    def __init__(self, kind: str = "command", **runtime: Any) -> None:
        cfg = load_config(
            None,
            {
                "controller": {"rate_hz": RATE_HZ},
                "trajectory": {"kind": kind},
                "runtime": {"odometry": {"period_s": 0.05}},
            },
        )
        self.plant = build_plant(cfg)
        self.plant.reset(0.0, 0.0, 0.0)
        self.io = RecordingIO(self.plant)
        self.clock = SimClock()
        self.loop: FirmwareLoop = build_firmware(cfg, self.clock, io=self.io)
        self.mailbox = MissionMailbox()
        self.resets: list[str] = []
        settings = replace(mission_runtime_settings(settings_of(cfg).runtime), **runtime)
        self.runtime = MissionRuntime(
            self.loop, settings, mailbox=self.mailbox, reset_faults=self._reset
        )
        self.t = 0.0

    def _reset(self, requester: str) -> bool:
        self.resets.append(requester)
        return False

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * RATE_HZ)):
            self.clock.sleep_until(self.t)
            self.loop.tick(self.t)
            self.t += 1.0 / RATE_HZ

    def ask(self, line: str) -> dict[str, Any]:
        request = self.mailbox.post(parse_request(line))
        assert isinstance(request, MissionRequest)
        self.run(1.0 / RATE_HZ)
        assert request.done and request.reply is not None
        return request.reply

    def command(self, v: float, omega: float, mode: int = 1, late_s: float = 0.0) -> None:
        """One MotionCommand frame, arriving ``late_s`` after the latest tick's start."""
        frame = Frame({"Mode": mode, "LinearVelocity": v, "YawRate": omega})
        self.runtime.on_motion_command(frame, self.clock.now() + late_s)

    def speed(self) -> float:
        truth = self.plant.truth()
        return math.hypot(truth.vx, truth.vy)


def test_commands_drive_the_platform_and_a_silent_sender_ends_in_a_hold() -> None:
    rig = Rig()
    rig.command(0.5, 0.0)  # before RUNNING: ignored and counted
    assert rig.runtime.counters.ignored == 1
    rig.run(0.2)
    assert rig.loop.supervisor.state is State.RUNNING
    for _ in range(100):  # 2 s at 50 Hz, stamped later than the next tick (a skewed stamp)
        rig.command(0.5, 0.2, late_s=0.008)
        rig.run(0.02)
    assert rig.runtime.counters.accepted == 100
    assert rig.loop.motion_state == MotionState.FOLLOWING
    assert rig.speed() > 0.3
    rig.command(9.0, 0.0)  # above max_speed_m_s: clipped, flagged
    assert rig.runtime.counters.clipped == 1 and rig.runtime.last_command_clipped
    rig.run(0.6)  # silent past the 0.5 s timeout: a controlled stop, not a fault
    assert rig.loop.motion_state == MotionState.STOPPING
    rig.run(3.0)
    assert rig.loop.motion_state == MotionState.HOLDING
    assert rig.loop.supervisor.state is State.RUNNING
    assert rig.speed() < 0.02
    heartbeat = [s for name, s in rig.io.sent if name == "ControllerHeartbeat"][-1]
    assert heartbeat["MotionState"] == int(MotionState.HOLDING)
    rig.command(0.5, 0.0, mode=3)  # a reserved Mode: rejected, nothing moves
    assert rig.runtime.counters.rejected == 1


def test_odometry_pair_goes_out_once_per_period_within_the_dbc_ranges() -> None:
    rig = Rig()
    rig.run(1.0)
    names = [name for name, _ in rig.io.sent]
    assert names.count("OdometryPose") == names.count("OdometryTwist") == 20  # 1 s / 0.05 s
    frames = {f.name: f for f in default_catalog().frames}
    for name, signals in rig.io.sent:
        if name.startswith("Odometry"):
            for key, value in signals.items():
                spec = frames[name].signal(key)
                assert spec.minimum <= value <= spec.maximum, (name, key, value)
    twist = [s for name, s in rig.io.sent if name == "OdometryTwist"][-1]
    assert twist["State"] == int(State.RUNNING)


def test_a_mission_path_is_started_paused_resumed_and_stopped_on_the_path() -> None:
    rig = Rig()
    rig.run(0.2)
    reply = rig.ask('{"verb": "load", "trajectory": {"kind": "square"}, "id": 7}')
    assert reply == {"ok": True, "verb": "load", "id": 7, "mission": "loaded"}
    assert rig.ask('{"verb": "start"}')["mission"] == "active"
    rig.run(3.0)
    status = rig.mailbox.status
    assert status is not None and status.mission == "active" and status.trajectory == "square"
    assert status.path_speed_ratio == pytest.approx(1.0) and status.path_time_s > 1.0
    assert rig.speed() > 0.5
    assert rig.ask('{"verb": "pause"}')["ok"]
    rig.run(3.0)
    paused_at = rig.mailbox.status
    assert paused_at is not None and paused_at.path_speed_ratio == 0.0
    assert paused_at.motion == "holding" and rig.speed() < 0.05
    assert rig.ask('{"verb": "load", "trajectory": {"kind": "circle"}}')["ok"] is False
    assert rig.ask('{"verb": "resume"}')["ok"]
    rig.run(3.0)
    resumed = rig.mailbox.status
    assert resumed is not None and resumed.path_speed_ratio == pytest.approx(1.0)
    assert resumed.path_time_s > paused_at.path_time_s + 1.0
    assert rig.ask('{"verb": "stop"}')["mission"] == "loaded"
    rig.run(3.0)
    # at rest on the path, the motion commands take over again from where it stopped
    assert rig.runtime.reference.source is rig.runtime.commands
    assert rig.loop.motion_state == MotionState.HOLDING and rig.speed() < 0.05


def test_rejected_requests_change_nothing() -> None:
    rig = Rig()
    rig.run(0.2)
    far = rig.ask('{"verb": "load", "trajectory": {"kind": "circle"}}')  # starts at (10, 0)
    assert far["ok"]
    refused = rig.ask('{"verb": "start"}')
    assert refused["ok"] is False and "10.00 m from the platform" in refused["error"]
    assert rig.ask('{"verb": "status"}')["ok"]
    assert rig.mailbox.status is not None and rig.mailbox.status.mission == "loaded"
    assert rig.runtime.reference.source is rig.runtime.commands
    nothing = rig.ask('{"verb": "reset"}')
    assert nothing["ok"] is False and "nothing to reset" in nothing["error"]
    assert rig.resets == []


def test_reset_calls_the_daemons_reset_path() -> None:
    rig = Rig()
    rig.run(0.2)
    rig.loop.supervisor.request_stop(rig.t)  # SAFE: not resettable, the request is refused
    assert rig.ask('{"verb": "reset"}')["ok"] is False
    rig.loop.supervisor.state = State.FAULT  # as a fault would leave it
    reply = rig.ask('{"verb": "reset"}')
    assert reply["ok"] and reply["reset"] is False and rig.resets == ["mission socket"]
