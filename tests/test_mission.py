"""Mission control, pure parts: request parsing, the mission state machine, the mailbox."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from firmware_py.mission.protocol import (
    Decision,
    Effect,
    Mission,
    MissionCommand,
    MissionMailbox,
    MissionPhase,
    MissionStatus,
    RequestError,
    parse_request,
)
from firmware_py.trajectory import Circle, RampedStart, Square, WaypointTrajectory


def lap_csv(tmp_path: Path) -> Path:
    path = tmp_path / "lap.csv"
    path.write_text("t,x,y\n0,0,0\n1,1,0\n2,2,0\n3,3,0\n", encoding="utf-8")
    return path


def test_parses_every_verb_and_echoes_the_id() -> None:
    for verb in ("start", "pause", "resume", "stop", "status", "reset"):
        command = parse_request(json.dumps({"verb": verb, "id": 7}))
        assert (command.verb, command.request_id, command.trajectory) == (verb, 7, None)


def test_load_builds_the_trajectory_from_a_csv_or_a_spec(tmp_path: Path) -> None:
    command = parse_request(json.dumps({"verb": "load", "path": str(lap_csv(tmp_path))}))
    assert isinstance(command.trajectory, WaypointTrajectory)
    assert command.trajectory.duration_s == 3.0
    spec = {"kind": "circle", "circle": {"radius": 4.0}}
    command = parse_request(json.dumps({"verb": "load", "trajectory": spec}).encode())
    assert isinstance(command.trajectory, Circle) and command.trajectory.radius == 4.0
    assert command.source == "circle"


def test_a_requested_spec_is_the_configs_typed_section_starting_at_speed() -> None:
    spec = {"kind": "square", "square": {"side": 4.0, "corner": "round", "corner_radius": 1.0}}
    command = parse_request(json.dumps({"verb": "load", "trajectory": spec}))
    assert command.trajectory == Square(side=4.0, corner="round", corner_radius=1.0)
    ramped = parse_request(
        json.dumps({"verb": "load", "trajectory": {"kind": "figure8", "start_ramp_s": 2.0}})
    )
    assert isinstance(ramped.trajectory, RampedStart)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (b"\xff\xfe", "not UTF-8"),
        ("hello", "not JSON"),
        ("[1, 2]", "must be a JSON object, got list"),
        ('{"verb": "fly"}', "verb must be one of load, start"),
        ('{"cmd": "start"}', "verb must be one of"),
        ('{"verb": "start", "speed": 2}', "start: unknown key 'speed'"),
        ('{"verb": "stop", "id": [1]}', "id must be a string or an integer"),
        ('{"verb": "load"}', "exactly one of path"),
        ('{"verb": "load", "path": "lap.csv"}', "load.path must be an absolute CSV path"),
        ('{"verb": "load", "path": "/nonexistent/lap.csv"}', "load: "),
        ('{"verb": "load", "trajectory": 3}', "load.trajectory must be a trajectory section"),
        (
            '{"verb": "load", "trajectory": {"kind": "circle", "circle": {"radius": -1}}}',
            r"load: trajectory\.circle\.radius",
        ),
        (
            '{"verb": "load", "trajectory": {"kind": "command"}}',
            "kind command is set in the config",
        ),
        ('{"verb": "load", "trajectory": {}}', r"load: trajectory\.kind is missing"),
        (
            '{"verb": "load", "trajectory": {"kind": "circle", "circle": {"radius": 1, "r": 2}}}',
            r"^load: trajectory\.circle\.r: unknown key",
        ),
        (
            '{"verb": "load", "trajectory": {"kind": "square", "square": {"corner": "bevel"}}}',
            r"^load: trajectory\.square\.corner: must be one of jump, stop-and-turn, round",
        ),
        (
            '{"verb": "load", "trajectory": {"kind": "square", '
            '"square": {"corner": "round", "corner_radius": 9}}}',
            r"^load: trajectory\.square\.corner_radius",
        ),
    ],
)
def test_bad_requests_raise_one_line_naming_the_problem(line: str | bytes, message: str) -> None:
    with pytest.raises(RequestError, match=message) as info:
        parse_request(line)
    assert "\n" not in str(info.value)


def test_load_with_both_a_path_and_a_spec_is_refused(tmp_path: Path) -> None:
    line = json.dumps({"verb": "load", "path": str(lap_csv(tmp_path)), "trajectory": {}})
    with pytest.raises(RequestError, match="exactly one of"):
        parse_request(line)


def command(verb: str) -> MissionCommand:
    trajectory = Circle() if verb == "load" else None
    return MissionCommand(verb, trajectory=trajectory, source="circle")


def test_mission_walks_load_start_pause_resume_stop() -> None:
    mission = Mission()
    steps = [
        ("load", "READY", Effect.USE_TRAJECTORY, MissionPhase.LOADED),
        ("start", "READY", Effect.START, MissionPhase.ACTIVE),
        ("pause", "RUNNING", Effect.PAUSE, MissionPhase.PAUSED),
        ("resume", "RUNNING", Effect.RESUME, MissionPhase.ACTIVE),
        ("stop", "RUNNING", Effect.STOP, MissionPhase.LOADED),
        ("start", "RUNNING", Effect.START, MissionPhase.ACTIVE),
    ]
    for verb, state, effect, phase in steps:
        decision = mission.apply(command(verb), state)
        assert decision.ok and decision.effect is effect, verb
        assert mission.phase is phase


@pytest.mark.parametrize(
    ("phase", "verb", "state", "message"),
    [
        (MissionPhase.IDLE, "start", "READY", "needs a loaded path"),
        (MissionPhase.LOADED, "start", "FAULT", "the controller is FAULT"),
        (MissionPhase.ACTIVE, "load", "RUNNING", "stop it first"),
        (MissionPhase.LOADED, "pause", "RUNNING", "no active mission"),
        (MissionPhase.ACTIVE, "resume", "RUNNING", "not paused"),
        (MissionPhase.PAUSED, "resume", "FAULT", "not RUNNING"),
        (MissionPhase.IDLE, "stop", "RUNNING", "no mission to stop"),
        (MissionPhase.ACTIVE, "reset", "RUNNING", "nothing to reset"),
    ],
)
def test_rejected_requests_change_nothing(
    phase: MissionPhase, verb: str, state: str, message: str
) -> None:
    loaded = Circle(radius=3.0)
    mission = Mission(phase, loaded, "circle")
    decision = mission.apply(command(verb), state)
    assert not decision.ok and message in decision.error and decision.effect is Effect.NONE
    assert (mission.phase, mission.trajectory) == (phase, loaded)


def test_reset_is_passed_on_in_fault_and_an_active_mission_pauses_on_a_fault() -> None:
    mission = Mission(MissionPhase.ACTIVE, Circle(), "circle")
    mission.controller_left_running()
    assert mission.phase is MissionPhase.PAUSED
    assert mission.apply(command("reset"), "FAULT").effect is Effect.FAULT_RESET


def test_mailbox_is_bounded_and_take_never_returns_a_request_given_up_on() -> None:
    mailbox = MissionMailbox(capacity=3)
    requests = [mailbox.post(command("start")) for _ in range(4)]
    assert requests[3] is None and mailbox.pending == 3
    assert requests[1] is not None and requests[1].claim()  # the server gave up on it
    taken = mailbox.take(limit=10)
    assert taken == [requests[0], requests[2]] and mailbox.pending == 0
    assert mailbox.take() == []
    taken[0].complete(Decision(True, Effect.START), phase="active")
    assert taken[0].done and taken[0].reply == {"ok": True, "verb": "start", "phase": "active"}
    taken[1].complete(Decision(False, error="start: no"))
    assert taken[1].reply == {"ok": False, "verb": "start", "error": "start: no"}


def test_status_snapshot_is_json_safe() -> None:
    status = MissionStatus(
        t_s=1.5,
        tick=750,
        state="RUNNING",
        fault_reason="NONE",
        mission="active",
        trajectory="circle",
        pose=(1.0, math.nan, 0.5),
        path_time_s=1.0,
        progress=None,
        path_speed_ratio=1.0,
    )
    encoded = json.dumps(status.as_json(), allow_nan=False)
    assert json.loads(encoded)["pose"] == [1.0, None, 0.5]
