"""An exception inside the loop's tick hook (the mission runtime) ends in FAULT ``TickHookError``
with zero torque in the same tick, never a traceback that ends the loop; a reset recovers once
the defect is gone, and a mission request whose handling raised is answered, not left waiting."""

from __future__ import annotations

from typing import Any

import pytest

from firmware_py.mission.protocol import MissionRequest, parse_request
from firmware_py.safety.supervisor import DBC_NAMES, FaultReason, State
from hal.codec import Codec
from tests.test_mission_runtime import RATE_HZ, Rig


class CommandLog:
    """Wraps the direct link's ``command``: every (torques, enable) the loop asked for."""

    def __init__(self, rig: Rig) -> None:
        self.calls: list[tuple[tuple[float, float] | None, bool]] = []
        original = rig.io.command

        def command(torques: tuple[float, float] | None, now: float, enable: bool) -> None:
            self.calls.append((torques, enable))
            original(torques, now, enable)

        rig.io.command = command  # type: ignore[method-assign]


def _defect(*_args: Any) -> None:
    raise ZeroDivisionError("a bug in the mission runtime")


def _running_rig() -> Rig:
    rig = Rig(kind="circle")
    rig.run(0.3)
    assert rig.loop.supervisor.state is State.RUNNING
    assert rig.io._torque != (0.0, 0.0)  # it drives: a zero torque afterwards is the fault's
    return rig


def test_an_exception_in_the_tick_hook_is_a_fault_with_its_own_reason_and_zero_torque() -> None:
    rig = _running_rig()
    log = CommandLog(rig)
    rig.runtime._back_to_commands = _defect  # type: ignore[method-assign]
    result = rig.loop.tick(rig.t)  # no exception escapes the tick
    sup = rig.loop.supervisor
    assert sup.state is State.FAULT and sup.reason is FaultReason.TICK_HOOK_ERROR
    assert "MissionRuntime.after_control raised ZeroDivisionError" in sup.detail
    assert "a bug in the mission runtime" in sup.detail
    assert "test_safety_tick_hook.py:" in sup.detail  # where it was raised
    # the tick's own torque went out before the hook: the same tick then disables the drives
    assert log.calls[0][0] is not None and log.calls[-1] == (None, False)
    assert rig.io._torque == (0.0, 0.0) and not rig.io._enabled
    assert result.state is State.FAULT and result.torque == (0.0, 0.0)
    heartbeat = [s for name, s in rig.io.sent if name == "ControllerHeartbeat"][-1]
    assert heartbeat["State"] == int(State.FAULT)
    assert heartbeat["FaultReason"] == int(FaultReason.TICK_HOOK_ERROR)


def test_a_hook_that_keeps_failing_stays_in_fault_with_zero_torque_and_the_loop_ticks_on() -> None:
    rig = _running_rig()
    rig.runtime._back_to_commands = _defect  # type: ignore[method-assign]
    ticks = rig.loop.tick_index
    rig.run(0.5)
    sup = rig.loop.supervisor
    assert rig.loop.tick_index == ticks + round(0.5 * RATE_HZ)
    assert sup.state is State.FAULT and sup.reason is FaultReason.TICK_HOOK_ERROR
    assert [t.target for t in sup.transitions].count(State.FAULT) == 1  # reported once
    assert rig.io._torque == (0.0, 0.0) and not rig.io._enabled


def test_a_fault_already_latched_keeps_its_reason_when_the_hook_fails() -> None:
    rig = _running_rig()
    sup = rig.loop.supervisor
    sup.request_stop(rig.t, "SIGTERM")
    rig.runtime._back_to_commands = _defect  # type: ignore[method-assign]
    rig.run(0.1)
    assert sup.state is State.SAFE and sup.reason is FaultReason.STOP_REQUESTED


def test_the_reset_recovers_once_the_defect_is_gone() -> None:
    rig = _running_rig()
    rig.runtime._back_to_commands = _defect  # type: ignore[method-assign]
    rig.run(0.1)
    assert rig.loop.supervisor.state is State.FAULT
    del rig.runtime._back_to_commands  # the instance's defect gone: the class's method again
    assert rig.loop.supervisor.reset(rig.t)
    rig.run(0.3)
    assert rig.loop.supervisor.state is State.RUNNING


def test_a_request_whose_handling_raises_is_answered_and_faults_the_loop() -> None:
    rig = _running_rig()
    rig.runtime._carry_out = _defect  # type: ignore[method-assign]
    first = rig.mailbox.post(parse_request('{"verb": "load", "trajectory": {"kind": "square"}}'))
    second = rig.mailbox.post(parse_request('{"verb": "pause"}'))
    assert isinstance(first, MissionRequest) and isinstance(second, MissionRequest)
    rig.run(1.0 / RATE_HZ)
    assert rig.loop.supervisor.reason is FaultReason.TICK_HOOK_ERROR
    assert first.done and first.reply is not None and first.reply["ok"] is False
    assert "internal error (ZeroDivisionError)" in first.reply["error"]
    assert second.done and second.reply is not None and second.reply["ok"] is False


def test_the_reason_is_in_the_dbc_under_its_name() -> None:
    codec = Codec.default()
    name = DBC_NAMES[FaultReason.TICK_HOOK_ERROR]
    assert name == "TickHookError"
    assert codec.choice_value("ControllerHeartbeat", "FaultReason", name) == 25


@pytest.mark.parametrize("state", [State.INIT, State.READY, State.RUNNING])
def test_the_supervisors_outside_fault_leaves_every_live_state(state: State) -> None:
    from firmware_py.safety.supervisor import Supervisor, SupervisorLimits

    sup = Supervisor(SupervisorLimits())
    sup.state = state
    sup.fault(1.0, FaultReason.TICK_HOOK_ERROR, "detail")
    assert sup.state is State.FAULT and sup.reason is FaultReason.TICK_HOOK_ERROR
    sup.fault(2.0, FaultReason.NON_FINITE, "another")
    assert sup.reason is FaultReason.TICK_HOOK_ERROR and len(sup.transitions) == 1
